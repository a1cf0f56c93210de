"""Where the network's depth error comes from, on a synthetic set: the depth error when one part
of the network's gradient is replaced by the truth (an oracle), so that each row says how much
that part costs.

    python tools/experiments/depth_error_sources.py data-cache/test-s2000 [--weights W]

Rows (depth RMSE in mm, 3 px margin removed, truth re-zeroed at the integration start point,
mean over captures of each pose, as in `finger3d eval-recon`):

- network: the shipped (or given) weights as the pipeline runs them;
- true slopes where |slope| < 0.3, 0.3-0.7, 0.7-1.5, > 1.5: the network's gradient with the
  truth put in one band of the true slope magnitude (dimensionless);
- true mean gx / true mean gx and gy: the network's gradient shifted so that its mean over the
  finger is the truth's (a per-capture constant slope: the finger's slant across and its pitch);
- true mm scale: the network's depth times the capture's real mm per preprocessed px over the
  nominal 0.05 (the preprocessing fixes the ridge period, so a finger with wider ridges has
  larger pixels); also the correlation of that scale with the best per-capture depth gain.

Last line: the median and spread over captures of the network's gain in each band (predicted
slope projected on the true direction / true slope magnitude).
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

BANDS = ((0.0, 0.3), (0.3, 0.7), (0.7, 1.5), (1.5, np.inf))


def main(argv=None) -> int:
    from finger3d.config import IntegrationConfig, PreprocessConfig
    from finger3d.evaluation.reconstruction import SIDE_VIEWS, capture_errors
    from finger3d.groundtruth import load_truth_file, truth_to_preprocessed
    from finger3d.io import read_image
    from finger3d.network.infer import GradientEstimator
    from finger3d.preprocess import preprocess
    from finger3d.surface.integrate import integrate_config
    from finger3d.units import PIXEL_MM

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", type=Path, help="a `finger3d synth` folder")
    ap.add_argument("--weights", default=None, help="network weights (default: the shipped ones)")
    args = ap.parse_args(argv)
    estimator = GradientEstimator(args.weights, threads=1)
    with open(args.folder / "manifest.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["kind"] == "contactless" and r.get("truth")]
    labels = (["network"] + [f"true slopes where {lo:g} <= |slope| < {hi:g}" for lo, hi in BANDS]
              + ["true mean gx", "true mean gx and gy", "true mm scale"])
    errors: dict[str, list[list[float]]] = {"front": [], "side": []}
    gains, scales, best_gains = [], [], []
    for r in rows:
        prep = preprocess(read_image(args.folder / r["image"]), PreprocessConfig())
        raw_truth = load_truth_file(args.folder / r["truth"])
        truth = truth_to_preprocessed(raw_truth, prep)
        scale = raw_truth.meta["mm_per_px_at_pad"] / prep.scale / PIXEL_MM
        net = estimator.predict(prep.image, prep.mask).gradient
        net = np.where(prep.mask[None], net, np.nan).astype(np.float32)
        valid = truth["valid"] & np.isfinite(net).all(0)
        true_g = np.where(valid[None], truth["gradient"], net)
        slope = np.sqrt((true_g ** 2).sum(0)) / PIXEL_MM
        variants = [net]
        for lo, hi in BANDS:
            band = valid & (slope >= lo) & (slope < hi)
            variants.append(np.where(band[None], true_g, net))
        for comps in ((0,), (0, 1)):
            shifted = net.copy()
            for c in comps:
                shifted[c] += np.mean(true_g[c][valid]) - np.mean(net[c][valid])
            variants.append(shifted)
        variants.append(net * scale)
        row = []
        for g in variants:
            integ = integrate_config(g[0], g[1], prep.mask & np.isfinite(g).all(0),
                                     IntegrationConfig())
            row.append(capture_errors(truth, g, integ.depth, tuple(integ.start_xy)).dep)
            if g is net:   # best gain of the network's depth against the truth
                region = valid & np.isfinite(integ.depth)
                sx, sy = integ.start_xy
                d_true = (truth["depth"] - truth["depth"][int(sy), int(sx)])[region]
                d_net = integ.depth[region]
                best_gains.append(float(d_net @ d_true / max(d_net @ d_net, 1e-12)))
        scales.append(scale)
        errors["side" if r["view"] in SIDE_VIEWS else "front"].append(row)
        along = (net * true_g).sum(0) / np.maximum((true_g ** 2).sum(0), 1e-12)
        gains.append([np.median(along[valid & (slope >= lo) & (slope < hi)])
                      if (valid & (slope >= lo) & (slope < hi)).any() else np.nan
                      for lo, hi in BANDS])
        print(f"{r['image']:28s} " + " ".join(f"{x:.3f}" for x in row), flush=True)
    print(f"\n{'depth RMSE (mm), mean over captures':45s} {'front':>7s} {'side':>7s}")
    for i, label in enumerate(labels):
        cells = [np.mean([e[i] for e in errors[p]]) if errors[p] else np.nan
                 for p in ("front", "side")]
        print(f"{label:45s} {cells[0]:7.3f} {cells[1]:7.3f}")
    print(f"correlation of the true mm scale ({min(scales):.2f}-{max(scales):.2f}) with the best "
          f"per-capture depth gain ({min(best_gains):.2f}-{max(best_gains):.2f}): "
          f"{np.corrcoef(scales, best_gains)[0, 1]:+.2f}")
    g = np.asarray(gains, float)
    print("network gain by band (median / sd over captures): " + ", ".join(
        f"{lo:g}-{hi:g}: {np.nanmedian(g[:, k]):.2f} / {np.nanstd(g[:, k]):.2f}"
        for k, (lo, hi) in enumerate(BANDS)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
