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
    srv = FingerApp("127.0.0.1", _free_port(), options=AppOptions(max_upload_bytes=UPLOAD_LIMIT,
                                                                  base_config=base), workers=4)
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
            if "done in" in text and page.locator(
                    '[data-panel="unwarp-rotate+unwarp"] img').count():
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


def _session_of(app_server, index: int = -1):
    return list(app_server.clients.values())[index].session


def test_page_loads_with_controls(page, app_server):
    _close_notifications(page)
    page.screenshot(path=str(ARTIFACTS / "app-loaded.png"))
    for label in ("Yaw (deg)", "Segmentation thr.", "CLAHE clip", "CLAHE tiles", "Target period (px)",
                  "Central disk frac.", "Period estimator", "Whole-finger refiner", "Integration", "Non-param. iters", "Mesh colour"):
        assert page.get_by_text(label, exact=True).count() >= 1, label
    assert page.locator("[role=slider]").count() >= 6
    for name in ("Load sample", "Upload photo", "Reset parameters", "Mesh (PLY)", "Mesh (GLB)",
                 "Unwarped prints (ZIP)", "Report (JSON)"):
        assert page.get_by_role("button", name=name).count() == 1, name
    for method in ("raw", "cylindrical", "ellipsoidal", "nonparametric", "rotate", "rotate+unwarp"):
        pix = _panel_pixels(page, f"unwarp-{method}")
        assert pix.shape[0] > 100 and pix.std() > 5, method  # a print, not a blank
    assert page.locator('[data-panel="timings"]').count() == 1
    assert "preprocess" in page.locator('[data-panel="timings"]').inner_text()


def test_yaw_slider_changes_unwarps(page, app_server):
    before = {m: _panel_pixels(page, f"unwarp-{m}") for m in ("ellipsoidal", "rotate+unwarp")}
    session = _session_of(app_server, 0)
    old_result = session.result
    _panel_shot(page, "unwarp-ellipsoidal", ARTIFACTS / "app-unwarp-before.png")
    slider = page.locator('[role=slider][aria-valuemin="-60"]')
    slider.focus()
    for _ in range(6):
        slider.press("ArrowRight")
    _wait_new_result(page, session, old_result)
    # the presses may arrive as several bursts: wait for the run of the slider's last value
    target = float(slider.get_attribute("aria-valuenow"))
    t0 = time.time()
    while session.result.config.preprocess.yaw_deg != target and time.time() - t0 < RUN_TIMEOUT_S:
        page.wait_for_timeout(250)
    _wait_done(page)
    assert session.result.config.preprocess.yaw_deg == target  # the override reached the config
    _panel_shot(page, "unwarp-ellipsoidal", ARTIFACTS / "app-unwarp-after.png")
    for m, old in before.items():
        assert _differ(old, _panel_pixels(page, f"unwarp-{m}")) > 2.0, m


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
    page.locator("input[type=file]").set_input_files(str(new_photo))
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
    page.locator("input[type=file]").set_input_files(str(bad))
    page.locator('[data-role="error"]').wait_for(timeout=20000)
    assert "not a readable image" in _status(page) and "Nothing was changed" in _status(page)
    big = tmp_path / "huge.png"
    big.write_bytes(os.urandom(UPLOAD_LIMIT + 4096))
    page.locator("input[type=file]").set_input_files(str(big))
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
        assert first.result.config.unwarp.nonparametric_iterations == 20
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
