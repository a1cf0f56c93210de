"""Three-view fusion (finger3d.reconstruct_views, issue 21): known synthetic geometry, error
messages, the CLI. Runs on a fresh clone (assets/samples, assets/real/ds1)."""
from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

import finger3d
from finger3d.cli import main
from finger3d.errors import ConfigError, ImageDecodeError, InputNotFoundError
from finger3d.evaluation.fusion import fit_motion, position_error, synthetic_geometry
from finger3d.evaluation.verification import load_truth
from finger3d.fusion import ViewGeometry, reconstruct_views
from finger3d.surface.rolled import ellipse_arc_table, rolled_finger, theta_of_u

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "assets" / "samples"
DS1 = ROOT / "assets" / "real" / "ds1" / "raw"
ORDER = ("front", "right", "left")


def _synthetic(finger: str = "00001"):
    truths = [load_truth(SAMPLES / f"finger{finger}_c0_{v}.npz") for v in ORDER]
    paths = [str(SAMPLES / f"finger{finger}_c0_{v}.png") for v in ORDER]
    return paths, truths, synthetic_geometry(truths, ORDER)


@pytest.fixture(scope="module")
def fused():
    paths, truths, geo = _synthetic()
    return reconstruct_views(paths, geometry=geo), truths


def test_arc_length_of_a_circle_and_its_inverse():
    theta = np.linspace(-np.pi, np.pi, 721)
    u = ellipse_arc_table(np.array([2.0]), np.array([2.0]), theta)[0]
    assert np.allclose(u, 2.0 * theta, atol=1e-4)
    q = np.array([[-3.0, 0.0, 1.5]])
    assert np.allclose(theta_of_u(np.array([2.0]), np.array([2.0]), q, theta), q / 2.0, atol=1e-4)


def test_rolled_finger_v_is_arc_length_along_the_centre_line():
    h = 50
    a = np.full(h, 8.0)
    b = np.full(h, 6.0)
    f = rolled_finger(a, b, np.zeros(h), np.zeros(h), 0.05)
    assert np.isclose(f.v[h - 1], (h - 1) * 0.05)
    g = rolled_finger(a, b, np.zeros(h), np.zeros(h), 0.05, axial_scale=2.0)
    assert np.isclose(g.v[h - 1], 2 * (h - 1) * 0.05)


def test_fit_motion_recovers_a_rotation():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(100, 2))
    ang = np.radians(20)
    r = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    r2, t, _ = fit_motion(src, src @ r.T + [3.0, -1.0])
    assert np.allclose(r2, r, atol=1e-9) and np.allclose(t, [3.0, -1.0])


def _band_texture(h: int, w: int, seed: int = 0) -> np.ndarray:
    """Noise band-passed to the ridge band (periods ~6-15 px, 0.3-0.75 mm at 500 ppi)."""
    import cv2

    noise = np.random.default_rng(seed).normal(size=(h, w)).astype(np.float32)
    band = cv2.GaussianBlur(noise, (0, 0), 1.5) - cv2.GaussianBlur(noise, (0, 0), 3.0)
    return (band / band.std()).astype(np.float32)


def test_coarse_alignment_recovers_an_affine_shift_beyond_a_ridge_period():
    """The block phase correlation + affine fit finds a displacement of 7-15 px (more than a
    ridge period, where a local flow can lock onto the neighbouring ridge) to within 0.5 px."""
    import cv2

    from finger3d.fusion import FusionConfig, _coarse_field

    h, w = 320, 360
    gy, gx = np.mgrid[0:h, 0:w].astype(np.float32)
    true = np.stack([12.0 + 0.01 * gx, -7.0 + 0.01 * gy])       # mov(p + true(p)) = ref(p)
    big = _band_texture(h + 80, w + 80)
    ref = big[40:40 + h, 40:40 + w]
    # mov(q) = ref(q - true): sample the larger texture at q - true(q) (true is nearly constant)
    mov = cv2.remap(big, gx + 40 - true[0], gy + 40 - true[1], cv2.INTER_LINEAR)
    field = _coarse_field(ref, mov, np.ones((h, w), bool), FusionConfig())
    assert field is not None
    inner = (slice(40, h - 40), slice(40, w - 40))
    assert np.abs(field[0][inner] - true[0][inner]).max() < 0.5
    assert np.abs(field[1][inner] - true[1][inner]).max() < 0.5
    # a patchwork of 64 px tiles, each displaced its own way by 7-20 px: every block is
    # reliable, but no affine field agrees with half of them, so there is none
    tile = 64
    shifts = [(dx, dy) for dx in (-14, -7, 7, 14) for dy in (-14, -7, 7, 14)]
    order = np.random.default_rng(3).permutation(len(shifts))
    patchwork = np.zeros_like(ref)
    for k, (ty, tx) in enumerate((ty, tx) for ty in range(0, h, tile) for tx in range(0, w, tile)):
        dx, dy = shifts[order[k % len(shifts)]]
        part = big[ty + 40 - dy:ty + 40 - dy + tile, tx + 40 - dx:tx + 40 - dx + tile]
        patchwork[ty:ty + tile, tx:tx + tile] = part[:h - ty, :w - tx]
    assert _coarse_field(ref, patchwork, np.ones((h, w), bool), FusionConfig()) is None


