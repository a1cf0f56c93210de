"""Depth from gradient: paper Algorithm 2 (two_path) and the least-squares integrator."""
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
