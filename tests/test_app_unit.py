"""Unit tests of the app's pieces that need no browser: pictures, controls -> config, metrics,
downloads, the shared cache, the gallery and the ``finger3d app`` command line."""
from __future__ import annotations

import base64
import io
import json
import time
import zipfile

import numpy as np
import pytest

from app import imaging


def _decode(uri: str) -> np.ndarray:
    from PIL import Image

    with Image.open(io.BytesIO(base64.b64decode(uri.split(",", 1)[1]))) as im:
        return np.asarray(im)


def test_colorize_marks_nan_and_returns_range():
    vals = np.array([[0.0, 1.0], [np.nan, 2.0]], np.float32)
    rgb, (lo, hi) = imaging.colorize(vals, "viridis", vrange=(0.0, 2.0))
    assert rgb.shape == (2, 2, 3) and rgb.dtype == np.uint8
    assert tuple(rgb[1, 0]) == imaging.NAN_RGB
    assert (lo, hi) == (0.0, 2.0)
    assert not np.array_equal(rgb[0, 0], rgb[1, 1])  # low and high values get different colours


def test_symmetric_range_is_centred_on_zero():
    lo, hi = imaging.robust_range(np.array([-1.0, 0.5, 3.0, np.nan]), symmetric=True, pct=0.0)
    assert lo == -hi == -3.0


def test_colorbar_widens_image_and_keeps_height():
    rgb = np.zeros((120, 80, 3), np.uint8)
    out = imaging.with_colorbar(rgb, "magma", (0.0, 1.5), "mm")
    assert out.shape[0] == 120 and out.shape[1] > 80 + imaging.BAR_WIDTH
    assert np.array_equal(out[:, :80], rgb)


def test_data_uri_is_lossless_png():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (40, 30, 3), dtype=np.uint8)
    uri = imaging.data_uri(rgb)
    assert uri.startswith("data:image/png;base64,")
    assert np.array_equal(_decode(uri), rgb)  # colour order preserved, nothing lost
    grey = rgb[..., 0]
    assert np.array_equal(_decode(imaging.data_uri(grey)), grey)


def test_overlays_draw_on_a_copy():
    rgb = np.full((50, 50, 3), 255, np.uint8)
    mask = np.zeros((50, 50), bool)
    mask[10:40, 10:40] = True
    out = imaging.draw_mask_outline(rgb, mask)
    assert (out != 255).any() and (rgb == 255).all()
    out = imaging.draw_circle(rgb, (25.0, 25.0), 10.0)
    assert (out[25, 35] != 255).any() and (out[25, 25] == 255).all()
    out = imaging.draw_points(rgb, np.array([[25.0, 25.0]]), np.array([90.0]))
    assert (out[25, 21] != 255).any()


def test_rigid_residual_removes_rotation_and_translation():
    from app.results import rigid_residual_mm

    yy, xx = np.mgrid[0:40, 0:50].astype(np.float64)
    a = np.deg2rad(12.0)
    u = np.cos(a) * xx - np.sin(a) * yy + 7.0
    v = np.sin(a) * xx + np.cos(a) * yy - 3.0
    truth = np.stack([xx, yy])
    truth[:, :2, :2] = np.nan
    err = rigid_residual_mm(np.stack([u, v]), truth)
    assert np.isnan(err[0, 0]) and np.nanmax(err) < 1e-6
    # a stretch of 10 % is not removed: the error grows towards the edges (print px -> mm)
    err = rigid_residual_mm(np.stack([1.1 * xx, yy]), np.stack([xx, yy]))
    assert 0.05 < np.nanmax(err) < 0.2


def test_rmse_ignores_nan():
    from app.results import rmse

    assert rmse(np.array([3.0, -4.0, np.nan])) == pytest.approx(np.sqrt(12.5))
    assert np.isnan(rmse(np.array([np.nan])))


