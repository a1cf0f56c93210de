"""One browser tab: its GUI, its scene and its :class:`~app.state.Session`.

GUI callbacks only record what changed and hand the work to the shared worker pool, so a long
run in one tab never blocks the GUI of another. Results from a superseded run are dropped.
"""
from __future__ import annotations

import html
import logging
import time
import traceback
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import viser

from finger3d.config import PipelineConfig
from finger3d.errors import Finger3DError
from finger3d.io import decode_image, read_image

from . import adapter, downloads, panels
from .cache import ResultCache
from .controls import Controls
from .results import Result, Source, reference_template, run_job
from .samples import Sample
from .scene import COLOUR_MODES, SceneView
from .state import Session

log = logging.getLogger(__name__)

DISPLAY_ORDER = ("raw", "cylindrical", "ellipsoidal", "nonparametric", "rotate", "rotate+unwarp")
COMPUTE_ORDER = ("raw", "cylindrical", "ellipsoidal", "rotate", "rotate+unwarp", "nonparametric")
DEBOUNCE_S = 0.4  # a burst of slider events within this time runs once


@dataclass(frozen=True)
class AppOptions:
    """Server-wide settings every client shares."""

    max_upload_bytes: int = 20 * 1024 * 1024
    max_megapixels: float = 50.0
    base_config: PipelineConfig = PipelineConfig()


def load_source(sample: Sample, image: np.ndarray | None = None) -> Source:
    """Read a gallery sample (or wrap an uploaded image) with its truth and reference print."""
    img = image if image is not None else read_image(sample.image)
    truth = None
    if sample.truth is not None:
        try:
            truth = adapter.load_truth(sample.truth)
        except Exception as exc:  # noqa: BLE001 - without truth the error panels say so
            log.warning("ground truth %s unreadable: %s", sample.truth, exc)
    ref_img = read_image(sample.reference) if sample.reference is not None else None
    return Source(sample, img, truth, reference_template(ref_img), ref_img)


