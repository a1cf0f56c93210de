"""The parameter controls of one client and the :class:`PipelineConfig` they describe.

Each control edits one config field; :func:`Controls.config` builds the frozen config from the
current values, and the pipeline's ``rerun`` decides which stages the change touches.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import viser

from finger3d.config import PipelineConfig

INTEGRATION_METHODS = ("least_squares", "two_path")
PERIOD_METHODS = ("xsignature", "fourier", "autocorrelation")


class Controls:
    """Sliders and fields for the pipeline parameters (built inside the current GUI container)."""

    def __init__(self, gui: viser.GuiApi, base: PipelineConfig, on_change: Callable[[str], None]) -> None:
        pre, integ, unw = base.preprocess, base.integration, base.unwarp
        self._base = base
        self._syncing = False
        self.auto_yaw = gui.add_checkbox("Estimate yaw", initial_value=pre.yaw_deg is None,
                                         hint="Off: use the yaw slider instead of the estimate")
        self.yaw = gui.add_slider("Yaw (deg)", min=-60.0, max=60.0, step=1.0,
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
        self.period = gui.add_slider("Target period (px)", min=6.0, max=16.0, step=0.5,
                                     initial_value=float(pre.target_ridge_period_px))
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
        self.roll = gui.add_slider("Roll (deg)", min=-80.0, max=80.0, step=1.0,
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
        for name in ("auto_yaw", "auto_threshold", "clahe_clip", "clahe_tile", "period", "disk",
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
        self._set(self.period, float(pre.target_ridge_period_px))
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
            self._set(self.yaw, float(max(-60.0, min(60.0, round(yaw)))))

    def show_estimated_roll(self, roll: float | None) -> None:
        """Put the estimated roll on the slider while estimation is on (no re-run)."""
        if roll is not None and self.auto_roll.value:
            self._set(self.roll, float(max(-80.0, min(80.0, round(roll)))))

    def config(self) -> PipelineConfig:
        """The config the controls describe."""
        b = self._base
        pre = dataclasses.replace(
            b.preprocess,
            yaw_deg=None if self.auto_yaw.value else float(self.yaw.value),
            segmentation_threshold=None if self.auto_threshold.value else float(self.threshold.value),
            clahe_clip_limit=float(self.clahe_clip.value),
            clahe_tile_size=int(self.clahe_tile.value),
            target_ridge_period_px=float(self.period.value),
            central_disk_fraction=float(self.disk.value),
            period_method=self.period_method.value,
        )
        integ = dataclasses.replace(b.integration, method=self.integration.value)
        unw = dataclasses.replace(b.unwarp, nonparametric_iterations=int(self.iterations.value),
                                  roll_deg=None if self.auto_roll.value else float(self.roll.value))
        net = dataclasses.replace(b.network, refine=bool(self.refine.value))
        return dataclasses.replace(b, preprocess=pre, network=net, integration=integ, unwarp=unw)
