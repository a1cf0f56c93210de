"""End-to-end tests of the app in Debian's chromium, driven by Playwright (sync API).

One app server (free port, background thread) and one browser serve the whole module. Each test
looks at what a user sees: the controls, the unwarped prints (compared by their pixels), the 3D
canvas, and the status line. Screenshots go to ``test-artifacts/``.
"""
from __future__ import annotations

import base64
import io
import os
import socket
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]
ROOT = Path(__file__).resolve().parent.parent
ARTIFACTS = ROOT / "test-artifacts"
UPLOAD_LIMIT = 2**20  # small limit so the oversize test sends little
RUN_TIMEOUT_S = 150.0
SETTLE_S = 1.5  # a finished run's status must hold this long (s)

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"{CHROMIUM} is not installed "
                       "(apt-get install chromium); the browser tests need Debian's chromium"),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def app_server():
    from app import AppOptions, FingerApp
    from finger3d.config import PipelineConfig, UnwarpConfig

    base = PipelineConfig(unwarp=UnwarpConfig(nonparametric_iterations=20))  # keep runs short
    # one comparison per run (not six) keeps the file within a few minutes on two cores
    options = AppOptions(max_upload_bytes=UPLOAD_LIMIT, base_config=base,
                         compare_methods=("ellipsoidal",))
    srv = FingerApp("127.0.0.1", _free_port(), options=options, workers=4)
    assert srv.initial is not None, "no bundled sample to start with"
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield b
        b.close()


def _open(browser, app_server, viewport=(1600, 1000)):
    page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
    page.set_default_timeout(90_000)  # the 2 shared cores are busy; software WebGL is slow
    page.goto(app_server.url)
    _wait_done(page)
    return page


@pytest.fixture(scope="module")
def page(browser, app_server):
    p = _open(browser, app_server)
    yield p
    p.close()


def _status(page) -> str:
    return page.locator("[data-role]").first.inner_text()


def _wait_new_result(page, session, old, timeout: float = RUN_TIMEOUT_S) -> str:
    """Wait until the tab's server-side session holds a result other than ``old``, then until
    the page says that run finished. (Comparing status texts alone is not enough: two runs that
    take the same time to 0.1 s print the same "done in" line.)"""
    t0 = time.time()
    while session.result is old and time.time() - t0 < timeout:
        page.wait_for_timeout(250)
    assert session.result is not old, f"no new run after {timeout:.0f} s; status: {_status(page)!r}"
    return _wait_done(page, timeout=timeout)


def _wait_done(page, timeout: float = RUN_TIMEOUT_S) -> str:
    """Wait until the status line says a run finished (to wait for a new run after a change,
    use ``_wait_new_result``).

    The status must then stay the same for ``SETTLE_S``: a burst of slider events slower than
    the app's debounce runs twice, and the second run replaces the panels after the first one
    said "done in".
    """
    t0 = time.time()
    while time.time() - t0 < timeout:
        loc = page.locator('[data-role="status"]')
        if loc.count():
            text = loc.first.inner_text()
            if "done in" in text:
                page.wait_for_timeout(SETTLE_S * 1000)
                if page.locator('[data-role="status"]').count() and \
                        page.locator('[data-role="status"]').first.inner_text() == text:
                    return text
                continue
        if page.locator('[data-role="error"]').count():
            raise AssertionError(f"the app reported an error: {_status(page)}")
        page.wait_for_timeout(250)
    raise AssertionError(f"no finished run after {timeout:.0f} s; status: {_status(page)!r}")


def _panel_shot(page, name: str, path: Path, tries: int = 3) -> None:
    """Screenshot of ``[data-panel=name]`` for the artifacts; retried if the panel is re-rendered."""
    from playwright.sync_api import Error

    for attempt in range(tries):
        try:
            page.locator(f'[data-panel="{name}"]').screenshot(path=str(path))
            return
        except Error:
            if attempt == tries - 1:
                raise
            page.wait_for_timeout(500)


def _panel_pixels(page, name: str) -> np.ndarray:
    """Decoded pixels of the picture in ``[data-panel=name]`` (grey uint8)."""
    from PIL import Image

    src = page.locator(f'[data-panel="{name}"] img').first.get_attribute("src")
    assert src and src.startswith("data:image/png;base64,")
    with Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1]))) as im:
        return np.asarray(im.convert("L"))


