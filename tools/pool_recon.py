"""Pool the per-capture CSVs of several `finger3d eval-recon --csv` runs: the mean depth error
per method and pose, set by set and over all captures together.

    finger3d eval-recon --data data-cache/test-s2000 --no-baselines --csv a-test.csv
    finger3d eval-recon --data data-cache/val-s3000 --no-baselines --csv a-val.csv
    python tools/pool_recon.py a-test.csv a-val.csv

Columns (mm, mean over captures; front / side): `dep` (the paper's protocol), `dep_aligned`
(best offset removed), `dep_tilt` (best plane removed), `dep_pitch_only` (what the capture's pitch
alone costs a method that cannot see it).
"""
from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import numpy as np

COLUMNS = ("dep", "dep_aligned", "dep_tilt", "dep_pitch_only")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("csv", type=Path, nargs="+", help="per-capture CSVs of `finger3d eval-recon --csv`")
    args = ap.parse_args(argv)
    # errors[column][method][pose][file] -> per-capture values
    errors: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(lambda: defaultdict(list))))
    for path in args.csv:
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                pose = "front" if r["view"] == "front" else "side"
                for c in COLUMNS:
                    errors[c][r["method"]][pose][path].append(float(r[c]))
    names = [p.stem for p in args.csv]
    for c in COLUMNS:
        print(f"== {c} (mm, mean over captures, front / side)")
        print(f"{'method':18s} " + "  ".join(f"{n:>13s}" for n in names) + "  |        pooled   n")
        for method, by_pose in errors[c].items():
            cells = []
            for path in args.csv:
                f, s = by_pose["front"].get(path, []), by_pose["side"].get(path, [])
                cells.append(f"{np.mean(f):.3f}/{np.mean(s):.3f}" if f and s else "-")
            front = [v for p in args.csv for v in by_pose["front"].get(p, [])]
            side = [v for p in args.csv for v in by_pose["side"].get(p, [])]
            print(f"{method:18s} " + "  ".join(f"{x:>13s}" for x in cells)
                  + f"  | {np.mean(front):.3f}/{np.mean(side):.3f}  {len(front)}/{len(side)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
