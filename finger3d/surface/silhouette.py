"""Finger shape from silhouettes (paper section 3.2.4, Algorithm 1) and the monocular ellipse prior.

Model: every image row is a cross-section of the finger, an axis-aligned ellipse in the world
frame with semi-axes ``a`` (horizontal, from the front view), ``b`` (depth) and centre
(``c_x``, ``c_z``). Views are orthographic and share rows and scale.

World / front-camera frame: X right (image columns, mm = col * pixel_mm), Z away from the front
camera (mm). The *right* camera (the one placed on the +X side, which sees the finger's +X side)
is the front camera rotated by ``alpha`` about the vertical axis through column ``x0``:
    x_R = x0 + cos(alpha) (X - x0) + sin(alpha) Z,     Z_R = -sin(alpha) (X - x0) + cos(alpha) Z,
the left camera the same with -alpha. Hence, per row, with d the silhouette width and m its
centre (mm):
    a = d_F / 2,   c_x = m_F,
    (d_S / 2)^2 = a^2 cos^2(alpha) + b^2 sin^2(alpha)    (paper eq.: d = sqrt((a^2 + b^2) / 2) at 45 deg)
    m_R - m_L = 2 sin(alpha) c_z,
    m_R + m_L = 2 x0 + 2 cos(alpha) (c_x - x0)          (gives the axis column x0, median over rows).
``b`` is the mean of the right and left estimates. The occlusion (vanishing) angle of the paper,
theta = arctan(b^2 / a^2), is reported per row. The visible surface in each view is the near
intersection of the view ray with the rotated ellipse (solved in closed form), which is exactly
the paper's stitching of z_up and z_down followed by the 45-degree rotation.

Depth maps follow the project convention: mm, + away from that view's camera, 0 at the view's
nearest point, NaN outside that view's mask.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..units import PIXEL_MM


@dataclass
class SilhouetteShape:
    """Per-row ellipse model and the depth of each view (Algorithm 1 output).

    a, b, c_x, c_z: (H,) mm, NaN for rows without a full set of silhouettes.
    theta_deg: (H,) occlusion angle arctan(b^2 / a^2), deg.
    axis_x_mm: rotation-axis position used (mm from column 0).
    depth_front, depth_right, depth_left: (H, W) float32 mm, NaN outside each view's mask.
    """

    a: np.ndarray
    b: np.ndarray
    c_x: np.ndarray
    c_z: np.ndarray
    theta_deg: np.ndarray
    axis_x_mm: float
    depth_front: np.ndarray
    depth_right: np.ndarray
    depth_left: np.ndarray


def row_extent(mask: np.ndarray, pixel_mm: float = PIXEL_MM) -> tuple[np.ndarray, np.ndarray]:
    """Per-row silhouette width and centre in mm (NaN for empty rows).

    The width runs from the left edge of the first to the right edge of the last mask pixel.
    """
    mask = np.asarray(mask, bool)
    w = mask.shape[1]
    has = mask.any(1)
    first = np.argmax(mask, axis=1).astype(np.float64)
    last = (w - 1 - np.argmax(mask[:, ::-1], axis=1)).astype(np.float64)
    width = np.where(has, (last - first + 1.0) * pixel_mm, np.nan)
    centre = np.where(has, 0.5 * (first + last) * pixel_mm, np.nan)
    return width, centre


def smooth_rows(values: np.ndarray, sigma_rows: float) -> np.ndarray:
    """NaN-aware Gaussian smoothing of a per-row profile (sigma in rows); NaN stays NaN."""
    if not sigma_rows or sigma_rows <= 0:
        return values
    import scipy.ndimage as ndi

    ok = np.isfinite(values)
    num = ndi.gaussian_filter1d(np.where(ok, values, 0.0), sigma_rows, mode="nearest")
    den = ndi.gaussian_filter1d(ok.astype(np.float64), sigma_rows, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ok & (den > 1e-6), num / den, np.nan)


def ellipse_view_depth(x_mm: np.ndarray, a: np.ndarray, b: np.ndarray, c_x: np.ndarray,
                       c_z: np.ndarray, alpha_deg: float, x0_mm: float) -> np.ndarray:
    """Depth Z_R (mm) of the visible (near) surface of each row's ellipse in a view rotated by
    ``alpha_deg`` about the vertical axis at ``x0_mm`` (see the module docstring).

    x_mm: (W,) or (H, W) image x of that view in mm; a, b, c_x, c_z: (H,) per row.
    Returns (H, W), NaN where the ray misses the ellipse.
    """
    al = np.radians(alpha_deg)
    ca, sa = np.cos(al), np.sin(al)
    a2 = (a ** 2)[:, None]
    b2 = (b ** 2)[:, None]
    xr = np.asarray(x_mm, np.float64) - x0_mm
    if xr.ndim == 1:
        xr = xr[None, :]
    cxp = (c_x - x0_mm)[:, None]
    cz = c_z[:, None]
    ex = ca * xr - cxp        # X - c_x = ex - sa * Z_R
    ez = sa * xr - cz         # Z - c_z = ez + ca * Z_R
    qa = sa ** 2 / a2 + ca ** 2 / b2
    qb = 2.0 * (-sa * ex / a2 + ca * ez / b2)
    qc = ex ** 2 / a2 + ez ** 2 / b2 - 1.0
    disc = qb ** 2 - 4.0 * qa * qc
    with np.errstate(invalid="ignore"):
        return np.where(disc >= 0, (-qb - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * qa), np.nan)


def _zero_at_min(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    d = np.where(mask & np.isfinite(depth), depth, np.nan)
    if np.isfinite(d).any():
        d = d - np.nanmin(d)
    return d.astype(np.float32)


def shape_from_silhouette(front_mask: np.ndarray, right_mask: np.ndarray, left_mask: np.ndarray,
                          pixel_mm: float = PIXEL_MM, side_angle_deg: float = 45.0,
                          axis_x_px: float | None = None, min_width_px: int = 5,
                          smooth_rows_px: float = 4.0) -> SilhouetteShape:
    """Paper Algorithm 1: per-row ellipses from front, right and left silhouettes, and each view's depth.

    front_mask, right_mask, left_mask: (H, W) bool, same rows (finger axis vertical) and scale;
        the right view is taken by the camera on the finger's +X side (it sees that side).
    pixel_mm: mm per pixel of the three views. side_angle_deg: angle between front and side views.
    axis_x_px: column of the common rotation axis; estimated from the centres when None.
    smooth_rows_px: Gaussian sigma (rows) applied to the per-row widths and centres, which
        removes the pixel jitter of the silhouette edges (it would show as spurious d depth / dy).
    """
    masks = [np.asarray(m, bool) for m in (front_mask, right_mask, left_mask)]
    if len({m.shape for m in masks}) != 1:
        raise ValueError("the three silhouettes must have the same shape")
    h, w = masks[0].shape
    (d_f, m_f), (d_r, m_r), (d_l, m_l) = (
        tuple(smooth_rows(x, smooth_rows_px) for x in row_extent(m, pixel_mm)) for m in masks)
    ok = np.isfinite(d_f) & np.isfinite(d_r) & np.isfinite(d_l) & (d_f >= min_width_px * pixel_mm)
    al = np.radians(side_angle_deg)
    ca, sa = np.cos(al), np.sin(al)
    a = np.where(ok, d_f / 2.0, np.nan)
    with np.errstate(invalid="ignore"):
        b_r = np.sqrt(np.maximum((d_r / 2.0) ** 2 - (a * ca) ** 2, 0.0)) / sa
        b_l = np.sqrt(np.maximum((d_l / 2.0) ** 2 - (a * ca) ** 2, 0.0)) / sa
    b = np.where(ok, 0.5 * (b_r + b_l), np.nan)
    b = np.where(b > 1e-3 * np.nanmax(a), b, np.nan) if np.isfinite(a).any() else b
    c_x = np.where(ok, m_f, np.nan)
    c_z = np.where(ok, (m_r - m_l) / (2.0 * sa), np.nan)
    if axis_x_px is None:
        x0_rows = (m_r + m_l - 2.0 * ca * m_f) / (2.0 * (1.0 - ca))
        x0 = float(np.nanmedian(np.where(ok, x0_rows, np.nan))) if ok.any() else 0.5 * w * pixel_mm
    else:
        x0 = float(axis_x_px) * pixel_mm
    # the centre shift found from the sides is measured relative to the axis, which cancels in
    # m_R - m_L; c_z is thus the depth of the centre relative to the axis
    x = np.arange(w) * pixel_mm
    z_f = ellipse_view_depth(x, a, b, c_x, c_z, 0.0, x0)
    z_r = ellipse_view_depth(x, a, b, c_x, c_z, side_angle_deg, x0)
    z_l = ellipse_view_depth(x, a, b, c_x, c_z, -side_angle_deg, x0)
    with np.errstate(invalid="ignore", divide="ignore"):
        theta = np.degrees(np.arctan(b ** 2 / a ** 2))
    return SilhouetteShape(a, b, c_x, c_z, theta, x0,
                           _zero_at_min(z_f, masks[0]), _zero_at_min(z_r, masks[1]),
                           _zero_at_min(z_l, masks[2]))


def ellipse_prior(mask: np.ndarray, depth_ratio: float = 0.8, pixel_mm: float = PIXEL_MM,
                  smooth_rows_px: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Monocular baseline: each row of the front silhouette is half an ellipse of depth/width
    ratio ``depth_ratio`` (b = depth_ratio * a), all centres at the same depth.

    The per-row width and centre are smoothed over rows (``smooth_rows_px``, Gaussian sigma).
    Returns (depth float32 (H, W) mm, 0 at the nearest point, NaN outside the mask;
    gradient float32 (2, H, W) mm per pixel: gx analytic, gy by finite differences of depth along
    columns, one-sided at the mask border).
    """
    mask = np.asarray(mask, bool)
    h, w = mask.shape
    width, centre = (smooth_rows(x, smooth_rows_px) for x in row_extent(mask, pixel_mm))
    a = width / 2.0
    b = depth_ratio * a
    x = (np.arange(w) * pixel_mm + 0.5 * pixel_mm * 0)[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (x - centre[:, None]) / a[:, None]
        # a pixel centre lies at least half a pixel inside the silhouette: |t| <= 1 - 0.5 px / a
        # (bounds the rim slope at ~sqrt(a / px); clipping 1 - t^2 at ~0 instead gave rim slopes
        # of ~800 that a coarse-grid integration spread over the whole finger)
        t_max = np.clip(1.0 - 0.5 * pixel_mm / a[:, None], 0.0, None)
        t = np.clip(t, -t_max, t_max)
        root = np.sqrt(np.clip(1.0 - t ** 2, 1e-6, None))
        z = -b[:, None] * root
        gx = b[:, None] * t / (a[:, None] * root) * pixel_mm
    depth = _zero_at_min(z, mask)
    d = np.where(mask, depth.astype(np.float64), np.nan)
    up = np.full_like(d, np.nan)
    dn = np.full_like(d, np.nan)
    up[1:] = d[1:] - d[:-1]    # backward difference
    dn[:-1] = d[1:] - d[:-1]   # forward difference
    gy = np.where(np.isfinite(up) & np.isfinite(dn), 0.5 * (up + dn),
                  np.where(np.isfinite(up), up, dn))
    grad = np.stack([np.where(mask, gx, np.nan), np.where(mask, gy, np.nan)]).astype(np.float32)
    return depth, grad
