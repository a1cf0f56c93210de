"""Whole-finger refiner of the network's slope cells (this project's addition to the paper).

The gradient network sees ~200 px of a ~300 x 520 px finger: it cannot see the slant of a
rolled finger (on side views its finger-mean slope across is ~0.6x the truth), and the
depth error it leaves is mostly such a tilt of the whole finger. The refiner runs on the
network's 1/8-resolution cells of the *whole* capture: an encoder down to 1/64 with a pooled
global vector (masked mean and max) and a decoder back to 1/8 with skip connections. Its
output layer starts at zero, so an untrained refiner returns the network's slope unchanged.

Inputs per cell (``refiner_input``, ``N_INPUTS`` channels, zero outside the 1/8 mask):
predicted slope gx, gy (dimensionless); orientation direction cos 2t, sin 2t and coherence
(eq. 1 vector); log(period / TARGET_RIDGE_PERIOD_PX); the cell's position relative to the
finger (x, y over the half extent of the mask); the ellipse-prior slope of the silhouette
(``infer.prior_cells``); the mask (+1 inside, -1 outside). Output: refined slope (2, h, w).

Training (``train_refiner``): the network's cells of the training captures (and of copies
with the training augmentation on the image), the true slope cells as targets; loss = cell
slope MSE + ``mean_weight`` x the squared error of the finger-mean slope, weighted by
exp(-|true slope|) so that the steep rim does not dominate; batches of whole captures, mirror
augmentation, Adam with a cosine rate.
"""
from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass
from typing import Any, Callable

import numpy as np
import torch
from torch import nn

from ..units import PIXEL_MM, TARGET_RIDGE_PERIOD_PX

N_INPUTS = 11
#: sign of each input channel under a left-right mirror (gx, sin 2t and x change sign)
MIRROR_SIGN = np.array([-1, 1, 1, -1, 1, 1, -1, 1, -1, 1, 1], np.float32)


def refiner_input(mask8: np.ndarray, slope: np.ndarray, vector: np.ndarray, period: np.ndarray,
                  prior: np.ndarray) -> np.ndarray:
    """(N_INPUTS, h, w) float32 refiner input from the network's cells (``mask8`` (h, w) bool,
    ``slope`` (2, h, w), eq.-1 ``vector`` (2, h, w), ``period`` (h, w) px) and the ellipse-prior
    slope cells ``prior`` (2, h, w)."""
    mask8 = np.asarray(mask8, bool)
    inside = mask8.astype(np.float32)
    if not mask8.any():
        return np.concatenate([np.zeros((N_INPUTS - 1,) + mask8.shape, np.float32),
                               -np.ones((1,) + mask8.shape, np.float32)])
    ys, xs = np.nonzero(mask8)
    yy, xx = np.mgrid[0:mask8.shape[0], 0:mask8.shape[1]].astype(np.float32)
    half_w, half_h = max(np.ptp(xs), 1) / 2, max(np.ptp(ys), 1) / 2
    coherence = np.hypot(vector[0], vector[1]) + 1e-6
    channels = np.stack([
        slope[0], slope[1], vector[0] / coherence, vector[1] / coherence, 2.0 * coherence,
        np.log(np.clip(period, 3, 30) / TARGET_RIDGE_PERIOD_PX),
        (xx - xs.mean()) / half_w, (yy - ys.mean()) / half_h,
        np.clip(prior[0], -5, 5), np.clip(prior[1], -5, 5)]) * inside
    return np.concatenate([channels, (2 * inside - 1)[None]]).astype(np.float32)


@dataclass(frozen=True)
class RefinerSpec:
    """Architecture of the refiner (stored in the weights file)."""

    width: int = 24                   # channels at 1/8; 2x at 1/16, 1/32, 1/64

    def to_dict(self) -> dict:
        return asdict(self)


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.ReLU(inplace=True))


def coarse_shape(x: torch.Tensor | np.ndarray) -> tuple[int, int]:
    """(h, w) of the refiner's 1/64 level for a (..., h8, w8) input: three 3x3 stride-2
    convolutions with padding 1, each giving ceil(n / 2)."""
    h, w = (int(n) for n in x.shape[-2:])
    for _ in range(3):
        h, w = (h + 1) // 2, (w + 1) // 2
    return h, w


