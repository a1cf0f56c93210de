"""CPU training of the gradient network (paper section 3.2 and 'Implementation Details').

Two stages like the paper: stage 1 on front poses (the PolyU-3D-like stage), stage 2 on all
poses (front + side, with the generator's pose jitter; the UNSW-like fine-tuning). An epoch
is a fixed number of random patch batches. After every epoch: a checkpoint (resumable,
bit-for-bit: the random streams are derived from (seed, epoch)), one CSV row with the mean of
every loss term and the held-out cell errors, and a PNG plot of the curves.
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from ..errors import ConfigError, InputNotFoundError
from .data import (AugmentConfig, Sample, batch, depth_items, load_depth, prepare_depth,
                   prepare_synthetic, synthetic_items)
from .losses import LossConfig, total_loss
from .model import GradNet, ModelSpec, orientation_from_vector, orientation_vector
from .weights import load_weights, save_weights

LOSS_KEYS = ("total", "ori_ce", "ori_coh", "ped_mse", "ped_smooth", "grad_mse", "grad_smooth",
             "grad_lowfreq")
VAL_KEYS = ("val_slope_rmse", "val_grad_rmse_mm_px", "val_ori_err_deg", "val_period_rmse_px")


@dataclass
class TrainConfig:
    """Everything that defines a training run (written to the run folder and the weights)."""

    data: str                          # dataset folder (synth manifest.csv, or images + depth)
    out: str                           # run folder: checkpoint.pt, log.csv, log.png, gradnet.pt
    variant: str = "ours"
    widths: tuple[int, int, int] = (8, 16, 32)
    head: int = 32
    prior: bool = False                # ellipse-prior slope as extra input (ModelSpec.prior)
    seed: int = 0
    patch: int = 160                   # preprocessed px (multiple of 8)
    batch_size: int = 8
    steps_per_epoch: int = 100
    epochs_front: int = 6              # stage 1: front poses only
    epochs_side: int = 12              # stage 2: all poses
    lr: float = 1e-3                   # Adam, stage 1 (cosine-decayed to lr/10 in each stage)
    lr_side: float = 5e-4              # stage 2
    threads: int = 1                   # 2 threads ran 10x slower on the shared 2 cores (OMP spin)
    val_fraction: float = 0.1          # fingers held out of training for the per-epoch check
    max_minutes: float | None = None   # stop (and save) when the wall time exceeds this
    init: str | None = None            # start from these weights (fine-tune) instead of random
    plot: bool = True                  # write train_log.png after every epoch
    loss: LossConfig = field(default_factory=lambda: LossConfig(sigma=2.0))
    augment: AugmentConfig = field(default_factory=AugmentConfig)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ----------------------------------------------------------------------------- dataset cache

def cache_name(image: str | Path, source: str | Path) -> str:
    """File name of a prepared capture in the cache: the image's stem and a key of the label
    source's path and modification time and of the preprocessing settings (the pipeline's
    network-frame ``PreprocessConfig``), so a changed truth file or a changed default prepares anew."""
    from ..config import network_frame_preprocess

    src = Path(source)
    key = hashlib.sha1(f"{src.resolve()}|{src.stat().st_mtime_ns}|{network_frame_preprocess()!r}".encode())
    return f"{Path(image).stem}-{key.hexdigest()[:16]}.npz"


def prepare_dataset(folder: str | Path, cache: str | Path | None = None,
                    progress: bool = True, loaded: dict[str, Sample] | None = None
                    ) -> list[Sample]:
    """Preprocess every capture of ``folder`` once (cached as npz under ``cache``).

    A folder with ``manifest.csv`` is read as synthetic data (labels from the exact truth);
    otherwise it is read as photos with depth maps (labels the paper's way). ``loaded`` (cache
    path -> Sample) is reused and updated, so a repeated call only reads new captures.
    """
    from tqdm import tqdm

    folder = Path(folder)
    if not folder.is_dir():
        raise InputNotFoundError("training data folder not found", folder)
    cache = Path(cache) if cache is not None else folder / ".gradnet-cache"
    cache.mkdir(parents=True, exist_ok=True)
    loaded = {} if loaded is None else loaded
    synthetic = (folder / "manifest.csv").exists()
    items = synthetic_items(folder) if synthetic else depth_items(folder)
    if not items:
        raise InputNotFoundError("no training captures found (need manifest.csv with truth, "
                                 "or <name>.png with <name>_depth.npy)", folder)
    samples = []
    for it in tqdm(items, desc="preparing", disable=not progress, unit="img"):
        src = it.get("truth") or it.get("depth")
        if not Path(src).exists():
            continue
        cpath = cache / cache_name(it["image"], src)
        if str(cpath) in loaded:
            samples.append(loaded[str(cpath)])
            continue
        if cpath.exists():
            s = Sample.load(cpath)
        else:
            from ..io import read_image

            image = read_image(it["image"])
            meta = {"view": it.get("view", "front"), "finger": it.get("finger", ""),
                    "capture": it.get("capture", ""), "image": Path(it["image"]).name}
            try:
                if synthetic:
                    from ..groundtruth import load_truth_file

                    s = prepare_synthetic(image, load_truth_file(it["truth"]), meta=meta)
                else:
                    s = prepare_depth(image, load_depth(it["depth"]), meta=meta)
            except Exception as exc:  # a capture the preprocessing rejects is skipped
                print(f"skipping {it['image']}: {type(exc).__name__}: {exc}")
                continue
            s.save(cpath)
        if s.mask8.sum() < 16:
            continue
        loaded[str(cpath)] = s
        samples.append(s)
    return samples


def is_validation_finger(finger: str, val_fraction: float, seed: int) -> bool:
    """Deterministic per-finger hold-out (independent of which other fingers exist)."""
    if val_fraction <= 0:
        return False
    h = int(hashlib.sha1(f"{seed}|{finger}".encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
    return h < val_fraction


def split_by_finger(samples: list[Sample], val_fraction: float, seed: int
                    ) -> tuple[list[Sample], list[Sample]]:
    """Hold out whole fingers (never a view of a training finger) for validation."""
    fingers = sorted({str(s.meta.get("finger", i)) for i, s in enumerate(samples)})
    val = {f for f in fingers if is_validation_finger(f, val_fraction, seed)}
    if val_fraction > 0 and not val and len(fingers) > 1:
        val = {fingers[-1]}
    tr = [s for i, s in enumerate(samples) if str(s.meta.get("finger", i)) not in val]
    va = [s for i, s in enumerate(samples) if str(s.meta.get("finger", i)) in val]
    return tr, va


# ----------------------------------------------------------------------------- evaluation

@torch.no_grad()
def cell_errors(model: GradNet, samples: list[Sample]) -> dict[str, float]:
    """Mean over ``samples`` of the per-image cell-level errors (whole image through the net)."""
    from .infer import cells_to_pixels, network_input, pad_to_stride

    model.eval()
    acc: dict[str, list[float]] = {k: [] for k in VAL_KEYS}
    for s in samples:
        prior = cells_to_pixels(s.prior8, s.mask.shape) if model.spec.prior else None
        x, _ = pad_to_stride(network_input(s.image.astype(np.float32) / 255.0, s.mask, prior))
        out = model(torch.from_numpy(x)[None])
        h, w = s.mask8.shape
        m = s.mask8 & (out["mask"][0, 0, :h, :w].numpy() > 0.5)
        if m.sum() == 0:
            continue
        sl = out["slope"][0, :, :h, :w].numpy()
        rm = float(np.sqrt(((sl - s.slope8) ** 2).sum(0)[m].mean()))
        acc["val_slope_rmse"].append(rm)
        acc["val_grad_rmse_mm_px"].append(rm * 0.05)
        if "orientation" in out:
            ori = orientation_from_vector(orientation_vector(out["orientation"]))[0, :h, :w].numpy()
            d = np.abs(ori - s.ori8) % 180.0
            acc["val_ori_err_deg"].append(float(np.minimum(d, 180 - d)[m].mean()))
            per = out["period"][0, 0, :h, :w].numpy()
            acc["val_period_rmse_px"].append(float(np.sqrt(((per - s.per8) ** 2)[m].mean())))
    return {k: (float(np.mean(v)) if v else float("nan")) for k, v in acc.items()}


# ----------------------------------------------------------------------------- log + plot

def write_log(rows: list[dict[str, Any]], csv_path: Path, png_path: Path | None) -> None:
    """Per-epoch CSV (one column per loss term / metric) and a PNG of the curves."""
    if not rows:
        return
    keys = list(rows[0].keys())
    tmp = csv_path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(csv_path)
    if png_path is None:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [r["epoch"] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for k in LOSS_KEYS:
        v = [r.get(k, float("nan")) for r in rows]
        if np.isfinite(v).any():
            axes[0].plot(ep, v, label=k)
    axes[0].set_yscale("log")
    axes[0].set_xlabel("epoch")
    axes[0].set_title("training loss terms (mean per epoch)")
    axes[0].legend(fontsize=8)
    for k in VAL_KEYS:
        if k == "val_grad_rmse_mm_px":
            continue
        v = [r.get(k, float("nan")) for r in rows]
        if np.isfinite(v).any():
            axes[1].plot(ep, v, label=k)
    axes[1].set_yscale("log")
    if not axes[1].lines:
        axes[1].text(0.5, 0.5, "no held-out fingers", ha="center", transform=axes[1].transAxes)
    axes[1].set_xlabel("epoch")
    axes[1].set_title("held-out fingers, 1/8-resolution cell errors")
    if axes[1].lines:
        axes[1].legend(fontsize=8)
    n_front = sum(1 for r in rows if r.get("stage") == 1)
    for ax in axes:
        if 0 < n_front < len(rows):
            ax.axvline(n_front + 0.5, color="grey", ls="--", lw=0.8)
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)
    plt.close(fig)


# ----------------------------------------------------------------------------- the loop

def _lr_at(cfg: TrainConfig, epoch: int, step: int) -> float:
    """Cosine decay from the stage's base rate to a tenth of it over the stage."""
    if epoch < cfg.epochs_front:
        base, e0, n = cfg.lr, 0, cfg.epochs_front
    else:
        base, e0, n = cfg.lr_side, cfg.epochs_front, cfg.epochs_side
    t = ((epoch - e0) * cfg.steps_per_epoch + step) / max(1, n * cfg.steps_per_epoch)
    return base * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, t))))


