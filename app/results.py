"""One run of the pipeline for one client, and everything the panels show about it.

``run_job`` is executed on the worker pool: it calls the pipeline through :mod:`app.adapter`,
then the unwarps one by one (fast ones first), reporting progress after each step, and stops
early when the job has been superseded by a newer one.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from finger3d.config import PipelineConfig
from finger3d.units import PRINT_PIXEL_MM

from . import adapter
from .samples import Sample


@dataclass
class Source:
    """The photo a client is looking at, with what belongs to it (truth, reference print)."""

    sample: Sample
    image: np.ndarray                   # float32 grey [0, 1], input frame
    truth: Any | None = None            # finger3d.synth GroundTruth (input frame) or None
    reference: Any | None = None        # NBIS template of the reference print, or None
    reference_image: np.ndarray | None = None


@dataclass
class UnwarpCard:
    """One unwarped print and its figures."""

    method: str
    image: np.ndarray | None            # float32 [0, 1], 500 ppi
    mask: np.ndarray | None
    seconds: float = 0.0
    spread: float | None = None         # coefficient of variation of the local ridge period
    score: int | None = None            # bozorth3 vs the reference print
    minutiae: np.ndarray | None = None  # (N, 5) x, y, angle, kind, reliability
    position_error: np.ndarray | None = None  # mm per preprocessed pixel (truth only)
    error: str | None = None            # message when this method failed
    pictures: dict[bool, str] = field(default_factory=dict, repr=False)  # data URI per overlay flag


@dataclass
class ErrorMap:
    """A per-pixel error map (preprocessed frame) with its RMSE."""

    values: np.ndarray
    rmse: float
    unit: str


@dataclass
class Result:
    """A finished (or progressing) reconstruction for one source and one config."""

    source: Source
    config: PipelineConfig
    rec: Any
    truth_maps: dict[str, np.ndarray] | None = None
    errors: dict[str, ErrorMap] = field(default_factory=dict)
    unwarps: dict[str, UnwarpCard] = field(default_factory=dict)
    wall_seconds: float = 0.0
    html: dict[str, str] = field(default_factory=dict, repr=False)  # rendered panels, by name

    @property
    def timings(self) -> dict[str, float]:
        """Seconds per stage as recorded by the pipeline."""
        return dict(getattr(self.rec, "timings", {}) or {})


def rmse(values: np.ndarray) -> float:
    """Root mean square of the finite values (NaN when there are none)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v * v))) if v.size else float("nan")


def error_maps(rec, truth_maps: dict[str, np.ndarray] | None) -> dict[str, ErrorMap]:
    """Per-pixel errors against the truth (preprocessed frame), with the evaluation's RMSE.

    Depth error: reconstructed minus true depth, the truth re-zeroed at the integration start
    point (mm). Gradient error: |g - g_true| (mm/px). Orientation error: smallest angle (deg).
    The RMSE written on each map is ``finger3d.evaluation.reconstruction.capture_errors``
    (paper eq. 7, without the border margin) when that module is present, else over all pixels.
    """
    out: dict[str, ErrorMap] = {}
    if not truth_maps or "depth" not in truth_maps:
        return out
    valid = np.asarray(truth_maps.get("valid", np.isfinite(truth_maps["depth"])), bool)
    figures = adapter.capture_errors(truth_maps, rec)
    sx, sy = _nearest_in(valid, getattr(rec, "start_xy", (0.0, 0.0)))
    d_true = np.asarray(truth_maps["depth"], np.float32) - np.float32(truth_maps["depth"][sy, sx])
    d = np.where(valid, np.asarray(rec.depth, np.float32) - d_true, np.nan)
    out["depth error"] = ErrorMap(d, _pick(figures, "dep", d), "mm")
    g = np.asarray(rec.gradient, np.float32) - np.asarray(truth_maps["gradient"], np.float32)
    mag = np.where(valid, np.hypot(g[0], g[1]), np.nan)
    out["gradient error"] = ErrorMap(mag, _pick(figures, "grad", mag), "mm/px")
    if rec.orientation is not None and "orientation" in truth_maps:
        o = np.abs(np.asarray(rec.orientation) - truth_maps["orientation"]) % 180.0
        o = np.where(valid, np.minimum(o, 180.0 - o), np.nan).astype(np.float32)
        out["orientation error"] = ErrorMap(o, _pick(figures, "ori", o, mean=True), "deg")
    return out


def _pick(figures, name: str, values: np.ndarray, mean: bool = False) -> float:
    value = getattr(figures, name, None) if figures is not None else None
    if value is not None and np.isfinite(value):
        return float(value)
    return float(np.nanmean(values)) if mean else rmse(values)


