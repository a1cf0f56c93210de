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
  depth, all in float32 (residuals formed edge by edge, see :func:`_least_squares`). The
  additive constant is fixed by a unit penalty on the start pixel, which leaves the
  least-squares solution unchanged except for that constant (depth exactly 0 at the start).

``resolution_divisor=k`` solves either on a grid k times coarser and brings the depth back with
a second-order interpolation (:func:`_integrate_coarse`): the pipeline's default for the
network's gradient, which has no detail below its 8 px cells.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import scipy.ndimage as ndi
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..units import PIXEL_MM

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


def find_start_point(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, erode_px: int = 3,
                     smooth_px: float = 10.0, inner_fraction: float = 0.25,
                     centroid_row: bool = False) -> tuple[int, int]:
    """Integration start point (paper: the minimum of |g| inside the mask), as (x, y) pixels.

    |g|^2 is first averaged inside the mask with a Gaussian of ``smooth_px`` pixels (about one
    ridge period of the preprocessed frame; 0 = the paper's single-pixel minimum), so that the
    point is the apex of the surface rather than a pixel where a noisy estimate happens to pass
    through zero: the depth is 0 there and the unwarps start there. On the held-out synthetic
    set with the network's gradients the single-pixel minimum moved with tiny mask changes and
    added 0.15-0.3 mm to the depth RMSE re-zeroed at the start point (the error after the best
    constant offset was unchanged).
    The search keeps to pixels farther from the mask's edge (or the image border) than
    ``erode_px`` and than ``inner_fraction`` of the largest such distance (the finger's
    half-width; to within the 4x coarser search grid and the final 5 px pixel refinement),
    unless that would leave nothing: the border gradient is unreliable and the
    integration error is largest there, and along a cylindrical finger |g| is near 0 on the
    whole centre line, down to the flat cut base (with the true gradient of sample finger 2,
    front, the start fell there, 8 px from the edge, and offset the whole re-zeroed depth by
    0.0036 mm). On the nine sample views (front and 45 deg side) the true apex lies 0.66-0.95
    half-widths inside, well clear of the 0.25 default.
    ``centroid_row`` (with ``smooth_px`` and ``inner_fraction`` > 0; ignored otherwise): search
    only the (coarse) row through the centroid of those inner pixels,
    i.e. the point of the finger's centre line halfway along the finger (``IntegrationConfig``
    start "centre_line", the pipeline's default). Along a finger |g| is near 0 on the whole
    centre line, so the plain minimum lands anywhere along it (on the held-out synthetic set a
    mean 57 px from the centroid row, sd 74 px), and the depth's zero goes with it: an error of
    the whole finger's tilt (its pitch, which ridges barely show) then adds its full value at
    that row to every pixel. At the centroid row a tilt error averages to zero over the finger;
    the network's depth RMSE re-zeroed at the start point fell from 0.516 / 0.540 to 0.445 /
    0.461 mm (front / side) with the shape unchanged (after the best offset: 0.408 / 0.416; on
    24 more fingers 0.418 / 0.502 -> 0.436 / 0.453, the fronts 4% worse).
    Non-finite gradients are never chosen. Ties go to the first pixel in row-major order.
    """
    mask = np.asarray(mask, bool)
    if not mask.any():
        raise ValueError("empty mask: no start point")
    gx = np.asarray(gx, np.float32)
    gy = np.asarray(gy, np.float32)
    mag = cv2.multiply(gx, gx)
    mag += cv2.multiply(gy, gy)
    cv2.patchNaNs(mag, np.inf)
    finite = mask & np.isfinite(mag)
    if smooth_px > 0 and inner_fraction > 0:
        # the apex: minimum of the smoothed |g|^2 over the inner cells of a 4x coarser grid,
        # then the pixel minimum within 5 px of that cell's centre
        mean, full, (fx, fy) = _smoothed_mean(mag, finite, smooth_px)
        inner = _inner_region(full, erode_px, inner_fraction, fx)
        search = full.astype(bool) if inner is None else inner
        if centroid_row:
            search = _centroid_row(search)
        _, _, (c, r), _ = cv2.minMaxLoc(mean, search.view(np.uint8))
        c, r = min(mag.shape[1] - 1, int((c + 0.5) * fx)), min(mag.shape[0] - 1, int((r + 0.5) * fy))
        return _refine(mag, finite, c, r, 5)
    inner = _inner_region(mask.view(np.uint8), erode_px, 0.0 if smooth_px > 0 else inner_fraction)
    search = finite if inner is None else inner & finite
    if not search.any():
        search = finite
    if smooth_px > 0:
        # border rule only (e.g. the rotated apex, which may lie near the visible edge): the
        # smoothed minimum brought back to full resolution, then the pixel minimum within 4 px
        mean, _, _ = _smoothed_mean(mag, finite, smooth_px)
        smooth = cv2.resize(mean, (mag.shape[1], mag.shape[0]), interpolation=cv2.INTER_LINEAR)
        smooth[~finite] = np.inf
        _, _, (c, r), _ = cv2.minMaxLoc(smooth, search.view(np.uint8))
        return _refine(mag, search, c, r, 4)
    # first minimum in row-major order over the search region (one OpenCV pass)
    _, _, (c, r), _ = cv2.minMaxLoc(mag, search.view(np.uint8))
    return int(c), int(r)