class Refiner(nn.Module):
    """U-shaped network on 1/8 cells with a masked mean / max pooled global vector at 1/64."""

    def __init__(self, spec: RefinerSpec = RefinerSpec()):
        super().__init__()
        self.spec = spec
        c = spec.width
        self.enc0 = nn.Sequential(_conv(N_INPUTS, c), _conv(c, c))
        self.enc1 = nn.Sequential(_conv(c, 2 * c, 2), _conv(2 * c, 2 * c))
        self.enc2 = nn.Sequential(_conv(2 * c, 2 * c, 2), _conv(2 * c, 2 * c))
        self.enc3 = nn.Sequential(_conv(2 * c, 2 * c, 2), _conv(2 * c, 2 * c))
        self.global_fc = nn.Linear(4 * c, 2 * c)
        self.dec2, self.dec1, self.dec0 = _conv(6 * c, 2 * c), _conv(4 * c, 2 * c), _conv(3 * c, c)
        self.out = nn.Conv2d(c, 2, 1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N_INPUTS, h, w) -> refined slope (B, 2, h, w), zero outside the mask."""
        inside = (x[:, -1:] > 0).float()
        return self.forward_pooled(x, nn.functional.adaptive_max_pool2d(inside, coarse_shape(x)))

    def forward_pooled(self, x: torch.Tensor, m3: torch.Tensor) -> torch.Tensor:
        """``forward`` given the 1/64 mask ``m3`` (B, 1, *coarse_shape(x)), the adaptive max
        pool of the inside cells (the ONNX graph takes it as an input: the exporter cannot
        size an adaptive pool from a dynamic input)."""
        inside = (x[:, -1:] > 0).float()

        def up(t: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
            return nn.functional.interpolate(t, size=ref.shape[-2:], mode="bilinear",
                                             align_corners=False)

        f0 = self.enc0(x)
        f1 = self.enc1(f0)
        f2 = self.enc2(f1)
        f3 = self.enc3(f2)
        mean = (f3 * m3).sum((2, 3)) / m3.sum((2, 3)).clamp(min=1)
        peak = (f3 * m3 - 1e3 * (1 - m3)).amax((2, 3))
        context = torch.relu(self.global_fc(torch.cat([mean, peak], 1)))
        top = torch.cat([f3, context[:, :, None, None].expand_as(f3)], 1)
        d2 = self.dec2(torch.cat([up(top, f2), f2], 1))
        d1 = self.dec1(torch.cat([up(d2, f1), f1], 1))
        d0 = self.dec0(torch.cat([up(d1, f0), f0], 1))
        return (x[:, :2] + self.out(d0)) * inside


def refine_slope(model: Refiner | Callable[[np.ndarray], np.ndarray], cells: dict[str, np.ndarray],
                 prior: np.ndarray, mirror_average: bool = False, gy_mean_only: bool = False
                 ) -> np.ndarray:
    """Refined (2, h, w) slope for one capture's ``GradientEstimator.predict_cells`` output.

    ``gy_mean_only``: keep the refiner's correction of gy (along the finger) only as its finger
    mean (``mean_gy_correction``), a pitch of the whole finger, and gx as refined. Off in the
    pipeline: it lowered the depth RMSE on five held-out synthetic sets of 12-24 fingers
    (test-s2000 0.445 / 0.461 -> 0.409 / 0.439 mm front / side) but raised it on the report's
    24-finger UNSW-like set (144 captures: 0.416 / 0.495 -> 0.441 / 0.506; pooled over all six
    sets, 360 captures, -0.003 / -0.004 mm), and in the report it moved CL-C unwarp EER 7.03 ->
    4.30% but CL-CL rotate+unwarp 6.30 -> 8.43% (17 Dec 2026, ninth session).

    ``mirror_average``: the mean of the refinement of the capture and of its left-right mirror
    (mirrored back), so that a mirrored capture gets exactly the mirrored slope (the refiner
    was trained with mirrored copies but is not exactly symmetric); one batch of two, +15-30 ms
    on the ds1 view. Off in the pipeline: on the held-out synthetic sets it lowered the depth
    RMSE after the best plane by only 1-3%, and it turned two matching checks of issue 7 (the
    8-finger side poses: rotate+unwarp 56.7 vs unwarp 56.9 mean genuine score; ds1 view 0:
    unwarp 66 vs raw 72 median) from met to missed (17 Dec 2026, eighth session)."""
    x = refiner_input(cells["mask8"], cells["slope"], cells["vector"], cells["period"], prior)
    batch = np.stack([x, mirror_input(x)]) if mirror_average else x[None]
    out = run_refiner(model, batch)
    refined = 0.5 * (out[0] + mirror_slope(out[1])) if mirror_average else out[0]
    if not gy_mean_only:
        return refined
    return mean_gy_correction(cells["slope"], refined, cells["mask8"])


def run_refiner(model: Refiner | Callable[[np.ndarray], np.ndarray], batch: np.ndarray
                ) -> np.ndarray:
    """(B, 2, h, w) refined slope of a (B, N_INPUTS, h, w) float32 batch, with a torch
    ``Refiner`` or any numpy-to-numpy callable (``onnx_runtime.OnnxRefiner``)."""
    if isinstance(model, nn.Module):
        with torch.inference_mode():
            return model(torch.from_numpy(batch)).numpy()
    return model(batch)


def mean_gy_correction(network: np.ndarray, refined: np.ndarray, mask8: np.ndarray
                       ) -> np.ndarray:
    """``refined`` (2, h, w) with its gy replaced by the network's gy plus the finger mean of
    the refiner's change of gy, weighted by exp(-|network slope|) like the training loss's
    mean term (so that the steep rim does not dominate); zero outside ``mask8``."""
    inside = np.asarray(mask8, bool)
    out = refined.copy()
    if inside.any():
        weight = np.exp(-np.hypot(network[0], network[1]))[inside]
        shift = float(((refined[1] - network[1])[inside] * weight).sum() / weight.sum())
        out[1] = np.where(inside, network[1] + shift, 0.0)
    return out


def mirror_input(x: np.ndarray) -> np.ndarray:
    """Left-right mirror of a (N_INPUTS, h, w) refiner input."""
    return np.ascontiguousarray(x[:, :, ::-1] * MIRROR_SIGN[:, None, None])


def mirror_slope(slope: np.ndarray) -> np.ndarray:
    """Left-right mirror of a (2, h, w) slope field (gx changes sign)."""
    return np.ascontiguousarray(slope[:, :, ::-1] * np.array([-1, 1], np.float32)[:, None, None])


# ----------------------------------------------------------------------------- training

@dataclass
class RefinerTrainConfig:
    """Hyper-parameters of ``train_refiner``."""

    steps: int = 2400
    batch_size: int = 16               # whole captures
    lr: float = 1e-3                   # Adam, cosine-decayed to lr/10
    mean_weight: float = 10.0          # weight of the finger-mean slope error
    depth_weight: float = 0.0          # weight of the depth error (``cell_depth``) of the slopes
    ema: float = 0.0                   # decay of an exponential moving average of the weights,
                                       # evaluated and returned instead of the last step (0: off)
    seed: int = 0
    width: int = 24

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def mirror(x: np.ndarray, target: np.ndarray, mask: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Left-right mirror of one training example (input, target slope, label mask)."""
    return mirror_input(x), mirror_slope(target), np.ascontiguousarray(mask[:, ::-1])