def test_controls_build_the_config_and_fire_once():
    import viser

    from app.controls import Controls
    from app.scale import ScaleChoice
    from finger3d.config import PipelineConfig

    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    srv = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    try:
        calls: list[str] = []
        c = Controls(srv.gui, PipelineConfig(), calls.append)
        assert c.config() == PipelineConfig()  # untouched controls = the base config
        c.yaw.value = 12.0                     # moving yaw turns the estimate off
        assert c.auto_yaw.value is False and calls == ["yaw"]
        c.clahe_clip.value = 3.5
        c.integration.value = "two_path"
        c.iterations.value = 50
        c.period_method.value = "fourier"
        c.refine.value = False
        cfg = c.config()
        assert cfg.preprocess.yaw_deg == 12.0 and cfg.preprocess.clahe_clip_limit == 3.5
        assert cfg.integration.method == "two_path" and cfg.unwarp.nonparametric_iterations == 50
        assert cfg.preprocess.segmentation_threshold is None
        assert cfg.preprocess.period_method == "fourier" and cfg.network.refine is False
        c.load(PipelineConfig())               # showing a config fires nothing
        assert calls == ["yaw", "clahe_clip", "integration", "iterations", "period_method", "refine"]
        assert c.config() == PipelineConfig()
        c.show_estimated_yaw(-7.4)
        assert c.yaw.value == -7.0 and c.config().preprocess.yaw_deg is None
        c.roll.value = 45.0                    # moving roll turns its estimate off
        assert c.auto_roll.value is False and calls[-1] == "roll"
        assert c.config().unwarp.roll_deg == 45.0
        c.auto_roll.value = True
        assert c.config().unwarp.roll_deg is None
        c.show_estimated_roll(-33.6)            # shown while estimating, nothing re-runs
        assert c.roll.value == -34.0 and c.config().unwarp.roll_deg is None
        assert (c.yaw.min, c.yaw.max, c.roll.min, c.roll.max) == (-180.0, 180.0, -90.0, 90.0)
        c.auto_yaw.value = True
        c.show_estimated_yaw(97.9)              # a ds1 photo's estimate fits on the slider
        assert c.yaw.value == 98.0
        c.show_estimated_yaw(-200.0)            # wrapped onto the circle
        assert c.yaw.value == 160.0
        assert c.scale().mode == "ridge period"
        c.ppi.value = 720.0                     # typing a ppi selects the ppi scale
        assert c.scale().mode == "ppi" and c.scale().ppi == 720.0 and calls[-1] == "ppi"
        c.rig_view.value = "side2"              # picking a view selects the rig
        assert c.scale() == ScaleChoice("rig", "ds1", "side2", 720.0) and calls[-1] == "rig_view"
        n = len(calls)
        c.show_scale(ScaleChoice())             # showing a scale fires nothing
        assert c.scale().mode == "ridge period" and len(calls) == n
    finally:
        srv.stop()


@pytest.fixture(scope="module")
def result():
    """A finished run on the first bundled sample (raw and ellipsoidal unwarps only), compared
    with the sample's contact print."""
    from app.client import load_source
    from app.results import run_job
    from app.samples import gallery
    from finger3d.config import PipelineConfig

    samples = gallery()
    if not samples:
        pytest.skip("no bundled samples")
    steps: list[str] = []
    source = load_source(samples[0])
    res = run_job(source, PipelineConfig(), None, ("raw", "ellipsoidal"),
                  lambda _r, step: steps.append(step), lambda: False, reference=source.reference)
    assert steps[:3] == ["maps", "print:raw", "print:ellipsoidal"]
    assert steps[3] == "heatmaps" and steps[-2:] == ["figures", "done"]
    assert sorted(steps[4:-2]) == ["compare:ellipsoidal", "compare:raw"]
    return res


def test_run_job_gives_unwarps_with_figures(result):
    for method in ("raw", "ellipsoidal"):
        card = result.unwarps[method]
        assert card.error is None and card.image.ndim == 2 and card.seconds >= 0
        c = card.outcome.comparison
        assert c is not None and card.score == c.score and np.isfinite(c.residual_rms_mm)
    assert "preprocess" in result.timings and result.done
    assert {"curl", "quality", "period_ratio:raw", "period_ratio:ellipsoidal"} <= set(result.heatmaps)


