"""Network inference on ONNX Runtime: same maps as torch, dynamic sizes, the export cache, the
torch fallback and the runtime in the pipeline's estimator cache."""
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")

import finger3d  # noqa: E402
from finger3d.config import NetworkConfig, PipelineConfig  # noqa: E402
from finger3d.network import onnx_runtime  # noqa: E402
from finger3d.network.infer import GradientEstimator  # noqa: E402
from finger3d.network.model import GradNet, ModelSpec  # noqa: E402
from finger3d.network.refine import N_INPUTS, Refiner, coarse_shape  # noqa: E402
from finger3d.network.weights import DEFAULT_WEIGHTS  # noqa: E402

SAMPLE = Path(__file__).resolve().parent.parent / "assets" / "samples" / "finger00000_c0_left.png"
SMALL = ModelSpec(widths=(4, 8, 8), head=8)
#: the issue's agreement limits
GRADIENT_TOL_MM_PER_PX = 1e-4
ORIENTATION_TOL_DEG = 0.1

needs_weights = pytest.mark.skipif(not DEFAULT_WEIGHTS.exists(), reason="no shipped weights")


@pytest.fixture(autouse=True)
def private_cache(tmp_path_factory, monkeypatch):
    """Exports go to a folder of this test session, not the user's cache."""
    monkeypatch.setenv("FINGER3D_CACHE", str(tmp_path_factory.getbasetemp() / "f3cache"))


def _circular_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = np.abs(a - b) % 180.0
    return np.minimum(d, 180.0 - d)


def _assert_same_maps(a, b) -> None:
    assert np.array_equal(np.isnan(a.gradient), np.isnan(b.gradient))
    assert np.nanmax(np.abs(a.gradient - b.gradient)) <= GRADIENT_TOL_MM_PER_PX
    if a.orientation is not None:
        assert np.nanmax(_circular_deg(a.orientation, b.orientation)) <= ORIENTATION_TOL_DEG
        assert np.nanmax(np.abs(a.period - b.period)) <= 1e-3


@pytest.fixture(scope="module")
def sample_prep():
    """The preprocessed bundled sample (image, mask) and its reconstructions on each runtime."""
    if not SAMPLE.exists():
        pytest.skip("no bundled sample")
    recs = {rt: finger3d.reconstruct(SAMPLE, PipelineConfig(network=NetworkConfig(runtime=rt)))
            for rt in ("torch", "onnxruntime")}
    return recs["torch"].preprocessed, recs["torch"].mask, recs


@needs_weights
@pytest.mark.parametrize("refine", [True, False])
def test_shipped_network_on_onnxruntime_matches_torch(sample_prep, refine):
    image, mask, _ = sample_prep
    ort_est = GradientEstimator(refine=refine, runtime="onnxruntime")
    torch_est = GradientEstimator(refine=refine, runtime="torch")
    assert ort_est.runtime == "onnxruntime" and torch_est.runtime == "torch"
    assert (ort_est.refiner is not None) == refine
    _assert_same_maps(ort_est.predict(image, mask), torch_est.predict(image, mask))


@needs_weights
def test_reconstruct_on_each_runtime_gives_the_same_maps(sample_prep):
    _, _, recs = sample_prep
    a, b = recs["torch"], recs["onnxruntime"]
    assert np.array_equal(a.mask, b.mask)
    _assert_same_maps(a, b)
    assert np.nanmax(np.abs(a.depth - b.depth)) <= 1e-3       # mm


def _random_modules(spec: ModelSpec = SMALL, seed: int = 0) -> tuple[GradNet, Refiner]:
    """Small modules with non-trivial weights (the refiner's output layer is no longer 0)."""
    torch.manual_seed(seed)
    model = GradNet(spec).eval()
    refiner = Refiner().eval()
    with torch.no_grad():
        for mod in (model.grad_out, refiner.out):
            mod.weight.normal_(0, 0.2)
            mod.bias.normal_(0, 0.1)
        for mod in model.modules():          # batch-norm statistics other than 0 / 1
            if isinstance(mod, torch.nn.BatchNorm2d):
                mod.running_mean.normal_(0, 0.1)
                mod.running_var.uniform_(0.5, 2.0)
    return model, refiner


