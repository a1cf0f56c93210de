"""Off-screen renders of the reconstructed finger with pyvista (optional: ``pip install .[render]``).

- :func:`to_pyvista`: the surface as a ``pyvista.PolyData`` in mm (``Reconstruction.to_pyvista``),
  with point data ``depth_mm`` and ``photo`` (grey 0-1), for notebooks;
- :func:`render_mesh`: PNG bytes of one view of a mesh coloured by a point scalar (depth, an
  error map) or by the photo;
- :func:`render_views`: the standard views (front, side, oblique) coloured by depth and, when an
  error map is given, by error (``finger3d run --render``);
- :func:`render_sources`: several reconstructions of one finger (a rig's views) in one figure,
  each coloured by the view it came from.

Rendering runs off-screen (EGL; no X server needed), about 1-2 s a frame on a CPU. Frames: the
mesh is in mm, x right, y down (image rows), z away from the camera, as ``rec.mesh()``.
"""
from __future__ import annotations

import io
import os
from typing import Any, Mapping

import numpy as np

#: camera directions (from the finger to the camera, in mesh coordinates) and up vectors
VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "front": ((0.0, 0.0, -1.0), (0.0, -1.0, 0.0)),
    "side": ((1.0, 0.0, -0.15), (0.0, -1.0, 0.0)),
    "oblique": ((0.6, -0.35, -0.7), (0.0, -1.0, 0.0)),
}
SOURCE_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")


def _pyvista():
    """pyvista, imported for off-screen use (EGL), or a clear error naming the extra."""
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    try:
        import pyvista as pv
    except ImportError as exc:  # pragma: no cover - depends on the install
        from .errors import ConfigError

        raise ConfigError("rendering needs pyvista: pip install 'finger3d[render]'") from exc
    pv.OFF_SCREEN = True
    return pv


def to_pyvista(rec: Any, scalars: Mapping[str, np.ndarray] | None = None):
    """The surface of ``rec`` (a :class:`~finger3d.pipeline.Reconstruction`) as a
    ``pyvista.PolyData`` in mm, from ``rec.mesh()``.

    Point data: ``depth_mm`` (the vertices' z), ``photo`` (grey 0-1 from the mesh's vertex
    colours) and every map of ``scalars`` (preprocessed frame, sampled at the vertices).
    """
    pv = _pyvista()
    mesh = rec.mesh()
    verts = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.faces, np.int64)
    poly = pv.PolyData(verts, np.hstack([np.full((len(faces), 1), 3), faces]).ravel())
    poly.point_data["depth_mm"] = verts[:, 2].astype(np.float32)
    colours = getattr(mesh.visual, "vertex_colors", None)
    if colours is not None and len(colours) == len(verts):
        poly.point_data["photo"] = (np.asarray(colours)[:, :3].mean(1) / 255.0).astype(np.float32)
    for name, values in (scalars or {}).items():
        poly.point_data[name] = sample_at_vertices(values, verts, rec.pixel_mm)
    return poly


def sample_at_vertices(values: np.ndarray, vertices: np.ndarray, pixel_mm: float) -> np.ndarray:
    """A preprocessed-frame map at the vertices (x, y in mm = pixel * ``pixel_mm``), nearest
    pixel; NaN outside the map."""
    v = np.asarray(values, np.float32)
    col = np.rint(vertices[:, 0] / pixel_mm).astype(int)
    row = np.rint(vertices[:, 1] / pixel_mm).astype(int)
    inside = (row >= 0) & (row < v.shape[0]) & (col >= 0) & (col < v.shape[1])
    out = np.full(len(vertices), np.nan, np.float32)
    out[inside] = v[row[inside], col[inside]]
    return out


def _camera(plotter, poly, view: str) -> None:
    direction, up = VIEWS[view]
    centre = np.asarray(poly.center)
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    plotter.camera.focal_point = centre
    plotter.camera.position = centre + d * 4.0 * float(poly.length)
    plotter.camera.up = up
    plotter.reset_camera(bounds=poly.bounds)
    plotter.camera.zoom(1.05)


