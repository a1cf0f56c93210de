"""Benchmark and accuracy report of the geometric core (integration, unwarping, shape from silhouette).

Usage::

    nice -n 10 .venv/bin/python tools/bench_geometry.py [--runs 5] [--samples assets/samples]
        [--sections timing,pipeline,inversion,synth,sfs,ds1] [--baseline REV]
        [--figure docs/figures/ds1_silhouette_depth.png]

Every timing is the median of ``--runs`` runs, as CPU time of this process (``time.process_time``,
one thread: OpenCV is set to one thread) and as wall time; the CPU figure is the one-core cost
on a shared machine. ``--baseline REV`` (e.g. ``HEAD~3``) also loads ``finger3d/unwarp/`` and
``finger3d/surface/integrate.py`` as they were at that git revision and times them in the same
loop, run for run interleaved with the current code (a busy machine slows both alike). The
load average is printed with every timing table. Sections:

* ``timing``: integration and every unwarp on analytic 640x480 surfaces;
* ``pipeline``: integration (full resolution and the pipeline's ``resolution_divisor``) and the
  ellipsoidal unwarp on the network's gradient of the ``finger3d bench`` image, and their sum
  (the "reconstruction + ellipsoidal" goal);
* ``inversion``: position error of the coarse-grid backward map against the exact inversion
  (print space) and against the generator's exact unwarp, synthetic samples.

Accuracy figures:

* integration with the *true* gradient: depth RMSE (mm) on the whole mask and without a 3 px
  margin, two_path and least_squares, on a 640x480 analytic ellipsoid and on the synthetic
  samples (in the preprocessed frame);
* unwarping vs the generator's exact (u, v): RMS position error (mm) after the best similarity
  fit, per method and per pose, and the period spread (coefficient of variation of the local
  ridge period) of each print;
* shape from silhouette on the synthetic three-view sets: depth RMSE (mm) per view vs truth;
* ds1 (real, three cameras): SfS depth figure, and the period spread raw vs unwarped with the SfS
  gradient of each view.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")       # one core (before numpy / scipy load)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import glob
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import scipy.ndimage as ndi

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from finger3d.surface.integrate import integrate  # noqa: E402
from finger3d.surface.silhouette import shape_from_silhouette  # noqa: E402
from finger3d.units import PIXEL_MM, PRINT_PIXEL_MM  # noqa: E402
from finger3d.config import UnwarpConfig  # noqa: E402
from finger3d.unwarp import METHODS, unwarp  # noqa: E402

DS1_PIXEL_MM = 1.16 * 0.5 / 9.1  # ds1 raw px ~1.16 device px, device period 9.1 px = 0.5 mm


def timed(fn, runs: int):
    """(median CPU s, median wall s, last result)."""
    cpu, wall, out = [], [], None
    for _ in range(runs):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return float(np.median(cpu)), float(np.median(wall)), out


def timed_pair(fns: dict, runs: int) -> dict:
    """{name: (median CPU s, median wall s, last result)}, the functions run interleaved."""
    cpu = {k: [] for k in fns}
    wall = {k: [] for k in fns}
    out = {}
    for _ in range(runs):
        for k, fn in fns.items():
            c0, w0 = time.process_time(), time.perf_counter()
            out[k] = fn()
            cpu[k].append(time.process_time() - c0)
            wall[k].append(time.perf_counter() - w0)
    return {k: (float(np.median(cpu[k])), float(np.median(wall[k])), out[k]) for k in fns}


BASELINE: dict = {}   # "unwarp", "integrate": modules of --baseline REV (empty: none)


def load_baseline(rev: str) -> dict:
    """finger3d/unwarp/ and finger3d/surface/integrate.py at git revision ``rev``, imported as
    ``finger3d._baseline_unwarp`` and ``finger3d.surface._baseline_integrate`` (their relative
    imports resolve to the current finger3d package)."""
    import importlib.util
    import subprocess
    import tempfile

    def show(path: str) -> str:
        return subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"],
                              capture_output=True, text=True, check=True).stdout

    tmp = Path(tempfile.mkdtemp(prefix="finger3d-baseline-"))
    names = subprocess.run(["git", "-C", str(ROOT), "ls-tree", "--name-only", rev,
                            "finger3d/unwarp/"], capture_output=True, text=True,
                           check=True).stdout.split()
    (tmp / "unwarp").mkdir()
    for n in names:
        if n.endswith(".py"):
            (tmp / "unwarp" / Path(n).name).write_text(show(n))
    (tmp / "integrate.py").write_text(show("finger3d/surface/integrate.py"))
    import finger3d.surface  # noqa: F401 - parent packages of the baseline modules

    mods = {}
    for key, name, path, sub in (
            ("unwarp", "finger3d._baseline_unwarp", tmp / "unwarp" / "__init__.py", [str(tmp / "unwarp")]),
            ("integrate", "finger3d.surface._baseline_integrate", tmp / "integrate.py", None)):
        spec = importlib.util.spec_from_file_location(name, path, submodule_search_locations=sub)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        mods[key] = mod
    return mods


def _load() -> str:
    la = os.getloadavg()
    return f"load average {la[0]:.2f} {la[1]:.2f} {la[2]:.2f}"


def _variants(name: str, current, baseline_name: str) -> dict:
    """{label: fn} of the current function and, with --baseline, the baseline one."""
    fns = {"current": current}
    if BASELINE:
        fns[f"baseline {BASELINE['rev']}"] = getattr(BASELINE[baseline_name], name)
    return fns


def similarity_rms_mm(u, v, ut, vt, valid) -> float:
    from surface_helpers import similarity_rms_mm as f

    return f(u, v, ut, vt, valid)


def surface_spread(results: dict, src_mask: np.ndarray, erode_px: int = 20) -> dict[str, float]:
    """Period spread over the *same surface points* for several unwarps of one view.

    The local period map of each print (``ridges.ridge_period_map``) is sampled at the forward
    map (u, v) of the source pixels, over source pixels inside the source mask eroded by
    ``erode_px`` where every print has a value; the spread is std / mean there. Unlike the
    spread over the print area, this weights each piece of skin once, whatever its area in the
    print (an unwarp enlarges the blurry flanks of a real photo).
    """
    from finger3d.ridges import ridge_period_map
    from finger3d.unwarp.maps import _sample

    core = ndi.binary_erosion(src_mask, iterations=erode_px)
    samples = {}
    for name, r in results.items():
        pmap = ridge_period_map(r.image, r.mask)
        u = np.where(core, np.nan_to_num(r.u), -1)
        v = np.where(core, np.nan_to_num(r.v), -1)
        val = cv2.remap(np.nan_to_num(pmap, nan=-1).astype(np.float32), u.astype(np.float32),
                        v.astype(np.float32), cv2.INTER_NEAREST, borderValue=-1)
        samples[name] = np.where(val > 0, val, np.nan)
    common = core & np.all([np.isfinite(x) for x in samples.values()], axis=0)
    if common.sum() < 100:
        return {name: float("nan") for name in results}
    return {name: float(np.std(x[common]) / np.mean(x[common])) for name, x in samples.items()}


def rmse(a, b, region) -> float:
    e = (a - b)[region]
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan")


# ------------------------------------------------------------------------------ sections

def section_timing(runs: int) -> None:
    from surface_helpers import cylinder, ellipsoid

    print(f"== timing and integration accuracy, 640x480 analytic ellipsoid (true gradient); {_load()} ==")
    s = ellipsoid()
    no_margin = ndi.binary_erosion(s.mask, iterations=3)
    for method in ("two_path", "least_squares"):
        for k in ((1,) if method == "two_path" else (1, 4)):
            fns = {lab: (lambda f=f: f(s.gradient[0], s.gradient[1], s.mask, method,
                                       **({"resolution_divisor": k} if k > 1 else {})))
                   for lab, f in _variants("integrate", integrate, "integrate").items()
                   if k == 1 or lab == "current"}
            for lab, (cpu, wall, r) in timed_pair(fns, runs).items():
                truth = s.depth - s.depth[r.start_xy[1], r.start_xy[0]]
                print(f"integrate {method:14s} k={k} [{lab}] whole {rmse(r.depth, truth, s.mask):.5f} mm  "
                      f"no-margin {rmse(r.depth, truth, no_margin):.5f} mm  cpu {cpu * 1e3:.1f} ms  "
                      f"wall {wall * 1e3:.1f} ms  CG iterations {r.iterations}")
    c = cylinder()
    img = np.random.default_rng(0).random(c.mask.shape).astype(np.float32)
    g32 = c.gradient.astype(np.float32)     # the pipeline's gradient is float32
    from finger3d.config import UnwarpConfig

    cfg = UnwarpConfig()
    start = (240, 320)
    for method in METHODS:
        n = runs if method != "nonparametric" else max(1, min(runs, 3))
        fns = {lab: (lambda f=f: f(img, g32, c.mask, method, cfg, depth=c.depth, start=start))
               for lab, f in _variants("unwarp", unwarp, "unwarp").items()}
        for lab, (cpu, wall, r) in timed_pair(fns, n).items():
            extra = f"  energy {r.energy_initial:.4f} -> {r.energy:.4f} mm^2" if r.energy is not None else ""
            print(f"unwarp {method:14s} (cylinder 640x480, float32 gradient, maps + remap) [{lab}] "
                  f"cpu {cpu * 1e3:.1f} ms  wall {wall * 1e3:.1f} ms  print {r.image.shape}{extra}")
    print(f"({_load()})")


def section_pipeline(runs: int) -> None:
    """Integration + ellipsoidal unwarp on the network's gradient of the ``finger3d bench`` image."""
    import finger3d
    from finger3d.commands.bench import default_bench_image
    from finger3d.config import IntegrationConfig, UnwarpConfig

    rec = finger3d.reconstruct(str(default_bench_image()))
    g, mask, img = rec.gradient, rec.mask, rec.prep.image
    k = IntegrationConfig().resolution_divisor
    print(f"== pipeline arrays: network gradient of {default_bench_image().name}, preprocessed "
          f"{mask.shape[1]}x{mask.shape[0]} px; {_load()} ==")
    cfg = UnwarpConfig()
    full = integrate(g[0], g[1], mask, "least_squares", rtol=1e-7, maxiter=1000)
    start = full.start_xy
    fns = {"integrate k=1 [current]": lambda: integrate(g[0], g[1], mask, "least_squares"),
           f"integrate k={k} [current]": lambda: integrate(g[0], g[1], mask, "least_squares",
                                                          resolution_divisor=k),
           "unwarp ellipsoidal [current]": lambda: unwarp(img, g, mask, "ellipsoidal", cfg,
                                                          start=start)}
    if BASELINE:
        rev = BASELINE["rev"]
        fns[f"integrate k=1 [baseline {rev}]"] = lambda: BASELINE["integrate"].integrate(
            g[0], g[1], mask, "least_squares")
        fns[f"unwarp ellipsoidal [baseline {rev}]"] = lambda: BASELINE["unwarp"].unwarp(
            img, g, mask, "ellipsoidal", cfg, start=start)
    res = timed_pair(fns, runs)
    for lab, (cpu, wall, r) in res.items():
        extra = ""
        if lab.startswith("integrate"):
            extra = (f"  CG iterations {r.iterations}, depth RMSE vs converged full-resolution "
                     f"least squares {rmse(r.depth, full.depth, mask):.4f} mm")
        print(f"{lab:34s} cpu {cpu * 1e3:6.1f} ms  wall {wall * 1e3:6.1f} ms{extra}")
    for tag in ["current"] + ([f"baseline {BASELINE['rev']}"] if BASELINE else []):
        ik = f"integrate k={k} [{tag}]" if tag == "current" else f"integrate k=1 [{tag}]"
        u = f"unwarp ellipsoidal [{tag}]"
        print(f"reconstruction + ellipsoidal [{tag}] ({ik.split(' [')[0]}): cpu "
              f"{(res[ik][0] + res[u][0]) * 1e3:.1f} ms  wall {(res[ik][1] + res[u][1]) * 1e3:.1f} ms "
              f"(goal 25 ms)")
    print(f"({_load()})")


