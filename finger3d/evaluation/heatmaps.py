"""Ground-truth-free heatmaps of a reconstruction: where to trust it on a real photo.

Every function takes arrays and returns a float32 map of the same shape, NaN outside the mask;
all are vectorised (OpenCV / numpy, no loop over pixels). :data:`HEATMAPS` names each with
its one-line meaning, unit and frame (what the app shows beside the picture), and
:func:`reconstruction_heatmaps` computes them all for a :class:`finger3d.pipeline.Reconstruction`.

- :func:`period_ratio`: local ridge period of a print / its mean over the print (a distortion
  proxy: an ideal rolled print has a uniform period, so 1 everywhere).
- :func:`gradient_curl`: curl of the network's gradient, d gx / dy - d gy / dx (1/mm): zero for
  the gradient of any surface, so it measures how far the estimated slopes are from integrable.
- :func:`orientation_disagreement` / :func:`period_disagreement`: network vs the classical
  estimators of :mod:`finger3d.ridges` on the preprocessed image.
- :func:`quality`: orientation coherence x ridge contrast, in [0, 1].

Frames: ``period_ratio`` in the frame of the print it is given (an unwarped 500 ppi print);
all others in the preprocessed frame (0.05 mm per px).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import cv2
import numpy as np

from .. import ridges
from ..units import PIXEL_MM


def _mask(mask: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    return np.ones(shape[-2:], bool) if mask is None else np.asarray(mask, bool)


def _nan_outside(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = np.asarray(values, np.float32).copy()
    out[~mask] = np.nan
    return out


def _masked_gauss(values: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return values
    w = (mask & np.isfinite(values)).astype(np.float32)
    num = cv2.GaussianBlur(np.where(w > 0, values, 0.0).astype(np.float32), (0, 0), sigma)
    den = cv2.GaussianBlur(w, (0, 0), sigma)
    with np.errstate(invalid="ignore", divide="ignore"):
        return num / den


# ----------------------------------------------------------------------------- the maps
def period_ratio(image: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Local ridge period (``ridges.ridge_period_map``) / its mean inside ``mask``.

    1 = the print's mean period; > 1 stretched, < 1 compressed. Unitless; NaN outside.
    """
    img = np.nan_to_num(np.asarray(image, np.float32), nan=1.0)
    m = _mask(mask, img.shape)
    period = ridges.ridge_period_map(img, m)
    valid = m & np.isfinite(period)
    if not valid.any():
        return np.full(img.shape, np.nan, np.float32)
    return _nan_outside(period / float(np.mean(period[valid])), valid)


def gradient_curl(gradient: np.ndarray, mask: np.ndarray | None = None,
                  smoothing_sigma_px: float = 2.0) -> np.ndarray:
    """Curl of a gradient field, d gx / dy - d gy / dx, in 1/mm.

    ``gradient``: (2, H, W) = (gx, gy), mm per preprocessed px (``Reconstruction.gradient``).
    Central differences, NaN where a neighbour is outside the mask (eroded by one pixel),
    then a masked Gaussian of ``smoothing_sigma_px``. Zero for an integrable field.
    """
    g = np.asarray(gradient, np.float32)
    m = _mask(mask, g.shape) & np.all(np.isfinite(g), axis=0)
    inner = cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8),
                      borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    gx, gy = (np.where(m, c, 0.0).astype(np.float32) for c in g)
    dgx_dy = np.gradient(gx, axis=0)
    dgy_dx = np.gradient(gy, axis=1)
    curl = (dgx_dy - dgy_dx) / PIXEL_MM ** 2  # (mm / px^2) / (mm^2 / px^2) = 1 / mm
    curl = _masked_gauss(np.where(inner, curl, np.nan), inner, smoothing_sigma_px)
    return _nan_outside(curl, inner)


def orientation_disagreement(orientation_deg: np.ndarray, image: np.ndarray,
                             mask: np.ndarray | None = None,
                             smoothing_sigma_px: float = 7.0) -> np.ndarray:
    """Angle (deg, 0-90) between an orientation map (deg, [0, 180), CCW on screen — the
    network's) and the classical structure-tensor orientation (``ridges.orientation_field``)
    of ``image``."""
    m = _mask(mask, np.shape(image))
    classical = ridges.orientation_field(np.nan_to_num(np.asarray(image, np.float32), nan=1.0), m,
                                         smoothing_sigma_px=smoothing_sigma_px)
    diff = np.abs((np.asarray(orientation_deg, np.float32) - classical + 90.0) % 180.0 - 90.0)
    return _nan_outside(diff, m & np.isfinite(diff))


