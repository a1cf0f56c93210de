"""finger3d.preprocess: scale, yaw, tip, frames, errors; on made-up fingers, ds1 and synth samples.

Measured numbers are printed (run with ``-s`` to see them).
"""
from __future__ import annotations

import csv
import dataclasses
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from finger3d import ridges
from finger3d.config import PreprocessConfig
from finger3d.errors import ConfigError, NoFingerError
from finger3d.io import read_image
from finger3d.preprocess import (Preprocessed, finger_axis, preprocess, segment_finger,
                                 to_input, to_preprocessed)

ASSETS = Path(__file__).resolve().parent.parent / "assets"
DS1 = ASSETS / "real" / "ds1"
SAMPLES = ASSETS / "samples"
DS1_VIEW0 = sorted((DS1 / "raw").glob("*_0.png"))
DS1_MAGNIFICATION = 2 * 0.58      # device-print px per ds1 view-0 px (rig, fitted by matching)
# The data notes' nominal scale 2 x 0.58 x 10 / 9.1 = 1.28 assumes a 9.1 px device-print period.
# Measured in the central disk of the 21 device prints (tests below print it): autocorrelation
# across the ridges 8.9 px (median), Fourier 8.6 px; no estimator reads 9.1 there. The
# reference is therefore 2 x 0.58 x 10 / 8.9 = 1.30 (see README "Results").
DS1_SIRE_DISK_PERIOD_PX = 8.9
# The period rule's target (preprocessed px): the mean period of 500 ppi contact prints, 9.04
TARGET = PreprocessConfig().target_ridge_period_px
DS1_NOMINAL_SCALE = DS1_MAGNIFICATION * TARGET / DS1_SIRE_DISK_PERIOD_PX


# --------------------------------------------------------------------------------- helpers
def made_up_finger(yaw_deg: float, period: float = 8.0, shape=(480, 640), width: float = 200.0,
                   seed: int = 0) -> np.ndarray:
    """A finger-shaped bright region (rounded tip, base cut by the image border) with whorl
    ridges of a constant ``period`` px, on a dark noisy background; the tip points ``yaw_deg``
    CCW on screen from "up"."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    a = np.radians(yaw_deg)
    d = np.array([-np.sin(a), -np.cos(a)])             # tip direction, image coords
    perp = np.array([-d[1], d[0]])
    c = np.array([w / 2.0, h / 2.0])
    cap = c + 0.6 * width * d                           # centre of the rounded tip
    s = (xx - c[0]) * d[0] + (yy - c[1]) * d[1]
    lat = (xx - c[0]) * perp[0] + (yy - c[1]) * perp[1]
    r = width / 2.0
    inside = ((np.abs(lat) <= r) & (s <= 0.6 * width)) | (np.hypot(xx - cap[0], yy - cap[1]) <= r)
    rad = np.hypot(xx - c[0] - 0.2 * width * d[0], yy - c[1] - 0.2 * width * d[1])
    ridges_ = 0.5 + 0.5 * np.cos(2 * np.pi * rad / period)
    shade = np.clip(1.0 - (lat / r) ** 2, 0, 1) ** 0.3
    img = np.where(inside, (0.35 + 0.45 * ridges_) * (0.5 + 0.5 * shade), 0.05)
    img = img + np.random.default_rng(seed).normal(0, 0.02, shape)
    return np.clip(img, 0, 1).astype(np.float32)


def axis_tilt_deg(mask: np.ndarray) -> float:
    """Angle of the mask's long axis from vertical (deg)."""
    mo = cv2.moments(mask.astype(np.uint8), binaryImage=True)
    ang = 0.5 * np.degrees(np.arctan2(2 * mo["mu11"], mo["mu20"] - mo["mu02"]))  # from +x
    return float((ang % 180.0) - 90.0)


def tip_is_on_top(mask: np.ndarray, frac: float = 0.15) -> bool:
    """The narrower (rounded) end of an upright mask is at the top."""
    rows = np.nonzero(mask.any(axis=1))[0]
    n = max(int(frac * (rows[-1] - rows[0])), 1)
    return mask[rows[0]:rows[0] + n].sum() < mask[rows[-1] - n + 1:rows[-1] + 1].sum()


