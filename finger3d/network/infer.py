"""Inference wrapper: ``GradientEstimator(weights_path).predict(image, mask) -> NetworkOutput``.

torch is imported on the first ``GradientEstimator`` construction, never at package import.
Inference is deterministic (eval mode, no dropout, fixed thread count). ``runtime="onnxruntime"``
runs the same modules exported to ONNX (``finger3d.network.onnx_runtime``); torch is the
fallback, with a warning, when onnxruntime is not installed.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..units import PIXEL_MM

STRIDE = 8


@dataclass
class NetworkOutput:
    """Network maps in the preprocessed frame (NaN outside the mask).

    orientation: (H, W) float32 deg in [0, 180), CCW from +x as seen on screen (eq. 1).
    period: (H, W) float32 ridge period in preprocessed px.
    gradient: (2, H, W) float32 (gx, gy) = d depth/dx, d depth/dy in mm per preprocessed px.
    seconds: wall time of the network forward pass and upsampling.
    Orientation and period are None for the "plain" variant.
    """

    orientation: np.ndarray | None
    period: np.ndarray | None
    gradient: np.ndarray
    seconds: float


#: the prior's slopes are clipped to this (the labels' range; its rim reaches ~20)
PRIOR_MAX_SLOPE = 5.0


def prior_cells(mask: np.ndarray) -> np.ndarray:
    """(2, ceil(H/8), ceil(W/8)) float32 ellipse-prior slope (dimensionless, ``ellipse_prior``
    of the whole ``mask``, clipped to +-PRIOR_MAX_SLOPE, 0 outside) averaged over 8x8 cells."""
    import cv2

    m = np.asarray(mask, bool)
    h, w = m.shape
    m = np.pad(m, ((0, (-h) % STRIDE), (0, (-w) % STRIDE)))
    slope = ellipse_prior_slope(m)
    np.clip(slope, -PRIOR_MAX_SLOPE, PRIOR_MAX_SLOPE, out=slope)
    size = (m.shape[1] // STRIDE, m.shape[0] // STRIDE)
    return np.stack([cv2.resize(s, size, interpolation=cv2.INTER_AREA) for s in slope])  # cell means


def ellipse_prior_slope(mask: np.ndarray, depth_ratio: float = 0.8,
                        smooth_rows_px: float = 4.0) -> np.ndarray:
    """The slope of :func:`finger3d.surface.silhouette.ellipse_prior` (d depth / dx, d depth / dy,
    dimensionless), float32 (2, H, W), 0 outside the mask and where it is undefined.

    The same per-row half ellipses (smoothed widths and centres, the rim bound half a pixel
    inside), worked in pixels and float32, without the depth map: gy is the central difference
    of the ellipse depth along columns (one-sided at the mask border), which the depth's offset
    does not change. Agrees with ``ellipse_prior(mask)[1] / PIXEL_MM`` to float32 rounding.
    """
    from ..surface.silhouette import row_extent, smooth_rows

    m = np.asarray(mask, bool)
    h, w = m.shape
    out = np.zeros((2, h, w), np.float32)
    rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
    if rows.size == 0:
        return out
    # the mask's bounding box only (0 outside it); x and the centres stay in the frame's columns
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    width, centre = (smooth_rows(x, smooth_rows_px) for x in row_extent(m, 1.0))
    box = m[r0:r1, c0:c1]
    a = (0.5 * width[r0:r1]).astype(np.float32)[:, None]
    c = centre[r0:r1].astype(np.float32)[:, None]
    x = np.arange(c0, c1, dtype=np.float32)[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        t_max = np.maximum(1.0 - 0.5 / a, 0.0)
        t = np.clip((x - c) / a, -t_max, t_max)
        root = np.sqrt(np.maximum(1.0 - t * t, np.float32(1e-6)))
        gx = np.float32(depth_ratio) * t / root
        z = np.float32(-depth_ratio) * a * root
    # gy: the mean of the backward and forward differences that stay inside the mask (z is
    # finite on every mask row)
    both = box[1:] & box[:-1]
    diff = np.where(both, z[1:] - z[:-1], np.float32(0.0))
    num = np.zeros(box.shape, np.float32)
    cnt = np.zeros(box.shape, np.float32)
    num[1:] += diff
    num[:-1] += diff
    cnt[1:] += both
    cnt[:-1] += both
    with np.errstate(invalid="ignore", divide="ignore"):
        gy = num / cnt
    np.copyto(out[0, r0:r1, c0:c1], gx, where=box)
    np.copyto(out[1, r0:r1, c0:c1], gy, where=box & (cnt > 0))
    return out


def cells_to_pixels(cells: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Nearest x8 upsampling of (C, h, w) cells, cropped to ``shape`` (the model averages
    them back over the same cells)."""
    big = np.repeat(np.repeat(cells, STRIDE, axis=-2), STRIDE, axis=-1)
    return np.ascontiguousarray(big[..., : shape[0], : shape[1]])


