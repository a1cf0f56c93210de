"""Ground truth of a synthetic image, and its on-disk form (``<name>.npz``).

All maps are in the frame of the image they belong to (rows x cols = H x W):

* ``mask`` bool: the pixel sees the finger (contact print: the skin touched the glass).
* ``depth`` float32 mm, + away from the camera along the optical axis, 0 at the visible
  surface point closest to the camera, NaN outside the mask (contact print: 0 inside).
* ``gradient`` float32 (2, H, W): (d depth/dx, d depth/dy) in mm per image pixel.
* ``orientation`` float32 deg [0, 180), ridge direction CCW on screen from +x.
* ``period`` float32: local ridge period in image pixels.
* ``uv`` float32 (2, H, W): master-print (x = col, y = row) coordinates at 500 ppi of the skin
  point the pixel sees (the exact unwarp). NaN outside the mask.
* ``normals`` float32 (3, H, W): unit outward surface normals in the camera frame (X right,
  Y down, Z forward), so visible normals have negative Z.
* ``meta`` dict (JSON): camera, pose, view, finger, capture, seed, mm_per_px_at_pad, polarity...

On disk: a deterministic zip (fixed timestamps) readable by ``np.load`` with keys
``mask depth gradient orientation period uv normals meta_json``. depth, gradient and uv are
stored float32 rounded to 16 mantissa bits (relative error <= 2**-17: 0.1 um of depth at 12 mm,
0.005 px of uv at 700 px), orientation, period and normals as float16 (ample for their ranges),
which keeps datasets small and fast to compress; ``load_truth`` returns float32 throughout.
"""
from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io import _json_default, atomic_path

TRUTH_KEYS = ("mask", "depth", "gradient", "orientation", "period", "uv", "normals", "meta_json")
_FLOAT16_KEYS = ("orientation", "period", "normals")
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
MANTISSA_BITS = 16


def round_mantissa(a: np.ndarray, bits: int = MANTISSA_BITS) -> np.ndarray:
    """float32 copy of ``a`` rounded to ``bits`` mantissa bits (NaN and inf kept)."""
    arr = np.ascontiguousarray(a, np.float32)
    drop = 23 - bits
    raw = arr.view(np.uint32)
    rounded = ((raw + np.uint32(1 << (drop - 1))) >> np.uint32(drop)) << np.uint32(drop)
    out = rounded.view(np.float32)
    return np.where(np.isfinite(arr), out, arr)


@dataclass
class GroundTruth:
    """Exact per-pixel truth of one synthetic image (see the module docstring for units)."""

    mask: np.ndarray
    depth: np.ndarray
    gradient: np.ndarray
    orientation: np.ndarray
    period: np.ndarray
    uv: np.ndarray
    normals: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return self.mask.shape  # type: ignore[return-value]


def truth_arrays(truth: GroundTruth) -> dict[str, np.ndarray]:
    """The arrays written to disk (dtype per key as documented)."""
    out: dict[str, np.ndarray] = {"mask": np.asarray(truth.mask, bool)}
    for key in ("depth", "gradient", "orientation", "period", "uv", "normals"):
        arr = np.asarray(getattr(truth, key), np.float32)
        out[key] = arr.astype(np.float16) if key in _FLOAT16_KEYS else round_mantissa(arr)
    out["meta_json"] = np.array(json.dumps(truth.meta, sort_keys=True, default=_json_default))
    return out


def truth_to_bytes(truth: GroundTruth, compresslevel: int | str = 6) -> bytes:
    """Serialise as npz bytes; the same truth always gives the same bytes.

    ``compresslevel``: zlib level 0-9, or ``"lzma"`` (about half the size, ~10x slower to
    write; ``np.load`` reads both, as zip members carry their own method).
    """
    method = zipfile.ZIP_LZMA if compresslevel == "lzma" else zipfile.ZIP_DEFLATED
    level = None if compresslevel == "lzma" else int(compresslevel)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=method, compresslevel=level) as zf:
        for key, arr in truth_arrays(truth).items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            data = io.BytesIO()
            np.lib.format.write_array(data, arr if arr.flags.c_contiguous else np.ascontiguousarray(arr),
                                      allow_pickle=False)
            zf.writestr(info, data.getvalue(), compresslevel=level)
    return buf.getvalue()


def save_truth(path: str | Path, truth: GroundTruth, compresslevel: int | str = 6) -> Path:
    """Write ``truth`` to ``path`` (npz) atomically."""
    data = truth_to_bytes(truth, compresslevel)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def load_truth(path: str | Path) -> GroundTruth:
    """Read a ``<name>.npz`` written by ``save_truth`` (all maps float32, mask bool)."""
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in TRUTH_KEYS if k not in z.files]
        if missing:
            raise KeyError(f"{path}: truth file lacks {missing}")
        maps = {k: z[k].astype(np.float32) for k in TRUTH_KEYS if k not in ("mask", "meta_json")}
        meta = json.loads(str(np.asarray(z["meta_json"]).reshape(-1)[0]))
        return GroundTruth(mask=z["mask"].astype(bool), meta=meta, **maps)
