"""Reconstruction accuracy against synthetic ground truth (paper section 4.2, eq. 7).

For one capture and one method, ``capture_errors`` compares orientation (deg), period (px),
gradient (mm per preprocessed px) and depth (mm) with the truth resampled into the
preprocessed frame (``finger3d.groundtruth.truth_to_preprocessed``), inside the truth mask
with a ``margin_px`` border removed (paper: "all results are computed without border
region", 3 px):

- average errors (eq. 7): mean angular difference (mod 180); RMSE of period, of the gradient
  vector norm, and of depth;
- weighted errors: the same with the weight w = exp(-||g*|| / sigma) of eq. 5 (sigma in the
  dimensionless slope unit the network is trained in, ``DEFAULT_SIGMA``);
- depth protocol (paper): the reconstruction is 0 at its integration start point, so the true
  depth is shifted to be 0 at that same pixel before the difference;
- beside them, per capture, the error that its pitch alone causes a method that cannot see the
  pitch (``pitch_only_rmse``): the floor of a ridge-texture method on a set with pitch jitter.

``evaluate_folder`` runs methods over a synth folder (``manifest.csv``): the trained network(s)
(same preprocessing, network call and integration as ``finger3d.reconstruct``), the
ellipse-prior baseline, a classical shape-from-texture baseline and the true gradient (the
numerical error of the integration). ``format_table`` prints the paper-style table.

No torch import here: the network is only touched through ``GradientEstimator``.
"""
from __future__ import annotations

import csv
import dataclasses
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from ..units import PIXEL_MM

DEFAULT_MARGIN_PX = 3
DEFAULT_SIGMA = 0.5          # eq. 5 kernel, slope units (gradient / PIXEL_MM)
SIDE_VIEWS = ("left", "right")

# paper tables 'Evaluation results on PolyU 3D' and 'on UNSW' (average, weighted)
PAPER = {
    ("front", "average"): (2.6927, 0.2624, 0.4359, 0.1802),
    ("front", "weighted"): (2.8698, 0.2722, 0.0035, 0.1506),
    ("side", "average"): (2.7935, 0.3386, 0.2059, 0.5648),
    ("side", "weighted"): (2.4410, 0.3194, 0.0086, 0.4512),
    ("all", "average"): (2.7056, 0.3376, 0.1599, 0.4844),
    ("all", "weighted"): (2.5170, 0.3287, 0.0073, 0.3540),
}
PAPER_SOURCE = {"front": "PolyU 3D front", "side": "UNSW side", "all": "UNSW all"}
TARGETS = {"front": 0.15, "side": 0.30}   # issue 4: depth RMSE (mm) without the margin


@dataclass
class CaptureErrors:
    """Errors of one method on one capture (NaN where the method gives no such map)."""

    name: str
    view: str
    method: str
    ori: float = float("nan")        # deg
    ped: float = float("nan")        # px
    grad: float = float("nan")       # mm / preprocessed px
    dep: float = float("nan")        # mm
    ori_w: float = float("nan")
    ped_w: float = float("nan")
    grad_w: float = float("nan")
    dep_w: float = float("nan")
    dep_full: float = float("nan")   # depth RMSE over the whole region (no margin removed)
    dep_aligned: float = float("nan")  # depth RMSE after removing the best constant offset
    dep_tilt: float = float("nan")   # depth RMSE after removing the best plane (offset + tilt)
    dep_pitch_only: float = float("nan")  # what the capture's pitch alone costs a pitch-blind
                                          # method (``pitch_only_rmse``; same for every method)
    pixels: int = 0
    seconds: float = float("nan")    # method time (network / baseline + integration)

    @property
    def pose(self) -> str:
        return "side" if self.view in SIDE_VIEWS else "front"


def _erode(mask: np.ndarray, px: int) -> np.ndarray:
    if px <= 0:
        return mask
    import cv2

    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))
    padded = np.pad(mask.astype(np.uint8), px)
    return cv2.erode(padded, k)[px:-px, px:-px].astype(bool)


def _wmean(x: np.ndarray, w: np.ndarray | None) -> float:
    if x.size == 0:
        return float("nan")
    return float(np.mean(x)) if w is None else float(np.sum(w * x) / max(np.sum(w), 1e-12))


def _nearest_in(mask: np.ndarray, xy: tuple[float, float]) -> tuple[int, int]:
    ys, xs = np.nonzero(mask)
    i = int(np.argmin((xs - xy[0]) ** 2 + (ys - xy[1]) ** 2))
    return int(xs[i]), int(ys[i])


