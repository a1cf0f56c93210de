"""Compare network weights on ds1 with every score averaged over a small ppi jitter.

The issue-19 table (each view of capture 1 against the device print of capture 2, the bundled
rig) from single runs moves by +-20 per score when the ppi moves by 0.5%, which is as large as
the differences between two networks. Here every probe's print is made at the rig's ppi x
{0.992, 1, 1.008}, and each genuine and impostor score is the mean over the three; median
genuine, EER and impostor maximum per view and unwarp, per set of weights, side by side.

    python tools/experiments/ds1_weights_jitter.py --weights shipped=assets/weights/gradnet.pt \\
        --weights mix=data-cache/runs/ft-mix/gradnet.pt [--ds1 ../shared/data/ds1]   # ~3 min each

``--weights prior=prior`` scores the ellipse prior's shape (``ShapeSource``) instead of a network's.
``--scale loso`` scores each subject's photos with the ppi calibrated on the other subject
(``tools/ds1_eval.py --scale loso``'s rigs, ~1 min more) instead of the bundled rig's.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
JITTER = np.exp(np.array([-0.008, 0.0, 0.008]))
METHODS = ("raw", "ellipsoidal", "cylindrical", "rotate+unwarp")


def loso_rigs(ds1: Path) -> dict:
    """Subject -> the bundled rig with its ppi calibrated on the other subject."""
    sys.path.insert(0, str(ROOT / "tools"))
    from ds1_eval import loso_rigs as calibrated
    from finger3d.rig import load_rig

    return calibrated(ds1, load_rig("ds1"), lambda *a: None)


def scores(ds1: Path, weights: Path | None, rigs: dict | None = None) -> dict:
    """(view, method) -> {"genuine": [...], "impostor": [...]} of jitter-averaged scores;
    ``weights`` None: the ellipse prior's shape instead of a network's; ``rigs``: subject -> rig
    (default: the bundled rig for every photo)."""
    import finger3d
    from finger3d.config import NetworkConfig, PipelineConfig
    from finger3d.evaluation import matching
    from finger3d.evaluation.compare import prepare_reference
    from finger3d.evaluation.protocols import Sample
    from finger3d.evaluation.verification import ShapeSource, _unwarp_out
    from finger3d.io import read_image
    from finger3d.rig import load_rig

    bundled = load_rig("ds1")
    config = PipelineConfig(network=NetworkConfig(weights=weights))
    photos = sorted((ds1 / "raw").glob("*/*_1_?.png"))
    fingers = sorted({p.stem[:-len("_1_0")] for p in photos})
    refs = {f: prepare_reference(ds1 / "sire" / f.split("_")[0] / f"SIRE-{f}_2.bmp").template
            for f in fingers}
    out: dict = {}
    for photo in photos:
        finger, view = photo.stem[:-len("_1_0")], photo.stem[-1]
        img = read_image(photo)
        rig = (rigs or {}).get(finger.split("_")[0], bundled)
        got = {m: np.zeros(len(fingers)) for m in METHODS}
        for j in JITTER:
            views = tuple(dataclasses.replace(v, input_ppi=v.input_ppi * j, ppi_interval=None)
                          for v in rig.views)
            jittered = dataclasses.replace(rig, views=views)
            if weights is None:                   # the ellipse prior's shape, no network
                sample = Sample(photo.stem, str(photo), finger, 1, view, "contactless")
                prints = ShapeSource(shape="prior", rig=jittered)(sample, METHODS)
            else:
                rec = finger3d.reconstruct(img, config, rig=jittered, view=view)
                prints = {m: _unwarp_out(rec.unwarp(m)) for m in METHODS}
            for m in METHODS:
                p = prints[m]
                t = matching.extract(p.image, mask=p.mask)
                got[m] += [matching.compare(t, refs[f]) / JITTER.size for f in fingers]
        for m in METHODS:
            cell = out.setdefault(f"{view}|{m}", {"genuine": [], "impostor": []})
            for f, s in zip(fingers, got[m]):
                cell["genuine" if f == finger else "impostor"].append(float(s))
        print(photo.name, "done", flush=True)
    return out


def table(results: dict[str, dict]) -> None:
    from finger3d.evaluation.metrics import eer

    labels = list(results)
    print("median genuine / EER % / impostor max, scores averaged over the ppi jitter")
    print(f"{'view':5s} {'unwarp':14s}" + "".join(f"{lab:>26s}" for lab in labels))
    for view in ("0", "1", "2", "all"):
        for m in METHODS:
            cells = []
            for lab in labels:
                keys = [f"{v}|{m}" for v in ("0", "1", "2")] if view == "all" else [f"{view}|{m}"]
                g = np.concatenate([results[lab][k]["genuine"] for k in keys])
                i = np.concatenate([results[lab][k]["impostor"] for k in keys])
                cells.append(f"{np.median(g):7.1f} / {100 * eer(g, i).eer:5.1f}% / {i.max():5.1f}")
            print(f"{view:5s} {m:14s}" + "".join(f"{c:>26s}" for c in cells))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ds1", type=Path, default=Path("/work/shared/data/ds1"))
    ap.add_argument("--weights", action="append", required=True, metavar="LABEL=PATH")
    ap.add_argument("--scale", choices=("rig", "loso"), default="rig")
    ap.add_argument("--json", type=Path, default=ROOT / "data-cache" / "ds1-weights-jitter.json")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    saved = json.loads(args.json.read_text()) if args.json.is_file() else {}
    results = {}
    rigs = None
    for item in args.weights:
        label, _, path = item.partition("=")
        if path == "prior":
            key = "prior"
        else:
            st = Path(path).stat()
            key = f"{Path(path).resolve()}:{st.st_size}:{st.st_mtime_ns}"
        key += ":loso" if args.scale == "loso" else ""
        if key not in saved and args.scale == "loso" and rigs is None:
            rigs = loso_rigs(args.ds1)
        results[label] = saved.get(key) or scores(args.ds1, None if path == "prior" else Path(path), rigs)
        saved[key] = results[label]
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(saved))
    table(results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
