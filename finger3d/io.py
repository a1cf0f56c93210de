"""Reading and validating images (clear errors) and atomic writing of outputs.

``as_float_image`` is the one place where input of any dtype becomes float32 grey in [0, 1].
"""
from __future__ import annotations

import io as _io
import json
import os
import tempfile
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np

from .errors import ImageDecodeError, ImageSizeError, InputNotFoundError, OutputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
MIN_IMAGE_SIDE = 64  # px: smaller images cannot hold a usable fingerprint
DEFAULT_MAX_MEGAPIXELS = 50.0
_UMASK = os.umask(0o022)  # read the process umask once (at import, before any threads)
os.umask(_UMASK)
_UINT8_TO_FLOAT = np.arange(256, dtype=np.float32) / np.float32(255.0)   # == astype / 255


def as_float_image(image: np.ndarray, name: str | None = None) -> np.ndarray:
    """Convert a grey or colour array of any dtype to float32 grey in [0, 1].

    uint8 / uint16 / other integers are divided by their dtype maximum; floats are taken as
    already in [0, 1] (clipped) unless their maximum exceeds 1, in which case they are scaled by
    255 (8-bit data stored as float). Colour (H, W, 3|4) is converted with ITU-R BT.601 weights
    on RGB order.
    """
    arr = np.asarray(image)
    if arr.dtype.kind not in "biuf":  # bool, signed / unsigned integer, float
        raise ImageDecodeError(f"unsupported pixel type {arr.dtype}", name)
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ImageDecodeError("image contains NaN or infinite values", name)
    if arr.ndim == 3 and arr.shape[2] in (3, 4):
        with np.errstate(all="ignore"):  # float64 beyond float32 -> inf, refused below
            rgb = arr[..., :3].astype(np.float32)
            arr = rgb @ np.array([0.299, 0.587, 0.114], np.float32)
        src_dtype = np.asarray(image).dtype
    elif arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[..., 0]
        src_dtype = arr.dtype
    elif arr.ndim == 2:
        src_dtype = arr.dtype
    else:
        raise ImageDecodeError(f"expected a 2D grey or HxWx3 colour image, got shape {arr.shape}", name)
    if np.issubdtype(src_dtype, np.bool_):
        return arr.astype(np.float32)
    if arr.dtype == np.uint8:                   # the common case: one table lookup (same values)
        import cv2

        return cv2.LUT(np.ascontiguousarray(arr), _UINT8_TO_FLOAT)
    if np.issubdtype(src_dtype, np.integer):
        out = arr.astype(np.float32) / float(np.iinfo(src_dtype).max)
    elif np.issubdtype(src_dtype, np.floating):
        with np.errstate(over="ignore"):
            out = arr.astype(np.float32)
        if not np.all(np.isfinite(out)):  # float64 beyond the float32 range
            raise ImageDecodeError("image values exceed the float32 range", name)
        if out.size and out.max() > 1.0:
            out = out / 255.0
    else:
        raise ImageDecodeError(f"unsupported pixel type {src_dtype}", name)
    return np.clip(out, 0.0, 1.0).astype(np.float32, copy=False)


def check_image_size(shape: tuple[int, ...], name: str | None = None,
                     max_megapixels: float = DEFAULT_MAX_MEGAPIXELS) -> None:
    """Raise ImageSizeError if an image of ``shape`` is too small or above the limit."""
    h, w = int(shape[0]), int(shape[1])
    if min(h, w) < MIN_IMAGE_SIDE:
        raise ImageSizeError(f"image is {w}x{h} px, smaller than {MIN_IMAGE_SIDE} px on a side", name)
    if h * w > max_megapixels * 1e6:
        raise ImageSizeError(
            f"image is {w}x{h} px ({h * w / 1e6:.1f} MP), above the limit of {max_megapixels:g} MP", name)


def read_image(path: str | os.PathLike, max_megapixels: float = DEFAULT_MAX_MEGAPIXELS) -> np.ndarray:
    """Read an image file as float32 grey in [0, 1], with a clear error for every bad case."""
    p = Path(path)
    if not p.exists():
        raise InputNotFoundError("no such file", p)
    if p.is_dir():
        raise InputNotFoundError("is a directory, not an image file", p)
    data = p.read_bytes()
    return decode_image(data, name=str(p), max_megapixels=max_megapixels)


