"""The whole-finger refiner: inputs, mirror symmetry, identity at start, training, storage."""
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from finger3d.errors import WeightsError
from finger3d.network.infer import GradientEstimator
from finger3d.network.model import GradNet, ModelSpec
from finger3d.network.refine import (MIRROR_SIGN, N_INPUTS, Refiner, RefinerSpec,
                                     RefinerTrainConfig, cell_depth, mean_gy_correction, mirror,
                                     refine_slope,
                                     refiner_input, refiner_loss, stack_padded,
                                     train_refiner)
from finger3d.network.weights import load_refiner, load_weights, save_weights

SMALL = ModelSpec(widths=(4, 8, 8), head=8)


def _cells(seed=0, h=24, w=14):
    """A finger-like 1/8 mask and random network cells on it."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    mask8 = ((xx - (w - 1) / 2) / (w * 0.45)) ** 2 + ((yy - h * 0.55) / (h * 0.45)) ** 2 < 1
    ang = rng.uniform(0, 2 * np.pi, (h, w))
    return dict(mask8=mask8, slope=rng.normal(0, 0.5, (2, h, w)).astype(np.float32),
                vector=(0.004 * np.stack([np.cos(ang), np.sin(ang)])).astype(np.float32),
                period=rng.uniform(8, 12, (h, w)).astype(np.float32),
                prior=rng.normal(0, 1, (2, h, w)).astype(np.float32))


def _mirrored(c):
    """The cells of the left-right mirrored capture: gx, sin 2t (t -> 180 - t) and the
    prior's gx flip sign."""
    sign = np.array([-1, 1], np.float32)[:, None, None]
    return dict(mask8=c["mask8"][:, ::-1], slope=c["slope"][:, :, ::-1] * sign,
                vector=c["vector"][:, :, ::-1] * -sign, period=c["period"][:, ::-1],
                prior=c["prior"][:, :, ::-1] * sign)


def test_input_is_zero_outside_the_mask_and_mirrors_with_the_capture():
    c = _cells()
    x = refiner_input(**c)
    assert x.shape == (N_INPUTS,) + c["mask8"].shape and x.dtype == np.float32
    assert (x[:-1, ~c["mask8"]] == 0).all()
    assert set(np.unique(x[-1])) == {-1.0, 1.0}
    # the mask is symmetric, so mirroring the capture = mirroring its input with MIRROR_SIGN
    assert np.array_equal(c["mask8"], c["mask8"][:, ::-1])
    np.testing.assert_allclose(refiner_input(**_mirrored(c)),
                               x[:, :, ::-1] * MIRROR_SIGN[:, None, None], atol=1e-6)
    t, m = c["slope"], c["mask8"].astype(np.float32)
    xm, tm, mm = mirror(x, t, m)
    np.testing.assert_array_equal(tm[0], -t[0][:, ::-1])
    np.testing.assert_array_equal(mm, m[:, ::-1])


def test_untrained_refiner_is_the_identity_inside_the_mask():
    torch.manual_seed(0)
    c = _cells()
    x = torch.from_numpy(refiner_input(**c))[None]
    out = Refiner()(x)[0].detach().numpy()
    np.testing.assert_array_equal(out[:, c["mask8"]], c["slope"][:, c["mask8"]])
    assert (out[:, ~c["mask8"]] == 0).all()


def test_mirror_averaged_refinement_mirrors_with_the_capture():
    """A trained (non-zero) refiner on the mirrored capture gives exactly the mirrored slope
    with ``mirror_average``; a single pass does not (the network is not symmetric)."""
    torch.manual_seed(0)
    model = Refiner()
    torch.nn.init.normal_(model.out.weight, std=0.1)
    c = _cells()
    cells, cells_m = ({k: v for k, v in d.items() if k != "prior"} for d in (c, _mirrored(c)))
    sign = np.array([-1, 1], np.float32)[:, None, None]
    both = refine_slope(model, cells, c["prior"], mirror_average=True)
    both_m = refine_slope(model, cells_m, _mirrored(c)["prior"], mirror_average=True)
    np.testing.assert_allclose(both_m, both[:, :, ::-1] * sign, atol=1e-5)
    single = refine_slope(model, cells, c["prior"])                # the pipeline's single pass
    single_m = refine_slope(model, cells_m, _mirrored(c)["prior"])
    assert np.abs(single_m - single[:, :, ::-1] * sign).max() > 1e-3
    assert np.abs(both - single).max() > 1e-3       # the refinement itself is not the identity
    assert (both[:, ~c["mask8"]] == 0).all()


