"""Depth from surface gradient (paper section 3.3, Algorithm 2, and a least-squares integrator).

Frames and units: all maps live in one pixel frame (normally the preprocessed frame), indexed
(row, col), x = col, y = row. The gradient (gx, gy) is d depth / dx, d depth / dy in **mm per
pixel of that frame**; integrating over unit pixel steps therefore gives depth in mm. Depth
increases away from the camera, is 0 at the start point and NaN outside the mask.

Two methods:

* ``"two_path"`` — the paper's Algorithm 2: from the start point (minimum |g|) integrate along
  the x-then-y and the y-then-x straight paths with the trapezoid rule (cumulative sums, no
  loops) and average. On a non-convex mask a pixel whose path leaves the mask takes the other
  path; a pixel that neither path reaches is filled from the least-squares solution.
* ``"least_squares"`` — the masked Poisson problem min_z sum_edges (z_j - z_i - g_ij)^2 with
  trapezoid edge targets g_ij = (g_i + g_j) / 2 over all 4-neighbour edges inside the mask,
  solved by conjugate gradients preconditioned with an aggregation multigrid V-cycle (exact
  Galerkin coarse operators of 2x2 blocks, assembled directly), warm-started from the two-path
  depth. The additive
  constant is fixed by a unit penalty on the start pixel, which leaves the least-squares
  solution unchanged except for that constant (depth exactly 0 at the start point).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import scipy.ndimage as ndi
import scipy.sparse as sp
import scipy.sparse.linalg as spla

Method = Literal["two_path", "least_squares"]


@dataclass
class Integration:
    """Result of :func:`integrate`.

    depth: float32 (H, W) mm, +away from the camera, 0 at ``start_xy``, NaN outside the mask.
    start_xy: (x, y) integer pixel of the start point (column, row).
    method: the method used.
    iterations: CG iterations (least squares only, else 0).
    unreached: number of mask pixels no straight path reached (two_path only; filled by LS).
    """

    depth: np.ndarray
    start_xy: tuple[int, int]
    method: str
    iterations: int = 0
    unreached: int = 0


def _clean(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mask = np.asarray(mask, bool) & np.isfinite(gx) & np.isfinite(gy)
    gx = np.where(mask, gx, 0.0).astype(np.float64)
    gy = np.where(mask, gy, 0.0).astype(np.float64)
    return gx, gy, mask


def find_start_point(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, erode_px: int = 3) -> tuple[int, int]:
    """Integration start point (paper: the minimum of |g| inside the mask), as (x, y) pixels.

    The search excludes a border of ``erode_px`` pixels (the border gradient is unreliable) unless
    that would leave nothing. Non-finite gradients are never chosen. Ties go to the first pixel
    in row-major order.
    """
    mask = np.asarray(mask, bool)
    if not mask.any():
        raise ValueError("empty mask: no start point")
    if erode_px > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
        inner = cv2.erode(mask.view(np.uint8), kernel, iterations=erode_px,
                          borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
        if not inner.any():
            inner = mask
    else:
        inner = mask
    gx = np.asarray(gx, np.float32)
    gy = np.asarray(gy, np.float32)
    mag = gx * gx + gy * gy
    mag[~inner] = np.inf
    mag[np.isnan(mag)] = np.inf
    r, c = np.unravel_index(int(np.argmin(mag)), mag.shape)
    return int(c), int(r)


def _cumtrapz(g: np.ndarray, axis: int) -> np.ndarray:
    """Cumulative trapezoid sum along ``axis`` (unit steps), 0 at index 0."""
    g = np.moveaxis(g, axis, -1)
    out = np.zeros_like(g)
    np.cumsum(0.5 * (g[..., 1:] + g[..., :-1]), axis=-1, out=out[..., 1:])
    return np.moveaxis(out, -1, axis)


def _segment_inside(mask: np.ndarray, ref: np.ndarray | int, axis: int) -> np.ndarray:
    """True where the straight segment from index ``ref`` to the pixel along ``axis`` is all inside.

    ``ref`` is a scalar or an array broadcastable along the other axis.
    """
    outside = np.cumsum(~mask, axis=axis)  # number of outside pixels at index <= i
    n = mask.shape[axis]
    idx = np.arange(n).reshape((-1, 1) if axis == 0 else (1, -1))
    ref = np.asarray(ref)
    if axis == 0:
        o_ref = outside[ref, np.arange(mask.shape[1])] if ref.ndim else outside[int(ref)][None, :]
        m_ref = mask[ref, np.arange(mask.shape[1])] if ref.ndim else mask[int(ref)][None, :]
        ref_b = ref[None, :] if ref.ndim else ref
    else:
        o_ref = (outside[np.arange(mask.shape[0]), ref] if ref.ndim else outside[:, int(ref)])[:, None]
        m_ref = (mask[np.arange(mask.shape[0]), ref] if ref.ndim else mask[:, int(ref)])[:, None]
        ref_b = ref[:, None] if ref.ndim else ref
    # outside count over the closed segment [min(ref, i), max(ref, i)]
    lo_is_ref = idx >= ref_b
    count = np.where(lo_is_ref, outside - o_ref + (~m_ref), o_ref - outside + (~mask))
    return (count == 0) & mask


def _two_path(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, start: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 2 on the full grid; returns (depth with NaN where unreached, reached mask)."""
    cx, cy = start
    cum_x = _cumtrapz(gx, axis=1)  # along rows
    cum_y = _cumtrapz(gy, axis=0)  # along columns
    # path 1: along row cy to column x, then along column x to row y
    z1 = (cum_x[cy] - cum_x[cy, cx])[None, :] + (cum_y - cum_y[cy][None, :])
    # path 2: along column cx to row y, then along row y to column x
    z2 = (cum_y[:, cx] - cum_y[cy, cx])[:, None] + (cum_x - cum_x[:, cx][:, None])
    row_ok = _segment_inside(mask[cy:cy + 1], cx, axis=1)[0]          # (W,) row cy from cx
    col_ok = _segment_inside(mask[:, cx:cx + 1], cy, axis=0)[:, 0]      # (H,) column cx from cy
    ok1 = row_ok[None, :] & _segment_inside(mask, cy, axis=0)
    ok2 = col_ok[:, None] & _segment_inside(mask, cx, axis=1)
    both = ok1 & ok2
    depth = np.full(mask.shape, np.nan)
    depth[both] = 0.5 * (z1[both] + z2[both])
    only1 = ok1 & ~ok2
    only2 = ok2 & ~ok1
    depth[only1] = z1[only1]
    depth[only2] = z2[only2]
    return depth, ok1 | ok2


