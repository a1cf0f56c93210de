"""Writing the outputs of one fused multi-view capture (``finger3d fuse`` and ``batch --views``).

Files (each atomic; ``.done`` last, as :mod:`finger3d.export`):

=========================== ===============================================================
``print_fused.png``         the fused rolled-equivalent print, 8-bit grey, 500 dpi
``minutiae_fused.iso/.xyt`` its NBIS minutiae (ISO/IEC 19794-2:2005 record; x y theta quality)
``source_view.png``         which view each print pixel came from (colour per view)
``mesh.ply`` ``mesh.glb``   the fused finger, mm, coloured by the print's grey
``mesh_source.ply``         the same mesh coloured by source view (red, green, blue: the
                            views in ``report.json``'s ``views`` order)
``maps.npz``                per view ``<name>_map_x/_map_y`` (print -> photo px),
                            ``<name>_u/_v`` (photo px -> print px), ``<name>_weight``;
                            ``surface`` (3, Hp, Wp) X, Y, Z mm; ``source_view``; ``mask``
``report.json``             views (angle, ppi, contribution, finger check), skipped views,
                            NFIQ2, minutiae count, timings, shape summary, versions
=========================== ===============================================================
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .export import (REPORT_NAME, ExportOptions, _npz_bytes, minutiae, print_png, versions,
                     write_output_files)
from .io import _json_default, encode_png
from .units import PIXEL_MM, PRINT_PPI

__all__ = ["fused_outputs", "export_fused", "SOURCE_COLOURS"]

SOURCE_COLOURS = np.array([[220, 60, 60], [60, 170, 60], [60, 90, 220], [200, 160, 40],
                           [150, 60, 190]], np.uint8)


def _source_png(source: np.ndarray) -> bytes:
    rgb = np.full(source.shape + (3,), 255, np.uint8)
    ok = source >= 0
    rgb[ok] = SOURCE_COLOURS[np.clip(source[ok], 0, len(SOURCE_COLOURS) - 1)]
    return encode_png(rgb, dpi=PRINT_PPI)


def fused_outputs(mv, options: ExportOptions = ExportOptions()) -> tuple[dict[str, bytes], dict]:
    """All output files of a :class:`finger3d.fusion.MultiViewReconstruction` and its report."""
    files: dict[str, bytes] = {}
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    png = print_png(mv.print.image, mv.print.mask, "rig views")
    files["print_fused.png"] = png
    info: dict[str, Any] = {"file": "print_fused.png", "shape": list(mv.print.image.shape),
                            "ppi": mv.print.ppi}
    if options.minutiae or options.nfiq2:
        t = time.perf_counter()
        try:
            template, quality = minutiae(png, options.nfiq2)
        except Exception as exc:  # noqa: BLE001 - NBIS failing keeps the other outputs
            template, quality = None, {"score": None, "status": "unavailable",
                                       "reason": f"{type(exc).__name__}: {exc}"[:160]}
        if options.minutiae and template is not None:
            files["minutiae_fused.iso"] = bytes(template.to_iso())
            files["minutiae_fused.xyt"] = template.to_xyt().encode()
            info["minutiae"] = len(template)
        if options.nfiq2:
            info["nfiq2"] = quality
        timings["nbis"] = time.perf_counter() - t
    files["source_view.png"] = _source_png(mv.print.source_view)
    arrays: dict[str, np.ndarray] = {"surface": mv.surface, "source_view": mv.print.source_view,
                                     "mask": mv.print.mask, "pixel_mm": np.float64(PIXEL_MM)}
    for v in mv.views:
        arrays.update({f"{v.name}_map_x": v.map_x, f"{v.name}_map_y": v.map_y,
                       f"{v.name}_u": v.u, f"{v.name}_v": v.v, f"{v.name}_weight": v.weight})
    files["maps.npz"] = _npz_bytes(**arrays)
    if options.mesh:
        t = time.perf_counter()
        mesh = mv.mesh("texture")
        files["mesh.ply"] = mesh.export(file_type="ply")
        files["mesh.glb"] = mesh.export(file_type="glb")
        files["mesh_source.ply"] = mv.mesh("source").export(file_type="ply")
        timings["mesh"] = time.perf_counter() - t
    timings["export_total"] = time.perf_counter() - t0
    f = mv.finger
    report = {
        "sources": list(mv.sources),
        "finger3d": __version__,
        "kind": "fused multi-view print",
        "views": [{"name": v.name, "angle_deg": v.angle_deg,
                   "input_ppi": next(g.input_ppi for g in mv.geometry if g.name == v.name),
                   "contribution": v.contribution, "alignment_shift_px": list(v.shift_px),
                   "finger_check": v.quality} for v in mv.views],
        "skipped_views": mv.skipped,
        "pitch_deg": mv.pitch_deg,
        "print": info,
        "shape": {"rows_modelled": int(f.rows.sum()), "length_mm": float(np.nanmax(f.v)),
                  "half_width_mm_median": float(np.nanmedian(f.a)),
                  "half_depth_mm_median": float(np.nanmedian(f.b))},
        "timings_s": {**{k: float(x) for k, x in mv.timings.items()}, **timings},
        "versions": versions(None),
        "files": list(files) + [REPORT_NAME],
    }
    files[REPORT_NAME] = json.dumps(report, indent=2, default=_json_default).encode()
    return files, report


def export_fused(mv, out_dir: str | Path, options: ExportOptions = ExportOptions()) -> dict:
    """Write every output of ``mv`` into ``out_dir`` (atomically, ``.done`` last); the report."""
    files, report = fused_outputs(mv, options)
    write_output_files(files, out_dir)
    return report



def process_capture(views, out_dir: str | Path, options: ExportOptions = ExportOptions(),
                    rig="ds1") -> dict:
    """Fuse one capture (photo paths in the rig's order; "" = missing) and export it."""
    from .fusion import reconstruct_views
    from .rig import load_rig

    rig = load_rig(rig if rig is not None else "ds1")
    photos = {n: p for n, p in zip(rig.view_names, views) if p}
    return export_fused(reconstruct_views(photos, rig), out_dir, options)
