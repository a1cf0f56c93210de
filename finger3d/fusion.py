"""Several views of one finger fused into one 3D finger and one rolled-equivalent print.

``reconstruct_views(images, rig)`` takes the photos of one capture of a multi-camera rig (ds1:
front and two sides about 45 deg apart, taken at the same instant) and

1. registers every view into the common frame of :mod:`finger3d.surface.multiview` (upright,
   0.05 mm per px, the same rows are the same cross-sections in every view), with the rig's
   physical scale (``RigView.ppi_for``);
2. checks each view for ridges (:func:`finger3d.quality.assess_ridges`): a view that fails is
   reported in ``skipped`` and left out (the front and at least one side must remain);
3. fits one elliptic cross-section per row from the silhouettes (paper Algorithm 1 for the
   rig's angles, :func:`finger3d.surface.multiview.fit_ellipses`), the silhouettes first
   corrected for the cameras' perspective where the geometry gives their distance
   (:func:`orthographic_silhouettes`) — the 3D finger, in mm;
4. lays the rolled print out in arc-length coordinates (:mod:`finger3d.surface.rolled`, 500 ppi),
   finds for every print pixel its skin point and, in every view that sees it, the photo pixel;
5. blends the views' locally normalised textures with weights that grow with how head-on the
   view sees the skin (cos^p of the viewing angle), its ridge contrast (sharpness) and the
   distance from the view's silhouette edge (feathering), so the transitions are smooth.

Frames and units: the print is (row, col) at 500 ppi (1 px = 0.0508 mm), tip at the top, x to
the right of the upright front picture; per view, ``map_x``/``map_y`` (print -> input photo px,
for ``cv2.remap``) and ``u``/``v`` (input photo px -> print px, NaN where the view does not see
the modelled finger). The 3D finger lives in the front camera's frame: X across (mm from the
axis), Y along the axis (mm from the common frame's row 0, + towards the base), Z away from the
front camera (mm from the axis).

Example::

    import finger3d
    mv = finger3d.reconstruct_views(["1_1_1_0.png", "1_1_1_1.png", "1_1_1_2.png"], rig="ds1")
    mv.print.image, mv.print.source_view, mv.mesh(colour="source")
"""
from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import cv2
import numpy as np

from .errors import ConfigError, Finger3DError, NoFingerError
from .units import PIXEL_MM, PRINT_PIXEL_MM, PRINT_PPI

__all__ = ["ViewGeometry", "FusionConfig", "ViewMaps", "FusedPrint", "MultiViewReconstruction",
           "reconstruct_views", "views_from_rig", "NOMINAL_SIDE_DEG", "ViewSkippedWarning"]

NOMINAL_SIDE_DEG = 45.0     # side cameras' angle when the rig's geometry does not give one


class ViewSkippedWarning(UserWarning):
    """A view of a multi-view capture failed the finger check and was left out."""


@dataclass(frozen=True)
class ViewGeometry:
    """One camera of a multi-view rig.

    angle_deg: the camera's angle about the finger axis (front = 0; + = the camera on the right
        of the upright front picture, it sees the finger's right side).
    input_ppi: px per inch on the finger in this photo (at the axis).
    tip_direction: where the tip points in the photo ("auto", "up", "left", ...).
    distance_mm: camera to finger-axis distance for the perspective correction (None:
        orthographic).
    """

    name: str
    angle_deg: float
    input_ppi: float
    tip_direction: str = "auto"
    distance_mm: float | None = None


@dataclass(frozen=True)
class FusionConfig:
    """Parameters of the fusion (lengths in mm unless said otherwise)."""

    weight_power: float = 30.0        # weight ~ cos(viewing angle) ** weight_power (narrow seams;
                                      # ds1 median genuine 96 at 30, 86 at 12, docs/fusion.md)
    min_cos: float = 0.26             # skin seen more obliquely than ~75 deg is not used
    feather_mm: float = 1.2           # weight ramps in over this distance from a silhouette edge
    sharpness_power: float = 1.0      # weight ~ (ridge contrast / median) ** sharpness_power
    texture_sigma_mm: float = 0.5     # local mean removed over this scale (Gaussian sigma)
    contrast_sigma_mm: float = 1.0    # local contrast normalised over this scale
    print_margin_px: int = 12
    theta_max_deg: float = 150.0      # cross-section angle covered by the rolled print
    check_fingers: bool = True        # refuse views without ridges (finger3d.quality)
    align_views: bool = True          # fine shift of the side views on the front in the overlap
    max_shift_mm: float = 0.6
    coarse_align: bool = True         # first an affine shift field from block phase correlation
    coarse_min_response: float = 0.25  # phase-correlation peak of a block that counts
    coarse_max_shift_mm: float = 1.5
    # magnitude of the side cameras' angles (signs from the rig); None = the rig's own. The ds1
    # rig gives the nominal 45 deg (silhouettes do not fix the magnitude); the side views'
    # ridges line up with the front's at 52 (genuine score vs the device print, docs/fusion.md)
    side_angle_deg: float | None = 52.0
    # refits of the cross-sections with the silhouettes corrected for the cameras' perspective
    # (:func:`orthographic_silhouettes`; only views with a distance; 0: as measured)
    perspective_silhouette_passes: int = 2
    # the finger's pitch against the rig's axis (deg, the synthetic pose's sign: - = tip away
    # from the cameras): a number, "axes" (from how the finger leans in the side views,
    # :func:`pitch_from_axes`) or "texture" (the best agreement of the views' textures)
    pitch_deg: float | str = 0.0


