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
from .residuals import ds1_residuals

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


def _save(fig, stem: Path, dpi: int = 110) -> list[Path]:
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for ext in ("png", "svg"):
        p = stem.with_suffix(f".{ext}")
        fig.savefig(p, dpi=dpi, bbox_inches="tight")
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
    return _save(fig, Path(stem), dpi=55)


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


def ds1_sets(full: Path | None = None) -> list[tuple[str, Path]]:
    """(label, folder) of the ds1 sets to report: the data set's full-size photos (``full``, or
    ../shared/data/ds1 beside the project when present) and the shipped half-size copies."""
    from .verification import DS1_ROOT

    full = full if full is not None else DS1_ROOT.parents[2].parent / "shared" / "data" / "ds1"
    out = [("full size", Path(full))] if (Path(full) / "raw").is_dir() else []
    return out + [("half size", DS1_ROOT)]


# ---------------------------------------------------------------------------- the report
@dataclass
class ReportConfig:
    """What ``finger3d report`` runs. Defaults fit 20 min on a quiet 2-core machine (see the
    report's run-time section for the measured CPU time); ``full`` is larger."""

    out: Path
    # default size: 24 + 12 fingers ran in 18.4 min wall from scratch (17.6 min quiet-machine
    # estimate; 13.5 min with the sets already made), 17 Dec 2026; 12 + 6 fingers: 6 min, but
    # there one genuine CL-C pair of a pose is 8.3 points of EER and the side-pose claims tie
    n_unsw: int = 24                 # fingers of the UNSW-like set (x 3 poses x 2 captures + contact)
    n_cl2c: int = 12                 # fingers of the CL2C-like set (x 6 captures + 6 contact)
    workers: int = 2                 # Dask local worker processes (0: serial)
    scheduler: str | None = None
    data_dir: Path | None = None     # where the synthetic sets live (default OUT/data)
    sources: tuple[str, ...] = ("pipeline", "truth-uv")   # full adds "oracle" (true shape)
    n_fusion: int = 12               # fingers of the synthetic three-view set (0: ds1 only)
    skip: tuple[str, ...] = ()       # any of fvc, unsw, unwarp, cl2c, ds1, fusion, recon, gallery
    recon_limit: int = 24            # captures for the reconstruction table
    increase_pairs: int = 400        # genuine pairs for the increase histograms
    weights: Path | None = None      # network weights of the pipeline source (None: shipped)
    command_line: str = ""
    full: bool = False
    budget_s: float = 1200.0         # the run-time goal of the default size (issue 7), s
    roll: str = "rig"                # rotate methods: "rig" (known +-45 deg, paper) | "estimated"
    synth_config: Any = None         # finger3d.synth.SynthConfig of the sets (None: defaults)
    synthetic_scale: str = "true-ppi"  # synthetic photos: "true-ppi" (the camera's, as a rig
                                     # knows it) | "period-rule"; contact prints stay 500 ppi
    ds1_full: Path | None = None     # the ds1 set with full-size photos (None: ../shared/data/ds1
                                     # when present); the shipped half-size copies always run

    @classmethod
    def full_size(cls, out: Path, **kw) -> "ReportConfig":
        kw.setdefault("n_unsw", 60)
        kw.setdefault("n_cl2c", 30)
        kw.setdefault("recon_limit", 200)
        kw.setdefault("increase_pairs", 2000)
        kw.setdefault("sources", ("pipeline", "oracle", "truth-uv"))
        if kw.get("workers", 2) < 1 and not kw.get("scheduler"):
            kw["workers"] = 2
        return cls(out=out, full=True, **kw)

    def pipeline_config(self):
        """PipelineConfig of the pipeline source (``weights`` swapped in when given)."""
        import dataclasses

        from ..config import PipelineConfig
        cfg = PipelineConfig()
        if self.weights is None:
            return cfg
        return dataclasses.replace(cfg, network=dataclasses.replace(cfg.network, weights=Path(self.weights)))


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


def weights_info(config=None) -> dict[str, str]:
    """Path, size and SHA-256 (first 16 hex digits) of the network weights the pipeline uses."""
    import hashlib

    from ..config import PipelineConfig
    from ..pipeline import weights_path
    try:
        p = Path(weights_path((config or PipelineConfig()).network))
        h = hashlib.sha256(p.read_bytes()).hexdigest()[:16]
        return {"path": str(p), "bytes": str(p.stat().st_size), "sha256_16": h}
    except Exception as exc:  # noqa: BLE001
        return {"path": "?", "error": f"{type(exc).__name__}: {exc}"}


def _fig(md: _Section, paths: list[Path], out: Path, caption: str) -> None:
    png = [p for p in paths if p.suffix == ".png"][0]
    svg = [p for p in paths if p.suffix == ".svg"][0]
    md.add(f"![{caption}]({png.relative_to(out).as_posix()})", "",
           f"*{caption}* ([SVG]({svg.relative_to(out).as_posix()}))", "")


# ---------------------------------------------------------------------------- claims and goals
@dataclass
class Check:
    """One claim or goal of issue 7 with what this run measured."""

    what: str
    source: str
    measured: str
    met: bool | None   # None: not decidable here

    @property
    def verdict(self) -> str:
        return "–" if self.met is None else ("met" if self.met else "**missed**")


