"""``finger3d bench``: time per stage (median of several runs) beside the paper's Table of time
costs, the issue's performance goals, the network on torch and on ONNX Runtime side by side
(the synthetic sample and a full-size ds1 photo), and batch throughput with 1 and 2 Dask workers.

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
#: the runtimes compared in the network table (NetworkConfig.runtime)
RUNTIMES = ("torch", "onnxruntime")
#: a full-size (1280x1024) ds1 photo where the shared data set is present; the repository ships
#: half-size copies only (assets/real/ds1/raw/), used upsampled x2 when this is absent
FULL_SIZE_DS1 = Path("/work/shared/data/ds1/raw/1/1_1_1_0.png")
GOAL_WORKER_MB = 1500.0
#: issue 23's goals (s, one core): the whole pipeline with the ellipsoidal unwarp on a full-size
#: ds1 photo, reconstruction + ellipsoidal, and a warm ``finger3d run`` with every export
GOALS_23 = {"pipeline+ellipsoidal, full size": 0.10, "reconstruction+ellipsoidal": 0.010,
            "run with every export": 1.0}
#: issue 21's goal (s, one core): one three-view capture fused into one print
GOAL_FUSION = 1.5
#: the rows of the per-photo stage table (rec.timings keys; "pp:" = preprocessing sub-stages)
PHOTO_ROWS = ("load", "preprocess", "pp:segment", "pp:enhance", "pp:yaw", "pp:period",
              "pp:warp", "pp:quality", "finger_check", "network", "integration",
              "unwarp:ellipsoidal", "reconstruction+ellipsoidal", "wall", "cpu")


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
    parser.add_argument("--full-size-image", type=Path, default=None,
                        help=f"full-size photo for the network runtime table (default "
                             f"{FULL_SIZE_DS1} if present, else the shipped half-size copy x2)")
    parser.add_argument("--no-runtimes", action="store_true",
                        help="skip the torch / onnxruntime network table")
    parser.add_argument("--no-photos", action="store_true",
                        help="skip the per-stage table of the full-size ds1 photo (rig ds1 and "
                             "no rig), the shipped half-size copy and the synthetic sample")
    parser.add_argument("--export-repeats", type=int, default=3,
                        help="warm runs of reconstruct + every export (finger3d run's work, "
                             "default 3; 0 skips it)")
    parser.add_argument("--fusion-repeats", type=int, default=3,
                        help="runs of the three-view fusion of one ds1 capture (finger3d.reconstruct_views, "
                             "default 3; 0 skips it)")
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


def stage_photos(full_size: Path | None = None) -> list[tuple[str, object, str | None]]:
    """(label, image, rig) of the per-stage table: the full-size ds1 photo with the ds1 rig and
    without a rig (where the shared data set is present, else the shipped half-size copy x2),
    the shipped half-size copy and the synthetic sample."""
    imgs = runtime_images(full_size)
    full = [(label, img) for label, img in imgs if not label.startswith("synthetic")]
    out: list[tuple[str, object, str | None]] = []
    for label, img in full:
        name = label.removeprefix("full size ")
        out += [(f"full, rig ds1 ({name})", img, "ds1"), (f"full, no rig ({name})", img, None)]
    half = default_bench_image()
    out.append((f"half size ({half.name})", half, None))
    out += [(f"synthetic ({label.removeprefix('synthetic ')})", img, None)
            for label, img in imgs if label.startswith("synthetic")]
    return out


def time_photo(image, config, rig: str | None, repeats: int) -> dict:
    """Median seconds per stage (and the preprocessing's sub-stages) of ``repeats`` fresh
    ``reconstruct`` + ellipsoidal unwarp runs after one warm-up; ``wall`` is the whole."""
    from ..pipeline import get_estimator, reconstruct, weights_path

    reconstruct(image, config, rig=rig).unwarp("ellipsoidal")          # warm-up
    runs = []
    for _ in range(max(1, repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        rec = reconstruct(image, config, rig=rig)
        rec.unwarp("ellipsoidal")
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        pp = dict(rec.prep.timings)
        # what preprocess() spent after its own clock stopped: the ridge-quality figure
        pp["quality"] = max(rec.timings["preprocess"] - pp.get("total", 0.0), 0.0)
        runs.append({**rec.timings, **{f"pp:{k}": v for k, v in pp.items()},
                     "reconstruction+ellipsoidal": rec.timings["integration"]
                     + rec.timings["unwarp:ellipsoidal"], "wall": wall, "cpu": cpu})
    refined = get_estimator(rec.config.network).refiner is not None and rec.config.network.refine
    network = weights_path(rec.config.network).name + ("" if refined else " (no refiner)")
    return {"input_shape": list(rec.input_shape), "preprocessed_shape": list(rec.mask.shape),
            "network": network,
            "median": {k: statistics.median(r.get(k, 0.0) for r in runs) for k in PHOTO_ROWS},
            "runs": runs}


def print_photos(rows: list[tuple[str, dict]], repeats: int) -> None:
    """The per-stage table, one column per photo, with the paper's and issue 23's goals."""
    print(f"\nper stage and photo (reconstruct + ellipsoidal unwarp; median of {repeats} runs, "
          f"ms; pp: = preprocessing sub-stages; cpu = process CPU of the whole run)")
    heads = [label.split(" (")[0] for label, _ in rows]
    sizes = [f"{r['input_shape'][1]}x{r['input_shape'][0]}>"
             f"{r['preprocessed_shape'][1]}x{r['preprocessed_shape'][0]}" for _, r in rows]
    width = max(14, max(len(h) for h in heads + sizes) + 2)
    print("photos: " + "; ".join(label for label, _ in rows))
    print(f"{'stage':<28}" + "".join(f"{h:>{width}}" for h in heads))
    print(f"{'input -> preprocessed px':<28}" + "".join(f"{z:>{width}}" for z in sizes))
    for key in PHOTO_ROWS:
        print(f"{key:<28}" + "".join(f"{r['median'][key] * 1e3:>{width}.1f}" for _, r in rows))
    print("network: " + "; ".join(f"{h} {r['network']}" for h, (_, r) in zip(heads, rows)))
    full = [r for label, r in rows if label.startswith("full")]
    if full:
        worst = max(r["median"]["wall"] for r in full)
        g = GOALS_23["pipeline+ellipsoidal, full size"]
        print(f"goal: whole pipeline with the ellipsoidal unwarp, full-size photo <= {g:.2f} s: "
              f"{worst:.3f} s ({'met' if worst <= g else 'NOT met'}; paper "
              f"{PAPER_SECONDS['overall']:.2f} s)")
    rpe = max(r["median"]["reconstruction+ellipsoidal"] for _, r in rows)
    g = GOALS_23["reconstruction+ellipsoidal"]
    print(f"goal: reconstruction + ellipsoidal <= {g * 1e3:.0f} ms: worst photo {rpe * 1e3:.1f} ms "
          f"({'met' if rpe <= g else 'NOT met'}; paper "
          f"{PAPER_SECONDS['reconstruction'] + PAPER_SECONDS['unwarping']:.2f} s)")


def time_export(image, config, rig: str | None, options, repeats: int) -> dict:
    """Warm seconds of ``finger3d run``'s work on one photo: reconstruct + ``export_reconstruction``
    with ``options`` into a temporary folder (median of ``repeats`` after one warm-up), and the
    export's own timings (NBIS, mesh, total)."""
    from ..export import export_reconstruction
    from ..pipeline import reconstruct

    walls, reports = [], []
    with tempfile.TemporaryDirectory(prefix="finger3d-bench-export-") as tmp:
        export_reconstruction(reconstruct(image, config, rig=rig), Path(tmp) / "warm", options)
        for i in range(max(1, repeats)):
            t0 = time.perf_counter()
            rep = export_reconstruction(reconstruct(image, config, rig=rig), Path(tmp) / f"r{i}",
                                        options)
            walls.append(time.perf_counter() - t0)
            reports.append(rep["timings_s"])
    keys = [k for k in reports[0] if k.startswith(("nbis:", "mesh", "export_total"))]
    return {"seconds": statistics.median(walls), "runs": walls,
            "export": {k: statistics.median(r.get(k, 0.0) for r in reports) for k in keys}}


def runtime_images(full_size: Path | None = None) -> list[tuple[str, object]]:
    """(label, path or float image) for the network runtime table: the bundled synthetic
    sample and a full-size ds1 photo (``full_size``, else ``FULL_SIZE_DS1``, else the shipped
    half-size copy upsampled x2 with bicubic interpolation, labelled so)."""
    import cv2

    from ..config import ASSETS_DIR
    from ..io import load_image

    out: list[tuple[str, object]] = []
    synthetic = ASSETS_DIR / "samples" / "finger00000_c0_front.png"
    if synthetic.exists():
        out.append((f"synthetic {synthetic.name}", synthetic))
    full = full_size or (FULL_SIZE_DS1 if FULL_SIZE_DS1.exists() else None)
    if full is not None:
        out.append((f"full size {full.name}", full))
    else:
        half = default_bench_image()
        image, _ = load_image(half)
        big = cv2.resize(image, (2 * image.shape[1], 2 * image.shape[0]),
                         interpolation=cv2.INTER_CUBIC).clip(0, 1)
        out.append((f"{half.name} half size x2 (no full-size photo)", big))
    return out


def time_runtimes(images: list[tuple[str, object]], config, repeats: int) -> list[dict]:
    """Median seconds of the pipeline's "network" stage on each runtime of ``RUNTIMES`` for
    each image (runs interleaved, after one warm-up that also exports the ONNX graph), the
    runtime actually used (torch when onnxruntime is missing), and the agreement of the maps:
    max |gradient difference| (mm / preprocessed px) and max circular orientation difference
    (deg) inside the mask."""
    import dataclasses

    import numpy as np

    from ..pipeline import get_estimator, reconstruct

    rows = []
    for label, image in images:
        cfgs = {rt: dataclasses.replace(config, network=dataclasses.replace(config.network,
                                                                             runtime=rt))
                for rt in RUNTIMES}
        recs = {rt: reconstruct(image, cfg) for rt, cfg in cfgs.items()}   # warm-up
        secs: dict[str, list[float]] = {rt: [] for rt in RUNTIMES}
        cpu: dict[str, list[float]] = {rt: [] for rt in RUNTIMES}
        for _ in range(max(1, repeats)):
            for rt, cfg in cfgs.items():
                rec = reconstruct(image, cfg)
                secs[rt].append(rec.timings["network"])
                cpu[rt].append(rec.cpu_seconds.get("network", float("nan")))
        a, b = (recs[rt] for rt in RUNTIMES)
        dg = float(np.nanmax(np.abs(a.gradient - b.gradient)))
        do = np.abs(a.orientation - b.orientation) % 180.0
        rows.append({"image": label, "input_shape": list(a.input_shape),
                     "preprocessed_shape": list(a.mask.shape),
                     "used": {rt: get_estimator(cfg.network).runtime for rt, cfg in cfgs.items()},
                     "seconds": {rt: statistics.median(v) for rt, v in secs.items()},
                     "cpu_seconds": {rt: statistics.median(v) for rt, v in cpu.items()},
                     "runs": secs, "max_gradient_diff_mm_per_px": dg,
                     "max_orientation_diff_deg": float(np.nanmax(np.minimum(do, 180.0 - do)))})
    return rows


def print_runtimes(rows: list[dict], repeats: int, threads: int) -> None:
    """The network runtime table: torch and onnxruntime side by side, with the paper's."""
    print(f"\nnetwork stage per image, torch vs onnxruntime (median of {repeats} runs, "
          f"{threads} thread(s), runs interleaved; wall s, and process CPU s)")
    print(f"{'image':<44}{'input':>11}{'network in':>12}{'torch (s)':>11}{'ORT (s)':>9}"
          f"{'speed-up':>10}{'CPU torch':>11}{'CPU ORT':>9}{'paper (s)':>11}"
          f"{'max |dg| mm/px':>16}{'max dori deg':>14}")
    for r in rows:
        t, o = (r["seconds"][rt] for rt in RUNTIMES)
        ct, co = (r["cpu_seconds"][rt] for rt in RUNTIMES)
        ih, iw = r["input_shape"][:2]
        ph, pw = r["preprocessed_shape"]
        note = "" if r["used"]["onnxruntime"] == "onnxruntime" else "  (ORT missing: torch)"
        print(f"{r['image']:<44}{f'{iw}x{ih}':>11}{f'{pw}x{ph}':>12}{t:>11.3f}{o:>9.3f}"
              f"{t / o:>9.2f}x{ct:>11.3f}{co:>9.3f}{PAPER_SECONDS['gradient estimation']:>11.2f}"
              f"{r['max_gradient_diff_mm_per_px']:>16.1e}{r['max_orientation_diff_deg']:>14.1e}"
              f"{note}")


def fusion_capture() -> tuple[str, list[Path]]:
    """(label, the three views) of the capture the fusion is timed on: ds1 1_1 capture 1 at full
    size where the shared data set is present, else the shipped half-size copy."""
    full = [FULL_SIZE_DS1.with_name(f"1_1_1_{v}.png") for v in range(3)]
    if all(p.exists() for p in full):
        return "ds1 1_1 full size", full
    half = default_bench_image().parent
    return "ds1 1_1 half size (shipped)", [half / f"1_1_1_{v}.png" for v in range(3)]


def time_fusion(views: list[Path], config, repeats: int) -> dict:
    """Median wall and CPU seconds of ``reconstruct_views`` on one capture (after a warm-up),
    beside the single-view pipeline + ellipsoidal unwarp on its front view."""
    from ..fusion import reconstruct_views
    from ..pipeline import reconstruct

    reconstruct_views(views, "ds1")
    fused, single = [], []
    for _ in range(max(1, repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        reconstruct_views(views, "ds1")
        fused.append((time.perf_counter() - t0, time.process_time() - c0))
        t0, c0 = time.perf_counter(), time.process_time()
        reconstruct(views[0], config, rig="ds1").unwarp("ellipsoidal")
        single.append((time.perf_counter() - t0, time.process_time() - c0))
    med = lambda runs, i: statistics.median(r[i] for r in runs)  # noqa: E731
    return {"fused_wall": med(fused, 0), "fused_cpu": med(fused, 1),
            "single_wall": med(single, 0), "single_cpu": med(single, 1)}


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
          f"network on {config.network.runtime} with {config.network.threads} thread(s); "
          f"median of {args.repeats} runs")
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
    print("CPU = process CPU seconds (all threads; the network uses "
          f"{config.network.threads}); 'preprocessing' wall includes reading the file")

    result = {"image": str(image_path), "load_average_start": load0, "stages": stages,
              "paper": PAPER_SECONDS, "goals": GOALS}
    if not args.no_runtimes:
        runtimes = time_runtimes(runtime_images(args.full_size_image), config, args.repeats)
        print_runtimes(runtimes, args.repeats, config.network.threads)
        result["network_runtimes"] = runtimes
    if not args.no_photos:
        photos = [(label, time_photo(img, config, rig, args.repeats))
                  for label, img, rig in stage_photos(args.full_size_image)]
        print_photos(photos, args.repeats)
        result["photos"] = dict(photos)
    if args.export_repeats > 0:
        label, img, rig = stage_photos(args.full_size_image)[0]
        ex = time_export(img, config, rig, options, args.export_repeats)
        g = GOALS_23["run with every export"]
        parts = ", ".join(f"{k} {v:.3f}" for k, v in ex["export"].items())
        print(f"\nfinger3d run's work, warm, {label} (reconstruct + export: "
              f"{', '.join(options.methods)}, mesh {options.mesh}, minutiae {options.minutiae}, "
              f"NFIQ2 {options.nfiq2}): {ex['seconds']:.3f} s median of {args.export_repeats} "
              f"(goal <= {g:.1f} s: {'met' if ex['seconds'] <= g else 'NOT met'}); export: {parts}")
        result["export"] = ex
    if args.fusion_repeats > 0:
        label, views = fusion_capture()
        fu = time_fusion(views, config, args.fusion_repeats)
        print(f"\nthree-view fusion, {label} (finger3d.reconstruct_views, median of "
              f"{args.fusion_repeats}): {fu['fused_wall']:.3f} s wall, {fu['fused_cpu']:.3f} s CPU "
              f"(goal <= {GOAL_FUSION:.1f} s on one core: "
              f"{'met' if fu['fused_cpu'] <= GOAL_FUSION else 'NOT met'}); the single-view pipeline "
              f"+ ellipsoidal on its front view {fu['single_wall']:.3f} s wall, {fu['single_cpu']:.3f} s CPU")
        result["fusion"] = {"capture": label, **fu}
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
