"""Depth from gradient: paper Algorithm 2 (two_path) and the least-squares integrator."""
from dataclasses import replace

import numpy as np
import pytest
import scipy.ndimage as ndi

from finger3d.surface.integrate import find_start_point, integrate
from surface_helpers import ellipsoid


def _rmse(depth, truth, region):
    e = depth[region] - truth[region]
    return float(np.sqrt(np.mean(e ** 2)))


@pytest.fixture(scope="module")
def surf():
    return ellipsoid()


@pytest.mark.parametrize("method,whole,inner", [("two_path", 0.003, 0.001),
                                                 ("least_squares", 0.01, 0.005)])
def test_true_gradient_accuracy(surf, method, whole, inner):
    """Numerical error with the true gradient (paper table: 2.52 mm whole, 0.0141 mm w/o margin)."""
    r = integrate(surf.gradient[0], surf.gradient[1], surf.mask, method)
    truth = surf.depth - surf.depth[r.start_xy[1], r.start_xy[0]]
    assert r.depth[r.start_xy[1], r.start_xy[0]] == 0.0
    assert np.isnan(r.depth[~surf.mask]).all()
    no_margin = ndi.binary_erosion(surf.mask, iterations=3)
    assert _rmse(r.depth, truth, surf.mask) < whole
    assert _rmse(r.depth, truth, no_margin) < inner


def test_start_point_is_minimum_gradient(surf):
    assert find_start_point(surf.gradient[0], surf.gradient[1], surf.mask) == (240, 340)


def test_non_convex_mask_two_path_falls_back():
    """A C-shaped region: straight paths from the start leave the mask for some pixels."""
    s = ellipsoid(200, 200, a=4.0, b=4.0, c=3.0, centre=(100.0, 100.0), r2_max=0.9)
    mask = s.mask.copy()
    mask[95:105, 110:] = False          # slot to the right of the start point
    mask[60:140, 150:160] &= False      # and a gap crossing the rows above/below
    for method in ("two_path", "least_squares"):
        r = integrate(s.gradient[0], s.gradient[1], mask, method, start=(100, 100))
        truth = s.depth - s.depth[100, 100]
        assert np.isfinite(r.depth[mask]).all()
        inner = ndi.binary_erosion(mask, iterations=3)
        assert _rmse(r.depth, truth, inner) < 0.005, method
    r = integrate(s.gradient[0], s.gradient[1], mask, "two_path", start=(100, 100))
    assert r.unreached > 0


def test_separate_components_and_nan_gradient():
    s = ellipsoid(120, 120, a=2.0, b=2.0, c=1.5, centre=(60.0, 60.0))
    mask = s.mask.copy()
    mask[:, 58:62] = False               # two halves
    g = s.gradient.copy()
    g[:, 60, 30] = np.nan                # a NaN inside is dropped
    r = integrate(g[0], g[1], mask, "least_squares", start=(50, 60))
    assert np.isfinite(r.depth[mask & np.isfinite(g).all(0)]).all()
    assert np.isnan(r.depth[60, 30])


def test_rejects_start_outside_and_unknown_method(surf):
    with pytest.raises(ValueError):
        integrate(surf.gradient[0], surf.gradient[1], surf.mask, "two_path", start=(0, 0))
    with pytest.raises(ValueError):
        integrate(surf.gradient[0], surf.gradient[1], surf.mask, "nope")


@pytest.mark.slow
@pytest.mark.parametrize("view", ["front", "right"])
def test_synthetic_true_gradient(view):
    """Numerical error with the generator's true gradient in the preprocessed frame."""
    from surface_helpers import sample_view

    prep, t, valid, _ = sample_view(0, view)
    no_margin = ndi.binary_erosion(valid, iterations=3)
    for method in ("two_path", "least_squares"):
        r = integrate(t["gradient"][0], t["gradient"][1], valid, method)
        truth = t["depth"] - t["depth"][r.start_xy[1], r.start_xy[0]]
        assert _rmse(r.depth, truth, valid) < 0.1, method
        assert _rmse(r.depth, truth, no_margin) < 0.005, method


