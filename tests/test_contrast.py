"""network.contrast: the ridges' share of the network input's contrast and its lift."""
import numpy as np
import pytest

from finger3d.network.contrast import BAND_GAIN, lift_ridge_share, ridge_share


def _ridges_on_shading(ridge_amp: float, shading_amp: float, period: float = 10.0):
    yy, xx = np.mgrid[0:200, 0:160].astype(np.float32)
    img = 0.5 + ridge_amp * np.cos(2 * np.pi * xx / period) + shading_amp * (yy / 200.0 - 0.5)
    mask = np.zeros(img.shape, bool)
    mask[20:180, 20:140] = True
    return img.astype(np.float32), mask


def test_share_is_high_for_ridges_and_low_under_shading():
    pure, m = _ridges_on_shading(0.1, 0.0)
    shaded, _ = _ridges_on_shading(0.1, 1.0)
    assert ridge_share(pure, m) == pytest.approx(BAND_GAIN, abs=0.01)   # pure ridges: the band's gain
    assert ridge_share(shaded, m) < 0.3
    assert np.isnan(ridge_share(np.full((50, 50), 0.5, np.float32), np.ones((50, 50), bool)))


def test_lift_reaches_the_floor_and_leaves_rich_ridges_alone():
    shaded, m = _ridges_on_shading(0.05, 1.0)
    before = ridge_share(shaded, m)
    lifted, gain = lift_ridge_share(shaded, m, 0.44)
    assert gain > 1.0
    assert ridge_share(lifted, m) == pytest.approx(0.44, abs=0.03)
    assert before < 0.44
    rich, m2 = _ridges_on_shading(0.2, 0.2)
    same, gain2 = lift_ridge_share(rich, m2, 0.44)
    assert gain2 == 1.0 and same is rich or np.array_equal(same, rich)
    with pytest.raises(ValueError):
        lift_ridge_share(rich, m2, 0.6)         # above what pure ridges give


def test_pipeline_option_changes_the_network_input_of_a_real_photo_only(tmp_path):
    import dataclasses

    import finger3d
    from finger3d.config import PipelineConfig

    photo = "assets/real/ds1/raw/1_1_1_0.png"
    cfg = PipelineConfig()
    lifted = dataclasses.replace(cfg, network=dataclasses.replace(cfg.network, ridge_share_floor=0.44))
    a = finger3d.reconstruct(photo, cfg, rig="ds1", view="0")
    b = finger3d.reconstruct(photo, lifted, rig="ds1", view="0")
    diff = np.nanmax(np.abs(a.gradient - b.gradient))
    assert diff > 1e-4                          # a real photo is below the floor: lifted
    s = "assets/samples/finger00000_c0_front.png"
    c = finger3d.reconstruct(s, cfg)
    d = finger3d.reconstruct(s, lifted)
    assert np.nanmax(np.abs(c.gradient - d.gradient)) == 0.0   # the generator's photo is above it
