"""How a contactless photo looks, in figures anyone can recompute: the generator against real photos.

Every photo is first put into the upright *common frame* of ``surface.multiview.register_view``
at its own physical scale (the rig's ppi for a real photo, the camera's true ppi at the pad for a
synthetic one): fingertip at row ``TIP_ROW``, finger axis on the middle column, ``PIXEL_MM`` mm
per px (0.025 mm, finer than any camera here, so nothing of the photo is lost). All figures are
taken there, so a real and a synthetic photo are measured on the same millimetres of skin.

Regions: the *pad* is the part of the silhouette from ``PAD_MM[0]`` to ``PAD_MM[1]`` mm behind
the tip, eroded by 0.5 mm; the *window* is the square of ``WINDOW_MM`` mm centred on the axis
``WINDOW_CENTRE_MM`` mm behind the tip (where the front camera sees the pad head-on).

Figures (:class:`PhotoStatistics`; grey levels are the photo's own, in [0, 1]):

- ``grey_mean`` / ``grey_sd`` / ``grey_percentiles`` (5, 50, 95) and ``histogram`` (16 bins of
  [0, 1], fractions) over the pad;
- ``ridge_contrast``: RMS of the ridge band (difference of Gaussians, sd 0.08 and 0.25 mm, i.e.
  periods of about 0.25-0.9 mm; both normalised Gaussians over the silhouette less 0.3 mm, so
  that its edge adds nothing) divided by the local mean grey (Gaussian, sd 1 mm), over the pad;
- ``contrast_by_angle``: the same ratio in bins of the surface angle, asin(|t| / half-width),
  with t the distance from the axis across the finger (the slope of a round cross-section; the
  bin edges are ``ANGLE_BINS_DEG``). ``contrast_falloff``: last populated bin over the first;
- ``shading``: RMS over the pad of the local mean (sd 1 mm) about its pad mean, relative to it;
- ``specular_fraction``: pad pixels more than 3 local ridge-band RMS above the local mean of
  0.25 mm (sweat and skin glints, the bright dots of real photos);
- ``spectrum`` (cycles / mm, power) of the window (Hann-windowed, radially averaged),
  ``ridge_period_mm`` from its peak between 0.3 and 0.8 mm, ``detail_fraction`` (power above
  twice the ridge frequency over power above half of it: fine skin detail, pores, noise) and
  ``low_fraction`` (power below half the ridge frequency over the same total: shading);
- ``background_noise``: sd of the photo's background (outside the silhouette dilated by 2 mm,
  input px) after removing a 2 px Gaussian mean: the sensor noise where nothing is in view;
- ``width_profile_mm``: finger width (mm) at ``PROFILE_MM`` mm behind the tip (the silhouette).
- ``rim_rise_mm`` and ``rim_offset_mm``: how the grey rises from the background onto the skin at
  the finger's sides. Across both edges of every pad row, the grey from 1.5 mm outside to 2.5 mm
  inside the silhouette is scaled to 0 (background, 0.75-1.5 mm outside) and 1 (skin,
  1.5-2.5 mm inside) and averaged. ``rim_offset_mm``: how far outside the silhouette's edge
  it first reaches 5% (where the skin begins; positive: the segmentation stops inside a dim
  rim). ``rim_rise_mm``: from there to its 40% point (a sharp edge rises in a fraction of a
  mm; the skin's own shading makes the rest of the rise). NaN without a populated pad.

>>> stats = photo_statistics(image, input_ppi=860.0)        # doctest: +SKIP
>>> round(stats.ridge_contrast, 3), round(stats.ridge_period_mm, 2)   # doctest: +SKIP
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from ..errors import NoFingerError
from ..surface.multiview import TIP_ROW, register_view

__all__ = ["PhotoStatistics", "photo_statistics", "ANGLE_BINS_DEG", "PROFILE_MM", "summarise"]

PIXEL_MM = 0.025
PAD_MM = (2.0, 16.0)
WINDOW_MM = 6.0
WINDOW_CENTRE_MM = 7.0
ANGLE_BINS_DEG = (0.0, 20.0, 40.0, 55.0, 70.0)
PROFILE_MM = (1.0, 2.0, 4.0, 8.0, 12.0, 16.0)
FRAME_MM = (24.0, 26.0)


@dataclass
class PhotoStatistics:
    """Figures of one photo (see the module docstring for each)."""

    name: str
    input_ppi: float
    grey_mean: float
    grey_sd: float
    grey_percentiles: tuple[float, float, float]
    histogram: np.ndarray
    ridge_contrast: float
    contrast_by_angle: np.ndarray
    contrast_falloff: float
    shading: float
    specular_fraction: float
    ridge_period_mm: float
    detail_fraction: float
    low_fraction: float
    background_noise: float
    width_profile_mm: np.ndarray
    rim_rise_mm: float
    rim_offset_mm: float
    spectrum_cpmm: np.ndarray
    spectrum_power: np.ndarray

    def as_dict(self) -> dict:
        """JSON-ready (arrays as lists)."""
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self).items()}


def _blur(a: np.ndarray, sigma_px: float) -> np.ndarray:
    return cv2.GaussianBlur(np.ascontiguousarray(a, np.float32), (0, 0), float(sigma_px))


def _masked_blur(a: np.ndarray, m: np.ndarray, sigma_px: float) -> np.ndarray:
    w = m.astype(np.float32)
    return _blur(a * w, sigma_px) / np.maximum(_blur(w, sigma_px), 1e-6)


def radial_spectrum(window: np.ndarray, pixel_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Radially averaged power spectrum of a square grey window (mean removed, Hann window):
    (frequency in cycles / mm, mean power per bin). The bins are the FFT's own resolution,
    1 / (n pixel_mm), centred on its frequencies k / (n pixel_mm), k = 0 .. n/2 - 1."""
    w = np.asarray(window, np.float64)
    n = min(w.shape)
    w = w[:n, :n] - w[:n, :n].mean()
    hann = np.outer(np.hanning(n), np.hanning(n))
    power = np.abs(np.fft.fftshift(np.fft.fft2(w * hann))) ** 2
    f = np.fft.fftshift(np.fft.fftfreq(n, d=pixel_mm))
    radius = np.hypot(*np.meshgrid(f, f))
    n_bins = n // 2
    step = 1.0 / (n * pixel_mm)
    edges = (np.arange(n_bins + 1) - 0.5) * step
    idx = np.digitize(radius.ravel(), edges) - 1
    ok = (idx >= 0) & (idx < n_bins)
    total = np.bincount(idx[ok], power.ravel()[ok], n_bins)
    count = np.maximum(np.bincount(idx[ok], minlength=n_bins), 1)
    return np.arange(n_bins) * step, total / count


