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
TARGET_RIDGE_PERIOD_PX = 10.0
PIXEL_MM = MEAN_RIDGE_PERIOD_MM / TARGET_RIDGE_PERIOD_PX  # 0.05 mm per preprocessed pixel
PRINT_PPI = 500.0
MM_PER_INCH = 25.4
PRINT_PIXEL_MM = MM_PER_INCH / PRINT_PPI  # 0.0508 mm per unwarped-print pixel


def slope_from_gradient(gradient_mm_per_px):
    """Dimensionless surface slope d depth / d x (both in mm) from a gradient in mm per pixel."""
    return gradient_mm_per_px / PIXEL_MM
