"""Moving-least-squares depth smoothing (paper eq. for MLS, after Fatehpuria et al.).

For every mask pixel i a quadric f(x, y) = c0 + c1 dx + c2 dy + c3 dx^2 + c4 dx dy + c5 dy^2
(dx, dy = offsets from i in px) is fitted to the depth of its neighbours j with Gaussian weights
w_ij = exp(-((x_j - x_i)^2 + (y_j - y_i)^2) / epsilon^2); the smoothed depth is c0 and the
gradient (c1, c2), analytic, in mm per px.

Vectorised: every entry of the 6x6 weighted normal matrix is a moment
sum_j w(d) m_j dx^p dy^q (p + q <= 4) and every right-hand side a moment of m z (p + q <= 2);
each is a separable correlation of the mask (or mask x depth) with (exp(-t^2/eps^2) t^p) along x
and (exp(-s^2/eps^2) s^q) along y. 15 + 6 ``cv2.sepFilter2D`` calls then one batched
``np.linalg.solve``. The neighbourhood is the square window holding about ``k`` pixels, the
"K nearest neighbours" of the paper on a full grid.
"""
from __future__ import annotations

import cv2
import numpy as np

_BASIS = [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)]  # (p, q) of dx^p dy^q


def mls_smooth(depth: np.ndarray, mask: np.ndarray, k: int = 225, epsilon: float = 5.0,
               ridge: float = 1e-8) -> tuple[np.ndarray, np.ndarray]:
    """Smooth depth with a weighted quadric per point.

    Parameters
    ----------
    depth : (H, W) mm (values outside ``mask`` ignored; NaN allowed there).
    mask : (H, W) bool.
    k : neighbours per point: the window is the (2r+1)^2 square with r = round(sqrt(k) / 2).
    epsilon : Gaussian weight scale in px (w = exp(-d^2 / epsilon^2)).
    ridge : Tikhonov term relative to the central weight (keeps degenerate fits finite).

    Returns
    -------
    (depth float32 (H, W) mm, gradient float32 (2, H, W) mm per px), NaN outside the mask.
    """
    mask = np.asarray(mask, bool) & np.isfinite(depth)
    r = max(1, int(round(np.sqrt(k) / 2.0)))
    t = np.arange(-r, r + 1, dtype=np.float64) / epsilon        # offsets in units of epsilon
    g = np.exp(-(t ** 2))
    kern = [g * t ** p for p in range(5)]
    m = mask.astype(np.float64)
    mz = np.where(mask, depth, 0.0).astype(np.float64)

    def corr(img: np.ndarray, p: int, q: int) -> np.ndarray:
        return cv2.sepFilter2D(img, cv2.CV_64F, kern[p], kern[q], borderType=cv2.BORDER_CONSTANT)

    idx = np.nonzero(mask)
    moments = {}
    for p in range(5):
        for q in range(5 - p):
            moments[(p, q)] = corr(m, p, q)[idx]
    n = idx[0].size
    normal = np.empty((n, 6, 6))
    for a, (pa, qa) in enumerate(_BASIS):
        for b, (pb, qb) in enumerate(_BASIS):
            normal[:, a, b] = moments[(pa + pb, qa + qb)]
    rhs = np.stack([corr(mz, p, q)[idx] for p, q in _BASIS], 1)
    normal += ridge * np.eye(6)[None]
    coef = np.linalg.solve(normal, rhs[..., None])[..., 0]
    h, w = mask.shape
    out = np.full((h, w), np.nan, np.float32)
    grad = np.full((2, h, w), np.nan, np.float32)
    out[idx] = coef[:, 0]
    grad[0][idx] = coef[:, 1] / epsilon   # basis used dx / epsilon
    grad[1][idx] = coef[:, 2] / epsilon
    return out, grad