def _differ(a: np.ndarray, b: np.ndarray) -> float:
    """Mean absolute grey difference, or 255 when the shapes differ."""
    if a.shape != b.shape:
        return 255.0
    return float(np.mean(np.abs(a.astype(np.int16) - b.astype(np.int16))))


def _close_notifications(page) -> None:
    """Close every notification (the software-WebGL warning sits over the 3D view)."""
    page.evaluate("() => document.querySelectorAll('.mantine-Notification-closeButton')"
                  ".forEach(b => b.click())")
    page.wait_for_timeout(600)  # the close animation


def _canvas_shot(page, path: Path) -> np.ndarray:
    """Screenshot of the largest canvas (the 3D view) as an RGB array."""
    from PIL import Image

    canvases = page.locator("canvas").all()
    sizes = [(c.bounding_box() or {"width": 0, "height": 0}) for c in canvases]
    big = canvases[int(np.argmax([s["width"] * s["height"] for s in sizes]))]
    png = big.screenshot(path=str(path))
    with Image.open(io.BytesIO(png)) as im:
        return np.asarray(im.convert("RGB"))


def _file_input(page, button: str):
    """The hidden file input of the upload button labelled ``button``."""
    return page.locator(f"div:has(> button:has-text('{button}')) > input[type=file]")


def _session_of(app_server, index: int = -1):
    return list(app_server.clients.values())[index].session


def test_page_loads_with_controls(page, app_server):
    _close_notifications(page)
    page.screenshot(path=str(ARTIFACTS / "app-loaded.png"))
    for label in ("Yaw (deg)", "Segmentation thr.", "CLAHE clip", "CLAHE tiles", "Scale", "Rig view",
                  "Input ppi", "Central disk frac.", "Period estimator", "Whole-finger refiner",
                  "Integration", "Non-param. iters", "Mesh colour", "Reference", "Reference ppi"):
        assert page.get_by_text(label, exact=True).count() >= 1, label
    assert page.locator("[role=slider]").count() >= 6
    for name in ("Load sample", "Upload photo", "Upload reference print", "Reset parameters"):
        assert page.get_by_role("button", name=name).count() == 1, name
    for method in ("raw", "cylindrical", "ellipsoidal", "nonparametric", "rotate", "rotate+unwarp"):
        if method == "rotate":
            _click_tab(page, "Rotate")   # the rotate pair is a click away
        pix = _panel_pixels(page, f"unwarp-{method}")
        assert pix.shape[0] > 100 and pix.std() > 5, method  # a print, not a blank
    _click_tab(page, "Prints")
    assert page.locator('[data-panel="timings"]').count() == 1


def _click_tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()
    page.wait_for_timeout(300)


def _inside_viewport(page, selector: str) -> bool:
    box = page.locator(selector).first.bounding_box()
    vp = page.viewport_size
    return (box is not None and box["width"] > 50 and box["height"] > 50 and box["x"] >= 0
            and box["y"] >= 0 and box["x"] + box["width"] <= vp["width"]
            and box["y"] + box["height"] <= vp["height"])


def test_four_named_prints_in_view_at_1600x1000(page):
    """raw, cylindrical, ellipsoidal, non-parametric side by side without scrolling; rotate and
    rotate+unwarp one click away (their tab); each print says its ppi and scale source."""
    _click_tab(page, "Prints")
    assert page.viewport_size == {"width": 1600, "height": 1000}
    assert page.evaluate("() => window.scrollY") == 0
    for method in ("raw", "cylindrical", "ellipsoidal", "nonparametric"):
        sel = f'[data-panel="unwarp-{method}"] img'
        assert _inside_viewport(page, sel), (method, page.locator(sel).first.bounding_box())
        text = page.locator(f'[data-panel="unwarp-{method}"]').inner_text()
        assert "500 ppi; scale: ridge period" in text, text
    tops = [page.locator(f'[data-panel="unwarp-{m}"]').first.bounding_box()["y"]
            for m in ("raw", "cylindrical", "ellipsoidal", "nonparametric")]
    assert max(tops) - min(tops) < 5  # one row
    assert not page.locator('[data-panel="unwarp-rotate"] img').first.is_visible()
    _click_tab(page, "Rotate")
    for method in ("rotate", "rotate+unwarp"):
        assert _inside_viewport(page, f'[data-panel="unwarp-{method}"] img'), method
    _click_tab(page, "Prints")
    page.screenshot(path=str(ARTIFACTS / "app-prints-1600x1000.png"))


