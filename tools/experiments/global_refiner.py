"""What the whole-finger refiner (``finger3d.network.refine``) does to the depth error, and
through which slope component: depth RMSE (mm, 3 px margin removed, mean over captures of each
pose, as `finger3d eval-recon`) of the network alone, with the refiner, and with only gx or
only gy refined.

    python tools/experiments/global_refiner.py data-cache/test-s2000 data-cache/val-s3000 [--weights W]

``W`` (default: the shipped weights) must hold a refiner (`finger3d train-refiner`).
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

COLUMNS = ("network", "refined", "gx only", "gy only")


def evaluate(folder: Path, estimator) -> dict[str, np.ndarray]:
    """Mean depth RMSE (mm) per pose for each of COLUMNS."""
    from finger3d.config import IntegrationConfig, PreprocessConfig
    from finger3d.evaluation.reconstruction import SIDE_VIEWS, capture_errors
    from finger3d.groundtruth import load_truth_file, truth_to_preprocessed
    from finger3d.io import read_image
    from finger3d.network.infer import upsample
    from finger3d.preprocess import preprocess
    from finger3d.surface.integrate import integrate_config
    from finger3d.units import PIXEL_MM

    with open(folder / "manifest.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["kind"] == "contactless" and r.get("truth")]
    errors: dict[str, list[list[float]]] = {"front": [], "side": []}
    for r in rows:
        prep = preprocess(read_image(folder / r["image"]), PreprocessConfig())
        truth = truth_to_preprocessed(load_truth_file(folder / r["truth"]), prep)
        cells = estimator.predict_cells(prep.image, prep.mask)
        network, refined = cells["network_slope"], cells["slope"]
        only_gx, only_gy = network.copy(), network.copy()
        only_gx[0], only_gy[1] = refined[0], refined[1]
        row = []
        for slope in (network, refined, only_gx, only_gy):
            g = upsample(slope * PIXEL_MM, cells["mask8"], prep.mask.shape)
            g = np.where(prep.mask[None], g, np.nan).astype(np.float32)
            integ = integrate_config(g[0], g[1], prep.mask & np.isfinite(g).all(0),
                                     IntegrationConfig())
            row.append(capture_errors(truth, g, integ.depth, tuple(integ.start_xy)).dep)
        errors["side" if r["view"] in SIDE_VIEWS else "front"].append(row)
    return {pose: np.mean(v, 0) for pose, v in errors.items() if v}


def main(argv=None) -> int:
    from finger3d.network.infer import GradientEstimator

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", type=Path, nargs="+", help="held-out `finger3d synth` folders")
    ap.add_argument("--weights", default=None, help="weights with a refiner (default: shipped)")
    args = ap.parse_args(argv)
    estimator = GradientEstimator(args.weights, threads=1)
    if estimator.refiner is None:
        ap.error(f"{args.weights or 'the shipped weights'}: no refiner stored "
                 "(make one with `finger3d train-refiner`)")
    print(f"{'depth RMSE (mm), mean over captures':38s} " + " ".join(f"{c:>8s}" for c in COLUMNS))
    for folder in args.folders:
        for pose, e in evaluate(folder, estimator).items():
            print(f"{folder.name + ' ' + pose:38s} " + " ".join(f"{v:8.3f}" for v in e),
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
