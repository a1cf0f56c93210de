"""The fast paths of issue 23 give the outputs of the plain ones (accuracy and behaviour only:
no timings here).

- the network's cells go straight to the preprocessed frame (``frame.cells_to_frame``) instead
  of being upsampled to the network frame and resized back;
- the ellipse prior's slope is computed in float32 without its depth map
  (``infer.ellipse_prior_slope``);
- the preprocessing (grey, enhanced and mask warped as one image) keeps the scale, yaw and mask
  of the revision before this work (stored reference);
- ``finger3d bench`` prints its per-photo stage table.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import finger3d
from finger3d.config import ASSETS_DIR

SAMPLES = ASSETS_DIR / "samples"


def _two_step_maps(est, image, mask, factor):
    """The previous path: predict on the resampled image (maps at full network-frame size, NaN
    outside its mask), then a NaN-normalised bilinear resize back and nearest-fill of holes."""
    import cv2
    from scipy.ndimage import distance_transform_edt

    h, w = mask.shape
    size = (int(round(w * factor)), int(round(h * factor)))
    img_n = cv2.resize(np.asarray(image, np.float32), size, interpolation=cv2.INTER_LINEAR)
    mask_n = cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_LINEAR) >= 0.5
    out = est.predict(img_n, mask_n)
    a = np.radians(2.0 * out.orientation)
    maps = np.concatenate([out.gradient, np.cos(a)[None], np.sin(a)[None],
                           out.period[None] / np.float32(factor)]).astype(np.float32)
    valid = np.isfinite(maps[0]).astype(np.float32)
    weight = cv2.resize(valid, (w, h), interpolation=cv2.INTER_LINEAR)
    big = np.stack([cv2.resize(np.where(valid > 0, c, 0.0).astype(np.float32), (w, h),
                               interpolation=cv2.INTER_LINEAR) for c in maps])
    with np.errstate(invalid="ignore", divide="ignore"):
        big /= weight[None]
    hole = weight < 1e-3
    if hole.any():
        _, (iy, ix) = distance_transform_edt(hole, return_indices=True)
        big = big[:, iy, ix]
    ori = np.remainder(0.5 * np.degrees(np.arctan2(big[3], big[2])), 180.0)
    return big[:2], ori, big[4]


def test_cells_to_frame_matches_upsample_at_factor_one():
    from finger3d.network.frame import cells_to_frame
    from finger3d.network.infer import upsample

    rng = np.random.default_rng(3)
    cells = rng.normal(size=(3, 9, 7)).astype(np.float32)
    shape = (70, 53)                      # not multiples of 8: the crop of the padded input
    ref = upsample(cells, np.ones((9, 7), bool), shape)
    np.testing.assert_allclose(cells_to_frame(cells, shape, shape), ref, atol=2e-6)


def test_cells_to_frame_composes_both_resamplings():
    """A linear field in cell coordinates stays the same linear field in preprocessed pixels."""
    from finger3d.network.frame import cells_to_frame

    h8, w8, net, shape = 12, 10, (93, 77), (84, 70)
    jj, ii = np.meshgrid(np.arange(w8, dtype=np.float32), np.arange(h8, dtype=np.float32))
    out = cells_to_frame(np.stack([jj, ii]), shape, net)
    ys, xs = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    # preprocessed px -> network px -> cell coordinate (centres at 8 j + 3.5), clamped
    cj = np.clip(((xs + 0.5) * net[1] / shape[1] - 0.5 - 3.5) / 8, 0, w8 - 1)
    ci = np.clip(((ys + 0.5) * net[0] / shape[0] - 0.5 - 3.5) / 8, 0, h8 - 1)
    np.testing.assert_allclose(out[0], cj, atol=1e-4)
    np.testing.assert_allclose(out[1], ci, atol=1e-4)


@pytest.mark.parametrize("name", ["finger00000_c0_front.png", "finger00001_c0_front.png"])
def test_network_frame_maps_agree_with_the_two_step_path(name):
    from finger3d.network.frame import network_frame_factor, predict_in_network_frame
    from finger3d.pipeline import get_estimator

    rec = finger3d.reconstruct(SAMPLES / name)
    est = get_estimator(rec.config.network)
    f = network_frame_factor(rec.prep.input_ridge_period_px * rec.prep.scale, 10.0)
    assert f != 1.0
    new = predict_in_network_frame(est, rec.preprocessed, rec.mask, f)
    g, ori, per = _two_step_maps(est, rec.preprocessed, rec.mask, f)
    m = rec.mask
    assert np.isfinite(new.gradient[:, m]).all() and np.isnan(new.gradient[:, ~m]).all()
    dg = np.abs(new.gradient[:, m] - g[:, m])
    assert dg.max() < 6e-3 and np.percentile(dg, 99) < 1e-3          # mm / px
    do = np.abs(new.orientation[m] - ori[m]) % 180.0
    do = np.minimum(do, 180.0 - do)
    assert np.percentile(do, 99) < 0.5 and np.median(do) < 0.05       # deg (max: singular points)
    assert np.abs(new.period[m] - per[m]).max() < 0.1                 # px
    assert ((new.orientation[m] >= 0) & (new.orientation[m] < 180)).all()


@pytest.mark.parametrize("name", ["finger00000_c0_front.png", "finger00002_c0_left.png"])
def test_prior_slope_equals_ellipse_prior(name):
    from finger3d.network.infer import PRIOR_MAX_SLOPE, ellipse_prior_slope
    from finger3d.surface.silhouette import ellipse_prior
    from finger3d.units import PIXEL_MM

    path = SAMPLES / name
    if not path.exists():
        pytest.skip(f"{name} not bundled")
    mask = finger3d.reconstruct(path).mask
    _, g = ellipse_prior(mask)
    ref = np.clip(np.nan_to_num(g / PIXEL_MM), -PRIOR_MAX_SLOPE, PRIOR_MAX_SLOPE) * mask[None]
    new = np.clip(ellipse_prior_slope(mask), -PRIOR_MAX_SLOPE, PRIOR_MAX_SLOPE)
    assert new.dtype == np.float32 and (new[:, ~mask] == 0).all()
    np.testing.assert_allclose(new, ref, atol=2e-4)


def test_bench_prints_the_per_photo_stage_table(monkeypatch, tmp_path, capsys):
    """``finger3d bench``'s per-photo table: every stage row for each photo (full size with and
    without the rig, half size, synthetic) and the issue's goals; behaviour only."""
    from finger3d.commands import bench
    from finger3d.config import PipelineConfig

    monkeypatch.setattr(bench, "FULL_SIZE_DS1", tmp_path / "absent.png")   # half size x2
    photos = bench.stage_photos()
    assert [label.split(" (")[0] for label, _, _ in photos] == [
        "full, rig ds1", "full, no rig", "half size", "synthetic"]
    assert [rig for _, _, rig in photos] == ["ds1", None, None, None]
    rows = [(label, bench.time_photo(img, PipelineConfig(), rig, repeats=1))
            for label, img, rig in photos[2:]]
    bench.print_photos(rows, 1)
    out = capsys.readouterr().out
    for key in bench.PHOTO_ROWS:
        assert key in out
    assert "reconstruction + ellipsoidal <= 10 ms" in out
    for _, r in rows:
        m = r["median"]
        assert m["wall"] >= m["preprocess"] + m["network"] > 0
        assert m["reconstruction+ellipsoidal"] == pytest.approx(
            m["integration"] + m["unwarp:ellipsoidal"])