def _load_init(model: GradNet, path: str, seed: int = 0) -> None:
    """Copy the weights in ``path`` into ``model``; their spec must be the run's spec, or the
    same without the prior input (then the prior's new weights start at zero, so the model
    starts out computing exactly what the init weights compute), or the same with fewer
    channels (``widths`` / ``head``: the weights are widened by ``finger3d.network.widen``,
    which keeps the function up to a 1% symmetry-breaking noise)."""
    from .widen import widen

    init_model, _ = load_weights(path)
    base = replace(model.spec, prior=init_model.spec.prior)
    if (init_model.spec.widths, init_model.spec.head) != (base.widths, base.head):
        try:
            init_model = widen(init_model, base, seed=seed)
        except ValueError as err:
            raise ConfigError(f"{path}: --init weights are {init_model.spec}, the run asks for "
                              f"{model.spec}: {err}") from None
    if init_model.spec == model.spec:
        model.load_state_dict(init_model.state_dict())
        return
    if init_model.spec.prior or replace(init_model.spec, prior=True) != model.spec:
        hint = ("the run does not take the prior input (pass --prior)" if init_model.spec.prior
                else "pass the same --variant/--widths/--head")
        raise ConfigError(f"{path}: --init weights are {init_model.spec}, the run asks for "
                          f"{model.spec}; {hint}")
    # the same network plus the prior input: the gradient block's first convolution gets zero
    # weights for the two new channels (and prior_skip starts at zero), the rest is copied
    state = model.state_dict()
    first = "grad_block.0.0.weight"
    for k, v in init_model.state_dict().items():
        if k == first:
            state[k] = torch.zeros_like(state[k])
            state[k][:, : v.shape[1]] = v
        else:
            state[k] = v
    model.load_state_dict(state)