def section_inversion(folder: Path) -> None:
    """Coarse-grid backward map vs the exact inversion (step 1 on every source pixel)."""
    import functools

    import finger3d.unwarp as uw
    from finger3d.unwarp.maps import invert_separable
    from surface_helpers import sample_view

    print("== backward-map inversion: defaults vs exact (step 1, every source px) ==")

    def run(img, g, m, method, **kw):
        uw.invert_separable = functools.partial(invert_separable, **kw)
        try:
            return unwarp(img, g, m, method)
        finally:
            uw.invert_separable = invert_separable

    def print_space(r) -> np.ndarray:
        fu = cv2.remap(r.u, r.map_x, r.map_y, cv2.INTER_LINEAR, borderValue=np.nan)
        fv = cv2.remap(r.v, r.map_x, r.map_y, cv2.INTER_LINEAR, borderValue=np.nan)
        yy, xx = np.mgrid[:r.map_x.shape[0], :r.map_x.shape[1]]
        e = np.hypot(fu - xx, fv - yy) * PRINT_PIXEL_MM
        return e[r.mask & np.isfinite(e)]

    def vs_truth(r, uv) -> float:
        tu = cv2.remap(uv[0].astype(np.float32), r.map_x, r.map_y, cv2.INTER_LINEAR, borderValue=np.nan)
        tv = cv2.remap(uv[1].astype(np.float32), r.map_x, r.map_y, cv2.INTER_LINEAR, borderValue=np.nan)
        yy, xx = np.mgrid[:r.map_x.shape[0], :r.map_x.shape[1]]
        ok = r.mask & np.isfinite(tu) & np.isfinite(tv)
        return similarity_rms_mm(xx.astype(np.float32), yy.astype(np.float32), tu, tv, ok)

    for view in ("front", "left", "right"):
        try:
            prep, t, valid, _ = sample_view(0, view)
        except BaseException as exc:  # noqa: BLE001 - pytest.skip outside pytest
            print(f"  {view}: sample missing ({exc})")
            continue
        for method in ("ellipsoidal", "cylindrical"):
            exact = run(prep.image, t["gradient"], valid, method, step=1, source_step=1)
            default = unwarp(prep.image, t["gradient"], valid, method)
            ee, ed = print_space(exact), print_space(default)
            print(f"  finger 0 {view:5s} {method:12s} print-space error (mm): exact RMS "
                  f"{np.sqrt(np.mean(ee ** 2)):.4f}, default RMS {np.sqrt(np.mean(ed ** 2)):.4f} "
                  f"p99 {np.percentile(ed, 99):.4f}; print vs generator's unwarp (similarity RMS "
                  f"mm): exact {vs_truth(exact, t['uv']):.4f}, default {vs_truth(default, t['uv']):.4f}")


