"""Paper section 3.1: segmentation, enhancement, period-based scaling and yaw correction.

``preprocess(image, config)`` takes a float32 grey image in [0, 1] (``finger3d.io.load_image``)
and returns a ``Preprocessed`` result in the *preprocessed frame*: the finger upright with the
fingertip at the top, the mean ridge period of the central disk scaled to
``config.target_ridge_period_px`` (10 px, so one pixel is ``units.PIXEL_MM`` = 0.05 mm), and the
image cropped to the finger with a margin.

Steps (every parameter is a field of ``PreprocessConfig``):

1. *Segmentation* (on a copy at most ``analysis_max_side_px`` long): Gaussian blur of about
   half a ridge period, a global threshold (Otsu or a fixed grey level), hysteresis into the
   dim shaded rim, the largest external contour drawn filled (holes filled), an open/close to
   smooth the border; the mask is brought back to full resolution by its 0.5 level.
2. *Enhancement*: CLAHE (OpenCV) on the finger's bounding box, background set to 0.
3. *Yaw*: the finger's long axis from the mask moments, refined by a robust least-squares line
   through the mid-points of the chords across the finger (the paper's row mid-points, taken in
   a frame where the finger is already roughly vertical, so any input orientation works; chords
   cut by the image border or narrowed by the rounded tip are left out; each chord end is moved
   out to the foot of the grey ramp beyond the mask, so that a rim lost in shadow on one side
   does not tilt the line); the fingertip is the end that the image border does not cut, or
   else the narrower (rounded) end.
4. *Scale*: the mean ridge period inside a disk covering ``central_disk_fraction`` of the
   finger, centred at its centroid (``central_disk``: the "finger" is the distal part within
   ``distal_length_widths`` widths of the tip, so that a visible joint or second phalanx does
   not pull the disk off the pad), by ``ridges.mean_ridge_period`` (local Fourier or Hong's
   x-signature); scale = target period / measured period.
5. *Warp*: one affine ``transform`` (2x3, input px -> preprocessed px, acting on (x, y, 1) like
   ``cv2.warpAffine``) made of the scale, the rotation about the mask centroid and the crop.

Yaw convention: ``yaw_deg`` is the angle, in degrees counter-clockwise *as seen on screen*, from
"fingertip up" to the fingertip direction in the input image: a fingertip pointing left has yaw
+90, pointing right -90, pointing down 180. The input is rotated by ``-yaw_deg`` to be upright.

``to_preprocessed`` / ``to_input`` are the only resampling helpers between the two frames.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from .config import PreprocessConfig
from .errors import ConfigError, NoFingerError
from .units import PIXEL_MM, ppi_from_scale, scale_from_ppi
from .ridges import autocorrelation_period, coarse_ridge_period, mean_ridge_period

__all__ = ["FingerAxis", "Preprocessed", "central_disk", "finger_axis", "preprocess",
           "scale_for", "segment_finger", "to_input", "to_preprocessed"]


@dataclass
class Preprocessed:
    """The preprocessed image and everything needed to go back to the input frame.

    Attributes
    ----------
    image : float32 (H, W) in [0, 1], CLAHE-enhanced, preprocessed frame, 0 outside the mask.
    mask : bool (H, W), the finger in the preprocessed frame.
    grey : float32 (H, W) in [0, 1], the un-enhanced input resampled into the preprocessed frame.
    transform : float64 (2, 3), input px (x, y, 1) -> preprocessed px (cv2.warpAffine convention).
    input_shape : (rows, cols) of the input image.
    scale : preprocessed px per input px (= target period / input_ridge_period_px).
    yaw_deg : fingertip direction in the input, deg CCW on screen from "up" (see module doc).
    input_ridge_period_px : mean ridge period of the central disk, input px.
    input_mask : bool (input rows, input cols), the finger in the input frame.
    disk_centre_xy : (x, y) of the period disk, preprocessed px.
    disk_radius_px : radius of the period disk, preprocessed px.
    tip_xy : (x, y) of the fingertip end of the finger axis in the input frame, input px.
    tip_evidence : how the tip end was decided ("border", "shape", "config" or "yaw override").
    scale_source : "ppi", "fixed scale" or "ridge period" (see ``scale_for``).
    quality : :class:`finger3d.quality.FingerQuality`, the ridge evidence (weak ridges are
        reported there, not refused; an image with no finger raises NoFingerError).
    timings : seconds per stage.
    """

    image: np.ndarray
    mask: np.ndarray
    grey: np.ndarray
    transform: np.ndarray
    input_shape: tuple[int, int]
    scale: float
    yaw_deg: float
    input_ridge_period_px: float
    input_mask: np.ndarray
    disk_centre_xy: tuple[float, float]
    disk_radius_px: float
    tip_xy: tuple[float, float] = (float("nan"), float("nan"))
    tip_evidence: str = ""
    scale_source: str = "ridge period"
    timings: dict[str, float] = field(default_factory=dict)
    quality: object = None   # finger3d.quality.FingerQuality (None when made elsewhere)

    @property
    def input_ppi(self) -> float:
        """Pixels per inch on the finger in the input photo that ``scale`` stands for (true
        where ``scale_source`` is "ppi"; under the period rule it assumes the finger has the
        contact prints' mean period)."""
        return ppi_from_scale(self.scale)

    @property
    def ridge_period_mm(self) -> float:
        """The central disk's mean ridge period, mm (a measurement when the scale is known)."""
        return float(self.input_ridge_period_px * self.scale * PIXEL_MM)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the preprocessed frame."""
        return self.image.shape[:2]

    def to_input(self, map_: np.ndarray) -> np.ndarray:
        """Resample a preprocessed-frame map into the input frame (NaN / False outside)."""
        return to_input(map_, self.transform, self.input_shape)

    def to_preprocessed(self, map_: np.ndarray, interpolation: str = "linear") -> np.ndarray:
        """Resample an input-frame map into the preprocessed frame (NaN / False outside)."""
        return to_preprocessed(map_, self.transform, self.shape, interpolation)


# --------------------------------------------------------------------------------------------
# resampling between frames
# --------------------------------------------------------------------------------------------
def _invert_affine(m: np.ndarray) -> np.ndarray:
    return cv2.invertAffineTransform(np.asarray(m, np.float64))


def _resample(map_: np.ndarray, dst_to_src: np.ndarray, shape: tuple[int, int],
              interpolation: str) -> np.ndarray:
    """Sample ``map_`` (H, W) or (C, H, W) at dst_to_src(x, y) for every pixel of ``shape``."""
    arr = np.asarray(map_)
    h, w = int(shape[0]), int(shape[1])
    if arr.ndim not in (2, 3):
        raise ValueError(f"expected a (H, W) or (C, H, W) map, got shape {arr.shape}")
    sh, sw = arr.shape[-2:]
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    a = dst_to_src
    mx = (a[0, 0] * xs + a[0, 1] * ys + a[0, 2]).astype(np.float32)
    my = (a[1, 0] * xs + a[1, 1] * ys + a[1, 2]).astype(np.float32)
    nearest = interpolation == "nearest" or arr.dtype == bool or np.issubdtype(arr.dtype, np.integer)
    if nearest:
        ix, iy = np.rint(mx).astype(np.int64), np.rint(my).astype(np.int64)
        inside = (ix >= 0) & (ix < sw) & (iy >= 0) & (iy < sh)
        ixc, iyc = np.clip(ix, 0, sw - 1), np.clip(iy, 0, sh - 1)
        out = arr[..., iyc, ixc]
        if arr.dtype == bool:
            return out & inside
        if np.issubdtype(arr.dtype, np.floating):
            return np.where(inside, out, np.nan).astype(arr.dtype)
        return np.where(inside, out, 0).astype(arr.dtype)      # labels: 0 outside
    if interpolation not in ("linear", "cubic"):
        raise ValueError(f"interpolation must be 'linear', 'cubic' or 'nearest', not {interpolation!r}")
    flag = cv2.INTER_LINEAR if interpolation == "linear" else cv2.INTER_CUBIC
    src = arr.astype(np.float32) if arr.dtype != np.float64 else arr
    planes = src[None] if src.ndim == 2 else src
    out = np.stack([cv2.remap(np.ascontiguousarray(p), mx, my, flag, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=np.nan) for p in planes])
    return out[0] if arr.ndim == 2 else out


def to_preprocessed(map_: np.ndarray, transform: np.ndarray, shape: tuple[int, int],
                    interpolation: str = "linear") -> np.ndarray:
    """Resample an input-frame map into the preprocessed frame of size ``shape`` (rows, cols).

    ``map_`` is (H, W) or (C, H, W) (each channel resampled alone: vector maps such as gradients
    are *not* rotated or rescaled here). Floats: bilinear (or ``interpolation="cubic"``/
    ``"nearest"``), NaN outside the input. Bool / integer maps (masks, labels): nearest, False / 0
    outside.
    """
    return _resample(map_, _invert_affine(transform), shape, interpolation)


def to_input(map_: np.ndarray, transform: np.ndarray, input_shape: tuple[int, int],
             interpolation: str = "linear") -> np.ndarray:
    """Resample a preprocessed-frame map back into the input frame (``input_shape`` rows, cols).

    Same rules as ``to_preprocessed``: floats bilinear with NaN outside the preprocessed frame
    (and NaN where the map is NaN), bool / integer maps nearest with False / 0 outside.
    """
    return _resample(map_, np.asarray(transform, np.float64), input_shape, interpolation)


# --------------------------------------------------------------------------------------------
# segmentation
# --------------------------------------------------------------------------------------------
def _dilate(mask_u8: np.ndarray, r: float) -> np.ndarray:
    """Dilation by a disk of radius ``r`` px (distance transform: cost independent of r)."""
    return (cv2.distanceTransform(1 - mask_u8, cv2.DIST_L2, cv2.DIST_MASK_5) <= r).astype(np.uint8)


def _erode(mask_u8: np.ndarray, r: float) -> np.ndarray:
    """Erosion by a disk of radius ``r`` px; outside the image counts as inside the mask."""
    padded = cv2.copyMakeBorder(mask_u8, 1, 1, 1, 1, cv2.BORDER_REPLICATE)
    d = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_5)[1:-1, 1:-1]
    return (d > r).astype(np.uint8)


def _open(mask_u8: np.ndarray, r: float) -> np.ndarray:
    return _dilate(_erode(mask_u8, r), r)


def _close(mask_u8: np.ndarray, r: float) -> np.ndarray:
    return _erode(_dilate(mask_u8, r), r)


def _smooth_border(mask_u8: np.ndarray, r: int) -> np.ndarray:
    """The largest filled region of the opening then closing of ``mask_u8`` by a disk of radius
    ``r``, worked on the mask's bounding box plus 2 r + 3 px (the same result as on the whole
    image: no step reaches further, and the chamfer distances stay inside the box)."""
    rows, cols = np.flatnonzero(mask_u8.any(1)), np.flatnonzero(mask_u8.any(0))
    pad = 2 * r + 3
    y0, y1 = max(rows[0] - pad, 0), min(rows[-1] + pad + 1, mask_u8.shape[0])
    x0, x1 = max(cols[0] - pad, 0), min(cols[-1] + pad + 1, mask_u8.shape[1])
    box = np.ascontiguousarray(mask_u8[y0:y1, x0:x1])
    out = np.zeros_like(mask_u8)
    out[y0:y1, x0:x1] = _largest_filled(_close(_open(box, r), r))
    return out


def _largest_filled(binary: np.ndarray) -> np.ndarray:
    """The largest external contour of a uint8 0/1 image, drawn filled (holes filled)."""
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = np.zeros_like(binary)
    if not contours:
        return out
    big = max(contours, key=cv2.contourArea)
    cv2.drawContours(out, [big], -1, 1, thickness=cv2.FILLED)
    return out


def segmentation_blur_sigma(image: np.ndarray, config: PreprocessConfig) -> float:
    """Blur (input px) before thresholding: ``config.smoothing_sigma_px``, or, when None, half
    the coarse ridge period of the whole image, so that the ridge texture averages out."""
    if config.smoothing_sigma_px is not None:
        return float(config.smoothing_sigma_px)
    h, w = image.shape
    f = min(1.0, 320.0 / max(h, w))                      # estimate on a <= 320 px copy
    small = cv2.resize(image, None, fx=f, fy=f, interpolation=cv2.INTER_AREA) if f < 1 else image
    p, _ = coarse_ridge_period(small, None, max(config.min_ridge_period_px * f, 2.0),
                               max(config.max_ridge_period_px * f, 4.0))
    p = p / f if np.isfinite(p) else 10.0
    return float(np.clip(0.5 * p, 1.0, 0.02 * max(h, w) + 1.0))


def _segmentation_grey(image: np.ndarray, config: PreprocessConfig) -> np.ndarray | None:
    """The image blurred like for segmentation (ridges averaged out), for the axis' chord ends;
    None when ``config.axis_ramp_reach`` is 0."""
    if config.axis_ramp_reach <= 0:
        return None
    sigma = segmentation_blur_sigma(image, config)
    return cv2.GaussianBlur(image, (0, 0), sigma) if sigma > 0 else image


def segment_finger(image: np.ndarray, config: PreprocessConfig,
                   blurred: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Finger mask (bool, input frame) and the threshold used (grey level in [0, 1]).

    Blur (``segmentation_blur_sigma``), threshold (Otsu or ``config.segmentation_threshold``),
    then hysteresis: the largest region above the threshold grows into connected pixels above
    ``bg + config.hysteresis_fraction * (threshold - bg)`` (bg: median grey below the threshold)
    and within ``config.hysteresis_reach`` x sqrt(area) of it, which recovers the dim, shaded
    sides of the finger without leaking into bright background blobs. The largest external
    contour is drawn filled (holes filled) and smoothed by an open/close of radius
    ``border_smoothing_px``.
    The finger is taken as the bright class (contactless photos light the finger against a
    darker background); if the bright class covers most of the image border, it is flipped.
    ``blurred``: the image already blurred so (``_segmentation_grey``, which the axis reads
    too), to blur it once.
    """
    img = np.asarray(image, np.float32)
    if blurred is not None:
        blur = np.asarray(blurred, np.float32)
    else:
        sigma = segmentation_blur_sigma(img, config)
        blur = cv2.GaussianBlur(img, (0, 0), sigma) if sigma > 0 else img
    u8 = np.clip(blur * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if config.segmentation_threshold is None:
        t, _ = cv2.threshold(u8, 0, 1, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        thr = float(t) / 255.0
    else:
        thr = float(config.segmentation_threshold)
    binary = (blur > thr).astype(np.uint8)
    border = np.concatenate([binary[0], binary[-1], binary[:, 0], binary[:, -1]])
    flipped = border.mean() > 0.5
    if flipped:
        blur, thr, binary = 1.0 - blur, 1.0 - thr, 1 - binary
    core = _largest_filled(binary)
    if config.hysteresis_fraction < 1.0 and core.any():
        below = blur[binary == 0]
        bg = float(np.median(below)) if below.size else 0.0
        low = bg + float(config.hysteresis_fraction) * (thr - bg)
        # ... but only near the core (the shaded rim), never into a far background blob
        reach = config.hysteresis_reach * np.sqrt(float(np.count_nonzero(core)))
        dist = cv2.distanceTransform(1 - core, cv2.DIST_L2, 3)
        n, labels = cv2.connectedComponents(((blur > low) & (dist <= reach)).astype(np.uint8),
                                            connectivity=8)
        hit = np.bincount(labels[core > 0], minlength=n)
        hit[0] = 0
        grown = (labels == int(hit.argmax())).astype(np.uint8)
        core = _largest_filled(grown | core)
    mask = core
    r = config.border_smoothing_px
    if r is None:                                       # auto: 4% of the finger's size
        r = int(round(0.04 * np.sqrt(float(np.count_nonzero(mask)))))
    r = int(max(r, 0))
    if r > 0 and mask.any():
        mask = _smooth_border(mask, r)                          # spurs, bridges, notches
    return mask.astype(bool), (1.0 - thr if flipped else thr)


def check_finger_region(mask: np.ndarray, threshold: float, config: PreprocessConfig) -> None:
    """Raise NoFingerError unless ``mask`` (``segment_finger``'s, found at grey ``threshold``)
    is a finger-sized region with background around it."""
    h, w = mask.shape
    area = int(np.count_nonzero(mask))
    if area < config.min_finger_area_fraction * h * w or area < 32 * 32:
        raise NoFingerError(f"no finger-sized region found (largest region {area} px of {h * w}, "
                            f"threshold {threshold:.3f})")
    if area > 0.995 * h * w:
        raise NoFingerError("segmentation found no background (the threshold "
                            f"{threshold:.3f} keeps the whole image); no finger outline")


# --------------------------------------------------------------------------------------------
# axis, yaw and tip
# --------------------------------------------------------------------------------------------
def _moments_axis(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid (x, y) and unit long-axis direction (image coords) from second moments."""
    mo = cv2.moments(mask.astype(np.uint8), binaryImage=True)
    c = np.array([mo["m10"] / mo["m00"], mo["m01"] / mo["m00"]])
    ang = 0.5 * np.arctan2(2 * mo["mu11"], mo["mu20"] - mo["mu02"])
    return c, np.array([np.cos(ang), np.sin(ang)])


def _ramp_ends(grey, rows: np.ndarray, start: np.ndarray, step: int, reach: int,
               level: float) -> np.ndarray:
    """Distance (px, >= 0) from ``start`` (column of a chord end, per row) outwards (``step``
    -1 = left, +1 = right) to the foot of the falling grey ramp, within ``reach`` px: the first
    step whose fall is below ``level`` x the steepest fall met so far. Beyond a lit edge that is
    where the background starts (a background that keeps sloping gently does not count); beyond
    a rim lost in shadow it is where the dark rim meets the background. All rows at once.
    ``grey``: an image (indexed at [rows, cols]) or a function (cols, rows) -> grey values
    (float arrays of one shape) that samples it."""
    k = np.arange(0, reach + 1)
    cols = start[:, None] + step * k[None, :]
    rr = np.broadcast_to(rows[:, None], cols.shape)
    if callable(grey):
        prof = grey(cols.astype(np.float32), rr.astype(np.float32))     # (rows, reach + 1)
    else:
        prof = grey[rr, np.clip(cols, 0, grey.shape[1] - 1)]
    fall = prof[:, :-1] - prof[:, 1:]                             # > 0 while still falling
    steepest = np.maximum.accumulate(np.maximum(fall, 0.0), axis=1)
    foot = fall < level * steepest
    foot[:, -1] = True
    return foot.argmax(axis=1)


def _rotated_sampler(image: np.ndarray, rot: np.ndarray):
    """(x, y) in the frame ``rot`` maps the image into -> bilinear grey of ``image`` there (edge
    pixels repeated): samples only the points asked for, not a whole rotated copy."""
    inv = cv2.invertAffineTransform(rot)

    def sample(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        mx = (inv[0, 0] * x + inv[0, 1] * y + inv[0, 2]).astype(np.float32)
        my = (inv[1, 0] * x + inv[1, 1] * y + inv[1, 2]).astype(np.float32)
        return cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    return sample


def _chord_midpoints(mask_u8: np.ndarray, min_width_fraction: float,
                     inside_image: np.ndarray | None = None, grey: np.ndarray | None = None,
                     ramp_reach: float = 0.0, ramp_level: float = 0.1
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows y, chord mid-points x and widths of every row of a (roughly vertical) finger mask.

    Left out: rows narrower than ``min_width_fraction`` x the 90th-percentile width (the
    rounded tip, a sliver at a border), and rows whose chord ends on the image border
    (``inside_image`` False there: the border cuts the chord, so its mid-point is off the axis).
    """
    m = mask_u8.astype(bool)
    rows = np.nonzero(m.any(axis=1))[0]
    if rows.size == 0:
        return rows, rows.astype(float), rows.astype(float)
    sub = m[rows]
    w = sub.shape[1]
    first = sub.argmax(axis=1)
    last = w - 1 - sub[:, ::-1].argmax(axis=1)
    width = (last - first + 1).astype(float)
    keep = width >= min_width_fraction * np.quantile(width, 0.9)
    if grey is not None and ramp_reach > 0:
        reach = max(int(round(ramp_reach * float(np.quantile(width, 0.9)))), 1)
        first = first - _ramp_ends(grey, rows, first, -1, reach, ramp_level)
        last = last + _ramp_ends(grey, rows, last, 1, reach, ramp_level)
    if inside_image is not None:
        keep &= inside_image[rows, np.clip(first - 2, 0, w - 1)] & inside_image[rows, np.clip(last + 2, 0, w - 1)]
    return rows[keep].astype(float), 0.5 * (first[keep] + last[keep]), width[keep]


def _robust_line_slope(ys: np.ndarray, xs: np.ndarray, passes: int = 3) -> float:
    """Slope a of the least-squares line x = a y + b, refitted without outliers (residual above
    3 robust sigmas, at least 1.5 px: a background blob fused to the border, a notch)."""
    keep = np.ones(ys.size, bool)
    a = 0.0
    for _ in range(passes):
        if keep.sum() < 3:
            break
        a, b = np.polyfit(ys[keep], xs[keep], 1)
        res = np.abs(xs - (a * ys + b))
        sigma = 1.4826 * float(np.median(res[keep]))
        keep = res <= max(3.0 * sigma, 1.5)
    return float(a)


def _rotation_about(centre: np.ndarray, angle_deg: float, scale: float = 1.0) -> np.ndarray:
    """2x3 affine: rotate by ``angle_deg`` CCW on screen about ``centre`` (x, y) and scale."""
    return cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), float(angle_deg), float(scale))


@dataclass
class FingerAxis:
    """The finger's centre line in the input frame.

    ``centre`` (x, y) input px (mask centroid); ``direction`` unit vector (image coords, y down)
    pointing from the base to the fingertip; ``yaw_deg`` as in the module doc; ``tip_xy`` the
    end of the mask along the axis on the tip side; ``evidence`` how the tip was decided;
    ``length_px`` the extent of the mask along the axis; ``width_px`` the median width of the
    finger across the axis (chords of the fitted rows).
    """

    centre: np.ndarray
    direction: np.ndarray
    yaw_deg: float
    tip_xy: tuple[float, float]
    evidence: str
    length_px: float
    width_px: float


def _yaw_from_direction(d: np.ndarray) -> float:
    """Yaw (deg CCW on screen from up) of a tip direction given in image coords (y down)."""
    return float(np.degrees(np.arctan2(-d[0], -d[1])))


def _direction_from_yaw(yaw_deg: float) -> np.ndarray:
    a = np.radians(yaw_deg)
    return np.array([-np.sin(a), -np.cos(a)])


def finger_axis(mask: np.ndarray, config: PreprocessConfig,
                image: np.ndarray | None = None) -> FingerAxis:
    """Long axis, yaw and fingertip end of a finger mask (input frame).

    The axis starts from the mask moments; the mask is rotated so that this axis is vertical and
    a least-squares line x = a y + b is fitted through the row mid-points (paper 3.1); this is
    repeated ``config.yaw_iterations`` times. The tip end is then decided (module doc).
    ``image`` (the smoothed grey image the mask was segmented from, same frame), when given,
    moves each chord end outwards to the end of the grey ramp beyond it (``_ramp_ends``): a
    threshold loses the shaded rim of one side, in a band that widens along the finger where
    the shading does, which tilts the mid-points; the silhouette is where the grey level stops
    falling, on the lit and on the shaded side alike.
    """
    m8 = mask.astype(np.uint8)
    h, w = m8.shape
    centre, d = _moments_axis(m8)
    # the axis as a vertical-ish direction pointing "up" in the rotated frame (sign fixed later)
    angle = _yaw_from_direction(d if d[1] < 0 else -d)
    width = float("nan")
    for _ in range(max(int(config.yaw_iterations), 1)):
        rot = _rotation_about(centre, -angle)
        big = int(np.ceil(np.hypot(h, w)))
        rot[:, 2] += (big / 2.0 - centre)               # keep the whole mask in view
        rm = cv2.warpAffine(m8, rot, (big, big), flags=cv2.INTER_NEAREST)
        inside = cv2.warpAffine(np.ones_like(m8), rot, (big, big), flags=cv2.INTER_NEAREST,
                                borderValue=0)
        inside = cv2.erode(inside, np.ones((3, 3), np.uint8), borderValue=0).astype(bool)
        sampler = None
        if image is not None and config.axis_ramp_reach > 0:
            sampler = _rotated_sampler(np.asarray(image, np.float32), rot)
        ys, xs, widths = _chord_midpoints(rm, config.axis_min_width_fraction, inside, sampler,
                                          config.axis_ramp_reach, config.axis_ramp_level)
        if ys.size < 3:
            break
        width = float(np.median(widths))
        a = _robust_line_slope(ys, xs)
        # a line x = a y + b in the rotated frame leans by atan(a) (positive a: bottom to the
        # right, i.e. the upper end leans left = CCW on screen)
        angle = angle + float(np.degrees(np.arctan(a)))
    up = _direction_from_yaw(angle)                     # one of the two axis directions
    # extent along the axis, both ends
    ys_all, xs_all = np.nonzero(m8)
    t = (xs_all - centre[0]) * up[0] + (ys_all - centre[1]) * up[1]
    t_hi, t_lo = float(t.max()), float(t.min())
    length = t_hi - t_lo
    if config.yaw_deg is not None:
        yaw = float(config.yaw_deg)
        dirn = _direction_from_yaw(yaw)
        s = (xs_all - centre[0]) * dirn[0] + (ys_all - centre[1]) * dirn[1]
        tip = centre + float(s.max()) * dirn
        return FingerAxis(centre, dirn, yaw, (float(tip[0]), float(tip[1])), "yaw override",
                          length, width)
    sign, evidence = _tip_sign(m8, xs_all, ys_all, t, t_lo, t_hi, up, config)
    dirn = up * sign
    yaw = _yaw_from_direction(dirn)
    tip = centre + (t_hi * up if sign > 0 else t_lo * up)
    return FingerAxis(centre, dirn, yaw, (float(tip[0]), float(tip[1])), evidence, length, width)


def _tip_sign(m8: np.ndarray, xs: np.ndarray, ys: np.ndarray, t: np.ndarray, t_lo: float,
              t_hi: float, up: np.ndarray, config: PreprocessConfig) -> tuple[int, str]:
    """+1 if the fingertip is at the ``t_hi`` end of the axis, -1 if at ``t_lo``."""
    if config.tip_direction != "auto":
        want = {"up": (0.0, -1.0), "down": (0.0, 1.0), "left": (-1.0, 0.0),
                "right": (1.0, 0.0)}[config.tip_direction]
        return (1 if float(np.dot(up, want)) >= 0 else -1), "config"
    h, w = m8.shape
    length = max(t_hi - t_lo, 1.0)
    band = config.tip_end_fraction * length
    # mask pixels on the image border (1 px frame), per end of the axis
    on_border = (xs == 0) | (ys == 0) | (xs == w - 1) | (ys == h - 1)
    near_hi, near_lo = t >= t_hi - band, t <= t_lo + band
    cut_hi = float(np.count_nonzero(on_border & near_hi))
    cut_lo = float(np.count_nonzero(on_border & near_lo))
    # width across the axis: the tip end is rounded, so its end band is narrower
    perp = np.array([-up[1], up[0]])
    s = (xs - xs.mean()) * perp[0] + (ys - ys.mean()) * perp[1]
    width_hi = float(np.ptp(s[near_hi])) if near_hi.any() else 0.0
    width_lo = float(np.ptp(s[near_lo])) if near_lo.any() else 0.0
    area_hi, area_lo = float(np.count_nonzero(near_hi)), float(np.count_nonzero(near_lo))
    # cut evidence: border pixels relative to the finger width
    wref = max(width_hi, width_lo, 1.0)
    if abs(cut_hi - cut_lo) > 0.25 * wref:
        return (1 if cut_hi < cut_lo else -1), "border"
    return (1 if area_hi < area_lo else -1), "shape"


# --------------------------------------------------------------------------------------------
# the stage
# --------------------------------------------------------------------------------------------
def _check_config(c: PreprocessConfig) -> None:
    problems = []
    if c.segmentation_threshold is not None and not 0.0 < c.segmentation_threshold < 1.0:
        problems.append("segmentation_threshold must be in (0, 1) or None")
    if c.clahe_clip_limit <= 0:
        problems.append("clahe_clip_limit must be > 0")
    if c.clahe_tile_size < 1:
        problems.append("clahe_tile_size must be >= 1")
    if not 0.0 < c.central_disk_fraction <= 1.0:
        problems.append("central_disk_fraction must be in (0, 1]")
    if not 0 < c.min_ridge_period_px < c.max_ridge_period_px:
        problems.append("need 0 < min_ridge_period_px < max_ridge_period_px")
    if c.target_ridge_period_px <= 0:
        problems.append("target_ridge_period_px must be > 0")
    if c.period_method not in ("fourier", "xsignature", "autocorrelation"):
        problems.append("period_method must be 'fourier', 'xsignature' or 'autocorrelation'")
    if not c.period_agreement >= 1.0:
        problems.append("period_agreement must be >= 1")
    if c.tip_direction not in ("auto", "up", "down", "left", "right"):
        problems.append("tip_direction must be auto, up, down, left or right")
    if c.margin_px < 0 or (c.border_smoothing_px is not None and c.border_smoothing_px < 0) or (
            c.smoothing_sigma_px is not None and c.smoothing_sigma_px < 0):
        problems.append("margin_px, smoothing_sigma_px and border_smoothing_px must be >= 0")
    if not 0.0 <= c.hysteresis_fraction <= 1.0:
        problems.append("hysteresis_fraction must be in [0, 1]")
    if not 0.0 <= c.axis_ramp_reach < 1.0 or not 0.0 < c.axis_ramp_level < 1.0:
        problems.append("axis_ramp_reach must be in [0, 1) and axis_ramp_level in (0, 1)")
    if c.fixed_scale is not None and not 0.05 <= c.fixed_scale <= 20.0:
        problems.append("fixed_scale must be in [0.05, 20] or None")
    if c.input_ppi is not None and not 25.0 <= c.input_ppi <= 20000.0:
        problems.append("input_ppi must be in [25, 20000] or None")
    if problems:
        raise ConfigError("invalid PreprocessConfig: " + "; ".join(problems))


#: A finger's width in ridge periods (median 28.6, range 21-38 over the 27 full-size ds1 views
#: and the 9 synthetic sample views): the prior that says when ridges are too fine to measure
FINGER_WIDTH_PERIODS = 28.0
#: expected periods below this (input px) are measured on the photo enlarged to about
#: ENLARGED_PERIOD_PX: on quarter-size ds1 views (~4 px) the period estimators lock onto noise
#: or harmonics on 14 of 27 views as they are, on 2 of 27 enlarged x2
SMALL_PERIOD_PX = 5.5
ENLARGED_PERIOD_PX = 8.0


def _preprocess_enlarged(img: np.ndarray, cfg: PreprocessConfig, up: float, t0: float) -> Preprocessed:
    """``preprocess`` of ``img`` enlarged ``up`` times (bicubic), expressed in ``img``'s frame:
    the transform starts from ``img``'s pixels, the scale and the input maps are ``img``'s.
    The period search range (``min/max_ridge_period_px``) applies to the enlarged copy as it
    is: scaled with it, its top (40 px x 2) lets the search lock onto the shading of the
    finger (18 of 27 quarter-size ds1 views off by > 15%, 2 with the range kept)."""
    up = float(min(max(up, 1.0), 4.0))
    h, w = img.shape
    big = np.clip(cv2.resize(img, (int(round(w * up)), int(round(h * up))),
                             interpolation=cv2.INTER_CUBIC), 0.0, 1.0)
    ux, uy = big.shape[1] / w, big.shape[0] / h

    def times(v, f):
        return None if v is None else v * f

    big_cfg = dataclasses.replace(
        cfg, smoothing_sigma_px=times(cfg.smoothing_sigma_px, ux),
        border_smoothing_px=None if cfg.border_smoothing_px is None else int(round(cfg.border_smoothing_px * ux)),
        fixed_scale=times(cfg.fixed_scale, 1.0 / ux), input_ppi=times(cfg.input_ppi, ux),
        max_megapixels=max(cfg.max_megapixels, big.size / 1e6))
    p = preprocess(big, big_cfg, _enlarged=True)
    # img px (x, y) -> big px ((x + 0.5) ux - 0.5, (y + 0.5) uy - 0.5) -> preprocessed
    s = np.array([[ux, 0.0, 0.5 * ux - 0.5], [0.0, uy, 0.5 * uy - 0.5]])
    m = np.asarray(p.transform, np.float64)
    transform = np.hstack([m[:, :2] @ s[:, :2], (m[:, :2] @ s[:, 2] + m[:, 2])[:, None]])
    input_mask = cv2.resize(p.input_mask.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA) >= 0.5
    tip = ((p.tip_xy[0] + 0.5) / ux - 0.5, (p.tip_xy[1] + 0.5) / uy - 0.5)
    timings = dict(p.timings)
    timings["total"] = time.perf_counter() - t0
    return dataclasses.replace(p, transform=transform, input_shape=(h, w), scale=p.scale * ux,
                               input_ridge_period_px=p.input_ridge_period_px / ux,
                               input_mask=input_mask, tip_xy=tip, timings=timings)


def preprocess(image: np.ndarray, config: PreprocessConfig | None = None,
               _enlarged: bool = False) -> Preprocessed:
    """Segment, enhance, scale to a 10 px mean ridge period and rotate the finger upright.

    Parameters
    ----------
    image : float32 (H, W) grey in [0, 1] (``finger3d.io.load_image``); other dtypes are
        converted by ``finger3d.io.as_float_image``.
    config : ``PreprocessConfig`` (defaults if None).

    Raises
    ------
    NoFingerError : blank or uniform image, no finger-sized region, or no ridge pattern in the
        central disk.
    ConfigError : a config value out of range.
    """
    from .io import as_float_image

    cfg = config or PreprocessConfig()
    _check_config(cfg)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    img = np.asarray(image)
    if not (img.dtype == np.float32 and img.ndim == 2 and img.size
            and 0.0 <= float(img.min()) and float(img.max()) <= 1.0):
        img = as_float_image(image)                      # converts, or raises on NaN / shape
    h, w = img.shape
    lo, hi = np.percentile(img[::4, ::4], [1, 99])
    if hi - lo < cfg.min_contrast:
        raise NoFingerError(f"the image is uniform (grey levels {lo:.3f}..{hi:.3f}); "
                            "no finger to segment")

    # 1. segmentation (and, below, the axis) on a copy at most analysis_max_side_px long
    f = min(1.0, float(cfg.analysis_max_side_px) / max(h, w))
    if f < 1.0:
        small = cv2.resize(img, (max(int(round(w * f)), 1), max(int(round(h * f)), 1)),
                           interpolation=cv2.INTER_AREA)
        fx, fy = small.shape[1] / w, small.shape[0] / h
        small_cfg = dataclasses.replace(
            cfg,
            smoothing_sigma_px=None if cfg.smoothing_sigma_px is None else cfg.smoothing_sigma_px * f,
            border_smoothing_px=None if cfg.border_smoothing_px is None
            else int(round(cfg.border_smoothing_px * f)),
            min_ridge_period_px=max(cfg.min_ridge_period_px * f, 2.0),
            max_ridge_period_px=max(cfg.max_ridge_period_px * f, 4.0))
        if small_cfg.smoothing_sigma_px is None:   # once: segmentation and the yaw's grey
            small_cfg = dataclasses.replace(small_cfg,
                                            smoothing_sigma_px=segmentation_blur_sigma(small, small_cfg))
        grey_small = _segmentation_grey(small, small_cfg)        # segmentation and axis
        mask_small, thr = segment_finger(small, small_cfg, grey_small)
        # back to full resolution: bilinear on the 0/1 mask, then the 0.5 level (smooth border)
        sx = np.array([[1.0 / fx, 0, 0.5 / fx - 0.5], [0, 1.0 / fy, 0.5 / fy - 0.5]])
        mask = cv2.warpAffine(mask_small.astype(np.float32), sx, (w, h), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE) >= 0.5
    else:
        small_cfg, mask_small, fx, fy = cfg, None, 1.0, 1.0
        if cfg.smoothing_sigma_px is None:
            cfg = dataclasses.replace(cfg, smoothing_sigma_px=segmentation_blur_sigma(img, cfg))
            small_cfg = cfg
        grey_full = _segmentation_grey(img, cfg)
        mask, thr = segment_finger(img, cfg, grey_full)
    check_finger_region(mask, thr, cfg)
    t1 = time.perf_counter()
    timings["segment"] = t1 - t0

    # 2. enhancement
    # CLAHE on the finger's bounding box (tiles relative to the finger, not to the photo)
    rows, cols = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    by0, by1, bx0, bx1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    u8 = np.clip(img[by0:by1, bx0:bx1] * 255.0 + 0.5, 0, 255).astype(np.uint8)
    tiles = int(cfg.clahe_tile_size)
    clahe = cv2.createCLAHE(clipLimit=float(cfg.clahe_clip_limit), tileGridSize=(tiles, tiles))
    enhanced = np.zeros_like(img)
    enhanced[by0:by1, bx0:bx1] = clahe.apply(u8).astype(np.float32) / 255.0
    t2 = time.perf_counter()
    timings["enhance"] = t2 - t1

    # 3. yaw and tip
    if mask_small is not None and mask_small.any():
        axis_small = finger_axis(mask_small, small_cfg, grey_small)
        axis = _scaled_axis(axis_small, fx, fy)
    else:
        grey = grey_full if mask_small is None else _segmentation_grey(img, cfg)
        axis_small, axis = None, finger_axis(mask, cfg, grey)
    t3 = time.perf_counter()
    timings["yaw"] = t3 - t2

    # 4. scale from the mean period in the central disk of the distal phalanx
    if axis_small is not None:
        scx, scy, sr = central_disk(mask_small, axis_small, small_cfg)
        cx, cy, radius = (scx + 0.5) / fx - 0.5, (scy + 0.5) / fy - 0.5, sr / np.sqrt(fx * fy)
        if not mask[int(round(cy)), int(round(cx))]:
            cx, cy, radius = central_disk(mask, axis, cfg)
    else:
        cx, cy, radius = central_disk(mask, axis, cfg)
    expected = axis.width_px / FINGER_WIDTH_PERIODS
    if np.isfinite(expected) and expected < SMALL_PERIOD_PX and not _enlarged:
        return _preprocess_enlarged(img, cfg, ENLARGED_PERIOD_PX / expected, t0)
    period = _disk_period(enhanced, mask, (cx, cy, radius), cfg)
    if not np.isfinite(period):   # no clear period in the disk: the whole finger's coarse one
        period = coarse_ridge_period(enhanced, mask, cfg.min_ridge_period_px,
                                     cfg.max_ridge_period_px)[0]
    if not np.isfinite(period) and cfg.input_ppi is None and cfg.fixed_scale is None:
        raise NoFingerError("no ridge pattern found (no ridge period could be measured on the "
                            "finger, and no input_ppi or fixed_scale gives the scale)")
    scale, scale_source = scale_for(cfg, period)
    t4 = time.perf_counter()
    timings["period"] = t4 - t3

    # 5. one affine: scale + rotation about the centroid, then the crop with a margin
    m = _rotation_about(axis.centre, -axis.yaw_deg, scale)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pts = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.float64)
    tp = pts @ m[:, :2].T + m[:, 2]
    x0, y0 = tp.min(axis=0) - cfg.margin_px
    x1, y1 = tp.max(axis=0) + cfg.margin_px
    m[:, 2] -= (np.floor(x0), np.floor(y0))
    out_w = int(np.ceil(x1) - np.floor(x0)) + 1
    out_h = int(np.ceil(y1) - np.floor(y0)) + 1
    # only the part of the input that lands in the output frame is filtered and warped
    sigma = 0.45 * np.sqrt(1.0 / scale ** 2 - 1.0) if scale < 1.0 else 0.0  # anti-alias
    inv = cv2.invertAffineTransform(m)
    corners = np.array([[0, 0, 1], [out_w, 0, 1], [0, out_h, 1], [out_w, out_h, 1]], float)
    cin = corners @ inv.T
    pad = int(np.ceil(3 * sigma)) + 2
    cx0 = int(np.clip(np.floor(cin[:, 0].min()) - pad, 0, w - 1))
    cy0 = int(np.clip(np.floor(cin[:, 1].min()) - pad, 0, h - 1))
    cx1 = int(np.clip(np.ceil(cin[:, 0].max()) + pad + 1, cx0 + 1, w))
    cy1 = int(np.clip(np.ceil(cin[:, 1].max()) + pad + 1, cy0 + 1, h))
    src_grey = img[cy0:cy1, cx0:cx1]
    src_enh = np.where(mask[cy0:cy1, cx0:cx1], enhanced[cy0:cy1, cx0:cx1], 0.0).astype(np.float32)
    # grey and enhanced blurred, then the three warped one by one: as fast single-channel
    # images (merged into one 3-channel image they took twice as long, for the same values to
    # 6e-8; OpenCV's 2-channel bilinear warp is coarser, up to 0.008 off)
    planes = [np.ascontiguousarray(src_grey, np.float32), src_enh]
    if sigma > 0:
        planes = [cv2.GaussianBlur(p, (0, 0), sigma) for p in planes]
    planes.append(mask[cy0:cy1, cx0:cx1].astype(np.float32))
    mc = m.copy()
    mc[:, 2] += m[:, :2] @ np.array([cx0, cy0], float)
    size = (out_w, out_h)
    grey_p, enh_p, mask_p = (cv2.warpAffine(p, mc, size, flags=cv2.INTER_LINEAR,
                                            borderMode=cv2.BORDER_CONSTANT) for p in planes)
    mask_p = mask_p >= 0.5
    enh_p = np.where(mask_p, np.clip(enh_p, 0.0, 1.0), 0.0).astype(np.float32)
    grey_p = np.clip(grey_p, 0.0, 1.0).astype(np.float32)
    centre_p = m @ np.array([cx, cy, 1.0])
    t5 = time.perf_counter()
    timings["warp"] = t5 - t4
    timings["total"] = t5 - t0
    return Preprocessed(
        image=enh_p, mask=mask_p, grey=grey_p, transform=m, input_shape=(h, w), scale=scale,
        yaw_deg=float(axis.yaw_deg), input_ridge_period_px=float(period), input_mask=mask,
        disk_centre_xy=(float(centre_p[0]), float(centre_p[1])),
        disk_radius_px=float(radius * scale), tip_xy=axis.tip_xy,
        tip_evidence=axis.evidence, scale_source=scale_source, timings=timings,
        quality=_finger_quality(enh_p, mask_p, period * scale))


