"""Unwarping (paper Algorithm 3 and the comparison methods of section 4.3.2)."""
import cv2
import numpy as np
import pytest
import scipy.ndimage as ndi

from finger3d.config import UnwarpConfig
from finger3d.surface.silhouette import ellipse_view_depth
from finger3d.units import PIXEL_MM, PRINT_PIXEL_MM
from finger3d.unwarp import METHODS, unwarp
from finger3d.unwarp.maps import _sample
from finger3d.unwarp.rotate import estimate_roll
from surface_helpers import cylinder, similarity_rms_mm

FAST = UnwarpConfig(nonparametric_iterations=60, nonparametric_fine_iterations=3)


@pytest.fixture(scope="module")
def cyl():
    s = cylinder()
    yy, xx = np.mgrid[:s.mask.shape[0], :s.mask.shape[1]]
    img = (0.5 + 0.5 * np.sin(2 * np.pi * xx / 10.0)).astype(np.float32)
    return s, img


def _elliptic_section(alpha_deg, h=300, w=480, a=8.0, b=6.0):
    """Elliptic cylinder (axis vertical) seen at roll ``alpha_deg``: depth, gradient, mask."""
    x = np.arange(w) * PIXEL_MM
    ones = np.ones(h)
    z = ellipse_view_depth(x, 8.0 * ones, 6.0 * ones, 12.0 * ones, 0.0 * ones, alpha_deg, 12.0)
    mask = ndi.binary_erosion(np.isfinite(z), iterations=3)
    zz = np.where(np.isfinite(z), z, 0.0)
    gx = np.gradient(zz, axis=1)
    g = np.stack([np.where(mask, gx, np.nan), np.where(mask, 0.0, np.nan)])
    return np.where(mask, z, np.nan), g, mask


@pytest.mark.parametrize("method", METHODS)
def test_result_contract(cyl, method):
    s, img = cyl
    r = unwarp(img, s.gradient, s.mask, method, FAST, depth=s.depth)
    assert r.method == method
    assert r.image.dtype == np.float32 and r.map_x.dtype == np.float32 and r.map_y.dtype == np.float32
    assert r.image.shape == r.mask.shape == r.map_x.shape == r.map_y.shape
    assert r.u.shape == s.mask.shape
    assert np.isnan(r.u[~s.mask]).all() and np.isfinite(r.u[s.mask]).all()
    assert np.all(r.image[~r.mask] == 1.0)
    # forward then backward is the identity inside the mask (away from the silhouette)
    inner = ndi.binary_erosion(s.mask, iterations=3)
    uu = np.where(inner, r.u, 0)
    vv = np.where(inner, r.v, 0)
    yy, xx = np.mgrid[:s.mask.shape[0], :s.mask.shape[1]]
    ex = _sample(r.map_x, uu, vv)[inner] - xx[inner]
    ey = _sample(r.map_y, uu, vv)[inner] - yy[inner]
    assert np.percentile(np.abs(ex), 99) < 0.1 and np.percentile(np.abs(ey), 99) < 0.1
    # the print is ~500 ppi: flat raw print scales by PIXEL_MM / PRINT_PIXEL_MM
    if method == "raw":
        assert abs(np.nanmax(r.u) - np.nanmin(r.u) - 0.98 * 2 * 8.0 / PRINT_PIXEL_MM) < 2.0


def test_cylinder_arc_length_exact(cyl):
    """On a cylinder the horizontal arc length is known: u = R asin(X / R)."""
    s, img = cyl
    errs = {}
    for method in ("raw", "cylindrical", "ellipsoidal"):
        r = unwarp(img, s.gradient, s.mask, method, depth=s.depth)
        errs[method] = similarity_rms_mm(r.u, r.v, s.u_mm / PRINT_PIXEL_MM, s.v_mm / PRINT_PIXEL_MM, s.mask)
    assert errs["ellipsoidal"] < 0.002 and errs["cylindrical"] < 0.002
    assert errs["raw"] > 0.5
    # rendered stripes of period 10 px keep a 0.5 mm period on the surface: the print period
    # across the row centre region stays ~0.5 / 0.0508 px
    r = unwarp(img, s.gradient, s.mask, "ellipsoidal")
    width = np.nanmax(r.u) - np.nanmin(r.u)
    assert abs(width - (np.nanmax(s.u_mm) - np.nanmin(s.u_mm)) / PRINT_PIXEL_MM) < 0.5