def load_samples(folder: Path) -> dict[tuple[str, str], dict[str, tuple[np.ndarray, object]]]:
    """{(finger, capture): {view: (image uint8, GroundTruth)}} from a samples folder."""
    from finger3d.synth.truth import load_truth

    sets: dict = {}
    for npz in sorted(glob.glob(str(folder / "*_c*_*.npz"))):
        stem = Path(npz).stem
        finger, cap, view = stem.split("_")
        png = Path(npz).with_suffix(".png")
        if view not in ("front", "left", "right") or not png.exists():
            continue
        img = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
        sets.setdefault((finger, cap), {})[view] = (img, load_truth(npz))
    return sets


def to_prep_frame(img: np.ndarray, truth, prep=None) -> tuple:
    """Preprocess the image (unless ``prep`` is given); truth maps (and uv) in its frame."""
    from finger3d.groundtruth import truth_to_preprocessed
    from finger3d.preprocess import preprocess, to_preprocessed

    prep = preprocess(img.astype(np.float32) / 255.0) if prep is None else prep
    t = truth_to_preprocessed(truth, prep)
    uv = np.stack([to_preprocessed(np.where(truth.mask, truth.uv[k], np.nan).astype(np.float32),
                                   prep.transform, prep.shape) for k in range(2)])
    valid = t["valid"] & np.isfinite(uv).all(0)
    return prep, t, uv, valid


