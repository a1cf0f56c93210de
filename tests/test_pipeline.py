"""finger3d.reconstruct and Reconstruction: one entry point, lazy cached unwarps, rerun of only
the stages a config change affects, conventions of the returned maps (issue 5)."""
from __future__ import annotations

import dataclasses
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import finger3d
from finger3d.config import IntegrationConfig, NetworkConfig, PipelineConfig, UnwarpConfig
from finger3d.errors import ConfigError
from pipeline_helpers import (ROOT, contactless_sample, needs_mesh, needs_stages, needs_weights,
                              untrained_weights)

pytestmark = needs_stages


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    w = untrained_weights(tmp_path_factory.mktemp("w") / "untrained.pt")
    return PipelineConfig(network=NetworkConfig(weights=w))


@pytest.fixture(scope="module")
def rec(config):
    return finger3d.reconstruct(contactless_sample(), config)


def test_maps_follow_the_conventions(rec):
    h, w = rec.mask.shape
    assert rec.mask.dtype == bool and rec.mask.any()
    assert rec.preprocessed.shape == (h, w) and rec.preprocessed.dtype == np.float32
    assert rec.gradient.shape == (2, h, w) and rec.gradient.dtype == np.float32
    for m in (rec.orientation, rec.period, rec.depth):
        assert m.shape == (h, w) and m.dtype == np.float32
    outside = ~rec.mask
    for m in (rec.orientation, rec.period, rec.depth, rec.gradient[0], rec.gradient[1]):
        assert np.isnan(m[outside]).all()
    assert np.isfinite(rec.depth[rec.mask]).mean() > 0.99
    ori = rec.orientation[rec.mask]
    assert ori.min() >= 0 and ori.max() < 180
    x, y = rec.start_xy
    assert abs(rec.depth[int(y), int(x)]) < 1e-4  # 0 at the start point
    assert rec.transform.shape == (2, 3)
    assert rec.source == str(contactless_sample())


def test_timings_per_stage(rec):
    for stage in ("load", "preprocess", "finger_check", "network", "integration"):
        assert rec.timings[stage] >= 0
    assert not any(k.startswith("unwarp:") for k in rec.timings) or rec.unwarped_methods


def test_unwarp_is_lazy_and_cached(config):
    r = finger3d.reconstruct(contactless_sample(), config)
    assert r.unwarped_methods == () and "unwarp:ellipsoidal" not in r.timings
    u = r.unwarp("ellipsoidal")
    assert r.unwarp("ellipsoidal") is u and "unwarp:ellipsoidal" in r.timings
    assert u.image.ndim == 2 and u.mask.shape == u.image.shape
    assert u.u.shape == r.mask.shape and u.map_x.dtype == np.float32
    with pytest.raises(ConfigError, match="unknown unwarp method"):
        r.unwarp("banana")


def test_array_and_path_inputs_agree(rec, config):
    from finger3d.io import read_image

    img = read_image(contactless_sample())
    u8 = (img * 255 + 0.5).astype(np.uint8)
    for arr in (u8.astype(np.uint16) * 257, np.dstack([u8 / 255.0] * 3)):
        r = finger3d.reconstruct(arr, config)
        assert r.source is None
        np.testing.assert_array_equal(r.mask, rec.mask)
        np.testing.assert_allclose(np.nan_to_num(r.depth), np.nan_to_num(rec.depth), atol=1e-3)


def test_bytes_input(rec, config):
    r = finger3d.reconstruct(contactless_sample().read_bytes(), config)
    np.testing.assert_array_equal(r.mask, rec.mask)


def test_rerun_runs_only_downstream_stages(rec, config):
    rec.unwarp("raw")
    same = rec.rerun(config)
    assert same.prep is rec.prep and same.network is rec.network and same.integration is rec.integration
    assert same.unwarp("raw") is rec.unwarp("raw")

    integ = dataclasses.replace(config, integration=IntegrationConfig(method="two_path"))
    r = rec.rerun(integ)
    assert r.prep is rec.prep and r.network is rec.network
    assert r.integration is not rec.integration and r.integration.method == "two_path"
    assert r.unwarped_methods == () and r.reused == ("load", "preprocess", "finger_check", "network")
    assert r.config is integ

    unw = dataclasses.replace(config, unwarp=UnwarpConfig(output_margin_px=3))
    r = rec.rerun(unw)
    assert r.integration is rec.integration and r.unwarped_methods == ()

    threads = dataclasses.replace(config, network=dataclasses.replace(config.network, threads=1))
    assert rec.rerun(threads).network is rec.network  # thread count does not change the output

    other = untrained_weights(Path(str(config.network.weights)).with_name("other.pt"), seed=1)
    net = dataclasses.replace(config, network=dataclasses.replace(config.network, weights=other))
    r = rec.rerun(net)
    assert r.prep is rec.prep and r.network is not rec.network
    assert r.integration is not rec.integration

    pre = dataclasses.replace(config, preprocess=dataclasses.replace(config.preprocess,
                                                                     clahe_clip_limit=3.0))
    r = rec.rerun(pre)
    assert r.prep is not rec.prep and r.reused == ()


