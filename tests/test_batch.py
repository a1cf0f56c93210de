"""finger3d batch on Dask: per-image folders, resumable, bad images recorded and never fatal,
no partial file after a kill, exit status 10 when something failed (issue 5)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from finger3d.batch import (SOME_FAILED_EXIT, BatchItem, list_inputs, process_item,
                            remove_stale_temporaries, run_batch)
from finger3d.cli import main
from finger3d.config import NetworkConfig, PipelineConfig
from finger3d.export import ExportOptions
from pipeline_helpers import ROOT, needs_stages, small_finger, untrained_weights

pytestmark = needs_stages
FAST = ["--no-mesh", "--no-nfiq2"]


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    return untrained_weights(tmp_path_factory.mktemp("w") / "untrained.pt")


@pytest.fixture(scope="module")
def finger(tmp_path_factory):
    return small_finger(tmp_path_factory.mktemp("f") / "finger.png")


def _inputs(root: Path, finger: Path, n_good=2, bad=True) -> Path:
    inp = root / "in"
    (inp / "sub").mkdir(parents=True)
    for i in range(n_good):
        (inp / ("sub" if i % 2 else "") / f"good{i}.png").write_bytes(finger.read_bytes())
    if bad:
        (inp / "bad.png").write_text("not an image")
    (inp / "notes.txt").write_text("ignored: not an image suffix")
    return inp


def test_list_inputs_folder_and_list_file(tmp_path, finger):
    inp = _inputs(tmp_path, finger, n_good=3)
    items = list_inputs(inp, tmp_path / "out")
    names = sorted(str(it.dest.relative_to(tmp_path / "out")) for it in items)
    assert names == ["bad", "good0", "good2", "sub/good1"]
    lst = tmp_path / "list.txt"
    lst.write_text("# a comment\nin/good0.png\n\n" + str(inp / "sub" / "good1.png") + "\n")
    items = list_inputs(lst, tmp_path / "out2")
    assert [it.source.name for it in items] == ["good0.png", "good1.png"]
    from finger3d.errors import InputNotFoundError

    with pytest.raises(InputNotFoundError):
        list_inputs(tmp_path / "nope", tmp_path / "o")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputNotFoundError, match="no images"):
        list_inputs(empty, tmp_path / "o")


def test_batch_cli_with_two_local_workers_is_resumable(tmp_path, finger, weights, capsys):
    inp = _inputs(tmp_path, finger)
    out = tmp_path / "out"
    args = ["batch", str(inp), "--out", str(out), "--workers", "2", "--weights", str(weights),
            "--no-progress", *FAST]
    assert main(args) == SOME_FAILED_EXIT
    captured = capsys.readouterr()
    assert "2 written" in captured.out and "1 failed" in captured.out
    for name in ("good0", "sub/good1"):
        assert (out / name / ".done").is_file() and (out / name / "print_ellipsoidal.png").is_file()
    assert not (out / "bad").exists()
    errs = [json.loads(ln) for ln in (out / "errors.jsonl").read_text().splitlines()]
    assert len(errs) == 1 and errs[0]["image"].endswith("bad.png")
    assert errs[0]["error"] == "ImageDecodeError" and errs[0]["exit_code"] == 4
    summary = json.loads((out / "batch.json").read_text())
    assert summary["ok"] == 2 and summary["failed"] == 1 and summary["workers"] == 2
    assert 0 < max(summary["peak_rss_mb"].values()) < 1500
    stamp = (out / "good0" / "report.json").stat().st_mtime_ns

    # second run: finished images are skipped, the bad one is tried (and recorded) again
    (inp / "bad.png").unlink()
    args[args.index("--workers") + 1] = "0"  # the skipping is the driver's: no cluster needed
    assert main(args) == 0
    assert "2 already done" in capsys.readouterr().out
    assert (out / "good0" / "report.json").stat().st_mtime_ns == stamp
    assert not (out / "errors.jsonl").exists()


def test_scheduler_address_runs_on_that_cluster(tmp_path, finger, weights):
    from distributed import LocalCluster

    inp = _inputs(tmp_path, finger, n_good=1, bad=False)
    out = tmp_path / "out"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        code = main(["batch", str(inp), "--out", str(out), "--scheduler", cluster.scheduler_address,
                     "--weights", str(weights), "--no-progress", *FAST])
    assert code == 0 and (out / "good0" / ".done").is_file()


def test_one_bad_image_never_stops_the_batch(tmp_path, finger, weights):
    inp = _inputs(tmp_path, finger, n_good=1)
    (inp / "black.png").write_bytes(_png(np.zeros((300, 300), np.uint8)))
    (inp / "tiny.png").write_bytes(_png(np.zeros((8, 8), np.uint8)))
    out = tmp_path / "out"
    cfg = PipelineConfig(network=NetworkConfig(weights=weights))
    s = run_batch(list_inputs(inp, out), out, cfg, ExportOptions(mesh=False, nfiq2=False),
                  workers=0, progress=False)
    assert (s.ok, s.failed) == (1, 3)
    kinds = sorted(e["error"] for e in s.errors)
    assert kinds == ["ImageDecodeError", "ImageSizeError", "NoFingerError"]
    assert sorted(os.listdir(out)) == ["batch.json", "errors.jsonl", "good0"]


def test_unexpected_failure_becomes_a_record(tmp_path, monkeypatch, finger):
    import finger3d.commands.run as run_mod

    def boom(*a, **k):
        raise RuntimeError("a bug")

    monkeypatch.setattr(run_mod, "process_image", boom)
    res = process_item(BatchItem(finger, tmp_path / "x"), PipelineConfig(), ExportOptions())
    assert res["status"] == "failed" and res["error"]["error"] == "ProcessingError"
    assert "a bug" in res["error"]["message"] and res["error"]["exit_code"] == 9


def test_stale_temporaries_and_unfinished_folders_are_redone(tmp_path, finger, weights):
    inp = _inputs(tmp_path, finger, n_good=1, bad=False)
    out = tmp_path / "out"
    (out / "good0").mkdir(parents=True)
    (out / "good0" / ".depth.npy.abc123.part.npy").write_bytes(b"half")
    (out / "good0" / "depth.png").write_bytes(b"stale, no done marker")
    assert remove_stale_temporaries(out) == 1
    cfg = PipelineConfig(network=NetworkConfig(weights=weights))
    s = run_batch(list_inputs(inp, out), out, cfg, ExportOptions(mesh=False, nfiq2=False),
                  workers=0, progress=False)
    assert s.ok == 1 and (out / "good0" / ".done").is_file()
    Image.open(out / "good0" / "depth.png").load()


def test_killed_batch_leaves_only_whole_files_and_resumes(tmp_path, finger, weights):
    inp = _inputs(tmp_path, finger, n_good=4, bad=False)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "finger3d.cli", "batch", str(inp), "--out", str(out),
           "--workers", "0", "--weights", str(weights), "--no-progress", "--no-nfiq2"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline and not list(out.glob("**/.done")):
        time.sleep(0.05)
    time.sleep(0.3)  # let it get into the middle of the next image
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = list(out.glob("**/.done"))
    assert 1 <= len(done) < 4
    for p in out.rglob("*"):
        if p.is_file() and ".part" not in p.name:
            _check_whole(p)
    # resume: temporaries removed, every image finished, the finished ones untouched
    stamps = {p: p.stat().st_mtime_ns for p in done}
    code = subprocess.run(cmd, cwd=ROOT, capture_output=True, timeout=600).returncode
    assert code == 0
    assert len(list(out.glob("**/.done"))) == 4
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())
    assert not [p for p in out.rglob("*") if ".part" in p.name]


def _check_whole(p: Path) -> None:
    """Every final-named output file parses completely."""
    suffix = p.suffix
    if suffix == ".png":
        with Image.open(p) as im:
            im.load()
    elif suffix == ".npy":
        np.load(p)
    elif suffix == ".npz":
        dict(np.load(p))
    elif suffix in (".json", ".done") or p.name in (".done",):
        json.loads(p.read_text())
    elif suffix == ".ply":
        import trimesh
        trimesh.load(p)


def _png(arr):
    import io
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()
