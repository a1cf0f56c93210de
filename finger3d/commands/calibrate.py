"""``finger3d calibrate --photos DIR --references DIR --out rig.json``: a rig profile from matching.

A thin layer over :func:`finger3d.calibration.calibrate` (see there for the method). Prints each
view's ppi with its 95% bootstrap interval and per-finger spread, and writes the profile.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HELP = "calibrate a rig's per-view ppi (and side-view roll) from photos and contact prints (NBIS)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..calibration import DS1_PHOTO_PATTERN, DS1_REFERENCE_PATTERN

    parser.add_argument("--photos", type=Path, required=True, help="folder of contactless photos")
    parser.add_argument("--references", type=Path, required=True,
                        help="folder of contact prints of the same fingers")
    parser.add_argument("--out", type=Path, required=True, help="rig profile to write (JSON)")
    parser.add_argument("--name", default=None, help="rig name (default: the output file's stem)")
    parser.add_argument("--view-names", default=None, metavar="A,B,..",
                        help="names of the views in the order of their keys (default: the keys)")
    parser.add_argument("--photo-pattern", default=DS1_PHOTO_PATTERN,
                        help="regex on photo file stems with groups finger, capture, view")
    parser.add_argument("--reference-pattern", default=DS1_REFERENCE_PATTERN,
                        help="regex on reference file stems with groups finger, capture")
    parser.add_argument("--reference-ppi", type=float, default=500.0,
                        help="resolution of the reference prints (default 500)")
    parser.add_argument("--other-capture", action="store_true",
                        help="match only references of another capture than the photo's")
    parser.add_argument("--span", type=float, default=0.25,
                        help="ppi grid half-width around the period rule's estimate (fraction)")
    parser.add_argument("--step", type=float, default=0.02, help="ppi grid step (log)")
    parser.add_argument("--roll", default=None, metavar="DEG,DEG,..",
                        help="roll grid to sweep for the side views with the rotate method "
                             "(e.g. -60,-45,-30,0,30,45,60); default: no roll sweep")
    parser.add_argument("--front-view", default=None,
                        help="the view that faces the pad (roll 0; default: the best-scoring one)")
    parser.add_argument("--bootstrap", type=int, default=500, help="bootstrap resamples of fingers")
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    parser.add_argument("--quiet", action="store_true", help="print only the summary")


def run(args: argparse.Namespace) -> int:
    from ..calibration import calibrate, pair_photos
    from ..errors import ConfigError

    roll = None
    if args.roll:
        try:
            roll = [float(x) for x in args.roll.split(",") if x.strip()]
        except ValueError:
            raise ConfigError(f"--roll must be comma-separated degrees, got {args.roll!r}") from None
    if not 0 < args.span < 0.9 or not 0 < args.step < args.span:
        raise ConfigError("need 0 < --step < --span < 0.9")
    pairs = pair_photos(args.photos, args.references, args.photo_pattern, args.reference_pattern,
                        other_capture=args.other_capture)
    log = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr))
    cal = calibrate(pairs, reference_ppi=args.reference_ppi, span=args.span, step=args.step,
                    roll_grid=roll, front_view=args.front_view, bootstrap=args.bootstrap,
                    seed=args.seed, photo_pattern=args.photo_pattern, log=log)
    names = [n.strip() for n in args.view_names.split(",")] if args.view_names else None
    rig = cal.rig(args.name or args.out.stem, names)
    rig.save(args.out)
    for v, rv in zip(cal.views, rig.views):
        roll_txt = "" if v.roll_deg is None else f", roll {v.roll_deg:g} deg"
        print(f"view {rv.name}: {v.input_ppi:.1f} ppi (95% {v.interval[0]:.1f}-{v.interval[1]:.1f}; "
              f"per-finger IQR {100 * v.per_finger_spread:.1f}%), median genuine "
              f"{v.median_genuine:.1f}; period rule {v.period_rule_ppi:.1f} ppi{roll_txt}")
    print(f"wrote {args.out} ({len(pairs)} photos of {cal.n_fingers} fingers)")
    return 0
