"""`finger3d synth`: manifest, determinism across workers, resumability, tip direction."""
from __future__ import annotations

import csv
from dataclasses import replace

import numpy as np
import pytest

from finger3d.cli import main
from finger3d.synth import SynthConfig, generate_finger, load_truth

ARGS = ["--fingers", "2", "--captures", "1", "--views", "front", "--contact", "1", "--seed", "5",
        "--no-progress"]


def _files(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


def test_cli_writes_manifest_resumes_and_is_worker_independent(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["synth", *ARGS, "--out", str(a)]) == 0
    with open(a / "manifest.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["image", "truth", "finger", "capture", "view", "kind"]
    assert len(rows) == 2 * 3
    assert {r["kind"] for r in rows} == {"contactless", "contact", "master"}
    for r in rows:
        assert (a / r["image"]).exists() and (a / r["truth"]).exists()
    assert not [p for p in a.iterdir() if ".part" in p.name]
    truth = load_truth(a / rows[0]["truth"])
    assert truth.mask.shape == (800, 600) or truth.meta["kind"] != "contactless"

    # interrupted run: finger 1 lost its marker and a file; a re-run redoes only finger 1
    before = _files(a)
    (a / ".finger00001.done.json").unlink()
    (a / "finger00001_c0_front.png").unlink()
    mtime0 = (a / "finger00000_master.npz").stat().st_mtime_ns
    assert main(["synth", *ARGS, "--out", str(a)]) == 0
    assert (a / "finger00000_master.npz").stat().st_mtime_ns == mtime0
    assert _files(a) == before

    # two worker processes give the same bytes
    assert main(["synth", *ARGS, "--out", str(b), "--workers", "2"]) == 0
    assert _files(b) == before


def test_cli_rejects_unknown_view(tmp_path, capsys):
    assert main(["synth", "--views", "top", "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert "--views" in capsys.readouterr().err


def test_tip_direction_left():
    cfg = replace(SynthConfig(), tip_direction="left")
    s = generate_finger(3, views=("front",), captures=1, contact=0, config=cfg)
    t = s.captures[0]["front"].truth
    assert t.mask.shape == (600, 800)
    cols = np.nonzero(t.mask.any(axis=0))[0]
    assert cols[-1] == 799 and cols[0] > 20  # finger runs off the right edge, tip inside left


def _pose(folder, image):
    return load_truth(folder / image.replace(".png", ".npz")).meta


def test_pose_jitter_options_keep_the_fingers_and_are_recorded(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    args = ["--fingers", "1", "--captures", "1", "--views", "front,left", "--contact", "0",
            "--seed", "7", "--no-progress"]
    assert main(["synth", *args, "--out", str(a)]) == 0
    assert main(["synth", *args, "--pitch-sd", "0", "--roll-sd", "0", "--out", str(b)]) == 0
    for view, roll in (("front", 0.0), ("left", -45.0)):
        ma, mb = _pose(a, f"finger00000_c0_{view}.png"), _pose(b, f"finger00000_c0_{view}.png")
        assert mb["pose"]["pitch_deg"] == 0.0 and mb["pose"]["roll_deg"] == roll
        assert abs(ma["pose"]["pitch_deg"]) > 0.0 and ma["pose"]["roll_deg"] != roll
        # same finger, distance and yaw: only the pitch and the roll differ
        assert ma["distance_mm"] == mb["distance_mm"] and ma["shape"] == mb["shape"]
        assert ma["pose"]["yaw_deg"] == mb["pose"]["yaw_deg"]
    assert '"pitch_sd_deg": 0.0' in (b / "synth.json").read_text()

    # resuming a folder with other settings is refused, and the folder is left as it was
    before = _files(b)
    assert main(["synth", *args, "--pitch-sd", "5", "--roll-sd", "0", "--out", str(b)]) == 2
    err = capsys.readouterr().err
    assert str(b) in err and "pitch_sd_deg" in err and "Traceback" not in err
    assert _files(b) == before


def test_pose_jitter_out_of_range(tmp_path, capsys):
    assert main(["synth", "--pitch-sd", "-1", "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert "--pitch-sd" in capsys.readouterr().err


def test_period_field_variation_scales_the_variation_with_the_same_draws():
    from finger3d.synth.master import period_field

    fields, next_draws = [], []
    for variation in (0.0, 0.5, 1.0):
        rng = np.random.default_rng(3)
        fields.append(period_field((200, 160), (80.0, 110.0), 0.5, rng, variation=variation))
        next_draws.append(rng.random())
    flat, half, full = fields
    assert np.ptp(flat) < 1e-3 * flat.mean()               # one period everywhere
    spread = [float(np.std(f / f.mean())) for f in (half, full)]
    assert 0.01 < spread[1] < 0.15 and spread[0] == pytest.approx(spread[1] / 2, rel=0.1)
    for f in fields:                                        # the mean period is kept
        assert f.mean() == pytest.approx(0.5 / 0.0508, rel=1e-3)
    assert next_draws[0] == next_draws[1] == next_draws[2]  # same random stream afterwards


def test_period_variation_option_keeps_the_finger_and_is_recorded(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    args = ["--fingers", "1", "--captures", "1", "--views", "front", "--contact", "0",
            "--seed", "7", "--no-progress"]
    assert main(["synth", *args, "--out", str(a)]) == 0
    assert main(["synth", *args, "--period-variation", "0", "--out", str(b)]) == 0
    ma, mb = (load_truth(f / "finger00000_master.npz") for f in (a, b))
    assert ma.meta["shape"] == mb.meta["shape"] and ma.meta["mean_period_mm"] == mb.meta["mean_period_mm"]
    pa, pb = (np.asarray(m.period, np.float64)[m.mask] for m in (ma, mb))
    # the grown pattern keeps some variation of its own (singularities): 8% -> 5% here
    assert np.std(pb) / np.mean(pb) < 0.75 * np.std(pa) / np.mean(pa)
    assert '"period_variation": 0.0' in (b / "synth.json").read_text()
    # a folder recorded before the option existed resumes with the default
    record = (a / "synth.json").read_text().replace(',\n "period_variation": 1.0', "")
    (a / "synth.json").write_text(record)
    assert "period_variation" not in record
    assert main(["synth", *args, "--out", str(a)]) == 0
    assert main(["synth", *args, "--period-variation", "3", "--out", str(tmp_path / "c")]) == 2
    assert "--period-variation" in capsys.readouterr().err