def goal_checks(cl_c, cl_cl, source: str) -> list[Check]:
    """The four EER-reduction goals of issue 7 (all poses, relative to raw)."""
    out = []
    for name, t in (("CL-C", cl_c), ("CL-CL", cl_cl)):
        for m, goal in GOALS[name].items():
            if m not in t.columns:
                continue
            raw, v = t.value("all", "raw"), t.value("all", m)
            red = metrics.relative_reduction(raw, v)
            out.append(Check(f"{name} all poses: EER reduction by {m} >= {100 * goal:.0f}%", source,
                             f"{100 * raw:.2f}% -> {100 * v:.2f}% ({100 * red:+.0f}%)", red >= goal))
    return out


def _pooled(table, groups: Sequence[str], column: str) -> metrics.Eer:
    s = table.scored[column]
    keep = np.array([p.group in groups for p in s.pairs], bool)
    gen = np.array([p.genuine for p in s.pairs], bool)
    return metrics.eer(s.scores[keep & gen], s.scores[keep & ~gen])


def claim_checks(cl_c, cl_cl, source: str) -> list[Check]:
    """The directions the paper's tables claim: unwarp below raw (all poses, CL-C and CL-CL);
    rotate+unwarp the lowest of the four methods on the side poses (CL-C right, CL-C left,
    CL-CL pose pairs with a side pose)."""
    out = []
    for name, t in (("CL-C", cl_c), ("CL-CL", cl_cl)):
        raw, v = t.value("all", "raw"), t.value("all", "unwarp")
        out.append(Check(f"{name} all poses: unwarp EER below raw", source,
                         f"raw {100 * raw:.2f}%, unwarp {100 * v:.2f}%", v < raw))
    cols = [c for c in ("raw", "unwarp", "rotate", "rotate+unwarp") if c in cl_c.columns]
    if "rotate+unwarp" not in cols:
        return out
    side_cl = [g for g in cl_cl.row_groups if g != "all" and g != "front-front"]
    for what, table, groups in (("CL-C right pose", cl_c, ["right"]), ("CL-C left pose", cl_c, ["left"]),
                                ("CL-CL pose pairs with a side pose", cl_cl, side_cl)):
        e = {c: _pooled(table, groups, c).eer for c in cols}
        best = min(e.values())
        ok = e["rotate+unwarp"] <= best and sum(1 for v in e.values() if v == best) == 1
        out.append(Check(f"{what}: rotate+unwarp lowest EER", source,
                         ", ".join(f"{c} {100 * v:.2f}%" for c, v in e.items()), ok))
    return out


def checks_markdown(checks: Sequence[Check]) -> list[str]:
    lines = ["| claim or goal | source | measured | verdict |", "|---|---|---|---|"]
    lines += [f"| {c.what} | {c.source} | {c.measured} | {c.verdict} |" for c in checks]
    return lines


# ---------------------------------------------------------------------------- run-time accounting
class StageClock:
    """Wall and CPU seconds of each report stage: CPU of this process and of the Dask workers
    (``Runner.cpu_seconds``). ``quiet_estimate`` turns them into the wall time the run would
    take on a quiet machine with the same workers: main-process CPU + worker CPU / workers."""

    def __init__(self, runner) -> None:
        self.runner = runner
        self.workers = 0   # worker processes (set once the runner has started)
        self.stages: dict[str, dict[str, float]] = {}

    def start(self) -> tuple[float, float, float]:
        own, wk = self.runner.cpu_seconds()
        return time.perf_counter(), own, wk

    def stop(self, name: str, t0: tuple[float, float, float], extra_cpu: float = 0.0) -> dict[str, float]:
        own, wk = self.runner.cpu_seconds()
        d = {"wall_s": time.perf_counter() - t0[0], "cpu_main_s": own - t0[1], "cpu_workers_s": wk - t0[2],
             "cpu_not_run_s": extra_cpu}
        self.stages[name] = d
        return d

    def quiet_estimate(self, include_not_run: bool = True) -> float:
        """Estimated wall s on a quiet machine (``cpu_not_run_s``: CPU recorded when reused data
        was made, counted as parallel work)."""
        n = max(1, self.workers)
        tot = 0.0
        for d in self.stages.values():
            par = d["cpu_workers_s"] + (d["cpu_not_run_s"] if include_not_run else 0.0)
            tot += d["cpu_main_s"] + par / n
        return tot

    def totals(self) -> dict[str, float]:
        keys = ("wall_s", "cpu_main_s", "cpu_workers_s", "cpu_not_run_s")
        return {k: float(sum(d[k] for d in self.stages.values())) for k in keys}


def _eval_cmd(protocol: str, data: Path | None, n: int | None, source: str, weights: Path | None,
              roll: str = "rig") -> str:
    parts = ["finger3d eval-match", protocol]
    if data is not None:
        parts += ["--data", str(data)]
    if n is not None:
        parts += ["--fingers", str(n)]
    parts += ["--source", source]
    if weights is not None and source == "pipeline":
        parts += ["--weights", str(weights)]
    if roll != "rig":
        parts += ["--roll", roll]
    parts += ["--out", "DIR"]
    return "`" + " ".join(parts) + "`"