def _centroid_row(region: np.ndarray) -> np.ndarray:
    """``region`` kept on the row of its centroid only (the nearest row that has pixels)."""
    ys = np.nonzero(region.any(1))[0]
    centre = np.nonzero(region)[0].mean()
    row = int(ys[np.argmin(np.abs(ys - centre))])
    out = np.zeros_like(region)
    out[row] = region[row]
    return out


def _refine(mag: np.ndarray, search: np.ndarray, c: int, r: int, radius: int) -> tuple[int, int]:
    """(x, y) of the minimum of ``mag`` over ``search`` within ``radius`` px of (c, r)."""
    y0, x0 = max(0, r - radius), max(0, c - radius)
    window = (slice(y0, r + radius + 1), slice(x0, c + radius + 1))
    if not search[window].any():
        return int(c), int(r)
    _, _, (c, r), _ = cv2.minMaxLoc(mag[window], search[window].view(np.uint8))
    return int(c + x0), int(r + y0)


def _inner_region(region_u8: np.ndarray, min_px: float, fraction: float,
                  px: float = 1.0) -> np.ndarray | None:
    """Pixels of ``region_u8`` farther than ``min_px`` and than ``fraction`` of the largest such
    distance from its edge or the image border (``px`` = fine px per pixel here); None if none."""
    if min_px <= 0 and fraction <= 0:
        return region_u8.astype(bool)
    if fraction <= 0:        # the border rule alone: erosion by a 3x3 cross, min_px times
        kernel = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
        keep = cv2.erode(region_u8, kernel, iterations=int(round(min_px / px)),
                         borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
        return keep if keep.any() else None
    padded = cv2.copyMakeBorder(region_u8, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, 3)[1:-1, 1:-1]
    dist *= np.float32(px)
    keep = dist > max(float(min_px), fraction * float(dist.max()))
    return keep if keep.any() else None


def _smoothed_mean(mag: np.ndarray, finite: np.ndarray, smooth_px: float
                   ) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """Gaussian mean (``smooth_px`` fine px) of ``mag`` over ``finite`` (normalised convolution)
    on a grid 4x coarser (a 10 px Gaussian needs no finer one; 1e30 where nothing is near),
    the coarse cells lying wholly in ``finite`` (uint8), and the fine px per coarse px (x, y)."""
    h, w = mag.shape
    coarse = (max(1, w // 4), max(1, h // 4))
    fx, fy = w / coarse[0], h / coarse[1]
    num = cv2.resize(np.where(finite, mag, np.float32(0)), coarse, interpolation=cv2.INTER_AREA)
    den = cv2.resize(finite.view(np.uint8).astype(np.float32), coarse, interpolation=cv2.INTER_AREA)
    full = (den > 0.999).view(np.uint8)
    num = cv2.GaussianBlur(num, (0, 0), smooth_px / fx)
    den = cv2.GaussianBlur(den, (0, 0), smooth_px / fx)
    mean = np.divide(num, den, out=np.full_like(num, np.float32(1e30)), where=den > 1e-6)
    return mean, full, (fx, fy)


def _cumtrapz(g: np.ndarray, axis: int) -> np.ndarray:
    """Cumulative trapezoid sum along ``axis`` (unit steps), 0 at index 0 (dtype of g).

    sum_{k=1..i} (g_k + g_{k-1}) / 2 = cumsum(g)_i - (g_i + g_0) / 2: one cumulative sum, read
    off OpenCV's float64 integral image (a difference of two of its rows or columns; several
    times faster than ``np.cumsum``).
    """
    g = np.ascontiguousarray(g)
    total = cv2.integral(g, sdepth=cv2.CV_64F)
    other = total[:-1, 1:] if axis == 1 else total[1:, :-1]
    out = cv2.subtract(total[1:, 1:], other,
                       dtype=cv2.CV_32F if g.dtype == np.float32 else cv2.CV_64F)
    out -= 0.5 * g
    out -= 0.5 * (g[:1] if axis == 0 else g[:, :1])
    return out


def _run_bounds(mask: np.ndarray, ref: int) -> tuple[np.ndarray, np.ndarray]:
    """First and last row of the run of ``mask`` that contains row ``ref``, for every column.

    A straight vertical segment from row ``ref`` to row y stays inside the mask iff
    lo <= y <= hi. Columns where (ref, x) is outside get an empty run (lo > hi).
    """
    h = mask.shape[0]
    up = ~mask[ref::-1]                       # rows ref, ref-1, ..., 0
    down = ~mask[ref:]                        # rows ref, ref+1, ..., h-1
    k_up = np.where(up.any(0), up.argmax(0), ref + 1)
    k_down = np.where(down.any(0), down.argmax(0), h - ref)
    return ref - k_up + 1, ref + k_down - 1


def _two_path(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, start: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 2 on the full grid; returns (depth, reached mask); depth is meaningless where
    not reached.

    Path 1 runs along row c_y to column x, then along column x; path 2 along column c_x to row
    y, then along row y. A path is usable where its two straight segments stay inside the mask
    (run bounds per column / row); where both are, the depth is their mean.
    """
    cx, cy = start
    h, w = mask.shape
    cum_x = _cumtrapz(gx, axis=1)  # along rows
    cum_y = _cumtrapz(gy, axis=0)  # along columns
    # z1 = cum_y + row1[x], z2 = cum_x + col2[y]
    row1 = cum_x[cy] - cum_x[cy, cx] - cum_y[cy]
    col2 = cum_y[:, cx] - cum_y[cy, cx] - cum_x[:, cx]
    # reachability: path 1 needs row cy inside from cx to x, then column x inside from cy to y
    r_lo, r_hi = _run_bounds(mask[cy:cy + 1, :].T, cx)        # run of row cy through cx (scalars)
    c_lo, c_hi = _run_bounds(mask[:, cx:cx + 1], cy)          # run of column cx through cy
    lo1, hi1 = _run_bounds(mask, cy)                          # per column x
    lo2, hi2 = _run_bounds(mask.T, cx)                        # per row y
    xs = np.arange(w)
    ys = np.arange(h)
    lo1 = np.where((xs >= r_lo[0]) & (xs <= r_hi[0]), lo1, h)
    lo2 = np.where((ys >= c_lo[0]) & (ys <= c_hi[0]), lo2, w)
    ok1 = (ys[:, None] >= lo1[None, :]) & (ys[:, None] <= hi1[None, :])
    ok2 = (xs[None, :] >= lo2[:, None]) & (xs[None, :] <= hi2[:, None])
    depth = cum_x + cum_y
    depth += row1[None, :]
    depth += col2[:, None]
    depth *= 0.5
    only1 = ok1 & ~ok2
    only2 = ok2 & ~ok1
    if only1.any():
        depth[only1] = (cum_y + row1[None, :])[only1]
    if only2.any():
        depth[only2] = (cum_x + col2[:, None])[only2]
    depth -= depth[cy, cx]             # exactly 0 at the start (the sums leave ~1e-16)
    return depth, ok1 | ok2


# ----------------------------------------------------------------------------- least squares


def _edge_weights(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """float32 weights of the 4-neighbour edges inside ``mask``: (h, w-1) along x, (h-1, w) along y."""
    wx = (mask[:, :-1] & mask[:, 1:]).astype(np.float32)
    wy = (mask[:-1, :] & mask[1:, :]).astype(np.float32)
    return wx, wy


def _divergence(fx: np.ndarray, fy: np.ndarray, shape: tuple[int, int], dtype=np.float64) -> np.ndarray:
    """D^T of edge values: +f at the right / lower pixel of each edge, -f at the left / upper one."""
    out = np.zeros(shape, dtype)
    out[:, 1:] += fx
    out[:, :-1] -= fx
    out[1:, :] += fy
    out[:-1, :] -= fy
    return out


def _edge_targets(gx: np.ndarray, gy: np.ndarray, wx: np.ndarray, wy: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Edge targets t = z_j - z_i from the gradient (dtype of g), 0 on edges outside the mask.

    Four-point rule t = (13 (g_i + g_j) - g_h - g_k) / 24 (h before i, k after j on the same
    line): the trapezoid rule with its end correction -(g'_j - g'_i) / 12, exact for cubic
    gradients, where both outer neighbours are inside the mask; the trapezoid (g_i + g_j) / 2
    elsewhere. On the steep rim of a finger (|g| up to 5 mm/px, fast-changing) the trapezoid's
    error there would otherwise spread through the least-squares solution into the interior.
    """
    return _axis_targets(gx, wx, 1), _axis_targets(gy, wy, 0)


def _axis_targets(g: np.ndarray, wedge: np.ndarray, axis: int) -> np.ndarray:
    """Targets of the edges along ``axis`` (0 = y, 1 = x); ``wedge`` is 1 on edges in the mask."""
    g = np.moveaxis(g, axis, -1)
    w = np.moveaxis(wedge, axis, -1)
    t = g[..., :-1] + g[..., 1:]
    t *= 0.5
    if g.shape[-1] >= 4:
        # edge e joins samples e, e+1; its outer neighbours e-1, e+2 exist for e = 1 .. n-3
        inner = (w[..., 1:-1] > 0) & (w[..., :-2] > 0) & (w[..., 2:] > 0)
        corr = g[..., 1:-2] + g[..., 2:-1]
        corr -= g[..., :-3]
        corr -= g[..., 3:]
        corr *= 1.0 / 24.0
        # (13 (a + b) - h - k) / 24 = (a + b) / 2 + ((a + b) - h - k) / 24
        t[..., 1:-1] += np.where(inner, corr, 0).astype(t.dtype, copy=False)
    t *= w
    return np.moveaxis(t, -1, axis)


_NEIGHBOURS = -np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], np.float32)   # minus 4-neighbour sum


class _Level:
    """One grid level of the multigrid hierarchy: masked weighted Laplacian, matrix-free.

    wx (h, w-1), wy (h-1, w): edge weights (float32); ``anchors`` (flat indices, weights): the
    unit penalties that fix the constants; ``active``: pixels with unknowns. Every vector the
    solver handles is 0 at inactive pixels, so their unit diagonal never needs applying.
    ``unit_weights``: wx, wy are exactly the "both ends active" indicators (finest level).
    """

    def __init__(self, active: np.ndarray, wx: np.ndarray, wy: np.ndarray,
                 anchor_idx: np.ndarray, anchor_w: np.ndarray, omega: float,
                 unit_weights: bool = False):
        self.active, self.wx, self.wy = active, wx, wy
        self.active_f = active.astype(np.float32)
        self.unit_weights = unit_weights
        self.anchor_idx, self.anchor_w = anchor_idx, anchor_w
        self.shape = active.shape
        diag = np.zeros(active.shape, np.float32)
        diag[:, :-1] += wx
        diag[:, 1:] += wx
        diag[:-1, :] += wy
        diag[1:, :] += wy
        np.add.at(diag.ravel(), anchor_idx, anchor_w)
        diag[~active] = 1.0
        self.diag = diag
        self.jacobi = (np.float32(omega) / diag) * active          # damped Jacobi, 0 outside
        self.tx = np.empty(wx.shape, np.float32)                   # scratch edge buffers
        self.ty = np.empty(wy.shape, np.float32)

    def apply(self, z: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """A z (float32) for z = 0 at inactive pixels: D^T W D z + anchor penalties.

        With unit weights on all edges between active pixels (the finest level) this is
        diag * z minus the 4-neighbour sum (a cv2 filter; inactive neighbours hold 0), masked;
        with aggregated weights it is done by array slicing.
        """
        if self.unit_weights:
            out = cv2.filter2D(z, -1, _NEIGHBOURS, dst=out, borderType=cv2.BORDER_CONSTANT)
            out *= self.active_f
            cv2.accumulateProduct(self.diag, z, out)   # += diag * z (holds the anchor penalties)
            return out
        if out is None:
            out = np.empty(self.shape, np.float32)
        tx, ty = self.tx, self.ty
        np.subtract(z[:, :-1], z[:, 1:], out=tx)
        tx *= self.wx                          # w (z_i - z_j) on x edges
        np.subtract(z[:-1, :], z[1:, :], out=ty)
        ty *= self.wy
        out[:, -1] = 0.0
        out[:, :-1] = tx
        out[:, 1:] -= tx
        out[:-1, :] += ty
        out[1:, :] -= ty
        if self.anchor_idx.size:
            out.ravel()[self.anchor_idx] += self.anchor_w * z.ravel()[self.anchor_idx]
        return out

    def coarsen(self, omega: float) -> "_Level":
        """Galerkin coarse level of 2x2 aggregates (piecewise-constant transfer; even shape)."""
        h, w = self.shape
        rows = self.active[0::2] | self.active[1::2]
        active = rows[:, 0::2] | rows[:, 1::2]
        wx = self.wx[0::2, 1::2] + self.wx[1::2, 1::2]      # fine edges between adjacent blocks
        wy = self.wy[1::2, 0::2] + self.wy[1::2, 1::2]
        ay, ax = np.divmod(self.anchor_idx, w)
        return _Level(active, wx, wy, (ay // 2) * (w // 2) + ax // 2, self.anchor_w, omega)

    def matrix(self) -> sp.csc_matrix:
        """The level's matrix as a sparse float64 matrix (coarsest level); inactive pixels: identity."""
        h, w = self.shape
        n = h * w
        wx = np.zeros((h, w))
        wx[:, :-1] = self.wx
        wx = wx.ravel()[:n - 1]
        wy = self.wy.ravel().astype(np.float64)
        diagonals = [-wy, -wx, self.diag.ravel().astype(np.float64), -wx, -wy]
        offsets = [-w, -1, 0, 1, w]
        keep = [k for k, d in enumerate(diagonals) if d.size]       # 1-pixel-wide grids
        return sp.diags([diagonals[k] for k in keep], [offsets[k] for k in keep], shape=(n, n),
                        format="csc")


def _prolong(e: np.ndarray) -> np.ndarray:
    """Piecewise-constant prolongation: every coarse value to its 2x2 block (nearest 2x upsampling)."""
    return cv2.resize(e, (2 * e.shape[1], 2 * e.shape[0]), interpolation=cv2.INTER_NEAREST)


class _Multigrid:
    """Aggregation multigrid V-cycle on the (padded) bounding box, matrix-free, float32.

    With piecewise-constant prolongation the Galerkin coarse operator P^T A P is again a grid
    Laplacian whose edge weights count the fine edges between two blocks, plus the block sums of
    the anchor penalties, so every level is assembled directly by slicing. The coarse correction
    is over-relaxed by ``scale`` (the usual fix of unsmoothed aggregation); symmetric damped
    Jacobi pre- and post-smoothing keep the V-cycle a valid (symmetric) CG preconditioner.
    The coarsest level is solved by a sparse LU factorisation (SuperLU; a LAPACK banded
    Cholesky is faster single-threaded but stalls for seconds under a multi-threaded BLAS on a
    busy machine).
    """

    def __init__(self, fine: _Level, n_levels: int, omega: float = 0.8, scale: float = 1.6):
        self.scale = np.float32(scale)
        self.levels = [fine]
        for _ in range(n_levels - 1):
            self.levels.append(self.levels[-1].coarsen(omega))
        self.coarse = spla.splu(self.levels[-1].matrix())
        # the restriction is the 2x2 block *mean* (cv2.resize INTER_AREA, one fast pass): the
        # block sum / 4, so the coarse correction comes back / 4 (the cycle is linear) and the
        # prolongation weights carry the 4, with the over-relaxation and the target mask
        self.prolong_w = [np.float32(4.0) * self.scale * lv.active for lv in self.levels[:-1]]
        self.buffers = [np.empty(lv.shape, np.float32) for lv in self.levels[:-1]]

    def _cycle(self, k: int, r: np.ndarray) -> np.ndarray:
        lv = self.levels[k]
        if k == len(self.levels) - 1:
            return self.coarse.solve(r.ravel().astype(np.float64)).astype(np.float32).reshape(lv.shape)
        h, w = lv.shape
        x = cv2.multiply(lv.jacobi, r)                     # pre-smoothing (x = 0 before)
        res = lv.apply(x, out=self.buffers[k])
        cv2.subtract(r, res, dst=res)
        ec = self._cycle(k + 1, cv2.resize(res, (w // 2, h // 2), interpolation=cv2.INTER_AREA))
        cv2.accumulateProduct(_prolong(ec), self.prolong_w[k], x)
        res = lv.apply(x, out=res)                          # post-smoothing
        cv2.subtract(r, res, dst=res)
        cv2.accumulateProduct(res, lv.jacobi, x)
        return x

    def __call__(self, r: np.ndarray) -> np.ndarray:
        return self._cycle(0, r)


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """Inner product without BLAS (einsum): a multi-threaded BLAS on these ~10^5-element
    vectors spins for milliseconds per call on a busy machine; this is one single-thread pass."""
    return float(np.einsum("ij,ij->", a, b))


def _norm(a: np.ndarray) -> float:
    return float(np.sqrt(_dot(a, a)))


def _pcg(apply, b: np.ndarray, precond, tol: float, maxiter: int) -> tuple[np.ndarray, int]:
    """Preconditioned conjugate gradients from x = 0 (float32); stops at ||r|| <= tol.

    The residual is tested before each preconditioner call, so none is wasted on the last step.
    """
    x = np.zeros_like(b)
    if _norm(b) <= tol:
        return x, 0
    r = b.copy()
    z = precond(r)
    p = z.copy()
    rz = _dot(r, z)
    ap = np.empty_like(b)
    for it in range(1, maxiter + 1):
        apply(p, out=ap)
        alpha = rz / _dot(p, ap)
        cv2.scaleAdd(p, alpha, x, dst=x)                   # x += alpha p (one pass each)
        cv2.scaleAdd(ap, -alpha, r, dst=r)                 # r -= alpha A p
        if _norm(r) <= tol:
            break
        z = precond(r)
        rz_new = _dot(r, z)
        cv2.scaleAdd(p, rz_new / rz, z, dst=p)             # p = z + beta p
        rz = rz_new
    return x, it


def _n_levels(h: int, w: int, coarse_size: int) -> int:
    """Number of levels so that the coarsest grid has at most ``coarse_size`` pixels."""
    n = 1
    while -(-h // 2 ** (n - 1)) * -(-w // 2 ** (n - 1)) > coarse_size and min(h, w) >= 2 ** (n + 1):
        n += 1
    return n


def _anchors(mask: np.ndarray, start_yx: tuple[int, int]) -> tuple[list[tuple[int, int]], np.ndarray | None]:
    """One anchor pixel per 4-connected component: the start pixel for its own, the first pixel
    (row-major) for every other. Returns (anchors, labels or None when there is one component)."""
    n, labels = cv2.connectedComponents(mask.view(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    if n <= 2:
        return [start_yx], None
    own = labels[start_yx]
    first = ndi.minimum_position(labels, labels, index=np.arange(1, n))
    return [start_yx] + [tuple(int(v) for v in p) for lab, p in zip(range(1, n), first) if lab != own], labels


def _slope_weights(t: np.ndarray, slope_weight: float, pixel_mm: float) -> np.ndarray:
    """Edge weights 1 / (1 + slope_weight * s^2), s = t / pixel_mm the edge's target slope
    (dimensionless), float32."""
    f = t * np.float32(1.0 / pixel_mm)
    np.multiply(f, f, out=f)
    f *= np.float32(slope_weight)
    f += np.float32(1.0)
    return np.reciprocal(f, out=f)


def _least_squares(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, start_yx: tuple[int, int],
                   x0: np.ndarray | None, rtol: float, maxiter: int, n_levels: int,
                   slope_weight: float = 0.0, pixel_mm: float = 1.0) -> tuple[np.ndarray, int]:
    """Masked (weighted) Poisson solve on a work frame whose sides are multiples of
    2^(n_levels - 1).

    gx, gy: 0 outside ``mask`` (float32 used); x0: warm start (0 outside the mask) or None.
    float32 throughout: the residual of the normal equations is formed edge by edge,
    r = D^T W (t - D z) - anchor penalties, never as A z (4 z - neighbours would lose the
    small residual to rounding of the large depth); neighbouring depths differ by far less
    than themselves, so their float32 difference is exact (Sterbenz) and r is accurate to the
    rounding of the targets t. The correction is solved by multigrid PCG until the residual
    meets ``rtol`` relative to |D^T W t|.
    ``slope_weight`` > 0: W weighs each edge by 1 / (1 + slope_weight * s^2), s its target slope
    (target / ``pixel_mm``): the steep rim edges, whose targets carry the largest discretisation
    error, then pass less of it into the interior. 0: the plain Poisson problem (W = 1).
    Returns (depth float32, 0 at every component's anchor, meaningless outside; iterations).
    """
    h, w = mask.shape
    anchors, labels = _anchors(mask, start_yx)
    wx, wy = _edge_weights(mask)
    tx, ty = _edge_targets(np.asarray(gx, np.float32), np.asarray(gy, np.float32), wx, wy)
    if slope_weight > 0:
        fx, fy = _slope_weights(tx, slope_weight, pixel_mm), _slope_weights(ty, slope_weight, pixel_mm)
        wx *= fx
        wy *= fy
        b = _divergence(tx * fx, ty * fy, mask.shape, np.float32)
    else:
        b = _divergence(tx, ty, mask.shape, np.float32)
    tol = rtol * (_norm(b) or 1.0)
    anchor_idx = np.array([yy * w + xx for yy, xx in anchors], np.int64)
    anchor_w = np.ones(len(anchors), np.float32)
    fine = _Level(mask, wx, wy, anchor_idx, anchor_w, 0.8, unit_weights=slope_weight <= 0)
    z = np.zeros((h, w), np.float32) if x0 is None else np.asarray(x0, np.float32).copy()

    def residual(z: np.ndarray) -> np.ndarray:
        ex = z[:, 1:] - z[:, :-1]
        np.subtract(tx, ex, out=ex)
        ex *= wx
        ey = z[1:, :] - z[:-1, :]
        np.subtract(ty, ey, out=ey)
        ey *= wy
        r = _divergence(ex, ey, mask.shape, np.float32)
        r.ravel()[anchor_idx] -= anchor_w * z.ravel()[anchor_idx]
        return r

    iters = 0
    r = residual(z)
    mg = None
    for _ in range(4):      # refinement rounds; one is the rule, more a float32 safeguard
        if _norm(r) <= tol or iters >= maxiter:
            break
        mg = mg or _Multigrid(fine, n_levels)
        e, it = _pcg(fine.apply, r, mg, tol, maxiter - iters)
        iters += it
        z += e
        # residual of the correction, r - A e (e is small: A e in float32 is exact enough)
        if _norm(r - fine.apply(e)) <= tol:
            break
        r = residual(z)
    # exact zero at every component's anchor (CG leaves ~rtol there)
    if labels is None:
        z -= z[start_yx]
    else:
        offsets = np.zeros(int(labels.max()) + 1, np.float32)
        for yx in anchors:
            offsets[labels[yx]] = z[yx]
        z -= offsets[labels]
    return z, iters


def _work_frame(mask: np.ndarray, coarse_size: int | None = None
                ) -> tuple[tuple[int, int], tuple[int, int], int]:
    """Bounding box of ``mask`` padded for the multigrid: (origin y, x), (height, width), levels.

    ``coarse_size``: most unknowns of the coarsest (direct-solve) level; None = N^(2/3) / 4 for
    an N-pixel box, within 250-1000 (the sparse LU costs ~N_c^1.5, each V-cycle ~N).
    """
    rows = np.flatnonzero(mask.any(1))
    cols = np.flatnonzero(mask.any(0))
    bh, bw = int(rows[-1] + 1 - rows[0]), int(cols[-1] + 1 - cols[0])
    if coarse_size is None:
        coarse_size = int(min(1000, max(250, (bh * bw) ** (2 / 3) / 4)))
    n_levels = _n_levels(bh, bw, coarse_size)
    step = 2 ** (n_levels - 1)
    return (int(rows[0]), int(cols[0])), (-(-bh // step) * step, -(-bw // step) * step), n_levels


def _masked64(g: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """float64 copy of ``g`` inside ``mask``, 0 outside (the two-path sums and the residuals)."""
    out = np.zeros(g.shape)
    np.copyto(out, g, where=mask)
    return out


def _crop(a: np.ndarray, origin: tuple[int, int], shape: tuple[int, int], fill=0) -> np.ndarray:
    """``a`` in the work frame (``shape`` at ``origin``), ``fill`` beyond the image."""
    out = np.full(shape, fill, a.dtype)
    y0, x0 = origin
    part = a[y0:y0 + shape[0], x0:x0 + shape[1]]
    out[:part.shape[0], :part.shape[1]] = part
    return out


def integrate(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, method: Method = "least_squares",
              start: tuple[int, int] | None = None, rtol: float = 1e-3, maxiter: int = 200,
              resolution_divisor: int = 1, slope_weight: float = 0.3,
              pixel_mm: float = PIXEL_MM) -> Integration:
    """Integrate a gradient field into depth.

    Parameters
    ----------
    gx, gy : (H, W) gradient, mm per pixel of the frame (d depth / dx, d depth / dy).
    mask : (H, W) bool, the finger region. Non-finite gradient pixels are dropped from it.
    method : "two_path" (paper Algorithm 2) or "least_squares" (masked Poisson, multigrid PCG).
    start : (x, y) start pixel; default :func:`find_start_point` (minimum |g|).
    rtol, maxiter : CG stopping rule (relative residual of the normal equations). At 1e-3 the
        depth is within 0.0002 mm RMS (0.0006 mm max) of the converged solution on the
        network's gradient of a 640x480 view, ten times below the discretisation error with
        true gradients (tools/bench_geometry.py); 1e-4 costs 2-3 more iterations for nothing.
    resolution_divisor : k > 1 integrates on a grid k times coarser (:func:`_integrate_coarse`:
        block-mean gradient, depth brought back with a second-order interpolation), for a
        gradient field without detail below k px (the network's is bilinear from 8 px cells).
    slope_weight : least squares: each edge weighs 1 / (1 + slope_weight * s^2), s its slope
        (dimensionless, gradient / ``pixel_mm``); 0 = the plain Poisson problem. The steep rim's
        trapezoid targets are the least accurate: at 0.3 the true-gradient error without the
        3 px margin falls 0.0046 -> 0.0009 mm on the worst of the 9 sample views
        (tools/bench_geometry.py --sections synth).
    pixel_mm : mm per pixel of the frame (the preprocessed frame's by default), for the slope.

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
    mask = np.asarray(mask, bool)
    if not mask.any():
        raise ValueError("empty mask: nothing to integrate")
    if int(resolution_divisor) > 1:
        return _integrate_coarse(gx, gy, mask, method, start, rtol, maxiter, int(resolution_divisor),
                                 slope_weight, pixel_mm)
    # everything runs in the work frame: the mask's bounding box, padded for the multigrid
    origin, shape, n_levels = _work_frame(mask)
    gxw = _crop(np.asarray(gx), origin, shape)
    gyw = _crop(np.asarray(gy), origin, shape)
    m = _crop(mask, origin, shape, False)
    m &= np.isfinite(gxw)
    m &= np.isfinite(gyw)
    if start is None:   # same point as on the full frame: nothing outside the box is in the mask
        sx, sy = find_start_point(gxw, gyw, m)
        start = (sx + origin[1], sy + origin[0])
    start = (int(start[0]), int(start[1]))
    sy, sx = start[1] - origin[0], start[0] - origin[1]
    if not (0 <= sy < shape[0] and 0 <= sx < shape[1] and m[sy, sx]):
        raise ValueError(f"start point {start} is outside the mask")
    start_yx = (sy, sx)
    iters = 0
    if method == "two_path":       # float64 sums: the paper's method, exact to ~1e-12 mm
        gxw, gyw = _masked64(gxw, m), _masked64(gyw, m)
        depth2, reached = _two_path(gxw, gyw, m, (start_yx[1], start_yx[0]))
        unreached = int(np.count_nonzero(m & ~reached))
        if unreached:
            ls, _ = _least_squares(gxw, gyw, m, start_yx, np.where(reached, depth2, 0.0),
                                   rtol, maxiter, n_levels, slope_weight, pixel_mm)
            fill = m & ~reached
            depth2[fill] = ls[fill]
        z = depth2
    else:                          # float32 throughout (warm start, residuals, solve)
        gxw = np.where(m, np.asarray(gxw, np.float32), np.float32(0))
        gyw = np.where(m, np.asarray(gyw, np.float32), np.float32(0))
        depth2, reached = _two_path(gxw, gyw, m, (start_yx[1], start_yx[0]))
        unreached = int(np.count_nonzero(m & ~reached))
        depth2[~reached] = 0.0
        z, iters = _least_squares(gxw, gyw, m, start_yx, depth2, rtol, maxiter, n_levels,
                                  slope_weight, pixel_mm)
    depth = np.full(mask.shape, np.nan, np.float32)
    y0, x0 = origin
    view = depth[y0:y0 + shape[0], x0:x0 + shape[1]]
    view[...] = np.where(m, z, np.nan)[:view.shape[0], :view.shape[1]]
    return Integration(depth, start, method, iters, unreached)


def integrate_config(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, config) -> Integration:
    """:func:`integrate` with an :class:`~finger3d.config.IntegrationConfig` (method, start rule,
    CG tolerance, resolution divisor): the one call the pipeline and ``eval-recon`` share."""
    start = None
    if config.start == "centroid":
        start = _centroid_start(mask)
    elif config.start == "centre_line":
        start = _centre_line_start(gx, gy, mask)
    return integrate(gx, gy, mask, method=config.method, start=start, rtol=config.rtol,
                     maxiter=config.maxiter, resolution_divisor=config.resolution_divisor,
                     slope_weight=config.slope_weight)


def _centre_line_start(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray) -> tuple[int, int]:
    """:func:`find_start_point` with ``centroid_row`` on the mask's bounding box, (x, y) px."""
    x0, y0, w, h = cv2.boundingRect(np.asarray(mask, np.uint8))
    box = (slice(y0, y0 + h), slice(x0, x0 + w))
    m = np.asarray(mask, bool)[box]
    sx, sy = find_start_point(np.where(m, gx[box], np.float32(0)), np.where(m, gy[box], np.float32(0)),
                              m, centroid_row=True)
    return sx + x0, sy + y0


def _centroid_start(mask: np.ndarray) -> tuple[int, int]:
    """The in-mask pixel closest to the mask centroid, (x, y) px."""
    ys, xs = np.nonzero(mask)
    cx, cy = xs.mean(), ys.mean()
    i = int(np.argmin((xs - cx) ** 2 + (ys - cy) ** 2))
    return int(xs[i]), int(ys[i])


# ----------------------------------------------------------------------------- coarse grid


def _integrate_coarse(gx: np.ndarray, gy: np.ndarray, mask: np.ndarray, method: Method,
                      start: tuple[int, int] | None, rtol: float, maxiter: int, k: int,
                      slope_weight: float = 0.0, pixel_mm: float = PIXEL_MM) -> Integration:
    """:func:`integrate` on a grid ``k`` times coarser, depth returned at full resolution.

    Coarse cell (i, j) is the k x k block of fine pixels from (k i, k j) of the mask's bounding
    box, centred on fine pixel c = (k j + (k - 1) / 2, k i + (k - 1) / 2) there. It is in the
    coarse mask when any of its pixels is (so each fine mask pixel has its own block among its
    four bilinear neighbours); its gradient is the mean over those pixels, times k (mm per
    coarse px). Back on the fine grid, with bilinear weights w_c over the masked coarse
    neighbours c of pixel p, the depth is the trapezoid-corrected weighted mean

        z(p) = sum_c w_c (z_c + (g_c + g_p) . (p - c) / 2) / sum_c w_c

    (g in mm per fine px): exact for quadratic surfaces, smooth, and a second-order
    extrapolation at the border where some neighbours are outside the coarse mask. The start
    point is found on the fine gradient; the depth is re-zeroed there. NaN outside the mask.
    """
    gx = np.asarray(gx, np.float32)
    gy = np.asarray(gy, np.float32)
    h, w = mask.shape
    rows = np.flatnonzero(mask.any(1))       # the box of the mask (non-finite pixels are
    cols = np.flatnonzero(mask.any(0))       # dropped inside it)
    y0, x0 = int(rows[0]), int(cols[0])
    hc, wc = -(-(int(rows[-1]) + 1 - y0) // k), -(-(int(cols[-1]) + 1 - x0) // k)
    shape = (hc * k, wc * k)
    if y0 + shape[0] <= h and x0 + shape[1] <= w:               # work box, k-aligned
        box = (slice(y0, y0 + shape[0]), slice(x0, x0 + shape[1]))
        bgx, bgy, mb = gx[box], gy[box], mask[box].copy()
    else:
        bgx, bgy = _crop(gx, (y0, x0), shape), _crop(gy, (y0, x0), shape)
        mb = _crop(mask, (y0, x0), shape, False)
    mb &= np.isfinite(bgx)
    mb &= np.isfinite(bgy)
    if not mb.any():
        raise ValueError("empty mask: nothing to integrate")
    fgx = np.where(mb, bgx, np.float32(0))
    fgy = np.where(mb, bgy, np.float32(0))
    if start is None:   # the same point as on the whole frame (nothing outside is in the mask)
        sx, sy = find_start_point(fgx, fgy, mb)
        start = (sx + x0, sy + y0)
    start = (int(start[0]), int(start[1]))
    sy, sx = start[1] - y0, start[0] - x0
    if not (0 <= sy < shape[0] and 0 <= sx < shape[1] and mb[sy, sx]):
        raise ValueError(f"start point {start} is outside the mask")
    down = (wc, hc)
    count = cv2.resize(mb.view(np.uint8).astype(np.float32), down, interpolation=cv2.INTER_AREA)
    active = count > 0                                          # any fine pixel of the block
    a = active.astype(np.float32)
    inv = np.divide(1.0, count, out=np.zeros_like(count), where=active)
    cgx = cv2.resize(fgx, down, interpolation=cv2.INTER_AREA) * inv   # block means, mm per fine px
    cgy = cv2.resize(fgy, down, interpolation=cv2.INTER_AREA) * inv
    cs = ((start[0] - x0) // k, (start[1] - y0) // k)
    coarse = integrate(cgx * np.float32(k), cgy * np.float32(k), active, method, start=cs,
                       rtol=rtol, maxiter=maxiter, slope_weight=slope_weight, pixel_mm=pixel_mm * k)
    # coarse-node terms, coordinates (fine px) relative to the start pixel; 0 off the mask
    cx = np.arange(wc, dtype=np.float32) * np.float32(k) + np.float32(x0 + 0.5 * (k - 1) - start[0])
    cy = np.arange(hc, dtype=np.float32)[:, None] * np.float32(k) + np.float32(y0 + 0.5 * (k - 1) - start[1])
    zc = np.where(active, coarse.depth, np.float32(0)) - 0.5 * (cgx * cx + cgy * cy)
    up = (shape[1], shape[0])

    def upsample(c: np.ndarray) -> np.ndarray:
        return cv2.resize(np.ascontiguousarray(c, np.float32), up, interpolation=cv2.INTER_LINEAR)

    px = np.arange(shape[1], dtype=np.float32) + np.float32(x0 - start[0])
    py = np.arange(shape[0], dtype=np.float32)[:, None] + np.float32(y0 - start[1])
    # sum_c w_c (z_c - g_c . c / 2) + p . sum_c w_c g_c / 2 (the g_p terms cancel where all four
    # neighbours are in the coarse mask, inside the outer node centres: sum w_c (p - c) = 0)
    z = upsample(zc)
    gsum = upsample(cgx)
    gsum *= 0.5 * px
    z += gsum
    gsum = upsample(cgy)
    gsum *= 0.5 * py
    z += gsum
    wsum = upsample(a)
    # the rest where a neighbour is off the coarse mask, or beyond the outer node centres
    # (within (k - 1) / 2 px of the box edge the bilinear weights are clamped to the edge nodes)
    sel = wsum < np.float32(1 - 1e-5)
    ne = k // 2                                   # px before the first / after the last centre
    sel[:ne] = True
    sel[-ne:] = True
    sel[:, :ne] = True
    sel[:, -ne:] = True
    sel &= mb
    border = np.nonzero(sel)
    if border[0].size:   # + g_p . (p sum_c w_c - sum_c w_c c) / 2, then / sum_c w_c
        yb, xb = border
        qx = ((xb - 0.5 * (k - 1)) / k).astype(np.float32)[None]
        qy = ((yb - 0.5 * (k - 1)) / k).astype(np.float32)[None]

        def at(c: np.ndarray) -> np.ndarray:
            return cv2.remap(np.ascontiguousarray(c, np.float32), qx, qy, cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REPLICATE)[0]

        wb = wsum[border]
        corr = fgx[border] * (px[xb] * wb - at(a * cx)) + fgy[border] * (py[yb, 0] * wb - at(a * cy))
        z[border] = (z[border] + 0.5 * corr) / wb
    z -= z[sy, sx]
    depth = np.full((h, w), np.nan, np.float32)
    view = depth[y0:y0 + shape[0], x0:x0 + shape[1]]
    np.copyto(view, z[:view.shape[0], :view.shape[1]], where=mb[:view.shape[0], :view.shape[1]])
    return Integration(depth, start, method, coarse.iterations, coarse.unreached)
