"""Classical ridge orientation and ridge period estimators (vectorised, OpenCV on hot paths).

Shared by preprocessing (the scale estimate), the baselines and the checks (``period_spread`` is
the ground-truth-free figure used to judge an unwarping on real photos).

Frames and units: every function works in the pixel frame of the image it is given, (row, col)
indexing, x = column, y = row, origin top-left. Periods are in pixels of that frame.
Orientation is the *ridge* direction in degrees in [0, 180), measured from +x and
counter-clockwise **as seen on screen** (y pointing up): a ridge that runs to the upper right of
the screen has orientation 45 deg, a horizontal ridge 0 deg, a vertical ridge 90 deg.

Estimators
----------
- ``orientation_field``: gradient structure tensor, Gaussian-averaged in the doubled-angle space.
- ``block_spectra`` / ``ridge_period_map``: local Fourier (short-time Fourier) estimate: on
  overlapping Gaussian-windowed blocks, the peak of the power spectrum inside the admissible
  frequency band, located to sub-bin precision by a parabola through the log power.
- ``xsignature_period``: Hong, Wan and Jain (1998): in an oriented window across the ridges, the
  column means (the "x-signature") and the mean distance between its consecutive extrema.
- ``mean_ridge_period``: a robust mean of the local periods inside a region (a disk or a mask).
- ``period_spread``: coefficient of variation of the local period inside a mask.

Example
-------
>>> import numpy as np
>>> yy, xx = np.mgrid[0:128, 0:128]
>>> img = 0.5 + 0.5 * np.cos(2 * np.pi * xx / 8.0)        # vertical ridges, period 8 px
>>> round(mean_ridge_period(img.astype(np.float32), None), 1)
8.0
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import scipy.fft as sp_fft

__all__ = [
    "BlockSpectra",
    "block_spectra",
    "coarse_ridge_period",
    "mean_ridge_period",
    "orientation_field",
    "autocorrelation_period",
    "period_spread",
    "ridge_period_map",
    "xsignature_period",
]

DEFAULT_MIN_PERIOD_PX = 3.0
DEFAULT_MAX_PERIOD_PX = 40.0


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def _as_float(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2:
        raise ValueError(f"expected a 2D grey image, got shape {img.shape}")
    return img


def _as_mask(mask: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    if mask is None:
        return np.ones(shape, bool)
    m = np.asarray(mask).astype(bool)
    if m.shape != shape:
        raise ValueError(f"mask shape {m.shape} differs from image shape {shape}")
    return m


def _region_mask(shape: tuple[int, int], mask: np.ndarray | None,
                 region: np.ndarray | tuple[float, float, float] | None) -> np.ndarray:
    """Boolean region: ``mask`` AND ``region`` (a bool array or a disk (cx, cy, radius) in px)."""
    m = _as_mask(mask, shape)
    if region is None:
        return m
    if isinstance(region, np.ndarray) and region.shape == shape:
        return m & region.astype(bool)
    cx, cy, r = (float(v) for v in region)
    yy, xx = np.ogrid[0:shape[0], 0:shape[1]]
    return m & (((xx - cx) ** 2 + (yy - cy) ** 2) <= r * r)


def _normalise(img: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Zero mean, unit std inside the mask; zero outside (keeps the mask edge out of spectra)."""
    vals = img[mask]
    if vals.size == 0:
        return np.zeros_like(img)
    std = float(vals.std())
    out = (img - float(vals.mean())) / (std if std > 1e-12 else 1.0)
    out[~mask] = 0.0
    return out.astype(np.float32, copy=False)


