"""ds1 view 0 scores against the front camera's ppi, each averaged over a small ppi jitter.

A single bozorth3 score of a ds1 print moves by +-20 when the ppi moves by 0.5% (mindtct finds
other minutiae on a print resampled a little differently), so one run per setting cannot tell
two settings 10 points apart. Here every (finger, ppi, unwarp) score is the mean over prints at
ppi x exp({-0.008, 0, +0.008}); the grid spans 835-910 ppi. Against the device print of the same
capture (what ``finger3d calibrate`` fits on) and of the other capture (the issue's protocol);
then the ppi picked on one subject's same-capture curve is scored on the other subject.

    python tools/experiments/ds1_ppi_jitter.py [--ds1 ../shared/data/ds1]   # ~3 min
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
GRID = (835, 850, 865, 880, 895, 910)
JITTER = np.exp(np.array([-0.008, 0.0, 0.008]))
METHODS = ("raw", "ellipsoidal", "cylindrical")


def sweep(ds1: Path) -> dict:
    """finger -> ppi -> "method|capture" -> mean score over the jitter."""
    import finger3d
    from finger3d.evaluation import matching
    from finger3d.evaluation.compare import prepare_reference
    from finger3d.evaluation.verification import _unwarp_out
    from finger3d.io import read_image
    from finger3d.rig import load_rig

    rig = load_rig("ds1")
    out = {}
    for photo in sorted((ds1 / "raw").glob("*/*_1_0.png")):
        finger = photo.stem[:-len("_1_0")]
        subject = finger.split("_")[0]
        img = read_image(photo)
        refs = {c: prepare_reference(ds1 / "sire" / subject / f"SIRE-{finger}_{c}.bmp").template
                for c in ("1", "2")}
        out[finger] = {}
        for ppi in GRID:
            scores = {f"{m}|{c}": [] for m in METHODS for c in refs}
            for j in JITTER:
                views = tuple(dataclasses.replace(v, input_ppi=ppi * j, ppi_interval=None)
                              if v.index == 0 else v for v in rig.views)
                rec = finger3d.reconstruct(img, rig=dataclasses.replace(rig, views=views), view="0")
                for m in METHODS:
                    p = _unwarp_out(rec.unwarp(m))
                    t = matching.extract(p.image, mask=p.mask)
                    for c, ref in refs.items():
                        scores[f"{m}|{c}"].append(matching.compare(t, ref))
            out[finger][str(ppi)] = {k: float(np.mean(v)) for k, v in scores.items()}
        print(finger, "done", flush=True)
    return out


def report(res: dict) -> None:
    fingers = sorted(res)
    for m in METHODS:
        for c, what in (("1", "same capture"), ("2", "other capture")):
            a = np.array([[res[f][str(g)][f"{m}|{c}"] for g in GRID] for f in fingers])
            print(f"{m:12s} vs {what:13s} median " + " ".join(f"{g}:{v:4.0f}" for g, v in zip(GRID, np.median(a, 0)))
                  + "   mean " + " ".join(f"{v:4.0f}" for v in a.mean(0)))
        held = []
        for s in sorted({f.split("_")[0] for f in fingers}):
            train = [f for f in fingers if f.split("_")[0] != s]
            curve = np.median([[res[f][str(g)][f"{m}|1"] for g in GRID] for f in train], 0)
            g = GRID[int(np.argmax(curve))]
            held += [res[f][str(g)][f"{m}|2"] for f in fingers if f.split("_")[0] == s]
            print(f"    subject {s} scored at {g} ppi (picked on the other subject, same capture)")
        print(f"    leave-one-subject-out, other capture: median {np.median(held):.0f}, mean {np.mean(held):.0f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ds1", type=Path, default=Path("/work/shared/data/ds1"))
    ap.add_argument("--json", type=Path, default=ROOT / "data-cache" / "ds1-ppi-sweep-unwarp.json")
    ap.add_argument("--reuse", action="store_true", help="report the saved sweep without rerunning it")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    if args.reuse and args.json.is_file():
        res = json.loads(args.json.read_text())
    else:
        res = sweep(args.ds1)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1))
    report(res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
