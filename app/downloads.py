"""Files a user can download from the app: mesh (PLY / GLB), unwarped prints (ZIP), report.

Encoding goes through the project's exporters (:mod:`finger3d.export`) where they exist, so a
print downloaded here is byte-for-byte what ``finger3d run`` writes.
"""
from __future__ import annotations

import dataclasses
import io
import json
import math
import zipfile
from pathlib import Path

import numpy as np

from finger3d.io import encode_png
from finger3d.units import PRINT_PPI

from . import adapter
from .results import Result, rmse

DOWNLOADS = {
    "ply": "Mesh (PLY)",
    "glb": "Mesh (GLB)",
    "prints": "Unwarped prints (ZIP)",
    "report": "Report (JSON)",
}


def _stem(result: Result) -> str:
    return Path(result.source.sample.label).stem.replace(" ", "_").replace("#", "") or "finger"


def print_png(image: np.ndarray, mask: np.ndarray | None) -> bytes:
    """A 500 dpi 8-bit PNG of an unwarped print (white outside the mask)."""
    try:
        from finger3d.export import print_png as export_print_png
    except ImportError:
        img = np.array(image, np.float32)
        if mask is not None:
            img[~np.asarray(mask, bool)] = 1.0
        return encode_png(np.nan_to_num(img, nan=1.0), dpi=PRINT_PPI)
    return export_print_png(image, mask)


def prints_zip(result: Result) -> bytes:
    """Every computed unwarp as ``print_<method>.png`` in a ZIP, plus minutiae as ``.xyt``."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for method, card in result.unwarps.items():
            if card.image is None:
                continue
            stem = method.replace("+", "_")
            zf.writestr(f"print_{stem}.png", print_png(card.image, card.mask))
            if card.minutiae is not None:
                lines = "".join(f"{int(x)} {int(y)} {int(round(a)) % 360} {int(round(100 * q))}\n"
                                for x, y, a, _k, q in card.minutiae)
                zf.writestr(f"minutiae_{stem}.xyt", lines)
    return buf.getvalue()


def _clean(value):
    """JSON-safe value (NaN -> None, numpy -> Python)."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def report(result: Result) -> dict:
    """Parameters, stage timings, per-method print figures and truth errors of one run."""
    src = result.source
    rep = {
        "source": {"label": src.sample.label, "file": str(src.sample.image), "kind": src.sample.kind,
                   "truth": str(src.sample.truth) if src.sample.truth else None,
                   "reference": str(src.sample.reference) if src.sample.reference else None,
                   "input_shape": list(src.image.shape)},
        "parameters": dataclasses.asdict(result.config),
        "timings_s": result.timings,
        "yaw_deg": getattr(getattr(result.rec, "prep", None), "yaw_deg", None),
        "scale": dict(zip(("source", "input_ppi", "ridge_period_mm"), adapter.scale_of(result.rec)),
                      print_ppi=PRINT_PPI),
        "reference": None if result.reference is None else {
            "label": result.reference.label, "ppi": result.reference.ppi},
        "unwarps": {m: {"seconds": c.seconds, "period_spread": c.spread, "nbis_score": c.score,
                        "minutiae": None if c.minutiae is None else int(len(c.minutiae)),
                        "position_rmse_mm": None if c.position_error is None else rmse(c.position_error),
                        "comparison": (c.outcome.comparison.summary()
                                       if c.outcome is not None and c.outcome.comparison is not None
                                       else None),
                        "error": c.error}
                    for m, c in result.unwarps.items()},
        "truth_errors": {k: {"rmse": e.rmse, "unit": e.unit} for k, e in result.errors.items()},
    }
    return _clean(rep)


def build(name: str, result: Result) -> tuple[str, bytes]:
    """(filename, bytes) for the download ``name`` (a key of :data:`DOWNLOADS`)."""
    stem = _stem(result)
    if name in ("ply", "glb"):
        return f"{stem}_mesh.{name}", result.rec.mesh().export(file_type=name)
    if name == "prints":
        return f"{stem}_prints.zip", prints_zip(result)
    if name == "report":
        return f"{stem}_report.json", json.dumps(report(result), indent=2).encode()
    raise KeyError(f"unknown download {name!r}")
