"""finger3d.ridges: orientation convention, period accuracy, spread, speed."""
from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from finger3d import ridges

H, W = 240, 320


def oriented_sinusoid(angle_deg: float, period: float, shape=(H, W), noise: float = 0.0,
                      seed: int = 0) -> np.ndarray:
    """Ridges whose direction is ``angle_deg`` CCW *on screen* (y up) from +x."""
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    a = np.radians(angle_deg)
    # ridge direction on screen (cos a, sin a) -> image coords (cos a, -sin a); normal below
    t = xx * np.sin(a) + yy * np.cos(a)
    img = 0.5 + 0.4 * np.cos(2 * np.pi * t / period)
    if noise:
        img = img + np.random.default_rng(seed).normal(0, noise, shape)
    return img.astype(np.float32)


def rings(period: float, shape=(300, 300), centre=(113, 170), noise=0.1, seed=0) -> np.ndarray:
    """Concentric (whorl-like) ridges with a constant period, sharpened, shaded and noisy."""
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    r = np.hypot(xx - centre[0], yy - centre[1])
    shade = 0.3 + 0.5 * np.exp(-((xx - 150) ** 2 + (yy - 150) ** 2) / (2 * 120 ** 2))
    img = shade * (1 + 0.3 * np.tanh(3 * np.cos(2 * np.pi * r / period)))
    img += np.random.default_rng(seed).normal(0, noise * 0.3, shape)
    return img.astype(np.float32)


def circular_mean_deg(o: np.ndarray) -> float:
    v = o[np.isfinite(o)]
    return float(np.degrees(np.angle(np.mean(np.exp(2j * np.radians(v))))) / 2 % 180)


def ang_diff(a: float, b: float) -> float:
    return abs((a - b + 90) % 180 - 90)


# ------------------------------------------------------------------------------ orientation
def test_orientation_convention_upper_right_is_45():
    # a ridge running to the upper right of the screen: pixels (x + t, y - t) lie on one ridge
    img = oriented_sinusoid(45.0, 9.0)
    k = np.arange(20)
    assert np.ptp(img[100 - k, 100 + k]) < 1e-4               # up-right: along one ridge
    assert np.ptp(img[100 + k, 100 + k]) > 0.5                # down-right: across the ridges
    o = ridges.orientation_field(img)
    assert ang_diff(circular_mean_deg(o[20:-20, 20:-20]), 45.0) < 0.5


@pytest.mark.parametrize("angle", [0.0, 30.0, 90.0, 120.0, 150.0, 175.0])
@pytest.mark.parametrize("period", [5.0, 10.0, 16.0])
def test_orientation_accuracy(angle, period):
    o = ridges.orientation_field(oriented_sinusoid(angle, period, noise=0.1))
    inner = o[20:-20, 20:-20]
    assert np.all((inner >= 0) & (inner < 180))
    assert ang_diff(circular_mean_deg(inner), angle) < 1.0


def test_orientation_mask_and_coherence():
    img = oriented_sinusoid(60.0, 8.0)
    mask = np.zeros(img.shape, bool)
    mask[40:200, 60:260] = True
    o, coh = ridges.orientation_field(img, mask, return_coherence=True)
    assert np.isnan(o[~mask]).all() and np.isfinite(o[mask]).all()
    assert np.nanmedian(coh[mask]) > 0.9
    noise = np.random.default_rng(1).random(img.shape).astype(np.float32)
    _, coh_n = ridges.orientation_field(noise, None, return_coherence=True)
    assert np.nanmedian(coh_n) < 0.3


def test_block_spectra_orientation_agrees():
    bs = ridges.block_spectra(oriented_sinusoid(120.0, 9.0), None, block_px=32)
    assert ang_diff(circular_mean_deg(bs.orientation), 120.0) < 1.0
    assert np.nanmedian(bs.quality) > 0.5


