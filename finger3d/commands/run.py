"""``finger3d run IMAGE --out DIR``: reconstruct one photo and write every output.

A thin layer over :func:`finger3d.reconstruct` and :func:`finger3d.export.export_reconstruction`.
On a bad input nothing is written in DIR except ``errors.jsonl`` (one JSON line with the
reason), and the command exits with the error's code (see ``finger3d.errors``).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from ..config import PipelineConfig
from ..errors import ConfigError, Finger3DError, OutputError

HELP = "reconstruct one contactless photo and write prints, depth, maps, mesh, minutiae, report"


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by run, batch and bench that set fields of PipelineConfig / ExportOptions."""
    from ..pipeline import UNWARP_METHODS

    parser.add_argument("--unwarp", default="ellipsoidal", metavar="METHODS",
                        help=f"comma-separated unwarp methods to write ({','.join(UNWARP_METHODS)}); "
                             "default ellipsoidal; 'all' for every method")
    parser.add_argument("--integration", choices=("least_squares", "two_path"), default=None,
                        help="depth integration method (default: the config default)")
    parser.add_argument("--start", choices=("centre_line", "min_gradient", "centroid"), default=None,
                        help="integration start point, depth 0 and unwarp origin (default "
                             "centre_line: the centre line at the finger's centroid row; "
                             "min_gradient: the paper's minimum |g|)")
    parser.add_argument("--weights", type=Path, default=None,
                        help="network weights file (default: assets/weights/gradnet.pt)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads for the network")
    parser.add_argument("--no-refine", action="store_true",
                        help="the network's slopes alone, without the whole-finger refiner stored "
                             "with the weights")
    parser.add_argument("--max-megapixels", type=float, default=None,
                        help="refuse input images above this size (default 50 MP)")
    parser.add_argument("--roll", type=float, default=None, metavar="DEG",
                        help="roll of the finger about its axis for the rotate methods (deg, + = the "
                             "camera sees more of the finger's right side, e.g. a rig's +45 deg side "
                             "camera); default: estimated from the reconstructed shape")
    scale = parser.add_argument_group("physical scale (default: the ridge-period rule, which "
                                      "copies the finger's own period spread, about 7%%, into the scale)")
    scale.add_argument("--ppi", type=float, default=None, metavar="N",
                       help="pixels per inch on the finger in the photo (the camera's sampling)")
    scale.add_argument("--rig", default=None, metavar="NAME|FILE",
                       help="a capture rig's profile: a bundled name (ds1) or a JSON file; gives "
                            "each view's ppi, roll and tip direction")
    scale.add_argument("--view", default=None, metavar="NAME",
                       help="the rig's view the photo is from (name or index; default: read from "
                            "the file name by the rig's view_pattern)")
    parser.add_argument("--no-mesh", action="store_true", help="do not write mesh.ply / mesh.glb")
    parser.add_argument("--no-minutiae", action="store_true", help="do not extract NBIS minutiae")
    parser.add_argument("--no-nfiq2", action="store_true", help="do not compute NFIQ2 quality")
    parser.add_argument("--render", action="store_true",
                        help="also write off-screen renders of the mesh coloured by depth "
                             "(render_depth_front.png, ...; needs the render extra: pyvista)")


def config_from_args(args: argparse.Namespace) -> PipelineConfig:
    """The PipelineConfig the command-line options describe (defaults elsewhere)."""
    cfg = PipelineConfig()
    integ = {k: v for k, v in (("method", args.integration), ("start", getattr(args, "start", None)))
             if v}
    if integ:
        cfg = dataclasses.replace(cfg, integration=dataclasses.replace(cfg.integration, **integ))
    net = {}
    if args.weights is not None:
        net["weights"] = args.weights
    if args.threads is not None:
        if args.threads < 1:
            raise ConfigError(f"--threads must be >= 1, got {args.threads}")
        net["threads"] = args.threads
    if getattr(args, "no_refine", False):
        net["refine"] = False
    if net:
        cfg = dataclasses.replace(cfg, network=dataclasses.replace(cfg.network, **net))
    if args.max_megapixels is not None:
        if args.max_megapixels <= 0:
            raise ConfigError(f"--max-megapixels must be > 0, got {args.max_megapixels:g}")
        cfg = dataclasses.replace(cfg, preprocess=dataclasses.replace(cfg.preprocess,
                                                                     max_megapixels=args.max_megapixels))
    if getattr(args, "ppi", None) is not None:
        if getattr(args, "rig", None):
            raise ConfigError("give --ppi or --rig, not both")
        if not 25.0 <= args.ppi <= 20000.0:
            raise ConfigError(f"--ppi must be between 25 and 20000, got {args.ppi:g}")
        cfg = dataclasses.replace(cfg, preprocess=dataclasses.replace(cfg.preprocess, input_ppi=args.ppi))
    if args.roll is not None:
        if not -90.0 < args.roll < 90.0:
            raise ConfigError(f"--roll must be between -90 and 90 deg, got {args.roll:g}")
        cfg = dataclasses.replace(cfg, unwarp=dataclasses.replace(cfg.unwarp, roll_deg=args.roll))
    return cfg