# ----------------------------------------------------------------------------- least squares


def _edge_targets(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray):
    """Edge weights (1 inside, 0 else), and the normal-equation RHS D^T b on the full grid."""
    ex = mask[:, :-1] & mask[:, 1:]
    ey = mask[:-1, :] & mask[1:, :]
    tx = np.where(ex, 0.5 * (gx[:, :-1] + gx[:, 1:]), 0.0)
    ty = np.where(ey, 0.5 * (gy[:-1, :] + gy[1:, :]), 0.0)
    rhs = np.zeros(mask.shape)
    rhs[:, 1:] += tx      # edge residual z_j - z_i - t: +t at j (right / lower pixel), -t at i
    rhs[:, :-1] -= tx
    rhs[1:, :] += ty
    rhs[:-1, :] -= ty
    return ex.astype(np.float64), ey.astype(np.float64), rhs


def _grid_operator(wx: np.ndarray, wy: np.ndarray, extra: np.ndarray) -> tuple[sp.dia_matrix, np.ndarray]:
    """Weighted grid Laplacian + diag(extra) on the whole (h, w) grid, as a 5-diagonal matrix.

    wx (h, w-1): weight of edge (y, x)-(y, x+1); wy (h-1, w): of (y, x)-(y+1, x). Pixels with no
    edges are decoupled by their ``extra`` diagonal. Returns (matrix, diagonal).
    """
    h, w = extra.shape
    n = h * w
    wxf = np.zeros((h, w))
    wxf[:, :-1] = wx
    wyf = np.zeros((h, w))
    wyf[:-1, :] = wy
    diag = extra.copy()
    diag[:, :-1] += wx
    diag[:, 1:] += wx
    diag[:-1, :] += wy
    diag[1:, :] += wy
    wxf = wxf.ravel()
    wyf = wyf.ravel()
    data = np.zeros((5, n))
    # dia convention: data[k, j] = A[j - offset_k, j]
    data[0, :n - w] = -wyf[:n - w]          # offset -w: A[j + w, j] = edge (j, j + w)
    data[1, :n - 1] = -wxf[:n - 1]          # offset -1: A[j + 1, j]
    data[2] = diag.ravel()
    data[3, 1:] = -wxf[:n - 1]              # offset +1: A[j - 1, j] = edge (j - 1, j)
    data[4, w:] = -wyf[:n - w]              # offset +w
    return sp.dia_matrix((data, [-w, -1, 0, 1, w]), shape=(n, n)), diag.ravel()