class ClientApp:
    """GUI, scene and state of one connected client."""

    def __init__(self, client: viser.ClientHandle, pool: Executor, gallery: list[Sample],
                 options: AppOptions, initial: Sample | None, cache: ResultCache | None = None) -> None:
        self.client = client
        self.pool = pool
        self.cache = cache if cache is not None else ResultCache(0)
        self.gallery = gallery
        self.options = options
        self.session = Session(client.client_id, options.base_config)
        self.scene = SceneView(client)
        self._build_gui()
        if initial is not None:
            self.load_sample(initial)

    # ------------------------------------------------------------------------------- GUI
    def _build_gui(self) -> None:
        gui = self.client.gui
        gui.configure_theme(control_width="large", show_share_button=False)
        gui.main_panel.dock_left()
        gui.main_panel.set_width(310)
        gui.add_markdown("**finger3d** — 3D finger shape and unwarping from one contactless photo")
        self.status = gui.add_html(self._status_html("Starting…"))
        self.progress = gui.add_progress_bar(0.0, animated=False)
        note = adapter.pipeline_note()
        self.note = gui.add_html(f'<div data-role="note" style="font-size:12px;color:#a15c00">'
                                 f"{html.escape(note)}</div>" if note else "")
        with gui.add_folder("Load"):
            labels = [s.label for s in self.gallery] or ["(no bundled samples)"]
            self.sample_pick = gui.add_dropdown("Sample", labels, initial_value=labels[0])
            self.load_button = gui.add_button("Load sample", disabled=not self.gallery)
            self.upload = gui.add_upload_button(
                "Upload photo", icon=viser.Icon.UPLOAD, mime_type="image/*",
                hint=f"PNG, JPEG, BMP or TIFF, up to {self.options.max_upload_bytes / 2**20:.0f} MB")
        with gui.add_folder("Parameters"):
            self.controls = Controls(gui, self.options.base_config, self._on_param)
            self.nonparametric = gui.add_checkbox("Non-parametric unwarp", initial_value=True,
                                                  hint="The slowest method; untick to skip it")
        with gui.add_folder("View"):
            self.colour = gui.add_dropdown("Mesh colour", COLOUR_MODES, initial_value="photo")
            self.show_truth = gui.add_checkbox("Show true surface", initial_value=False)
            self.minutiae = gui.add_checkbox("Minutiae overlay", initial_value=False)
            self.columns = gui.add_dropdown("Unwarp columns", ("2", "3", "1"), initial_value="2")
        with gui.add_folder("Downloads"):
            self.dl = {name: gui.add_button(label, icon=viser.Icon.DOWNLOAD)
                       for name, label in downloads.DOWNLOADS.items()}
        with gui.add_folder("Stage timings"):
            self.timings = gui.add_html(panels.note("No run yet."))

        panel = gui.add_panel()
        with panel.add_tab("Unwarps", viser.Icon.FINGERPRINT):
            # one HTML element per row of prints, so a finished print resends only its row
            self.unwarp_rows = [gui.add_html(panels.note("Unwarped prints appear here.") if i == 0 else "")
                                for i in range(len(DISPLAY_ORDER))]
        with panel.add_tab("Maps", viser.Icon.PHOTO):
            self.maps = gui.add_html(panels.note("Maps appear here."))
        with panel.add_tab("Errors", viser.Icon.CHART_BAR):
            self.errors = gui.add_html(panels.note("Error maps need ground truth."))
        panel.dock_right()
        panel.set_width(800)
        self.panel = panel

        self.load_button.on_click(lambda _e: self._on_load_clicked())
        self.upload.on_upload(lambda e: self.on_upload(e.target.value.name, e.target.value.content))
        self.colour.on_update(lambda _e: self._redraw_scene())
        self.show_truth.on_update(lambda _e: self._redraw_scene())
        self.minutiae.on_update(lambda _e: self._redraw_unwarps())
        self.columns.on_update(lambda _e: self._redraw_panels())
        self.nonparametric.on_update(lambda _e: self._on_param("nonparametric"))
        for name, button in self.dl.items():
            button.on_click(lambda _e, n=name: self.pool.submit(self._download, n))

    @staticmethod
    def _status_html(text: str, error: bool = False) -> str:
        colour = "#b00020" if error else "#333"
        role = "error" if error else "status"
        return (f'<div data-role="{role}" style="font-size:13px;color:{colour};padding:2px 0">'
                f"{html.escape(text)}</div>")

    def set_status(self, text: str, error: bool = False) -> None:
        """Show ``text`` under the title (red for errors, which also pop a notification)."""
        self.status.content = self._status_html(text, error)
        if error:
            self.client.add_notification("finger3d", text, color="red", auto_close_seconds=8.0)

    # ------------------------------------------------------------------------------- loading
    def _on_load_clicked(self) -> None:
        label = self.sample_pick.value
        for s in self.gallery:
            if s.label == label:
                self.load_sample(s)
                return

    def load_sample(self, sample: Sample) -> None:
        """Load a gallery sample in the background and run the pipeline on it."""
        gen = self.session.next_generation()
        self.set_status(f"Loading {sample.label}…")
        self.pool.submit(self._guard, self._load_and_run, gen, sample)

    def _load_and_run(self, gen: int, sample: Sample) -> None:
        hit = self.cache.get(ResultCache.key(sample, self.controls.config(), self._methods()))
        if hit is not None:  # another tab already ran this sample with these parameters
            self._show_finished(gen, hit)
            return
        self._run(gen, load_source(sample))

    def _show_finished(self, gen: int, result: Result) -> None:
        if not self.session.is_current(gen):
            return
        self.session.source, self.session.result = result.source, result
        self.controls.show_estimated_yaw(adapter.yaw_of(result.rec))
        self.controls.show_estimated_roll(adapter.roll_of(result.rec))
        self._redraw_scene()
        self._redraw_panels()
        self.timings.content = panels.timings_html(result)
        self.progress.animated = False
        self.progress.value = 100.0
        self.set_status(f"{result.source.sample.label}: done in {result.wall_seconds:.1f} s "
                        f"({len(result.unwarps)} unwarps, shared result).")

    def on_upload(self, name: str, content: bytes) -> None:
        """Validate an uploaded file; on success reconstruct it, otherwise say why in the page."""
        limit = self.options.max_upload_bytes
        if len(content) > limit:
            self.set_status(f"Upload refused: {name} is {len(content) / 2**20:.1f} MB, above the "
                            f"{limit / 2**20:.0f} MB limit. Nothing was changed.", error=True)
            return
        try:
            image = decode_image(content, name=name, max_megapixels=self.options.max_megapixels)
        except Finger3DError as err:
            self.set_status(f"Upload refused: {err}. Nothing was changed.", error=True)
            return
        sample = Sample(Path(name).name, Path(name), kind="upload")
        gen = self.session.next_generation()
        self.set_status(f"Uploaded {sample.label} ({image.shape[1]}x{image.shape[0]} px)…")
        self.pool.submit(self._guard, lambda g: self._run(g, load_source(sample, image)), gen)

    # ------------------------------------------------------------------------------- running
    def _on_param(self, _name: str) -> None:
        if self.session.source is None:
            return
        gen = self.session.next_generation()
        self.pool.submit(self._guard, self._debounced_run, gen)

    def _debounced_run(self, gen: int) -> None:
        time.sleep(DEBOUNCE_S)
        if self.session.is_current(gen):
            self._run(gen, self.session.source)

    def _methods(self) -> tuple[str, ...]:
        return tuple(m for m in COMPUTE_ORDER if m != "nonparametric" or self.nonparametric.value)

    def _run(self, gen: int, source: Source) -> None:
        """Run the pipeline for ``source`` with the current controls (on a worker thread).

        Runs of one tab are serialised: a run waiting for the previous one is dropped if an even
        newer run was requested meanwhile, so a burst of changes costs at most two runs.
        """
        with self.session.run_lock:
            if self.session.is_current(gen):
                self._run_locked(gen, source)

    def _run_locked(self, gen: int, source: Source) -> None:
        config = self.controls.config()
        previous = self.session.result
        self.progress.animated = True
        self.progress.value = 5.0
        self.set_status(f"Running the pipeline on {source.sample.label}…")
        t0 = time.perf_counter()

        def progress(result: Result, step: str, fraction: float) -> None:
            if not self.session.is_current(gen):
                return
            self.progress.value = 100.0 * fraction
            if step == "reconstruction":
                self.session.source, self.session.result = source, result
                self.controls.show_estimated_yaw(adapter.yaw_of(result.rec))
                self._redraw_scene()
                self._redraw_panels()
            else:
                self._redraw_unwarps()
                self.controls.show_estimated_roll(adapter.roll_of(result.rec))
                self.errors.content = panels.errors_html(result, 2)
            self.timings.content = panels.timings_html(result)
            self.set_status(f"{source.sample.label}: {step} done ({time.perf_counter() - t0:.1f} s)…")

        result = run_job(source, config, previous, self._methods(), progress,
                         cancelled=lambda: not self.session.is_current(gen))
        if result is None:
            return
        self.cache.put(ResultCache.key(result, config, self._methods()), result)
        if not self.session.is_current(gen):
            return
        self.progress.animated = False
        self.progress.value = 100.0
        self.set_status(f"{source.sample.label}: done in {result.wall_seconds:.1f} s "
                        f"({len(result.unwarps)} unwarps).")

    def _guard(self, fn, *args) -> None:
        """Run ``fn`` and show any failure in the page (the previous state stays)."""
        try:
            fn(*args)
        except Finger3DError as err:
            self._failed(f"Could not process: {err}. The previous image is kept.")
        except Exception as exc:  # noqa: BLE001 - a bug must not kill the tab's worker
            log.error("run failed: %s", traceback.format_exc())
            self._failed(f"Internal error: {type(exc).__name__}: {exc}")

    def _failed(self, message: str) -> None:
        self.progress.animated = False
        self.progress.value = 0.0
        self.set_status(message, error=True)

    # ------------------------------------------------------------------------------- drawing
    def _redraw_scene(self) -> None:
        result = self.session.result
        if result is None:
            return
        try:
            self.scene.show(result, self.colour.value, self.show_truth.value)
        except Exception as exc:  # noqa: BLE001
            log.error("scene failed: %s", traceback.format_exc())
            self.set_status(f"3D view failed: {exc}", error=True)

    def _redraw_unwarps(self) -> None:
        result = self.session.result
        methods = tuple(m for m in DISPLAY_ORDER if m in self._methods())
        has_ref = result is not None and result.source.reference is not None
        rows = panels.unwarp_rows(result, methods, int(self.columns.value), self.minutiae.value, has_ref)
        for i, handle in enumerate(self.unwarp_rows):
            content = rows[i] if i < len(rows) else ""
            if handle.content != content:
                handle.content = content

    def _redraw_panels(self) -> None:
        result = self.session.result
        if result is None:
            return
        self.maps.content = panels.maps_html(result, 2)
        self.errors.content = panels.errors_html(result, 2)
        self._redraw_unwarps()

    # ------------------------------------------------------------------------------- downloads
    def _download(self, name: str) -> None:
        result = self.session.result
        if result is None:
            self.set_status("Nothing to download yet.", error=True)
            return
        try:
            filename, data = downloads.build(name, result)
        except Exception as exc:  # noqa: BLE001
            log.error("download failed: %s", traceback.format_exc())
            self.set_status(f"Download failed: {exc}", error=True)
            return
        self.client.send_file_download(filename, data, save_immediately=True)
        self.set_status(f"Sent {filename} ({len(data) / 1024:.0f} kB).")

