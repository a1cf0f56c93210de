"""Writing the outputs of one reconstruction (``finger3d run`` and each image of ``batch``).

Files written in the output folder (every one atomically: temporary name, then rename; the
``DONE_MARKER`` is written last, so a folder without it is unfinished):

=========================== ===============================================================
``print_<method>.png``      unwarped print, 8-bit grey, 500 dpi in the PNG pHYs chunk,
                            background white (``rotate+unwarp`` is written ``rotate_unwarp``)
``minutiae_<method>.iso``   NBIS (mindtct) minutiae, ISO/IEC 19794-2:2005 record
``minutiae_<method>.xyt``   the same minutiae, one ``x y theta quality`` line each (NBIS
                            ``.xyt``: print px, origin top-left, theta deg, quality 0-100)
``depth.npy``               float32 depth, mm, + away from the camera, NaN outside the finger
``depth.png``               16-bit depth: 0 = outside, else depth_mm = offset + scale * value;
                            ``depth_offset_mm``, ``depth_scale_mm`` and ``pixel_mm`` in tEXt
``maps.npz``                gradient (2,H,W) mm/px, orientation deg, period px, mask, depth,
                            transform (2x3 input -> preprocessed), input_shape, pixel_mm
``mesh.ply`` ``mesh.glb``   surface mesh, mm, vertex colours from the photo (trimesh)
``render_depth_<view>.png`` with ``--render``: off-screen pyvista views (front, oblique) of the
                            mesh coloured by depth (:mod:`finger3d.render`)
``compare_<method>_*.png``   with a reference print: residual-distortion heatmap (mm),
                            checkerboard, overlay, minutiae pairs (figures in report.json)
``report.json``             parameters, timings, quality figures, versions, files
=========================== ===============================================================
"""
from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import platform
import time
from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .io import _json_default, check_writable_dir, encode_png, write_bytes_atomic, write_json_atomic
from .pipeline import Reconstruction, check_unwarp_method, guarded_stage, weights_path
from .units import PIXEL_MM, PRINT_PPI

DONE_MARKER = ".done"
REPORT_NAME = "report.json"


@dataclass(frozen=True)
class ExportOptions:
    """What ``export_reconstruction`` writes beyond the maps and the report."""

    methods: tuple[str, ...] = ("ellipsoidal",)  # unwarp methods to write a print for
    mesh: bool = True                            # PLY + GLB
    minutiae: bool = True                        # NBIS ISO template + .xyt per print
    nfiq2: bool = True                           # NFIQ2 score per print (nbis-py; may be unavailable)
    reference: str | None = None                 # a reference print: compare each unwarp with it
    reference_ppi: float = PRINT_PPI             # its resolution
    render: bool = False                         # pyvista renders render_depth_<view>.png (render extra)


def method_file_stem(method: str) -> str:
    """A file-name-safe spelling of an unwarp method ("rotate+unwarp" -> "rotate_unwarp")."""
    return method.replace("+", "_")


def export_reconstruction(rec: Reconstruction, out_dir: str | Path,
                          options: ExportOptions = ExportOptions()) -> dict[str, Any]:
    """Write every output of ``rec`` into ``out_dir``; return the report (also report.json).

    Everything is computed in memory first, so a failing step writes nothing; then each file is
    written atomically and the done marker last. Raises OutputError if the folder cannot be
    written (files of this export already written are then removed).
    """
    with guarded_stage("export", rec.source, None):
        files, report = render_outputs(rec, options)
    write_output_files(files, out_dir)
    return report


def write_output_files(files: dict[str, bytes], out_dir: str | Path) -> Path:
    """Write ``{name: bytes}`` into ``out_dir``, each file atomically, the done marker last; if
    a write fails, the files of this call already written are removed (OutputError raised)."""
    out = check_writable_dir(out_dir)
    written: list[Path] = []
    try:
        for name, data in files.items():
            written.append(write_bytes_atomic(out / name, data))
        write_json_atomic(out / DONE_MARKER, {"files": list(files), "finished": time.time()})
    except BaseException:
        for p in written:
            p.unlink(missing_ok=True)
        raise
    return out