@pytest.mark.benchmark
def test_benchmark_least_squares_640x480(surf):
    """Timing (not run by default: -m benchmark). Goal <= 50 ms on one core."""
    import time

    times = []
    for _ in range(5):
        t0 = time.process_time()
        integrate(surf.gradient[0], surf.gradient[1], surf.mask, "least_squares")
        times.append(time.process_time() - t0)
    print(f"least_squares 640x480: median CPU {np.median(times) * 1e3:.1f} ms")
    assert np.median(times) < 1.0


# ------------------------------------------------------------------ coarse-grid integration

@pytest.mark.parametrize("k,whole,inner", [(2, 0.02, 0.01), (4, 0.05, 0.02)])
def test_resolution_divisor_accuracy(surf, k, whole, inner):
    """Integrating on a k-times coarser grid keeps the conventions (NaN outside, 0 at the fine
    start point) and stays close to the truth (true gradient of a smooth surface)."""
    r = integrate(surf.gradient[0], surf.gradient[1], surf.mask, "least_squares",
                  resolution_divisor=k)
    assert r.start_xy == find_start_point(surf.gradient[0], surf.gradient[1], surf.mask)
    assert r.depth[r.start_xy[1], r.start_xy[0]] == 0.0
    assert np.isnan(r.depth[~surf.mask]).all() and np.isfinite(r.depth[surf.mask]).all()
    assert r.depth.dtype == np.float32 and r.depth.shape == surf.mask.shape
    truth = surf.depth - surf.depth[r.start_xy[1], r.start_xy[0]]
    no_margin = ndi.binary_erosion(surf.mask, iterations=3)
    assert _rmse(r.depth, truth, surf.mask) < whole
    assert _rmse(r.depth, truth, no_margin) < inner


def test_resolution_divisor_matches_full_resolution_on_smooth_field():
    """A gradient field without detail below the cell size (like the network's, bilinear from
    8 px cells, and not integrable): the coarse solution is the full-resolution least-squares
    solution to a few micrometres over the whole region (second-order extrapolation at the
    border; slopes up to ~3 as on a finger, not the infinite slope of a silhouette)."""
    import cv2

    rng = np.random.default_rng(1)
    s = ellipsoid(300, 240, a=5.0, b=7.0, c=4.0, centre=(120.0, 150.0), r2_max=0.9)
    noise = [cv2.resize(rng.normal(0, 0.01, (38, 30)).astype(np.float32), (240, 300),
                        interpolation=cv2.INTER_LINEAR) for _ in range(2)]
    gx = np.where(s.mask, s.gradient[0] + noise[0], np.nan)
    gy = np.where(s.mask, s.gradient[1] + noise[1], np.nan)
    full = integrate(gx, gy, s.mask, "least_squares", rtol=1e-6, maxiter=500)
    for k, bound in ((2, 0.003), (4, 0.01), (8, 0.03)):     # measured 0.0012, 0.0044, 0.013 mm
        r = integrate(gx, gy, s.mask, "least_squares", start=full.start_xy, resolution_divisor=k)
        assert r.start_xy == full.start_xy
        assert _rmse(r.depth, full.depth, s.mask) < bound, k