def test_fused_print_is_500_ppi_with_every_view_contributing(fused):
    mv, _ = fused
    assert mv.print.ppi == 500.0
    assert mv.print.image.dtype == np.float32 and mv.print.image.shape == mv.print.mask.shape
    assert set(np.unique(mv.print.source_view[mv.print.mask])) == {0, 1, 2}
    assert (mv.print.source_view[~mv.print.mask] == -1).all()
    assert abs(sum(mv.contributions().values()) - 1.0) < 1e-6
    assert all(c > 0.15 for c in mv.contributions().values())
    shares = np.stack([v.weight for v in mv.views]).sum(0)
    assert np.allclose(shares[mv.print.mask], 1.0, atol=1e-4)


def test_fused_print_positions_match_the_exact_rolled_coordinates(fused):
    """Known synthetic geometry: every print pixel's skin point against the truth uv (mm)."""
    mv, truths = fused
    pe = position_error(mv, truths)
    # measured 0.3-0.5 mm RMS on the bundled fingers (docs/fusion.md); the goal is 0.10
    assert pe.rms_mm < 0.7 and pe.pixels > 50_000
    assert 0.95 < pe.scale < 1.05


def test_forward_and_backward_maps_agree(fused):
    """A print pixel sent to the photo by (map_x, map_y) comes back near itself through (u, v)."""
    import cv2

    mv, _ = fused
    for v in mv.views:
        sel = (v.weight > 0.5) & mv.print.mask
        ys, xs = np.nonzero(sel)
        ys, xs = ys[::97], xs[::97]
        mx, my = v.map_x[ys, xs], v.map_y[ys, xs]
        u = cv2.remap(np.nan_to_num(v.u, nan=-1e4), mx[None], my[None], cv2.INTER_LINEAR)[0]
        w = cv2.remap(np.nan_to_num(v.v, nan=-1e4), mx[None], my[None], cv2.INTER_LINEAR)[0]
        ok = (u > -1e3) & (w > -1e3)
        err = np.hypot(u[ok] - xs[ok], w[ok] - ys[ok])
        assert ok.mean() > 0.9 and np.median(err) < 1.5, (v.name, np.median(err))


def test_mesh_in_mm_coloured_by_source_view(fused):
    mv, _ = fused
    m = mv.mesh("source")
    assert len(m.faces) > 1000
    ext = m.bounds[1] - m.bounds[0]
    assert 10 < ext[0] < 25 and 15 < ext[1] < 40      # mm across and along the finger
    assert len(np.unique(m.visual.vertex_colors[:, :3], axis=0)) == 3


def test_missing_and_unreadable_views_name_the_view(tmp_path):
    paths, _, geo = _synthetic()
    with pytest.raises(ConfigError, match="view 'left' is missing"):
        reconstruct_views({"front": paths[0], "right": paths[1]}, geometry=geo)
    with pytest.raises(InputNotFoundError, match="view 'right'"):
        reconstruct_views([paths[0], str(tmp_path / "nope.png"), paths[2]], geometry=geo)
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    with pytest.raises(ImageDecodeError, match="view 'left'"):
        reconstruct_views([paths[0], paths[1], str(bad)], geometry=geo)
    with pytest.raises(ConfigError, match="2 photos given"):
        reconstruct_views(paths[:2], geometry=geo)


def test_a_view_without_ridges_is_reported_and_left_out():
    import cv2

    paths, _, geo = _synthetic()
    flat = cv2.GaussianBlur(cv2.imread(paths[2], cv2.IMREAD_GRAYSCALE), (0, 0), 8)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        mv = reconstruct_views([paths[0], paths[1], flat], geometry=geo)
    assert "left" in mv.skipped and "finger check" in mv.skipped["left"]
    assert any("view 'left' left out" in str(x.message) for x in w)
    assert mv.print.view_names == ("front", "right")


