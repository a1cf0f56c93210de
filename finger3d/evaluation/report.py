"""Figures and the Markdown report of the evaluation (``finger3d report``).

- :func:`plot_roc_det` — ROC (TMR vs FMR) and DET (FNMR vs FMR) of every column of an
  :class:`~finger3d.evaluation.verification.EerTable` row, log FMR axis, PNG + SVG.
- :func:`plot_increase` — histograms of the increase of mated minutiae pairs and of scores
  after unwarping (paper figures), PNG + SVG.
- :func:`plot_gallery` — raw photo, unwarps, depth and depth-error maps of a few samples.
- :func:`markdown_table` — an EER table with the paper's numbers side by side.
- :func:`run_report` — everything above at a size that fits in ~20 min on 2 cores (``full``
  for the larger run through Dask), written to ``OUT/report.md``.
"""
from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from . import metrics

# ---------------------------------------------------------------------------- paper numbers (%)
PAPER_CL_C = {"front": {"raw": 4.00, "unwarp": 3.59, "rotate": 4.00, "rotate+unwarp": 3.59},
              "right": {"raw": 19.31, "unwarp": 17.07, "rotate": 17.84, "rotate+unwarp": 16.47},
              "left": {"raw": 21.67, "unwarp": 18.70, "rotate": 20.31, "rotate+unwarp": 16.01},
              "all": {"raw": 15.79, "unwarp": 14.03, "rotate": 14.98, "rotate+unwarp": 12.72}}
_CLCL = {"front-front": (8.12, 6.88, 8.12, 6.88), "front-right": (16.58, 13.38, 12.92, 9.79),
         "front-left": (19.55, 16.75, 14.53, 11.63), "right-front": (16.28, 13.12, 12.98, 10.13),
         "right-right": (12.75, 10.97, 10.50, 9.27), "right-left": (44.03, 38.27, 32.35, 25.67),
         "left-front": (18.69, 16.73, 14.60, 11.18), "left-right": (43.93, 37.13, 31.60, 25.94),
         "left-left": (9.99, 8.80, 8.92, 8.42), "all": (23.95, 20.18, 17.74, 14.12)}
PAPER_CL_CL = {k: dict(zip(("raw", "unwarp", "rotate", "rotate+unwarp"), v)) for k, v in _CLCL.items()}
PAPER_CL2C = {"CL-C": {"raw": 6.45, "unwarp": 5.73}, "CL-CL": {"raw": 8.43, "unwarp": 6.45}}
PAPER_UNWARP = {"CL-C": {"raw": 15.79, "non-parametric": 14.43, "cylindrical (horizontal)": 16.28, "unwarp": 14.03},
                "CL-CL": {"raw": 23.95, "non-parametric": 20.53, "cylindrical (horizontal)": 22.37, "unwarp": 20.18}}
PAPER_UNWARP_SECONDS = {"raw": None, "non-parametric": 140.0, "cylindrical (horizontal)": 1.06, "unwarp": 1.07}
GOALS = {"CL-C": {"unwarp": 0.25, "rotate+unwarp": 0.45}, "CL-CL": {"unwarp": 0.30, "rotate+unwarp": 0.55}}


# ---------------------------------------------------------------------------- figures
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, stem: Path) -> list[Path]:
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for ext in ("png", "svg"):
        p = stem.with_suffix(f".{ext}")
        fig.savefig(p, dpi=130, bbox_inches="tight")
        out.append(p)
    _plt().close(fig)
    return out


def plot_roc_det(table, row: str, stem: str | os.PathLike, title: str | None = None) -> list[Path]:
    """ROC (TMR = 1 - FNMR vs FMR) and DET (FNMR vs FMR) of ``row`` of an EerTable, one curve per
    column (method), log FMR axis; EER in the legend. Writes ``stem.png`` and ``stem.svg``."""
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4.2))
    groups = table.row_groups.get(row)
    for col in table.columns:
        s = table.scored[col]
        keep = np.array([groups is None or p.group in groups for p in s.pairs], bool)
        gen = np.array([p.genuine for p in s.pairs], bool)
        r = metrics.roc(s.scores[keep & gen], s.scores[keep & ~gen])
        e = table.cells[(row, col)]
        floor = 0.5 / max(r.n_impostor, 1)
        fmr = np.maximum(r.fmr, floor)
        ax1.plot(fmr, r.tmr, drawstyle="steps-post", label=f"{col} (EER {100 * e.eer:.2f}%)")
        ax2.plot(fmr, np.maximum(r.fnmr, 0.5 / max(r.n_genuine, 1)), drawstyle="steps-post",
                 label=f"{col} (EER {100 * e.eer:.2f}%)")
    for ax in (ax1, ax2):
        ax.set_xscale("log")
        ax.set_xlabel("FMR")
        ax.grid(True, which="both", alpha=0.3)
    ax1.set_ylabel("TMR = 1 - FNMR")
    ax1.set_title("ROC")
    ax1.legend(fontsize=8, loc="lower right")
    ax2.set_yscale("log")
    ax2.set_ylabel("FNMR")
    ax2.set_title("DET")
    ax2.plot([1e-4, 1], [1e-4, 1], "k:", lw=0.8)
    g, i = table.counts[row]
    fig.suptitle(f"{title or table.title} — {row} ({g} genuine, {i} impostor)", fontsize=10)
    return _save(fig, Path(stem))


