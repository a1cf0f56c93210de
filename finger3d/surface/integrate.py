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
  solved by conjugate gradients preconditioned with a geometric multigrid V-cycle (Galerkin
  coarse operators, bilinear transfer), warm-started from the two-path depth. The additive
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


def _laplacian_system(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, index: np.ndarray):
    """Normal equations L z = D^T b of the trapezoid least-squares problem on mask pixels."""
    n = int(mask.sum())
    rows, cols, rhs_parts = [], [], []
    b = np.zeros(n)
    deg = np.zeros(n)
    for axis, g in ((1, gx), (0, gy)):
        if axis == 1:
            e = mask[:, :-1] & mask[:, 1:]
            i = index[:, :-1][e]
            j = index[:, 1:][e]
            t = 0.5 * (g[:, :-1][e] + g[:, 1:][e])
        else:
            e = mask[:-1, :] & mask[1:, :]
            i = index[:-1, :][e]
            j = index[1:, :][e]
            t = 0.5 * (g[:-1, :][e] + g[1:, :][e])
        # edge residual z_j - z_i - t ; D^T b: +t at j, -t at i
        b += np.bincount(j, weights=t, minlength=n) - np.bincount(i, weights=t, minlength=n)
        deg += np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
        rows.append(i)
        cols.append(j)
    i = np.concatenate(rows)
    j = np.concatenate(cols)
    data = -np.ones(2 * i.size)
    lap = sp.csr_matrix((np.concatenate([data, deg]),
                         (np.concatenate([i, j, np.arange(n)]), np.concatenate([j, i, np.arange(n)]))),
                        shape=(n, n))
    return lap, b


def _interp_1d(n_fine: int) -> sp.csr_matrix:
    """Linear interpolation from a grid of ceil(n/2)+1 coarse nodes (spacing 2) to n fine nodes."""
    n_coarse = n_fine // 2 + 1
    f = np.arange(n_fine)
    c0 = f // 2
    odd = (f % 2).astype(float)
    rows = np.concatenate([f, f])
    cols = np.concatenate([c0, np.minimum(c0 + 1, n_coarse - 1)])
    vals = np.concatenate([1.0 - 0.5 * odd, 0.5 * odd])
    m = sp.csr_matrix((vals, (rows, cols)), shape=(n_fine, n_coarse))
    m.eliminate_zeros()
    return m


class _Multigrid:
    """Geometric multigrid V-cycle for a masked grid operator (Galerkin, bilinear transfer)."""

    def __init__(self, a: sp.csr_matrix, mask: np.ndarray, min_size: int = 1500, sweeps: int = 2,
                 omega: float = 0.85):
        self.levels: list[tuple[sp.csr_matrix, np.ndarray, sp.csr_matrix | None]] = []
        self.sweeps = sweeps
        self.omega = omega
        while True:
            dinv = 1.0 / a.diagonal()
            if a.shape[0] <= min_size or min(mask.shape) < 4:
                self.levels.append((a, dinv, None))
                break
            h, w = mask.shape
            p_full = sp.kron(_interp_1d(h), _interp_1d(w), format="csr")
            p = p_full[mask.ravel()]
            used = np.asarray(p.getnnz(axis=0) > 0)
            p = p[:, used].tocsr()
            self.levels.append((a, dinv, p))
            a = (p.T @ a @ p).tocsr()
            mask = used.reshape(h // 2 + 1, w // 2 + 1)
        a_c = self.levels[-1][0]
        self.coarse = spla.splu((a_c + sp.identity(a_c.shape[0]) * 1e-10 * a_c.diagonal().mean()).tocsc())

    def _cycle(self, level: int, r: np.ndarray) -> np.ndarray:
        a, dinv, p = self.levels[level]
        if p is None:
            return self.coarse.solve(r)
        x = self.omega * dinv * r
        for _ in range(self.sweeps - 1):
            x += self.omega * dinv * (r - a @ x)
        x += p @ self._cycle(level + 1, p.T @ (r - a @ x))
        for _ in range(self.sweeps):
            x += self.omega * dinv * (r - a @ x)
        return x

    def __call__(self, r: np.ndarray) -> np.ndarray:
        return self._cycle(0, r)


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
    index = np.full(mask.shape, -1, dtype=np.int64)
    index[mask] = np.arange(int(mask.sum()))
    lap, b = _laplacian_system(gx, gy, mask, index)
    # one unit penalty per connected component fixes its constant (the start pixel for its own)
    labels, n_comp = ndi.label(mask)
    anchors = [index[start[1], start[0]]]
    if n_comp > 1:
        start_label = labels[start[1], start[0]]
        for lab in range(1, n_comp + 1):
            if lab != start_label:
                anchors.append(int(index[labels == lab][0]))
    diag = np.zeros(lap.shape[0])
    diag[anchors] = 1.0
    a = (lap + sp.diags(diag)).tocsr()
    mg = _Multigrid(a, mask)
    guess = np.zeros(lap.shape[0]) if x0 is None else np.nan_to_num(x0[mask])
    z, iters = _pcg(a, b, guess, mg, rtol, maxiter)
    if n_comp > 1:  # exact zero at every component's anchor (CG leaves ~rtol there)
        comp = labels[mask]
        offsets = np.zeros(n_comp + 1)
        offsets[comp[anchors]] = z[anchors]
        z -= offsets[comp]
    else:
        z -= z[anchors[0]]
    depth = np.full(mask.shape, np.nan)
    depth[mask] = z
    return depth, iters


def integrate(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, method: Method = "least_squares",
              start: tuple[int, int] | None = None, rtol: float = 1e-6, maxiter: int = 200) -> Integration:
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