def test_3d_view_fills_its_pane(page):
    """The camera is framed on the finger: the mesh spans most of the 3D pane's width or height."""
    _close_notifications(page)
    shot = _canvas_shot(page, ARTIFACTS / "app-3d-framed.png")
    grey = shot.mean(2)
    background = np.median(np.concatenate([grey[:5].ravel(), grey[-5:].ravel()]))
    rows = np.nonzero((np.abs(grey - background) > 25).mean(1) > 0.05)[0]
    cols = np.nonzero((np.abs(grey - background) > 25).mean(0) > 0.05)[0]
    assert rows.size and cols.size
    span = max((rows[-1] - rows[0]) / grey.shape[0], (cols[-1] - cols[0]) / grey.shape[1])
    assert span > 0.6, span


def _slider(page, label: str):
    return page.locator("div").filter(has=page.get_by_text(label, exact=True)) \
        .filter(has=page.locator("[role=slider]")).last


def test_yaw_override_beyond_60_deg_changes_unwarps(page, app_server):
    """The yaw slider spans the full circle: an override of 97 deg reaches the config."""
    before = {m: _panel_pixels(page, f"unwarp-{m}") for m in ("ellipsoidal", "nonparametric")}
    session = _session_of(app_server, 0)
    old_result = session.result
    _panel_shot(page, "unwarp-ellipsoidal", ARTIFACTS / "app-unwarp-before.png")
    slider = page.locator('[role=slider][aria-valuemin="-180"]').first
    assert slider.get_attribute("aria-valuemax") == "180"
    field = _slider(page, "Yaw (deg)").locator("input").last
    field.fill("97")
    field.press("Enter")
    _wait_new_result(page, session, old_result)
    t0 = time.time()
    while session.result.config.preprocess.yaw_deg != 97.0 and time.time() - t0 < RUN_TIMEOUT_S:
        page.wait_for_timeout(250)
    _wait_done(page)
    assert session.result.config.preprocess.yaw_deg == 97.0  # the override reached the config
    assert slider.get_attribute("aria-valuenow") == "97"
    _panel_shot(page, "unwarp-ellipsoidal", ARTIFACTS / "app-unwarp-after.png")
    for m, old in before.items():
        assert _differ(old, _panel_pixels(page, f"unwarp-{m}")) > 2.0, m


