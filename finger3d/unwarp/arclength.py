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

import cv2
import numpy as np

from ..units import PIXEL_MM
from .maps import cumulative_arc, flat_grid_mm


def arc_step(g: np.ndarray, mask: np.ndarray, max_grad: float | None = None) -> np.ndarray:
    """Arc length per unit pixel step, sqrt(PIXEL_MM^2 + g^2) (mm per px, float32).

    g is taken as 0 outside ``mask`` (flat; g may be NaN there) and its magnitude is capped at
    ``max_grad`` (mm per px) when given, which equals clipping g first.
    """
    g = np.asarray(g, np.float32)
    sq = cv2.multiply(g, g)
    if max_grad is not None:
        cv2.min(sq, float(np.float32(max_grad) ** 2), dst=sq)
    sq += np.float32(PIXEL_MM ** 2)
    cv2.sqrt(sq, dst=sq)
    sq[~np.asarray(mask, bool)] = np.float32(PIXEL_MM)
    return sq


def arc_u(gx: np.ndarray, mask: np.ndarray, start: tuple[int, int],
          max_grad: float | None = None) -> np.ndarray:
    """Dense horizontal arc-length coordinate (mm) along each row, c_x * PIXEL_MM at column c_x."""
    cx, _ = start
    return cumulative_arc(arc_step(gx, mask, max_grad), cx, axis=1, origin=cx * PIXEL_MM)


def arc_v(gy: np.ndarray, mask: np.ndarray, start: tuple[int, int],
          max_grad: float | None = None) -> np.ndarray:
    """Dense vertical arc-length coordinate (mm) along each column, c_y * PIXEL_MM at row c_y."""
    _, cy = start
    return cumulative_arc(arc_step(gy, mask, max_grad), cy, axis=0, origin=cy * PIXEL_MM)


def forward_raw(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """No unwarping: (x, y) in mm."""
    return flat_grid_mm(mask.shape)


def forward_ellipsoidal(gradient: np.ndarray, mask: np.ndarray, start: tuple[int, int],
                        max_grad: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 3: arc length along rows (u) and along columns (v), mm (|g| capped at max_grad)."""
    return arc_u(gradient[0], mask, start, max_grad), arc_v(gradient[1], mask, start, max_grad)


def forward_cylindrical(gradient: np.ndarray, mask: np.ndarray, start: tuple[int, int],
                        max_grad: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal arc length only (rolling a cylinder): u as Algorithm 3, v = y (mm)."""
    _, y = flat_grid_mm(mask.shape)
    return arc_u(gradient[0], mask, start, max_grad), y
