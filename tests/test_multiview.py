"""Three-view shape from silhouette (finger3d.surface.multiview): registration, the camera-angle
estimator, the labels against synthetic truth, the shipped ds1 copies' consistency, the rig's
geometry block."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from finger3d.surface import multiview as MV

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "assets" / "samples"
DS1_HALF = ROOT / "assets" / "real" / "ds1"


# ------------------------------------------------------------------ angle estimator
@pytest.mark.parametrize("p1,p2", [(45.0, -45.0), (40.0, -52.0), (30.0, -60.0)])
def test_angles_from_normal(p1, p2):
    a, b = np.radians(p1), np.radians(p2)
    n = np.array([np.sin(b - a), -np.sin(b), np.sin(a)]) * 3.7
    q1, q2 = MV._angles_from_normal(n)
    assert np.degrees([q1, q2]) == pytest.approx([p1, p2], abs=1e-6)
    q1, q2 = MV._angles_from_normal(-n)          # the normal's sign does not matter
    assert np.degrees([q1, q2]) == pytest.approx([p1, p2], abs=1e-6)


def _ellipse_rig(angles_deg, seed=0, rows=400, cols=480, px=0.05):
    """Silhouettes (common frame) of a finger of elliptic cross-sections whose centre line bends
    in X and Z, seen by orthographic cameras at ``angles_deg`` about the axis."""
    rng = np.random.default_rng(seed)
    s = np.arange(rows) * px
    a = 8.0 * np.sqrt(np.clip(s / 6.0, 0, 1)) + 0.2
    b = 0.75 * a
    cx = 0.6 * np.sin(s / 7.0 + rng.uniform(0, 6)) - 0.3 * (s / 20.0) ** 2
    cz = 0.8 * np.cos(s / 5.0 + rng.uniform(0, 6)) + 0.5 * np.exp(-s / 3.0)
    t = (np.arange(cols) - 0.5 * (cols - 1)) * px
    regs = []
    for ang in angles_deg:
        p = np.radians(ang)
        half = np.sqrt((a * np.cos(p)) ** 2 + (b * np.sin(p)) ** 2)
        m = np.cos(p) * cx + np.sin(p) * cz
        mask = np.abs(t[None, :] - m[:, None]) <= half[:, None]
        mask[: MV.TIP_ROW] = False
        regs.append(MV.ViewRegistration(np.eye(3)[:2], mask.shape, px, mask, np.ones_like(mask),
                                        mask.astype(np.float32), 0.0, 0.5 * (cols - 1)))
    return regs


def test_estimate_angles_recovers_a_known_rig():
    """A rig of +-45 deg (and an asymmetric one) is recovered from ellipse silhouettes alone when
    the finger's centre line bends in both X and Z (the centres then span the plane)."""
    for truth in ([0.0, 45.0, -45.0], [0.0, 38.0, -50.0]):
        cents = []
        for seed in range(4):
            prof = MV.row_profiles(_ellipse_rig(truth, seed), smooth_rows_px=0.0)
            # the same least-squares line removed from every view, as align_axes does
            rows = np.flatnonzero(prof.valid)
            c = prof.centre[:, rows]
            x = np.stack([np.ones(rows.size), rows], 1)
            c = c - (x @ np.linalg.lstsq(x, c.T, rcond=None)[0]).T
            cents.append(c)
        fit = MV.estimate_angles(cents)
        assert fit.angles_deg == pytest.approx(truth, abs=2.0)


def test_fit_ellipses_inverts_the_projection():
    regs = _ellipse_rig([0.0, 45.0, -45.0], seed=3)
    prof = MV.row_profiles(regs, smooth_rows_px=0.0)
    a, b, cx, cz = MV.fit_ellipses(prof.half, prof.centre, [0.0, 45.0, -45.0])
    ok = prof.valid & np.isfinite(b)
    assert np.nanmedian(np.abs(b[ok] / a[ok] - 0.75)) < 0.03


# ------------------------------------------------------------------ frames
def test_common_to_frame_applies_the_chain_rule():
    """A plane depth z = 0.01 x + 0.02 y (mm, common px) sent into a rotated, scaled frame has
    the gradient of its resampled depth there."""
    h, w = 200, 180
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    depth = (0.01 * xs + 0.02 * ys).astype(np.float32)
    grad = np.stack([np.full((h, w), 0.01), np.full((h, w), 0.02)]).astype(np.float32)
    mask = np.zeros((h, w), bool)
    mask[20:180, 20:160] = True
    to_common = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    import cv2

    i2d = cv2.getRotationMatrix2D((90.0, 100.0), 30.0, 1.7)
    d, g, m = MV.common_to_frame(depth, grad, mask, to_common, i2d, (340, 340))
    assert m.sum() > 20000
    gy_fd, gx_fd = np.gradient(np.where(m, d, np.nan).astype(np.float64))
    inner = m & np.isfinite(gx_fd) & np.isfinite(gy_fd)
    assert np.nanmedian(np.abs(g[0][inner] - gx_fd[inner])) < 1e-4
    assert np.nanmedian(np.abs(g[1][inner] - gy_fd[inner])) < 1e-4


# ------------------------------------------------------------------ synthetic truth
def _synthetic_views(i):
    from finger3d.io import read_image
    from finger3d.synth import load_truth

    ims, ppis, truths = [], [], []
    for v in ("front", "right", "left"):
        t = load_truth(SAMPLES / f"finger0000{i}_c0_{v}.npz")
        ims.append(read_image(SAMPLES / f"finger0000{i}_c0_{v}.png"))
        # the silhouette's scale: the camera's focal length at the finger axis' distance
        ppis.append(25.4 * t.meta["camera"]["focal_px"] / t.meta["pose"]["translation"][2])
        truths.append(t)
    return ims, ppis, truths