def plot_increase(increases: Mapping[str, Any], stem: str | os.PathLike, title: str) -> list[Path]:
    """Histograms of the increase of mated minutiae pairs (left) and of bozorth3 scores (right)
    after unwarping, per genuine pair; ``increases`` maps a panel name (e.g. 'CL-C') to a
    :class:`~finger3d.evaluation.verification.Increase`."""
    plt = _plt()
    names = list(increases)
    fig, axes = plt.subplots(len(names), 2, figsize=(10, 3.2 * len(names)), squeeze=False)
    for row, name in enumerate(names):
        inc = increases[name]
        for col, (vals, what) in enumerate(((inc.mated_delta, "mated minutiae pairs"),
                                            (inc.score_delta, "bozorth3 score"))):
            ax = axes[row, col]
            if vals.size:
                lo, hi = np.floor(vals.min()), np.ceil(vals.max())
                step = max(1.0, np.ceil((hi - lo + 1) / 40))
                ax.hist(vals, bins=np.arange(lo - 0.5, hi + step + 0.5, step), color="C0" if col == 0 else "C1")
                ax.axvline(0, color="k", lw=0.8)
                ax.set_title(f"{name}: increase of {what}\nmean {vals.mean():+.1f}, "
                             f"increased in {100 * np.mean(vals > 0):.0f}% of {vals.size} genuine pairs",
                             fontsize=9)
            ax.set_xlabel(f"{inc.method} minus raw")
            ax.set_ylabel("genuine pairs")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, Path(stem))


def plot_gallery(items: Sequence[Mapping[str, np.ndarray]], stem: str | os.PathLike, title: str = "") -> list[Path]:
    """One row per sample, one panel per named image (grey images, maps with a colour bar).
    Keys starting with 'depth' or 'error' are shown as colour maps (mm)."""
    plt = _plt()
    cols = max(len(it) for it in items)
    fig, axes = plt.subplots(len(items), cols, figsize=(2.6 * cols, 2.9 * len(items)), squeeze=False)
    for r, it in enumerate(items):
        for c in range(cols):
            ax = axes[r, c]
            ax.axis("off")
            if c >= len(it):
                continue
            name, img = list(it.items())[c]
            if name.startswith(("depth", "error")):
                h = ax.imshow(img, cmap="viridis" if name.startswith("depth") else "magma")
                fig.colorbar(h, ax=ax, fraction=0.046, pad=0.02, label="mm")
            else:
                ax.imshow(img, cmap="gray", vmin=0, vmax=1 if np.nanmax(img) <= 1 else 255)
            ax.set_title(name, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, Path(stem))


# ---------------------------------------------------------------------------- markdown
def _pct(x: float | None) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{100 * x:.2f}"


def markdown_table(table, paper: Mapping[str, Mapping[str, float]] | None = None,
                   paper_label: str = "paper") -> str:
    """EER (%) table; with ``paper``, each cell reads ``ours (paper)``. Row counts appended."""
    head = "| " + " | ".join(["row"] + table.columns + ["genuine / impostor"]) + " |"
    sep = "|" + "---|" * (len(table.columns) + 2)
    lines = [head, sep]
    for r in table.rows:
        cells = []
        for c in table.columns:
            v = _pct(table.value(r, c))
            ref = None if paper is None else paper.get(r, {}).get(c.split(" [")[0])
            cells.append(v if ref is None else f"{v} ({ref:.2f})")
        g, i = table.counts[r]
        lines.append("| " + " | ".join([r] + cells + [f"{g} / {i}"]) + " |")
    if paper is not None:
        lines.append(f"\nEER in %; in brackets: {paper_label}.")
    return "\n".join(lines)


def reductions(table, row: str = "all", baseline: str = "raw") -> dict[str, float]:
    """Relative EER reduction of every column against ``baseline`` on ``row``."""
    base = table.value(row, baseline)
    return {c: metrics.relative_reduction(base, table.value(row, c)) for c in table.columns if c != baseline}


def versions() -> dict[str, str]:
    """Versions of Python, finger3d and the libraries that make the numbers."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for mod in ("finger3d", "numpy", "scipy", "cv2", "skimage", "torch", "nbis", "dask", "distributed",
                "matplotlib"):
        try:
            m = __import__(mod)
            out[mod] = str(getattr(m, "__version__", "?"))
        except Exception:  # noqa: BLE001
            out[mod] = "not installed"
    try:
        from importlib.metadata import version
        out["nbis-py"] = version("nbis-py")
    except Exception:  # noqa: BLE001
        pass
    return out


def ds1_markdown(res) -> str:
    """Tables of the real ds1 experiment: EER, median genuine score, impostor distribution."""
    t = res.table
    lines = [markdown_table(t), "", "Median genuine bozorth3 score:", "",
             "| row | " + " | ".join(t.columns) + " |", "|" + "---|" * (len(t.columns) + 1)]
    for r in t.rows:
        lines.append(f"| {r} | " + " | ".join(f"{res.median_genuine[r][c]:.1f}" for c in t.columns) + " |")
    lines += ["", "Impostor scores (median / 95th percentile / max):", "",
              "| row | " + " | ".join(t.columns) + " |", "|" + "---|" * (len(t.columns) + 1)]
    for r in t.rows:
        lines.append(f"| {r} | " + " | ".join(
            "{median:.0f} / {p95:.0f} / {max:.0f}".format(**res.impostor[r][c]) for c in t.columns) + " |")
    return "\n".join(lines)
