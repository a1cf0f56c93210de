"""MLS smoothing: ridge-scale noise on depth is removed and the analytic gradient gets better."""
import numpy as np
import scipy.ndimage as ndi

from finger3d.surface.smooth import mls_smooth
from surface_helpers import ellipsoid


def test_mls_reduces_gradient_error():
    s = ellipsoid(320, 240, a=5.0, b=7.0, c=4.0, centre=(120.0, 170.0))
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[:320, :240]
    noise = 0.02 * np.sin(2 * np.pi * (xx + 0.3 * yy) / 10.0) + 0.005 * rng.standard_normal(xx.shape)
    noisy = s.depth + noise
    inner = ndi.binary_erosion(s.mask, iterations=10)
    gy, gx = np.gradient(np.where(s.mask, noisy, 0.0))

    def gerr(a, b):
        return float(np.sqrt(np.mean((a - s.gradient[0])[inner] ** 2 + (b - s.gradient[1])[inner] ** 2)))

    depth, grad = mls_smooth(noisy, s.mask, k=225, epsilon=5.0)
    before, after = gerr(gx, gy), gerr(grad[0], grad[1])
    assert after < 0.25 * before, (before, after)     # measured 0.0100 -> 0.0012 mm/px at 640x480
    assert np.sqrt(np.mean((depth - s.depth)[inner] ** 2)) < 0.5 * np.sqrt(np.mean(noise[inner] ** 2))
    assert np.isnan(depth[~s.mask]).all() and np.isnan(grad[:, ~s.mask]).all()
    assert depth.dtype == np.float32 and grad.shape == (2, 320, 240)


def test_mls_exact_on_quadric():
    yy, xx = np.mgrid[:60, :80].astype(float)
    z = 0.001 * (xx - 30) ** 2 + 0.002 * (xx - 30) * (yy - 20) + 0.0005 * yy ** 2 + 0.01 * xx
    mask = np.ones_like(z, bool)
    mask[:5] = False
    depth, grad = mls_smooth(z, mask, k=49, epsilon=3.0)
    assert np.nanmax(np.abs(depth - z)) < 1e-6
    gx = 0.002 * (xx - 30) + 0.002 * (yy - 20) + 0.01
    assert np.nanmax(np.abs(grad[0] - gx)[mask]) < 1e-6
