"""Ray-cast rendering of a textured finger with exact per-pixel ground truth.

Every pixel's ray is intersected with the finger surface (``FingerShape.implicit``): a coarse
march with bisection on a sub-sampled grid, then, at full resolution, a secant refinement started
from the interpolated coarse depth (a bracketed march near the silhouette). The hit gives the
surface parameters (p, phi), hence the normal, the exact depth gradient, the arc-length texture
coordinates and, through the Jacobian of the pixel -> master-print map, the ridge orientation and
period as they appear in the image.

Shading: skin albedo modulated by the master ridge height (both polarities), Lambertian and
Blinn-Phong specular terms from point lights around the lens, a dark or cluttered background,
depth-dependent defocus, vignetting and shot + read noise, then 8-bit quantisation.
Frames and units: see ``camera.py`` (camera frame) and ``truth.py`` (maps).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import cv2
import numpy as np
from scipy import ndimage

from ..units import PRINT_PIXEL_MM
from .camera import Camera, Pose
from .fields import as_rng, bilinear, blur_stack_sample, remap_points, smooth_noise
from .master import MasterPrint
from .shape import ArcLengthTables, FingerShape
from .truth import GroundTruth

AA_SIGMAS = np.array([0.0, 0.7, 1.4, 2.8, 5.6])         # master px, texture anti-aliasing
DEFOCUS_SIGMAS = np.array([0.0, 0.6, 1.2, 2.0, 3.2])    # image px


@dataclass(frozen=True)
class Imaging:
    """Lighting, optics and sensor of one capture (drawn by ``random_imaging``)."""

    polarity: str                    # "dark": ridges darker than valleys; "bright": brighter
    skin_albedo: float
    ridge_contrast: float            # relative albedo modulation by the ridge height
    ambient: float
    diffuse: float
    specular: float
    shininess: float
    lights_mm: tuple[tuple[float, float, float], ...]   # positions in the camera frame
    background: str                  # "dark" | "cluttered"
    background_level: float
    focus_offset_mm: float           # focus plane depth minus pad depth
    defocus_px_per_mm: float         # blur sigma growth with |depth - focus|
    optics_sigma_px: float
    vignetting: float                # relative fall-off at the image corner
    read_noise: float
    shot_noise: float                # variance per unit intensity
    exposure: float
    wrap: float = 0.0                # diffuse light wrapped past the terminator, (n.l + w) / (1 + w):
                                     # light scattered under the skin keeps its sides lit up to the
                                     # silhouette (0: plain Lambertian, dim rims)

    def to_dict(self) -> dict:
        return asdict(self)


#: imaging profiles: "default" (the generator's own ranges) and "ds1" (ridge contrast and sensor
#: noise brought to the ds1 rig's photos, measured by ``tools/domain_gap.py``: the default draws
#: 3-4x their ridge contrast and 4x their background noise; docs/synth.md)
IMAGING_PROFILES = ("default", "ds1")


def random_imaging(rng_or_seed, profile: str = "default") -> Imaging:
    """Draw lighting, optics and sensor parameters of one capture.

    ``profile`` "ds1" draws the same random numbers as "default" (so the two sets share every
    other parameter) and maps them to ds1-like ranges: ridge contrast 0.07-0.17 instead of
    0.25-0.55, read noise 0.001-0.004 instead of 0.004-0.015, shot noise 0.0001-0.0006 instead
    of 0.0005-0.003, and a light wrap of 0.5-1.0 (from the diffuse draw) instead of 0, so that
    the skin stays lit up to the silhouette as in the rig's photos (``rim_offset_mm`` of
    :mod:`finger3d.evaluation.domain`; docs/synth.md)."""
    if profile not in IMAGING_PROFILES:
        raise ValueError(f"unknown imaging profile {profile!r} (one of {IMAGING_PROFILES})")
    rng = as_rng(rng_or_seed)
    n_lights = int(rng.integers(1, 4))
    ang0 = rng.uniform(0, 2 * np.pi)
    lights = tuple((float(r * np.cos(a)), float(r * np.sin(a)), float(rng.uniform(-5, 5)))
                   for a, r in zip(ang0 + np.arange(n_lights) * 2 * np.pi / n_lights,
                                   rng.uniform(15, 45, n_lights)))
    imaging = Imaging(polarity=str(rng.choice(["dark", "bright"])),
                      skin_albedo=float(rng.uniform(0.55, 0.85)),
                      ridge_contrast=float(rng.uniform(0.25, 0.55)),
                      ambient=float(rng.uniform(0.08, 0.2)), diffuse=float(rng.uniform(0.7, 0.95)),
                      specular=float(rng.uniform(0.03, 0.15)), shininess=float(rng.uniform(8, 40)),
                      lights_mm=lights, background=str(rng.choice(["dark", "cluttered"])),
                      background_level=float(rng.uniform(0.02, 0.12)),
                      focus_offset_mm=float(rng.normal(0.0, 1.0)),
                      defocus_px_per_mm=float(rng.uniform(0.12, 0.3)),
                      optics_sigma_px=float(rng.uniform(0.3, 0.7)),
                      vignetting=float(rng.uniform(0.05, 0.3)),
                      read_noise=float(rng.uniform(0.004, 0.015)),
                      shot_noise=float(rng.uniform(0.0005, 0.003)),
                      exposure=float(rng.uniform(0.85, 1.15)))
    if profile == "ds1":
        imaging = replace(imaging, ridge_contrast=0.07 + (imaging.ridge_contrast - 0.25) / 0.30 * 0.10,
                          read_noise=0.001 + (imaging.read_noise - 0.004) / 0.011 * 0.003,
                          shot_noise=0.0001 + (imaging.shot_noise - 0.0005) / 0.0025 * 0.0005,
                          wrap=0.5 + (imaging.diffuse - 0.7) / 0.25 * 0.5)
    return imaging


# ------------------------------------------------------------------------------ ray casting

@dataclass
class RayHits:
    """Ray-surface intersections at full resolution (arrays over the hit pixels only)."""

    mask: np.ndarray        # (H, W) bool
    depth: np.ndarray       # (n,) Z in mm (camera frame)
    p: np.ndarray           # (n,) surface parameters
    phi: np.ndarray
    rays: np.ndarray        # (3, n) camera-frame rays with unit Z


def _secant(g, t0: np.ndarray, t1: np.ndarray, iters: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised secant iterations on g(t) = 0 (one root per ray); returns (t, |g(t)|, dg/dt)."""
    g0, g1 = g(t0), g(t1)
    slope = np.ones_like(t1)
    for _ in range(iters):
        den = g1 - g0
        dt = t1 - t0
        safe = (np.abs(den) > 0) & (dt != 0)
        slope = np.where(safe, den / np.where(dt != 0, dt, 1), slope)
        t2 = np.where(safe, t1 - g1 / np.where(safe, slope, 1), t1)
        t0, g0 = t1, g1
        t1 = t2
        g1 = g(t1)
    return t1, np.abs(g1), slope


