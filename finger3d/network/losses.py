"""Training losses of paper section 3.2.2 (eqs. 2-6), on 1/8-resolution maps.

All maps are torch tensors at the network's output resolution. Masks are (B, h, w) float
(1 inside the finger). Units: orientation deg, period preprocessed px, slope dimensionless
(gradient / PIXEL_MM; see ``LossConfig.sigma``).

The leading minus signs of eqs. 3 and 4 in the paper are typesetting slips (a loss that
rewards error); the terms are implemented as positive errors. The smoothness terms are
the squared forward differences of the prediction, averaged over cell pairs that both lie in
the mask; for the gradient the pairs carry the same weight w as the data term, so that the
ratio smoothness / data (a smoothing length of about one cell for gamma = 1) is the same at
the centre and at the border.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

EPS = 1e-6


@dataclass(frozen=True)
class LossConfig:
    """Paper Table 'Parameters used in loss function'.

    ``sigma`` is the weight kernel of eq. 6 in the unit of the gradient the network regresses:
    the dimensionless slope (mm / mm), i.e. gradient in mm per preprocessed px / 0.05.
    """

    alpha: float = 1.0      # coherence weight (eq. 2)
    beta: float = 1.0       # period smoothness (eq. 3)
    gamma: float = 1.0      # gradient smoothness (eq. 4)
    sigma: float = 0.5      # eq. 5, slope units
    lambda_ori: float = 1.0
    lambda_ped: float = 20.0
    lambda_grad: float = 100.0
    label_sigma_deg: float = 3.0  # width of the Gaussian orientation label (FingerNet style)
    lowfreq: float = 0.0    # weight (inside L_grad) of the slope error averaged over 4x4 cells
    lowfreq_cells: int = 4  # ... (32 px): the part of the error that integrates into depth


def orientation_labels(target_deg: torch.Tensor, n: int = 180, sigma_deg: float = 3.0) -> torch.Tensor:
    """Soft one-hot labels o* (B, n, h, w): a circular (period 180 deg) Gaussian per cell.

    The peak is 1 at the bin nearest the true angle; ``sigma_deg <= 0`` gives a hard one-hot.
    """
    bins = torch.arange(n, dtype=target_deg.dtype, device=target_deg.device) * (180.0 / n)
    d = torch.remainder(target_deg.unsqueeze(1) - bins.view(1, n, 1, 1) + 90.0, 180.0) - 90.0
    if sigma_deg <= 0:
        idx = torch.remainder(torch.round(target_deg * n / 180.0), n).long()
        return F.one_hot(idx, n).permute(0, 3, 1, 2).to(target_deg.dtype)
    return torch.exp(-0.5 * (d / sigma_deg) ** 2)


def _masked_mean(x: torch.Tensor, m: torch.Tensor) -> torch.Tensor:
    return (x * m).sum() / m.sum().clamp_min(EPS)


def _pair_diffs(p: torch.Tensor, m: torch.Tensor, w: torch.Tensor | None = None) -> torch.Tensor:
    """Mean over in-mask neighbour pairs of the squared forward differences, summed over channels.

    ``p`` (B, C, h, w), ``m`` (B, h, w), optional per-cell weight ``w`` (B, h, w) (pair weight =
    mean of the two cells)."""
    wt = m if w is None else m * w
    dx = ((p[..., :, 1:] - p[..., :, :-1]) ** 2).sum(1)
    dy = ((p[..., 1:, :] - p[..., :-1, :]) ** 2).sum(1)
    mx = m[..., :, 1:] * m[..., :, :-1] * 0.5 * (wt[..., :, 1:] + wt[..., :, :-1])
    my = m[..., 1:, :] * m[..., :-1, :] * 0.5 * (wt[..., 1:, :] + wt[..., :-1, :])
    return ((dx * mx).sum() + (dy * my).sum()) / (mx.sum() + my.sum()).clamp_min(EPS)


def coherence_loss(prob: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Eq. 2, second part: |M| / sum_M (||box(d)|| / box(||d||)) - 1, with a 3x3 box of ones.

    0 when the doubled-angle vectors of every 3x3 neighbourhood agree, > 0 otherwise."""
    from .model import orientation_vector

    vec = orientation_vector(prob) * mask.unsqueeze(1)
    ones = torch.ones(2, 1, 3, 3, dtype=vec.dtype, device=vec.device)
    vbar = F.conv2d(vec, ones, padding=1, groups=2)
    mag = torch.sqrt((vec ** 2).sum(1, keepdim=True) + EPS ** 2)
    magbar = F.conv2d(mag, ones[:1], padding=1)
    coh = torch.sqrt((vbar ** 2).sum(1) + EPS ** 2) / magbar[:, 0].clamp_min(EPS)
    return mask.sum() / (coh * mask).sum().clamp_min(EPS) - 1.0


