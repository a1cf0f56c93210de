"""Residual distortion of every unwarp against the device print, ds1 view 0 (front).

For each bundled ds1 front photo (``assets/real/ds1/raw/*_0.png``, rig ds1 scale) and each
unwarp method: ``compare_prints(print, device print of the finger's other capture)`` — the NBIS
score and the residual RMS / p90 (mm) after the similarity alignment, as the app shows them
(the cylindrical print first; the ridge polarity it found is given to the others).
Prints the per-finger table, the medians per method, and per finger whether the method with
the lowest residual RMS is the one with the highest score, both on each print's own overlap
with the device print and on the overlaps' intersection (the same skin for every method: the
prints cover different areas, and the raw print's smaller, central overlap is the least
distorted part of any print). Usage::

    .venv/bin/python tools/ds1_residual.py [--out test-artifacts/ds1_residual.json]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

METHODS = ("cylindrical", "raw", "ellipsoidal", "nonparametric", "rotate", "rotate+unwarp")


def main(argv: list[str] | None = None) -> int:
    import finger3d
    from finger3d.evaluation.compare import compare_prints, found_polarity, prepare_reference

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "test-artifacts" / "ds1_residual.json")
    args = ap.parse_args(argv)
    root = ROOT / "assets" / "real" / "ds1"
    rows = []
    for photo in sorted((root / "raw").glob("*_*_*_0.png")):
        subject, finger, _capture, _view = photo.stem.split("_")
        ref = root / "sire" / f"SIRE-{subject}_{finger}_2.png"
        if not ref.is_file():
            continue
        rec = finger3d.reconstruct(photo, rig="ds1")
        row = {"photo": photo.name, "reference": ref.name}
        prepared, polarity = prepare_reference(ref), "auto"
        comparisons = {}
        for method in METHODS:
            res = rec.unwarp(method)
            c = comparisons[method] = compare_prints(res.image, prepared, print_mask=res.mask,
                                                     polarity=polarity)
            if polarity == "auto":
                polarity = found_polarity(c) or "auto"
        # the same skin for every method: the overlaps' intersection (all in the reference's frame)
        common = np.logical_and.reduce([c.overlap for c in comparisons.values()])
        for method, c in comparisons.items():
            row[method] = {"score": int(c.score), "rms_mm": round(float(c.residual_rms_mm), 4),
                           "p90_mm": round(float(c.residual_p90_mm), 4),
                           "overlap_mm2": round(c.overlap_mm2, 1),
                           "rms_common_mm": round(float(np.sqrt(np.nanmean(c.residual_mm[common] ** 2))), 4)
                           if common.sum() > 100 else None}
        best = max(row[m]["score"] for m in METHODS)
        lowest = min(METHODS, key=lambda m: row[m]["rms_mm"])
        row["lowest_rms"], row["lowest_rms_is_highest_score"] = lowest, row[lowest]["score"] == best
        if row[METHODS[0]]["rms_common_mm"] is not None:
            low_c = min(METHODS, key=lambda m: row[m]["rms_common_mm"])
            row["lowest_common_rms"] = low_c
            row["lowest_common_rms_is_highest_score"] = row[low_c]["score"] == best
        row["common_overlap_mm2"] = round(float(common.sum()) * 0.0508 ** 2, 1)
        rows.append(row)
        print(photo.name, " ".join(f"{m} {row[m]['score']}/{row[m]['rms_mm']:.3f}/{row[m]['rms_common_mm']}"
                                   for m in METHODS),
              "| lowest RMS:", lowest, row["lowest_rms_is_highest_score"],
              "| on the common overlap:", row.get("lowest_common_rms"),
              row.get("lowest_common_rms_is_highest_score"), flush=True)
    medians = {m: {"score": statistics.median(r[m]["score"] for r in rows),
                   "rms_mm": round(statistics.median(r[m]["rms_mm"] for r in rows), 4),
                   "p90_mm": round(statistics.median(r[m]["p90_mm"] for r in rows), 4),
                   "overlap_mm2": round(statistics.median(r[m]["overlap_mm2"] for r in rows), 1),
                   "rms_common_mm": round(statistics.median(r[m]["rms_common_mm"] for r in rows
                                                            if r[m]["rms_common_mm"] is not None), 4)}
               for m in METHODS}
    agree = sum(r["lowest_rms_is_highest_score"] for r in rows)
    agree_c = sum(bool(r.get("lowest_common_rms_is_highest_score")) for r in rows)
    out = {"fingers": rows, "medians": medians,
           "lowest_rms_is_highest_score": f"{agree} of {len(rows)}",
           "lowest_common_rms_is_highest_score": f"{agree_c} of {len(rows)}"}
    print(json.dumps({k: v for k, v in out.items() if k != "fingers"}, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
