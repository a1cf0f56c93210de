"""ds1 matching as a user would run it: raw views against the device print of the other capture,
the device prints at their own resolution (500 ppi, nothing rescaled), with a choice of scale.

    python tools/ds1_eval.py --scale rig      [--ds1 DIR] [--methods raw,ellipsoidal,...]
    python tools/ds1_eval.py --scale loso     # rig calibrated on the other subject (honest)
    python tools/ds1_eval.py --scale period   # no rig: the ridge-period rule

``--ds1`` is a ds1 folder: the data set's own layout with full-size photos
(``raw/<s>/<s>_<f>_<c>_<v>.png``, ``sire/<s>/SIRE-*.bmp``, e.g. ../shared/data/ds1) or the
shipped half-size copies (assets/real/ds1, the default). ``--scale rig`` uses the bundled ds1
profile, fitted on subjects 1-2 (so on those subjects it is fitted on the data it is judged on);
``loso`` calibrates the ppi of each view (``finger3d.calibration``) on one subject's photos and
scores the other subject with it, both ways (the roll of the side views stays the bundled
profile's). Prints the median genuine score and EER per view and method (and, for ``period``,
the period rule's scale error against the rig) and writes the figures (``--json``).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def loso_rigs(ds1: Path, base, log, config=None) -> dict:
    """Subject -> the bundled rig with each view's ppi calibrated on the *other* subjects (with
    the pipeline ``config``, so that ``--weights`` calibrates with the network it scores)."""
    from finger3d.calibration import calibrate, pair_photos

    pairs = pair_photos(ds1 / "raw", ds1 / "sire", other_capture=False)
    subjects = sorted({p.finger.split("_")[0] for p in pairs})
    rigs = {}
    for s in subjects:
        train = [p for p in pairs if p.finger.split("_")[0] != s]
        cal = calibrate(train, bootstrap=100, config=config, log=log)
        by_view = {v.view: v for v in cal.views}
        views = tuple(dataclasses.replace(
            rv, input_ppi=by_view[str(rv.index)].input_ppi * (rv.image_size[0] / by_view[str(rv.index)].image_size[0]
                                                              if rv.image_size and by_view[str(rv.index)].image_size else 1.0),
            ppi_interval=None) if str(rv.index) in by_view else rv for rv in base.views)
        rigs[s] = dataclasses.replace(base, views=views, name=f"{base.name}-without-{s}")
        log(f"subject {s}: ppi per view fitted on the others: "
            + ", ".join(f"{v.name} {v.input_ppi:.1f}" for v in views))
    return rigs


def period_rule_scale_error(ds1: Path) -> None:
    """Print, per view, the period rule's scale against the ds1 rig profile's (median, range,
    RMS over the photos; + = the period rule scales up more than the rig)."""
    import warnings

    import numpy as np

    from finger3d.evaluation.protocols import ds1_samples
    from finger3d.io import read_image
    from finger3d.preprocess import preprocess
    from finger3d.rig import load_rig

    rig = load_rig("ds1")
    photos = [s for s in ds1_samples(ds1) if s.kind == "contactless"]
    for view in sorted({s.view for s in photos}):
        err = []
        for s in (s for s in photos if s.view == view):
            img = read_image(s.image)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                implied = preprocess(img).input_ppi
            err.append(rig.view(view).ppi_for(img.shape) / implied - 1)
        e = np.array(err)
        print(f"period rule vs rig, view {view}: median {100 * np.median(e):+.1f}%, range "
              f"{100 * e.min():+.1f}..{100 * e.max():+.1f}%, RMS {100 * np.sqrt(np.mean(e ** 2)):.1f}% "
              f"({e.size} photos)")


def main(argv=None) -> int:
    import finger3d.evaluation.verification as V
    from finger3d.rig import load_rig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ds1", type=Path, default=ROOT / "assets" / "real" / "ds1")
    ap.add_argument("--scale", choices=("rig", "loso", "period"), default="rig")
    ap.add_argument("--rig", default="ds1", help="the rig profile for rig / loso (name or JSON file)")
    ap.add_argument("--methods", default="raw,ellipsoidal,cylindrical,rotate,rotate+unwarp")
    ap.add_argument("--workers", type=int, default=0, help="Dask workers (0: this process)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--ridge-share-floor", type=float, default=None,
                    help="NetworkConfig.ridge_share_floor (lift the ridges before the network)")
    ap.add_argument("--weights", type=Path, default=None,
                    help="network weights (default: the rig's own, assets/weights/gradnet-ds1.pt; "
                         "without a rig the shipped gradnet.pt)")
    args = ap.parse_args(argv)
    log = lambda m: print(m, file=sys.stderr)  # noqa: E731
    t0 = time.perf_counter()
    from finger3d.config import NetworkConfig, PipelineConfig

    config = PipelineConfig(network=NetworkConfig(weights=args.weights,
                                                  ridge_share_floor=args.ridge_share_floor))
    rig = None
    if args.scale == "rig":
        rig = load_rig(args.rig)
    elif args.scale == "loso":
        base = load_rig(args.rig)
        # calibrated at the photos' size: image_size must describe them
        rig = V.RigBySubject(loso_rigs(args.ds1, base, log, config), base)
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    source = V.PipelineSource(config=config, contact_scale=1.0, rig=rig)
    with V.Runner(workers=args.workers) as runner:
        res = V.ds1_experiment(source, args.ds1, methods, runner)
    rows = list(res.median_genuine)
    cols = list(res.table.columns)
    print(f"ds1 {args.ds1} scale={args.scale}: median genuine / EER %, device prints as they are")
    print("row      " + "".join(f"{c:>22}" for c in cols))
    for r in rows:
        cells = "".join(f"{res.median_genuine[r][c]:>12.1f} / {100 * res.table.value(r, c):5.1f}%"
                        for c in cols)
        print(f"{r:<9}{cells}")
    imp = max(res.impostor["all"][c]["max"] for c in cols)
    print(f"impostor maximum {imp:.0f}; failed samples {len(res.templates.errors)}; "
          f"{time.perf_counter() - t0:.0f} s")
    if args.scale == "period":
        period_rule_scale_error(args.ds1)
    if args.json:
        args.json.write_text(json.dumps({"ds1": str(args.ds1), "scale": args.scale,
                                         "median_genuine": res.median_genuine,
                                         "eer": {r: {c: res.table.value(r, c) for c in cols} for r in rows},
                                         "impostor_max": imp,
                                         "errors": res.templates.errors}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
