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

from ..units import NETWORK_RIDGE_PERIOD_PX, PIXEL_MM
from .contrast import lift_ridge_share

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


def cells_to_frame(cells: np.ndarray, shape: tuple[int, int], network_shape: tuple[int, int]
                   ) -> np.ndarray:
    """(C, h8, w8) network cells of an input of ``network_shape`` (rows, cols) -> (C, H, W) maps
    on the preprocessed frame of ``shape``, in one bilinear interpolation (float32).

    Cell (i, j) is centred on network pixel (8 j + 3.5, 8 i + 3.5), as in ``infer.upsample``;
    a preprocessed pixel x lies at network pixel (x + 0.5) wn / W - 0.5 (``cv2.resize``'s pixel
    centres). Composed, preprocessed pixel x reads cell coordinate (x + 0.5) s - 0.5 with
    s = wn / (8 W): a ``cv2.resize`` of the cells by 1 / s (given as ``fx``, so that OpenCV uses
    that scale itself, not one rounded to the output size), cropped. The full-size maps of the
    network frame are never made. One extra cell of replicated border on the bottom and right
    keeps the crop inside; beyond the outer cells values are the outer cells' (as ``upsample``).
    """
    from .infer import STRIDE

    h, w = int(shape[0]), int(shape[1])
    fy, fx = STRIDE * h / network_shape[0], STRIDE * w / network_shape[1]
    v = np.pad(np.asarray(cells, np.float32), ((0, 0), (0, 1), (0, 1)), mode="edge")
    out = np.empty((v.shape[0], h, w), np.float32)
    for k in range(v.shape[0]):  # a handful of channels, each one resize
        big = cv2.resize(v[k], None, fx=fx, fy=fy, interpolation=cv2.INTER_LINEAR)
        assert big.shape[0] >= h and big.shape[1] >= w, (big.shape, shape)
        out[k] = big[:h, :w]
    return out


def predict_in_network_frame(estimator, image: np.ndarray, mask: np.ndarray, factor: float,
                             ridge_share_floor: float | None = None,
                             period_px: float = NETWORK_RIDGE_PERIOD_PX):
    """``estimator.predict`` on ``image`` / ``mask`` resampled by ``factor``, its maps sent back
    to the shape of ``image`` (orientation through its doubled-angle vector, period / factor,
    gradient unchanged: slope is dimensionless). ``factor`` 1 calls ``predict`` directly.
    ``ridge_share_floor``: lift the ridges' share of the input's contrast to at least this
    (``network.contrast``; None = off) in the frame the network sees, whose mean ridge period
    is ``period_px``.

    The network's 1/8 cells go straight to the preprocessed frame (``cells_to_frame``: one
    bilinear interpolation, where upsampling them to the network frame and resizing that back
    took two and ~25 ms more on a full-size ds1 photo)."""
    if factor == 1.0:
        if ridge_share_floor is not None:
            image = lift_ridge_share(image, mask, ridge_share_floor, period_px)[0]
        return estimator.predict(image, mask)
    from .infer import NetworkOutput, _fill_outside

    t0 = time.perf_counter()
    h, w = mask.shape
    size = (max(int(round(w * factor)), 8), max(int(round(h * factor)), 8))
    interp = cv2.INTER_LINEAR if factor > 1 else cv2.INTER_AREA
    img_n = cv2.resize(np.asarray(image, np.float32), size, interpolation=interp)
    mask_n = cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_LINEAR) >= 0.5
    if ridge_share_floor is not None:
        img_n = lift_ridge_share(img_n, mask_n, ridge_share_floor, period_px)[0]
    cells = estimator.predict_cells(img_n, mask_n)
    m8 = cells["mask8"] if cells["mask8"].any() else np.ones_like(cells["mask8"])
    stack = [cells["slope"] * np.float32(PIXEL_MM)]
    if "vector" in cells:
        stack += [cells["vector"], cells["period"][None] / np.float32(factor)]
    filled = _fill_outside(np.concatenate(stack, 0).astype(np.float32), m8)
    big = cells_to_frame(filled, (h, w), img_n.shape)
    outside = ~np.asarray(mask, bool)
    nan = np.float32(np.nan)
    orientation = period = None
    if "vector" in cells:
        # half the doubled angle; cv2.phase is within 0.01 deg of arctan2 and 50x faster here
        orientation = cv2.phase(big[2], big[3], angleInDegrees=True)
        orientation *= np.float32(0.5)
        orientation[orientation >= 180.0] -= np.float32(180.0)   # phase may return 360
        period = big[4]
        np.copyto(orientation, nan, where=outside)
        np.copyto(period, nan, where=outside)
    gradient = big[:2]
    np.copyto(gradient, nan, where=outside[None])
    return NetworkOutput(orientation, period, gradient, time.perf_counter() - t0)