def train(cfg: TrainConfig, samples: list[Sample] | None = None, resume: bool = True,
          progress: bool = True, cache: str | Path | None = None,
          log: Callable[[str], None] = print) -> dict[str, Any]:
    """Train, checkpointing into ``cfg.out`` after every epoch; returns a summary dict.

    ``samples`` (already prepared) overrides ``cfg.data``. With ``resume`` an existing
    ``checkpoint.pt`` in ``cfg.out`` is continued (same config required for identical results).
    """
    from tqdm import tqdm

    if cfg.patch % 8 or cfg.patch < 32:
        raise ConfigError(f"patch must be a multiple of 8 and >= 32, got {cfg.patch}")
    torch.set_num_threads(cfg.threads)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    refresh = samples is None
    loaded: dict[str, Sample] = {}

    def load_pools():
        nonlocal samples
        if refresh:
            samples = prepare_dataset(cfg.data, cache, progress=progress, loaded=loaded)
        tr, va = split_by_finger(samples, cfg.val_fraction, cfg.seed)
        fr = [s for s in tr if s.meta.get("view", "front") == "front"] or tr
        return tr, va, fr

    train_s, val_s, front = load_pools()
    log(f"data: {len(samples)} captures, {len(train_s)} train ({len(front)} front), "
        f"{len(val_s)} held-out")

    torch.manual_seed(cfg.seed)
    model = GradNet(ModelSpec(variant=cfg.variant, widths=tuple(cfg.widths), head=cfg.head,
                              prior=cfg.prior))
    if cfg.init:
        _load_init(model, cfg.init, seed=cfg.seed)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    rows: list[dict[str, Any]] = []
    start_epoch = 0
    elapsed_before = 0.0
    ck = out / "checkpoint.pt"
    if resume and ck.exists():
        state = torch.load(ck, map_location="cpu", weights_only=False)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optim"])
        rows = state["rows"]
        start_epoch = state["epoch"] + 1
        elapsed_before = state.get("elapsed", 0.0)
        log(f"resumed from {ck} at epoch {start_epoch}")
    (out / "train_config.json").write_text(json.dumps(cfg.to_dict(), indent=2, default=str))

    n_epochs = cfg.epochs_front + cfg.epochs_side
    stopped_early = False
    for epoch in range(start_epoch, n_epochs):
        stage = 1 if epoch < cfg.epochs_front else 2
        if refresh and epoch > start_epoch:   # the generator may still be adding fingers
            train_s, val_s, front = load_pools()
        pool = front if stage == 1 else train_s
        rng = np.random.default_rng([cfg.seed, epoch])
        torch.manual_seed(cfg.seed * 100003 + epoch)
        model.train()
        sums = {k: 0.0 for k in LOSS_KEYS}
        t0 = time.perf_counter()
        bar = tqdm(range(cfg.steps_per_epoch), desc=f"epoch {epoch + 1}/{n_epochs} (stage {stage})",
                   disable=not progress, unit="step", mininterval=5.0)
        for step in bar:
            for g in opt.param_groups:
                g["lr"] = _lr_at(cfg, epoch, step)
            x, lab = batch(pool, cfg.batch_size, cfg.patch, rng, cfg.augment, cfg.prior)
            outp = model(x)
            loss, terms = total_loss(outp, lab, cfg.loss)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            for k in LOSS_KEYS:
                sums[k] += terms.get(k, float("nan"))
            bar.set_postfix(loss=f"{terms['total']:.3f}", grad=f"{terms['grad_mse']:.4f}")
        row: dict[str, Any] = {"epoch": epoch + 1, "stage": stage, "lr": _lr_at(cfg, epoch, 0),
                               "seconds": round(time.perf_counter() - t0, 1),
                               "n_train": len(pool), "n_val": len(val_s)}
        row.update({k: v / cfg.steps_per_epoch for k, v in sums.items()})
        row.update(cell_errors(model, val_s) if val_s else {k: float("nan") for k in VAL_KEYS})
        rows.append(row)
        elapsed = elapsed_before + time.perf_counter() - t_start
        torch.save({"model": model.state_dict(), "optim": opt.state_dict(), "rows": rows,
                    "epoch": epoch, "elapsed": elapsed, "config": cfg.to_dict()}, ck)
        write_log(rows, out / "train_log.csv", out / "train_log.png" if cfg.plot else None)
        log(f"epoch {epoch + 1}: total {row['total']:.4f} grad_mse {row['grad_mse']:.5f} "
            f"val slope {row['val_slope_rmse']:.4f} ori {row['val_ori_err_deg']:.2f} deg "
            f"period {row['val_period_rmse_px']:.3f} px ({row['seconds']} s)")
        if cfg.max_minutes is not None and elapsed > 60 * cfg.max_minutes and epoch + 1 < n_epochs:
            log(f"time budget of {cfg.max_minutes} min reached after epoch {epoch + 1}; stopping")
            stopped_early = True
            break
    elapsed = elapsed_before + time.perf_counter() - t_start
    meta = {"train_config": cfg.to_dict(), "epochs_done": len(rows), "wall_seconds": elapsed,
            "n_train": len(train_s), "n_val": len(val_s), "final": rows[-1] if rows else {},
            "stopped_early": stopped_early, "torch": torch.__version__}
    save_weights(model, out / "gradnet.pt", meta=json.loads(json.dumps(meta, default=str)))
    return meta