def _finger_quality(image: np.ndarray, mask: np.ndarray, period_px: float):
    """The ridge quality (``quality.assess_ridges``) of the preprocessed finger; raises
    NoFingerError when it holds no finger (weak ridges are not refused: they are reported)."""
    from .quality import assess_ridges

    q = assess_ridges(image, mask, period_px)
    if not q.finger:
        raise NoFingerError(f"no fingerprint ridge pattern found: {q.reason}")
    return q


def scale_for(cfg: PreprocessConfig, input_ridge_period_px: float) -> tuple[float, str]:
    """(preprocessed px per input px, where it came from): ``"ppi"`` from ``cfg.input_ppi``
    (0.05 mm per preprocessed px exactly), ``"fixed scale"`` from ``cfg.fixed_scale``, else
    ``"ridge period"``: the period rule, ``target_ridge_period_px / input_ridge_period_px``."""
    if cfg.input_ppi is not None:
        return scale_from_ppi(cfg.input_ppi), "ppi"
    if cfg.fixed_scale is not None:
        return float(cfg.fixed_scale), "fixed scale"
    return float(cfg.target_ridge_period_px / input_ridge_period_px), "ridge period"


def _scaled_axis(axis: FingerAxis, fx: float, fy: float) -> FingerAxis:
    """An axis found on a copy resized by (fx, fy), in full-resolution input px (pixel centres
    map as x_full = (x_small + 0.5) / fx - 0.5)."""
    def up(p):
        return np.array([(p[0] + 0.5) / fx - 0.5, (p[1] + 0.5) / fy - 0.5])

    d = np.array([axis.direction[0] / fx, axis.direction[1] / fy])
    d /= np.linalg.norm(d)
    tip = up(axis.tip_xy)
    return FingerAxis(up(axis.centre), d, _yaw_from_direction(d) if axis.evidence != "yaw override"
                      else axis.yaw_deg, (float(tip[0]), float(tip[1])), axis.evidence,
                      axis.length_px / np.sqrt(fx * fy), axis.width_px / np.sqrt(fx * fy))


