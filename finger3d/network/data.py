"""Training data: preprocessed images with labels at the network's 1/8 resolution, patches,
augmentation.

A ``Sample`` holds one capture in the *preprocessed frame* (exactly as the pipeline's
``finger3d.preprocess.preprocess`` places it): the enhanced image (uint8), the network mask,
and cell labels (one cell = 8x8 preprocessed px): ``mask8`` (more than half the cell has
valid truth), ``ori8`` deg (doubled-angle mean), ``per8`` px, ``slope8`` (2, h, w)
dimensionless slope (gradient in mm per preprocessed px / PIXEL_MM).

Label sources:

- synthetic (``prepare_synthetic``): the generator's exact truth through
  ``finger3d.groundtruth.truth_to_preprocessed``;
- depth maps (``prepare_depth``, the paper's way for a real 3D database): the depth map is
  resampled to the preprocessed frame, MLS-smoothed (``finger3d.surface.smooth.mls_smooth``),
  and differentiated; orientation and period come from ``finger3d.ridges``.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ..units import PIXEL_MM, TARGET_RIDGE_PERIOD_PX
from .infer import STRIDE, cells_to_pixels, network_input, prior_cells


@dataclass
class Sample:
    """One training capture in the preprocessed frame (H, W multiples of 8)."""

    image: np.ndarray        # (H, W) uint8, enhanced preprocessed image
    mask: np.ndarray         # (H, W) bool, the pipeline's segmentation mask (network input)
    mask8: np.ndarray        # (h, w) bool, cells with valid labels
    ori8: np.ndarray         # (h, w) float32 deg [0, 180)
    per8: np.ndarray         # (h, w) float32 preprocessed px
    slope8: np.ndarray       # (2, h, w) float32 dimensionless
    meta: dict[str, Any] = field(default_factory=dict)   # view, finger, capture, seed, source
    _prior8: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def prior8(self) -> np.ndarray:
        """(2, h, w) ellipse-prior slope cells of the whole mask (``infer.prior_cells``),
        computed on first use and kept (not saved: it follows from the mask)."""
        if self._prior8 is None:
            self._prior8 = prior_cells(self.mask)
        return self._prior8

    def save(self, path: Path) -> None:
        """Write atomically (a concurrent reader never sees a partial file)."""
        import os

        path = Path(path)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")
        np.savez_compressed(tmp, image=self.image, mask=self.mask, mask8=self.mask8,
                            ori8=self.ori8, per8=self.per8, slope8=self.slope8,
                            meta_json=json.dumps(self.meta))
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path) -> "Sample":
        with np.load(path) as z:
            return cls(z["image"], z["mask"], z["mask8"], z["ori8"], z["per8"], z["slope8"],
                       json.loads(str(z["meta_json"])))


def cell_labels(valid: np.ndarray, orientation: np.ndarray, period: np.ndarray,
                slope: np.ndarray, min_fraction: float = 0.5) -> dict[str, np.ndarray]:
    """Average full-resolution labels over 8x8 cells (inputs H, W multiples of 8).

    Orientation is averaged as the doubled-angle vector; period and slope as masked means.
    A cell is labelled when more than ``min_fraction`` of its pixels are ``valid``.
    """
    h, w = valid.shape[0] // STRIDE, valid.shape[1] // STRIDE

    def pool(x: np.ndarray) -> np.ndarray:
        return x.reshape(h, STRIDE, w, STRIDE).sum((1, 3))

    v = valid.astype(np.float64)
    n = pool(v)
    t = np.radians(np.nan_to_num(orientation))
    c2, s2 = pool(v * np.cos(2 * t)), pool(v * np.sin(2 * t))
    nn_ = np.maximum(n, 1)
    ori = np.remainder(np.degrees(0.5 * np.arctan2(s2, c2)), 180.0)
    per = pool(v * np.nan_to_num(period)) / nn_
    sl = np.stack([pool(v * np.nan_to_num(slope[k])) / nn_ for k in range(2)])
    m8 = n > min_fraction * STRIDE * STRIDE
    return {"mask8": m8, "ori8": np.where(m8, ori, 0).astype(np.float32),
            "per8": np.where(m8, per, TARGET_RIDGE_PERIOD_PX).astype(np.float32),
            "slope8": np.where(m8[None], sl, 0).astype(np.float32)}


def _crop_to_stride(*maps: np.ndarray) -> list[np.ndarray]:
    """Pad the trailing two axes at the bottom/right to multiples of 8 (zeros / False / NaN)."""
    out = []
    for m in maps:
        h, w = m.shape[-2:]
        pad = [(0, 0)] * (m.ndim - 2) + [(0, (-h) % STRIDE), (0, (-w) % STRIDE)]
        fill = np.nan if np.issubdtype(m.dtype, np.floating) else 0
        out.append(np.pad(m, pad, constant_values=fill))
    return out


def run_preprocess(image: np.ndarray, prep_config=None):
    """The pipeline's preprocessing of an input image (float [0,1] or uint8)."""
    from ..config import network_frame_preprocess
    from ..io import as_float_image
    from ..preprocess import preprocess

    return preprocess(as_float_image(image), prep_config or network_frame_preprocess())


