"""The ridges' share of the network input's contrast, and lifting it into the training range.

The network input is standardised inside the mask (``infer.network_input``), so what differs
between photos is the *composition* of the contrast: on the generator's photos the ridges carry
about half of the grey level's standard deviation inside the finger, on real ds1 photos a
quarter, the rest being shading and skin tone (``tools/domain_gap.py``, docs/synth.md).

``ridge_share(image, mask)`` = RMS of the ridge band / standard deviation of the grey level,
both inside the mask. The ridge band is a difference of Gaussians of sd ``BAND_SIGMAS_PERIODS``
ridge periods (0.18 and 0.56: periods of about 0.55-1.8 ridge periods pass). Measured in the
network frame (10 px per ridge period): 48 photos of the report's UNSW-like synthetic set
0.378-0.520 (10th percentile 0.439, median 0.474); the 27 ds1 capture-1 photos 0.191-0.296
(median 0.254).

The band passes G = 0.526 of a sinusoid at the mean period (``BAND_GAIN``), so a photo of pure
ridges has a share of 0.526. ``lift_ridge_share(image, mask, floor)`` adds k x the ridge band
when the share s is below ``floor`` F, which multiplies the ridges by m = 1 + k G; with the rest
orthogonal to the ridges, m^2 = (F^2 / s^2) (1 - s^2 / G^2) / (1 - F^2 / G^2) brings the share
to F. Photos at or above ``floor`` are returned unchanged.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..units import NETWORK_RIDGE_PERIOD_PX

__all__ = ["ridge_share", "lift_ridge_share", "BAND_SIGMAS_PERIODS", "BAND_GAIN"]

BAND_SIGMAS_PERIODS = (0.18, 0.56)
#: the band's gain on a sinusoid at the mean period (the same at any period: the sigmas scale)
BAND_GAIN = float(np.exp(-2 * np.pi ** 2 * BAND_SIGMAS_PERIODS[0] ** 2)
                  - np.exp(-2 * np.pi ** 2 * BAND_SIGMAS_PERIODS[1] ** 2))


def _band(image: np.ndarray, period_px: float) -> np.ndarray:
    lo, hi = (s * float(period_px) for s in BAND_SIGMAS_PERIODS)
    return cv2.GaussianBlur(image, (0, 0), lo) - cv2.GaussianBlur(image, (0, 0), hi)


def ridge_share(image: np.ndarray, mask: np.ndarray, period_px: float = NETWORK_RIDGE_PERIOD_PX) -> float:
    """RMS of the ridge band over the grey level's sd, inside ``mask`` (NaN: flat or empty).
    ``image`` float (H, W); ``period_px`` the mean ridge period in px of its frame."""
    img = np.asarray(image, np.float32)
    m = np.asarray(mask, bool)
    if not m.any():
        return float("nan")
    sd = float(img[m].std())
    if sd <= 1e-6:
        return float("nan")
    return float(np.sqrt(np.mean(_band(img, period_px)[m] ** 2)) / sd)


def lift_ridge_share(image: np.ndarray, mask: np.ndarray, floor: float,
                     period_px: float = NETWORK_RIDGE_PERIOD_PX) -> tuple[np.ndarray, float]:
    """(image with its ridges amplified so that ``ridge_share`` reaches ``floor``, the ridges'
    gain m); gain 1 and the image itself when the share is already at or above ``floor``."""
    if not 0.0 < floor < BAND_GAIN:
        raise ValueError(f"ridge share floor must be in (0, {BAND_GAIN:.3f}), got {floor}")
    img = np.asarray(image, np.float32)
    share = ridge_share(img, mask, period_px)
    if not np.isfinite(share) or share <= 0.0 or share >= floor:
        return img, 1.0
    g2 = BAND_GAIN ** 2
    m = float(np.sqrt((floor ** 2 / share ** 2) * (1.0 - share ** 2 / g2) / (1.0 - floor ** 2 / g2)))
    k = (m - 1.0) / BAND_GAIN
    return img + np.float32(k) * _band(img, period_px), m
