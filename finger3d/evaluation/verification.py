"""The paper's matching experiments (sections 4.3-4.4) and the matcher validation on FVC2002.

How an experiment runs:

1. a *print source* turns every sample of a protocol into one 500 ppi print per method
   (``raw``, ``ellipsoidal`` = "unwarp", ``rotate``, ``rotate+unwarp``, ``cylindrical``,
   ``nonparametric``). :class:`PipelineSource` calls ``finger3d.reconstruct(image).unwarp(m)``;
   :class:`OracleSource` runs the same unwarping code on the synthetic *true* shape (the
   "oracle (true shape)" rows). Contact prints are the same print for every method.
2. :func:`build_templates` extracts NBIS minutiae of every print (in parallel through Dask
   with ``workers > 0``); templates travel as ISO 19794-2 records so the serial and parallel
   paths score identically.
3. :func:`score_pairs` scores a protocol's pairs (bozorth3); a sample that failed (no finger
   found, no minutiae...) scores 0 in all its pairs, and is counted in ``Templates.errors``.
4. the experiment functions turn scores into :class:`EerTable` rows and columns.

Entry points: :func:`fvc_validation`, :func:`unsw_experiment`, :func:`cl2c_experiment`,
:func:`unwarp_comparison`, :func:`ds1_experiment`, :func:`genuine_increase`.
"""
from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from . import matching, metrics
from .protocols import (FVC_PPI, POSES, Pair, Sample, cl2c_pairs, ds1_pairs, ds1_samples, fvc_pairs,
                        fvc_samples, unsw_cl_c_pairs, unsw_cl_cl_pairs)

ASSETS_REAL = Path(__file__).resolve().parents[2] / "assets" / "real"
FVC_ROOT = ASSETS_REAL / "fvc2002_db2b"
DS1_ROOT = ASSETS_REAL / "ds1"

#: the paper's names for the methods (table columns)
LABELS = {"raw": "raw", "ellipsoidal": "unwarp", "rotate": "rotate", "rotate+unwarp": "rotate+unwarp",
          "cylindrical": "cylindrical (horizontal)", "nonparametric": "non-parametric"}
MATCHING_METHODS = ("raw", "ellipsoidal", "rotate", "rotate+unwarp")
UNWARP_METHODS = ("raw", "nonparametric", "cylindrical", "ellipsoidal")
#: roll of each pose about the finger axis, deg (UNSW-like: cameras 45 deg apart; the paper
#: uses these known angles for the rotate methods). Sign: + = right.
POSE_ROLL_DEG = {"front": 0.0, "right": 45.0, "left": -45.0}


# ============================================================================ print sources
@dataclass
class PrintOut:
    """One print of one sample: float32 image in [0, 1] at 500 ppi (white background), its mask
    (or None = all), the wall seconds its unwarp took (0 for contact prints) and the CPU seconds
    of this process during it (NaN: not measured)."""

    image: np.ndarray
    mask: np.ndarray | None
    seconds: float
    cpu_seconds: float = float("nan")


