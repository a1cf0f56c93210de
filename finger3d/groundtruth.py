"""Ground truth of a synthetic capture, resampled into the pipeline's preprocessed frame.

``truth_to_preprocessed(truth, prep)`` places every truth map exactly where
``finger3d.preprocess.preprocess`` puts the image: it resamples with the same 2x3 affine
``prep.transform`` (input px -> preprocessed px, cv2 convention on (x, y, 1)) and the same
helper ``preprocess.to_preprocessed``, then transforms the quantities themselves:

- orientation (deg, CCW from +x as seen on screen): the ridge direction (cos t, -sin t) in
  (x, y) is mapped by the linear part A of the transform;
- period (px): times the scale sqrt(|det A|) (preprocessed px per input px);
- gradient (mm per px): g' = A^-T g (chain rule), so it is in mm per preprocessed px;
- depth (mm): resampled, then re-zeroed at its minimum inside the returned mask (the visible
  point closest to the camera, the apex).
"""
from __future__ import annotations

from typing import Any

import numpy as np


def _warp(map_: np.ndarray, transform: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Resample a float map (NaN = no data) into the preprocessed frame, NaN outside."""
    try:
        from .preprocess import to_preprocessed
    except ImportError:  # preprocessing not installed yet: the same cv2 semantics
        to_preprocessed = None
    if to_preprocessed is not None:
        return np.asarray(to_preprocessed(map_, transform, shape), np.float32)
    import cv2

    m = np.asarray(map_, np.float32)
    valid = np.isfinite(m).astype(np.float32)
    val = cv2.warpAffine(np.nan_to_num(m), np.asarray(transform, np.float64), (shape[1], shape[0]),
                         flags=cv2.INTER_LINEAR, borderValue=0.0)
    wt = cv2.warpAffine(valid, np.asarray(transform, np.float64), (shape[1], shape[0]),
                        flags=cv2.INTER_LINEAR, borderValue=0.0)
    out = np.full(shape, np.nan, np.float32)
    ok = wt > 0.5
    out[ok] = val[ok] / wt[ok]
    return out


def truth_to_preprocessed(truth: Any, prep: Any) -> dict[str, np.ndarray]:
    """Truth maps of ``truth`` (a ``finger3d.synth.GroundTruth``, image frame) in the frame of
    ``prep`` (a ``finger3d.preprocess.Preprocessed``, or anything with ``transform`` (2x3) and
    ``mask`` (H, W)).

    Returns a dict of float32 maps in the preprocessed frame, NaN outside ``mask``:
    ``mask`` (bool: truth finger mask there), ``valid`` (bool: mask & prep.mask & all maps
    finite), ``depth`` mm (0 at the minimum), ``gradient`` (2, H, W) mm per preprocessed px,
    ``orientation`` deg [0, 180), ``period`` preprocessed px, ``slope`` (2, H, W) = gradient /
    PIXEL_MM.
    """
    from .units import PIXEL_MM

    transform = np.asarray(prep.transform, np.float64)
    shape = tuple(np.asarray(prep.mask).shape)
    a = transform[:, :2]
    tmask = np.asarray(truth.mask, bool)
    mask = _warp(np.where(tmask, 1.0, 0.0).astype(np.float32), transform, shape)
    mask = np.nan_to_num(mask) > 0.5

    def warp_in(x: np.ndarray) -> np.ndarray:
        return _warp(np.where(tmask, x, np.nan).astype(np.float32), transform, shape)

    depth = warp_in(np.asarray(truth.depth, np.float32))
    grad = np.asarray(truth.gradient, np.float32)
    gx, gy = warp_in(grad[0]), warp_in(grad[1])
    ainv_t = np.linalg.inv(a).T
    gxp = ainv_t[0, 0] * gx + ainv_t[0, 1] * gy
    gyp = ainv_t[1, 0] * gx + ainv_t[1, 1] * gy

    t = np.radians(np.asarray(truth.orientation, np.float32))
    c2, s2 = warp_in(np.cos(2 * t)), warp_in(np.sin(2 * t))
    t_in = 0.5 * np.arctan2(s2, c2)
    dx, dy = np.cos(t_in), -np.sin(t_in)
    dxp = a[0, 0] * dx + a[0, 1] * dy
    dyp = a[1, 0] * dx + a[1, 1] * dy
    ori = np.remainder(np.degrees(np.arctan2(-dyp, dxp)), 180.0)

    scale = float(np.sqrt(abs(np.linalg.det(a))))
    period = warp_in(np.asarray(truth.period, np.float32)) * scale

    gradient = np.stack([gxp, gyp]).astype(np.float32)
    valid = (mask & np.asarray(prep.mask, bool) & np.isfinite(depth) & np.isfinite(ori)
             & np.isfinite(period) & np.isfinite(gradient).all(0))
    nan = np.float32(np.nan)
    if valid.any():
        depth = depth - np.nanmin(np.where(valid, depth, np.nan))
    out = {
        "mask": mask,
        "valid": valid,
        "depth": np.where(valid, depth, nan).astype(np.float32),
        "gradient": np.where(valid[None], gradient, nan).astype(np.float32),
        "orientation": np.where(valid, ori, nan).astype(np.float32),
        "period": np.where(valid, period, nan).astype(np.float32),
    }
    out["slope"] = (out["gradient"] / PIXEL_MM).astype(np.float32)
    return out


def load_truth_file(path) -> Any:
    """``finger3d.synth.load_truth``, also reading files from earlier generator versions (which
    stored ``meta_json`` as a 1-element array)."""
    import json

    from .synth import load_truth

    try:
        return load_truth(path)
    except (ValueError, KeyError):
        from .synth import GroundTruth

        with np.load(path, allow_pickle=False) as z:
            meta = z["meta_json"]
            meta = json.loads(str(meta.reshape(-1)[0]))
            maps = {k: z[k].astype(np.float32) for k in z.files if k not in ("mask", "meta_json")}
            return GroundTruth(mask=z["mask"].astype(bool), meta=meta, **maps)
