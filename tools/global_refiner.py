"""Experiment (not in the pipeline): does whole-finger context fix the network's tilt error?

The gradient network sees ~200 px of a ~300 x 520 px finger, so it cannot see the slant of a
rolled finger (its mean slope across a side view is ~0.6x the truth). This script trains a
small refiner on the network's 1/8-resolution cells of a *whole* capture (an encoder down to
1/64 with a global pooled vector, and a decoder back to 1/8) and reports what it does to the
depth error after the pipeline's integration.

    python tools/global_refiner.py --train data-cache/train-s1000 \\
        --eval data-cache/test-s2000 data-cache/val-s3000 data-cache/test-s2000-p0

1. the shipped network runs on every training capture (the training cache of `finger3d
   train`); the refiner's inputs per cell: predicted slope (2), orientation direction (2) and
   coherence, log period, cell position relative to the finger (2), ellipse-prior slope (2),
   mask; target: the true slope cells; fingers held out by `finger3d train`'s rule are the
   refiner's validation set;
2. training: Adam, cosine learning rate, batches of 16 whole captures with mirror
   augmentation, loss = cell slope MSE + ``--mean-weight`` x the squared error of the
   finger-mean slope (weighted by exp(-|true slope|), so the steep rim does not dominate);
   the output layer starts at zero (the refiner starts as the identity);
3. evaluation: depth RMSE (mm, 3 px margin removed, mean over captures, as `finger3d
   eval-recon`) of the network alone, the refined slopes, and only gx or only gy refined.

Single-threaded; ~0.5 s per step on this machine's CPU.
"""
from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

N_INPUTS = 11
#: sign of each input channel under a left-right mirror (gx, sin 2theta and x change sign)
MIRROR_SIGN = np.array([-1, 1, 1, -1, 1, 1, -1, 1, -1, 1, 1], np.float32)


def refiner_input(mask8: np.ndarray, slope: np.ndarray, vector: np.ndarray, period: np.ndarray,
                  prior: np.ndarray) -> np.ndarray:
    """(N_INPUTS, h, w) float32 from the network's cells (``GradientEstimator.predict_cells``)
    and the ellipse-prior cells (``prior_cells``); zero outside ``mask8``, last channel +-1."""
    from finger3d.units import TARGET_RIDGE_PERIOD_PX

    inside = mask8.astype(np.float32)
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


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.ReLU(inplace=True))


class Refiner(nn.Module):
    """U-shaped net on 1/8 cells: encoder to 1/64 + masked mean/max pooled global vector."""

    def __init__(self, width: int = 24):
        super().__init__()
        c = width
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

        def up(t, ref):
            return nn.functional.interpolate(t, size=ref.shape[-2:], mode="bilinear",
                                             align_corners=False)

        f0 = self.enc0(x)
        f1 = self.enc1(f0)
        f2 = self.enc2(f1)
        f3 = self.enc3(f2)
        m3 = nn.functional.adaptive_max_pool2d(inside, f3.shape[-2:])
        mean = (f3 * m3).sum((2, 3)) / m3.sum((2, 3)).clamp(min=1)
        peak = (f3 * m3 - 1e3 * (1 - m3)).amax((2, 3))
        context = torch.relu(self.global_fc(torch.cat([mean, peak], 1)))
        d2 = self.dec2(torch.cat([up(torch.cat([f3, context[:, :, None, None].expand_as(f3)], 1),
                                     f2), f2], 1))
        d1 = self.dec1(torch.cat([up(d2, f1), f1], 1))
        d0 = self.dec0(torch.cat([up(d1, f0), f0], 1))
        return (x[:, :2] + self.out(d0)) * inside


