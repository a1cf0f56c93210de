"""The one wrapper of NBIS (mindtct minutiae extraction + bozorth3 matching) in finger3d.

Everything in the project that extracts minutiae or compares prints goes through this module.
It uses ``nbis-py==0.1.3``; its extractor takes *encoded* image bytes, so arrays are encoded
once here with :func:`finger3d.io.encode_png`. Extractors are built lazily, once per process
(one without and one with NFIQ2), and reused.

Conventions of the minutiae returned here (checked in tests/test_matching.py):

- ``x`` = column, ``y`` = row, pixels of the 500 ppi print, origin top-left;
- ``angle_deg`` in [0, 360), from +x, counter-clockwise as seen on screen (y up) — the NBIS /
  ANSI-NIST direction convention, the same as the project's orientation convention;
- ``kind`` is ``"ending"`` or ``"bifurcation"``; ``reliability`` in [0, 1] (mindtct's quality).

Example::

    from finger3d.evaluation import matching
    a = matching.extract("a.png")                 # Template (path, array or PNG bytes)
    b = matching.extract(image_array, ppi=569)    # rescaled to 500 ppi first
    score = matching.compare(a, b)                # bozorth3 score; above ~40 is a match
    a.to_xyt(); a.to_iso()                        # exports
    xy = a.as_array()                             # (N, 5) float: x, y, angle, kind, reliability
"""
from __future__ import annotations

import io as _io
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Union

import numpy as np

from ..io import as_float_image, encode_png, read_image
from ..units import PRINT_PPI

ImageLike = Union[np.ndarray, bytes, str, os.PathLike]

#: bozorth3 scores at or above this are usually taken as a match (NBIS guidance: 40-50).
MATCH_THRESHOLD = 40

KIND_NAMES = {1: "ending", 2: "bifurcation"}
KIND_CODES = {"ending": 1, "bifurcation": 2}


@dataclass(frozen=True)
class Minutia:
    """One minutia in print pixels (see the module docstring for the conventions)."""

    x: int
    y: int
    angle_deg: float
    kind: str
    reliability: float


@dataclass(frozen=True)
class NfiqResult:
    """NFIQ2 quality of one print: ``score`` 0-100, or None with ``status='unavailable'``."""

    score: float | None
    status: str  # "ok" | "unavailable" | "not computed"


