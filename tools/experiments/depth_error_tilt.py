"""Per capture of a synthetic set: how much of the network's depth error is a tilt of the whole
finger, and how the tilt follows the capture's pitch.

    python tools/experiments/depth_error_tilt.py data-cache/test-s2000

For each capture (pipeline with the shipped weights, truth brought into the preprocessed frame,
3 px margin removed, truth re-zeroed at the integration start point as in the paper): the depth
RMSE, after removing the best offset, after the best plane a x + b y + c (x, y in mm), the
plane's slopes a, b (dimensionless) and the capture's pitch and roll (deg, from the generator's
meta). Last lines: RMS over captures per pose.

Column "pitch only": the depth RMSE (best offset removed) that the capture's pitch alone causes
in a method that is exact in every other way but does not see the pitch (it reconstructs the
finger as if it lay flat): tan(pitch) times the spread of the position along the finger, in mm.
A tilt of a few degrees changes the projected ridge period by < 0.5%, so a ridge-texture method
is such a method; the column bounds what it can reach on a set with pitch jitter.
"""
from __future__ import annotations

import argparse
import glob
from pathlib import Path

import numpy as np
import scipy.ndimage as ndi


def main(argv=None) -> int:
    from finger3d.evaluation.reconstruction import pitch_only_rmse
    from finger3d.groundtruth import truth_to_preprocessed
    from finger3d.pipeline import reconstruct
    from finger3d.synth.truth import load_truth
    from finger3d.units import PIXEL_MM

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", type=Path, help="a `finger3d synth` folder")
    args = ap.parse_args(argv)
    per_pose: dict[str, list[tuple[float, ...]]] = {"front": [], "side": []}
    print(f"{'capture':24s} {'rmse':>6s} {'offset':>7s} {'plane':>6s} {'slope x':>8s} {'slope y':>8s} "
          f"{'pitch':>6s} {'roll':>6s} {'pitch only':>10s}")
    for npz in sorted(glob.glob(str(args.folder / "*_c*_*.npz"))):
        view = Path(npz).stem.split("_")[-1]
        if view not in ("front", "left", "right"):
            continue
        truth = load_truth(npz)
        rec = reconstruct(npz[:-4] + ".png")
        t = truth_to_preprocessed(truth, rec.prep)
        region = ndi.binary_erosion(t["valid"] & rec.prep.mask & np.isfinite(rec.depth), iterations=3)
        sx, sy = rec.integration.start_xy
        err = (rec.depth - (t["depth"] - t["depth"][sy, sx]))[region].astype(np.float64)
        ys, xs = np.nonzero(region)
        a = np.stack([xs * PIXEL_MM, ys * PIXEL_MM, np.ones(xs.size)], 1)
        coef, *_ = np.linalg.lstsq(a, err, rcond=None)
        pose = truth.meta["pose"]
        mm_per_px = truth.meta["mm_per_px_at_pad"] / rec.prep.scale   # real mm per preprocessed px
        pitch_only = pitch_only_rmse(region, pose["pitch_deg"], mm_per_px)
        row = (np.sqrt(np.mean(err ** 2)), np.std(err), np.sqrt(np.mean((err - a @ coef) ** 2)),
               pitch_only)
        per_pose["front" if view == "front" else "side"].append(row)
        print(f"{Path(npz).stem:24s} {row[0]:6.3f} {row[1]:7.3f} {row[2]:6.3f} {coef[0]:+8.3f} "
              f"{coef[1]:+8.3f} {pose['pitch_deg']:+6.1f} {pose['roll_deg']:+6.1f} {pitch_only:10.3f}",
              flush=True)
    for pose, rows in per_pose.items():
        if rows:
            r = np.sqrt(np.mean(np.square(rows), 0))
            print(f"{pose}: RMS over {len(rows)} captures: rmse {r[0]:.3f} mm, offset removed "
                  f"{r[1]:.3f} mm, plane removed {r[2]:.3f} mm; the pitch alone {r[3]:.3f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
