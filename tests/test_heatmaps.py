"""Ground-truth-free heatmaps (issue 20, part 2): each map on inputs of known answer."""
from __future__ import annotations

import numpy as np
import pytest

from finger3d.evaluation.heatmaps import (HEATMAPS, gradient_curl, orientation_disagreement,
                                          period_disagreement, period_ratio, quality,
                                          reconstruction_heatmaps)
from finger3d.ridges import orientation_field
from finger3d.units import PIXEL_MM
from pipeline_helpers import needs_stages, needs_weights

H, W = 192, 256
YY, XX = np.mgrid[0:H, 0:W].astype(np.float64)


def disk_mask(r=80):
    return (XX - W / 2) ** 2 + (YY - H / 2) ** 2 < r * r


def ridges_of_period(period, angle_deg=0.0):
    """Straight ridges at ``angle_deg`` (CCW on screen) with period ``period`` px."""
    t = np.deg2rad(angle_deg)
    # ridges run along (cos t, -sin t) in image coordinates (y down); vary across them
    across = XX * np.sin(t) + YY * np.cos(t)
    return (0.5 + 0.4 * np.cos(2 * np.pi * across / period)).astype(np.float32)


def test_period_ratio_is_one_on_a_uniform_print_and_follows_a_stretch():
    m = disk_mask()
    flat = period_ratio(ridges_of_period(10.0, 90.0), m)
    assert np.all(np.isnan(flat[~m]))
    assert np.nanpercentile(np.abs(flat - 1), 95) < 0.03
    # period grows from 8 to 12 px left to right (vertical ridges): phase = integral of 1/p
    p = 8.0 + 4.0 * XX / W
    phase = 2 * np.pi * np.cumsum(1.0 / p, axis=1)
    chirp = (0.5 + 0.4 * np.cos(phase)).astype(np.float32)
    ratio = period_ratio(chirp, m)
    left = np.nanmean(ratio[:, 60:90])
    right = np.nanmean(ratio[:, 170:200])
    expected = (8 + 4 * 185 / W) / (8 + 4 * 75 / W)
    assert right / left == pytest.approx(expected, rel=0.05)
    assert np.nanmean(ratio) == pytest.approx(1.0, abs=0.01)


def test_curl_is_zero_for_a_surface_gradient_and_known_for_a_rotation_field():
    m = disk_mask()
    # depth of a paraboloid z = a (x^2 + y^2) (mm, px): an integrable gradient
    a = 1e-4
    g = np.stack([2 * a * XX, 2 * a * YY]).astype(np.float32)
    curl = gradient_curl(g, m)
    assert np.all(np.isnan(curl[~m]))
    assert np.nanmax(np.abs(curl)) < 1e-3
    # a rotation field gx = -c y, gy = c x: curl = -2c (mm/px^2) = -2c / PIXEL_MM^2 per mm
    c = 1e-4
    rot = np.stack([-c * YY, c * XX]).astype(np.float32)
    curl = gradient_curl(rot, m)
    assert np.nanmedian(curl) == pytest.approx(-2 * c / PIXEL_MM ** 2, rel=1e-3)


def test_orientation_disagreement_measures_the_angle_modulo_180():
    img = ridges_of_period(10.0, 30.0)
    m = disk_mask()
    classical = orientation_field(img, m)
    assert np.nanmedian(classical) == pytest.approx(30.0, abs=1.0)  # the convention holds
    assert np.nanmax(orientation_disagreement(classical, img, m)) < 1e-3
    rotated = (np.full((H, W), 30.0) + 25.0) % 180
    assert np.nanmedian(orientation_disagreement(rotated, img, m)) == pytest.approx(25.0, abs=1.0)
    wrapped = np.full((H, W), 30.0 + 170.0) % 180  # 10 deg the other way round
    d = orientation_disagreement(wrapped, img, m)
    assert np.nanmedian(d) == pytest.approx(10.0, abs=1.0) and np.nanmax(d) <= 90.0
    assert np.all(np.isnan(d[~m]))


def test_period_disagreement_is_relative():
    img = ridges_of_period(10.0, 60.0)
    m = disk_mask()
    assert abs(np.nanmedian(period_disagreement(np.full((H, W), 10.0), img, m))) < 0.03
    assert np.nanmedian(period_disagreement(np.full((H, W), 12.0), img, m)) == pytest.approx(0.2, abs=0.04)


def test_quality_is_high_on_ridges_and_low_on_noise():
    rng = np.random.default_rng(0)
    img = ridges_of_period(10.0, 45.0)
    img[:, W // 2:] = 0.5 + 0.02 * rng.standard_normal((H, W - W // 2))
    q = quality(img, np.ones((H, W), bool))
    assert np.nanmedian(q[20:-20, 20:100]) > 0.8
    assert np.nanmedian(q[20:-20, 160:-20]) < 0.2
    assert np.nanmin(q) >= 0 and np.nanmax(q) <= 1


def test_registry_has_one_line_meanings():
    assert set(HEATMAPS) == {"period_ratio", "curl", "orientation_disagreement",
                             "period_disagreement", "quality"}
    for name, h in HEATMAPS.items():
        assert h.name == name and "\n" not in h.meaning and 20 < len(h.meaning) < 160
        assert h.unit and h.frame in ("print", "preprocessed")


@needs_stages
@needs_weights
def test_reconstruction_heatmaps_on_a_sample():
    import finger3d
    from pipeline_helpers import contactless_sample

    rec = finger3d.reconstruct(contactless_sample())
    maps = reconstruction_heatmaps(rec, methods=("raw", "ellipsoidal"))
    assert set(maps) == {"period_ratio:raw", "period_ratio:ellipsoidal", "curl",
                         "orientation_disagreement", "period_disagreement", "quality"}
    for key, arr in maps.items():
        if key.startswith("period_ratio"):
            res = rec.unwarp(key.split(":")[1])
            assert arr.shape == res.image.shape and np.all(np.isnan(arr[~res.mask]))
        else:
            assert arr.shape == rec.mask.shape and np.all(np.isnan(arr[~rec.mask]))
        assert np.isfinite(arr).mean() > 0.2
    # the unwarping makes the period more uniform than the raw photo (the proxy's point)
    spread = {m: np.nanstd(maps[f"period_ratio:{m}"]) for m in ("raw", "ellipsoidal")}
    assert spread["ellipsoidal"] < spread["raw"]
    rgb = HEATMAPS["quality"].render(maps["quality"], rec.preprocessed)
    assert rgb.dtype == np.uint8 and rgb.shape[0] >= rec.mask.shape[0]
