"""The mean ridge period of real 500 ppi contact prints, by the period rule's own estimator.

    python tools/contact_period.py [--fvc DIR] [--sire DIR]

Measures, with ``finger3d.preprocess`` at a fixed scale of 1 (so the central-disk period of the
period rule is read, not normalised), every FVC2002 DB2_B print resampled 569 -> 500 ppi and
every ds1 device print (taken as 500 ppi). Prints the mean per set, the pooled mean (the value
of ``finger3d.units.CONTACT_RIDGE_PERIOD_500PPI_PX``) and the sd of log(per-finger mean period)
over the FVC2002 fingers (``PERIOD_RULE_SCALE_ERROR``: what a per-photo period rule copies into
the scale). Defaults: the shipped copies in assets/real (lossless, same pixels).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

REAL = Path(__file__).resolve().parent.parent / "assets" / "real"


def disk_period(image: np.ndarray) -> float:
    """Central-disk mean ridge period of ``image`` in its own px (NaN when none is found)."""
    from finger3d.config import PreprocessConfig
    from finger3d.errors import Finger3DError
    from finger3d.preprocess import preprocess

    try:
        return float(preprocess(image, PreprocessConfig(fixed_scale=1.0)).input_ridge_period_px)
    except Finger3DError:
        return float("nan")


def main(argv=None) -> int:
    import cv2

    from finger3d.io import read_image

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fvc", type=Path, default=REAL / "fvc2002_db2b")
    ap.add_argument("--sire", type=Path, default=REAL / "ds1" / "sire")
    args = ap.parse_args(argv)
    fvc: dict[str, list[float]] = {}
    for f in sorted(p for p in args.fvc.rglob("*") if p.suffix.lower() in (".png", ".tif")):
        img = cv2.resize(read_image(f), None, fx=500 / 569, fy=500 / 569, interpolation=cv2.INTER_AREA)
        fvc.setdefault(f.stem.split("_")[0], []).append(disk_period(img))
    sire = [disk_period(read_image(f)) for f in sorted(args.sire.rglob("SIRE-*"))]
    fv = np.array([p for ps in fvc.values() for p in ps])
    sv = np.array(sire)
    for name, a in (("FVC2002 DB2_B at 500 ppi", fv), ("ds1 device prints", sv)):
        print(f"{name}: mean {np.nanmean(a):.2f} px over {np.isfinite(a).sum()} of {a.size} prints")
    print(f"pooled mean: {np.nanmean(np.concatenate([fv, sv])):.2f} px at 500 ppi")
    means = np.array([np.nanmean(ps) for ps in fvc.values()])
    print(f"per-finger means (FVC2002): {means.min():.2f}-{means.max():.2f} px; sd of log "
          f"{np.std(np.log(means), ddof=1):.3f} (the period rule's expected scale error)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
