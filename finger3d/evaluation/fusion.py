"""Evaluation of fused multi-view prints on synthetic captures (known geometry).

* :func:`synthetic_geometry`: the :class:`finger3d.fusion.ViewGeometry` of synthetic views from
  their truth (camera angle = the view's roll minus the front's, ppi and distance at the axis).
* :func:`position_error`: where each fused-print pixel's skin point really lies on the exact
  rolled print (the truth ``uv`` of the photo pixel it samples) against where the print puts it,
  after the best rigid motion (rotation + translation; the print's origin and in-plane angle are
  free): RMS in mm, and the same after the best similarity (scale free) with that scale.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from ..units import MM_PER_INCH, PRINT_PIXEL_MM

__all__ = ["synthetic_geometry", "PositionError", "position_error", "fit_motion"]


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