def _wait_page(page, script: str, arg=None, timeout: float = RUN_TIMEOUT_S) -> None:
    """Wait (in the page, every animation frame) until ``script(arg)`` is true; on a timeout,
    say what the prints and the status showed."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        page.wait_for_function(script, arg=arg, polling="raf", timeout=timeout * 1000)
    except PlaywrightTimeout:
        states = page.evaluate("() => [...document.querySelectorAll('[data-panel^=unwarp-]')]"
                               ".map(e => e.getAttribute('data-panel') + ':' + e.getAttribute('data-run')"
                               " + ':' + e.getAttribute('data-state'))")
        raise AssertionError(f"timed out: {script!r} ({arg}); prints {states}; "
                             f"status {_status(page)!r}") from None


def _runs_on_page(page) -> dict[str, str]:
    """data-run of every tagged panel (maps, prints, score lines)."""
    return page.evaluate("() => Object.fromEntries([...document.querySelectorAll('[data-run]')]"
                         ".map(e => [e.getAttribute('data-panel') || '?', e.getAttribute('data-run')]))")


def test_slider_move_pushes_results_progressively(page, app_server):
    """After a CLAHE slider move: the first panel of the new run shows quickly, all six prints
    follow, and no panel of the older run remains. Times (s, from the key press, in the page)
    go to test-artifacts/app-latency.json; the goals (0.5 s / 2 s) are reported, not asserted,
    on this shared machine."""
    import json

    session = _session_of(app_server, 0)
    slider = _slider(page, "CLAHE clip").locator("[role=slider]").first
    first, all_six = [], []
    for i in range(3):
        _wait_done(page)
        old = session.result.run
        slider.focus()
        t0 = time.perf_counter()
        slider.press("ArrowRight" if i % 2 == 0 else "ArrowLeft")
        _wait_page(page,
                   "old => [...document.querySelectorAll('[data-panel=maps], [data-panel^=unwarp-]')]"
                   ".some(e => e.getAttribute('data-run') !== String(old))", old)
        first.append(time.perf_counter() - t0)
        _wait_page(page,  # the four prints in view (the rotate pair is on its own tab)
                   "old => { const c = ['raw', 'cylindrical', 'ellipsoidal', 'nonparametric'].map(m =>"
                   " document.querySelector(`[data-panel='unwarp-${m}']`)).filter(e => e);"
                   " return c.length === 4 && c.every(e => e.getAttribute('data-run') !== String(old)"
                   " && e.getAttribute('data-state') === 'ready'); }", old)
        all_six.append(time.perf_counter() - t0)  # non-parametric is last: all six are done
        assert all(m in session.result.unwarps for m in ("rotate", "rotate+unwarp"))
        _wait_done(page)
        runs = _runs_on_page(page)
        current = str(session.result.run)
        assert set(runs.values()) == {current}, runs  # no stale panel remains
        # the new preprocessing gives a new surface, and the 3D view shows it
        client = list(app_server.clients.values())[0]
        assert client.scene_facts["vertices"] > 0
        assert client._scene_shown[0] is session.result.rec.depth
    stats = {"first_update_s": first, "all_six_prints_s": all_six,
             "median_first_update_s": float(np.median(first)),
             "median_all_six_prints_s": float(np.median(all_six))}
    (ARTIFACTS / "app-latency.json").write_text(json.dumps(stats, indent=2))
    assert stats["median_first_update_s"] < 10.0 and stats["median_all_six_prints_s"] < 30.0, stats


def test_busy_mark_on_the_nonparametric_panel(page, app_server):
    """While the non-parametric unwarp runs, its own panel carries the busy mark. An unwarp
    parameter leaves the surface as it is, so the 3D view is not sent the mesh again."""
    session = _session_of(app_server, 0)
    client = list(app_server.clients.values())[0]
    _wait_done(page)
    old = session.result.run
    shown_mesh = client.scene_facts.get("mesh")
    field = page.get_by_text("Non-param. iters", exact=True).locator("xpath=following::input[1]")
    field.fill("200")   # the default: slow enough to be seen
    field.press("Enter")
    _wait_page(page,
               "old => { const e = document.querySelector('[data-panel=unwarp-nonparametric]');"
               " return e && e.getAttribute('data-run') !== String(old)"
               " && e.getAttribute('data-state') === 'busy'; }", old)
    assert "computing" in page.locator('[data-panel="unwarp-nonparametric"]').inner_text()
    _wait_done(page)
    assert session.result.config.unwarp.nonparametric_iterations == 200
    assert "integration" in session.result.rec.reused
    assert client.scene_facts.get("mesh") is shown_mesh   # no new mesh was made or sent


def _pick(page, label: str, option: str) -> None:
    """Choose ``option`` in the Mantine select labelled ``label``."""
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def test_scale_control_sets_the_scale_source(page, app_server):
    """Typing a ppi selects the ppi scale: the prints say "scale: ppi"."""
    session = _session_of(app_server, 0)
    _wait_done(page)
    old_result = session.result
    field = page.get_by_text("Input ppi", exact=True).locator("xpath=following::input[1]")
    field.fill("700")
    field.press("Enter")
    _wait_new_result(page, session, old_result)
    t0 = time.time()
    while session.result.rec.scale_source != "ppi" and time.time() - t0 < RUN_TIMEOUT_S:
        page.wait_for_timeout(250)
    _wait_done(page)
    assert session.result.rec.input_ppi == pytest.approx(700.0)
    assert "500 ppi; scale: ppi" in page.locator('[data-panel="unwarp-raw"]').inner_text()
    assert "scale: ppi, 700 ppi on the finger" in session.result.html["maps2"]


def test_reference_upload_gives_score_and_residual(page, app_server):
    """Uploading a contact print: the NBIS score and the residual heatmap's RMS are on the page."""
    import re

    session = _session_of(app_server, 0)
    _wait_done(page)
    contact = session.source.sample.reference
    assert contact is not None, "the first sample has a contact print"
    old_result = session.result
    t0 = time.perf_counter()
    _file_input(page, "Upload reference print").set_input_files(str(contact))
    _wait_new_result(page, session, old_result)
    _wait_done(page)
    elapsed = time.perf_counter() - t0
    assert session.result.reference.origin == "upload"
    _click_tab(page, "Compare")
    _pick(page, "Print", "ellipsoidal")
    page.locator('[data-panel="compare-score-ellipsoidal"]').wait_for(timeout=30000)
    score = int(page.locator('[data-panel="compare-score-ellipsoidal"] [data-field="score"]').inner_text())
    rms = float(page.locator('[data-panel="compare-score-ellipsoidal"] [data-field="rms"]').inner_text())
    card = session.result.unwarps["ellipsoidal"].outcome.comparison
    assert score == card.score and rms == pytest.approx(card.residual_rms_mm, abs=5e-4)
    assert 0.0 < rms < 1.0
    heat = page.locator('[data-panel="compare-heatmap-ellipsoidal"]')
    assert re.search(r"RMS \d\.\d{3} mm, p90 \d\.\d{3} mm", heat.inner_text())
    for name in ("compare-aligned-ellipsoidal", "compare-pairs-ellipsoidal", "compare-heatmap-ellipsoidal"):
        assert _panel_pixels(page, name).std() > 5, name
    blend_a = _panel_pixels(page, "compare-aligned-ellipsoidal")
    _pick(page, "Show", "checkerboard")
    page.wait_for_timeout(1500)
    assert _differ(blend_a, _panel_pixels(page, "compare-aligned-ellipsoidal")) > 1.0
    page.screenshot(path=str(ARTIFACTS / "app-compare.png"))
    _click_tab(page, "Heatmaps")
    meanings = page.locator('[data-role="meaning"]')
    assert meanings.count() >= 5 and "curl" in page.locator('[data-panel="heatmap-curl"]').inner_text()
    page.screenshot(path=str(ARTIFACTS / "app-heatmaps.png"))
    _click_tab(page, "Prints")
    text = page.locator('[data-panel="score-ellipsoidal"]').inner_text()
    assert f"NBIS {score}" in text and "residual RMS" in text
    (ARTIFACTS / "app-reference-seconds.txt").write_text(f"{elapsed:.2f}\n")


