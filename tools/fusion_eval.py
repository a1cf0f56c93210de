"""Evaluate the fused three-view print (finger3d.reconstruct_views), issue 21.

ds1 (real, full-size photos): every finger's fused print of capture 1 against the device (SIRE)
print of capture 2 of every finger (NBIS bozorth3): median genuine score, EER; beside it each
view's own print in the fused geometry and the device's own print of capture 1
(`finger3d.evaluation.fusion.ds1_fusion`), and, unless --no-singles, the single-view pipeline
(finger3d.reconstruct with the ds1 rig, ellipsoidal unwarp) per view.

Synthetic three-view set (front/right/left with truth, `finger3d synth --views front,left,right`):
the fused print's position error (mm RMS after the best rigid motion) against the exact rolled
coordinates, and CL-C figures beside the oracle's single-view front unwarp and the exact unwarp
of the front (`finger3d.evaluation.fusion.synthetic_fusion`).

    python tools/fusion_eval.py --ds1 ../shared/data/ds1 --synthetic data-cache/fusion12
    python tools/fusion_eval.py --synthetic assets/samples --no-ds1     # the bundled 3 fingers
"""
from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def single_views(root: str) -> dict[str, dict]:
    """{view: MatchFigure dict} of the single-view pipeline's ellipsoidal print per ds1 view."""
    import finger3d
    from finger3d.evaluation import matching
    from finger3d.evaluation.fusion import match_figure
    from finger3d.evaluation.protocols import ds1_samples
    from finger3d.evaluation.verification import contact_print

    samples = ds1_samples(root)
    refs = {}
    for s in samples:
        if s.kind == "contact" and s.capture == 2:
            c = contact_print(s)
            refs[s.finger] = matching.extract(c.image, mask=c.mask)
    out = {}
    for view in ("0", "1", "2"):
        probes = {}
        for s in samples:
            if s.kind == "contactless" and s.view == view and s.finger in refs:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    res = finger3d.reconstruct(s.image, rig="ds1", view=view).unwarp("ellipsoidal")
                probes[s.finger] = matching.extract(res.image, mask=res.mask)
        out[view] = match_figure(probes, refs).to_dict()
    return out


def main(argv=None) -> int:
    from finger3d.evaluation.fusion import ds1_fusion, synthetic_fusion
    from finger3d.evaluation.protocols import load_manifest
    from finger3d.fusion import FusionConfig

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ds1", default=str(ROOT.parent / "shared" / "data" / "ds1"))
    ap.add_argument("--no-ds1", action="store_true")
    ap.add_argument("--no-singles", action="store_true", help="skip the single-view pipeline rows")
    ap.add_argument("--side-angle", type=float, default=None,
                    help="magnitude of the side cameras' angles, deg (default: FusionConfig's)")
    ap.add_argument("--synthetic", help="a synthetic three-view folder (manifest.csv)")
    ap.add_argument("--out", help="write the figures as JSON here")
    a = ap.parse_args(argv)
    res = {}
    if a.synthetic:
        s = synthetic_fusion(load_manifest(a.synthetic))
        res["synthetic"] = {"folder": a.synthetic, **s.to_dict()}
        print(f"synthetic {a.synthetic} ({s.fingers} fingers)\n{s.markdown()}")
    if not a.no_ds1:
        config = FusionConfig() if a.side_angle is None else FusionConfig(side_angle_deg=a.side_angle)
        d = ds1_fusion(a.ds1, config)
        res["ds1"] = d.to_dict()
        print(f"ds1 {a.ds1} ({len(d.fingers)} fingers), CPU {d.cpu_s_per_capture:.2f} s per capture\n"
              f"{d.markdown()}")
        if not a.no_singles:
            res["ds1"]["single_view_pipeline"] = singles = single_views(a.ds1)
            for view, m in singles.items():
                print(f"single-view pipeline, view {view}: median {m['median_genuine']:.1f}, "
                      f"EER {m['eer_percent']:.2f}%")
    if a.out:
        Path(a.out).write_text(json.dumps(res, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