def tilt_aligned_rmse(diff: np.ndarray, region: np.ndarray) -> float:
    """RMS (mm) of the depth difference ``diff`` over ``region`` after removing its least-squares
    plane a x + b y + c (x, y in mm): the error up to a small rigid tilt of the whole finger, i.e.
    up to its pitch and roll, which ridge foreshortening barely shows (a 5 deg pitch changes the
    projected period by 0.4%)."""
    ys, xs = np.nonzero(region)
    if ys.size < 3:
        return float("nan")
    a = np.stack([xs * PIXEL_MM, ys * PIXEL_MM, np.ones(xs.size)], 1)
    d = diff[ys, xs].astype(np.float64)
    coef, *_ = np.linalg.lstsq(a, d, rcond=None)
    return float(np.sqrt(np.mean((d - a @ coef) ** 2)))


def pitch_only_rmse(region: np.ndarray, pitch_deg: float, mm_per_px: float) -> float:
    """Depth RMSE (mm, best offset removed) that a pitch of ``pitch_deg`` alone causes a method
    exact in every other way that reconstructs the finger as if it lay flat: tan(pitch) times
    the spread of the rows of ``region`` (the preprocessed frame runs along the finger), with
    ``mm_per_px`` the capture's real mm per preprocessed px. A few degrees of pitch change the
    ridge period by < 0.5%, so a ridge-texture method is such a method."""
    ys = np.nonzero(region)[0]
    if ys.size < 2:
        return float("nan")
    return float(abs(np.tan(np.radians(pitch_deg))) * np.std(ys) * mm_per_px)


def capture_errors(truth: dict[str, np.ndarray], gradient: np.ndarray, depth: np.ndarray,
                   start_xy: tuple[float, float], orientation: np.ndarray | None = None,
                   period: np.ndarray | None = None, margin_px: int = DEFAULT_MARGIN_PX,
                   sigma: float = DEFAULT_SIGMA, name: str = "", view: str = "front",
                   method: str = "") -> CaptureErrors:
    """Paper eq. 7 errors (average and eq.-5 weighted) of one reconstruction.

    ``truth`` from ``truth_to_preprocessed``; maps in the preprocessed frame: ``gradient``
    (2, H, W) mm/px, ``depth`` mm (0 at ``start_xy``), optional ``orientation`` deg and
    ``period`` px. ``start_xy`` is the integration start pixel (x, y).
    """
    valid = truth["valid"] & np.isfinite(depth) & np.isfinite(gradient).all(0)
    region = _erode(valid, margin_px) & valid
    res = CaptureErrors(name=name, view=view, method=method, pixels=int(region.sum()))
    if not region.any():
        return res
    g_true = truth["gradient"]
    w_full = \
        np.exp(-np.sqrt(((g_true / PIXEL_MM) ** 2).sum(0)) / sigma)
    w = w_full[region]
    ge = ((gradient - g_true) ** 2).sum(0)
    res.grad, res.grad_w = np.sqrt(_wmean(ge[region], None)), np.sqrt(_wmean(ge[region], w))
    sx, sy = _nearest_in(valid, start_xy)
    d_true = truth["depth"] - truth["depth"][sy, sx]
    de = (depth - d_true) ** 2
    res.dep, res.dep_w = np.sqrt(_wmean(de[region], None)), np.sqrt(_wmean(de[region], w))
    res.dep_full = float(np.sqrt(np.mean(de[valid])))
    diff = (depth - d_true)[region]
    res.dep_aligned = float(np.sqrt(np.mean((diff - diff.mean()) ** 2)))
    res.dep_tilt = tilt_aligned_rmse(depth - d_true, region)
    if orientation is not None:
        ok = region & np.isfinite(orientation)
        d = np.abs(orientation - truth["orientation"]) % 180.0
        d = np.minimum(d, 180.0 - d)
        res.ori, res.ori_w = _wmean(d[ok], None), _wmean(d[ok], w_full[ok])
    if period is not None:
        ok = region & np.isfinite(period)
        pe = (period - truth["period"]) ** 2
        res.ped, res.ped_w = np.sqrt(_wmean(pe[ok], None)), np.sqrt(_wmean(pe[ok], w_full[ok]))
    return res


# ----------------------------------------------------------------------------- baselines

