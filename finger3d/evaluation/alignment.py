"""Rigid alignment of two prints: a similarity transform (scale, rotation, translation).

Used by :mod:`finger3d.evaluation.compare` to bring a print onto a reference print before the
residual (non-rigid) distortion is measured.

Frame: both prints at 500 ppi, pixel coordinates (x = column, y = row, origin top-left, y
down). A :class:`Similarity` maps a *print* point (x, y) to the *reference* point it shows.
Its ``rotation_deg`` is counter-clockwise as seen on screen (the project's angle convention).

Two estimators:

- :func:`align_minutiae`: minutiae correspondences. Every pair (i in print, j in reference)
  votes for the rotation (difference of minutia directions) and translation that superimpose
  them; for the most voted bins the one-to-one pairs within a tolerance are collected and a
  similarity is fitted to them with RANSAC (``cv2.estimateAffinePartial2D``), then the pairs
  are collected again under the refined transform and refitted (a few rounds, which also
  recovers a scale difference that the voting ignores).
- :func:`align_images`: image registration, the fallback when too few minutiae pair: a search
  over rotations, each scored by phase correlation (``cv2.phaseCorrelate``) of the band-passed,
  masked prints, which also gives the translation. Scale 1.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..units import PRINT_PIXEL_MM


@dataclass(frozen=True)
class Similarity:
    """x' = s R(theta) x + t, print (x, y) px -> reference (x, y) px (500 ppi, y down).

    ``matrix`` is the 2x3 float64 affine in image coordinates, as ``cv2.warpAffine`` takes it.
    """

    matrix: np.ndarray

    @staticmethod
    def from_params(scale: float = 1.0, rotation_deg: float = 0.0, tx: float = 0.0,
                    ty: float = 0.0) -> "Similarity":
        """From the scale, the rotation (deg, CCW on screen) and the translation (px)."""
        phi = -np.deg2rad(rotation_deg)  # CCW on screen is clockwise in y-down coordinates
        c, s = scale * np.cos(phi), scale * np.sin(phi)
        return Similarity(np.array([[c, -s, tx], [s, c, ty]], np.float64))

    @staticmethod
    def identity() -> "Similarity":
        return Similarity.from_params()

    @property
    def scale(self) -> float:
        return float(np.hypot(self.matrix[0, 0], self.matrix[1, 0]))

    @property
    def rotation_deg(self) -> float:
        """Rotation, deg in (-180, 180], counter-clockwise as seen on screen."""
        return float(-np.degrees(np.arctan2(self.matrix[1, 0], self.matrix[0, 0])))

    @property
    def translation_px(self) -> tuple[float, float]:
        return float(self.matrix[0, 2]), float(self.matrix[1, 2])

    def apply(self, xy: np.ndarray) -> np.ndarray:
        """Map (N, 2) print points (x, y) to reference points."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        return xy @ self.matrix[:, :2].T + self.matrix[:, 2]

    def inverse(self) -> "Similarity":
        return Similarity(cv2.invertAffineTransform(self.matrix).astype(np.float64))

    def then(self, other: "Similarity") -> "Similarity":
        """The composition: first ``self``, then ``other``."""
        a = np.vstack([self.matrix, [0, 0, 1]])
        b = np.vstack([other.matrix, [0, 0, 1]])
        return Similarity((b @ a)[:2])

    def to_dict(self) -> dict:
        """JSON-able parameters (px and mm at 500 ppi)."""
        tx, ty = self.translation_px
        return {"scale": self.scale, "rotation_deg": self.rotation_deg, "tx_px": tx, "ty_px": ty,
                "tx_mm": tx * PRINT_PIXEL_MM, "ty_mm": ty * PRINT_PIXEL_MM,
                "matrix": self.matrix.tolist(),
                "frame": "print (x, y) px -> reference (x, y) px, 500 ppi, y down; rotation CCW on screen"}


@dataclass
class MinutiaeAlignment:
    """Result of :func:`align_minutiae`: the transform and the paired minutiae.

    ``pairs`` is (N, 4) float64: x, y in the print, x, y in the reference (500 ppi px).
    ``transform`` is None when fewer than ``min_pairs`` pairs were found.
    """

    transform: Similarity | None
    pairs: np.ndarray
    rms_px: float  # RMS distance of the pairs after the transform


def fit_similarity(src: np.ndarray, dst: np.ndarray) -> Similarity:
    """Least-squares similarity mapping ``src`` (N, 2) points onto ``dst`` (Umeyama, no
    reflection)."""
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    # complex form: b ~ z * a with z = s e^{i phi}
    za = a[:, 0] + 1j * a[:, 1]
    zb = b[:, 0] + 1j * b[:, 1]
    den = float(np.sum(np.abs(za) ** 2))
    z = complex(np.sum(np.conj(za) * zb) / den) if den > 0 else 1.0 + 0j
    rot = np.array([[z.real, -z.imag], [z.imag, z.real]])
    t = md - rot @ ms
    return Similarity(np.hstack([rot, t[:, None]]))


