"""Arc-length unwarping (paper Algorithm 3, "ellipsoidal") and its horizontal-only variant
("cylindrical"), plus the identity ("raw").

The forward map of Algorithm 3: with start point (c_x, c_y) (minimum |g|),
    u(x, y) = c_x * PIXEL_MM + integral_{c_x}^{x} sqrt(PIXEL_MM^2 + g_x(x', y)^2) dx'   (mm)
    v(x, y) = c_y * PIXEL_MM + integral_{c_y}^{y} sqrt(PIXEL_MM^2 + g_y(x, y')^2) dy'   (mm)
i.e. the surface arc length along the row and along the column, from the gradient (mm per px),
never from the depth. Outside the mask the gradient is taken as 0 (flat), so the dense maps stay
strictly monotone. "cylindrical" keeps v = y * PIXEL_MM; "raw" keeps both flat.
"""
from __future__ import annotations

import numpy as np

from ..units import PIXEL_MM
from .maps import cumulative_arc, flat_grid_mm


def _zeroed(g: np.ndarray, mask: np.ndarray) -> np.ndarray:
    g = np.asarray(g, np.float32)
    return np.where(mask, g, np.float32(0.0))


def arc_u(gx: np.ndarray, mask: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Dense horizontal arc-length coordinate (mm) along each row from column c_x."""
    cx, _ = start
    g = _zeroed(gx, mask)
    step = np.sqrt(np.float32(PIXEL_MM ** 2) + g * g)
    return cumulative_arc(step, cx, axis=1) + np.float32(cx * PIXEL_MM)


def arc_v(gy: np.ndarray, mask: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Dense vertical arc-length coordinate (mm) along each column from row c_y."""
    _, cy = start
    g = _zeroed(gy, mask)
    step = np.sqrt(np.float32(PIXEL_MM ** 2) + g * g)
    return cumulative_arc(step, cy, axis=0) + np.float32(cy * PIXEL_MM)


def forward_raw(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """No unwarping: (x, y) in mm."""
    return flat_grid_mm(mask.shape)


def forward_ellipsoidal(gradient: np.ndarray, mask: np.ndarray, start: tuple[int, int]
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 3: arc length along rows (u) and along columns (v), mm."""
    return arc_u(gradient[0], mask, start), arc_v(gradient[1], mask, start)


def forward_cylindrical(gradient: np.ndarray, mask: np.ndarray, start: tuple[int, int]
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal arc length only (rolling a cylinder): u as Algorithm 3, v = y (mm)."""
    _, y = flat_grid_mm(mask.shape)
    return arc_u(gradient[0], mask, start), y
