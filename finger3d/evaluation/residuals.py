"""Residual distortion of every unwarp against a contact (device) print, per finger.

For each ds1 front photo (view 0) and each unwarp method: the print compared with the device
print of the finger's *other* capture (:func:`finger3d.evaluation.compare.compare_prints`, one
ridge polarity per photo as in the app): the NBIS score and the residual distortion after the
similarity alignment (RMS and 90th percentile, mm), over each print's own overlap with the
device print and over the intersection of all the methods' overlaps (the same skin for every
method: the prints cover different areas, and the raw print's smaller, central overlap is the
least distorted part of any print). Used by ``finger3d report`` and ``tools/ds1_residual.py``.
"""
from __future__ import annotations

import os
import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..units import PRINT_PIXEL_MM

METHODS = ("cylindrical", "raw", "ellipsoidal", "nonparametric", "rotate", "rotate+unwarp")


@dataclass
class ResidualTable:
    """Per finger (``rows``: photo, reference, per method score / rms_mm / p90_mm / overlap_mm2 /
    rms_common_mm, and which method has the lowest RMS) and the medians over fingers."""

    methods: tuple[str, ...]
    rows: list[dict[str, Any]] = field(default_factory=list)

    def medians(self) -> dict[str, dict[str, float]]:
        def med(method: str, key: str) -> float:
            vals = [r[method][key] for r in self.rows if r[method][key] is not None]
            return float(statistics.median(vals)) if vals else float("nan")
        return {m: {k: med(m, k) for k in ("score", "rms_mm", "rms_common_mm", "p90_mm", "overlap_mm2")}
                for m in self.methods}

    def agreement(self, common: bool = False) -> tuple[int, int]:
        """(fingers whose lowest-RMS method has the highest score, fingers)."""
        key = "lowest_common_rms_is_highest_score" if common else "lowest_rms_is_highest_score"
        return sum(bool(r.get(key)) for r in self.rows), len(self.rows)

    def to_dict(self) -> dict[str, Any]:
        return {"fingers": self.rows, "medians": self.medians(),
                "lowest_rms_is_highest_score": "%d of %d" % self.agreement(),
                "lowest_common_rms_is_highest_score": "%d of %d" % self.agreement(common=True)}

    def markdown(self) -> str:
        """The medians per method and the agreement counts, as a Markdown table and a line."""
        lines = ["| unwarp | median NBIS | RMS mm | RMS, common area mm | p90 mm | overlap mm² |",
                 "|---|---|---|---|---|---|"]
        for m, v in self.medians().items():
            lines.append(f"| {m} | {v['score']:g} | {v['rms_mm']:.3f} | {v['rms_common_mm']:.3f} | "
                         f"{v['p90_mm']:.3f} | {v['overlap_mm2']:.0f} |")
        own, n = self.agreement()
        common, _ = self.agreement(common=True)
        lines += ["", f"The unwarp with the lowest residual RMS is the one with the highest score on "
                      f"{own} of {n} fingers ({common} of {n} over the common area)."]
        return "\n".join(lines)


def finger_residuals(rec, reference: str | os.PathLike | np.ndarray,
                     methods: Sequence[str] = METHODS) -> dict[str, Any]:
    """One finger's row: every method of ``rec`` (a :class:`finger3d.Reconstruction`) against
    ``reference`` (a 500 ppi contact print), the first method's polarity given to the others."""
    from .compare import compare_prints, found_polarity, prepare_reference

    prepared, polarity = prepare_reference(reference), "auto"
    comparisons = {}
    for method in methods:
        res = rec.unwarp(method)
        c = comparisons[method] = compare_prints(res.image, prepared, print_mask=res.mask, polarity=polarity)
        if polarity == "auto":
            polarity = found_polarity(c) or "auto"
    common = np.logical_and.reduce([c.overlap for c in comparisons.values()])
    row: dict[str, Any] = {"common_overlap_mm2": round(float(common.sum()) * PRINT_PIXEL_MM ** 2, 1)}
    for method, c in comparisons.items():
        row[method] = {"score": int(c.score), "rms_mm": round(float(c.residual_rms_mm), 4),
                       "p90_mm": round(float(c.residual_p90_mm), 4), "overlap_mm2": round(c.overlap_mm2, 1),
                       "rms_common_mm": round(float(np.sqrt(np.nanmean(c.residual_mm[common] ** 2))), 4)
                       if common.sum() > 100 else None}
    best = max(row[m]["score"] for m in methods)
    lowest = min(methods, key=lambda m: row[m]["rms_mm"])
    row["lowest_rms"], row["lowest_rms_is_highest_score"] = lowest, row[lowest]["score"] == best
    if row[methods[0]]["rms_common_mm"] is not None:
        low_c = min(methods, key=lambda m: row[m]["rms_common_mm"])
        row["lowest_common_rms"] = low_c
        row["lowest_common_rms_is_highest_score"] = row[low_c]["score"] == best
    return row


def ds1_residuals(root: str | os.PathLike | None = None, rig: Any = "ds1",
                  methods: Sequence[str] = METHODS, config=None, log=None) -> ResidualTable:
    """:func:`finger_residuals` of every ds1 front photo of ``root`` (``raw/*_*_*_0.png``, the
    device prints in ``sire/``; default the shipped half-size set) at the ``rig``'s scale."""
    import finger3d

    from .verification import DS1_ROOT

    root = Path(root) if root is not None else DS1_ROOT
    table = ResidualTable(tuple(methods))
    for photo in sorted((root / "raw").glob("*_*_*_0.png")):
        subject, finger, _capture, _view = photo.stem.split("_")
        ref = root / "sire" / f"SIRE-{subject}_{finger}_2.png"
        if not ref.is_file():
            continue
        rec = finger3d.reconstruct(photo, config, rig=rig)
        row = {"photo": photo.name, "reference": ref.name, **finger_residuals(rec, ref, methods)}
        table.rows.append(row)
        if log is not None:
            log(photo.name + " " + " ".join(f"{m} {row[m]['score']}/{row[m]['rms_mm']:.3f}" for m in methods)
                + f" | lowest RMS: {row['lowest_rms']} ({row['lowest_rms_is_highest_score']})")
    return table
