"""Merge `finger3d synth` folders into one training folder, as `finger3d train --data` reads it.

    python tools/merge_synth_sets.py OUT SRC [SRC ...]

OUT gets one sub-folder per source (hard links to its files, copies across file systems) and one
``manifest.csv`` listing every source's rows in the order given, paths prefixed by the
sub-folder. Finger ids stay as they are unless they collide with an earlier source's: such a
source is shifted by the smallest multiple of 1000 above every id so far (the training split
holds fingers out by a hash of the id, so two fingers must not share one). This is how the ds1
rig's network was trained (assets/weights/MODEL_CARD.md, "The ds1 rig's network").
"""
from __future__ import annotations

import argparse
import csv
import os
import shutil
import sys
from pathlib import Path

PATH_COLUMNS = ("image", "truth")


def _link(src: Path, dst: Path) -> None:
    if dst.exists():
        return
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def merge(out: Path, sources: list[Path]) -> int:
    """Write ``out`` from ``sources``; the number of manifest rows."""
    rows: list[dict[str, str]] = []
    fields: list[str] | None = None
    used: set[int] = set()
    for src in sources:
        manifest = src / "manifest.csv"
        if not manifest.is_file():
            raise SystemExit(f"merge_synth_sets: {manifest}: no manifest (not a finger3d synth folder)")
        with manifest.open(newline="") as f:
            reader = csv.DictReader(f)
            fields = fields or list(reader.fieldnames or [])
            if list(reader.fieldnames or []) != fields:
                raise SystemExit(f"merge_synth_sets: {manifest}: columns differ from the first source's")
            got = list(reader)
        ids = {int(r["finger"]) for r in got}
        shift = 0
        if ids & used:
            shift = 1000 * (max(used) // 1000 + 1)
        sub = out / src.name
        sub.mkdir(parents=True, exist_ok=True)
        for r in got:
            for col in PATH_COLUMNS:
                if r.get(col):
                    target = sub / r[col]
                    target.parent.mkdir(parents=True, exist_ok=True)
                    _link(src / r[col], target)
                    r[col] = f"{src.name}/{r[col]}"
            r["finger"] = str(int(r["finger"]) + shift)
        used |= {i + shift for i in ids}
        rows += got
        print(f"{src}: {len(got)} rows, finger ids shifted by {shift}")
    with (out / "manifest.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields or [])
        writer.writeheader()
        writer.writerows(rows)
    return len(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("sources", type=Path, nargs="+")
    args = ap.parse_args(argv)
    n = merge(args.out, args.sources)
    print(f"{args.out / 'manifest.csv'}: {n} rows")
    return 0


if __name__ == "__main__":
    sys.exit(main())