def test_resolution_divisor_odd_shapes_and_two_path():
    """Masks touching the frame edge (box not a multiple of k), a given start, two_path."""
    s = ellipsoid(101, 77, a=2.5, b=3.0, c=2.0, centre=(38.0, 50.0), r2_max=0.9)
    mask = s.mask & np.isfinite(s.gradient).all(0)
    for method in ("two_path", "least_squares"):
        r = integrate(s.gradient[0], s.gradient[1], mask, method, start=(38, 50),
                      resolution_divisor=4)
        assert r.start_xy == (38, 50) and r.depth[50, 38] == 0.0
        assert np.isfinite(r.depth[mask]).all() and np.isnan(r.depth[~mask]).all()
        truth = s.depth - s.depth[50, 38]
        inner = ndi.binary_erosion(mask, iterations=3)
        assert _rmse(r.depth, truth, inner) < 0.05, method
    with pytest.raises(ValueError):
        integrate(s.gradient[0], s.gradient[1], mask, "least_squares", start=(0, 0),
                  resolution_divisor=4)


def test_integrate_config_uses_every_field(surf):
    from finger3d.config import IntegrationConfig
    from finger3d.surface.integrate import integrate_config

    g = surf.gradient
    paper = IntegrationConfig(start="min_gradient")
    a = integrate_config(g[0], g[1], surf.mask, replace(paper, resolution_divisor=1))
    b = integrate(g[0], g[1], surf.mask, "least_squares", slope_weight=0.0)
    np.testing.assert_array_equal(a.depth, b.depth)
    c = integrate_config(g[0], g[1], surf.mask, replace(paper, resolution_divisor=4))
    d = integrate(g[0], g[1], surf.mask, "least_squares", resolution_divisor=4, slope_weight=0.0)
    np.testing.assert_array_equal(c.depth, d.depth)
    w = integrate_config(g[0], g[1], surf.mask, replace(paper, resolution_divisor=1, slope_weight=0.3))
    np.testing.assert_array_equal(w.depth, integrate(g[0], g[1], surf.mask, "least_squares").depth)
    for rule in ("centroid", "centre_line"):
        e = integrate_config(g[0], g[1], surf.mask, IntegrationConfig(start=rule))
        assert surf.mask[e.start_xy[1], e.start_xy[0]] and e.depth[e.start_xy[1], e.start_xy[0]] == 0.0
    line = integrate_config(g[0], g[1], surf.mask, IntegrationConfig())
    assert line.start_xy == find_start_point(g[0], g[1], surf.mask, centroid_row=True)
    # the same surface up to the constant
    diff = (line.depth - c.depth)[surf.mask]
    assert np.ptp(diff) < 1e-4


def test_centre_line_start_is_halfway_along_a_finger_whose_centre_line_is_flat():
    """Along a cylinder |g| ~ 0 on the whole centre line and the plain minimum falls wherever
    the noise is lowest; the centre-line rule keeps the minimum across the finger (the centre
    line) but takes the row of the finger's centroid, where a tilt error averages out."""
    h, w, r = 400, 240, 90.0
    yy, xx = np.mgrid[:h, :w].astype(np.float32)
    mask = (np.abs(xx - 120) < r) & (yy >= 100) | (np.hypot(xx - 120, yy - 100) < r)
    dy = np.minimum(yy - 100, 0)
    root = np.sqrt(np.maximum(r ** 2 - (xx - 120) ** 2 - dy ** 2, 1.0))
    gx = 0.05 * (xx - 120) / root
    gy = -0.05 * dy / root + np.float32(2e-4) * np.abs(yy - 330) / h   # flattest at row 330
    ys = np.nonzero(mask)[0]
    x, y = find_start_point(gx, gy, mask)
    assert abs(y - 330) <= 12                                   # the paper's rule
    x, y = find_start_point(gx, gy, mask, centroid_row=True)
    assert abs(x - 120) <= 2 and abs(y - ys.mean()) <= 8        # coarse row + 5 px refinement
    # a tilt error of the whole finger: the depth RMSE re-zeroed at the start point is about
    # the error after the best offset at the centre-line start, not at the flattest row
    tilt = 0.01 * (yy - ys.mean())

    def rezeroed(px):
        return float(np.sqrt(np.mean((tilt[mask] - tilt[px[1], px[0]]) ** 2)))
    best = float(np.std(tilt[mask]))
    assert rezeroed((x, y)) < 1.05 * best
    assert rezeroed(find_start_point(gx, gy, mask)) > 1.3 * best


