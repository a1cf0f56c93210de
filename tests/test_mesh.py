"""Depth map to trimesh."""
import numpy as np

from finger3d.surface.mesh import depth_to_mesh
from finger3d.units import PIXEL_MM
from surface_helpers import ellipsoid


def test_mesh_geometry_and_colours():
    s = ellipsoid(120, 100, a=2.0, b=2.5, c=1.5, centre=(50.0, 60.0))
    tex = np.linspace(0, 1, 120 * 100).reshape(120, 100)
    m = depth_to_mesh(s.depth, s.mask, texture=tex)
    assert len(m.vertices) == int(s.mask.sum())
    ys, xs = np.nonzero(s.mask)
    np.testing.assert_allclose(m.vertices[:, 0], xs * PIXEL_MM)
    np.testing.assert_allclose(m.vertices[:, 2], s.depth[ys, xs], rtol=1e-6)
    # full interior quads give two triangles each, normals face the camera (-z)
    assert len(m.faces) >= 2 * ((s.mask[:-1, :-1] & s.mask[1:, 1:] & s.mask[:-1, 1:] & s.mask[1:, :-1]).sum())
    assert (m.face_normals[:, 2] < 0).all()
    assert m.visual.vertex_colors.shape == (len(m.vertices), 4)
    assert m.visual.vertex_colors[0, 0] == int(round(tex[ys[0], xs[0]] * 255))
    # area of the projected mesh ~ mask area in mm^2
    proj = m.copy()
    proj.vertices[:, 2] = 0
    assert abs(proj.area - s.mask.sum() * PIXEL_MM ** 2) / (s.mask.sum() * PIXEL_MM ** 2) < 0.05


def test_mesh_without_texture():
    d = np.zeros((10, 10))
    m = depth_to_mesh(d, np.ones((10, 10), bool))
    assert len(m.faces) == 2 * 81


def _load(data: bytes, file_type: str):
    import io

    import trimesh

    loaded = trimesh.load(io.BytesIO(data), file_type=file_type, process=False)
    return list(loaded.geometry.values())[0] if hasattr(loaded, "geometry") else loaded


def test_ply_and_glb_writers_read_back_as_the_trimesh_mesh():
    """The vectorised writers (used by the export) give trimesh's mesh back exactly: vertices
    (float32 in the file), faces in order, RGBA colours; GLB and PLY also without colours."""
    from finger3d.surface.mesh import glb_bytes, mesh_arrays, ply_bytes

    s = ellipsoid(60, 50, a=1.0, b=1.2, c=0.8, centre=(25.0, 30.0))
    tex = np.linspace(0, 1, 60 * 50).reshape(60, 50)
    ref = depth_to_mesh(s.depth, s.mask, texture=tex)
    v, f, c = mesh_arrays(s.depth, s.mask, texture=tex)
    for data, kind in ((ply_bytes(v, f, c), "ply"), (glb_bytes(v, f, c), "glb")):
        got = _load(data, kind)
        np.testing.assert_allclose(got.vertices, ref.vertices, atol=1e-6)
        np.testing.assert_array_equal(got.faces, ref.faces)
        np.testing.assert_array_equal(got.visual.vertex_colors, ref.visual.vertex_colors)
    assert glb_bytes(v, f, c)[:4] == b"glTF" and len(glb_bytes(v, f, c)) % 4 == 0
    for data, kind in ((ply_bytes(v, f), "ply"), (glb_bytes(v, f), "glb")):
        got = _load(data, kind)
        np.testing.assert_array_equal(got.faces, ref.faces)
        assert len(got.vertices) == len(ref.vertices)