RIG = "rotate+unwarp@rig"     # rotate+unwarp with the rig's known +-45 deg roll (side views)
SYNTH_METHODS = METHODS + (RIG,)


def section_synth(folder: Path, runs: int, shape: str = "true") -> None:
    """Integration (true gradient) and unwarping accuracy vs the generator's uv. ``shape``: the
    unwarps use the true gradient and depth ("true"), or the pipeline's network gradient and
    integrated depth on the pipeline's mask ("network"; integration rows then skipped)."""
    from finger3d.ridges import period_spread

    sets = load_samples(folder)
    print(f"== synthetic samples in {folder}: {sum(len(v) for v in sets.values())} views, "
          f"{shape} shape ==")
    table: dict[tuple[str, str], list[float]] = {}
    spread: dict[tuple[str, str], list[float]] = {}
    ints: dict[str, list[tuple[float, float]]] = {"two_path": [], "least_squares": []}
    np_stats = []
    sspread: dict[tuple[str, str], list[float]] = {}
    for (finger, cap), views in sets.items():
        for view, (img, truth) in views.items():
            if shape == "network":
                from finger3d.pipeline import reconstruct

                rec = reconstruct(img.astype(np.float32) / 255.0)
                prep, t, uv, valid = to_prep_frame(img, truth, rec.prep)
                g, depth, umask = rec.gradient, rec.depth, rec.mask
            else:
                prep, t, uv, valid = to_prep_frame(img, truth)
                g, depth, umask = t["gradient"], t["depth"], valid
            no_margin = ndi.binary_erosion(valid, iterations=3)
            for method in ints if shape == "true" else ():
                r = integrate(g[0], g[1], valid, method)
                tz = t["depth"] - t["depth"][r.start_xy[1], r.start_xy[0]]
                ints[method].append((rmse(r.depth, tz, valid), rmse(r.depth, tz, no_margin)))
            pose = "front" if view == "front" else "side"
            line = []
            results = {}
            rig_roll = {"left": -45.0, "right": 45.0}.get(view)
            for method in SYNTH_METHODS:
                if method == RIG and rig_roll is None:
                    continue
                cfg = UnwarpConfig(roll_deg=rig_roll) if method == RIG else None
                r = unwarp(prep.image, g, umask, method.split("@")[0], cfg, depth=depth)
                results[method] = r
                ok = valid & umask & np.isfinite(r.u)
                e = similarity_rms_mm(r.u, r.v, uv[0], uv[1], ok)
                ps = period_spread(r.image, r.mask)
                table.setdefault((method, pose), []).append(e)
                spread.setdefault((method, pose), []).append(ps)
                line.append(f"{method}={e:.3f}")
                if method == "nonparametric":
                    np_stats.append((r.seconds, r.energy_initial, r.energy))
            roll = truth.meta.get("pose", {}).get("roll_deg")
            print(f"{finger} {cap} {view:5s} (roll {roll:+.1f}) uv RMS mm: " + " ".join(line))
            same = {k: r for k, r in results.items() if k != RIG}   # comparable with earlier runs
            for method, x in surface_spread(same, valid).items():
                sspread.setdefault((method, pose), []).append(x)
    for method in ints if shape == "true" else ():
        a = np.array(ints[method])
        print(f"integrate {method:14s} true gradient, preprocessed frame, median over views: "
              f"whole {np.median(a[:, 0]):.5f} mm  no-margin {np.median(a[:, 1]):.5f} mm  "
              f"(max {a[:, 0].max():.5f} / {a[:, 1].max():.5f})")
    print("unwarp accuracy: median RMS position error (mm) after a similarity fit vs true uv")
    for pose in ("front", "side"):
        print(f"  {pose:5s} " + "  ".join(f"{m}={np.median(table[(m, pose)]):.3f}"
                                         for m in SYNTH_METHODS if (m, pose) in table))
    print("period spread (CV of the local ridge period), median")
    for pose in ("front", "side"):
        print(f"  {pose:5s} " + "  ".join(f"{m}={np.median(spread[(m, pose)]):.4f}"
                                         for m in SYNTH_METHODS if (m, pose) in spread))
    print("period spread over the same surface points (CV), median")
    for pose in ("front", "side"):
        print(f"  {pose:5s} " + "  ".join(f"{m}={np.nanmedian(sspread[(m, pose)]):.4f}"
                                         for m in SYNTH_METHODS if (m, pose) in sspread))
    if np_stats:
        a = np.array(np_stats)
        print(f"nonparametric: median wall {np.median(a[:, 0]):.2f} s, energy "
              f"{np.median(a[:, 1]):.2f} -> {np.median(a[:, 2]):.2f} mm^2 (median over views)")


