"""Evaluate the fused three-view print (finger3d.reconstruct_views), issue 21.

ds1 (real, full-size photos): every finger's fused print of capture 1 against the device (SIRE)
print of capture 2 of every finger (NBIS bozorth3): median genuine score, EER; beside it each
view's own print in the fused geometry, the single-view pipeline (finger3d.reconstruct with the
ds1 rig, ellipsoidal unwarp) per view, and device vs device (SIRE 1 vs SIRE 2).

Synthetic three-view set (front/left/right with truth): the fused print's position error (mm
RMS after the best rigid motion) against the exact rolled coordinates (truth uv), and CL-C EER
(fused print vs each finger's contact print) beside the oracle's single-view front unwarp
(true shape, OracleSource) and the exact unwarp of the front (TruthUvSource).

    python tools/fusion_eval.py --ds1 /work/shared/data/ds1 --synthetic data-cache/fusion12
    python tools/fusion_eval.py --synthetic assets/samples --no-ds1     # the bundled 3 fingers
"""
from __future__ import annotations

import argparse
import csv
import json
import time
import warnings
from pathlib import Path

import numpy as np


def _eer(scores: dict[tuple[str, str], int]) -> tuple[float, float, list[float]]:
    """(median genuine, EER %, genuine scores) of {(probe finger, reference finger): score}."""
    from finger3d.evaluation import metrics

    gen = [s for (a, b), s in scores.items() if a == b]
    imp = [s for (a, b), s in scores.items() if a != b]
    return float(np.median(gen)), metrics.eer(gen, imp).percent, gen


def _score_all(probes: dict, refs: dict) -> dict:
    from finger3d.evaluation import matching

    return {(f, g): matching.compare(t, r) for f, t in probes.items() for g, r in refs.items()}


def ds1(root: str, angles: list[float] | None = None, singles: bool = True) -> dict:
    import cv2

    from finger3d.evaluation import matching
    from finger3d.evaluation.protocols import ds1_samples
    from finger3d.evaluation.verification import contact_print
    from finger3d.fusion import reconstruct_views, views_from_rig

    samples = ds1_samples(root)
    fingers = sorted({s.finger for s in samples if s.kind == "contactless"})
    sire = {(s.finger, s.capture): s for s in samples if s.kind == "contact"}
    refs, refs1 = {}, {}
    for f in fingers:
        c = contact_print(sire[(f, 2)])
        refs[f] = matching.extract(c.image, mask=c.mask)
        if (f, 1) in sire:
            c1 = contact_print(sire[(f, 1)])
            refs1[f] = matching.extract(c1.image, mask=c1.mask)
    out: dict = {"fingers": fingers}
    fused, per_view, secs = {}, {}, []
    for f in fingers:
        views = sorted((s for s in samples if s.finger == f and s.kind == "contactless"),
                       key=lambda s: s.view)
        paths = [s.image for s in views]
        geo = None
        if angles:
            import dataclasses
            geo = views_from_rig("ds1", [cv2.imread(p, cv2.IMREAD_GRAYSCALE).shape for p in paths])
            geo = [dataclasses.replace(g, angle_deg=a) for g, a in zip(geo, angles)]
        t = time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mv = reconstruct_views(paths, rig="ds1", geometry=geo)
        secs.append(time.process_time() - t)
        fused[f] = matching.extract(mv.print.image, mask=mv.print.mask)
        for v in mv.views:
            im, m = mv.view_print(v.name)
            per_view.setdefault(v.name, {})[f] = matching.extract(im, mask=m)
    med, eer, gen = _eer(_score_all(fused, refs))
    out["fused"] = {"median_genuine": med, "eer_percent": eer, "genuine": gen,
                    "cpu_s_per_capture": float(np.median(secs))}
    out["fused_geometry_views"] = {}
    for name, tps in per_view.items():
        m, e, g = _eer(_score_all(tps, refs))
        out["fused_geometry_views"][name] = {"median_genuine": m, "eer_percent": e}
    if refs1:
        m, e, _ = _eer(_score_all(refs1, refs))
        out["device_vs_device"] = {"median_genuine": m, "eer_percent": e}
    if singles:
        import finger3d

        out["single_view_pipeline"] = {}
        for v in ("0", "1", "2"):
            tps = {}
            for f in fingers:
                s = next(s for s in samples if s.finger == f and s.kind == "contactless" and s.view == v)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    rec = finger3d.reconstruct(s.image, rig="ds1", view=v)
                res = rec.unwarp("ellipsoidal")
                tps[f] = matching.extract(res.image, mask=res.mask)
            m, e, _ = _eer(_score_all(tps, refs))
            out["single_view_pipeline"][v] = {"median_genuine": m, "eer_percent": e}
    return out