def test_coarse_integration_is_the_default_and_close_to_full_resolution(rec, config):
    """The pipeline integrates the network's gradient (no detail below its 8 px cells) on a grid
    ``IntegrationConfig.resolution_divisor`` times coarser; full resolution is one field away
    and gives nearly the same depth, with the same start point and mask."""
    assert config.integration.resolution_divisor == 4
    full_cfg = dataclasses.replace(
        config, integration=dataclasses.replace(config.integration, resolution_divisor=1))
    full = rec.rerun(full_cfg)
    assert full.network is rec.network and full.integration is not rec.integration
    assert full.start_xy == rec.start_xy
    np.testing.assert_array_equal(np.isnan(full.depth), np.isnan(rec.depth))
    x, y = rec.start_xy
    assert rec.depth[int(y), int(x)] == 0.0
    d = (rec.depth - full.depth)[rec.mask]
    assert float(np.sqrt(np.mean(d ** 2))) < 0.02


def test_to_input_goes_back_to_the_photo(rec):
    back = rec.to_input(rec.depth)
    assert back.shape == rec.input_shape
    assert np.isfinite(back).any() and np.isnan(back).any()
    g = rec.to_input(rec.gradient)
    assert g.shape == (2,) + rec.input_shape


@needs_mesh
def test_mesh_in_mm_with_vertex_colours(rec):
    mesh = rec.mesh()
    assert rec.mesh() is not mesh and len(rec.mesh().vertices) == len(mesh.vertices)  # cached copy
    assert len(mesh.vertices) > 100 and len(mesh.faces) > 100
    ext = mesh.bounds[1] - mesh.bounds[0]
    h, w = rec.mask.shape
    assert ext[0] <= w * 0.05 + 1e-6 and ext[1] <= h * 0.05 + 1e-6  # 0.05 mm per pixel
    colours = mesh.visual.vertex_colors
    assert colours.shape[0] == len(mesh.vertices) and np.ptp(colours[:, 0]) > 0


def test_estimator_cache_is_shared_and_thread_safe(config):
    from finger3d.pipeline import get_estimator

    got = []
    threads = [threading.Thread(target=lambda: got.append(get_estimator(config.network)))
               for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len({id(e) for e in got}) == 1


def test_concurrent_reconstructions_agree(rec, config):
    out = [None, None]

    def work(i):
        out[i] = finger3d.reconstruct(contactless_sample(), config)

    ts = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    for r in out:
        np.testing.assert_allclose(np.nan_to_num(r.depth), np.nan_to_num(rec.depth), atol=1e-4)


def test_package_import_does_not_load_torch():
    code = ("import sys, finger3d; assert 'torch' not in sys.modules; "
            "finger3d.reconstruct; finger3d.PipelineConfig(); finger3d.UnwarpConfig(); "
            "assert 'torch' not in sys.modules, 'torch imported'; print('ok')")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stderr


@needs_weights
def test_shipped_weights_give_a_plausible_finger():
    rec = finger3d.reconstruct(contactless_sample())
    d = rec.depth[rec.mask]
    assert np.isfinite(d).all()
    assert 1.0 < np.nanmax(d) - np.nanmin(d) < 20.0  # a finger is mm deep, not m
    assert rec.unwarp("ellipsoidal").image.shape[0] > 100


def test_reconstruction_pickles(rec):
    import pickle

    rec.unwarp("raw")
    back = pickle.loads(pickle.dumps(rec))
    np.testing.assert_array_equal(np.nan_to_num(back.depth), np.nan_to_num(rec.depth))
    assert back.unwarped_methods == rec.unwarped_methods
    back.unwarp("cylindrical")  # the lock is rebuilt


def test_a_slow_unwarp_does_not_block_another_method(config):
    import time as _time

    r = finger3d.reconstruct(contactless_sample(), config)
    started = threading.Event()
    import finger3d.unwarp as uw

    real = uw.unwarp

    def slow(image, gradient, mask, method, *a, **k):
        if method == "nonparametric":
            started.set()
            _time.sleep(6.0)
        return real(image, gradient, mask, method, *a, **k)

    uw.unwarp = slow
    try:
        t = threading.Thread(target=r.unwarp, args=("nonparametric",))
        t.start()
        started.wait(30)
        t0 = _time.perf_counter()
        r.unwarp("raw")
        assert _time.perf_counter() - t0 < 5.5  # did not wait for the 6 s method
        t.join()
    finally:
        uw.unwarp = real
    assert set(r.unwarped_methods) == {"raw", "nonparametric"}


@pytest.mark.benchmark
@needs_weights
def test_benchmark_pipeline_goals():
    """Issue 5 goals on a ~640x480 preprocessed frame (run with ``-m benchmark`` on a quiet
    machine; ``finger3d bench`` prints the full table)."""
    import statistics
    import time as _time

    from finger3d.commands.bench import default_bench_image

    cfg = PipelineConfig()
    finger3d.reconstruct(default_bench_image(), cfg).unwarp("ellipsoidal")  # warm-up
    whole, recon = [], []
    for _ in range(5):
        t0 = _time.perf_counter()
        r = finger3d.reconstruct(default_bench_image(), cfg)
        r.unwarp("ellipsoidal")
        whole.append(_time.perf_counter() - t0)
        recon.append(r.timings["integration"] + r.timings["unwarp:ellipsoidal"])
    print(f"whole {statistics.median(whole):.3f} s, reconstruction+ellipsoidal "
          f"{statistics.median(recon) * 1000:.1f} ms")
    assert statistics.median(whole) <= 0.4
    assert statistics.median(recon) <= 0.025