def render_outputs(rec: Reconstruction, options: ExportOptions = ExportOptions()
                   ) -> tuple[dict[str, bytes], dict[str, Any]]:
    """All output files of ``rec`` as ``{file name: bytes}`` (report.json last) and the report.

    NBIS (mindtct, NFIQ2) of each print runs on a worker thread as soon as the print is encoded,
    while this thread makes the depth, maps and mesh files: the native code releases the GIL,
    so on two or more cores the export takes about as long as NBIS alone. The files and the
    report are the same as a serial run's.
    """
    from concurrent.futures import ThreadPoolExecutor

    methods = tuple(check_unwarp_method(m) for m in options.methods)
    files: dict[str, bytes] = {}
    t0 = time.perf_counter()
    export_timings: dict[str, float] = {}
    prints: dict[str, dict[str, Any]] = {}
    reference = prepared_reference(options)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="finger3d-nbis") as nbis:
        pending = {}
        for method in methods:
            res = rec.unwarp(method)
            png = print_png(res.image, res.mask, rec.scale_source)
            stem = method_file_stem(method)
            files[f"print_{stem}.png"] = png
            if options.minutiae or options.nfiq2:
                pending[method] = nbis.submit(_timed_minutiae, png, options.nfiq2)
            info: dict[str, Any] = {"file": f"print_{stem}.png", "shape": list(np.shape(res.image)),
                                    "seconds": rec.timings.get(f"unwarp:{method}")}
            if getattr(res, "energy", None) is not None:
                info["energy"] = float(res.energy)
            info["period_spread"] = _period_spread(res.image, res.mask)
            if options.reference is not None:
                info["comparison"], picture_files = compare_to_reference(res, options, stem, reference)
                files.update(picture_files)
            prints[method] = info

        depth = np.asarray(rec.depth, np.float32)
        files["depth.npy"] = _npy_bytes(depth)
        files["depth.png"] = depth_png(depth)
        maps = {"gradient": rec.gradient, "orientation": rec.orientation, "period": rec.period}
        maps = {k: np.asarray(v, np.float32) for k, v in maps.items() if v is not None}
        files["maps.npz"] = _npz_bytes(
            **maps, mask=np.asarray(rec.mask, bool), depth=depth,
            transform=np.asarray(rec.transform, np.float64),
            input_shape=np.asarray(rec.input_shape, np.int64),
            start_xy=np.asarray(rec.start_xy, np.float64), pixel_mm=np.float64(PIXEL_MM))

        if options.mesh:   # rec.mesh()'s arrays, written vectorised (no trimesh object, no copy)
            from .surface.mesh import glb_bytes, mesh_arrays, ply_bytes

            t = time.perf_counter()
            vertices, faces, colours = mesh_arrays(rec.depth, rec.mask, texture=rec.grey,
                                                   pixel_mm=PIXEL_MM)
            files["mesh.ply"] = ply_bytes(vertices, faces, colours)
            files["mesh.glb"] = glb_bytes(vertices, faces, colours)
            export_timings["mesh"] = time.perf_counter() - t

        if options.render:
            from .render import render_views

            t = time.perf_counter()
            files.update(render_views(rec))
            export_timings["render"] = time.perf_counter() - t

        for method, future in pending.items():     # NBIS results, in the order of the methods
            template, quality, seconds, reason = future.result()
            stem, info = method_file_stem(method), prints[method]
            if reason is not None:
                info["minutiae_error"] = reason
            if options.minutiae and template is not None:
                files[f"minutiae_{stem}.iso"] = bytes(template.to_iso())
                files[f"minutiae_{stem}.xyt"] = template.to_xyt().encode()
                info["minutiae"] = len(template)
            if options.nfiq2:
                info["nfiq2"] = quality
            export_timings[f"nbis:{method}"] = seconds

    export_timings["export_total"] = time.perf_counter() - t0
    report = build_report(rec, prints, export_timings, list(files) + [REPORT_NAME])
    files[REPORT_NAME] = json.dumps(report, indent=2, default=_json_default).encode()
    return files, report


