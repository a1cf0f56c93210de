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
