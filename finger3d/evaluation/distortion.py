"""Residual (non-rigid) distortion between two aligned prints: a dense displacement field.

Frame: the reference print's pixels at 500 ppi (x = column, y = row, origin top-left); one
pixel is ``PRINT_PIXEL_MM`` = 0.0508 mm. A displacement field ``d`` is float32 (2, H, W) =
(dx, dy) in px: the reference pixel y shows the same skin as the point ``y + d(y)`` of the
*moving* (aligned) print; NaN outside the overlap.

- :func:`displacement_field`: optical flow (scikit-image TV-L1, refined by Lucas-Kanade) on the
  band-passed, locally normalised prints (:func:`finger3d.evaluation.alignment.band_pass`), so
  that the brightness and contrast of the two captures do not matter, then a masked Gaussian
  smoothing. Optical flow on ridges resolves displacements up to about half a ridge period
  (~5 px) beyond which a ridge can lock onto its neighbour, so the prints must be aligned first.
- :func:`split_similarity`: the least-squares similarity part of a field and the residual.
- :func:`heatmap_rgb`: a colour picture of a map in mm with a colour bar and its labels.
"""
from __future__ import annotations

from typing import Literal

import cv2
import numpy as np

from ..units import PRINT_PIXEL_MM
from .alignment import Similarity, band_pass, fit_similarity

FlowMethod = Literal["tvl1+ilk", "tvl1", "ilk"]
FLOW_METHODS = ("tvl1+ilk", "tvl1", "ilk")