@dataclass
class Template:
    """Minutiae of one print plus the native NBIS template used by bozorth3.

    ``shape`` is the (rows, cols) of the 500 ppi image the minutiae were extracted from.
    """

    minutiae: list[Minutia]
    shape: tuple[int, int]
    quality: NfiqResult = field(default_factory=lambda: NfiqResult(None, "not computed"))
    native: object = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.minutiae)

    def as_array(self) -> np.ndarray:
        """(N, 5) float64 array: x (col), y (row), angle_deg, kind code (1 ending, 2 bif.),
        reliability. Handy for overlays: ``plt.plot(a[:, 0], a[:, 1], 'o')``."""
        if not self.minutiae:
            return np.zeros((0, 5))
        return np.array([[m.x, m.y, m.angle_deg, KIND_CODES[m.kind], m.reliability]
                         for m in self.minutiae], dtype=np.float64)

    def to_iso(self) -> bytes:
        """ISO/IEC 19794-2:2005 minutiae record (bytes), as written by NBIS."""
        return self.native.to_iso_19794_2_2005()

    def to_xyt(self) -> str:
        """NBIS ``.xyt`` text: one line ``x y theta quality`` per minutia (theta in degrees,
        quality 0-100), in this module's frame (origin top-left, angle CCW on screen)."""
        return "".join(f"{m.x} {m.y} {int(round(m.angle_deg)) % 360} {int(round(100 * m.reliability))}\n"
                       for m in self.minutiae)

    def write_xyt(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_xyt` to ``path`` atomically."""
        from ..io import write_bytes_atomic
        return write_bytes_atomic(path, self.to_xyt().encode())

    def write_iso(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_iso` to ``path`` atomically."""
        from ..io import write_bytes_atomic
        return write_bytes_atomic(path, self.to_iso())


# ----------------------------------------------------------------------------- extractors
@lru_cache(maxsize=2)
def _extractor(compute_nfiq2: bool):
    """The NBIS extractor, built once per process and per NFIQ2 setting."""
    import nbis

    settings = nbis.NbisExtractorSettings(min_quality=0.0, get_center=False, check_fingerprint=False,
                                          compute_nfiq2=compute_nfiq2, ppi=PRINT_PPI)
    return nbis.new_nbis_extractor(settings)


def _nbis_error(name: str) -> type[BaseException]:
    import nbis
    return getattr(nbis.NbisError, name)


# ----------------------------------------------------------------------------- image -> bytes
def prepare_print(image: ImageLike, ppi: float = PRINT_PPI, mask: np.ndarray | None = None,
                  background: float = 1.0) -> np.ndarray:
    """Bring an image to the matcher's input: uint8 grey at 500 ppi.

    ``image``: path, encoded bytes or array of any dtype (converted by ``as_float_image``).
    ``ppi``: resolution of ``image``; anything but 500 is resampled (cv2 INTER_AREA when
    shrinking, INTER_LINEAR when enlarging). NaN pixels and pixels outside ``mask`` (same shape
    as ``image``) are set to ``background`` (grey in [0, 1]; white like paper by default).
    """
    import cv2

    if isinstance(image, (bytes, bytearray)):
        from ..io import decode_image
        img = decode_image(bytes(image))
    elif isinstance(image, (str, os.PathLike)):
        img = read_image(image)
    else:
        arr = np.asarray(image)
        if np.issubdtype(arr.dtype, np.floating):
            arr = np.where(np.isfinite(arr), arr, background)
        img = as_float_image(arr)
    img = img.copy()
    if mask is not None:
        img[~np.asarray(mask, bool)] = background
    if abs(ppi - PRINT_PPI) > 1e-6:
        f = PRINT_PPI / float(ppi)
        interp = cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
        img = cv2.resize(img, None, fx=f, fy=f, interpolation=interp)
    return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def _png_bytes(image: ImageLike, ppi: float, mask: np.ndarray | None) -> tuple[bytes, tuple[int, int]]:
    if isinstance(image, (bytes, bytearray)) and abs(ppi - PRINT_PPI) < 1e-6 and mask is None:
        from PIL import Image
        with Image.open(_io.BytesIO(bytes(image))) as im:
            return bytes(image), (im.height, im.width)
    arr = prepare_print(image, ppi, mask)
    return encode_png(arr, dpi=PRINT_PPI), arr.shape[:2]


# ----------------------------------------------------------------------------- public API
def extract(image: ImageLike, ppi: float = PRINT_PPI, mask: np.ndarray | None = None,
            nfiq2: bool = False) -> Template:
    """Extract minutiae (mindtct) from a print and return a :class:`Template`.

    ``image``: path, PNG/other encoded bytes, or array (see :func:`prepare_print`).
    With ``nfiq2=True`` the NFIQ2 score is computed too; when NBIS fails on it
    (``Nfiq2ComputeFailed``) the template is still returned, with quality 'unavailable'.
    """
    data, shape = _png_bytes(image, ppi, mask)
    quality = NfiqResult(None, "not computed")
    native = None
    if nfiq2:
        try:
            native = _extractor(True).extract_minutiae(data)
            quality = NfiqResult(float(native.quality().score), "ok")
        except (_nbis_error("Nfiq2ComputeFailed"), _nbis_error("Nfiq2CreateFailed"),
                _nbis_error("Nfiq2NullContext"), _nbis_error("InvalidQuality")):
            native = None
            quality = NfiqResult(None, "unavailable")
    if native is None:
        native = _extractor(False).extract_minutiae(data)
    minutiae = [Minutia(int(m.x()), int(m.y()), float(m.angle()) % 360.0,
                        KIND_NAMES.get(int(m.kind().value), "ending"), float(m.reliability()))
                for m in native.get()]
    return Template(minutiae=minutiae, shape=(int(shape[0]), int(shape[1])), quality=quality, native=native)


def compare(a: Template | ImageLike, b: Template | ImageLike) -> int:
    """bozorth3 score between two prints or templates (symmetric up to NBIS rounding;
    higher = more similar; ~40 and above is usually a match)."""
    ta = a if isinstance(a, Template) else extract(a)
    tb = b if isinstance(b, Template) else extract(b)
    return int(ta.native.compare(tb.native))


def nfiq2(image: ImageLike, ppi: float = PRINT_PPI, mask: np.ndarray | None = None) -> NfiqResult:
    """NFIQ2 quality (0-100) of a print, or ``NfiqResult(None, 'unavailable')``."""
    return extract(image, ppi, mask, nfiq2=True).quality


def minutiae_array(image: ImageLike, ppi: float = PRINT_PPI, mask: np.ndarray | None = None) -> np.ndarray:
    """(N, 5) array x, y, angle_deg, kind code, reliability of a print at 500 ppi."""
    return extract(image, ppi, mask).as_array()


def annotate(image: ImageLike, ppi: float = PRINT_PPI, mask: np.ndarray | None = None) -> np.ndarray:
    """NBIS's annotated picture of the minutiae on the 500 ppi print, as an RGB uint8 array."""
    from PIL import Image

    data, _ = _png_bytes(image, ppi, mask)
    png = _extractor(False).annotate_minutiae(data)
    with Image.open(_io.BytesIO(png)) as im:
        return np.asarray(im.convert("RGB"))


def load_iso(data: bytes) -> Template:
    """Template from an ISO/IEC 19794-2:2005 record (shape unknown: (0, 0)).

    A print without minutiae gives NBIS's bare 26-byte record (a minutia takes 6 more bytes),
    which NBIS writes but does not read back ("ISO template too short"): it loads as an empty
    template that scores 0 against everything.
    """
    data = bytes(data)
    if data[:4] == b"FMR\x00" and len(data) < 32:
        return Template(minutiae=[], shape=(0, 0), native=_empty_native())
    native = _extractor(False).load_iso_19794_2_2005(data)
    minutiae = [Minutia(int(m.x()), int(m.y()), float(m.angle()) % 360.0,
                        KIND_NAMES.get(int(m.kind().value), "ending"), float(m.reliability()))
                for m in native.get()]
    return Template(minutiae=minutiae, shape=(0, 0), native=native)


@lru_cache(maxsize=1)
def _empty_native():
    """A native NBIS template with no minutiae (from a blank print)."""
    return extract(np.full((64, 64), 0.5, np.float32)).native


# ----------------------------------------------------------------------------- mated pairs
def mated_pairs(a: Template, b: Template, distance_px: float = 15.0, angle_deg: float = 30.0,
                max_candidates: int = 12) -> int:
    """Number of mated minutiae pairs between two templates after the best rigid alignment.

    bozorth3 does not expose its pairing, so this is the project's own count, used for the
    paper's histogram of mated pairs: every minutia pair (i in a, j in b) proposes a rotation
    and translation; the ``max_candidates`` most voted (binned) alignments are tried and the one
    that pairs the most minutiae one-to-one (within ``distance_px`` and ``angle_deg``) wins.
    """
    pa, pb = a.as_array(), b.as_array()
    if len(pa) == 0 or len(pb) == 0:
        return 0
    ta, tb = np.deg2rad(pa[:, 2]), np.deg2rad(pb[:, 2])
    # Screen y points down while angles are CCW on screen: work in (x, -y) math coordinates.
    xa, ya = pa[:, 0], -pa[:, 1]
    xb, yb = pb[:, 0], -pb[:, 1]
    dth = (tb[None, :] - ta[:, None]) % (2 * np.pi)                    # (Na, Nb)
    c, s = np.cos(dth), np.sin(dth)
    tx = xb[None, :] - (c * xa[:, None] - s * ya[:, None])
    ty = yb[None, :] - (s * xa[:, None] + c * ya[:, None])
    nbin_t = 24
    kth = np.floor(dth / (2 * np.pi) * nbin_t).astype(np.int64) % nbin_t
    kx = np.floor(tx / 20.0).astype(np.int64)
    ky = np.floor(ty / 20.0).astype(np.int64)
    keys = np.stack([kth.ravel(), kx.ravel(), ky.ravel()], 1)
    uniq, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    order = np.argsort(-counts)[:max_candidates]
    best = 0
    inverse = inverse.ravel()
    for k in order:
        sel = inverse == k
        th = float(np.angle(np.exp(1j * dth.ravel()[sel]).mean()))
        dx, dy = float(tx.ravel()[sel].mean()), float(ty.ravel()[sel].mean())
        cc, ss = np.cos(th), np.sin(th)
        xr = cc * xa - ss * ya + dx
        yr = ss * xa + cc * ya + dy
        dist = np.hypot(xr[:, None] - xb[None, :], yr[:, None] - yb[None, :])
        dang = np.abs(np.angle(np.exp(1j * (ta[:, None] + th - tb[None, :]))))
        ok = (dist <= distance_px) & (dang <= np.deg2rad(angle_deg))
        best = max(best, _greedy_one_to_one(np.where(ok, dist, np.inf)))
    return best


def _greedy_one_to_one(cost: np.ndarray) -> int:
    """Count pairs taken greedily by increasing cost, each row and column used once."""
    ii, jj = np.nonzero(np.isfinite(cost))
    if len(ii) == 0:
        return 0
    order = np.argsort(cost[ii, jj], kind="stable")
    used_i: set[int] = set()
    used_j: set[int] = set()
    n = 0
    for i, j in zip(ii[order], jj[order]):
        if i not in used_i and j not in used_j:
            used_i.add(int(i))
            used_j.add(int(j))
            n += 1
    return n
