"""``finger3d batch INPUT_DIR_OR_LIST --out DIR``: the run command for many images, on Dask.

A thin layer over :func:`finger3d.batch.run_batch`. Exit status 0 when every image was written
(or already done), ``finger3d.batch.SOME_FAILED_EXIT`` (10) when some failed: their reasons are
in ``DIR/errors.jsonl``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .run import add_config_arguments, config_from_args, export_options_from_args, rig_from_args

HELP = "reconstruct a folder or list of photos in parallel (Dask), resumable, errors recorded"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", type=Path, metavar="INPUT_DIR_OR_LIST",
                        help="folder of images (searched recursively) or a text file, one path a line")
    parser.add_argument("--out", type=Path, required=True, help="output folder; one sub-folder per image")
    parser.add_argument("--workers", type=int, default=2,
                        help="local worker processes, one thread each (default 2; 0 = no Dask)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="address of a running dask.distributed scheduler (e.g. tcp://host:8786)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--views", action="store_true",
                        help="the folder holds multi-view captures (with --rig): fuse each capture's "
                             "views into one print (finger3d fuse), one sub-folder per capture")
    add_config_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from ..batch import SOME_FAILED_EXIT, list_inputs, run_batch

    config = config_from_args(args)
    options = export_options_from_args(args)
    rig, view = rig_from_args(args)
    if args.views:
        from ..batch import list_captures

        items = list_captures(args.inputs, args.out, rig if rig is not None else "ds1")
        rig = rig if rig is not None else "ds1"
    else:
        items = list_inputs(args.inputs, args.out)
    summary = run_batch(items, args.out, config, options, workers=args.workers,
                        scheduler=args.scheduler, progress=not args.no_progress, rig=rig, view=view)
    print(f"{summary.total} images: {summary.ok} written, {summary.skipped} already done, "
          f"{summary.failed} failed; {summary.images_per_second:.2f} images/s with "
          f"{summary.workers} worker(s)", file=sys.stdout)
    if summary.failed:
        print(f"finger3d batch: {summary.failed} image(s) failed, reasons in "
              f"{Path(args.out) / 'errors.jsonl'}", file=sys.stderr)
        return SOME_FAILED_EXIT
    return 0
