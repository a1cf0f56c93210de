"""TEMPORARY stand-in for ``finger3d.reconstruct`` while ``finger3d/pipeline.py`` is being written.

It only exists so the app and its browser tests can be built before the real pipeline lands; the
adapter uses it only when ``finger3d.reconstruct`` is missing, and it is deleted as soon as the
pipeline is in. It is deliberately crude (an ellipse-shaped surface, not the paper's method).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import cv2
import numpy as np

from finger3d.config import PipelineConfig
from finger3d.units import PIXEL_MM


@dataclass
class StandInReconstruction:
    """Mimics the attributes of ``finger3d.pipeline.Reconstruction`` that the app reads."""

    input_image: np.ndarray
    config: PipelineConfig
    preprocessed: np.ndarray = None
    mask: np.ndarray = None
    orientation: np.ndarray = None
    period: np.ndarray = None
    gradient: np.ndarray = None
    depth: np.ndarray = None
    prep: SimpleNamespace = None
    timings: dict = field(default_factory=dict)
    _unwarps: dict = field(default_factory=dict)

    def rerun(self, config: PipelineConfig) -> "StandInReconstruction":
        return standin_reconstruct(self.input_image, config)

    def unwarp(self, method: str):
        if method not in self._unwarps:
            t0 = time.perf_counter()
            img = self.preprocessed.copy()
            img[~self.mask] = 1.0
            if method != "raw":
                h, w = img.shape
                xs = np.arange(w, dtype=np.float32)
                stretch = 1.0 + 0.15 * ("nonparametric" in method or "ellipsoidal" in method)
                map_x = np.tile((xs - w / 2) / stretch + w / 2, (h, 1)).astype(np.float32)
                map_y = np.tile(np.arange(h, dtype=np.float32)[:, None], (1, w))
                img = cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR, borderValue=1.0)
            self._unwarps[method] = SimpleNamespace(image=img, mask=img < 1.0, method=method,
                                                    seconds=time.perf_counter() - t0)
            self.timings[f"unwarp {method}"] = self._unwarps[method].seconds
        return self._unwarps[method]

    def mesh(self):
        import trimesh

        h, w = self.depth.shape
        step = 4
        rr, cc = np.mgrid[0:h:step, 0:w:step]
        z = self.depth[rr, cc]
        ok = np.isfinite(z)
        idx = -np.ones(z.shape, int)
        idx[ok] = np.arange(ok.sum())
        verts = np.stack([cc[ok] * PIXEL_MM, rr[ok] * PIXEL_MM, z[ok]], 1)
        a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
        faces = np.concatenate([np.stack([a, c, b], -1)[(a >= 0) & (b >= 0) & (c >= 0)],
                                np.stack([b, c, d], -1)[(b >= 0) & (c >= 0) & (d >= 0)]])
        grey = (np.clip(self.preprocessed[rr, cc][ok], 0, 1) * 255).astype(np.uint8)
        colors = np.stack([grey, grey, grey, np.full_like(grey, 255)], 1)
        return trimesh.Trimesh(verts, faces, vertex_colors=colors, process=False)


def standin_reconstruct(image: np.ndarray, config: PipelineConfig) -> StandInReconstruction:
    """Crude reconstruction with the same outputs as the real one (see module docstring)."""
    t0 = time.perf_counter()
    pc = config.preprocess
    g = cv2.GaussianBlur(image, (0, 0), 3)
    thr = pc.segmentation_threshold if pc.segmentation_threshold is not None else float(g.mean())
    mask = g > thr if g[g.shape[0] // 2, g.shape[1] // 2] > thr else g < thr
    yaw = pc.yaw_deg if pc.yaw_deg is not None else 0.0
    h, w = image.shape
    m = cv2.getRotationMatrix2D((w / 2, h / 2), yaw, 1.0)
    rot = cv2.warpAffine(image, m, (w, h), borderValue=0.0)
    mask = cv2.warpAffine(mask.astype(np.uint8), m, (w, h)) > 0
    clahe = cv2.createCLAHE(clipLimit=pc.clahe_clip_limit, tileGridSize=(pc.clahe_tile_size,) * 2)
    pre = clahe.apply((rot * 255).astype(np.uint8)).astype(np.float32) / 255.0
    t1 = time.perf_counter()
    rr, cc = np.nonzero(mask)
    cx, cy = cc.mean(), rr.mean()
    rx = max(1.0, (cc.max() - cc.min()) / 2)
    xn = np.clip((np.arange(w) - cx) / rx, -1, 1)
    depth = np.tile(rx * PIXEL_MM * (1 - np.sqrt(1 - 0.98 * xn ** 2)), (h, 1)).astype(np.float32)
    depth[~mask] = np.nan
    gy, gx = np.gradient(depth)
    r = np.sqrt(mask.sum() * pc.central_disk_fraction / np.pi)
    prep = SimpleNamespace(disk_centre_xy=(cx, cy), disk_radius_px=r, yaw_deg=yaw, input_mask=mask,
                           transform=m)
    rec = StandInReconstruction(image, config, pre, mask,
                                np.where(mask, (np.arange(w)[None, :] % 180).astype(np.float32), np.nan),
                                np.where(mask, np.float32(pc.target_ridge_period_px), np.nan),
                                np.stack([gx, gy]).astype(np.float32), depth, prep)
    rec.timings = {"preprocess": t1 - t0, "network": 0.0, "reconstruction": time.perf_counter() - t1}
    return rec

