"""Units and frames shared by every module (see README "Conventions").

Images are numpy arrays indexed (row, col); x = column, y = row, origin top-left.
The preprocessed frame is upright (fingertip at the top) with a mean ridge period of
``TARGET_RIDGE_PERIOD_PX`` pixels, so one preprocessed pixel is ``PIXEL_MM`` millimetres.
Depth is in mm, increasing away from the camera, 0 at the apex (integration start point).
Gradient (gx, gy) is d depth / dx, d depth / dy in mm per preprocessed pixel.
Orientation is the ridge direction in degrees in [0, 180) from +x, counter-clockwise as seen
on screen (i.e. with y pointing *up*: a ridge going to the upper right has orientation 45).
Period is in pixels of the frame the map lives in.
"""
MEAN_RIDGE_PERIOD_MM = 0.5
TARGET_RIDGE_PERIOD_PX = 10.0   # the network's frame: it was trained on a 10 px mean period
NETWORK_RIDGE_PERIOD_PX = TARGET_RIDGE_PERIOD_PX
PIXEL_MM = MEAN_RIDGE_PERIOD_MM / TARGET_RIDGE_PERIOD_PX  # 0.05 mm per preprocessed pixel
PRINT_PPI = 500.0
MM_PER_INCH = 25.4
PRINT_PIXEL_MM = MM_PER_INCH / PRINT_PPI  # 0.0508 mm per unwarped-print pixel

#: Mean ridge period of real 500 ppi contact prints, px at 500 ppi, measured by the period
#: rule's own estimator (central disk, x-signature) with ``tools/contact_period.py``: FVC2002
#: DB2_B resampled 569 -> 500 ppi 8.83 px (77 of 80 prints), the ds1 device prints 9.08 px (21);
#: 8.9 px pooled (0.452 mm). Per finger the mean spans 7.8-9.6 px (FVC2002, 10 fingers).
CONTACT_RIDGE_PERIOD_500PPI_PX = 8.9
#: The period rule's target in the preprocessed frame (0.05 mm px): a finger of the contact
#: prints' mean period is printed at true 500 ppi. 9.04 px.
PERIOD_RULE_TARGET_PX = CONTACT_RIDGE_PERIOD_500PPI_PX * PRINT_PIXEL_MM / PIXEL_MM
#: The period rule's expected scale error: the spread of one finger's mean ridge period about
#: the population mean, sd of log(period) over the FVC2002 fingers' means (``tools/contact_period.py``),
#: as a fraction. Any per-photo period rule copies it into the scale.
PERIOD_RULE_SCALE_ERROR = 0.066


def scale_from_ppi(input_ppi: float) -> float:
    """Preprocessed px per input px for a photo sampling the finger at ``input_ppi``."""
    return MM_PER_INCH / float(input_ppi) / PIXEL_MM


def ppi_from_scale(scale: float) -> float:
    """Input ppi implied by ``scale`` preprocessed px per input px (inverse of scale_from_ppi)."""
    return MM_PER_INCH / (float(scale) * PIXEL_MM)


def slope_from_gradient(gradient_mm_per_px):
    """Dimensionless surface slope d depth / d x (both in mm) from a gradient in mm per pixel."""
    return gradient_mm_per_px / PIXEL_MM
