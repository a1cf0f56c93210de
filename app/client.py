"""One browser tab: its GUI, its scene and its :class:`~app.state.Session`.

GUI callbacks only record what changed and hand the work to the shared worker pool, so a long
run in one tab never blocks the GUI of another. A run pushes each result to the page as soon as
it exists (:func:`app.results.run_job`); a newer change makes the older run stale, so its
remaining stages do not start and nothing it still finishes reaches the page: every push checks
the run's generation under one lock, and the first push of a run redraws every panel, so the
page never shows a mix of two runs.
"""
from __future__ import annotations

import html
import logging
import threading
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

from . import adapter, compare_panels, downloads, fused, heatmap_panels, panels
from . import scale as scale_mod
from .cache import ResultCache
from .capture import CaptureUpload
from .controls import Controls
from .reference import ReferencePrint
from .scale import ScaleChoice
from .results import PRINT_STAGES, Result, Source, finish_stages, reconstruct_stage
from .samples import Sample
from .scene import COLOUR_MODES, SceneView
from .state import Session

log = logging.getLogger(__name__)

DISPLAY_ORDER = ("raw", "cylindrical", "ellipsoidal", "nonparametric", "rotate", "rotate+unwarp")
COMPUTE_ORDER = ("raw", "cylindrical", "ellipsoidal", "rotate", "rotate+unwarp", "nonparametric")
ROTATE = ("rotate", "rotate+unwarp")   # a click away (their own tab)
REFERENCE_CHOICES = ("sample's print", "uploaded print", "none")
RIGHT_PANEL_PX = 820
LEFT_PANEL_PX = 300


@dataclass(frozen=True)
class AppOptions:
    """Server-wide settings every client shares."""

    max_upload_bytes: int = 20 * 1024 * 1024
    max_megapixels: float = 50.0
    base_config: PipelineConfig = PipelineConfig()
    compare_methods: tuple[str, ...] | None = None  # unwarps compared with the reference (None: all)
    scale: ScaleChoice | None = None  # the first photo's scale (finger3d app --ppi / --rig)


def load_source(sample: Sample, image: np.ndarray | None = None) -> Source:
    """Read a gallery sample (or wrap an uploaded image) with its truth and reference print."""
    img = image if image is not None else read_image(sample.image)
    truth = None
    if sample.truth is not None:
        try:
            truth = adapter.load_truth(sample.truth)
        except Exception as exc:  # noqa: BLE001 - without truth the error panels say so
            log.warning("ground truth %s unreadable: %s", sample.truth, exc)
    reference = None
    if sample.reference is not None:
        what = "device print" if sample.kind == "real" else "contact print"
        reference = ReferencePrint(f"{what} {sample.reference.name}", read_image(sample.reference))
    return Source(sample, img, truth, reference, sample.views, sample.rig)


