"""Fine-tune on synthetic captures plus the ds1 shape-from-silhouette labels, leave-one-subject-out.

Issue 19, step 3: "fine-tune on the mix (synthetic plus the real SfS labels), leave-one-subject-
out on ds1". ``train SUBJECT`` fine-tunes the shipped network on a synthetic folder plus the
capture-1 photos of one ds1 subject with their SfS depth (``tools/ds1_sfs_labels.py``; labels the
paper's way, ``finger3d.network.data.prepare_depth``), each real photo repeated ``--copies``
times in the pool. ``score`` runs ``ds1_weights_jitter.scores`` for the two runs and the
reference weights and prints, per view, each network's median genuine / EER over the fingers of
the subject it did *not* see (impostors: those probes against every other finger's device print).

    python tools/experiments/ds1_real_label_finetune.py train 1 --out data-cache/runs/ft-real-s1
    python tools/experiments/ds1_real_label_finetune.py train 2 --out data-cache/runs/ft-real-s2
    python tools/experiments/ds1_real_label_finetune.py score data-cache/runs/ft-real-s1 \\
        data-cache/runs/ft-real-s2 --reference shipped=assets/weights/gradnet.pt
"""
from __future__ import annotations

import argparse
import json
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools" / "experiments"))
SUBJECTS = {"1": ("1_1", "1_2", "1_3", "1_4"), "2": ("2_6", "2_7", "2_8", "2_9", "2_10")}


def real_samples(ds1: Path, labels: Path, fingers, copies: int) -> list:
    """Prepared samples of the capture-1 photos of ``fingers`` with their SfS depth, repeated."""
    from finger3d.io import read_image
    from finger3d.network.data import prepare_depth

    out = []
    for f in fingers:
        for v in (0, 1, 2):
            stem = f"{f}_1_{v}"
            with np.load(labels / f"{stem}.npz") as z:
                depth = z["depth_input"].astype(np.float32)
            s = prepare_depth(read_image(ds1 / "raw" / f.split("_")[0] / f"{stem}.png"), depth,
                              meta={"view": ("front", "side1", "side2")[v], "finger": f"ds1-{f}"})
            out += [s] * copies
    return out


def train(args) -> int:
    from finger3d.network.losses import LossConfig
    from finger3d.network.train import TrainConfig, prepare_dataset
    from finger3d.network.train import train as run_training

    synthetic = prepare_dataset(args.synthetic, Path(args.synthetic) / ".gradnet-cache", progress=False)
    real = real_samples(args.ds1, args.labels, SUBJECTS[args.subject], args.copies)
    print(f"{len(synthetic)} synthetic captures + {len(real) // args.copies} real x {args.copies}")
    cfg = TrainConfig(data=f"{args.synthetic} + ds1 subject {args.subject} x {args.copies}",
                      out=str(args.out), widths=(12, 24, 48), head=48, seed=0, steps_per_epoch=200,
                      epochs_front=0, epochs_side=args.epochs, lr_side=1e-4, threads=1,
                      max_minutes=args.max_minutes, loss=replace(LossConfig(), sigma=6.0),
                      init=str(ROOT / "assets" / "weights" / "gradnet.pt"))
    run_training(cfg, samples=synthetic + real, progress=False)
    return 0


def _with_refiner(run: Path) -> Path:
    """The run's network with the shipped refiner attached (written next to it)."""
    import torch

    out = run / "gradnet_with_refiner.pt"
    shipped = torch.load(ROOT / "assets" / "weights" / "gradnet.pt", map_location="cpu", weights_only=False)
    net = torch.load(run / "gradnet.pt", map_location="cpu", weights_only=False)
    net["refiner"] = shipped["refiner"]
    torch.save(net, out)
    return out


def score(args) -> int:
    from ds1_weights_jitter import METHODS, scores

    from finger3d.evaluation.metrics import eer

    warnings.simplefilter("ignore")
    photos = sorted((args.ds1 / "raw").glob("*/*_1_0.png"))
    order = [p.stem[:-len("_1_0")] for p in photos]           # the genuine lists' finger order
    n = len(order)
    runs = {"1": Path(args.runs[0]), "2": Path(args.runs[1])}
    cache = {}

    def res(path: Path) -> dict:
        key = str(path)
        if key not in cache:
            cache[key] = scores(args.ds1, path)
        return cache[key]

    def held_out(get) -> dict:
        """(view, method) -> (genuine, impostor) over the held-out fingers; ``get(subject)`` is
        the result of the network scored on ``subject``'s fingers."""
        table = {}
        for key in [f"{v}|{m}" for v in "012" for m in METHODS]:
            g, i = [], []
            for k, f in enumerate(order):
                cell = get(f.split("_")[0])[key]
                g.append(cell["genuine"][k])
                i += cell["impostor"][k * (n - 1):(k + 1) * (n - 1)]
            table[key] = (np.array(g), np.array(i))
        return table

    other = {"1": "2", "2": "1"}          # subject scored -> run trained on the other one
    tables = {"real labels, LOSO": held_out(lambda s: res(_with_refiner(runs[other[s]])))}
    for item in args.reference:
        label, _, path = item.partition("=")
        tables[label] = held_out(lambda s, p=Path(path): res(p))
    print("median genuine / EER % (held-out subject's probes), scores averaged over the ppi jitter")
    print(f"{'view':5s} {'unwarp':14s}" + "".join(f"{lab:>24s}" for lab in tables))
    for view in ("0", "1", "2", "all"):
        for m in METHODS:
            cells = []
            for t in tables.values():
                keys = [f"{v}|{m}" for v in "012"] if view == "all" else [f"{view}|{m}"]
                g = np.concatenate([t[k][0] for k in keys])
                i = np.concatenate([t[k][1] for k in keys])
                cells.append(f"{np.median(g):7.1f} / {100 * eer(g, i).eer:5.1f}%")
            print(f"{view:5s} {m:14s}" + "".join(f"{c:>24s}" for c in cells))
    if args.json:
        args.json.write_text(json.dumps({lab: {k: [v[0].tolist(), v[1].tolist()] for k, v in t.items()}
                                         for lab, t in tables.items()}))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("subject", choices=sorted(SUBJECTS))
    t.add_argument("--out", type=Path, required=True)
    t.add_argument("--synthetic", type=Path, default=ROOT / "data-cache" / "train-mixall")
    t.add_argument("--labels", type=Path, default=ROOT / "data-cache" / "sfs-ds1-full")
    t.add_argument("--copies", type=int, default=20)
    t.add_argument("--epochs", type=int, default=15)
    t.add_argument("--max-minutes", type=float, default=30.0)
    s = sub.add_parser("score")
    s.add_argument("runs", nargs=2, help="the run trained on subject 1, then on subject 2")
    s.add_argument("--reference", action="append", default=[], metavar="LABEL=WEIGHTS")
    s.add_argument("--json", type=Path)
    for p in (t, s):
        p.add_argument("--ds1", type=Path, default=ROOT.parent / "shared" / "data" / "ds1")
    args = ap.parse_args(argv)
    return train(args) if args.cmd == "train" else score(args)


if __name__ == "__main__":
    raise SystemExit(main())