def _peak_period(freq: np.ndarray, power: np.ndarray, lo_mm: float = 0.3, hi_mm: float = 0.8) -> float:
    """Period (mm) of the spectrum's peak between ``lo_mm`` and ``hi_mm``, located to a
    fraction of a bin by a parabola through the log power of the peak bin and its neighbours."""
    band = np.flatnonzero((freq >= 1.0 / hi_mm) & (freq <= 1.0 / lo_mm))
    if band.size == 0 or not np.any(power[band] > 0):
        return float("nan")
    k = int(band[np.argmax(power[band])])
    f = float(freq[k])
    if 0 < k < freq.size - 1 and np.all(power[k - 1:k + 2] > 0):
        lm, l0, lp = np.log(power[k - 1:k + 2])
        den = lm - 2.0 * l0 + lp
        if den < 0:
            f += float(np.clip(0.5 * (lm - lp) / den, -0.5, 0.5)) * float(freq[1] - freq[0])
    return float(1.0 / f)


def _background_noise(image: np.ndarray, registration, margin_mm: float = 2.0) -> float:
    """Sensor noise sd in the input photo's background (input px): the whole silhouette
    (segmented on the photo at the common scale, ``registration.small``), dilated by
    ``margin_mm``, is left out."""
    h, w = image.shape
    mask = cv2.resize(registration.small[1].astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
    px_per_mm = w / (registration.small[1].shape[1] * registration.pixel_mm)
    r = max(int(round(margin_mm * px_per_mm)), 1)
    near = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))) > 0
    far = ~near
    far[:r], far[-r:], far[:, :r], far[:, -r:] = False, False, False, False
    if np.count_nonzero(far) < 1000:
        return float("nan")
    residual = image - _blur(image, 2.0)
    return float(np.std(residual[far]))


RIM_OUT_MM, RIM_IN_MM = 1.5, 2.5