class _Multigrid:
    """Aggregation multigrid V-cycle on a grid (2x2 blocks, piecewise-constant transfer).

    With piecewise-constant prolongation the Galerkin coarse operator P^T A P is again a grid
    Laplacian whose edge weights count the fine edges between two blocks, plus the block sums of
    the diagonal extras, so every level is assembled directly (no sparse products, no index
    arrays). The coarse correction is over-relaxed by ``scale`` (the usual fix of unsmoothed
    aggregation); symmetric damped-Jacobi smoothing keeps it a valid CG preconditioner.
    """

    def __init__(self, mask: np.ndarray, wx: np.ndarray, wy: np.ndarray, extra: np.ndarray,
                 min_size: int = 600, omega: float = 0.8, scale: float = 1.6):
        self.omega, self.scale = omega, scale
        self.levels: list[tuple[sp.dia_matrix, np.ndarray, tuple[int, int], np.ndarray]] = []
        while True:
            h, w = extra.shape
            a, diag = _grid_operator(wx, wy, extra)
            if not self.levels:
                self.fine = a
            # the preconditioner runs in float32 (half the memory traffic; CG stays float64)
            a = sp.dia_matrix((a.data.astype(np.float32), a.offsets), shape=a.shape)
            self.levels.append((a, (1.0 / diag).astype(np.float32), (h, w), mask.ravel().astype(np.float32)))
            if h * w <= min_size or min(h, w) < 4:
                break
            hp, wp = h + h % 2, w + w % 2
            mp = np.zeros((hp, wp), bool)
            mp[:h, :w] = mask
            wxp = np.zeros((hp, wp - 1))
            wxp[:h, :w - 1] = wx
            wyp = np.zeros((hp - 1, wp))
            wyp[:h - 1, :w] = wy
            ep = np.zeros((hp, wp))
            ep[:h, :w] = np.where(mask, extra, 0.0)   # only active pixels are prolonged into
            mask = mp.reshape(hp // 2, 2, wp // 2, 2).any(axis=(1, 3))
            wx = (wxp[0::2, 1::2] + wxp[1::2, 1::2])[:, :wp // 2 - 1]
            wy = (wyp[1::2, 0::2] + wyp[1::2, 1::2])[:hp // 2 - 1, :]
            extra = ep.reshape(hp // 2, 2, wp // 2, 2).sum(axis=(1, 3)) + (~mask)
        self.coarse = spla.splu(self.levels[-1][0].astype(np.float64).tocsc())

    @staticmethod
    def _restrict(r: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        h, w = shape
        rr = np.zeros((h + h % 2, w + w % 2), r.dtype)
        rr[:h, :w] = r.reshape(h, w)
        return (rr[0::2, 0::2] + rr[1::2, 0::2] + rr[0::2, 1::2] + rr[1::2, 1::2]).ravel()

    @staticmethod
    def _prolong(e: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        h, w = shape
        hc, wc = (h + 1) // 2, (w + 1) // 2
        big = np.repeat(np.repeat(e.reshape(hc, wc), 2, axis=0), 2, axis=1)
        return big[:h, :w].ravel()

    def _cycle(self, level: int, r: np.ndarray) -> np.ndarray:
        a, dinv, shape, active = self.levels[level]
        if level == len(self.levels) - 1:
            return self.coarse.solve(r.astype(np.float64)).astype(np.float32)
        x = np.float32(self.omega) * dinv * r
        rc = self._restrict((r - a @ x) * active, shape)
        x += (self.scale * self._prolong(self._cycle(level + 1, rc), shape)) * active
        x += np.float32(self.omega) * dinv * (r - a @ x)
        return x

    def __call__(self, r: np.ndarray) -> np.ndarray:
        return self._cycle(0, r.astype(np.float32)).astype(np.float64)


def _pcg(a: sp.csr_matrix, b: np.ndarray, x0: np.ndarray, precond, rtol: float, maxiter: int) -> tuple[np.ndarray, int]:
    """Preconditioned conjugate gradients (symmetric preconditioner), relative residual stop."""
    x = x0.copy()
    r = b - a @ x
    bnorm = np.linalg.norm(b) or 1.0
    z = precond(r)
    p = z.copy()
    rz = r @ z
    for it in range(1, maxiter + 1):
        if np.linalg.norm(r) <= rtol * bnorm:
            return x, it - 1
        ap = a @ p
        alpha = rz / (p @ ap)
        x += alpha * p
        r -= alpha * ap
        z = precond(r)
        rz_new = r @ z
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x, maxiter


def _least_squares(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, start: tuple[int, int],
                   x0: np.ndarray | None, rtol: float, maxiter: int) -> tuple[np.ndarray, int]:
    # work on the bounding box of the mask; pixels outside the mask are decoupled unknowns
    # (no edges, unit diagonal, zero right-hand side), so they stay 0 and cost one multiply
    rows = np.flatnonzero(mask.any(1))
    cols = np.flatnonzero(mask.any(0))
    box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    m = mask[box]
    sx, sy = start[0] - cols[0], start[1] - rows[0]
    wx, wy, b = _edge_targets(gx[box], gy[box], m)
    # one unit penalty per connected component fixes its constant (the start pixel for its own)
    labels, n_comp = ndi.label(m)
    extra = (~m).astype(np.float64)
    extra[sy, sx] = 1.0
    anchors_yx = [(sy, sx)]
    if n_comp > 1:
        start_label = labels[sy, sx]
        first = ndi.minimum_position(labels, labels, index=np.arange(1, n_comp + 1))
        for lab, pos in zip(range(1, n_comp + 1), first):
            if lab != start_label:
                extra[pos] = 1.0
                anchors_yx.append(pos)
    mg = _Multigrid(m, wx, wy, extra)
    a = mg.fine
    guess = np.zeros(m.size) if x0 is None else np.where(m, np.nan_to_num(x0[box]), 0.0).ravel()
    z, iters = _pcg(a, b.ravel(), guess, mg, rtol, maxiter)
    zf = z.reshape(m.shape)
    # exact zero at every component's anchor (CG leaves ~rtol there)
    offsets = np.zeros(n_comp + 1)
    for yx in anchors_yx:
        offsets[labels[yx]] = zf[yx]
    zf = zf - offsets[labels]
    depth = np.full(mask.shape, np.nan)
    depth[box] = np.where(m, zf, np.nan)
    return depth, iters


def integrate(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, method: Method = "least_squares",
              start: tuple[int, int] | None = None, rtol: float = 1e-4, maxiter: int = 200) -> Integration:
    """Integrate a gradient field into depth.

    Parameters
    ----------
    gx, gy : (H, W) gradient, mm per pixel of the frame (d depth / dx, d depth / dy).
    mask : (H, W) bool, the finger region. Non-finite gradient pixels are dropped from it.
    method : "two_path" (paper Algorithm 2) or "least_squares" (masked Poisson, multigrid PCG).
    start : (x, y) start pixel; default :func:`find_start_point` (minimum |g|).
    rtol, maxiter : CG stopping rule (relative residual of the normal equations).

    Returns
    -------
    Integration with float32 depth in mm (0 at the start point, NaN outside the mask).

    Example
    -------
    >>> yy, xx = np.mgrid[:64, :64]
    >>> z = 0.001 * ((xx - 32.0) ** 2 + (yy - 32.0) ** 2)
    >>> gy, gx = np.gradient(z)
    >>> r = integrate(gx, gy, np.ones_like(z, bool), "least_squares", start=(32, 32))
    >>> bool(np.nanmax(np.abs(r.depth - z)) < 1e-3)
    True
    """
    if method not in ("two_path", "least_squares"):
        raise ValueError(f"unknown integration method {method!r}")
    gx, gy, mask = _clean(np.asarray(gx), np.asarray(gy), mask)
    if start is None:
        start = find_start_point(gx, gy, mask)
    start = (int(start[0]), int(start[1]))
    if not mask[start[1], start[0]]:
        raise ValueError(f"start point {start} is outside the mask")
    depth2, reached = _two_path(gx, gy, mask, start)
    unreached = int((mask & ~reached).sum())
    if method == "two_path":
        if unreached:
            ls, _ = _least_squares(gx, gy, mask, start, depth2, rtol, maxiter)
            fill = mask & ~reached
            depth2[fill] = ls[fill]
        depth2[~mask] = np.nan
        return Integration(depth2.astype(np.float32), start, "two_path", 0, unreached)
    guess = np.where(reached, depth2, 0.0)
    depth, iters = _least_squares(gx, gy, mask, start, guess, rtol, maxiter)
    return Integration(depth.astype(np.float32), start, "least_squares", iters, unreached)
