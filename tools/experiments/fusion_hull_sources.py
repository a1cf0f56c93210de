"""Could the front view's network gradient refine the fused finger's cross-sections?

    python tools/experiments/fusion_hull_sources.py [--data data-cache/fusion12] [--limit N]

Issue 21 asks for the silhouette hull "refined by each view's gradient where that view sees the
skin head-on". The fused finger is one ellipse per common-frame row (``fit_ellipses``), whose
depth-to-width ratio b / a the silhouettes fix. Seen head-on from the front camera, an ellipse
of that row has the slope d depth / dx = (b / a) t / sqrt(1 - t^2), t = (x - centre) / a: so a
per-row least-squares fit of the network's front slope (|t| < 0.7) against that curve gives b / a
from the gradient alone. For each synthetic three-view finger (``finger3d synth --views
front,left,right``, true camera ppi) this prints the generator's b / a (its shape's half depth /
half width), the silhouettes' (median over the rows of the shaft) and the network's (median over
the rows of the front's preprocessed frame below its top third), then the mean absolute error
and the bias of each (and of their mean), with the finger's pitch and roll.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
VIEWS = ("front", "right", "left")


def network_ratio(rec, min_width_px: int = 20, head_on: float = 0.7) -> float:
    """Median over the rows of ``rec``'s preprocessed frame (below its top third) of the
    per-row least-squares b / a of its across slope against an ellipse's."""
    from finger3d.units import PIXEL_MM

    mask = rec.mask
    slope = rec.gradient[0] / PIXEL_MM                     # dimensionless d depth / dx
    rows = np.flatnonzero(mask.sum(1) >= min_width_px)
    rows = rows[len(rows) // 3:]
    first = np.argmax(mask[rows], 1)
    last = mask.shape[1] - 1 - np.argmax(mask[rows, ::-1], 1)
    a = 0.5 * (last - first + 1)
    t = (np.arange(mask.shape[1])[None, :] - 0.5 * (first + last)[:, None]) / a[:, None]
    sel = mask[rows] & (np.abs(t) < head_on) & np.isfinite(slope[rows])
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.where(sel, t / np.sqrt(1.0 - t * t), 0.0)
    num = (np.where(sel, slope[rows], 0.0) * g).sum(1)
    den = (g * g).sum(1)
    return float(np.median(num[den > 0] / den[den > 0]))


def main(argv=None) -> int:
    import finger3d
    from finger3d.evaluation.fusion import synthetic_geometry
    from finger3d.evaluation.verification import load_truth
    from finger3d.fusion import reconstruct_views

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=ROOT / "data-cache" / "fusion12")
    ap.add_argument("--limit", type=int, default=None)
    args = ap.parse_args(argv)
    with open(args.data / "manifest.csv", newline="") as f:
        fingers = sorted({r["finger"] for r in csv.DictReader(f) if r["kind"] == "contactless"},
                         key=int)
    fingers = fingers[: args.limit] if args.limit else fingers
    warnings.simplefilter("ignore")
    out, pitches = [], []
    print(f"{'finger':8}{'pitch':>7}{'roll':>7}{'true b/a':>10}{'silhouettes':>13}{'network':>9}")
    for fid in fingers:
        stem = f"finger{int(fid):05d}_c0"
        truths = [load_truth(args.data / f"{stem}_{v}.npz") for v in VIEWS]
        geo = synthetic_geometry(truths, VIEWS)
        shape, pose = truths[0].meta["shape"], truths[0].meta["pose"]
        true_ratio = shape["half_depth"] / shape["half_width"]
        mv = reconstruct_views([str(args.data / f"{stem}_{v}.png") for v in VIEWS], geometry=geo)
        r0, r1 = mv.finger.row_range
        shaft = slice(r0 + int(round(7.5 / mv.finger.pixel_mm)), r1)   # 7.5 mm below the tip
        sil = float(np.nanmedian(mv.finger.b[shaft] / mv.finger.a[shaft]))
        cfg = finger3d.PipelineConfig()
        cfg = dataclasses.replace(cfg, preprocess=dataclasses.replace(
            cfg.preprocess, input_ppi=geo[0].input_ppi))
        net = network_ratio(finger3d.reconstruct(str(args.data / f"{stem}_front.png"), cfg))
        out.append((true_ratio, sil, net))
        pitches.append(pose.get("pitch_deg", 0.0))
        print(f"{fid:>8}{pose.get('pitch_deg', 0.0):7.1f}{pose['roll_deg']:7.1f}"
              f"{true_ratio:10.3f}{sil:13.3f}{net:9.3f}", flush=True)
    a = np.array(out)
    small = np.array([abs(p) <= 2.5 for p in pitches])
    for name, est in (("silhouettes", a[:, 1]), ("network", a[:, 2]),
                      ("mean of both", 0.5 * (a[:, 1] + a[:, 2]))):
        err = est - a[:, 0]
        print(f"{name}: mean |error| {np.abs(err).mean():.3f}, bias {err.mean():+.3f} (b / a); "
              f"fingers with |pitch| <= 2.5 deg: {np.abs(err[small]).mean():.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
