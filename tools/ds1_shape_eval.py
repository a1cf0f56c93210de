"""Which part loses on real photos (issue 19, item 2): ds1 unwarped with the network's shape, the
ellipse prior and the shape-from-silhouette labels, all through the same preprocessing and
``finger3d.unwarp.unwarp`` at the rig's scale, matched against the device print of the other
capture (device prints at their own 500 ppi).

    python tools/ds1_sfs_labels.py --ds1 /work/shared/data/ds1          # the labels, once
    python tools/ds1_shape_eval.py --ds1 /work/shared/data/ds1 --labels data-cache/sfs-ds1-full \\
        --shapes network,prior,sfs --json data-cache/ds1-shapes.json

``--roll rig`` (default) gives the rotate methods the rig profile's roll (0 for every view);
``--roll geometry`` the cameras' angles of the rig's geometry block (side views +-45 deg).
``--scale loso`` gives each subject's photos the ppi calibrated on the other subject
(tools/ds1_eval.py), instead of the bundled profile fitted on both.
Prints the median genuine score / EER per view and method for every shape.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))


def main(argv=None) -> int:
    import finger3d.evaluation.verification as V
    from finger3d.rig import load_rig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ds1", type=Path, default=ROOT / "assets" / "real" / "ds1")
    ap.add_argument("--labels", type=Path, default=ROOT / "data-cache" / "sfs-ds1-half")
    ap.add_argument("--shapes", default="network,prior,sfs")
    ap.add_argument("--methods", default="raw,ellipsoidal,cylindrical,rotate+unwarp")
    ap.add_argument("--roll", choices=("rig", "geometry"), default="rig")
    ap.add_argument("--scale", choices=("rig", "loso"), default="rig")
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    log = lambda m: print(m, file=sys.stderr)  # noqa: E731
    base = load_rig("ds1")
    rig = base
    if args.scale == "loso":
        from ds1_eval import loso_rigs

        rig = V.RigBySubject(loso_rigs(args.ds1, base, log), base)
    pose_roll = None
    if args.roll == "geometry":
        ang = base.geometry["angles_deg"]
        pose_roll = {str(v.index): float(ang[v.name]) for v in base.views}
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    out: dict = {"ds1": str(args.ds1), "roll": args.roll, "scale": args.scale, "pose_roll": pose_roll,
                 "shapes": {}}
    t0 = time.perf_counter()
    for shape in [s.strip() for s in args.shapes.split(",") if s.strip()]:
        if shape == "network":
            src = V.PipelineSource(rig=rig, pose_roll=pose_roll)
        else:
            src = V.ShapeSource(shape=shape, labels=args.labels, rig=rig, pose_roll=pose_roll)
        with V.Runner(workers=args.workers) as runner:
            res = V.ds1_experiment(src, args.ds1, methods, runner)
        cols = list(res.table.columns)
        rows = list(res.median_genuine)
        out["shapes"][shape] = {
            "median_genuine": res.median_genuine,
            "eer": {r: {c: res.table.value(r, c) for c in cols} for r in rows},
            "impostor_max": max(res.impostor["all"][c]["max"] for c in cols),
            "errors": res.templates.errors}
        print(f"shape={shape} roll={args.roll} scale={args.scale}: median genuine / EER %")
        print("row      " + "".join(f"{c:>22}" for c in cols))
        for r in rows:
            print(f"{r:<9}" + "".join(f"{res.median_genuine[r][c]:>12.1f} / {100 * res.table.value(r, c):5.1f}%"
                                      for c in cols))
        print(f"impostor maximum {out['shapes'][shape]['impostor_max']:.0f}; failed "
              f"{len(res.templates.errors)}; {time.perf_counter() - t0:.0f} s", flush=True)
        if args.json:
            args.json.write_text(json.dumps(out, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