class ClientApp:
    """GUI, scene and state of one connected client."""

    def __init__(self, client: viser.ClientHandle, pool: Executor, gallery: list[Sample],
                 options: AppOptions, initial: Sample | None, cache: ResultCache | None = None,
                 compare_pool: Executor | None = None) -> None:
        self.client = client
        self.pool = pool
        self.compare_pool = compare_pool
        self._draw_lock = threading.Lock()       # one push at a time, checked against the generation
        self._recon_lock = threading.Lock()      # one reconstruction at a time per tab
        self.uploaded_reference: ReferencePrint | None = None
        self.cache = cache if cache is not None else ResultCache(0)
        self.gallery = gallery
        self.options = options
        self.session = Session(client.client_id, options.base_config)
        self.scene = SceneView(client)
        self.scene_facts: dict = {}   # what the last scene update showed (SceneView.show)
        self._build_gui()
        if options.scale is not None:
            self.controls.show_scale(options.scale)
        if initial is not None:
            self.load_sample(initial, keep_scale=options.scale is not None)

    # ------------------------------------------------------------------------------- GUI
    def _build_gui(self) -> None:
        gui = self.client.gui
        gui.configure_theme(control_width="large", show_share_button=False)
        gui.main_panel.dock_left()
        gui.main_panel.set_width(LEFT_PANEL_PX)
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
            with gui.add_folder("Three-view capture", expand_by_default=False):
                rig = scale_mod.DEFAULT_RIG
                self.capture = CaptureUpload(rig, scale_mod.view_names(rig))
                gui.add_html(f'<div style="font-size:12px">One photo per camera of rig '
                             f'<b>{html.escape(rig)}</b>, at its scale; all of them are fused '
                             f'(Fused tab).</div>')
                self.capture_status = gui.add_html(self.capture.status_html())
                self.view_uploads = {
                    v: gui.add_upload_button(f"Upload {v}", icon=viser.Icon.UPLOAD, mime_type="image/*",
                                             hint=f"The {v} camera's photo of the capture")
                    for v in self.capture.view_names}
                self.capture_clear = gui.add_button("Clear views", icon=viser.Icon.TRASH)
        with gui.add_folder("Reference print"):
            self.reference_pick = gui.add_dropdown(
                "Reference", REFERENCE_CHOICES, initial_value=REFERENCE_CHOICES[0],
                hint="The contact print every unwarp is compared with (NBIS score, alignment, "
                     "residual distortion)")
            self.reference_upload = gui.add_upload_button(
                "Upload reference print", icon=viser.Icon.UPLOAD, mime_type="image/*",
                hint="A contact print of the same finger (dark ridges)")
            self.reference_ppi = gui.add_number("Reference ppi", initial_value=500.0, min=100.0,
                                                max=2000.0, step=1.0,
                                                hint="Resolution of the uploaded print")
        with gui.add_folder("Parameters"):
            self.controls = Controls(gui, self.options.base_config, self._on_param)
            self.nonparametric = gui.add_checkbox("Non-parametric unwarp", initial_value=True,
                                                  hint="The slowest method; untick to skip it")
        with gui.add_folder("View"):
            self.colour = gui.add_dropdown("Mesh colour", COLOUR_MODES, initial_value="photo")
            self.show_truth = gui.add_checkbox("Show true surface", initial_value=False)
            self.show_fused = gui.add_checkbox(
                "Show fused 3-view mesh", initial_value=False,
                hint="Beside the single-view mesh: the finger fused from all the capture's views, "
                     "coloured by the view each part came from (real ds1 samples)")
            self.minutiae = gui.add_checkbox("Minutiae overlay", initial_value=False)
        with gui.add_folder("Downloads", expand_by_default=False):
            self.dl = {name: gui.add_button(label, icon=viser.Icon.DOWNLOAD)
                       for name, label in downloads.DOWNLOADS.items()}
        with gui.add_folder("Stage timings", expand_by_default=False):
            self.timings = gui.add_html(panels.note("No run yet."))

        panel = gui.add_panel()
        named = tuple(m for m in DISPLAY_ORDER if m not in ROTATE)
        with panel.add_tab("Prints", viser.Icon.FINGERPRINT):
            self.prints = gui.add_html(panels.unwarps_html(None, named, False))
            self.prints_scores = gui.add_html("")
            self.compare_table = gui.add_html("")
        with panel.add_tab("Rotate", viser.Icon.ROTATE):
            self.rotate_prints = gui.add_html(panels.unwarps_html(None, ROTATE, False, columns=2))
            self.rotate_scores = gui.add_html("")
        with panel.add_tab("Fused", viser.Icon.STACK_2):
            self.fused_panel = gui.add_html(fused.fused_html(None))
        with panel.add_tab("Compare", viser.Icon.ARROWS_DIFF):
            self.compare_method = gui.add_dropdown("Print", DISPLAY_ORDER, initial_value="ellipsoidal")
            self.compare_view = gui.add_dropdown("Show", compare_panels.VIEWS, initial_value="blend")
            self.blend = gui.add_slider("Blend", min=0.0, max=1.0, step=0.05, initial_value=0.5,
                                        hint="0: the reference only, 1: the aligned print only")
            self.compare = gui.add_html(panels.note("Pick or upload a reference print."))
        with panel.add_tab("Heatmaps", viser.Icon.FLAME):
            self.heatmaps = gui.add_html(heatmap_panels.heatmaps_html(None))
        with panel.add_tab("Maps", viser.Icon.PHOTO):
            self.maps = gui.add_html(panels.note("Maps appear here."))
        with panel.add_tab("Errors", viser.Icon.CHART_BAR):
            self.errors = gui.add_html(panels.note("Error maps need ground truth."))
        panel.dock_right()
        panel.set_width(RIGHT_PANEL_PX)
        self.panel = panel

        self.load_button.on_click(lambda _e: self._on_load_clicked())
        self.upload.on_upload(lambda e: self.on_upload(e.target.value.name, e.target.value.content))
        self.reference_upload.on_upload(
            lambda e: self.on_reference_upload(e.target.value.name, e.target.value.content))
        for view, button in self.view_uploads.items():
            button.on_upload(lambda e, v=view: self.on_view_upload(v, e.target.value.name,
                                                                   e.target.value.content))
        self.capture_clear.on_click(lambda _e: self.clear_capture())
        self.reference_pick.on_update(lambda _e: self._on_param("reference"))
        self.reference_ppi.on_update(lambda _e: self._on_reference_ppi())
        self.colour.on_update(lambda _e: self._redraw_scene())
        self.show_truth.on_update(lambda _e: self._redraw_scene())
        self.show_fused.on_update(lambda _e: self._redraw_scene())
        self.minutiae.on_update(lambda _e: self._redraw_prints())
        for handle in (self.compare_method, self.compare_view, self.blend):
            handle.on_update(lambda _e: self._redraw_compare())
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

    def load_sample(self, sample: Sample, keep_scale: bool = False) -> None:
        """Load a gallery sample in the background and run the pipeline on it (a real ds1 photo
        with the ds1 rig profile, its view read from the file name, unless ``keep_scale``)."""
        gen = self.session.next_generation()
        if sample.label in self.sample_pick.options and self.sample_pick.value != sample.label:
            self.sample_pick.value = sample.label  # no callback: loading is the button's job
        choice = None if keep_scale else scale_mod.for_file(sample.image, sample.kind)
        if choice is not None:
            self.controls.show_scale(choice)
        self.set_status(f"Loading {sample.label}…")
        self.pool.submit(self._guard, self._load_and_run, gen, sample, time.perf_counter())

    def _cache_key(self, sample: Sample):
        pick, ref = self.reference_pick.value, self.uploaded_reference
        uploaded = (ref.label, ref.ppi, id(ref)) if pick == "uploaded print" and ref else None
        return ResultCache.key(sample, self.controls.config(), self._methods(),
                               (self.controls.scale(), pick, uploaded))

    def _load_and_run(self, gen: int, sample: Sample, requested: float) -> None:
        if sample.reference is not None or self.uploaded_reference is None:
            self._set_reference_pick("sample's print")  # a gallery sample brings its own print
        hit = self.cache.get(self._cache_key(sample))
        if hit is not None:  # another tab already ran this sample with these parameters
            self._emit(gen, hit, "cached")
            return
        self._run(gen, load_source(sample), requested)

    def on_upload(self, name: str, content: bytes) -> None:
        """Validate an uploaded file; on success reconstruct it, otherwise say why in the page."""
        image = self._decode_upload(name, content)
        if image is None:
            return
        sample = Sample(Path(name).name, Path(name), kind="upload")
        gen = self.session.next_generation()
        self.set_status(f"Uploaded {sample.label} ({image.shape[1]}x{image.shape[0]} px)…")
        if self.reference_pick.value == "sample's print":  # an upload brings no print of its own
            self._set_reference_pick("uploaded print" if self.uploaded_reference else "none")
        self.pool.submit(self._guard, lambda g: self._run(g, load_source(sample, image)), gen)

    _capture_source: Source | None = None    # the source made from the capture's front

    def on_view_upload(self, view: str, name: str, content: bytes) -> None:
        """Keep one view of a three-view capture. The front is reconstructed at once (at the
        rig's scale for it); when the last view arrives the run also fuses them all."""
        image = self._decode_upload(name, content)
        if image is None:
            return
        cap = self.capture
        cap.put(view, Path(name).name, image)
        self.capture_status.content = cap.status_html()
        if cap.front not in cap.images:
            self.set_status(f"{view}: {Path(name).name} kept; upload the {cap.front} view to start.")
            return
        source = self._capture_source
        new_front = view == cap.front or source is None or self.session.source is not source
        if not new_front and cap.missing():
            self.set_status(f"{view}: {Path(name).name} kept; still needed for the fused print: "
                            f"{', '.join(cap.missing())}.")
            return
        if new_front:
            sample = Sample(cap.label(), Path(cap.files[cap.front]), kind="upload")
            source = load_source(sample, cap.images[cap.front])
            self.controls.show_scale(ScaleChoice("rig", cap.rig, cap.front))
            if self.reference_pick.value == "sample's print":
                self._set_reference_pick("uploaded print" if self.uploaded_reference else "none")
        source.views, source.rig = cap.views(), cap.rig   # a new views tuple: fused again
        self._capture_source = source
        gen = self.session.next_generation()
        self.set_status(f"Capture {cap.label()}: "
                        + ("fusing every view…" if source.views else "reconstructing the front…"))
        self.pool.submit(self._guard, self._run, gen, source, time.perf_counter())

    def clear_capture(self) -> None:
        """Forget the uploaded views (the page keeps showing the last run)."""
        self.capture.clear()
        self._capture_source = None
        self.capture_status.content = self.capture.status_html()

    def on_reference_upload(self, name: str, content: bytes) -> None:
        """Take an uploaded contact print as the reference and compare every unwarp with it."""
        image = self._decode_upload(name, content)
        if image is None:
            return
        self.uploaded_reference = ReferencePrint(Path(name).name, image,
                                                 float(self.reference_ppi.value), "upload")
        self._set_reference_pick("uploaded print")
        self._on_param("reference")

    def _on_reference_ppi(self) -> None:
        ref = self.uploaded_reference
        if ref is not None:
            self.uploaded_reference = ReferencePrint(ref.label, ref.image,
                                                     float(self.reference_ppi.value), ref.origin)
            if self.reference_pick.value == "uploaded print":
                self._on_param("reference")

    def _set_reference_pick(self, value: str) -> None:
        """Show ``value`` in the reference dropdown without starting a run."""
        self._quiet = True
        try:
            self.reference_pick.value = value
        finally:
            self._quiet = False

    def _decode_upload(self, name: str, content: bytes) -> np.ndarray | None:
        limit = self.options.max_upload_bytes
        if len(content) > limit:
            self.set_status(f"Upload refused: {name} is {len(content) / 2**20:.1f} MB, above the "
                            f"{limit / 2**20:.0f} MB limit. Nothing was changed.", error=True)
            return None
        try:
            return decode_image(content, name=name, max_megapixels=self.options.max_megapixels)
        except Finger3DError as err:
            self.set_status(f"Upload refused: {err}. Nothing was changed.", error=True)
            return None

    def reference(self, source: Source | None) -> ReferencePrint | None:
        """The reference print the controls pick for ``source``."""
        pick = self.reference_pick.value
        if pick == "uploaded print":
            return self.uploaded_reference
        if pick == "sample's print" and source is not None:
            return source.reference
        return None

    # ------------------------------------------------------------------------------- running
    _quiet = False

    def _on_param(self, _name: str) -> None:
        """A control changed: start a new run at once (the older one stops at its next stage)."""
        if self.session.source is None or self._quiet:
            return
        gen = self.session.next_generation()
        self.set_status("Updating…")
        self.pool.submit(self._guard, self._run, gen, self.session.source, time.perf_counter())

    def _methods(self) -> tuple[str, ...]:
        return tuple(m for m in COMPUTE_ORDER if m != "nonparametric" or self.nonparametric.value)

    def _run(self, gen: int, source: Source, requested: float | None = None) -> None:
        """Run the pipeline for ``source`` with the current controls (on a worker thread).

        Only the reconstruction of one tab is serialised: a run that waited for it is dropped if
        an even newer run was requested meanwhile, so a burst of changes costs at most two.
        """
        requested = time.perf_counter() if requested is None else requested
        with self._recon_lock:
            if not self.session.is_current(gen):
                return
            previous = self.session.result
            previous = previous if previous is not None and previous.source is source else None
            scale, key = self.controls.scale(), self._cache_key(source.sample)
            reference = self.reference(source)
            if reference is not None and self.compare_pool is not None:
                self.compare_pool.submit(reference.prepared)  # its minutiae during the reconstruction
            result = reconstruct_stage(source, self.controls.config(), previous,
                                       lambda r, stage: self._emit(gen, r, stage),
                                       cancelled=lambda: not self.session.is_current(gen),
                                       scale=scale, reference=reference, run=gen,
                                       started=requested)
        if result is None:
            return
        result = finish_stages(result, self._methods(), lambda r, stage: self._emit(gen, r, stage),
                               cancelled=lambda: not self.session.is_current(gen),
                               compare_pool=self.compare_pool,
                               compare_methods=self.options.compare_methods)
        if result is not None:
            self.cache.put(key, result)

    def _emit(self, gen: int, result: Result, stage: str) -> None:
        """Push one finished stage of run ``gen`` to the page (dropped if the run is stale)."""
        with self._draw_lock:
            if not self.session.is_current(gen):
                return
            result.marks[stage] = time.perf_counter() - result.started
            if stage in ("maps", "cached"):
                self._show(result, stage)
                return
            method = stage.split(":", 1)[1] if ":" in stage else None
            if stage.startswith(("busy:", "print:")):
                self._redraw_prints(only=method)
                if stage.startswith("print:"):
                    self.controls.show_estimated_roll(adapter.roll_of(result.rec))
                    self.errors.content = panels.errors_html(result, 2)
                    self.progress.value = 100.0 * result.progress(self._methods())
                    if method in ROTATE:
                        self.controls.show_estimated_roll(adapter.roll_of(result.rec))
            elif stage == "heatmaps":
                self.heatmaps.content = heatmap_panels.heatmaps_html(result)
            elif stage == "fused":
                self._update(self.fused_panel, fused.fused_html(result))
            elif stage == "figures":
                self._redraw_scores()
            elif stage.startswith("compare:"):
                self._redraw_scores()
                if method == self.compare_method.value:
                    self._redraw_compare()
            self.timings.content = panels.timings_html(result)
            if stage == "done" or self._scene_due(result):
                self._redraw_scene()
            label = result.source.sample.label
            if stage == "done":
                self._redraw_scores()
                self._redraw_compare()
                self.progress.animated = False
                self.progress.value = 100.0
                self.set_status(f"{label}: done in {result.wall_seconds:.1f} s ({len(result.unwarps)} "
                                f"unwarps{', compared with the reference' if result.reference else ''}).")
            else:
                self.set_status(f"{label}: {stage.replace(':', ' ')} ({result.marks[stage]:.1f} s)…")

    def _show(self, result: Result, stage: str) -> None:
        """Make ``result`` the page's run: every panel is redrawn from it (no mix of two runs)."""
        self.session.source, self.session.result = result.source, result
        self.controls.show_estimated_yaw(adapter.yaw_of(result.rec))
        self.maps.content = panels.maps_html(result, 2)
        self._redraw_prints()
        self._redraw_scores()
        self._redraw_compare()
        self.heatmaps.content = heatmap_panels.heatmaps_html(result)
        self._update(self.fused_panel, fused.fused_html(result))
        self.errors.content = panels.errors_html(result, 2)
        self.timings.content = panels.timings_html(result)
        if stage == "cached":
            self._redraw_scene()
            self.controls.show_estimated_roll(adapter.roll_of(result.rec))
            self.progress.animated = False
            self.progress.value = 100.0
            self.set_status(f"{result.source.sample.label}: done in {result.wall_seconds:.1f} s "
                            f"({len(result.unwarps)} unwarps, shared result).")
        else:
            self.progress.animated = True
            self.progress.value = 100.0 * result.progress(self._methods())
            self.set_status(f"{result.source.sample.label}: maps ready "
                            f"({result.marks[stage]:.2f} s), the mesh and prints follow…")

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
    _scene_shown: tuple = ()            # what the 3D view shows now (see _redraw_scene)

    def _scene_due(self, result: Result) -> bool:
        """The mesh goes to the page once the cheap prints are there, not with the maps: in a
        browser without a GPU the frame after a mesh changes takes ~1 s, and the panels that
        arrive with it wait for that frame (docs/app.md)."""
        cheap = [m for m in PRINT_STAGES[0] if m in self._methods()]
        return all(m in result.unwarps for m in cheap)

    def _redraw_scene(self) -> None:
        """Show the run's mesh (and the fused one when ticked), unless the 3D view already shows
        exactly that: a change of the unwarp parameters alone leaves the mesh as it is."""
        result = self.session.result
        if result is None:
            return
        fusion = result.fused.fusion if result.fused is not None else None
        with_fused = self.show_fused.value and fusion is not None and fusion.mv is not None
        # the objects themselves (not their ids, which a new array may reuse), compared by identity
        shown = (result.rec.depth, result.source, self.colour.value, self.show_truth.value,
                 fusion if with_fused else None)
        if len(self._scene_shown) == len(shown) and all(a is b or (isinstance(a, (str, bool)) and a == b)
                                                        for a, b in zip(shown, self._scene_shown)):
            return
        try:
            mesh = fusion.mv.mesh(colour="source", step=6) if with_fused else None
            self.scene_facts = self.scene.show(result, self.colour.value, self.show_truth.value,
                                               fused_mesh=mesh)
            self._scene_shown = shown
        except Exception as exc:  # noqa: BLE001
            log.error("scene failed: %s", traceback.format_exc())
            self.set_status(f"3D view failed: {exc}", error=True)

    @staticmethod
    def _update(handle, content: str) -> None:
        if handle.content != content:
            handle.content = content

    def _redraw_prints(self, only: str | None = None) -> None:
        """The print grids (the named four; the rotate pair) or only the one holding ``only``."""
        result = self.session.result
        methods = self._methods()
        named = tuple(m for m in DISPLAY_ORDER if m in methods and m not in ROTATE)
        if only is None or only in named:
            self._update(self.prints, panels.unwarps_html(result, named, self.minutiae.value))
        if only is None or only in ROTATE:
            self._update(self.rotate_prints, panels.unwarps_html(result, ROTATE, self.minutiae.value,
                                                                 columns=2))

    def _redraw_scores(self) -> None:
        result = self.session.result
        named = tuple(m for m in DISPLAY_ORDER if m in self._methods() and m not in ROTATE)
        self._update(self.prints_scores, panels.scores_html(result, named))
        self._update(self.rotate_scores, panels.scores_html(result, ROTATE))
        self._update(self.compare_table, compare_panels.summary_table(result))

    def _redraw_compare(self) -> None:
        result = self.session.result
        body = compare_panels.comparison_html(result, self.compare_method.value,
                                              self.compare_view.value, float(self.blend.value))
        self._update(self.compare, body or compare_panels.summary_table(result))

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

