"""Shared geometry of every unwarping: forward maps, their inversion, and rendering.

Frames and units:

* Source frame: the preprocessed frame, (row, col), x = col, y = row, 1 px = ``PIXEL_MM`` mm.
* Print frame: the unwarped 500 ppi print, (row, col), 1 px = ``PRINT_PIXEL_MM`` mm.

Each method produces a *dense* forward map (U, V) in mm on the whole source grid: U is strictly
increasing along every row and V along every column (methods extend their maps outside the mask
with flat geometry, which keeps that property). :func:`place_in_print` turns it into print pixels
with a margin, :func:`invert_separable` builds the backward maps for ``cv2.remap`` by two passes of
vectorised 1D interpolation (rows, then print columns), and :func:`render` remaps the image and the
mask.
"""
from __future__ import annotations

import functools

import cv2
import numpy as np

from ..units import PIXEL_MM, PRINT_PIXEL_MM

_EPS = 1e-6  # strictness added to monotone maps (mm per px)


def cumulative_arc(step_mm: np.ndarray, ref: np.ndarray | int, axis: int,
                   origin: float = 0.0) -> np.ndarray:
    """Trapezoid cumulative sum of per-pixel arc-length densities along ``axis``, ``origin`` at ``ref``.

    step_mm: (H, W) arc length per unit pixel step (mm per px), e.g. sqrt(PIXEL_MM^2 + g^2).
    ref: reference index along ``axis`` (scalar, or one per line of the other axis).
    Returns float32 (H, W): the signed arc length in mm from the reference pixel (negative
    before it), plus ``origin``. The trapezoid sum sum_{k=1..i} (s_k + s_{k-1}) / 2 is
    cumsum(s)_i - s_i / 2 - s_0 / 2, so one cumulative sum does it (the s_0 term cancels
    against the reference). The cumulative sum is read off OpenCV's float64 integral image
    (a difference of two of its rows or columns): 4x faster than ``np.cumsum`` and exact to
    ~1e-12 mm.
    """
    s = np.ascontiguousarray(step_mm, np.float32)
    total = cv2.integral(s, sdepth=cv2.CV_64F)        # (H+1, W+1): sum of s[:y, :x]
    other = total[:-1, 1:] if axis == 1 else total[1:, :-1]
    cum = cv2.subtract(total[1:, 1:], other, dtype=cv2.CV_32F)   # cumsum(s) along axis
    cv2.scaleAdd(s, -0.5, cum, dst=cum)                # cumsum(s) - s / 2
    ref = np.asarray(ref)
    if ref.ndim:
        base = np.take_along_axis(cum, np.expand_dims(ref, axis), axis=axis)
    else:
        base = cum[:, int(ref)][:, None] if axis == 1 else cum[int(ref)][None, :]
    cum -= base - np.asarray(origin, cum.dtype)
    return cum


def make_monotone(a: np.ndarray, axis: int) -> np.ndarray:
    """Smallest strictly increasing (by ``_EPS`` per px) upper envelope of ``a`` along ``axis``."""
    n = a.shape[axis]
    ramp = (np.arange(n) * _EPS).reshape((-1, 1) if axis == 0 else (1, -1))
    return np.maximum.accumulate(a - ramp, axis=axis) + ramp