def texture_gradient(image: np.ndarray, mask: np.ndarray, centre_xy: tuple[float, float],
                     centre_radius_px: float, smoothing_px: float = 8.0
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Classical shape-from-texture baseline (Blostein & Ahuja style, period foreshortening).

    A surface tilted by tau shortens the apparent ridge period across its tilt direction by
    cos(tau). Assuming the tilt runs across the ridges (along the ridge normal), the local
    period p against the central period p0 (median inside the central disk, where the finger
    faces the camera) gives |slope| = tan(tau) = sqrt((p0 / p)^2 - 1); the sign points away from
    the centre (depth grows towards the border). Returns (gradient (2, H, W) mm/px, orientation
    deg, period px) from ``finger3d.ridges``.
    """
    import cv2

    from ..ridges import orientation_field, ridge_period_map

    m = np.asarray(mask, bool)
    ori = np.asarray(orientation_field(image, m), np.float32)
    per = np.asarray(ridge_period_map(image, m), np.float32)
    h, w = m.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    disk = m & ((xx - centre_xy[0]) ** 2 + (yy - centre_xy[1]) ** 2 <= centre_radius_px ** 2)
    p0 = float(np.nanmedian(per[disk & np.isfinite(per)])) if (disk & np.isfinite(per)).any() \
        else float(np.nanmedian(per[m]))
    cos_t = np.clip(per / p0, 0.2, 1.0)
    tan_t = np.sqrt(1.0 / cos_t ** 2 - 1.0)
    t = np.radians(ori)
    nx, ny = np.sin(t), np.cos(t)           # ridge normal in (x, y) image coordinates
    sgn = np.sign(nx * (xx - centre_xy[0]) + ny * (yy - centre_xy[1]))
    g = np.stack([tan_t * sgn * nx, tan_t * sgn * ny]) * PIXEL_MM
    g = np.nan_to_num(g) * m
    wt = cv2.GaussianBlur(m.astype(np.float32), (0, 0), smoothing_px)
    gs = np.stack([cv2.GaussianBlur(g[k].astype(np.float32), (0, 0), smoothing_px) /
                   np.maximum(wt, 1e-6) for k in range(2)])
    return np.where(m[None], gs, np.nan).astype(np.float32), ori, per


# ----------------------------------------------------------------------------- folder runs

@dataclass
class Method:
    """A way to get a gradient (and maybe orientation / period) from a preprocessed capture."""

    name: str
    kind: str                       # "network" | "ellipse" | "texture" | "truth"
    weights: str | None = None      # for "network"
    threads: int = 1                # torch threads for "network"
    refine: bool = True             # "network": apply the refiner stored with the weights
    ridge_share_floor: float | None = None   # "network": NetworkConfig.ridge_share_floor
    _estimator: Any = field(default=None, repr=False)

    def run(self, prep: Any, truth: dict[str, np.ndarray]
            ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        if self.kind == "network":
            if self._estimator is None:
                from ..network.infer import GradientEstimator

                # one thread: on a shared, oversubscribed CPU two torch threads ran ~10x slower
                self._estimator = GradientEstimator(self.weights, threads=self.threads,
                                                    refine=self.refine)
            image = prep.image
            if self.ridge_share_floor is not None:      # the frame is the network's (10 px)
                from ..network.contrast import lift_ridge_share

                image = lift_ridge_share(image, prep.mask, self.ridge_share_floor)[0]
            out = self._estimator.predict(image, prep.mask)
            return out.gradient, out.orientation, out.period
        if self.kind == "ellipse":
            from ..surface.silhouette import ellipse_prior

            _, g = ellipse_prior(prep.mask)
            return np.asarray(g, np.float32), None, None
        if self.kind == "texture":
            return texture_gradient(prep.image, prep.mask, prep.disk_centre_xy, prep.disk_radius_px)
        if self.kind == "truth":
            return truth["gradient"], truth["orientation"], truth["period"]
        raise ValueError(f"unknown method kind {self.kind!r}")


def default_methods(weights: str | None = None, variants: dict[str, str] | None = None,
                    baselines: bool = True) -> list[Method]:
    """The shipped network ("ours"), the same network without its refiner (when its weights
    file has one), optional extra weights, and the baselines."""
    from ..errors import WeightsError
    from ..network.weights import load_refiner

    methods = [Method("ours", "network", weights)]
    try:
        has_refiner = load_refiner(weights)[0] is not None
    except WeightsError:        # "ours" itself reports the bad file when it runs
        has_refiner = False
    if has_refiner:
        methods.append(Method("ours-no-refiner", "network", weights, refine=False))
    for name, path in (variants or {}).items():
        methods.append(Method(name, "network", path))
    if baselines:
        methods += [Method("ellipse-prior", "ellipse"), Method("shape-from-texture", "texture"),
                    Method("true-gradient", "truth")]
    return methods


def evaluate_folder(folder: str | Path, methods: list[Method], limit: int | None = None,
                    integration_method: str = "least_squares", margin_px: int = DEFAULT_MARGIN_PX,
                    views: Iterable[str] | None = None, progress: bool = True,
                    log: Callable[[str], None] | None = None,
                    integration: Any = None) -> list[CaptureErrors]:
    """Run every method on every contactless capture with truth of a synth folder.

    Depth comes from the pipeline's integration (``IntegrationConfig`` defaults, or
    ``integration`` when given; ``integration_method`` replaces its method)."""
    from tqdm import tqdm

    from ..config import IntegrationConfig, network_frame_preprocess
    from ..errors import InputNotFoundError
    from ..groundtruth import truth_to_preprocessed
    from ..io import read_image
    from ..preprocess import preprocess
    from ..surface.integrate import integrate_config
    from ..groundtruth import load_truth_file

    folder = Path(folder)
    if not (folder / "manifest.csv").exists():
        raise InputNotFoundError("no manifest.csv (expected a `finger3d synth` folder)", folder)
    with open(folder / "manifest.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("kind") == "contactless" and r.get("truth")]
    if views is not None:
        rows = [r for r in rows if r["view"] in set(views)]
    rows = rows[:limit] if limit else rows
    if not rows:
        raise InputNotFoundError("no contactless captures with truth in manifest.csv", folder)
    icfg = dataclasses.replace(integration or IntegrationConfig(), method=integration_method)
    results: list[CaptureErrors] = []
    for r in tqdm(rows, desc="eval", disable=not progress, unit="img"):
        image = read_image(folder / r["image"])
        truth = load_truth_file(folder / r["truth"])
        try:
            prep = preprocess(image, network_frame_preprocess())
        except Exception as exc:
            if log:
                log(f"{r['image']}: preprocessing failed ({type(exc).__name__}: {exc}); skipped")
            continue
        t = truth_to_preprocessed(truth, prep)
        meta = getattr(truth, "meta", None) or {}
        pitch_only = float("nan")
        if "pose" in meta and "mm_per_px_at_pad" in meta:
            pitch_only = pitch_only_rmse(_erode(t["valid"], margin_px) & t["valid"],
                                         meta["pose"]["pitch_deg"],
                                         meta["mm_per_px_at_pad"] / prep.scale)
        for m in methods:
            t0 = time.perf_counter()
            g, ori, per = m.run(prep, t)
            g = np.where(prep.mask[None], g, np.nan).astype(np.float32)
            integ = integrate_config(g[0], g[1], prep.mask & np.isfinite(g).all(0), icfg)
            sec = time.perf_counter() - t0
            e = capture_errors(t, g, integ.depth, tuple(integ.start_xy), ori, per,
                               margin_px=margin_px, name=r["image"], view=r["view"], method=m.name)
            e.seconds = sec
            e.dep_pitch_only = pitch_only
            results.append(e)
    return results


# ----------------------------------------------------------------------------- tables

KEYS_AVG = ("ori", "ped", "grad", "dep")
KEYS_W = ("ori_w", "ped_w", "grad_w", "dep_w")


def summarise(results: list[CaptureErrors]) -> dict[tuple[str, str], dict[str, float]]:
    """Mean over captures of every error, per (method, pose) with pose front / side / all."""
    out: dict[tuple[str, str], dict[str, float]] = {}
    methods = list(dict.fromkeys(r.method for r in results))
    for m in methods:
        for pose in ("front", "side", "all"):
            sel = [r for r in results if r.method == m and (pose == "all" or r.pose == pose)]
            if not sel:
                continue
            d = {k: float(np.nanmean([getattr(r, k) for r in sel]))
                 if np.isfinite([getattr(r, k) for r in sel]).any() else float("nan")
                 for k in KEYS_AVG + KEYS_W + ("dep_full", "dep_aligned", "dep_tilt",
                                               "dep_pitch_only", "seconds")}
            d["n"] = len(sel)
            out[(m, pose)] = d
    return out


def _f(x: float, nd: int) -> str:
    return "-" if not np.isfinite(x) else f"{x:.{nd}f}"


def format_table(results: list[CaptureErrors], title: str = "") -> str:
    """Paper-style table (Tables 'Evaluation results on PolyU 3D / UNSW') with the paper beside."""
    s = summarise(results)
    lines = []
    if title:
        lines.append(title)
    hdr = (f"{'method':<20}{'pose':<7}{'n':>4}  {'errors':<9}{'Ori(deg)':>9}{'Ped(px)':>9}"
           f"{'Grad(mm/px)':>12}{'Depth(mm)':>10}   | paper {'Ori':>6}{'Ped':>7}{'Grad':>8}{'Depth':>7}")
    lines += [hdr, "-" * len(hdr)]
    for (m, pose), d in s.items():
        for kind, keys in (("average", KEYS_AVG), ("weighted", KEYS_W)):
            p = PAPER.get((pose, kind))
            ptxt = (f"{PAPER_SOURCE[pose]:>12} {p[0]:>5.2f}{p[1]:>7.3f}{p[2]:>8.4f}{p[3]:>7.3f}"
                    if p and m == "ours" else "")
            lines.append(f"{m:<20}{pose:<7}{d['n']:>4}  {kind:<9}{_f(d[keys[0]], 2):>9}"
                         f"{_f(d[keys[1]], 3):>9}{_f(d[keys[2]], 4):>12}{_f(d[keys[3]], 3):>10}"
                         f"   | {ptxt}")
    lines.append("")
    lines.append("Depth RMSE (mm) by method, 3 px margin removed, paper protocol (truth re-zeroed at "
                 "the integration start point); 'aligned' = best constant offset removed; "
                 "'tilt' = best plane removed (error up to the finger's pitch and roll); "
                 "'full' = no margin removed:")
    lines.append(f"{'method':<20}{'front':>8}{'side':>8}{'all':>8}{'front al.':>10}"
                 f"{'side al.':>10}{'front tilt':>11}{'side tilt':>10}{'all full':>10}{'s/img':>8}")
    for m in dict.fromkeys(k[0] for k in s):
        g = lambda pose, key: s.get((m, pose), {}).get(key, float("nan"))  # noqa: E731
        lines.append(f"{m:<20}{_f(g('front', 'dep'), 3):>8}{_f(g('side', 'dep'), 3):>8}"
                     f"{_f(g('all', 'dep'), 3):>8}{_f(g('front', 'dep_aligned'), 3):>10}"
                     f"{_f(g('side', 'dep_aligned'), 3):>10}{_f(g('front', 'dep_tilt'), 3):>11}"
                     f"{_f(g('side', 'dep_tilt'), 3):>10}{_f(g('all', 'dep_full'), 3):>10}"
                     f"{_f(g('all', 'seconds'), 2):>8}")
    if ("ours", "front") in s or ("ours", "side") in s:
        tg = []
        for pose, lim in TARGETS.items():
            v = s.get(("ours", pose), {}).get("dep", float("nan"))
            tg.append(f"{pose} {_f(v, 3)} mm (target <= {lim}: "
                      f"{'met' if np.isfinite(v) and v <= lim else 'MISSED'})")
        lines.append("Targets (issue 4, ours): " + "; ".join(tg))
        floor = [s.get(("ours", pose), {}).get("dep_pitch_only", float("nan")) for pose in TARGETS]
        if np.isfinite(floor).any():
            lines.append(f"The captures' pitch alone costs a method that cannot see it "
                         f"{_f(floor[0], 3)} mm front, {_f(floor[1], 3)} mm side (best offset "
                         "removed; mean over captures; ours with the offset removed: "
                         f"{_f(s.get(('ours', 'front'), {}).get('dep_aligned', float('nan')), 3)} / "
                         f"{_f(s.get(('ours', 'side'), {}).get('dep_aligned', float('nan')), 3)} mm)")
    return "\n".join(lines)


def write_csv(results: list[CaptureErrors], path: str | Path) -> Path:
    """Per-capture errors as CSV (one row per capture and method)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = [asdict(r) | {"pose": r.pose} for r in results]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    return path


def read_csv(path: str | Path) -> list[CaptureErrors]:
    """Per-capture errors written by ``write_csv`` (to merge runs into one table)."""
    from dataclasses import fields

    names = {f.name: f.type for f in fields(CaptureErrors)}
    out = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            kw: dict[str, Any] = {}
            for k, v in r.items():
                if k not in names:
                    continue
                if k in ("name", "view", "method"):
                    kw[k] = v
                elif k == "pixels":
                    kw[k] = int(v)
                else:
                    kw[k] = float(v) if v not in ("", "nan") else float("nan")
            out.append(CaptureErrors(**kw))
    return out
