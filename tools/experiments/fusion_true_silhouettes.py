"""Where the synthetic fusion's position error comes from (issue 21).

Fuses every finger of a synthetic three-view set twice: as shipped, and with each view's
segmentation replaced by the generator's true mask (``finger3d.preprocess.segment_finger``
patched for the registration only; an oracle, not a method). Prints per finger the position
error (mm RMS after the best rigid motion) and per view, and by how much the segmentation's
width per row falls short of the truth's (median, px of the 0.05 mm common frame; negative:
wider than the truth).

``--breakdown`` adds, for the run with the true silhouettes, each view's mean residual (u, v)
mm after the rigid fit and the print's scale error across the finger (u) and along it (v).
``--true-pitch`` gives the fusion the generator's pitch, ``--no-align`` leaves out its alignment
steps (coarse field and flow), ``--angle-scale F`` multiplies the side cameras' angles.

    python tools/experiments/fusion_true_silhouettes.py data-cache/fusion12-rig [--pitch axes]
    python tools/experiments/fusion_true_silhouettes.py data-cache/fusion12-rig --true-pitch \\
        --no-align --breakdown
"""
from __future__ import annotations

import argparse
import dataclasses
import warnings

import cv2
import numpy as np

ORDER = ("front", "right", "left")


def breakdown(mv, truths, margin_px: int = 6) -> str:
    """Each view's mean residual after the rigid fit, and the print's u / v scale error."""
    from finger3d.evaluation.fusion import _sample, fit_motion
    from finger3d.units import PRINT_PIXEL_MM

    inner = cv2.erode(mv.print.mask.astype(np.uint8), np.ones((2 * margin_px + 1,) * 2, np.uint8)) > 0
    src, dst, lab = [], [], []
    for k, name in enumerate(mv.print.view_names):
        vm, tr = mv.view(name), truths[ORDER.index(name)]
        ys, xs = np.nonzero(inner & (mv.print.source_view == k) & (vm.map_x >= 0))
        uv = [_sample(tr.uv[i], vm.map_x[ys, xs], vm.map_y[ys, xs]) for i in (0, 1)]
        ok = np.isfinite(uv[0]) & np.isfinite(uv[1])
        src.append(np.stack([xs[ok], ys[ok]], 1) * PRINT_PIXEL_MM)
        dst.append(np.stack([uv[0][ok], uv[1][ok]], 1) * PRINT_PIXEL_MM)
        lab.append(np.full(int(ok.sum()), k))
    src, dst, lab = (np.concatenate(x) for x in (src, dst, lab))
    r, t, _ = fit_motion(src, dst)
    res = src @ r.T + t - dst
    centred = src - src.mean(0)
    scale = (res * centred).sum(0) / (centred * centred).sum(0)       # residual ~ k * position
    cells = [f"scale u {100 * scale[0]:+.1f}% v {100 * scale[1]:+.1f}%"]
    for k, name in enumerate(mv.print.view_names):
        m = res[lab == k].mean(0)
        cells.append(f"{name} mean ({m[0]:+.2f}, {m[1]:+.2f}) mm")
    return ", ".join(cells)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folder", help="a three-view synthetic set (manifest.csv)")
    ap.add_argument("--pitch", default="axes", help="FusionConfig.pitch_deg: a number, axes or texture")
    ap.add_argument("--true-pitch", action="store_true", help="the generator's pitch instead")
    ap.add_argument("--no-align", action="store_true", help="without the alignment steps")
    ap.add_argument("--angle-scale", type=float, default=1.0, help="side cameras' angles x F")
    ap.add_argument("--breakdown", action="store_true", help="residual per view and scale error")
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
    config = FusionConfig(check_fingers=False,           # ds1-like sets: faint ridges
                          align_views=not a.no_align, coarse_align=not a.no_align)
    errors: dict[str, list[float]] = {"segmented": [], "true": []}
    for f in sorted(by):
        truths = [load_truth(by[f][v].truth) for v in ORDER]
        images = [by[f][v].image for v in ORDER]
        geometry = tuple(dataclasses.replace(g, angle_deg=g.angle_deg * a.angle_scale)
                         for g in synthetic_geometry(truths, ORDER))
        p = float(truths[0].meta["pose"]["pitch_deg"]) if a.true_pitch else pitch
        cells, extra = [], ""
        for kind in errors:
            true_masks[:] = [t.mask for t in truths] if kind == "true" else []
            shortfall.clear()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                mv = reconstruct_views(images, geometry=geometry, config=config, pitch_deg=p)
            pe = position_error(mv, truths)
            errors[kind].append(pe.rms_mm)
            per_view = " ".join(f"{k} {v:.2f}" for k, v in pe.per_view_rms_mm.items())
            cells.append(f"{kind} {pe.rms_mm:.3f} ({per_view})")
            if kind == "true" and a.breakdown:
                extra = "\n        true silhouettes: " + breakdown(mv, truths)
        print(f"{f:>6}  " + " | ".join(cells) + "  width short by (px): "
              + " ".join(f"{x:+.0f}" for x in shortfall) + extra, flush=True)
    for kind, v in errors.items():
        print(f"{kind:>9} silhouettes: median {np.median(v):.3f} mm, mean {np.mean(v):.3f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