def _mask_range(a: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """(min, max) of ``a`` over ``mask`` (one OpenCV pass, no gather)."""
    lo, hi, _, _ = cv2.minMaxLoc(np.asarray(a, np.float32), np.asarray(mask, bool).view(np.uint8))
    return float(lo), float(hi)


def place_in_print(u_mm: np.ndarray, v_mm: np.ndarray, mask: np.ndarray, margin_px: int,
                   inplace: bool = False) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Convert dense forward maps in mm to print px, shifted so the mask starts at ``margin_px``.

    ``inplace``: overwrite ``u_mm``, ``v_mm`` (float32) with the result. Returns (u_px, v_px,
    (print_height, print_width)).
    """
    u_lo, u_hi = _mask_range(u_mm, mask)
    v_lo, v_hi = _mask_range(v_mm, mask)
    u0, u1 = u_lo / PRINT_PIXEL_MM, u_hi / PRINT_PIXEL_MM
    v0, v1 = v_lo / PRINT_PIXEL_MM, v_hi / PRINT_PIXEL_MM
    if inplace:
        u, v = u_mm, v_mm
        u *= np.asarray(1.0 / PRINT_PIXEL_MM, u.dtype)
        u += np.asarray(margin_px - u0, u.dtype)
        v *= np.asarray(1.0 / PRINT_PIXEL_MM, v.dtype)
        v += np.asarray(margin_px - v0, v.dtype)
    else:
        u = u_mm * (1.0 / PRINT_PIXEL_MM) + (margin_px - u0)
        v = v_mm * (1.0 / PRINT_PIXEL_MM) + (margin_px - v0)
    shape = (int(np.ceil(v1 - v0)) + 2 * margin_px + 1, int(np.ceil(u1 - u0)) + 2 * margin_px + 1)
    return u, v, shape


@functools.lru_cache(maxsize=8)
def _line_positions(n_lines: int, positions: tuple[int, ...] | int) -> np.ndarray:
    """The sample positions of one line (0, 1, ..., n-1 for an int n) repeated for ``n_lines``
    lines, flat float64 (read-only, cached)."""
    pos = np.arange(positions) if isinstance(positions, int) else np.array(positions)
    a = np.tile(pos.astype(np.float64), n_lines)
    a.flags.writeable = False
    return a


def _interp_lines(xp: np.ndarray, fp: np.ndarray | None, q: np.ndarray,
                  positions: tuple[int, ...] | None = None) -> np.ndarray:
    """Row-wise ``np.interp``: for each row r, interpolate fp[r] at q[r] given increasing xp[r].

    ``fp=None`` means the position along the row of each sample of xp: 0, 1, ..., n-1, or
    ``positions`` when given (xp sampled at those columns), i.e. the fractional position of q in
    xp. Vectorised by offsetting each row so the concatenation is increasing. Queries outside a
    row's range are clamped to its end values.
    """
    n_rows, n = xp.shape
    lo = xp[:, :1].astype(np.float64)
    hi = xp[:, -1:].astype(np.float64)
    span = float(np.max(hi - lo)) + 1.0
    off = np.arange(n_rows, dtype=np.float64)[:, None] * (2.0 * span) - lo
    qc = np.clip(q, lo, hi)
    qc += off
    xo = np.add(xp, off, dtype=np.float64)
    if fp is None:
        f = _line_positions(n_rows, n if positions is None else positions)
    else:
        f = np.ravel(fp)
    return np.interp(qc.ravel(), xo.ravel(), f).reshape(q.shape)


def _lerp_rows(values: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """values[r] sampled linearly at fractional column ``pos[r]`` (clamped), row by row."""
    w = values.shape[1]
    pos = np.clip(pos, 0.0, w - 1.0)
    i0 = np.minimum(pos.astype(np.int64), w - 2)
    t = pos - i0
    rows = np.arange(values.shape[0])[:, None]
    return (1.0 - t) * values[rows, i0] + t * values[rows, i0 + 1]


def _sample(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear sample of a float image at (x, y) pixel coordinates (clamped at the border)."""
    return cv2.remap(np.ascontiguousarray(img, np.float32), np.ascontiguousarray(x, np.float32),
                     np.ascontiguousarray(y, np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def _subsample_index(n: int, step: int) -> np.ndarray:
    """0, step, 2 step, ... and n - 1 (the last index always kept)."""
    idx = np.arange(0, n, step)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def invert_separable(u_px: np.ndarray, v_px: np.ndarray, print_shape: tuple[int, int],
                     step: int = 3, monotone: bool = False, source_step: int = 2
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Backward maps (map_x, map_y), float32 print-sized, for dense forward maps in print px.

    Requires u increasing along rows and v increasing along columns (forced with a running
    maximum unless ``monotone`` says u already is; folds, i.e. occluded parts, collapse).
    Pass 1 inverts u along each source row at the print columns U, giving
    x = X1(y, U) and the v there, V1(y, U); pass 2 inverts V1 along y for each print column U
    at the print rows V, giving y, then x = X1(y, U). A tie (a collapsed fold) in a line is
    harmless to the 1D interpolation: no query falls strictly inside it.
    Coarse sampling (the backward map is smooth even where the forward map is steep: at the
    silhouette arc length grows like arcsin, its inverse like sin): the inversion runs on every
    ``step``-th print pixel (centred samples), from every ``source_step``-th source row and
    column (plus the last), and the maps are then upsampled bilinearly. Against the exact
    inversion (step 1, source_step 1) the defaults move the print-space position of a print
    pixel by 0.006-0.014 mm RMS (p99 0.02-0.04 mm, at the silhouette) on the synthetic samples,
    and the print's position error against the generator's exact unwarp (similarity RMS,
    0.16-0.63 mm) changes by < 0.006 mm (``tools/bench_geometry.py --sections inversion``).
    Print pixels beyond the source grid are clamped to its border (the remapped mask, not the
    maps, says what the print sees).
    """
    h, w = u_px.shape
    hp, wp = print_shape
    hc, wc = -(-hp // step), -(-wp // step)
    centre = 0.5 * (step - 1)
    rows = _subsample_index(h, source_step)                          # source rows used
    cols = _subsample_index(w, source_step)                          # source columns used
    # a grid of every source_step-th line that ends on the last one: slices, y = k * step
    uniform_rows = (h - 1) % source_step == 0
    r_sel = slice(None, None, source_step) if uniform_rows else rows
    c_sel = slice(None, None, source_step) if (w - 1) % source_step == 0 else cols
    u = np.asarray(u_px, np.float32)[r_sel]
    # the inversion needs non-decreasing lines only (a fold collapses to a tie)
    if not monotone:
        u = np.maximum.accumulate(u, axis=1)
    if source_step > 1:
        u = u[:, c_sel]
    q = np.arange(wc, dtype=np.float64) * step + centre
    x1 = _interp_lines(u, None, np.broadcast_to(q, (rows.size, wc)),
                       None if source_step == 1 else tuple(cols.tolist())).astype(np.float32)
    ys = np.broadcast_to(rows.astype(np.float32)[:, None], (rows.size, wc))
    v1 = _sample(v_px, x1, ys)                                       # (rows, wc) print v there
    v1 = np.maximum.accumulate(np.ascontiguousarray(v1.T), axis=1)   # (wc, rows) non-decreasing
    qv = np.arange(hc, dtype=np.float64) * step + centre
    k = np.ascontiguousarray(_interp_lines(v1, None, np.broadcast_to(qv, (wc, hc))).T,
                             np.float32)                             # (hc, wc) fractional row index
    ccols = np.broadcast_to(np.arange(wc, dtype=np.float32), (hc, wc))
    map_x = _sample(x1, ccols, k)                                    # X1 at (row y, column U)
    if source_step == 1:
        map_y = k
    elif uniform_rows:
        map_y = k
        map_y *= np.float32(source_step)
    else:
        map_y = np.interp(k, np.arange(rows.size), rows).astype(np.float32)
    if step > 1:
        size = (wc * step, hc * step)
        map_x = cv2.resize(map_x, size, interpolation=cv2.INTER_LINEAR)[:hp, :wp]
        map_y = cv2.resize(map_y, size, interpolation=cv2.INTER_LINEAR)[:hp, :wp]
    return np.ascontiguousarray(map_x), np.ascontiguousarray(map_y)


def render(image: np.ndarray, mask: np.ndarray, map_x: np.ndarray, map_y: np.ndarray,
           background: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Remap the source image and mask into the print (bilinear). Background outside: ``background``.

    A print pixel sees the finger where the bilinearly remapped mask is >= 1/2 (the mask is
    remapped as 8-bit 0/1, half the cost of float).
    """
    img = cv2.remap(np.asarray(image, np.float32), map_x, map_y, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=float(background))
    # 0/1 bytes remapped in OpenCV's 15-bit fixed point round to 1 exactly where the weights of
    # the mask pixels sum to >= 1/2: the print mask, already 0/1 (viewed as bool, no pass)
    seen = cv2.remap(np.asarray(mask, bool).view(np.uint8), map_x, map_y, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0).view(bool)
    np.copyto(img, np.float32(background), where=~seen)
    return img, seen


def flat_grid_mm(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of every source pixel in mm (no unwarping): the 'raw' forward map (float32, like
    the arc-length maps)."""
    h, w = shape
    x = np.broadcast_to(np.arange(w, dtype=np.float32) * np.float32(PIXEL_MM), (h, w))
    y = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None] * np.float32(PIXEL_MM), (h, w))
    return x.copy(), y.copy()
