"""Finger photos that must go through, and non-finger images that must be refused.

Shared by ``tests/test_refusals.py`` and ``tools/refusal_check.py``. Sizes: the bundled ds1 raw
views are half size (640x512); "quarter" halves them again and "full" upsamples them by 2. The
real full-size ds1 photos (1280x1024, ``../shared/data/ds1/raw``, when present) are taken at
full, half and quarter size.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT / "assets" / "real"
SHARED_DS1 = ROOT.parent / "shared" / "data" / "ds1" / "raw"
SIZES = {"quarter": 0.25, "half": 0.5, "full": 1.0}          # relative to the rig's photos
WRAP_PRINTS = [f"{f}_{i}" for f in range(101, 111) for i in (1, 5)]  # two per FVC finger
# renders as large as the rig's full-size photos: ~950 ppi, ridge period ~17 px like ds1 raw views
WRAP_CONFIG = dict(image_shape=(1000, 800), ppi_range=(900.0, 1000.0))


def resized(image: np.ndarray, factor: float) -> np.ndarray:
    """``image`` resized by ``factor`` (area average down, cubic up)."""
    if factor == 1.0:
        return image
    interp = cv2.INTER_AREA if factor < 1.0 else cv2.INTER_CUBIC
    return cv2.resize(image, None, fx=factor, fy=factor, interpolation=interp)


def _grey(path: Path) -> np.ndarray:
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)


def finger_sets(wrap_count: int = len(WRAP_PRINTS)) -> dict[str, list[tuple[str, Callable[[], np.ndarray]]]]:
    """Set name (``<set>/<size>``) -> [(image name, loader)] of real or rendered finger photos."""
    sets: dict[str, list] = {}
    ds1 = sorted((REAL / "ds1" / "raw").glob("*.png"))           # half size already
    for size, f in SIZES.items():
        sets[f"ds1/{size}"] = [(p.name, lambda p=p, f=f: resized(_grey(p), f / 0.5)) for p in ds1]
    shared = sorted(SHARED_DS1.glob("*/*.png")) if SHARED_DS1.is_dir() else []
    if shared:
        for size, f in SIZES.items():
            sets[f"ds1-fullsize/{size}"] = [(p.name, lambda p=p, f=f: resized(_grey(p), f))
                                           for p in shared]
    sets["fvc2002"] = [(p.name, lambda p=p: _grey(p))
                       for p in sorted((REAL / "fvc2002_db2b").glob("*.png"))]
    sets["sire"] = [(p.name, lambda p=p: _grey(p)) for p in sorted((REAL / "ds1" / "sire").glob("*.png"))]
    sets["synthetic"] = [(p.name, lambda p=p: _grey(p))
                         for p in sorted((ROOT / "assets" / "samples").glob("*_c0_*.png"))]
    names = WRAP_PRINTS[:wrap_count]
    cache: dict[str, np.ndarray] = {}

    def wrapped(name: str) -> np.ndarray:
        if name not in cache:
            from finger3d.synth.dataset import SynthConfig
            from finger3d.synth.wrap import render_wrapped_print

            cache[name] = render_wrapped_print(_grey(REAL / "fvc2002_db2b" / f"{name}.png"),
                                               seed=WRAP_PRINTS.index(name), print_ppi=569.0,
                                               config=SynthConfig(**WRAP_CONFIG))
        return cache[name]

    for size, f in SIZES.items():
        sets[f"wrapped-fvc/{size}"] = [(n, lambda n=n, f=f: resized(wrapped(n), f)) for n in names]
    return sets


# ------------------------------------------------------------------------ non-finger images
def _disk(h: int, w: int, ry: float, rx: float, shaded: bool) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((yy - h / 2) / ry) ** 2 + ((xx - w / 2) / rx) ** 2
    inside = r2 <= 1.0
    level = 0.75 * np.sqrt(np.clip(1.0 - r2, 0.0, 1.0)) + 0.1 if shaded else np.full((h, w), 0.7)
    img = np.where(inside, level, 0.05).astype(np.float32)
    return cv2.GaussianBlur(img, (0, 0), 1.5)


def _text(h: int, w: int) -> np.ndarray:
    img = np.full((h, w), 235, np.uint8)
    lines = ["The quick brown fox jumps over", "the lazy dog. 0123456789 finger",
             "print reconstruction from one", "contactless photo; no ridges here."]
    for k in range(int(h / 30)):
        cv2.putText(img, lines[k % len(lines)], (10, 25 + 30 * k), cv2.FONT_HERSHEY_SIMPLEX,
                    0.7, 20, 2, cv2.LINE_AA)
    return img


def non_finger_images(shape: tuple[int, int] = (512, 640), seed: int = 0) -> Iterator[tuple[str, np.ndarray]]:
    """(name, image) of inputs with no finger; each must raise NoFingerError."""
    h, w = shape
    rng = np.random.default_rng(seed)
    yield "blank", np.full((h, w), 128, np.uint8)
    yield "black", np.zeros((h, w), np.uint8)
    yield "white-noise", rng.integers(0, 256, (h, w), dtype=np.uint8)
    noise = rng.random((h, w)).astype(np.float32)
    for s in (1.0, 2.0, 4.0, 8.0):
        b = cv2.GaussianBlur(noise, (0, 0), s)
        b = (b - b.min()) / max(float(np.ptp(b)), 1e-6)
        yield f"blurred-noise-{s:g}", (b * 255).astype(np.uint8)
    yield "text", _text(h, w)
    ramp = np.linspace(0, 255, w, dtype=np.float32)
    yield "gradient-x", np.tile(ramp, (h, 1)).astype(np.uint8)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    yield "gradient-diagonal", (255 * (xx + yy) / (w + h)).astype(np.uint8)
    yield "disk", (255 * _disk(h, w, 0.3 * h, 0.3 * h, False)).astype(np.uint8)
    yield "ellipse", (255 * _disk(h, w, 0.42 * h, 0.22 * w, False)).astype(np.uint8)
    yield "shaded-ellipse", (255 * _disk(h, w, 0.42 * h, 0.22 * w, True)).astype(np.uint8)
    yield "shaded-ellipse-noisy", np.clip(255 * _disk(h, w, 0.42 * h, 0.22 * w, True)
                                          + rng.normal(0, 6, (h, w)), 0, 255).astype(np.uint8)
