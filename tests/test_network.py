"""Network: shapes, variants, eq. 1, determinism, lazy torch, weights errors, a few training steps."""
import csv
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from finger3d.errors import WeightsError
from finger3d.network.data import AugmentConfig, Sample, cell_labels, random_patch
from finger3d.network.infer import GradientEstimator, network_input, upsample
from finger3d.network.model import (GradNet, ModelSpec, count_flops, count_parameters,
                                    orientation_from_vector, orientation_vector)
from finger3d.network.train import TrainConfig, train
from finger3d.network.weights import load_weights, save_weights

SMALL = ModelSpec(widths=(4, 8, 8), head=8)


def _finger(h=96, w=64):
    yy, xx = np.mgrid[:h, :w]
    return ((xx - w / 2 + 0.5) / (w * 0.4)) ** 2 + ((yy - h * 0.55) / (h * 0.42)) ** 2 < 1


def _sample(seed=0, h=96, w=64, finger="f0", view="front"):
    rng = np.random.default_rng(seed)
    mask = _finger(h, w)
    yy, xx = np.mgrid[:h, :w]
    img = (0.5 + 0.5 * np.cos(2 * np.pi * xx / 10.0)) * mask
    slope = np.stack([(xx - w / 2) / (w * 0.4), np.zeros((h, w))]).astype(np.float32)
    cells = cell_labels(mask, np.full((h, w), 90.0), np.full((h, w), 10.0), slope)
    img = np.clip(img + rng.normal(0, 0.05, img.shape), 0, 1)
    return Sample((img * 255).astype(np.uint8), mask, cells["mask8"], cells["ori8"], cells["per8"],
                  cells["slope8"], {"finger": finger, "view": view})


@pytest.mark.parametrize("variant", ["ours", "plain", "parallel"])
def test_forward_shapes_and_gating(variant):
    model = GradNet(ModelSpec(variant=variant, widths=(4, 8, 8), head=8)).eval()
    x = torch.from_numpy(network_input(np.random.rand(64, 48).astype(np.float32), _finger(64, 48)))[None]
    out = model(x)
    assert out["slope"].shape == (1, 2, 8, 6)
    outside = out["mask"][0, 0] == 0
    assert outside.any() and float(out["slope"][0][:, outside].abs().max().detach()) == 0.0
    if variant == "plain":
        assert "orientation" not in out and "period" not in out
    else:
        assert out["orientation"].shape == (1, 180, 8, 6)
        p = out["orientation"][0][:, ~outside].sum(0)
        assert torch.allclose(p, torch.ones_like(p), atol=1e-5)  # softmax


def test_connected_variant_feeds_gradient_from_both_blocks():
    ours = GradNet(ModelSpec(variant="ours", widths=(4, 8, 8), head=8))
    par = GradNet(ModelSpec(variant="parallel", widths=(4, 8, 8), head=8))
    assert ours.grad_block[0][0].in_channels == 16 and par.grad_block[0][0].in_channels == 8
    convs = [m for m in GradNet(SMALL).features if isinstance(m, torch.nn.Sequential)]
    assert len(convs) == 6  # six convolutions, three pools
    assert sum(isinstance(m, torch.nn.MaxPool2d) for m in GradNet(SMALL).features) == 3


def test_eq1_probability_weighted_orientation():
    p = torch.zeros(1, 180, 1, 3)
    p[0, 30, 0, 0] = 1.0
    p[0, 178, 0, 1] = 0.5
    p[0, 2, 0, 1] = 0.5            # 178 and 2 average to 0, not 90
    p[0, 40, 0, 2] = 0.5
    p[0, 50, 0, 2] = 0.5
    ang = orientation_from_vector(orientation_vector(p))[0, 0]
    d = torch.remainder(ang - torch.tensor([30.0, 0.0, 45.0]) + 90, 180) - 90
    assert float(d.abs().max()) < 1e-3


def test_flops_and_params_are_counted():
    spec = ModelSpec()
    assert count_parameters(GradNet(spec)) > 10_000
    f = count_flops(spec, 480, 640)
    assert 1e9 < f < 2e10


