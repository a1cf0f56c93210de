"""A finger as a stack of elliptic cross-sections, and its rolled (arc-length) coordinates.

Frame: the multi-view *common frame* (:mod:`finger3d.surface.multiview`): rows run along the
finger axis (tip at the top, rows grow towards the base), ``pixel_mm`` mm per row. Each row r is
a cross-section, an ellipse in the front camera's frame

    X(theta) = c_x + a sin(theta),    Z(theta) = c_z - b cos(theta)

with X across the finger (mm from the axis, + to the right of the upright front picture) and Z
away from the front camera (mm from the axis). theta = 0 is the point nearest the front camera
(the pad's centre line), theta > 0 turns towards +X.

Rolled coordinates (mm), those of a finger rolled on a plate (and of the synthetic master
print): u = arc length round the cross-section from theta = 0 (+ towards +X); v = arc length
along the centre line theta = 0, from the first modelled row (+ towards the base). Everything is
vectorised: tables over (rows, theta), lookups by linear interpolation.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["RolledFinger", "rolled_finger", "row_params", "ellipse_arc_table", "theta_of_u",
           "u_of_theta", "ray_hit", "normal_xz"]


@dataclass
class RolledFinger:
    """Per-row ellipses (common frame) and their arc-length tables.

    a, b: (H,) semi-axes across / in depth, mm. c_x, c_z: (H,) centre, mm from the axis.
    rows: (H,) bool, the modelled rows (one contiguous run). pixel_mm: mm per common row.
    theta: (N,) rad, symmetric grid with 0 in the middle. u_table: (H, N) float32 mm, u of
    each (row, theta), NaN outside ``rows``. v: (H,) mm along the centre line, NaN outside.
    """

    a: np.ndarray
    b: np.ndarray
    c_x: np.ndarray
    c_z: np.ndarray
    rows: np.ndarray
    pixel_mm: float
    theta: np.ndarray
    u_table: np.ndarray
    v: np.ndarray

    @property
    def row_range(self) -> tuple[int, int]:
        """First and last modelled row."""
        r = np.flatnonzero(self.rows)
        return int(r[0]), int(r[-1])

    def row_of_v(self, v_mm: np.ndarray) -> np.ndarray:
        """Fractional common row of arc length ``v_mm`` (NaN outside the modelled rows)."""
        r0, r1 = self.row_range
        rr = np.arange(r0, r1 + 1, dtype=np.float64)
        vv = self.v[r0:r1 + 1]
        out = np.interp(v_mm, vv, rr)
        return np.where((v_mm >= vv[0]) & (v_mm <= vv[-1]), out, np.nan)

    def v_of_row(self, row: np.ndarray) -> np.ndarray:
        """Arc length v (mm) of fractional common rows (NaN outside the modelled rows)."""
        r0, r1 = self.row_range
        rr = np.arange(r0, r1 + 1, dtype=np.float64)
        out = np.interp(row, rr, self.v[r0:r1 + 1])
        return np.where((row >= r0) & (row <= r1), out, np.nan)


def ellipse_arc_table(a: np.ndarray, b: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """u(theta) (mm) of ellipses with semi-axes ``a`` (across) and ``b`` (depth), shape
    (..., N): trapezoid integral of sqrt(a^2 cos^2 + b^2 sin^2) from theta = 0 (the grid's
    middle sample must be 0)."""
    a = np.asarray(a, np.float64)[..., None]
    b = np.asarray(b, np.float64)[..., None]
    speed = np.sqrt((a * np.cos(theta)) ** 2 + (b * np.sin(theta)) ** 2)
    steps = 0.5 * (speed[..., 1:] + speed[..., :-1]) * np.diff(theta)
    cum = np.concatenate([np.zeros(steps.shape[:-1] + (1,)), np.cumsum(steps, axis=-1)], axis=-1)
    mid = theta.size // 2
    return cum - cum[..., mid:mid + 1]


def rolled_finger(a: np.ndarray, b: np.ndarray, c_x: np.ndarray, c_z: np.ndarray,
                  pixel_mm: float, theta_max_deg: float = 170.0, n_theta: int = 341,
                  axial_scale: float = 1.0) -> RolledFinger:
    """Arc-length tables of per-row ellipses; rows where any parameter is NaN are not modelled
    (the longest run of good rows is kept). ``axial_scale``: mm along the axis per mm of rows
    (1 / cos(pitch) for a finger tilted towards or away from the cameras)."""
    a, b, c_x, c_z = (np.asarray(x, np.float64) for x in (a, b, c_x, c_z))
    ok = np.isfinite(a) & np.isfinite(b) & np.isfinite(c_x) & np.isfinite(c_z) & (a > 0) & (b > 0)
    if ok.sum() < 3:
        raise ValueError("fewer than 3 rows with a cross-section: no finger shape")
    d = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    k = int(np.argmax(ends - starts))
    rows = np.zeros_like(ok)
    rows[starts[k]:ends[k]] = True
    theta = np.linspace(-np.radians(theta_max_deg), np.radians(theta_max_deg), n_theta | 1)
    u_table = np.full((a.size, theta.size), np.nan, np.float32)
    u_table[rows] = ellipse_arc_table(a[rows], b[rows], theta)
    # centre line theta = 0: (c_x, y, c_z - b); arc length along the rows
    r = np.flatnonzero(rows)
    x0, z0 = c_x[r], c_z[r] - b[r]
    step = np.sqrt((axial_scale * pixel_mm) ** 2 + np.diff(x0) ** 2 + np.diff(z0) ** 2)
    v = np.full(a.size, np.nan)
    v[r] = np.concatenate([[0.0], np.cumsum(step)])
    nan = np.where(rows, 0.0, np.nan)
    return RolledFinger(a + nan, b + nan, c_x + nan, c_z + nan, rows, float(pixel_mm), theta,
                        u_table, v)


def row_params(f: RolledFinger, row: np.ndarray) -> tuple[np.ndarray, ...]:
    """(a, b, c_x, c_z) at fractional rows (linear between rows; NaN outside the model)."""
    r0, r1 = f.row_range
    rr = np.arange(r0, r1 + 1, dtype=np.float64)
    inside = (row >= r0) & (row <= r1)
    return tuple(np.where(inside, np.interp(row, rr, p[r0:r1 + 1]), np.nan)
                 for p in (f.a, f.b, f.c_x, f.c_z))


def u_of_theta(f: RolledFinger, row: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """u (mm) at fractional rows and angles (bilinear in the table; NaN outside)."""
    dth = f.theta[1] - f.theta[0]
    j = ((theta - f.theta[0]) / dth).astype(np.float32)
    r = np.asarray(row, np.float32)
    table = np.nan_to_num(f.u_table, nan=0.0).astype(np.float32)
    out = cv2.remap(table, np.nan_to_num(j, nan=-10.0), np.nan_to_num(r, nan=-10.0),
                    cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
    r0, r1 = f.row_range
    bad = ~((row >= r0) & (row <= r1) & (j >= 0) & (j <= f.theta.size - 1))
    return np.where(bad, np.nan, out)


def theta_of_u(a: np.ndarray, b: np.ndarray, u_mm: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Invert u(theta) for ellipses: a, b (R,) per row, u_mm (R, C) -> theta (R, C) rad, NaN where
    |u| exceeds the table. One ``np.interp`` over all rows (each row's table is offset so the
    concatenation stays increasing)."""
    tab = ellipse_arc_table(a, b, theta)                                # (R, N)
    ok_rows = np.isfinite(tab).all(1)
    tab = np.where(ok_rows[:, None], tab, 0.0)
    span = float(np.nanmax(np.abs(tab))) * 2.0 + 1.0 if tab.size else 1.0
    off = (np.arange(tab.shape[0]) * (span + 1.0))[:, None]
    # a strictly increasing stack: rows with no table get a tiny slope
    tab = np.where(ok_rows[:, None], tab, np.linspace(-1e-3, 1e-3, theta.size)[None, :])
    xs = (tab + off).ravel()
    ys = np.tile(theta, tab.shape[0])
    q = np.clip(u_mm, -span / 2.0, span / 2.0) + off
    out = np.interp(q.ravel(), xs, ys).reshape(u_mm.shape)
    inside = ok_rows[:, None] & (u_mm >= tab[:, :1]) & (u_mm <= tab[:, -1:])
    return np.where(inside, out, np.nan)


