"""The three-view fusion with the finger's pitch read off the side views' axes (issue 21).

A rig's side cameras see a pitched finger lean sideways, one to the left and one to the right
(``finger3d.fusion.pitch_from_axes``). This measures that estimate and what it does:

* ``--synthetic DIR`` (a three-view set made with the rig's side cameras, e.g. ``finger3d synth
  --fingers 12 --captures 1 --views front,left,right --contact 1 --seed 2121 --out
  data-cache/fusion12-rig``): per finger the true pitch, the estimate, and the fused print's
  position error (mm RMS, rigid fit) with the pitch 0, the true pitch and the estimate; with
  ``--no-align`` also without the alignment steps (coarse field and flow), the model alone.
* ``--ds1 DIR``: the fused print of capture 1 against the device print of capture 2 with the
  pitch 0 and the estimate, every genuine and impostor score averaged over the fused print
  scaled by {0.992, 1, 1.008} (single NBIS scores move by +-20 with a 0.5% scale change).

    python tools/experiments/fusion_pitch_axes.py --synthetic data-cache/fusion12-rig --no-align
    python tools/experiments/fusion_pitch_axes.py --ds1 ../shared/data/ds1        # ~4 min
"""
from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
ORDER = ("front", "right", "left")
SCALES = (0.992, 1.0, 1.008)


def synthetic(folder: str, no_align: bool) -> None:
    from finger3d.evaluation.fusion import position_error, synthetic_geometry
    from finger3d.evaluation.protocols import load_manifest
    from finger3d.evaluation.verification import load_truth
    from finger3d.fusion import FusionConfig, reconstruct_views

    by: dict[str, dict] = {}
    for s in load_manifest(folder):
        if s.kind == "contactless" and s.capture == 0 and s.view in ORDER:
            by.setdefault(s.finger, {})[s.view] = s
    configs = {"": FusionConfig()}
    if no_align:
        configs[" no align"] = FusionConfig(align_views=False, coarse_align=False)
    errors: dict[str, list[float]] = {}
    est_err = []
    print(f"{'finger':>8} {'pitch':>6} {'est.':>6}  position error (mm): " +
          "  ".join(f"0 / true / axes{k}" for k in configs))
    for f in sorted(by):
        truths = [load_truth(by[f][v].truth) for v in ORDER]
        images = [by[f][v].image for v in ORDER]
        geo = synthetic_geometry(truths, ORDER)
        pitch = float(truths[0].meta["pose"]["pitch_deg"])
        row, est = [], None
        for label, cfg in configs.items():
            for name, p in (("0", 0.0), ("true", pitch), ("axes", "axes")):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    mv = reconstruct_views(images, geometry=geo, config=cfg, pitch_deg=p)
                if name == "axes":
                    est = mv.pitch_deg
                e = position_error(mv, truths).rms_mm
                errors.setdefault(f"{name}{label}", []).append(e)
                row.append(f"{e:.3f}")
        est_err.append(est - pitch)
        print(f"{f:>8} {pitch:6.2f} {est:6.2f}  " + "  ".join(
            " / ".join(row[3 * k:3 * k + 3]) for k in range(len(configs))), flush=True)
    e = np.abs(est_err)
    print(f"pitch estimate error: median {np.median(e):.2f} deg, RMS {np.sqrt(np.mean(e ** 2)):.2f}, "
          f"max {e.max():.2f}")
    for k, v in errors.items():
        print(f"pitch {k:<14} median {np.median(v):.3f} mm, mean {np.mean(v):.3f} mm")


def ds1(root: str) -> None:
    import cv2

    from finger3d.evaluation import matching
    from finger3d.evaluation.protocols import ds1_samples
    from finger3d.evaluation.verification import contact_print
    from finger3d.fusion import FusionConfig, reconstruct_views

    samples = ds1_samples(root)
    device = {(s.finger, s.capture): s for s in samples if s.kind == "contact"}
    fingers = sorted({s.finger for s in samples if s.kind == "contactless" and (s.finger, 2) in device})
    refs = {}
    for f in fingers:
        c = contact_print(device[(f, 2)])
        refs[f] = matching.extract(c.image, mask=c.mask)
    for mode in (0.0, "axes"):
        genuine, impostor, pitches = [], [], []
        for f in fingers:
            views = sorted((s for s in samples if s.finger == f and s.kind == "contactless"
                            and s.capture == 1), key=lambda s: s.view)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                mv = reconstruct_views([s.image for s in views], rig="ds1",
                                       config=FusionConfig(pitch_deg=mode))
            pitches.append(mv.pitch_deg)
            gen, imp = [], []
            for sc in SCALES:
                img = cv2.resize(mv.print.image, None, fx=sc, fy=sc, interpolation=cv2.INTER_LINEAR)
                msk = cv2.resize(mv.print.mask.astype(np.uint8), (img.shape[1], img.shape[0]),
                                 interpolation=cv2.INTER_NEAREST) > 0
                t = matching.extract(img, mask=msk)
                gen.append(matching.compare(t, refs[f]))
                imp.append([matching.compare(t, refs[o]) for o in fingers if o != f])
            genuine.append(float(np.mean(gen)))
            impostor.extend(np.mean(imp, 0).tolist())
        print(f"pitch {mode!s:>5}: pitches {' '.join(f'{p:+.1f}' for p in pitches)} deg; genuine "
              f"{' '.join(f'{g:.0f}' for g in genuine)}; median {np.median(genuine):.1f}, "
              f"mean {np.mean(genuine):.1f}, impostor max {max(impostor):.1f}", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--synthetic", help="a three-view synthetic set (manifest.csv)")
    ap.add_argument("--no-align", action="store_true", help="also without the alignment steps")
    ap.add_argument("--ds1", help="the ds1 folder (raw/, sire/)")
    a = ap.parse_args()
    if not (a.synthetic or a.ds1):
        ap.error("give --synthetic DIR and/or --ds1 DIR")
    if a.synthetic:
        synthetic(a.synthetic, a.no_align)
    if a.ds1:
        ds1(a.ds1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