def _pair_one_to_one(xy_a: np.ndarray, ang_a: np.ndarray, xy_b: np.ndarray, ang_b: np.ndarray,
                     transform: Similarity, distance_px: float, angle_deg: float) -> np.ndarray:
    """Index pairs (K, 2) of minutiae that coincide under ``transform`` (greedy by distance)."""
    pa = transform.apply(xy_a)
    dist = np.hypot(pa[:, None, 0] - xy_b[None, :, 0], pa[:, None, 1] - xy_b[None, :, 1])
    turned = ang_a + transform.rotation_deg
    dang = np.abs((turned[:, None] - ang_b[None, :] + 180.0) % 360.0 - 180.0)
    cost = np.where((dist <= distance_px) & (dang <= angle_deg), dist, np.inf)
    ii, jj = np.nonzero(np.isfinite(cost))
    order = np.argsort(cost[ii, jj], kind="stable")
    used_a = np.zeros(len(xy_a), bool)
    used_b = np.zeros(len(xy_b), bool)
    out = []
    for i, j in zip(ii[order], jj[order]):  # at most a few hundred candidate pairs
        if not used_a[i] and not used_b[j]:
            used_a[i] = used_b[j] = True
            out.append((i, j))
    return np.array(out, np.int64).reshape(-1, 2)


def _ransac_fit(src: np.ndarray, dst: np.ndarray, threshold_px: float) -> Similarity | None:
    if len(src) < 2:
        return None
    m, inliers = cv2.estimateAffinePartial2D(src.astype(np.float32), dst.astype(np.float32),
                                             method=cv2.RANSAC, ransacReprojThreshold=threshold_px,
                                             maxIters=2000, confidence=0.995, refineIters=10)
    if m is None:
        return None
    keep = inliers.ravel().astype(bool)
    if keep.sum() >= 3:
        return fit_similarity(src[keep], dst[keep])
    return Similarity(m.astype(np.float64))


def align_minutiae(print_minutiae: np.ndarray, reference_minutiae: np.ndarray, *,
                   distance_px: float = 12.0, angle_deg: float = 30.0, min_pairs: int = 5,
                   max_candidates: int = 12, scale_range: tuple[float, float] = (0.8, 1.25),
                   rounds: int = 3) -> MinutiaeAlignment:
    """Similarity from minutiae correspondences (Hough voting, RANSAC, refit).

    ``print_minutiae`` / ``reference_minutiae``: (N, >=3) arrays x, y (500 ppi px), angle (deg,
    CCW on screen), as :meth:`finger3d.evaluation.matching.Template.as_array` gives. Pairs must
    lie within ``distance_px`` and ``angle_deg`` after the transform; fits whose scale falls
    outside ``scale_range`` are rejected.
    """
    a = np.asarray(print_minutiae, np.float64)
    b = np.asarray(reference_minutiae, np.float64)
    empty = MinutiaeAlignment(None, np.zeros((0, 4)), float("nan"))
    if a.ndim != 2 or b.ndim != 2 or len(a) < min_pairs or len(b) < min_pairs:
        return empty
    xy_a, ang_a = a[:, :2], a[:, 2]
    xy_b, ang_b = b[:, :2], b[:, 2]
    # votes: rotation (CCW on screen) = difference of directions; translation then follows
    rot = (ang_b[None, :] - ang_a[:, None]) % 360.0                       # (Na, Nb) deg
    phi = -np.deg2rad(rot)                                                # y-down rotation
    c, s = np.cos(phi), np.sin(phi)
    tx = xy_b[None, :, 0] - (c * xy_a[:, None, 0] - s * xy_a[:, None, 1])
    ty = xy_b[None, :, 1] - (s * xy_a[:, None, 0] + c * xy_a[:, None, 1])
    keys = np.stack([np.floor(rot / 15.0).astype(np.int64) % 24,
                     np.floor(tx / 20.0).astype(np.int64),
                     np.floor(ty / 20.0).astype(np.int64)], -1).reshape(-1, 3)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    best = empty
    for k in np.argsort(-counts, kind="stable")[:max_candidates]:
        sel = inverse == k
        r = float(np.degrees(np.angle(np.exp(1j * np.deg2rad(rot.ravel()[sel])).mean())))
        transform: Similarity | None = Similarity.from_params(
            1.0, r, float(tx.ravel()[sel].mean()), float(ty.ravel()[sel].mean()))
        idx = np.zeros((0, 2), np.int64)
        for round_ in range(rounds):
            tol = distance_px * (1.5 if round_ == 0 else 1.0)
            idx = _pair_one_to_one(xy_a, ang_a, xy_b, ang_b, transform, tol, angle_deg)
            if len(idx) < min_pairs:
                break
            fit = _ransac_fit(xy_a[idx[:, 0]], xy_b[idx[:, 1]], distance_px * 0.75)
            if fit is None or not scale_range[0] <= fit.scale <= scale_range[1]:
                break
            transform = fit
        idx = _pair_one_to_one(xy_a, ang_a, xy_b, ang_b, transform, distance_px, angle_deg)
        if len(idx) >= max(min_pairs, len(best.pairs) + 1):
            fit = fit_similarity(xy_a[idx[:, 0]], xy_b[idx[:, 1]])
            if scale_range[0] <= fit.scale <= scale_range[1]:
                res = np.hypot(*(fit.apply(xy_a[idx[:, 0]]) - xy_b[idx[:, 1]]).T)
                pairs = np.hstack([xy_a[idx[:, 0]], xy_b[idx[:, 1]]])
                best = MinutiaeAlignment(fit, pairs, float(np.sqrt(np.mean(res ** 2))))
    return best