def network_input(image: np.ndarray, mask: np.ndarray, prior: np.ndarray | None = None) -> np.ndarray:
    """(2, H, W) float32 network input: image standardised inside the mask (0 outside), mask +-1;
    (4, H, W) with ``prior`` (2, H, W) slope channels appended (0 outside the mask).

    ``image`` float in [0, 1] (preprocessed frame), ``mask`` bool. Zero mean / unit std inside
    the mask makes the input independent of brightness and contrast.
    """
    img = np.asarray(image, np.float32)
    m = np.asarray(mask, bool)
    out = np.zeros((2 if prior is None else 4,) + img.shape, np.float32)
    if m.any():
        vals = img[m]
        mu, sd = float(vals.mean()), float(vals.std())
        out[0][m] = (vals - mu) / max(sd, 1e-3)
    out[1] = np.where(m, 1.0, -1.0)
    if prior is not None:
        out[2:] = np.where(m[None], prior, 0.0)
    return out


def pad_to_stride(x: np.ndarray, stride: int = STRIDE) -> tuple[np.ndarray, tuple[int, int]]:
    """Pad (C, H, W) input at the bottom/right to multiples of ``stride`` (mask -1, others 0)."""
    _, h, w = x.shape
    ph, pw = (-h) % stride, (-w) % stride
    if ph or pw:
        x = np.pad(x, ((0, 0), (0, ph), (0, pw)))
        x[1, h:, :] = -1.0
        x[1, :, w:] = -1.0
    return x, (h, w)


def _fill_outside(values: np.ndarray, mask8: np.ndarray) -> np.ndarray:
    """Give cells outside ``mask8`` the value of the nearest inside cell (C, h, w)."""
    from scipy.ndimage import distance_transform_edt

    if mask8.all() or not mask8.any():
        return values
    _, (iy, ix) = distance_transform_edt(~mask8, return_indices=True)
    return values[:, iy, ix]


