"""Non-parametric unwarping (paper section 4.3.2): minimise the distance-change energy

    E = sum_{i} sum_{j in N(i)} (d_ij - r_ij)^2

where r_ij is the 3D distance between surface points i and j (mm) and d_ij their 2D distance in
the print (mm), over neighbourhoods N(i) of offsets up to ``radius`` px (Chebyshev). Each
unordered pair counts once.

Solver: the map starts from the ellipsoidal (Algorithm 3) map; it is relaxed first on a grid
``coarse`` times coarser (so that one iteration moves information ``coarse`` px), then on
grids twice finer in turn, the displacement upsampled bilinearly between levels, and last on the
full grid. Each iteration is a Jacobi
stress-majorisation (Guttman / SMACOF) update, p_i <- mean_j [p_j + r_ij (p_i - p_j) / d_ij],
vectorised with array shifts: it never increases E for a Gauss-Seidel order and in practice
decreases it monotonically here; damping 0.5 keeps the Jacobi version stable.
"""
from __future__ import annotations

import cv2
import numpy as np
import scipy.ndimage as ndi

from ..units import PIXEL_MM


def _offsets(radius: int) -> list[tuple[int, int]]:
    """Half of the (2r+1)^2 - 1 neighbour offsets (dy, dx): each unordered pair once."""
    return [(dy, dx) for dy in range(0, radius + 1) for dx in range(-radius, radius + 1)
            if (dy > 0 or dx > 0)]


def _pair_views(a: np.ndarray, dy: int, dx: int):
    """Views (a_i, a_j) with j = i + (dy, dx), over the overlap."""
    h, w = a.shape[-2:]
    y0, y1 = 0, h - dy
    x0, x1 = max(0, -dx), min(w, w - dx)
    ai = a[..., y0:y1, x0:x1]
    aj = a[..., y0 + dy:y1 + dy, x0 + dx:x1 + dx]
    return ai, aj, (slice(y0, y1), slice(x0, x1)), (slice(y0 + dy, y1 + dy), slice(x0 + dx, x1 + dx))


class _Stress:
    """Pairs of a masked grid with rest lengths r_ij (mm) from 3D points P (3, h, w).

    The relaxation runs in float32 (positions of a few tens of mm: ~1e-6 mm resolution; the
    energy is summed in float64), with each pair's index tuples, validity as 0 / 1 and rest
    length times validity made once and the update computed in place: ~2x faster than float64
    with temporaries, the maps within 1e-3 print px of it (docs/results.md)."""

    def __init__(self, points: np.ndarray, mask: np.ndarray, radius: int, max_slope: float | None = None):
        self.mask = mask
        self.pairs = []
        count = np.zeros(mask.shape, np.float32)
        pts = np.asarray(points, np.float64)
        for dy, dx in _offsets(radius):
            mi, mj, si, sj = _pair_views(mask, dy, dx)
            valid = mi & mj
            pi, pj, _, _ = _pair_views(pts, dy, dx)
            d2 = (pi[0] - pj[0]) ** 2 + (pi[1] - pj[1]) ** 2
            dz2 = (pi[2] - pj[2]) ** 2
            if max_slope is not None:   # same cap as the arc lengths: |dz| <= max_slope |dxy|
                dz2 = np.minimum(dz2, max_slope ** 2 * d2)
            r = np.sqrt(d2 + dz2)
            vf = valid.astype(np.float32)
            self.pairs.append(((slice(None),) + si, (slice(None),) + sj, valid, r.astype(np.float32),
                               vf, (r * vf).astype(np.float32)))
            count[si] += vf
            count[sj] += vf
        self.count = np.maximum(count, 1.0)

    def energy(self, p: np.ndarray) -> float:
        e = 0.0
        p = np.asarray(p, np.float64)
        for si, sj, valid, r, _vf, _rv in self.pairs:
            d = np.sqrt(((p[si] - p[sj]) ** 2).sum(0))
            e += float((((d - r) ** 2)[valid]).sum())
        return e

    def step(self, p: np.ndarray, damping: float = 0.5) -> np.ndarray:
        """One damped Jacobi stress-majorisation update of ``p`` (2, h, w) float32."""
        p = np.asarray(p, np.float32)
        acc = np.zeros_like(p)
        for si, sj, _valid, _r, vf, rv in self.pairs:
            pi, pj = p[si], p[sj]
            diff = pi - pj
            d = np.sqrt(diff[0] * diff[0] + diff[1] * diff[1])
            np.maximum(d, np.float32(1e-12), out=d)
            scale = np.divide(rv, d, out=d)        # r / d on valid pairs, 0 elsewhere
            diff *= scale
            # contribution to i: p_j + s (p_i - p_j); to j: p_i - s (p_i - p_j)
            acc[si] += vf * pj + diff
            acc[sj] += vf * pi - diff
        acc /= self.count
        acc -= p
        acc *= np.float32(damping)
        acc += p                                   # (1 - damping) p + damping * target
        return np.where(self.mask, acc, p)


