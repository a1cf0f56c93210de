"""The parameter controls of one client and the :class:`PipelineConfig` they describe.

Each control edits one config field; :func:`Controls.config` builds the frozen config from the
current values, and the pipeline's ``rerun`` decides which stages the change touches. The scale
control (ridge period / rig + view / ppi) is read separately, :func:`Controls.scale`, because a
rig's scale depends on the photo's size (:mod:`app.scale`).
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import viser

from finger3d.config import PipelineConfig

from . import scale as scale_mod
from .scale import ScaleChoice

INTEGRATION_METHODS = ("least_squares", "two_path")
PERIOD_METHODS = ("xsignature", "fourier", "autocorrelation")
YAW_RANGE = (-180.0, 180.0)   # deg: the estimate can be anywhere on the circle
ROLL_RANGE = (-90.0, 90.0)    # deg
SCALE_LABELS = {"ridge period": "ridge period rule", "rig": "rig ds1", "ppi": "ppi of the photo"}


class Controls:
    """Sliders and fields for the pipeline parameters (built inside the current GUI container)."""

    def __init__(self, gui: viser.GuiApi, base: PipelineConfig, on_change: Callable[[str], None]) -> None:
        pre, integ, unw = base.preprocess, base.integration, base.unwarp
        self._base = base
        self._syncing = False
        self.auto_yaw = gui.add_checkbox("Estimate yaw", initial_value=pre.yaw_deg is None,
                                         hint="Off: use the yaw slider instead of the estimate")
        self.yaw = gui.add_slider("Yaw (deg)", min=YAW_RANGE[0], max=YAW_RANGE[1], step=1.0,
                                  initial_value=float(pre.yaw_deg or 0.0),
                                  hint="Override of the estimated finger yaw; moving it turns estimation off")
        self.auto_threshold = gui.add_checkbox("Otsu threshold", initial_value=pre.segmentation_threshold is None)
        self.threshold = gui.add_slider("Segmentation thr.", min=0.02, max=0.98, step=0.01,
                                        initial_value=float(pre.segmentation_threshold or 0.5),
                                        hint="Grey level separating finger from background")
        self.clahe_clip = gui.add_slider("CLAHE clip", min=0.5, max=10.0, step=0.1,
                                         initial_value=float(pre.clahe_clip_limit))
        self.clahe_tile = gui.add_slider("CLAHE tiles", min=2, max=32, step=1,
                                         initial_value=int(pre.clahe_tile_size))
        self.scale_mode = gui.add_dropdown(
            "Scale", tuple(SCALE_LABELS.values()), initial_value=SCALE_LABELS["ridge period"],
            hint="Physical scale of the photo: the ridge period rule (expect ~7% error), the ds1 "
                 "rig profile (its view's calibrated ppi), or the photo's ppi on the finger")
        self.rig_view = gui.add_dropdown("Rig view", scale_mod.view_names(), initial_value="front",
                                         hint="The ds1 camera the photo is from")
        self.ppi = gui.add_number("Input ppi", initial_value=500.0, min=25.0, max=20000.0, step=1.0,
                                  hint="Pixels per inch on the finger in the photo (Scale: ppi)")
        self.disk = gui.add_slider("Central disk frac.", min=0.05, max=0.6, step=0.01,
                                   initial_value=float(pre.central_disk_fraction))
        self.period_method = gui.add_dropdown("Period estimator", PERIOD_METHODS,
                                              initial_value=pre.period_method,
                                              hint="Estimator of the disk's ridge period, which sets "
                                                   "the scale (x-signature: Hong et al.)")
        self.refine = gui.add_checkbox("Whole-finger refiner", initial_value=bool(base.network.refine),
                                       hint="Correct the network's slopes with the refiner stored "
                                            "with its weights (learnt finger tilt; off for a rig "
                                            "that holds the finger flat)")
        self.integration = gui.add_dropdown("Integration", INTEGRATION_METHODS,
                                            initial_value=integ.method)
        self.auto_roll = gui.add_checkbox("Estimate roll", initial_value=unw.roll_deg is None,
                                          hint="rotate methods. Off: use the roll slider (a rig's "
                                               "known camera angle, e.g. +-45 deg)")
        self.roll = gui.add_slider("Roll (deg)", min=ROLL_RANGE[0], max=ROLL_RANGE[1], step=1.0,
                                   initial_value=float(unw.roll_deg or 0.0),
                                   hint="Roll of the finger for rotate and rotate+unwarp (+ = the camera "
                                        "sees more of its right side); moving it turns estimation off")
        self.iterations = gui.add_number("Non-param. iters", initial_value=int(unw.nonparametric_iterations),
                                         min=0, max=5000, step=10)
        self.reset = gui.add_button("Reset parameters")

        def changed(name: str) -> Callable:
            def cb(_event) -> None:
                if not self._syncing:
                    on_change(name)
            return cb

        def yaw_moved(_event) -> None:
            if self._syncing:
                return
            if self.auto_yaw.value:  # moving the slider means "use this yaw"
                self._set(self.auto_yaw, False)
            on_change("yaw")

        def roll_moved(_event) -> None:
            if self._syncing:
                return
            if self.auto_roll.value:
                self._set(self.auto_roll, False)
            on_change("roll")

        def threshold_moved(_event) -> None:
            if self._syncing:
                return
            if self.auto_threshold.value:
                self._set(self.auto_threshold, False)
            on_change("threshold")

        self.yaw.on_update(yaw_moved)
        self.threshold.on_update(threshold_moved)
        self.roll.on_update(roll_moved)
        def ppi_changed(_event) -> None:
            if self._syncing:
                return
            if self.scale_mode.value != SCALE_LABELS["ppi"]:  # typing a ppi means "use it"
                self._set(self.scale_mode, SCALE_LABELS["ppi"])
            on_change("ppi")

        def view_changed(_event) -> None:
            if self._syncing:
                return
            if self.scale_mode.value != SCALE_LABELS["rig"]:
                self._set(self.scale_mode, SCALE_LABELS["rig"])
            on_change("rig_view")

        self.ppi.on_update(ppi_changed)
        self.rig_view.on_update(view_changed)
        for name in ("auto_yaw", "auto_threshold", "clahe_clip", "clahe_tile", "scale_mode", "disk",
                     "period_method", "refine", "integration", "auto_roll", "iterations"):
            getattr(self, name).on_update(changed(name))

        @self.reset.on_click
        def _(_event) -> None:
            self.load(self._base)
            on_change("reset")

    def _set(self, handle, value) -> None:
        """Set a control without firing the change callbacks."""
        self._syncing = True
        try:
            handle.value = value
        finally:
            self._syncing = False

    def load(self, config: PipelineConfig) -> None:
        """Show ``config`` in the controls (no re-run)."""
        pre = config.preprocess
        self._set(self.auto_yaw, pre.yaw_deg is None)
        self._set(self.yaw, float(pre.yaw_deg or 0.0))
        self._set(self.auto_threshold, pre.segmentation_threshold is None)
        self._set(self.threshold, float(pre.segmentation_threshold or 0.5))
        self._set(self.clahe_clip, float(pre.clahe_clip_limit))
        self._set(self.clahe_tile, int(pre.clahe_tile_size))
        self._set(self.disk, float(pre.central_disk_fraction))
        self._set(self.period_method, pre.period_method)
        self._set(self.refine, bool(config.network.refine))
        self._set(self.integration, config.integration.method)
        self._set(self.auto_roll, config.unwarp.roll_deg is None)
        self._set(self.roll, float(config.unwarp.roll_deg or 0.0))
        self._set(self.iterations, int(config.unwarp.nonparametric_iterations))

    def show_estimated_yaw(self, yaw: float | None) -> None:
        """Put the estimated yaw on the slider while estimation is on (no re-run)."""
        if yaw is not None and self.auto_yaw.value:
            wrapped = (float(yaw) + 180.0) % 360.0 - 180.0
            self._set(self.yaw, float(max(YAW_RANGE[0], min(YAW_RANGE[1], round(wrapped)))))

    def show_estimated_roll(self, roll: float | None) -> None:
        """Put the estimated roll on the slider while estimation is on (no re-run)."""
        if roll is not None and self.auto_roll.value:
            self._set(self.roll, float(max(ROLL_RANGE[0], min(ROLL_RANGE[1], round(roll)))))

    def scale(self) -> ScaleChoice:
        """The scale the scale control describes."""
        mode = next(m for m, label in SCALE_LABELS.items() if label == self.scale_mode.value)
        return ScaleChoice(mode, scale_mod.DEFAULT_RIG, str(self.rig_view.value), float(self.ppi.value))

    def show_scale(self, choice: ScaleChoice) -> None:
        """Show ``choice`` in the scale control (no re-run)."""
        self._set(self.scale_mode, SCALE_LABELS[choice.mode])
        if choice.view in self.rig_view.options:
            self._set(self.rig_view, choice.view)
        self._set(self.ppi, float(choice.ppi))

    def config(self) -> PipelineConfig:
        """The config the controls describe."""
        b = self._base
        pre = dataclasses.replace(
            b.preprocess,
            yaw_deg=None if self.auto_yaw.value else float(self.yaw.value),
            segmentation_threshold=None if self.auto_threshold.value else float(self.threshold.value),
            clahe_clip_limit=float(self.clahe_clip.value),
            clahe_tile_size=int(self.clahe_tile.value),
            central_disk_fraction=float(self.disk.value),
            period_method=self.period_method.value,
        )
        integ = dataclasses.replace(b.integration, method=self.integration.value)
        unw = dataclasses.replace(b.unwarp, nonparametric_iterations=int(self.iterations.value),
                                  roll_deg=None if self.auto_roll.value else float(self.roll.value))
        net = dataclasses.replace(b.network, refine=bool(self.refine.value))
        return dataclasses.replace(b, preprocess=pre, network=net, integration=integ, unwarp=unw)