def _timed_minutiae(png: bytes, with_nfiq2: bool) -> tuple[Any, dict, float, str | None]:
    """:func:`minutiae` on a worker thread: (template or None, quality, seconds, error or None).
    NBIS failing on one print keeps the rest of the export."""
    t = time.perf_counter()
    try:
        template, quality = minutiae(png, with_nfiq2)
        reason = None
    except Exception as exc:  # noqa: BLE001 - NBIS failing on one print keeps the rest
        reason = f"{type(exc).__name__}: {exc}"[:160]
        template, quality = None, {"score": None, "status": "unavailable", "reason": reason}
    return template, quality, time.perf_counter() - t, reason


def _npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def _npz_bytes(**arrays) -> bytes:
    """An ``np.load``-able .npz of ``arrays``: float arrays stored, the others deflated. The
    float maps barely compress (3.1 MB deflated against 4.8 MB stored for a full-size ds1
    photo) and deflating them took 0.1 s of the 1 s export; the mask shrinks 80x."""
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, value in arrays.items():
            value = np.asanyarray(value)
            info = zipfile.ZipInfo(f"{name}.npy")
            info.compress_type = (zipfile.ZIP_STORED if value.dtype.kind in "fc"
                                  else zipfile.ZIP_DEFLATED)
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, value, allow_pickle=False)
    return buf.getvalue()


ERRORS_NAME = "errors.jsonl"


def error_record(source: str | None, err: BaseException) -> dict[str, Any]:
    """One line of the errors file: image, error type, exit code, one-line message."""
    from .errors import Finger3DError

    code = err.exit_code if isinstance(err, Finger3DError) else 1
    message = " ".join(str(err).split()) or type(err).__name__
    return {"image": None if source is None else str(source), "error": type(err).__name__,
            "exit_code": int(code), "message": message, "time": time.time()}


def write_errors(out_dir: str | Path, records: list[dict[str, Any]], append: bool = False) -> Path:
    """Write ``records`` as JSON lines to ``out_dir/errors.jsonl`` atomically (or append)."""
    path = Path(out_dir) / ERRORS_NAME
    lines = []
    if append and path.is_file():
        lines = path.read_text().splitlines(keepends=True)
    lines += [json.dumps(r, default=_json_default) + "\n" for r in records]
    return write_bytes_atomic(path, "".join(lines).encode())


def is_done(out_dir: str | Path) -> bool:
    """True if ``out_dir`` holds a finished export (its done marker exists)."""
    return (Path(out_dir) / DONE_MARKER).is_file()


# --------------------------------------------------------------------------------------------
# Encoders
# --------------------------------------------------------------------------------------------
def print_png(image: np.ndarray, mask: np.ndarray | None = None, scale_source: str | None = None
              ) -> bytes:
    """An unwarped print as 8-bit PNG bytes, 500 dpi, white (1.0) outside ``mask`` / NaN; the
    PNG text says its ppi and, when given, where its scale came from (``scale_source``)."""
    img = np.array(image, dtype=np.float32)
    img[~np.isfinite(img)] = 1.0
    if mask is not None:
        img[~np.asarray(mask, bool)] = 1.0
    text = {"finger3d": __version__, "ppi": f"{PRINT_PPI:g}"}
    if scale_source:
        text["scale_source"] = scale_source
    return encode_png(img, dpi=PRINT_PPI, text=text)


