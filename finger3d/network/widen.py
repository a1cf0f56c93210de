"""Function-preserving widening of a trained ``GradNet`` (Net2WiderNet, Chen et al. 2016).

A wider network (more channels in ``ModelSpec.widths`` / ``head``) starts from the weights of a
narrower one so that a fine-tune begins where the narrow network is, instead of from scratch:
each new channel of a convolution copies an existing one (weights and batch norm), and the next
layer divides the weights it reads from a copied channel by the number of copies, so the sum it
computes is unchanged. Batch norm and ReLU act per channel and max pooling per channel, so the
copies stay copies through them. A small relative noise on the copies' input weights lets them
learn different things (with ``noise=0`` the output is exactly the narrow network's).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch
from torch import nn

from .model import GradNet, ModelSpec


def _channel_map(old: int, new: int, rng: np.random.Generator) -> np.ndarray:
    """Old channel of each new channel: the first ``old`` are themselves, the rest drawn."""
    if new < old:
        raise ValueError(f"cannot narrow a layer from {old} to {new} channels")
    return np.concatenate([np.arange(old), rng.integers(0, old, new - old)])


def _copy_conv(dst: nn.Conv2d, src: nn.Conv2d, in_map: np.ndarray, out_map: np.ndarray,
               noise: float, rng: np.random.Generator) -> None:
    """``dst.weight[j, i] = src.weight[out_map[j], in_map[i]] / copies(in_map[i])``."""
    counts = np.bincount(in_map, minlength=src.in_channels).astype(np.float32)
    w = src.weight.detach()[torch.as_tensor(out_map)][:, torch.as_tensor(in_map)]
    w = w / torch.as_tensor(counts[in_map]).view(1, -1, 1, 1)
    copies = torch.as_tensor(np.arange(len(out_map)) >= src.out_channels)
    if noise > 0 and bool(copies.any()):
        scale = float(w.std()) * noise
        jitter = torch.as_tensor(rng.normal(0.0, scale, w.shape).astype(np.float32))
        w = w + jitter * copies.view(-1, 1, 1, 1)
    dst.weight.data.copy_(w)
    if src.bias is not None:
        dst.bias.data.copy_(src.bias.detach()[torch.as_tensor(out_map)])


def _copy_bn(dst: nn.BatchNorm2d, src: nn.BatchNorm2d, out_map: np.ndarray) -> None:
    idx = torch.as_tensor(out_map)
    for name in ("weight", "bias", "running_mean", "running_var"):
        getattr(dst, name).data.copy_(getattr(src, name).detach()[idx])
    dst.num_batches_tracked.data.copy_(src.num_batches_tracked)


def _copy_block(dst: nn.Sequential, src: nn.Sequential, in_map: np.ndarray, noise: float,
                rng: np.random.Generator) -> np.ndarray:
    """Widen a sequence of (conv, BN, ReLU) triples and pools; returns the output channel map."""
    for d, s in zip(dst, src):
        if isinstance(s, nn.Sequential):          # one _conv: Conv2d, BatchNorm2d, ReLU
            out_map = _channel_map(s[0].out_channels, d[0].out_channels, rng)
            _copy_conv(d[0], s[0], in_map, out_map, noise, rng)
            _copy_bn(d[1], s[1], out_map)
            in_map = out_map
    return in_map


def widen(model: GradNet, spec: ModelSpec, noise: float = 0.01, seed: int = 0) -> GradNet:
    """A ``GradNet(spec)`` computing (up to ``noise``) what ``model`` computes.

    ``spec`` must equal ``model.spec`` except for ``widths`` and ``head``, each at least as
    large. ``noise``: sd of the symmetry-breaking noise on copied channels' input weights,
    relative to the layer's weight sd.
    """
    old = model.spec
    if replace(spec, widths=old.widths, head=old.head) != old:
        raise ValueError(f"widen changes only widths and head: {old} -> {spec}")
    if any(n < o for n, o in zip(spec.widths + (spec.head,), old.widths + (old.head,))):
        raise ValueError(f"widen cannot narrow: {old.widths}/{old.head} -> {spec.widths}/{spec.head}")
    rng = np.random.default_rng(seed)
    wide = GradNet(spec)
    feat = _copy_block(wide.features, model.features, np.arange(2), noise, rng)
    if old.variant == "plain":
        grad_in = feat
    else:
        ori = _copy_block(wide.ori_block, model.ori_block, feat, noise, rng)
        per = _copy_block(wide.per_block, model.per_block, feat, noise, rng)
        _copy_conv(wide.ori_out, model.ori_out, ori, np.arange(old.n_orientations), 0.0, rng)
        _copy_conv(wide.per_out, model.per_out, per, np.arange(1), 0.0, rng)
        grad_in = np.concatenate([ori, per + old.head]) if old.variant == "ours" else feat
    if old.prior:     # the two prior channels follow the image features, unchanged
        grad_in = np.concatenate([grad_in, np.max(grad_in) + 1 + np.arange(2)])
    grad = _copy_block(wide.grad_block, model.grad_block, grad_in, noise, rng)
    _copy_conv(wide.grad_out, model.grad_out, grad, np.arange(2), 0.0, rng)
    if old.prior:
        wide.prior_skip.load_state_dict(model.prior_skip.state_dict())
    return wide