def test_nonparametric_lowers_energy(cyl):
    s, img = cyl
    r = unwarp(img, s.gradient, s.mask, "nonparametric", FAST, depth=s.depth)
    assert r.energy is not None and r.energy_initial is not None
    assert r.energy < r.energy_initial


@pytest.mark.parametrize("alpha", [0.0, 25.0, -40.0])
def test_roll_estimate_and_rotate(alpha):
    depth, g, mask = _elliptic_section(alpha)
    assert abs(estimate_roll(depth, mask) - alpha) < 0.5
    img = np.full(mask.shape, 0.5, np.float32)
    r = unwarp(img, g, mask, "rotate", depth=depth)
    # after rotation the visible width is the projection of the rotated section: at most 2a
    assert abs(r.roll_deg - alpha) < 0.5
    r2 = unwarp(img, g, mask, "rotate+unwarp", depth=depth)
    assert np.isfinite(r2.u[mask]).all()


def test_unknown_method_and_empty_mask(cyl):
    s, img = cyl
    with pytest.raises(ValueError):
        unwarp(img, s.gradient, s.mask, "bogus")
    with pytest.raises(ValueError):
        unwarp(img, s.gradient, np.zeros_like(s.mask), "ellipsoidal")


# ------------------------------------------------------------------ synthetic ground truth

@pytest.fixture(scope="module")
def synth_views():
    from surface_helpers import sample_view

    return {v: sample_view(0, v) for v in ("front", "left", "right")}


def _uv_error(r, t, valid):
    ok = valid & np.isfinite(r.u)
    return similarity_rms_mm(r.u, r.v, t["uv"][0], t["uv"][1], ok)


@pytest.mark.slow
def test_synthetic_unwarp_accuracy_order(synth_views):
    """RMS position error vs the generator's exact unwarp, after a similarity fit (mm)."""
    errs = {}
    for view, (prep, t, valid, _) in synth_views.items():
        for method in ("raw", "cylindrical", "ellipsoidal", "rotate+unwarp"):
            r = unwarp(prep.image, t["gradient"], valid, method, depth=t["depth"])
            errs[view, method] = _uv_error(r, t, valid)
    for view in ("left", "right"):
        assert errs[view, "ellipsoidal"] < errs[view, "cylindrical"] < errs[view, "raw"] - 0.1, errs
        # the rotated camera's start column follows the pad centre (measured 0.26 / 0.22 mm vs
        # ellipsoidal 0.44 / 0.49 mm; 0.70 mm when the seam was a straight source column)
        assert errs[view, "rotate+unwarp"] < 0.75 * errs[view, "ellipsoidal"], errs
    assert errs["front", "ellipsoidal"] < 0.6 * errs["front", "raw"], errs
    assert abs(errs["front", "rotate+unwarp"] - errs["front", "ellipsoidal"]) < 0.03, errs


@pytest.mark.slow
def test_synthetic_rotate_unwarp_known_roll(synth_views):
    """With the rig's known +-45 deg roll (the paper's protocol) rotate+unwarp beats ellipsoidal
    on both side views (measured 0.28 / 0.23 mm vs 0.44 / 0.49 mm)."""
    from finger3d.config import UnwarpConfig

    for view, roll in (("left", -45.0), ("right", 45.0)):
        prep, t, valid, _ = synth_views[view]
        ell = unwarp(prep.image, t["gradient"], valid, "ellipsoidal")
        ru = unwarp(prep.image, t["gradient"], valid, "rotate+unwarp", UnwarpConfig(roll_deg=roll),
                    depth=t["depth"])
        assert ru.roll_deg == roll
        assert _uv_error(ru, t, valid) < 0.75 * _uv_error(ell, t, valid), view


@pytest.mark.slow
def test_synthetic_nonparametric_side_view(synth_views):
    prep, t, valid, _ = synth_views["right"]
    ell = unwarp(prep.image, t["gradient"], valid, "ellipsoidal")
    r = unwarp(prep.image, t["gradient"], valid, "nonparametric", depth=t["depth"])
    assert r.energy < 0.5 * r.energy_initial
    assert _uv_error(r, t, valid) < _uv_error(ell, t, valid) + 0.05


