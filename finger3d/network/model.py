"""The multi-task gradient-estimation network of paper section 3.2 (FingerNet-inspired).

Input: a batch ``(B, 2, H, W)`` float32 in the preprocessed frame: channel 0 is the enhanced
image normalised to zero mean / unit std inside the mask (0 outside), channel 1 is the mask
coded +1 inside the finger and -1 outside (so zero padding at a patch border reads as
"unknown", not as "background"). H and W must be multiples of 8. With ``ModelSpec.prior``
two more channels carry the ellipse-prior slope of the *whole* silhouette
(``finger3d.network.infer.prior_cells``, repeated over each 8x8 cell): the gradient block sees where a cell lies in
the finger's cross-section, which its ~200 px receptive field cannot see on a 300 px wide
finger; the image features are computed from channels 0-1 alone.

Outputs at 1/8 resolution (one cell = an 8x8 block of preprocessed pixels, centre at
8*i + 3.5), gated by the 1/8 mask:

- ``orientation``: (B, 180, h, w) softmax over ridge orientations 0..179 deg (bin i = i deg,
  counter-clockwise from +x as seen on screen);
- ``period``: (B, 1, h, w) ridge period in preprocessed px;
- ``slope``: (B, 2, h, w) dimensionless surface slope (d depth / dx, d depth / dy with both in
  mm). The public gradient in mm per preprocessed px is ``slope * PIXEL_MM``.

Variants (paper ablation, section 4.2.3): ``"ours"`` (gradient block fed by the concatenated
orientation and period features), ``"parallel"`` (three independent blocks on the shared
features), ``"plain"`` (the gradient block only; orientation and period outputs are absent).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Literal

import torch
from torch import nn

from ..units import TARGET_RIDGE_PERIOD_PX

Variant = Literal["ours", "plain", "parallel"]
N_ORIENTATIONS = 180
STRIDE = 8


@dataclass(frozen=True)
class ModelSpec:
    """Architecture hyper-parameters (stored in the weights file)."""

    variant: Variant = "ours"
    widths: tuple[int, int, int] = (8, 16, 32)    # feature channels at 1, 1/2, 1/4 resolution
    head: int = 32                                # channels of each block at 1/8
    grad_dilations: tuple[int, int, int] = (1, 2, 4)  # gradient block (larger receptive field)
    n_orientations: int = N_ORIENTATIONS
    prior: bool = False                           # ellipse-prior slope as input channels 2-3

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelSpec":
        d = dict(d)
        for k in ("widths", "grad_dilations"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)


def _conv(cin: int, cout: int, dilation: int = 1) -> nn.Sequential:
    """3x3 convolution + batch norm + ReLU, size preserving."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


def _block(cin: int, cout: int, dilations: tuple[int, int, int] = (1, 1, 1)) -> nn.Sequential:
    """Three 3x3 convolutions (the paper's orientation / period / gradient blocks)."""
    return nn.Sequential(_conv(cin, cout, dilations[0]), _conv(cout, cout, dilations[1]),
                         _conv(cout, cout, dilations[2]))