#: RGB of each view (in ``FusedPrint.view_names`` order) where it is the main source
SOURCE_PALETTE = np.array([[220, 60, 60], [60, 170, 60], [60, 90, 220], [200, 160, 40],
                           [150, 60, 190]], np.uint8)


@dataclass
class ViewMaps:
    """One view's part in the fused print.

    weight: (Hp, Wp) float32, its share of each print pixel (the shares sum to 1 in the mask).
    map_x, map_y: (Hp, Wp) float32 input photo px sampled by each print pixel, -1 where the view
        does not contribute. u, v: (H_in, W_in) float32 print px of each photo pixel (forward
        map), NaN where the view does not see the modelled finger.
    contribution: share of the print's pixels whose largest weight is this view's.
    shift_px: (dx, dy) print px, the fine alignment applied to this view.
    quality: the finger check's figures (dict).
    """

    name: str
    index: int
    angle_deg: float
    weight: np.ndarray
    map_x: np.ndarray
    map_y: np.ndarray
    u: np.ndarray
    v: np.ndarray
    contribution: float
    shift_px: tuple[float, float] = (0.0, 0.0)
    quality: dict | None = None
    texture: np.ndarray | None = field(default=None, repr=False)   # its print-frame texture


@dataclass
class FusedPrint:
    """The rolled-equivalent print fused from all views.

    image: float32 (Hp, Wp) in [0, 1], 500 ppi, white (1.0) outside ``mask``.
    source_view: int8 (Hp, Wp), index into ``view_names`` of the view with the largest weight,
        -1 outside the mask. ppi: 500.
    """

    image: np.ndarray
    mask: np.ndarray
    source_view: np.ndarray
    view_names: tuple[str, ...]
    ppi: float = PRINT_PPI


