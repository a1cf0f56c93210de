"""`finger3d eval-recon`: reconstruction errors on a synthetic folder, paper-style table."""
from __future__ import annotations

import argparse
from pathlib import Path

HELP = "reconstruction accuracy (orientation, period, gradient, depth) against synthetic truth"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, required=True,
                   help="a `finger3d synth` folder (manifest.csv + truth .npz)")
    p.add_argument("--weights", type=Path, default=None,
                   help="network weights for 'ours' (default: the shipped assets/weights/gradnet.pt)")
    p.add_argument("--variant", action="append", default=[], metavar="NAME=WEIGHTS",
                   help="also evaluate other weights (e.g. plain=runs/plain/gradnet.pt); repeatable")
    p.add_argument("--no-baselines", action="store_true",
                   help="skip the ellipse-prior, shape-from-texture and true-gradient rows")
    p.add_argument("--integration", choices=("least_squares", "two_path"), default="least_squares")
    p.add_argument("--start", choices=("centre_line", "min_gradient", "centroid"), default=None,
                   help="integration start point, where depth is 0 and the truth is re-zeroed "
                        "(default: the pipeline's, centre_line; min_gradient: the paper's)")
    p.add_argument("--resolution-divisor", type=int, default=None, metavar="K",
                   help="integrate on a K-times coarser grid (default: the pipeline's, "
                        "IntegrationConfig.resolution_divisor; 1 = full resolution)")
    p.add_argument("--margin", type=int, default=3, help="border px removed (paper: 3)")
    p.add_argument("--limit", type=int, default=None, help="first N captures only")
    p.add_argument("--csv", type=Path, default=None, help="write per-capture errors here")
    p.add_argument("--no-ours", action="store_true", help="skip the shipped network (baselines only)")
    p.add_argument("--include", type=Path, action="append", default=[], metavar="CSV",
                   help="merge per-capture errors of an earlier run (its --csv) into the table")
    p.add_argument("--ridge-share-floor", type=float, default=None, metavar="F",
                   help="lift the ridges' share of the network input to F first "
                        "(NetworkConfig.ridge_share_floor; default: off)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    import sys

    from ..errors import ConfigError
    from ..evaluation.reconstruction import (default_methods, evaluate_folder, format_table,
                                             write_csv)

    variants = {}
    for v in args.variant:
        if "=" not in v:
            raise ConfigError(f"--variant expects NAME=WEIGHTS, got {v!r}")
        name, path = v.split("=", 1)
        variants[name] = path
    from ..evaluation.reconstruction import read_csv

    methods = default_methods(str(args.weights) if args.weights else None, variants,
                              baselines=not args.no_baselines)
    if args.no_ours:
        methods = [m for m in methods if not m.name.startswith("ours")]
    import dataclasses

    if args.ridge_share_floor is not None:
        methods = [dataclasses.replace(m, ridge_share_floor=args.ridge_share_floor)
                   if m.kind == "network" else m for m in methods]

    from ..config import IntegrationConfig

    icfg = IntegrationConfig()
    if args.resolution_divisor is not None:
        icfg = dataclasses.replace(icfg, resolution_divisor=args.resolution_divisor)
    if args.start is not None:
        icfg = dataclasses.replace(icfg, start=args.start)
    results = []
    if methods:
        results = evaluate_folder(args.data, methods, limit=args.limit,
                                  integration_method=args.integration, margin_px=args.margin,
                                  progress=not args.quiet,
                                  log=lambda s: print(s, file=sys.stderr), integration=icfg)
    if args.csv and results:
        write_csv(results, args.csv)
    for extra in args.include:
        results += read_csv(extra)
    order = ["ours", "ours-no-refiner", *variants, "ellipse-prior", "shape-from-texture", "true-gradient"]
    results.sort(key=lambda r: order.index(r.method) if r.method in order else len(order))
    title = (f"Reconstruction errors on {args.data} ({args.integration} integration, resolution "
             f"divisor {icfg.resolution_divisor}, start {icfg.start}, "
             f"{args.margin} px margin removed; gradient in mm per preprocessed px)")
    print(format_table(results, title))
    if args.csv:
        print(f"per-capture errors: {args.csv}")
    return 0
