"""``finger3d bench``: time per stage (median of several runs) beside the paper's Table of time
costs, the issue's performance goals, and batch throughput with 1 and 2 Dask workers.

Timings are wall-clock seconds on this machine, whatever else runs on it: the load average is
printed with the table so that a busy machine can be recognised.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from .run import add_config_arguments, config_from_args, export_options_from_args

HELP = "time each stage (median of runs) beside the paper's time costs; batch throughput"

#: paper Table "Average time cost of each step" (s; MATLAB on a Xeon E5-2640 + 2 GTX 1080 Ti)
PAPER_SECONDS = {"preprocessing": 0.97, "gradient estimation": 0.46, "reconstruction": 0.68,
                 "unwarping": 1.07, "overall": 3.18}
PAPER_NONPARAMETRIC_S = 140.0
#: the issue's goals (s) on the 2-core machine, for a ~640x480 preprocessed image
GOALS = {"overall": 0.4, "reconstruction+ellipsoidal": 0.025, "nonparametric": 3.0}
GOAL_BATCH_SPEEDUP = 1.7
GOAL_WORKER_MB = 1500.0


def default_bench_image() -> Path:
    """The bundled real contactless view used by default (preprocessed frame ~660x440 px)."""
    from ..config import ASSETS_DIR

    return ASSETS_DIR / "real" / "ds1" / "raw" / "1_1_1_0.png"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--image", type=Path, default=None,
                        help="image to time (default: a bundled real contactless view)")
    parser.add_argument("--repeats", type=int, default=5, help="runs per stage (median; default 5)")
    parser.add_argument("--nonparametric-repeats", type=int, default=3,
                        help="runs of the non-parametric unwarp (default 3; 0 skips it)")
    parser.add_argument("--batch-images", type=int, default=8,
                        help="images per batch throughput run (default 8; 0 skips the batch part)")
    parser.add_argument("--batch-workers", default="1,2", help="worker counts to compare (default 1,2)")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    add_config_arguments(parser)


def time_stages(image, config, repeats: int, nonparametric_repeats: int) -> dict:
    """Median seconds per stage over ``repeats`` fresh reconstructions (after one warm-up)."""
    from ..pipeline import reconstruct

    rec = reconstruct(image, config)  # warm-up: weights, imports, caches
    rec.unwarp("ellipsoidal")
    runs: list[dict[str, float]] = []
    for _ in range(max(1, repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        rec = reconstruct(image, config)
        rec.unwarp("ellipsoidal")
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        runs.append({**rec.timings, "wall": wall, "cpu": cpu,
                     **{f"cpu:{k}": v for k, v in rec.cpu_seconds.items()}})
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}

    def rows(prefix: str) -> dict[str, float]:
        g = lambda k: med.get(prefix + k, 0.0)  # noqa: E731
        return {"preprocessing": (0.0 if prefix else g("load")) + g("preprocess") + g("finger_check"),
                "gradient estimation": g("network"), "reconstruction": g("integration"),
                "unwarping": g("unwarp:ellipsoidal"), "overall": med["cpu" if prefix else "wall"]}

    out = {
        "preprocessed_shape": list(rec.mask.shape),
        "input_shape": list(rec.input_shape),
        "runs": runs,
        "median": med,
        "rows": rows(""),
        "cpu_rows": rows("cpu:"),
        "reconstruction+ellipsoidal": statistics.median(
            r["integration"] + r["unwarp:ellipsoidal"] for r in runs),
    }
    if nonparametric_repeats > 0:
        secs = []
        for _ in range(nonparametric_repeats):
            r = rec.rerun(rec.config)
            r._unwarps.pop("nonparametric", None)
            r.unwarp("nonparametric")
            secs.append(r.timings["unwarp:nonparametric"])
        out["nonparametric"] = statistics.median(secs)
    return out


def time_batch(image: Path, n_images: int, worker_counts: list[int], config, options) -> dict:
    """Throughput (images/s, cluster start excluded) and peak RSS per worker for each count."""
    from ..batch import list_inputs, run_batch

    results = {}
    with tempfile.TemporaryDirectory(prefix="finger3d-bench-") as tmp:
        src = Path(tmp) / "in"
        src.mkdir()
        for i in range(n_images):
            shutil.copyfile(image, src / f"img{i:03d}{image.suffix}")
        for n in worker_counts:
            out = Path(tmp) / f"out{n}"
            items = list_inputs(src, out)
            s = run_batch(items, out, config, options, workers=n, progress=False)
            results[n] = {"images": s.ok + s.failed, "failed": s.failed, "seconds": s.seconds,
                          "startup_seconds": s.startup_seconds,
                          "images_per_second": s.images_per_second,
                          "cpu_seconds_per_image": s.cpu_seconds / max(s.ok + s.failed, 1),
                          "peak_rss_mb_per_worker": sorted(s.peak_rss_mb.values())}
    return results


def _spin(n: int) -> float:
    """Pure-Python integer arithmetic (no memory traffic, no library threads); its wall seconds."""
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i % 7
    return time.perf_counter() - t0


def parallel_ceiling(workers: int = 2, n: int = 6_000_000) -> float:
    """What this machine gives ``workers`` processes of pure compute: their throughput over one
    process's (``workers`` on a machine whose cores are all free and real). A batch's speed-up
    cannot exceed it; on the 2-vCPU development VM it measured 1.5 (the vCPUs share the host)."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    with ctx.Pool(workers) as pool:
        pool.map(_spin, [n // 20] * workers)                      # start-up out of the clock
        solo = pool.apply(_spin, (n,))
        together = pool.map(_spin, [n] * workers)
    return workers * solo / max(together)


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def run(args: argparse.Namespace) -> int:
    import cv2

    from ..io import load_image

    config = config_from_args(args)
    options = export_options_from_args(args)
    # one thread means one thread for OpenCV too (its pool would otherwise use every core)
    cv2.setNumThreads(max(1, int(config.network.threads)))
    image_path = args.image or default_bench_image()
    image, _ = load_image(image_path, config.preprocess.max_megapixels)
    load0 = os.getloadavg()
    print(f"finger3d bench: {image_path} ({image.shape[1]}x{image.shape[0]} px), "
          f"{os.cpu_count()} CPUs, load average {load0[0]:.2f}, cv2 threads {cv2.getNumThreads()}, "
          f"torch threads {config.network.threads}; median of {args.repeats} runs")
    stages = time_stages(str(image_path), config, args.repeats, args.nonparametric_repeats)
    h, w = stages["preprocessed_shape"]
    print(f"preprocessed frame {w}x{h} px (goals are for ~640x480)\n")
    print(f"{'step':<34}{'wall (s)':>10}{'CPU (s)':>9}{'paper (s)':>11}{'goal (s)':>10}  met (wall)")
    goal_rows = {"overall": GOALS["overall"]}
    for row, paper in PAPER_SECONDS.items():
        ours = stages["rows"][row]
        goal = goal_rows.get(row)
        met = "" if goal is None else ("yes" if ours <= goal else "NO")
        print(f"{row:<34}{_fmt(ours):>10}{_fmt(stages['cpu_rows'][row]):>9}{paper:>11.2f}"
              f"{_fmt(goal):>10}  {met}")
    rpe = stages["reconstruction+ellipsoidal"]
    cpu_rpe = stages["cpu_rows"]["reconstruction"] + stages["cpu_rows"]["unwarping"]
    print(f"{'reconstruction + ellipsoidal':<34}{_fmt(rpe):>10}{_fmt(cpu_rpe):>9}{1.75:>11.2f}"
          f"{GOALS['reconstruction+ellipsoidal']:>10.3f}  {'yes' if rpe <= GOALS['reconstruction+ellipsoidal'] else 'NO'}")
    if "nonparametric" in stages:
        npv = stages["nonparametric"]
        print(f"{'non-parametric unwarp':<34}{_fmt(npv):>10}{'':>9}{PAPER_NONPARAMETRIC_S:>11.2f}"
              f"{GOALS['nonparametric']:>10.3f}  {'yes' if npv <= GOALS['nonparametric'] else 'NO'}")
    med = stages["median"]
    print("\nall stages (median s): " + ", ".join(f"{k} {v:.3f}" for k, v in med.items()))
    print("CPU = process CPU seconds (all threads; torch uses "
          f"{config.network.threads}); 'preprocessing' wall includes reading the file")

    result = {"image": str(image_path), "load_average_start": load0, "stages": stages,
              "paper": PAPER_SECONDS, "goals": GOALS}
    if args.batch_images > 0:
        counts = [int(c) for c in args.batch_workers.split(",") if c.strip()]
        batch = time_batch(Path(image_path), args.batch_images, counts, config, options)
        print(f"\nbatch of {args.batch_images} images (full export: "
              f"{', '.join(options.methods)}, mesh {options.mesh}, minutiae {options.minutiae}, "
              f"NFIQ2 {options.nfiq2}); cluster start excluded")
        print(f"{'workers':>8}{'images/s':>10}{'seconds':>9}{'start (s)':>10}{'failed':>8}"
              f"{'CPU s/img':>10}  peak RSS per worker (MB)")
        for n, b in batch.items():
            rss = ", ".join(f"{m:.0f}" for m in b["peak_rss_mb_per_worker"])
            print(f"{n:>8}{b['images_per_second']:>10.3f}{b['seconds']:>9.2f}"
                  f"{b['startup_seconds']:>10.2f}{b['failed']:>8}{b['cpu_seconds_per_image']:>10.2f}  {rss}")
        if 1 in batch and 2 in batch and batch[1]["images_per_second"] > 0:
            speedup = batch[2]["images_per_second"] / batch[1]["images_per_second"]
            peak = max(m for b in batch.values() for m in b["peak_rss_mb_per_worker"])
            ceiling = parallel_ceiling(2)
            print(f"speed-up 2 vs 1 worker: {speedup:.2f}x (goal >= {GOAL_BATCH_SPEEDUP}x: "
                  f"{'yes' if speedup >= GOAL_BATCH_SPEEDUP else 'NO'}); max worker peak RSS "
                  f"{peak:.0f} MB (goal < {GOAL_WORKER_MB:.0f}: {'yes' if peak < GOAL_WORKER_MB else 'NO'})")
            print(f"this machine's ceiling for 2 processes of pure compute: {ceiling:.2f}x "
                  f"(the batch reaches {speedup / ceiling:.0%} of it)")
            result["batch_speedup"] = speedup
            result["parallel_ceiling"] = ceiling
        result["batch"] = batch
    load1 = os.getloadavg()
    result["load_average_end"] = load1
    print(f"\nload average at the end {load1[0]:.2f} (on a busy machine every number is slower)")
    if args.json:
        from ..io import write_json_atomic

        write_json_atomic(args.json, result)
    return 0
