"""Smooth random fields and small numeric helpers shared by the synthetic generator.

Everything here is vectorised numpy / OpenCV; no loops over pixels.
"""
from __future__ import annotations

import cv2
import numpy as np


def as_rng(rng_or_seed) -> np.random.Generator:
    """A numpy Generator from a Generator, a SeedSequence or an int seed."""
    if isinstance(rng_or_seed, np.random.Generator):
        return rng_or_seed
    return np.random.default_rng(rng_or_seed)


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], scale_px: float) -> np.ndarray:
    """Zero-mean, unit-std random field with correlation length about ``scale_px`` pixels.

    White noise on a coarse grid (one sample per ``scale_px``), upsampled with bicubic
    interpolation and blurred, so the cost does not grow with the correlation length.
    """
    h, w = shape
    step = max(float(scale_px), 1.0)
    gh, gw = int(np.ceil(h / step)) + 3, int(np.ceil(w / step)) + 3
    coarse = rng.standard_normal((gh, gw)).astype(np.float32)
    coarse = cv2.GaussianBlur(coarse, (0, 0), 0.7)
    big = cv2.resize(coarse, (int(gw * step), int(gh * step)), interpolation=cv2.INTER_CUBIC)
    off = int(step)
    field = big[off:off + h, off:off + w]
    if field.shape != (h, w):  # tiny fields: pad by edge replication
        field = np.pad(field, ((0, h - field.shape[0]), (0, w - field.shape[1])), mode="edge")
    field = field - field.mean()
    sd = field.std()
    return (field / sd if sd > 0 else field).astype(np.float32)


def bilinear(table: np.ndarray, row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a 2D (or (C, H, W)) ``table`` at fractional (row, col) indices.

    Indices are clipped to the table; computed in float64 so that look-up tables keep their
    precision (cv2.remap quantises the sub-pixel position to 1/32 px).
    """
    h, w = table.shape[-2:]
    r = np.clip(row, 0.0, h - 1.000001)
    c = np.clip(col, 0.0, w - 1.000001)
    r0 = r.astype(np.intp)      # floor (non-negative)
    c0 = c.astype(np.intp)
    fr = r - r0
    fc = c - c0
    flat = table.reshape(table.shape[:-2] + (h * w,))
    i00 = r0 * w + c0
    w00 = (1 - fr) * (1 - fc)
    w01 = (1 - fr) * fc
    w10 = fr * (1 - fc)
    w11 = fr * fc

    def one(t):
        return (t.take(i00) * w00 + t.take(i00 + 1) * w01 + t.take(i00 + w) * w10
                + t.take(i00 + w + 1) * w11)

    if flat.ndim == 1:
        return one(flat)
    return np.stack([one(t) for t in flat])


def blur_stack_sample(stack: list[np.ndarray], sigmas: np.ndarray, level_sigma: np.ndarray,
                      rows: np.ndarray | None = None, cols: np.ndarray | None = None) -> np.ndarray:
    """Blend between pre-blurred images ``stack`` (blur ``sigmas``, increasing) per pixel.

    ``level_sigma`` is the wanted blur per output pixel. With ``rows``/``cols`` the stack is
    sampled bilinearly at those fractional positions; otherwise it is used pixel for pixel.
    """
    s = np.clip(level_sigma, sigmas[0], sigmas[-1])
    k = np.clip(np.searchsorted(sigmas, s, side="right") - 1, 0, len(sigmas) - 2)
    lo = sigmas[k]
    hi = sigmas[k + 1]
    t = ((s - lo) / (hi - lo)).astype(np.float32)
    out = np.zeros(s.shape, np.float32)
    for i in range(len(sigmas) - 1):  # loop over blur levels (a handful), not pixels
        sel = k == i
        if not np.any(sel):
            continue
        if rows is None:
            a = stack[i][sel]
            b = stack[i + 1][sel]
        else:
            a = bilinear(stack[i], rows[sel], cols[sel])
            b = bilinear(stack[i + 1], rows[sel], cols[sel])
        out[sel] = a * (1 - t[sel]) + b * t[sel]
    return out


def remap_points(image: np.ndarray, x: np.ndarray, y: np.ndarray, border: float | None = None
                 ) -> np.ndarray:
    """``cv2.remap`` (bilinear, 1/32 px position precision) of ``image`` at points (x, y).

    For image texture only: use ``bilinear`` where the result is ground truth.
    """
    n = x.size
    cols = 1024
    rows = -(-n // cols)
    pad = rows * cols - n
    mx = np.pad(np.asarray(x, np.float32).ravel(), (0, pad)).reshape(rows, cols)
    my = np.pad(np.asarray(y, np.float32).ravel(), (0, pad)).reshape(rows, cols)
    if border is None:
        out = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    else:
        out = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=border)
    return out.ravel()[:n].reshape(np.shape(x))
