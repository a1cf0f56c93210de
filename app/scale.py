"""Where a photo's physical scale comes from: the ridge-period rule, a capture rig, or a ppi.

:class:`ScaleChoice` is what the scale control describes; :func:`apply` turns it into the
pipeline's config through :func:`finger3d.load_rig` / ``Rig.config_for`` (the rig fills in the
view's ppi, tip direction and roll), so the app sets no scale itself.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from finger3d.config import PipelineConfig

MODES = ("ridge period", "rig", "ppi")
DEFAULT_RIG = "ds1"


@dataclass(frozen=True)
class ScaleChoice:
    """``mode``: "ridge period" (the period rule), "rig" (``rig`` / ``view``) or "ppi"
    (``ppi``: px per inch on the finger in the photo)."""

    mode: str = "ridge period"
    rig: str = DEFAULT_RIG
    view: str = "front"
    ppi: float = 500.0

    def describe(self) -> str:
        """The scale source the pipeline will report for this choice."""
        if self.mode == "rig":
            return f"rig {self.rig}, view {self.view}"
        return "ppi" if self.mode == "ppi" else "ridge period"


@lru_cache(maxsize=4)
def rig(name: str = DEFAULT_RIG):
    """The rig profile ``name`` (:func:`finger3d.load_rig`, cached)."""
    from finger3d.rig import load_rig

    return load_rig(name)


def view_names(name: str = DEFAULT_RIG) -> tuple[str, ...]:
    """The views of rig ``name`` (the view dropdown's options)."""
    return rig(name).view_names


def apply(choice: ScaleChoice, config: PipelineConfig, image_shape: tuple[int, int]) -> PipelineConfig:
    """``config`` with the scale of ``choice`` for a photo of ``image_shape`` (rows, cols)."""
    if choice.mode == "rig":
        r = rig(choice.rig)
        return r.config_for(r.view(choice.view), config, image_shape)
    ppi = float(choice.ppi) if choice.mode == "ppi" else None
    return dataclasses.replace(config, preprocess=dataclasses.replace(config.preprocess, input_ppi=ppi))


def for_file(path: str | Path, kind: str) -> ScaleChoice | None:
    """The scale a gallery sample loads with: the ds1 rig (view from the file name) for real ds1
    photos, the ridge-period rule for synthetic ones, None (keep the current choice) for a
    photo of unknown origin (an upload)."""
    if kind == "synthetic":
        return ScaleChoice()
    if kind != "real":
        return None
    view = rig(DEFAULT_RIG).view(None, filename=path)
    return ScaleChoice("rig", DEFAULT_RIG, view.name)