def stack_padded(items: list[np.ndarray], shape: tuple[int, int]) -> torch.Tensor:
    """Stack (C, h, w) arrays zero-padded to ``shape``; refiner inputs get the mask channel -1
    in the padding (outside the finger)."""
    out = np.zeros((len(items),) + items[0].shape[:-2] + tuple(shape), np.float32)
    for i, a in enumerate(items):
        out[i, ..., : a.shape[-2], : a.shape[-1]] = a
        if out.ndim == 4 and out.shape[1] == N_INPUTS:
            out[i, -1, a.shape[-2]:, :] = -1.0
            out[i, -1, :, a.shape[-1]:] = -1.0
    return torch.from_numpy(out)


def cell_depth(slope: torch.Tensor, mask: torch.Tensor, iterations: int = 120) -> torch.Tensor:
    """Least-squares depth (B, h, w) of a slope field (B, 2, h, w) on the cells where ``mask``
    (B, h, w) is 1, in slope x cell units (x 8 px x mm/px for mm), mean 0 over the mask.

    Edges join 4-neighbour cells both inside the mask, each with the mean slope of its two
    cells; the normal equations (the masked graph Laplacian, Neumann border) are solved by
    ``iterations`` of batched conjugate gradients, differentiably (the solve is linear in the
    slope, so the depth of a slope error is the depth error)."""
    m = mask
    mh, mv = m[:, :, 1:] * m[:, :, :-1], m[:, 1:, :] * m[:, :-1, :]

    def adjoint(dx: torch.Tensor, dy: torch.Tensor) -> torch.Tensor:
        pad = nn.functional.pad
        return (pad(dx, (1, 0)) - pad(dx, (0, 1)) + pad(dy, (0, 0, 1, 0)) - pad(dy, (0, 0, 0, 1)))

    def laplacian(phi: torch.Tensor) -> torch.Tensor:
        return adjoint((phi[:, :, 1:] - phi[:, :, :-1]) * mh, (phi[:, 1:, :] - phi[:, :-1, :]) * mv)

    b = adjoint(0.5 * (slope[:, 0, :, 1:] + slope[:, 0, :, :-1]) * mh,
                0.5 * (slope[:, 1, 1:, :] + slope[:, 1, :-1, :]) * mv)
    phi = torch.zeros_like(b)
    r, p = b, b
    rs = (r * r).sum((1, 2), keepdim=True)
    for _ in range(iterations):
        ap = laplacian(p)
        alpha = rs / (p * ap).sum((1, 2), keepdim=True).clamp(min=1e-12)
        phi = phi + alpha * p
        r = r - alpha * ap
        rs_new = (r * r).sum((1, 2), keepdim=True)
        p = r + rs_new / rs.clamp(min=1e-12) * p
        rs = rs_new
    mean = (phi * m).sum((1, 2), keepdim=True) / m.sum((1, 2), keepdim=True).clamp(min=1)
    return (phi - mean) * m