def test_run_job_stops_when_superseded(result):
    from app.results import run_job

    assert run_job(result.source, result.config, result, ("raw",), lambda *a: None, lambda: True) is None


def test_a_newer_change_cancels_the_stages_not_started(result):
    """Cancelled after the first print: no later stage starts, and nothing more is emitted."""
    from app.results import run_job

    steps: list[str] = []
    res = run_job(result.source, result.config, None, ("raw", "cylindrical", "ellipsoidal"),
                  lambda _r, step: steps.append(step), lambda: "print:raw" in steps)
    assert res is None and steps == ["maps", "print:raw"]


def test_panels_render_every_map(result):
    from app import compare_panels, heatmap_panels, panels

    html = panels.maps_html(result)
    for name in ("input", "preprocessed", "orientation", "period", "gradient-x", "gradient-y", "depth"):
        assert f'data-panel="{name}"' in html
    assert "scale: ridge period" in html
    html = panels.unwarps_html(result, ("raw", "ellipsoidal", "rotate"), True)
    assert 'data-panel="unwarp-raw"' in html and 'data-state="pending"' in html  # rotate not run
    assert "500 ppi; scale: ridge period" in html and f'data-run="{result.run}"' in html
    assert "NBIS" in panels.scores_html(result, ("raw",))
    assert 'data-field="rms"' in compare_panels.summary_table(result)
    for view in compare_panels.VIEWS:
        assert 'data-panel="compare-heatmap-raw"' in compare_panels.comparison_html(result, "raw", view, 0.3)
    html = heatmap_panels.heatmaps_html(result)
    assert 'data-panel="heatmap-curl"' in html and html.count('data-role="meaning"') == len(result.heatmaps)
    assert "<table" in panels.timings_html(result)


def test_scale_choice_sets_the_config():
    from app import scale
    from finger3d.config import PipelineConfig

    cfg = PipelineConfig()
    assert scale.apply(scale.ScaleChoice(), cfg, (512, 640)).preprocess.input_ppi is None
    assert scale.apply(scale.ScaleChoice("ppi", ppi=700.0), cfg, (512, 640)).preprocess.input_ppi == 700.0
    rig = scale.apply(scale.ScaleChoice("rig", "ds1", "front"), cfg, (512, 640))
    assert rig.preprocess.input_ppi == pytest.approx(scale.rig("ds1").view("front").input_ppi / 2)
    assert scale.ScaleChoice("rig", "ds1", "side1").describe() == "rig ds1, view side1"
    assert scale.for_file("/x/2_6_1_1.png", "real") == scale.ScaleChoice("rig", "ds1", "side1")
    assert scale.for_file("/x/a.png", "synthetic") == scale.ScaleChoice()
    assert scale.for_file("/x/a.png", "upload") is None


def test_downloads_are_valid_files(result):
    import trimesh

    from app import downloads

    name, data = downloads.build("ply", result)
    assert name.endswith(".ply") and len(trimesh.load(io.BytesIO(data), file_type="ply").vertices) > 100
    name, data = downloads.build("glb", result)
    assert name.endswith(".glb") and data[:4] == b"glTF"
    name, data = downloads.build("prints", result)
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        assert {"print_raw.png", "print_ellipsoidal.png"} <= set(zf.namelist())
    name, data = downloads.build("report", result)
    rep = json.loads(data)
    assert set(rep["unwarps"]) == {"raw", "ellipsoidal"} and rep["parameters"]["preprocess"]


def test_cache_shares_gallery_results_only(result):
    import dataclasses

    from app.cache import ResultCache

    cache = ResultCache(size=1)
    key = ResultCache.key(result, result.config, ("raw",), ("scale", "reference"))
    cache.put(key, result)
    assert cache.get(key) is result
    assert ResultCache.key(result.source.sample, result.config, ("raw",), ("scale", "reference")) == key
    assert ResultCache.key(result, result.config, ("raw",)) != key
    upload = dataclasses.replace(result, source=dataclasses.replace(
        result.source, sample=dataclasses.replace(result.source.sample, kind="upload")))
    cache.put(("other",), upload)
    assert cache.get(("other",)) is None and cache.get(key) is result


