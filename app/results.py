"""One run of the pipeline for one client, and everything the panels show about it.

``run_job`` is executed on the worker pool. It pushes each result as soon as it exists: the
maps and the mesh, the cheap unwarps, the rotate methods, the non-parametric unwarp, the
ground-truth-free heatmaps, the comparisons with the reference print, and the prints' own
figures (minutiae, period spread). Before every stage it asks ``cancelled()``: a newer change
stops the stages of an older run that have not started.
"""
from __future__ import annotations

import time
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from finger3d.config import PipelineConfig
from finger3d.evaluation.compare import found_polarity
from finger3d.units import PRINT_PIXEL_MM

from . import adapter
from .reference import ComparisonOutcome, ReferencePrint, compare
from .samples import Sample
from .scale import ScaleChoice

#: the print stages in the order they run; the non-parametric one (slowest) last
PRINT_STAGES = (("raw", "cylindrical", "ellipsoidal"), ("rotate", "rotate+unwarp"), ("nonparametric",))
#: the slow print whose panel shows a busy mark while it is computed (the others take ~0.1 s)
BUSY_MARKED = ("nonparametric",)
#: the four prints the product names (compared first)
NAMED = ("raw", "cylindrical", "ellipsoidal", "nonparametric")


@dataclass
class Source:
    """The photo a client is looking at, with what belongs to it (truth, reference print)."""

    sample: Sample
    image: np.ndarray                   # float32 grey [0, 1], input frame
    truth: Any | None = None            # finger3d.synth GroundTruth (input frame) or None
    reference: ReferencePrint | None = None  # the sample's own contact / device print
    views: tuple = ()                   # the capture's photos (paths or grey arrays), rig order
    rig: str | None = None              # the rig those views were taken with
    fusion: Any | None = None           # app.fused.Fusion of these views (app.fused.fusion_of)


@dataclass
class UnwarpCard:
    """One unwarped print and its figures."""

    method: str
    image: np.ndarray | None            # float32 [0, 1], 500 ppi
    mask: np.ndarray | None
    seconds: float = 0.0
    spread: float | None = None         # coefficient of variation of the local ridge period
    outcome: ComparisonOutcome | None = None  # compare_prints with the reference print
    minutiae: np.ndarray | None = None  # (N, 5) x, y, angle, kind, reliability
    position_error: np.ndarray | None = None  # mm per preprocessed pixel (truth only)
    error: str | None = None            # message when this method failed
    pictures: dict[bool, str] = field(default_factory=dict, repr=False)  # data URI per overlay flag

    @property
    def score(self) -> int | None:
        """NBIS bozorth3 score against the reference print (from the comparison), or None."""
        return None if self.outcome is None else self.outcome.score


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
    run: int = 0                        # the client's generation that made it (tags the panels)
    scale: ScaleChoice = ScaleChoice()
    reference: ReferencePrint | None = None   # what the comparisons were made against
    heatmaps: dict[str, np.ndarray] = field(default_factory=dict)  # finger3d.evaluation.heatmaps
    busy: set[str] = field(default_factory=set)   # methods being computed right now
    done: bool = False                  # every stage finished
    started: float = field(default_factory=time.perf_counter)  # when the change was asked for
    marks: dict[str, float] = field(default_factory=dict)  # seconds from ``started`` to each push
    fused: Any | None = None            # app.fused.FusedScores (samples with all their views)

    def progress(self, methods: tuple[str, ...]) -> float:
        """Share of the prints of ``methods`` done (0-1), the maps counting as one."""
        return (1 + sum(m in self.unwarps for m in methods)) / (1 + len(methods))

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


def unwarp_card(rec, method: str, truth_maps: dict | None) -> UnwarpCard:
    """Unwarp with ``method`` (lazy in the pipeline); the truth's position error if known."""
    t0 = time.perf_counter()
    try:
        res = rec.unwarp(method)
    except Exception as exc:  # noqa: BLE001 - one failed method must not hide the others
        return UnwarpCard(method, None, None, time.perf_counter() - t0, error=str(exc))
    seconds = float(getattr(res, "seconds", None) or time.perf_counter() - t0)
    card = UnwarpCard(method, np.asarray(res.image, np.float32), getattr(res, "mask", None), seconds)
    if truth_maps is not None and truth_maps.get("uv") is not None and getattr(res, "u", None) is not None:
        uv = np.stack([np.asarray(res.u), np.asarray(res.v)])
        err = adapter.unwarp_position_error(truth_maps["uv"], res)
        card.position_error = err if err is not None else rigid_residual_mm(uv, truth_maps["uv"])
    return card


