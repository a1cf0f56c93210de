"""Residual distortion of every unwarp against the device print, ds1 view 0 (front).

For each bundled ds1 front photo (``assets/real/ds1/raw/*_0.png``, rig ds1 scale) and each
unwarp method: ``compare_prints(print, device print of the finger's other capture)`` — the NBIS
score and the residual RMS / p90 (mm) after the similarity alignment, as the app shows them
(the cylindrical print first; the ridge polarity it found is given to the others)
(:func:`finger3d.evaluation.residuals.ds1_residuals`, also a section of ``finger3d report``).
Prints the per-finger line, the medians per method, and per finger whether the method with
the lowest residual RMS is the one with the highest score, both on each print's own overlap
with the device print and on the overlaps' intersection. Usage::

    .venv/bin/python tools/ds1_residual.py [--ds1 DIR] [--out test-artifacts/ds1_residual.json]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    from finger3d.evaluation.residuals import ds1_residuals

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ds1", type=Path, default=None, help="ds1 folder (default: the shipped half-size set)")
    ap.add_argument("--out", type=Path, default=ROOT / "test-artifacts" / "ds1_residual.json")
    args = ap.parse_args(argv)
    table = ds1_residuals(args.ds1, log=lambda line: print(line, flush=True))
    out = table.to_dict()
    print(table.markdown())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
