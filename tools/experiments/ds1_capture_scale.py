"""Does a three-camera capture tell its own front-view scale? (ds1, issue 19 / 21)

A rig's fixed ppi cannot follow the finger's distance to the front camera, which moves the
front view's scale by a few % per capture. The side cameras see that distance: moving the
finger towards the front camera shifts it one way in one side view and the other way in the
other. This script measures, per ds1 capture:

- the cue: the pad's silhouette centre (px across the finger, median of the column mid-points
  from 60 to 600 px behind the tip) in side view 1 minus that in side view 2;
- the scale the front view should have had: the minutiae similarity of its raw print (at the
  bundled rig's ppi) to the device print of the *same* capture (``compare_prints``);

fits log(scale) = a + b * cue leave-one-subject-out (each subject's line from the other
subject's captures only), and scores view 0 against the device print of the *other* capture
(the issue's protocol) with the rig's fixed ppi and with the per-capture ppi the line gives
(plus the oracle: the measured scale itself).

    python tools/experiments/ds1_capture_scale.py [--ds1 ../shared/data/ds1]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def pad_centre_px(mask: np.ndarray, skip_px: int = 60, length_px: int = 600) -> float:
    """Median row (px) of the silhouette's column mid-points over ``skip_px``..``length_px``
    behind the tip (ds1: the tip points left, so the tip is the mask's first column)."""
    cols = np.flatnonzero(mask.any(axis=0))
    sub = mask[:, cols[0] + skip_px:cols[0] + length_px]
    has = sub.any(axis=0)
    top = np.argmax(sub, axis=0)
    bottom = sub.shape[0] - 1 - np.argmax(sub[::-1], axis=0)
    return float(np.median((0.5 * (top + bottom))[has]))


def measure(ds1: Path, rig) -> dict:
    """finger -> {cue, scale (front print -> same-capture device print)}."""
    from finger3d.calibration import print_at_ppi
    from finger3d.evaluation.compare import compare_prints, prepare_reference
    from finger3d.io import read_image
    from finger3d.preprocess import preprocess

    out = {}
    for photo in sorted((ds1 / "raw").glob("*/*_1_0.png")):
        finger = photo.stem[:-len("_1_0")]
        subject = finger.split("_")[0]
        centres = []
        for v in (1, 2):
            img = read_image(photo.with_name(f"{finger}_1_{v}.png"))
            cfg = rig.config_for(rig.view(str(v), img)).preprocess
            centres.append(pad_centre_px(preprocess(img, cfg).input_mask))
        img = read_image(photo)
        ref = prepare_reference(ds1 / "sire" / subject / f"SIRE-{finger}_1.bmp")
        pr, pm, _ = print_at_ppi(img, rig.view("0", img).ppi_for(img.shape))
        c = compare_prints(pr, ref, print_mask=pm, flow="ilk")
        out[finger] = {"cue_px": centres[0] - centres[1], "scale": float(c.initial_alignment.scale),
                       "pairs": int(len(c.pairs))}
        print(finger, {k: round(x, 4) for k, x in out[finger].items()}, flush=True)
    return out


def loso_ppi(measured: dict, rig_ppi: float) -> tuple[dict, dict]:
    """(finger -> front ppi from the other subject's line, finger -> oracle ppi)."""
    fingers = sorted(measured)
    subj = np.array([f.split("_")[0] for f in fingers])
    cue = np.array([measured[f]["cue_px"] for f in fingers])
    # the print came out `scale` times too small: the photo's true ppi is rig_ppi / scale
    log_ppi = np.log(rig_ppi) - np.log([measured[f]["scale"] for f in fingers])
    pred = {}
    for s in sorted(set(subj)):
        train = subj != s
        b, a = np.polyfit(cue[train], log_ppi[train], 1)
        print(f"subject {s}: line from the others: ppi = {np.exp(a):.1f} * exp({b:.2e} * cue_px)")
        for i in np.flatnonzero(~train):
            pred[fingers[i]] = float(np.exp(a + b * cue[i]))
    oracle = {f: float(np.exp(v)) for f, v in zip(fingers, log_ppi)}
    return pred, oracle


def score(ds1: Path, rig, ppi_by_finger: dict | None, methods: tuple[str, ...]) -> dict:
    """Median genuine / EER per view and method, view 0 at ``ppi_by_finger`` when given."""
    import finger3d.evaluation.verification as V

    def rig_for(sample):
        if ppi_by_finger is None or sample.finger not in ppi_by_finger:
            return rig
        views = tuple(dataclasses.replace(v, input_ppi=ppi_by_finger[sample.finger], ppi_interval=None)
                      if v.index == 0 else v for v in rig.views)
        return dataclasses.replace(rig, views=views)

    source = V.PipelineSource(contact_scale=1.0, rig=rig_for)
    with V.Runner(workers=0) as runner:
        res = V.ds1_experiment(source, ds1, methods, runner)
    return {r: {c: [res.median_genuine[r][c], res.table.value(r, c)] for c in res.table.columns}
            for r in res.median_genuine}


def main(argv=None) -> int:
    from finger3d.rig import load_rig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ds1", type=Path, default=Path("/work/shared/data/ds1"))
    ap.add_argument("--methods", default="raw,ellipsoidal,cylindrical")
    ap.add_argument("--json", type=Path, default=ROOT / "data-cache" / "ds1-capture-scale.json")
    args = ap.parse_args(argv)
    rig = load_rig("ds1")
    measured = measure(args.ds1, rig)
    cue = np.array([m["cue_px"] for m in measured.values()])
    lsc = np.log([m["scale"] for m in measured.values()])
    print(f"corr(cue, log scale) = {np.corrcoef(cue, lsc)[0, 1]:+.2f}; scale sd {100 * lsc.std():.1f}%")
    pred, oracle = loso_ppi(measured, rig.view("0").input_ppi)
    methods = tuple(m for m in args.methods.split(",") if m)
    result = {"measured": measured, "loso_ppi": pred, "oracle_ppi": oracle, "scores": {}}
    for label, ppi in (("rig fixed ppi", None), ("per-capture ppi, LOSO line", pred),
                       ("oracle ppi", oracle)):
        result["scores"][label] = s = score(args.ds1, rig, ppi, methods)
        for row, cols in s.items():
            print(f"{label:28s} {row:8s}", "  ".join(f"{c} {v[0]:.0f} / {100 * v[1]:.1f}%"
                                                    for c, v in cols.items()), flush=True)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
