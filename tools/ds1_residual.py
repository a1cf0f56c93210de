"""Residual distortion of every unwarp against the device print, ds1 view 0 (front).

For each bundled ds1 front photo (``assets/real/ds1/raw/*_0.png``, rig ds1 scale) and each
unwarp method: ``compare_prints(print, device print of the finger's other capture)`` — the NBIS
score and the residual RMS / p90 (mm) after the similarity alignment, as the app shows them.
Prints the per-finger table, the medians per method, and per finger whether the method with
the lowest residual RMS is the one with the highest score. Usage::

    .venv/bin/python tools/ds1_residual.py [--out test-artifacts/ds1_residual.json]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

METHODS = ("raw", "cylindrical", "ellipsoidal", "nonparametric", "rotate", "rotate+unwarp")


def main(argv: list[str] | None = None) -> int:
    import finger3d
    from finger3d.evaluation.compare import compare_prints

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
        for method in METHODS:
            res = rec.unwarp(method)
            c = compare_prints(res.image, ref, print_mask=res.mask)
            row[method] = {"score": int(c.score), "rms_mm": round(float(c.residual_rms_mm), 4),
                           "p90_mm": round(float(c.residual_p90_mm), 4)}
        lowest = min(METHODS, key=lambda m: row[m]["rms_mm"])
        best = max(row[m]["score"] for m in METHODS)
        row["lowest_rms"], row["lowest_rms_is_highest_score"] = lowest, row[lowest]["score"] == best
        rows.append(row)
        print(photo.name, " ".join(f"{m} {row[m]['score']}/{row[m]['rms_mm']:.3f}" for m in METHODS),
              "| lowest RMS:", lowest, "highest score?", row["lowest_rms_is_highest_score"], flush=True)
    medians = {m: {"score": statistics.median(r[m]["score"] for r in rows),
                   "rms_mm": round(statistics.median(r[m]["rms_mm"] for r in rows), 4),
                   "p90_mm": round(statistics.median(r[m]["p90_mm"] for r in rows), 4)}
               for m in METHODS}
    agree = sum(r["lowest_rms_is_highest_score"] for r in rows)
    out = {"fingers": rows, "medians": medians, "lowest_rms_is_highest_score": f"{agree} of {len(rows)}"}
    print(json.dumps({"medians": medians, "lowest_rms_is_highest_score": out["lowest_rms_is_highest_score"]},
                     indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