def training_cells(folder: Path, estimator, copies: int = 1, seed: int = 0
                   ) -> tuple[list, list, list, list[str]]:
    """Refiner inputs, true slope cells, label masks and finger ids of a training folder: the
    network's cells of each capture, then ``copies - 1`` more of the capture with the training
    augmentation (brightness, contrast, gamma, blur, noise, polarity) on its image."""
    from finger3d.network.data import AugmentConfig, augment
    from finger3d.network.train import prepare_dataset

    rng = np.random.default_rng(seed)
    inputs, targets, masks, fingers = [], [], [], []
    for s, copy in ((s, k) for s in prepare_dataset(folder, progress=False) for k in range(copies)):
        h, w = s.mask8.shape
        image = s.image.astype(np.float32) / 255.0
        if copy:
            image = augment(image, rng, AugmentConfig())
        cells = estimator.predict_cells(image, s.mask)
        m8 = cells["mask8"][:h, :w]
        inputs.append(refiner_input(m8, cells["slope"][:, :h, :w], cells["vector"][:, :h, :w],
                                    cells["period"][:h, :w], s.prior8[:, :h, :w]))
        labelled = s.mask8 & m8
        targets.append((s.slope8 * labelled).astype(np.float32))
        masks.append(labelled.astype(np.float32))
        fingers.append(str(s.meta.get("finger")))
    return inputs, targets, masks, fingers


def _stack(items: list[np.ndarray], shape: tuple[int, int]) -> torch.Tensor:
    out = np.zeros((len(items),) + items[0].shape[:-2] + shape, np.float32)
    for i, a in enumerate(items):
        out[i, ..., : a.shape[-2], : a.shape[-1]] = a
    if out.shape[1] == N_INPUTS:     # padding is outside the finger
        out[:, -1][out[:, -1] == 0] = -1.0
    return torch.from_numpy(out)


def _mirror(x: np.ndarray, t: np.ndarray, m: np.ndarray):
    return (x[:, :, ::-1] * MIRROR_SIGN[:, None, None], t[:, :, ::-1] * np.array(
        [-1, 1], np.float32)[:, None, None], m[:, ::-1])


