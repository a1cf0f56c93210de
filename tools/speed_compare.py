"""Per-stage pipeline time of this checkout beside an older revision's, in one process, runs
interleaved (so that a busy machine slows both alike).

    python tools/speed_compare.py --baseline REV [--repeats 7] [--threads 1]

REV's ``finger3d`` (and ``assets``) are extracted with ``git archive`` into a temporary folder
as the package ``finger3d_base`` (the pipeline imports itself relatively, so both load side by
side). For the full-size ds1 photo with the ds1 rig and without a rig, the shipped half-size
copy and the synthetic sample, each run is ``reconstruct`` + the ellipsoidal unwarp; printed:
medians (ms) per stage, the preprocessing's sub-stages, reconstruction + ellipsoidal, the
wall time of the whole, and the load average before and after.
"""
from __future__ import annotations

import argparse
import importlib
import os
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FULL = Path("/work/shared/data/ds1/raw/1/1_1_1_0.png")
CASES = [("ds1 full size, rig ds1", FULL, "ds1"), ("ds1 full size, no rig", FULL, None),
         ("ds1 half size (shipped)", ROOT / "assets/real/ds1/raw/1_1_1_0.png", None),
         ("synthetic sample", ROOT / "assets/samples/finger00000_c0_front.png", None)]
ROWS = ("load", "preprocess", "pp:segment", "pp:enhance", "pp:yaw", "pp:period", "pp:warp",
        "finger_check", "network", "integration", "unwarp:ellipsoidal", "rec+ellipsoidal", "wall")


def extract(rev: str, dest: Path) -> None:
    """``git archive REV finger3d assets`` into ``dest``, the package renamed finger3d_base."""
    tar = dest / "base.tar"
    with open(tar, "wb") as f:
        subprocess.run(["git", "-C", str(ROOT), "archive", rev, "finger3d", "assets"], stdout=f,
                       check=True)
    with tarfile.open(tar) as t:
        t.extractall(dest, filter="data")
    (dest / "finger3d").rename(dest / "finger3d_base")


def one_run(pkg, path: Path, rig) -> dict[str, float]:
    t0 = time.perf_counter()
    rec = pkg.reconstruct(str(path), rig=rig)
    rec.unwarp("ellipsoidal")
    wall = time.perf_counter() - t0
    out = dict(rec.timings)
    out.update({f"pp:{k}": v for k, v in rec.prep.timings.items()})
    out["rec+ellipsoidal"] = out["integration"] + out["unwarp:ellipsoidal"]
    out["wall"] = wall
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", required=True, help="git revision to compare with")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads (the network's: 1)")
    ap.add_argument("--export-repeats", type=int, default=3,
                    help="also time reconstruct + every export (finger3d run's work, default "
                         "options) on the full-size photo with the rig; 0 skips it")
    args = ap.parse_args(argv)
    import cv2

    cv2.setNumThreads(args.threads)
    tmp = Path(tempfile.mkdtemp(prefix="finger3d-base-"))
    try:
        extract(args.baseline, tmp)
        sys.path.insert(0, str(tmp))
        sys.path.insert(0, str(ROOT))
        pkgs = {"baseline": importlib.import_module("finger3d_base"),
                "now": importlib.import_module("finger3d")}
        load0 = os.getloadavg()
        print(f"baseline {args.baseline} vs this checkout; median of {args.repeats} interleaved "
              f"runs, ms; cv2 threads {cv2.getNumThreads()}; load average {load0[0]:.2f} "
              f"{load0[1]:.2f} {load0[2]:.2f} on {os.cpu_count()} CPUs")
        for label, path, rig in CASES:
            if not path.exists():
                print(f"\n{label}: {path} missing, skipped")
                continue
            runs = {k: [] for k in pkgs}
            for pkg in pkgs.values():                       # warm-up: weights, caches
                one_run(pkg, path, rig)
            for _ in range(args.repeats):
                for k, pkg in pkgs.items():
                    runs[k].append(one_run(pkg, path, rig))
            print(f"\n{label} ({path.name})")
            print(f"{'stage':<22}{'baseline':>10}{'now':>10}{'ratio':>8}")
            for row in ROWS:
                med = {k: statistics.median(r.get(row, 0.0) for r in v) * 1e3
                       for k, v in runs.items()}
                ratio = med["now"] / med["baseline"] if med["baseline"] > 0 else float("nan")
                print(f"{row:<22}{med['baseline']:>10.1f}{med['now']:>10.1f}{ratio:>8.2f}")
        if args.export_repeats > 0 and FULL.exists():
            secs = {k: [] for k in pkgs}
            parts = {k: [] for k in pkgs}
            out = tmp / "exports"
            for i in range(args.export_repeats + 1):               # the first is the warm-up
                for k, pkg in pkgs.items():
                    from importlib import import_module

                    export = import_module(f"{pkg.__name__}.export")
                    t0 = time.perf_counter()
                    rec = pkg.reconstruct(str(FULL), rig="ds1")
                    rep = export.export_reconstruction(rec, out / f"{k}{i}", export.ExportOptions())
                    if i:
                        secs[k].append(time.perf_counter() - t0)
                        parts[k].append(rep["timings_s"])
            print(f"\nreconstruct + every export (ellipsoidal print, NBIS minutiae + NFIQ2, "
                  f"mesh, maps, report), full size with the rig, median of {args.export_repeats}, ms")
            print(f"{'stage':<22}{'baseline':>10}{'now':>10}{'ratio':>8}")
            keys = [k for k in parts["now"][0] if k.startswith(("nbis", "mesh", "export_total"))]
            for key in keys + ["whole"]:
                med = {k: statistics.median(secs[k] if key == "whole" else
                                            [r.get(key, 0.0) for r in parts[k]]) * 1e3 for k in pkgs}
                print(f"{key:<22}{med['baseline']:>10.1f}{med['now']:>10.1f}"
                      f"{med['now'] / med['baseline']:>8.2f}")
        load1 = os.getloadavg()
        print(f"\nload average at the end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
