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


# ---------------------------------------------------------------------------- the report
@dataclass
class ReportConfig:
    """What ``finger3d report`` runs. Defaults fit ~20 min on 2 cores; ``full`` is larger."""

    out: Path
    n_unsw: int = 10                 # fingers of the UNSW-like set (x 3 poses x 2 captures + contact)
    n_cl2c: int = 5                  # fingers of the CL2C-like set (x 6 captures + 6 contact)
    workers: int = 2                 # Dask local worker processes (0: serial)
    scheduler: str | None = None
    data_dir: Path | None = None     # where the synthetic sets live (default OUT/data)
    sources: tuple[str, ...] = ("pipeline", "oracle", "truth-uv")
    skip: tuple[str, ...] = ()       # any of fvc, unsw, unwarp, cl2c, ds1, recon, gallery
    recon_limit: int = 24            # captures for the reconstruction table
    increase_pairs: int = 400        # genuine pairs for the increase histograms
    command_line: str = ""

    @classmethod
    def full_size(cls, out: Path, **kw) -> "ReportConfig":
        kw.setdefault("n_unsw", 60)
        kw.setdefault("n_cl2c", 30)
        kw.setdefault("recon_limit", 200)
        kw.setdefault("increase_pairs", 2000)
        return cls(out=out, **kw)


@dataclass
class _Section:
    title: str
    body: list[str] = field(default_factory=list)

    def add(self, *lines: str) -> None:
        self.body.extend(lines)


def pipeline_available(config=None) -> tuple[bool, str]:
    """(True, '') if ``finger3d.reconstruct`` can run here (weights load), else (False, why)."""
    try:
        from ..config import PipelineConfig
        from ..pipeline import get_estimator
        get_estimator((config or PipelineConfig()).network)
        return True, ""
    except Exception as exc:  # noqa: BLE001 - reported, not raised
        return False, f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}"


def _fig(md: _Section, paths: list[Path], out: Path, caption: str) -> None:
    png = [p for p in paths if p.suffix == ".png"][0]
    svg = [p for p in paths if p.suffix == ".svg"][0]
    md.add(f"![{caption}]({png.relative_to(out).as_posix()})", "",
           f"*{caption}* ([SVG]({svg.relative_to(out).as_posix()}))", "")


def _goal_lines(cl_c, cl_cl) -> list[str]:
    lines = ["| experiment | method | raw EER % | method EER % | relative reduction | goal | met |",
             "|---|---|---|---|---|---|---|"]
    for name, t in (("CL-C", cl_c), ("CL-CL", cl_cl)):
        for m, goal in GOALS[name].items():
            if m not in t.columns:
                continue
            raw, v = t.value("all", "raw"), t.value("all", m)
            red = metrics.relative_reduction(raw, v)
            lines.append(f"| {name} all poses | {m} | {100 * raw:.2f} | {100 * v:.2f} | {100 * red:.0f}% "
                         f"| >= {100 * goal:.0f}% | {'yes' if red >= goal else 'NO'} |")
    return lines


