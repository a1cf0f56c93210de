"""Pictures for the 2D panels: colour maps with a colour bar, overlays, captions, PNG data URIs.

Everything here takes numpy arrays in (row, col) order and returns uint8 RGB images; no pipeline
step is computed here, only drawn.
"""
from __future__ import annotations

import base64
from functools import lru_cache

import cv2
import numpy as np

from finger3d.io import encode_png, to_uint8

NAN_RGB = (235, 235, 235)  # colour of pixels outside the mask / without a value
BAR_WIDTH = 16             # px of the colour bar strip
FONT = cv2.FONT_HERSHEY_SIMPLEX


@lru_cache(maxsize=16)
def _lut(cmap: str) -> np.ndarray:
    """256x3 uint8 lookup table of a matplotlib colour map."""
    from matplotlib import colormaps

    return (colormaps[cmap](np.linspace(0.0, 1.0, 256))[:, :3] * 255.0 + 0.5).astype(np.uint8)


def grey_rgb(image: np.ndarray) -> np.ndarray:
    """float [0, 1] (or uint8) grey image -> uint8 RGB."""
    g = image if image.dtype == np.uint8 else to_uint8(image)
    return np.repeat(g[..., None], 3, axis=2)


def robust_range(values: np.ndarray, symmetric: bool = False, pct: float = 1.0) -> tuple[float, float]:
    """(lo, hi) from the finite values, ignoring ``pct`` percent at each end."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return (-1.0, 1.0) if symmetric else (0.0, 1.0)
    if symmetric:
        m = float(np.percentile(np.abs(v), 100.0 - pct)) or 1e-6
        return -m, m
    lo, hi = (float(x) for x in np.percentile(v, [pct, 100.0 - pct]))
    return (lo, hi) if hi > lo else (lo, lo + 1e-6)


def colorize(values: np.ndarray, cmap: str = "viridis", vrange: tuple[float, float] | None = None,
             symmetric: bool = False) -> tuple[np.ndarray, tuple[float, float]]:
    """Map a float array to uint8 RGB with ``cmap``; NaN becomes light grey.

    Returns (rgb, (lo, hi)) so the caller can draw the matching colour bar.
    """
    vals = np.asarray(values, np.float32)
    lo, hi = vrange if vrange is not None else robust_range(vals, symmetric)
    finite = np.isfinite(vals)
    idx = np.clip((np.nan_to_num(vals, nan=lo) - lo) / (hi - lo) * 255.0, 0, 255).astype(np.uint8)
    rgb = _lut(cmap)[idx]
    rgb[~finite] = NAN_RGB
    return rgb, (lo, hi)


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def with_colorbar(rgb: np.ndarray, cmap: str, vrange: tuple[float, float], unit: str = "") -> np.ndarray:
    """Append a vertical colour bar with its end values (and unit) to the right of ``rgb``."""
    h = rgb.shape[0]
    scale = max(0.35, h / 900.0)
    label_w = int(70 * scale / 0.5)
    bar = _lut(cmap)[np.linspace(255, 0, h).astype(np.uint8)]
    strip = np.repeat(bar[:, None, :], max(BAR_WIDTH, h // 30), axis=1)
    labels = np.full((h, label_w, 3), 255, np.uint8)
    thick = max(1, int(round(scale * 2)))
    lo, hi = vrange
    for text, y in ((_fmt(hi), int(22 * scale / 0.5)), (_fmt(lo), h - 6)):
        cv2.putText(labels, text, (4, y), FONT, scale, (0, 0, 0), thick, cv2.LINE_AA)
    if unit:
        cv2.putText(labels, unit, (4, h // 2), FONT, scale, (60, 60, 60), thick, cv2.LINE_AA)
    gap = np.full((h, 4, 3), 255, np.uint8)
    return np.concatenate([rgb, gap, strip, labels], axis=1)


def caption(rgb: np.ndarray, text: str) -> np.ndarray:
    """Write ``text`` in the top-left corner of ``rgb`` on a white box (in place copy)."""
    out = rgb.copy()
    scale = max(0.4, out.shape[0] / 900.0)
    thick = max(1, int(round(scale * 2)))
    (tw, th), base = cv2.getTextSize(text, FONT, scale, thick)
    cv2.rectangle(out, (2, 2), (8 + tw, 10 + th + base), (255, 255, 255), -1)
    cv2.putText(out, text, (5, 6 + th), FONT, scale, (180, 0, 0), thick, cv2.LINE_AA)
    return out


def draw_mask_outline(rgb: np.ndarray, mask: np.ndarray, color=(0, 200, 0), thickness: int = 2) -> np.ndarray:
    """Draw the outline of a boolean mask on a copy of ``rgb``."""
    out = np.ascontiguousarray(rgb.copy())
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, color, thickness, cv2.LINE_AA)
    return out


def draw_circle(rgb: np.ndarray, centre_xy: tuple[float, float], radius: float,
                color=(220, 40, 40), thickness: int = 2) -> np.ndarray:
    """Draw a circle (centre in (x, y) px) on a copy of ``rgb``."""
    out = np.ascontiguousarray(rgb.copy())
    c = (int(round(centre_xy[0])), int(round(centre_xy[1])))
    cv2.circle(out, c, int(round(radius)), color, thickness, cv2.LINE_AA)
    return out


def draw_points(rgb: np.ndarray, points_xy: np.ndarray, angles_deg: np.ndarray | None = None,
                color=(230, 30, 30), radius: int = 4) -> np.ndarray:
    """Draw minutiae: small circles at (x, y) with a tick in the direction ``angles_deg``."""
    out = np.ascontiguousarray(rgb.copy())
    for i, (x, y) in enumerate(np.asarray(points_xy, float).reshape(-1, 2)):
        c = (int(round(x)), int(round(y)))
        cv2.circle(out, c, radius, color, 1, cv2.LINE_AA)
        if angles_deg is not None:
            a = np.deg2rad(float(angles_deg[i]))
            tip = (int(round(x + 3 * radius * np.cos(a))), int(round(y - 3 * radius * np.sin(a))))
            cv2.line(out, c, tip, color, 1, cv2.LINE_AA)
    return out


def fit_width(rgb: np.ndarray, max_width: int) -> np.ndarray:
    """Shrink (never enlarge) so the width is at most ``max_width`` px."""
    h, w = rgb.shape[:2]
    if w <= max_width:
        return rgb
    return cv2.resize(rgb, (max_width, max(1, round(h * max_width / w))), interpolation=cv2.INTER_AREA)


def data_uri(rgb: np.ndarray) -> str:
    """PNG data URI of a uint8 grey or RGB image (lossless, so ridges stay sharp; fast zlib level)."""
    arr = np.ascontiguousarray(rgb)
    if arr.ndim == 3:
        arr = arr[..., ::-1]  # OpenCV writes BGR
    ok, buf = cv2.imencode(".png", arr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:  # pragma: no cover - OpenCV refuses only empty images
        buf = np.frombuffer(encode_png(rgb), np.uint8)
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")
