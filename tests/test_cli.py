"""The finger3d command: --help / --version, and the files `run` writes (formats read back)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from finger3d.cli import build_parser, main
from pipeline_helpers import ROOT, contactless_sample, needs_mesh, needs_stages, untrained_weights


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    return untrained_weights(tmp_path_factory.mktemp("w") / "untrained.pt")


def test_version_and_help_of_every_subcommand(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and "finger3d 0.1.0" in capsys.readouterr().out
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert {"run", "batch", "bench"} <= set(sub.choices)
    for name in sub.choices:
        with pytest.raises(SystemExit) as e:
            main([name, "--help"])
        assert e.value.code == 0
        assert "usage: finger3d " + name in capsys.readouterr().out


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "usage" in capsys.readouterr().out


def test_unknown_unwarp_method_is_a_config_error(tmp_path, capsys):
    code = main(["run", str(contactless_sample()), "--out", str(tmp_path / "o"), "--unwarp", "bogus"])
    assert code == 2
    assert "unknown unwarp method 'bogus'" in capsys.readouterr().err


def test_roll_option_sets_the_rotate_methods_roll(capsys):
    from finger3d.commands.run import config_from_args

    args = build_parser().parse_args(["run", "x.png", "--out", "o", "--roll", "45"])
    assert config_from_args(args).unwarp.roll_deg == 45.0
    args = build_parser().parse_args(["run", "x.png", "--out", "o"])
    assert config_from_args(args).unwarp.roll_deg is None
    code = main(["run", str(contactless_sample()), "--out", "o", "--roll", "120"])
    assert code == 2 and "--roll must be between -90 and 90 deg" in capsys.readouterr().err


def test_start_and_integration_options_set_the_integration_config():
    from finger3d.commands.run import config_from_args

    args = build_parser().parse_args(["run", "x.png", "--out", "o", "--start", "min_gradient",
                                      "--integration", "two_path"])
    integ = config_from_args(args).integration
    assert integ.start == "min_gradient" and integ.method == "two_path"
    args = build_parser().parse_args(["batch", "x", "--out", "o", "--start", "centroid"])
    assert config_from_args(args).integration.start == "centroid"
    defaults = config_from_args(build_parser().parse_args(["run", "x.png", "--out", "o"]))
    assert defaults.integration.start == "centre_line"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["run", "x.png", "--out", "o", "--start", "apex"])


@pytest.fixture(scope="module")
def run_out(tmp_path_factory, weights):
    out = tmp_path_factory.mktemp("run")
    args = ["run", str(contactless_sample()), "--out", str(out), "--weights", str(weights),
            "--unwarp", "ellipsoidal,cylindrical"]
    from pipeline_helpers import missing_modules

    if missing_modules(("finger3d.surface.mesh",)):
        args.append("--no-mesh")
    assert main(args) == 0
    return out


@needs_stages
def test_run_writes_every_output(run_out):
    names = set(os.listdir(run_out))
    expected = {"print_ellipsoidal.png", "print_cylindrical.png", "minutiae_ellipsoidal.iso",
                "minutiae_ellipsoidal.xyt", "minutiae_cylindrical.iso", "minutiae_cylindrical.xyt",
                "depth.npy", "depth.png", "maps.npz", "report.json", ".done"}
    assert expected <= names
    assert not [n for n in names if ".part" in n]


@needs_stages
def test_prints_are_500_dpi(run_out):
    for m in ("ellipsoidal", "cylindrical"):
        with Image.open(run_out / f"print_{m}.png") as im:
            assert tuple(round(d) for d in im.info["dpi"]) == (500, 500)
            assert im.mode == "L"


@needs_stages
def test_depth_files_round_trip(run_out):
    from finger3d.export import read_depth_png

    d = np.load(run_out / "depth.npy")
    assert d.dtype == np.float32
    with Image.open(run_out / "depth.png") as im:
        assert im.mode.startswith("I") and "depth_scale_mm" in im.text
    d16 = read_depth_png(run_out / "depth.png")
    np.testing.assert_array_equal(np.isnan(d16), np.isnan(d))
    span = np.nanmax(d) - np.nanmin(d)
    assert np.nanmax(np.abs(d16 - d)) <= span / 65534 + 1e-6


@needs_stages
def test_maps_npz(run_out):
    z = np.load(run_out / "maps.npz")
    h, w = z["mask"].shape
    assert z["gradient"].shape == (2, h, w) and z["orientation"].shape == (h, w)
    assert z["period"].shape == (h, w) and z["transform"].shape == (2, 3)
    assert float(z["pixel_mm"]) == 0.05


@needs_stages
def test_xyt_and_iso_parse(run_out):
    from finger3d.evaluation import matching

    for m in ("ellipsoidal", "cylindrical"):
        lines = (run_out / f"minutiae_{m}.xyt").read_text().splitlines()
        with Image.open(run_out / f"print_{m}.png") as im:
            w, h = im.size
        for ln in lines:
            x, y, t, q = (int(v) for v in ln.split())
            assert 0 <= x < w and 0 <= y < h and 0 <= t < 360 and 0 <= q <= 100
        t = matching.load_iso((run_out / f"minutiae_{m}.iso").read_bytes())
        assert len(t) == len(lines)


@needs_stages
def test_report(run_out):
    rep = json.loads((run_out / "report.json").read_text())
    assert rep["source"] == str(contactless_sample())
    assert rep["parameters"]["integration"]["method"] in ("least_squares", "two_path")
    for k in ("preprocess", "network", "integration", "unwarp:ellipsoidal"):
        assert rep["timings_s"][k] >= 0
    assert rep["versions"]["finger3d"] == "0.1.0" and rep["versions"]["numpy"]
    assert rep["versions"]["weights"]["sha256"]
    for m in ("ellipsoidal", "cylindrical"):
        q = rep["prints"][m]["nfiq2"]
        assert q["status"] in ("ok", "unavailable")
        assert q["score"] is None or 0 <= q["score"] <= 100
        assert "period_spread" in rep["prints"][m]
    assert "period_spread_preprocessed" in rep["quality"]
    done = json.loads((run_out / ".done").read_text())
    assert set(done["files"]) == set(os.listdir(run_out)) - {".done"}


@needs_stages
@needs_mesh
def test_mesh_files_load_in_trimesh_with_vertex_colours(run_out):
    import trimesh

    for name in ("mesh.ply", "mesh.glb"):
        mesh = trimesh.load(run_out / name, force="mesh")
        assert len(mesh.vertices) > 100
        assert mesh.extents.max() < 60  # mm: a finger, not pixels
    ply = trimesh.load(run_out / "mesh.ply")
    colours = np.asarray(ply.visual.vertex_colors)
    assert colours.shape[0] == len(ply.vertices) and np.ptp(colours[:, 0]) > 0


@needs_stages
def test_run_as_a_real_command(tmp_path, weights):
    out = tmp_path / "o"
    proc = subprocess.run([sys.executable, "-m", "finger3d.cli", "run", str(contactless_sample()),
                           "--out", str(out), "--weights", str(weights), "--no-mesh",
                           "--no-nfiq2"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "wrote" in proc.stdout and (out / ".done").is_file()


@needs_stages
def test_nbis_failure_keeps_the_run(tmp_path, weights, monkeypatch):
    from finger3d.evaluation import matching

    def broken(*a, **k):
        raise RuntimeError("mindtct exploded")

    monkeypatch.setattr(matching, "extract", broken)
    out = tmp_path / "o"
    assert main(["run", str(contactless_sample()), "--out", str(out), "--weights", str(weights),
                 "--no-mesh", "--quiet"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert "mindtct exploded" in rep["prints"]["ellipsoidal"]["minutiae_error"]
    assert rep["prints"]["ellipsoidal"]["nfiq2"]["status"] == "unavailable"
    assert not (out / "minutiae_ellipsoidal.xyt").exists()


@needs_stages
def test_export_bug_is_a_processing_error_and_writes_nothing(tmp_path, weights, monkeypatch, capsys):
    from finger3d import export

    def broken(*a, **k):
        raise ValueError("bad mesh")

    monkeypatch.setattr(export, "depth_png", broken)
    out = tmp_path / "o"
    code = main(["run", str(contactless_sample()), "--out", str(out), "--weights", str(weights),
                 "--no-mesh", "--no-minutiae", "--no-nfiq2"])
    assert code == 9
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "export failed: ValueError: bad mesh" in err
    assert os.listdir(out) == ["errors.jsonl"]


def test_a_command_loads_only_its_own_module():
    code = ("import sys; from finger3d.cli import main; main(['run', '/no/such.png', '--out', "
            "'/tmp/finger3d-cli-probe']); print('torch' in sys.modules, 'viser' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert proc.stdout.strip() == "False False", proc.stdout + proc.stderr
