"""``finger3d fuse FRONT SIDE1 SIDE2 --rig ds1 --out DIR`` (or ``finger3d fuse FOLDER``): the views
of one capture fused into one 3D finger and one rolled-equivalent 500 ppi print.

A thin layer over :func:`finger3d.fusion.reconstruct_views` and
:func:`finger3d.fusion_export.export_fused` (files listed there). Photos are given in the rig's
view order, or as one folder whose file names carry the view (the rig's ``view_pattern``, ds1:
``..._<view>.png``). A missing or unreadable view is a one-line error naming it; a view that
fails the finger check is reported (warning and report.json) and left out.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "fuse the views of one multi-camera capture into one 3D finger and one rolled print"
IMAGE_SUFFIXES = (".png", ".bmp", ".jpg", ".jpeg", ".tif", ".tiff")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("photos", nargs="+", type=Path, metavar="PHOTO",
                        help="one photo per rig view in the rig's order (ds1: front side1 side2), "
                             "or one folder holding the views of one capture")
    parser.add_argument("--rig", default="ds1", help="rig profile: a bundled name or a JSON path "
                        "(default ds1)")
    parser.add_argument("--out", type=Path, default=Path("."), help="output folder (default: .)")
    parser.add_argument("--pitch", default=None, metavar="DEG|axes|texture",
                        help="the finger's pitch against the rig's axis in degrees, or estimated: "
                             "'axes' (how the finger leans in the side views) or 'texture' (the "
                             "views' best agreement); default FusionConfig's (0)")
    parser.add_argument("--no-mesh", action="store_true", help="skip mesh.ply / mesh.glb")
    parser.add_argument("--no-minutiae", action="store_true", help="skip the NBIS minutiae")
    parser.add_argument("--no-nfiq2", action="store_true", help="skip the NFIQ2 score")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")


def views_in(paths: list[Path], rig) -> dict[str, str] | list[str]:
    """Photos of one capture: the list as given, or {view name: path} read from a folder."""
    from ..errors import ConfigError, InputNotFoundError

    if len(paths) == 1 and paths[0].is_dir():
        found: dict[str, str] = {}
        for p in sorted(paths[0].iterdir()):
            if p.suffix.lower() not in IMAGE_SUFFIXES:
                continue
            try:
                v = rig.view(filename=p)
            except ConfigError:
                continue
            if v.name in found:
                raise ConfigError(f"{paths[0]}: two photos of view {v.name!r} "
                                  f"({Path(found[v.name]).name}, {p.name}); give one capture")
            found[v.name] = str(p)
        if not found:
            raise InputNotFoundError(f"no photos of rig {rig.name!r} views in the folder", str(paths[0]))
        return found
    return [str(p) for p in paths]


def _pitch(text: str | None) -> float | str | None:
    """--pitch: None (the config's), "axes", "texture" or a finite number of degrees."""
    import math

    from ..errors import ConfigError

    if text is None or text in ("axes", "texture"):
        return text
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not math.isfinite(value) or abs(value) > 45.0:
        raise ConfigError(f"--pitch: {text!r} is not a pitch in degrees (-45 to 45), 'axes' or 'texture'")
    return value


def run(args: argparse.Namespace) -> int:
    from ..export import ExportOptions
    from ..fusion import reconstruct_views
    from ..fusion_export import export_fused
    from ..rig import load_rig

    rig = load_rig(args.rig)
    photos = views_in(list(args.photos), rig)
    mv = reconstruct_views(photos, rig, pitch_deg=_pitch(args.pitch))
    opts = ExportOptions(mesh=not args.no_mesh, minutiae=not args.no_minutiae,
                         nfiq2=not args.no_nfiq2)
    report = export_fused(mv, args.out, opts)
    if not args.quiet:
        contrib = ", ".join(f"{v['name']} {100 * v['contribution']:.0f}%" for v in report["views"])
        q = (report["print"].get("nfiq2") or {}).get("score")
        skipped = f"; left out: {', '.join(mv.skipped)}" if mv.skipped else ""
        print(f"fused print {report['print']['shape'][1]}x{report['print']['shape'][0]} px at 500 ppi "
              f"({contrib}{skipped}); NFIQ2 {q if q is not None else 'n/a'}; "
              f"{mv.timings['total']:.2f} s -> {args.out}", file=sys.stdout)
    return 0