def run_report(cfg: ReportConfig, log: Callable[[str], None] = print) -> Path:
    """Run every experiment and write ``cfg.out/report.md`` (+ figures, CSV, JSON)."""
    from ..io import check_writable_dir, write_bytes_atomic, write_json_atomic
    from . import protocols as P
    from . import verification as V

    out = check_writable_dir(cfg.out)
    figs = out / "figures"
    data = Path(cfg.data_dir) if cfg.data_dir else out / "data"
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    sections: list[_Section] = []
    numbers: dict[str, Any] = {}

    ok_pipe, why = pipeline_available()
    sources: dict[str, Any] = {}
    if "pipeline" in cfg.sources:
        if ok_pipe:
            sources["pipeline"] = V.PipelineSource()
        else:
            log(f"pipeline unavailable ({why}); its rows are skipped")
    if "oracle" in cfg.sources:
        sources["oracle"] = V.OracleSource()

    with V.Runner(cfg.workers, cfg.scheduler) as runner:
        # ------------------------------------------------------------------ FVC
        if "fvc" not in cfg.skip:
            t0 = time.perf_counter()
            r = V.fvc_validation()
            g, i = r.scored.select()
            numbers["fvc"] = {"eer": r.eer.eer, "low": r.eer.low, "high": r.eer.high,
                              "genuine": int(g.size), "impostor": int(i.size)}
            s = _Section("Matcher validation: NBIS on FVC2002 DB2_B")
            s.add(f"FVC protocol on `assets/real/fvc2002_db2b` (80 images rescaled 569 -> 500 ppi; "
                  f"{g.size} genuine, {i.size} impostor comparisons): **EER {r.eer.percent:.2f}%** "
                  f"(FVC interval {100 * r.eer.low:.2f}-{100 * r.eer.high:.2f}%, threshold "
                  f"{r.eer.threshold:.1f}). Expected: about 2% (test pins 1-3%).", "")
            V.save_scores(out / "fvc_scores.csv", V.eer_table("FVC2002 DB2_B", {"bozorth3": r.scored},
                                                              {"all": None}))
            sections.append(s)
            timings["fvc"] = time.perf_counter() - t0
            log(f"FVC EER {r.eer.percent:.2f}%")

        # ------------------------------------------------------------------ synthetic sets
        need_unsw = any(k not in cfg.skip for k in ("unsw", "unwarp", "recon", "gallery"))
        unsw_samples = cl2c_samples = None
        if need_unsw:
            t0 = time.perf_counter()
            unsw_samples = P.make_synthetic_set(data / f"unsw_{cfg.n_unsw}", P.UNSW_LAYOUT, cfg.n_unsw, runner)
            timings["synth unsw"] = time.perf_counter() - t0
            log(f"UNSW-like set: {len(unsw_samples)} images in {timings['synth unsw']:.0f} s")
        if "cl2c" not in cfg.skip:
            t0 = time.perf_counter()
            cl2c_samples = P.make_synthetic_set(data / f"cl2c_{cfg.n_cl2c}", P.CL2C_LAYOUT, cfg.n_cl2c, runner)
            timings["synth cl2c"] = time.perf_counter() - t0
            log(f"CL2C-like set: {len(cl2c_samples)} images in {timings['synth cl2c']:.0f} s")

        # ------------------------------------------------------------------ UNSW-like
        unsw_tables: dict[str, Any] = {}
        unsw_templates: dict[str, Any] = {}
        if unsw_samples is not None and ("unsw" not in cfg.skip or "unwarp" not in cfg.skip):
            methods = tuple(dict.fromkeys(V.MATCHING_METHODS + (() if "unwarp" in cfg.skip else V.UNWARP_METHODS)))
            all_srcs = dict(sources)
            if "truth-uv" in cfg.sources:
                all_srcs["truth-uv"] = V.TruthUvSource()
            for name, src in all_srcs.items():
                t0 = time.perf_counter()
                ms = ("raw", "exact") if name == "truth-uv" else methods
                tp = V.build_templates(unsw_samples, src, ms, runner, progress=log)
                unsw_templates[name] = tp
                timings[f"templates unsw {name}"] = time.perf_counter() - t0
                if tp.errors:
                    log(f"{name}: {len(tp.errors)} samples failed, e.g. {next(iter(tp.errors.items()))}")

            s = _Section("Matching on the UNSW-like synthetic set (paper Tables of CL-C and CL-CL EER)")
            n_cl = sum(1 for x in unsw_samples if x.kind == "contactless")
            s.add(f"{cfg.n_unsw} synthetic fingers (`finger3d.synth`, dataset seed {P.UNSW_SEED}) x 3 poses "
                  f"(front, right +45 deg, left -45 deg) x 2 captures = {n_cl} contactless photos, plus one "
                  f"contact print per finger. Pair lists: `unsw_<source>_cl_c_scores.csv`, "
                  f"`unsw_<source>_cl_cl_scores.csv` (every pair with every method's score). "
                  f"CL-C: first capture of each pose vs the contact print of every finger; CL-CL: "
                  f"second capture (probe) vs first capture (reference) of every finger and pose, rows "
                  f"'probe pose-reference pose'. Rotation of the rotate methods: the roll estimated "
                  f"from the reconstructed shape (the paper used the known +-45 deg).", "")
            for name, tp in unsw_templates.items():
                if name == "truth-uv" or "unsw" in cfg.skip:
                    continue
                t0 = time.perf_counter()
                res = V.unsw_experiment(unsw_samples, tp, V.MATCHING_METHODS, runner)
                unsw_tables[name] = res
                timings[f"unsw {name}"] = time.perf_counter() - t0
                V.save_scores(out / f"unsw_{name}_cl_c_scores.csv", res.cl_c)
                V.save_scores(out / f"unsw_{name}_cl_cl_scores.csv", res.cl_cl)
                numbers[f"unsw_{name}"] = {"cl_c": res.cl_c.as_dict(), "cl_cl": res.cl_cl.as_dict()}
                s.add(f"### Source: {tp.label}", "", f"Contactless-contact EER (%):", "",
                      markdown_table(res.cl_c, PAPER_CL_C), "", "Contactless-contactless EER (%):", "",
                      markdown_table(res.cl_cl, PAPER_CL_CL), "", "Goals (issue 7) on this source:", "",
                      *_goal_lines(res.cl_c, res.cl_cl), "")
                for key, table in (("cl_c", res.cl_c), ("cl_cl", res.cl_cl)):
                    paths = plot_roc_det(table, "all", figs / f"unsw_{name}_{key}_all",
                                         f"{table.title}, {tp.label}")
                    _fig(s, paths, out, f"ROC and DET, {table.title}, all poses, {tp.label}")
                for row in ("right", "left"):
                    paths = plot_roc_det(res.cl_c, row, figs / f"unsw_{name}_cl_c_{row}")
                    _fig(s, paths, out, f"ROC and DET, CL-C {row} pose, {tp.label}")
                if cfg.increase_pairs:
                    incs = {"CL-C (unwarp)": V.genuine_increase(res.pairs_cl_c, tp, "ellipsoidal",
                                                                max_pairs=cfg.increase_pairs),
                            "CL-CL (unwarp)": V.genuine_increase(res.pairs_cl_cl, tp, "ellipsoidal",
                                                                 max_pairs=cfg.increase_pairs)}
                    paths = plot_increase(incs, figs / f"unsw_{name}_increase",
                                          f"Increase after unwarping (ellipsoidal vs raw), {tp.label}")
                    _fig(s, paths, out, f"Histograms of the increase of mated minutiae pairs and of "
                                        f"scores after unwarping, genuine pairs, {tp.label}")
                    numbers[f"increase_{name}"] = {k: {"mean_score": float(np.mean(v.score_delta)),
                                                       "mean_mated": float(np.mean(v.mated_delta)),
                                                       "fraction_score_up": v.fraction_increased,
                                                       "n": int(v.score_delta.size)} for k, v in incs.items()}
            if "truth-uv" in unsw_templates and "unsw" not in cfg.skip:
                res = V.unsw_experiment(unsw_samples, unsw_templates["truth-uv"], ("raw", "exact"), runner)
                V.save_scores(out / "unsw_truth-uv_cl_c_scores.csv", res.cl_c)
                V.save_scores(out / "unsw_truth-uv_cl_cl_scores.csv", res.cl_cl)
                numbers["unsw_truth-uv"] = {"cl_c": res.cl_c.as_dict(), "cl_cl": res.cl_cl.as_dict()}
                s.add("### Reference: exact unwarp from the truth `uv` map (no project code)", "",
                      "'raw' here is the photo resized to 500 ppi at the pad (no preprocessing); "
                      "'exact' resamples it into master-print coordinates. An upper bound for any "
                      "unwarping of these photos.", "", "CL-C EER (%):", "", markdown_table(res.cl_c), "",
                      "CL-CL EER (%):", "", markdown_table(res.cl_cl), "")
            sections.append(s)

        # ------------------------------------------------------------------ unwarp comparison
        if unsw_templates and "unwarp" not in cfg.skip:
            s = _Section("Comparison of unwarping algorithms (paper Table of unwarping algorithms)")
            s.add("Same UNSW-like set and pairs (all poses pooled). Time: mean unwarp time per image "
                  "(the unwarp step only, s, on this machine's shared CPU; the paper: MATLAB).", "")
            for name, tp in unsw_templates.items():
                if name == "truth-uv":
                    continue
                res = V.unwarp_comparison(unsw_samples, tp, V.UNWARP_METHODS, runner)
                V.save_scores(out / f"unwarp_{name}_scores.csv", res.table)
                numbers[f"unwarp_{name}"] = {"eer": res.table.as_dict(), "seconds": res.seconds_per_image}
                s.add(f"### Source: {tp.label}", "", markdown_table(res.table, PAPER_UNWARP), "",
                      "| time per image (s) | " + " | ".join(res.table.columns) + " |",
                      "|" + "---|" * (len(res.table.columns) + 1),
                      "| ours | " + " | ".join(f"{res.seconds_per_image[c]:.2f}" for c in res.table.columns) + " |",
                      "| paper | " + " | ".join("–" if PAPER_UNWARP_SECONDS.get(c) is None
                                                 else f"{PAPER_UNWARP_SECONDS[c]:.2f}" for c in res.table.columns)
                      + " |", "")
                for row in ("CL-C", "CL-CL"):
                    paths = plot_roc_det(res.table, row, figs / f"unwarp_{name}_{row}")
                    _fig(s, paths, out, f"ROC and DET by unwarping algorithm, {row}, {tp.label}")
            sections.append(s)

        # ------------------------------------------------------------------ CL2C-like
        if cl2c_samples is not None:
            t0 = time.perf_counter()
            s = _Section("Matching on the PolyU-CL2C-like synthetic set (paper Table of CL2C EER)")
            s.add(f"{cfg.n_cl2c} fingers (dataset seed {P.CL2C_SEED}) x 6 front captures + 6 contact "
                  f"prints. CL-C: every capture vs every contact print; CL-CL: every unordered pair "
                  f"of captures.", "")
            for name, src in sources.items():
                tp = V.build_templates(cl2c_samples, src, ("raw", "ellipsoidal"), runner, progress=log)
                res = V.cl2c_experiment(cl2c_samples, tp, ("raw", "ellipsoidal"), runner)
                V.save_scores(out / f"cl2c_{name}_scores.csv", res.table)
                numbers[f"cl2c_{name}"] = res.table.as_dict()
                s.add(f"### Source: {tp.label}", "", markdown_table(res.table, PAPER_CL2C), "")
                for row in ("CL-C", "CL-CL"):
                    paths = plot_roc_det(res.table, row, figs / f"cl2c_{name}_{row}")
                    _fig(s, paths, out, f"ROC and DET, CL2C-like {row}, {tp.label}")
            sections.append(s)
            timings["cl2c"] = time.perf_counter() - t0

        # ------------------------------------------------------------------ real ds1
        if "ds1" not in cfg.skip:
            s = _Section("Real data: ds1 raw views vs the device's unwrapped print of the other capture")
            if "pipeline" in sources:
                t0 = time.perf_counter()
                methods = V.MATCHING_METHODS + ("cylindrical",)
                res = V.ds1_experiment(V.PipelineSource(contact_scale=V.DS1_SIRE_SCALE), V.DS1_ROOT,
                                       methods, runner)
                V.save_scores(out / "ds1_scores.csv", res.table)
                numbers["ds1"] = {"eer": res.table.as_dict(), "median_genuine": res.median_genuine,
                                  "impostor": res.impostor, "errors": res.templates.errors}
                s.add(f"{len({p.probe for p in res.pairs})} raw views (views 0 front, 1 and 2 sides; "
                      f"capture 1, downsampled by 2 in assets) of 9 fingers vs the SIRE print of capture 2 "
                      f"of every finger, SIRE prints resized by 10/9.1 once for the set. "
                      f"Failed samples (score 0): {len(res.templates.errors)}.", "", ds1_markdown(res), "")
                up = {c: res.median_genuine["all"][c] > res.median_genuine["all"]["raw"]
                      for c in res.table.columns if c != "raw"}
                s.add("Unwarping raises the median genuine score over raw: " +
                      ", ".join(f"{c}: {'yes' if v else 'NO'}" for c, v in up.items()), "")
                paths = plot_roc_det(res.table, "all", figs / "ds1_all")
                _fig(s, paths, out, "ROC and DET, real ds1, all views")
                timings["ds1"] = time.perf_counter() - t0
            else:
                s.add(f"Not run: the pipeline is unavailable here ({why}). The ds1 photos have no "
                      f"ground truth, so there is no oracle row.", "")
            sections.append(s)

    # ---------------------------------------------------------------------- reconstruction table
    if "recon" not in cfg.skip and unsw_samples is not None:
        s = _Section("Reconstruction accuracy (network module's `finger3d.evaluation.reconstruction`)")
        try:
            from . import reconstruction as R
            t0 = time.perf_counter()
            methods = R.default_methods() if ok_pipe else [m for m in R.default_methods() if m.kind != "network"]
            results = R.evaluate_folder(data / f"unsw_{cfg.n_unsw}", methods, limit=cfg.recon_limit, progress=False,
                                        log=log)
            R.write_csv(results, out / "reconstruction.csv")
            s.add(f"On the first {cfg.recon_limit} captures of the UNSW-like set"
                  + ("" if ok_pipe else " (network unavailable: baselines only)") + ":", "",
                  "```", R.format_table(results), "```", "")
            timings["recon"] = time.perf_counter() - t0
        except ImportError:
            s.add("`finger3d.evaluation.reconstruction` is not installed here.", "")
        except Exception as exc:  # noqa: BLE001 - the report goes on
            s.add(f"Failed: {type(exc).__name__}: {exc}", "")
        sections.append(s)

    # ---------------------------------------------------------------------- gallery
    if "gallery" not in cfg.skip and unsw_samples is not None:
        s = _Section("Sample gallery")
        try:
            items = gallery_items(unsw_samples, "pipeline" if "pipeline" in sources else "oracle")
            paths = plot_gallery(items, figs / "gallery", "raw photo, prints by method, depth, depth error")
            _fig(s, paths, out, "Gallery: a front and a side capture")
        except Exception as exc:  # noqa: BLE001
            s.add(f"Failed: {type(exc).__name__}: {exc}", "")
        sections.append(s)

    total = time.perf_counter() - t_start
    write_json_atomic(out / "numbers.json", {"numbers": numbers, "timings_s": timings, "total_s": total})
    md = [f"# finger3d evaluation report", "",
          f"Command: `{cfg.command_line or 'finger3d report'}`  ", f"Total time: {total:.0f} s  ",
          f"Pipeline (network) available: {'yes' if ok_pipe else 'no — ' + why}", "",
          "Scores are NBIS bozorth3 (mindtct minutiae) through `finger3d.evaluation.matching`; the paper "
          "used VeriFinger 12, so absolute EERs differ; the comparisons within a table are what "
          "carry over. EERs are linear interpolations of the ROC polyline (FVC interval in the JSON). "
          "Paper numbers are in brackets. With few fingers each EER moves in steps of 1/genuine "
          "count: read small differences with care.", ""]
    for s in sections:
        md += [f"## {s.title}", "", *s.body]
    md += ["## Versions", "", "| package | version |", "|---|---|",
           *[f"| {k} | {v} |" for k, v in versions().items()], "",
           "## Timings (s)", "", *[f"- {k}: {v:.1f}" for k, v in timings.items()], ""]
    path = write_bytes_atomic(out / "report.md", "\n".join(md).encode())
    log(f"report written to {path} in {total:.0f} s")
    return path