@pytest.mark.slow
def test_synthetic_period_spread_falls(synth_views):
    from finger3d.ridges import period_spread

    for view in ("left", "right"):
        prep, t, valid, _ = synth_views[view]
        raw = unwarp(prep.image, t["gradient"], valid, "raw")
        ell = unwarp(prep.image, t["gradient"], valid, "ellipsoidal")
        assert period_spread(ell.image, ell.mask) < period_spread(raw.image, raw.mask), view


@pytest.mark.slow
def test_synthetic_roll_sign(synth_views):
    """The estimated roll has the sign of the true pose roll on the side views."""
    for view in ("left", "right"):
        prep, t, valid, truth = synth_views[view]
        roll = estimate_roll(t["depth"], valid)
        true_roll = truth.meta["pose"]["roll_deg"]
        assert np.sign(roll) == np.sign(true_roll) and abs(roll - true_roll) < 20.0


@pytest.mark.benchmark
def test_benchmark_ellipsoidal_640x480(cyl):
    """Timing (not run by default: -m benchmark). Goal <= 15 ms maps + remap on one core."""
    import time

    s, img = cyl
    times = []
    for _ in range(7):
        t0 = time.process_time()
        unwarp(img, s.gradient, s.mask, "ellipsoidal", start=(240, 320))
        times.append(time.process_time() - t0)
    print(f"ellipsoidal 640x480: median CPU {np.median(times) * 1e3:.1f} ms")
    assert np.median(times) < 0.2


@pytest.mark.slow
def test_ds1_period_spread_falls_with_sfs_shape():
    """GT-free check on real three-camera photos: with the shape-from-silhouette gradient of each
    view, the median period spread over the views of four fingers falls from raw to ellipsoidal
    (single views can go either way: bench_geometry.py lists them)."""
    raw, ell = [], []
    for key in ("1_2_1", "2_7_1", "2_9_1", "2_10_1"):
        r0, r1 = _ds1_spreads(key)
        raw += r0
        ell += r1
    assert np.median(ell) < np.median(raw), (raw, ell)


def _ds1_spreads(key):
    import sys
    from pathlib import Path

    import cv2

    root = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(root / "tools"))
    import bench_geometry as bg
    from finger3d.config import PreprocessConfig
    from finger3d.preprocess import preprocess, segment_finger
    from finger3d.ridges import period_spread
    from finger3d.surface.silhouette import shape_from_silhouette

    folder = root / "assets" / "real" / "ds1" / "raw"
    views = {k: cv2.imread(str(folder / f"{key}_{k}.png"), cv2.IMREAD_GRAYSCALE) for k in range(3)}
    if any(v is None for v in views.values()):
        pytest.skip("ds1 views missing")
    ups = bg._common_shape({k: np.ascontiguousarray(bg._upright(v, "left")) for k, v in views.items()})
    masks = {k: segment_finger(v.astype(np.float32) / 255.0, PreprocessConfig())[0] for k, v in ups.items()}
    shape = shape_from_silhouette(masks[0], masks[1], masks[2], pixel_mm=bg.DS1_PIXEL_MM)
    depths = {0: shape.depth_front, 1: shape.depth_right, 2: shape.depth_left}
    raw, ell = [], []
    from finger3d.rig import load_rig

    rig = load_rig("ds1")
    for k in range(3):
        try:   # the rig's scale: 0.05 mm per preprocessed px, as the unwarp assumes
            cfg = PreprocessConfig(input_ppi=rig.view(k).ppi_for(ups[k].shape))
            prep = preprocess(ups[k].astype(np.float32) / 255.0, cfg)
        except Exception:  # noqa: BLE001 - a view without a usable ridge pattern
            continue
        d, g, valid = bg._depth_gradient_in_prep(depths[k], prep)
        r0 = unwarp(prep.image, g, valid, "raw")
        r1 = unwarp(prep.image, g, valid, "ellipsoidal")
        raw.append(period_spread(r0.image, r0.mask))
        ell.append(period_spread(r1.image, r1.mask))
    return raw, ell


# ------------------------------------------------------------------ work box and coarse inversion