def rim_profile(img: np.ndarray, sil: np.ndarray, rows: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """(offsets in mm, + into the finger; mean grey profile scaled 0 to 1) across the left and
    right silhouette edges of ``rows`` (bool per row of the common frame), see the module
    docstring. The profile is NaN where no row contributes."""
    offsets = np.arange(-RIM_OUT_MM, RIM_IN_MM + 1e-9, PIXEL_MM)
    use = rows & sil.any(1)
    if not use.any():
        return offsets, np.full(offsets.shape, np.nan)
    ys = np.flatnonzero(use)
    left = sil[ys].argmax(1)
    right = sil.shape[1] - 1 - sil[ys, ::-1].argmax(1)
    step = offsets / PIXEL_MM
    cols = np.concatenate([left[:, None] + step[None], right[:, None] - step[None]])   # (2R, K)
    yy = np.concatenate([ys, ys])[:, None]
    inside = (cols >= 0) & (cols <= sil.shape[1] - 1)
    grey = cv2.remap(np.ascontiguousarray(img, np.float32), np.clip(cols, 0, sil.shape[1] - 1)
                     .astype(np.float32), np.broadcast_to(yy, cols.shape).astype(np.float32),
                     cv2.INTER_LINEAR)
    grey = np.where(inside, grey, np.nan)
    bg = np.nanmean(np.where((offsets <= -0.75)[None], grey, np.nan), 1)
    skin = np.nanmean(np.where((offsets >= 1.5)[None], grey, np.nan), 1)
    span = skin - bg
    ok = np.isfinite(span) & (span > 0.02) & inside.all(1)
    if not ok.any():
        return offsets, np.full(offsets.shape, np.nan)
    return offsets, np.mean((grey[ok] - bg[ok, None]) / span[ok, None], 0)


def _crossing(offsets: np.ndarray, profile: np.ndarray, level: float) -> float:
    """First offset (mm, from outside) where ``profile`` reaches ``level`` (linear between
    samples); NaN if it never does."""
    above = np.flatnonzero(profile >= level)
    if above.size == 0 or not np.isfinite(profile).all():
        return float("nan")
    k = int(above[0])
    if k == 0:
        return float(offsets[0])
    f = (level - profile[k - 1]) / max(profile[k] - profile[k - 1], 1e-9)
    return float(offsets[k - 1] + f * (offsets[k] - offsets[k - 1]))


def photo_statistics(image: np.ndarray, input_ppi: float, tip_direction: str = "auto",
                     name: str = "") -> PhotoStatistics:
    """The figures of one photo (grey, any dtype) taken at ``input_ppi`` px per inch on the finger."""
    from ..io import load_image

    grey = np.asarray(load_image(image)[0], np.float32)
    try:
        reg = register_view(grey, input_ppi, tip_direction, pixel_mm=PIXEL_MM, frame_mm=FRAME_MM, name=name)
    except (NoFingerError, ValueError) as exc:      # no silhouette to register
        raise ValueError(f"{name or 'photo'}: no finger found to measure ({exc})") from exc
    img, sil = reg.image, reg.mask & reg.inside
    mm = 1.0 / PIXEL_MM                                  # px per mm
    rows = np.arange(img.shape[0])[:, None]
    pad = sil & (rows >= TIP_ROW + PAD_MM[0] * mm) & (rows <= TIP_ROW + PAD_MM[1] * mm)
    pad = cv2.erode(pad.astype(np.uint8), np.ones((int(mm) | 1,) * 2, np.uint8)) > 0
    if np.count_nonzero(pad) < 100:
        raise ValueError(f"{name or 'photo'}: no finger pad found to measure")
    vals = img[pad]
    hist = np.histogram(np.clip(vals, 0, 1), bins=16, range=(0.0, 1.0))[0] / vals.size

    # support: the silhouette less 0.3 mm (a segmentation takes in part of the dark edge)
    inner = cv2.erode(sil.astype(np.uint8), np.ones((int(0.6 * mm) | 1,) * 2, np.uint8)) > 0
    band = _masked_blur(img, inner, 0.08 * mm) - _masked_blur(img, inner, 0.25 * mm)  # no edge step
    local_mean = _masked_blur(img, inner, 1.0 * mm)
    band_rms = np.sqrt(np.maximum(_masked_blur(band * band, inner, 1.0 * mm), 0.0))
    ratio = band_rms / np.maximum(local_mean, 1e-3)
    ridge_contrast = float(np.median(ratio[pad]))

    # surface angle across a round cross-section: asin(|t| / half-width of the row)
    width_px = sil.sum(axis=1).astype(np.float64)
    cols = np.arange(img.shape[1])[None, :]
    col_mean = np.where(width_px > 0, (sil * cols).sum(axis=1) / np.maximum(width_px, 1), 0.0)
    t = np.abs(cols - col_mean[:, None]) / np.maximum(0.5 * width_px[:, None], 1.0)
    angle = np.degrees(np.arcsin(np.clip(t, 0.0, 1.0)))
    edges = np.asarray(ANGLE_BINS_DEG + (90.0,))
    by_angle = np.full(len(edges) - 1, np.nan)
    for i in range(len(edges) - 1):                     # loop over five bins, not pixels
        sel = pad & (angle >= edges[i]) & (angle < edges[i + 1])
        if np.count_nonzero(sel) >= 200:
            by_angle[i] = float(np.median(ratio[sel]))
    filled = by_angle[np.isfinite(by_angle)]
    falloff = float(filled[-1] / filled[0]) if filled.size >= 2 and filled[0] > 0 else float("nan")

    pad_mean = float(np.mean(local_mean[pad]))
    shading = float(np.std(local_mean[pad]) / max(pad_mean, 1e-6))
    fine_mean = _masked_blur(img, inner, 0.25 * mm)
    specular = float(np.mean((img - fine_mean)[pad] > 3.0 * band_rms[pad]))

    half = int(round(0.5 * WINDOW_MM * mm))
    cy, cx = int(round(TIP_ROW + WINDOW_CENTRE_MM * mm)), int(round(reg.axis_col))
    window = img[cy - half:cy + half, cx - half:cx + half]
    freq, power = radial_spectrum(window, PIXEL_MM)
    period = _peak_period(freq, power)
    f_ridge = 1.0 / period if np.isfinite(period) else float("nan")
    above_half = power[freq >= 0.5 * f_ridge].sum()
    detail = float(power[freq >= 2.0 * f_ridge].sum() / above_half) if above_half > 0 else float("nan")
    low = float(power[(freq < 0.5 * f_ridge) & (freq > 0)].sum() / max(power[freq > 0].sum(), 1e-12))

    profile = np.array([width_px[min(int(round(TIP_ROW + d * mm)), img.shape[0] - 1)] * PIXEL_MM
                        for d in PROFILE_MM])
    pad_rows = (np.arange(img.shape[0]) >= TIP_ROW + PAD_MM[0] * mm) & \
        (np.arange(img.shape[0]) <= TIP_ROW + PAD_MM[1] * mm)
    offsets, rim = rim_profile(reg.image, reg.mask, pad_rows)
    foot = _crossing(offsets, rim, 0.05)
    rim_rise, rim_offset = _crossing(offsets, rim, 0.4) - foot, -foot
    return PhotoStatistics(
        name=name, input_ppi=float(input_ppi), grey_mean=float(vals.mean()), grey_sd=float(vals.std()),
        grey_percentiles=tuple(float(v) for v in np.percentile(vals, (5, 50, 95))), histogram=hist,
        ridge_contrast=ridge_contrast, contrast_by_angle=by_angle, contrast_falloff=falloff,
        shading=shading, specular_fraction=specular, ridge_period_mm=period, detail_fraction=detail,
        low_fraction=low, background_noise=_background_noise(grey, reg), width_profile_mm=profile,
        rim_rise_mm=float(rim_rise), rim_offset_mm=float(rim_offset),
        spectrum_cpmm=freq, spectrum_power=power)


SCALARS = ("grey_mean", "grey_sd", "ridge_contrast", "contrast_falloff", "shading", "specular_fraction",
           "ridge_period_mm", "detail_fraction", "low_fraction", "background_noise", "rim_rise_mm",
           "rim_offset_mm")


def summarise(stats: list[PhotoStatistics]) -> dict[str, tuple[float, float, float]]:
    """Median, 10th and 90th percentile of every scalar figure over ``stats`` (NaN ignored)."""
    out = {}
    for key in SCALARS:
        v = np.array([getattr(s, key) for s in stats], float)
        v = v[np.isfinite(v)]
        out[key] = tuple(float(x) for x in np.percentile(v, (50, 10, 90))) if v.size else (np.nan,) * 3
    return out