def test_only_the_weighted_mean_of_the_gy_correction_is_kept():
    """gx as refined; gy = the network's + one shift, the exp(-|slope|)-weighted mean of the
    refiner's change, so a steep rim's change counts less than the flat middle's."""
    c = _cells()
    inside = c["mask8"]
    network = c["slope"] * inside
    network[:, :, :3] = 3.0 * inside[:, :3]        # a steep left rim
    refined = network + np.stack([0.3 * inside, np.where(np.arange(14) < 3, 1.0, 0.1)
                                  * inside]).astype(np.float32)
    out = mean_gy_correction(network, refined, inside)
    np.testing.assert_array_equal(out[0], refined[0])
    shift = (out[1] - network[1])[inside]
    plain_mean = (refined[1] - network[1])[inside].mean()
    assert np.ptp(shift) < 1e-6 and 0.1 < shift[0] < 0.1 + 0.5 * (plain_mean - 0.1)
    assert (out[:, ~inside] == 0).all()
    model = Refiner(RefinerSpec(width=8))
    torch.nn.init.normal_(model.out.weight, std=0.1)
    full = refine_slope(model, c, c["prior"])
    kept = refine_slope(model, c, c["prior"], gy_mean_only=True)
    np.testing.assert_allclose(kept, mean_gy_correction(c["slope"], full, inside), atol=1e-6)


def test_padding_is_outside_the_finger():
    x = refiner_input(**_cells())
    batch = stack_padded([x], (32, 16))
    assert batch.shape == (1, N_INPUTS, 32, 16)
    assert (batch[0, -1, 24:] == -1).all() and (batch[0, -1, :, 14:] == -1).all()
    assert (batch[0, :-1, 24:] == 0).all()


def test_mean_term_weighs_a_whole_finger_offset():
    c = _cells()
    m = torch.from_numpy(c["mask8"].astype(np.float32))[None]
    t = torch.from_numpy(c["slope"])[None] * m
    offset, noise = t + 0.1 * m, t.clone()
    rng = np.random.default_rng(1)
    signs = torch.from_numpy(rng.choice([-1.0, 1.0], t.shape).astype(np.float32))
    noise += 0.1 * signs * m        # same cell MSE, (almost) no finger-mean error
    lo, mse_o = refiner_loss(offset, t, m, 10.0)
    ln, mse_n = refiner_loss(noise, t, m, 10.0)
    assert abs(mse_o - mse_n) < 1e-6 and lo > ln
    assert refiner_loss(t, t, m, 10.0)[0] == 0


def _dense_depth(slope, mask):
    """Reference least squares: one equation per edge of two mask cells, dense solve."""
    idx = -np.ones(mask.shape, int)
    idx[mask] = np.arange(mask.sum())
    rows, rhs = [], []
    for dy, dx, c in ((0, 1, 0), (1, 0, 1)):
        h, w = mask.shape
        both = mask[:h - dy, :w - dx] & mask[dy:, dx:]
        i, j = idx[:h - dy, :w - dx][both], idx[dy:, dx:][both]
        g = np.zeros((len(i), mask.sum()))
        g[np.arange(len(i)), j], g[np.arange(len(i)), i] = 1, -1
        rows.append(g)
        rhs.append(0.5 * (slope[c][:h - dy, :w - dx][both] + slope[c][dy:, dx:][both]))
    phi = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    out = np.zeros(mask.shape)
    out[mask] = phi - phi.mean()
    return out


def test_cell_depth_is_the_least_squares_depth_of_the_slopes():
    c = _cells(h=30, w=18)
    mask = c["mask8"].copy()
    mask[12:15, 6:9] = False                      # a hole: the solve must follow the mask
    m = torch.from_numpy(mask.astype(np.float32))[None]
    yy, xx = np.mgrid[:30, :18].astype(np.float32)
    plane = np.stack([np.full_like(xx, 0.2), np.full_like(xx, -0.1)])
    d = cell_depth(torch.from_numpy(plane)[None] * m, m)[0].numpy()
    want = 0.2 * xx - 0.1 * yy
    want = np.where(mask, want - want[mask].mean(), 0)
    assert np.abs(d - want).max() < 1e-3          # a constant slope integrates to a plane
    rough = c["slope"] * mask
    d = cell_depth(torch.from_numpy(rough)[None] * m, m)[0].numpy()
    ref = _dense_depth(rough, mask)
    assert np.sqrt(((d - ref)[mask] ** 2).mean()) < 0.01 * np.sqrt((ref[mask] ** 2).mean())
    assert (d[~mask] == 0).all()


