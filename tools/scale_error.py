"""Scale error of the preprocessing on a synthetic set, per period estimator: the estimated scale
against the one that brings the *true* mean period of the same disk to the target period.

    python tools/scale_error.py data-cache/test-s2000 [--methods xsignature,fourier,autocorrelation]
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    import cv2

    from finger3d.config import PreprocessConfig
    from finger3d.groundtruth import load_truth_file
    from finger3d.io import read_image
    from finger3d.preprocess import preprocess

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", type=Path, help="a `finger3d synth` folder")
    ap.add_argument("--methods", default="xsignature,fourier,autocorrelation")
    args = ap.parse_args(argv)
    with open(args.folder / "manifest.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["kind"] == "contactless" and r["truth"]]
    for method in args.methods.split(","):
        cfg = PreprocessConfig(period_method=method)
        errors = []
        for r in rows:
            image, truth = read_image(args.folder / r["image"]), load_truth_file(args.folder / r["truth"])
            p = preprocess(image, cfg)
            cx, cy = cv2.invertAffineTransform(p.transform) @ np.array([*p.disk_centre_xy, 1.0])
            radius = p.disk_radius_px / p.scale                       # input px
            yy, xx = np.mgrid[0:image.shape[0], 0:image.shape[1]]
            period = np.asarray(truth.period, np.float32)
            disk = (((xx - cx) ** 2 + (yy - cy) ** 2 <= radius ** 2) & np.asarray(truth.mask, bool)
                    & np.isfinite(period))
            errors.append(p.scale * float(np.mean(period[disk])) / cfg.target_ridge_period_px - 1)
        e = 100 * np.array(errors)
        print(f"{method:16s} {len(e)} views: median {np.median(e):+.1f}%, median |error| "
              f"{np.median(np.abs(e)):.1f}%, largest |error| {np.abs(e).max():.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