def central_disk(mask: np.ndarray, axis: FingerAxis,
                 cfg: PreprocessConfig) -> tuple[float, float, float]:
    """The period disk (cx, cy, radius), input px.

    The paper takes the disk at the geometric centre of the finger region, covering about 20%
    of it. A photo often shows more than the distal phalanx (the joint crease and beyond), which
    would move that centre off the pad; so the region is the part of the mask within
    ``cfg.distal_length_widths`` finger widths of the tip (the whole mask when
    ``distal_length_widths`` is 0 or the finger is shorter). The disk is centred at that
    region's centroid (moved onto the nearest finger pixel if outside) and covers
    ``cfg.central_disk_fraction`` of its area.
    """
    ys, xs = np.nonzero(mask)
    region = np.ones(xs.size, bool)
    if cfg.distal_length_widths > 0 and np.isfinite(axis.width_px):
        d = axis.direction
        s = (xs - axis.tip_xy[0]) * d[0] + (ys - axis.tip_xy[1]) * d[1]   # <= 0, 0 at the tip
        region = s >= -cfg.distal_length_widths * axis.width_px
        if region.sum() < 0.05 * xs.size:
            region[:] = True
    cx, cy = float(xs[region].mean()), float(ys[region].mean())
    radius = float(np.sqrt(cfg.central_disk_fraction * region.sum() / np.pi))
    if not mask[int(round(cy)), int(round(cx))]:
        k = int(np.argmin((xs - cx) ** 2 + (ys - cy) ** 2))
        cx, cy = float(xs[k]), float(ys[k])
    return cx, cy, radius