def measure_card(card: UnwarpCard) -> None:
    """The print's period spread and NBIS minutiae (for the overlay and the downloads)."""
    if card.image is None:
        return
    if card.mask is not None and np.any(card.mask):
        card.spread = adapter.period_spread(card.image, card.mask)
    template = adapter.extract_template(card.image, card.mask)
    if template is not None:
        card.minutiae = template.as_array()


Emit = Callable[[Result, str], None]


def run_job(source: Source, config: PipelineConfig, previous: Result | None,
            methods: tuple[str, ...], emit: Emit, cancelled: Callable[[], bool], *,
            scale: ScaleChoice = ScaleChoice(), reference: ReferencePrint | None = None,
            run: int = 0, compare_pool: Executor | None = None,
            started: float | None = None) -> Result | None:
    """Run (or re-run) the pipeline, the unwarps and their figures for one client:
    :func:`reconstruct_stage` then :func:`finish_stages`. Returns None when cancelled."""
    result = reconstruct_stage(source, config, previous, emit, cancelled, scale=scale,
                               reference=reference, run=run, started=started)
    return None if result is None else finish_stages(result, methods, emit, cancelled, compare_pool)


def reconstruct_stage(source: Source, config: PipelineConfig, previous: Result | None, emit: Emit,
                      cancelled: Callable[[], bool], *, scale: ScaleChoice = ScaleChoice(),
                      reference: ReferencePrint | None = None, run: int = 0,
                      started: float | None = None) -> Result | None:
    """The maps and the mesh: the reconstruction, then ``emit(result, "maps")``.

    ``config`` is the controls' config without the scale; ``scale`` gives it
    (:func:`app.adapter.reconstruct`). ``previous``: the client's last result, re-used through
    ``Reconstruction.rerun`` when it is for the same source and scale, so that only the stages
    downstream of the change run again. ``started``: when the change was asked for
    (``time.perf_counter``), the origin of ``Result.marks``.
    """
    t0 = time.perf_counter() if started is None else started
    same = previous is not None and previous.source is source and previous.scale == scale
    rec = adapter.reconstruct(source, config, scale, previous.rec if same else None)
    truth_maps = None
    if source.truth is not None:
        try:
            truth_maps = adapter.truth_in_preprocessed(source.truth, rec)
        except Exception:  # noqa: BLE001 - without truth maps the error panels stay empty
            truth_maps = None
    result = Result(source, rec.config, rec, truth_maps, error_maps(rec, truth_maps), run=run,
                    scale=scale, reference=reference, started=t0)
    if cancelled():
        return None
    emit(result, "maps")
    return result