@dataclass
class MultiViewReconstruction:
    """Result of :func:`reconstruct_views`.

    print: the fused print. views: one :class:`ViewMaps` per used view. skipped: {name: reason}
    for views left out. finger: the per-row ellipses and arc-length tables
    (:class:`finger3d.surface.rolled.RolledFinger`, common frame). registrations: the views in
    the common frame. print_rows / print_cols: common row (fractional) and u (mm) of every print
    row / column; surface: (3, Hp, Wp) float32 X, Y, Z mm of every print pixel (NaN outside).
    timings: seconds per stage. pitch_deg: the finger pitch used (given or estimated).
    """

    print: FusedPrint
    views: list[ViewMaps]
    skipped: dict[str, str]
    finger: Any
    registrations: list[Any]
    geometry: tuple[ViewGeometry, ...]
    surface: np.ndarray
    timings: dict[str, float]
    sources: tuple[str | None, ...] = ()
    pitch_deg: float = 0.0

    def view(self, name: str) -> ViewMaps:
        for v in self.views:
            if v.name == name:
                return v
        raise KeyError(name)

    def contributions(self) -> dict[str, float]:
        """{view name: share of the print's pixels it is the main source of}."""
        return {v.name: v.contribution for v in self.views}

    def view_print(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """One view's own print in the fused geometry: (image float32 [0, 1], mask)."""
        v = self.view(name)
        mask = (v.map_x >= 0) & self.print.mask
        return _to_grey(v.texture, mask), mask

    def mesh(self, colour: str = "texture", step: int = 3):
        """The fused finger as a ``trimesh.Trimesh`` in mm (front camera frame), one vertex per
        ``step`` print px; vertex colours: "texture" (the fused print's grey) or "source"
        (one colour per view: red, green, blue...)."""
        import trimesh

        xyz = self.surface[:, ::step, ::step]
        ok = np.isfinite(xyz).all(0) & self.print.mask[::step, ::step]
        h, w = ok.shape
        idx = np.full((h, w), -1, np.int64)
        idx[ok] = np.arange(int(ok.sum()))
        verts = np.stack([xyz[0][ok], xyz[1][ok], xyz[2][ok]], 1)
        q = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
        tri = np.concatenate([q[:, [0, 2, 1]], q[:, [0, 3, 2]]])   # normals face the cameras (-Z)
        tri = tri[(tri >= 0).all(1)]
        if colour == "source":
            src = self.print.source_view[::step, ::step][ok]
            rgb = SOURCE_PALETTE[np.clip(src, 0, len(SOURCE_PALETTE) - 1)]
        elif colour == "texture":
            g = np.clip(self.print.image[::step, ::step][ok] * 255, 0, 255).astype(np.uint8)
            rgb = np.stack([g, g, g], 1)
        else:
            raise ValueError(f"colour must be 'texture' or 'source', not {colour!r}")
        rgba = np.concatenate([rgb, np.full((rgb.shape[0], 1), 255, np.uint8)], 1)
        return trimesh.Trimesh(verts, tri, vertex_colors=rgba, process=False)


# --------------------------------------------------------------------------------------------
# rig -> view geometry
# --------------------------------------------------------------------------------------------
def _rig_angles(rig) -> dict[str, float]:
    """Camera angles per view name from the rig's "geometry" block, or the nominal ones."""
    geo = getattr(rig, "geometry", None) or {}
    ang = geo.get("angles_deg")
    names = rig.view_names
    if isinstance(ang, Mapping):
        out = {}
        for v in rig.views:
            val = ang.get(v.name, ang.get(str(v.index)))
            if val is not None:
                out[v.name] = float(val)
        if len(out) == len(names):
            return out
    elif isinstance(ang, Sequence) and len(ang) == len(names):
        return {n: float(a) for n, a in zip(names, ang)}
    # nominal: the first view is the front, the others alternate right / left
    out = {names[0]: 0.0}
    for k, n in enumerate(names[1:]):
        out[n] = NOMINAL_SIDE_DEG * (1 if k % 2 == 0 else -1)
    return out


def views_from_rig(rig, image_shapes: Sequence[tuple[int, int]] | None = None
                   ) -> tuple[ViewGeometry, ...]:
    """The :class:`ViewGeometry` of every view of ``rig`` (a Rig or a bundled rig's name) for
    photos of ``image_shapes`` (rows, cols) (their ppi follows a resized photo)."""
    from .rig import load_rig

    rig = load_rig(rig)
    angles = _rig_angles(rig)
    dist = (getattr(rig, "geometry", None) or {}).get("distance_mm")
    shapes = list(image_shapes) if image_shapes is not None else [None] * len(rig.views)
    out = []
    for v, shp in zip(rig.views, shapes):
        tip = "auto" if v.turned(shp) else v.tip_direction
        d = dist.get(v.name) if isinstance(dist, Mapping) else dist
        out.append(ViewGeometry(v.name, angles[v.name], v.ppi_for(shp), tip,
                                None if d is None else float(d)))
    return tuple(out)


# --------------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------------
def _load_views(images, names: Sequence[str]) -> tuple[list[np.ndarray], list[str | None]]:
    """Load every view (path or array); an unreadable or missing one is an error naming it."""
    from .io import load_image

    if isinstance(images, Mapping):
        missing = [n for n in names if n not in images]
        if missing:
            raise ConfigError(f"view {missing[0]!r} is missing (views given: "
                              f"{', '.join(map(str, images))}; the rig has {', '.join(names)})")
        items = [images[n] for n in names]
    else:
        items = list(images)
        if len(items) != len(names):
            raise ConfigError(f"{len(items)} photos given, the rig has {len(names)} views "
                              f"({', '.join(names)})")
    out, sources = [], []
    for n, item in zip(names, items):
        if item is None:
            raise ConfigError(f"view {n!r} is missing")
        try:
            img, src = load_image(item)
        except Finger3DError as exc:
            raise type(exc)(f"view {n!r}: {exc}") from None
        out.append(img)
        sources.append(src)
    return out, sources


def _enhance(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """CLAHE (as the single-view preprocessing) of a common-frame grey image, float32 [0, 1]."""
    u8 = np.clip(image * 255.0 + 0.5, 0, 255).astype(np.uint8)
    out = cv2.createCLAHE(2.0, (8, 8)).apply(u8).astype(np.float32) / 255.0
    return np.where(mask, out, 0.0).astype(np.float32)


def _normalised(img: np.ndarray, mask: np.ndarray, cfg: FusionConfig, px: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """(zero-mean, unit-contrast ridge texture; local ridge contrast) of a common-frame image."""
    m = mask.astype(np.float32)
    s1 = cfg.texture_sigma_mm / px
    s2 = cfg.contrast_sigma_mm / px
    den = cv2.GaussianBlur(m, (0, 0), s1) + 1e-3
    mean = cv2.GaussianBlur(img * m, (0, 0), s1) / den
    hp = (img - mean) * m
    den2 = cv2.GaussianBlur(m, (0, 0), s2) + 1e-3
    var = cv2.GaussianBlur(hp * hp, (0, 0), s2) / den2
    sd = np.sqrt(var + 1e-6)
    return (hp / sd).astype(np.float32), sd.astype(np.float32)


def _to_grey(tex: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """A unit-contrast texture as a print grey image (background white)."""
    img = np.clip(0.5 + 0.2 * tex, 0.0, 1.0).astype(np.float32)
    return np.where(mask, img, 1.0).astype(np.float32)


# --------------------------------------------------------------------------------------------
# projection of the rolled finger into a view
# --------------------------------------------------------------------------------------------
def _principal_point(reg, geo: ViewGeometry) -> tuple[float, float] | None:
    if geo.distance_mm is None:
        return None
    h, w = reg.input_shape
    p = reg.to_common @ np.array([(w - 1) / 2.0, (h - 1) / 2.0, 1.0])
    return float(p[0]), float(p[1])


def view_tilt(pitch: float, phi: float) -> float:
    """How far (rad) a finger pitched by ``pitch`` (rad, against the rig's axis) tilts towards
    the camera at ``phi`` (rad round the axis from the front), once that camera's picture is
    turned upright: atan(tan(pitch) cos(phi)). The rest of the pitch leans the finger sideways
    in that picture (:func:`pitch_from_axes`), which the registration turns away."""
    return float(np.arctan(np.tan(pitch) * np.cos(phi)))


def pitch_from_axes(yaws_deg: Sequence[float], angles_deg: Sequence[float],
                    min_side_deg: float = 15.0, max_disagreement_deg: float = 12.0) -> float:
    """The finger's pitch (deg, the synthetic pose's sign) from how its axis leans in the side
    views. A camera ``phi`` round the rig's axis sees a finger pitched by p lean by
    atan(sin(phi) tan(p)) against the front camera's picture, to the left in one side view and
    to the right in the other; each side gives p from its yaw difference to the front
    (``yaws_deg``: every view's axis direction in its photo, deg CCW, the front first) and the
    sides are averaged, which cancels the front's own axis error when they lie on both sides.
    Views within ``min_side_deg`` of the front are not used; 0 when no side view is left, and
    when two sides disagree by more than ``max_disagreement_deg``. On the 12 fingers of
    ``data-cache/fusion12-rig`` (docs/fusion.md) they disagree by up to 7.6 deg, mostly by
    the front's own axis error, which the mean cancels; the mean is within 2 deg of the truth.
    A side view whose silhouette took in a bright patch of background leant 19 deg (21 deg of
    disagreement): that is not a pitch."""
    front = float(yaws_deg[0])
    out = []
    for yaw, ang in zip(yaws_deg[1:], angles_deg[1:]):
        if abs(ang) < min_side_deg:
            continue
        lean = (float(yaw) - front + 45.0) % 90.0 - 45.0      # photos may be turned by 90 deg
        out.append(-np.degrees(np.arctan(np.tan(np.radians(lean)) / np.sin(np.radians(ang)))))
    if not out or max(out) - min(out) > max_disagreement_deg:
        return 0.0
    return float(np.mean(out))


def orthographic_silhouettes(half: np.ndarray, centre: np.ndarray, regs, geos, a, b, c_x, c_z
                             ) -> tuple[np.ndarray, np.ndarray]:
    """The silhouettes' half-widths and centres (V, H) mm as orthographic cameras would have
    measured them, given the current per-row ellipses (a, b, c_x, c_z, front frame, mm).

    A view at phi sees the ellipse's limbs where its viewing direction is tangent to it. Unless
    the cross-section is round and seen head-on, the two limbs lie at different depths z
    (+-1.5 mm for a 6.8 x 5.3 mm section seen at 45 deg), and a camera D mm away magnifies
    each by D / (D + z) about its principal point. The nearer limb moves out more than the far
    one moves in, so the silhouette's middle moves towards it by about h z / D (~0.1 mm at
    100 mm). Fitted as it is, that shift ends up in c_z, and the projection then counts the
    perspective a second time: the side views' textures land ~0.1 mm too far out. This removes
    the shift from the measurements (to first order in z / D; views without a distance are
    left as they are)."""
    half, centre = half.copy(), centre.copy()
    for k, (reg, g) in enumerate(zip(regs, geos)):
        cp = _principal_point(reg, g)
        if cp is None:
            continue
        phi = np.radians(g.angle_deg)
        ca, sa = np.cos(phi), np.sin(phi)
        theta = np.arctan2(-a * ca, b * sa)            # tangent parallel to the view direction
        limbs = []
        for th in (theta, theta + np.pi):
            X, Z = c_x + a * np.sin(th), c_z - b * np.cos(th)
            limbs.append((ca * X + sa * Z, -sa * X + ca * Z))
        (t0, z0), (t1, z1) = limbs
        q = (cp[0] - reg.axis_col) * reg.pixel_mm       # principal point, mm across from the axis
        d0 = (t0 - q) * (g.distance_mm / (g.distance_mm + z0) - 1.0)
        d1 = (t1 - q) * (g.distance_mm / (g.distance_mm + z1) - 1.0)
        right = t0 >= t1
        centre[k] -= 0.5 * (d0 + d1)
        half[k] -= 0.5 * np.where(right, d0 - d1, d1 - d0)
    return half, centre


def _project(X, Z, row, phi: float, reg, geo: ViewGeometry, pitch: float = 0.0):
    """Common-frame (col, row, depth z mm from the axis) of points of the cross-sections (X, Z
    front-frame mm of model row ``row``) in view ``phi``. ``pitch`` (rad; the synthetic
    pose's sign convention) tilts the cross-sections against the rig's axis: a point z mm
    behind the axis shows z sin(tilt) mm lower in the picture (:func:`view_tilt`)."""
    ca, sa = np.cos(phi), np.sin(phi)
    t = ca * X + sa * Z
    z = -sa * X + ca * Z
    col = reg.axis_col + t / reg.pixel_mm
    row = row + z * np.sin(view_tilt(pitch, phi)) / reg.pixel_mm
    cp = _principal_point(reg, geo)
    if cp is not None:
        m = geo.distance_mm / (geo.distance_mm + z)
        col = cp[0] + (col - cp[0]) * m
        row = cp[1] + (row - cp[1]) * m
    return col, row, z


def _view_surface_uv(finger, reg, geo: ViewGeometry, pitch: float = 0.0, iterations: int = 3):
    """For every common-frame pixel of the view's silhouette: the rolled (u, v) mm of the skin
    point it sees, NaN where its ray misses the model (perspective by fixed-point iteration)."""
    from .surface.rolled import ray_hit, row_params, u_of_theta

    h, w = reg.shape
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    phi = np.radians(geo.angle_deg)
    cp = _principal_point(reg, geo)
    m = np.ones_like(cols)
    z = np.zeros_like(cols)
    tilt = np.sin(view_tilt(pitch, phi)) / reg.pixel_mm
    for _ in range(iterations if (cp is not None or pitch) else 1):
        if cp is not None:
            c_true = cp[0] + (cols - cp[0]) / m
            r_true = cp[1] + (rows - cp[1]) / m
        else:
            c_true, r_true = cols, rows
        r_true = r_true - z * tilt
        a, b, cx, cz = row_params(finger, r_true)
        t = (c_true - reg.axis_col) * reg.pixel_mm
        X, Z = ray_hit(t, a, b, cx, cz, phi)
        z = np.nan_to_num(-np.sin(phi) * X + np.cos(phi) * Z)
        if cp is not None:
            m = geo.distance_mm / (geo.distance_mm + z)
    theta = np.arctan2((X - cx) / a, -(Z - cz) / b)
    u = u_of_theta(finger, r_true, theta)
    v = finger.v_of_row(r_true)
    ok = reg.mask & np.isfinite(u) & np.isfinite(v)
    return np.where(ok, u, np.nan), np.where(ok, v, np.nan)


def _block_shifts(ref: np.ndarray, mov: np.ndarray, region: np.ndarray, block_px: int = 64
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phase correlation of ``mov`` against ``ref`` in half-overlapping square blocks that lie
    at least 80% inside ``region``: (block centres (N, 2) x, y px; shifts (N, 2) px with
    mov(p + shift) ~ ref(p); responses (N,))."""
    h, w = ref.shape
    cover = cv2.blur(region.astype(np.float32), (block_px, block_px))
    half = block_px // 2
    cy, cx = np.mgrid[half:h - half + 1:half, half:w - half + 1:half]
    keep = cover[cy, cx] >= 0.8
    window = cv2.createHanningWindow((block_px, block_px), cv2.CV_32F)
    centres, shifts, responses = [], [], []
    for y, x in zip(cy[keep], cx[keep]):   # a few dozen blocks
        a = np.ascontiguousarray(ref[y - half:y + half, x - half:x + half], np.float32)
        b = np.ascontiguousarray(mov[y - half:y + half, x - half:x + half], np.float32)
        (dx, dy), r = cv2.phaseCorrelate(a, b, window)
        centres.append((x, y))
        shifts.append((dx, dy))
        responses.append(r)
    return (np.array(centres, np.float64).reshape(-1, 2), np.array(shifts, np.float64).reshape(-1, 2),
            np.array(responses, np.float64))


def _coarse_field(ref: np.ndarray, mov: np.ndarray, region: np.ndarray, config: FusionConfig
                  ) -> np.ndarray | None:
    """An affine displacement field (2, Hp, Wp) print px with mov(p + f(p)) ~ ref(p), fitted to
    the block shifts of :func:`_block_shifts` whose peak response is at least
    ``config.coarse_min_response``: refitted three times on the blocks within 3 px of the fit.
    None unless at least 3 blocks, and half of the reliable ones, agree with it (a constant
    shift below 6 agreeing blocks)."""
    centres, shifts, resp = _block_shifts(ref, mov, region)
    lim = config.coarse_max_shift_mm / PRINT_PIXEL_MM
    reliable = (resp >= config.coarse_min_response) & (np.hypot(shifts[:, 0], shifts[:, 1]) <= lim)
    if reliable.sum() < 3:
        return None
    h, w = ref.shape
    scale = float(max(h, w))
    design = np.column_stack([np.ones(len(centres)), centres / scale])
    use = reliable
    for _ in range(3):
        cols = design if use.sum() >= 6 else design[:, :1]
        coef, *_ = np.linalg.lstsq(cols[use], shifts[use], rcond=None)
        agree = reliable & (np.hypot(*(shifts - cols @ coef).T) <= 3.0)
        if agree.sum() < 3:
            return None
        use = agree
    if use.sum() < 0.5 * reliable.sum():
        return None
    gy, gx = np.mgrid[0:h, 0:w].astype(np.float32)
    terms = [np.ones_like(gx), gx / scale, gy / scale][:len(coef)]
    return np.stack([sum(c * t for c, t in zip(coef[:, d], terms)) for d in (0, 1)]).astype(np.float32)


def _flow_onto(ref: np.ndarray, mov: np.ndarray, overlap: np.ndarray, config: FusionConfig
               ) -> np.ndarray | None:
    """Smooth displacement field (2, Hp, Wp) print px with mov(p + f(p)) ~ ref(p): DIS optical
    flow of the two textures where both views weigh in, spread over the print by normalised
    Gaussian convolution (sigma 1.5 mm) and fading to 0 away from the overlap."""
    if overlap.max() <= 0:
        return None
    conf = np.clip(overlap / overlap.max(), 0, 1).astype(np.float32)
    conf[conf < 0.05] = 0
    if np.count_nonzero(conf) < 2000:
        return None
    to8 = lambda t: np.clip(128 + 40 * t, 0, 255).astype(np.uint8)
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    flow = dis.calc(to8(ref * (conf > 0)), to8(mov * (conf > 0)), None)
    sig = 1.5 / PRINT_PIXEL_MM
    den = cv2.GaussianBlur(conf, (0, 0), sig)
    out = []
    for c in (0, 1):
        num = cv2.GaussianBlur(flow[..., c] * conf, (0, 0), sig)
        out.append(num / np.maximum(den, 0.05 * float(den.max())))
    out = np.stack(out)
    lim = config.max_shift_mm / PRINT_PIXEL_MM
    mag = np.hypot(out[0], out[1])
    return (out * np.minimum(1.0, lim / np.maximum(mag, 1e-6))[None]).astype(np.float32)


def _sample_at(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a print-frame map at (x, y) print px (same-shape arrays; 0 outside)."""
    return cv2.remap(img, np.nan_to_num(x, nan=-10).astype(np.float32),
                     np.nan_to_num(y, nan=-10).astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)


# --------------------------------------------------------------------------------------------
# the entry point
# --------------------------------------------------------------------------------------------
def reconstruct_views(images, rig="ds1", geometry: Sequence[ViewGeometry] | None = None,
                      config: FusionConfig = FusionConfig(), pitch_deg: float | str | None = None
                      ) -> MultiViewReconstruction:
    """Fuse the views of one capture into one 3D finger and one rolled print (module docstring).

    images: one photo (path, bytes-free array) per rig view in the rig's order, or a mapping
        {view name: photo}. rig: a :class:`finger3d.rig.Rig` or a bundled rig's name (ds1).
    geometry: the views' :class:`ViewGeometry` instead of the rig's (e.g. a synthetic camera's).
    pitch_deg: the finger's pitch against the rig's axis (deg, the sign of ``finger3d.synth``'s
        pose: - = tip away from the cameras), "axes" or "texture" (estimated, see
        ``FusionConfig.pitch_deg``); None: ``config.pitch_deg``. It tilts the cross-sections
        against the image rows.
    Raises ConfigError / InputNotFoundError / ImageDecodeError naming a missing or unreadable
    view; NoFingerError when the front view, or every side view, fails the finger check.
    """
    from .quality import assess_ridges
    from .surface.multiview import align_axes, fit_ellipses, register_view, row_profiles
    from .surface.rolled import rolled_finger

    if pitch_deg is None:
        pitch_deg = config.pitch_deg
    if isinstance(pitch_deg, str) and pitch_deg not in ("axes", "texture"):
        raise ConfigError(f"pitch_deg must be a number, 'axes' or 'texture', not {pitch_deg!r}")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if geometry is None:
        from .rig import load_rig

        rig_obj = load_rig(rig)
        names = list(rig_obj.view_names)
        photos, sources = _load_views(images, names)
        geometry = views_from_rig(rig_obj, [p.shape[:2] for p in photos])
        if config.side_angle_deg is not None:
            geometry = tuple(ViewGeometry(g.name, float(np.sign(g.angle_deg)) * config.side_angle_deg,
                                          g.input_ppi, g.tip_direction, g.distance_mm)
                             for g in geometry)
    else:
        geometry = tuple(geometry)
        names = [g.name for g in geometry]
        photos, sources = _load_views(images, names)
    geometry = tuple(geometry)
    timings["load"] = time.perf_counter() - t0

    # 1-2: register and check every view
    t = time.perf_counter()
    regs, geos, skipped, qualities = [], [], {}, {}
    for img, g, src in zip(photos, geometry, sources):
        where = f"{src}: " if src else ""
        try:
            reg = register_view(img, g.input_ppi, g.tip_direction, PIXEL_MM, name=g.name)
        except NoFingerError as exc:
            skipped[g.name] = f"{where}no finger found ({exc})"
            continue
        enhanced = _enhance(reg.image, reg.mask)
        if config.check_fingers:
            q = assess_ridges(enhanced, reg.mask, 0.5 / PIXEL_MM)
            qualities[g.name] = q.to_dict()
            if not q.finger:
                skipped[g.name] = f"{where}failed the finger check ({q.reason})"
                continue
        reg.image = enhanced
        regs.append(reg)
        geos.append(g)
    for name, why in skipped.items():
        warnings.warn(f"view {name!r} left out: {why}", ViewSkippedWarning, stacklevel=2)
    front = [k for k, g in enumerate(geos) if abs(g.angle_deg) < 1e-6]
    if not front:
        raise NoFingerError("the front view (angle 0) is needed for the cross-sections"
                            + (f"; left out: {skipped}" if skipped else ""))
    order = front[:1] + [k for k in range(len(geos)) if k != front[0]]
    regs, geos = [regs[k] for k in order], [geos[k] for k in order]
    if len(regs) < 2:
        raise NoFingerError(f"a side view is needed besides the front; left out: {skipped}")
    regs = align_axes(regs)
    for r, g in zip(regs, geos):   # align_axes resamples the raw grey: enhance again
        r.image = _enhance(r.image, r.mask)
    timings["register"] = time.perf_counter() - t

    # 3: per-row ellipses
    t = time.perf_counter()
    prof = row_profiles(regs)
    angles = [g.angle_deg for g in geos]
    a, b, c_x, c_z = fit_ellipses(prof.half, prof.centre, angles)
    for _ in range(config.perspective_silhouette_passes):
        half, centre = orthographic_silhouettes(prof.half, prof.centre, regs, geos, a, b, c_x, c_z)
        a, b, c_x, c_z = fit_ellipses(half, centre, angles)
    a, b, c_x, c_z = (np.where(prof.valid, p, np.nan) for p in (a, b, c_x, c_z))
    pitch = 0.0 if isinstance(pitch_deg, str) else np.radians(float(pitch_deg))
    finger = rolled_finger(a, b, c_x, c_z, PIXEL_MM)
    timings["shape"] = time.perf_counter() - t

    # 4: the print grid and its surface points
    t = time.perf_counter()
    lay = _layout(finger, config)
    timings["layout"] = time.perf_counter() - t

    # 5: each view's texture, weight and maps
    t = time.perf_counter()
    prepared = [(_normalised(reg.image, reg.mask, config, reg.pixel_mm),
                 cv2.distanceTransform(reg.mask.astype(np.uint8), cv2.DIST_L2, 5)) for reg in regs]
    if pitch_deg == "axes":
        pitch_deg_used = pitch_from_axes([r.yaw_deg for r in regs], [g.angle_deg for g in geos])
        pitch = np.radians(pitch_deg_used)
    elif pitch_deg == "texture":
        pitch_deg_used = _estimate_pitch(lay.grid, regs, geos, prepared, config)
        pitch = np.radians(pitch_deg_used)
    else:
        pitch_deg_used = float(pitch_deg)
    if abs(pitch_deg_used) > 0.5:   # the axis is longer than its picture by 1 / cos(pitch)
        finger = rolled_finger(a, b, c_x, c_z, PIXEL_MM, axial_scale=1.0 / np.cos(pitch))
        lay = _layout(finger, config)
    X, Z, ROW, nx, nz, theta = layout = lay.grid
    hp, wp = theta.shape
    cu, mp = lay.cu, lay.margin
    surface = np.stack([X, ROW * PIXEL_MM, Z]).astype(np.float32)
    timings["pitch"] = time.perf_counter() - t
    t = time.perf_counter()
    textures, weights, maps, sharp_all = [], [], [], []
    for reg, g, prep in zip(regs, geos, prepared):
        tex, w, sharp, col, row = _sample_view(layout, reg, g, pitch, prep, config)
        textures.append(tex)
        weights.append(w)
        sharp_all.append(np.where(w > 0, sharp, np.nan))
        maps.append((col, row))
    if config.sharpness_power > 0:
        ref = np.nanmedian(np.concatenate([s[np.isfinite(s)] for s in sharp_all]))
        for k, s in enumerate(sharp_all):
            f = np.nan_to_num(s / max(ref, 1e-6), nan=0.0)
            f = cv2.GaussianBlur(f.astype(np.float32), (0, 0), 1.0 / PRINT_PIXEL_MM)
            weights[k] = weights[k] * np.clip(f, 0.2, 5.0) ** config.sharpness_power
    W = np.stack(weights)
    flows: list[np.ndarray | None] = [None] * len(regs)
    if config.align_views and len(regs) > 1:
        # fine, non-rigid alignment of each side view onto the front where both weigh in
        gy, gx = np.mgrid[0:hp, 0:wp].astype(np.float32)
        for k in range(1, len(regs)):
            coarse = None
            if config.coarse_align:
                both = np.minimum(W[0], W[k]) ** (1.0 / max(config.weight_power, 1.0)) > 0.5
                coarse = _coarse_field(textures[0], textures[k], both, config)
            mov = textures[k] if coarse is None else cv2.remap(
                np.ascontiguousarray(textures[k], np.float32), gx + coarse[0], gy + coarse[1],
                cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
            flow = _flow_onto(textures[0], mov, np.minimum(W[0], W[k]), config)
            if flow is None and coarse is None:
                continue
            # the fine flow was measured on the coarsely moved texture; the coarse field is affine
            # and under 1.5 mm, so the sum stands for their composition
            flow = coarse if flow is None else (flow if coarse is None else flow + coarse)
            flows[k] = flow
            fx, fy = gx + flow[0], gy + flow[1]
            rm = lambda im, b=0.0: cv2.remap(np.ascontiguousarray(im, np.float32), fx, fy,
                                             cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                             borderValue=b)
            textures[k], W[k] = rm(textures[k]), rm(W[k])
            col, row = maps[k]
            maps[k] = tuple(np.where(m > -1e5, m, np.nan) for m in
                            (rm(np.nan_to_num(col, nan=-1e6), -1e6), rm(np.nan_to_num(row, nan=-1e6), -1e6)))
    total = W.sum(0)
    mask = total > 1e-4
    mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0
    share = np.where(mask[None], W / np.maximum(total, 1e-12)[None], 0.0).astype(np.float32)
    fused = (share * np.stack(textures)).sum(0)
    # restore unit contrast where two views average (blending lowers the ridge amplitude)
    norm = np.sqrt((share ** 2).sum(0))
    fused = np.where(mask, fused / np.maximum(norm, 1e-3), 0.0)
    src = np.where(mask, np.argmax(W, 0), -1).astype(np.int8)
    image = _to_grey(fused, mask)
    timings["blend"] = time.perf_counter() - t

    # per-view maps in the input photo frame
    t = time.perf_counter()
    views = []
    n_mask = max(int(mask.sum()), 1)
    for k, (reg, g) in enumerate(zip(regs, geos)):
        col, row = maps[k]
        c2i = cv2.invertAffineTransform(reg.to_common)
        use = share[k] > 0
        map_x = np.where(use, c2i[0, 0] * col + c2i[0, 1] * row + c2i[0, 2], -1).astype(np.float32)
        map_y = np.where(use, c2i[1, 0] * col + c2i[1, 1] * row + c2i[1, 2], -1).astype(np.float32)
        uu, vv = _view_surface_uv(finger, reg, g, pitch)
        u_px = (uu / PRINT_PIXEL_MM + cu).astype(np.float32)
        v_px = (vv / PRINT_PIXEL_MM + mp).astype(np.float32)
        shift = (0.0, 0.0)
        if flows[k] is not None:   # the view's texture was moved by -flow: so are its pixels
            du = _sample_at(flows[k][0], u_px, v_px)
            dv = _sample_at(flows[k][1], u_px, v_px)
            u_px, v_px = u_px - du, v_px - dv
            shift = (float(np.nanmedian(flows[k][0][share[k] > 0.5])) if (share[k] > 0.5).any() else 0.0,
                     float(np.nanmedian(flows[k][1][share[k] > 0.5])) if (share[k] > 0.5).any() else 0.0)
        h_in, w_in = reg.input_shape
        warp = lambda m: cv2.warpAffine(m, reg.to_common, (w_in, h_in),
                                        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                        borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
        views.append(ViewMaps(g.name, names.index(g.name), g.angle_deg, share[k], map_x, map_y,
                              warp(u_px), warp(v_px), float((src == k).sum()) / n_mask,
                              shift, qualities.get(g.name), textures[k]))
    timings["maps"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    fp = FusedPrint(image, mask, src, tuple(g.name for g in geos))
    return MultiViewReconstruction(fp, views, skipped, finger, regs, tuple(geos), surface,
                                   timings, tuple(sources), pitch_deg_used)


@dataclass
class _Layout:
    """The print grid: (X, Z, ROW, n_X, n_Z, theta) per print pixel, u = 0 column, margin."""

    grid: tuple
    cu: float
    margin: int


def _layout(finger, config: FusionConfig) -> _Layout:
    """Every print pixel's skin point: the rows by v, the columns by u (arc lengths, mm)."""
    from .surface.rolled import normal_xz, row_params, theta_of_u

    r0, r1 = finger.row_range
    v_max = float(finger.v[r1])
    th_cov = np.radians(config.theta_max_deg)
    u_lim = float(np.nanmax(_u_at(finger, th_cov)))
    mp = config.print_margin_px
    wp = int(np.ceil(2 * u_lim / PRINT_PIXEL_MM)) + 2 * mp + 1
    hp = int(np.ceil(v_max / PRINT_PIXEL_MM)) + 2 * mp + 1
    cu = (wp - 1) / 2.0
    v_rows = (np.arange(hp) - mp) * PRINT_PIXEL_MM
    u_cols = (np.arange(wp) - cu) * PRINT_PIXEL_MM
    prow = finger.row_of_v(v_rows)                                  # (Hp,) common rows
    pa, pb, pcx, pcz = row_params(finger, prow)
    ok_rows = np.isfinite(pa)
    theta = np.full((hp, wp), np.nan)
    theta[ok_rows] = theta_of_u(pa[ok_rows], pb[ok_rows],
                                np.broadcast_to(u_cols, (int(ok_rows.sum()), wp)), finger.theta)
    theta = np.where(np.abs(theta) <= th_cov, theta, np.nan)
    A, B, CX, CZ = (p[:, None] for p in (pa, pb, pcx, pcz))
    X = CX + A * np.sin(theta)
    Z = CZ - B * np.cos(theta)
    ROW = np.broadcast_to(prow[:, None], theta.shape)
    nx, nz = normal_xz(A, B, theta)
    return _Layout((X, Z, ROW, nx, nz, theta), cu, mp)


def _sample_view(layout, reg, g: ViewGeometry, pitch: float, prepared, config: FusionConfig):
    """One view seen from the print grid: (texture, geometric weight, ridge contrast, col, row)
    (print-frame float32 arrays; col/row: the view's common-frame px, NaN off the model)."""
    X, Z, ROW, nx, nz, theta = layout
    (tex_c, sd_c), inner = prepared
    phi = np.radians(g.angle_deg)
    col, row, _ = _project(X, Z, ROW, phi, reg, g, pitch)
    cosv = nx * np.sin(phi) - nz * np.cos(phi)
    mx = np.nan_to_num(col, nan=-10).astype(np.float32)
    my = np.nan_to_num(row, nan=-10).astype(np.float32)

    def rm(im):
        return cv2.remap(im, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    feather = np.clip(rm(inner) / (config.feather_mm / reg.pixel_mm), 0.0, 1.0)
    vis = np.isfinite(theta) & np.isfinite(col) & (cosv > config.min_cos)
    w = np.where(vis, np.clip((cosv - config.min_cos) / (1 - config.min_cos), 0, 1)
                 ** config.weight_power * feather ** 2, 0.0).astype(np.float32)
    return rm(tex_c), w, rm(sd_c), col, row


def _agreement(textures: list[np.ndarray], weights: list[np.ndarray]) -> float:
    """Mean overlap-weighted correlation of each side view's print texture with the front's."""
    scores = []
    for k in range(1, len(textures)):
        ov = np.minimum(weights[0], weights[k])
        if ov.sum() < 100:
            continue
        a, b = textures[0], textures[k]
        num = (ov * a * b).sum()
        den = np.sqrt((ov * a * a).sum() * (ov * b * b).sum()) + 1e-9
        scores.append(num / den)
    return float(np.mean(scores)) if scores else 0.0


def _estimate_pitch(layout, regs, geos, prepared, config: FusionConfig,
                    grid_deg: Sequence[float] = (-16, -8, 0, 8, 16)) -> float:
    """The pitch (deg) under which the side views' textures agree best with the front's where
    both see the skin: a coarse grid, then a parabola through the best three (step halved twice)."""
    step = grid_deg[1] - grid_deg[0]
    cache: dict[float, float] = {}

    def score(p: float) -> float:
        if p not in cache:
            out = [_sample_view(layout, r, g, np.radians(p), pr, config)
                   for r, g, pr in zip(regs, geos, prepared)]
            cache[p] = _agreement([o[0] for o in out], [o[1] for o in out])
        return cache[p]

    best = max(grid_deg, key=score)
    for _ in range(2):
        step /= 2.0
        best = max((best - step, best, best + step), key=score)
    s0, s1, s2 = score(best - step), score(best), score(best + step)
    den = s0 - 2 * s1 + s2
    off = 0.5 * (s0 - s2) / den if den < 0 else 0.0
    return float(best + np.clip(off, -1, 1) * step)


def _u_at(finger, theta_rad: float) -> np.ndarray:
    """|u| (mm) at +-theta_rad for every modelled row."""
    from .surface.rolled import ellipse_arc_table

    r = finger.rows
    tab = ellipse_arc_table(finger.a[r], finger.b[r], np.array([-theta_rad, 0.0, theta_rad]))
    return np.abs(tab[:, [0, 2]]).max(1)