def test_gallery_lists_real_samples_with_reference():
    from app.samples import real_samples, sample_for_path

    real = real_samples()
    assert real and all(s.image.is_file() and s.kind == "real" for s in real)
    assert all(s.reference is not None and s.reference.is_file() for s in real)
    assert sample_for_path(real[0].image) == real[0]
    assert sample_for_path("/tmp/x.png").kind == "file"


def test_app_command_line():
    from finger3d.cli import build_parser

    args = build_parser().parse_args(["app", "--port", "9001", "photo.png"])
    assert (args.host, args.port, args.image) == ("127.0.0.1", 9001, "photo.png")
    assert build_parser().parse_args(["app"]).image is None


def test_app_command_scale_options():
    from app.samples import real_samples
    from app.scale import ScaleChoice
    from finger3d.cli import build_parser
    from finger3d.commands.app import scale_from_args

    parse = build_parser().parse_args
    assert scale_from_args(parse(["app"])) is None
    assert scale_from_args(parse(["app", "--ppi", "700"])) == ScaleChoice("ppi", ppi=700.0)
    assert scale_from_args(parse(["app", "--rig", "ds1", "--view", "side1"])) == \
        ScaleChoice("rig", "ds1", "side1")
    real = real_samples()[0]  # a front view: the view is read from its name
    assert scale_from_args(parse(["app", "--rig", "ds1"]), real) == ScaleChoice("rig", "ds1", "front")
    with pytest.raises(SystemExit):
        parse(["app", "--ppi", "700", "--rig", "ds1"])


def test_app_command_rejects_a_missing_image(capsys):
    from finger3d.cli import main

    assert main(["app", "/nonexistent/finger.png"]) == 3
    assert "no such file" in capsys.readouterr().err