def decode_image(data: bytes, name: str | None = None,
                 max_megapixels: float = DEFAULT_MAX_MEGAPIXELS) -> np.ndarray:
    """Decode encoded image bytes (PNG, JPEG, BMP, TIFF) to float32 grey in [0, 1].

    An EXIF orientation tag is applied (the array is the picture as a viewer shows it).
    """
    from PIL import Image, UnidentifiedImageError

    if len(data) == 0:
        raise ImageDecodeError("file is empty", name)
    Image.MAX_IMAGE_PIXELS = None  # our own limit applies below, before decoding the pixels
    try:
        with warnings.catch_warnings(), Image.open(_io.BytesIO(data)) as im:
            warnings.simplefilter("ignore")  # PIL warns about corrupt metadata; we fail or not
            check_image_size((im.height, im.width), name, max_megapixels)
            im.load()
            im = _exif_upright(im)
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                arr = np.asarray(im).astype(np.uint16) if im.mode != "I" else np.asarray(im)
                if arr.dtype == np.int32:
                    arr = np.clip(arr, 0, 65535).astype(np.uint16)
            elif im.mode in ("L", "RGB"):
                arr = np.asarray(im)
            elif im.mode == "F":
                arr = np.asarray(im).astype(np.float32)
            else:
                arr = np.asarray(im.convert("RGB"))
    except ImageSizeError:
        raise
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        kind = "not a readable image" if isinstance(exc, UnidentifiedImageError) else "corrupt or truncated image"
        raise ImageDecodeError(f"{kind} ({type(exc).__name__})", name) from None
    except Exception as exc:  # PIL raises assorted errors on hostile bytes
        raise ImageDecodeError(f"corrupt image ({type(exc).__name__})", name) from None
    return as_float_image(arr, name)


def _exif_upright(im):
    """Apply a JPEG/TIFF EXIF orientation tag (phone photos), so pixels are as displayed; an
    unreadable tag leaves the image as stored."""
    from PIL import ImageOps

    try:
        return ImageOps.exif_transpose(im)
    except Exception:  # noqa: BLE001 - corrupt EXIF must not reject a readable image
        return im


def load_image(image_or_path, max_megapixels: float = DEFAULT_MAX_MEGAPIXELS) -> tuple[np.ndarray, str | None]:
    """Accept a path or an array; return (float32 grey image in [0, 1], name or None)."""
    if isinstance(image_or_path, (str, os.PathLike)):
        return read_image(image_or_path, max_megapixels), str(image_or_path)
    arr = np.asarray(image_or_path)
    if arr.ndim < 2:
        raise ImageDecodeError(f"expected a 2D image array, got shape {arr.shape}")
    check_image_size(arr.shape, None, max_megapixels)
    return as_float_image(arr), None


def to_uint8(image: np.ndarray) -> np.ndarray:
    """float image in [0, 1] (NaN -> 0) to uint8."""
    img = np.nan_to_num(np.asarray(image, np.float32), nan=0.0)
    return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def encode_png(image: np.ndarray, dpi: float | None = None, text: dict[str, str] | None = None,
               compress_level: int = 1) -> bytes:
    """Encode a uint8 / uint16 / float [0, 1] image as PNG bytes, with DPI and text metadata.
    ``compress_level``: zlib level; 1 encodes a print 2-3x faster than PIL's default 6, for a
    file about 10-15% larger (the pixels are the same)."""
    from PIL import Image, PngImagePlugin

    arr = np.asarray(image)
    if arr.dtype != np.uint8 and arr.dtype != np.uint16:
        arr = to_uint8(arr)
    im = Image.fromarray(arr)
    info = PngImagePlugin.PngInfo()
    for k, v in (text or {}).items():
        info.add_text(k, str(v))
    buf = _io.BytesIO()
    kwargs = {"pnginfo": info, "compress_level": int(compress_level)}
    if dpi is not None:
        kwargs["dpi"] = (dpi, dpi)
    im.save(buf, format="PNG", **kwargs)
    return buf.getvalue()


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part" + target.suffix,
                                   dir=target.parent)
        os.close(fd)
    except OSError as exc:
        raise OutputError(f"cannot write here ({exc.strerror or exc})", target.parent) from None
    tmp_path = Path(tmp)
    try:
        os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; outputs get the usual mode
        yield tmp_path
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, then rename)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_json_atomic(path: str | os.PathLike, obj) -> Path:
    """Write ``obj`` as indented JSON atomically."""
    return write_bytes_atomic(path, json.dumps(obj, indent=2, default=_json_default).encode())


def save_npz_atomic(path: str | os.PathLike, **arrays) -> Path:
    """np.savez_compressed to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
    return Path(path)


def save_npy_atomic(path: str | os.PathLike, array: np.ndarray) -> Path:
    """np.save one array to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, np.asarray(array))
    return Path(path)


def check_writable_dir(path: str | os.PathLike) -> Path:
    """Create ``path`` if needed and check that files can be written in it."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-probe.", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"output folder is not writable ({exc.strerror or exc})", p) from None
    return p


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
