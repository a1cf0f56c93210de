"""Pose compensation (paper section 4.3.2, "rotate" and "rotate+unwarp").

The finger axis is vertical in the preprocessed frame, so a side pose is a *roll* about the
vertical (y) axis. The roll is estimated from the 3D shape: every row's visible cross-section
(X = x * PIXEL_MM, Z = depth, mm) is fitted with a conic; the direction of its minor (depth)
axis is the direction the finger pad faces. The roll is the weighted median of that direction's
angle from the optical axis over the central rows (weights: pixel count times how elongated the
fitted ellipse is, so near-circular rows, whose axes are undefined, count little).

Rotation by ``phi`` (deg) about the y axis, camera frame (X right, Z away from the camera):
    X' = X cos(phi) + Z sin(phi),   Z' = -X sin(phi) + Z cos(phi),   Y' = Y.
"rotate" re-projects orthographically: forward map (X', Y) in mm (parts the rotated view would
not see fold away). "rotate+unwarp" applies Algorithm 3 to the rotated surface; see
:func:`forward_rotate_unwarp` for how this is done without losing the hidden parts.
"""
from __future__ import annotations

import numpy as np
import scipy.ndimage as ndi

from ..units import PIXEL_MM
from .arclength import arc_step, arc_v
from .maps import cumulative_arc, make_monotone


def estimate_roll(depth: np.ndarray, mask: np.ndarray, central_fraction: float = 0.6,
                  min_pixels: int = 20, min_elongation: float = 0.05, arc_weight: bool = True) -> float:
    """Roll of the finger (deg) from per-row conic fits of the visible cross-section.

    Positive roll: the pad faces towards -X (the camera sees more of the finger's +X side);
    rotating the surface by ``-roll`` with :func:`rotate_points` brings the pad to face the camera.
    Returns 0.0 when no row allows a fit or the sections are near-circular (mean
    1 - lambda_min / lambda_max below ``min_elongation``).
    """
    h, w = mask.shape
    m = mask & np.isfinite(depth)
    rows_any = np.flatnonzero(m.any(1))
    if rows_any.size == 0:
        return 0.0
    top, bottom = rows_any[0], rows_any[-1]
    keep = np.zeros(h, bool)
    margin = int(round((1.0 - central_fraction) / 2 * (bottom - top)))
    keep[top + margin:bottom - margin + 1] = True
    m &= keep[:, None]
    ry, rx = np.nonzero(m)
    if ry.size == 0:
        return 0.0
    x = rx * PIXEL_MM
    z = depth[ry, rx].astype(np.float64)
    n = np.bincount(ry, minlength=h).astype(np.float64)
    ok = n >= min_pixels
    nn = np.maximum(n, 1)
    mx = np.bincount(ry, x, h) / nn
    mz = np.bincount(ry, z, h) / nn
    xc = x - mx[ry]
    zc = z - mz[ry]
    s = np.sqrt((np.bincount(ry, xc ** 2 + zc ** 2, h) / nn))
    s = np.where(s > 0, s, 1.0)
    xc /= s[ry]
    zc /= s[ry]
    phi = np.stack([xc * xc, xc * zc, zc * zc, xc, zc, np.ones_like(xc)], 1)  # (N, 6)
    # weight each pixel by the arc length it covers, so the steep flanks count as much as the
    # flat pad (pixels sample x uniformly, not the curve)
    slope = np.gradient(np.where(m, depth, np.nan), axis=1)[ry, rx] / PIXEL_MM
    arc = np.sqrt(1.0 + np.nan_to_num(slope, nan=0.0) ** 2) if arc_weight else np.ones_like(xc)
    scatter = np.zeros((h, 6, 6))
    for i in range(6):
        for j in range(i, 6):
            sij = np.bincount(ry, arc * phi[:, i] * phi[:, j], h)
            scatter[:, i, j] = sij
            scatter[:, j, i] = sij
    scatter = scatter[ok]
    rows_n = n[ok]
    if scatter.shape[0] == 0:
        return 0.0
    _, vecs = np.linalg.eigh(scatter)
    a, b, c = vecs[:, 0, 0], vecs[:, 1, 0], vecs[:, 2, 0]
    quad = np.stack([np.stack([a, b / 2], -1), np.stack([b / 2, c], -1)], -2)  # (R, 2, 2)
    lam, ev = np.linalg.eigh(quad)
    # make the quadratic form positive definite (conic sign is arbitrary)
    flip = lam.sum(-1) < 0
    lam = np.where(flip[:, None], -lam[:, ::-1], lam)
    ev = np.where(flip[:, None, None], ev[:, :, ::-1], ev)
    is_ellipse = (lam[:, 0] > 0) & (lam[:, 1] > 0)
    minor = ev[:, :, 1]  # eigenvector of the larger eigenvalue: the shorter (depth) axis
    minor = np.where((minor[:, 1] < 0)[:, None], -minor, minor)
    angle = np.degrees(np.arctan2(minor[:, 0], minor[:, 1]))  # from +Z towards +X
    elong = np.where(is_ellipse, 1.0 - lam[:, 0] / np.maximum(lam[:, 1], 1e-300), 0.0)
    wts = rows_n * np.clip(elong, 0.0, 1.0)
    if wts.sum() <= 0 or (wts.sum() / rows_n.sum()) < min_elongation:
        return 0.0  # near-circular sections: the pad direction is not defined by the shape
    order = np.argsort(angle)
    cw = np.cumsum(wts[order])
    return float(angle[order][np.searchsorted(cw, 0.5 * cw[-1])])


