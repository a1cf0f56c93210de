"""`finger3d synth`: manifest, determinism across workers, resumability, tip direction."""
from __future__ import annotations

import csv
from dataclasses import replace

import numpy as np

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