def test_upsampling_is_centre_aligned_and_extrapolates_at_the_border():
    vals = np.arange(12, dtype=np.float32).reshape(1, 3, 4)
    m8 = np.ones((3, 4), bool)
    big = upsample(vals, m8, (24, 32))
    assert big[0, 3:5, 3:5].mean() == pytest.approx(vals[0, 0, 0], abs=0.2)
    assert big[0, 11, 19] == pytest.approx(vals[0, 1, 2] - 0.5 / 8 * 4 - 0.5 / 8, abs=1e-4)
    m8[:, 3] = False                      # gated cells do not pull the border to zero
    big2 = upsample(vals * m8, m8, (24, 32))
    assert big2[0, 3, 27] == pytest.approx(vals[0, 0, 2], abs=1e-4)   # flat beyond the last centre
    assert big2[0, 3, 31] == pytest.approx(vals[0, 0, 2], abs=1e-4)


def test_estimator_outputs_units_nan_outside_and_determinism(tmp_path):
    torch.manual_seed(0)
    model = GradNet(SMALL)
    path = save_weights(model, tmp_path / "w.pt", meta={"note": "test"})
    est = GradientEstimator(path)
    assert est.meta["note"] == "test"
    mask = _finger(100, 70)            # not multiples of 8
    img = np.random.default_rng(0).random((100, 70)).astype(np.float32)
    a, b = est.predict(img, mask), est.predict(img, mask)
    assert a.gradient.shape == (2, 100, 70) and a.orientation.shape == (100, 70)
    assert np.isnan(a.gradient[:, ~mask]).all() and np.isfinite(a.gradient[:, mask]).all()
    assert np.array_equal(a.gradient, b.gradient, equal_nan=True)
    assert np.array_equal(a.orientation, b.orientation, equal_nan=True)
    assert ((a.orientation[mask] >= 0) & (a.orientation[mask] < 180)).all()
    assert a.seconds > 0


def test_weights_errors_name_the_file(tmp_path):
    missing = tmp_path / "nope.pt"
    with pytest.raises(WeightsError, match="nope.pt.*not found"):
        load_weights(missing)
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    with pytest.raises(WeightsError, match="empty.pt.*empty"):
        load_weights(empty)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"this is not a torch file" * 10)
    with pytest.raises(WeightsError, match="corrupt.pt.*corrupt"):
        GradientEstimator(corrupt)
    good = save_weights(GradNet(SMALL), tmp_path / "good.pt")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(WeightsError, match="truncated.pt"):
        load_weights(truncated)
    other = tmp_path / "other.pt"
    torch.save({"hello": 1}, other)
    with pytest.raises(WeightsError, match="other.pt.*not a finger3d"):
        load_weights(other)
    assert WeightsError.exit_code == 8


