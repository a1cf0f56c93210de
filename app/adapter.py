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


def _optional(module: str) -> Any | None:
    """Import ``module`` or return None when it is not (yet) part of the package."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        log.info("optional module %s unavailable: %s", module, exc)
        return None


def pipeline_note() -> str | None:
    """A warning line for the page when the shipped network weights are missing (else None)."""
    from finger3d.pipeline import weights_path

    path = weights_path(PipelineConfig().network)
    return None if path.is_file() else f"network weights missing ({path}): runs will fail"


def reconstruct(source, config: PipelineConfig, scale, previous=None):
    """The reconstruction of ``source.image`` with ``config`` at the scale ``scale``
    (:class:`app.scale.ScaleChoice`).

    A rig goes through ``finger3d.reconstruct(image, config, rig=..., view=...)`` (so the result
    says "rig ds1, view front" as its scale source); ``previous`` (a Reconstruction of the same
    photo at the same scale) is re-used through ``previous.rerun(config)``, which re-runs only
    the stages downstream of the first change.
    """
    from finger3d.pipeline import reconstruct as run

    from . import scale as scale_mod

    if previous is not None:
        return previous.rerun(scale_mod.apply(scale, config, source.image.shape[:2]))
    if scale.mode == "rig":
        rec = run(source.image, config, rig=scale_mod.rig(scale.rig), view=scale.view)
    else:
        rec = run(source.image, scale_mod.apply(scale, config, source.image.shape[:2]))
    rec.source = source.sample.label
    return rec


def heatmaps(rec, methods: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The ground-truth-free heatmaps of ``rec`` (``finger3d.evaluation.heatmaps``), the
    per-print ones for ``methods``; {} when that module is missing."""
    hm = _optional("finger3d.evaluation.heatmaps")
    if hm is None:
        return {}
    try:
        return hm.reconstruction_heatmaps(rec, methods)
    except Exception as exc:  # noqa: BLE001 - a diagnostic map must not break the run
        log.warning("heatmaps failed: %s", exc)
        return {}


def heatmap_registry() -> dict:
    """``finger3d.evaluation.heatmaps.HEATMAPS`` (name -> Heatmap with its one-line meaning)."""
    hm = _optional("finger3d.evaluation.heatmaps")
    return {} if hm is None else dict(hm.HEATMAPS)


def scale_of(rec) -> tuple[str, float | None, float | None]:
    """(scale source, input ppi, mean ridge period mm) of a reconstruction."""
    def num(name: str) -> float | None:
        value = getattr(rec, name, None)
        return None if value is None or not np.isfinite(value) else float(value)
    return str(getattr(rec, "scale_source", "ridge period")), num("input_ppi"), num("ridge_period_mm")


def yaw_of(rec) -> float | None:
    """Yaw (deg, CCW) the preprocessing applied, estimated or overridden."""
    value = getattr(getattr(rec, "prep", None), "yaw_deg", None)
    return None if value is None else float(value)


def roll_of(rec) -> float | None:
    """Roll (deg) the rotate methods used, once one of them has run (estimated or given)."""
    done = getattr(rec, "unwarped_methods", ())
    for method in ("rotate+unwarp", "rotate"):
        if method in done:
            value = getattr(rec.unwarp(method), "roll_deg", None)
            return None if value is None else float(value)
    return None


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
    """Truth maps in the preprocessed frame (``finger3d.groundtruth.truth_to_preprocessed``),
    plus ``uv`` (master-print coordinates, 500 ppi px) resampled with ``prep.to_preprocessed``."""
    gt = _optional("finger3d.groundtruth")
    if gt is None or truth is None or not hasattr(rec, "prep"):
        return None
    maps = dict(gt.truth_to_preprocessed(truth, rec.prep))
    if "uv" not in maps and getattr(truth, "uv", None) is not None:
        maps["uv"] = rec.prep.to_preprocessed(np.asarray(truth.uv, np.float32))
    return maps


def capture_errors(truth_maps: dict[str, np.ndarray], rec):
    """Paper eq. 7 errors of ``rec`` (``finger3d.evaluation.reconstruction.capture_errors``)."""
    ev = _optional("finger3d.evaluation.reconstruction")
    if ev is None:
        return None
    try:
        return ev.capture_errors(truth_maps, rec.gradient, rec.depth, rec.start_xy,
                                 orientation=rec.orientation, period=rec.period)
    except Exception as exc:  # noqa: BLE001 - the maps are still shown, with a plain RMSE
        log.warning("capture_errors failed: %s", exc)
        return None


def display_mesh(depth: np.ndarray, mask: np.ndarray, texture: np.ndarray | None = None,
                 max_vertices: int = 10_000):
    """A mesh (mm) of a depth map for the 3D view, from ``finger3d.surface.mesh.depth_to_mesh``.

    The map is subsampled by the smallest integer step that keeps at most ``max_vertices``
    vertices; the step is passed on as a larger pixel size, so the mesh keeps its size in mm.
    Software WebGL (a browser without a GPU, as in the tests) takes ~1 s a frame at 15-30k
    vertices and ~5 ms at 10k, and a busy frame delays every panel update of the page.
    """
    from finger3d.surface import mesh as mesh_mod
    from finger3d.units import PIXEL_MM

    n = int(np.count_nonzero(np.asarray(mask, bool) & np.isfinite(depth)))
    step = max(1, int(np.ceil(np.sqrt(n / max_vertices))))
    sub = np.s_[::step, ::step]
    tex = None if texture is None else np.asarray(texture)[sub]
    return mesh_mod.depth_to_mesh(np.asarray(depth)[sub], np.asarray(mask)[sub], texture=tex,
                                  pixel_mm=PIXEL_MM * step)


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