class GradNet(nn.Module):
    """Paper Fig. 'network structure': VGG features (6 convs, 3 pools) + task blocks."""

    def __init__(self, spec: ModelSpec = ModelSpec()):
        super().__init__()
        if spec.variant not in ("ours", "plain", "parallel"):
            raise ValueError(f"unknown variant {spec.variant!r}")
        self.spec = spec
        w0, w1, w2 = spec.widths
        h = spec.head
        self.features = nn.Sequential(
            _conv(2, w0), _conv(w0, w0), nn.MaxPool2d(2),
            _conv(w0, w1), _conv(w1, w1), nn.MaxPool2d(2),
            _conv(w1, w2), _conv(w2, w2), nn.MaxPool2d(2),
        )
        if spec.variant != "plain":
            self.ori_block = _block(w2, h)
            self.ori_out = nn.Conv2d(h, spec.n_orientations, 1)
            self.per_block = _block(w2, h)
            self.per_out = nn.Conv2d(h, 1, 1)
            nn.init.zeros_(self.per_out.weight)
            nn.init.constant_(self.per_out.bias, TARGET_RIDGE_PERIOD_PX)
        grad_in = (2 * h if spec.variant == "ours" else w2) + (2 if spec.prior else 0)
        self.grad_block = _block(grad_in, h, spec.grad_dilations)
        self.grad_out = nn.Conv2d(h, 2, 1)
        nn.init.zeros_(self.grad_out.weight)
        nn.init.zeros_(self.grad_out.bias)
        if spec.prior:          # a linear path from the prior slope to the output (starts at 0)
            self.prior_skip = nn.Conv2d(2, 2, 1)
            nn.init.zeros_(self.prior_skip.weight)
            nn.init.zeros_(self.prior_skip.bias)

    @property
    def in_channels(self) -> int:
        return 4 if self.spec.prior else 2

    def _trunk(self, x: torch.Tensor):
        """(mask8, orientation-block features, period-block features, gated slope) of ``x``;
        the two feature maps are None for the "plain" variant."""
        mask8 = (nn.functional.avg_pool2d((x[:, 1:2] > 0).float(), STRIDE) > 0.5).float()
        f = self.features(x[:, :2])
        fo = fp = None
        if self.spec.variant == "plain":
            g_in = f
        else:
            fo = self.ori_block(f)
            fp = self.per_block(f)
            g_in = torch.cat([fo, fp], 1) if self.spec.variant == "ours" else f
        if self.spec.prior:
            prior8 = nn.functional.avg_pool2d(x[:, 2:4], STRIDE)
            slope = self.grad_out(self.grad_block(torch.cat([g_in, prior8], 1))) + self.prior_skip(prior8)
        else:
            slope = self.grad_out(self.grad_block(g_in))
        return mask8, fo, fp, slope * mask8

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """``x`` (B, 2 or 4, H, W) -> dict of 1/8-resolution outputs (see module docstring)."""
        mask8, fo, fp, slope = self._trunk(x)
        out: dict[str, torch.Tensor] = {"mask": mask8, "slope": slope}
        if fo is not None:
            out["orientation"] = torch.softmax(self.ori_out(fo), dim=1) * mask8
            out["period"] = self.per_out(fp) * mask8
        return out

    def cells(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """What inference reads, at 1/8: (mask8, slope) and, unless "plain", the eq.-1
        orientation vector and the period. The vector comes straight from the logits
        (:func:`orientation_vector_of_logits`: ``orientation_vector(forward(x)["orientation"])``
        to float rounding), without the 180-channel softmax."""
        mask8, fo, fp, slope = self._trunk(x)
        if fo is None:
            return mask8, slope
        vector = orientation_vector_of_logits(self.ori_out(fo)) * mask8
        return mask8, slope, vector, self.per_out(fp) * mask8


def orientation_vector(prob: torch.Tensor) -> torch.Tensor:
    """Paper eq. 1: probability-weighted doubled-angle vector (d_cos, d_sin), (B, 2, h, w).

    ``prob`` (B, N, h, w) over bins i*180/N deg. The 1/N factor of the paper is kept.
    """
    n = prob.shape[1]
    ang = torch.deg2rad(torch.arange(n, dtype=prob.dtype, device=prob.device) * (360.0 / n))
    dcos = torch.einsum("bnhw,n->bhw", prob, torch.cos(ang)) / n
    dsin = torch.einsum("bnhw,n->bhw", prob, torch.sin(ang)) / n
    return torch.stack([dcos, dsin], 1)


def orientation_vector_of_logits(logits: torch.Tensor) -> torch.Tensor:
    """``orientation_vector(softmax(logits, dim=1))`` without the softmax: e = exp(logits - their
    maximum) goes through one 1x1 convolution giving sum e cos, sum e sin and sum e, and the
    vector is the first two over the third (divided by N as in eq. 1). (B, N, h, w) -> (B, 2, h, w).
    """
    n = logits.shape[1]
    ang = torch.arange(n, dtype=logits.dtype, device=logits.device) * (2.0 * math.pi / n)
    weight = torch.stack([torch.cos(ang) / n, torch.sin(ang) / n, torch.ones_like(ang)])
    e = torch.exp(logits - logits.amax(1, keepdim=True))
    sums = nn.functional.conv2d(e, weight[:, :, None, None])
    return sums[:, :2] / sums[:, 2:3]


def orientation_from_vector(vec: torch.Tensor) -> torch.Tensor:
    """Orientation in deg [0, 180) from a doubled-angle vector (B, 2, ...)."""
    ang = 0.5 * torch.rad2deg(torch.atan2(vec[:, 1], vec[:, 0]))
    return torch.remainder(ang, 180.0)


def count_parameters(model: nn.Module) -> int:
    return int(sum(p.numel() for p in model.parameters()))


def count_flops(spec: ModelSpec, height: int, width: int) -> int:
    """Multiply-accumulates x 2 of the convolutions for one (height, width) input (no BN/ReLU)."""
    model = GradNet(spec)
    total = 0

    def hook(mod, inp, out):
        nonlocal total
        if isinstance(mod, nn.Conv2d):
            k = mod.kernel_size[0] * mod.kernel_size[1] * (mod.in_channels // mod.groups)
            total += 2 * k * out.numel()

    hs = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, nn.Conv2d)]
    with torch.no_grad():
        model.eval()(torch.zeros(1, model.in_channels, height, width))
    for h in hs:
        h.remove()
    return total