def _upright(img: np.ndarray, tip: str) -> np.ndarray:
    return {"up": img, "left": np.rot90(img, -1), "right": np.rot90(img, 1), "down": img[::-1, ::-1]}[tip]


def section_sfs(folder: Path) -> None:
    """SfS on synthetic three-view sets in the image frame (true masks, tip up)."""
    sets = load_samples(folder)
    print("== shape from silhouette on synthetic three-view sets (true masks, image frame) ==")
    errs = {"front": [], "right": [], "left": []}
    for (finger, cap), views in sets.items():
        if not all(v in views for v in ("front", "left", "right")):
            continue
        tr = {v: views[v][1] for v in views}
        mm_px = float(np.mean([tr[v].meta["mm_per_px_at_pad"] for v in tr]))
        # undo the in-plane yaw (same for the three views) so that the finger axis is vertical
        yaw = float(tr["front"].meta["pose"]["yaw_deg"])
        h, w = tr["front"].mask.shape
        rot = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), -yaw, 1.0)

        def up(a, nearest=False):
            return cv2.warpAffine(a, rot, (w, h), flags=cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR,
                                  borderValue=np.nan if not nearest else 0)

        masks = {v: up(tr[v].mask.astype(np.uint8), True).astype(bool) for v in tr}
        shape = shape_from_silhouette(masks["front"], masks["right"], masks["left"], pixel_mm=mm_px)
        line = []
        for v, est in (("front", shape.depth_front), ("right", shape.depth_right), ("left", shape.depth_left)):
            truth = up(np.where(tr[v].mask, tr[v].depth, np.nan).astype(np.float32))
            both = np.isfinite(truth) & np.isfinite(est) & ndi.binary_erosion(masks[v], iterations=3)
            est_z = est - np.nanmedian((est - truth)[both])   # same zero: align the medians
            e = rmse(est_z, truth, both)
            errs[v].append(e)
            line.append(f"{v}={e:.3f}")
        print(f"{finger} {cap} SfS depth RMSE mm: " + " ".join(line))
    for v, e in errs.items():
        if e:
            print(f"  median {v}: {np.median(e):.3f} mm")