def test_start_point_is_the_apex_despite_a_spurious_zero_of_a_noisy_gradient():
    """A noisy estimate crossing zero at one pixel far from the apex must not move the start
    point there (smooth_px), while the paper's single-pixel minimum (smooth_px=0) goes there."""
    yy, xx = np.mgrid[:240, :320].astype(np.float32)
    mask = ((xx - 160) / 140) ** 2 + ((yy - 120) / 100) ** 2 < 1
    apex = (150, 110)
    gx = 0.002 * (xx - apex[0]) / 10
    gy = 0.002 * (yy - apex[1]) / 10
    rng = np.random.default_rng(0)
    gx = gx + rng.normal(0, 0.0004, gx.shape).astype(np.float32)
    gy = gy + rng.normal(0, 0.0004, gy.shape).astype(np.float32)
    gx[60, 250] = gy[60, 250] = 0.0          # a spurious exact zero 100 px from the apex
    assert find_start_point(gx, gy, mask, smooth_px=0, inner_fraction=0) == (250, 60)
    x, y = find_start_point(gx, gy, mask)
    assert np.hypot(x - apex[0], y - apex[1]) < 6


def test_start_point_keeps_off_the_flat_cut_base_of_a_cylindrical_finger():
    """Along a cylinder |g| is ~0 on the whole centre line; when it is smallest at the base cut
    by the image border, the start point still keeps inner_fraction of the half-width inside."""
    h, w, r = 360, 320, 120.0
    yy, xx = np.mgrid[:h, :w].astype(np.float32)
    body = (np.abs(xx - 160) < r) & (yy >= 120)
    mask = body | (np.hypot(xx - 160, yy - 120) < r)           # rounded tip, base cut at y = h
    # capsule surface z = sqrt(r^2 - x^2 - min(y - 120, 0)^2), tilted so the base is flattest
    dy = np.minimum(yy - 120, 0)
    root = np.sqrt(np.maximum(r ** 2 - (xx - 160) ** 2 - dy ** 2, 1.0))
    gx = 0.05 * (xx - 160) / root
    gy = -0.05 * dy / root + np.float32(1e-4) * (h - yy) / h
    x, y = find_start_point(gx, gy, mask, inner_fraction=0)
    assert h - 1 - y <= 10                                      # the old rule: at the base
    x, y = find_start_point(gx, gy, mask)
    assert abs(x - 160) <= 2 and h - 1 - y >= 0.25 * r - 8   # to the 4 px grid + 5 px refinement


@pytest.mark.slow
def test_slope_weighted_least_squares_keeps_the_rim_error_at_the_rim():
    """True gradients of the sample views: weighting the steep rim edges down (slope_weight
    0.3, the default) cuts the error without the 3 px margin on the three views where the plain
    Poisson solve spreads the rim's discretisation error (measured 17 Dec, mm: finger 0 left
    0.00459 -> 0.00044, finger 1 front 0.00373 -> 0.00048, finger 2 front 0.00448 -> 0.00087)."""
    import scipy.ndimage as ndi

    from surface_helpers import sample_view

    for finger, view in ((0, "left"), (1, "front"), (2, "front")):
        _, t, valid, _ = sample_view(finger, view)
        inner = ndi.binary_erosion(valid, iterations=3)
        errs = []
        for sw in (0.0, 0.3):
            r = integrate(t["gradient"][0], t["gradient"][1], valid, "least_squares", slope_weight=sw)
            tz = t["depth"] - t["depth"][r.start_xy[1], r.start_xy[0]]
            errs.append(float(np.sqrt(np.mean((r.depth - tz)[inner] ** 2))))
        assert errs[1] < 0.4 * errs[0] and errs[1] < 0.002, (finger, view, errs)