def period_disagreement(period_px: np.ndarray, image: np.ndarray,
                        mask: np.ndarray | None = None) -> np.ndarray:
    """Relative difference of a period map (px, the network's) from the classical local
    Fourier period (``ridges.ridge_period_map``) of ``image``: ``period / classical - 1``."""
    m = _mask(mask, np.shape(image))
    classical = ridges.ridge_period_map(np.nan_to_num(np.asarray(image, np.float32), nan=1.0), m)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.asarray(period_px, np.float32) / classical - 1.0
    return _nan_outside(rel, m & np.isfinite(rel))


def quality(image: np.ndarray, mask: np.ndarray | None = None, period_px: float = 10.0
            ) -> np.ndarray:
    """Local quality in [0, 1]: orientation coherence (structure tensor, ``ridges``) x ridge
    contrast (local RMS of the ridge band / its 95th percentile in the mask, capped at 1)."""
    img = np.nan_to_num(np.asarray(image, np.float32), nan=1.0)
    m = _mask(mask, img.shape)
    _, coherence = ridges.orientation_field(img, m, return_coherence=True)
    band = cv2.GaussianBlur(img, (0, 0), 0.1 * period_px) - cv2.GaussianBlur(img, (0, 0), 0.6 * period_px)
    rms = np.sqrt(np.maximum(_masked_gauss(band * band, m, 0.8 * period_px), 0.0))
    ref = float(np.nanpercentile(rms[m], 95)) if m.any() else 1.0
    contrast = np.clip(rms / max(ref, 1e-6), 0.0, 1.0)
    return _nan_outside(np.nan_to_num(coherence) * contrast, m)


# ----------------------------------------------------------------------------- registry
def _print_inputs(rec: Any, method: str | None) -> tuple:
    res = rec.unwarp(method or "ellipsoidal")
    return res.image, res.mask


@dataclass(frozen=True)
class Heatmap:
    """One ground-truth-free map: what it means (one line, for the app), its unit and frame,
    the array function, and ``inputs(rec, method)`` giving that function's arguments from a
    :class:`~finger3d.pipeline.Reconstruction` (``method``: the unwarp, for ``per_print`` maps)."""

    name: str
    meaning: str
    unit: str
    frame: str                 # "print" (an unwarped print) | "preprocessed"
    function: Callable[..., np.ndarray]
    inputs: Callable[[Any, str | None], tuple]
    per_print: bool = False

    def from_reconstruction(self, rec: Any, method: str | None = None) -> np.ndarray:
        """The map for ``rec`` (and the unwarp ``method`` when ``per_print``)."""
        return self.function(*self.inputs(rec, method))

    def render(self, values: np.ndarray, background: np.ndarray | None = None) -> np.ndarray:
        """RGB uint8 picture with a colour bar (:func:`finger3d.evaluation.distortion.heatmap_rgb`)."""
        from .distortion import heatmap_rgb

        return heatmap_rgb(values, background, unit=self.unit)


HEATMAPS: dict[str, Heatmap] = {h.name: h for h in (
    Heatmap("period_ratio",
            "local ridge period / the print's mean: 1 everywhere on an ideal rolled print; "
            ">1 stretched, <1 compressed by the unwarping",
            "ratio", "print", period_ratio, _print_inputs, per_print=True),
    Heatmap("curl",
            "curl of the network's surface gradient (1/mm): 0 where the slopes are those of a "
            "real surface; large where they cannot be integrated consistently",
            "1/mm", "preprocessed", gradient_curl, lambda rec, _: (rec.gradient, rec.mask)),
    Heatmap("orientation_disagreement",
            "angle between the network's and the classical (structure tensor) ridge orientation, "
            "deg: small where both agree",
            "deg", "preprocessed", orientation_disagreement,
            lambda rec, _: (rec.orientation, rec.preprocessed, rec.mask)),
    Heatmap("period_disagreement",
            "network ridge period / classical (local Fourier) period - 1: 0 where both agree",
            "ratio", "preprocessed", period_disagreement,
            lambda rec, _: (rec.period, rec.preprocessed, rec.mask)),
    Heatmap("quality",
            "local quality, orientation coherence x ridge contrast (0-1): low where ridges are "
            "faint, blurred or broken",
            "0-1", "preprocessed", quality, lambda rec, _: (rec.preprocessed, rec.mask)),
)}


def reconstruction_heatmaps(rec: Any, methods: Sequence[str] = ("raw", "ellipsoidal", "cylindrical")
                            ) -> dict[str, np.ndarray]:
    """Every map of :data:`HEATMAPS` for ``rec``; per-print maps once per unwarp method, keyed
    ``"period_ratio:<method>"``, the others by their name."""
    out: dict[str, np.ndarray] = {}
    for h in HEATMAPS.values():
        if h.per_print:
            for method in methods:
                out[f"{h.name}:{method}"] = h.from_reconstruction(rec, method)
        else:
            out[h.name] = h.from_reconstruction(rec)
    return out