def finish_stages(result: Result, methods: tuple[str, ...], emit: Emit,
                  cancelled: Callable[[], bool], compare_pool: Executor | None = None,
                  compare_methods: tuple[str, ...] | None = None) -> Result | None:
    """Every stage after the maps, each emitted when done: ``"busy:<method>"`` /
    ``"print:<method>"`` (in :data:`PRINT_STAGES` order), ``"heatmaps"``, ``"compare:<method>"``
    (for ``compare_methods``, default all), ``"fused"`` (a source with all its views: the
    fusion, then again with its scores), ``"figures"`` (period spread, minutiae), ``"done"``.

    With a ``compare_pool`` (threads) the named prints of a
    group are compared with the reference as soon as the group is unwarped, while the other
    prints and the heatmaps are computed (the others are queued after the last print, so that
    the four named scores come first). Returns None when ``cancelled()`` became true."""
    rec = result.rec
    comparisons = Comparisons(result, result.reference, emit, cancelled, compare_pool, compare_methods)
    for group in PRINT_STAGES:
        for method in (m for m in group if m in methods):
            if cancelled():
                return None
            result.busy.add(method)
            if method in BUSY_MARKED:
                emit(result, f"busy:{method}")
            result.unwarps[method] = unwarp_card(rec, method, result.truth_maps)
            result.busy.discard(method)
            result.wall_seconds = time.perf_counter() - result.started
            emit(result, f"print:{method}")
        for method in sorted((m for m in group if m in NAMED), key=compare_rank):
            comparisons.start(method)
    if cancelled():
        return None
    comparisons.start_ready()
    result.heatmaps = adapter.heatmaps(rec, tuple(m for m, c in result.unwarps.items()
                                                  if c.image is not None))
    emit(result, "heatmaps")
    if not comparisons.wait():
        return None
    if result.source.views:   # the capture's views fused (once per photo), after the scores
        from . import fused as fusing
        if cancelled():
            return None
        result.fused = fusing.FusedScores(fusing.fusion_of(result.source))
        emit(result, "fused")
        if result.reference is not None:
            if cancelled():
                return None
            result.fused = fusing.score(result.fused.fusion, result.reference, comparisons.polarity)
            emit(result, "fused")
    for card in result.unwarps.values():  # after the scores: the overlay and the downloads' figures
        if cancelled():
            return None
        measure_card(card)
    emit(result, "figures")
    result.wall_seconds = time.perf_counter() - result.started
    result.done = True
    emit(result, "done")
    return result


class Comparisons:
    """The prints of ``result`` compared with ``reference`` (``methods``, default all), each on
    ``pool`` (a thread pool) when given, else on :meth:`wait`,
    emitting ``"compare:<method>"`` after each.

    Polarity: the prints of one photo share their ridge polarity, so the first comparison
    aligned by minutiae decides it (``polarity="auto"`` of ``compare_prints``) and the later
    ones take it; the unwarped prints go first (:data:`COMPARE_FIRST`), since they align with a
    contact print better than the raw one (whose auto check once flipped on a poor alignment)."""

    def __init__(self, result: Result, reference: ReferencePrint | None, emit: Emit,
                 cancelled: Callable[[], bool], pool: Executor | None = None,
                 methods: tuple[str, ...] | None = None) -> None:
        self.result, self.reference, self.emit, self.cancelled = result, reference, emit, cancelled
        self.pool, self.methods = pool, methods
        self.started: dict[str, Any] = {}   # method -> Future (None: to run on wait())
        self.polarity = "auto"
        result.reference = reference

    def start(self, method: str) -> None:
        """Compare ``method``'s print (if wanted, unwarped, and not started yet)."""
        card = self.result.unwarps.get(method)
        if (self.reference is None or method in self.started or card is None or card.image is None
                or (self.methods is not None and method not in self.methods)):
            return
        card.outcome = None
        self.started[method] = None if self.pool is None else self.pool.submit(self._one, method)

    def start_ready(self) -> None:
        """Start every print unwarped and not started yet: :data:`COMPARE_FIRST` first."""
        for method in sorted(self.result.unwarps, key=compare_rank):
            self.start(method)

    def wait(self) -> bool:
        """Wait for every comparison started (running those without a pool); False if cancelled."""
        self.start_ready()
        for method, future in self.started.items():
            if future is None:
                self._one(method)
            else:
                future.result()
        return not self.cancelled()

    def _one(self, method: str) -> None:
        if self.cancelled():
            return
        card = self.result.unwarps[method]
        outcome = compare(card.image, card.mask, self.reference, self.polarity)
        if self.polarity == "auto" and outcome.comparison is not None:
            self.polarity = found_polarity(outcome.comparison) or "auto"
        if self.result.reference is self.reference:  # a newer reference supersedes this one
            card.outcome = outcome
            self.emit(self.result, f"compare:{method}")


#: compared first, in this order (their polarity decides the others'); then the other named
#: prints, then the rest
COMPARE_FIRST = ("cylindrical", "ellipsoidal")


def compare_rank(method: str) -> tuple[int, int, str]:
    """Sort key of the comparison order: :data:`COMPARE_FIRST`, the other named, the rest."""
    first = COMPARE_FIRST.index(method) if method in COMPARE_FIRST else len(COMPARE_FIRST)
    return (first, method not in NAMED, method)
