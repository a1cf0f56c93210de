"""``finger3d report --out DIR``: every evaluation of the paper in one Markdown report.

Runs the FVC2002 matcher validation, generates (or reuses) the synthetic UNSW-like and
CL2C-like sets, the matching experiments for the pipeline and the oracle (true shape), the
unwarping comparison, the real ds1 experiment, the reconstruction table and the gallery, and
writes ``DIR/report.md`` with figures (PNG + SVG), score CSVs with the exact pair lists, and
``numbers.json``. The default size (24 UNSW-like + 12 CL2C-like fingers, pipeline and truth-uv
sources) fits 20 minutes on a quiet 2-core machine (measured: 18.4 min wall including making
the sets); ``--fingers 12 --cl2c-fingers 6`` takes ~6 min; ``--full`` is larger and adds the oracle.
"""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

HELP = "run all evaluations (matching, unwarping, real data, reconstruction) and write a report"
SKIPPABLE = ("fvc", "unsw", "unwarp", "cl2c", "ds1", "fusion", "recon", "gallery")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, required=True, help="output folder (report.md, figures/, CSV)")
    parser.add_argument("--full", action="store_true",
                        help="larger sets (60 UNSW-like + 30 CL2C-like fingers), in parallel through Dask "
                             "(--workers local processes, at least 2, or --scheduler)")
    parser.add_argument("--fingers", type=int, default=None, help="fingers of the UNSW-like set")
    parser.add_argument("--cl2c-fingers", type=int, default=None, help="fingers of the CL2C-like set")
    parser.add_argument("--workers", type=int, default=2, help="Dask local worker processes (0: serial)")
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address (a cluster)")
    parser.add_argument("--data", type=Path, default=None,
                        help="folder for the synthetic sets (default OUT/data; reused when present)")
    parser.add_argument("--sources", default=None,
                        help="comma-separated: pipeline (network), oracle (true shape), truth-uv "
                             "(default pipeline,truth-uv; with --full all three)")
    parser.add_argument("--skip", default="", help=f"comma-separated parts to skip: {','.join(SKIPPABLE)}")
    parser.add_argument("--weights", type=Path, default=None,
                        help="network weights for the pipeline source (default: assets/weights/gradnet.pt)")
    parser.add_argument("--roll", choices=("rig", "estimated"), default="rig",
                        help="roll of the rotate methods on the UNSW-like set: the rig's known "
                             "camera angles (the paper's protocol) or estimated from each shape")
    parser.add_argument("--synthetic-scale", choices=("true-ppi", "period-rule"), default="true-ppi",
                        help="scale of the synthetic photos: their camera's true ppi (as a rig "
                             "knows it; default) or the ridge-period rule")
    parser.add_argument("--ds1-full", type=Path, default=None,
                        help="ds1 folder with the full-size photos (default ../shared/data/ds1 "
                             "when present)")


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError
    from ..evaluation.report import ReportConfig, run_report

    skip = tuple(x for x in args.skip.split(",") if x)
    bad = [x for x in skip if x not in SKIPPABLE]
    if bad:
        raise ConfigError(f"--skip: unknown part(s) {', '.join(bad)}; choose from {', '.join(SKIPPABLE)}")
    if args.workers < 0:
        raise ConfigError(f"--workers must be >= 0, got {args.workers}")
    for name in ("fingers", "cl2c_fingers"):
        n = getattr(args, name)
        if n is not None and n < 2:
            raise ConfigError(f"--{name.replace('_', '-')} must be >= 2, got {n}")
    kw = dict(workers=args.workers, scheduler=args.scheduler, data_dir=args.data, weights=args.weights,
              skip=skip, roll=args.roll, synthetic_scale=args.synthetic_scale, ds1_full=args.ds1_full,
              command_line="finger3d " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    if args.sources is not None:
        kw["sources"] = tuple(x for x in args.sources.split(",") if x)
        bad = [x for x in kw["sources"] if x not in ("pipeline", "oracle", "truth-uv")]
        if bad:
            raise ConfigError(f"--sources: unknown source(s) {', '.join(bad)}; choose from pipeline, oracle, truth-uv")
    if args.fingers is not None:
        kw["n_unsw"] = args.fingers
    if args.cl2c_fingers is not None:
        kw["n_cl2c"] = args.cl2c_fingers
    cfg = ReportConfig.full_size(args.out, **kw) if args.full else ReportConfig(out=args.out, **kw)
    run_report(cfg, log=lambda m: print(m, file=sys.stderr, flush=True))
    return 0