# ----------------------------------------------------------------------------- images
def band_pass(image: np.ndarray, mask: np.ndarray | None = None, low_sigma_px: float = 1.0,
              high_sigma_px: float = 6.0) -> np.ndarray:
    """Ridge band of a print, locally normalised to zero mean and unit variance (float32).

    Difference of Gaussians (``low_sigma_px`` keeps the ridges of a ~10 px period, the
    ``high_sigma_px`` background is removed), divided by the local RMS; 0 outside ``mask``.
    Ridges dark in the input stay negative.
    """
    img = np.nan_to_num(np.asarray(image, np.float32), nan=1.0)
    m = np.ones(img.shape, bool) if mask is None else np.asarray(mask, bool)
    w = m.astype(np.float32)
    # background by normalised (masked) convolution, so that the mask edge does not ring
    den = cv2.GaussianBlur(w, (0, 0), high_sigma_px) + 1e-6
    bg = cv2.GaussianBlur(img * w, (0, 0), high_sigma_px) / den
    hp = (cv2.GaussianBlur(img, (0, 0), low_sigma_px) - bg) * w
    rms = np.sqrt(cv2.GaussianBlur(hp * hp, (0, 0), 2.0 * high_sigma_px) / (cv2.GaussianBlur(w, (0, 0), 2.0 * high_sigma_px) + 1e-6))
    out = hp / (rms + 1e-3)
    out[~m] = 0.0
    return out.astype(np.float32)


def _pad_to(img: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    out = np.zeros(shape, np.float32)
    out[:img.shape[0], :img.shape[1]] = img
    return out


def align_images(print_image: np.ndarray, reference_image: np.ndarray,
                 print_mask: np.ndarray | None = None, reference_mask: np.ndarray | None = None, *,
                 max_rotation_deg: float = 45.0, coarse_step_deg: float = 3.0,
                 fine_step_deg: float = 0.5) -> tuple[Similarity, float]:
    """Similarity (scale 1) by rotation search + phase correlation; returns it and the peak
    response of the phase correlation (0-1, higher = more certain)."""
    a = band_pass(print_image, print_mask)
    b = band_pass(reference_image, reference_mask)
    h = max(a.shape[0], b.shape[0])
    w = max(a.shape[1], b.shape[1])
    size = (int(cv2.getOptimalDFTSize(int(1.2 * h))), int(cv2.getOptimalDFTSize(int(1.2 * w))))
    bp = _pad_to(b, size)
    window = cv2.createHanningWindow((size[1], size[0]), cv2.CV_32F)
    centre = (a.shape[1] / 2.0, a.shape[0] / 2.0)

    def score(angle: float) -> tuple[float, Similarity]:
        # rotate the print about its centre (CCW on screen = positive angle in cv2), then shift
        rot = Similarity(cv2.getRotationMatrix2D(centre, angle, 1.0).astype(np.float64))
        ar = cv2.warpAffine(a, rot.matrix, (size[1], size[0]), flags=cv2.INTER_LINEAR)
        (dx, dy), resp = cv2.phaseCorrelate(ar, bp, window)
        shift = Similarity(np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]]))
        return float(resp), rot.then(shift)

    angles = np.arange(-max_rotation_deg, max_rotation_deg + 1e-9, coarse_step_deg)
    results = [score(float(t)) for t in angles]
    k = int(np.argmax([r[0] for r in results]))
    fine = np.arange(angles[k] - coarse_step_deg, angles[k] + coarse_step_deg + 1e-9, fine_step_deg)
    results = [score(float(t)) for t in fine] + [results[k]]
    resp, transform = max(results, key=lambda r: r[0])
    return transform, resp
