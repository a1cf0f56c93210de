"""Measure the app as an analyst feels it, in Debian's chromium (Playwright), at 1600x1000.

1. Load a real ds1 front photo (its device print is the reference) from the gallery: seconds
   from the click to the GT-free heatmaps, to the scores of the four named prints, and to every
   print's comparison (NBIS score, alignment, residual heatmap).
2. Upload the device print as the reference for the photo already loaded: seconds to every
   comparison.
3. Slider moves (CLAHE clip, from an idle app): seconds from the key press to the first visible
   panel of the new run (its maps or print cells, busy or not), to its first finished print in
   the Prints tab, and to all six prints; medians.
4. The per-unwarp NBIS score and residual RMS / p90 against the device print, and whether the
   lowest RMS is the highest score.

The result cache is off (every load really runs). Writes ``--out`` (JSON) and, with
``--screenshot``, the page at 1600x1000 with the Prints tab. Usage::

    .venv/bin/python tools/app_latency.py --out test-artifacts/app-latency-real.json \\
        --screenshot docs/figures/app.png
"""
from __future__ import annotations

import argparse
import json
import socket
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run"]
TIMEOUT_MS = 300_000
NAMED = ("raw", "cylindrical", "ellipsoidal", "nonparametric")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_done(page, timeout_s: float = 300.0) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout_s:
        loc = page.locator('[data-role="status"]')
        if loc.count() and "done in" in loc.first.inner_text():
            return
        page.wait_for_timeout(100)
    raise TimeoutError("no finished run")


def _wait_js(page, script: str, arg=None) -> None:
    page.wait_for_function(script, arg=arg, polling="raf", timeout=TIMEOUT_MS)


NEW_RUN = ("old => [...document.querySelectorAll('[data-panel=maps], [data-panel^=unwarp-]')]"
           ".some(e => e.getAttribute('data-run') !== String(old))")
FIRST_PRINT = ("old => ['raw', 'cylindrical', 'ellipsoidal', 'nonparametric'].some(m => {"
               " const e = document.querySelector(`[data-panel='unwarp-${m}']`);"
               " return e && e.getAttribute('data-run') !== String(old)"
               " && e.getAttribute('data-state') === 'ready'; })")
FOUR_READY = ("old => { const c = ['raw', 'cylindrical', 'ellipsoidal', 'nonparametric'].map(m =>"
              " document.querySelector(`[data-panel='unwarp-${m}']`)).filter(e => e);"
              " return c.length === 4 && c.every(e => e.getAttribute('data-run') !== String(old)"
              " && e.getAttribute('data-state') === 'ready'); }")
FOUR_SCORED = ("old => { const c = ['raw', 'cylindrical', 'ellipsoidal', 'nonparametric'].map(m =>"
               " document.querySelector(`[data-panel='score-${m}']`)).filter(e => e);"
               " return c.length === 4 && c.every(e => e.getAttribute('data-run') !== String(old)"
               " && e.innerText.includes('NBIS')); }")


