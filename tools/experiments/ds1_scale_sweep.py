"""Which scale of each ds1 raw view 0 matches the device's own prints best (NBIS), against the
scale our period estimator picks.

    python tools/experiments/ds1_scale_sweep.py [--ds1 assets/real/ds1]

For each finger: the view is preprocessed at fixed scales (``PreprocessConfig.fixed_scale``) on a
grid around the rig's magnification (1.16 device-print px per asset px: the data notes' 0.58 on
the 2x-downsampled assets), and the bozorth3 score against the device prints (SIRE) of both
captures of that finger, resized by ``DS1_SIRE_SCALE`` as the evaluation does, is recorded. The
best magnification (3-point smoothed sum of the two genuine scores) is printed beside the one
the period estimator implies, and the best impostor score at that scale. If the best
magnification is the same for every finger, the rig's magnification is the right scale and a
period-based estimate is off by the finger's own ridge-period variation.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

RIG_MAGNIFICATION = 2 * 0.58        # device-print px per ds1 asset px (data notes, 2x downsampled)


def main(argv=None) -> int:
    import cv2

    from finger3d.config import PreprocessConfig
    from finger3d.evaluation.matching import compare, extract
    from finger3d.evaluation.verification import DS1_SIRE_SCALE
    from finger3d.io import read_image
    from finger3d.preprocess import preprocess

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ds1", type=Path, default=Path(__file__).resolve().parents[2] / "assets" / "real" / "ds1")
    ap.add_argument("--lo", type=float, default=0.85, help="lowest factor of the rig's magnification")
    ap.add_argument("--hi", type=float, default=1.20, help="highest factor")
    ap.add_argument("--step", type=float, default=0.025)
    args = ap.parse_args(argv)
    factors = np.arange(args.lo, args.hi + 1e-9, args.step)

    sire = {}
    for f in sorted((args.ds1 / "sire").glob("SIRE-*.png")):
        s = read_image(f)
        sire[f.stem[len("SIRE-"):]] = extract(cv2.resize(s, None, fx=DS1_SIRE_SCALE, fy=DS1_SIRE_SCALE,
                                                          interpolation=cv2.INTER_LINEAR))
    print(f"factor of the rig's magnification {RIG_MAGNIFICATION:.2f} (grid {factors[0]:.3f}.."
          f"{factors[-1]:.3f}); scores: genuine capture 1 / capture 2 / best impostor")
    best, est = [], []
    for view in sorted((args.ds1 / "raw").glob("*_1_0.png")):
        name = view.name[:-len("_1_0.png")]
        img = read_image(view)
        own = [k for k in sire if k.startswith(name + "_")]
        others = [t for k, t in sire.items() if k not in own]
        scores = []
        for fac in factors:
            p = preprocess(img, PreprocessConfig(fixed_scale=fac * RIG_MAGNIFICATION * DS1_SIRE_SCALE))
            t = extract(p.image, mask=p.mask)
            scores.append(([compare(t, sire[k]) for k in own], max(compare(t, o) for o in others)))
        genuine = np.array([sum(g) for g, _ in scores], float)
        k = int(np.argmax(np.convolve(genuine, [1, 2, 1], mode="same")))
        estimate = preprocess(img).scale / (RIG_MAGNIFICATION * DS1_SIRE_SCALE)
        best.append(factors[k])
        est.append(estimate)
        row = " ".join("/".join(str(x) for x in (*g, i)) for g, i in scores)
        print(f"{name:5s} best {factors[k]:.3f} (genuine {'+'.join(map(str, scores[k][0]))}, "
              f"impostor {scores[k][1]})  estimator {estimate:.3f}  | {row}", flush=True)
    best, est = np.array(best), np.array(est)
    print(f"best factor: median {np.median(best):.3f}, range {best.min():.3f}..{best.max():.3f}; "
          f"estimator vs best: median {100 * np.median(est / best - 1):+.1f}%, range "
          f"{100 * (est / best - 1).min():+.1f}..{100 * (est / best - 1).max():+.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