def test_refiner_checkbox_reruns_the_network_without_it(page, app_server):
    """Unticking "Whole-finger refiner" re-runs from the network stage without the refiner
    (the shipped weights carry one): another depth, same preprocessing; ticking it restores."""
    session = _session_of(app_server, 0)
    _wait_done(page)
    before = session.result
    assert before.config.network.refine is True
    row = page.locator("div").filter(has=page.get_by_text("Whole-finger refiner", exact=True)) \
        .filter(has=page.locator("input[type=checkbox]")).last
    box = row.locator("input[type=checkbox]").first
    assert box.is_checked()
    box.click()
    _wait_new_result(page, session, before)
    t0 = time.time()
    while session.result.config.network.refine and time.time() - t0 < RUN_TIMEOUT_S:
        page.wait_for_timeout(250)
    _wait_done(page)
    after = session.result
    assert after.config.network.refine is False and "preprocess" in after.rec.reused
    change = np.abs(after.rec.depth - before.rec.depth)
    assert np.nanmax(change) > 0.02, np.nanmax(change)    # mm: the refiner moves the shape
    box.click()
    _wait_new_result(page, session, after)
    t0 = time.time()
    while not session.result.config.network.refine and time.time() - t0 < RUN_TIMEOUT_S:
        page.wait_for_timeout(250)
    _wait_done(page)
    np.testing.assert_allclose(session.result.rec.depth, before.rec.depth, atol=1e-6)


