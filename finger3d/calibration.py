"""Rig calibration: a camera's physical scale (and a side camera's roll) from matching scores.

From pairs of a contactless photo and a contact print of the same finger, the photo's print is
made at a grid of assumed input ppi values, matched with NBIS (bozorth3) against the contact
prints, and the ppi that maximises the median genuine score over the view's photos is taken
(bozorth3 tolerates almost no scale error, so the curve has a sharp peak at the true scale).
Its 95% interval comes from a bootstrap over fingers, and the per-finger best ppi shows the spread
that a per-photo period rule would copy. For side views, the roll the rotate method takes is
swept the same way at the calibrated scale.

    cal = calibrate(pair_photos("photos/", "references/"))
    cal.rig("myrig").save("myrig.json")

Frames and units: ppi = pixels per inch on the finger in the photo; prints at 500 ppi; roll in
degrees (see :mod:`finger3d.rig`).
"""
from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .config import PipelineConfig, PreprocessConfig
from .errors import Finger3DError, InputNotFoundError
from .rig import Rig, RigView

__all__ = ["PhotoPair", "ViewCalibration", "Calibration", "pair_photos", "calibrate",
           "print_at_ppi", "DS1_PHOTO_PATTERN", "DS1_REFERENCE_PATTERN"]

#: file stems of ds1-style photos ``<subject>_<finger>_<capture>_<view>`` and references
#: ``SIRE-<subject>_<finger>_<capture>``
DS1_PHOTO_PATTERN = r"^(?P<finger>.+)_(?P<capture>\d+)_(?P<view>\d+)$"
DS1_REFERENCE_PATTERN = r"^(?:SIRE-)?(?P<finger>.+)_(?P<capture>\d+)$"
IMAGE_SUFFIXES = (".png", ".bmp", ".tif", ".tiff", ".jpg", ".jpeg")


@dataclass(frozen=True)
class PhotoPair:
    """A contactless photo and the contact prints of the same finger it is matched against."""

    photo: Path
    finger: str
    view: str
    capture: str
    references: tuple[Path, ...]


@dataclass
class ViewCalibration:
    """One view's calibrated scale: ``input_ppi`` maximises the median genuine score."""

    view: str
    input_ppi: float
    interval: tuple[float, float]         # 95% bootstrap over fingers, ppi
    per_finger_ppi: dict[str, float]      # each finger's own best ppi
    median_genuine: float                 # at input_ppi
    period_rule_ppi: float                # median ppi the period rule implies on these photos
    grid_ppi: np.ndarray = field(repr=False, default=None)
    median_curve: np.ndarray = field(repr=False, default=None)   # median genuine per grid ppi
    image_size: tuple[int, int] | None = None
    tip_direction: str = "auto"
    roll_deg: float | None = None
    roll_curve: dict[float, float] = field(default_factory=dict)  # roll -> median genuine

    @property
    def per_finger_spread(self) -> float:
        """Interquartile range of the per-finger best ppi over the calibrated ppi (fraction)."""
        v = np.array(list(self.per_finger_ppi.values()), float)
        return float(np.subtract(*np.percentile(v, [75, 25])) / self.input_ppi) if v.size else float("nan")

    def summary(self) -> dict:
        return {"view": self.view, "input_ppi": round(self.input_ppi, 2),
                "interval_95": [round(x, 2) for x in self.interval],
                "median_genuine": self.median_genuine,
                "per_finger_ppi": {k: round(v, 1) for k, v in self.per_finger_ppi.items()},
                "per_finger_iqr_fraction": round(self.per_finger_spread, 4),
                "period_rule_ppi": round(self.period_rule_ppi, 2),
                "roll_deg": self.roll_deg,
                "roll_curve": {f"{k:g}": v for k, v in self.roll_curve.items()}}