def test_ds1_half_size_capture_through_the_rig():
    paths = [str(DS1 / f"1_1_1_{v}.png") for v in (0, 1, 2)]
    mv = finger3d.reconstruct_views(paths, rig="ds1")
    assert mv.print.view_names == ("front", "side1", "side2")
    assert [g.angle_deg for g in mv.geometry] == [0.0, 52.0, -52.0]
    h, w = mv.print.image.shape
    assert 400 < h < 800 and 500 < w < 1100       # ~25 x 40 mm at 500 ppi
    assert all(v.contribution > 0.2 for v in mv.views)


def test_cli_fuse_writes_the_run_exports(tmp_path, capsys):
    out = tmp_path / "o"
    code = main(["fuse", str(DS1 / "1_2_1_0.png"), str(DS1 / "1_2_1_1.png"), str(DS1 / "1_2_1_2.png"),
                 "--rig", "ds1", "--out", str(out), "--no-mesh"])
    assert code == 0, capsys.readouterr().err
    names = {p.name for p in out.iterdir()}
    assert {"print_fused.png", "minutiae_fused.iso", "minutiae_fused.xyt", "report.json",
            "maps.npz", "source_view.png", ".done"} <= names
    rep = json.loads((out / "report.json").read_text())
    assert [v["name"] for v in rep["views"]] == ["front", "side1", "side2"]
    assert "nfiq2" in rep["print"] and rep["print"]["minutiae"] > 10
    from PIL import Image

    with Image.open(out / "print_fused.png") as im:
        assert round(im.info["dpi"][0]) == 500
    with np.load(out / "maps.npz") as z:
        assert {"front_map_x", "side1_u", "side2_weight", "surface"} <= set(z.files)


def test_cli_fuse_folder_and_missing_view(tmp_path, capsys):
    import shutil

    folder = tmp_path / "cap"
    folder.mkdir()
    for v in (0, 1):
        shutil.copy(DS1 / f"1_3_1_{v}.png", folder)
    code = main(["fuse", str(folder), "--rig", "ds1", "--out", str(tmp_path / "o"), "--no-mesh",
                 "--no-minutiae", "--no-nfiq2"])
    err = capsys.readouterr().err
    assert code != 0 and "view 'side2' is missing" in err and len(err.strip().splitlines()) == 1
    shutil.copy(DS1 / "1_3_1_2.png", folder)
    code = main(["fuse", str(folder), "--rig", "ds1", "--out", str(tmp_path / "o"), "--no-mesh",
                 "--no-minutiae", "--no-nfiq2", "--quiet"])
    assert code == 0


def test_cli_fuse_refuses_a_pitch_that_is_not_one(tmp_path, capsys):
    photos = [str(DS1 / f"1_3_1_{v}.png") for v in (0, 1, 2)]
    code = main(["fuse", *photos, "--out", str(tmp_path / "o"), "--pitch", "steep"])
    err = capsys.readouterr().err
    assert code == 2 and "--pitch: 'steep'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_cli_fuse_refuses_a_blank_front_view_naming_its_file(tmp_path, capsys):
    """A view that shows no finger (uniform grey) is left out with its file named; without the
    front there is no model: a one-line error, a non-zero exit, nothing written."""
    import cv2

    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((512, 640), 128, np.uint8))
    photos = [str(blank)] + [str(DS1 / f"1_3_1_{v}.png") for v in (1, 2)]
    code = main(["fuse", *photos, "--out", str(tmp_path / "o"), "--no-mesh", "--no-nfiq2"])
    errors = [ln for ln in capsys.readouterr().err.splitlines() if "error:" in ln]
    assert code != 0 and len(errors) == 1
    assert "front view" in errors[0] and str(blank) in errors[0] and "Traceback" not in errors[0]
    assert not (tmp_path / "o").exists()


def test_view_tilt_is_the_pitch_towards_each_camera():
    from finger3d.fusion import view_tilt

    p = np.radians(8.0)
    assert view_tilt(p, 0.0) == pytest.approx(p)
    assert view_tilt(p, np.radians(90.0)) == pytest.approx(0.0, abs=1e-12)
    # a camera 45 deg round sees tan(tilt) = tan(pitch) cos 45
    assert np.tan(view_tilt(p, np.radians(-45.0))) == pytest.approx(np.tan(p) * np.sqrt(0.5))