def rig_from_args(args: argparse.Namespace):
    """(rig, view) from ``--rig`` / ``--view`` (rig None when not given; --view needs --rig)."""
    if getattr(args, "view", None) is not None and not getattr(args, "rig", None):
        raise ConfigError("--view needs --rig (e.g. --rig ds1 --view front)")
    if not getattr(args, "rig", None):
        return None, None
    from ..rig import load_rig

    return load_rig(args.rig), args.view


def export_options_from_args(args: argparse.Namespace):
    """The ExportOptions the command-line options describe."""
    from ..export import ExportOptions
    from ..pipeline import UNWARP_METHODS, check_unwarp_method

    names = [m.strip() for m in args.unwarp.split(",") if m.strip()]
    if names == ["all"]:
        names = list(UNWARP_METHODS)
    methods = tuple(dict.fromkeys(check_unwarp_method(m) for m in names))
    reference, reference_ppi = reference_from_args(args)
    return ExportOptions(methods=methods, mesh=not args.no_mesh, minutiae=not args.no_minutiae,
                         nfiq2=not args.no_nfiq2, reference=reference, reference_ppi=reference_ppi,
                         render=bool(getattr(args, "render", False)))


def reference_from_args(args: argparse.Namespace) -> tuple[str | None, float]:
    """``--reference`` (checked readable now: a bad file is a one-line error before any work)
    and ``--reference-ppi``."""
    from ..io import read_image
    from ..units import PRINT_PPI

    reference = getattr(args, "reference", None)
    ppi = getattr(args, "reference_ppi", None)
    ppi = PRINT_PPI if ppi is None else float(ppi)
    if not ppi > 0:
        raise ConfigError(f"--reference-ppi must be > 0, got {ppi:g}")
    if reference is None:
        return None, ppi
    read_image(reference)
    return str(reference), ppi


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("image", type=Path, help="contactless photo (PNG, JPEG, BMP, TIFF)")
    parser.add_argument("--out", type=Path, required=True, help="output folder (created if needed)")
    add_config_arguments(parser)
    parser.add_argument("--reference", type=Path, default=None, metavar="REF",
                        help="a contact or device print of the same finger: per unwarp, the NBIS "
                             "score, alignment and residual distortion go into report.json "
                             "(prints.<method>.comparison) and compare_<method>_*.png")
    parser.add_argument("--reference-ppi", type=float, default=None, metavar="N",
                        help="resolution of REF (default 500; ds1 device prints: 455)")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")


def process_image(image: Path | str, out_dir: Path, config: PipelineConfig, options,
                  rig=None, view: str | None = None) -> dict:
    """Reconstruct ``image`` and write its outputs into ``out_dir``; return the report.

    The one place where a single image is processed (``run`` and each ``batch`` task call it).
    ``rig`` / ``view`` as for :func:`finger3d.reconstruct`.
    """
    from ..export import export_reconstruction
    from ..pipeline import reconstruct

    rec = reconstruct(image, config, rig=rig, view=view)
    return export_reconstruction(rec, out_dir, options)


def run(args: argparse.Namespace) -> int:
    from ..export import error_record, write_errors
    from ..io import check_writable_dir

    t0 = time.perf_counter()
    config = config_from_args(args)
    rig, view = rig_from_args(args)
    options = export_options_from_args(args)
    out = check_writable_dir(args.out)
    try:
        report = process_image(args.image, out, config, options, rig=rig, view=view)
    except Finger3DError as err:
        if not isinstance(err, OutputError):
            write_errors(out, [error_record(str(args.image), err)], append=True)
        raise
    if not args.quiet:
        t = report["timings_s"]
        stages = ", ".join(f"{k} {v:.3f}" for k, v in t.items())
        sc = report["scale"]
        print(f"{args.image}: scale from {sc['source']} ({sc['input_ppi']:.0f} ppi on the finger, "
              f"ridge period {sc['ridge_period_mm']:.3f} mm); prints at 500 ppi", file=sys.stdout)
        rq = report["quality"].get("ridges") or {}
        if rq:
            print(f"{args.image}: ridge quality {rq['score']:.2f}"
                  + (f" (weak: {rq['warning']})" if rq["weak"] else ""), file=sys.stdout)
        print(f"{args.image}: wrote {len(report['files'])} files to {out} "
              f"in {time.perf_counter() - t0:.2f} s ({stages})", file=sys.stdout)
    return 0
