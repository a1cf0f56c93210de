"""The 3D view of one client: the reconstructed mesh (mm), optional true surface, axes, scale bar.

Scene units are millimetres. The camera looks along +z (depth increases away from it) with
image rows pointing down, as in the photo.
"""
from __future__ import annotations

import numpy as np
import viser

from . import adapter, imaging
from .results import Result

COLOUR_MODES = ("photo", "depth", "depth error")
SCALE_BAR_MM = 10.0
#: no shadow pass: in a software-rendered browser (no GPU) shadows cost most of each frame
NO_SHADOWS = {"cast_shadow": False, "receive_shadow": False}
#: viser's default lights and image-based lighting (an HDR environment map, shadow maps) are
#: replaced by an ambient light and a light from the camera's side: in a software-rendered
#: browser they cost ~1 s for every frame after a mesh changes, which held back every panel
#: update behind it (a 10k-vertex mesh replaced: 1.3 -> 0.5 s to the next page update, see
#: docs/app.md)
AMBIENT_INTENSITY = 1.6
CAMERA_LIGHT = {"intensity": 2.4, "position": (0.3, -0.4, -1.0)}   # towards the finger (+z)


def _texture(result: Result, mode: str) -> np.ndarray:
    """The photo (grey, preprocessed frame) or a colour-mapped depth / depth error as RGB."""
    rec = result.rec
    if mode == "depth":
        return imaging.colorize(rec.depth, "magma")[0]
    if mode == "depth error" and "depth error" in result.errors:
        return imaging.colorize(result.errors["depth error"].values, "coolwarm", symmetric=True)[0]
    return np.asarray(getattr(rec, "grey", rec.preprocessed))


def _display_mesh(result: Result, mode: str):
    """A light mesh of the reconstruction for the browser (``rec.mesh()`` is the full one)."""
    mesh = adapter.display_mesh(result.rec.depth, result.rec.mask, _texture(result, mode))
    return mesh if mesh is not None else result.rec.mesh()


def double_sided(mesh):
    """A copy of ``mesh`` with every face also present with reversed winding.

    viser draws GLB meshes front faces only; a finger seen from behind would vanish.
    """
    import trimesh

    faces = np.asarray(mesh.faces)
    both = np.concatenate([faces, faces[:, ::-1]])
    out = trimesh.Trimesh(np.asarray(mesh.vertices), both, process=False)
    colors = getattr(mesh.visual, "vertex_colors", None)
    if colors is not None and len(colors) == len(mesh.vertices):
        out.visual.vertex_colors = colors
    return out


