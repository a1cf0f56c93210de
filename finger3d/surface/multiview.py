"""Shape from the silhouettes of several registered views (paper Algorithm 1 on real rigs).

Real rigs (ds1: three cameras about 45 deg apart about the finger axis) do not give row-aligned
photos: the finger lies anywhere, at any small angle, in each photo. This module

1. **registers** each view (:func:`register_view`, :func:`align_axes`): segments the finger,
   finds its axis and resamples the photo into a *common frame* with the rig's scale: upright
   (fingertip at the top), ``pixel_mm`` mm per px (0.05 mm, the preprocessed frame's), the
   fingertip at row ``TIP_ROW`` and the finger axis on column ``axis_col``. Rows are then the
   same cross-sections in every view: under orthographic cameras that rotate about the finger
   axis the axial coordinate of every skin point, the fingertip's included, is the same in all
   views. The axis of each view is the least-squares line of its silhouette mid-points over
   the rows that every view sees whole (the same operator in every view, see below).
2. **estimates the rig geometry** (:func:`estimate_angles`): each view k at angle phi_k about the
   axis (front = 0) sees a cross-section centred at (c_x, c_z) (front camera frame: X across,
   Z away from the front camera) at m_k = cos(phi_k) c_x + sin(phi_k) c_z. After the common
   line fit the centre vectors (m_0, m_1, m_2) of every row of every capture lie in the plane
   spanned by (1, cos phi_1, cos phi_2) and (0, sin phi_1, sin phi_2); its normal is
   proportional to (sin(phi_2 - phi_1), -sin phi_2, sin phi_1), which gives the two angles.
   Silhouettes cannot tell a rig from its mirror image (phi -> -phi with Z -> -Z); the sign is
   fixed by anatomy: towards the fingertip the cross-sections' centres move away from the
   front camera (the pad curves up to the tip, the nail side stays flat).
3. **fits a per-row ellipse** (:func:`fit_ellipses`: a = front half-width, b and c_z averaged over
   the side views as in the paper, for any angles) and renders each view's visible surface
   (:func:`shape_from_views`), smoothed by MLS (:func:`finger3d.surface.smooth.mls_smooth`), which
   also gives the analytic gradient.
4. sends a view's label to any frame of that view's photo (:func:`label_in_frame`: the input
   photo, or a pipeline's preprocessed frame through ``rec.transform``).

Frames and units: the common frame is (row, col) px of ``pixel_mm`` mm; t (mm) = (col -
axis_col) * pixel_mm across the axis, + to the right in the upright picture; rows grow from the
tip towards the base. Depth: mm, + away from that view's camera, 0 at that view's nearest
labelled point, NaN outside; gradient (d depth/dx, d depth/dy) in mm per px of the frame the map
lives in. Everything is vectorised (no loops over pixels; loops only over views).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from ..units import MM_PER_INCH, PIXEL_MM
from .silhouette import ellipse_view_depth, row_extent, smooth_rows
from .smooth import mls_smooth

__all__ = ["ViewRegistration", "MultiviewShape", "RowProfiles", "AngleFit", "register_view",
           "align_axes", "row_profiles", "estimate_angles", "fit_ellipses", "shape_from_views",
           "label_in_frame", "common_to_frame", "cross_view_residual", "pair_consistency", "plane_removed_rms"]

TIP_ROW = 20                 # common-frame row of the fingertip
FRAME_MM = (30.0, 26.0)      # common frame (length along the axis, width across), mm


# --------------------------------------------------------------------------------------------
# registration
# --------------------------------------------------------------------------------------------
@dataclass
class ViewRegistration:
    """One photo resampled into the common frame.

    to_common: (2, 3) affine, input px (x, y, 1) -> common px (cv2 convention).
    input_shape: (rows, cols) of the photo. pixel_mm: mm per common px.
    mask: (H, W) bool, the finger's silhouette in the common frame.
    inside: (H, W) bool, the common-frame pixels the photo covers (the silhouette is cut where
        the finger leaves the photo). image: (H, W) float32 grey [0, 1] in the common frame.
    yaw_deg: tip direction in the photo, deg CCW on screen from up (after :func:`align_axes`).
    axis_col: common-frame column of the finger axis.
    """

    to_common: np.ndarray
    input_shape: tuple[int, int]
    pixel_mm: float
    mask: np.ndarray
    inside: np.ndarray
    image: np.ndarray
    yaw_deg: float
    axis_col: float
    name: str = ""
    # the photo at the common scale (unrotated), its silhouette and the small -> common affine,
    # kept so that the registration can be refined without segmenting again
    small: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        return self.mask.shape  # type: ignore[return-value]


def _affine(angle_deg: float, scale: float, src_pt: np.ndarray, dst_pt: np.ndarray) -> np.ndarray:
    """2x3: rotate by ``angle_deg`` CCW on screen and scale about ``src_pt``, moved to ``dst_pt``."""
    m = cv2.getRotationMatrix2D((float(src_pt[0]), float(src_pt[1])), float(angle_deg), float(scale))
    m[:, 2] += np.asarray(dst_pt, np.float64) - np.asarray(src_pt, np.float64)
    return m


def _compose(outer: np.ndarray, inner: np.ndarray) -> np.ndarray:
    """2x3 affine ``outer o inner``."""
    a = np.vstack([outer, [0.0, 0.0, 1.0]]) @ np.vstack([inner, [0.0, 0.0, 1.0]])
    return a[:2]


def _warp(img: np.ndarray, m: np.ndarray, shape: tuple[int, int], nearest: bool = False,
          border: float = 0.0) -> np.ndarray:
    return cv2.warpAffine(np.ascontiguousarray(img, np.float32), m, (int(shape[1]), int(shape[0])),
                          flags=cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=border)


def register_view(image: np.ndarray, input_ppi: float, tip_direction: str = "auto",
                  pixel_mm: float = PIXEL_MM, frame_mm: tuple[float, float] = FRAME_MM,
                  name: str = "") -> ViewRegistration:
    """Segment ``image`` (grey, any dtype; input px), find its axis and tip, and resample it
    into the common frame (fingertip at row ``TIP_ROW``, axis vertical on the middle column).

    input_ppi: px per inch on the finger in this photo (the rig's ``ppi_for``).
    tip_direction: "auto" or where the tip points in the photo ("left", "up"...).
    """
    import dataclasses

    from ..config import PreprocessConfig
    from ..io import load_image
    from ..preprocess import (_segmentation_grey, check_finger_region, finger_axis, segment_finger,
                              segmentation_blur_sigma)

    img = np.asarray(load_image(image)[0], np.float32)      # grey float32 [0, 1]
    f = (MM_PER_INCH / float(input_ppi)) / float(pixel_mm)      # common px per input px
    h, w = img.shape
    small = cv2.resize(img, (max(int(round(w * f)), 1), max(int(round(h * f)), 1)),
                       interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)
    fx, fy = small.shape[1] / w, small.shape[0] / h
    to_small = np.array([[fx, 0.0, 0.5 * fx - 0.5], [0.0, fy, 0.5 * fy - 0.5]])
    cfg = PreprocessConfig(tip_direction=tip_direction)          # type: ignore[arg-type]
    cfg = dataclasses.replace(cfg, smoothing_sigma_px=segmentation_blur_sigma(small, cfg))
    grey = _segmentation_grey(small, cfg)
    mask_s, threshold = segment_finger(small, cfg, grey)
    check_finger_region(mask_s, threshold, cfg)
    axis = finger_axis(mask_s, cfg, grey)
    rows, cols = int(round(frame_mm[0] / pixel_mm)), int(round(frame_mm[1] / pixel_mm))
    axis_col = 0.5 * (cols - 1)
    # rotate the tip direction to "up" (yaw is CCW from up: rotate by -yaw), tip to (axis_col, TIP_ROW)
    m_small = _affine(-axis.yaw_deg, 1.0, np.array(axis.tip_xy), np.array([axis_col, TIP_ROW]))
    return _resample_view(small, mask_s, _compose(m_small, to_small), m_small, (rows, cols),
                          (h, w), pixel_mm, axis.yaw_deg, axis_col, name)


def _resample_view(small: np.ndarray, mask_s: np.ndarray, to_common: np.ndarray,
                   small_to_common: np.ndarray, shape: tuple[int, int], input_shape: tuple[int, int],
                   pixel_mm: float, yaw_deg: float, axis_col: float, name: str) -> ViewRegistration:
    mask = _warp(mask_s.astype(np.float32), small_to_common, shape) >= 0.5
    inside = _warp(np.ones(small.shape, np.float32), small_to_common, shape) >= 0.999
    inside = cv2.erode(inside.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    grey = _warp(small, small_to_common, shape)
    return ViewRegistration(to_common, tuple(input_shape), float(pixel_mm), mask, inside, grey,
                            float(yaw_deg), float(axis_col), name, (small, mask_s, small_to_common))


def _moved(reg: ViewRegistration, extra: np.ndarray, yaw_change_deg: float) -> ViewRegistration:
    """``reg`` with ``extra`` (2x3, common -> common) applied after its transform."""
    small, mask_s, s2c = reg.small  # type: ignore[misc]
    s2c = _compose(extra, s2c)
    return _resample_view(small, mask_s, _compose(extra, reg.to_common), s2c, reg.shape,
                          reg.input_shape, reg.pixel_mm, reg.yaw_deg + yaw_change_deg, reg.axis_col,
                          reg.name)


# --------------------------------------------------------------------------------------------
# per-row profiles
# --------------------------------------------------------------------------------------------
@dataclass
class RowProfiles:
    """Silhouette half-width and centre per common-frame row and view.

    half: (V, H) mm; centre: (V, H) mm across the axis (t, + right); valid: (H,) rows that every
    view sees whole (not cut by its photo's border, at least ``min_width_mm`` wide).
    """

    half: np.ndarray
    centre: np.ndarray
    valid: np.ndarray


def row_profiles(regs: Sequence[ViewRegistration], min_width_mm: float = 3.0,
                 smooth_rows_px: float = 6.0) -> RowProfiles:
    """Half-widths and centres (mm, t relative to each view's axis column) of every row."""
    halves, centres, ok = [], [], None
    for r in regs:
        width, centre = row_extent(r.mask, r.pixel_mm)
        # a row is cut if the silhouette touches the border of the photo's footprint
        edge = cv2.dilate(r.mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~r.inside
        whole = ~edge.any(1) & np.isfinite(width) & (width >= min_width_mm)
        width, centre = smooth_rows(width, smooth_rows_px), smooth_rows(centre, smooth_rows_px)
        halves.append(0.5 * width)
        centres.append(centre - r.axis_col * r.pixel_mm)
        ok = whole if ok is None else ok & whole
    # keep the run of valid rows that starts nearest the tip (one finger, one piece)
    valid = _first_run(ok)
    return RowProfiles(np.array(halves), np.array(centres), valid)


def _first_run(ok: np.ndarray) -> np.ndarray:
    """The longest contiguous run of True in ``ok``."""
    ok = np.asarray(ok, bool)
    if not ok.any():
        return ok
    d = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    k = int(np.argmax(ends - starts))
    out = np.zeros_like(ok)
    out[starts[k]:ends[k]] = True
    return out


def align_axes(regs: Sequence[ViewRegistration], iterations: int = 2,
               min_width_mm: float = 3.0) -> list[ViewRegistration]:
    """Re-register every view so that its axis is the least-squares line of its silhouette
    mid-points over the rows that all views see whole (same rows and weights in every view),
    then re-place the tip on ``TIP_ROW``."""
    regs = list(regs)
    for _ in range(iterations):
        prof = row_profiles(regs, min_width_mm, smooth_rows_px=0.0)
        rows = np.flatnonzero(prof.valid)
        if rows.size < 10:
            break
        new = []
        for k, r in enumerate(regs):
            c = prof.centre[k, rows] / r.pixel_mm                      # px from axis_col
            slope, icpt = np.polyfit(rows.astype(np.float64), c, 1)   # col = axis + icpt + slope*row
            ang = float(np.degrees(np.arctan(slope)))
            # a line leaning by +slope (bottom to the right) is turned upright by rotating CW on
            # screen, i.e. by -ang CCW... about its point at the tip row
            pivot = np.array([r.axis_col + icpt + slope * TIP_ROW, TIP_ROW], np.float64)
            extra = _affine(-ang, 1.0, pivot, np.array([r.axis_col, TIP_ROW], np.float64))
            r2 = _moved(r, extra, -ang)
            new.append(_retip(r2))
        regs = new
    return regs


def _retip(reg: ViewRegistration) -> ViewRegistration:
    """Shift ``reg`` along the axis so that its silhouette's first row is ``TIP_ROW``."""
    rows = np.flatnonzero(reg.mask.any(1))
    if rows.size == 0:
        return reg
    dy = float(TIP_ROW - rows[0])
    if abs(dy) < 0.5:
        return reg
    return _moved(reg, np.array([[1.0, 0.0, 0.0], [0.0, 1.0, dy]]), 0.0)


def register_views(images: Sequence[np.ndarray], input_ppi: Sequence[float],
                   tip_directions: Sequence[str] | None = None, pixel_mm: float = PIXEL_MM,
                   names: Sequence[str] | None = None) -> list[ViewRegistration]:
    """:func:`register_view` for every view, then :func:`align_axes`."""
    tips = tip_directions or ["auto"] * len(images)
    names = names or [str(k) for k in range(len(images))]
    regs = [register_view(im, p, t, pixel_mm, name=n) for im, p, t, n in zip(images, input_ppi, tips, names)]
    return align_axes(regs)


# --------------------------------------------------------------------------------------------
# geometry: the cameras' angles about the axis
# --------------------------------------------------------------------------------------------
@dataclass
class AngleFit:
    """Camera angles about the finger axis from the silhouette centres.

    angles_deg: (V,) per view, front (view 0) = 0, + = the camera on the +t side (it sees the
        finger's right side in the upright front picture). normal: the fitted plane normal.
    rms_mm: RMS distance of the centre vectors from the plane (mm). rows: rows used.
    singular_values: of the centred stack (the plane needs the two larger ones well apart
        from the third).
    """

    angles_deg: np.ndarray
    normal: np.ndarray
    rms_mm: float
    rows: int
    singular_values: np.ndarray


def _angles_from_normal(n: np.ndarray) -> tuple[float, float]:
    """(phi_1, phi_2) rad with n ~ (sin(phi_2 - phi_1), -sin phi_2, sin phi_1), |phi| < 90 deg,
    the solution with phi_1 > 0 (the mirror image has both signs flipped)."""
    from scipy.optimize import brentq

    n = np.asarray(n, np.float64) / np.linalg.norm(n)
    n0, n1, n2 = n
    lim = 1.0 / max(abs(n1), abs(n2), 1e-9)

    def f(lam: float) -> float:
        return -n1 * np.sqrt(max(1 - (lam * n2) ** 2, 0.0)) - n2 * np.sqrt(max(1 - (lam * n1) ** 2, 0.0)) - n0

    # any lambda solves it up to scale: find it on (0, lim]
    grid = np.linspace(1e-6, lim, 400)
    vals = np.array([f(x) for x in grid])
    sgn = np.flatnonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))
    if sgn.size:
        lam = brentq(f, grid[sgn[0]], grid[sgn[0] + 1])
    else:
        lam = grid[int(np.argmin(np.abs(vals)))]
    p1, p2 = np.arcsin(np.clip(lam * n2, -1, 1)), np.arcsin(np.clip(-lam * n1, -1, 1))
    if p1 < 0:
        p1, p2 = -p1, -p2
    return float(p1), float(p2)


def estimate_angles(centres: Sequence[np.ndarray]) -> AngleFit:
    """Camera angles of a three-view rig from the silhouette centres of many captures.

    centres: one (3, n) array per capture, the centre (mm, across the axis, each view's axis at
        0) of the rows all views see, views ordered front, side, side.

    The mirror ambiguity is resolved with the anatomy prior of the module docstring: the
    returned sign makes c_z grow towards the tip (first rows) on average over the captures.
    """
    stack = np.concatenate([np.asarray(c, np.float64) for c in centres], axis=1).T   # (N, 3)
    ok = np.isfinite(stack).all(1)
    x = stack[ok]
    _, sv, vt = np.linalg.svd(x, full_matrices=False)
    n = vt[-1]
    p1, p2 = _angles_from_normal(n)
    # mirror: c_z from the sides should be larger (further from the front camera) near the tip
    votes = []
    for c in centres:
        c = np.asarray(c, np.float64)
        cz = 0.5 * ((c[1] - np.cos(p1) * c[0]) / np.sin(p1) + (c[2] - np.cos(p2) * c[0]) / np.sin(p2))
        k = max(cz.size // 5, 1)
        if np.isfinite(cz).sum() > 2 * k:
            votes.append(np.nanmean(cz[:k]) - np.nanmean(cz[-k:]))
    if votes and np.median(votes) < 0:
        p1, p2 = -p1, -p2
    resid = x @ n
    return AngleFit(np.degrees(np.array([0.0, p1, p2])), n, float(np.sqrt(np.mean(resid ** 2))),
                    int(x.shape[0]), sv)


# --------------------------------------------------------------------------------------------
# per-row ellipses and the views' surfaces
# --------------------------------------------------------------------------------------------
def fit_ellipses(half: np.ndarray, centre: np.ndarray, angles_deg: Sequence[float],
                 sides: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-row ellipse (a, b, c_x, c_z), mm, in the front camera's frame (paper Algorithm 1 for
    any angles): a = front half-width, c_x = front centre; from each side view k
    b_k^2 = (h_k^2 - a^2 cos^2 phi_k) / sin^2 phi_k and c_z,k = (m_k - cos phi_k c_x) / sin phi_k,
    averaged over ``sides`` (default all views but the front).

    half, centre: (V, H) mm; view 0 is the front. Returns (H,) arrays, NaN where undefined.
    """
    phi = np.radians(np.asarray(angles_deg, np.float64))
    sides = list(range(1, half.shape[0])) if sides is None else list(sides)
    a = half[0]
    c_x = centre[0]
    bs, czs = [], []
    for k in sides:
        c, s = np.cos(phi[k]), np.sin(phi[k])
        with np.errstate(invalid="ignore"):
            bs.append(np.sqrt(np.maximum(half[k] ** 2 - (a * c) ** 2, 0.0)) / abs(s))
        czs.append((centre[k] - c * c_x) / s)
    b = np.mean(bs, axis=0)
    c_z = np.mean(czs, axis=0)
    b = np.where(b > 0.05 * a, b, np.nan)
    return a, b, c_x, c_z


@dataclass
class MultiviewShape:
    """Per-row ellipses and each view's labelled surface in the common frame.

    registrations: the views. angles_deg: (V,) camera angles used (front 0).
    a, b, c_x, c_z: (H,) mm per common row (NaN outside the labelled rows).
    depth: list of (H, W) float32 mm per view (+ away from that camera, 0 at its nearest
        labelled point, NaN outside). gradient: list of (2, H, W) float32 mm per common px.
    depth_axis_mm: list of (H, W) float32, the same surfaces before re-zeroing: depth from the
        plane through the axis perpendicular to that camera (mm), for cross-view checks.
    mask: list of (H, W) bool, labelled pixels per view. rows: (H,) bool labelled rows.
    """

    registrations: list[ViewRegistration]
    angles_deg: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c_x: np.ndarray
    c_z: np.ndarray
    depth: list[np.ndarray]
    gradient: list[np.ndarray]
    depth_axis_mm: list[np.ndarray]
    mask: list[np.ndarray]
    rows: np.ndarray
    profiles: RowProfiles = field(repr=False, default=None)  # type: ignore[assignment]


def _view_surface(reg: ViewRegistration, a, b, c_x, c_z, phi_deg: float, rows: np.ndarray,
                  margin_px: int, mls_k: int, mls_epsilon: float):
    w = reg.shape[1]
    t = (np.arange(w) - reg.axis_col) * reg.pixel_mm
    z = ellipse_view_depth(t, np.where(rows, a, np.nan), b, c_x, c_z, phi_deg, 0.0)
    mask = reg.mask & np.isfinite(z) & rows[:, None]
    if margin_px > 0:
        mask = cv2.erode(mask.astype(np.uint8), np.ones((2 * margin_px + 1,) * 2, np.uint8)) > 0
    z = np.where(mask, z, np.nan)
    if mls_k <= 0:          # no smoothing (fast: the geometry search)
        return (z - np.nanmin(z)).astype(np.float32), None, z.astype(np.float32), mask
    sm, grad = mls_smooth(z, mask, k=mls_k, epsilon=mls_epsilon)
    sm = np.where(mask, sm, np.nan).astype(np.float32)
    grad = np.where(mask[None], grad, np.nan).astype(np.float32)
    zero = sm - np.nanmin(sm) if mask.any() else sm
    return zero.astype(np.float32), grad, sm, mask


def shape_from_views(regs: Sequence[ViewRegistration], angles_deg: Sequence[float],
                     sides: Sequence[int] | None = None, smooth_rows_px: float = 6.0,
                     margin_px: int = 1, mls_k: int = 225, mls_epsilon: float = 5.0,
                     min_width_mm: float = 3.0, views: Sequence[int] | None = None) -> MultiviewShape:
    """Per-row ellipses from registered views and every view's visible surface, MLS-smoothed.

    angles_deg: camera angle of each view (front first, 0). sides: the side views the ellipse
    depth and centre come from (default all). margin_px: erosion of each view's mask (px).
    mls_k, mls_epsilon: :func:`mls_smooth` neighbourhood and weight scale (px); mls_k = 0
    skips the smoothing (no gradient). views: the views whose surface is rendered (default all;
    the others get None).
    """
    regs = list(regs)
    prof = row_profiles(regs, min_width_mm, smooth_rows_px)
    a, b, c_x, c_z = fit_ellipses(prof.half, prof.centre, angles_deg, sides)
    rows = prof.valid & np.isfinite(a) & np.isfinite(b) & np.isfinite(c_z)
    depth, grad, dax, masks = [], [], [], []
    for k, (reg, phi) in enumerate(zip(regs, angles_deg)):
        if views is not None and k not in views:
            depth.append(None), grad.append(None), dax.append(None), masks.append(None)
            continue
        d, g, sm, m = _view_surface(reg, a, b, c_x, c_z, float(phi), rows, margin_px, mls_k, mls_epsilon)
        depth.append(d)
        grad.append(g)
        dax.append(sm)
        masks.append(m)
    nan = np.full_like(a, np.nan)
    return MultiviewShape(regs, np.asarray(angles_deg, np.float64), np.where(rows, a, nan),
                          np.where(rows, b, nan), np.where(rows, c_x, nan), np.where(rows, c_z, nan),
                          depth, grad, dax, masks, rows, prof)


# --------------------------------------------------------------------------------------------
# labels in other frames
# --------------------------------------------------------------------------------------------
def common_to_frame(depth: np.ndarray, gradient: np.ndarray, mask: np.ndarray, to_common: np.ndarray,
                    input_to_dst: np.ndarray | None, dst_shape: tuple[int, int]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A common-frame label (depth mm, gradient (2, H, W) mm per common px, mask) resampled into
    another frame of the same photo, in one bilinear step.

    to_common: (2, 3) the photo's input px -> common px; input_to_dst: (2, 3) input px ->
    destination px (None: the input frame itself); dst_shape: (rows, cols).
    Returns (depth float32 mm, 0 at its minimum inside the returned mask; gradient float32
    (2, H, W) mm per destination px, chain rule g' = A^-T g; mask bool), NaN outside the mask.
    """
    i2d = np.eye(3)[:2] if input_to_dst is None else np.asarray(input_to_dst, np.float64)
    c2d = _compose(i2d, cv2.invertAffineTransform(np.asarray(to_common, np.float64)))
    h, w = int(dst_shape[0]), int(dst_shape[1])

    def fwd(m: np.ndarray) -> np.ndarray:      # cv2.warpAffine takes the forward map src -> dst
        return cv2.warpAffine(np.ascontiguousarray(m, np.float32), c2d, (w, h), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)

    mask_d = fwd(np.asarray(mask, np.float32)) >= 0.999
    depth_d = fwd(np.where(mask, depth, 0.0))
    g = np.asarray(gradient)
    gx, gy = fwd(np.where(mask, g[0], 0.0)), fwd(np.where(mask, g[1], 0.0))
    ait = np.linalg.inv(c2d[:, :2]).T          # depth(p_c), p_c = A^-1 p_d: grad_d = A^-T grad_c
    gxd = ait[0, 0] * gx + ait[0, 1] * gy
    gyd = ait[1, 0] * gx + ait[1, 1] * gy
    mask_d &= np.isfinite(depth_d) & np.isfinite(gxd) & np.isfinite(gyd)
    if mask_d.any():
        depth_d = depth_d - np.min(depth_d[mask_d])
    nan = np.float32(np.nan)
    return (np.where(mask_d, depth_d, nan).astype(np.float32),
            np.where(mask_d[None], np.stack([gxd, gyd]), nan).astype(np.float32), mask_d)


def label_in_frame(shape: MultiviewShape, view: int, input_to_dst: np.ndarray | None,
                   dst_shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """View ``view``'s label in another frame of its photo (:func:`common_to_frame`)."""
    return common_to_frame(shape.depth[view], shape.gradient[view], shape.mask[view],
                           shape.registrations[view].to_common, input_to_dst, dst_shape)


# --------------------------------------------------------------------------------------------
# consistency
# --------------------------------------------------------------------------------------------
def plane_removed_rms(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    """RMS of (a - b) over ``mask`` after the best least-squares plane in (col, row) is removed."""
    m = np.asarray(mask, bool) & np.isfinite(a) & np.isfinite(b)
    if m.sum() < 10:
        return float("nan")
    ys, xs = np.nonzero(m)
    d = (a - b)[m].astype(np.float64)
    x = np.stack([np.ones_like(xs, dtype=np.float64), xs, ys], 1)
    coef, *_ = np.linalg.lstsq(x, d, rcond=None)
    return float(np.sqrt(np.mean((d - x @ coef) ** 2)))


def cross_view_residual(shape: MultiviewShape, j: int, k: int) -> tuple[float, int]:
    """Where views ``j`` and ``k`` both label the same skin: RMS (mm) of view k's depth minus view
    j's surface rotated into view k's camera. Checks the resampling, smoothing and rendering
    chain (the ellipses are shared, so a right chain gives ~0). Returns (rms mm, points)."""
    rj, rk = shape.registrations[j], shape.registrations[k]
    m = shape.mask[j]
    ys, xs = np.nonzero(m)
    t = (xs - rj.axis_col) * rj.pixel_mm
    z = shape.depth_axis_mm[j][ys, xs]
    d = np.radians(shape.angles_deg[k] - shape.angles_deg[j])
    # camera j coords (t, z) -> front coords -> camera k: rotation by the angle difference
    tk = np.cos(d) * t + np.sin(d) * z
    zk = -np.sin(d) * t + np.cos(d) * z
    col = tk / rk.pixel_mm + rk.axis_col
    ci = np.rint(col).astype(np.int64)
    inb = (ci >= 0) & (ci < rk.shape[1])
    ys, ci, zk = ys[inb], ci[inb], zk[inb]
    ok = shape.mask[k][ys, ci]
    zk_here = shape.depth_axis_mm[k][ys[ok], ci[ok]]
    # only the points that face camera k: its visible surface is the nearest one
    diff = zk[ok] - zk_here
    near = np.abs(diff) < 1.0
    if near.sum() < 10:
        return float("nan"), 0
    return float(np.sqrt(np.mean(diff[near] ** 2))), int(near.sum())


def pair_consistency(regs: Sequence[ViewRegistration], angles_deg: Sequence[float],
                     view: int = 0, **kw) -> tuple[float, float, int]:
    """Shape from the front and one side (views 0+1) against the front and the other side
    (views 0+2), rendered in view ``view`` where both label it: (RMS mm, RMS mm with the best
    plane removed, pixels). The two side views are independent evidence of the depth."""
    s1 = shape_from_views(regs, angles_deg, sides=[1], **kw)
    s2 = shape_from_views(regs, angles_deg, sides=[2], **kw)
    m = s1.mask[view] & s2.mask[view]
    if m.sum() < 10:
        return float("nan"), float("nan"), 0
    d = s1.depth_axis_mm[view][m] - s2.depth_axis_mm[view][m]
    return (float(np.sqrt(np.mean(d ** 2))),
            plane_removed_rms(s1.depth_axis_mm[view], s2.depth_axis_mm[view], m), int(m.sum()))


# --------------------------------------------------------------------------------------------
# texture: the same skin seen by two views
# --------------------------------------------------------------------------------------------
def warp_view_into(shape: MultiviewShape, src: int, dst: int, visible_mm: float = 0.3
                   ) -> tuple[np.ndarray, np.ndarray]:
    """View ``src``'s photo (common frame) resampled onto view ``dst``'s labelled pixels through
    the shape: each dst pixel's surface point (t, z) is rotated into camera ``src`` and looked
    up there, on the same row. Returns (image float32 (H, W), overlap bool: the point is on
    src's visible surface within ``visible_mm``). A right shape makes the two pictures of the
    overlap show the same ridges in the same place."""
    rd, rs = shape.registrations[dst], shape.registrations[src]
    m = shape.mask[dst]
    h, w = m.shape
    cols = (np.arange(w, dtype=np.float64) - rd.axis_col) * rd.pixel_mm
    t = np.broadcast_to(cols[None, :], (h, w))
    z = np.where(m, shape.depth_axis_mm[dst], np.nan)
    d = np.radians(shape.angles_deg[src] - shape.angles_deg[dst])
    ts = np.cos(d) * t + np.sin(d) * z
    zs = -np.sin(d) * t + np.cos(d) * z
    map_x = (ts / rs.pixel_mm + rs.axis_col).astype(np.float32)
    map_y = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)).astype(np.float32)
    map_x = np.where(m, map_x, -1.0).astype(np.float32)
    img = cv2.remap(rs.image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    src_depth = shape.depth_axis_mm[src]
    if src_depth is None:
        raise ValueError(f"view {src}'s surface was not rendered")
    zs_there = cv2.remap(np.nan_to_num(src_depth, nan=1e3).astype(np.float32), map_x, map_y,
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=1e3)
    src_m = cv2.remap(shape.mask[src].astype(np.float32), map_x, map_y, cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0.999
    overlap = m & src_m & (np.abs(zs - zs_there) < visible_mm)
    return img.astype(np.float32), overlap


@dataclass
class TextureMatch:
    """Agreement of the ridges of view ``dst`` and of view ``src`` warped onto it.

    ncc: normalised cross-correlation of the two ridge bands over the overlap at the best
        global shift (about 0.05 for unrelated skin, up to ~0.5 for one skin seen twice).
    shift_px: (dx, dy) common px, the shift of the warped src picture that aligns it best
        (the registration's residual: dy along the axis).
    pixels: overlap size.
    """

    ncc: float
    shift_px: tuple[float, float]
    pixels: int


def texture_match(shape: MultiviewShape, src: int, dst: int, max_shift_px: int = 30,
                  min_pixels: int = 2000) -> TextureMatch:
    """Ridge-band (``band_pass``) cross-correlation of view ``dst`` and view ``src`` warped onto
    it (:func:`warp_view_into`), over their overlap, at the best global shift within
    ``max_shift_px`` (FFT, normalised by the overlap's energy)."""
    from ..evaluation.alignment import band_pass

    img, ov = warp_view_into(shape, src, dst)
    n = int(ov.sum())
    if n < min_pixels:
        return TextureMatch(float("nan"), (float("nan"), float("nan")), n)
    ys, xs = np.nonzero(ov)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    box = (slice(y0, y1), slice(x0, x1))
    m = ov[box]
    a = band_pass(shape.registrations[dst].image[box], m)
    b = band_pass(img[box], m)
    p = max_shift_px
    hh, ww = a.shape[0] + 2 * p, a.shape[1] + 2 * p
    fa = np.fft.rfft2(a, (hh, ww))
    fb = np.fft.rfft2(b, (hh, ww))
    cc = np.fft.irfft2(fa * np.conj(fb), (hh, ww))
    # cc[dy, dx] = sum a(y + dy, x + dx) b(y, x): b shifted by (dx, dy) onto a
    cc = np.roll(np.roll(cc, p, 0), p, 1)[: 2 * p + 1, : 2 * p + 1]
    norm = np.sqrt(float(np.sum(a * a)) * float(np.sum(b * b))) + 1e-9
    iy, ix = np.unravel_index(int(np.argmax(cc)), cc.shape)
    return TextureMatch(float(cc[iy, ix] / norm), (float(ix - p), float(iy - p)), n)


def texture_ncc(shape: MultiviewShape, src: int, dst: int, **kw) -> float:
    """:attr:`TextureMatch.ncc` of :func:`texture_match`."""
    return texture_match(shape, src, dst, **kw).ncc


@dataclass
class AngleSearch:
    """Camera angle of one side view from texture: the angle whose front + this-side shape maps
    the two photos' ridges onto each other best (mean :func:`texture_ncc` over captures)."""

    view: int
    angle_deg: float
    grid_deg: np.ndarray
    ncc: np.ndarray          # (angles,) mean over captures
    per_capture_deg: np.ndarray


def search_side_angle(captures: Sequence[Sequence[ViewRegistration]], view: int,
                      grid_deg: Sequence[float] = tuple(range(-70, -14, 5)) + tuple(range(15, 71, 5)),
                      refine_step_deg: float = 1.0) -> AngleSearch:
    """Angle of side ``view`` about the finger axis (deg, front = 0, + as in
    :class:`AngleFit`): for each candidate the per-row ellipses come from the front and this side
    only, and the candidate is scored by the texture agreement of the two photos through that
    shape (:func:`texture_ncc`, both directions). Coarse ``grid_deg`` then ``refine_step_deg``
    around the best (both signs are searched: texture settles the mirror that silhouettes
    cannot)."""

    def score(angle: float) -> np.ndarray:
        out = []
        for regs in captures:
            ang = [0.0] * len(regs)
            ang[view] = float(angle)
            sh = shape_from_views(regs, ang, sides=[view], mls_k=0, views=[0, view])
            out.append(np.nanmean([texture_ncc(sh, view, 0), texture_ncc(sh, 0, view)]))
        return np.array(out)

    grid = np.asarray(grid_deg, np.float64)
    per = np.array([score(a) for a in grid])               # (angles, captures)
    best = float(grid[int(np.nanargmax(np.nanmean(per, 1)))])
    fine = np.arange(best - 4.0, best + 4.0 + 1e-9, refine_step_deg)
    fine = fine[~np.isin(np.round(fine, 6), np.round(grid, 6))]
    per_f = np.array([score(a) for a in fine]) if fine.size else np.empty((0, per.shape[1]))
    allg = np.concatenate([grid, fine])
    allp = np.concatenate([per, per_f])
    order = np.argsort(allg)
    allg, allp = allg[order], allp[order]
    mean = np.nanmean(allp, 1)
    per_cap = allg[np.nanargmax(np.where(np.isfinite(allp), allp, -np.inf), 0)]
    return AngleSearch(view, float(allg[int(np.nanargmax(mean))]), allg, mean, per_cap)