def _ds1_sets(folder: Path) -> dict[str, dict[int, np.ndarray]]:
    sets: dict[str, dict[int, np.ndarray]] = {}
    for p in sorted(glob.glob(str(folder / "*_*_*_[012].png"))):
        stem = Path(p).stem
        key, view = stem.rsplit("_", 1)
        sets.setdefault(key, {})[int(view)] = cv2.imread(p, cv2.IMREAD_GRAYSCALE)
    return {k: v for k, v in sets.items() if len(v) == 3}


def _common_shape(imgs: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
    """Pad (bottom / right, with 0) the views to one shape."""
    h = max(v.shape[0] for v in imgs.values())
    w = max(v.shape[1] for v in imgs.values())
    return {k: np.pad(v, ((0, h - v.shape[0]), (0, w - v.shape[1]))) for k, v in imgs.items()}


def _depth_gradient_in_prep(depth_in: np.ndarray, prep) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Depth (input frame, mm) -> (depth, gradient mm/px, mask) in the preprocessed frame."""
    from finger3d.preprocess import to_preprocessed

    d = to_preprocessed(np.where(np.isfinite(depth_in), depth_in, np.nan).astype(np.float32),
                        prep.transform, prep.shape)
    m = ndi.binary_erosion(prep.mask & np.isfinite(d), iterations=2)
    dd = np.where(m, d, np.nan)
    gy, gx = np.gradient(np.where(m, dd, 0.0))
    valid = ndi.binary_erosion(m, iterations=1)
    g = np.stack([np.where(valid, gx, np.nan), np.where(valid, gy, np.nan)]).astype(np.float32)
    return np.where(valid, dd, np.nan), g, valid


def section_ds1(folder: Path, figure: Path | None) -> None:
    """SfS on the ds1 raw views (tip left -> rotated up) and the period spread raw vs unwarped.

    Gradient sources: the SfS depth of each view (view 1 taken as the camera on the finger's +X
    side after the rotation; the swapped assignment is reported too), and the monocular ellipse
    prior of each view's own silhouette.
    """
    from finger3d.config import PreprocessConfig
    from finger3d.preprocess import preprocess, segment_finger
    from finger3d.ridges import period_spread
    from finger3d.surface.silhouette import ellipse_prior

    sets = _ds1_sets(folder)
    print(f"== ds1: {len(sets)} three-view sets in {folder} ==")
    cfg = PreprocessConfig()
    fig_rows = []
    methods = ("raw", "cylindrical", "ellipsoidal", "rotate+unwarp")
    spreads: dict[tuple[str, str], list[float]] = {}
    surf_spreads: dict[str, list[float]] = {}
    for key, views in sets.items():
        ups = _common_shape({k: np.ascontiguousarray(_upright(v, "left")) for k, v in views.items()})
        masks = {k: segment_finger(v.astype(np.float32) / 255.0, cfg)[0] for k, v in ups.items()}
        shape = shape_from_silhouette(masks[0], masks[1], masks[2], pixel_mm=DS1_PIXEL_MM)
        swapped = shape_from_silhouette(masks[0], masks[2], masks[1], pixel_mm=DS1_PIXEL_MM)
        sources = {
            "sfs": {0: shape.depth_front, 1: shape.depth_right, 2: shape.depth_left},
            "sfs_swapped": {1: swapped.depth_left, 2: swapped.depth_right},
        }
        fig_rows.append((key, ups, sources["sfs"]))
        print(f"{key}: median b/a {np.nanmedian(shape.b / shape.a):.2f}, median a "
              f"{np.nanmedian(shape.a):.2f} mm, axis x {shape.axis_x_mm:.1f} mm")
        for k in (0, 1, 2):
            try:
                prep = preprocess(ups[k].astype(np.float32) / 255.0)
            except Exception as exc:  # noqa: BLE001 - report and go on
                print(f"  view {k}: preprocess failed: {exc}")
                continue
            prior_d, prior_g = ellipse_prior(prep.mask, 0.8, pixel_mm=PIXEL_MM)
            inputs = {"prior": (prior_d, prior_g, prep.mask & np.isfinite(prior_g).all(0))}
            for name, depths in sources.items():
                if k in depths:
                    inputs[name] = _depth_gradient_in_prep(depths[k], prep)
            line = []
            results = {}
            for name, (dd, g, valid) in inputs.items():
                if valid.sum() < 1000:
                    continue
                for method in methods:
                    if method == "raw" and name != "prior":
                        continue
                    label = "-" if method == "raw" else name
                    r = unwarp(prep.image, g, valid, method, depth=dd)
                    results[f"{label}:{method}"] = r
                    ps = period_spread(r.image, r.mask)
                    spreads.setdefault((label, method), []).append(ps)
                    line.append(f"{label}:{method}={ps:.4f}")
            print(f"  view {k} period spread (print area): " + " ".join(line))
            same = surface_spread(results, prep.mask)
            for key2, x in same.items():
                surf_spreads.setdefault(key2, []).append(x)
            print(f"  view {k} period spread (same surface points): "
                  + " ".join(f"{a}={b:.4f}" for a, b in same.items()))
    print("ds1 period spread, median over views (raw vs unwarped with each gradient source):")
    for (name, method), v in spreads.items():
        print(f"  print area    {name:12s} {method:14s} {np.median(v):.4f}  (n={len(v)})")
    for name, v in surf_spreads.items():
        print(f"  same points   {name:27s} {np.nanmedian(v):.4f}  (n={np.isfinite(v).sum()})")
    if figure is not None and fig_rows:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        n = min(3, len(fig_rows))
        fig, axes = plt.subplots(n, 6, figsize=(15, 3.2 * n), squeeze=False)
        for i, (key, ups, depths) in enumerate(fig_rows[:n]):
            for k in range(3):
                axes[i, 2 * k].imshow(ups[k], cmap="gray")
                axes[i, 2 * k].set_title(f"{key} view {k}")
                im = axes[i, 2 * k + 1].imshow(depths[k], cmap="viridis")
                axes[i, 2 * k + 1].set_title("SfS depth (mm)")
                fig.colorbar(im, ax=axes[i, 2 * k + 1], fraction=0.046)
        for a in axes.ravel():
            a.set_xticks([])
            a.set_yticks([])
        fig.tight_layout()
        figure.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(figure, dpi=80)
        print(f"figure written: {figure}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--samples", type=Path, default=ROOT / "assets" / "samples")
    ap.add_argument("--ds1", type=Path, default=ROOT / "assets" / "real" / "ds1" / "raw")
    ap.add_argument("--sections", default="timing,synth,sfs,ds1",
                    help="comma list of timing, pipeline, inversion, synth, sfs, ds1")
    ap.add_argument("--shape", choices=("true", "network"), default="true",
                    help="synth section: unwarp with the true shape or the pipeline's network shape")
    ap.add_argument("--baseline", default=None, metavar="REV",
                    help="also time finger3d/unwarp and surface/integrate.py of this git revision")
    ap.add_argument("--figure", type=Path, default=ROOT / "docs" / "figures" / "ds1_silhouette_depth.png")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    sections = set(args.sections.split(","))
    if args.baseline:
        BASELINE.update(load_baseline(args.baseline), rev=args.baseline)
    if "timing" in sections:
        section_timing(args.runs)
    if "pipeline" in sections:
        section_pipeline(args.runs)
    if "inversion" in sections:
        section_inversion(args.samples)
    if "synth" in sections:
        section_synth(args.samples, args.runs, args.shape)
    if "sfs" in sections:
        section_sfs(args.samples)
    if "ds1" in sections:
        section_ds1(args.ds1, args.figure)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