def orientation_loss(prob: torch.Tensor, target_deg: torch.Tensor, mask: torch.Tensor,
                     cfg: LossConfig = LossConfig()) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 2: (binary cross-entropy summed over the N classes, masked mean; alpha * coherence)."""
    lab = orientation_labels(target_deg, prob.shape[1], cfg.label_sigma_deg)
    p = prob.clamp(EPS, 1.0 - EPS)
    bce = -(lab * torch.log(p) + (1.0 - lab) * torch.log(1.0 - p)).sum(1)
    return _masked_mean(bce, mask), cfg.alpha * coherence_loss(prob, mask)


def period_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                cfg: LossConfig = LossConfig()) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 3: (masked MSE of the period in px^2; beta * squared-difference smoothness)."""
    mse = _masked_mean((pred[:, 0] - target) ** 2, mask)
    return mse, cfg.beta * _pair_diffs(pred, mask)


def gradient_weight(target: torch.Tensor, sigma: float) -> torch.Tensor:
    """Eq. 5: w = exp(-||g*|| / sigma), (B, h, w); small where the true slope is steep."""
    return torch.exp(-torch.sqrt((target ** 2).sum(1)) / sigma)


def gradient_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                  cfg: LossConfig = LossConfig()) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 4: (w-weighted MSE of the slope; gamma * w-weighted smoothness)."""
    w = gradient_weight(target, cfg.sigma)
    err = ((pred - target) ** 2).sum(1)
    data = (err * w * mask).sum() / (w * mask).sum().clamp_min(EPS)
    return data, cfg.gamma * _pair_diffs(pred, mask, w)


def lowfreq_gradient_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                          cells: int = 4) -> torch.Tensor:
    """Squared norm of the slope error averaged over ``cells`` x ``cells`` blocks of labelled
    cells, mean over the blocks weighted by their labelled share. Errors of one sign over a
    region integrate into depth; independent cell errors largely cancel, so this term weighs
    the first and not the second (0 for a perfect prediction)."""
    m = mask.unsqueeze(1)
    num = F.avg_pool2d((pred - target) * m, cells, ceil_mode=True)
    den = F.avg_pool2d(m, cells, ceil_mode=True)
    err = ((num / den.clamp_min(EPS)) ** 2).sum(1)
    return (err * den[:, 0]).sum() / den.sum().clamp_min(EPS)


def total_loss(out: dict[str, torch.Tensor], labels: dict[str, torch.Tensor],
               cfg: LossConfig = LossConfig()) -> tuple[torch.Tensor, dict[str, float]]:
    """Eq. 6: lambda1 L_ori + lambda2 L_ped + lambda3 L_grad.

    ``out`` from ``GradNet.forward``; ``labels`` with ``mask`` (B,h,w), ``orientation`` deg
    (B,h,w), ``period`` px (B,h,w), ``slope`` (B,2,h,w). Returns the loss and every term as
    a float (keys ``ori_ce ori_coh ped_mse ped_smooth grad_mse grad_smooth total``).
    """
    m = labels["mask"] * out["mask"][:, 0]
    terms: dict[str, torch.Tensor] = {}
    total = torch.zeros((), dtype=out["slope"].dtype)
    if "orientation" in out:
        ce, coh = orientation_loss(out["orientation"], labels["orientation"], m, cfg)
        mse, sm = period_loss(out["period"], labels["period"], m, cfg)
        terms.update(ori_ce=ce, ori_coh=coh, ped_mse=mse, ped_smooth=sm)
        total = total + cfg.lambda_ori * (ce + coh) + cfg.lambda_ped * (mse + sm)
    gm, gs = gradient_loss(out["slope"], labels["slope"], m, cfg)
    terms.update(grad_mse=gm, grad_smooth=gs)
    total = total + cfg.lambda_grad * (gm + gs)
    if cfg.lowfreq > 0:
        lf = lowfreq_gradient_loss(out["slope"], labels["slope"], m, cfg.lowfreq_cells)
        terms["grad_lowfreq"] = lf
        total = total + cfg.lambda_grad * cfg.lowfreq * lf
    terms["total"] = total
    return total, {k: float(v.detach()) for k, v in terms.items()}