REFERENCE = Path(__file__).parent / "data" / "preprocess_reference_issue23.npz"
FULL_DS1 = Path("/work/shared/data/ds1/raw/1/1_1_1_0.png")
REFERENCE_PHOTOS = {
    "ds1_full_1_1_1_0": FULL_DS1,
    "ds1_half_1_1_1_0": ASSETS_DIR / "real" / "ds1" / "raw" / "1_1_1_0.png",
    "ds1_half_1_2_1_0": ASSETS_DIR / "real" / "ds1" / "raw" / "1_2_1_0.png",
    "synthetic_finger00000_c0_front": SAMPLES / "finger00000_c0_front.png",
    "synthetic_finger00001_c0_left": SAMPLES / "finger00001_c0_left.png",
}


@pytest.mark.parametrize("key", list(REFERENCE_PHOTOS))
def test_preprocessing_matches_the_reference_before_the_speed_work(key):
    """Scale within 1%, yaw within 0.5 deg and input-frame mask IoU >= 0.99 against the
    preprocessing of revision 66ee475 (before issue 23's speed work), stored in tests/data."""
    from finger3d.config import PreprocessConfig
    from finger3d.io import load_image
    from finger3d.preprocess import preprocess

    path = REFERENCE_PHOTOS[key]
    if not path.exists():
        pytest.skip(f"{path} not present")
    ref = np.load(REFERENCE)
    p = preprocess(load_image(path)[0], PreprocessConfig())
    assert p.scale == pytest.approx(float(ref[f"{key}__scale"]), rel=0.01)
    assert abs(p.yaw_deg - float(ref[f"{key}__yaw"])) <= 0.5
    shape = tuple(ref[f"{key}__shape"])
    mask = np.unpackbits(ref[f"{key}__mask"])[: shape[0] * shape[1]].reshape(shape).astype(bool)
    iou = (mask & p.input_mask).sum() / (mask | p.input_mask).sum()
    assert iou >= 0.99
