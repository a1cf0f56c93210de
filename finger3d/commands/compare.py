"""``finger3d compare PRINT REFERENCE --out DIR``: score, alignment and residual distortion.

A thin layer over :func:`finger3d.evaluation.compare.compare_prints`. Writes into DIR:
``compare.json`` (``score``, ``residual_rms_mm``, ``residual_p90_mm``, ``n_pairs``,
``alignment`` and the rest of :meth:`Comparison.summary`), ``heatmap.png`` (residual distortion
in mm with a colour bar), ``checkerboard.png`` and ``overlay.png`` (the aligned print over the
reference) and ``pairs.png`` (the paired minutiae). Bad input gives the project's one-line error.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "compare a print with a reference print: NBIS score, alignment, residual distortion (mm)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("print_image", type=Path, metavar="PRINT",
                        help="the print to judge (e.g. an unwarped print_<method>.png)")
    parser.add_argument("reference", type=Path, metavar="REFERENCE",
                        help="the reference print (contact or device print)")
    parser.add_argument("--out", type=Path, default=Path("."),
                        help="output folder (default: the current folder)")
    parser.add_argument("--print-ppi", type=float, default=500.0, metavar="N",
                        help="resolution of PRINT (default 500)")
    parser.add_argument("--reference-ppi", type=float, default=500.0, metavar="N",
                        help="resolution of REFERENCE (default 500; FVC2002 DB2: 569; the ds1 "
                             "device prints: 455)")
    parser.add_argument("--flow", choices=("tvl1+ilk", "tvl1", "ilk"), default="tvl1+ilk",
                        help="optical flow of the residual field (scikit-image; default tvl1+ilk)")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError
    from ..evaluation.compare import compare_prints, comparison_files
    from ..io import check_writable_dir, read_image, write_bytes_atomic, write_json_atomic
    from ..pipeline import guarded_stage

    for opt, value in (("--print-ppi", args.print_ppi), ("--reference-ppi", args.reference_ppi)):
        if not value > 0:
            raise ConfigError(f"{opt} must be > 0, got {value:g}")
    image = read_image(args.print_image)
    reference = read_image(args.reference)
    with guarded_stage("compare", str(args.print_image), None):
        result = compare_prints(image, reference, ppi=args.print_ppi,
                                reference_ppi=args.reference_ppi, flow=args.flow)
        files = comparison_files(result)
    out = check_writable_dir(args.out)
    summary = {"print": str(args.print_image), "reference": str(args.reference),
               "print_ppi": args.print_ppi, "reference_ppi": args.reference_ppi,
               **result.summary(), "files": ["compare.json", *files]}
    for name, data in files.items():
        write_bytes_atomic(out / name, data)
    write_json_atomic(out / "compare.json", summary)
    if not args.quiet:
        rms = summary["residual_rms_mm"]
        p90 = summary["residual_p90_mm"]
        print(f"{args.print_image} vs {args.reference}: score {summary['score']}, "
              f"{summary['n_pairs']} pairs ({summary['alignment_method']}), residual RMS "
              f"{'n/a' if rms is None else f'{rms:.3f}'} mm, p90 "
              f"{'n/a' if p90 is None else f'{p90:.3f}'} mm; wrote {out / 'compare.json'}",
              file=sys.stdout)
    return 0