def _extend(d: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Fill (2, h, w) values outside ``mask`` with the nearest inside value."""
    if mask.all():
        return d
    idx = ndi.distance_transform_edt(~mask, return_distances=False, return_indices=True)
    return d[:, idx[0], idx[1]]


def surface_points(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(3, H, W) 3D points (X, Y, Z) in mm of the source pixels (orthographic, PIXEL_MM)."""
    h, w = mask.shape
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    z = np.where(mask, np.nan_to_num(depth), 0.0)
    return np.stack([xx * PIXEL_MM, yy * PIXEL_MM, z])


def _upsample(d: np.ndarray, mask_c: np.ndarray, factor: int, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear upsampling of a coarse (2, hc, wc) field sampled at every ``factor``-th pixel."""
    dc = _extend(d, mask_c).astype(np.float32)
    h, w = shape
    gx = np.broadcast_to((np.arange(w, dtype=np.float32) / factor)[None, :], (h, w))
    gy = np.broadcast_to((np.arange(h, dtype=np.float32) / factor)[:, None], (h, w))
    gx, gy = np.ascontiguousarray(gx), np.ascontiguousarray(gy)
    return np.stack([cv2.remap(dc[k], gx, gy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
                     for k in range(2)])


def _run(model: _Stress, p: np.ndarray, iterations: int, momentum: float) -> np.ndarray:
    prev = p
    for _ in range(iterations):
        new = model.step(p)
        if momentum:
            new = np.where(model.mask, new + momentum * (p - prev), new)
        prev, p = p, new
    return p


def relax(u_mm: np.ndarray, v_mm: np.ndarray, depth: np.ndarray, mask: np.ndarray, radius: int = 2,
          coarse: int = 8, iterations: int = 200, fine_iterations: int = 3, momentum: float = 0.8,
          max_slope: float | None = 10.0) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Minimise E from the initial dense map (u_mm, v_mm); returns (u, v, E_final, E_initial).

    Coarse to fine: grids of step ``coarse``, coarse/2, ..., 2 (``iterations`` on the coarsest,
    a quarter as many on each finer one, at least ``fine_iterations``), then ``fine_iterations``
    on the full grid; each level starts from the upsampled displacement of the previous one.
    Heavy-ball ``momentum`` speeds up the Jacobi updates. depth: (H, W) mm. E in mm^2 on the
    full grid with neighbourhood ``radius``. Rest lengths use depth steps capped at ``max_slope``
    times the pixel distance (as the arc lengths do). Safeguard: a level whose relaxation raises
    its energy is discarded, and if the final energy exceeds the initial one the initial map is
    returned (E_final = E_initial).
    """
    pts = surface_points(depth, mask)
    p0 = np.stack([u_mm, v_mm]).astype(np.float32)
    fine = _Stress(pts, mask, radius, max_slope)
    e0 = fine.energy(p0)
    disp = np.zeros_like(p0)
    factors = []
    f = max(1, int(coarse))
    while f > 1:
        factors.append(f)
        f //= 2
    n_it = int(iterations)
    for f in factors:
        mc = mask[::f, ::f]
        model = _Stress(pts[:, ::f, ::f], mc, radius, max_slope)
        start = p0[:, ::f, ::f] + disp[:, ::f, ::f]
        pc = _run(model, start, max(n_it, fine_iterations), momentum)
        if np.isfinite(pc).all() and model.energy(pc) <= model.energy(start):
            disp = _upsample(pc - p0[:, ::f, ::f], mc, f, mask.shape)
        n_it //= 4
    p = _run(fine, p0 + disp, fine_iterations, momentum)
    p = p0 + _extend(p - p0, mask)
    e1 = fine.energy(p) if np.isfinite(p).all() else np.inf
    if not e1 <= e0:
        return p0[0], p0[1], e0, e0
    return p[0], p[1], e1, e0