def test_work_box_is_translation_invariant(cyl):
    """The arc-length methods run on the mask's padded bounding box: a finger placed anywhere in
    a larger frame gives the same print, forward map (shifted) and backward map (offset)."""
    s, img = cyl
    big_g = np.full((2, 760, 700), np.nan)
    big_m = np.zeros((760, 700), bool)
    big_i = np.zeros((760, 700), np.float32)
    oy, ox = 70, 150
    big_g[:, oy:oy + 640, ox:ox + 480] = s.gradient
    big_m[oy:oy + 640, ox:ox + 480] = s.mask
    big_i[oy:oy + 640, ox:ox + 480] = img
    for method in ("raw", "ellipsoidal", "cylindrical"):
        a = unwarp(img, s.gradient, s.mask, method, start=(240, 320))
        b = unwarp(big_i, big_g, big_m, method, start=(240 + ox, 320 + oy))
        assert a.image.shape == b.image.shape, method
        np.testing.assert_array_equal(a.mask, b.mask)
        np.testing.assert_allclose(a.image[a.mask], b.image[a.mask], atol=1e-5)
        np.testing.assert_allclose(b.u[oy:oy + 640, ox:ox + 480], a.u, atol=1e-3, equal_nan=True)
        assert np.isnan(b.u[~big_m]).all() and np.isnan(b.v[~big_m]).all()
        np.testing.assert_allclose(b.map_x[a.mask] - ox, a.map_x[a.mask], atol=1e-3)
        np.testing.assert_allclose(b.map_y[a.mask] - oy, a.map_y[a.mask], atol=1e-3)


def test_coarse_inversion_matches_exact_inversion(cyl):
    """The backward map from the coarse grid (every 3rd print px, every 2nd source px) against
    the exact inversion (every px): source-plane distance, mm, inside the print mask."""
    import functools

    import finger3d.unwarp as uw
    from finger3d.unwarp.maps import invert_separable

    s, img = cyl
    g = s.gradient.astype(np.float32)
    default = unwarp(img, g, s.mask, "ellipsoidal", start=(240, 320))
    uw.invert_separable = functools.partial(invert_separable, step=1, source_step=1)
    try:
        exact = unwarp(img, g, s.mask, "ellipsoidal", start=(240, 320))
    finally:
        uw.invert_separable = invert_separable
    # inside, away from the print border: where the cut rows end the cylinder, the coarse rows
    # mix a stretched and a flat row (up to ~0.4 mm there, in the border's 2 px)
    inner = ndi.binary_erosion(exact.mask, iterations=2)
    e = np.hypot(default.map_x - exact.map_x, default.map_y - exact.map_y)[inner] * PIXEL_MM
    assert np.sqrt(np.mean(e ** 2)) < 0.005 and np.percentile(e, 99) < 0.02, (
        np.sqrt(np.mean(e ** 2)), np.percentile(e, 99))
    assert (default.mask != exact.mask).mean() < 0.005


def test_rotated_seam_is_the_rotated_cameras_column():
    """The seam of rotate+unwarp: on a shape whose depth changes along the finger (a sphere cap
    here) the rotated camera's column through the start point, X' = x cos(phi) + Z sin(phi) =
    const, bends on the source; on an elliptic cylinder it is a straight column."""
    from finger3d.unwarp.rotate import rotate_points, rotated_seam

    h = w = 240
    yy, xx = np.mgrid[:h, :w] * PIXEL_MM
    r2 = 5.5 ** 2 - (xx - 6.0) ** 2 - (yy - 6.0) ** 2
    mask = r2 > 0.3
    depth = np.where(mask, 10.0 - np.sqrt(np.clip(r2, 0, None)), np.nan)
    roll, start = 30.0, (100, 120)
    seam = rotated_seam(depth, mask, roll, start, median_rows=1, smooth_rows=0)
    xr, _ = rotate_points(np.arange(w)[None, :] * PIXEL_MM, np.where(mask, depth, 0.0), -roll)
    target = xr[start[1], start[0]]
    rows = np.arange(80, 160)                        # rows where the crossing lies in the mask
    x0 = np.floor(seam[rows]).astype(int)
    f = seam[rows] - x0
    at_seam = xr[rows, x0] * (1 - f) + xr[rows, x0 + 1] * f
    assert np.abs(at_seam - target).max() < 1e-3    # mm
    assert np.ptp(seam[rows]) > 3.0                  # it bends (measured 4.0 px)
    depth_c, _, mask_c = _elliptic_section(25.0)
    seam_c = rotated_seam(depth_c, mask_c, 25.0, (200, 150))
    assert np.ptp(seam_c) < 0.01
