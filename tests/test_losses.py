"""Unit tests of the paper's losses (eqs. 2-6) on small hand-made tensors."""
import math

import pytest

torch = pytest.importorskip("torch")

from finger3d.network.losses import (LossConfig, coherence_loss, gradient_loss, gradient_weight,
                                     orientation_labels, orientation_loss, period_loss, total_loss)


def _onehot_prob(deg: float, shape=(1, 6, 6), n=180):
    p = torch.zeros((shape[0], n) + shape[1:])
    p[:, int(round(deg)) % n] = 1.0
    return p


def test_orientation_hard_labels_perfect_prediction_is_zero_and_minimum():
    cfg = LossConfig(label_sigma_deg=0.0)
    target = torch.full((1, 6, 6), 30.0)
    mask = torch.ones(1, 6, 6)
    ce, coh = orientation_loss(_onehot_prob(30.0), target, mask, cfg)
    assert float(ce) < 1e-3 and float(coh) < 1e-4
    for wrong in (29.0, 60.0, 120.0):
        ce_w, _ = orientation_loss(_onehot_prob(wrong), target, mask, cfg)
        assert float(ce_w) > float(ce) + 1.0


def test_orientation_soft_labels_minimum_at_true_angle_with_wraparound():
    target = torch.full((1, 4, 4), 178.0)
    mask = torch.ones(1, 4, 4)
    lab = orientation_labels(target, 180, 3.0)
    assert lab[0, 178, 0, 0] == pytest.approx(1.0)
    assert lab[0, 1, 0, 0] == pytest.approx(math.exp(-0.5 * (3 / 3) ** 2), rel=1e-5)  # wraps
    losses = {}
    for shift in (-10, -3, 0, 3, 10):
        p = torch.roll(lab, shift, dims=1)
        p = p / p.sum(1, keepdim=True)
        losses[shift] = float(orientation_loss(p, target, mask)[0])
    assert min(losses, key=losses.get) == 0
    assert losses[10] > losses[3] > losses[0]


def test_coherence_zero_for_constant_field_positive_for_random():
    mask = torch.ones(1, 8, 8)
    assert float(coherence_loss(_onehot_prob(45.0, (1, 8, 8)), mask)) == pytest.approx(0.0, abs=1e-4)
    g = torch.Generator().manual_seed(0)
    rnd = torch.softmax(torch.randn(1, 180, 8, 8, generator=g) * 20, 1)
    assert float(coherence_loss(rnd, mask)) > 0.3
    # 0 and 179 deg are nearly the same orientation: a field alternating between them is coherent
    alt = _onehot_prob(0.0, (1, 8, 8))
    alt[..., ::2] = _onehot_prob(179.0, (1, 8, 4))
    assert float(coherence_loss(alt, mask)) < 0.01


def test_period_loss_perfect_constant_prediction_is_zero_and_smoothness_penalises_noise():
    mask = torch.ones(1, 6, 6)
    target = torch.full((1, 6, 6), 9.0)
    mse, sm = period_loss(target[:, None].clone(), target, mask)
    assert float(mse) == 0.0 and float(sm) == 0.0
    noisy = target[:, None] + torch.tensor([[0.5, -0.5] * 3] * 6)[None, None]
    mse2, sm2 = period_loss(noisy, target, mask)
    assert float(mse2) == pytest.approx(0.25) and float(sm2) == pytest.approx(0.5, rel=1e-5)
    # cells outside the mask do not count
    mask_half = mask.clone()
    mask_half[..., 3:] = 0
    bad = target[:, None].clone()
    bad[..., 3:] = 100.0
    assert float(period_loss(bad, target, mask_half)[0]) == 0.0
    assert float(period_loss(bad, target, mask_half)[1]) == 0.0


def test_gradient_weight_is_paper_eq5():
    g = torch.tensor([[[[0.0, 0.5, 1.0]]], [[[0.0, 0.0, 0.0]]]]).permute(1, 0, 2, 3)  # (1,2,1,3)
    w = gradient_weight(g, 0.5)
    assert torch.allclose(w[0, 0], torch.tensor([1.0, math.exp(-1), math.exp(-2)]), atol=1e-6)


