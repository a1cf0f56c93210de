"""Ridge quality of a preprocessed finger: a figure to report, and the line between weak ridges
(run and warn) and no finger at all (refuse).

``assess_ridges(image, mask, period_px)`` measures, inside the finger mask (eroded by one and a
half periods, so the finger's outline does not count), at the ridge period the preprocessing
found (``period_px``, preprocessed px):

- ``band_energy``: RMS of the image band-passed around that period (difference of Gaussians
  of 0.15 and 0.5 periods), in the CLAHE-enhanced grey units of the preprocessed image. Ridges,
  even faint or blurred ones, leave >= 0.020 (ds1 views at quarter size, FVC2002 prints wrapped
  on a rendered finger); a smooth ramp, a plain or shaded disk or ellipse <= 0.012.
- ``coherence``: orientation coherence of that band-passed image, (l1 - l2) / (l1 + l2) of its
  structure tensor smoothed over 1.5 periods, as a ratio of sums over the mask (energy-weighted).
  Ridges >= 0.36 (blurry ones included: blur lowers their energy, not their single local
  direction); white or blurred noise and ordinary text <= 0.30.
- ``straightness``: the mask-wide resultant of the doubled orientation, in [0, 1]. A finger's
  ridges curve (loops, whorls, arches bending round the tip: <= 0.95 on every real print here);
  lines of text that the period estimate took for ridges are one straight grating (~1.0).
- ``ridge_share``: the share of the detail energy (above two periods' scale) that lies in the
  ridge band; reported, not used to refuse.

A finger needs ``band_energy >= MIN_BAND_ENERGY``, ``coherence >= MIN_COHERENCE`` and
``straightness <= MAX_STRAIGHTNESS``; anything else is refused as no finger. ``score`` in [0, 1]
grows with coherence and band energy (0 at the refusal lines, 1 for clear ridges); below
``WEAK_SCORE`` the result carries a one-line ``warning`` and the pipeline warns with
:class:`WeakRidgesWarning`. Cost: a few ms at the preprocessed size (it is analysed at about
five px per period).

Example::

    from finger3d.quality import assess_ridges
    q = assess_ridges(rec.preprocessed, rec.mask, 9.0)
    print(q.score, q.weak, q.warning)
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import cv2
import numpy as np

__all__ = ["FingerQuality", "WeakRidgesWarning", "assess_ridges", "MIN_BAND_ENERGY",
           "MIN_COHERENCE", "MAX_STRAIGHTNESS", "WEAK_SCORE"]

MIN_BAND_ENERGY = 0.015      # ridge-band RMS (enhanced grey units); below: no texture at all
MIN_COHERENCE = 0.30         # below: texture without one local direction (noise, text)
MAX_STRAIGHTNESS = 0.99      # above: one straight grating over the whole mask (text lines)
CLEAR_BAND_ENERGY = 0.045    # score 1 on the energy axis from here
CLEAR_COHERENCE = 0.70       # score 1 on the coherence axis from here
WEAK_SCORE = 0.4             # below: run, but warn that the ridges are weak
ANALYSIS_PERIOD_PX = 5.0     # the image is analysed shrunk to about this period
MAX_ANALYSIS_PIXELS = 400_000
MIN_PLAUSIBLE_AREA_PX = 160 * 160  # 8 x 8 mm at 0.05 mm/px: a smaller "finger" is mis-scaled
TINY_AREA_PX = 48 * 48       # smaller: only ridges finer than the measured period count
MIN_PERIOD_PX = 2.5          # finest period worth looking for (preprocessed px)


class WeakRidgesWarning(UserWarning):
    """The finger's ridges are weak (blurred, faint, small): the result may be poor."""


@dataclass(frozen=True)
class FingerQuality:
    """Ridge evidence of one preprocessed finger (see the module docstring for each figure).

    ``finger`` is False for an image that holds no finger; ``reason`` then says why, in a
    phrase. ``weak`` marks a finger whose ridges are weak; ``warning`` is its one-line
    message (None when not weak).
    """

    band_energy: float
    coherence: float
    straightness: float
    ridge_share: float
    period_px: float
    score: float
    finger: bool
    weak: bool
    reason: str | None = None
    warning: str | None = None

    def to_dict(self) -> dict:
        """JSON-ready figures (floats rounded to 4 decimals)."""
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}

    def summary(self) -> str:
        """One short phrase for a CLI line, e.g. ``quality 0.82`` or ``quality 0.21 (weak)``."""
        return f"quality {self.score:.2f}" + (" (weak ridges)" if self.weak else "")


def _ramp(x: float, lo: float, hi: float) -> float:
    return float(np.clip((x - lo) / (hi - lo), 0.0, 1.0))