class SceneView:
    """Owns the scene nodes of one client."""

    def __init__(self, client: viser.ClientHandle) -> None:
        self.client = client
        self.scene = client.scene
        self.scene.set_up_direction("-y")
        self.scene.configure_default_lights(False, cast_shadow=False)
        self.scene.configure_environment_map(None)
        self.scene.add_light_ambient("/light/ambient", intensity=AMBIENT_INTENSITY)
        self.scene.add_light_directional("/light/camera", **CAMERA_LIGHT)
        self._framed_for: int | None = None

    def show(self, result: Result, mode: str, show_truth: bool, fused_mesh=None) -> dict:
        """Replace the meshes; returns a few facts (vertex count, extent) for the status line.
        ``fused_mesh``: a three-view fused finger (trimesh, mm, coloured by source view) to show
        left of the reconstruction (None: removed)."""
        mesh = _display_mesh(result, mode)
        verts = np.asarray(mesh.vertices)
        # robust extent: a few rim vertices of a poor reconstruction can lie far off
        lo, hi = np.percentile(verts, 0.5, axis=0), np.percentile(verts, 99.5, axis=0)
        centre = (lo + hi) / 2
        self.scene.add_mesh_trimesh("/finger/mesh", double_sided(mesh), **NO_SHADOWS)
        width = float(hi[0] - lo[0])
        truth_shown = False
        if show_truth and result.truth_maps is not None and "depth" in result.truth_maps:
            tmesh = adapter.display_mesh(result.truth_maps["depth"], result.truth_maps.get("mask", result.rec.mask),
                                         texture=_texture(result, "photo"))
            if tmesh is not None:
                self.scene.add_mesh_trimesh("/finger/truth", double_sided(tmesh), **NO_SHADOWS,
                                            position=(width + 4.0, 0.0, 0.0))
                self.scene.add_label("/finger/truth_label", "true surface",
                                     position=(width * 1.5 + 4.0, lo[1] - 1.0, 0.0))
                truth_shown = True
        if not truth_shown:
            self._remove("/finger/truth")
            self._remove("/finger/truth_label")
        view_lo, view_hi = lo, hi
        if fused_mesh is not None:
            fv = np.asarray(fused_mesh.vertices)
            f_lo, f_hi = np.percentile(fv, 0.5, axis=0), np.percentile(fv, 99.5, axis=0)
            # left of this one, its centre at the same height, its front at the same depth
            shift = np.array([lo[0] - 4.0 - f_hi[0], centre[1] - (f_lo[1] + f_hi[1]) / 2,
                              lo[2] - f_lo[2]])
            self.scene.add_mesh_trimesh("/finger/fused", double_sided(fused_mesh), **NO_SHADOWS,
                                        position=tuple(float(x) for x in shift))
            self.scene.add_label("/finger/fused_label", "fused from all views (colour: view)",
                                 position=(float(shift[0] + (f_lo[0] + f_hi[0]) / 2),
                                           float(lo[1] - 1.0), 0.0))
            view_lo, view_hi = np.minimum(lo, f_lo + shift), np.maximum(hi, f_hi + shift)
        else:
            self._remove("/finger/fused")
            self._remove("/finger/fused_label")
        self._decorate(lo, hi)
        key = (id(result.source), getattr(result, "scale", None), fused_mesh is not None)
        if self._framed_for != key:  # new photo, scale or fused mesh: frame the camera once
            self._framed_for = key
            self.frame(view_lo, view_hi)
        return {"vertices": len(verts), "faces": len(mesh.faces), "extent_mm": (hi - lo).tolist(),
                "truth_shown": truth_shown, "fused_shown": fused_mesh is not None, "mesh": mesh}

    def frame(self, lo: np.ndarray, hi: np.ndarray, margin: float = 1.12) -> None:
        """Look at the box ``lo``-``hi`` (mm) from the camera side so that it fills the view:
        the distance fits its width and its height (plus the scale bar below it) to the
        camera's field of view and the pane's aspect ratio."""
        cam = self.client.camera
        try:
            fov, aspect = float(cam.fov), float(cam.aspect)
        except (AssertionError, AttributeError):  # the browser has not reported its camera yet
            fov, aspect = np.deg2rad(50.0), 0.5
        half_h = max(float(hi[1] - lo[1]) / 2 + 2.0, 1.0) * margin   # the bar sits 2 mm below
        half_w = max(float(hi[0] - lo[0]) / 2, 1.0) * margin
        tan_v = np.tan(fov / 2)
        dist = max(half_h / tan_v, half_w / (tan_v * max(aspect, 0.1)))
        centre = (lo + hi) / 2 + np.array([0.0, 1.0, 0.0])
        cam.up_direction = (0.0, -1.0, 0.0)
        cam.position = (float(centre[0]), float(centre[1]), float(lo[2] - dist))
        cam.look_at = (float(centre[0]), float(centre[1]), float(centre[2]))  # after position

    def _decorate(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Axes (x right, y down, z away; mm) by the top-left corner and a 10 mm scale bar under the finger."""
        corner = (float(lo[0]) - 2.0, float(lo[1]) - 2.0, 0.0)
        self.scene.add_frame("/axes", axes_length=3.0, axes_radius=0.12, origin_radius=0.25,
                             position=corner)
        self.scene.add_label("/axes/label", "x, y, z (mm)", position=(0.0, -1.0, 0.0))
        y = float(hi[1] + 2.0)
        x0 = float(lo[0])
        pts = np.array([[[x0, y, 0.0], [x0 + SCALE_BAR_MM, y, 0.0]],
                        [[x0, y - 0.6, 0.0], [x0, y + 0.6, 0.0]],
                        [[x0 + SCALE_BAR_MM, y - 0.6, 0.0], [x0 + SCALE_BAR_MM, y + 0.6, 0.0]]],
                       np.float32)
        self.scene.add_line_segments("/scalebar", pts, colors=(20, 20, 20), thickness=0.25)
        self.scene.add_label("/scalebar/label", f"{SCALE_BAR_MM:g} mm",
                             position=(x0 + SCALE_BAR_MM / 2, y + 1.0, 0.0))

    def _remove(self, name: str) -> None:
        try:
            self.scene.remove_by_name(name)
        except Exception:  # noqa: BLE001 - not there
            pass