def test_gradient_weight_makes_steep_errors_count_less():
    """Paper: larger |g*| gets a smaller weight, so the flat centre is not drowned by the border."""
    mask = torch.ones(1, 1, 2)
    target = torch.tensor([0.0, 2.0]).view(1, 1, 1, 2).repeat(1, 2, 1, 1) / math.sqrt(2)
    err_at_flat = target.clone()
    err_at_flat[0, 0, 0, 0] += 0.1
    err_at_steep = target.clone()
    err_at_steep[0, 0, 0, 1] += 0.1
    lf = float(gradient_loss(err_at_flat, target, mask)[0])
    ls = float(gradient_loss(err_at_steep, target, mask)[0])
    assert lf > 20 * ls
    # unweighted limit (sigma -> inf): the two errors count the same
    cfg = LossConfig(sigma=1e9)
    assert float(gradient_loss(err_at_flat, target, mask, cfg)[0]) == pytest.approx(
        float(gradient_loss(err_at_steep, target, mask, cfg)[0]), rel=1e-5)


def test_total_loss_minimum_at_perfect_prediction_and_paper_lambdas():
    mask = torch.ones(1, 6, 6)
    labels = {"mask": mask, "orientation": torch.full((1, 6, 6), 80.0),
              "period": torch.full((1, 6, 6), 10.0),
              "slope": torch.full((1, 2, 6, 6), 0.2)}
    cfg = LossConfig(label_sigma_deg=0.0)
    perfect = {"mask": mask[:, None], "orientation": _onehot_prob(80.0),
               "period": labels["period"][:, None].clone(), "slope": labels["slope"].clone()}
    l0, t0 = total_loss(perfect, labels, cfg)
    assert float(l0) < 1e-2
    assert (cfg.alpha, cfg.beta, cfg.gamma, cfg.sigma) == (1, 1, 1, 0.5)
    assert (cfg.lambda_ori, cfg.lambda_ped, cfg.lambda_grad) == (1, 20, 100)
    g = torch.Generator().manual_seed(1)
    for key in ("period", "slope"):
        worse = dict(perfect)
        worse[key] = perfect[key] + 0.05 * torch.randn(perfect[key].shape, generator=g)
        l1, t1 = total_loss(worse, labels, cfg)
        assert float(l1) > float(l0)
    # the terms are weighted by the lambdas
    worse = dict(perfect)
    worse["slope"] = perfect["slope"] + 0.1
    l2, t2 = total_loss(worse, labels, cfg)
    assert float(l2) == pytest.approx(t2["ori_ce"] + t2["ori_coh"] + 20 * (t2["ped_mse"] + t2["ped_smooth"])
                                      + 100 * (t2["grad_mse"] + t2["grad_smooth"]), rel=1e-5)
    assert t2["grad_mse"] == pytest.approx(2 * 0.1 ** 2, rel=1e-4)


def test_plain_variant_has_gradient_terms_only():
    mask = torch.ones(1, 4, 4)
    labels = {"mask": mask, "orientation": torch.zeros(1, 4, 4), "period": torch.full((1, 4, 4), 10.0),
              "slope": torch.zeros(1, 2, 4, 4)}
    _, terms = total_loss({"mask": mask[:, None], "slope": torch.ones(1, 2, 4, 4)}, labels)
    assert set(terms) == {"grad_mse", "grad_smooth", "total"}
    assert terms["total"] == pytest.approx(100 * 2.0)


def test_lowfreq_term_weighs_regional_bias_not_cell_noise():
    from finger3d.network.losses import lowfreq_gradient_loss, total_loss

    torch.manual_seed(0)
    target = torch.randn(2, 2, 8, 8)
    mask = torch.ones(2, 8, 8)
    assert float(lowfreq_gradient_loss(target, target, mask)) == 0.0
    bias = lowfreq_gradient_loss(target + 0.3, target, mask)            # one sign everywhere
    sign = torch.tensor([[1.0, -1.0], [-1.0, 1.0]]).repeat(4, 4)        # checkerboard +-0.3
    noise = lowfreq_gradient_loss(target + 0.3 * sign, target, mask)
    assert abs(float(bias) - 2 * 0.09) < 1e-5 and float(noise) < 1e-9   # both channels
    # in the total only when asked for
    out = {"mask": torch.ones(2, 1, 8, 8), "slope": target + 0.3}
    lab = {"mask": mask, "slope": target}
    base, t0 = total_loss(out, lab, LossConfig())
    more, t1 = total_loss(out, lab, LossConfig(lowfreq=2.0))
    assert "grad_lowfreq" not in t0 and abs(t1["grad_lowfreq"] - 0.18) < 1e-5
    assert abs(float(more - base) - 100.0 * 2.0 * 0.18) < 1e-3