def test_app_command_serves_and_prints_the_url():
    import re
    import socket
    import subprocess
    import sys
    import urllib.request
    from pathlib import Path

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    root = Path(__file__).resolve().parent.parent
    proc = subprocess.Popen([sys.executable, "-m", "finger3d.cli", "app", "--port", str(port)],
                            cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = ""
        deadline = time.time() + 120
        while time.time() < deadline and "serving" not in line:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, "the app command exited early"
        url = re.search(r"http://127\.0\.0\.1:\d+", line).group(0)
        with urllib.request.urlopen(url, timeout=30) as resp:
            assert resp.status == 200 and b"<html" in resp.read(2000).lower()
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_roll_of_reads_the_rotate_methods_roll(result):
    from app import adapter

    rec = result.rec
    if "rotate" not in rec.unwarped_methods and "rotate+unwarp" not in rec.unwarped_methods:
        assert adapter.roll_of(rec) is None     # neither rotate method has run yet
    roll = rec.unwarp("rotate+unwarp").roll_deg
    assert adapter.roll_of(rec) == pytest.approx(roll)


def test_comparisons_go_unwarped_first_and_share_the_polarity(result, monkeypatch):
    """On a thread pool: the cylindrical / ellipsoidal prints are compared first, and the
    polarity the first minutiae-aligned comparison found is given to the later ones."""
    from concurrent.futures import ThreadPoolExecutor
    from types import SimpleNamespace

    import app.results as results
    from app.reference import ComparisonOutcome

    calls: list[tuple[str, str]] = []
    by_image = {id(card.image): m for m, card in result.unwarps.items()}

    def fake_compare(image, mask, reference, polarity="auto"):
        calls.append((by_image[id(image)], polarity))
        found = SimpleNamespace(alignment_method="minutiae", polarity_inverted=True, score=1)
        return ComparisonOutcome(found, 0.0)

    monkeypatch.setattr(results, "compare", fake_compare)
    for method, card in result.unwarps.items():  # the module's result keeps its own outcomes
        monkeypatch.setattr(card, "outcome", card.outcome)
    emitted: list[str] = []
    with ThreadPoolExecutor(max_workers=1) as pool:
        comparisons = results.Comparisons(result, result.reference, lambda _r, s: emitted.append(s),
                                          lambda: False, pool)
        comparisons.start_ready()
        assert comparisons.wait()
    assert calls == [("ellipsoidal", "auto"), ("raw", "inverted")]
    assert emitted == ["compare:ellipsoidal", "compare:raw"]
    rank = results.compare_rank
    assert rank("cylindrical") < rank("ellipsoidal") < rank("raw") < rank("rotate")
    assert rank("ellipsoidal") < rank("nonparametric") < rank("rotate+unwarp")


@pytest.mark.slow
def test_a_real_capture_is_fused_and_scored_once_per_photo():
    """A ds1 gallery sample brings its three views: the run emits "fused" twice (the fusion,
    then its scores), the Fused tab shows the fused print and each view's own print with NBIS
    scores against the device print, and a re-run on the same photo reuses the fusion."""
    from app import fused
    from app.client import load_source
    from app.results import run_job
    from app.samples import real_samples
    from finger3d.config import PipelineConfig

    sample = real_samples()[0]
    assert len(sample.views) == 3 and sample.rig == "ds1"
    source = load_source(sample)
    steps: list[str] = []
    res = run_job(source, PipelineConfig(), None, ("ellipsoidal",), lambda _r, s: steps.append(s),
                  lambda: False, reference=source.reference)
    assert steps.count("fused") == 2 and steps.index("fused") > steps.index("heatmaps")
    scores = res.fused
    card = scores.fusion.cards[fused.FUSED]
    assert card.image.ndim == 2 and card.mask.any()
    assert set(scores.fusion.cards) == {fused.FUSED, "front", "side1", "side2"}
    assert scores.outcome.comparison is not None and scores.outcome.score > 0
    assert set(scores.view_scores) == {"front", "side1", "side2"}
    assert sum(scores.fusion.contributions.values()) == pytest.approx(1.0, abs=0.01)
    page = fused.fused_html(res)
    for name in ("unwarp-fused", "unwarp-fused-front", "unwarp-fused-side1", "unwarp-fused-side2"):
        assert f'data-panel="{name}"' in page
    assert f"NBIS {scores.outcome.score}" in page and 'data-state="ready"' in page
    rgb = fused.tinted(scores.fusion)
    assert rgb.shape == card.image.shape + (3,) and rgb.dtype == np.uint8
    # the same photo and reference again (a slider move): neither the fusion nor its scores
    # are redone
    again = run_job(source, res.config, res, ("ellipsoidal",), lambda *a: None, lambda: False,
                    reference=source.reference)
    assert again.fused.fusion is scores.fusion and again.fused is scores   # nor its scores
    # a sample without views says what the tab needs
    assert "load a real ds1" in fused.fused_html(None)


def test_capture_upload_collects_views_in_rig_order():
    """Load > Three-view capture: the views come in any order, each replaceable; the capture
    gives its photos only when every view is there, in the rig's order; the page lists what is
    still needed; an unknown view is refused."""
    from app.capture import CaptureUpload

    cap = CaptureUpload("ds1", ("front", "side1", "side2"))
    side2, front, side1 = (np.full((4, 4), v, np.float32) for v in (0.2, 0.5, 0.7))
    cap.put("side2", "c_2.png", side2)
    assert cap.missing() == ("front", "side1") and cap.views() == ()
    assert "Upload the front first" in cap.status_html()
    cap.put("front", "c_0.png", front)
    assert "Still needed for the fused print: side1" in cap.status_html()
    assert cap.label() == "c_0.png (ds1 capture)"
    cap.put("side1", "old_1.png", front)
    cap.put("side1", "c_1.png", side1)               # replaced
    views = cap.views()
    assert [float(v[0, 0]) for v in views] == pytest.approx([0.5, 0.7, 0.2])
    page = cap.status_html()
    assert all(n in page for n in ("c_0.png", "c_1.png", "c_2.png")) and "old_1" not in page
    with pytest.raises(ValueError, match="no view 'side3'"):
        cap.put("side3", "x.png", front)
    cap.clear()
    assert cap.missing() == ("front", "side1", "side2") and "not uploaded" in cap.status_html()