def rotate_points(x_mm: np.ndarray, z_mm: np.ndarray, phi_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotate (X, Z) by ``phi_deg`` about the y axis: returns (X', Z') in mm."""
    c, s = np.cos(np.radians(phi_deg)), np.sin(np.radians(phi_deg))
    return x_mm * c + z_mm * s, -x_mm * s + z_mm * c


def _extended_depth(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    m = mask & np.isfinite(depth)
    idx = ndi.distance_transform_edt(~m, return_distances=False, return_indices=True)
    return depth[idx[0], idx[1]].astype(np.float64)


def forward_rotate(depth: np.ndarray, mask: np.ndarray, roll_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Dense forward map (X', Y) mm of the surface rotated by ``-roll_deg`` (pad to the camera)."""
    h, w = mask.shape
    z = _extended_depth(depth, mask)
    x = np.broadcast_to(np.arange(w) * PIXEL_MM, (h, w))
    xr, _ = rotate_points(x, z, -roll_deg)
    y = np.broadcast_to(np.arange(h)[:, None] * PIXEL_MM, (h, w)).astype(np.float64)
    return make_monotone(xr, axis=1), y.copy()


def rotated_start_point(gradient: np.ndarray, mask: np.ndarray, roll_deg: float) -> tuple[int, int]:
    """Start point of the rotated surface: minimum of its gradient magnitude |(p', q')|.

    With phi = -roll, p' = (-sin phi + cos phi p) / (cos phi + sin phi p) and
    q' = q / (cos phi + sin phi p) (chain rule; p, q dimensionless slopes of the source).
    """
    from ..surface.integrate import find_start_point

    phi = np.radians(-roll_deg)
    c, s = np.cos(phi), np.sin(phi)
    p = np.where(mask, np.nan_to_num(gradient[0]), 0.0) / PIXEL_MM
    q = np.where(mask, np.nan_to_num(gradient[1]), 0.0) / PIXEL_MM
    den = c + s * p
    ok = mask & (den > 1e-3)
    pr = np.where(ok, (-s + c * p) / np.where(ok, den, 1.0), np.nan)
    qr = np.where(ok, q / np.where(ok, den, 1.0), np.nan)
    # the rotated apex (the pad centre) may lie near the visible edge of a strongly rolled view
    return find_start_point(pr, qr, ok, inner_fraction=0.0)


def rotated_seam(depth: np.ndarray, mask: np.ndarray, roll_deg: float,
                 start: tuple[int, int], median_rows: int = 15, smooth_rows: float = 5.0) -> np.ndarray:
    """Source x (fractional px, one per row) of the rotated camera's start column.

    The rotated view's column through the start point is the curve X'(x, y) = X'(start) on the
    source (X' = x cos(phi) + Z sin(phi), phi = -roll, mm). Per row, the crossing inside the mask
    nearest the start column is taken (linear interpolation between the two pixels); rows without
    one take the seam of the nearest rows; a running median then a Gaussian over rows
    (``median_rows`` rows, sigma ``smooth_rows`` rows) remove the jitter of a noisy depth.
    """
    h, w = mask.shape
    z = _extended_depth(depth, mask)
    xr, _ = rotate_points(np.arange(w)[None, :] * PIXEL_MM, z, -roll_deg)
    sx, sy = int(start[0]), int(start[1])
    d = xr - xr[sy, sx]
    a, b = d[:, :-1], d[:, 1:]
    inside = mask[:, :-1] & mask[:, 1:]
    cross = inside & (a <= 0) & (b > 0)
    dist = np.where(cross, np.abs(np.arange(w - 1)[None, :] - sx), np.inf)
    col = np.argmin(dist, axis=1)
    rows = np.arange(h)
    found = np.isfinite(dist[rows, col])
    if not found.any():
        return np.full(h, float(sx))
    a0, b0 = a[rows, col], b[rows, col]
    x = col + np.where(found, -a0 / np.where(found, b0 - a0, 1.0), 0.0)
    seam = np.interp(rows, rows[found], x[found])
    if median_rows > 1:
        seam = ndi.median_filter(seam, median_rows, mode="nearest")
    if smooth_rows > 0:
        seam = ndi.gaussian_filter1d(seam, smooth_rows, mode="nearest")
    return seam


def forward_rotate_unwarp(depth: np.ndarray, gradient: np.ndarray, mask: np.ndarray, roll_deg: float,
                          start: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rotate by ``-roll_deg``, then Algorithm 3 on the rotated surface; dense (u, v) in mm.

    Algorithm 3 in the rotated view measures the horizontal arc length along each row from the
    rotated camera's start column (through the rotated surface's minimum-gradient point,
    :func:`rotated_start_point`). A rotation about the vertical axis maps every image row (a
    plane y = const) onto itself and preserves lengths, so that arc length is the arc length
    along the *source* row, from where the row meets that column: the curve
    :func:`rotated_seam` on the source, which bends where the depth changes along the finger (the
    tip). Measuring it on the source keeps the part of the surface that the rotated view would
    hide (a re-projected depth map folds there). The vertical arc length is taken along the
    source columns from the start row. ``start`` is unused (kept for a uniform signature).
    """
    rstart = rotated_start_point(gradient, mask, roll_deg)
    seam = rotated_seam(depth, mask, roll_deg, rstart)
    h, w = mask.shape
    cum = cumulative_arc(arc_step(gradient[0], mask), 0, axis=1)
    col = np.clip(np.floor(seam).astype(np.intp), 0, w - 2)
    frac = (np.clip(seam, 0, w - 1) - col).astype(np.float32)
    rows = np.arange(h)
    base = cum[rows, col] * (1 - frac) + cum[rows, col + 1] * frac
    u = cum - (base - np.float32(rstart[0] * PIXEL_MM))[:, None]
    return u, arc_v(gradient[1], mask, rstart)