def wrap180(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def disk_in_input(p: Preprocessed) -> tuple[float, float, float]:
    """The period disk (cx, cy, r) in input px."""
    inv = cv2.invertAffineTransform(p.transform)
    cx, cy = inv @ np.array([*p.disk_centre_xy, 1.0])
    return float(cx), float(cy), p.disk_radius_px / p.scale


# --------------------------------------------------------------------------------- made-up
@pytest.mark.parametrize("yaw", [0.0, 25.0, 90.0, -90.0, 180.0, 145.0, -60.0])
def test_made_up_finger_scale_yaw_tip(yaw):
    img = made_up_finger(yaw, period=8.0)
    p = preprocess(img, PreprocessConfig())
    assert abs(p.scale / (TARGET / 8.0) - 1) < 0.03
    assert abs(wrap180(p.yaw_deg - yaw)) < 1.0
    # the true tip direction maps to "up" and the true tip point to the top of the output mask
    a = np.radians(yaw)
    d_out = p.transform[:, :2] @ np.array([-np.sin(a), -np.cos(a)])
    assert abs(np.degrees(np.arctan2(d_out[0], -d_out[1]))) < 1.0
    h, w = 480, 640
    tip_in = np.array([w / 2.0, h / 2.0]) + (0.6 * 200 + 100) * np.array([-np.sin(a), -np.cos(a)])
    tx, ty = p.transform @ np.array([*tip_in, 1.0])
    rows = np.nonzero(p.mask.any(axis=1))[0]
    assert abs(ty - rows[0]) < 5.0
    assert abs(tx - np.nonzero(p.mask[rows[0] + 2])[0].mean()) < 3.0
    assert p.image.dtype == np.float32 and p.grey.dtype == np.float32 and p.mask.dtype == bool
    assert p.image.shape == p.mask.shape == p.grey.shape
    assert 0.0 <= p.image.min() and p.image.max() <= 1.0
    assert not p.image[~p.mask].any()
    assert set(p.timings) >= {"segment", "enhance", "yaw", "period", "warp", "total"}


@pytest.mark.parametrize("method", ["fourier", "xsignature"])
@pytest.mark.parametrize("period", [6.0, 11.0, 16.0])
def test_made_up_finger_period_methods(method, period):
    img = made_up_finger(30.0, period=period, shape=(600, 800), width=260)
    p = preprocess(img, PreprocessConfig(period_method=method))
    assert abs(p.input_ridge_period_px / period - 1) < 0.03
    # the output frame has the target period
    out = ridges.mean_ridge_period(p.grey, p.mask, region=(*p.disk_centre_xy, p.disk_radius_px))
    assert abs(out / TARGET - 1) < 0.04


def test_tip_from_shape_when_no_end_is_cut():
    """Both ends inside the image: the rounded end is the tip (the other end is cut square)."""
    img = made_up_finger(-90.0, shape=(480, 800), width=180)   # tip to the right
    img[:, :120] = 0.05                                          # square base, off the border
    p = preprocess(img)
    assert p.tip_evidence == "shape"
    assert abs(wrap180(p.yaw_deg + 90.0)) < 1.5


def test_overrides_tip_and_yaw():
    img = made_up_finger(90.0)
    p = preprocess(img, PreprocessConfig(tip_direction="right"))   # wrong on purpose
    assert abs(wrap180(p.yaw_deg + 90.0)) < 1.0 and p.tip_evidence == "config"
    q = preprocess(img, PreprocessConfig(yaw_deg=80.0))
    d_out = q.transform[:, :2] @ np.array([-1.0, 0.0])            # the true tip direction
    assert q.yaw_deg == 80.0 and abs(np.degrees(np.arctan2(d_out[0], -d_out[1])) + 10.0) < 0.5


def test_fixed_scale_for_a_rig_of_known_magnification():
    """``fixed_scale`` replaces the period-based scale; the period is still measured."""
    img = made_up_finger(0.0, period=8.0)
    p = preprocess(img, PreprocessConfig(fixed_scale=1.5))
    assert p.scale == 1.5
    assert abs(np.sqrt(abs(np.linalg.det(p.transform[:, :2]))) - 1.5) < 1e-9
    assert abs(p.input_ridge_period_px / 8.0 - 1) < 0.03


def test_transform_and_resampling_helpers():
    img = made_up_finger(35.0)
    p = preprocess(img)
    # the affine is a similarity with the reported scale and rotation
    a = p.transform[:, :2]
    assert np.allclose(np.linalg.svd(a, compute_uv=False), p.scale, rtol=1e-9)
    # input mask -> preprocessed frame == mask, and back
    m_p = to_preprocessed(p.input_mask, p.transform, p.shape)
    assert m_p.dtype == bool and (m_p & p.mask).sum() / (m_p | p.mask).sum() > 0.97
    m_in = p.to_input(p.mask)
    assert m_in.shape == p.input_shape
    assert (m_in & p.input_mask).sum() / (m_in | p.input_mask).sum() > 0.97
    # the grey image is the input resampled
    g = to_preprocessed(img, p.transform, p.shape)
    inner = cv2.erode(p.mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert np.nanmax(np.abs(g - p.grey)[inner]) < 0.1
    # float maps: NaN outside the source frame; multi-channel maps; labels stay integers
    ramp = np.tile(np.arange(p.shape[1], dtype=np.float32), (p.shape[0], 1))
    back = to_input(ramp, p.transform, p.input_shape)
    assert np.isnan(back).any() and np.isfinite(back[p.input_mask]).all()
    x_in = (p.transform[0, 0] * np.arange(p.input_shape[1])[None, :]
            + p.transform[0, 1] * np.arange(p.input_shape[0])[:, None] + p.transform[0, 2])
    ok = np.isfinite(back)
    assert np.abs(back[ok] - x_in[ok]).max() < 1e-2
    two = to_input(np.stack([ramp, 2 * ramp]), p.transform, p.input_shape)
    assert two.shape == (2, *p.input_shape) and np.allclose(two[1][ok], 2 * back[ok], atol=1e-3)
    labels = (p.mask.astype(np.int32) * 7)
    lab_in = to_input(labels, p.transform, p.input_shape)
    assert lab_in.dtype == np.int32 and set(np.unique(lab_in)) <= {0, 7}
    near = to_input(ramp, p.transform, p.input_shape, interpolation="nearest")
    assert np.allclose(near[ok], np.rint(near[ok]))


# --------------------------------------------------------------------------------- errors
@pytest.mark.parametrize("kind", ["black", "white", "grey", "noise", "blob", "tiny"])
def test_no_finger(kind):
    h, w = 300, 400
    rng = np.random.default_rng(0)
    if kind == "black":
        img = np.zeros((h, w), np.float32)
    elif kind == "white":
        img = np.ones((h, w), np.float32)
    elif kind == "grey":
        img = np.full((h, w), 0.5, np.float32) + rng.normal(0, 0.003, (h, w)).astype(np.float32)
    elif kind == "noise":
        img = rng.random((h, w)).astype(np.float32)
    elif kind == "blob":                                # a smooth bright finger shape, no ridges
        img = (made_up_finger(0.0, shape=(h, w), width=150) > 0.2).astype(np.float32)
        img = cv2.GaussianBlur(img * 0.7 + 0.05, (0, 0), 3) + rng.normal(0, 0.01, (h, w)).astype(np.float32)
    else:
        img = np.full((h, w), 0.05, np.float32)
        img[100:110, 100:110] = 0.8
    with pytest.raises(NoFingerError) as exc:
        preprocess(np.clip(img, 0, 1).astype(np.float32))
    assert str(exc.value)


@pytest.mark.parametrize("bad", [dict(clahe_clip_limit=0), dict(central_disk_fraction=0),
                                 dict(min_ridge_period_px=50), dict(period_method="hong"),
                                 dict(period_agreement=0.9),
                                 dict(tip_direction="north"), dict(hysteresis_fraction=2),
                                 dict(fixed_scale=0.0), dict(axis_ramp_reach=-0.1),
                                 dict(axis_ramp_level=0.0)])
def test_bad_config(bad):
    with pytest.raises(ConfigError):
        preprocess(made_up_finger(0.0), dataclasses.replace(PreprocessConfig(), **bad))


def test_uint8_input_accepted():
    img = made_up_finger(10.0)
    p = preprocess((img * 255).astype(np.uint8))
    assert abs(p.scale / (TARGET / 8.0) - 1) < 0.03


# --------------------------------------------------------------------------------- ds1 (real)
def _sire_disk(path: Path):
    s = read_image(path)
    m, _ = segment_finger(s, PreprocessConfig())
    ys, xs = np.nonzero(m)
    return s, m, (xs.mean(), ys.mean(), np.sqrt(0.2 * m.sum() / np.pi))


def _sire_period(name: str, method: str) -> float:
    """Mean period of the device's unwrapped print of the same capture, in its central disk."""
    s, m, disk = _sire_disk(DS1 / "sire" / f"SIRE-{name}_1.png")
    if method == "autocorrelation":
        return ridges.autocorrelation_period(s, m, region=disk)
    return ridges.mean_ridge_period(s, m, method, region=disk)


@pytest.fixture(scope="module")
def ds1_results():
    if not DS1_VIEW0:
        pytest.skip("assets/real/ds1 is missing")
    out = {}
    for f in DS1_VIEW0:
        name = f.name[:-len("_1_0.png")]
        img = read_image(f)
        p = preprocess(img, PreprocessConfig())
        sire_scale = DS1_MAGNIFICATION * TARGET / _sire_period(name, "fourier")
        acf_scale = TARGET / ridges.autocorrelation_period(img, p.input_mask, region=disk_in_input(p))
        out[name] = (p, sire_scale, acf_scale)
    print(f"\nds1 view 0: scale, vs nominal {DS1_NOMINAL_SCALE:.3f}, vs SIRE-derived, vs the "
          "autocorrelation of the same disk, yaw, output axis tilt, tip on top, ms")
    for name, (p, s_sire, s_acf) in out.items():
        print(f"  {name:5s} {p.scale:.3f} {100 * (p.scale / DS1_NOMINAL_SCALE - 1):+6.1f}% "
              f"{100 * (p.scale / s_sire - 1):+6.1f}% {100 * (p.scale / s_acf - 1):+6.1f}%  "
              f"{p.yaw_deg:7.2f} {axis_tilt_deg(p.mask):+.2f} {tip_is_on_top(p.mask)} "
              f"{1e3 * p.timings['total']:.0f}")
    return out


def test_ds1_yaw_and_tip(ds1_results):
    for name, (p, _, _) in ds1_results.items():
        assert abs(axis_tilt_deg(p.mask)) < 3.0, name
        assert tip_is_on_top(p.mask), name
        assert p.tip_evidence == "border", name
    # the fingertip points left on every landscape image here, up on 1_4 (portrait)
    yaws = {n: p.yaw_deg for n, (p, _, _) in ds1_results.items()}
    assert abs(wrap180(yaws.pop("1_4"))) < 10.0
    assert all(abs(wrap180(y - 90.0)) < 10.0 for y in yaws.values())


def test_ds1_scale_against_sire(ds1_results):
    """Scale vs the per-finger value implied by the rig magnification (2 x 0.58) and the period
    of the device's own unwrapped print of the same capture (same estimator, so its calibration
    cancels): the estimator must see the same ridges in the photo as in the device print.
    The per-finger reference is itself rough: the device's disk is not the same skin as the
    photo's, and its print is stretched by its own unwarping. On 1_4 the photo's disk has a
    period 21% shorter than the device print's by the autocorrelation reference too (an
    estimator-independent disagreement), so the per-finger bound is 15% on the others and
    the estimator is held to the same-disk reference below."""
    err = {n: p.scale / s - 1 for n, (p, s, _) in ds1_results.items()}
    assert abs(np.median(list(err.values()))) < 0.05
    assert all(abs(e) < 0.15 for n, e in err.items() if n != "1_4"), err
    assert abs(err["1_4"]) < 0.20, err


def test_ds1_scale_against_autocorrelation(ds1_results):
    """The estimator against an independent one on the same disk of each real photo: the lag of
    the first peak of the mean autocorrelation across the ridges (unbiased within 1% on
    print-like synthetic ridges, tests/test_ridges.py). Measured with the default x-signature:
    median -0.9%, largest +7.6% (2_7; the Fourier estimator: median +1.1%, largest +7.4% on
    1_2, real skin reading 2-4% shorter by it), hence 8% per image (deterministic: same input,
    same code, same number)."""
    err = np.array([p.scale / s - 1 for p, _, s in ds1_results.values()])
    assert abs(np.median(err)) < 0.05, err
    assert np.all(np.abs(err) < 0.08), err


def test_ds1_device_print_period():
    """The device prints' period in their central disk, by two estimators (the nominal scale
    rests on it): 8.9 px, not the 9.1 px of the data notes."""
    sire = sorted((DS1 / "sire").glob("SIRE-*.png"))
    if not sire:
        pytest.skip("assets/real/ds1 is missing")
    acf, four = [], []
    for f in sire:
        s, m, disk = _sire_disk(f)
        acf.append(ridges.autocorrelation_period(s, m, region=disk))
        four.append(ridges.mean_ridge_period(s, m, "fourier", region=disk))
    acf, four = np.array(acf), np.array(four)
    print(f"\ndevice prints, central disk: autocorrelation median {np.nanmedian(acf):.2f} px, "
          f"Fourier median {np.median(four):.2f} px ({len(sire)} prints)")
    assert abs(np.nanmedian(acf) / DS1_SIRE_DISK_PERIOD_PX - 1) < 0.02
    assert abs(np.median(four) / DS1_SIRE_DISK_PERIOD_PX - 1) < 0.05


def test_ds1_scale_against_nominal_median(ds1_results):
    """The issue's median goal vs the rig's magnification: 5%. Measured with the default
    x-signature estimator +3.5% (the Fourier estimator: +6.0%)."""
    err = np.array([p.scale / DS1_NOMINAL_SCALE - 1 for p, _, _ in ds1_results.values()])
    assert abs(np.median(err)) < 0.05, err


@pytest.mark.xfail(reason="per finger the period-based scale follows the finger's own ridge period "
                          "in the disk, not the rig's magnification: 1_4 +15.3%, 2_6 -10.6% "
                          "(on 1_4 the autocorrelation of the same disk agrees within 4.4%), while "
                          "matching confirms the rig's magnification for every finger "
                          "(tools/ds1_scale_sweep.py)", strict=True)
def test_ds1_scale_against_nominal_every_image(ds1_results):
    err = np.array([p.scale / DS1_NOMINAL_SCALE - 1 for p, _, _ in ds1_results.values()])
    assert np.all(np.abs(err) < 0.10), err


# --------------------------------------------------------------------------------- synthetic
def _sample_rows():
    man = SAMPLES / "manifest.csv"
    if not man.exists():
        return []
    with open(man) as fh:
        rows = [r for r in csv.DictReader(fh) if r["kind"] == "contactless"]
    return [r for r in rows if (SAMPLES / r["image"]).exists() and (SAMPLES / r["truth"]).exists()]


@pytest.fixture(scope="module")
def synth_results():
    rows = _sample_rows()
    if not rows:
        pytest.skip("assets/samples has no contactless samples")
    import json

    from finger3d.synth.camera import TIP_ANGLES_DEG

    def load(npz):                      # the fields used here, read straight from the file
        z = np.load(npz)
        meta = z["meta_json"]
        meta = json.loads(str(meta.reshape(-1)[0] if meta.ndim else meta.item()))
        return z["mask"].astype(bool), z["period"].astype(np.float32), meta

    out = []
    print("\nsynthetic samples: scale vs truth period in the disk, vs finger mean period, yaw err")
    for r in rows:
        img = read_image(SAMPLES / r["image"])
        mask, period, meta = load(SAMPLES / r["truth"])
        p = preprocess(img, PreprocessConfig())
        cx, cy, rad = disk_in_input(p)
        yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
        disk = ((xx - cx) ** 2 + (yy - cy) ** 2 <= rad ** 2) & mask & np.isfinite(period)
        s_disk = TARGET / float(np.mean(period[disk]))
        s_finger = meta["mm_per_px_at_pad"] * TARGET / meta["mean_period_mm"]
        pose = meta["pose"]
        yaw_true = TIP_ANGLES_DEG[pose["tip_direction"]] + pose["yaw_deg"]
        e_yaw = wrap180(p.yaw_deg - yaw_true)
        out.append((r["image"], p.scale / s_disk - 1, p.scale / s_finger - 1, e_yaw))
        print(f"  {r['image']:28s} {100 * out[-1][1]:+5.1f}% {100 * out[-1][2]:+5.1f}% {e_yaw:+.2f}")
    return out


def test_synthetic_scale(synth_results):
    """Against the truth period map averaged over the same disk. That map is itself only good
    to about +-5% locally (the grown master ridges do not follow the requested period field
    exactly: block estimates / truth on the master prints have an IQR of 0.95-1.06), so the
    bound is 5% on front views and 10% on the strongly foreshortened side views."""
    err = np.array([e for _, e, _, _ in synth_results])
    front = np.array(["_front" in n for n, _, _, _ in synth_results])
    assert np.all(np.abs(err[front]) < 0.05), err
    assert np.all(np.abs(err) < 0.10), err
    assert np.median(np.abs(err)) < 0.03, err


@pytest.mark.parametrize("method", ["fourier", "xsignature", "autocorrelation"])
def test_synthetic_scale_every_period_method(method):
    """Each ``period_method`` against the truth period in the same disk of the sample views
    (measured: largest error Fourier 1.5%, x-signature 1.6%, autocorrelation 3.0%)."""
    rows = _sample_rows()
    if not rows:
        pytest.skip("assets/samples has no contactless samples")
    cfg = PreprocessConfig(period_method=method)
    errs = []
    for r in rows:
        img = read_image(SAMPLES / r["image"])
        z = np.load(SAMPLES / r["truth"])
        mask, period = z["mask"].astype(bool), z["period"].astype(np.float32)
        p = preprocess(img, cfg)
        cx, cy, rad = disk_in_input(p)
        yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
        disk = ((xx - cx) ** 2 + (yy - cy) ** 2 <= rad ** 2) & mask & np.isfinite(period)
        errs.append(p.scale * float(np.mean(period[disk])) / TARGET - 1)
    print(f"\n{method}: scale error vs truth, %:", np.round(100 * np.array(errs), 1))
    assert np.all(np.abs(errs) < 0.05), errs


def test_synthetic_yaw(synth_results):
    """End to end (our segmentation), the goal: within 2 deg of the truth on every view, median
    under 1 deg. finger00000 front was 2.6 deg off: its right rim is in shadow, darker than the
    background beside it, and the threshold lost it in a band widening from 14 px near the tip
    to 45 px at the base, a wedge that tilted the row mid-points; the chord ends for the fit now
    move out to the foot of the grey ramp (``_ramp_ends``), see the test below."""
    err = np.abs([e for _, _, _, e in synth_results])
    assert np.all(err < 2.0), err
    assert np.median(err) < 1.0, err


def test_yaw_chord_ends_at_the_foot_of_the_grey_ramp():
    """The refinement is what fixes finger00000 front (off: 2.5 deg, on: 0.7 deg)."""
    rows = [r for r in _sample_rows() if r["image"] == "finger00000_c0_front.png"]
    if not rows:
        pytest.skip("assets/samples has no finger00000 front view")
    import json

    from finger3d.synth.camera import TIP_ANGLES_DEG

    img = read_image(SAMPLES / rows[0]["image"])
    z = np.load(SAMPLES / rows[0]["truth"])
    pose = json.loads(str(z["meta_json"].reshape(-1)[0]))["pose"]
    truth = TIP_ANGLES_DEG[pose["tip_direction"]] + pose["yaw_deg"]
    on = preprocess(img, PreprocessConfig())
    off = preprocess(img, PreprocessConfig(axis_ramp_reach=0.0))
    assert abs(wrap180(on.yaw_deg - truth)) < 1.2
    assert abs(wrap180(off.yaw_deg - truth)) > 2.0


def test_ramp_ends_lit_edge_and_shaded_rim():
    """Foot of the ramp: past a steep lit edge onto a gently sloping background (not to the end
    of the slope), and down a long shaded rim to its dark valley (not stopping at a level)."""
    from finger3d.preprocess import _ramp_ends

    x = np.arange(80, dtype=np.float32)
    lit = np.where(x < 10, 0.6 - 0.04 * x, 0.2 - 0.001 * (x - 10))       # steep, then gentle
    rim = np.where(x < 40, 0.3 - 0.005 * x, 0.1 + 0.002 * (x - 40))     # long fall, valley, rise
    grey = np.stack([lit, rim]).astype(np.float32)
    d = _ramp_ends(grey, np.array([0, 1]), np.array([0, 0]), 1, 70, 0.25)
    assert 9 <= d[0] <= 11 and 39 <= d[1] <= 41, d


def test_synthetic_yaw_on_true_masks():
    rows = _sample_rows()
    if not rows:
        pytest.skip("assets/samples has no contactless samples")
    import json

    from finger3d.synth.camera import TIP_ANGLES_DEG

    errs = []
    for r in rows:
        z = np.load(SAMPLES / r["truth"])
        meta = json.loads(str(z["meta_json"].reshape(-1)[0]))
        pose = meta["pose"]
        axis = finger_axis(z["mask"].astype(bool), PreprocessConfig())
        errs.append(wrap180(axis.yaw_deg - TIP_ANGLES_DEG[pose["tip_direction"]] - pose["yaw_deg"]))
    print("\nyaw error on the true masks:", np.round(errs, 2))
    assert np.all(np.abs(errs) < 2.0), errs


# --------------------------------------------------------------------------------- speed
@pytest.mark.benchmark
def test_speed_1280x1024():
    """CPU time of one call on one thread (robust on a shared machine; wall time is printed)."""
    img = made_up_finger(90.0, period=16.0, shape=(1024, 1280), width=420)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        preprocess(img)
        c, t = time.process_time(), time.perf_counter()
        for _ in range(5):
            p = preprocess(img)
        cpu, wall = (time.process_time() - c) / 5, (time.perf_counter() - t) / 5
    finally:
        cv2.setNumThreads(threads)
    print(f"cpu {cpu * 1e3:.1f} ms, wall {wall * 1e3:.1f} ms",
          {k: round(v * 1e3, 1) for k, v in p.timings.items()})
    assert cpu < 0.1


def test_small_photos_are_measured_enlarged():
    """Quarter-size ds1 views (ridges ~4 px) are measured on a copy enlarged to ~8 px: the period
    agrees with the one measured at twice the size within 15% on at least 22 of 27 views
    (measured: 23 of 27 here, 14 without the enlargement; 25 of 27 at 1/4 of the full-size
    photos against the full size, 13 without), and
    the result stays in the small photo's frame (transform, input mask, period in its px)."""
    import warnings

    import cv2

    views = sorted((DS1 / "raw").glob("*.png"))
    if not views:
        pytest.skip("assets/real/ds1 is missing")
    ok = 0
    for f in views:
        img = read_image(f)
        small = cv2.resize(img, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = preprocess(img).input_ridge_period_px
            p = preprocess(small)
        ok += abs(2 * p.input_ridge_period_px / ref - 1) < 0.15
        assert p.input_shape == small.shape and p.input_mask.shape == small.shape
        back = p.to_input(p.mask.astype(np.float32)) > 0.5
        inter = (back & p.input_mask).sum()
        assert inter / max((back | p.input_mask).sum(), 1) > 0.9, f.name
    assert ok >= 22, ok


@pytest.mark.parametrize("radius", [3, 9, 20])
def test_border_smoothing_on_the_bounding_box_equals_the_whole_image(radius):
    """The segmentation's opening and closing, worked on the mask's bounding box plus a
    margin, give the mask they give on the whole image: a blob with spurs and notches, alone,
    cut by the image border, and two blobs."""
    from finger3d.preprocess import _close, _largest_filled, _open, _smooth_border

    rng = np.random.default_rng(radius)
    yy, xx = np.mgrid[0:240, 0:320]
    blob = (((xx - 150) / 70.0) ** 2 + ((yy - 120) / 90.0) ** 2 <= 1).astype(np.uint8)
    blob[rng.integers(30, 210, 40), rng.integers(80, 220, 40)] ^= 1          # pits and specks
    blob[115:120, 215:260] = 1                                               # a spur
    cases = {"inside": blob, "cut by the border": np.roll(blob, 140, axis=1),
             "two blobs": blob | np.roll(blob, -120, axis=1) * (xx < 60)}
    for name, mask in cases.items():
        whole = _largest_filled(_close(_open(mask, radius), radius))
        assert np.array_equal(_smooth_border(mask, radius), whole), name
        assert whole.any() and not np.array_equal(whole, mask), name     # it did smooth