def _disk_period(enhanced: np.ndarray, mask: np.ndarray, disk: tuple[float, float, float],
                 cfg: PreprocessConfig) -> float:
    """Mean ridge period (input px) in the central disk (NaN where none is found); whether the
    finger has ridges at all is ``quality.assess_ridges``'s call, on the preprocessed frame."""
    cx, cy, r = disk
    h, w = mask.shape
    pad = int(np.ceil(r + 2 * cfg.max_ridge_period_px))
    y0, y1 = max(int(cy) - pad, 0), min(int(cy) + pad + 1, h)
    x0, x1 = max(int(cx) - pad, 0), min(int(cx) + pad + 1, w)
    sub, msub = enhanced[y0:y1, x0:x1], mask[y0:y1, x0:x1]
    # long ridges: analyse a copy shrunk (area average) to a period of ~analysis_period_px: it
    # filters out skin texture finer than the ridges (pores, wrinkles) and saves time
    p0, _ = coarse_ridge_period(sub, msub, cfg.min_ridge_period_px, cfg.max_ridge_period_px)
    f = cfg.analysis_period_px / p0 if np.isfinite(p0) and p0 > cfg.analysis_period_px else 1.0
    if f < 1.0:
        sub = cv2.resize(sub, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
        fx, fy = sub.shape[1] / msub.shape[1], sub.shape[0] / msub.shape[0]
        msub = cv2.resize(msub.astype(np.uint8), (sub.shape[1], sub.shape[0]),
                          interpolation=cv2.INTER_NEAREST).astype(bool)
    else:
        fx = fy = 1.0
    dcx, dcy, dr = (cx - x0 + 0.5) * fx - 0.5, (cy - y0 + 0.5) * fy - 0.5, r * np.sqrt(fx * fy)
    lo, hi = max(cfg.min_ridge_period_px * fx, 2.0), cfg.max_ridge_period_px * fx
    hint = p0 * fx if np.isfinite(p0) else None
    spectral = mean_ridge_period(sub, msub, method="fourier", region=(dcx, dcy, dr),
                                 min_period_px=lo, max_period_px=hi, period_hint_px=hint)
    if cfg.period_method == "fourier":
        period = spectral
    elif cfg.period_method == "autocorrelation":
        period = autocorrelation_period(sub, msub, region=(dcx, dcy, dr), min_period_px=lo,
                                        max_period_px=min(hi, 30.0))
    else:
        period = mean_ridge_period(sub, msub, method="xsignature", region=(dcx, dcy, dr),
                                   min_period_px=lo, max_period_px=hi, period_hint_px=hint)
    # the spatial estimators read a period on any texture (pores, noise on smooth skin): where
    # they disagree with the spectral one by more than cfg.period_agreement, the latter is kept
    if np.isfinite(spectral) and not (np.isfinite(period) and
                                      abs(np.log(period / spectral)) <= np.log(cfg.period_agreement)):
        period = spectral
    return period / np.sqrt(fx * fy)
