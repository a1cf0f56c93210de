"""The domain figures (finger3d.evaluation.domain) on a constructed photo with known values."""
import numpy as np
import pytest

from finger3d.evaluation.domain import photo_statistics, radial_spectrum, summarise

PPI = 500.0
PX_MM = 25.4 / PPI


def _finger_photo(period_mm=0.5, amplitude=0.06, mean=0.5, noise_sd=0.01, seed=0):
    """A stadium-shaped 'finger' (15 mm wide, tip up) with straight horizontal ridges of
    ``period_mm`` and grey amplitude ``amplitude`` about ``mean``, on a dark background with
    Gaussian noise of ``noise_sd``."""
    rng = np.random.default_rng(seed)
    h, w = 900, 600
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    r = 7.5 / PX_MM
    cx, tip = w / 2.0, 80.0
    inside = ((yy >= tip + r) & (np.abs(xx - cx) <= r)) | ((xx - cx) ** 2 + (yy - tip - r) ** 2 <= r ** 2)
    ridges = mean + amplitude * np.cos(2 * np.pi * yy * PX_MM / period_mm)
    img = np.where(inside, ridges, 0.05) + rng.normal(0.0, noise_sd, (h, w)) * ~inside
    return np.clip(img, 0, 1).astype(np.float32)


def test_radial_spectrum_peaks_at_the_sinusoid_frequency():
    px = 0.025
    yy, xx = np.mgrid[0:256, 0:256]
    img = np.cos(2 * np.pi * (xx * px) / 0.5)          # 2 cycles / mm
    f, p = radial_spectrum(img, px)
    assert abs(f[np.argmax(p)] - 2.0) <= (f[1] - f[0])


def test_photo_statistics_recovers_period_contrast_noise_and_width():
    period, amp, mean, noise = 0.5, 0.06, 0.5, 0.01
    s = photo_statistics(_finger_photo(period, amp, mean, noise), PPI, "up")
    assert s.ridge_period_mm == pytest.approx(period, rel=0.04)
    # DoG (sd 0.08 / 0.25 mm) gain at 1/period, RMS of a cosine = amplitude / sqrt(2)
    f = 1.0 / period
    gain = np.exp(-2 * np.pi ** 2 * 0.08 ** 2 * f ** 2) - np.exp(-2 * np.pi ** 2 * 0.25 ** 2 * f ** 2)
    # the photo is resampled from 500 ppi to 0.025 mm (bilinear): a few % of contrast lost
    assert s.ridge_contrast == pytest.approx(gain * amp / np.sqrt(2) / mean, rel=0.12)
    assert s.background_noise == pytest.approx(noise * np.sqrt(1 - 1 / (4 * np.pi * 2.0 ** 2)) , rel=0.25)
    assert s.width_profile_mm[-1] == pytest.approx(15.0, abs=0.5)       # 16 mm behind the tip (the segmentation is ~0.15 mm wide per side)
    assert s.width_profile_mm[0] < s.width_profile_mm[2] < s.width_profile_mm[-1]
    assert s.grey_mean == pytest.approx(mean, abs=0.02)
    assert s.specular_fraction < 0.01                      # no glints were drawn
    assert 0.9 < s.contrast_falloff < 1.1                  # same ridges at every surface angle


def test_summarise_gives_median_and_spread():
    a = photo_statistics(_finger_photo(amplitude=0.04), PPI, "up")
    b = photo_statistics(_finger_photo(amplitude=0.08), PPI, "up")
    med, lo, hi = summarise([a, b])["ridge_contrast"]
    assert lo < med < hi and med == pytest.approx(0.5 * (a.ridge_contrast + b.ridge_contrast))


def test_photo_without_a_finger_is_refused():
    with pytest.raises(ValueError):
        photo_statistics(np.zeros((300, 300), np.float32), PPI)


def test_rim_figures_tell_a_sharp_edge_from_a_dim_rim():
    """A step edge rises within a few hundredths of a mm, where the segmentation (blurred, so
    ~0.14 mm wide) puts it; skin that darkens over its last 1.2 mm towards the background (a
    plain Lambertian rim) is cut inside by the segmentation, and its rise starts outside it."""
    sharp = photo_statistics(_finger_photo(amplitude=0.0), PPI, "up")
    assert -0.25 < sharp.rim_offset_mm < 0.0 and sharp.rim_rise_mm < 0.1
    img = _finger_photo(amplitude=0.0)
    inside = img > 0.3
    import cv2

    depth_mm = cv2.distanceTransform(inside.astype(np.uint8), cv2.DIST_L2, 5) * PX_MM
    dim = np.where(inside, 0.05 + (img - 0.05) * np.clip(depth_mm / 1.2, 0, 1), img).astype(np.float32)
    rim = photo_statistics(dim, PPI, "up")
    assert rim.rim_offset_mm > sharp.rim_offset_mm + 0.25 and rim.rim_rise_mm > 0.3