def run_report(cfg: ReportConfig, log: Callable[[str], None] = print) -> Path:
    """Run every experiment and write ``cfg.out/report.md`` (+ figures, CSV, JSON)."""
    from ..io import check_writable_dir, write_bytes_atomic, write_json_atomic
    from ..synth.dataset import finger_seed
    from . import protocols as P
    from . import verification as V

    out = check_writable_dir(cfg.out)
    figs = out / "figures"
    pairs_dir = out / "pairs"
    data = Path(cfg.data_dir) if cfg.data_dir else out / "data"
    t_start = time.perf_counter()
    sections: list[_Section] = []
    checks: list[Check] = []
    numbers: dict[str, Any] = {}
    sets: dict[str, Any] = {}
    pcfg = cfg.pipeline_config()

    ok_pipe, why = pipeline_available(pcfg)
    w_info = weights_info(pcfg)   # read once, at the start: the file may be replaced during a run
    from ..rig import load_rig

    ds1_rig = load_rig("ds1")
    rig_w_info = weights_info(ds1_rig.config_for(ds1_rig.views[0], pcfg))   # the rig may name its own
    sources: dict[str, Any] = {}
    pose_roll = V.POSE_ROLL_DEG if cfg.roll == "rig" else None
    if "pipeline" in cfg.sources:
        if ok_pipe:
            sources["pipeline"] = V.PipelineSource(config=pcfg if cfg.weights else None, pose_roll=pose_roll,
                                                   true_ppi=cfg.synthetic_scale == "true-ppi")
        else:
            log(f"pipeline unavailable ({why}); its rows are skipped")
    if "oracle" in cfg.sources:
        sources["oracle"] = V.OracleSource(pose_roll=pose_roll, true_ppi=cfg.synthetic_scale == "true-ppi")

    runner = V.Runner(cfg.workers, cfg.scheduler, pipeline_config=pcfg)
    clock = StageClock(runner)
    n_par = 0

    def flush(done: bool) -> Path:
        """Write report.md + numbers.json with what has run so far (a crash keeps the rest)."""
        total = time.perf_counter() - t_start
        tot = clock.totals()
        quiet = clock.quiet_estimate()
        size = "full (--full)" if cfg.full else ("default" if (cfg.n_unsw, cfg.n_cl2c) == (ReportConfig.n_unsw,
                                                                                            ReportConfig.n_cl2c)
                                                 and not cfg.skip and set(cfg.sources) == set(ReportConfig.sources)
                                                 else "custom")
        if size == "default" and done:
            checks.append(Check(f"default report within {cfg.budget_s / 60:.0f} min on a quiet 2-core machine",
                                "run time", f"estimated {quiet / 60:.1f} min from {tot['cpu_main_s'] + tot['cpu_workers_s'] + tot['cpu_not_run_s']:.0f} CPU s "
                                f"({total / 60:.1f} min wall here)", quiet <= cfg.budget_s))
        write_json_atomic(out / "sets.json", sets)
        write_json_atomic(out / "numbers.json", {
            "numbers": numbers, "checks": [dataclass_dict(c) for c in checks], "stages": clock.stages,
            "total_wall_s": total, "cpu": tot, "quiet_estimate_s": quiet, "workers": n_par,
            "config": {k: str(v) for k, v in vars(cfg).items()}, "weights": w_info,
            "weights_ds1_rig": rig_w_info,
            "sets": sets, "versions": versions()})
        w = w_info
        md = ["# finger3d evaluation report", "", *([] if done else ["**Partial: the run is still going "
                                                                     "(or stopped); this is what had finished.**", ""]),
              f"Command: `{cfg.command_line or 'finger3d report --out ' + str(cfg.out)}`  ",
              f"Size: {size} ({cfg.n_unsw} UNSW-like fingers, {cfg.n_cl2c} CL2C-like fingers, "
              f"{n_par or 'no'} Dask workers)  ",
              f"Network weights: `{w.get('path')}` (sha256 {w.get('sha256_16', '?')}…); ds1 rows "
              f"with the rig: `{rig_w_info.get('path')}` (sha256 "
              f"{rig_w_info.get('sha256_16', '?')}…)  ",
              f"Pipeline (network) available: {'yes' if ok_pipe else 'no — ' + why}  ",
              f"Wall time here: {total / 60:.1f} min; CPU: {tot['cpu_main_s']:.0f} s main process + "
              f"{tot['cpu_workers_s']:.0f} s workers; estimated on a quiet machine with the same workers: "
              f"{quiet / 60:.1f} min", "",
              "Every number below is computed by this run; `numbers.json` holds them all, the score CSVs "
              "every pair with every method's score, `pairs/` the exact pair lists and `sets.json` the "
              "synthetic sets' seeds. Each table names the `finger3d eval-match` command that recomputes it "
              "alone (same pairs, same scores). Scores are NBIS bozorth3 (mindtct minutiae) through "
              "`finger3d.evaluation.matching`; the paper used VeriFinger 12, so absolute EERs differ; the "
              "comparisons within a table are what carry over. EERs are linear interpolations of the ROC "
              "polyline (FVC interval in the JSON). Paper numbers are in brackets. With few fingers each "
              "EER moves in steps of 1/genuine count: read small differences with care.", "",
              "## Claims and goals", "", *checks_markdown(checks), ""]
        for s in sections:
            md += [f"## {s.title}", "", *s.body]
        md += ["## Versions", "", "| package | version |", "|---|---|",
               *[f"| {k} | {v} |" for k, v in versions().items()], "",
               "## Run time by stage", "",
               "| stage | wall s | CPU s main | CPU s workers | CPU s of reused data (not run) |", "|---|---|---|---|---|",
               *[f"| {k} | {d['wall_s']:.1f} | {d['cpu_main_s']:.1f} | {d['cpu_workers_s']:.1f} | "
                 f"{d['cpu_not_run_s']:.1f} |" for k, d in clock.stages.items()],
               f"| **total** | {total:.1f} | {tot['cpu_main_s']:.1f} | {tot['cpu_workers_s']:.1f} | "
               f"{tot['cpu_not_run_s']:.1f} |", "",
               f"Quiet-machine estimate: main-process CPU + (worker CPU + CPU of reused data) / "
               f"{max(n_par, 1)} worker(s) = {quiet:.0f} s.", ""]
        path = write_bytes_atomic(out / "report.md", "\n".join(md).encode())
        if done:
            log(f"report written to {path} in {total:.0f} s")
        return path

    with runner:
        n_par = clock.workers = runner.parallel
        own, wk = runner.cpu_seconds()   # start-up: imports (since the process began), Dask workers
        clock.stages["start-up (imports, Dask workers, weights)"] = {
            "wall_s": time.perf_counter() - t_start, "cpu_main_s": own, "cpu_workers_s": wk, "cpu_not_run_s": 0.0}
        # ------------------------------------------------------------------ FVC
        if "fvc" not in cfg.skip:
            t0 = clock.start()
            r = V.fvc_validation()
            g, i = r.scored.select()
            numbers["fvc"] = {"eer": r.eer.eer, "low": r.eer.low, "high": r.eer.high,
                              "threshold": r.eer.threshold, "genuine": int(g.size), "impostor": int(i.size)}
            P.write_pairs(pairs_dir / "fvc.csv", r.scored.pairs)
            s = _Section("Matcher validation: NBIS on FVC2002 DB2_B")
            s.add(f"FVC protocol on `assets/real/fvc2002_db2b` (80 images rescaled 569 -> 500 ppi; "
                  f"{g.size} genuine, {i.size} impostor comparisons): **EER {r.eer.percent:.2f}%** "
                  f"(FVC interval {100 * r.eer.low:.2f}-{100 * r.eer.high:.2f}%, threshold "
                  f"{r.eer.threshold:.1f}). Expected: about 2%. Scores: `fvc_scores.csv`; alone: "
                  f"`finger3d eval-match fvc`.", "")
            V.save_scores(out / "fvc_scores.csv", V.eer_table("FVC2002 DB2_B", {"bozorth3": r.scored},
                                                              {"all": None}))
            checks.append(Check("FVC2002 DB2_B EER within 1 point of 2%", "NBIS", f"{r.eer.percent:.2f}%",
                                abs(r.eer.percent - 2.0) <= 1.0))
            sections.append(s)
            flush(False)
            clock.stop("fvc validation", t0)
            log(f"FVC EER {r.eer.percent:.2f}%")

        # ------------------------------------------------------------------ synthetic sets
        need_unsw = any(k not in cfg.skip for k in ("unsw", "unwarp", "recon", "gallery"))
        unsw_samples = cl2c_samples = None
        unsw_dir, cl2c_dir = data / "unsw", data / "cl2c"
        for name, need, folder, layout, n in (("unsw", need_unsw, unsw_dir, P.UNSW_LAYOUT, cfg.n_unsw),
                                              ("cl2c", "cl2c" not in cfg.skip, cl2c_dir, P.CL2C_LAYOUT,
                                               cfg.n_cl2c)):
            if not need:
                continue
            before, _ = P.synth_cpu_seconds(folder, n) if folder.exists() else (0.0, 0)
            t0 = clock.start()
            smp = P.make_synthetic_set(folder, layout, n, runner, synth_config=cfg.synth_config)
            after, n_rec = P.synth_cpu_seconds(folder, n)
            d = clock.stop(f"synthetic {name} set", t0)
            reused = d["cpu_workers_s"] + d["cpu_main_s"] < 0.5 * max(after, 1e-9)
            if reused:  # fingers made by an earlier run: count their recorded CPU for the estimate
                d["cpu_not_run_s"] = after
            sets[name] = {"folder": str(folder), "fingers": n, "dataset_seed": layout.seed,
                          "views": list(layout.views), "captures": layout.captures, "contact": layout.contact,
                          "finger_seeds": [finger_seed(layout.seed, k) for k in range(n)], "images": len(smp), "synth_cpu_s_recorded": after,
                          "fingers_with_recorded_cpu": n_rec}
            if name == "unsw":
                unsw_samples = smp
            else:
                cl2c_samples = smp
            log(f"{name} set: {len(smp)} images ({d['wall_s']:.0f} s)")

        # ------------------------------------------------------------------ UNSW-like
        unsw_tables: dict[str, Any] = {}
        unsw_templates: dict[str, Any] = {}
        if unsw_samples is not None and ("unsw" not in cfg.skip or "unwarp" not in cfg.skip):
            methods = tuple(dict.fromkeys(V.MATCHING_METHODS + (() if "unwarp" in cfg.skip else V.UNWARP_METHODS)))
            all_srcs = dict(sources)
            if "truth-uv" in cfg.sources:
                all_srcs["truth-uv"] = V.TruthUvSource()
            for name, src in all_srcs.items():
                t0 = clock.start()
                ms = ("raw", "exact") if name == "truth-uv" else methods
                tp = V.build_templates(unsw_samples, src, ms, runner, progress=log)
                unsw_templates[name] = tp
                clock.stop(f"UNSW-like prints + minutiae, {name}", t0)
                if tp.errors:
                    log(f"{name}: {len(tp.errors)} samples failed, e.g. {next(iter(tp.errors.items()))}")

            pcc, pcl = P.unsw_cl_c_pairs(unsw_samples), P.unsw_cl_cl_pairs(unsw_samples)
            P.write_pairs(pairs_dir / "unsw_cl_c.csv", pcc)
            P.write_pairs(pairs_dir / "unsw_cl_cl.csv", pcl)
            s = _Section("Matching on the UNSW-like synthetic set (paper Tables of CL-C and CL-CL EER)")
            n_cl = sum(1 for x in unsw_samples if x.kind == "contactless")
            gcc, icc = P.count(pcc)
            gcl, icl = P.count(pcl)
            s.add(f"{cfg.n_unsw} synthetic fingers (`finger3d.synth`, dataset seed {P.UNSW_SEED}, finger "
                  f"seeds in `sets.json`) x 3 poses (front, right +45 deg, left -45 deg) x 2 captures = "
                  f"{n_cl} contactless photos, plus one contact print per finger. CL-C: first capture of "
                  f"each pose vs the contact print of every finger ({gcc} genuine, {icc} impostor pairs); "
                  f"CL-CL: second capture (probe) vs first capture (reference) of every finger and pose, "
                  f"rows 'probe pose-reference pose' ({gcl} genuine, {icl} impostor). Pair lists: "
                  f"`pairs/unsw_cl_c.csv`, `pairs/unsw_cl_cl.csv`; every pair with every method's score: "
                  f"`unsw_<source>_cl_c_scores.csv`, `unsw_<source>_cl_cl_scores.csv`. Rotation of the "
                  f"rotate methods: " + ("the rig's known camera angles, 0 / +45 / -45 deg (the paper's "
                  f"protocol; `--roll estimated` estimates it from each reconstructed shape)."
                  if cfg.roll == "rig" else "the roll estimated from each reconstructed shape (the "
                  f"paper used the known +-45 deg)."), "")
            for name, tp in unsw_templates.items():
                if name == "truth-uv" or "unsw" in cfg.skip:
                    continue
                t0 = clock.start()
                res = V.unsw_experiment(unsw_samples, tp, V.MATCHING_METHODS, runner)
                unsw_tables[name] = res
                V.save_scores(out / f"unsw_{name}_cl_c_scores.csv", res.cl_c)
                V.save_scores(out / f"unsw_{name}_cl_cl_scores.csv", res.cl_cl)
                numbers[f"unsw_{name}"] = {"cl_c": res.cl_c.as_dict(), "cl_cl": res.cl_cl.as_dict(),
                                           "failed_samples": tp.errors}
                ck = claim_checks(res.cl_c, res.cl_cl, tp.label) + goal_checks(res.cl_c, res.cl_cl, tp.label)
                checks.extend(ck)
                s.add(f"### Source: {tp.label}", "",
                      f"Alone: {_eval_cmd('unsw', unsw_dir, cfg.n_unsw, name, cfg.weights, cfg.roll)}. "
                      f"Failed samples (their pairs score 0): {len(tp.errors)}.", "",
                      "Contactless-contact EER (%):", "", markdown_table(res.cl_c, PAPER_CL_C), "",
                      "Contactless-contactless EER (%):", "", markdown_table(res.cl_cl, PAPER_CL_CL), "",
                      "Claims and goals (issue 7) on this source:", "", *checks_markdown(ck), "")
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
                                        f"scores after unwarping, genuine pairs (at most {cfg.increase_pairs}, "
                                        f"seed 0), {tp.label}")
                    numbers[f"increase_{name}"] = {k: {"mean_score": float(np.mean(v.score_delta)),
                                                       "mean_mated": float(np.mean(v.mated_delta)),
                                                       "fraction_score_up": v.fraction_increased,
                                                       "n": int(v.score_delta.size)} for k, v in incs.items()}
                    s.add("Increase over raw, genuine pairs: " + "; ".join(
                        f"{k}: score {np.mean(v.score_delta):+.1f} on average, up in "
                        f"{100 * v.fraction_increased:.0f}% of {v.score_delta.size}; mated pairs "
                        f"{np.mean(v.mated_delta):+.1f}" for k, v in incs.items()) + ".", "")
                clock.stop(f"UNSW-like scoring + figures, {name}", t0)
            if "truth-uv" in unsw_templates and "unsw" not in cfg.skip:
                t0 = clock.start()
                res = V.unsw_experiment(unsw_samples, unsw_templates["truth-uv"], ("raw", "exact"), runner)
                V.save_scores(out / "unsw_truth-uv_cl_c_scores.csv", res.cl_c)
                V.save_scores(out / "unsw_truth-uv_cl_cl_scores.csv", res.cl_cl)
                numbers["unsw_truth-uv"] = {"cl_c": res.cl_c.as_dict(), "cl_cl": res.cl_cl.as_dict()}
                s.add("### Reference: exact unwarp from the truth `uv` map (no project code)", "",
                      "'raw' here is the photo resized to 500 ppi at the pad (no preprocessing); "
                      "'exact' resamples it into master-print coordinates. An upper bound for any "
                      f"unwarping of these photos. Alone: {_eval_cmd('unsw', unsw_dir, cfg.n_unsw, 'truth-uv', None)}.",
                      "", "CL-C EER (%):", "", markdown_table(res.cl_c), "",
                      "CL-CL EER (%):", "", markdown_table(res.cl_cl), "")
                clock.stop("UNSW-like scoring, truth-uv", t0)
            sections.append(s)
            flush(False)

        # ------------------------------------------------------------------ unwarp comparison
        if unsw_templates and "unwarp" not in cfg.skip:
            t0 = clock.start()
            s = _Section("Comparison of unwarping algorithms (paper Table of unwarping algorithms)")
            s.add("Same UNSW-like set and pairs (all poses pooled). Time: mean time of the unwarp step "
                  "per contactless image on this machine (wall s, and CPU s of the process; the paper: "
                  "MATLAB).", "")
            for name, tp in unsw_templates.items():
                if name == "truth-uv":
                    continue
                res = V.unwarp_comparison(unsw_samples, tp, V.UNWARP_METHODS, runner, reuse=unsw_tables.get(name))
                V.save_scores(out / f"unwarp_{name}_scores.csv", res.table)
                numbers[f"unwarp_{name}"] = {"eer": res.table.as_dict(), "seconds": res.seconds_per_image,
                                             "cpu_seconds": res.cpu_per_image}
                s.add(f"### Source: {tp.label}", "",
                      f"Alone: {_eval_cmd('unwarp', unsw_dir, cfg.n_unsw, name, cfg.weights)}.", "",
                      markdown_table(res.table, PAPER_UNWARP), "",
                      "| time per image (s) | " + " | ".join(res.table.columns) + " |",
                      "|" + "---|" * (len(res.table.columns) + 1),
                      "| ours, wall | " + " | ".join(f"{res.seconds_per_image[c]:.3f}" for c in res.table.columns) + " |",
                      "| ours, CPU | " + " | ".join(f"{res.cpu_per_image.get(c, float('nan')):.3f}"
                                                  for c in res.table.columns) + " |",
                      "| paper | " + " | ".join("–" if PAPER_UNWARP_SECONDS.get(c) is None
                                                 else f"{PAPER_UNWARP_SECONDS[c]:.2f}" for c in res.table.columns)
                      + " |", "")
                for row in ("CL-C", "CL-CL"):
                    paths = plot_roc_det(res.table, row, figs / f"unwarp_{name}_{row}")
                    _fig(s, paths, out, f"ROC and DET by unwarping algorithm, {row}, {tp.label}")
            sections.append(s)
            flush(False)
            clock.stop("unwarp comparison", t0)

        # ------------------------------------------------------------------ CL2C-like
        if cl2c_samples is not None:
            pcc, pcl = P.cl2c_pairs(cl2c_samples)
            P.write_pairs(pairs_dir / "cl2c_cl_c.csv", pcc)
            P.write_pairs(pairs_dir / "cl2c_cl_cl.csv", pcl)
            s = _Section("Matching on the PolyU-CL2C-like synthetic set (paper Table of CL2C EER)")
            s.add(f"{cfg.n_cl2c} fingers (dataset seed {P.CL2C_SEED}) x 6 front captures + 6 contact "
                  f"prints. CL-C: every capture vs every contact print ({P.count(pcc)[0]} genuine, "
                  f"{P.count(pcc)[1]} impostor); CL-CL: every unordered pair of captures "
                  f"({P.count(pcl)[0]} genuine, {P.count(pcl)[1]} impostor). Pair lists: "
                  f"`pairs/cl2c_cl_c.csv`, `pairs/cl2c_cl_cl.csv`; scores: `cl2c_<source>_scores.csv`.", "")
            for name, src in sources.items():
                t0 = clock.start()
                tp = V.build_templates(cl2c_samples, src, ("raw", "ellipsoidal"), runner, progress=log)
                res = V.cl2c_experiment(cl2c_samples, tp, ("raw", "ellipsoidal"), runner)
                V.save_scores(out / f"cl2c_{name}_scores.csv", res.table)
                numbers[f"cl2c_{name}"] = {**res.table.as_dict(), "failed_samples": tp.errors}
                ck = [Check(f"CL2C-like {row}: unwarp EER below raw", tp.label,
                            f"raw {100 * res.table.value(row, 'raw'):.2f}%, unwarp "
                            f"{100 * res.table.value(row, 'unwarp'):.2f}%",
                            res.table.value(row, "unwarp") < res.table.value(row, "raw"))
                      for row in ("CL-C", "CL-CL")]
                checks.extend(ck)
                s.add(f"### Source: {tp.label}", "",
                      f"Alone: {_eval_cmd('cl2c', cl2c_dir, cfg.n_cl2c, name, cfg.weights)}. "
                      f"Failed samples: {len(tp.errors)}.", "",
                      markdown_table(res.table, PAPER_CL2C), "", *checks_markdown(ck), "")
                for row in ("CL-C", "CL-CL"):
                    paths = plot_roc_det(res.table, row, figs / f"cl2c_{name}_{row}")
                    _fig(s, paths, out, f"ROC and DET, CL2C-like {row}, {tp.label}")
                clock.stop(f"CL2C-like, {name}", t0)
            sections.append(s)
            flush(False)

        # ------------------------------------------------------------------ real ds1
        if "ds1" not in cfg.skip:
            s = _Section("Real data: ds1 raw views vs the device's unwrapped print of the other capture")
            if "pipeline" in sources:
                t0 = clock.start()
                methods = V.MATCHING_METHODS + ("cylindrical",)
                numbers["ds1"] = {}
                s.add("Each raw view (0 front, 1 and 2 sides; capture 1) of 9 fingers against the device "
                      "print of capture 2 of every finger, the device prints as they are (500 ppi, "
                      "nothing rescaled). Scale: the bundled ds1 rig profile (fitted on these same "
                      "subjects: `python tools/ds1_eval.py --scale loso` gives leave-one-subject-out), "
                      "with the network the profile names (trained on synthetic photos only, picked on "
                      "these subjects: assets/weights/MODEL_CARD.md), or the ridge-period rule with "
                      "the shipped network. Alone: `python tools/ds1_eval.py --ds1 DIR --scale "
                      "rig|period`.", "")
                for size, root in ds1_sets(cfg.ds1_full):
                    for scale, rig in (("rig", "ds1"), ("period rule", None)):
                        key = f"{size}, {scale}"
                        res = V.ds1_experiment(V.PipelineSource(config=pcfg if cfg.weights else None,
                                                                rig=rig), root, methods, runner)
                        tag = key.replace(", ", "_").replace(" ", "-")
                        V.save_scores(out / f"ds1_scores_{tag}.csv", res.table)
                        P.write_pairs(pairs_dir / "ds1.csv", res.pairs)
                        numbers["ds1"][key] = {"eer": res.table.as_dict(), "median_genuine": res.median_genuine,
                                               "impostor": res.impostor, "errors": res.templates.errors}
                        s.add(f"### {key} (`{root}`; scores `ds1_scores_{tag}.csv`, failed samples: "
                              f"{len(res.templates.errors)})", "", ds1_markdown(res), "")
                        if scale == "rig":
                            up = res.median_genuine["view 0"]
                            checks.append(Check(f"ds1 {size}, rig: every unwarp >= raw on view 0",
                                                "pipeline (network)", ", ".join(f"{c} {v:.1f}" for c, v in up.items()),
                                                all(v >= up["raw"] for v in up.values())))
                            paths = plot_roc_det(res.table, "all", figs / f"ds1_all_{tag}")
                            _fig(s, paths, out, f"ROC and DET, real ds1, all views, {key}")
                residual = ds1_residuals(config=pcfg if cfg.weights else None)
                numbers["ds1"]["residual distortion, view 0, shipped photos, rig"] = residual.to_dict()
                s.add("### Residual distortion against the device print, view 0 (shipped photos, rig)", "",
                      "Each unwarp of each front photo against the device print of the finger's other "
                      "capture, aligned by a similarity: the NBIS score and the residual distortion "
                      "(RMS over each print's own overlap and over the overlaps' intersection, the same "
                      "skin for every method; p90), medians over the fingers "
                      "(`python tools/ds1_residual.py`).", "", residual.markdown(), "")
                clock.stop("real ds1", t0)
            else:
                s.add(f"Not run: the pipeline is unavailable here ({why}). The ds1 photos have no "
                      f"ground truth, so there is no oracle row.", "")
            sections.append(s)
            flush(False)

        # ------------------------------------------------------------------ three-view fusion
        if "fusion" not in cfg.skip:
            from . import fusion as FU

            s = _Section("Three-view fusion: one rolled print from all views (`finger3d.reconstruct_views`)")
            t0 = clock.start()
            numbers["fusion"] = {}
            s.add("Each ds1 finger's three photos of capture 1 fused into one 500 ppi print through the "
                  "bundled ds1 rig, against the device print of capture 2 of every finger (NBIS); beside "
                  "it each view's own print in the fused geometry and the device's own print of capture "
                  "1. ds1 holds photos of one capture only, so there is no fused-against-fused row. "
                  "The side-camera angle (52 deg) and the weight power (30) were picked on these fingers "
                  "(`python tools/fusion_loso.py` gives leave-one-subject-out). Alone: "
                  "`python tools/fusion_eval.py --ds1 DIR --no-singles`.", "")
            for size, root in ds1_sets(cfg.ds1_full):
                fres = FU.ds1_fusion(root)
                numbers["fusion"][f"ds1 {size}"] = fres.to_dict()
                s.add(f"### ds1 {size} (`{root}`; {len(fres.fingers)} fingers, "
                      f"{fres.cpu_s_per_capture:.2f} CPU s per capture)", "", fres.markdown(), "")
                best_view = max(v.median_genuine for v in fres.views.values())
                median, eer = fres.fused.median_genuine, fres.fused.eer_percent
                met = None if eer is None else (median >= max(150.0, 1.4 * best_view) and eer == 0.0)
                checks.append(Check(f"ds1 {size}: fused median genuine >= 150, EER 0%, >= 40% above the "
                                    "best view", "fusion", f"{median:.1f}, "
                                    f"{'no impostor pairs' if eer is None else f'{eer:.2f}%'}, "
                                    f"best view {best_view:.1f}", met))
            if cfg.n_fusion > 0:
                folder = data / "fusion"
                smp = P.make_synthetic_set(folder, P.FUSION_LAYOUT, cfg.n_fusion, runner,
                                           synth_config=cfg.synth_config)
                sres = FU.synthetic_fusion(smp)
                numbers["fusion"]["synthetic"] = {"folder": str(folder), **sres.to_dict()}
                s.add(f"### Synthetic three-view set (`{folder}`, seed {P.FUSION_SEED}; the cameras' "
                      "true angles, ppi and distance; pitch 0). Alone: "
                      f"`python tools/fusion_eval.py --no-ds1 --synthetic {folder}`", "", sres.markdown(), "")
                checks.append(Check("synthetic three-view: fused position error <= 0.10 mm RMS", "fusion",
                                    f"{sres.position_error_mm:.3f} mm", sres.position_error_mm <= 0.10))
                if "oracle" in sres.cl_c:
                    fe, oe = sres.cl_c["fused"].eer_percent, sres.cl_c["oracle"].eer_percent
                    measured = "no impostor pairs" if fe is None else f"{fe:.2f}% vs {oe:.2f}%"
                    checks.append(Check("synthetic three-view: CL-C EER of the fused print <= the oracle's "
                                        "single-view unwarp", "fusion", measured,
                                        None if fe is None or oe is None else fe <= oe))
            clock.stop("three-view fusion", t0)
            sections.append(s)
            flush(False)

        # ------------------------------------------------------------------ reconstruction table
        if "recon" not in cfg.skip and unsw_samples is not None:
            s = _Section("Reconstruction accuracy (network module's `finger3d.evaluation.reconstruction`)")
            t0 = clock.start()
            try:
                from . import reconstruction as R
                methods = R.default_methods(weights=str(cfg.weights) if cfg.weights else None) if ok_pipe \
                    else [m for m in R.default_methods() if m.kind != "network"]
                limit = min(cfg.recon_limit, sum(1 for x in unsw_samples if x.kind == "contactless"))
                results = R.evaluate_folder(unsw_dir, methods, limit=limit, progress=False, log=log)
                R.write_csv(results, out / "reconstruction.csv")
                s.add(f"On the first {limit} contactless captures of the UNSW-like set"
                      + ("" if ok_pipe else " (network unavailable: baselines only)")
                      + f"; per capture: `reconstruction.csv`; alone: `finger3d eval-recon --data {unsw_dir} "
                        f"--limit {limit}`:", "", "```", R.format_table(results), "```", "")
            except ImportError:
                s.add("`finger3d.evaluation.reconstruction` is not installed here.", "")
            except Exception as exc:  # noqa: BLE001 - the report goes on
                s.add(f"Failed: {type(exc).__name__}: {exc}", "")
            clock.stop("reconstruction table", t0)
            sections.append(s)
            flush(False)

        # ------------------------------------------------------------------ gallery
        if "gallery" not in cfg.skip and unsw_samples is not None:
            s = _Section("Sample gallery")
            t0 = clock.start()
            try:
                items = gallery_items(unsw_samples, "pipeline" if "pipeline" in sources else "oracle",
                                      config=pcfg if cfg.weights else None, pose_roll=pose_roll)
                paths = plot_gallery(items, figs / "gallery", "raw photo, prints by method, depth, depth error")
                _fig(s, paths, out, "Gallery: a front and a side capture")
            except Exception as exc:  # noqa: BLE001
                s.add(f"Failed: {type(exc).__name__}: {exc}", "")
            clock.stop("gallery", t0)
            sections.append(s)
            flush(False)
    return flush(True)


def dataclass_dict(obj) -> dict:
    import dataclasses
    return dataclasses.asdict(obj)


def gallery_items(samples, source_name: str = "oracle", n: int = 2, config=None,
                  pose_roll=None) -> list[dict[str, np.ndarray]]:
    """Panels for the gallery: the first front and the first right-pose capture (rotate
    methods with ``pose_roll[view]`` when given, see ``verification.with_pose_roll``)."""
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
            rec = finger3d.reconstruct(s.image, V.with_pose_roll(config, s, pose_roll))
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
            prints = V.OracleSource(pose_roll=pose_roll)(s, ("raw", "ellipsoidal", "rotate", "rotate+unwarp"))
            for m, p in prints.items():
                it[V.LABELS[m] + " (oracle)"] = p.image
        items.append(it)
    return items