def _gauss(img: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return img
    return cv2.GaussianBlur(img, (0, 0), sigmaX=float(sigma), sigmaY=float(sigma),
                            borderType=cv2.BORDER_REFLECT)


def _masked_smooth(values: np.ndarray, weights: np.ndarray, sigma: float) -> np.ndarray:
    """Normalised convolution: Gaussian average of ``values`` with ``weights`` (0 = missing)."""
    v = np.where(weights > 0, values, 0.0).astype(np.float32)
    w = weights.astype(np.float32)
    num = _gauss(v * w, sigma)
    den = _gauss(w, sigma)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    out[den <= 1e-6] = np.nan
    return out


def _parabola(lm: np.ndarray, l0: np.ndarray, lp: np.ndarray) -> np.ndarray:
    """Sub-sample offset in [-0.5, 0.5] of the vertex of the parabola through three samples."""
    den = lm - 2.0 * l0 + lp
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.where(den < 0, 0.5 * (lm - lp) / den, 0.0)
    return np.clip(np.nan_to_num(d), -0.5, 0.5)


def _background(profile: np.ndarray, radius_bins: np.ndarray, lo: float, hi: float,
                whitening: float | None, return_slope: bool = False):
    """Smooth background power at ``radius_bins`` from a mean radial ``profile`` (per bin).

    ``whitening`` None: a power law A * k^s fitted in log-log to the profile between bins
    ``lo`` and ``hi``, robustly (the ridge bump is left out by keeping the lower 60% of the
    residuals, four passes). A number: the fixed law k^-whitening.
    """
    k = np.maximum(radius_bins, 0.5)
    if whitening is not None:
        bg = (k ** -float(whitening)).astype(np.float32)
        return (bg, -float(whitening)) if return_slope else bg
    ks = np.arange(max(int(np.floor(lo)), 1), min(int(np.ceil(hi)), profile.size - 1) + 1)
    ok = profile[ks] > 0
    ks = ks[ok]
    if ks.size < 3:
        bg = np.ones_like(k, dtype=np.float32)
        return (bg, 0.0) if return_slope else bg
    lx, ly = np.log(ks.astype(float)), np.log(profile[ks])
    keep = np.ones(ks.size, bool)
    slope = intercept = 0.0
    for _ in range(4):
        slope, intercept = _line_fit(lx[keep], ly[keep])
        keep = _at_most_quantile(ly - (slope * lx + intercept), 0.6)
    bg = np.exp(slope * np.log(k) + intercept).astype(np.float32)
    return (bg, float(slope)) if return_slope else bg


def _line_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares line y = slope x + intercept (``np.polyfit(x, y, 1)`` in closed form, to
    float rounding, without its SVD)."""
    dx = x - x.mean()
    slope = float(dx @ (y - y.mean()) / (dx @ dx)) if dx.size > 1 and (dx @ dx) > 0 else 0.0
    return slope, float(y.mean() - slope * x.mean())


def _at_most_quantile(values: np.ndarray, q: float) -> np.ndarray:
    """``values <= np.quantile(values, q)`` (linear interpolation between the order
    statistics), from one sort of a short 1D array."""
    v = np.sort(values)
    pos = q * (v.size - 1)
    i = int(np.floor(pos))
    j = min(i + 1, v.size - 1)
    return values <= v[i] + (v[j] - v[i]) * (pos - i)


def _even(n: float) -> int:
    return int(2 * max(1, round(n / 2.0)))


# --------------------------------------------------------------------------------------------
# orientation
# --------------------------------------------------------------------------------------------
def orientation_field(image: np.ndarray, mask: np.ndarray | None = None,
                      gradient_sigma_px: float = 1.0, smoothing_sigma_px: float = 7.0,
                      return_coherence: bool = False):
    """Ridge orientation map from the gradient structure tensor.

    Parameters
    ----------
    image : 2D float array (any range), ridges dark or bright.
    mask : bool array, optional. Pixels outside get NaN; they do not contribute to the average.
    gradient_sigma_px : Gaussian pre-smoothing of the image before the Sobel derivatives (px).
    smoothing_sigma_px : Gaussian averaging of the tensor (px); about one ridge period.
    return_coherence : also return the coherence in [0, 1] (1 = perfectly oriented).

    Returns
    -------
    orientation : float32 (H, W), degrees in [0, 180) from +x, counter-clockwise as seen on screen
        (y up); NaN outside the mask. ``(orientation, coherence)`` if ``return_coherence``.
    """
    img = _as_float(image)
    m = _as_mask(mask, img.shape)
    g = _gauss(img, gradient_sigma_px)
    gx = cv2.Scharr(g, cv2.CV_32F, 1, 0)
    gy = cv2.Scharr(g, cv2.CV_32F, 0, 1)
    w = m.astype(np.float32)
    jxx = _gauss(gx * gx * w, smoothing_sigma_px)
    jyy = _gauss(gy * gy * w, smoothing_sigma_px)
    jxy = _gauss(gx * gy * w, smoothing_sigma_px)
    # dominant gradient direction in image coordinates (y down), doubled-angle average
    theta_grad = 0.5 * np.arctan2(2.0 * jxy, jxx - jyy)
    # ridge = perpendicular to the gradient; flip the sign to go from y-down to y-up (screen CCW)
    ridge_img = theta_grad + np.pi / 2.0
    orient = np.mod(-np.degrees(ridge_img), 180.0).astype(np.float32)
    orient[orient >= 180.0] = 0.0
    orient[~m] = np.nan
    if not return_coherence:
        return orient
    with np.errstate(invalid="ignore", divide="ignore"):
        coh = np.sqrt((jxx - jyy) ** 2 + 4.0 * jxy ** 2) / (jxx + jyy)
    coh = np.nan_to_num(coh, nan=0.0).astype(np.float32)
    coh[~m] = np.nan
    return orient, coh


# --------------------------------------------------------------------------------------------
# local Fourier period
# --------------------------------------------------------------------------------------------
@dataclass
class BlockSpectra:
    """Per-block local-Fourier estimates on a regular grid of block centres.

    ``centres_x`` / ``centres_y`` are the block-centre coordinates (px) of the grid columns /
    rows; the arrays are (n_rows, n_cols) and NaN where a block was not analysed (outside the
    mask). ``period`` px; ``orientation`` deg (screen CCW, ridge direction); ``quality`` in
    [0, 1]: the share of the in-band power that lies near the peak (ridge clarity).
    """

    centres_x: np.ndarray
    centres_y: np.ndarray
    block_px: int
    step_px: int
    period: np.ndarray
    orientation: np.ndarray
    quality: np.ndarray


def block_spectra(image: np.ndarray, mask: np.ndarray | None = None, block_px: int = 32,
                  step_px: int | None = None,
                  min_period_px: float = DEFAULT_MIN_PERIOD_PX,
                  max_period_px: float = DEFAULT_MAX_PERIOD_PX,
                  min_coverage: float = 0.5, whitening: float | None = None,
                  octave_ratio: float = 0.35,
                  peak_refine: Literal["excess", "whitened"] = "excess") -> BlockSpectra:
    """Local Fourier analysis on overlapping blocks (all blocks in one batched FFT).

    Each block of ``block_px`` x ``block_px`` px whose mask coverage is at least ``min_coverage``
    is normalised, multiplied by a Gaussian window (sigma = block/5) and Fourier transformed; the
    peak of the power spectrum between the frequencies 1/max_period and 1/min_period gives the
    local period (1 / radial frequency) and orientation (perpendicular to the wave vector).
    ``whitening``: None = divide by a power law fitted to the mean spectrum, a number = by
    |f|^-whitening. ``octave_ratio``: take half the peak's wave vector (the fundamental) when
    its power is at least this share of the peak's (0 = never).
    """
    img = _as_float(image)
    m = _as_mask(mask, img.shape)
    b = _even(block_px)
    step = int(step_px) if step_px else max(1, b // 2)
    h, w = img.shape
    if h < b or w < b:
        b = _even(min(h, w) - 1)
        step = max(1, b // 2)
    norm = _normalise(img, m)
    ys = np.arange(0, h - b + 1, step)
    xs = np.arange(0, w - b + 1, step)
    cov_img = cv2.blur(m.astype(np.float32), (b, b), borderType=cv2.BORDER_CONSTANT)
    cov = cov_img[ys[:, None] + b // 2, xs[None, :] + b // 2]
    sel_r, sel_c = np.nonzero(cov >= min_coverage)
    shape = (ys.size, xs.size)
    period = np.full(shape, np.nan, np.float32)
    orient = np.full(shape, np.nan, np.float32)
    quality = np.full(shape, np.nan, np.float32)
    out = BlockSpectra(xs + b / 2.0, ys + b / 2.0, b, step, period, orient, quality)
    if sel_r.size == 0:
        return out
    windows = np.lib.stride_tricks.sliding_window_view(norm, (b, b))
    patches = windows[ys[sel_r], xs[sel_c]].astype(np.float32)          # (n, b, b)
    patches -= patches.mean(axis=(1, 2), keepdims=True)
    g1 = np.exp(-0.5 * ((np.arange(b) - (b - 1) / 2.0) / (b / 5.0)) ** 2).astype(np.float32)
    patches *= g1[:, None] * g1[None, :]
    spec = sp_fft.rfft2(patches)                                         # (n, b, b/2+1)
    nh = spec.shape[2]
    fyv = np.fft.fftfreq(b)                                               # cycles / px
    fxv = np.arange(nh) / b
    fr = np.hypot(fyv[:, None], fxv[None, :])
    power = (spec.real ** 2 + spec.imag ** 2).astype(np.float32)
    # whitening: divide by the smooth background spectrum (a power law in |f|, fitted to the
    # blocks' mean radial profile, or |f|^-whitening) so that the steep fall-off of shading
    # and the flat floor of sensor noise cannot beat the ridge peak
    rings = np.rint(fr * b).astype(int)
    prof = np.bincount(rings.ravel(), weights=power.mean(axis=0).ravel()) / \
        np.maximum(np.bincount(rings.ravel()), 1)
    bg, slope = _background(prof, fr * b, b / max_period_px, b / min_period_px, whitening,
                            return_slope=True)
    excess = np.maximum(power - bg[None], 0.0) if peak_refine == "excess" else None
    power /= bg[None]
    band = (fr >= 1.0 / max_period_px) & (fr <= 1.0 / min_period_px)
    half = band & ((fxv[None, :] > 0) | (fyv[:, None] > 0))              # one of +-k
    flat = np.where(half[None], power, 0.0).reshape(power.shape[0], -1).argmax(axis=1)
    ky, kx = np.unravel_index(flat, (b, nh))
    n = np.arange(flat.size)
    # neighbours: ky wraps; kx - 1 at kx = 0 is the conjugate-symmetric (-ky, 1)
    l0 = np.log(power[n, ky, kx] + 1e-20)
    lym = np.log(power[n, (ky - 1) % b, kx] + 1e-20)
    lyp = np.log(power[n, (ky + 1) % b, kx] + 1e-20)
    kxm = np.abs(kx - 1)
    kym_for_x = np.where(kx == 0, (-ky) % b, ky)
    lxm = np.log(power[n, kym_for_x, kxm] + 1e-20)
    lxp = np.log(power[n, ky, np.minimum(kx + 1, nh - 1)] + 1e-20)
    fy = (fyv[ky] * b + _parabola(lym, l0, lyp)) / b
    fx = (kx + _parabola(lxm, l0, lxp)) / b
    if octave_ratio > 0:
        # octave errors: a peak that is the 2nd harmonic of a non-sinusoidal ridge profile (or
        # of pores along the ridges) has its fundamental at half the wave vector; take that when
        # its (whitened) power is at least octave_ratio x the peak's and it is in band
        hy, hx = fy * b / 2.0, fx * b / 2.0                      # half wave vector, bins
        sub = _bilinear_power(power, hy, hx, b)
        fh = np.hypot(hx, hy) / b
        use = (sub >= octave_ratio * power[n, ky, kx]) & (fh >= 1.0 / max_period_px)
        fy, fx = np.where(use, fy / 2.0, fy), np.where(use, fx / 2.0, fx)
    if peak_refine == "excess":
        fy, fx = _refine_excess(excess, fy * b, fx * b, b)
        fy, fx = fy / b, fx / b
        slope = 0.0                                  # no whitening shift to undo
    freq = np.hypot(fx, fy)
    # the whitening k^-slope shifts the log-parabola vertex of a window-smoothed peak outwards by
    # -slope * sigma_k^2 / k (sigma_k: spectral width of the Gaussian window, in bins); undo it
    sigma_k2 = 0.5 * (5.0 / (2.0 * np.pi)) ** 2      # variance of the power peak, bins^2
    with np.errstate(invalid="ignore", divide="ignore"):
        kr = freq * b
        shrink = np.where(kr > 0, np.clip(1.0 + slope * sigma_k2 / np.maximum(kr, 1e-6) ** 2,
                                          0.5, 1.0), 1.0)
    fx, fy, freq = fx * shrink, fy * shrink, freq * shrink
    # quality: power within about one bin of the peak over the in-band power
    band_power = np.where(band[None], power, 0.0).sum(axis=(1, 2))
    peak_power = _power_near_peak(power, band, fy, fx, fyv, fxv)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.where(band_power > 0, peak_power / band_power, 0.0)
        p = np.where(freq > 0, 1.0 / freq, np.nan)
    # wave vector (fx, fy) in image coords (y down); ridge direction is perpendicular to it
    ridge_img = np.arctan2(fy, fx) + np.pi / 2.0
    o = np.mod(-np.degrees(ridge_img), 180.0)
    period[sel_r, sel_c] = np.clip(p, min_period_px, max_period_px)
    orient[sel_r, sel_c] = o
    quality[sel_r, sel_c] = q
    return out


def _power_near_peak(power: np.ndarray, band: np.ndarray, fy: np.ndarray, fx: np.ndarray,
                     fyv: np.ndarray, fxv: np.ndarray) -> np.ndarray:
    """Each block's in-band power (rfft layout (n, b, b/2+1)) at the bins within 1.5 bins of
    its wave vector +k = (fy, fx) or of -k (cycles / px; the half plane holds -k only near
    kx = 0). Only the 5 x 5 bins around each of +-k are looked at: the same bins, by the same
    test, as the whole grid."""
    n, b, nh = power.shape
    r2 = (1.5 / b) ** 2
    off = np.arange(-2, 3)
    rows = np.arange(n)[:, None, None]
    total = np.zeros(n, power.dtype)
    for sign in (1.0, -1.0):
        sy = np.rint(sign * fy * b)[:, None, None] + off[None, :, None]      # signed row bins
        sx = np.rint(sign * fx * b)[:, None, None] + off[None, None, :]
        inside = (sy >= -(b // 2)) & (sy < b - b // 2) & (sx >= 0) & (sx <= nh - 1)  # NaN: no
        sy, sx = np.nan_to_num(sy), np.nan_to_num(sx)
        iy = np.where(sy >= 0, sy, sy + b).clip(0, b - 1).astype(int)
        ix = sx.clip(0, nh - 1).astype(int)
        iy, ix = np.broadcast_to(iy, inside.shape), np.broadcast_to(ix, inside.shape)
        gy, gx = fyv[iy], fxv[ix]
        near_plus = ((gy - fy[:, None, None]) ** 2 + (gx - fx[:, None, None]) ** 2) <= r2
        if sign > 0:
            take = inside & near_plus
        else:       # near -k, and not already counted as near +k
            near_minus = ((gy + fy[:, None, None]) ** 2 + (gx + fx[:, None, None]) ** 2) <= r2
            take = inside & near_minus & ~near_plus
        take &= band[iy, ix]
        total += np.where(take, power[rows, iy, ix], 0.0).reshape(n, -1).sum(axis=1)
    return total


def _refine_excess(excess: np.ndarray, ky: np.ndarray, kx: np.ndarray,
                   b: int) -> tuple[np.ndarray, np.ndarray]:
    """Sub-bin wave vector (bins) of each block's peak near (ky, kx), by a log-parabola along
    each axis through the power *above* the fitted background (``excess``, rfft layout).

    Dividing by the background (whitening) is what finds the ridge peak among shading and
    noise, but it tilts the peak: a falling background k^s moves the vertex of the whitened
    peak outwards by -s var/k (var: the peak's variance in bins^2). Real ridge peaks are wider
    than the window's own (curved ridges, period changes within a block), so no fixed correction
    undoes it; the excess power has the peak's own shape and needs none.
    """
    n = np.arange(excess.shape[0])
    nh = excess.shape[2]
    iy = np.rint(ky).astype(int)
    ix = np.rint(kx).astype(int)
    neg = ix < 0                                      # mirror into the rfft half plane
    iy, ix = np.where(neg, -iy, iy), np.abs(ix)
    ky, kx = np.where(neg, -ky, ky), np.abs(kx)
    ix = np.minimum(ix, nh - 1)

    def at(yy, xx):
        conj = xx < 0
        yy, xx = np.where(conj, -yy, yy), np.minimum(np.abs(xx), nh - 1)
        return excess[n, yy % b, xx]

    e0 = at(iy, ix)
    floor = 1e-3 * e0 + 1e-20
    l0 = np.log(e0 + floor)
    dy = _parabola(np.log(at(iy - 1, ix) + floor), l0, np.log(at(iy + 1, ix) + floor))
    dx = _parabola(np.log(at(iy, ix - 1) + floor), l0, np.log(at(iy, ix + 1) + floor))
    ok = e0 > 0
    fy = np.where(ok, iy + dy, ky)
    fx = np.where(ok, ix + dx, kx)
    fy = np.where(fy > b / 2.0, fy - b, fy)           # back to signed ky
    return np.where(neg, -fy, fy), np.where(neg, -fx, fx)


def _bilinear_power(power: np.ndarray, ky: np.ndarray, kx: np.ndarray, b: int) -> np.ndarray:
    """Power of each block (n, b, b/2+1 rfft layout) at fractional bins (ky wraps, kx >= 0)."""
    n = np.arange(power.shape[0])
    nh = power.shape[2]
    y0, x0 = np.floor(ky).astype(int), np.floor(kx).astype(int)
    wy, wx = ky - y0, kx - x0
    x0c, x1c = np.clip(x0, 0, nh - 1), np.clip(x0 + 1, 0, nh - 1)
    p00 = power[n, y0 % b, x0c]
    p01 = power[n, y0 % b, x1c]
    p10 = power[n, (y0 + 1) % b, x0c]
    p11 = power[n, (y0 + 1) % b, x1c]
    return (1 - wy) * ((1 - wx) * p00 + wx * p01) + wy * ((1 - wx) * p10 + wx * p11)


def coarse_ridge_period(image: np.ndarray, mask: np.ndarray | None = None,
                        min_period_px: float = DEFAULT_MIN_PERIOD_PX,
                        max_period_px: float = DEFAULT_MAX_PERIOD_PX,
                        whitening: float | None = None,
                        octave_ratio: float = 0.35) -> tuple[float, float]:
    """One global period for the whole masked image: (period px, quality in [0, 1]).

    Averages the power spectra of large blocks (about 4 x max_period, capped by the image) and
    finds the peak of their radial profile (whitened like ``block_spectra``; the fundamental at
    half the wave number is taken when its profile is at least ``octave_ratio`` x the peak's).
    Used to size the blocks and windows of the local estimators when the period is not known
    beforehand.
    """
    img = _as_float(image)
    m = _as_mask(mask, img.shape)
    b = _even(min(4.0 * max_period_px, 0.9 * min(img.shape), 256))
    b = max(b, 16)
    step = max(1, b // 2)
    norm = _normalise(img, m)
    h, w = img.shape
    ys = np.arange(0, max(h - b, 0) + 1, step)
    xs = np.arange(0, max(w - b, 0) + 1, step)
    cov_img = cv2.blur(m.astype(np.float32), (b, b), borderType=cv2.BORDER_CONSTANT)
    cov = cov_img[np.minimum(ys + b // 2, h - 1)[:, None], np.minimum(xs + b // 2, w - 1)[None, :]]
    thr = min(0.6, float(cov.max()) * 0.9)
    rr, cc = np.nonzero(cov >= thr)
    if rr.size == 0 or cov.max() <= 0:
        return float("nan"), 0.0
    windows = np.lib.stride_tricks.sliding_window_view(norm, (b, b))
    patches = windows[ys[rr], xs[cc]].astype(np.float32)
    patches -= patches.mean(axis=(1, 2), keepdims=True)
    g1 = np.hanning(b).astype(np.float32)
    patches *= g1[:, None] * g1[None, :]
    spec = sp_fft.rfft2(patches)                                       # half plane suffices
    f = np.fft.fftfreq(b)
    fr = np.hypot(f[:, None], (np.arange(b // 2 + 1) / b)[None, :]) * b  # radius in bins
    power = (spec.real ** 2 + spec.imag ** 2).mean(axis=0)
    nbin = b // 2
    idx = np.round(fr).astype(int)
    ok = idx < nbin
    prof = np.bincount(idx[ok], weights=power[ok], minlength=nbin)
    cnt = np.bincount(idx[ok], minlength=nbin)
    prof = prof / np.maximum(cnt, 1)
    lo = max(1, int(np.floor(b / max_period_px)))
    hi = min(nbin - 2, int(np.ceil(b / min_period_px)))
    ks = np.arange(nbin, dtype=float)
    prof = prof / _background(prof, ks, lo, hi, whitening)
    if hi <= lo:
        return float("nan"), 0.0
    k = lo + int(np.argmax(prof[lo:hi + 1]))
    if octave_ratio > 0:
        # the peak may be the 2nd harmonic of a non-sinusoidal ridge profile: take the
        # fundamental (half the wave number) when it holds a local maximum of the profile at
        # least octave_ratio x as strong and twice the (whitened) background, in band
        h0, h1 = int(np.floor(k / 2.0 - 1)), int(np.ceil(k / 2.0 + 1))
        if h0 >= max(lo, 1) and h1 <= hi:
            kh = h0 + int(np.argmax(prof[h0:h1 + 1]))
            if (prof[kh] >= octave_ratio * prof[k] and prof[kh] >= prof[kh - 1]
                    and prof[kh] >= prof[kh + 1] and prof[kh] >= 2.0):   # 2 x the background
                k = kh
    lm, l0, lp = np.log(prof[k - 1:k + 2] + 1e-12)
    d = float(_parabola(np.array(lm), np.array(l0), np.array(lp)))
    q = float(prof[max(k - 1, 0):k + 2].sum() / max(prof[lo:hi + 1].sum(), 1e-12))
    return float(np.clip(b / (k + d), min_period_px, max_period_px)), q


def _auto_block(period_px: float) -> int:
    """Block size for the local estimators: about four periods, 16..128 px."""
    return int(np.clip(_even(4.0 * period_px), 16, 128))


def ridge_period_map(image: np.ndarray, mask: np.ndarray | None = None,
                     block_px: int | None = None, step_px: int | None = None,
                     smoothing_blocks: float = 1.0,
                     min_period_px: float = DEFAULT_MIN_PERIOD_PX,
                     max_period_px: float = DEFAULT_MAX_PERIOD_PX,
                     min_quality: float = 0.0) -> np.ndarray:
    """Full-resolution ridge period map (px) by local Fourier analysis.

    Block estimates (``block_spectra``; ``block_px`` None = about four coarse periods) are
    smoothed by a quality-weighted Gaussian over ``smoothing_blocks`` blocks, filled across
    rejected blocks, and interpolated bilinearly to every pixel. NaN outside the mask.
    """
    img = _as_float(image)
    m = _as_mask(mask, img.shape)
    if block_px is None:
        p0, _ = coarse_ridge_period(img, m, min_period_px, max_period_px)
        block_px = _auto_block(p0 if np.isfinite(p0) else 10.0)
    bs = block_spectra(img, m, block_px, step_px, min_period_px, max_period_px)
    wgt = np.nan_to_num(bs.quality, nan=0.0)
    wgt = np.where(wgt >= min_quality, wgt, 0.0)
    if not np.any(wgt > 0):
        return np.full(img.shape, np.nan, np.float32)
    # smooth the frequency (not the period): averaging wave numbers is the unbiased choice
    freq = np.where(wgt > 0, 1.0 / np.nan_to_num(bs.period, nan=1.0), 0.0)
    sm = _masked_smooth(freq, wgt, smoothing_blocks)
    fill = _masked_smooth(freq, wgt, 4.0 * max(smoothing_blocks, 1.0))
    sm = np.where(np.isfinite(sm), sm, fill)
    sm = np.where(np.isfinite(sm), sm, float(np.average(freq[wgt > 0], weights=wgt[wgt > 0])))
    h, w = img.shape
    map_x = (np.arange(w) - bs.centres_x[0]) / bs.step_px
    map_y = (np.arange(h) - bs.centres_y[0]) / bs.step_px
    mx, my = (a.astype(np.float32) for a in np.meshgrid(map_x, map_y))
    full = cv2.remap(sm.astype(np.float32), mx, my, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)
    out = (1.0 / full).astype(np.float32)
    out[~m] = np.nan
    return out


# --------------------------------------------------------------------------------------------
# Hong et al. (1998) x-signature
# --------------------------------------------------------------------------------------------
def xsignature_period(image: np.ndarray, mask: np.ndarray | None = None,
                      orientation: np.ndarray | None = None, block_px: int = 16,
                      window_length_px: int | None = None, window_width_px: int | None = None,
                      min_period_px: float = DEFAULT_MIN_PERIOD_PX,
                      max_period_px: float = DEFAULT_MAX_PERIOD_PX,
                      return_centres: bool = False, smoothing_periods: float = 0.15,
                      region: np.ndarray | None = None):
    """Hong, Wan & Jain (1998) ridge period per block from the x-signature.

    For each ``block_px`` block (centre inside the mask) an oriented window of
    ``window_length_px`` (across the ridges) x ``window_width_px`` (along them) is sampled
    (one cv2.remap for all blocks); the means along the ridge direction form the x-signature,
    smoothed by a Gaussian of ``smoothing_periods`` x the window's period (window length / 3.2;
    0.15 keeps 64% of the fundamental and 17% of its 2nd harmonic: at 0.08 the noise and the
    harmonic of thin, pored ridges made extra extrema, -13% to -27% on print-like ridges of
    7-11 px); the period is the mean distance between its first and last extremum
    (maxima and minima separately, sub-pixel by parabola, then averaged). Hong's sizes at
    500 ppi are 32 x 16 px; by default they are scaled with the coarse period (~3.2 x 1.6 periods).

    ``region`` (bool, the image's shape): analyse only the blocks whose centre lies in it as
    well (the others NaN); each block's period depends on its own window only, so those blocks
    get the values they get without it.

    Returns
    -------
    period : float32 (n_rows, n_cols) block grid, px, NaN where invalid (too few extrema, out of
        range) or outside the mask. With ``return_centres`` also (centres_x, centres_y).
    """
    img = _as_float(image)
    m = _as_mask(mask, img.shape)
    h, w = img.shape
    if window_length_px is None or window_width_px is None:
        p0, _ = coarse_ridge_period(img, m, min_period_px, max_period_px)
        p0 = p0 if np.isfinite(p0) else 10.0
        window_length_px = window_length_px or _even(3.2 * p0)
        window_width_px = window_width_px or _even(1.6 * p0)
    L, W = int(window_length_px), int(window_width_px)
    if orientation is None:
        orientation = orientation_field(img, m, smoothing_sigma_px=max(L / 4.0, 3.0))
    cys = np.arange(block_px / 2.0, h, block_px)
    cxs = np.arange(block_px / 2.0, w, block_px)
    ci = np.clip(cys.astype(int), 0, h - 1)
    cj = np.clip(cxs.astype(int), 0, w - 1)
    inside = m[ci[:, None], cj[None, :]]
    if region is not None:
        inside = inside & np.asarray(region, bool)[ci[:, None], cj[None, :]]
    out = np.full((cys.size, cxs.size), np.nan, np.float32)
    rr, cc = np.nonzero(inside & np.isfinite(orientation[ci[:, None], cj[None, :]]))
    if rr.size:
        # ridge direction in image coords (y down): angle = -orientation
        phi = -np.radians(orientation[ci[rr], cj[cc]].astype(np.float64))
        rx, ry = np.cos(phi), np.sin(phi)               # along the ridge
        nx, ny = -ry, rx                                # across the ridges
        k = np.arange(L) - (L - 1) / 2.0
        d = np.arange(W) - (W - 1) / 2.0
        px = (cxs[cc][:, None, None] + k[None, :, None] * nx[:, None, None]
              + d[None, None, :] * rx[:, None, None])
        py = (cys[rr][:, None, None] + k[None, :, None] * ny[:, None, None]
              + d[None, None, :] * ry[:, None, None])
        n = rr.size
        samples = cv2.remap(img, px.reshape(n, L * W).astype(np.float32),
                            py.reshape(n, L * W).astype(np.float32), cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REFLECT)
        sig = samples.reshape(n, L, W).mean(axis=2).astype(np.float32)
        sig = cv2.GaussianBlur(sig, (0, 0), sigmaX=max(smoothing_periods * L / 3.2, 0.6),
                               sigmaY=1e-6)
        both = np.stack([_extrema_period(sig), _extrema_period(-sig)])
        cnt = np.isfinite(both).sum(axis=0)
        per = np.where(cnt > 0, np.nansum(both, axis=0) / np.maximum(cnt, 1), np.nan)
        per = np.where((per >= min_period_px) & (per <= max_period_px), per, np.nan)
        out[rr, cc] = per
    if return_centres:
        return out, (cxs, cys)
    return out


def _extrema_period(sig: np.ndarray) -> np.ndarray:
    """(n, L) signals -> mean distance between the first and last local maximum (NaN if < 2)."""
    a, b0, c = sig[:, :-2], sig[:, 1:-1], sig[:, 2:]
    peak = (b0 > a) & (b0 >= c)
    cnt = peak.sum(axis=1)
    n, L2 = peak.shape
    first = peak.argmax(axis=1)
    last = L2 - 1 - peak[:, ::-1].argmax(axis=1)
    rows = np.arange(n)

    def _off(i: np.ndarray) -> np.ndarray:
        lm, l0, lp = a[rows, i], b0[rows, i], c[rows, i]
        den = lm - 2 * l0 + lp
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(den < 0, np.clip(0.5 * (lm - lp) / den, -0.5, 0.5), 0.0)

    span = (last + _off(last)) - (first + _off(first))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt >= 2, span / np.maximum(cnt - 1, 1), np.nan)


# --------------------------------------------------------------------------------------------
# summaries
# --------------------------------------------------------------------------------------------
def _robust_mean(values: np.ndarray, weights: np.ndarray | None = None,
                 trim: float = 0.1) -> float:
    v = np.asarray(values, np.float64).ravel()
    wts = np.ones_like(v) if weights is None else np.asarray(weights, np.float64).ravel()
    ok = np.isfinite(v) & np.isfinite(wts) & (wts > 0)
    v, wts = v[ok], wts[ok]
    if v.size == 0:
        return float("nan")
    lo, hi = np.quantile(v, [trim, 1.0 - trim]) if v.size >= 5 else (v.min(), v.max())
    keep = (v >= lo) & (v <= hi)
    return float(np.average(v[keep], weights=wts[keep]))


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    order = np.argsort(values)
    c = np.cumsum(weights[order])
    return float(values[order][min(np.searchsorted(c, 0.5 * c[-1]), c.size - 1)])


def _octave_consistent(values: np.ndarray, weights: np.ndarray,
                       tolerance: float | None) -> tuple[np.ndarray, np.ndarray]:
    """The (values, weights) within a factor ``tolerance`` of their weighted median."""
    v = np.asarray(values, np.float64).ravel()
    w = np.asarray(weights, np.float64).ravel()
    ok = np.isfinite(v) & np.isfinite(w) & (w > 0)
    v, w = v[ok], w[ok]
    if tolerance is None or v.size < 3:
        return v, w
    med = _weighted_median(v, w)
    keep = (v >= med / tolerance) & (v <= med * tolerance)
    return v[keep], w[keep]


def mean_ridge_period(image: np.ndarray, mask: np.ndarray | None = None,
                      method: Literal["fourier", "xsignature"] = "fourier",
                      region: np.ndarray | tuple[float, float, float] | None = None,
                      min_period_px: float = DEFAULT_MIN_PERIOD_PX,
                      max_period_px: float = DEFAULT_MAX_PERIOD_PX,
                      block_px: int | None = None,
                      period_hint_px: float | None = None,
                      octave_tolerance: float | None = 1.33,
                      block_periods: float = 4.0) -> float:
    """Mean ridge period (px) inside ``mask`` AND ``region``.

    ``region`` is a bool array or a disk ``(cx, cy, radius)`` in px of this image (the paper's
    central disk). ``method="fourier"``: quality-weighted, 10%-trimmed mean of the block periods
    of ``block_spectra`` whose centres fall in the region; ``"xsignature"``: trimmed mean of the
    valid Hong et al. block periods in the region. NaN if no block in the region is usable.
    Block and window sizes follow a coarse period estimate (``coarse_ridge_period``), or
    ``period_hint_px`` when the caller has one. ``octave_tolerance`` (Fourier only): blocks
    whose period is more than this factor away from the quality-weighted median of the region
    are left out before the mean (a block locked on the second harmonic of a non-sinusoidal
    ridge profile reads half the period; a few of them pull a trimmed mean down by 5-10% on
    noisy prints); None keeps all.
    """
    img = _as_float(image)
    m = _as_mask(mask, img.shape)
    reg = _region_mask(img.shape, m, region)
    if not reg.any():
        return float("nan")
    # analyse a padded bounding box of the region only (fast for a small central disk)
    ys, xs = np.nonzero(reg)
    if period_hint_px is not None and np.isfinite(period_hint_px):
        p0 = float(period_hint_px)
    else:
        p0, _ = coarse_ridge_period(img, m if reg.sum() < 4096 else reg, min_period_px,
                                    max_period_px)
        p0 = p0 if np.isfinite(p0) else 10.0
    bpx = block_px or int(np.clip(_even(block_periods * p0), 16, 192))
    pad = bpx
    y0, y1 = max(ys.min() - pad, 0), min(ys.max() + pad + 1, img.shape[0])
    x0, x1 = max(xs.min() - pad, 0), min(xs.max() + pad + 1, img.shape[1])
    sub, msub, rsub = img[y0:y1, x0:x1], m[y0:y1, x0:x1], reg[y0:y1, x0:x1]
    if method == "fourier":
        bs = block_spectra(sub, msub, bpx, max(2, bpx // 4), min_period_px, max_period_px)
        ci = np.clip(bs.centres_y.astype(int), 0, sub.shape[0] - 1)
        cj = np.clip(bs.centres_x.astype(int), 0, sub.shape[1] - 1)
        inreg = rsub[ci[:, None], cj[None, :]]
        return _robust_mean(*_octave_consistent(bs.period[inreg], bs.quality[inreg],
                                                octave_tolerance))
    if method == "xsignature":
        step = max(2, _even(0.8 * p0))
        per, (cx, cy) = xsignature_period(sub, msub, block_px=step,
                                          window_length_px=_even(3.2 * p0),
                                          window_width_px=_even(1.6 * p0),
                                          min_period_px=min_period_px,
                                          max_period_px=max_period_px, return_centres=True,
                                          region=rsub)
        ci = np.clip(cy.astype(int), 0, sub.shape[0] - 1)
        cj = np.clip(cx.astype(int), 0, sub.shape[1] - 1)
        return _robust_mean(per[rsub[ci[:, None], cj[None, :]]])
    raise ValueError(f"unknown period method {method!r} (use 'fourier' or 'xsignature')")


def autocorrelation_period(image: np.ndarray, mask: np.ndarray | None = None,
                           region: np.ndarray | tuple[float, float, float] | None = None,
                           line_length_px: int = 97, line_width_px: int = 7,
                           step_px: float = 8.0, orientation_sigma_px: float = 8.0,
                           detrend_sigma_px: float = 10.0,
                           min_period_px: float = DEFAULT_MIN_PERIOD_PX,
                           max_period_px: float = 30.0) -> float:
    """Mean ridge period (px) in a region from the autocorrelation of profiles across the ridges.

    A reference for checking the spectral estimators on real prints: on a grid (``step_px``)
    inside ``mask`` AND ``region`` (bool array or disk (cx, cy, r), px), a line of
    ``line_length_px`` perpendicular to the local ridge orientation (structure tensor smoothed
    over ``orientation_sigma_px``) is sampled, averaged over ``line_width_px`` along the ridges
    (one cv2.remap for all lines) and detrended (minus a Gaussian of ``detrend_sigma_px``); the
    unbiased autocorrelations of all lines are averaged and the period is the lag of the first
    positive local maximum after the first zero crossing (parabolic, sub-sample).
    Harmonics of a non-sinusoidal ridge profile, noise, pores and missed ridges do not move
    that lag (checked in tests/test_ridges.py); a line that is not perpendicular to the ridges
    reads long by 1/cos(error), so with noisy orientations it errs long by ~1%. NaN if no line.
    """
    img = _as_float(image)
    m = _as_mask(mask, img.shape)
    reg = _region_mask(img.shape, m, region)
    if not reg.any():
        return float("nan")
    ys, xs = np.nonzero(reg)
    gy = np.arange(ys.min(), ys.max() + 1, step_px)
    gx = np.arange(xs.min(), xs.max() + 1, step_px)
    cy, cx = (a.ravel() for a in np.meshgrid(gy, gx, indexing="ij"))
    keep = reg[np.rint(cy).astype(int), np.rint(cx).astype(int)]
    cy, cx = cy[keep], cx[keep]
    orient = orientation_field(img, m, gradient_sigma_px=1.5, smoothing_sigma_px=orientation_sigma_px)
    o = orient[np.rint(cy).astype(int), np.rint(cx).astype(int)]
    ok = np.isfinite(o)
    cy, cx, o = cy[ok], cx[ok], o[ok]
    if cy.size == 0:
        return float("nan")
    L, W = int(line_length_px), int(line_width_px)
    phi = -np.radians(o.astype(np.float64))            # ridge direction, image coords (y down)
    rx, ry = np.cos(phi), np.sin(phi)
    nx, ny = -ry, rx                                    # across the ridges
    k = np.arange(L) - (L - 1) / 2.0
    d = np.arange(W) - (W - 1) / 2.0
    px = cx[:, None, None] + k[None, :, None] * nx[:, None, None] + d[None, None, :] * rx[:, None, None]
    py = cy[:, None, None] + k[None, :, None] * ny[:, None, None] + d[None, None, :] * ry[:, None, None]
    n = cy.size
    samples = cv2.remap(img, px.reshape(n, L * W).astype(np.float32),
                        py.reshape(n, L * W).astype(np.float32), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REFLECT)
    prof = samples.reshape(n, L, W).mean(axis=2).astype(np.float32)
    prof = prof - cv2.GaussianBlur(prof, (0, 0), sigmaX=detrend_sigma_px, sigmaY=1e-6,
                                   borderType=cv2.BORDER_REFLECT)
    prof = prof - prof.mean(axis=1, keepdims=True)
    spec = np.fft.rfft(prof.astype(np.float64), 2 * L, axis=1)
    ac = np.fft.irfft(np.abs(spec) ** 2, axis=1)[:, :L] / np.arange(L, 0, -1)[None, :]
    ac = ac / np.maximum(ac[:, :1], 1e-20)
    mean_ac = ac.mean(axis=0)
    hi = min(int(np.ceil(max_period_px)) + 1, L - 2)
    neg = np.nonzero(mean_ac[1:hi] < 0)[0]
    if neg.size == 0:
        return float("nan")
    start = max(int(neg[0]) + 1, int(np.floor(min_period_px)), 1)
    a, b, c = mean_ac[start - 1:hi - 1], mean_ac[start:hi], mean_ac[start + 1:hi + 1]
    peaks = np.nonzero((b > a) & (b >= c) & (b > 0))[0]
    if peaks.size == 0:
        return float("nan")
    j = start + int(peaks[0])
    den = mean_ac[j - 1] - 2.0 * mean_ac[j] + mean_ac[j + 1]
    off = 0.5 * (mean_ac[j - 1] - mean_ac[j + 1]) / den if den < 0 else 0.0
    return float(j + np.clip(off, -0.5, 0.5))


def period_spread(image: np.ndarray, mask: np.ndarray | None = None,
                  erode_px: int | None = None, **kwargs) -> float:
    """Coefficient of variation (std / mean) of the local ridge period inside the mask.

    The ground-truth-free check of an unwarping: perspective foreshortening compresses ridges
    towards the finger's sides, so a good unwarp lowers the spread. The mask is eroded by
    ``erode_px`` (default: one block) so that border blocks do not count. Extra keyword
    arguments go to ``ridge_period_map``.
    """
    img = _as_float(image)
    m = _as_mask(mask, img.shape)
    pmap = ridge_period_map(img, m, **kwargs)
    if erode_px is None:
        p0 = float(np.nanmedian(pmap)) if np.isfinite(pmap).any() else 10.0
        erode_px = int(round(2.0 * p0))
    if erode_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * erode_px + 1, 2 * erode_px + 1))
        inner = cv2.erode(m.astype(np.uint8), k).astype(bool)
        if inner.sum() >= 64:
            m = inner
    vals = pmap[m & np.isfinite(pmap)]
    if vals.size < 2:
        return float("nan")
    return float(vals.std() / vals.mean())
