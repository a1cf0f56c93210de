"""What it costs to run the network in its own 10 px frame or in the physical frame.

    python tools/network_frame_cost.py [--data DIR] [--limit N]

With a physical scale (the synthetic camera's true ppi at the pad) the preprocessed frame holds
the finger at 0.05 mm per px, its ridge period wherever the finger puts it (~8-11 px). The
network was trained at a 10 px mean period: ``NetworkConfig.input_period_px = 10`` (default)
resamples its input to that and its maps back; ``None`` feeds it the physical frame as it is.
For every contactless capture with truth in ``--data`` (a ``finger3d synth`` folder; default
the bundled samples) both are run and scored against the truth (paper-style errors of
``finger3d.evaluation.reconstruction.capture_errors``: gradient mm/px, depth mm with the best
plane removed, orientation deg); the mean over captures is printed side by side, with the
network stage's median time.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    import finger3d
    from finger3d.evaluation.reconstruction import capture_errors
    from finger3d.groundtruth import load_truth_file, truth_to_preprocessed

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=ROOT / "assets" / "samples")
    ap.add_argument("--limit", type=int, default=None)
    args = ap.parse_args(argv)
    with open(args.data / "manifest.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["kind"] == "contactless" and r.get("truth")]
    rows = rows[: args.limit] if args.limit else rows
    choices = {"network frame (10 px)": 10.0, "physical frame": None}
    errs = {k: [] for k in choices}
    secs = {k: [] for k in choices}
    for r in rows:
        truth = load_truth_file(args.data / r["truth"])
        ppi = float(truth.meta["ppi_at_pad"])
        for name, period in choices.items():
            cfg = finger3d.PipelineConfig()
            cfg = dataclasses.replace(
                cfg, preprocess=dataclasses.replace(cfg.preprocess, input_ppi=ppi),
                network=dataclasses.replace(cfg.network, input_period_px=period))
            rec = finger3d.reconstruct(args.data / r["image"], cfg)
            t = truth_to_preprocessed(truth, rec.prep)
            e = capture_errors(t, rec.gradient, rec.depth, rec.start_xy, rec.orientation,
                               rec.period, view=r["view"])
            errs[name].append((e.grad, e.dep_tilt, e.ori))
            secs[name].append(rec.timings["network"])
    print(f"{len(rows)} captures of {args.data}, true ppi at the pad; means over captures")
    print(f"{'':24}{'gradient mm/px':>16}{'depth mm (plane off)':>22}{'orientation deg':>17}{'network s':>11}")
    for name in choices:
        g, d, o = np.nanmean(np.array(errs[name], float), 0)
        print(f"{name:24}{g:16.4f}{d:22.3f}{o:17.2f}{np.median(secs[name]):11.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
