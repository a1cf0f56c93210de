"""`finger3d train-refiner`: train the whole-finger refiner on a network's own outputs."""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import time
from pathlib import Path

HELP = "train the whole-finger refiner of a trained network's slopes (stored with its weights)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..network.refine import RefinerTrainConfig

    d = RefinerTrainConfig()
    p.add_argument("--data", type=Path, required=True,
                   help="the training folder of the network (`finger3d synth` folder, or photos "
                        "with depth maps), prepared in its .gradnet-cache like `finger3d train`")
    p.add_argument("--weights", type=Path, default=None,
                   help="the network (default: the shipped assets/weights/gradnet.pt)")
    p.add_argument("--out", type=Path, required=True,
                   help="run folder: gradnet.pt (the network with the refiner) and "
                        "refiner_log.csv")
    p.add_argument("--copies", type=int, default=4,
                   help="network outputs per training capture, the extra ones on augmented images")
    p.add_argument("--steps", type=int, default=d.steps)
    p.add_argument("--batch", type=int, default=d.batch_size, help="whole captures per step")
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--mean-weight", type=float, default=d.mean_weight,
                   help="weight of the finger-mean slope error in the loss")
    p.add_argument("--depth-weight", type=float, default=d.depth_weight,
                   help="weight of the depth error of the slopes (least squares on the cells) "
                        "in the loss")
    p.add_argument("--ema", type=float, default=d.ema,
                   help="decay of a moving average of the weights, kept as the result (0: off)")
    p.add_argument("--width", type=int, default=d.width, help="refiner channels at 1/8")
    p.add_argument("--seed", type=int, nargs="+", default=[d.seed],
                   help="training seed; several: train one refiner per seed and keep the one "
                        "with the lowest held-out depth error (val_depth_mm; the seeds spread "
                        "widely), all listed in seeds.csv")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--install", action="store_true",
                   help="write the result over assets/weights/gradnet.pt")


def run(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from ..errors import ConfigError
    from ..network.infer import GradientEstimator
    from ..network.refine import RefinerTrainConfig, refiner_examples, train_refiner
    from ..network.train import is_validation_finger, prepare_dataset
    from ..network.weights import DEFAULT_WEIGHTS, save_weights

    if args.copies < 1 or args.steps < 1 or args.batch < 1:
        raise ConfigError("--copies, --steps and --batch must be >= 1")
    torch.set_num_threads(args.threads)
    seeds = list(dict.fromkeys(args.seed))
    base = RefinerTrainConfig(steps=args.steps, batch_size=args.batch, lr=args.lr,
                              mean_weight=args.mean_weight, depth_weight=args.depth_weight,
                              ema=args.ema, seed=seeds[0], width=args.width)
    weights = args.weights or DEFAULT_WEIGHTS
    estimator = GradientEstimator(weights, threads=args.threads, refine=False)
    if estimator.variant == "plain":
        raise ConfigError(f"{weights}: the refiner needs the orientation and period outputs "
                          "(variant 'ours' or 'parallel'), these weights are 'plain'")
    t0 = time.perf_counter()
    samples = prepare_dataset(args.data, Path(args.data) / ".gradnet-cache", progress=True)
    # the augmented copies are drawn once, with the first seed, and shared by every seed's run
    inputs, targets, masks = refiner_examples(samples, estimator, args.copies, seeds[0])
    # hold out the fingers the network's own run held out (its recorded split), for the log
    net_run = estimator.meta.get("train_config", {})
    split = (float(net_run.get("val_fraction", 0.1)), int(net_run.get("seed", 0)))
    held_out = np.repeat([is_validation_finger(str(s.meta.get("finger", "")), *split)
                          for s in samples], args.copies)
    print(f"{len(samples)} captures x {args.copies} = {len(inputs)} examples "
          f"({int(held_out.sum())} of held-out fingers), {time.perf_counter() - t0:.0f} s")
    if len(seeds) > 1 and not held_out.any():
        raise ConfigError(f"{args.data}: no held-out fingers to choose between seeds "
                          f"{seeds} by; give one --seed")
    runs = []
    for seed in seeds:
        if len(seeds) > 1:
            print(f"seed {seed}:")
        cfg = dataclasses.replace(base, seed=seed)
        refiner, rows = train_refiner(inputs, targets, masks, held_out, cfg)
        runs.append((rows[-1]["val_depth_mm"] if rows else float("nan"), seed, cfg, refiner, rows))
    best = min(runs, key=lambda r: r[0]) if len(runs) > 1 else runs[0]
    args.out.mkdir(parents=True, exist_ok=True)
    if len(seeds) > 1:
        with open(args.out / "seeds.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["seed", "val_depth_mm", "val_cell_mse", "kept"])
            for depth, seed, _, _, rows in runs:
                writer.writerow([seed, round(depth, 6), round(rows[-1]["val_cell_mse"], 6),
                                 int(seed == best[1])])
        print("held-out depth by seed: " + ", ".join(f"{s} {d:.3f} mm" for d, s, *_ in runs)
              + f"; kept seed {best[1]}")
    _, _, cfg, refiner, rows = best
    if rows:
        with open(args.out / "refiner_log.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    meta = {"train_config": cfg.to_dict(), "data": str(args.data), "copies": args.copies,
            "seeds_tried": seeds,
            "network": str(weights), "examples": len(inputs),
            "wall_seconds": round(time.perf_counter() - t0, 1), "final": rows[-1] if rows else {}}
    (args.out / "refiner_config.json").write_text(json.dumps(meta, indent=2))
    out = save_weights(estimator.model, args.out / "gradnet.pt", meta=estimator.meta,
                       refiner=refiner, refiner_meta=meta)
    print(f"weights with the refiner: {out} ({meta['wall_seconds'] / 60:.1f} min)")
    if args.install:
        save_weights(estimator.model, DEFAULT_WEIGHTS, meta=estimator.meta, refiner=refiner,
                     refiner_meta=meta)
        print(f"installed into {DEFAULT_WEIGHTS}")
    return 0