@pytest.mark.parametrize("cameras", ["rig", "finger"])
def test_pitch_read_off_how_the_finger_leans_in_the_side_views(cameras):
    """A rig's side cameras see a pitched finger lean sideways, one to the left and one to the
    right; ``pitch_deg="axes"`` reads the pitch off those leans. Where the side cameras turn
    with the pitched finger (the generator before 24 Dec) nothing leans and it reads ~0."""
    from finger3d.synth import SynthConfig, finger_seed, generate_finger

    sample = generate_finger(finger_seed(2121, 7), views=ORDER, captures=1, contact=0,
                             config=SynthConfig(side_cameras=cameras))
    caps = sample.captures[0]
    truths = [caps[v].truth for v in ORDER]
    true_pitch = truths[0].meta["pose"]["pitch_deg"]
    assert true_pitch < -6.0                       # the finger this test was chosen for
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mv = reconstruct_views([caps[v].image for v in ORDER], pitch_deg="axes",
                               geometry=synthetic_geometry(truths, ORDER))
    if cameras == "rig":
        assert abs(mv.pitch_deg - true_pitch) < 2.5
    else:
        assert abs(mv.pitch_deg) < 2.5


def test_pitch_from_axes_cancels_the_front_axis_error_and_distrusts_disagreeing_sides():
    from finger3d.fusion import pitch_from_axes

    pitch, front_error = 6.0, 1.5                       # deg
    lean = lambda ang: np.degrees(np.arctan(-np.sin(np.radians(ang)) * np.tan(np.radians(pitch))))
    # photos with the tip to the left (yaw ~90 deg), one side camera turned by 90 deg
    yaws = [90.0 + front_error, 90.0 + lean(45.0), 180.0 + lean(-45.0)]
    assert pitch_from_axes(yaws, [0.0, 45.0, -45.0]) == pytest.approx(pitch, abs=0.05)   # to first order
    assert pitch_from_axes([90.0, *yaws[1:]], [0.0, 45.0, -45.0]) == pytest.approx(pitch, abs=1e-9)
    assert pitch_from_axes([90.0, 90.0 + lean(45.0) + 12.0, 90.0 + lean(-45.0)],
                           [0.0, 45.0, -45.0]) == 0.0       # one side's axis is 12 deg off
    assert pitch_from_axes([90.0, 100.0], [0.0, 5.0]) == 0.0  # no side view


def test_silhouettes_corrected_for_perspective_give_the_orthographic_ones():
    """A 6.8 x 5.3 mm cross-section seen from 45 deg by a camera 90 mm away: its limbs lie
    +-1.5 mm deep, so perspective moves the silhouette's middle by ~0.1 mm. The correction
    brings the middle and the half-width back to the orthographic ones (brute force over the
    section's points, through the same pinhole)."""
    from types import SimpleNamespace

    from finger3d.fusion import orthographic_silhouettes

    a, b, phi, dist, q = 6.8, 5.3, np.radians(45.0), 90.0, 2.0   # q: principal point, mm across
    theta = np.linspace(-np.pi, np.pi, 200001)
    X, Z = a * np.sin(theta), -b * np.cos(theta)
    t, z = np.cos(phi) * X + np.sin(phi) * Z, -np.sin(phi) * X + np.cos(phi) * Z
    seen = q + (t - q) * dist / (dist + z)                        # mm across, at the axis' scale
    half = np.array([[0.5 * (seen.max() - seen.min())]])
    centre = np.array([[0.5 * (seen.max() + seen.min())]])
    ortho_half = np.hypot(a * np.cos(phi), b * np.sin(phi))
    assert abs(centre[0, 0]) > 0.08                              # what perspective does
    px = 0.05
    reg = SimpleNamespace(axis_col=100.0, pixel_mm=px, input_shape=(201, 2 * (100 + q / px) + 1),
                          to_common=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    geo = ViewGeometry("side", 45.0, 500.0, "up", dist)
    h, c = orthographic_silhouettes(half, centre, [reg], [geo], np.array([a]), np.array([b]),
                                    np.array([0.0]), np.array([0.0]))
    # the middle to first order in z / D; the half-width keeps the second-order term
    # h (h / D)^2 / 2 = 0.014 mm of rays tangent nearer the camera than the orthographic limbs
    assert abs(c[0, 0]) < 0.01 and abs(h[0, 0] - ortho_half) < 0.02
    geo_ortho = ViewGeometry("side", 45.0, 500.0, "up", None)   # no distance: left as measured
    h, c = orthographic_silhouettes(half, centre, [reg], [geo_ortho], np.array([a]), np.array([b]),
                                    np.array([0.0]), np.array([0.0]))
    assert c[0, 0] == centre[0, 0] and h[0, 0] == half[0, 0]