def depth_png(depth: np.ndarray) -> bytes:
    """16-bit PNG of a depth map (mm, NaN outside): value 0 = outside, else
    ``depth_mm = depth_offset_mm + depth_scale_mm * value`` (keys stored as PNG text)."""
    finite = np.isfinite(depth)
    lo = float(depth[finite].min()) if finite.any() else 0.0
    hi = float(depth[finite].max()) if finite.any() else 0.0
    scale = max(hi - lo, 1e-6) / 65534.0
    offset = lo - scale  # value 1 <-> lo, value 65535 <-> hi
    q = np.zeros(depth.shape, np.uint16)
    q[finite] = np.clip(np.rint((depth[finite] - offset) / scale), 1, 65535).astype(np.uint16)
    return encode_png(q, text={"depth_offset_mm": repr(offset), "depth_scale_mm": repr(scale),
                               "depth_nodata": "0", "pixel_mm": repr(PIXEL_MM),
                               "depth_convention": "mm, + away from camera, 0 at the integration start point"})


def read_depth_png(path: str | Path) -> np.ndarray:
    """Inverse of :func:`depth_png`: float32 depth in mm, NaN outside."""
    from PIL import Image

    with Image.open(path) as im:
        q = np.asarray(im).astype(np.float64)
        offset, scale = float(im.text["depth_offset_mm"]), float(im.text["depth_scale_mm"])
    depth = (offset + scale * q).astype(np.float32)
    depth[q == 0] = np.nan
    return depth


# --------------------------------------------------------------------------------------------
# NBIS (minutiae, NFIQ2)
# --------------------------------------------------------------------------------------------
def minutiae(png: bytes, with_nfiq2: bool = True):
    """NBIS minutiae (and NFIQ2) of an encoded 500 ppi print, through the project's one NBIS
    wrapper (:mod:`finger3d.evaluation.matching`).

    Returns ``(Template, quality)`` where quality is ``{"score": 0-100, "status": "ok"}`` or
    ``{"score": None, "status": "unavailable", ...}`` — NFIQ2 never fails the export.
    """
    from .evaluation import matching

    if with_nfiq2:
        try:
            template = matching.extract(png, nfiq2=True)
            q = template.quality
            return template, {"score": q.score, "status": q.status}
        except Exception as exc:  # noqa: BLE001 - quality is optional, minutiae are not
            reason = f"{type(exc).__name__}: {exc}"[:160]
            return matching.extract(png), {"score": None, "status": "unavailable", "reason": reason}
    return matching.extract(png), {"score": None, "status": "not computed"}


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------
def build_report(rec: Reconstruction, prints: dict, export_timings: dict, files: list[str]) -> dict:
    """The report.json content: parameters, timings (s), quality, versions, files."""
    mask = np.asarray(rec.mask, bool)
    depth = np.asarray(rec.depth, np.float32)
    finite = np.isfinite(depth)
    return {
        "source": rec.source,
        "finger3d": __version__,
        "parameters": _jsonable(dataclasses.asdict(rec.config)),
        "timings_s": {**{k: float(v) for k, v in rec.timings.items()},
                      **{k: float(v) for k, v in export_timings.items()}},
        "frames": {
            "input_shape": list(rec.input_shape),
            "preprocessed_shape": list(mask.shape),
            "transform_input_to_preprocessed": np.asarray(rec.transform).tolist(),
            "pixel_mm": PIXEL_MM, "print_ppi": PRINT_PPI,
            "start_xy": list(rec.start_xy),
        },
        "quality": {
            "finger_area_mm2": float(mask.sum() * PIXEL_MM ** 2),
            "depth_range_mm": float(np.ptp(depth[finite])) if finite.any() else None,
            "period_spread_preprocessed": _period_spread(rec.preprocessed, mask),
            "yaw_deg": _maybe_float(getattr(rec.prep, "yaw_deg", None)),
            "input_ridge_period_px": _maybe_float(getattr(rec.prep, "input_ridge_period_px", None)),
            # ridge evidence of the finger check (finger3d.quality): score 0-1, weak, warning
            "ridges": rec.quality.to_dict() if getattr(rec, "quality", None) is not None else None,
        },
        "scale": scale_report(rec),
        "prints": prints,
        "versions": versions(rec),
        "files": files,
    }