@dataclass
class Calibration:
    """Every view's calibration and what it was fitted on."""

    views: list[ViewCalibration]
    n_fingers: int
    reference_ppi: float
    photo_pattern: str

    def rig(self, name: str, view_names: Sequence[str] | None = None) -> Rig:
        """The rig profile: views in the order calibrated, named ``view_names`` if given."""
        names = list(view_names) if view_names else [v.view for v in self.views]
        if len(names) != len(self.views):
            raise Finger3DError(f"{len(names)} view names for {len(self.views)} views")
        views = tuple(RigView(name=n, index=int(v.view) if v.view.isdigit() else k,
                              input_ppi=v.input_ppi, roll_deg=v.roll_deg,
                              tip_direction=v.tip_direction, image_size=v.image_size,
                              ppi_interval=v.interval)
                      for k, (n, v) in enumerate(zip(names, self.views)))
        cal = {"method": "median NBIS genuine score over a ppi grid (finger3d calibrate)",
               "fingers": self.n_fingers, "reference_ppi": self.reference_ppi,
               "views": [v.summary() for v in self.views]}
        return Rig(name, views, self.photo_pattern, cal)


def _images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())


def pair_photos(photos: str | Path, references: str | Path,
                photo_pattern: str = DS1_PHOTO_PATTERN,
                reference_pattern: str = DS1_REFERENCE_PATTERN,
                other_capture: bool = True) -> list[PhotoPair]:
    """Pair every photo under ``photos`` with the references of its finger under ``references``.

    File stems are read with the patterns' named groups ``finger``, ``capture`` and (photos)
    ``view``. With ``other_capture`` only references of another capture than the photo's are
    used (an independent acquisition, as a user's database holds). Photos with no reference are
    left out.
    """
    photos, references = Path(photos), Path(references)
    for d in (photos, references):
        if not d.is_dir():
            raise InputNotFoundError("not a folder", d)
    pr, rr = re.compile(photo_pattern), re.compile(reference_pattern)
    refs: dict[str, list[tuple[str, Path]]] = {}
    for p in _images(references):
        m = rr.search(p.stem)
        if m:
            refs.setdefault(m.group("finger"), []).append((m.group("capture"), p))
    out = []
    for p in _images(photos):
        m = pr.search(p.stem)
        if not m or m.group("finger") not in refs:
            continue
        cap = m.group("capture")
        chosen = tuple(r for c, r in refs[m.group("finger")] if not (other_capture and c == cap))
        if chosen:
            out.append(PhotoPair(p, m.group("finger"), m.group("view"), cap, chosen))
    if not out:
        raise InputNotFoundError(f"no photo under {photos} pairs with a reference under {references} "
                                 f"(patterns {photo_pattern!r} / {reference_pattern!r})", photos)
    return out


def print_at_ppi(image: np.ndarray, input_ppi: float, base: PreprocessConfig | None = None
                 ) -> tuple[np.ndarray, np.ndarray, object]:
    """(print, mask, Preprocessed): the raw (not unwarped) 500 ppi print of ``image`` assumed to
    sample the finger at ``input_ppi``."""
    import cv2

    from .preprocess import preprocess
    from .units import PIXEL_MM, PRINT_PIXEL_MM

    prep = preprocess(image, dataclasses.replace(base or PreprocessConfig(), input_ppi=float(input_ppi)))
    f = PIXEL_MM / PRINT_PIXEL_MM
    img = cv2.resize(prep.image, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    mask = cv2.resize(prep.mask.astype(np.uint8), (img.shape[1], img.shape[0]),
                      interpolation=cv2.INTER_NEAREST).astype(bool)
    return img, mask, prep


def _tip_direction(yaws: Sequence[float]) -> str:
    """The direction most photos' fingertips point in (yaw: deg CCW from up)."""
    names = {0: "up", 1: "left", 2: "down", 3: "right"}
    votes = [names[int(np.round(np.remainder(y, 360.0) / 90.0)) % 4] for y in yaws if np.isfinite(y)]
    return max(set(votes), key=votes.count) if votes else "auto"


def _smooth(curve: np.ndarray) -> np.ndarray:
    """3-point moving average along the last axis (ends: 2-point)."""
    padded = np.concatenate([curve[..., :1], curve, curve[..., -1:]], axis=-1)
    return (padded[..., :-2] + padded[..., 1:-1] + padded[..., 2:]) / 3.0


def _peak(grid: np.ndarray, curve: np.ndarray) -> float:
    """Grid value at the maximum of ``curve`` (smoothed), refined by a parabola in log ppi."""
    s = _smooth(curve)
    k = int(np.argmax(s))
    x = np.log(grid)
    if 0 < k < len(grid) - 1:
        y0, y1, y2 = s[k - 1], s[k], s[k + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            off = 0.5 * (y0 - y2) / den
            return float(np.exp(x[k] + np.clip(off, -1, 1) * (x[k + 1] - x[k])))
    return float(grid[k])


def calibrate(pairs: Sequence[PhotoPair], reference_ppi: float = 500.0, span: float = 0.25,
              step: float = 0.02, roll_grid: Sequence[float] | None = None,
              front_view: str | None = None, bootstrap: int = 500, seed: int = 0,
              config: PipelineConfig | None = None, photo_pattern: str = DS1_PHOTO_PATTERN,
              log: Callable[[str], None] | None = None) -> Calibration:
    """Calibrate each view of ``pairs`` (see the module doc).

    The ppi grid spans ``span`` either side of the median ppi the period rule implies on the
    view's photos, in steps of ``step`` (log). ``roll_grid`` (deg; None = no roll sweep) is swept
    with the rotate method for every view but ``front_view`` (default: the view with the
    highest median genuine score), which gets roll 0. ``photo_pattern`` (the one the pairs were
    made with) becomes the rig's ``view_pattern``.
    """
    import cv2

    from .evaluation import matching
    from .evaluation.protocols import Sample
    from .evaluation.verification import contact_print
    from .io import read_image

    config = config or PipelineConfig()
    log = log or (lambda _m: None)
    ref_templates: dict[Path, matching.Template] = {}
    for p in sorted({r for pr in pairs for r in pr.references}):
        out = contact_print(Sample(p.stem, str(p), "", 0, "", "contact"), 500.0 / reference_ppi)
        ref_templates[p] = matching.extract(out.image, mask=out.mask)
    views = sorted({p.view for p in pairs}, key=lambda v: (len(v), v))
    result: list[ViewCalibration] = []
    rng = np.random.default_rng(seed)
    for view in views:
        vp = [p for p in pairs if p.view == view]
        images = {p.photo: read_image(p.photo) for p in vp}
        from .preprocess import preprocess

        implied, yaws = [], []
        for p in vp:
            try:
                prep = preprocess(images[p.photo], dataclasses.replace(config.preprocess, input_ppi=None,
                                                                       fixed_scale=None))
                implied.append(prep.input_ppi)
                yaws.append(prep.yaw_deg)
            except Finger3DError as err:
                log(f"{p.photo}: {err}")
        if not implied:
            continue
        centre = float(np.median(implied))
        n = int(np.ceil(np.log((1 + span) / (1 - span)) / step)) + 1
        grid = centre * np.exp(np.linspace(np.log(1 - span), np.log(1 + span), n))
        scores = np.zeros((len(vp), n, max(len(p.references) for p in vp)))
        scores[:] = np.nan
        for i, p in enumerate(vp):
            try:   # one print at the grid's lowest ppi (the largest), shrunk for the others
                big, bmask, _ = print_at_ppi(images[p.photo], grid[0], config.preprocess)
            except Finger3DError as err:
                log(f"{p.photo}: {err}")
                continue
            for j, ppi in enumerate(grid):
                f = grid[0] / ppi
                img = cv2.resize(big, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
                m = cv2.resize(bmask.astype(np.uint8), (img.shape[1], img.shape[0]),
                               interpolation=cv2.INTER_NEAREST).astype(bool)
                t = matching.extract(img, mask=m)
                for k, r in enumerate(p.references):
                    scores[i, j, k] = matching.compare(t, ref_templates[r])
            log(f"view {view}: {p.photo.name} best {grid[int(np.nanargmax(np.nanmean(scores[i], 1)))]:.0f} ppi")
        pair_scores = scores.transpose(0, 2, 1).reshape(-1, n)          # (photo x ref, grid)
        pair_finger = np.repeat([p.finger for p in vp], scores.shape[2])
        ok = np.isfinite(pair_scores).all(1)
        pair_scores, pair_finger = pair_scores[ok], pair_finger[ok]
        curve = np.median(pair_scores, 0)
        best = _peak(grid, curve)
        fingers = sorted(set(pair_finger))
        boots = []
        for _ in range(bootstrap):
            pick = rng.choice(len(fingers), len(fingers), replace=True)
            rows = np.concatenate([np.flatnonzero(pair_finger == fingers[q]) for q in pick])
            boots.append(_peak(grid, np.median(pair_scores[rows], 0)))
        per_finger = {str(f): _peak(grid, pair_scores[pair_finger == f].mean(0)) for f in fingers}
        shapes = [images[p.photo].shape[:2] for p in vp]
        rows, cols = max(set(shapes), key=shapes.count)      # the rig's usual photo size
        size = (int(cols), int(rows))
        result.append(ViewCalibration(
            view, best, (float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))),
            per_finger, float(np.interp(np.log(best), np.log(grid), _smooth(curve))), centre, grid,
            curve, size, _tip_direction(yaws)))
        log(f"view {view}: {best:.1f} ppi (95% {result[-1].interval[0]:.1f}-{result[-1].interval[1]:.1f}), "
            f"median genuine {result[-1].median_genuine:.1f}; the period rule implies {centre:.1f}")
    if not result:
        raise Finger3DError("no photo could be calibrated (every one failed preprocessing)")
    if roll_grid is not None:
        _sweep_roll(result, pairs, ref_templates, roll_grid, front_view, config, log)
    return Calibration(result, len({p.finger for p in pairs}), float(reference_ppi), photo_pattern)


def _sweep_roll(result: list[ViewCalibration], pairs: Sequence[PhotoPair], ref_templates: dict,
                roll_grid: Sequence[float], front_view: str | None, config: PipelineConfig,
                log: Callable[[str], None]) -> None:
    """Fill ``roll_deg`` / ``roll_curve`` of each side view: the roll that maximises the median
    genuine score of the rotate method at the calibrated ppi (front view: 0)."""
    from .evaluation import matching
    from .pipeline import reconstruct

    front = front_view or max(result, key=lambda v: v.median_genuine).view
    for vc in result:
        if vc.view == front:
            vc.roll_deg = 0.0
            continue
        per_roll: dict[float, list[int]] = {float(r): [] for r in roll_grid}
        base = dataclasses.replace(config, preprocess=dataclasses.replace(
            config.preprocess, input_ppi=vc.input_ppi,
            tip_direction=vc.tip_direction if vc.tip_direction != "auto" else config.preprocess.tip_direction))
        for p in (p for p in pairs if p.view == vc.view):
            try:
                rec = reconstruct(str(p.photo), base)
            except Finger3DError as err:
                log(f"{p.photo}: {err}")
                continue
            for r in per_roll:
                cfg = dataclasses.replace(base, unwarp=dataclasses.replace(base.unwarp, roll_deg=r))
                u = rec.rerun(cfg).unwarp("rotate")
                t = matching.extract(u.image, mask=u.mask)
                per_roll[r] += [matching.compare(t, ref_templates[q]) for q in p.references]
        vc.roll_curve = {r: float(np.median(s)) for r, s in per_roll.items() if s}
        if vc.roll_curve:
            vc.roll_deg = max(vc.roll_curve, key=vc.roll_curve.get)
            log(f"view {vc.view}: roll {vc.roll_deg:g} deg (median genuine "
                f"{vc.roll_curve[vc.roll_deg]:.1f}; at 0: {vc.roll_curve.get(0.0, float('nan')):.1f})")
