"""Leave-one-subject-out figure for the two fusion parameters chosen on ds1 (issue 21).

`FusionConfig.side_angle_deg` (52) and `weight_power` (30) were picked on the same nine ds1
fingers that docs/fusion.md reports. This grid-searches both on one subject's fingers (median
genuine score of the fused print of capture 1 against the device print of capture 2, NBIS) and
scores the held-out subject's fingers with the pick; the two held-out halves together give the
leave-one-subject-out median genuine score and EER (impostors: every other finger's device
print). Usage::

    python tools/fusion_loso.py --ds1 ../shared/data/ds1 [--angles 45 48 52 56] \\
        [--powers 12 30] [--out test-artifacts/fusion_loso.json]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def fused_templates(root: str, configs: list) -> tuple[dict, dict, dict]:
    """({config index: {finger: fused template}}, {finger: device template of capture 2},
    {finger: subject}) for every ds1 finger of ``root``."""
    from finger3d.evaluation import matching
    from finger3d.evaluation.protocols import ds1_samples
    from finger3d.evaluation.verification import contact_print
    from finger3d.fusion import reconstruct_views

    samples = ds1_samples(root)
    fingers = sorted({s.finger for s in samples if s.kind == "contactless"})
    sire = {(s.finger, s.capture): s for s in samples if s.kind == "contact"}
    refs = {}
    for f in fingers:
        c = contact_print(sire[(f, 2)])
        refs[f] = matching.extract(c.image, mask=c.mask)
    fused: dict = {k: {} for k in range(len(configs))}
    for f in fingers:
        views = sorted((s for s in samples if s.finger == f and s.kind == "contactless" and s.capture == 1),
                       key=lambda s: s.view)
        for k, cfg in enumerate(configs):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                mv = reconstruct_views([s.image for s in views], rig="ds1", config=cfg)
            fused[k][f] = matching.extract(mv.print.image, mask=mv.print.mask)
        print(f, "fused with", len(configs), "settings", flush=True)
    subject = {f: f.split("_")[0] for f in fingers}
    return fused, refs, subject


def main(argv: list[str] | None = None) -> int:
    from finger3d.evaluation import matching, metrics
    from finger3d.fusion import FusionConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ds1", default=str(ROOT.parent / "shared" / "data" / "ds1"))
    ap.add_argument("--angles", type=float, nargs="+", default=[45.0, 48.0, 52.0, 56.0])
    ap.add_argument("--powers", type=float, nargs="+", default=[12.0, 30.0])
    ap.add_argument("--out", type=Path, default=ROOT / "test-artifacts" / "fusion_loso.json")
    args = ap.parse_args(argv)
    grid = [(a, p) for a in args.angles for p in args.powers]
    configs = [FusionConfig(side_angle_deg=a, weight_power=p) for a, p in grid]
    fused, refs, subject = fused_templates(args.ds1, configs)
    scores = {k: {(f, g): matching.compare(t, refs[g]) for f, t in fused[k].items() for g in refs}
              for k in fused}

    def genuine(k: int, fingers) -> list[int]:
        return [scores[k][(f, f)] for f in fingers]

    table = {f"{a:g} deg, power {p:g}": {"median_genuine_all": statistics.median(genuine(k, refs))}
             for k, (a, p) in enumerate(grid)}
    held_out: dict = {}
    picks = {}
    for s in sorted(set(subject.values())):
        train = [f for f in refs if subject[f] != s]
        test = [f for f in refs if subject[f] == s]
        best = max(range(len(grid)), key=lambda k: (statistics.median(genuine(k, train)), -k))
        picks[s] = {"angle_deg": grid[best][0], "weight_power": grid[best][1],
                    "train_median": statistics.median(genuine(best, train))}
        for f in test:
            held_out.update({(f, g): scores[best][(f, g)] for g in refs})
    gen = [v for (f, g), v in held_out.items() if f == g]
    imp = [v for (f, g), v in held_out.items() if f != g]
    default = next(k for k, (a, p) in enumerate(grid) if a == 52.0 and p == 30.0) \
        if (52.0, 30.0) in grid else None
    out = {"grid": table, "picks_by_held_out_subject": picks,
           "loso": {"median_genuine": statistics.median(gen), "eer_percent": metrics.eer(gen, imp).percent,
                    "genuine": gen},
           "default_in_sample": None if default is None else
           {"median_genuine": statistics.median(genuine(default, refs)),
            "eer_percent": metrics.eer(genuine(default, refs),
                                       [v for (f, g), v in scores[default].items() if f != g]).percent}}
    print(json.dumps(out, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