def _analysis_copy(image: np.ndarray, mask: np.ndarray, period_px: float
                   ) -> tuple[np.ndarray, np.ndarray, float]:
    """The mask's bounding box, shrunk to about ANALYSIS_PERIOD_PX per period (and at most
    MAX_ANALYSIS_PIXELS), with the period in the copy's px."""
    ys, xs = np.nonzero(mask)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    img = np.asarray(image[y0:y1, x0:x1], np.float32)
    m = mask[y0:y1, x0:x1]
    f = min(1.0, ANALYSIS_PERIOD_PX / period_px, np.sqrt(MAX_ANALYSIS_PIXELS / img.size))
    if f < 1.0:
        size = (max(int(round(img.shape[1] * f)), 1), max(int(round(img.shape[0] * f)), 1))
        img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        m = cv2.resize(m.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
    return img, m, period_px * f


def assess_ridges(image: np.ndarray, mask: np.ndarray, period_px: float) -> FingerQuality:
    """Ridge quality of ``image`` (preprocessed, float [0, 1]) inside ``mask`` at the ridge
    period ``period_px`` (preprocessed px; NaN or <= 0: 9 px, the period rule's target).

    When the finger is implausibly small for that period (under 8 x 8 mm: the period estimate
    took a coarser structure for the ridges, as on small photos), the finer scales of a half
    and a quarter period are tried too and the best one kept; the result is then weak at best.
    Under 2.4 x 2.4 mm only the finer scales count (a plain blob that small shows its outline
    at the measured period).
    """
    period_px = float(period_px) if np.isfinite(period_px) and period_px > 0 else 9.0
    if not np.any(mask):
        return FingerQuality(0.0, 0.0, 0.0, 0.0, period_px, 0.0, False, False,
                             "the finger mask is empty")
    best = _assess_at(image, mask, period_px)
    area = np.count_nonzero(mask)
    if area >= MIN_PLAUSIBLE_AREA_PX:
        return best
    if area < TINY_AREA_PX:   # 2.4 x 2.4 mm: the period, if a finger, was far too long
        best = replace(best, finger=False, score=0.0, weak=False, warning=None,
                       reason=f"no ridges finer than the measured period in a region of {area} px")
    for p in (period_px / 2.0, period_px / 4.0):
        if p >= MIN_PERIOD_PX:
            q = _assess_at(image, mask, p)
            if (q.finger, q.score) > (best.finger, best.score):
                best = q
    if not best.finger:
        return best
    note = "the finger is implausibly small at the measured ridge period (scale doubtful)"
    return replace(best, score=min(best.score, WEAK_SCORE / 2), weak=True,
                   warning=f"weak ridges: {note}; the result may be poor")


def _assess_at(image: np.ndarray, mask: np.ndarray, period_px: float) -> FingerQuality:
    """The figures of ``assess_ridges`` at one period."""
    img, m, p = _analysis_copy(image, mask, period_px)
    for reach in (1.5, 0.75):        # a small finger: erode less, but never use its outline
        r = max(int(round(reach * p)), 1)
        core = cv2.erode(m.astype(np.uint8), cv2.getStructuringElement(
            cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))) > 0
        if np.count_nonzero(core) >= 0.1 * np.count_nonzero(m):
            break
    if np.count_nonzero(core) < 16:
        return FingerQuality(0.0, 0.0, 0.0, 0.0, float(period_px), 0.0, False, False,
                             "the finger region is too small to hold ridges")
    fine = cv2.GaussianBlur(img, (0, 0), 0.15 * p)
    band = fine - cv2.GaussianBlur(img, (0, 0), 0.5 * p)
    detail = img - cv2.GaussianBlur(img, (0, 0), 2.0 * p)
    band_energy = float(np.sqrt(np.mean(band[core] ** 2)))
    ridge_share = float(np.mean(band[core] ** 2) / max(np.mean(detail[core] ** 2), 1e-12))
    gx = cv2.Sobel(band, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(band, cv2.CV_32F, 0, 1, ksize=3)
    s = 1.5 * p
    jxx = cv2.GaussianBlur(gx * gx, (0, 0), s)[core]
    jyy = cv2.GaussianBlur(gy * gy, (0, 0), s)[core]
    jxy = cv2.GaussianBlur(gx * gy, (0, 0), s)[core]
    aniso = np.sqrt((jxx - jyy) ** 2 + 4.0 * jxy ** 2)
    total = max(float(np.sum(jxx + jyy)), 1e-12)
    coherence = float(np.sum(aniso) / total)
    straightness = float(np.hypot(np.sum(jxx - jyy), np.sum(2.0 * jxy)) / max(float(np.sum(aniso)), 1e-12))
    score = float(np.sqrt(_ramp(coherence, MIN_COHERENCE, CLEAR_COHERENCE)
                          * _ramp(band_energy, MIN_BAND_ENERGY, CLEAR_BAND_ENERGY)))
    figures = (f"ridge-band energy {band_energy:.3f}, orientation coherence {coherence:.2f}, "
               f"straightness {straightness:.2f}")
    reason = None
    if band_energy < MIN_BAND_ENERGY:
        reason = f"no texture at the ridge scale ({figures}; minimum energy {MIN_BAND_ENERGY})"
    elif coherence < MIN_COHERENCE:
        reason = f"texture without a ridge direction ({figures}; minimum coherence {MIN_COHERENCE})"
    elif straightness > MAX_STRAIGHTNESS:
        reason = f"one straight grating, not curved ridges ({figures}; maximum {MAX_STRAIGHTNESS})"
    finger = reason is None
    weak = finger and score < WEAK_SCORE
    warning = (f"weak ridges (quality {score:.2f} < {WEAK_SCORE}: {figures}); the result may be "
               f"poor" if weak else None)
    return FingerQuality(band_energy, coherence, straightness, ridge_share, period_px, score,
                         finger, weak, reason, warning)