def gallery_items(samples, source_name: str = "oracle", n: int = 2) -> list[dict[str, np.ndarray]]:
    """Panels for the gallery: the first front and the first right-pose capture."""
    from . import verification as V
    from ..groundtruth import truth_to_preprocessed
    from ..io import read_image

    picks = []
    for view in ("front", "right", "left")[:n]:
        s = next((x for x in samples if x.kind == "contactless" and x.view == view), None)
        if s is not None:
            picks.append(s)
    items = []
    for s in picks:
        img = read_image(s.image)
        it: dict[str, np.ndarray] = {f"photo ({s.view})": img}
        if source_name == "pipeline":
            import finger3d
            rec = finger3d.reconstruct(s.image)
            for m in ("raw", "ellipsoidal", "rotate", "rotate+unwarp"):
                it[V.LABELS[m]] = rec.unwarp(m).image
            it["depth (estimated)"] = rec.depth
            if s.truth:
                tp = truth_to_preprocessed(V.load_truth(s.truth), rec.prep)
                d0 = tp["depth"] - np.nanmin(np.where(rec.mask, tp["depth"], np.nan))
                it["depth (true)"] = np.where(rec.mask, d0, np.nan)
                est = rec.depth - np.nanmin(rec.depth)
                it["error |est - true|"] = np.abs(est - it["depth (true)"])
        else:
            prints = V.OracleSource()(s, ("raw", "ellipsoidal", "rotate", "rotate+unwarp"))
            for m, p in prints.items():
                it[V.LABELS[m] + " (oracle)"] = p.image
        items.append(it)
    return items