def upsample(values8: np.ndarray, mask8: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear x8 upsampling of (C, h, w) cell values to (C, H, W) preprocessed px.

    Cell (i, j) is centred on pixel (8 j + 3.5, 8 i + 3.5) (``align_corners=False``); values
    outside the 1/8 mask are first extrapolated from the nearest inside cell, so the border
    of the finger is not pulled towards zero by the gated outputs.
    """
    import cv2

    filled = _fill_outside(values8.astype(np.float32), mask8)
    c, h8, w8 = filled.shape
    big = np.stack([cv2.resize(filled[k], (w8 * STRIDE, h8 * STRIDE),
                               interpolation=cv2.INTER_LINEAR) for k in range(c)])
    return big[:, : shape[0], : shape[1]]


class GradientEstimator:
    """Runs the trained network on a preprocessed image.

    >>> est = GradientEstimator()            # shipped weights, assets/weights/gradnet.pt
    >>> out = est.predict(prep.image, prep.mask)
    >>> out.gradient.shape                   # (2, H, W), mm per preprocessed px
    """

    def __init__(self, weights_path: str | Path | None = None, threads: int = 1, model=None,
                 refine: bool = True, refiner=None, runtime: str = "torch"):
        """``refine``: apply the whole-finger refiner stored with the weights (if the file has
        one; ``finger3d.network.refine``); ``model`` / ``refiner``: use these modules instead
        of loading ``weights_path``; ``runtime``: "torch" or "onnxruntime" (the modules
        exported to ONNX on first use; torch with a warning when onnxruntime is missing).
        ``self.runtime`` is the runtime in use."""
        import torch

        from .weights import load_refiner, load_weights

        self._torch = torch
        self.threads = int(threads)
        self.refiner, self.refiner_meta = refiner, {}
        if model is not None:
            self.model, self.meta = model.eval(), {}
        else:
            self.model, self.meta = load_weights(weights_path)
            if refine and refiner is None:
                self.refiner, self.refiner_meta = load_refiner(weights_path)
        if not refine:
            self.refiner = None
        self.variant = self.model.spec.variant
        self.runtime = self._pick_runtime(runtime)
        self._onnx_network = self._onnx_refiner = None
        if self.runtime == "onnxruntime":
            self._start_onnxruntime()

    def _start_onnxruntime(self) -> None:
        """Export (or load the cached export of) the modules and open their sessions; on any
        failure (no ``onnx`` for the exporter, an unsupported layer) warn and stay on torch."""
        from .onnx_runtime import OnnxNetwork, OnnxRefiner

        try:
            self._onnx_network = OnnxNetwork(self.model, self.threads)
            if self.refiner is not None:
                self._onnx_refiner = OnnxRefiner(self.refiner, self.threads)
        except Exception as exc:  # noqa: BLE001 - the exporter raises assorted errors
            warnings.warn(f"cannot run the network on onnxruntime ({type(exc).__name__}: "
                          f"{str(exc)[:200]}): it runs on torch", RuntimeWarning, stacklevel=3)
            self._onnx_network = self._onnx_refiner = None
            self.runtime = "torch"

    @staticmethod
    def _pick_runtime(runtime: str) -> str:
        if runtime not in ("torch", "onnxruntime"):
            raise ValueError(f"unknown network runtime {runtime!r} (torch or onnxruntime)")
        if runtime == "onnxruntime":
            from .onnx_runtime import onnxruntime_available

            if not onnxruntime_available():
                warnings.warn("onnxruntime is not installed: the network runs on torch "
                              "(pip install onnxruntime for faster inference)", RuntimeWarning,
                              stacklevel=3)
                return "torch"
        return runtime

    def _forward_cells(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """The network's 1/8 cells (mask8, slope, vector, period) of a padded input."""
        if self._onnx_network is not None:
            return self._onnx_network(x)
        from .model import orientation_vector

        torch = self._torch
        prev = torch.get_num_threads()
        torch.set_num_threads(self.threads)
        try:
            with torch.inference_mode():
                out = self.model(torch.from_numpy(x)[None])
                res = {"mask8": out["mask"][0, 0].numpy() > 0.5,
                       "slope": out["slope"][0].numpy()}
                if "orientation" in out:
                    res["vector"] = orientation_vector(out["orientation"])[0].numpy()
                    res["period"] = out["period"][0, 0].numpy()
        finally:
            torch.set_num_threads(prev)
        return res

    def predict_cells(self, image: np.ndarray, mask: np.ndarray, refine: bool = True
                      ) -> dict[str, np.ndarray]:
        """Raw 1/8-resolution outputs as numpy: mask8 (h, w) bool, vector (2,h,w) eq.-1
        doubled-angle vector, period (h, w) px, slope (2, h, w) dimensionless. With a refiner
        (and ``refine``) "slope" is the refined one and "network_slope" the network's own."""
        torch = self._torch
        use_refiner = refine and self.refiner is not None
        prior8 = prior_cells(mask) if (self.model.spec.prior or use_refiner) else None
        prior = cells_to_pixels(prior8, np.shape(mask)) if self.model.spec.prior else None
        x, _ = pad_to_stride(network_input(image, mask, prior))
        res = self._forward_cells(x)
        if use_refiner and "vector" in res:
            from .refine import refine_slope

            res["network_slope"] = res["slope"]
            if self._onnx_refiner is not None:
                res["slope"] = refine_slope(self._onnx_refiner, res, prior8)
            else:
                prev = torch.get_num_threads()
                torch.set_num_threads(self.threads)
                try:
                    res["slope"] = refine_slope(self.refiner, res, prior8)
                finally:
                    torch.set_num_threads(prev)
        return res

    def predict(self, image: np.ndarray, mask: np.ndarray) -> NetworkOutput:
        """Orientation (deg), period (px), gradient (mm / preprocessed px) at full size."""
        t0 = time.perf_counter()
        mask = np.asarray(mask, bool)
        shape = mask.shape
        cells = self.predict_cells(image, mask)
        m8 = cells["mask8"]
        if not m8.any():  # finger thinner than a cell: use every cell
            m8 = np.ones_like(m8)
        stack = [cells["slope"] * PIXEL_MM]
        if "vector" in cells:
            stack += [cells["vector"], cells["period"][None]]
        big = upsample(np.concatenate(stack, 0), m8, shape)
        nan = np.float32(np.nan)
        gradient = np.where(mask[None], big[:2], nan).astype(np.float32)
        orientation = period = None
        if "vector" in cells:
            ang = np.remainder(0.5 * np.degrees(np.arctan2(big[3], big[2])), 180.0)
            orientation = np.where(mask, ang, nan).astype(np.float32)
            period = np.where(mask, big[4], nan).astype(np.float32)
        return NetworkOutput(orientation, period, gradient, time.perf_counter() - t0)