def synthetic(folder: str, oracle: bool = True) -> dict:
    from finger3d.evaluation import matching
    from finger3d.evaluation.fusion import position_error, synthetic_geometry
    from finger3d.evaluation.verification import (OracleSource, Sample, TruthUvSource, contact_print,
                                                  load_truth)
    from finger3d.fusion import reconstruct_views

    folder = Path(folder)
    with open(folder / "manifest.csv") as fh:
        rows = list(csv.DictReader(fh))
    fingers = sorted({r["finger"] for r in rows})
    refs, fused, errs, secs, orc, exact = {}, {}, [], [], {}, {}
    for f in fingers:
        mine = [r for r in rows if r["finger"] == f]
        con = next(r for r in mine if r["kind"] == "contact")
        cs = Sample(f"c/{f}", str(folder / con["image"]), f, 0, "contact", "contact",
                    str(folder / con["truth"]))
        p = contact_print(cs)
        refs[f] = matching.extract(p.image, mask=p.mask)
        views = {r["view"]: r for r in mine if r["kind"] == "contactless" and r["capture"] == "0"}
        order = ["front", "right", "left"]
        truths = [load_truth(folder / views[v]["truth"]) for v in order]
        geo = synthetic_geometry(truths, order)
        t = time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mv = reconstruct_views([str(folder / views[v]["image"]) for v in order], geometry=geo)
        secs.append(time.process_time() - t)
        pe = position_error(mv, truths)
        errs.append({"finger": f, "rms_mm": pe.rms_mm, "rms_similarity_mm": pe.rms_similarity_mm,
                     "scale": pe.scale, "per_view": pe.per_view_rms_mm,
                     "true_pitch_deg": truths[0].meta["pose"]["pitch_deg"]})
        fused[f] = matching.extract(mv.print.image, mask=mv.print.mask)
        fs = Sample(f"f/{f}", str(folder / views["front"]["image"]), f, 0, "front", "contactless",
                    str(folder / views["front"]["truth"]))
        if oracle:
            o = OracleSource(true_ppi=True)(fs, ["ellipsoidal"])["ellipsoidal"]
            orc[f] = matching.extract(o.image, mask=o.mask)
        x = TruthUvSource()(fs, ["exact"])["exact"]
        exact[f] = matching.extract(x.image, mask=x.mask)
    out = {"folder": str(folder), "fingers": len(fingers),
           "position_error_rms_mm": float(np.median([e["rms_mm"] for e in errs])),
           "position_error_rms_similarity_mm": float(np.median([e["rms_similarity_mm"] for e in errs])),
           "per_finger": errs, "cpu_s_per_capture": float(np.median(secs))}
    for name, tps in (("fused", fused), ("oracle_front_ellipsoidal", orc), ("exact_front", exact)):
        if tps:
            m, e, _ = _eer(_score_all(tps, refs))
            out[f"cl_c_{name}"] = {"median_genuine": m, "eer_percent": e}
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ds1", default="/work/shared/data/ds1")
    ap.add_argument("--no-ds1", action="store_true")
    ap.add_argument("--no-singles", action="store_true", help="skip the single-view pipeline rows")
    ap.add_argument("--angles", help="ds1 camera angles per view, e.g. 0,52,-52")
    ap.add_argument("--synthetic", help="a synthetic three-view folder (manifest.csv)")
    ap.add_argument("--out", help="write the figures as JSON here")
    a = ap.parse_args(argv)
    res = {}
    if a.synthetic:
        res["synthetic"] = synthetic(a.synthetic)
        s = res["synthetic"]
        print(f"synthetic {s['folder']} ({s['fingers']} fingers): position error {s['position_error_rms_mm']:.3f} mm RMS "
              f"(similarity {s['position_error_rms_similarity_mm']:.3f}); CPU {s['cpu_s_per_capture']:.2f} s/capture")
        for k in ("cl_c_fused", "cl_c_oracle_front_ellipsoidal", "cl_c_exact_front"):
            if k in s:
                print(f"  {k}: median genuine {s[k]['median_genuine']:.1f}, EER {s[k]['eer_percent']:.2f}%")
    if not a.no_ds1:
        angles = [float(x) for x in a.angles.split(",")] if a.angles else None
        res["ds1"] = d = ds1(a.ds1, angles, singles=not a.no_singles)
        print(f"ds1 ({len(d['fingers'])} fingers) vs device print of capture 2: fused median genuine "
              f"{d['fused']['median_genuine']:.1f}, EER {d['fused']['eer_percent']:.2f}%, "
              f"CPU {d['fused']['cpu_s_per_capture']:.2f} s/capture")
        for k, v in d["fused_geometry_views"].items():
            print(f"  view {k} alone (fused geometry): median {v['median_genuine']:.1f}, EER {v['eer_percent']:.2f}%")
        for k, v in d.get("single_view_pipeline", {}).items():
            print(f"  single-view pipeline view {k}: median {v['median_genuine']:.1f}, EER {v['eer_percent']:.2f}%")
        if "device_vs_device" in d:
            v = d["device_vs_device"]
            print(f"  device vs device: median {v['median_genuine']:.1f}, EER {v['eer_percent']:.2f}%")
    if a.out:
        Path(a.out).write_text(json.dumps(res, indent=1, default=float))


if __name__ == "__main__":
    main()
