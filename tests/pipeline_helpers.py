"""Shared helpers of the pipeline / CLI / batch tests (issue 5)."""
from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "assets" / "samples"
REAL_RAW = ROOT / "assets" / "real" / "ds1" / "raw"
WEIGHTS = ROOT / "assets" / "weights" / "gradnet.pt"

STAGE_MODULES = ("finger3d.preprocess", "finger3d.network.infer", "finger3d.surface.integrate",
                 "finger3d.unwarp")


def missing_modules(modules=STAGE_MODULES) -> list[str]:
    """Modules (pipeline stages by default) not present in this checkout."""
    out = []
    for m in modules:
        try:
            if importlib.util.find_spec(m) is None:
                out.append(m)
        except ModuleNotFoundError:
            out.append(m)
    return out


_missing = missing_modules()
needs_stages = pytest.mark.skipif(bool(_missing), reason=f"pipeline stages missing: {_missing}")
needs_mesh = pytest.mark.skipif(bool(missing_modules(("finger3d.surface.mesh",))),
                                reason="finger3d.surface.mesh is not there yet")
needs_weights = pytest.mark.skipif(not WEIGHTS.is_file(),
                                   reason=f"shipped network weights {WEIGHTS} are not there yet")


def contactless_sample() -> Path:
    """A bundled contactless photo: the first front view of assets/samples, else a real ds1 view."""
    manifest = SAMPLES / "manifest.csv"
    if manifest.is_file():
        with open(manifest) as fh:
            for row in csv.DictReader(fh):
                if row.get("kind") == "contactless" and row.get("view", "front") == "front":
                    p = SAMPLES / row["image"]
                    if p.is_file():
                        return p
    for p in sorted(SAMPLES.glob("**/*.png")):
        return p
    return sorted(REAL_RAW.glob("**/*_0.png"))[0]


def noise_image(shape=(480, 640), seed=0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


def ramp_image(shape=(480, 640)) -> np.ndarray:
    h, w = shape
    return np.tile(np.linspace(0, 255, w, dtype=np.float32), (h, 1)).astype(np.uint8)


def untrained_weights(path: Path, seed: int = 0) -> Path:
    """A valid but untrained (seeded) network weights file: exercises the plumbing of the whole
    pipeline without the shipped weights (its maps are meaningless)."""
    import torch

    from finger3d.network.model import GradNet, ModelSpec
    from finger3d.network.weights import save_weights

    torch.manual_seed(seed)
    return save_weights(GradNet(ModelSpec()), path)


def small_finger(path: Path, scale: float = 0.5) -> Path:
    """The bundled contactless sample, downscaled (faster tests), written as PNG to ``path``."""
    import cv2

    from finger3d.io import encode_png, read_image

    img = read_image(contactless_sample())
    img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    path.write_bytes(encode_png(img))
    return path