def scale_report(rec: Reconstruction) -> dict:
    """Where the prints' 500 ppi comes from: the source ("rig <name>, view <view>", "ppi",
    "fixed scale" or "ridge period"), the photo's ppi on the finger, the measured ridge period
    (mm; a measurement only when the scale is known) and the expected relative scale error of
    the period rule (None when the scale is given)."""
    from .units import PERIOD_RULE_SCALE_ERROR

    rule = rec.prep.scale_source == "ridge period"
    return {"source": rec.scale_source, "input_ppi": float(rec.input_ppi),
            "print_ppi": PRINT_PPI, "preprocessed_px_per_input_px": float(rec.prep.scale),
            "ridge_period_mm": float(rec.ridge_period_mm),
            "expected_scale_error": PERIOD_RULE_SCALE_ERROR if rule else None,
            "note": ("period rule: the finger's ridge period is assumed to be the 500 ppi "
                     "contact prints' mean; give --ppi or --rig for a true scale") if rule else
                    "physical scale: prints are true 500 ppi"}


def prepared_reference(options: ExportOptions):
    """``options.reference`` read, resampled and its minutiae extracted once for every unwarp
    (:func:`finger3d.evaluation.compare.prepare_reference`); None without a reference, or the
    error text when it cannot be prepared (each comparison then reports it)."""
    if options.reference is None:
        return None
    from .evaluation.compare import prepare_reference

    try:
        return prepare_reference(options.reference, ppi=options.reference_ppi)
    except Exception as exc:  # noqa: BLE001 - a bad reference keeps the prints
        return f"{type(exc).__name__}: {exc}"[:200]


def compare_to_reference(res, options: ExportOptions, stem: str, reference
                         ) -> tuple[dict, dict[str, bytes]]:
    """An unwarped print against ``options.reference`` (``reference``: as
    :func:`prepared_reference` gives it) (:func:`finger3d.evaluation.compare.compare_prints`):
    its summary (score, residual RMS and p90 in mm, pairs, alignment) and the pictures
    ``compare_<stem>_{heatmap,checkerboard,overlay,pairs}.png``. A failing comparison is
    reported, never fails the export."""
    from .evaluation.compare import compare_prints, comparison_files

    if isinstance(reference, str):
        return {"error": reference}, {}
    try:
        c = compare_prints(res.image, reference, print_mask=res.mask)
    except Exception as exc:  # noqa: BLE001 - one bad comparison keeps the prints
        return {"error": f"{type(exc).__name__}: {exc}"[:200]}, {}
    return ({"reference": options.reference, "reference_ppi": options.reference_ppi, **c.summary()},
            comparison_files(c, f"compare_{stem}_"))


def _period_spread(image: np.ndarray, mask: np.ndarray) -> float | None:
    """Coefficient of variation of the local ridge period (lower = more uniform), or None."""
    try:
        from .ridges import period_spread

        img = np.nan_to_num(np.asarray(image, np.float32), nan=1.0)
        return float(period_spread(img, np.asarray(mask, bool)))
    except Exception:  # noqa: BLE001 - a quality figure never fails the export
        return None


def versions(rec: Reconstruction | None = None) -> dict[str, Any]:
    """Versions of finger3d, Python and the libraries that shape the output; weights hash."""
    out: dict[str, Any] = {"finger3d": __version__, "python": platform.python_version()}
    for dist in ("numpy", "opencv-python-headless", "torch", "scipy", "scikit-image", "trimesh",
                 "nbis-py", "pillow"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    if rec is not None:
        path = weights_path(rec.config.network)
        out["weights"] = {"file": str(path), "sha256": _sha256(str(path.resolve()))}
    return out


@lru_cache(maxsize=8)
def _sha256(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def _maybe_float(x) -> float | None:
    try:
        return None if x is None else float(x)
    except (TypeError, ValueError):
        return None


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj
