"""The app's only door into the pipeline and the evaluation code.

The app calls ``finger3d.reconstruct`` / ``Reconstruction.rerun`` and reads the result; it
computes no pipeline step itself. Optional parts (ground truth, NBIS matching, ridge-period
spread) are looked up here so a missing module degrades one panel, not the app.
"""
from __future__ import annotations

import importlib
import logging
from typing import Any, Callable

import numpy as np

from finger3d.config import PipelineConfig

log = logging.getLogger(__name__)

UNWARP_METHODS = ("raw", "cylindrical", "ellipsoidal", "nonparametric", "rotate", "rotate+unwarp")
_STAGE_MODULES = ("finger3d.pipeline", "finger3d.preprocess", "finger3d.network.infer",
                  "finger3d.surface.integrate", "finger3d.surface.mesh", "finger3d.unwarp")


def _optional(module: str) -> Any | None:
    """Import ``module`` or return None when it is not (yet) part of the package."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        log.info("optional module %s unavailable: %s", module, exc)
        return None


def pipeline_available() -> bool:
    """True when ``finger3d.reconstruct``, every stage module it calls and the weights exist."""
    if not all(_optional(m) is not None for m in _STAGE_MODULES):
        return False
    from finger3d.pipeline import weights_path

    return weights_path(PipelineConfig().network).is_file()


def reconstruct(image: np.ndarray, config: PipelineConfig):
    """``finger3d.reconstruct(image, config)`` (the stand-in only while the pipeline is missing)."""
    if pipeline_available():
        from finger3d.pipeline import reconstruct as run
    else:
        from .standin import standin_reconstruct as run
    return run(image, config)


def rerun(previous, config: PipelineConfig):
    """``previous.rerun(config)``: re-runs only the stages downstream of the first change."""
    return previous.rerun(config)


def yaw_of(rec) -> float | None:
    """Yaw (deg, CCW) the preprocessing applied, estimated or overridden."""
    value = getattr(getattr(rec, "prep", None), "yaw_deg", None)
    return None if value is None else float(value)


def disk_of(rec) -> tuple[tuple[float, float], float] | None:
    """((x, y), radius) of the central period disk in the preprocessed frame, if recorded."""
    prep = getattr(rec, "prep", None)
    centre, radius = getattr(prep, "disk_centre_xy", None), getattr(prep, "disk_radius_px", None)
    if centre is None or radius is None:
        return None
    return (float(centre[0]), float(centre[1])), float(radius)


def input_mask_of(rec) -> np.ndarray | None:
    """Finger mask in the input frame, if the preprocessing kept it."""
    mask = getattr(getattr(rec, "prep", None), "input_mask", None)
    return None if mask is None else np.asarray(mask, bool)


# ------------------------------------------------------------------------------- ground truth
def load_truth(path) -> Any | None:
    """``finger3d.synth.load_truth(path)`` or None if the synth module is missing."""
    synth = _optional("finger3d.synth")
    return None if synth is None or path is None else synth.load_truth(path)


def truth_in_preprocessed(truth, rec) -> dict[str, np.ndarray] | None:
    """Truth maps in the preprocessed frame (``finger3d.groundtruth.truth_to_preprocessed``)."""
    gt = _optional("finger3d.groundtruth")
    if gt is None or truth is None or not hasattr(rec, "prep"):
        return None
    return gt.truth_to_preprocessed(truth, rec.prep)


def truth_mesh(depth: np.ndarray, mask: np.ndarray, texture: np.ndarray | None = None):
    """A mesh of the true depth map (``finger3d.surface.mesh.depth_to_mesh``), or None."""
    mesh_mod = _optional("finger3d.surface.mesh")
    if mesh_mod is None:
        return None
    return mesh_mod.depth_to_mesh(depth, mask, texture=texture)


# ------------------------------------------------------------------------------- evaluation
def period_spread(image: np.ndarray, mask: np.ndarray) -> float | None:
    """Coefficient of variation of the local ridge period (``finger3d.ridges.period_spread``)."""
    ridges = _optional("finger3d.ridges")
    if ridges is None:
        return None
    try:
        return float(ridges.period_spread(image, mask))
    except Exception as exc:  # noqa: BLE001 - a metric must not break the panel
        log.warning("period spread failed: %s", exc)
        return None


def matcher() -> Any | None:
    """The NBIS wrapper module ``finger3d.evaluation.matching`` or None."""
    return _optional("finger3d.evaluation.matching")


def extract_template(image: np.ndarray, mask: np.ndarray | None = None, ppi: float = 500.0):
    """NBIS minutiae template of a print, or None when matching is unavailable or fails."""
    m = matcher()
    if m is None:
        return None
    try:
        return m.extract(image, ppi=ppi, mask=mask)
    except Exception as exc:  # noqa: BLE001 - NBIS fails on some images; show "n/a"
        log.warning("minutiae extraction failed: %s", exc)
        return None


def match_score(a, b) -> int | None:
    """bozorth3 score between two templates, or None."""
    m = matcher()
    if m is None or a is None or b is None:
        return None
    try:
        return int(m.compare(a, b))
    except Exception as exc:  # noqa: BLE001
        log.warning("matching failed: %s", exc)
        return None


def unwarp_position_error(truth_uv: np.ndarray, result) -> np.ndarray | None:
    """Per-pixel unwarp position error (mm) from the evaluation module, if it offers one."""
    rec_eval = _optional("finger3d.evaluation.reconstruction")
    fn: Callable | None = getattr(rec_eval, "unwarp_position_error", None) if rec_eval else None
    if fn is None or truth_uv is None:
        return None
    try:
        return np.asarray(fn(truth_uv, result), np.float32)
    except Exception as exc:  # noqa: BLE001
        log.warning("unwarp position error failed: %s", exc)
        return None
