"""Physical scale: input_ppi, rig profiles, the network's frame, calibration, scale in outputs."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import finger3d
from finger3d import PipelineConfig, PreprocessConfig
from finger3d.errors import ConfigError, InputNotFoundError
from finger3d.rig import load_rig, rig_from_dict
from finger3d.units import (CONTACT_RIDGE_PERIOD_500PPI_PX, PERIOD_RULE_TARGET_PX, PIXEL_MM,
                            PRINT_PIXEL_MM, scale_from_ppi)

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "assets" / "samples"
DS1 = ROOT / "assets" / "real" / "ds1"


def _meta(stem: str) -> dict:
    return json.loads(str(np.load(SAMPLES / f"{stem}.npz")["meta_json"]))


def test_scale_from_ppi_is_physical():
    # 508 ppi on the finger is exactly 0.05 mm per input px: the preprocessed frame's pixel
    assert scale_from_ppi(25.4 / PIXEL_MM) == pytest.approx(1.0)
    assert scale_from_ppi(1000.0) == pytest.approx(25.4 / 1000 / 0.05)


def test_period_rule_targets_500ppi_contact_prints():
    assert PreprocessConfig().target_ridge_period_px == pytest.approx(PERIOD_RULE_TARGET_PX)
    # the target is the contact prints' period at 500 ppi, expressed in 0.05 mm pixels
    assert PERIOD_RULE_TARGET_PX * PIXEL_MM == pytest.approx(CONTACT_RIDGE_PERIOD_500PPI_PX * PRINT_PIXEL_MM)
    assert 8.5 <= CONTACT_RIDGE_PERIOD_500PPI_PX <= 9.2


def test_input_ppi_sets_the_scale_and_prints_true_500ppi():
    """Synthetic photos of known ppi: with input_ppi the scale is the physical one, the measured
    ridge period is the generator's in mm, and the raw print's period (px at 500 ppi) is the
    contact print's (median over the three fingers; single fingers differ by up to ~11%, the
    central disk's period against the whole print's)."""
    from finger3d.ridges import mean_ridge_period

    period_err, print_err = [], []
    for i in range(3):
        stem = f"finger{i:05d}_c0_front"
        meta = _meta(stem)
        rec = finger3d.reconstruct(SAMPLES / f"{stem}.png",
                                   PipelineConfig(preprocess=PreprocessConfig(input_ppi=meta["ppi_at_pad"])))
        assert rec.scale_source == "ppi"
        assert rec.prep.scale == pytest.approx(scale_from_ppi(meta["ppi_at_pad"]))
        assert rec.input_ppi == pytest.approx(meta["ppi_at_pad"])
        period_err.append(abs(rec.ridge_period_mm / meta["mean_period_mm"] - 1))
        p = rec.unwarp("raw")
        contact = finger3d.io.read_image(SAMPLES / f"finger{i:05d}_contact0.png")
        printed = mean_ridge_period(p.image, p.mask, method="fourier")
        reference = mean_ridge_period(contact, contact < 0.95, method="fourier")
        print_err.append(abs(printed / reference - 1))
    assert np.median(period_err) < 0.05
    assert np.median(print_err) < 0.08


def test_network_frame_resampling_keeps_the_shape():
    """The network sees the image at its 10 px period; its maps come back to the physical
    frame: gradient close to running it on a 10 px copy, period divided by the factor."""
    from finger3d.network.frame import network_frame_factor, predict_in_network_frame
    from finger3d.pipeline import get_estimator

    rec = finger3d.reconstruct(SAMPLES / "finger00001_c0_front.png")
    est = get_estimator(rec.config.network)
    f = network_frame_factor(rec.prep.input_ridge_period_px * rec.prep.scale, 10.0)
    assert f == pytest.approx(10.0 / PERIOD_RULE_TARGET_PX, rel=0.02)
    direct = est.predict(rec.preprocessed, rec.mask)
    framed = predict_in_network_frame(est, rec.preprocessed, rec.mask, f)
    m = rec.mask & np.isfinite(framed.gradient[0]) & np.isfinite(direct.period)
    assert np.isfinite(framed.gradient[:, rec.mask]).all()
    assert np.nanmedian(framed.period[m]) == pytest.approx(np.nanmedian(direct.period[m]), rel=0.08)
    assert np.nanmedian(framed.period[m]) < 0.97 * np.nanmedian(
        predict_in_network_frame(est, rec.preprocessed, rec.mask, 1.0).period[m]) * f
    diff = np.abs(framed.gradient[:, m] - direct.gradient[:, m])
    assert np.median(diff) < 0.01      # mm / px (slopes ~0.05-0.5 mm / px at the rim)


def test_bundled_ds1_rig_and_view_lookup():
    rig = load_rig("ds1")
    assert rig.view_names[0] == "front" and len(rig.views) == 3
    front = rig.view("front")
    assert rig.view(0) == front and rig.view("0") == front
    assert rig.view(None, filename="raw/1/1_2_1_0.png") == front
    assert rig.view(None, filename="1_2_1_2.png").index == 2
    assert front.tip_direction == "left"
    lo, hi = front.ppi_interval
    assert lo <= front.input_ppi <= hi
    # the shipped half-size copies get half the ppi (same aspect ratio = a resized photo)
    assert front.ppi_for((512, 640)) == pytest.approx(front.input_ppi / 2)
    assert front.ppi_for((1024, 1280)) == pytest.approx(front.input_ppi)
    assert front.ppi_for((700, 500)) == pytest.approx(front.input_ppi)   # a crop
    assert front.ppi_for((640, 512)) == pytest.approx(front.input_ppi / 2)   # turned, half size
    assert front.ppi_for((1280, 1024)) == pytest.approx(front.input_ppi)     # turned
    with pytest.raises(ConfigError, match="no view 'top'"):
        rig.view("top")
    with pytest.raises(ConfigError, match="say which"):
        rig.view(None)


def test_reconstruct_with_rig_uses_the_views_scale():
    rig = load_rig("ds1")
    photo = DS1 / "raw" / "1_1_1_0.png"
    rec = finger3d.reconstruct(photo, rig="ds1")            # view read from the file name
    assert rec.scale_source == "rig ds1, view front"
    assert rec.input_ppi == pytest.approx(rig.view("front").input_ppi / 2)   # half-size copy
    assert rec.config.preprocess.tip_direction == "left"
    rec2 = finger3d.reconstruct(photo, rig=rig, view="front")
    assert rec2.prep.scale == pytest.approx(rec.prep.scale)
    with pytest.raises(ConfigError, match="needs a rig"):
        finger3d.reconstruct(photo, view="front")


def test_bad_rig_profiles_are_clear_errors(tmp_path):
    with pytest.raises(InputNotFoundError, match="no rig profile named 'nope'"):
        load_rig("nope")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match="cannot read the rig profile"):
        load_rig(bad)
    with pytest.raises(ConfigError, match="not a finger3d rig profile"):
        rig_from_dict({"views": []}, "x.json")
    with pytest.raises(ConfigError, match="view 0 is malformed"):
        rig_from_dict({"format": "finger3d-rig", "version": 1, "views": [{"name": "a"}]}, "x.json")
    with pytest.raises(ConfigError, match="input_ppi 5"):
        rig_from_dict({"format": "finger3d-rig", "views": [{"name": "a", "input_ppi": 5}]}, "x.json")


def test_rig_roundtrip(tmp_path):
    rig = load_rig("ds1")
    path = rig.save(tmp_path / "copy.json")
    again = load_rig(path)
    assert again.views == rig.views and again.view_pattern == rig.view_pattern
    assert again.network_weights == rig.network_weights
    assert json.loads(path.read_text())["network"] == {"weights": "gradnet-ds1.pt"}


def test_the_ds1_rig_runs_its_own_network_unless_the_config_names_one():
    """The ds1 profile names the network fine-tuned for its photos; the pipeline runs it for the
    rig's photos (and it changes the shape), an explicit weights file wins, photos without a rig
    keep the shipped network."""
    from finger3d.config import NetworkConfig
    from finger3d.network.weights import DEFAULT_WEIGHTS

    rig = load_rig("ds1")
    assert rig.network_weights == ROOT / "assets" / "weights" / "gradnet-ds1.pt"
    assert rig.network_weights.is_file()
    cfg = rig.config_for(rig.view("front"))
    assert cfg.network.weights == rig.network_weights
    own = PipelineConfig(network=NetworkConfig(weights=DEFAULT_WEIGHTS))
    assert rig.config_for(rig.view("front"), own).network.weights == DEFAULT_WEIGHTS

    photo = DS1 / "raw" / "1_1_1_0.png"
    with_rig = finger3d.reconstruct(photo, rig=rig)
    generic = finger3d.reconstruct(photo, own, rig=rig)
    assert with_rig.config.network.weights == rig.network_weights
    assert generic.config.network.weights == DEFAULT_WEIGHTS
    assert with_rig.prep.scale == pytest.approx(generic.prep.scale)      # same preprocessing
    inside = with_rig.prep.mask
    gap = np.abs(with_rig.gradient[:, inside] - generic.gradient[:, inside]).mean()
    assert gap > 1e-3, gap                 # mm / px: the two networks give different shapes
    assert finger3d.reconstruct(photo).config.network.weights is None


def test_a_rig_network_that_is_not_there_is_a_clear_error(tmp_path):
    base = load_rig("ds1").to_dict()
    for block, message in (({"weights": ""}, "must be an object"), ("gradnet.pt", "must be an object"),
                           ({"weights": "nope.pt"}, "nope.pt do not exist")):
        with pytest.raises(ConfigError, match=message):
            rig_from_dict({**base, "network": block}, "x.json")
    # a path with folders is read from the profile's folder
    (tmp_path / "nets").mkdir()
    shutil.copy(ROOT / "assets" / "weights" / "gradnet-ds1.pt", tmp_path / "nets" / "mine.pt")
    rig = rig_from_dict({**base, "network": {"weights": "nets/mine.pt"}}, str(tmp_path / "r.json"))
    assert rig.network_weights == tmp_path / "nets" / "mine.pt"
    again = rig_from_dict(rig.to_dict(), "elsewhere/r.json")
    assert again.network_weights == rig.network_weights


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "finger3d.cli", *args], capture_output=True,
                          text=True, timeout=300)


def test_cli_run_with_ppi_and_rig_declares_the_scale(tmp_path):
    photo = DS1 / "raw" / "1_1_1_0.png"
    r = _cli("run", str(photo), "--rig", "ds1", "--out", str(tmp_path / "a"), "--no-mesh",
             "--no-minutiae", "--no-nfiq2")
    assert r.returncode == 0, r.stderr
    assert "scale from rig ds1, view front" in r.stdout
    report = json.loads((tmp_path / "a" / "report.json").read_text())
    assert report["scale"]["source"] == "rig ds1, view front"
    assert report["scale"]["expected_scale_error"] is None
    from PIL import Image

    with Image.open(tmp_path / "a" / "print_ellipsoidal.png") as im:
        assert im.info["dpi"][0] == pytest.approx(500, abs=0.5)
        assert im.info["scale_source"] == "rig ds1, view front"
    r = _cli("run", str(photo), "--out", str(tmp_path / "b"), "--no-mesh", "--no-minutiae",
             "--no-nfiq2")
    assert r.returncode == 0, r.stderr
    report = json.loads((tmp_path / "b" / "report.json").read_text())
    assert report["scale"]["source"] == "ridge period"
    assert 0.03 < report["scale"]["expected_scale_error"] < 0.1
    r = _cli("run", str(photo), "--rig", "nope", "--out", str(tmp_path / "c"))
    assert r.returncode == 3 and "no rig profile named 'nope'" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = _cli("run", str(photo), "--view", "front", "--out", str(tmp_path / "d"))
    assert r.returncode == 2 and "--view needs --rig" in r.stderr
    r = _cli("run", str(photo), "--ppi", "5", "--out", str(tmp_path / "e"))
    assert r.returncode == 2 and "--ppi must be" in r.stderr


@pytest.mark.slow
def test_calibration_recovers_a_synthetic_rigs_ppi(tmp_path):
    """Three synthetic fingers photographed by a "rig" of 700 ppi at the pad (the samples resized
    to it) and their 500 ppi contact prints: calibrate finds 700 ppi within 3%, and the CLI
    writes a profile that loads."""
    from finger3d.export import encode_png
    from finger3d.io import read_image, write_bytes_atomic

    true_ppi = 700.0
    (tmp_path / "photos").mkdir()
    (tmp_path / "refs").mkdir()
    for i in range(3):
        stem = f"finger{i:05d}"
        f = true_ppi / _meta(f"{stem}_c0_front")["ppi_at_pad"]
        img = cv2.resize(read_image(SAMPLES / f"{stem}_c0_front.png"), None, fx=f, fy=f,
                         interpolation=cv2.INTER_LINEAR if f > 1 else cv2.INTER_AREA)
        write_bytes_atomic(tmp_path / "photos" / f"{stem}_c0_front.png", encode_png(img))
        shutil.copy(SAMPLES / f"{stem}_contact0.png", tmp_path / "refs")
    out = tmp_path / "synrig.json"
    r = _cli("calibrate", "--photos", str(tmp_path / "photos"), "--references", str(tmp_path / "refs"),
             "--out", str(out), "--photo-pattern", r"^(?P<finger>finger\d+)_c(?P<capture>\d+)_(?P<view>front)$",
             "--reference-pattern", r"^(?P<finger>finger\d+)_contact(?P<capture>\d+)$",
             "--span", "0.2", "--bootstrap", "100", "--quiet")
    assert r.returncode == 0, r.stderr
    rig = load_rig(out)
    front = rig.view("front")
    assert front.input_ppi == pytest.approx(true_ppi, rel=0.03)
    assert front.ppi_interval[0] <= front.input_ppi <= front.ppi_interval[1]
    assert rig.calibration["views"][0]["median_genuine"] > 40
    assert "view front:" in r.stdout


def test_calibrate_cli_errors(tmp_path):
    r = _cli("calibrate", "--photos", str(tmp_path / "none"), "--references", str(tmp_path),
             "--out", str(tmp_path / "x.json"))
    assert r.returncode == 3 and "not a folder" in r.stderr and "Traceback" not in r.stderr
    (tmp_path / "p").mkdir()
    r = _cli("calibrate", "--photos", str(tmp_path / "p"), "--references", str(tmp_path),
             "--out", str(tmp_path / "x.json"))
    assert r.returncode == 3 and "pairs with a reference" in r.stderr