def test_upload_replaces_mesh(page, app_server):
    _close_notifications(page)
    session = _session_of(app_server, 0)
    old_label, old_mesh = session.source.sample.label, session.result
    shot_before = _canvas_shot(page, ARTIFACTS / "app-3d-before-upload.png")
    new_photo = ROOT / "assets" / "real" / "ds1" / "raw" / "2_6_1_0.png"
    _file_input(page, "Upload photo").set_input_files(str(new_photo))
    _wait_new_result(page, session, old_mesh)
    assert session.source.sample.label == new_photo.name != old_label
    assert session.result is not old_mesh
    page.wait_for_timeout(1500)  # let the new mesh reach the canvas
    shot_after = _canvas_shot(page, ARTIFACTS / "app-3d-after-upload.png")
    assert _differ(shot_before.mean(2), shot_after.mean(2)) > 0.5


def test_invalid_upload_shows_error(page, app_server, tmp_path):
    session = _session_of(app_server, 0)
    label, result = session.source.sample.label, session.result
    before = _panel_pixels(page, "unwarp-ellipsoidal")
    bad = tmp_path / "notes.txt"
    bad.write_text("this is not a photo of a finger\n")
    _file_input(page, "Upload photo").set_input_files(str(bad))
    page.locator('[data-role="error"]').wait_for(timeout=20000)
    assert "not a readable image" in _status(page) and "Nothing was changed" in _status(page)
    big = tmp_path / "huge.png"
    big.write_bytes(os.urandom(UPLOAD_LIMIT + 4096))
    _file_input(page, "Upload photo").set_input_files(str(big))
    page.wait_for_function("() => document.querySelector('[data-role=\"error\"]')"
                           " && document.querySelector('[data-role=\"error\"]').innerText.includes('limit')",
                           timeout=30000)
    page.screenshot(path=str(ARTIFACTS / "app-invalid-upload.png"))
    assert "above the 1 MB limit" in _status(page)
    assert session.source.sample.label == label and session.result is result
    assert _differ(before, _panel_pixels(page, "unwarp-ellipsoidal")) == 0.0


def test_two_pages_keep_separate_state(page, browser, app_server):
    first = _session_of(app_server, 0)
    first_pixels = _panel_pixels(page, "unwarp-nonparametric")
    first_config, first_label = first.result.config, first.source.sample.label
    other = _open(browser, app_server, viewport=(1200, 800))
    try:
        second = _session_of(app_server, -1)
        assert second is not first
        assert second.source.sample.label == app_server.initial.label  # a fresh tab starts fresh
        second_rec = second.result.rec
        old_result = second.result
        field = other.get_by_text("Non-param. iters", exact=True).locator("xpath=following::input[1]")
        field.fill("60")
        field.press("Enter")
        _wait_new_result(other, second, old_result)
        assert second.result.config.unwarp.nonparametric_iterations == 60
        # only the unwarps ran again: the preprocessing and the depth are the same objects
        assert second.result.rec.prep is second_rec.prep
        assert second.result.rec.integration is second_rec.integration
        page.wait_for_timeout(500)
        assert first.result.config == first_config and first.source.sample.label == first_label
        assert first.result.config.unwarp.nonparametric_iterations == first_config.unwarp.nonparametric_iterations
        assert _differ(first_pixels, _panel_pixels(page, "unwarp-nonparametric")) == 0.0
    finally:
        other.close()


def test_3d_view_is_not_blank(page, app_server):
    _close_notifications(page)
    page.wait_for_timeout(500)
    shot = _canvas_shot(page, ARTIFACTS / "app-3d.png")
    assert shot.shape[0] > 200 and shot.shape[1] > 200
    grey = shot.mean(2)
    assert grey.var() > 50.0, f"3D view looks blank (variance {grey.var():.1f})"
    assert np.mean(np.abs(grey - np.median(grey)) > 20) > 0.02  # a few % of pixels are the mesh
    page.screenshot(path=str(ARTIFACTS / "app.png"))