def _png(plotter) -> bytes:
    from PIL import Image

    img = plotter.screenshot(return_img=True)
    plotter.close()
    buf = io.BytesIO()
    Image.fromarray(np.asarray(img, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def render_mesh(poly, scalars: str | None = "depth_mm", view: str = "front",
                size: tuple[int, int] = (800, 800), cmap: str = "magma",
                title: str | None = None, unit: str = "mm") -> bytes:
    """PNG bytes of ``poly`` (from :func:`to_pyvista`) seen from ``view`` (:data:`VIEWS`),
    coloured by the point data ``scalars`` with a colour bar (``"photo"``: grey, no bar)."""
    if view not in VIEWS:
        from .errors import ConfigError

        raise ConfigError(f"unknown view {view!r}; choose from {', '.join(VIEWS)}")
    pv = _pyvista()
    plotter = pv.Plotter(off_screen=True, window_size=list(size))
    plotter.set_background("white")
    if scalars == "photo":
        plotter.add_mesh(poly, scalars="photo", cmap="gray", show_scalar_bar=False, smooth_shading=True)
    else:
        plotter.add_mesh(poly, scalars=scalars, cmap=cmap, nan_color="lightgrey", smooth_shading=True,
                         scalar_bar_args={"title": f"{title or scalars} ({unit})", "color": "black",
                                          "vertical": False, "position_x": 0.2, "position_y": 0.03,
                                          "width": 0.6, "height": 0.07})
    if title:
        plotter.add_text(f"{title}, {view}", font_size=10, color="black")
    _camera(plotter, poly, view)
    return _png(plotter)


def render_views(rec: Any, error: np.ndarray | None = None, views: tuple[str, ...] = ("front", "oblique"),
                 size: tuple[int, int] = (800, 800)) -> dict[str, bytes]:
    """``{file name: PNG}``: the mesh of ``rec`` coloured by depth (``render_depth_<view>.png``)
    and, with ``error`` (a preprocessed-frame map, e.g. the depth error in mm), by error
    (``render_error_<view>.png``)."""
    poly = to_pyvista(rec, {"error_mm": error} if error is not None else None)
    out = {f"render_depth_{v}.png": render_mesh(poly, "depth_mm", v, size, "magma", "depth")
           for v in views}
    if error is not None:
        out.update({f"render_error_{v}.png": render_mesh(poly, "error_mm", v, size, "coolwarm", "error")
                    for v in views})
    return out


def render_sources(recs: Mapping[str, Any], view: str = "front", gap_mm: float = 4.0,
                   size: tuple[int, int] = (1200, 700)) -> bytes:
    """PNG bytes of several reconstructions of one finger (``{view name: rec}``, e.g. a rig's
    cameras) side by side, each coloured by the view it came from, with a legend."""
    pv = _pyvista()
    plotter = pv.Plotter(off_screen=True, window_size=list(size))
    plotter.set_background("white")
    x = 0.0
    legend = []
    combined = None
    for i, (name, rec) in enumerate(recs.items()):
        poly = to_pyvista(rec)
        poly.translate((x - poly.bounds[0], 0.0, 0.0), inplace=True)
        x = poly.bounds[1] + gap_mm
        colour = SOURCE_COLOURS[i % len(SOURCE_COLOURS)]
        plotter.add_mesh(poly, color=colour, smooth_shading=True)
        legend.append([name, colour])
        combined = poly if combined is None else combined.merge(poly)
    if combined is None:
        from .errors import ConfigError

        raise ConfigError("render_sources needs at least one reconstruction")
    plotter.add_legend(legend, bcolor="white", size=(0.2, 0.2))
    _camera(plotter, combined, view)
    return _png(plotter)