#: measured on the three bundled samples (perspective cameras at 81-108 mm, roll +-45 deg):
#: 0.14-0.57 mm per view, best plane removed (the generator's sections are not ellipses and the
#: cameras not orthographic); the bound leaves a margin
SYNTH_RMS_BOUND_MM = 0.65
SYNTH_MEAN_BOUND_MM = 0.40


def test_sfs_recovers_the_synthetic_truth():
    rms = []
    for i in range(3):
        ims, ppis, truths = _synthetic_views(i)
        regs = MV.register_views(ims, ppis, ["up"] * 3)
        shape = MV.shape_from_views(regs, [0.0, 45.0, -45.0])
        for k, t in enumerate(truths):
            d, g, m = MV.label_in_frame(shape, k, None, regs[k].input_shape)
            mm = m & t.mask
            assert mm.sum() > 0.8 * t.mask.sum()          # the label covers the finger
            assert np.isfinite(g[:, mm]).all()
            rms.append(MV.plane_removed_rms(d, t.depth, mm))
    assert max(rms) < SYNTH_RMS_BOUND_MM, rms
    assert np.mean(rms) < SYNTH_MEAN_BOUND_MM, rms


def test_cross_view_chain_is_consistent_on_synthetic():
    ims, ppis, _ = _synthetic_views(1)
    regs = MV.register_views(ims, ppis, ["up"] * 3)
    shape = MV.shape_from_views(regs, [0.0, 45.0, -45.0])
    for j, k in ((0, 1), (0, 2), (1, 2)):
        rms, n = MV.cross_view_residual(shape, j, k)
        assert n > 10000 and rms < 0.05


# ------------------------------------------------------------------ ds1 (shipped half-size copies)
#: measured on the shipped copies (tools/ds1_sfs_labels.py): cross-view chain 0.011-0.039 mm;
#: front+side1 against front+side2, best plane removed, per view 0.18-1.12 mm over the 9
#: fingers (median 0.47 / 0.55 / 0.55 for views 0 / 1 / 2); on 1_2, 2_7, 2_9 0.31-0.75 mm
DS1_CHAIN_BOUND_MM = 0.05
DS1_PAIR_BOUND_MM = 0.9


@pytest.mark.skipif(not DS1_HALF.is_dir(), reason="no shipped ds1 copies")
def test_ds1_half_labels_consistency(tmp_path):
    import sys

    sys.path.insert(0, str(ROOT / "tools"))
    from ds1_sfs_labels import ds1_captures, label_finger

    from finger3d.rig import load_rig

    rig = load_rig("ds1")
    angles = [rig.geometry["angles_deg"][v.name] for v in rig.views]
    caps = ds1_captures(DS1_HALF)
    pair = []
    for finger in ("1_2", "2_7", "2_9"):
        regs, shape = label_finger(caps[finger], rig, angles)
        assert shape.rows.sum() * regs[0].pixel_mm > 20.0      # > 20 mm of the finger labelled
        for j, k in ((0, 1), (0, 2), (1, 2)):
            rms, n = MV.cross_view_residual(shape, j, k)
            assert rms < DS1_CHAIN_BOUND_MM
        for v in range(3):
            pair.append(MV.pair_consistency(regs, angles, view=v)[1])
    assert max(pair) < DS1_PAIR_BOUND_MM, pair

    # the label as the evaluation reads it, and the ShapeSource on it
    from finger3d.evaluation.protocols import ds1_samples
    from finger3d.evaluation.verification import ShapeSource

    for k, p in enumerate(caps["2_9"]):
        np.savez_compressed(tmp_path / f"{p.stem}.npz", depth=shape.depth[k], gradient=shape.gradient[k],
                            mask=shape.mask[k], to_common=regs[k].to_common)
    sample = [s for s in ds1_samples(DS1_HALF) if s.kind == "contactless" and s.finger == "2_9"
              and s.view == "1"][0]
    out = ShapeSource(shape="sfs", labels=tmp_path, rig="ds1")(sample, ("raw", "ellipsoidal"))
    assert out["ellipsoidal"].mask.mean() > 0.3
    prior = ShapeSource(shape="prior", rig="ds1")(sample, ("ellipsoidal",))
    assert prior["ellipsoidal"].image.shape[0] > 300


# ------------------------------------------------------------------ rig geometry block
def test_ds1_rig_has_the_geometry_block():
    from finger3d.rig import load_rig, rig_from_dict

    rig = load_rig("ds1")
    ang = rig.geometry["angles_deg"]
    assert ang["front"] == 0.0 and ang["side1"] == pytest.approx(45.0) and ang["side2"] == pytest.approx(-45.0)
    again = rig_from_dict(json.loads(json.dumps(rig.to_dict())), "again")
    assert again.geometry == rig.geometry
    assert again.calibration == rig.calibration
    assert [v.input_ppi for v in again.views] == [v.input_ppi for v in rig.views]


def test_rig_geometry_must_be_an_object():
    from finger3d.errors import ConfigError
    from finger3d.rig import load_rig, rig_from_dict

    d = load_rig("ds1").to_dict()
    d["geometry"] = [45, -45]
    with pytest.raises(ConfigError):
        rig_from_dict(d, "bad")