def _finger(h: int, w: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    mask = ((xx - w / 2) / (0.4 * w)) ** 2 + ((yy - 0.55 * h) / (0.45 * h)) ** 2 < 1
    image = (0.5 + 0.3 * np.sin(xx / 1.6 + yy / 3.0) + rng.normal(0, 0.05, (h, w)))
    return image.astype(np.float32), mask


@pytest.mark.parametrize("shape", [(120, 80), (203, 131), (64, 300)])
def test_any_input_size_runs_on_the_graph_exported_once(shape):
    model, refiner = _random_modules()
    ort_est = GradientEstimator(model=model, refiner=refiner, runtime="onnxruntime")
    torch_est = GradientEstimator(model=model, refiner=refiner, runtime="torch")
    image, mask = _finger(*shape)
    a, b = ort_est.predict(image, mask), torch_est.predict(image, mask)
    assert a.gradient.shape == (2,) + shape
    _assert_same_maps(a, b)
    cells = ort_est.predict_cells(image, mask)
    assert not np.allclose(cells["slope"], cells["network_slope"])  # the refiner did act


@pytest.mark.parametrize("variant", ["plain", "parallel"])
def test_other_variants_export(variant):
    model, _ = _random_modules(ModelSpec(variant=variant, widths=(4, 8, 8), head=8))
    image, mask = _finger(96, 72)
    a = GradientEstimator(model=model, runtime="onnxruntime").predict(image, mask)
    b = GradientEstimator(model=model, runtime="torch").predict(image, mask)
    assert (a.orientation is None) == (variant == "plain")
    _assert_same_maps(a, b)


@pytest.mark.parametrize("shape", [(1, 1), (7, 5), (9, 17), (24, 14), (65, 40)])
def test_pooled_cell_mask_is_torch_adaptive_max_pool(shape):
    rng = np.random.default_rng(shape[0])
    inside = (rng.random((2, 1) + shape) > 0.7).astype(np.float32)
    x = torch.zeros((2, N_INPUTS) + shape)
    refiner = Refiner()
    f3 = refiner.enc3(refiner.enc2(refiner.enc1(refiner.enc0(x))))
    assert coarse_shape(x) == tuple(f3.shape[-2:])
    want = torch.nn.functional.adaptive_max_pool2d(torch.from_numpy(inside), coarse_shape(x))
    np.testing.assert_array_equal(onnx_runtime.pooled_cell_mask(inside, coarse_shape(x)),
                                  want.numpy())


def test_export_is_cached_on_disk_by_weights_content(tmp_path, monkeypatch):
    monkeypatch.setenv("FINGER3D_CACHE", str(tmp_path))
    model, _ = _random_modules(seed=3)
    GradientEstimator(model=model, runtime="onnxruntime", refine=False)
    files = list((tmp_path / "onnx").glob("*.onnx"))
    assert len(files) == 1 and files[0].stem == onnx_runtime.module_key("gradnet", model)
    # a new process (empty memory cache) reads the file instead of exporting again
    monkeypatch.setattr(onnx_runtime, "_MEMORY_CACHE", {})

    def no_export(*args, **kwargs):
        raise AssertionError("exported again")

    monkeypatch.setattr(onnx_runtime, "export_onnx", no_export)
    est = GradientEstimator(model=model, runtime="onnxruntime", refine=False)
    assert est.runtime == "onnxruntime"
    # other weights have another key
    other, _ = _random_modules(seed=4)
    assert onnx_runtime.module_key("gradnet", other) != files[0].stem


def test_falls_back_to_torch_without_onnxruntime(monkeypatch):
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import raises
    assert not onnx_runtime.onnxruntime_available()
    model, _ = _random_modules()
    with pytest.warns(RuntimeWarning, match="onnxruntime is not installed"):
        est = GradientEstimator(model=model, runtime="onnxruntime")
    assert est.runtime == "torch"
    image, mask = _finger(80, 64)
    _assert_same_maps(est.predict(image, mask),
                      GradientEstimator(model=model, runtime="torch").predict(image, mask))


def test_falls_back_to_torch_when_the_export_fails(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("no exporter")

    monkeypatch.setattr(onnx_runtime, "OnnxNetwork", broken)
    model, _ = _random_modules(seed=5)
    with pytest.warns(RuntimeWarning, match="no exporter"):
        est = GradientEstimator(model=model, runtime="onnxruntime")
    assert est.runtime == "torch"
    est.predict(*_finger(64, 48))


def test_unknown_runtime_is_refused():
    model, _ = _random_modules()
    with pytest.raises(ValueError, match="runtime"):
        GradientEstimator(model=model, runtime="tensorflow")


@needs_weights
def test_estimator_cache_key_includes_the_runtime():
    from finger3d.pipeline import get_estimator

    a = get_estimator(NetworkConfig(runtime="torch"))
    b = get_estimator(NetworkConfig(runtime="onnxruntime"))
    assert a is not b
    assert (a.runtime, b.runtime) == ("torch", "onnxruntime")
    assert get_estimator(NetworkConfig(runtime="onnxruntime")) is b


def test_default_runtime_is_onnxruntime():
    assert NetworkConfig().runtime == "onnxruntime"


def test_threads_reach_the_session():
    model, _ = _random_modules()
    est = GradientEstimator(model=model, runtime="onnxruntime", threads=2, refine=False)
    opts = est._onnx_network.session.get_session_options()
    assert opts.intra_op_num_threads == 2 and opts.inter_op_num_threads == 1



def test_bench_compares_the_runtimes_without_the_shared_data(monkeypatch, tmp_path, capsys):
    from finger3d.commands import bench

    monkeypatch.setattr(bench, "FULL_SIZE_DS1", tmp_path / "absent.png")
    images = bench.runtime_images()
    label, big = images[-1]
    assert "half size x2" in label and big.shape == (1024, 1280)
    rows = bench.time_runtimes(images[:1], PipelineConfig(), repeats=1)
    bench.print_runtimes(rows, 1, 1)
    assert rows[0]["used"] == {"torch": "torch", "onnxruntime": "onnxruntime"}
    assert rows[0]["max_gradient_diff_mm_per_px"] <= GRADIENT_TOL_MM_PER_PX
    assert "torch vs onnxruntime" in capsys.readouterr().out


def test_orientation_vector_of_logits_is_eq1_of_their_softmax():
    """The inference graph's vector, straight from the logits, equals eq. 1 of the softmax
    (large logits included: the maximum is taken out before the exponential)."""
    from finger3d.network.model import orientation_vector, orientation_vector_of_logits

    gen = torch.Generator().manual_seed(3)
    logits = torch.randn(2, 180, 5, 7, generator=gen) * 8.0
    logits[0, :, 0, 0] += 500.0
    want = orientation_vector(torch.softmax(logits, dim=1))
    got = orientation_vector_of_logits(logits)
    assert torch.isfinite(got).all()
    assert torch.allclose(got, want, atol=1e-7, rtol=1e-5)


@pytest.mark.parametrize("variant, prior", [("ours", False), ("parallel", False), ("plain", False),
                                            ("ours", True)])
def test_exported_graph_widens_to_whole_channel_blocks_and_computes_the_same(variant, prior):
    """``blocked_widths`` makes every channel count a multiple of 8 (ONNX Runtime's blocked
    kernels) and the exported graph's cells equal the torch module's forward."""
    from finger3d.network.model import orientation_vector

    torch.manual_seed(0)
    model = GradNet(ModelSpec(variant=variant, widths=(4, 12, 8), head=12, prior=prior)).eval()
    for p in model.parameters():          # non-zero heads, so the check is not trivial
        p.data.normal_(0.0, 0.3)
    wide = onnx_runtime.blocked_widths(model)
    assert all(c % onnx_runtime.CHANNEL_BLOCK == 0 for c in wide.spec.widths + (wide.spec.head,))
    x = np.random.default_rng(1).normal(size=(model.in_channels, 40, 32)).astype(np.float32)
    x[1] = np.where(np.arange(32)[None, :] < 24, 1.0, -1.0)
    got = onnx_runtime.OnnxNetwork(model, threads=1)(x)
    with torch.no_grad():
        ref = model(torch.from_numpy(x)[None])
    np.testing.assert_allclose(got["slope"], ref["slope"][0].numpy(), atol=1e-5)
    assert np.array_equal(got["mask8"], ref["mask"][0, 0].numpy() > 0.5)
    assert np.abs(ref["slope"][0].numpy()).max() > 1e-2
    if variant != "plain":
        vec = orientation_vector(ref["orientation"])[0].numpy()
        np.testing.assert_allclose(got["vector"], vec, atol=1e-6)
        np.testing.assert_allclose(got["period"], ref["period"][0, 0].numpy(), atol=1e-4)
