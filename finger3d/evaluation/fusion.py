"""Evaluation of fused multi-view prints: on synthetic captures (known geometry) and on ds1.

* :func:`synthetic_geometry`: the :class:`finger3d.fusion.ViewGeometry` of synthetic views from
  their truth (camera angle = the view's roll minus the front's, ppi and distance at the axis).
* :func:`position_error`: where each fused-print pixel's skin point really lies on the exact
  rolled print (the truth ``uv`` of the photo pixel it samples) against where the print puts it,
  after the best rigid motion (rotation + translation; the print's origin and in-plane angle are
  free): RMS in mm, and the same after the best similarity (scale free) with that scale.
* :func:`ds1_fusion`: each ds1 finger's fused print against the device print of its other
  capture (NBIS), beside each view's own print and the device's own fusion.
* :func:`synthetic_fusion`: a synthetic three-view set's position error and CL-C figures.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import cv2
import numpy as np

from ..units import MM_PER_INCH, PRINT_PIXEL_MM

__all__ = ["synthetic_geometry", "PositionError", "position_error", "fit_motion", "MatchFigure",
           "match_figure", "Ds1Fusion", "ds1_fusion", "SyntheticFusion", "synthetic_fusion"]


def synthetic_geometry(truths: Sequence, names: Sequence[str] | None = None,
                       perspective: bool = True):
    """ViewGeometry per synthetic view (truth objects with ``meta``; the first is the front)."""
    from ..fusion import ViewGeometry

    out = []
    roll0 = float(truths[0].meta["pose"]["roll_deg"])
    for k, tr in enumerate(truths):
        m = tr.meta
        dist = float(m["pose"]["translation"][2])           # camera to the finger axis, mm
        ppi = float(m["camera"]["focal_px"]) / dist * MM_PER_INCH
        name = names[k] if names else str(m.get("view", k))
        out.append(ViewGeometry(name, float(m["pose"]["roll_deg"]) - roll0, ppi,
                                str(m["pose"].get("tip_direction", "up")),
                                dist if perspective else None))
    return tuple(out)


def fit_motion(src: np.ndarray, dst: np.ndarray, scale: bool = False
               ) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares R (2x2, no reflection), t (2,), s with dst ~ s R src + t; src, dst (N, 2)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, sv, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt))
    r = u @ np.diag([1.0, d]) @ vt
    s = float((sv * [1.0, d]).sum() / (a ** 2).sum()) if scale else 1.0
    return r, md - s * r @ ms, s


@dataclass
class PositionError:
    """Fused print vs the exact rolled coordinates (mm).

    rms_mm: after the best rigid motion; rms_similarity_mm and scale: after the best similarity;
    p95_mm: 95th percentile (rigid); pixels: print pixels compared; per_view_rms_mm: rigid RMS
    of the pixels each view is the main source of.
    """

    rms_mm: float
    p95_mm: float
    rms_similarity_mm: float
    scale: float
    pixels: int
    per_view_rms_mm: dict[str, float]


def position_error(mv, truths: Sequence, margin_px: int = 6) -> PositionError:
    """:class:`PositionError` of ``mv`` (a MultiViewReconstruction) against the truth of its views
    (``truths`` in the order of ``mv.geometry``' names as passed to reconstruct_views). Each
    print pixel is checked through its main source view, ``margin_px`` print px in from the
    print's edge."""
    names = [g.name for g in mv.geometry]
    by_name = dict(zip([v.name for v in mv.views], mv.views))
    truth_of = {}
    for tr in truths:
        truth_of[str(tr.meta.get("view"))] = tr
    inner = cv2.erode(mv.print.mask.astype(np.uint8), np.ones((2 * margin_px + 1,) * 2, np.uint8)) > 0
    src_pts, dst_pts, labels = [], [], []
    for k, name in enumerate(mv.print.view_names):
        vm = by_name[name]
        tr = truth_of.get(name) or truths[names.index(name)]
        sel = inner & (mv.print.source_view == k) & (vm.map_x >= 0)
        if not sel.any():
            continue
        ys, xs = np.nonzero(sel)
        mx, my = vm.map_x[ys, xs], vm.map_y[ys, xs]
        uv = [_sample(tr.uv[i], mx, my) for i in (0, 1)]
        ok = np.isfinite(uv[0]) & np.isfinite(uv[1])
        src_pts.append(np.stack([xs[ok], ys[ok]], 1).astype(np.float64))
        dst_pts.append(np.stack([uv[0][ok], uv[1][ok]], 1).astype(np.float64))
        labels.append(np.full(int(ok.sum()), k))
    src = np.concatenate(src_pts) * PRINT_PIXEL_MM
    dst = np.concatenate(dst_pts) * PRINT_PIXEL_MM
    lab = np.concatenate(labels)
    r, t, _ = fit_motion(src, dst)
    res = np.linalg.norm(src @ r.T + t - dst, axis=1)
    rs, ts, s = fit_motion(src, dst, scale=True)
    res_s = np.linalg.norm(s * src @ rs.T + ts - dst, axis=1)
    per = {mv.print.view_names[k]: float(np.sqrt(np.mean(res[lab == k] ** 2)))
           for k in np.unique(lab)}
    return PositionError(float(np.sqrt(np.mean(res ** 2))), float(np.percentile(res, 95)),
                         float(np.sqrt(np.mean(res_s ** 2))), s, int(res.size), per)


def _sample(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``img`` at points (x, y) px; NaN where any neighbour is NaN/outside."""
    n = x.size
    cols = 1024
    rows = max(-(-n // cols), 1)
    pad = rows * cols - n
    mx = np.concatenate([x.astype(np.float32), np.full(pad, -10, np.float32)]).reshape(rows, cols)
    my = np.concatenate([y.astype(np.float32), np.full(pad, -10, np.float32)]).reshape(rows, cols)
    ok = np.isfinite(img).astype(np.float32)
    kw = dict(interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    out = cv2.remap(np.nan_to_num(img).astype(np.float32), mx, my, **kw).ravel()[:n]
    valid = cv2.remap(ok, mx, my, **kw).ravel()[:n]
    return np.where(valid > 0.999, out, np.nan)


# --------------------------------------------------------------------------------------------
# matching figures of fused prints (ds1 and synthetic three-view sets)
# --------------------------------------------------------------------------------------------
@dataclass
class MatchFigure:
    """Every probe against every reference (NBIS bozorth3); genuine where the fingers agree."""

    median_genuine: float
    eer_percent: float | None   # None without impostor pairs (one finger)
    genuine: list[int]
    impostor_max: int | None

    def to_dict(self) -> dict:
        return {"median_genuine": self.median_genuine, "eer_percent": self.eer_percent,
                "genuine": self.genuine, "impostor_max": self.impostor_max}


def match_figure(probes: Mapping[str, Any], references: Mapping[str, Any]) -> MatchFigure:
    """:class:`MatchFigure` of ``{finger: template}`` probes against ``{finger: template}``
    references (templates of :func:`finger3d.evaluation.matching.extract`)."""
    from . import matching, metrics

    scores = {(f, g): matching.compare(t, r) for f, t in probes.items() for g, r in references.items()}
    gen = [int(s) for (f, g), s in scores.items() if f == g]
    imp = [int(s) for (f, g), s in scores.items() if f != g]
    return MatchFigure(float(np.median(gen)), float(metrics.eer(gen, imp).percent) if imp else None,
                       gen, max(imp) if imp else None)


def _eer_text(m: MatchFigure) -> str:
    return "—" if m.eer_percent is None else f"{m.eer_percent:.2f}%"


@dataclass
class Ds1Fusion:
    """The fused print of each ds1 finger's capture 1 against the device print of capture 2.

    fused: the fused print. views: each view's own print in the fused geometry
    (``mv.view_print``). device: the device print of capture 1 against that of capture 2 (None
    without capture-1 device prints). cpu_s_per_capture: median CPU s of ``reconstruct_views``.
    skipped: {finger: {view: reason}} for views the finger check left out."""

    root: str
    fingers: list[str]
    fused: MatchFigure
    views: dict[str, MatchFigure]
    device: MatchFigure | None
    cpu_s_per_capture: float
    skipped: dict[str, dict[str, str]]

    def to_dict(self) -> dict:
        return {"root": self.root, "fingers": self.fingers, "fused": self.fused.to_dict(),
                "views": {k: v.to_dict() for k, v in self.views.items()},
                "device": self.device.to_dict() if self.device else None,
                "cpu_s_per_capture": self.cpu_s_per_capture, "skipped": self.skipped}

    def markdown(self) -> str:
        rows = [("fused print", self.fused)]
        rows += [(f"{k} alone, fused geometry", v) for k, v in self.views.items()]
        if self.device:
            rows.append(("device print of capture 1 (the device's own fusion)", self.device))
        lines = ["| print of capture 1 vs device print of capture 2 | median genuine | EER | impostor max |",
                 "|---|---|---|---|"]
        lines += [f"| {name} | {m.median_genuine:.1f} | {_eer_text(m)} | {m.impostor_max} |"
                  for name, m in rows]
        return "\n".join(lines)


def _silent_fusion(images, **kw):
    """reconstruct_views with the views' skip warnings kept in ``mv.skipped`` only."""
    import warnings

    from ..fusion import reconstruct_views

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return reconstruct_views(images, **kw)


def ds1_fusion(root, config=None) -> Ds1Fusion:
    """:class:`Ds1Fusion` of the ds1 set in ``root`` (either layout of
    :func:`finger3d.evaluation.protocols.ds1_samples`), fused with ``config`` (a
    :class:`finger3d.fusion.FusionConfig`; None: the default) through the ds1 rig."""
    import time

    from ..fusion import FusionConfig
    from . import matching
    from .protocols import ds1_samples
    from .verification import contact_print

    config = config or FusionConfig()
    samples = ds1_samples(root)
    device = {(s.finger, s.capture): s for s in samples if s.kind == "contact"}
    fingers = sorted({s.finger for s in samples if s.kind == "contactless" and (s.finger, 2) in device})

    def template(sample):
        c = contact_print(sample)
        return matching.extract(c.image, mask=c.mask)

    refs = {f: template(device[(f, 2)]) for f in fingers}
    fused, per_view, cpu, skipped = {}, {}, [], {}
    for f in fingers:
        views = sorted((s for s in samples if s.finger == f and s.kind == "contactless" and s.capture == 1),
                       key=lambda s: s.view)
        t = time.process_time()
        mv = _silent_fusion([s.image for s in views], rig="ds1", config=config)
        cpu.append(time.process_time() - t)
        if mv.skipped:
            skipped[f] = dict(mv.skipped)
        fused[f] = matching.extract(mv.print.image, mask=mv.print.mask)
        for v in mv.views:
            image, mask = mv.view_print(v.name)
            per_view.setdefault(v.name, {})[f] = matching.extract(image, mask=mask)
    first = {f: template(device[(f, 1)]) for f in fingers if (f, 1) in device}
    return Ds1Fusion(str(root), fingers, match_figure(fused, refs),
                     {k: match_figure(t, refs) for k, t in per_view.items()},
                     match_figure(first, refs) if len(first) == len(fingers) else None,
                     float(np.median(cpu)), skipped)


@dataclass
class SyntheticFusion:
    """Fused prints of a synthetic three-view set against the truth and the contact prints.

    position_error_mm / similarity_mm: medians over the fingers of :func:`position_error`'s RMS
    (rigid / similarity fit). cl_c: {print: MatchFigure} of the fused print, the oracle's
    single-view front unwarp (true shape, ellipsoidal) and the exact unwarp of the front (truth
    uv), each against every finger's contact print. skipped: {finger: why} of the fingers the
    fusion refused (e.g. a front view without ridges); the figures are over the others."""

    fingers: int
    position_error_mm: float
    similarity_mm: float
    per_finger_mm: list[float]
    cl_c: dict[str, MatchFigure]
    cpu_s_per_capture: float
    skipped: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"fingers": self.fingers, "position_error_rms_mm": self.position_error_mm,
                "position_error_rms_similarity_mm": self.similarity_mm,
                "per_finger_rms_mm": self.per_finger_mm, "cpu_s_per_capture": self.cpu_s_per_capture,
                "cl_c": {k: v.to_dict() for k, v in self.cl_c.items()}, "skipped": self.skipped}

    def markdown(self) -> str:
        lines = ["| | value |", "|---|---|",
                 f"| fused position error vs the exact rolled print, rigid fit (median of {self.fingers}) "
                 f"| {self.position_error_mm:.3f} mm RMS (similarity fit {self.similarity_mm:.3f}) |"]
        names = {"fused": "fused print", "oracle": "oracle single-view front unwarp (true shape)",
                 "exact": "exact unwarp of the front (truth uv)"}
        lines += [f"| CL-C, {names.get(k, k)} vs contact print | median genuine {m.median_genuine:.1f}, "
                  f"EER {_eer_text(m)} |" for k, m in self.cl_c.items()]
        lines.append(f"| CPU per three-view capture | {self.cpu_s_per_capture:.2f} s |")
        lines += [f"| finger {f} left out | {why} |" for f, why in sorted(self.skipped.items())]
        return "\n".join(lines)


def synthetic_fusion(samples: Sequence, views: Sequence[str] = ("front", "right", "left"),
                     oracle: bool = True, config=None) -> SyntheticFusion:
    """:class:`SyntheticFusion` of synthetic samples (``finger3d.evaluation.protocols.Sample``
    with truth; capture 0 of ``views`` per finger, the front first, and one contact print),
    fused with ``config`` (a :class:`finger3d.fusion.FusionConfig`; None: the default)."""
    import time

    from ..errors import NoFingerError
    from ..fusion import FusionConfig
    from . import matching
    from .verification import OracleSource, TruthUvSource, contact_print, load_truth

    by_finger: dict[str, dict] = {}
    for s in samples:
        if s.kind == "contact":
            by_finger.setdefault(s.finger, {})["contact"] = s
        elif s.capture == 0 and s.view in views:
            by_finger.setdefault(s.finger, {})[s.view] = s
    fingers = sorted(f for f, d in by_finger.items() if "contact" in d and all(v in d for v in views))
    if not fingers:
        from ..errors import ConfigError
        raise ConfigError(f"no finger with views {', '.join(views)} (capture 0) and a contact print")
    refs, prints, errs, sim, cpu = {}, {"fused": {}, "oracle": {}, "exact": {}}, [], [], []
    skipped: dict[str, str] = {}
    for f in fingers:
        d = by_finger[f]
        truths = [load_truth(d[v].truth) for v in views]
        t = time.process_time()
        try:
            mv = _silent_fusion([d[v].image for v in views], geometry=synthetic_geometry(truths, views),
                                config=config or FusionConfig())
        except NoFingerError as exc:
            skipped[f] = str(exc)
            continue
        cpu.append(time.process_time() - t)
        c = contact_print(d["contact"])
        refs[f] = matching.extract(c.image, mask=c.mask)
        pe = position_error(mv, truths)
        errs.append(pe.rms_mm)
        sim.append(pe.rms_similarity_mm)
        prints["fused"][f] = matching.extract(mv.print.image, mask=mv.print.mask)
        front = d[views[0]]
        if oracle:
            o = OracleSource(true_ppi=True)(front, ["ellipsoidal"])["ellipsoidal"]
            prints["oracle"][f] = matching.extract(o.image, mask=o.mask)
        x = TruthUvSource()(front, ["exact"])["exact"]
        prints["exact"][f] = matching.extract(x.image, mask=x.mask)
    if not errs:
        raise NoFingerError(f"no finger could be fused: {skipped}")
    return SyntheticFusion(len(errs), float(np.median(errs)), float(np.median(sim)), errs,
                           {k: match_figure(t, refs) for k, t in prints.items() if t},
                           float(np.median(cpu)), skipped)
