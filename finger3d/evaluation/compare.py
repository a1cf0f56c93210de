"""Compare a print with a reference print: NBIS score, alignment, residual distortion.

:func:`compare_prints` is the one entry point (used by ``finger3d compare``, by
``finger3d run --reference`` and by the app):

1. both prints are brought to 500 ppi (``ppi`` / ``reference_ppi``) and given a mask (the one
   passed, else the textured region of the picture);
2. the NBIS bozorth3 score (:mod:`finger3d.evaluation.matching`);
3. a similarity transform print -> reference from minutiae correspondences
   (:func:`finger3d.evaluation.alignment.align_minutiae`), or, with fewer than ``min_pairs``
   pairs, by image registration (:func:`~finger3d.evaluation.alignment.align_images`);
4. the print warped onto the reference (``aligned_print``) and a dense displacement field in
   their overlap by optical flow (:func:`finger3d.evaluation.distortion.displacement_field`);
   the least-squares similarity part of that field refines the alignment, and what remains is
   the *residual distortion*, reported in mm (RMS and 90th percentile of its magnitude) and as
   a heatmap (mm, NaN outside the overlap).

Polarity: ridges must be dark in both prints. With ``polarity="auto"`` the print is inverted
when, after alignment, its ridge band anti-correlates with the reference's (ridges on valleys).

Frames: every array of a :class:`Comparison` is at 500 ppi (1 px = 0.0508 mm); ``print_*`` in
the print's frame, everything else (aligned print, overlap, fields, heatmap) in the
reference's. ``pairs`` rows are (x, y) in the print, (x, y) in the reference.

Example::

    from finger3d.evaluation.compare import compare_prints
    c = compare_prints("print.png", "device.png", reference_ppi=455)
    c.score, c.residual_rms_mm, c.alignment.rotation_deg
    png = c.heatmap_png()
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Literal, Union

import cv2
import numpy as np

from ..errors import ConfigError
from ..io import encode_png, load_image
from ..units import PRINT_PIXEL_MM, PRINT_PPI
from . import matching
from .alignment import MinutiaeAlignment, Similarity, align_images, align_minutiae, band_pass
from .distortion import FlowMethod, displacement_field, heatmap_rgb, magnitude_mm, rms_and_p90, split_similarity

ImageInput = Union[np.ndarray, str, os.PathLike]

#: the overlap below this area (mm^2) is too small for a residual figure (NaN then)
MIN_OVERLAP_MM2 = 10.0


@dataclass
class Comparison:
    """Result of :func:`compare_prints` (frames and units in the module docstring)."""

    score: int                        # NBIS bozorth3 score (higher = more similar; ~40+ a match)
    alignment: Similarity             # print -> reference px, final (refined by the dense field)
    initial_alignment: Similarity     # from the minutiae (or image registration) alone
    alignment_method: str             # "minutiae" | "image"
    pairs: np.ndarray                 # (N, 4) x, y print / x, y reference of paired minutiae
    print_image: np.ndarray           # float32 [0, 1], 500 ppi, print frame (inverted if so)
    print_mask: np.ndarray            # bool, print frame
    reference_image: np.ndarray       # float32 [0, 1], 500 ppi, reference frame
    reference_mask: np.ndarray        # bool, reference frame
    aligned_print: np.ndarray         # the print warped onto the reference, NaN outside
    aligned_mask: np.ndarray          # bool, reference frame
    overlap: np.ndarray               # bool, reference frame: where the residual is measured
    displacement: np.ndarray          # (2, H, W) dx, dy px: residual displacement, NaN outside
    residual_mm: np.ndarray           # (H, W) |displacement| in mm, NaN outside the overlap
    residual_rms_mm: float            # RMS of residual_mm over the overlap
    residual_p90_mm: float            # 90th percentile of residual_mm over the overlap
    polarity_inverted: bool           # the print was inverted to have dark ridges like the reference
    n_print_minutiae: int
    n_reference_minutiae: int
    flow_method: str
    timings: dict[str, float] = field(default_factory=dict)  # seconds per step

    @property
    def n_pairs(self) -> int:
        return int(len(self.pairs))

    @property
    def overlap_mm2(self) -> float:
        return float(self.overlap.sum() * PRINT_PIXEL_MM ** 2)

    def summary(self) -> dict:
        """The JSON-able figures (compare.json, report.json)."""
        def num(x: float) -> float | None:
            return None if not np.isfinite(x) else float(x)
        return {
            "score": int(self.score),
            "residual_rms_mm": num(self.residual_rms_mm),
            "residual_p90_mm": num(self.residual_p90_mm),
            "n_pairs": self.n_pairs,
            "alignment": self.alignment.to_dict(),
            "alignment_method": self.alignment_method,
            "initial_alignment": self.initial_alignment.to_dict(),
            "overlap_mm2": self.overlap_mm2,
            "n_minutiae": {"print": self.n_print_minutiae, "reference": self.n_reference_minutiae},
            "polarity_inverted": bool(self.polarity_inverted),
            "flow_method": self.flow_method,
            "pixel_mm": PRINT_PIXEL_MM,
            "timings_s": {k: float(v) for k, v in self.timings.items()},
        }

    # ---- pictures (uint8 RGB, reference frame unless said) -----------------------------
    def heatmap_rgb(self, vmax_mm: float | None = None) -> np.ndarray:
        """Residual distortion |d| (mm) over the faded reference, with a colour bar."""
        title = (f"residual distortion: RMS {self.residual_rms_mm:.3f} mm, "
                 f"p90 {self.residual_p90_mm:.3f} mm")
        return heatmap_rgb(self.residual_mm, self.reference_image, vmax_mm=vmax_mm, title=title)

    def heatmap_png(self, vmax_mm: float | None = None) -> bytes:
        return encode_png(self.heatmap_rgb(vmax_mm), dpi=PRINT_PPI)

    def checkerboard(self, tile_px: int = 32) -> np.ndarray:
        """Grey checkerboard: reference and aligned print in alternate tiles (white outside)."""
        ref, ali = self._both()
        yy, xx = np.indices(ref.shape)
        board = ((yy // tile_px + xx // tile_px) % 2).astype(bool)
        grey = np.where(board, ali, ref)
        return np.repeat((np.clip(grey, 0, 1) * 255 + 0.5).astype(np.uint8)[..., None], 3, axis=2)

    def _both(self) -> tuple[np.ndarray, np.ndarray]:
        ref = np.where(self.reference_mask, self.reference_image, 1.0)
        ali = np.where(self.aligned_mask, np.nan_to_num(self.aligned_print, nan=1.0), 1.0)
        return ref.astype(np.float32), ali.astype(np.float32)

    def blend(self, alpha: float = 0.5) -> np.ndarray:
        """Grey cross-fade (for a slider): ``(1 - alpha) reference + alpha aligned print``."""
        ref, ali = self._both()
        a = float(np.clip(alpha, 0.0, 1.0))
        grey = (1.0 - a) * ref + a * ali
        return np.repeat((np.clip(grey, 0, 1) * 255 + 0.5).astype(np.uint8)[..., None], 3, axis=2)

    def overlay_rgb(self) -> np.ndarray:
        """Colour overlay: reference in magenta (R, B), aligned print in green (G); ridges that
        coincide are dark, those of one print only are coloured."""
        ref, ali = self._both()
        return (np.clip(np.stack([ref, ali, ref], -1), 0, 1) * 255 + 0.5).astype(np.uint8)

    def pairs_rgb(self) -> np.ndarray:
        """Print (left) and reference (right) side by side, the paired minutiae joined."""
        a = (np.clip(np.where(self.print_mask, self.print_image, 1.0), 0, 1) * 255).astype(np.uint8)
        b = (np.clip(np.where(self.reference_mask, self.reference_image, 1.0), 0, 1) * 255).astype(np.uint8)
        h = max(a.shape[0], b.shape[0])
        canvas = np.full((h, a.shape[1] + b.shape[1]), 255, np.uint8)
        canvas[:a.shape[0], :a.shape[1]] = a
        canvas[:b.shape[0], a.shape[1]:] = b
        rgb = cv2.cvtColor(canvas, cv2.COLOR_GRAY2RGB)
        off = a.shape[1]
        for k, (xa, ya, xb, yb) in enumerate(self.pairs):
            colour = tuple(int(c) for c in cv2.applyColorMap(
                np.uint8([[37 * k % 256]]), cv2.COLORMAP_HSV)[0, 0][::-1])
            pa, pb = (int(round(xa)), int(round(ya))), (int(round(xb)) + off, int(round(yb)))
            cv2.circle(rgb, pa, 5, colour, 1, cv2.LINE_AA)
            cv2.circle(rgb, pb, 5, colour, 1, cv2.LINE_AA)
            cv2.line(rgb, pa, pb, colour, 1, cv2.LINE_AA)
        return rgb


# ----------------------------------------------------------------------------- inputs
def _resample(image: np.ndarray, mask: np.ndarray, ppi: float) -> tuple[np.ndarray, np.ndarray]:
    if abs(ppi - PRINT_PPI) < 1e-6:
        return image, mask
    f = PRINT_PPI / float(ppi)
    interp = cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
    img = cv2.resize(image, None, fx=f, fy=f, interpolation=interp)
    m = cv2.resize(mask.astype(np.float32), (img.shape[1], img.shape[0]), interpolation=cv2.INTER_LINEAR) > 0.5
    return img, m


def print_region(image: np.ndarray, window_px: float = 8.0, fraction: float = 0.2) -> np.ndarray:
    """Mask of the ridge-textured region of a print (bool): the local RMS of its ridge band
    above ``fraction`` of its 95th percentile, closed, opened, largest component, holes filled.
    Works on white (paper) and black (device) backgrounds alike."""
    img = np.asarray(image, np.float32)
    hp = cv2.GaussianBlur(img, (0, 0), 1.0) - cv2.GaussianBlur(img, (0, 0), 6.0)
    energy = np.sqrt(cv2.GaussianBlur(hp * hp, (0, 0), window_px))
    thr = fraction * float(np.percentile(energy, 95))
    m = (energy > thr).astype(np.uint8)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (15, 15))
    m = cv2.morphologyEx(cv2.morphologyEx(m, cv2.MORPH_CLOSE, k), cv2.MORPH_OPEN, k)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n <= 1:
        return np.ones(img.shape, bool)
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    m = (labels == largest).astype(np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    filled = np.zeros_like(m)
    cv2.drawContours(filled, contours, -1, 1, thickness=cv2.FILLED)
    return filled.astype(bool)


def _prepare(image: ImageInput, mask: np.ndarray | None, ppi: float, what: str
             ) -> tuple[np.ndarray, np.ndarray]:
    """float32 [0, 1] image at 500 ppi and its mask; NaN pixels are outside the mask."""
    if not np.isfinite(ppi) or ppi <= 0:
        raise ConfigError(f"{what} ppi must be > 0, got {ppi:g}")
    if isinstance(image, (str, os.PathLike)):
        img, _ = load_image(image)
    else:
        arr = np.asarray(image)
        finite = np.isfinite(arr) if np.issubdtype(arr.dtype, np.floating) else np.ones(arr.shape, bool)
        if arr.ndim == 2 and not finite.all():
            arr = np.where(finite, arr, 1.0)
            mask = finite if mask is None else (np.asarray(mask, bool) & finite)
        img, _ = load_image(arr)
    if mask is None:
        m = device_print_region(img) if has_black_background(img) else print_region(img)
    else:
        m = np.asarray(mask, bool)
        if m.shape != img.shape:
            raise ConfigError(f"{what} mask shape {m.shape} differs from the image's {img.shape}")
    img, m = _resample(img, m, ppi)
    return img.astype(np.float32), m


def device_print_region(image: np.ndarray) -> np.ndarray:
    """Mask of a device print on black: the blurred picture above grey 0.03, eroded by 7 px
    (the rule of :func:`finger3d.evaluation.verification.contact_print`)."""
    fg = cv2.GaussianBlur(np.asarray(image, np.float32), (0, 0), 3.0) > 0.03
    return cv2.erode(fg.astype(np.uint8), np.ones((15, 15), np.uint8)) > 0


def has_black_background(image: np.ndarray) -> bool:
    """True for device prints on black (at least 30% of the border below grey 0.05), the
    rule of :func:`finger3d.evaluation.verification.contact_print`."""
    border = np.concatenate([image[0], image[-1], image[:, 0], image[:, -1]])
    return bool(np.mean(border < 0.05) >= 0.3)


def clahe_in_mask(image: np.ndarray, mask: np.ndarray, clip: float = 2.0, tiles: int = 8) -> np.ndarray:
    """CLAHE over the mask's bounding box (``tiles`` per side), as device prints get before
    minutiae extraction (they are dim and flat)."""
    if not mask.any():
        return image
    ys, xs = np.nonzero(mask)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    u8 = (np.clip(image[y0:y1, x0:x1], 0, 1) * 255 + 0.5).astype(np.uint8)
    out = image.copy()
    out[y0:y1, x0:x1] = cv2.createCLAHE(clipLimit=clip, tileGridSize=(tiles, tiles)).apply(u8) / 255.0
    return out.astype(np.float32)


def _ncc(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    if mask.sum() < 100:
        return 0.0
    x, y = a[mask].astype(np.float64), b[mask].astype(np.float64)
    x, y = x - x.mean(), y - y.mean()
    den = np.sqrt((x * x).sum() * (y * y).sum())
    return float((x * y).sum() / den) if den > 0 else 0.0


# ----------------------------------------------------------------------------- the comparison
def _warp(image: np.ndarray, mask: np.ndarray, transform: Similarity, shape: tuple[int, int]
          ) -> tuple[np.ndarray, np.ndarray]:
    size = (shape[1], shape[0])
    img = cv2.warpAffine(np.where(mask, image, 1.0).astype(np.float32), transform.matrix, size,
                         flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)
    m = cv2.warpAffine(mask.astype(np.float32), transform.matrix, size, flags=cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=0.0) > 0.99
    return np.where(m, img, np.nan).astype(np.float32), m


def _erode(mask: np.ndarray, px: int) -> np.ndarray:
    if px <= 0:
        return mask
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))
    return cv2.erode(mask.astype(np.uint8), k, borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)


def _align(tp: matching.Template, tr: matching.Template, img: np.ndarray, mask: np.ndarray,
           ref: np.ndarray, ref_mask: np.ndarray, min_pairs: int
           ) -> tuple[Similarity, str, np.ndarray]:
    ma: MinutiaeAlignment = align_minutiae(tp.as_array(), tr.as_array(), min_pairs=min_pairs)
    if ma.transform is not None:
        return ma.transform, "minutiae", ma.pairs
    transform, _ = align_images(img, ref, mask, ref_mask)
    return transform, "image", np.zeros((0, 4))


@dataclass(frozen=True)
class PreparedReference:
    """A reference print made ready once for many comparisons (:func:`prepare_reference`):
    float32 grey [0, 1] at 500 ppi, its mask, its NBIS template, and the ppi it came at."""

    image: np.ndarray
    mask: np.ndarray
    template: matching.Template
    source_ppi: float = PRINT_PPI
    enhanced: bool = False


def prepare_reference(reference_image: ImageInput, *, mask: np.ndarray | None = None,
                      ppi: float = PRINT_PPI,
                      enhance: Literal["auto", "always", "never"] = "auto") -> PreparedReference:
    """Resample a reference print to 500 ppi, mask it, enhance it and extract its minutiae,
    once: pass the result to :func:`compare_prints` for every print compared with it (the
    app's four to six unwarps, ``run --reference``). ``enhance``: CLAHE before minutiae
    extraction; ``"auto"`` does it for device prints on a black background (dim, flat prints
    on which mindtct finds few minutiae)."""
    ref, ref_mask = _prepare(reference_image, mask, ppi, "reference")
    enhanced = enhance == "always" or (enhance == "auto" and has_black_background(ref))
    if enhanced:
        ref = clahe_in_mask(ref, ref_mask)
    return PreparedReference(ref, ref_mask, matching.extract(ref, mask=ref_mask), float(ppi), enhanced)


def compare_prints(print_image: ImageInput, reference_image: ImageInput | PreparedReference, *,
                   print_mask: np.ndarray | None = None, reference_mask: np.ndarray | None = None,
                   ppi: float = PRINT_PPI, reference_ppi: float = PRINT_PPI,
                   flow: FlowMethod = "tvl1+ilk", polarity: Literal["auto", "same", "inverted"] = "auto",
                   enhance_reference: Literal["auto", "always", "never"] = "auto",
                   min_pairs: int = 6, overlap_erode_px: int = 6) -> Comparison:
    """Score, align and measure the residual distortion of ``print_image`` against
    ``reference_image`` (paths or arrays of any dtype; NaN = outside; or a
    :class:`PreparedReference`, whose own mask, ppi and enhancement then apply).

    ``ppi`` / ``reference_ppi``: their resolutions (resampled to 500 ppi). Masks (bool, the
    images' shapes) default to the ridge-textured region (:func:`print_region`).
    ``enhance_reference``: as ``enhance`` of :func:`prepare_reference`. ``flow``:
    ``"tvl1+ilk"`` (default), ``"tvl1"`` or ``"ilk"``
    (:func:`~finger3d.evaluation.distortion.displacement_field`). See the module docstring for the steps.
    """
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    prepared = reference_image if isinstance(reference_image, PreparedReference) else \
        prepare_reference(reference_image, mask=reference_mask, ppi=reference_ppi,
                          enhance=enhance_reference)
    ref, ref_mask, tr = prepared.image, prepared.mask, prepared.template
    img, mask = _prepare(print_image, print_mask, ppi, "print")
    inverted = polarity == "inverted"
    if inverted:
        img = 1.0 - img
    timings["prepare"] = time.perf_counter() - t0

    t = time.perf_counter()
    tp = matching.extract(img, mask=mask)
    score = matching.compare(tp, tr)
    timings["nbis"] = time.perf_counter() - t
    t = time.perf_counter()
    transform, how, pairs = _align(tp, tr, img, mask, ref, ref_mask, min_pairs)
    aligned, aligned_mask = _warp(img, mask, transform, ref.shape)
    overlap = _erode(aligned_mask & ref_mask, overlap_erode_px)
    if polarity == "auto":
        band_ref = band_pass(ref, ref_mask)
        band_ali = band_pass(np.nan_to_num(aligned, nan=1.0), aligned_mask)
        if _ncc(band_ali, band_ref, overlap) < -0.05:  # ridges on valleys: opposite polarity
            inverted = True
            img = 1.0 - img
            tp = matching.extract(img, mask=mask)
            score = matching.compare(tp, tr)
            transform, how, pairs = _align(tp, tr, img, mask, ref, ref_mask, min_pairs)
            aligned, aligned_mask = _warp(img, mask, transform, ref.shape)
            overlap = _erode(aligned_mask & ref_mask, overlap_erode_px)
    timings["alignment"] = time.perf_counter() - t

    t = time.perf_counter()
    final = transform
    if overlap.sum() * PRINT_PIXEL_MM ** 2 >= MIN_OVERLAP_MM2:
        d = displacement_field(ref, aligned, overlap, method=flow)
        correction, residual = split_similarity(d, overlap)
        # the refined alignment takes the field's similarity part: print -> aligned -> C^-1
        final = transform.then(correction.inverse())
        lin = correction.inverse().matrix[:, :2]
        residual = np.einsum("ij,jhw->ihw", lin, np.nan_to_num(residual)).astype(np.float32)
        residual[:, ~overlap] = np.nan
        aligned, aligned_mask = _warp(img, mask, final, ref.shape)
    else:
        residual = np.full((2,) + ref.shape, np.nan, np.float32)
    mag = magnitude_mm(residual)
    rms, p90 = rms_and_p90(mag)
    timings["flow"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    return Comparison(
        score=int(score), alignment=final, initial_alignment=transform, alignment_method=how,
        pairs=np.asarray(pairs, np.float64).reshape(-1, 4), print_image=img, print_mask=mask,
        reference_image=ref, reference_mask=ref_mask, aligned_print=aligned,
        aligned_mask=aligned_mask, overlap=overlap, displacement=residual, residual_mm=mag,
        residual_rms_mm=rms, residual_p90_mm=p90, polarity_inverted=inverted,
        n_print_minutiae=len(tp), n_reference_minutiae=len(tr), flow_method=flow, timings=timings)


def found_polarity(comparison: Comparison) -> Literal["same", "inverted"] | None:
    """The ridge polarity a comparison found, to give the other prints of the same photo
    (``polarity=``): they share it, and one check on a well-aligned print is surer than one per
    print (on a poorly aligned raw print the automatic check can flip). None when the alignment
    was by image registration (not trusted for it)."""
    if comparison.alignment_method != "minutiae":
        return None
    return "inverted" if comparison.polarity_inverted else "same"


def comparison_files(comparison: Comparison, prefix: str = "") -> dict[str, bytes]:
    """The pictures of a comparison as PNG bytes, by file name (``prefix`` + name):
    ``heatmap.png`` (residual distortion, mm, with colour bar), ``checkerboard.png``,
    ``overlay.png`` (magenta reference, green aligned print) and ``pairs.png`` (paired
    minutiae). All 500 dpi, reference frame except ``pairs.png``."""
    pictures = {"heatmap": comparison.heatmap_rgb(), "checkerboard": comparison.checkerboard(),
                "overlay": comparison.overlay_rgb(), "pairs": comparison.pairs_rgb()}
    return {f"{prefix}{name}.png": encode_png(rgb, dpi=PRINT_PPI) for name, rgb in pictures.items()}