def _bracket_march(g, lo: np.ndarray, hi: np.ndarray, step: float, refine: int = 5
                   ) -> tuple[np.ndarray, np.ndarray]:
    """First crossing of g from + to - along [lo, hi] per ray; returns (t, hit).

    A march with ``step`` finds the bracket; bisection then secant steps refine it.
    """
    n_steps = int(np.ceil(np.max(hi - lo) / step)) + 1
    ts = (lo[:, None] + step * np.arange(n_steps)[None, :]).astype(lo.dtype)
    inside = g(ts) < 0
    hit = inside.any(axis=1) & ~inside[:, 0]
    k = np.argmax(inside, axis=1)
    a = lo + step * np.maximum(k - 1, 0)
    b = lo + step * k
    for _ in range(refine):
        m = 0.5 * (a + b)
        neg = g(m) < 0
        b = np.where(neg, m, b)
        a = np.where(neg, a, m)
    t, _, _ = _secant(g, a, b, 2)
    t = np.where((t >= a - step) & (t <= b + step), t, 0.5 * (a + b))
    return t, hit


def _t_range(shape: FingerShape, pose: Pose) -> tuple[float, float]:
    """Depth range (mm) of the finger's bounding box in the camera frame."""
    a_max, b_max = shape.axes(np.array(shape.p_min))
    r = 1.1 * max(float(a_max), shape.half_width)
    d = 1.1 * max(float(b_max), shape.half_depth)
    corners = np.array(np.meshgrid([-r, r], [shape.p_min, 1.1 * shape.cap_length], [-d, d])
                       ).reshape(3, -1)
    z = pose.to_camera(corners)[2]
    return max(float(z.min()) - 1.0, 1.0), float(z.max()) + 1.0


