"""`finger3d train`: train the gradient network on synthetic data or on photos with depth maps."""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path

HELP = "train the gradient-estimation network (two stages: front poses, then all poses)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..network.train import TrainConfig

    d = TrainConfig(data="", out="")
    p.add_argument("--data", type=Path, help="training folder: a `finger3d synth` folder "
                   "(manifest.csv with truth) or photos <name>.png with <name>_depth.npy "
                   "(mm); default: generate one with --generate into --cache")
    p.add_argument("--generate", type=int, default=0, metavar="N",
                   help="first generate N synthetic fingers (x3 views x --captures) into --data "
                        "or --cache (resumable)")
    p.add_argument("--captures", type=int, default=2, help="captures per finger when generating")
    p.add_argument("--data-seed", type=int, default=1000, help="dataset seed when generating")
    p.add_argument("--side-cameras", default="rig", choices=["rig", "finger"],
                   help="when generating: the side cameras turn about the rig's axis (rig, default) "
                        "or about the finger's own pitched axis (finger: the shipped weights' sets, "
                        "made before 24 Dec 2026)")
    p.add_argument("--workers", type=int, default=2, help="generator processes")
    p.add_argument("--cache", type=Path, default=Path("data-cache"),
                   help="folder for generated data and runs (git-ignored)")
    p.add_argument("--out", type=Path, help="run folder (default <cache>/runs/<variant>-s<seed>)")
    p.add_argument("--variant", choices=("ours", "plain", "parallel"), default=d.variant)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--epochs-front", type=int, default=d.epochs_front)
    p.add_argument("--epochs-side", type=int, default=d.epochs_side)
    p.add_argument("--steps", type=int, default=d.steps_per_epoch, help="batches per epoch")
    p.add_argument("--batch", type=int, default=d.batch_size)
    p.add_argument("--patch", type=int, default=d.patch, help="patch side, preprocessed px")
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--lr-side", type=float, default=d.lr_side)
    p.add_argument("--widths", type=int, nargs=3, default=list(d.widths))
    p.add_argument("--head", type=int, default=d.head)
    p.add_argument("--prior", action="store_true",
                   help="give the gradient block the ellipse-prior slope of the whole silhouette "
                        "as two more inputs (with --init from weights without it, those start at 0)")
    p.add_argument("--sigma", type=float, default=d.loss.sigma,
                   help="eq. 5 weight kernel, slope units (gradient / 0.05 mm)")
    p.add_argument("--lowfreq", type=float, default=d.loss.lowfreq,
                   help="weight of the slope error averaged over 4x4 cells (32 px) in the gradient "
                        "loss (default 0: the paper's loss)")
    p.add_argument("--threads", type=int, default=d.threads)
    p.add_argument("--max-minutes", type=float, default=None,
                   help="stop after the epoch that crosses this wall time")
    p.add_argument("--init", type=Path, default=None, metavar="WEIGHTS",
                   help="start from these weights (fine-tune), e.g. assets/weights/gradnet.pt; "
                        "weights with fewer --widths/--head channels are widened keeping "
                        "their function (finger3d.network.widen)")
    p.add_argument("--no-resume", action="store_true", help="ignore an existing checkpoint")
    p.add_argument("--install", action="store_true",
                   help="copy the weights and the training log to assets/weights/")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from ..network.losses import LossConfig
    from ..network.train import TrainConfig, train
    from ..network.weights import DEFAULT_WEIGHTS

    data = args.data or (args.cache / f"train-s{args.data_seed}")
    if args.generate:
        from ..network.gen import generate_dataset

        generate_dataset(data, args.generate, args.data_seed, captures=args.captures,
                         workers=args.workers, progress=not args.quiet,
                         side_cameras=args.side_cameras)
    out = args.out or (args.cache / "runs" / f"{args.variant}-s{args.seed}")
    cfg = TrainConfig(data=str(data), out=str(out), variant=args.variant,
                      widths=tuple(args.widths), head=args.head, prior=args.prior, seed=args.seed,
                      patch=args.patch, batch_size=args.batch, steps_per_epoch=args.steps,
                      epochs_front=args.epochs_front, epochs_side=args.epochs_side, lr=args.lr,
                      lr_side=args.lr_side, threads=args.threads, max_minutes=args.max_minutes,
                      loss=replace(LossConfig(), sigma=args.sigma, lowfreq=args.lowfreq),
                      init=str(args.init) if args.init else None)
    cache = Path(data) / ".gradnet-cache"
    meta = train(cfg, resume=not args.no_resume, progress=not args.quiet, cache=cache)
    print(f"weights: {Path(out) / 'gradnet.pt'} ({meta['epochs_done']} epochs, "
          f"{meta['wall_seconds'] / 60:.1f} min)")
    if args.install:
        dst = DEFAULT_WEIGHTS.parent
        dst.mkdir(parents=True, exist_ok=True)
        shutil.copy2(Path(out) / "gradnet.pt", DEFAULT_WEIGHTS)
        for name in ("train_log.csv", "train_log.png"):
            if (Path(out) / name).exists():
                shutil.copy2(Path(out) / name, dst / name)
        print(f"installed into {dst}")
    return 0
