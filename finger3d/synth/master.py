"""SFinGe-style master fingerprint: the flat, rolled-equivalent ridge texture at 500 ppi.

Three steps, as in Cappelli's SFinGe:

1. an orientation field from the zero-pole model (Sherlock & Monro) with cores and deltas placed
   for the pattern class (arch, tented arch, left / right loop, whorl);
2. a smoothly varying ridge-period map whose mean is drawn per finger (0.42-0.55 mm);
3. ridges grown from sparse noise by iterated, locally tuned Gabor filtering, so that ridge
   endings and bifurcations appear where the flow forces them.

The Gabor step is vectorised: a bank of filters over quantised orientations and periods is
applied tile by tile (only the filters a tile needs) and blended per pixel, using separable
complex Gabor kernels with an isotropic envelope (``cv2.sepFilter2D``).

Frames: master-print pixels at ``PRINT_PPI`` (500 ppi), (row, col), x = col, y = row, origin top
left. ``centre_xy`` is the pixel of the pad centre, i.e. the arc-length origin (u, v) = (0, 0) mm
of the finger surface (see ``shape.py``); the fingertip is at the top.
Orientation: ridge direction in degrees [0, 180), counter-clockwise on screen from +x.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from ..units import PRINT_PIXEL_MM
from .fields import as_rng, smooth_noise

PATTERNS = ("arch", "tented_arch", "left_loop", "right_loop", "whorl")
#: rough frequencies of the classes in real populations (Henry classes)
PATTERN_PROBABILITIES = (0.05, 0.05, 0.33, 0.30, 0.27)


@dataclass
class MasterPrint:
    """A flat ridge texture with its exact orientation and period maps (all at 500 ppi).

    ``image``: float32 [0, 1], the print: ridges dark (0), valleys and the outside of the print
    area white (1). ``ridge``: float32 [0, 1] ridge height (1 on ridge crests) used as the skin
    texture for rendering; it fades to a neutral 0.5 over ~1 mm outside the print area.
    ``orientation_deg``: ridge direction [0, 180) CCW on screen from +x. ``period_px``: local
    ridge period in master pixels. ``mask``: bool, the fingerprint area (rolled nail to nail).
    ``centre_xy``: pixel (x, y) of the pad centre (u = v = 0 mm). ``singularities``: list of
    (kind, x, y) in master pixels. ``mean_period_mm``: the per-finger mean period drawn.
    """

    image: np.ndarray
    ridge: np.ndarray
    orientation_deg: np.ndarray
    period_px: np.ndarray
    mask: np.ndarray
    centre_xy: tuple[float, float]
    pattern: str
    mean_period_mm: float
    singularities: list[tuple[str, float, float]] = field(default_factory=list)
    ppi: float = 500.0

    @property
    def shape(self) -> tuple[int, int]:
        return self.image.shape  # type: ignore[return-value]


# ----------------------------------------------------------------------------- orientation

def _singularities_mm(pattern: str, rng: np.random.Generator) -> tuple[list, list]:
    """Cores and deltas (x, y_up) in mm relative to the pad centre for a pattern class."""
    j = lambda s: float(rng.normal(0.0, s))  # noqa: E731 - tiny jitter helper
    if pattern == "arch":
        return [], []
    if pattern == "tented_arch":
        x = j(0.8)
        return [(x, 1.0 + j(0.7))], [(x + j(0.4), -2.5 + j(0.6))]
    if pattern in ("left_loop", "right_loop"):
        side = 1.0 if pattern == "left_loop" else -1.0
        core = (side * (0.5 + abs(j(1.0))), 1.5 + j(1.0))
        delta = (-side * (5.5 + abs(j(1.2))), -4.0 + j(1.2))
        return [core], [delta]
    # whorl: two cores close together, deltas low on both sides
    c1 = (j(0.8), 2.0 + j(0.6))
    c2 = (c1[0] + j(0.6), c1[1] - 1.5 - abs(j(0.8)))
    d1 = (-6.5 + j(1.0), -4.5 + j(1.0))
    d2 = (6.5 + j(1.0), -4.5 + j(1.0))
    return [c1, c2], [d1, d2]


def orientation_field(shape: tuple[int, int], centre_xy: tuple[float, float], pattern: str,
                      cores_mm: list, deltas_mm: list, rng: np.random.Generator,
                      pixel_mm: float = PRINT_PIXEL_MM) -> np.ndarray:
    """Ridge orientation (radians, [0, pi), CCW on screen from +x) of the zero-pole model.

    theta(z) = theta0 + 1/2 [sum_cores arg(z - c) - sum_deltas arg(z - d)], with z = x + i y_up
    in mm. Arches use a smooth "bump" flow instead (no singular points). A smooth random term of
    a few degrees keeps fields from looking like textbook drawings.
    """
    h, w = shape
    xs = (np.arange(w, dtype=np.float64) - centre_xy[0]) * pixel_mm
    ys = (centre_xy[1] - np.arange(h, dtype=np.float64)) * pixel_mm  # y up
    x, y = np.meshgrid(xs, ys)
    if pattern == "arch":
        # ridges follow y = c + A(c) exp(-x^2 / s^2), A growing toward the tip
        s = 6.0 + rng.uniform(-1.0, 2.0)
        amp = 0.6 + 0.08 * np.clip(y + 4.0, 0.0, None) + rng.uniform(0.0, 0.4)
        slope = -2.0 * amp * x / s**2 * np.exp(-(x / s) ** 2) * 4.0
        theta = np.arctan(slope)
    else:
        z = x + 1j * y
        theta = np.zeros(shape, np.float64)
        for cx, cy in cores_mm:
            theta += 0.5 * np.angle(z - (cx + 1j * cy))
        for dx, dy in deltas_mm:
            theta -= 0.5 * np.angle(z - (dx + 1j * dy))
        if pattern in ("left_loop", "right_loop", "tented_arch"):
            # orient so that far-field ridges are horizontal
            theta -= 0.5 * (np.angle(-1e3j - (cores_mm[0][0] + 1j * cores_mm[0][1]))
                            - np.angle(-1e3j - (deltas_mm[0][0] + 1j * deltas_mm[0][1])))
    # smooth random deviations (stronger for arches, whose global model is the plainest)
    theta += np.deg2rad(9.0 if pattern == "arch" else 4.0) * smooth_noise(rng, shape, 120.0)
    return np.mod(theta, np.pi)


# ---------------------------------------------------------------------------------- period

def period_field(shape: tuple[int, int], centre_xy: tuple[float, float], mean_period_mm: float,
                 rng: np.random.Generator, pixel_mm: float = PRINT_PIXEL_MM,
                 variation: float = 1.0) -> np.ndarray:
    """Ridge period map in master pixels: smooth, mean ``mean_period_mm``, +-~10% variation.

    Ridges are a little denser toward the tip and sparser toward the first crease, plus a
    smooth random term with a correlation length of ~6 mm. ``variation`` scales the relative
    variation (0: one period everywhere); the random draws are the same for every value.
    """
    h, w = shape
    y_up = (centre_xy[1] - np.arange(h, dtype=np.float32))[:, None] * pixel_mm
    trend = 1.0 - 0.006 * np.clip(y_up, -15.0, 15.0)
    rel = trend * (1.0 + 0.05 * smooth_noise(rng, shape, 6.0 / pixel_mm))
    rel = np.clip(rel, 0.82, 1.18)
    if variation != 1.0:   # (the default leaves the arithmetic, and so the bytes, as they were)
        rel = 1.0 + variation * (rel - 1.0)
    rel = rel / rel.mean()
    return (mean_period_mm / pixel_mm * rel).astype(np.float32)


# ------------------------------------------------------------------------------ Gabor growth

@dataclass(frozen=True)
class GaborGrowth:
    """Parameters of the iterated Gabor filtering (SFinGe step 3)."""

    n_orientations: int = 16          # orientation bins over [0, pi)
    sigma_per_period: float = 0.5     # isotropic envelope sigma / period
    coarse_iterations: int = 8        # iterations at half resolution
    fine_iterations: int = 2          # iterations at full resolution
    seed_density: float = 0.0002      # fraction of (half-resolution) pixels seeded with spikes
    gain: float = 2.0                 # saturation of the locally normalised response
    tile_px: int = 96                 # tile size of the filter bank application (full res)


@lru_cache(maxsize=4096)
def _gabor_1d(sigma: float, k: float, radius: int) -> tuple[np.ndarray, np.ndarray]:
    """Even and odd 1D factors g(t) cos(k t), g(t) sin(k t) of a separable Gabor kernel."""
    t = np.arange(-radius, radius + 1, dtype=np.float64)
    g = np.exp(-0.5 * (t / sigma) ** 2)
    return (g * np.cos(k * t)).astype(np.float32), (g * np.sin(k * t)).astype(np.float32)


def gabor_bank_filter(img: np.ndarray, theta: np.ndarray, period: np.ndarray,
                      params: GaborGrowth, tile: int, quadrature: bool = False) -> np.ndarray:
    """Filter ``img`` with a Gabor tuned per pixel to ``theta`` (rad) and ``period`` (px).

    The image is processed in tiles; in each tile the period is the tile's median (the map is
    smooth: it varies ~2% across a tile) and the orientation is interpolated linearly between
    the two nearest of ``n_orientations`` bins, so a tile runs only the 2-4 filters it needs.
    Kernels are separable complex Gabors with an isotropic envelope (two ``sepFilter2D`` for
    the even part). With ``quadrature`` the complex response (even + i odd part) is returned,
    its phase increasing along the ridge normal (sin theta, cos theta) in array coordinates.
    """
    h, w = img.shape
    no = params.n_orientations
    pos = np.mod(theta, np.pi) / (np.pi / no)
    i0 = np.floor(pos).astype(np.int32) % no
    frac = (pos - np.floor(pos)).astype(np.float32)
    i1 = (i0 + 1) % no
    radius = int(np.ceil(3.0 * params.sigma_per_period * float(period.max())))
    out = np.zeros(img.shape, np.complex64 if quadrature else np.float32)
    padded = cv2.copyMakeBorder(img, radius, radius, radius, radius, cv2.BORDER_REFLECT)
    border = cv2.BORDER_REFLECT
    for ty in range(0, h, tile):          # loop over tiles (tens), not pixels
        for tx in range(0, w, tile):
            sl = (slice(ty, min(ty + tile, h)), slice(tx, min(tx + tile, w)))
            a0, a1, fr = i0[sl], i1[sl], frac[sl]
            # tile period rounded to 0.5% so that kernels are shared between tiles
            t_per = float(np.exp(np.round(np.log(np.median(period[sl])) / 0.005) * 0.005))
            k = 2.0 * np.pi / t_per
            sig = params.sigma_per_period * t_per
            rad = min(radius, int(np.ceil(3.0 * sig)))
            roi = padded[sl[0].start + radius - rad:sl[0].stop + radius + rad,
                         sl[1].start + radius - rad:sl[1].stop + radius + rad]
            acc = np.zeros(a0.shape, out.dtype)
            inner = (slice(rad, roi.shape[0] - rad), slice(rad, roi.shape[1] - rad))
            for oi in np.unique(np.concatenate([a0.ravel(), a1.ravel()])):  # 2-4 per tile
                wgt = np.where(a0 == oi, 1.0 - fr, 0.0) + np.where(a1 == oi, fr, 0.0)
                ang = float(oi) * np.pi / no
                # ridge normal in array coordinates (y down): (sin a, cos a)
                cx, sx = _gabor_1d(round(sig, 6), round(k * np.sin(ang), 9), rad)
                cy, sy = _gabor_1d(round(sig, 6), round(k * np.cos(ang), 9), rad)
                r = (cv2.sepFilter2D(roi, cv2.CV_32F, cx, cy, borderType=border)
                     - cv2.sepFilter2D(roi, cv2.CV_32F, sx, sy, borderType=border))[inner]
                if quadrature:
                    # bin 0 as the upper neighbour of the last bin stands for angle pi: its
                    # normal is reversed, so its odd part changes sign
                    sign = np.where((oi == 0) & (a0 == no - 1), -1.0, 1.0)
                    wq = np.where(a0 == oi, 1.0 - fr, 0.0) + np.where(a1 == oi, fr * sign, 0.0)
                    # sepFilter2D correlates: minus sign turns the odd part into a convolution
                    q = -(cv2.sepFilter2D(roi, cv2.CV_32F, sx, cy, borderType=border)
                          + cv2.sepFilter2D(roi, cv2.CV_32F, cx, sy, borderType=border))[inner]
                    acc += wgt * r + 1j * (wq * q)
                else:
                    acc += wgt * r
            out[sl] = acc
    return out


def measured_period(z: np.ndarray, theta: np.ndarray, target_px: np.ndarray) -> np.ndarray:
    """Local ridge period (px) of a grown pattern from the phase gradient of its complex
    (quadrature) Gabor response ``z`` along the ridge normal, smoothed with |z|^2 weights over
    about one period.

    The growth follows ``target_px`` only within a few percent (more near cores); this is the
    period the ridges actually have, so it is the one the ground truth reports.
    """
    zp = np.pad(z, 1, mode="edge")
    # exact phase differences between neighbours (a finite difference of z would shrink k)
    kx = 0.5 * np.angle(zp[1:-1, 2:] * np.conj(zp[1:-1, :-2]))
    ky = 0.5 * np.angle(zp[2:, 1:-1] * np.conj(zp[:-2, 1:-1]))
    power = (z.real ** 2 + z.imag ** 2).astype(np.float32)
    kn = ((kx * np.sin(theta) + ky * np.cos(theta)) * power).astype(np.float32)  # rad/px
    sigma = float(np.mean(target_px))
    num = cv2.GaussianBlur(kn, (0, 0), sigma)
    den = cv2.GaussianBlur(power, (0, 0), sigma) + 1e-12
    period = 2.0 * np.pi / np.maximum(num / den, 1e-3)
    return np.clip(period, 0.7 * target_px, 1.3 * target_px).astype(np.float32)


def _normalise(r: np.ndarray, sigma: float, gain: float) -> np.ndarray:
    """Saturate the filter response against its local RMS, so that growth fronts starting from
    sparse seeds reach full amplitude at once (they then spread by a kernel radius per step)."""
    rms = np.sqrt(cv2.GaussianBlur(r * r, (0, 0), sigma))
    floor = 1e-4 * float(rms.max()) + 1e-12
    return np.tanh(gain * r / (rms + floor)).astype(np.float32)


def grow_ridges(theta: np.ndarray, period_px: np.ndarray, rng: np.random.Generator,
                params: GaborGrowth = GaborGrowth()) -> tuple[np.ndarray, np.ndarray]:
    """Grow a ridge pattern in [-1, 1] (+1 = ridge crest) by iterated Gabor filtering.

    Starts from sparse random spikes at half resolution, iterates with a saturating
    normalisation, then refines at full resolution. Returns (pattern, complex response of the
    last iteration), the latter for ``measured_period``.
    """
    h, w = theta.shape
    hh, wh = (h + 1) // 2, (w + 1) // 2
    c2, s2 = np.cos(2 * theta).astype(np.float32), np.sin(2 * theta).astype(np.float32)
    c2h = cv2.resize(c2, (wh, hh), interpolation=cv2.INTER_AREA)
    s2h = cv2.resize(s2, (wh, hh), interpolation=cv2.INTER_AREA)
    theta_h = 0.5 * np.arctan2(s2h, c2h)
    period_h = cv2.resize(period_px, (wh, hh), interpolation=cv2.INTER_AREA) / 2.0
    img = np.zeros((hh, wh), np.float32)
    # seeds on a jittered grid (no large empty gaps, so growth fronts meet everywhere in time)
    spacing = 1.0 / np.sqrt(params.seed_density)
    gy, gx = np.meshgrid(np.arange(spacing / 2, hh, spacing), np.arange(spacing / 2, wh, spacing),
                         indexing="ij")
    sy = np.clip(gy.ravel() + rng.uniform(-0.4, 0.4, gy.size) * spacing, 0, hh - 1).astype(int)
    sx = np.clip(gx.ravel() + rng.uniform(-0.4, 0.4, gx.size) * spacing, 0, wh - 1).astype(int)
    img[sy, sx] = rng.choice([-1.0, 1.0], sy.size)
    for _ in range(params.coarse_iterations):
        r = gabor_bank_filter(img, theta_h, period_h, params, params.tile_px // 2)
        img = _normalise(r, 0.6 * float(np.mean(period_h)), params.gain)
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC)
    z = None
    for it in range(max(1, params.fine_iterations)):
        last = it == max(1, params.fine_iterations) - 1
        r = gabor_bank_filter(img, theta, period_px, params, params.tile_px, quadrature=last)
        if last:
            z = r
            r = r.real
        img = _normalise(r, 0.6 * float(np.mean(period_px)), params.gain)
    return img, z


# ----------------------------------------------------------------------------------- master

def generate_master_print(rng_or_seed, shape: tuple[int, int] = (720, 640),
                          centre_xy: tuple[float, float] | None = None,
                          mask: np.ndarray | None = None, pattern: str | None = None,
                          mean_period_mm: float | None = None,
                          growth: GaborGrowth = GaborGrowth(),
                          period_variation: float = 1.0) -> MasterPrint:
    """Generate a master fingerprint (500 ppi).

    ``shape``: (rows, cols) of the print. ``centre_xy``: pad-centre pixel (default: the middle,
    slightly below). ``mask``: fingerprint area (default: an ellipse filling the frame).
    ``pattern``: one of ``PATTERNS`` (default: drawn with realistic frequencies).
    ``mean_period_mm``: default drawn uniformly in [0.42, 0.55] mm. ``period_variation``: scale
    of the period's variation over the print (``period_field``).
    """
    rng = as_rng(rng_or_seed)
    h, w = shape
    if centre_xy is None:
        centre_xy = (w / 2.0, h * 0.55)
    if pattern is None:
        pattern = PATTERNS[int(rng.choice(len(PATTERNS), p=PATTERN_PROBABILITIES))]
    if pattern not in PATTERNS:
        raise ValueError(f"unknown pattern {pattern!r}; expected one of {PATTERNS}")
    if mean_period_mm is None:
        mean_period_mm = float(rng.uniform(0.42, 0.55))
    cores, deltas = _singularities_mm(pattern, rng)
    theta = orientation_field(shape, centre_xy, pattern, cores, deltas, rng)
    target = period_field(shape, centre_xy, mean_period_mm, rng, variation=period_variation)
    ridge_pm, response = grow_ridges(theta, target, rng, growth)
    period = measured_period(response, theta, target)
    if mask is None:
        yy, xx = np.mgrid[0:h, 0:w]
        mask = ((xx - w / 2) / (0.48 * w)) ** 2 + ((yy - h / 2) / (0.48 * h)) ** 2 <= 1.0
    ridge_full = (0.5 + 0.5 * ridge_pm).astype(np.float32)
    dist = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 5)
    # texture for rendering: ridge contrast fades to neutral over ~1 mm outside the print area
    fade = np.clip(1.0 - dist / (1.0 / PRINT_PIXEL_MM), 0.0, 1.0).astype(np.float32)
    ridge = (0.5 + (ridge_full - 0.5) * fade).astype(np.float32)
    # the print itself: ink contrast falls off over the outer 1.5 mm of the rolled area (the
    # roll's pressure fades at the sides), white (no ink) outside
    dist_in = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    edge = np.clip(dist_in / (1.5 / PRINT_PIXEL_MM), 0.0, 1.0).astype(np.float32)
    image = (1.0 - ridge_full * edge).astype(np.float32)
    sing = [("core", centre_xy[0] + cx / PRINT_PIXEL_MM, centre_xy[1] - cy / PRINT_PIXEL_MM)
            for cx, cy in cores]
    sing += [("delta", centre_xy[0] + dx / PRINT_PIXEL_MM, centre_xy[1] - dy / PRINT_PIXEL_MM)
             for dx, dy in deltas]
    return MasterPrint(image=image, ridge=ridge,
                       orientation_deg=np.rad2deg(theta).astype(np.float32) % 180.0,
                       period_px=period, mask=mask.astype(bool), centre_xy=tuple(map(float, centre_xy)),
                       pattern=pattern, mean_period_mm=float(mean_period_mm), singularities=sing)
