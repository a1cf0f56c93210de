"""Unwarping of a contactless print into a 500 ppi rolled-equivalent print (paper 3.4, 4.3.2).

One entry point, :func:`unwarp`, for every method:

* ``"raw"`` — no unwarping, the preprocessed image resampled to 500 ppi (0.05 -> 0.0508 mm/px).
* ``"ellipsoidal"`` — paper Algorithm 3, arc length along rows and columns from the gradient.
* ``"cylindrical"`` — horizontal arc length only.
* ``"nonparametric"`` — distance-change energy minimisation, started from the ellipsoidal map.
* ``"rotate"`` — roll the 3D surface so the pad faces the camera, re-project orthographically.
* ``"rotate+unwarp"`` — rotate, then Algorithm 3 on the rotated surface.

Inputs are in the preprocessed frame (see :mod:`finger3d.unwarp.maps` for the frames).
"""
from __future__ import annotations

import time

import numpy as np

from ..config import UnwarpConfig
from ..units import PIXEL_MM, PRINT_PIXEL_MM
from .arclength import forward_cylindrical, forward_ellipsoidal, forward_raw
from .maps import invert_separable, place_in_print, render
from .result import UnwarpResult

METHODS = ("raw", "ellipsoidal", "cylindrical", "nonparametric", "rotate", "rotate+unwarp")

__all__ = ["METHODS", "UnwarpResult", "unwarp"]


def _depth_from_gradient(gradient: np.ndarray, mask: np.ndarray, start) -> np.ndarray:
    from ..surface.integrate import integrate

    return integrate(gradient[0], gradient[1], mask, "least_squares", start=start).depth


def unwarp(image: np.ndarray, gradient: np.ndarray, mask: np.ndarray, method: str = "ellipsoidal",
           config: UnwarpConfig | None = None, depth: np.ndarray | None = None,
           start: tuple[int, int] | None = None) -> UnwarpResult:
    """Unwarp ``image`` with ``method``.

    Parameters
    ----------
    image : (H, W) float32 [0, 1], preprocessed frame.
    gradient : (2, H, W) (gx, gy) mm per preprocessed px (NaN or anything outside ``mask``).
    mask : (H, W) bool finger region.
    method : one of :data:`METHODS`.
    config : :class:`~finger3d.config.UnwarpConfig` (defaults when None).
    depth : (H, W) mm, needed by nonparametric and the rotate methods; integrated from the
        gradient (least squares) when None.
    start : (x, y) start point; default the minimum-|g| point (paper).

    Returns
    -------
    :class:`UnwarpResult` (print image at 500 ppi, its mask, forward u/v in print px, backward
    map_x/map_y for cv2.remap, timing, energy for nonparametric).
    """
    if method not in METHODS:
        raise ValueError(f"unknown unwarp method {method!r}; expected one of {', '.join(METHODS)}")
    cfg = config or UnwarpConfig()
    t0 = time.perf_counter()
    gradient = np.asarray(gradient)        # float32 after the crop below (no full-frame copy)
    mask = np.asarray(mask, bool) & np.isfinite(gradient[0]) & np.isfinite(gradient[1])
    if not mask.any():
        raise ValueError("empty mask: nothing to unwarp")
    # the silhouette of an ellipse has infinite slope: cap the arc length one pixel can stand
    # for. The arc-length methods cap |g| inside their step; the others get a clipped copy.
    lim = None if cfg.max_slope is None else float(np.float32(cfg.max_slope * PIXEL_MM))
    if lim is not None and method not in ("raw", "ellipsoidal", "cylindrical"):
        gradient = np.clip(np.asarray(gradient, np.float32), -np.float32(lim), np.float32(lim))
    if start is None and method != "raw":
        from ..surface.integrate import find_start_point

        g = gradient if lim is None else np.clip(gradient, -np.float32(lim), np.float32(lim))
        start = find_start_point(g[0], g[1], mask)
    energy = energy0 = roll = None
    arc = method in ("raw", "ellipsoidal", "cylindrical")
    # the arc-length methods run on the mask's bounding box (padded by what the print margin
    # and the bilinear remap read), the same maps as on the whole frame, at a fraction of it
    full_shape = mask.shape
    y0, y1, x0, x1 = (_work_box(mask, cfg.output_margin_px, start) if arc
                      else (0, mask.shape[0], 0, mask.shape[1]))
    box = (slice(y0, y1), slice(x0, x1))
    gradient = np.asarray(gradient[(slice(None),) + box], np.float32)
    if arc:
        mask = mask[box]
        if start is not None:
            start = (int(start[0]) - x0, int(start[1]) - y0)
    if method == "raw":
        u_mm, v_mm = forward_raw(mask)
    elif method == "ellipsoidal":
        u_mm, v_mm = forward_ellipsoidal(gradient, mask, start, lim)
    elif method == "cylindrical":
        u_mm, v_mm = forward_cylindrical(gradient, mask, start, lim)
    else:
        if depth is None:
            depth = _depth_from_gradient(gradient, mask, start)
        if method == "nonparametric":
            from .nonparametric import relax

            u0, v0 = forward_ellipsoidal(gradient, mask, start)
            u_mm, v_mm, energy, energy0 = relax(
                u0, v0, depth, mask, radius=cfg.nonparametric_neighbourhood,
                coarse=cfg.nonparametric_coarse, iterations=cfg.nonparametric_iterations,
                fine_iterations=cfg.nonparametric_fine_iterations, max_slope=cfg.max_slope)
        else:
            from .rotate import estimate_roll, forward_rotate, forward_rotate_unwarp

            roll = cfg.roll_deg if cfg.roll_deg is not None else estimate_roll(depth, mask)
            if method == "rotate":
                u_mm, v_mm = forward_rotate(depth, mask, roll)
            else:
                u_mm, v_mm = forward_rotate_unwarp(depth, gradient, mask, roll, start)
    u_px, v_px, shape = place_in_print(u_mm, v_mm, mask, cfg.output_margin_px, inplace=arc)
    map_x, map_y = invert_separable(u_px, v_px, shape, monotone=arc)
    image = np.asarray(image, np.float32)[box]
    if not np.isfinite(image).all():
        image = np.nan_to_num(image, nan=1.0)
    img, pmask = render(image, mask, map_x, map_y, cfg.background)
    if x0:
        map_x += np.float32(x0)
    if y0:
        map_y += np.float32(y0)
    u = _full(u_px, mask, full_shape, box)
    v = _full(v_px, mask, full_shape, box)
    return UnwarpResult(img, pmask, u, v, map_x, map_y, method, time.perf_counter() - t0,
                        energy, energy0, roll)