def test_package_import_does_not_import_torch():
    code = ("import sys, finger3d, finger3d.network, finger3d.network.infer, "
            "finger3d.network.weights, finger3d.groundtruth, finger3d.evaluation.reconstruction; "
            "assert 'torch' not in sys.modules, 'torch was imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_cell_labels_average_doubled_angles():
    valid = np.ones((8, 16), bool)
    ori = np.zeros((8, 16))
    ori[:, :8] = np.where(np.arange(8) % 2, 178.0, 2.0)[None, :]
    c = cell_labels(valid, ori, np.full((8, 16), 10.0), np.zeros((2, 8, 16)))
    d = min(c["ori8"][0, 0], 180 - c["ori8"][0, 0])
    assert d < 0.01 and c["mask8"].all()


def test_patch_hflip_transforms_labels_consistently():
    s = _sample()
    aug = AugmentConfig(hflip_p=1.0, polarity_p=0.0, noise_sigma=(0, 0), blur_sigma=(0, 0),
                        contrast=(1, 1), gamma=(1, 1), brightness=0.0)
    x, lab = random_patch(s, 64, np.random.default_rng(0), aug)
    assert x.shape == (2, 64, 64) and lab["slope"].shape == (2, 8, 8)
    m = lab["mask"] > 0
    # slope x = (x - c) / r before the flip: after mirroring it must still grow to the right
    sx = np.where(m, lab["slope"][0], np.nan)
    cols = m.any(0)
    row = np.array([sx[m[:, j], j].mean() for j in np.nonzero(cols)[0]])
    ok = np.ones(len(row), bool)
    assert np.nanmean(np.diff(row[ok])) > 0
    assert np.allclose(lab["orientation"][m], 90.0)


def test_a_few_training_steps_reduce_the_loss_and_resume(tmp_path):
    samples = [_sample(i, finger=f"f{i}") for i in range(6)]
    cfg = TrainConfig(data="", out=str(tmp_path / "run"), widths=(4, 8, 8), head=8, patch=64,
                      batch_size=4, steps_per_epoch=15, epochs_front=1, epochs_side=1,
                      lr=3e-3, lr_side=3e-3, val_fraction=0.2, seed=3)
    meta = train(cfg, samples=samples, progress=False, log=lambda s: None)
    with open(tmp_path / "run" / "train_log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["epoch"]) for r in rows] == [1, 2] and [r["stage"] for r in rows] == ["1", "2"]
    assert {"ori_ce", "ori_coh", "ped_mse", "ped_smooth", "grad_mse", "grad_smooth",
            "val_slope_rmse"} <= set(rows[0])
    assert float(rows[1]["total"]) < float(rows[0]["total"])
    assert (tmp_path / "run" / "train_log.png").stat().st_size > 1000
    model, wmeta = load_weights(tmp_path / "run" / "gradnet.pt")
    assert wmeta["epochs_done"] == 2 and meta["n_val"] >= 1
    # resuming a finished run trains nothing more and gives the same weights
    cfg2 = TrainConfig(**{**cfg.__dict__, "epochs_side": 1})
    train(cfg2, samples=samples, progress=False, log=lambda s: None)
    model2, _ = load_weights(tmp_path / "run" / "gradnet.pt")
    for (k, a), (_, b) in zip(model.state_dict().items(), model2.state_dict().items()):
        assert torch.equal(a, b), k


def test_training_is_reproducible_with_a_seed(tmp_path):
    samples = [_sample(i, finger=f"f{i}") for i in range(3)]
    res = []
    for run in ("a", "b"):
        cfg = TrainConfig(data="", out=str(tmp_path / run), widths=(4, 8, 8), head=8, patch=64,
                          batch_size=2, steps_per_epoch=3, epochs_front=1, epochs_side=0,
                          val_fraction=0.0, seed=5, plot=False)
        train(cfg, samples=samples, progress=False, log=lambda s: None)
        res.append(load_weights(tmp_path / run / "gradnet.pt")[0].state_dict())
    for k in res[0]:
        assert torch.equal(res[0][k], res[1][k]), k


def test_generate_dataset_keeps_earlier_fingers_in_manifest(tmp_path, monkeypatch):
    """A run that adds fingers from ``start > 0`` keeps the fingers written before in
    ``manifest.csv`` (while it runs and after), and a finger already finished is not redone."""
    import json

    from finger3d.network import gen
    from finger3d.synth.dataset import done_marker, read_manifest

    def fake_finger(index: int) -> list[dict]:
        rows = [{"image": f"f{index}.png", "truth": f"f{index}.npz", "finger": index,
                 "capture": 0, "view": "front", "kind": "contactless"}]
        for r in rows:
            (tmp_path / r["image"]).write_bytes(b"x")
            (tmp_path / r["truth"]).write_bytes(b"x")
        (tmp_path / done_marker(index)).write_text(json.dumps(rows))
        return rows

    for i in (0, 1):
        fake_finger(i)
    seen: list[int] = []
    during: list[list[int]] = []

    class SerialPool:  # stands in for the process pool: runs the jobs here
        def __init__(self, *a): pass
        def __enter__(self): return self
        def __exit__(self, *a): return False
        def imap_unordered(self, fn, jobs):
            for job in jobs:
                seen.append(job[1])
                yield fake_finger(job[1])
                during.append(sorted(int(r["finger"])
                                     for r in read_manifest(tmp_path / "manifest.csv")))

    class Ctx:
        Pool = SerialPool

    monkeypatch.setattr("multiprocessing.get_context", lambda *_: Ctx)
    gen.generate_dataset(tmp_path, 2, seed=1, start=2, progress=False)
    assert seen == [2, 3]
    assert during == [[0, 1, 2], [0, 1, 2, 3]]
    assert sorted(int(r["finger"]) for r in read_manifest(tmp_path / "manifest.csv")) == [0, 1, 2, 3]


def test_init_starts_from_given_weights_and_rejects_another_spec(tmp_path):
    samples = [_sample(i, finger=f"f{i}") for i in range(3)]
    torch.manual_seed(11)
    start = GradNet(SMALL)
    save_weights(start, tmp_path / "start.pt")
    # learning rate 0: the convolution weights stay exactly the initial ones
    cfg = TrainConfig(data="", out=str(tmp_path / "ft"), widths=SMALL.widths, head=SMALL.head,
                      patch=64, batch_size=2, steps_per_epoch=1, epochs_front=1, epochs_side=0,
                      lr=0.0, val_fraction=0.0, seed=5, plot=False, init=str(tmp_path / "start.pt"))
    train(cfg, samples=samples, progress=False, log=lambda s: None)
    tuned = load_weights(tmp_path / "ft" / "gradnet.pt")[0].state_dict()
    convs = [k for k, v in start.state_dict().items() if k.endswith("weight") and v.ndim == 4]
    assert convs and all(torch.equal(start.state_dict()[k], tuned[k]) for k in convs)
    from finger3d.errors import ConfigError
    for change in ({"head": 4}, {"variant": "plain"}):   # narrower, or another structure
        bad = TrainConfig(**{**cfg.__dict__, "out": str(tmp_path / "bad"), **change})
        with pytest.raises(ConfigError, match="start.pt"):
            train(bad, samples=samples, progress=False, log=lambda s: None)


def _randomised(spec: ModelSpec, seed: int) -> GradNet:
    """A GradNet with random weights and batch-norm statistics (as after training)."""
    torch.manual_seed(seed)
    model = GradNet(spec)
    for mod in model.modules():
        if isinstance(mod, torch.nn.BatchNorm2d):
            mod.running_mean.normal_()
            mod.running_var.uniform_(0.5, 2.0)
            mod.weight.data.uniform_(0.5, 1.5)
            mod.bias.data.normal_(0.0, 0.1)
    for out in ("grad_out", "per_out"):
        if hasattr(model, out):
            torch.nn.init.normal_(getattr(model, out).weight, std=0.3)
    return model.eval()


@pytest.mark.parametrize("variant,prior", [("ours", False), ("parallel", False), ("plain", True)])
def test_widen_keeps_the_function(variant, prior):
    from finger3d.network.widen import widen

    narrow = _randomised(ModelSpec(variant=variant, widths=(4, 8, 8), head=8, prior=prior), 3)
    x = torch.randn(2, narrow.in_channels, 48, 48)
    x[:, 1] = torch.where(torch.rand(2, 48, 48) > 0.2, 1.0, -1.0)
    wide_spec = ModelSpec(variant=variant, widths=(6, 12, 16), head=12, prior=prior)
    exact = widen(narrow, wide_spec, noise=0.0).eval()
    assert count_parameters(exact) > count_parameters(narrow)
    noisy = widen(narrow, wide_spec, noise=0.01).eval()
    with torch.no_grad():
        a, b, c = narrow(x), exact(x), noisy(x)
    for key in a:
        assert torch.allclose(a[key], b[key], atol=1e-5), key
    change = float((a["slope"] - c["slope"]).abs().max())
    assert 0.0 < change < 0.05 * float(a["slope"].abs().max())   # the copies differ a little
    with pytest.raises(ValueError, match="narrow"):
        widen(exact, narrow.spec)


def test_init_from_narrower_weights_widens_them(tmp_path):
    samples = [_sample(i, finger=f"f{i}") for i in range(3)]
    start = _randomised(SMALL, 11)
    save_weights(start, tmp_path / "start.pt")
    cfg = TrainConfig(data="", out=str(tmp_path / "wide"), widths=(6, 12, 12), head=12,
                      patch=64, batch_size=2, steps_per_epoch=1, epochs_front=1, epochs_side=0,
                      lr=0.0, val_fraction=0.0, seed=5, plot=False, init=str(tmp_path / "start.pt"))
    train(cfg, samples=samples, progress=False, log=lambda s: None)
    wide = load_weights(tmp_path / "wide" / "gradnet.pt")[0].eval()
    assert wide.spec.widths == (6, 12, 12) and wide.spec.head == 12
    x = torch.randn(1, 2, 64, 64)
    x[:, 1] = 1.0
    with torch.no_grad():
        a, b = start(x)["slope"], wide(x)["slope"]
    # lr 0: only the widening's 1% noise (and batch-norm statistics of one step) separate them
    assert float((a - b).abs().max()) < 0.1 * float(a.abs().max())


def test_prior_input_starts_as_the_init_weights_and_learns(tmp_path):
    """--prior with --init from weights without it: the new weights start at zero, so the first
    model computes exactly the init model's output; training then changes only through them
    and the rest; init weights *with* the prior refuse a run without it."""
    from finger3d.errors import ConfigError
    from finger3d.network.infer import cells_to_pixels, prior_cells

    samples = [_sample(i, finger=f"f{i}") for i in range(3)]
    torch.manual_seed(11)
    start = GradNet(SMALL)
    save_weights(start, tmp_path / "start.pt")
    cfg = TrainConfig(data="", out=str(tmp_path / "ft"), widths=SMALL.widths, head=SMALL.head,
                      prior=True, patch=64, batch_size=2, steps_per_epoch=1, epochs_front=1,
                      epochs_side=0, lr=0.0, val_fraction=0.0, seed=5, plot=False,
                      init=str(tmp_path / "start.pt"))
    train(cfg, samples=samples, progress=False, log=lambda s: None)
    tuned, _ = load_weights(tmp_path / "ft" / "gradnet.pt")
    assert tuned.spec.prior and tuned.in_channels == 4
    s = samples[0]
    prior = cells_to_pixels(prior_cells(s.mask), s.mask.shape)
    assert prior.shape == (2,) + s.mask.shape and np.abs(prior).max() > 0.5
    img = s.image.astype(np.float32) / 255.0
    x2 = torch.from_numpy(network_input(img, s.mask))[None]
    x4 = torch.from_numpy(network_input(img, s.mask, prior))[None]
    start.eval(), tuned.eval()
    with torch.no_grad():
        a, b = start(x2)["slope"], tuned(x4)["slope"]
    assert torch.allclose(a, b, atol=1e-6)
    # the prior's slope across is antisymmetric about the finger's centre line: + on the right
    cols = np.nonzero(s.mask.any(0))[0]
    assert prior[0][:, cols[-3]].max() > 0 > prior[0][:, cols[2]].min()
    save_weights(tuned, tmp_path / "with_prior.pt")
    no_prior = TrainConfig(**{**cfg.__dict__, "out": str(tmp_path / "np"), "prior": False,
                              "init": str(tmp_path / "with_prior.pt")})
    with pytest.raises(ConfigError, match="--prior"):
        train(no_prior, samples=samples, progress=False, log=lambda s: None)


def test_patch_prior_channels_flip_with_the_image():
    s = _sample()
    aug = AugmentConfig(hflip_p=1.0, polarity_p=0.0, noise_sigma=(0, 0), blur_sigma=(0, 0),
                        contrast=(1, 1), gamma=(1, 1), brightness=0.0)
    x, lab = random_patch(s, 64, np.random.default_rng(0), aug, prior=True)
    assert x.shape == (4, 64, 64)
    # after the mirror the prior's gx must still have the label's sign (both flipped)
    m = (lab["mask"] > 0) & (np.abs(lab["slope"][0]) > 0.3)
    prior8 = x[2].reshape(8, 8, 8, 8).mean((1, 3))
    assert m.sum() > 4 and np.mean(np.sign(prior8[m]) == np.sign(lab["slope"][0][m])) > 0.9


def test_cache_name_follows_the_truth_file_and_the_preprocessing(tmp_path, monkeypatch):
    import dataclasses
    import os

    import finger3d.config as config
    from finger3d.network.train import cache_name

    src = tmp_path / "f_c0_front.npz"
    src.write_bytes(b"x")
    a = cache_name(tmp_path / "f_c0_front.png", src)
    assert a.startswith("f_c0_front-") and a == cache_name(tmp_path / "f_c0_front.png", src)
    os.utime(src, ns=(src.stat().st_atime_ns, src.stat().st_mtime_ns + 10 ** 9))
    b = cache_name(tmp_path / "f_c0_front.png", src)
    assert b != a
    changed = dataclasses.replace(config.network_frame_preprocess(), period_method="fourier")
    monkeypatch.setattr(config, "network_frame_preprocess", lambda: changed)
    assert cache_name(tmp_path / "f_c0_front.png", src) != b
