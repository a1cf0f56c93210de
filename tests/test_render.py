"""Off-screen pyvista renders of a reconstruction (finger3d.render, ``finger3d run --render``)."""
from __future__ import annotations

import io

import numpy as np
import pytest

pv = pytest.importorskip("pyvista", reason="the render extra (pyvista) is not installed")


@pytest.fixture(scope="module")
def rec():
    import finger3d
    from finger3d.config import ASSETS_DIR

    photo = sorted((ASSETS_DIR / "real" / "ds1" / "raw").glob("*_0.png"))[0]
    return finger3d.reconstruct(photo, rig="ds1")


def _image(png: bytes) -> np.ndarray:
    from PIL import Image

    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(io.BytesIO(png)) as im:
        return np.asarray(im.convert("RGB"))


def test_to_pyvista_is_the_mesh_in_mm(rec):
    poly = rec.to_pyvista({"depth_again": rec.depth})
    mesh = rec.mesh()
    assert poly.n_points == len(mesh.vertices) and poly.n_cells == len(mesh.faces)
    np.testing.assert_allclose(poly.points, mesh.vertices, atol=1e-5)
    assert {"depth_mm", "photo", "depth_again"} <= set(poly.point_data.keys())
    # a map sampled at the vertices gives back their depth (nearest pixel)
    ok = np.isfinite(poly.point_data["depth_again"])
    assert ok.mean() > 0.95
    np.testing.assert_allclose(poly.point_data["depth_again"][ok], poly.point_data["depth_mm"][ok], atol=0.05)
    width = poly.bounds[1] - poly.bounds[0]
    assert 8.0 < width < 30.0  # mm: a finger


def test_renders_show_the_finger_coloured(rec):
    from finger3d.render import render_mesh, render_sources, render_views

    files = render_views(rec, error=np.abs(rec.depth - np.nanmean(rec.depth)), views=("front", "side"),
                         size=(320, 320))
    assert set(files) == {"render_depth_front.png", "render_depth_side.png",
                          "render_error_front.png", "render_error_side.png"}
    front = _image(files["render_depth_front.png"])
    assert front.shape == (320, 320, 3)
    coloured = np.ptp(front.astype(int), axis=2) > 40   # not white, not grey: the colour map
    assert 0.05 < coloured.mean() < 0.9
    assert not np.array_equal(front, _image(files["render_depth_side.png"]))
    photo = _image(render_mesh(rec.to_pyvista(), "photo", "oblique", (240, 240)))
    assert (photo.mean(2) < 200).mean() > 0.05
    both = _image(render_sources({"front": rec, "again": rec}, size=(400, 240)))
    assert both.shape == (240, 400, 3)
    rgb = both.astype(int)
    blue = rgb[..., 2] > rgb[..., 0] + 40
    orange = rgb[..., 0] > rgb[..., 2] + 60
    assert blue.mean() > 0.01 and orange.mean() > 0.01   # one colour per source view


def test_run_render_writes_the_views(tmp_path):
    from finger3d.cli import main
    from finger3d.config import ASSETS_DIR

    photo = sorted((ASSETS_DIR / "real" / "ds1" / "raw").glob("*_0.png"))[0]
    assert main(["run", str(photo), "--out", str(tmp_path), "--rig", "ds1", "--render",
                 "--no-mesh", "--no-minutiae", "--no-nfiq2", "--quiet"]) == 0
    for view in ("front", "oblique"):
        img = _image((tmp_path / f"render_depth_{view}.png").read_bytes())
        assert img.shape[0] > 100 and img.std() > 10