# ------------------------------------------------------------------------------ period
@pytest.mark.parametrize("period", [5.0, 6.0, 8.0, 10.0, 14.0, 20.0])
@pytest.mark.parametrize("angle", [0.0, 37.0, 100.0])
def test_period_on_sinusoids(period, angle):
    img = oriented_sinusoid(angle, period, noise=0.05)
    f = ridges.mean_ridge_period(img, None, "fourier")
    x = ridges.mean_ridge_period(img, None, "xsignature")
    pm = ridges.ridge_period_map(img)
    assert abs(f / period - 1) < 0.02, f
    assert abs(x / period - 1) < 0.02, x
    assert abs(np.nanmedian(pm) / period - 1) < 0.02


@pytest.mark.parametrize("period", [6.0, 8.0, 10.0, 12.0])
def test_period_on_curved_shaded_noisy_ridges(period):
    """Whorl-like rings under shading and noise; the disk is off the ring centre."""
    img = rings(period)
    disk = (150.0, 150.0, 60.0)
    for method in ("fourier", "xsignature"):
        p = ridges.mean_ridge_period(img, None, method, region=disk)
        assert abs(p / period - 1) < 0.03, (method, p)


def test_period_region_as_mask_and_nan_when_empty():
    img = oriented_sinusoid(10.0, 7.0)
    region = np.zeros(img.shape, bool)
    region[60:180, 80:240] = True
    assert abs(ridges.mean_ridge_period(img, None, region=region) / 7.0 - 1) < 0.02
    assert np.isnan(ridges.mean_ridge_period(img, np.zeros(img.shape, bool)))
    with pytest.raises(ValueError):
        ridges.mean_ridge_period(img, None, method="nope")


def test_period_map_follows_a_chirp_and_spread():
    yy, xx = np.mgrid[0:256, 0:512].astype(np.float64)
    # local period grows linearly from 6 to 12 px along x
    p0, p1 = 6.0, 12.0
    k = (p1 - p0) / 512
    phase = 2 * np.pi * np.log1p(k * xx / p0) / k
    img = (0.5 + 0.4 * np.cos(phase)).astype(np.float32)
    pm = ridges.ridge_period_map(img)
    true = p0 + k * xx
    inner = (slice(40, -40), slice(60, -60))
    assert np.nanmedian(np.abs(pm[inner] / true[inner] - 1)) < 0.04
    spread = ridges.period_spread(img)
    e = int(round(2 * np.nanmedian(pm)))                      # period_spread's default erosion
    true_cv = float(true[e:-e, e:-e].std() / true[e:-e, e:-e].mean())
    assert abs(spread / true_cv - 1) < 0.15, (spread, true_cv)
    assert ridges.period_spread(oriented_sinusoid(20.0, 9.0)) < 0.01


def test_xsignature_block_grid():
    img = oriented_sinusoid(70.0, 9.0)
    per, (cx, cy) = ridges.xsignature_period(img, None, block_px=16, return_centres=True)
    assert per.shape == (cy.size, cx.size)
    assert abs(np.nanmedian(per) / 9.0 - 1) < 0.02


def test_coarse_period_and_flat_image():
    p, q = ridges.coarse_ridge_period(oriented_sinusoid(0.0, 11.0))
    assert abs(p / 11.0 - 1) < 0.03 and q > 0.3
    _, q_flat = ridges.coarse_ridge_period(np.random.default_rng(0).random((200, 200)).astype(np.float32))
    assert q_flat < q


@pytest.mark.benchmark
def test_speed_640x480():
    img = rings(9.0, shape=(480, 640), centre=(300, 200))
    for fn in (lambda: ridges.orientation_field(img), lambda: ridges.ridge_period_map(img),
               lambda: ridges.mean_ridge_period(img, None, region=(320, 240, 80)),
               lambda: ridges.mean_ridge_period(img, None, "xsignature", region=(320, 240, 80))):
        fn()
        c = time.process_time()                         # CPU time: robust on a shared machine
        fn()
        dt = time.process_time() - c
        print(f"cpu {dt * 1e3:.1f} ms")
        assert dt < 0.1