def test_fused_tab_shows_the_three_view_print_and_its_mesh(browser, app_server):
    """A real ds1 capture: the Fused tab shows the fused print and each view's own print with
    NBIS scores against the device print, and the 3D view can show the fused finger beside the
    single-view one (coloured by view)."""
    from app.samples import real_samples

    page = _open(browser, app_server)
    try:
        client = list(app_server.clients.values())[-1]
        sample = next(s for s in real_samples() if s.views)
        old = client.session.result
        client.load_sample(sample)
        _wait_new_result(page, client.session, old)
        page.get_by_role("tab", name="Fused").click()
        cell = page.locator('[data-panel="unwarp-fused"][data-state="ready"]')
        cell.wait_for(timeout=RUN_TIMEOUT_S * 1000)
        t0 = time.time()
        while "NBIS" not in cell.inner_text() and time.time() - t0 < RUN_TIMEOUT_S:
            page.wait_for_timeout(250)
        score = client.session.result.fused.outcome.score
        assert f"NBIS {score}" in cell.inner_text() and score > 0
        for view in ("front", "side1", "side2"):
            assert "NBIS" in page.locator(f'[data-panel="unwarp-fused-{view}"]').inner_text()
        _panel_shot(page, "unwarp-fused", ARTIFACTS / "app-fused.png")
        _close_notifications(page)
        before = _canvas_shot(page, ARTIFACTS / "app-3d-before-fused.png")
        row = page.locator("div").filter(has=page.get_by_text("Show fused 3-view mesh", exact=True)) \
            .filter(has=page.locator("input[type=checkbox]")).last
        row.locator("input[type=checkbox]").first.click()
        t0 = time.time()
        while not client.scene_facts.get("fused_shown") and time.time() - t0 < RUN_TIMEOUT_S:
            page.wait_for_timeout(250)
        assert client.scene_facts.get("fused_shown")
        page.wait_for_timeout(3000)   # software WebGL draws the new mesh
        after = _canvas_shot(page, ARTIFACTS / "app-3d-fused.png")
        assert _differ(before.mean(2), after.mean(2)) > 1.0
    finally:
        page.close()


def test_three_uploaded_views_are_fused(browser, app_server):
    """A capture not in the gallery uploaded one view at a time (Load > Three-view capture): a
    side view alone waits for the front; the front is reconstructed at once at the rig's scale;
    with the device print uploaded as reference and the last view in, the run fuses the three
    (the front's single-view stages reused) and the Fused tab shows the fused print and each
    view's print with NBIS scores."""
    raw = ROOT / "assets" / "real" / "ds1" / "raw"
    device = ROOT / "assets" / "real" / "ds1" / "sire" / "SIRE-2_8_2.png"
    page = _open(browser, app_server)
    try:
        client = list(app_server.clients.values())[-1]
        session = client.session
        old = session.result
        _file_input(page, "Upload side1").set_input_files(str(raw / "2_8_1_1.png"))
        page.wait_for_function("() => (document.querySelector('[data-role=\"capture\"]') || {})"
                               ".innerText?.includes('2_8_1_1.png')", timeout=30000)
        assert "upload the front view" in _status(page) and session.result is old
        _file_input(page, "Upload front").set_input_files(str(raw / "2_8_1_0.png"))
        _wait_new_result(page, session, old)
        _wait_done(page)
        front_run = session.result
        assert session.source.sample.label.startswith("2_8_1_0.png") and not session.source.views
        scale = client.controls.scale()
        assert (scale.mode, scale.rig, scale.view) == ("rig", "ds1", "front")
        _file_input(page, "Upload reference print").set_input_files(str(device))
        _wait_new_result(page, session, front_run)
        _wait_done(page)
        with_reference = session.result
        _file_input(page, "Upload side2").set_input_files(str(raw / "2_8_1_2.png"))
        _wait_new_result(page, session, with_reference)
        page.get_by_role("tab", name="Fused").click()
        cell = page.locator('[data-panel="unwarp-fused"][data-state="ready"]')
        cell.wait_for(timeout=RUN_TIMEOUT_S * 1000)
        t0 = time.time()
        while "NBIS" not in cell.inner_text() and time.time() - t0 < RUN_TIMEOUT_S:
            page.wait_for_timeout(250)
        result = session.result
        assert len(result.source.views) == 3 and result.source is with_reference.source
        assert "network" in result.rec.reused            # the front was not reconstructed again
        fusion = result.fused.fusion
        assert fusion.error is None and set(fusion.cards) == {"fused", "front", "side1", "side2"}
        score = result.fused.outcome.score
        assert f"NBIS {score}" in cell.inner_text() and score > 0
        for view in ("front", "side1", "side2"):
            assert "NBIS" in page.locator(f'[data-panel="unwarp-fused-{view}"]').inner_text()
        _panel_shot(page, "unwarp-fused", ARTIFACTS / "app-fused-uploads.png")
    finally:
        page.close()