def _nearest_in(mask: np.ndarray, xy) -> tuple[int, int]:
    """The mask pixel nearest to (x, y)."""
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return 0, 0
    i = int(np.argmin((xs - xy[0]) ** 2 + (ys - xy[1]) ** 2))
    return int(xs[i]), int(ys[i])


def rigid_residual_mm(uv: np.ndarray, truth_uv: np.ndarray) -> np.ndarray:
    """|(u, v) - R (u', v') - t| in mm after the best rigid fit of the true print coordinates.

    Both are (2, H, W) print-pixel coordinates (500 ppi); unwarping is defined only up to a
    rotation and a translation, so those are removed (least-squares Procrustes) before the
    per-pixel distance is taken. NaN where either is undefined.
    """
    a, b = np.asarray(uv, np.float64), np.asarray(truth_uv, np.float64)
    ok = np.all(np.isfinite(a), 0) & np.all(np.isfinite(b), 0)
    out = np.full(ok.shape, np.nan, np.float32)
    if ok.sum() < 3:
        return out
    p, q = a[:, ok].T, b[:, ok].T
    pc, qc = p - p.mean(0), q - q.mean(0)
    u, _s, vt = np.linalg.svd(qc.T @ pc)
    rot = (u @ vt).T
    if np.linalg.det(rot) < 0:
        vt[-1] *= -1
        rot = (u @ vt).T
    res = pc - qc @ rot.T
    out[ok] = (np.hypot(res[:, 0], res[:, 1]) * PRINT_PIXEL_MM).astype(np.float32)
    return out


def reference_template(image: np.ndarray | None) -> Any | None:
    """NBIS template of a reference print (assumed 500 ppi), or None."""
    return None if image is None else adapter.extract_template(image)


def unwarp_card(rec, method: str, source: Source, truth_maps: dict | None) -> UnwarpCard:
    """Unwarp with ``method`` (lazy in the pipeline) and measure the print."""
    t0 = time.perf_counter()
    try:
        res = rec.unwarp(method)
    except Exception as exc:  # noqa: BLE001 - one failed method must not hide the others
        return UnwarpCard(method, None, None, time.perf_counter() - t0, error=str(exc))
    seconds = float(getattr(res, "seconds", None) or time.perf_counter() - t0)
    img = np.asarray(res.image, np.float32)
    mask = getattr(res, "mask", None)
    card = UnwarpCard(method, img, mask, seconds)
    if mask is not None and np.any(mask):
        card.spread = adapter.period_spread(img, mask)
    template = adapter.extract_template(img, mask)
    if template is not None:
        card.minutiae = template.as_array()
        card.score = adapter.match_score(template, source.reference)
    if truth_maps is not None and truth_maps.get("uv") is not None and getattr(res, "u", None) is not None:
        uv = np.stack([np.asarray(res.u), np.asarray(res.v)])
        err = adapter.unwarp_position_error(truth_maps["uv"], res)
        card.position_error = err if err is not None else rigid_residual_mm(uv, truth_maps["uv"])
    return card


def run_job(source: Source, config: PipelineConfig, previous: Result | None,
            methods: tuple[str, ...], progress: Callable[[Result, str, float], None],
            cancelled: Callable[[], bool]) -> Result | None:
    """Run (or re-run) the pipeline and the unwarps for one client.

    ``previous``: the client's last result for the *same* source, re-used through
    ``Reconstruction.rerun`` so that only stages downstream of the change run again.
    ``progress(result, step, fraction)`` is called after the reconstruction and after each
    unwarp. Returns None when ``cancelled()`` became true (a newer job superseded this one).
    """
    t0 = time.perf_counter()
    if previous is not None and previous.source is source:
        rec = adapter.rerun(previous.rec, config)
    else:
        rec = adapter.reconstruct(source.image, config, source.sample.label)
    truth_maps = None
    if source.truth is not None:
        try:
            truth_maps = adapter.truth_in_preprocessed(source.truth, rec)
        except Exception:  # noqa: BLE001 - without truth maps the error panels stay empty
            truth_maps = None
    result = Result(source, config, rec, truth_maps, error_maps(rec, truth_maps))
    if cancelled():
        return None
    progress(result, "reconstruction", 1.0 / (len(methods) + 1))
    for i, method in enumerate(methods):
        if cancelled():
            return None
        result.unwarps[method] = unwarp_card(rec, method, source, truth_maps)
        result.wall_seconds = time.perf_counter() - t0
        progress(result, f"unwarp {method}", (i + 2) / (len(methods) + 1))
    result.wall_seconds = time.perf_counter() - t0
    return result