def _nearest_fill(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    _, (ri, ci) = ndimage.distance_transform_edt(~valid, return_indices=True)
    return values[ri, ci]


class _RayFunction:
    """G along a bundle of rays, evaluated in float32 relative to a per-ray base depth.

    Points are ``base + dt * d`` with ``base`` (finger frame, |coords| < 50 mm) computed in
    float64 once, so float32 keeps ~1e-6 mm precision although depths are ~100 mm.
    """

    def __init__(self, shape: FingerShape, origin: np.ndarray, d: np.ndarray, t_base: np.ndarray):
        self.shape = shape
        self.t_base = t_base
        self.base = (origin[:, None] + d * t_base).astype(np.float32)
        self.d = d.astype(np.float32)

    def subset(self, ids: np.ndarray) -> "_RayFunction":
        """The same function on the rays ``ids`` only."""
        out = object.__new__(_RayFunction)
        out.shape, out.t_base = self.shape, self.t_base[ids]
        out.base, out.d = self.base[:, ids], self.d[:, ids]
        return out

    def __call__(self, dt):
        """G at depth offsets ``dt`` (n,) or (n, k) from the base depth of each ray."""
        dt = np.asarray(dt, np.float32)
        if dt.ndim == 2:
            pts = self.base[:, :, None] + self.d[:, :, None] * dt[None]
        else:
            pts = self.base + self.d * dt[None]
        val, p, _ = self.shape.implicit(pts)
        return np.where(p < self.shape.p_min, np.float32(1.0), val)


def ray_cast(shape: FingerShape, camera: Camera, pose: Pose, coarse: int = 8) -> RayHits:
    """Intersect every pixel's ray with the finger surface (first hit from the camera).

    Three levels: a march + bisection on a grid sub-sampled by ``coarse``, then the grid
    sub-sampled by 2 and the full grid, each refined by secant steps from the interpolated depth
    of the level above; pixels near the silhouette of the level above are marched again over a
    short depth window. Iterations run in float32 along each ray; a last Newton step in float64
    leaves |G| ~ 1e-12 (depth error ~1e-9 mm).
    """
    h, w = camera.height, camera.width
    rot = pose.rotation
    origin = pose.to_finger(np.zeros(3))
    t_lo, t_hi = _t_range(shape, pose)

    def grid(step: int):
        nh, nw = -(-h // step), -(-w // step)
        xs = step * np.arange(nw) + (step - 1) / 2.0
        ys = step * np.arange(nh) + (step - 1) / 2.0
        return nh, nw, xs, ys

    # level 0: march on the coarse grid
    hc, wc, xc, yc = grid(coarse)
    xg, yg = np.meshgrid(xc, yc)
    d_c = rot.T @ camera.rays(xg.ravel(), yg.ravel())
    n = d_c.shape[1]
    g0 = _RayFunction(shape, origin, d_c, np.full(n, t_lo))
    dt_c, hit_c = _bracket_march(g0, np.zeros(n, np.float32), np.full(n, t_hi - t_lo, np.float32), 0.4)
    hit = hit_c.reshape(hc, wc)
    t_map = np.where(hit, t_lo + dt_c.reshape(hc, wc).astype(np.float64), np.nan)
    if not hit.any():
        empty = np.zeros((h, w), bool)
        return RayHits(empty, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros((3, 0)))

    step = coarse
    slope_map = None
    for new_step, window, march_step in ((2, 3.0, 0.1), (1, 1.0, 0.1)):
        factor = step // new_step
        nh, nw, xs, ys = grid(new_step)
        ch, cw = hit.shape

        def upsample(values: np.ndarray) -> np.ndarray:
            # pixel-centre aligned bilinear upsampling by ``factor`` (initial guesses only)
            filled = _nearest_fill(values, hit).astype(np.float32)
            return cv2.resize(filled, (cw * factor, ch * factor),
                              interpolation=cv2.INTER_LINEAR)[:nh, :nw].astype(np.float64)

        t_up = upsample(t_map)
        slope_up = None if slope_map is None else upsample(slope_map)
        inner = ndimage.binary_erosion(hit, np.ones((3, 3)), border_value=0)
        near = ndimage.binary_dilation(hit, np.ones((3, 3))) & ~inner
        up = lambda m: np.repeat(np.repeat(m, factor, 0), factor, 1)[:nh, :nw]  # noqa: E731
        inner_u, near_u, hit_u = up(inner), up(near), up(hit)
        yy, xx = np.nonzero(inner_u | near_u)
        d = rot.T @ camera.rays(xs[xx], ys[yy])
        t0 = t_up[yy, xx]
        gl = _RayFunction(shape, origin, d, t0)
        dt_new = np.full(t0.shape, np.nan, np.float32)
        slope = np.zeros(t0.shape, np.float32)
        ok = np.zeros(t0.shape, bool)
        # secant from the interpolated depth: every pixel inside, or next to a hit, of the
        # level above (a Newton first step where that level's slope is known)
        sel = np.nonzero(hit_u[yy, xx] | inner_u[yy, xx])[0]
        if sel.size:
            g_sel = gl.subset(sel)
            z0 = np.zeros(sel.size, np.float32)
            if slope_up is not None:
                s0 = slope_up[yy[sel], xx[sel]].astype(np.float32)
                g0 = g_sel(z0)
                z1 = np.where(np.abs(s0) > 1e-4, -g0 / np.where(np.abs(s0) > 1e-4, s0, 1), 0.01)
                z1 = np.clip(z1, -window, window).astype(np.float32)
                z1 = np.where(np.abs(z1) < 1e-6, np.float32(1e-3), z1)
                ts, res, sl = _secant(g_sel, z0, z1, 1)
            else:
                ts, res, sl = _secant(g_sel, z0, z0 + np.float32(0.01), 3)
            good = (res < 1e-5) & (np.abs(ts) < window)
            dt_new[sel[good]] = ts[good]
            slope[sel[good]] = sl[good]
            ok[sel[good]] = True
        rest = np.nonzero(~ok)[0]
        if rest.size:
            g_rest = gl.subset(rest)
            z0 = np.full(rest.size, -window, np.float32)
            tr, hr = _bracket_march(g_rest, z0, -z0, march_step)
            dt_new[rest[hr]] = tr[hr]
            ok[rest[hr]] = True
        hit = np.zeros((nh, nw), bool)
        hit[yy[ok], xx[ok]] = True
        t_map = np.full((nh, nw), np.nan)
        t_map[yy[ok], xx[ok]] = t0[ok] + dt_new[ok].astype(np.float64)
        slope_map = np.zeros((nh, nw), np.float64)
        slope_map[yy[ok], xx[ok]] = slope[ok]
        step = new_step

    yy, xx = np.nonzero(hit)
    t = t_map[yy, xx]
    rays = camera.rays(xx.astype(np.float64), yy.astype(np.float64))
    d = rot.T @ rays
    # float64 polish: one Newton step with the float32 secant slope (marched pixels keep t)
    pts = origin[:, None] + d * t
    g1, p, phi = shape.implicit(pts)
    sl = slope_map[yy, xx]
    marched = np.abs(sl) < 1e-4
    if marched.any():  # slope of the marched pixels by a float64 difference
        g2, _, _ = shape.implicit(pts[:, marched] + d[:, marched] * 1e-4)
        sl[marched] = (g2 - g1[marched]) / 1e-4
    safe = np.abs(sl) > 1e-6
    t = np.where(safe, t - g1 / np.where(safe, sl, 1.0), t)
    # a few pixels (steep slopes, float32 slope noise): float64 Newton with a numeric slope
    pts = origin[:, None] + d * t
    g1, p, phi = shape.implicit(pts)
    bad = np.nonzero(np.abs(g1) > 1e-9)[0]
    for _ in range(2):
        if not bad.size:
            break
        pb, db = pts[:, bad], d[:, bad]
        ga, _, _ = shape.implicit(pb)
        gb, _, _ = shape.implicit(pb + db * 1e-5)
        slb = (gb - ga) / 1e-5
        ok = np.abs(slb) > 1e-6
        t[bad[ok]] -= ga[ok] / slb[ok]
        pts[:, bad] = origin[:, None] + db * t[bad]
    if bad.size:
        g1, p, phi = shape.implicit(pts)
    return RayHits(mask=hit, depth=t, p=p, phi=phi, rays=rays)


# --------------------------------------------------------------------------------- geometry

def _direction_maps(jac: np.ndarray, orient_deg: np.ndarray, period_px: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Image-frame ridge orientation (deg) and period (px) from master-print ones.

    ``jac`` (2, 2, n) = d(u, v)/d(x, y) (master px per image px). The ridge wave vector
    k_m = 2 pi / T (sin th, cos th) in master array coordinates maps to k = J^T k_m.
    """
    th = np.deg2rad(orient_deg)
    km = (2 * np.pi / period_px) * np.array([np.sin(th), np.cos(th)])
    kx = jac[0, 0] * km[0] + jac[1, 0] * km[1]
    ky = jac[0, 1] * km[0] + jac[1, 1] * km[1]
    period = 2 * np.pi / np.hypot(kx, ky)
    orient = np.mod(np.rad2deg(np.arctan2(-kx, -ky)), 180.0)
    return orient, period


def direction_table(master: MasterPrint) -> np.ndarray:
    """(cos 2 theta, sin 2 theta, period px) of the master print, (3, H, W) float64."""
    th = np.deg2rad(master.orientation_deg.astype(np.float64))
    return np.stack([np.cos(2 * th), np.sin(2 * th), master.period_px.astype(np.float64)])


def sample_master_direction(master: MasterPrint, u_px: np.ndarray, v_px: np.ndarray,
                            table: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Master orientation (deg) and period (px) at fractional master pixels (bilinear)."""
    if table is None:
        table = direction_table(master)
    c2, s2, period = bilinear(table, v_px, u_px)
    orient = np.mod(np.rad2deg(0.5 * np.arctan2(s2, c2)), 180.0)
    return orient, period


@dataclass
class MasterTexture:
    """Master print prepared for rendering: ridge height blurred at the AA levels, and the
    stacked direction table."""

    master: MasterPrint
    levels: list[np.ndarray]
    directions: np.ndarray

    @classmethod
    def from_master(cls, master: MasterPrint) -> "MasterTexture":
        levels = [master.ridge if s == 0 else cv2.GaussianBlur(master.ridge, (0, 0), float(s))
                  for s in AA_SIGMAS]
        return cls(master, levels, direction_table(master))

    def sample(self, u_px: np.ndarray, v_px: np.ndarray, blur: np.ndarray) -> np.ndarray:
        """Ridge height at master pixels (u, v) with a per-point anti-aliasing blur (master px)."""
        vals = [remap_points(lv, u_px, v_px) for lv in self.levels]
        return blur_stack_sample(vals, AA_SIGMAS, blur)


# -------------------------------------------------------------------------------- rendering

def _background(rng: np.random.Generator, imaging: Imaging, shape: tuple[int, int]) -> np.ndarray:
    h, w = shape
    base = imaging.background_level * (1.0 + 0.4 * smooth_noise(rng, shape, 150.0))
    if imaging.background == "cluttered":
        clutter = np.zeros(shape, np.float32)
        for _ in range(int(rng.integers(3, 9))):   # a few objects, not pixels
            cx, cy = rng.uniform(0, w), rng.uniform(0, h)
            ax, ay = rng.uniform(10, 120, 2)
            cv2.ellipse(clutter, (int(cx), int(cy)), (int(ax), int(ay)), float(rng.uniform(0, 180)),
                        0, 360, float(rng.uniform(0.03, 0.15)), -1)
        for _ in range(int(rng.integers(1, 5))):
            p0 = tuple(int(v) for v in rng.uniform(0, max(h, w), 2))
            p1 = tuple(int(v) for v in rng.uniform(0, max(h, w), 2))
            cv2.line(clutter, p0, p1, float(rng.uniform(0.03, 0.12)), int(rng.integers(2, 12)))
        base = base + cv2.GaussianBlur(clutter, (0, 0), 4.0)
        base = base + 0.02 * smooth_noise(rng, shape, 6.0)
    return np.clip(base, 0.0, 0.35).astype(np.float32)


def render_capture(shape: FingerShape, tables: ArcLengthTables, texture: MasterTexture,
                   camera: Camera, pose: Pose, imaging: Imaging, rng_or_seed,
                   meta: dict | None = None) -> tuple[np.ndarray, GroundTruth]:
    """Render one contactless photo (uint8 H x W) and its ground truth (see ``truth.py``)."""
    rng = as_rng(rng_or_seed)
    master = texture.master
    h, w = camera.height, camera.width
    hits = ray_cast(shape, camera, pose)
    m = hits.mask
    rot = pose.rotation
    f = camera.focal_px
    z = hits.depth
    pts_c = hits.rays * z                                   # (3, n) camera frame, mm
    _, sp, sf = shape.point_and_tangents(hits.p, hits.phi)
    sp_c, sf_c = rot @ sp, rot @ sf
    normal = np.cross(sp_c, sf_c, axis=0)
    normal /= np.linalg.norm(normal, axis=0, keepdims=True)
    normal *= np.where(np.sum(normal * hits.rays, axis=0) > 0, -1.0, 1.0)  # face the camera
    n_dot_r = np.sum(normal * hits.rays, axis=0)
    gx = -z * normal[0] / (f * n_dot_r)
    gy = -z * normal[1] / (f * n_dot_r)

    # texture coordinates and the pixel -> master Jacobian
    u_mm, v_mm, juv_mm = tables.uv_and_jacobian(hits.p, hits.phi)
    cxm, cym = master.centre_xy
    u_px = cxm - u_mm / PRINT_PIXEL_MM
    v_px = cym - v_mm / PRINT_PIXEL_MM
    jpix = np.empty((2, 2, z.size))                        # d(x, y)/d(p, phi)
    for j, tang in enumerate((sp_c, sf_c)):
        jpix[0, j] = f / z * (tang[0] - pts_c[0] / z * tang[2])
        jpix[1, j] = f / z * (tang[1] - pts_c[1] / z * tang[2])
    det = jpix[0, 0] * jpix[1, 1] - jpix[0, 1] * jpix[1, 0]
    det = np.where(np.abs(det) < 1e-12, 1e-12, det)
    inv = np.array([[jpix[1, 1], -jpix[0, 1]], [-jpix[1, 0], jpix[0, 0]]]) / det
    juv = -juv_mm / PRINT_PIXEL_MM                          # d(u_px, v_px)/d(p, phi)
    jac = np.array([[juv[i, 0] * inv[0, j] + juv[i, 1] * inv[1, j] for j in range(2)]
                    for i in range(2)])                     # d(u_px, v_px)/d(x, y)
    orient_m, period_m = sample_master_direction(master, u_px, v_px, texture.directions)
    orient, period = _direction_maps(jac, orient_m, period_m)

    # shading
    footprint = np.sqrt(np.maximum(np.sum(jac ** 2, axis=(0, 1)), 1e-12) / 2.0) * 1.2
    aa = 0.35 * np.sqrt(np.maximum(footprint ** 2 - 1.0, 0.0))
    ridge = texture.sample(u_px, v_px, aa)
    ridge_dev = ridge - 0.5
    if imaging.polarity == "dark":
        albedo = imaging.skin_albedo * (1.0 - imaging.ridge_contrast * (ridge_dev + 0.5))
    else:
        albedo = imaging.skin_albedo * (1.0 - imaging.ridge_contrast * (0.5 - ridge_dev))
    gloss = 0.6 + 0.8 * ridge_dev                 # ridge crests are glossier (sweat, relief)
    n32 = normal.astype(np.float32)
    p32 = pts_c.astype(np.float32)
    view = -p32 / np.linalg.norm(p32, axis=0, keepdims=True)
    z_pad = float(np.percentile(z, 5))
    diffuse = np.zeros(z.shape, np.float32)
    spec = np.zeros(z.shape, np.float32)
    for lx, ly, lz in imaging.lights_mm:          # a few lights, not pixels
        vec = np.array([lx, ly, lz], np.float32)[:, None] - p32
        dist = np.sqrt(np.sum(vec * vec, axis=0))
        l_dir = vec / dist
        att = np.square(np.float32(z_pad) / dist)
        cos_l = np.sum(n32 * l_dir, axis=0)
        if imaging.wrap > 0:
            cos_l = (cos_l + np.float32(imaging.wrap)) / np.float32(1.0 + imaging.wrap)
        diffuse += att * np.maximum(cos_l, 0.0)
        half = l_dir + view
        half /= np.sqrt(np.sum(half * half, axis=0))
        spec += att * np.maximum(np.sum(n32 * half, axis=0), 0.0) ** np.float32(imaging.shininess)
    n_l = len(imaging.lights_mm)
    radiance = (albedo * (imaging.ambient + imaging.diffuse * diffuse / n_l)
                + imaging.specular * gloss * spec / n_l)
    radiance *= imaging.exposure

    img = _background(rng, imaging, (h, w))
    img[m] = radiance.astype(np.float32)
    # depth-dependent defocus (background at the largest blur)
    zfocus = z_pad + imaging.focus_offset_mm
    sigma = np.full((h, w), DEFOCUS_SIGMAS[-1], np.float32)
    sigma[m] = np.hypot(imaging.optics_sigma_px, imaging.defocus_px_per_mm * np.abs(z - zfocus))
    stack = [img if s == 0 else cv2.GaussianBlur(img, (0, 0), float(s)) for s in DEFOCUS_SIGMAS]
    img = blur_stack_sample(stack, DEFOCUS_SIGMAS, sigma)
    xs = ((np.arange(w, dtype=np.float32) - camera.cx) ** 2)[None, :]
    ys = ((np.arange(h, dtype=np.float32) - camera.cy) ** 2)[:, None]
    r2 = (xs + ys) / np.float32(camera.cx ** 2 + camera.cy ** 2)
    img = img * (1.0 - np.float32(imaging.vignetting) * r2)
    noise_sd = np.sqrt(np.float32(imaging.read_noise ** 2)
                       + np.float32(imaging.shot_noise) * np.clip(img, 0, None))
    img = img + noise_sd * rng.standard_normal((h, w), dtype=np.float32)
    image = (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)

    # truth maps
    def full(vals, fill=np.nan):
        out = np.full((h, w), fill, np.float32)
        out[m] = vals
        return out

    depth = full(z - z.min())
    truth = GroundTruth(
        mask=m, depth=depth, gradient=np.stack([full(gx), full(gy)]),
        orientation=full(orient), period=full(period), uv=np.stack([full(u_px), full(v_px)]),
        normals=np.stack([full(normal[i]) for i in range(3)]), meta=dict(meta or {}))
    pad_f = shape.point(np.array(shape.pad_centre_p), np.array(0.0))
    pad_c = pose.to_camera(pad_f)
    truth.meta.update({
        "kind": "contactless", "camera": camera.to_dict(), "pose": pose.to_dict(),
        "depth_offset_mm": float(z.min()),
        "mm_per_px_at_pad": float(pad_c[2] / f), "ppi_at_pad": float(f / pad_c[2] * 25.4),
        "pad_centre_xy": camera.project(pad_c).tolist(),
        "polarity": imaging.polarity, "imaging": imaging.to_dict(),
    })
    return image, truth