def test_depth_term_weighs_smooth_errors_over_rough_ones():
    """Two errors with the same cell MSE: a smooth bend integrates to a large depth error, a
    checkerboard to almost none; only the depth term tells them apart."""
    c = _cells()
    m = torch.from_numpy(c["mask8"].astype(np.float32))[None]
    t = torch.from_numpy(c["slope"])[None] * m
    h, w = c["mask8"].shape
    yy, xx = np.mgrid[:h, :w]
    bend = np.stack([np.zeros((h, w)), np.where(yy < h * 0.55, 0.1, -0.1)]).astype(np.float32)
    checker = np.stack([np.zeros((h, w)), 0.1 * (-1.0) ** (xx + yy)]).astype(np.float32)
    smooth, rough = t + torch.from_numpy(bend) * m, t + torch.from_numpy(checker) * m
    assert abs(refiner_loss(smooth, t, m, 0.0)[0] - refiner_loss(rough, t, m, 0.0)[0]) < 1e-6
    ls, mse_s = refiner_loss(smooth, t, m, 0.0, 1.0)
    lr, mse_r = refiner_loss(rough, t, m, 0.0, 1.0)
    depth_s, depth_r = ls - mse_s, lr - mse_r     # the depth terms, cell units squared
    assert depth_s > 0.05 and depth_r < 0.05 * depth_s
    assert refiner_loss(t, t, m, 10.0, 1.0)[0] == 0


def _slant_examples():
    """Targets = network slope + a slant whose sign is that of the ridge period's trend across
    the finger (least compressed on the side facing the camera): a cue of the whole finger."""
    rng = np.random.default_rng(0)
    inputs, targets, masks = [], [], []
    for k in range(48):
        c = _cells(k)
        h, w = c["mask8"].shape
        side = rng.choice([-1, 0, 1])
        across = np.arange(w) - (w - 1) / 2
        c["period"] = np.repeat((10 * np.exp(0.1 * side * across))[None], h, 0).astype(np.float32)
        target = c["slope"].copy()
        target[0] += 0.6 * side
        inputs.append(refiner_input(**c))
        targets.append(target * c["mask8"])
        masks.append(c["mask8"].astype(np.float32))
    return inputs, targets, masks, np.arange(48) >= 40


@pytest.mark.parametrize("ema", [0.0, 0.9])
def test_training_learns_a_missing_slant_of_side_views(ema):
    cfg = RefinerTrainConfig(steps=150, batch_size=8, width=8, lr=3e-3, ema=ema)
    model, rows = train_refiner(*_slant_examples(), cfg, log=lambda s: None)
    assert rows[-1]["step"] == 150
    assert rows[-1]["val_loss"] < 0.5 * rows[-1]["network_val_loss"]
    assert rows[-1]["val_depth_mm"] < 0.7 * rows[-1]["network_val_depth_mm"]


def test_weight_average_is_what_training_returns():
    """With a decay of almost 1 the average stays at the start (the identity: output layer 0)
    while the weights trained move."""
    cfg = RefinerTrainConfig(steps=20, batch_size=8, width=8, lr=3e-3, ema=1 - 1e-9)
    model, rows = train_refiner(*_slant_examples(), cfg, log=lambda s: None)
    assert float(model.out.weight.detach().abs().max()) < 1e-6
    assert abs(rows[-1]["val_loss"] - rows[-1]["network_val_loss"]) < 1e-6
    moved, _ = train_refiner(*_slant_examples(), RefinerTrainConfig(steps=20, batch_size=8,
                             width=8, lr=3e-3), log=lambda s: None)
    assert float(moved.out.weight.detach().abs().max()) > 1e-3


def test_refiner_is_stored_with_the_weights_and_used_by_the_estimator(tmp_path):
    torch.manual_seed(0)
    net = GradNet(SMALL)
    refiner = Refiner(RefinerSpec(width=8))
    torch.nn.init.normal_(refiner.out.weight, std=0.1)
    plain = save_weights(net, tmp_path / "plain.pt")
    both = save_weights(net, tmp_path / "both.pt", refiner=refiner, refiner_meta={"steps": 3})
    assert load_refiner(plain) == (None, {})
    loaded, meta = load_refiner(both)
    assert meta == {"steps": 3} and loaded.spec == RefinerSpec(width=8)
    for k, v in refiner.state_dict().items():
        assert torch.equal(loaded.state_dict()[k], v)
    assert load_weights(both)[0].spec == SMALL      # the network part reads as before
    c = _cells()
    mask = np.kron(c["mask8"], np.ones((8, 8), bool))
    img = np.random.default_rng(0).random(mask.shape).astype(np.float32)
    refined = GradientEstimator(both).predict_cells(img, mask)
    alone = GradientEstimator(both, refine=False).predict_cells(img, mask)
    assert "network_slope" not in alone
    np.testing.assert_array_equal(refined["network_slope"], alone["slope"])
    assert not np.allclose(refined["slope"], alone["slope"])
    np.testing.assert_array_equal(
        GradientEstimator(plain).predict_cells(img, mask)["slope"], alone["slope"])