def refiner_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                 mean_weight: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(total, cell MSE): masked slope MSE + mean_weight x |weighted finger-mean error|^2."""
    err = (pred - target) * mask[:, None]
    mse = (err ** 2).sum() / mask.sum().clamp(min=1)
    w = torch.exp(-torch.sqrt((target ** 2).sum(1))) * mask
    mean_err = (err * w[:, None]).sum((2, 3)) / w.sum((1, 2))[:, None].clamp(min=1)
    return mse + mean_weight * (mean_err ** 2).sum(1).mean(), mse


def train_refiner(inputs, targets, masks, held_out: np.ndarray, steps: int, mean_weight: float,
                  batch_size: int = 16, lr: float = 1e-3, seed: int = 0) -> Refiner:
    """Adam with a cosine rate; prints the held-out loss against the identity every 200 steps."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    shape = tuple(max(a.shape[k] for a in inputs) for k in (1, 2))
    shape = (shape[0] + (-shape[0]) % 8, shape[1] + (-shape[1]) % 8)
    train_idx, val_idx = np.flatnonzero(~held_out), np.flatnonzero(held_out)
    xv, tv, mv = (_stack([a[i] for i in val_idx], shape) for a in (inputs, targets, masks))
    model = Refiner()
    opt = torch.optim.Adam(model.parameters(), lr)
    t0 = time.perf_counter()
    for step in range(steps):
        for g in opt.param_groups:
            g["lr"] = lr * (0.1 + 0.45 * (1 + np.cos(np.pi * step / steps)))
        picked = [(inputs[i], targets[i], masks[i]) for i in rng.choice(train_idx, batch_size)]
        picked = [_mirror(*p) if rng.random() < 0.5 else p for p in picked]
        x, t, m = (_stack([np.ascontiguousarray(p[k]) for p in picked], shape) for k in range(3))
        loss, _ = refiner_loss(model(x), t, m, mean_weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 200 == 0 or step == steps - 1:
            with torch.no_grad():
                lv, mse = refiner_loss(model(xv), tv, mv, mean_weight)
                l0, mse0 = refiner_loss(xv[:, :2] * (xv[:, -1:] > 0), tv, mv, mean_weight)
            print(f"step {step}: held-out loss {lv.item():.4f} (cell MSE {mse.item():.4f}); "
                  f"network alone {l0.item():.4f} ({mse0.item():.4f}); "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)
    return model.eval()


def evaluate(folder: Path, estimator, models: list[Refiner]) -> dict[str, np.ndarray]:
    """Mean depth RMSE (mm) per pose: network, refined (the mean of ``models``), only gx
    refined, only gy refined."""
    from finger3d.config import IntegrationConfig, PreprocessConfig
    from finger3d.evaluation.reconstruction import SIDE_VIEWS, capture_errors
    from finger3d.groundtruth import load_truth_file, truth_to_preprocessed
    from finger3d.io import read_image
    from finger3d.network.infer import prior_cells, upsample
    from finger3d.preprocess import preprocess
    from finger3d.surface.integrate import integrate_config
    from finger3d.units import PIXEL_MM

    with open(folder / "manifest.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["kind"] == "contactless" and r.get("truth")]
    errors: dict[str, list[list[float]]] = {"front": [], "side": []}
    for r in rows:
        prep = preprocess(read_image(folder / r["image"]), PreprocessConfig())
        truth = truth_to_preprocessed(load_truth_file(folder / r["truth"]), prep)
        cells = estimator.predict_cells(prep.image, prep.mask)
        m8 = cells["mask8"]
        x = refiner_input(m8, cells["slope"], cells["vector"], cells["period"],
                          prior_cells(prep.mask))
        with torch.no_grad():
            refined = np.mean([m(torch.from_numpy(x)[None])[0].numpy() for m in models], 0)
        only_gx, only_gy = cells["slope"].copy(), cells["slope"].copy()
        only_gx[0], only_gy[1] = refined[0], refined[1]
        row = []
        for slope in (cells["slope"], refined, only_gx, only_gy):
            g = upsample(slope * PIXEL_MM, m8, prep.mask.shape)
            g = np.where(prep.mask[None], g, np.nan).astype(np.float32)
            integ = integrate_config(g[0], g[1], prep.mask & np.isfinite(g).all(0),
                                     IntegrationConfig())
            row.append(capture_errors(truth, g, integ.depth, tuple(integ.start_xy)).dep)
        errors["side" if r["view"] in SIDE_VIEWS else "front"].append(row)
    return {pose: np.mean(v, 0) for pose, v in errors.items() if v}


def main(argv=None) -> int:
    from finger3d.network.infer import GradientEstimator
    from finger3d.network.train import is_validation_finger

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", type=Path, help="a `finger3d synth` training folder")
    ap.add_argument("--save", type=Path, help="write the trained refiner's state here")
    ap.add_argument("--load", type=Path, nargs="+",
                    help="evaluate these saved refiners (their mean) instead of training one")
    ap.add_argument("--eval", type=Path, nargs="+", required=True, help="held-out synth folders")
    ap.add_argument("--weights", default=None, help="network weights (default: the shipped ones)")
    ap.add_argument("--steps", type=int, default=1600)
    ap.add_argument("--mean-weight", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--copies", type=int, default=1,
                    help="network outputs per training capture (the extra ones on augmented images)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    estimator = GradientEstimator(args.weights, threads=1)
    if args.load:
        models = []
        for path in args.load:
            models.append(Refiner())
            models[-1].load_state_dict(torch.load(path, map_location="cpu"))
            models[-1].eval()
    elif args.train is None:
        ap.error("give --train (or --load)")
    else:
        inputs, targets, masks, fingers = training_cells(args.train, estimator, args.copies,
                                                          args.seed)
        held_out = np.array([is_validation_finger(f, 0.1, 0) for f in fingers])
        print(f"{len(inputs)} training inputs ({held_out.sum()} of held-out fingers)", flush=True)
        models = [train_refiner(inputs, targets, masks, held_out, args.steps, args.mean_weight,
                                seed=args.seed)]
        if args.save:
            torch.save(models[0].state_dict(), args.save)
    print(f"\n{'depth RMSE (mm), mean over captures':38s} {'network':>8s} {'refined':>8s} "
          f"{'gx only':>8s} {'gy only':>8s}")
    for folder in args.eval:
        for pose, e in evaluate(folder, estimator, models).items():
            print(f"{folder.name + ' ' + pose:38s} " + " ".join(f"{v:8.3f}" for v in e),
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
