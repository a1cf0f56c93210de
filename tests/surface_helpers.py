"""Analytic finger-like surfaces with exact depth, gradient and unwarp (for the geometry tests).

Frame: (row, col) pixels of PIXEL_MM mm; depth mm (+away from the camera); gradient mm per px.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from finger3d.units import PIXEL_MM, PRINT_PIXEL_MM


@dataclass
class Surface:
    depth: np.ndarray      # (H, W) mm, NaN outside
    gradient: np.ndarray   # (2, H, W) mm/px, NaN outside
    mask: np.ndarray       # (H, W) bool
    u_mm: np.ndarray | None = None   # exact arc-length coordinates (mm), NaN outside
    v_mm: np.ndarray | None = None


def ellipsoid(h: int = 640, w: int = 480, a: float = 10.0, b: float = 14.0, c: float = 8.0,
              centre=(240.0, 340.0), r2_max: float = 0.995) -> Surface:
    """Half ellipsoid z = c (1 - sqrt(1 - (X/a)^2 - (Y/b)^2)) (mm), mask where r^2 < r2_max."""
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    x = (xx - centre[0]) * PIXEL_MM
    y = (yy - centre[1]) * PIXEL_MM
    r2 = (x / a) ** 2 + (y / b) ** 2
    mask = r2 < r2_max
    s = np.sqrt(np.clip(1.0 - r2, 1e-12, None))
    z = c * (1.0 - s)
    gx = c * x / a ** 2 / s * PIXEL_MM
    gy = c * y / b ** 2 / s * PIXEL_MM
    nan = np.nan
    return Surface(np.where(mask, z, nan), np.stack([np.where(mask, gx, nan), np.where(mask, gy, nan)]),
                   mask)


def cylinder(h: int = 640, w: int = 480, radius: float = 8.0, axis_x: float = 240.0,
             rows=(40, 600), limit: float = 0.98) -> Surface:
    """Circular cylinder along y with exact arc length u = R asin(X / R), v = y (mm)."""
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    x = (xx - axis_x) * PIXEL_MM
    mask = (np.abs(x) < limit * radius) & (yy >= rows[0]) & (yy < rows[1])
    s = np.sqrt(np.clip(radius ** 2 - x ** 2, 1e-12, None))
    z = radius - s
    gx = x / s * PIXEL_MM
    nan = np.nan
    u = radius * np.arcsin(np.clip(x / radius, -1, 1))
    return Surface(np.where(mask, z, nan), np.stack([np.where(mask, gx, nan), np.where(mask, 0.0, nan)]),
                   mask, np.where(mask, u, nan), np.where(mask, yy * PIXEL_MM, nan))


def similarity_rms_mm(u_px: np.ndarray, v_px: np.ndarray, ut_px: np.ndarray, vt_px: np.ndarray,
                      valid: np.ndarray, px_mm: float = PRINT_PIXEL_MM) -> float:
    """RMS distance (mm) between two point sets after the best similarity fit (Umeyama)."""
    p = np.stack([u_px[valid], v_px[valid]], 1).astype(np.float64)
    q = np.stack([ut_px[valid], vt_px[valid]], 1).astype(np.float64)
    pm, qm = p.mean(0), q.mean(0)
    pc, qc = p - pm, q - qm
    cov = qc.T @ pc / len(p)
    uu, ss, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(uu @ vt))
    rot = uu @ np.diag([1, d]) @ vt
    scale = (ss * [1, d]).sum() / (pc ** 2).sum(1).mean()
    fit = scale * pc @ rot.T
    return float(np.sqrt(((fit - qc) ** 2).sum(1).mean()) * px_mm)


# ------------------------------------------------------------------ synthetic samples (finger3d.synth)

SAMPLES = __import__("pathlib").Path(__file__).resolve().parent.parent / "assets" / "samples"


def sample_view(finger: int, view: str, capture: int = 0):
    """(Preprocessed, truth maps in the preprocessed frame incl. 'uv', valid mask) of one sample view.

    Skips the calling test when the samples or the modules they need are missing.
    """
    import pytest

    npz = SAMPLES / f"finger{finger:05d}_c{capture}_{view}.npz"
    png = npz.with_suffix(".png")
    if not (npz.exists() and png.exists()):
        pytest.skip(f"synthetic sample {npz.name} not present")
    try:
        import cv2

        from finger3d.groundtruth import truth_to_preprocessed
        from finger3d.preprocess import preprocess, to_preprocessed
        from finger3d.synth.truth import load_truth
    except ImportError as exc:  # pragma: no cover - modules of other issues
        pytest.skip(f"needs {exc.name}")
    from finger3d.config import PreprocessConfig

    truth = load_truth(npz)
    img = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE).astype(np.float32) / 255.0
    # the camera's true ppi at the pad: the preprocessed px is then 0.05 mm, as the unwarp and
    # the integration assume (the period rule would assume the contact prints' 0.452 mm period;
    # the generator's fingers have ~0.5 mm)
    prep = preprocess(img, PreprocessConfig(input_ppi=float(truth.meta["ppi_at_pad"])))
    t = truth_to_preprocessed(truth, prep)
    t["uv"] = np.stack([to_preprocessed(np.where(truth.mask, truth.uv[k], np.nan).astype(np.float32),
                                        prep.transform, prep.shape) for k in range(2)])
    valid = t["valid"] & np.isfinite(t["uv"]).all(0)
    return prep, t, valid, truth