def _masked_gauss(values: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    w = mask.astype(np.float32)
    num = cv2.GaussianBlur(np.where(mask, values, 0.0).astype(np.float32), (0, 0), sigma)
    den = cv2.GaussianBlur(w, (0, 0), sigma)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(mask, num / den, np.nan).astype(np.float32)


def displacement_field(reference: np.ndarray, moving: np.ndarray, mask: np.ndarray, *,
                       method: FlowMethod = "tvl1+ilk", smoothing_sigma_px: float = 3.0,
                       margin_px: int = 16, tvl1_params: dict | None = None) -> np.ndarray:
    """Dense displacement (dx, dy) px from ``reference`` to ``moving`` inside ``mask``.

    ``reference`` and ``moving``: same-shape grey prints, ridges of the same polarity, NaN
    allowed outside ``mask`` (bool, the overlap). ``method``:

    - ``"tvl1+ilk"`` (default): ``optical_flow_tvl1`` at half resolution (robust, captures the
      large-scale field), then Lucas-Kanade (:func:`lucas_kanade`, radius 7 px, one scale) on
      the print warped by it, its correction clipped to +-2 px and smoothed, composed with the
      first field. TV-L1 alone under-fits smooth strains (a radial swelling); Lucas-Kanade alone
      is unstable where real prints are faint (fields of several mm). On the known warps of
      tests/test_compare.py: 0.015 / 0.023 mm RMS error (sinusoid / swelling), against tvl1
      0.023 / 0.048 and ilk 0.018 / 0.018 (but ilk alone gave 0.4-0.8 mm RMS with outliers up
      to 8 mm on the real ds1 pair where this gives 0.17-0.24 mm, max 0.8); about 0.9 CPU-s
      at ~500x700 (1.2 with scikit-image's pyramidal ``optical_flow_ilk`` as the refinement,
      whose fields differ from these by 0.02-0.04 mm RMS on four ds1 pairs);
    - ``"tvl1"``: ``optical_flow_tvl1`` alone (half resolution);
    - ``"ilk"``: ``optical_flow_ilk`` alone (radius 7 px, 3 warps).

    ``tvl1_params`` override the TV-L1 settings of ``_tvl1`` (attachment 2, 5 warps, 10
    iterations, half resolution: chosen on the known warps; a larger attachment fits noise).
    Returns float32 (2, H, W), NaN outside ``mask``; the flow is
    computed on the bounding box of the mask plus ``margin_px``.
    """
    from skimage.registration import optical_flow_ilk

    m = np.asarray(mask, bool)
    out = np.full((2,) + m.shape, np.nan, np.float32)
    if not m.any():
        return out
    ys, xs = np.nonzero(m)
    y0, y1 = max(0, ys.min() - margin_px), min(m.shape[0], ys.max() + 1 + margin_px)
    x0, x1 = max(0, xs.min() - margin_px), min(m.shape[1], xs.max() + 1 + margin_px)
    box = (slice(y0, y1), slice(x0, x1))
    ref = band_pass(np.asarray(reference)[box], m[box])
    mov = band_pass(np.asarray(moving)[box], m[box])
    if method not in FLOW_METHODS:
        raise ValueError(f"unknown flow method {method!r} ({', '.join(FLOW_METHODS)})")
    if method == "ilk":
        v_row, v_col = optical_flow_ilk(ref, mov, radius=7, num_warp=3)
    else:
        v_row, v_col = _tvl1(ref, mov, **(tvl1_params or {}))
        if method == "tvl1+ilk":
            v_row, v_col = _refine_ilk(ref, mov, v_row, v_col)
    if smoothing_sigma_px > 0:
        v_row = _masked_gauss(v_row, m[box], smoothing_sigma_px)
        v_col = _masked_gauss(v_col, m[box], smoothing_sigma_px)
    out[0][box] = v_col
    out[1][box] = v_row
    out[:, ~m] = np.nan
    return out


def _tvl1(ref: np.ndarray, mov: np.ndarray, attachment: float = 2.0, tightness: float = 0.3,
          num_warp: int = 5, num_iter: int = 10, downscale: int = 2, prefilter: bool = False
          ) -> tuple[np.ndarray, np.ndarray]:
    """TV-L1 flow (row, col components, px of the input), optionally computed ``downscale``
    times smaller (the ridge band survives a factor 2: a 10 px period becomes 5 px)."""
    from skimage.registration import optical_flow_tvl1

    if downscale > 1:
        h, w = ref.shape
        size = (max(8, w // downscale), max(8, h // downscale))
        r = cv2.resize(ref, size, interpolation=cv2.INTER_AREA)
        m = cv2.resize(mov, size, interpolation=cv2.INTER_AREA)
        vr, vc = optical_flow_tvl1(r, m, attachment=attachment, tightness=tightness,
                                   num_warp=num_warp, num_iter=num_iter, tol=1e-3, prefilter=prefilter)
        fy, fx = h / size[1], w / size[0]
        vr = cv2.resize(vr.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) * fy
        vc = cv2.resize(vc.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) * fx
        return vr, vc
    return optical_flow_tvl1(ref, mov, attachment=attachment, tightness=tightness,
                             num_warp=num_warp, num_iter=num_iter, tol=1e-3, prefilter=prefilter)


def lucas_kanade(ref: np.ndarray, mov: np.ndarray, radius: int = 7, num_warp: int = 2
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Iterative Lucas-Kanade flow (row, col components, px) from ``ref`` to ``mov`` at one
    scale: the reference pixel y matches ``mov`` at y + v(y). Each of ``num_warp`` passes warps
    ``mov`` by the current flow and solves, per pixel, the 2x2 normal equations of the linearised
    brightness constancy summed over a (2 ``radius`` + 1)^2 box, in closed form (badly conditioned
    pixels get 0). The same solver as scikit-image's ``optical_flow_ilk`` without its image
    pyramid (a refinement moves a pixel by a couple of px at most) and about 3x faster on a
    500 ppi print (vectorised OpenCV box filters instead of a batched ``numpy.linalg.solve``)."""
    r = np.asarray(ref, np.float32)
    m = np.asarray(mov, np.float32)
    h, w = r.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    size = (2 * radius + 1, 2 * radius + 1)

    def box(a: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(a, -1, size, normalize=True, borderType=cv2.BORDER_REFLECT)

    v_row = np.zeros((h, w), np.float32)
    v_col = np.zeros((h, w), np.float32)
    for _ in range(num_warp):
        warped = cv2.remap(m, xx + v_col, yy + v_row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        g_row, g_col = np.gradient(warped)
        err = g_row * v_row + g_col * v_col + r - warped
        a_rr, a_cc, a_rc = box(g_row * g_row), box(g_col * g_col), box(g_row * g_col)
        b_r, b_c = box(g_row * err), box(g_col * err)
        det = a_rr * a_cc - a_rc * a_rc
        ok = np.abs(det) >= 1e-14
        det = np.where(ok, det, 1.0)
        v_row = np.where(ok, (a_cc * b_r - a_rc * b_c) / det, 0.0).astype(np.float32)
        v_col = np.where(ok, (a_rr * b_c - a_rc * b_r) / det, 0.0).astype(np.float32)
    return v_row, v_col


def _refine_ilk(ref: np.ndarray, mov: np.ndarray, v_row: np.ndarray, v_col: np.ndarray,
                clip_px: float = 2.0, sigma_px: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Refine a flow by Lucas-Kanade (:func:`lucas_kanade`) on the moving image warped by it:
    the correction d (clipped to +-``clip_px``, Gaussian-smoothed) and the composition
    y -> y + d -> v(y + d)."""
    h, w = ref.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    vr, vc = v_row.astype(np.float32), v_col.astype(np.float32)
    warped = cv2.remap(mov, xx + vc, yy + vr, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    dr, dc = lucas_kanade(ref, warped, radius=7, num_warp=2)
    dr = cv2.GaussianBlur(np.clip(dr, -clip_px, clip_px).astype(np.float32), (0, 0), sigma_px)
    dc = cv2.GaussianBlur(np.clip(dc, -clip_px, clip_px).astype(np.float32), (0, 0), sigma_px)
    vr2 = cv2.remap(vr, xx + dc, yy + dr, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    vc2 = cv2.remap(vc, xx + dc, yy + dr, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return dr + vr2, dc + vc2


def split_similarity(field: np.ndarray, mask: np.ndarray, step_px: int = 4
                     ) -> tuple[Similarity, np.ndarray]:
    """Split a displacement field into its least-squares similarity and the residual.

    Fits ``C`` with ``y + d(y) ~ C(y)`` over the mask (every ``step_px``-th pixel) and returns
    ``(C, r)`` where ``r = d - (C(y) - y)`` (float32 (2, H, W) px, NaN outside the mask): the
    part of the distortion that no similarity explains.
    """
    m = np.asarray(mask, bool) & np.all(np.isfinite(field), axis=0)
    if m.sum() < 3:
        return Similarity.identity(), np.full_like(field, np.nan, dtype=np.float32)
    yy, xx = np.mgrid[0:m.shape[0], 0:m.shape[1]].astype(np.float64)
    sub = np.zeros_like(m)
    sub[::step_px, ::step_px] = True
    sel = m & sub if (m & sub).sum() >= 3 else m
    src = np.stack([xx[sel], yy[sel]], 1)
    dst = src + np.stack([field[0][sel], field[1][sel]], 1)
    c = fit_similarity(src, dst)
    lin, t = c.matrix[:, :2], c.matrix[:, 2]
    fit_x = lin[0, 0] * xx + lin[0, 1] * yy + t[0] - xx
    fit_y = lin[1, 0] * xx + lin[1, 1] * yy + t[1] - yy
    res = np.stack([field[0] - fit_x, field[1] - fit_y]).astype(np.float32)
    res[:, ~m] = np.nan
    return c, res


def magnitude_mm(field_px: np.ndarray) -> np.ndarray:
    """|d| in mm (500 ppi: 0.0508 mm per px), NaN where the field is."""
    return (np.hypot(field_px[0], field_px[1]) * PRINT_PIXEL_MM).astype(np.float32)


def rms_and_p90(values: np.ndarray) -> tuple[float, float]:
    """Root mean square and 90th percentile of the finite values (NaN, NaN if none)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    return float(np.sqrt(np.mean(v ** 2))), float(np.percentile(v, 90))


# ----------------------------------------------------------------------------- rendering
def _nice_max(x: float) -> float:
    """The smallest of 1, 2, 2.5, 5 x 10^k at or above ``x``."""
    if not np.isfinite(x) or x <= 0:
        return 1.0
    e = 10.0 ** np.floor(np.log10(x))
    for f in (1.0, 2.0, 2.5, 5.0, 10.0):
        if f * e >= x - 1e-12:
            return float(f * e)
    return float(10 * e)


def heatmap_rgb(values_mm: np.ndarray, background: np.ndarray | None = None, *,
                vmax_mm: float | None = None, title: str | None = None,
                unit: str = "mm", colormap: int = cv2.COLORMAP_TURBO) -> np.ndarray:
    """An (H, W + bar) RGB uint8 picture of a map: colour where finite, the ``background``
    print (grey, [0, 1]) faded elsewhere, a colour bar from 0 (or the map's minimum when
    negative) to ``vmax_mm`` (default: a round number above the 99th percentile) with labels,
    and an optional ``title`` line above."""
    v = np.asarray(values_mm, np.float32)
    finite = np.isfinite(v)
    lo = float(np.nanmin(v)) if finite.any() else 0.0
    vmin = min(0.0, lo)
    if vmin < 0:
        vmin = -_nice_max(-vmin)
    vmax = vmax_mm if vmax_mm is not None else _nice_max(
        float(np.percentile(v[finite], 99)) if finite.any() else 1.0)
    vmax = max(vmax, vmin + 1e-6)
    h, w = v.shape
    norm = np.clip((np.nan_to_num(v, nan=vmin) - vmin) / (vmax - vmin), 0, 1)
    colour = cv2.applyColorMap((norm * 255).astype(np.uint8), colormap)[..., ::-1]
    if background is None:
        base = np.full((h, w), 235, np.uint8)
    else:
        bgi = np.nan_to_num(np.asarray(background, np.float32), nan=1.0)
        base = (150 + 105 * np.clip(bgi, 0, 1)).astype(np.uint8)
    img = np.repeat(base[..., None], 3, axis=2)
    img[finite] = colour[finite]
    # colour bar on the right with five labels
    bar_w, pad, top, label_w = 16, 8, 16, 60
    bar_h = max(h - top - pad, 20)
    ramp = np.linspace(1, 0, bar_h)[:, None].repeat(bar_w, 1)
    bar = cv2.applyColorMap((ramp * 255).astype(np.uint8), colormap)[..., ::-1]
    panel = np.full((max(h, top + bar_h + pad), bar_w + label_w + 2 * pad, 3), 255, np.uint8)
    panel[top:top + bar_h, pad:pad + bar_w] = bar
    cv2.putText(panel, unit, (pad, 11), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    for k in range(5):
        frac = k / 4
        yv = int(top + (1 - frac) * (bar_h - 1))
        val = vmin + frac * (vmax - vmin)
        cv2.putText(panel, f"{val:.3g}", (pad + bar_w + 4, yv + 4),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    if panel.shape[0] > h:
        img = np.vstack([img, np.full((panel.shape[0] - h, w, 3), 255, np.uint8)])
    out = np.hstack([img, panel])
    if title:
        strip = np.full((18, out.shape[1], 3), 255, np.uint8)
        cv2.putText(strip, title, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        out = np.vstack([strip, out])
    return np.ascontiguousarray(out)