def measure(sample_index: int, loads: int, moves: int, screenshot: Path | None) -> dict:
    from playwright.sync_api import sync_playwright

    from app import FingerApp
    from app.cache import ResultCache
    from app.samples import real_samples

    samples = real_samples()
    sample = samples[sample_index]
    others = [s for s in samples if s is not sample][:max(0, loads - 1)]
    srv = FingerApp("127.0.0.1", _free_port(), initial=sample)
    srv.cache = ResultCache(0)  # every load runs
    out: dict = {"sample": sample.label, "reference": str(sample.reference.name)}
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.set_default_timeout(TIMEOUT_MS)
            page.goto(srv.url)
            _wait_done(page)
            session = list(srv.clients.values())[0].session
            # 4. figures of the first sample against its device print
            res = session.result
            rows = {m: {"score": c.outcome.comparison.score,
                        "residual_rms_mm": round(c.outcome.comparison.residual_rms_mm, 4),
                        "residual_p90_mm": round(c.outcome.comparison.residual_p90_mm, 4)}
                    for m, c in res.unwarps.items() if c.outcome and c.outcome.comparison}
            lowest = min(rows, key=lambda m: rows[m]["residual_rms_mm"])
            best = max(rows[m]["score"] for m in rows)
            out["per_unwarp"] = rows
            out["lowest_rms_method"] = lowest
            out["lowest_rms_is_highest_score"] = rows[lowest]["score"] == best
            out["scale_source"] = res.rec.scale_source
            page.evaluate("() => document.querySelectorAll('.mantine-Notification-closeButton')"
                          ".forEach(b => b.click())")
            page.wait_for_timeout(800)
            if screenshot is not None:
                screenshot.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(screenshot))
            for tab in ("Heatmaps", "Rotate", "Prints"):  # a visited tab stays in the page
                page.get_by_role("tab", name=tab).click()
                page.wait_for_timeout(500)
            # 1. loads of real photos with their device print (the first one again, then others)
            loads_s = []
            for s in [sample] + others:
                old = session.result.run
                page.get_by_label("Sample", exact=True).click()
                page.get_by_role("option", name=s.label, exact=True).click()
                t0 = time.perf_counter()
                page.get_by_role("button", name="Load sample").click()
                _wait_js(page, "old => { const e = document.querySelector('[data-panel=heatmap-curl]');"
                               " return e && e.getAttribute('data-run') !== String(old); }", old)
                t_heat = time.perf_counter() - t0
                _wait_js(page, FOUR_SCORED, old)
                t_four = time.perf_counter() - t0
                _wait_done(page)
                t_all = time.perf_counter() - t0
                loads_s.append({"sample": s.label, "heatmaps_s": t_heat, "four_scores_s": t_four,
                                "all_compared_s": t_all})
            out["load_real_photo"] = loads_s
            # 2. upload the device print as the reference of the photo already loaded
            old = session.result.run
            t0 = time.perf_counter()
            upload = page.locator("div:has(> button:has-text('Upload reference print')) > input[type=file]")
            upload.set_input_files(str(session.source.sample.reference))
            _wait_js(page, FOUR_SCORED, old)
            t_four = time.perf_counter() - t0
            _wait_done(page)
            out["upload_reference"] = {"four_scores_s": t_four, "all_compared_s": time.perf_counter() - t0}
            # 3. slider moves from an idle app
            slider = page.locator("div").filter(has=page.get_by_text("CLAHE clip", exact=True)) \
                .filter(has=page.locator("[role=slider]")).last.locator("[role=slider]").first
            first, first_print, six = [], [], []
            for i in range(moves):
                _wait_done(page)
                old = session.result.run
                slider.focus()
                t0 = time.perf_counter()
                slider.press("ArrowRight" if i % 2 == 0 else "ArrowLeft")
                _wait_js(page, NEW_RUN, old)
                first.append(time.perf_counter() - t0)
                _wait_js(page, FIRST_PRINT, old)
                first_print.append(time.perf_counter() - t0)
                _wait_js(page, FOUR_READY, old)  # non-parametric is the last print
                six.append(time.perf_counter() - t0)
            _wait_done(page)
            out["slider"] = {"first_update_s": first, "first_print_s": first_print,
                             "all_six_prints_s": six,
                             "median_first_update_s": statistics.median(first),
                             "median_first_print_s": statistics.median(first_print),
                             "median_all_six_prints_s": statistics.median(six)}
            out["server_marks_last_run_s"] = {k: round(v, 3) for k, v in session.result.marks.items()}
            browser.close()
    finally:
        srv.stop()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sample", type=int, default=0, help="index of the real ds1 gallery sample")
    ap.add_argument("--loads", type=int, default=3, help="real photos loaded (timed)")
    ap.add_argument("--moves", type=int, default=5, help="slider moves (timed)")
    ap.add_argument("--out", type=Path, default=ROOT / "test-artifacts" / "app-latency-real.json")
    ap.add_argument("--screenshot", type=Path, default=None)
    args = ap.parse_args(argv)
    out = measure(args.sample, args.loads, args.moves, args.screenshot)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