def refiner_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                 mean_weight: float, depth_weight: float = 0.0
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """(total, cell MSE): masked slope MSE + mean_weight x |weighted finger-mean error|^2
    + depth_weight x the masked mean square of the depth of the slope error (``cell_depth``,
    offset removed: the depth RMSE the metric sees, in cell units)."""
    err = (pred - target) * mask[:, None]
    mse = (err ** 2).sum() / mask.sum().clamp(min=1)
    w = torch.exp(-torch.sqrt((target ** 2).sum(1))) * mask
    mean_err = (err * w[:, None]).sum((2, 3)) / w.sum((1, 2))[:, None].clamp(min=1)
    total = mse + mean_weight * (mean_err ** 2).sum(1).mean()
    if depth_weight:
        total = total + depth_weight * (cell_depth(err, mask) ** 2).sum() / mask.sum().clamp(min=1)
    return total, mse


def held_out_depth_mm(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> float:
    """Mean over captures of the RMS depth (mm, offset removed) of the slope error on the
    cells: the depth error after integration, as the refiner's held-out score."""
    from .infer import STRIDE

    depth = cell_depth((pred - target) * mask[:, None], mask)
    rms = torch.sqrt((depth ** 2).sum((1, 2)) / mask.sum((1, 2)).clamp(min=1))
    return float(rms.mean()) * STRIDE * PIXEL_MM


def train_refiner(inputs: list[np.ndarray], targets: list[np.ndarray], masks: list[np.ndarray],
                  held_out: np.ndarray, cfg: RefinerTrainConfig = RefinerTrainConfig(),
                  log: Callable[[str], None] = print) -> tuple[Refiner, list[dict[str, float]]]:
    """Train on the examples not ``held_out`` (bool per example); every 200 steps (and at the
    end) log the held-out loss, cell MSE and depth error (``held_out_depth_mm``) beside the
    network's own (the identity). Returns the model in eval mode and the log rows."""
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    h = max(a.shape[1] for a in inputs)
    w = max(a.shape[2] for a in inputs)
    shape = (h + (-h) % 8, w + (-w) % 8)
    train_idx, val_idx = np.flatnonzero(~held_out), np.flatnonzero(held_out)
    if len(train_idx) == 0:
        raise ValueError("no training examples (all are held out)")
    model = Refiner(RefinerSpec(width=cfg.width))
    opt = torch.optim.Adam(model.parameters(), cfg.lr)
    averaged = copy.deepcopy(model) if cfg.ema else model
    val = None
    if len(val_idx):
        val = tuple(stack_padded([a[i] for i in val_idx], shape) for a in (inputs, targets, masks))
        network_slope = val[0][:, :2] * (val[0][:, -1:] > 0)
        with torch.no_grad():
            identity = refiner_loss(network_slope, val[1], val[2], cfg.mean_weight,
                                    cfg.depth_weight)
            identity_depth = held_out_depth_mm(network_slope, val[1], val[2])
    rows: list[dict[str, float]] = []
    t0 = time.perf_counter()
    for step in range(cfg.steps):
        for g in opt.param_groups:
            g["lr"] = cfg.lr * (0.1 + 0.45 * (1 + np.cos(np.pi * step / cfg.steps)))
        picked = [(inputs[i], targets[i], masks[i]) for i in rng.choice(train_idx, cfg.batch_size)]
        picked = [mirror(*p) if rng.random() < 0.5 else p for p in picked]
        x, t, m = (stack_padded([np.ascontiguousarray(p[k]) for p in picked], shape)
                   for k in range(3))
        model.train()
        loss, _ = refiner_loss(model(x), t, m, cfg.mean_weight, cfg.depth_weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if cfg.ema:
            with torch.no_grad():
                for avg, cur in zip(averaged.parameters(), model.parameters()):
                    avg.mul_(cfg.ema).add_(cur, alpha=1 - cfg.ema)
        if val is not None and (step % 200 == 0 or step == cfg.steps - 1):
            averaged.eval()
            with torch.no_grad():
                pred = averaged(val[0])
                lv, mse = refiner_loss(pred, val[1], val[2], cfg.mean_weight, cfg.depth_weight)
                depth = held_out_depth_mm(pred, val[1], val[2])
            rows.append({"step": step + 1, "train_loss": float(loss.detach()), "val_loss": float(lv),
                         "val_cell_mse": float(mse), "network_val_loss": float(identity[0]),
                         "network_val_cell_mse": float(identity[1]),
                         "val_depth_mm": depth, "network_val_depth_mm": identity_depth,
                         "seconds": round(time.perf_counter() - t0, 1)})
            log(f"step {step + 1}: held-out loss {lv.item():.4f} (cell MSE {mse.item():.4f}, "
                f"depth {depth:.3f} mm); network alone {identity[0].item():.4f} "
                f"({identity[1].item():.4f}, {identity_depth:.3f} mm); "
                f"{time.perf_counter() - t0:.0f} s")
    return averaged.eval(), rows


def refiner_examples(samples: list, estimator, copies: int = 1, seed: int = 0
                     ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Training examples (inputs, true slope cells, label masks) from prepared captures
    (``data.Sample``): the network's cells of each capture, then ``copies - 1`` more of the
    capture with the training augmentation (brightness, contrast, gamma, blur, noise,
    polarity) on its image, so the refiner learns from the network's errors on varied photos."""
    from .data import AugmentConfig, augment
    from .infer import prior_cells

    rng = np.random.default_rng(seed)
    inputs, targets, masks = [], [], []
    for s in samples:
        h, w = s.mask8.shape
        prior = prior_cells(s.mask)[:, :h, :w]
        for copy in range(copies):
            image = s.image.astype(np.float32) / 255.0
            if copy:
                image = augment(image, rng, AugmentConfig())
            cells = estimator.predict_cells(image, s.mask, refine=False)
            m8 = cells["mask8"][:h, :w]
            inputs.append(refiner_input(m8, cells["slope"][:, :h, :w], cells["vector"][:, :h, :w],
                                        cells["period"][:h, :w], prior))
            labelled = s.mask8 & m8
            targets.append((s.slope8 * labelled).astype(np.float32))
            masks.append(labelled.astype(np.float32))
    return inputs, targets, masks