def test_strong_second_harmonic_gives_the_fundamental():
    """Narrow ridges with pores: the 2nd harmonic can out-power the fundamental; the estimate
    must stay at the fundamental (octave check in block_spectra)."""
    yy, xx = np.mgrid[0:256, 0:256].astype(np.float64)
    ph = 2 * np.pi * (xx * 0.8 + yy * 0.6) / 12.0
    img = (0.5 + 0.15 * np.cos(ph) + 0.15 * np.cos(2 * ph)).astype(np.float32)
    img += np.random.default_rng(0).normal(0, 0.03, img.shape).astype(np.float32)
    assert abs(ridges.mean_ridge_period(img, None, "fourier") / 12.0 - 1) < 0.03
    bs = ridges.block_spectra(img, None, 48, octave_ratio=0.0)
    assert abs(np.nanmedian(bs.period) / 6.0 - 1) < 0.05      # without the check: the harmonic


def print_like(period: float, n: int = 400, seed: int = 0) -> np.ndarray:
    """Curved ridges with a real print's defects: thin dark valleys (a strong 2nd harmonic),
    sensor noise, a blotchy multi-scale skin texture and pores along the ridges."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float64)
    ph = 2 * np.pi * np.hypot(xx - 0.35 * n, yy - 0.45 * n) / period
    w = np.mod(ph, 2 * np.pi) - np.pi
    img = (1 - 0.9 * np.exp(-w ** 2 / (2 * 0.45 ** 2))).astype(np.float32)
    pores = np.zeros_like(img)
    pores[rng.integers(0, n, 1500), rng.integers(0, n, 1500)] = 1
    s = 0.12 * period
    pores = np.clip(cv2.GaussianBlur(pores, (0, 0), s) * (2 * np.pi * s * s), 0, 1)
    img = img - 0.6 * pores * (img > 0.5)
    g = rng.normal(0, 1, img.shape).astype(np.float32)
    tex = sum(a * cv2.GaussianBlur(g, (0, 0), a) for a in (1.0, 3.0, 10.0))
    img = img + 0.4 * tex / tex.std() + rng.normal(0, 0.4, img.shape).astype(np.float32)
    return img.astype(np.float32)


@pytest.mark.parametrize("period", [6.0, 7.0, 9.0, 11.0])
def test_period_on_print_like_ridges(period):
    """Non-sinusoidal, noisy ridges: blocks locked on the 2nd harmonic (half the period) are
    left out of the mean and the peak is refined on the power above the background (before:
    -13% at 11 px, -5% at 9 px, +3% on clean thin valleys); the autocorrelation reference
    has neither problem."""
    img = print_like(period)
    disk = (200, 200, 120)
    assert abs(ridges.mean_ridge_period(img, None, "fourier", region=disk) / period - 1) < 0.02
    assert abs(ridges.autocorrelation_period(img, None, region=disk) / period - 1) < 0.015
    # Hong's x-signature, smoothed by 0.15 period (was 0.08: -13% at 7 px, -27% at 11 px)
    assert abs(ridges.mean_ridge_period(img, None, "xsignature", region=disk) / period - 1) < 0.03


@pytest.mark.parametrize("period", [7.0, 9.0])
def test_fourier_peak_not_tilted_by_whitening(period):
    """Clean thin valleys (a peaked, harmonic-rich profile): within 1% (the whitened-peak
    refinement read +2.8% here)."""
    yy, xx = np.mgrid[0:400, 0:400].astype(np.float64)
    w = np.mod(2 * np.pi * np.hypot(xx - 140, yy - 180) / period, 2 * np.pi) - np.pi
    img = (1 - 0.9 * np.exp(-w ** 2 / (2 * 0.45 ** 2))).astype(np.float32)
    est = ridges.mean_ridge_period(img, None, "fourier", region=(200, 200, 120))
    assert abs(est / period - 1) < 0.01


def test_autocorrelation_period_nan_and_mask():
    img = oriented_sinusoid(30.0, 9.0, noise=0.1)
    m = np.zeros(img.shape, bool)
    assert np.isnan(ridges.autocorrelation_period(img, m))
    m[60:180, 80:240] = True
    assert abs(ridges.autocorrelation_period(img, m) / 9.0 - 1) < 0.01


def test_xsignature_on_a_region_gives_its_blocks_the_same_periods():
    """Blocks outside ``region`` are skipped (NaN); the others get exactly the values of the
    whole-image run (each block's period depends on its own window only)."""
    yy, xx = np.mgrid[0:160, 0:200].astype(np.float32)
    img = 0.5 + 0.4 * np.cos(2 * np.pi * (xx * np.cos(0.4) + yy * np.sin(0.4)) / (8.0 + xx / 60.0))
    region = (xx - 90) ** 2 + (yy - 80) ** 2 <= 50 ** 2
    whole, (cx, cy) = ridges.xsignature_period(img, None, block_px=10, return_centres=True)
    part = ridges.xsignature_period(img, None, block_px=10, region=region)
    inreg = region[np.clip(cy.astype(int), 0, 159)[:, None], np.clip(cx.astype(int), 0, 199)[None, :]]
    assert np.isfinite(whole[inreg]).mean() > 0.9 and np.isfinite(whole[~inreg]).any()
    np.testing.assert_array_equal(part[inreg], whole[inreg])
    assert np.isnan(part[~inreg]).all()


@pytest.mark.parametrize("b", [16, 20, 32, 64])
def test_power_near_the_peak_sums_the_bins_the_whole_grid_mask_picks(b):
    """The 5x5 windows around +-k hold every bin within 1.5 bins of the peak, none twice
    (block_spectra's quality), on random spectra, peaks on bin edges and on the kx = 0 column."""
    rng = np.random.default_rng(b)
    nh = b // 2 + 1
    fyv, fxv = np.fft.fftfreq(b), np.arange(nh) / b
    band = (np.hypot(fyv[:, None], fxv[None, :]) >= 1.2 / b)
    n = 200
    power = rng.random((n, b, nh)).astype(np.float32)
    fy, fx = rng.uniform(-0.5, 0.5, n), rng.uniform(0.0, 0.5, n)
    fy[:20] = (np.rint(fy[:20] * b) + 0.5) / b          # half-way between two rows
    fx[20:40] = 0.0                                     # -k in the half plane too
    fy[40:50], fx[40:50] = 1.0 / b, 0.5 / b             # +k and -k 2.2 bins apart
    r2 = (1.5 / b) ** 2
    near = (((fyv[None, :, None] - fy[:, None, None]) ** 2 + (fxv[None, None, :] - fx[:, None, None]) ** 2 <= r2)
            | ((fyv[None, :, None] + fy[:, None, None]) ** 2 + (fxv[None, None, :] + fx[:, None, None]) ** 2 <= r2))
    want = np.where(near & band[None], power, 0.0).astype(np.float64).sum(axis=(1, 2))
    got = ridges._power_near_peak(power, band, fy, fx, fyv, fxv)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    nan = ridges._power_near_peak(power[:2], band, np.array([np.nan, 0.1]), np.array([0.1, np.nan]),
                                  fyv, fxv)
    np.testing.assert_array_equal(nan, [0.0, 0.0])     # as the whole-grid test: no bin is near NaN


def test_background_line_fit_and_quantile_match_numpy():
    rng = np.random.default_rng(3)
    for n in (3, 7, 40):
        x = np.log(np.arange(1, n + 1) + rng.random())
        y = rng.normal(size=n)
        np.testing.assert_allclose(ridges._line_fit(x, y), np.polyfit(x, y, 1), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(ridges._at_most_quantile(y, 0.6), y <= np.quantile(y, 0.6))