def contact_print(sample: Sample, scale: float = 1.0, device_clahe_clip: float | None = 2.0,
                  device_clahe_tiles: int = 8) -> PrintOut:
    """A contact (or device-unwrapped) print, resized by ``scale`` to 500 ppi (INTER_AREA when
    shrinking, linear otherwise).

    Device prints (ds1 SIRE: the print on a black background, at least 30% of the image border
    below grey 0.05) get a mask of the print and, unless ``device_clahe_clip`` is None, CLAHE
    (clip limit ``device_clahe_clip``, ``device_clahe_tiles`` tiles per side of the print's
    bounding box), the enhancement the contactless prints get in preprocessing: the SIRE prints
    are dim and flat (ridge contrast a few grey levels), and mindtct finds 14-47 minutiae on
    several of them as they are (150 after CLAHE); without it the genuine scores of those
    fingers are ~0 whatever the probe.
    """
    import cv2

    from ..io import read_image

    img = read_image(sample.image)
    if abs(scale - 1.0) > 1e-9:
        img = cv2.resize(img, None, fx=scale, fy=scale,
                         interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    mask = None
    border = np.concatenate([img[0], img[-1], img[:, 0], img[:, -1]])
    if np.mean(border < 0.05) >= 0.3:  # device prints (ds1 SIRE) have a black background: mask it out
        fg = cv2.GaussianBlur(img, (0, 0), 3.0) > 0.03
        mask = cv2.erode(fg.astype(np.uint8), np.ones((15, 15), np.uint8)) > 0
        if device_clahe_clip is not None and mask.any():
            ys, xs = np.nonzero(mask)
            y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
            u8 = (np.clip(img[y0:y1, x0:x1], 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
            tiles = int(device_clahe_tiles)
            clahe = cv2.createCLAHE(clipLimit=float(device_clahe_clip), tileGridSize=(tiles, tiles))
            img = img.copy()
            img[y0:y1, x0:x1] = clahe.apply(u8).astype(np.float32) / 255.0
    return PrintOut(img, mask, 0.0)


def with_true_ppi(config: Any, sample: Sample) -> Any:
    """``config`` with the synthetic camera's true ppi at the pad (the truth's
    ``meta['ppi_at_pad']``) as ``input_ppi``: the rows of a rig that knows its scale."""
    from ..config import PipelineConfig

    if not sample.truth:
        raise ValueError(f"{sample.key}: the true ppi needs ground truth")
    ppi = float(load_truth(sample.truth).meta["ppi_at_pad"])
    config = config or PipelineConfig()
    return dataclasses.replace(config, preprocess=dataclasses.replace(config.preprocess, input_ppi=ppi))


def with_pose_roll(config: Any, sample: Sample, pose_roll: Mapping[str, float] | None) -> Any:
    """The pipeline config for ``sample``: the roll of its pose (``pose_roll[sample.view]``, deg)
    fixed for the rotate methods when given (a rig's known camera angles, as the paper used for
    UNSW), else ``config`` unchanged (None = defaults: the roll estimated from the shape)."""
    from ..config import PipelineConfig

    if not pose_roll or sample.view not in pose_roll:
        return config
    config = config or PipelineConfig()
    return dataclasses.replace(config, unwarp=dataclasses.replace(
        config.unwarp, roll_deg=float(pose_roll[sample.view])))


def _unwarp_out(res) -> PrintOut:
    return PrintOut(np.asarray(res.image, np.float32), np.asarray(res.mask, bool), float(res.seconds))


def _timed(make: Callable[[], Any]) -> PrintOut:
    """``make()`` (an UnwarpResult) as a PrintOut with the CPU seconds it took."""
    c0 = time.process_time()
    out = _unwarp_out(make())
    out.cpu_seconds = time.process_time() - c0
    return out


@dataclass(frozen=True)
class RigBySubject:
    """A rig per subject (the part of the finger id before "_"): leave-one-subject-out, each
    subject's photos get the rig calibrated on the others (``default`` for unlisted ones)."""

    rigs: Mapping[str, Any]
    default: Any = None

    def __call__(self, sample: Sample) -> Any:
        return self.rigs.get(sample.finger.split("_")[0], self.default)


@dataclass(frozen=True)
class PipelineSource:
    """Prints from the project's pipeline: ``finger3d.reconstruct(image, config).unwarp(m)``.

    ``contact_scale`` resizes contact prints (1.0: already 500 ppi, synthetic and the ds1
    device prints); ``rig`` gives the photos their physical scale.
    """

    config: Any = None
    contact_scale: float = 1.0
    label: str = "pipeline (network)"
    pose_roll: Mapping[str, float] | None = None
    rig: Any = None          # a finger3d.rig.Rig (each photo's scale, tip, roll by its view), or
                             # a callable sample -> Rig (e.g. RigBySubject, leave-one-subject-out)
    true_ppi: bool = False   # synthetic: scale each photo by its camera's true ppi at the pad

    def __call__(self, sample: Sample, methods: Sequence[str]) -> dict[str, PrintOut]:
        if sample.kind == "contact":
            p = contact_print(sample, self.contact_scale)
            return {m: p for m in methods}
        import finger3d

        config = with_pose_roll(self.config, sample, self.pose_roll)
        if self.true_ppi:
            config = with_true_ppi(config, sample)
        rig = self.rig(sample) if callable(self.rig) else self.rig
        rec = finger3d.reconstruct(sample.image, config, rig=rig, view=sample.view if rig else None)
        return {m: _timed(lambda: rec.unwarp(m)) for m in methods}


@dataclass(frozen=True)
class OracleSource:
    """Prints from the *true* synthetic shape: the pipeline's preprocessing, then
    ``finger3d.unwarp.unwarp`` fed with the ground-truth gradient and depth brought into the
    preprocessed frame (``finger3d.groundtruth.truth_to_preprocessed``). Labelled
    "oracle (true shape)": it bounds what a perfect gradient network would give."""

    config: Any = None
    contact_scale: float = 1.0
    label: str = "oracle (true shape)"
    pose_roll: Mapping[str, float] | None = None
    true_ppi: bool = False   # scale each photo by its camera's true ppi at the pad

    def __call__(self, sample: Sample, methods: Sequence[str]) -> dict[str, PrintOut]:
        if sample.kind == "contact":
            p = contact_print(sample, self.contact_scale)
            return {m: p for m in methods}
        from ..config import PipelineConfig
        from ..groundtruth import truth_to_preprocessed
        from ..io import read_image
        from ..preprocess import preprocess
        from ..unwarp import unwarp

        if not sample.truth:
            raise ValueError(f"{sample.key}: the oracle needs ground truth")
        cfg = with_pose_roll(self.config, sample, self.pose_roll) or PipelineConfig()
        if self.true_ppi:
            cfg = with_true_ppi(cfg, sample)
        prep = preprocess(read_image(sample.image), cfg.preprocess)
        tp = truth_to_preprocessed(load_truth(sample.truth), prep)
        mask = tp["valid"] if "valid" in tp else (tp["mask"] & prep.mask)
        grad = np.where(mask[None], tp["gradient"], np.nan).astype(np.float32)
        depth = np.where(mask, tp["depth"], np.nan).astype(np.float32)
        start = _apex(depth, mask)
        return {m: _timed(lambda: unwarp(prep.image, grad, mask, m, cfg.unwarp, depth=depth, start=start))
                for m in methods}


@dataclass(frozen=True)
class ShapeSource:
    """Prints from the pipeline's preprocessing and unwarping fed with a shape that is not the
    network's, to tell the shape from the unwarp on real photos:

    - ``shape="sfs"``: the photo's shape-from-silhouette label (``labels``: a folder of
      ``<photo stem>.npz`` written by ``tools/ds1_sfs_labels.py``; common-frame maps and the
      photo -> common affine), brought into the preprocessed frame
      (:func:`finger3d.surface.multiview.common_to_frame`). The unwarp sees the label's mask
      (the rows every view sees whole) intersected with the preprocessed mask;
    - ``shape="prior"``: :func:`finger3d.surface.silhouette.ellipse_prior` of the preprocessed
      mask (``prior_depth_ratio``), the monocular baseline.

    ``rig`` and ``pose_roll`` as in :class:`PipelineSource` (the rotate methods take the roll of
    ``pose_roll[sample.view]``, else the rig's, else the estimate from the shape).
    """

    shape: str = "sfs"
    labels: str | os.PathLike | None = None
    rig: Any = None
    config: Any = None
    contact_scale: float = 1.0
    pose_roll: Mapping[str, float] | None = None
    prior_depth_ratio: float = 0.8
    label: str = ""

    def __call__(self, sample: Sample, methods: Sequence[str]) -> dict[str, PrintOut]:
        if sample.kind == "contact":
            p = contact_print(sample, self.contact_scale)
            return {m: p for m in methods}
        from ..config import PipelineConfig
        from ..io import read_image
        from ..preprocess import preprocess
        from ..rig import load_rig
        from ..unwarp import unwarp
        from ..units import PIXEL_MM

        img = read_image(sample.image)
        cfg = self.config or PipelineConfig()
        rig = self.rig(sample) if callable(self.rig) and not isinstance(self.rig, str) else self.rig
        if rig is not None:
            rig = load_rig(rig)
            cfg = rig.config_for(rig.view(sample.view, sample.image), cfg, img.shape)
        cfg = with_pose_roll(cfg, sample, self.pose_roll)
        prep = preprocess(img, cfg.preprocess)
        if self.shape == "prior":
            from ..surface.silhouette import ellipse_prior

            depth, grad = ellipse_prior(prep.mask, self.prior_depth_ratio, PIXEL_MM)
            mask = prep.mask & np.isfinite(depth)
        elif self.shape == "sfs":
            from ..surface.multiview import common_to_frame

            if self.labels is None:
                raise ValueError("ShapeSource(shape='sfs') needs labels= (a folder of label npz)")
            path = Path(self.labels) / f"{Path(sample.image).stem}.npz"
            if not path.is_file():
                raise FileNotFoundError(f"no shape-from-silhouette label {path}")
            with np.load(path) as z:
                depth, grad, mask = common_to_frame(z["depth"], z["gradient"], z["mask"],
                                                    z["to_common"], prep.transform, prep.shape)
            mask &= prep.mask
        else:
            raise ValueError(f"unknown shape {self.shape!r} (sfs, prior)")
        grad = np.where(mask[None], grad, np.nan).astype(np.float32)
        depth = np.where(mask, depth, np.nan).astype(np.float32)
        start = _apex(depth, mask)
        return {m: _timed(lambda: unwarp(prep.image, grad, mask, m, cfg.unwarp, depth=depth, start=start))
                for m in methods}


@dataclass(frozen=True)
class TruthUvSource:
    """Stand-in source built only from the synthetic ground truth (no project unwarping code):

    - ``raw``: the photo resized to 500 ppi at the pad (``meta['mm_per_px_at_pad']``);
    - ``exact``: the *exact* unwarp, the photo resampled into master-print coordinates with the
      truth ``uv`` map (the skin point each pixel sees, 500 ppi).

    Used by the tests (and as a reference row) while the pipeline is not available."""

    contact_scale: float = 1.0
    label: str = "exact unwarp (truth uv)"

    def __call__(self, sample: Sample, methods: Sequence[str]) -> dict[str, PrintOut]:
        if sample.kind == "contact":
            p = contact_print(sample, self.contact_scale)
            return {m: p for m in methods}
        from ..io import read_image

        img = read_image(sample.image)
        truth = load_truth(sample.truth)
        out = {}
        for m in methods:
            t0 = time.perf_counter()
            if m == "raw":
                out[m] = _raw_at_pad(img, truth)
            elif m == "exact":
                out[m] = exact_unwarp(img, truth)
            else:
                raise ValueError(f"TruthUvSource has no method {m!r} (raw, exact)")
            out[m].seconds = time.perf_counter() - t0
        return out


def _raw_at_pad(img: np.ndarray, truth) -> PrintOut:
    import cv2

    from ..units import PRINT_PIXEL_MM

    f = float(truth.meta["mm_per_px_at_pad"]) / PRINT_PIXEL_MM
    im = cv2.resize(img, None, fx=f, fy=f, interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)
    mask = cv2.resize(truth.mask.astype(np.uint8), (im.shape[1], im.shape[0]), interpolation=cv2.INTER_NEAREST) > 0
    return PrintOut(im, mask, 0.0)


def exact_unwarp(img: np.ndarray, truth, margin_px: int = 8, iterations: int = 3) -> PrintOut:
    """The photo resampled into master-print coordinates (500 ppi) through the truth ``uv`` map.

    The backward map (print pixel -> photo pixel) inverts the forward ``uv`` map: a first guess
    by splatting every photo pixel's (x, y) onto its (u, v) print pixel (normalised Gaussian
    convolution fills the small gaps), then ``iterations`` Newton steps with the Jacobian of
    ``uv`` (all vectorised through cv2.remap)."""
    import cv2

    u, v = truth.uv[0].astype(np.float32), truth.uv[1].astype(np.float32)
    ok = truth.mask & np.isfinite(u) & np.isfinite(v)
    ys, xs = np.nonzero(ok)
    pu, pv = u[ys, xs], v[ys, xs]
    u0, v0 = float(np.floor(pu.min())) - margin_px, float(np.floor(pv.min())) - margin_px
    w = int(np.ceil(pu.max() - u0)) + margin_px + 1
    h = int(np.ceil(pv.max() - v0)) + margin_px + 1
    iu = np.clip(np.rint(pu - u0).astype(np.int64), 0, w - 1)
    iv = np.clip(np.rint(pv - v0).astype(np.int64), 0, h - 1)
    flat = iv * w + iu
    acc_w = np.bincount(flat, minlength=h * w).reshape(h, w).astype(np.float32)
    acc_x = np.bincount(flat, weights=xs, minlength=h * w).reshape(h, w).astype(np.float32)
    acc_y = np.bincount(flat, weights=ys, minlength=h * w).reshape(h, w).astype(np.float32)
    sw = cv2.GaussianBlur(acc_w, (0, 0), 1.5)
    mx = cv2.GaussianBlur(acc_x, (0, 0), 1.5) / np.maximum(sw, 1e-6)
    my = cv2.GaussianBlur(acc_y, (0, 0), 1.5) / np.maximum(sw, 1e-6)
    mask = sw > 0.05
    # Newton refinement: find (x, y) with uv(x, y) = (U, V) for every print pixel
    uf, vf = np.where(ok, u, 0).astype(np.float32), np.where(ok, v, 0).astype(np.float32)
    dux, duy = np.gradient(uf, axis=1), np.gradient(uf, axis=0)
    dvx, dvy = np.gradient(vf, axis=1), np.gradient(vf, axis=0)
    gu, gv = np.meshgrid(np.arange(w, dtype=np.float32) + u0, np.arange(h, dtype=np.float32) + v0)
    okf = ok.astype(np.float32)
    for _ in range(iterations):
        sample = [cv2.remap(a, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
                  for a in (uf, vf, dux, duy, dvx, dvy, okf)]
        su, sv, a11, a12, a21, a22, valid = sample
        det = a11 * a22 - a12 * a21
        good = (valid > 0.999) & (np.abs(det) > 1e-4)
        ru, rv = gu - su, gv - sv
        dx = np.where(good, (a22 * ru - a12 * rv) / np.where(good, det, 1), 0)
        dy = np.where(good, (-a21 * ru + a11 * rv) / np.where(good, det, 1), 0)
        mx = (mx + np.clip(dx, -3, 3)).astype(np.float32)
        my = (my + np.clip(dy, -3, 3)).astype(np.float32)
    valid = cv2.remap(okf, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    su = cv2.remap(uf, mx, my, cv2.INTER_LINEAR)
    sv = cv2.remap(vf, mx, my, cv2.INTER_LINEAR)
    mask &= (valid > 0.999) & (np.hypot(su - gu, sv - gv) < 1.0)
    mask = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=2) > 0
    im = cv2.remap(img.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                   borderValue=1.0)
    im[~mask] = 1.0
    return PrintOut(im.astype(np.float32), mask, 0.0)


def load_truth(path: str | os.PathLike):
    """``finger3d.synth.load_truth``, tolerant of a ``meta_json`` stored as a 1-element array
    (written by early versions of the synth writer)."""
    from ..synth import truth as tr

    try:
        return tr.load_truth(path)
    except ValueError:  # json.JSONDecodeError: meta_json stored as shape (1,)
        import json

        with np.load(path, allow_pickle=False) as z:
            maps = {k: z[k].astype(np.float32) for k in tr.TRUTH_KEYS if k not in ("mask", "meta_json")}
            meta = json.loads(str(np.asarray(z["meta_json"]).reshape(-1)[0]))
            return tr.GroundTruth(mask=z["mask"].astype(bool), meta=meta, **maps)


def _apex(depth: np.ndarray, mask: np.ndarray) -> tuple[int, int]:
    """(x, y) pixel of the in-mask point closest to the camera (smallest depth)."""
    d = np.where(mask & np.isfinite(depth), depth, np.inf)
    y, x = np.unravel_index(int(np.argmin(d)), d.shape)
    return int(x), int(y)


Source = Callable[[Sample, Sequence[str]], Mapping[str, PrintOut]]


# ============================================================================ templates
@dataclass
class SampleResult:
    """What the worker sends back for one sample: ISO records per method, times, errors."""

    key: str
    iso: dict[str, bytes] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    cpu: dict[str, float] = field(default_factory=dict)
    error: str | None = None
    cpu_total: float = 0.0   # CPU s of the whole sample (prints + minutiae)


def process_sample(sample: Sample, source: Source, methods: Sequence[str]) -> SampleResult:
    """Prints of one sample for ``methods`` and their minutiae (ISO records). Never raises:
    a failure is returned in ``error`` (its pairs will score 0)."""
    try:
        from ..batch import limit_threads
        limit_threads()
    except ImportError:  # pragma: no cover
        pass
    out = SampleResult(sample.key)
    c0 = time.process_time()
    try:
        prints = source(sample, methods)
        for m in methods:
            p = prints[m]
            out.iso[m] = matching.extract(p.image, mask=p.mask).to_iso()
            out.seconds[m] = p.seconds
            out.cpu[m] = p.cpu_seconds
    except Exception as exc:  # noqa: BLE001 - one bad sample must not stop an experiment
        out.error = f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
    out.cpu_total = time.process_time() - c0
    return out


@dataclass
class Templates:
    """Templates per method and sample key, unwarp seconds per method, failed samples."""

    by_method: dict[str, dict[str, matching.Template]]
    seconds: dict[str, dict[str, float]]
    errors: dict[str, str]
    label: str = ""
    cpu: dict[str, dict[str, float]] = field(default_factory=dict)
    cpu_total: float = 0.0   # CPU s of every sample (prints + minutiae), all workers

    def seconds_per_image(self, method: str, kind_prefix: str = "contactless/") -> float:
        """Mean unwarp wall time of ``method`` over the contactless samples, s."""
        vals = [v for k, v in self.seconds.get(method, {}).items() if k.startswith(kind_prefix)]
        return float(np.mean(vals)) if vals else float("nan")

    def cpu_per_image(self, method: str, kind_prefix: str = "contactless/") -> float:
        """Mean unwarp CPU time of ``method`` over the contactless samples, s (NaN: unknown)."""
        vals = [v for k, v in self.cpu.get(method, {}).items() if k.startswith(kind_prefix) and np.isfinite(v)]
        return float(np.mean(vals)) if vals else float("nan")


class Runner:
    """Runs tasks serially (``workers=0``) or on Dask (local processes, or ``scheduler``).

    Local clusters are made like ``finger3d batch`` makes them (one thread per worker process,
    BLAS limited to one thread, quiet logs); every worker is warmed up with
    :func:`finger3d.batch.warm_up` (network weights, NBIS) when the runner starts."""

    def __init__(self, workers: int = 0, scheduler: str | None = None, pipeline_config: Any = None):
        self.workers, self.scheduler = workers, scheduler
        self.pipeline_config = pipeline_config
        self._client = self._cluster = None

    def __enter__(self) -> "Runner":
        if self.workers > 0 or self.scheduler:
            import logging
            import warnings

            from distributed import Client, LocalCluster

            for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
                os.environ.setdefault(var, "1")
            if self.scheduler:
                self._client = Client(self.scheduler)
            else:
                with warnings.catch_warnings():  # "port 8787 in use" when another cluster runs here
                    warnings.filterwarnings("ignore", message="Port .* is already in use")
                    self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                                 dashboard_address=None, silence_logs=logging.ERROR)
                self._client = Client(self._cluster)
            try:
                from ..batch import warm_up
                from ..config import PipelineConfig
                from ..export import ExportOptions

                self._client.run(warm_up, self.pipeline_config or PipelineConfig(), ExportOptions(minutiae=True, nfiq2=False))
            except Exception:  # noqa: BLE001 - only a warm-up (missing weights are reported per sample)
                pass
        return self

    def __exit__(self, *exc) -> None:
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()

    @property
    def parallel(self) -> int:
        """Number of worker processes (0: this process)."""
        if self._client is None:
            return 0
        return len(self._client.scheduler_info().get("workers", {})) or self.workers

    def cpu_seconds(self) -> tuple[float, float]:
        """(CPU s used so far by this process, summed CPU s of the Dask worker processes)."""
        own = time.process_time()
        if self._client is None:
            return own, 0.0
        try:
            return own, float(sum(self._client.run(time.process_time).values()))
        except Exception:  # noqa: BLE001
            return own, float("nan")

    def map(self, fn: Callable, items: Sequence, *args) -> list:
        if self._client is None:
            return [fn(it, *args) for it in items]
        futures = self._client.map(fn, list(items), *[[a] * len(items) for a in args], pure=False)
        return self._client.gather(futures)


def build_templates(samples: Sequence[Sample], source: Source, methods: Sequence[str],
                    runner: Runner | None = None, progress: Callable[[str], None] | None = None) -> Templates:
    """Minutiae templates of every sample for every method (see module docstring)."""
    runner = runner or Runner()
    t0 = time.perf_counter()
    results = runner.map(process_sample, list(samples), source, tuple(methods))
    by_method: dict[str, dict[str, matching.Template]] = {m: {} for m in methods}
    seconds: dict[str, dict[str, float]] = {m: {} for m in methods}
    cpu: dict[str, dict[str, float]] = {m: {} for m in methods}
    errors = {}
    for r in results:
        if r.error:
            errors[r.key] = r.error
            continue
        for m in methods:
            by_method[m][r.key] = matching.load_iso(r.iso[m])
            seconds[m][r.key] = r.seconds[m]
            cpu[m][r.key] = r.cpu.get(m, float("nan"))
    if progress:
        progress(f"{len(samples)} samples x {len(methods)} methods in {time.perf_counter() - t0:.1f} s"
                 f" ({len(errors)} failed)")
    return Templates(by_method, seconds, errors, getattr(source, "label", ""), cpu,
                     float(sum(r.cpu_total for r in results)))


# ============================================================================ scoring
@dataclass
class ScoredPairs:
    """Scores of a protocol's pairs, aligned with ``pairs``."""

    pairs: list[Pair]
    scores: np.ndarray  # float64, one per pair

    def select(self, group: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(genuine scores, impostor scores), restricted to ``group`` unless None."""
        keep = np.array([group is None or p.group == group for p in self.pairs], bool)
        gen = np.array([p.genuine for p in self.pairs], bool)
        return self.scores[keep & gen], self.scores[keep & ~gen]

    def groups(self) -> list[str]:
        seen: dict[str, None] = {}
        for p in self.pairs:
            seen.setdefault(p.group, None)
        return list(seen)

    def eer(self, group: str | None = None) -> metrics.Eer:
        g, i = self.select(group)
        return metrics.eer(g, i)


def _score_chunk(chunk: list[tuple[bytes | None, bytes | None]]) -> list[int]:
    out = []
    for a, b in chunk:
        out.append(0 if a is None or b is None else matching.compare(matching.load_iso(a), matching.load_iso(b)))
    return out


def score_pairs(templates: Mapping[str, matching.Template], pairs: Sequence[Pair],
                runner: Runner | None = None, chunk: int = 500) -> ScoredPairs:
    """bozorth3 score (probe vs reference) of every pair; a missing template scores 0."""
    if runner is None or runner._client is None:
        scores = np.zeros(len(pairs), np.float64)
        for k, p in enumerate(pairs):
            a, b = templates.get(p.probe), templates.get(p.reference)
            if a is not None and b is not None:
                scores[k] = matching.compare(a, b)
        return ScoredPairs(list(pairs), scores)
    iso = {k: t.to_iso() for k, t in templates.items()}
    items = [(iso.get(p.probe), iso.get(p.reference)) for p in pairs]
    chunks = [items[i:i + chunk] for i in range(0, len(items), chunk)]
    res = runner.map(_score_chunk, chunks)
    return ScoredPairs(list(pairs), np.array([s for c in res for s in c], np.float64))


# ============================================================================ tables
@dataclass
class EerTable:
    """EER (fraction) per row (a pose group, 'all', 'CL-C'...) and column (method label)."""

    title: str
    rows: list[str]
    columns: list[str]
    cells: dict[tuple[str, str], metrics.Eer]
    counts: dict[str, tuple[int, int]]             # row -> (genuine, impostor)
    scored: dict[str, ScoredPairs] = field(default_factory=dict, repr=False)  # column -> scores
    row_groups: dict[str, list[str] | None] = field(default_factory=dict, repr=False)

    def value(self, row: str, column: str) -> float:
        return self.cells[(row, column)].eer

    def as_dict(self) -> dict:
        return {"title": self.title, "rows": self.rows, "columns": self.columns,
                "eer": {r: {c: self.cells[(r, c)].eer for c in self.columns} for r in self.rows},
                "eer_interval": {r: {c: [self.cells[(r, c)].low, self.cells[(r, c)].high]
                                     for c in self.columns} for r in self.rows},
                "counts": {r: list(self.counts[r]) for r in self.rows}}


def eer_table(title: str, scored: Mapping[str, ScoredPairs], rows: Mapping[str, list[str] | None]) -> EerTable:
    """Build a table; ``rows`` maps a row name to the pair groups it pools (None = all)."""
    cells, counts = {}, {}
    cols = list(scored)
    for r, groups in rows.items():
        for c in cols:
            s = scored[c]
            keep = np.array([groups is None or p.group in groups for p in s.pairs], bool)
            gen = np.array([p.genuine for p in s.pairs], bool)
            g, i = s.scores[keep & gen], s.scores[keep & ~gen]
            cells[(r, c)] = metrics.eer(g, i)
            counts[r] = (int(g.size), int(i.size))
    return EerTable(title, list(rows), cols, cells, counts, dict(scored), dict(rows))


def _with_contact(templates: Templates, method: str) -> dict[str, matching.Template]:
    return templates.by_method[method]


# ============================================================================ experiments
@dataclass
class UnswResult:
    cl_c: EerTable
    cl_cl: EerTable
    pairs_cl_c: list[Pair]
    pairs_cl_cl: list[Pair]


def unsw_experiment(samples: Sequence[Sample], templates: Templates,
                    methods: Sequence[str] = MATCHING_METHODS, runner: Runner | None = None,
                    label_suffix: str = "") -> UnswResult:
    """Paper Tables (CL-C per pose, CL-CL per pose pair) on a UNSW-like set."""
    pcc = unsw_cl_c_pairs(samples)
    pcl = unsw_cl_cl_pairs(samples)
    col = {m: LABELS.get(m, m) + label_suffix for m in methods}
    s_cc = {col[m]: score_pairs(templates.by_method[m], pcc, runner) for m in methods}
    s_cl = {col[m]: score_pairs(templates.by_method[m], pcl, runner) for m in methods}
    rows_cc = {p: [p] for p in POSES}
    rows_cc["all"] = None
    rows_cl = {f"{a}-{b}": [f"{a}-{b}"] for a in POSES for b in POSES}
    rows_cl["all"] = None
    return UnswResult(eer_table("Contactless-contact EER (UNSW-like)", s_cc, rows_cc),
                      eer_table("Contactless-contactless EER (UNSW-like)", s_cl, rows_cl), pcc, pcl)


@dataclass
class Cl2cResult:
    table: EerTable
    pairs_cl_c: list[Pair]
    pairs_cl_cl: list[Pair]


def cl2c_experiment(samples: Sequence[Sample], templates: Templates,
                    methods: Sequence[str] = ("raw", "ellipsoidal"), runner: Runner | None = None) -> Cl2cResult:
    """Paper Table (PolyU CL2C): CL-C and CL-CL EER for raw and unwarp."""
    pcc, pcl = cl2c_pairs(samples)
    scored = {}
    for m in methods:
        a = score_pairs(templates.by_method[m], pcc, runner)
        b = score_pairs(templates.by_method[m], pcl, runner)
        scored[LABELS.get(m, m)] = ScoredPairs(a.pairs + b.pairs, np.concatenate([a.scores, b.scores]))
    table = eer_table("EER on the CL2C-like set", scored, {"CL-C": ["CL-C"], "CL-CL": ["CL-CL"]})
    return Cl2cResult(table, pcc, pcl)


@dataclass
class UnwarpComparison:
    table: EerTable
    seconds_per_image: dict[str, float]     # wall s of the unwarp step, mean per contactless image
    cpu_per_image: dict[str, float] = field(default_factory=dict)  # CPU s of the same


def unwarp_comparison(samples: Sequence[Sample], templates: Templates,
                      methods: Sequence[str] = UNWARP_METHODS, runner: Runner | None = None,
                      reuse: "UnswResult | None" = None) -> UnwarpComparison:
    """Paper Table of unwarping algorithms: CL-C and CL-CL EER (all poses) and time per image.
    Columns already scored by :func:`unsw_experiment` on the same samples (``reuse``) are not
    scored again."""
    pcc = unsw_cl_c_pairs(samples)
    pcl = unsw_cl_cl_pairs(samples)
    scored = {}
    for m in methods:
        lab = LABELS.get(m, m)
        if reuse is not None and lab in reuse.cl_c.scored and reuse.pairs_cl_c == pcc and reuse.pairs_cl_cl == pcl:
            a, b = reuse.cl_c.scored[lab], reuse.cl_cl.scored[lab]
        else:
            a = score_pairs(templates.by_method[m], pcc, runner)
            b = score_pairs(templates.by_method[m], pcl, runner)
        relabel = [Pair(p.probe, p.reference, p.genuine, "CL-C") for p in a.pairs] + \
                  [Pair(p.probe, p.reference, p.genuine, "CL-CL") for p in b.pairs]
        scored[lab] = ScoredPairs(relabel, np.concatenate([a.scores, b.scores]))
    table = eer_table("EER by unwarping algorithm (UNSW-like, all poses)", scored,
                      {"CL-C": ["CL-C"], "CL-CL": ["CL-CL"]})
    secs = {LABELS.get(m, m): templates.seconds_per_image(m) for m in methods}
    cpu = {LABELS.get(m, m): templates.cpu_per_image(m) for m in methods}
    return UnwarpComparison(table, secs, cpu)


@dataclass
class Increase:
    """Per genuine pair: score and mated-minutiae-pair increase of ``method`` over raw."""

    method: str
    score_delta: np.ndarray
    mated_delta: np.ndarray

    @property
    def fraction_increased(self) -> float:
        return float(np.mean(self.score_delta > 0)) if self.score_delta.size else float("nan")


def genuine_increase(pairs: Sequence[Pair], templates: Templates, method: str,
                     baseline: str = "raw", max_pairs: int | None = 400, seed: int = 0) -> Increase:
    """Increase of bozorth3 score and of mated minutiae pairs (:func:`matching.mated_pairs`)
    for the genuine pairs of a protocol (paper Figs. of increases), ``method`` vs ``baseline``.
    At most ``max_pairs`` genuine pairs (random, ``seed``) are used for speed."""
    gen = [p for p in pairs if p.genuine]
    if max_pairs is not None and len(gen) > max_pairs:
        idx = np.sort(np.random.default_rng(seed).choice(len(gen), max_pairs, replace=False))
        gen = [gen[i] for i in idx]
    tb, tm = templates.by_method[baseline], templates.by_method[method]
    sd, md = [], []
    for p in gen:
        if p.probe in tb and p.reference in tb and p.probe in tm and p.reference in tm:
            sd.append(matching.compare(tm[p.probe], tm[p.reference]) - matching.compare(tb[p.probe], tb[p.reference]))
            md.append(matching.mated_pairs(tm[p.probe], tm[p.reference])
                      - matching.mated_pairs(tb[p.probe], tb[p.reference]))
    return Increase(method, np.array(sd, float), np.array(md, float))


# ============================================================================ real data (ds1)
#: One factor for the whole set of SIRE prints, 10 / 9.1 (the data notes' period). Measured in
#: their central disk the period is 8.9 px (autocorrelation; 8.6 px Fourier, see
#: tests/test_preprocess.py::test_ds1_device_prints_period), but against our period-scaled
#: probes 10 / 9.1 scored best (view-0 raw medians 54 / 53 / 46 for 10/9.1, 10/8.9, 10/8.63)
DS1_SIRE_SCALE = 10.0 / 9.1   # the old 10 px convention; prints are now true 500 ppi: use 1.0


@dataclass
class Ds1Result:
    """Real data: raw views vs the device print of the other capture."""

    table: EerTable                              # rows: view 0/1/2 and all; columns: methods
    median_genuine: dict[str, dict[str, float]]  # row -> column -> median genuine score
    impostor: dict[str, dict[str, dict[str, float]]]  # row -> column -> {median, p95, max}
    pairs: list[Pair]
    templates: Templates = field(repr=False, default=None)


def ds1_experiment(source: Source | None = None, root: str | os.PathLike = DS1_ROOT,
                   methods: Sequence[str] = MATCHING_METHODS, runner: Runner | None = None) -> Ds1Result:
    """Each finger's raw views 0/1/2 (capture 1) and their unwarps against the SIRE print of
    capture 2, for every finger (genuine: same finger). Median genuine score, impostor
    distribution and EER per view and method. The SIRE prints are used as they are (500 ppi);
    the default source scales the photos by the bundled ds1 rig profile."""
    source = source or PipelineSource(rig="ds1")
    samples = ds1_samples(root)
    pairs = ds1_pairs(samples)
    used = {p.probe for p in pairs} | {p.reference for p in pairs}
    samples = [s for s in samples if s.key in used]
    templates = build_templates(samples, source, methods, runner)
    scored = {LABELS.get(m, m): score_pairs(templates.by_method[m], pairs, runner) for m in methods}
    rows: dict[str, list[str] | None] = {g: [g] for g in ScoredPairs(pairs, np.zeros(len(pairs))).groups()}
    rows["all"] = None
    table = eer_table("Real ds1: raw views vs device print of the other capture", scored, rows)
    med, imp = {}, {}
    for r, groups in rows.items():
        med[r], imp[r] = {}, {}
        for c, s in scored.items():
            keep = np.array([groups is None or p.group in groups for p in s.pairs], bool)
            gen = np.array([p.genuine for p in s.pairs], bool)
            g, i = s.scores[keep & gen], s.scores[keep & ~gen]
            med[r][c] = float(np.median(g))
            imp[r][c] = {"median": float(np.median(i)), "p95": float(np.percentile(i, 95)), "max": float(i.max())}
    return Ds1Result(table, med, imp, pairs, templates)


# ============================================================================ FVC validation
@dataclass
class FvcResult:
    """Matcher validation on an FVC set."""

    eer: metrics.Eer
    scored: ScoredPairs
    seconds_extract: float
    seconds_compare: float
    n_images: int
    root: str


def fvc_validation(root: str | os.PathLike = FVC_ROOT, ppi: float = FVC_PPI) -> FvcResult:
    """Extract every image of the FVC set at 500 ppi (rescaled from ``ppi``), run the FVC
    protocol (280 genuine, 45 impostor) and return its EER. Expected for DB2_B: about 2%."""
    samples = fvc_samples(root)
    t0 = time.perf_counter()
    templates = {s.key: matching.extract(s.image, ppi=ppi) for s in samples}
    t1 = time.perf_counter()
    scored = score_pairs(templates, fvc_pairs(samples))
    t2 = time.perf_counter()
    g, i = scored.select()
    return FvcResult(metrics.eer(g, i), scored, t1 - t0, t2 - t1, len(samples), str(root))


# ============================================================================ saving
def save_scores(path: str | os.PathLike, table: EerTable) -> Path:
    """One CSV with the exact pair list and every column's score:
    ``probe,reference,genuine,group,<column 1>,<column 2>...`` (atomic write)."""
    import csv

    from ..io import atomic_path

    cols = table.columns
    first = table.scored[cols[0]]
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["probe", "reference", "genuine", "group"] + cols)
            for k, p in enumerate(first.pairs):
                w.writerow([p.probe, p.reference, int(p.genuine), p.group]
                           + [f"{table.scored[c].scores[k]:g}" for c in cols])
    return Path(path)
