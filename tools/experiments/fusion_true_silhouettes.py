"""How much of the synthetic fusion's position error the silhouettes cause (issue 21).

Fuses every finger of a synthetic three-view set twice: as shipped, and with each view's
segmentation replaced by the generator's true mask (``finger3d.preprocess.segment_finger``
patched for the registration only; an oracle, not a method). Prints per finger the position
error (mm RMS after the best rigid motion) and per view, and by how much the segmentation's
width per row falls short of the truth's (median, px of the 0.05 mm common frame; negative:
wider than the truth).

    python tools/experiments/fusion_true_silhouettes.py data-cache/fusion12-rig [--pitch axes]
"""
from __future__ import annotations

import argparse
import warnings

import cv2
import numpy as np

ORDER = ("front", "right", "left")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folder", help="a three-view synthetic set (manifest.csv)")
    ap.add_argument("--pitch", default="axes", help="FusionConfig.pitch_deg: a number, axes or texture")
    a = ap.parse_args()
    pitch = a.pitch if a.pitch in ("axes", "texture") else float(a.pitch)

    import finger3d.preprocess as preprocess
    from finger3d.evaluation.fusion import position_error, synthetic_geometry
    from finger3d.evaluation.protocols import load_manifest
    from finger3d.evaluation.verification import load_truth
    from finger3d.fusion import FusionConfig, reconstruct_views

    segment = preprocess.segment_finger
    true_masks: list[np.ndarray] = []        # the next views' truth, in registration order
    shortfall: list[float] = []

    def oracle(image, config, blurred=None):
        mask, threshold = segment(image, config, blurred)
        if not true_masks:
            return mask, threshold
        truth = cv2.resize(true_masks.pop(0).astype(np.float32), (image.shape[1], image.shape[0]),
                           interpolation=cv2.INTER_AREA) >= 0.5
        rows = truth.sum(1) > 20
        shortfall.append(float(np.median((truth.sum(1) - mask.sum(1))[rows])))
        return truth, threshold

    preprocess.segment_finger = oracle
    by: dict[str, dict] = {}
    for s in load_manifest(a.folder):
        if s.kind == "contactless" and s.capture == 0 and s.view in ORDER:
            by.setdefault(s.finger, {})[s.view] = s
    config = FusionConfig(pitch_deg=pitch, check_fingers=False)   # ds1-like sets: faint ridges
    errors: dict[str, list[float]] = {"segmented": [], "true": []}
    for f in sorted(by):
        truths = [load_truth(by[f][v].truth) for v in ORDER]
        images = [by[f][v].image for v in ORDER]
        cells = []
        for kind in errors:
            true_masks[:] = [t.mask for t in truths] if kind == "true" else []
            shortfall.clear()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                mv = reconstruct_views(images, geometry=synthetic_geometry(truths, ORDER), config=config)
            pe = position_error(mv, truths)
            errors[kind].append(pe.rms_mm)
            per_view = " ".join(f"{k} {v:.2f}" for k, v in pe.per_view_rms_mm.items())
            cells.append(f"{kind} {pe.rms_mm:.3f} ({per_view})")
        print(f"{f:>6}  " + " | ".join(cells) + "  width short by (px): "
              + " ".join(f"{x:+.0f}" for x in shortfall), flush=True)
    for kind, v in errors.items():
        print(f"{kind:>9} silhouettes: median {np.median(v):.3f} mm, mean {np.mean(v):.3f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