def _work_box(mask: np.ndarray, margin_px: int, start: tuple[int, int] | None
              ) -> tuple[int, int, int, int]:
    """(y0, y1, x0, x1): bounding box of ``mask`` (and ``start``), padded by the source px that
    ``margin_px`` print px of flat margin cover plus 2 (bilinear reads), clipped to the frame."""
    pad = int(np.ceil(margin_px * PRINT_PIXEL_MM / PIXEL_MM)) + 2
    rows = np.flatnonzero(mask.any(1))
    cols = np.flatnonzero(mask.any(0))
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]), int(cols[0]), int(cols[-1])
    if start is not None:
        c0, c1 = min(c0, int(start[0])), max(c1, int(start[0]))
        r0, r1 = min(r0, int(start[1])), max(r1, int(start[1]))
    h, w = mask.shape
    y0, y1 = max(r0 - pad, 0), min(r1 + 1 + pad, h)
    x0, x1 = max(c0 - pad, 0), min(c1 + 1 + pad, w)
    # an odd number of lines lets the inversion take every 2nd one, last included, by slicing
    if (y1 - y0) % 2 == 0:
        y1 = y1 + 1 if y1 < h else (y1 - 1 if y1 - 1 > r1 + 1 else y1)
    if (x1 - x0) % 2 == 0:
        x1 = x1 + 1 if x1 < w else (x1 - 1 if x1 - 1 > c1 + 1 else x1)
    return y0, y1, x0, x1


def _full(a: np.ndarray, mask: np.ndarray, shape: tuple[int, int], box) -> np.ndarray:
    """float32 ``shape`` map: ``a`` inside ``mask`` at ``box``, NaN elsewhere (``a`` is
    overwritten)."""
    a = np.asarray(a, np.float32)
    a[~mask] = np.nan
    if a.shape == tuple(shape):
        return a
    out = np.full(shape, np.nan, np.float32)
    out[box] = a
    return out