def test_a_refiner_that_does_not_fit_names_the_file(tmp_path):
    path = save_weights(GradNet(SMALL), tmp_path / "bad.pt", refiner=Refiner(RefinerSpec(width=8)))
    payload = torch.load(path, weights_only=True)
    payload["refiner"]["spec"]["width"] = 16
    torch.save(payload, path)
    with pytest.raises(WeightsError, match="bad.pt.*refiner"):
        GradientEstimator(path)
    GradientEstimator(path, refine=False)           # the network alone still loads


def test_train_refiner_command_stores_the_refiner_with_the_network(tmp_path):
    """`finger3d train-refiner` on the bundled samples (finger 2 is held out by the default
    split), a few steps: the output holds the same network plus a refiner and a log."""
    import shutil
    from pathlib import Path

    from finger3d.cli import main

    samples = Path(__file__).resolve().parent.parent / "assets" / "samples"
    data = tmp_path / "data"
    shutil.copytree(samples, data, ignore=shutil.ignore_patterns(".gradnet-cache"))
    torch.manual_seed(0)
    weights = save_weights(GradNet(SMALL), tmp_path / "net.pt", meta={"note": "small"})
    out = tmp_path / "run"
    rc = main(["train-refiner", "--data", str(data), "--weights", str(weights), "--out", str(out),
               "--steps", "3", "--copies", "2", "--batch", "2", "--width", "8"])
    assert rc == 0
    net, meta = load_weights(out / "gradnet.pt")
    assert meta == {"note": "small"}
    for k, v in load_weights(weights)[0].state_dict().items():
        assert torch.equal(net.state_dict()[k], v)
    refiner, rmeta = load_refiner(out / "gradnet.pt")
    assert refiner.spec.width == 8 and rmeta["examples"] == 18 and rmeta["copies"] == 2
    log = (out / "refiner_log.csv").read_text().splitlines()
    assert log[0].startswith("step,") and len(log) == 3      # steps 1 and 3


def test_train_refiner_command_keeps_the_seed_with_the_lowest_held_out_depth(tmp_path):
    """`--seed 0 1 2`: one refiner per seed on the same examples, seeds.csv lists each seed's
    held-out depth error and the kept one is the lowest; the stored refiner is that seed's."""
    import csv
    import json
    import shutil
    from pathlib import Path

    from finger3d.cli import main

    samples = Path(__file__).resolve().parent.parent / "assets" / "samples"
    data = tmp_path / "data"
    shutil.copytree(samples, data, ignore=shutil.ignore_patterns(".gradnet-cache"))
    torch.manual_seed(0)
    weights = save_weights(GradNet(SMALL), tmp_path / "net.pt", meta={"note": "small"})
    out = tmp_path / "run"
    rc = main(["train-refiner", "--data", str(data), "--weights", str(weights), "--out", str(out),
               "--steps", "3", "--copies", "1", "--batch", "2", "--width", "8", "--lr", "0.05",
               "--seed", "0", "1", "2"])
    assert rc == 0
    rows = list(csv.DictReader(open(out / "seeds.csv")))
    assert [int(r["seed"]) for r in rows] == [0, 1, 2]
    depths = [float(r["val_depth_mm"]) for r in rows]
    assert len(set(depths)) > 1                      # the seeds did train differently
    kept = [int(r["seed"]) for r in rows if r["kept"] == "1"]
    assert kept == [int(rows[int(np.argmin(depths))]["seed"])]
    meta = json.loads((out / "refiner_config.json").read_text())
    assert meta["train_config"]["seed"] == kept[0] and meta["seeds_tried"] == [0, 1, 2]
    log = list(csv.DictReader(open(out / "refiner_log.csv")))
    assert abs(float(log[-1]["val_depth_mm"]) - min(depths)) < 1e-3
    assert load_refiner(out / "gradnet.pt")[1]["train_config"]["seed"] == kept[0]


def test_train_refiner_refuses_the_plain_variant(tmp_path, capsys):
    from finger3d.cli import main

    weights = save_weights(GradNet(ModelSpec(variant="plain", widths=(4, 8, 8), head=8)),
                           tmp_path / "plain.pt")
    rc = main(["train-refiner", "--data", str(tmp_path), "--weights", str(weights),
               "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert rc != 0 and "plain.pt" in err and "plain" in err and len(err.strip().splitlines()) == 1
