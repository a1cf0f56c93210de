"""The network's own frame: the preprocessed image resampled to the ridge period it was trained on.

The preprocessed frame is physical (0.05 mm per px; the finger's own ridge period, about
8-11 px, when the scale comes from a rig or a ppi). The network was trained on photos scaled to a
10 px mean period, so it sees the image resampled by ``factor = network_period / period`` and
its maps are resampled back. The gradient needs no unit change: the network predicts the
dimensionless slope, which resampling leaves unchanged; the period map is divided by ``factor``.

    out = predict_in_network_frame(estimator, image, mask, factor)
"""
from __future__ import annotations

import time

import cv2
import numpy as np

__all__ = ["network_frame_factor", "predict_in_network_frame"]

#: factors closer to 1 than this are not worth a resampling (0.5% of the period)
MIN_RESAMPLING = 0.005


def network_frame_factor(period_px: float, network_period_px: float | None) -> float:
    """Resampling factor from the preprocessed frame (mean ridge period ``period_px``) to the
    network's frame (``network_period_px``; None = use the preprocessed frame as it is: 1)."""
    if network_period_px is None or not np.isfinite(period_px) or period_px <= 0:
        return 1.0
    f = float(network_period_px) / float(period_px)
    return 1.0 if abs(f - 1.0) < MIN_RESAMPLING else f


def _resize_to(arr: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear resize of (H, W) float32 to ``shape``, pixel centres aligned."""
    return cv2.resize(arr, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


def _back(maps: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(C, h, w) maps with NaN where undefined -> (C, H, W) by normalised bilinear
    interpolation (NaN neighbours do not spread); pixels with no defined neighbour take the
    nearest defined value (the caller masks what lies outside the finger)."""
    from scipy.ndimage import distance_transform_edt

    valid = np.isfinite(maps[0]).astype(np.float32)
    weight = _resize_to(valid, shape)
    out = np.empty((maps.shape[0],) + tuple(shape), np.float32)
    for c in range(maps.shape[0]):  # a handful of channels, each one vectorised resize
        out[c] = _resize_to(np.where(valid > 0, maps[c], 0.0).astype(np.float32), shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        out /= weight[None]
    hole = weight < 1e-3
    if hole.any() and not hole.all():
        _, (iy, ix) = distance_transform_edt(hole, return_indices=True)
        out = out[:, iy, ix]
    return out


def predict_in_network_frame(estimator, image: np.ndarray, mask: np.ndarray, factor: float):
    """``estimator.predict`` on ``image`` / ``mask`` resampled by ``factor``, its maps sent back
    to the shape of ``image`` (orientation through its doubled-angle vector, period / factor,
    gradient unchanged: slope is dimensionless). ``factor`` 1 calls ``predict`` directly."""
    if factor == 1.0:
        return estimator.predict(image, mask)
    import dataclasses

    t0 = time.perf_counter()
    h, w = mask.shape
    size = (max(int(round(w * factor)), 8), max(int(round(h * factor)), 8))
    interp = cv2.INTER_LINEAR if factor > 1 else cv2.INTER_AREA
    img_n = cv2.resize(np.asarray(image, np.float32), size, interpolation=interp)
    mask_n = cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_LINEAR) >= 0.5
    out = estimator.predict(img_n, mask_n)
    stack = [out.gradient]
    if out.orientation is not None:
        a = np.radians(2.0 * out.orientation)
        stack += [np.cos(a)[None], np.sin(a)[None], out.period[None] / np.float32(factor)]
    big = _back(np.concatenate(stack, 0).astype(np.float32), (h, w))
    orientation = period = None
    if out.orientation is not None:
        orientation = np.remainder(0.5 * np.degrees(np.arctan2(big[3], big[2])), 180.0).astype(np.float32)
        period = big[4]
    return dataclasses.replace(out, orientation=orientation, period=period,
                               gradient=np.ascontiguousarray(big[:2]),
                               seconds=time.perf_counter() - t0)