def ray_hit(t_mm: np.ndarray, a, b, c_x, c_z, phi_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the ray of a camera at angle ``phi_rad`` about the axis (orthographic, lateral
    position ``t_mm`` = cos(phi) X + sin(phi) Z) first meets the ellipse: (X, Z) front-frame mm,
    NaN where it misses. All arguments broadcast (per-pixel ellipse parameters)."""
    ca, sa = np.cos(phi_rad), np.sin(phi_rad)
    # the ray: (X, Z) = t (ca, sa) + s (-sa, ca), s = depth along the view (+ away from it)
    ex, ez = ca * t_mm - c_x, sa * t_mm - c_z
    a2, b2 = a * a, b * b
    qa = sa * sa / a2 + ca * ca / b2
    qb = 2.0 * (-sa * ex / a2 + ca * ez / b2)
    qc = ex * ex / a2 + ez * ez / b2 - 1.0
    disc = qb * qb - 4.0 * qa * qc
    with np.errstate(invalid="ignore"):
        s = np.where(disc >= 0, (-qb - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * qa), np.nan)
    return ca * t_mm - sa * s, sa * t_mm + ca * s


def normal_xz(a, b, theta) -> tuple[np.ndarray, np.ndarray]:
    """Unit outward normal (n_X, n_Z) of the cross-section at ``theta`` (front frame)."""
    nx, nz = np.sin(theta) / a, -np.cos(theta) / b
    n = np.hypot(nx, nz)
    return nx / n, nz / n