def sample_from_maps(prep_image: np.ndarray, prep_mask: np.ndarray, valid: np.ndarray,
                     orientation: np.ndarray, period: np.ndarray, slope: np.ndarray,
                     meta: dict[str, Any]) -> Sample:
    """Build a ``Sample`` from full-resolution labels in the preprocessed frame."""
    img, pm, va, ori, per, sl = _crop_to_stride(
        np.asarray(prep_image, np.float32), np.asarray(prep_mask, bool), np.asarray(valid, bool),
        np.asarray(orientation, np.float32), np.asarray(period, np.float32),
        np.asarray(slope, np.float32))
    va = va & np.isfinite(sl).all(0) & np.isfinite(per) & np.isfinite(ori)
    cells = cell_labels(va, ori, per, sl)
    u8 = np.clip(np.nan_to_num(img) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return Sample(u8, pm, cells["mask8"], cells["ori8"], cells["per8"], cells["slope8"], meta)


def prepare_synthetic(image: np.ndarray, truth: Any, prep_config=None,
                      meta: dict[str, Any] | None = None) -> Sample:
    """A synthetic capture (input image + ``GroundTruth``) -> ``Sample`` via the real
    preprocessing and ``truth_to_preprocessed``."""
    from ..groundtruth import truth_to_preprocessed

    prep = run_preprocess(image, prep_config)
    t = truth_to_preprocessed(truth, prep)
    m = dict(meta or {})
    tm = getattr(truth, "meta", {}) or {}
    for k in ("view", "finger", "capture", "seed", "pose", "polarity"):
        if k in tm and k not in m:
            m[k] = tm[k]
    m["source"] = "synthetic"
    return sample_from_maps(prep.image, prep.mask, t["valid"], t["orientation"], t["period"],
                            t["slope"], m)


def prepare_depth(image: np.ndarray, depth: np.ndarray, prep_config=None,
                  meta: dict[str, Any] | None = None) -> Sample:
    """A photo with a (noisy) depth map in mm in the *input* frame -> ``Sample``, the paper's
    way: depth resampled to the preprocessed frame, MLS smoothing, gradients; orientation and
    period from the classical estimators of ``finger3d.ridges``."""
    from ..groundtruth import _warp
    from ..ridges import orientation_field, ridge_period_map
    from ..surface.smooth import mls_smooth

    prep = run_preprocess(image, prep_config)
    shape = prep.mask.shape
    d = _warp(np.asarray(depth, np.float32), prep.transform, shape)
    valid = prep.mask & np.isfinite(d)
    _, grad = mls_smooth(np.where(valid, d, np.nan), valid)
    grad = np.asarray(grad, np.float32)
    ori = orientation_field(prep.image, prep.mask)
    per = ridge_period_map(prep.image, prep.mask)
    valid = valid & np.isfinite(grad).all(0)
    m = dict(meta or {})
    m["source"] = "depth"
    return sample_from_maps(prep.image, prep.mask, valid, ori, per, grad / PIXEL_MM, m)


# ----------------------------------------------------------------------------- folders

def read_manifest(folder: Path) -> list[dict[str, str]]:
    """Rows of ``folder/manifest.csv`` (synth layout: image, truth, finger, capture, view, kind)."""
    with open(folder / "manifest.csv", newline="") as f:
        return list(csv.DictReader(f))


def synthetic_items(folder: Path, kinds: Iterable[str] = ("contactless",)) -> list[dict[str, str]]:
    """Manifest rows of contactless captures with truth (paths made absolute)."""
    rows = []
    for r in read_manifest(folder):
        if r.get("kind", "contactless") in kinds and r.get("truth"):
            r = dict(r)
            r["image"] = str(folder / r["image"])
            r["truth"] = str(folder / r["truth"])
            rows.append(r)
    return rows


def depth_items(folder: Path) -> list[dict[str, str]]:
    """``<name>.png`` photos with a depth map ``<name>_depth.npy`` or ``<name>.npz`` (key
    ``depth``, mm, input frame, NaN outside the finger)."""
    rows = []
    for img in sorted(folder.glob("*.png")):
        if img.stem.endswith("_depth"):
            continue
        for cand in (img.with_name(img.stem + "_depth.npy"), img.with_suffix(".npz")):
            if cand.exists():
                rows.append({"image": str(img), "depth": str(cand), "view": "front",
                             "finger": img.stem})
                break
    return rows


def load_depth(path: str | Path) -> np.ndarray:
    p = Path(path)
    if p.suffix == ".npy":
        return np.load(p).astype(np.float32)
    with np.load(p) as z:
        return z["depth"].astype(np.float32)


# ----------------------------------------------------------------------------- patches

@dataclass(frozen=True)
class AugmentConfig:
    """Photometric augmentation ranges (applied to the uint8-decoded image in [0, 1])."""

    brightness: float = 0.15       # additive, +- (fraction of full scale)
    contrast: tuple[float, float] = (0.6, 1.4)
    gamma: tuple[float, float] = (0.7, 1.4)
    blur_sigma: tuple[float, float] = (0.0, 1.2)  # preprocessed px; applied with p = 0.5
    noise_sigma: tuple[float, float] = (0.0, 0.06)
    polarity_p: float = 0.5        # invert ridges/valleys
    hflip_p: float = 0.5           # mirror left-right (orientation -> 180 - t, gx -> -gx)


def augment(img: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> np.ndarray:
    """Random brightness, contrast, gamma, blur, noise and polarity on a float image in [0,1]."""
    import cv2

    x = img.astype(np.float32)
    if rng.random() < cfg.polarity_p:
        x = 1.0 - x
    x = np.clip(x, 0, 1) ** rng.uniform(*cfg.gamma)
    x = (x - 0.5) * rng.uniform(*cfg.contrast) + 0.5 + rng.uniform(-cfg.brightness, cfg.brightness)
    if rng.random() < 0.5:
        s = rng.uniform(*cfg.blur_sigma)
        if s > 0.2:
            x = cv2.GaussianBlur(x, (0, 0), s)
    x = x + rng.normal(0.0, rng.uniform(*cfg.noise_sigma), x.shape).astype(np.float32)
    return np.clip(x, 0, 1)


def random_patch(s: Sample, patch: int, rng: np.random.Generator,
                 aug: AugmentConfig | None, prior: bool = False
                 ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A random ``patch`` x ``patch`` crop (cell aligned, centred on a labelled cell), with
    augmentation. Returns the (2, P, P) network input (4 with ``prior``: the prior slope of
    the whole finger, cropped like the rest) and the cell labels of the crop."""
    c = patch // STRIDE
    h8, w8 = s.mask8.shape
    ys, xs = np.nonzero(s.mask8)
    k = rng.integers(len(ys))
    cy, cx = int(ys[k]), int(xs[k])
    y0 = int(np.clip(cy - c // 2 + rng.integers(-c // 4, c // 4 + 1), min(0, h8 - c), max(0, h8 - c)))
    x0 = int(np.clip(cx - c // 2 + rng.integers(-c // 4, c // 4 + 1), min(0, w8 - c), max(0, w8 - c)))

    def crop(a: np.ndarray, scale: int, fill) -> np.ndarray:
        out = np.full(a.shape[:-2] + (c * scale, c * scale), fill, a.dtype)
        ya, xa = y0 * scale, x0 * scale
        sy0, sx0 = max(ya, 0), max(xa, 0)
        sy1, sx1 = min(ya + c * scale, a.shape[-2]), min(xa + c * scale, a.shape[-1])
        out[..., sy0 - ya: sy1 - ya, sx0 - xa: sx1 - xa] = a[..., sy0:sy1, sx0:sx1]
        return out

    img = crop(s.image, STRIDE, 0).astype(np.float32) / 255.0
    msk = crop(s.mask, STRIDE, False)
    lab = {"mask": crop(s.mask8, 1, False).astype(np.float32),
           "orientation": crop(s.ori8, 1, 0.0), "period": crop(s.per8, 1, TARGET_RIDGE_PERIOD_PX),
           "slope": crop(s.slope8, 1, 0.0).copy()}
    pri = crop(s.prior8, 1, 0.0).copy() if prior else None
    if aug is not None:
        img = augment(img, rng, aug)
        if rng.random() < aug.hflip_p:
            img, msk = img[:, ::-1], msk[:, ::-1]
            lab = {k: v[..., ::-1].copy() for k, v in lab.items()}
            lab["orientation"] = np.remainder(180.0 - lab["orientation"], 180.0)
            lab["slope"][0] *= -1.0
            if pri is not None:
                pri = pri[..., ::-1].copy()
                pri[0] *= -1.0
    x = network_input(np.ascontiguousarray(img), np.ascontiguousarray(msk),
                      None if pri is None else cells_to_pixels(pri, img.shape))
    return x, {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in lab.items()}


def batch(samples: list[Sample], n: int, patch: int, rng: np.random.Generator,
          aug: AugmentConfig | None, prior: bool = False):
    """A batch of ``n`` patches drawn uniformly from ``samples``: torch tensors (x, labels)."""
    import torch

    xs, labs = [], []
    for i in rng.integers(len(samples), size=n):
        x, lab = random_patch(samples[int(i)], patch, rng, aug, prior)
        xs.append(x)
        labs.append(lab)
    xt = torch.from_numpy(np.stack(xs))
    lt = {k: torch.from_numpy(np.stack([l[k] for l in labs])) for k in labs[0]}
    return xt, lt
