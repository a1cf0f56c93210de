"""Count refusals (NoFingerError) of real and rendered finger photos, and of non-finger images.

Runs every image of ``tests/refusal_cases.py`` through ``finger3d.reconstruct`` (or, with
``--fast``, only the stages that can refuse: load checks, preprocess, finger check) and prints,
per set and size, how many were refused, how many ran with a weak-ridge warning, and the range of
the quality score. Non-finger images (blank, noise, text, ramps, plain disks) must all be refused.

    .venv/bin/python tools/refusal_check.py            # all sets, full pipeline
    .venv/bin/python tools/refusal_check.py --fast     # preprocess + finger check only
    .venv/bin/python tools/refusal_check.py --sets ds1 --verbose
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import finger3d  # noqa: E402
from finger3d import pipeline  # noqa: E402
from finger3d.errors import NoFingerError  # noqa: E402
from refusal_cases import finger_sets, non_finger_images  # noqa: E402


def run_one(image: np.ndarray, fast: bool) -> tuple[str, object, str]:
    """(outcome, quality or None, message): outcome is 'ok', 'weak', 'refused' or an error name."""
    cfg = finger3d.PipelineConfig()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            if fast:
                from finger3d.io import load_image
                from finger3d.preprocess import preprocess

                img, _ = load_image(image)
                pipeline.check_not_blank(img, None)
                prep = preprocess(img, cfg.preprocess)
                quality = pipeline.check_finger(prep.image, prep.mask, None, float("nan"), prep.quality,
                                                int(prep.input_mask.sum()))
            else:
                quality = getattr(finger3d.reconstruct(image, cfg), "quality", None)
        except NoFingerError as err:
            return "refused", None, str(err)
        except finger3d.errors.Finger3DError as err:
            return type(err).__name__, None, str(err)
    weak = bool(getattr(quality, "weak", False)) or any(
        "ridge" in str(w.message).lower() for w in caught)
    return ("weak" if weak else "ok"), quality, ""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fast", action="store_true", help="stop after the finger check")
    ap.add_argument("--sets", nargs="*", default=None, help="set name prefixes (default: all)")
    ap.add_argument("--wrap", type=int, default=20, help="FVC2002 prints wrapped on a finger")
    ap.add_argument("--verbose", action="store_true", help="print every refusal")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    print(f"{'set':28s} {'n':>4s} {'refused':>8s} {'weak':>5s}  score range")
    total_refused = 0
    for set_name, items in finger_sets(args.wrap).items():
        if args.sets and not any(set_name.startswith(s) for s in args.sets):
            continue
        counts: dict[str, int] = {}
        scores = []
        for name, load in items:
            outcome, q, msg = run_one(load(), args.fast)
            counts[outcome] = counts.get(outcome, 0) + 1
            if q is not None and hasattr(q, "score"):
                scores.append(q.score)
            if args.verbose and outcome not in ("ok", "weak"):
                print(f"    {name}: {outcome}: {msg}")
        refused = sum(v for k, v in counts.items() if k not in ("ok", "weak"))
        total_refused += refused
        rng = f"{min(scores):.2f}-{max(scores):.2f}" if scores else "-"
        print(f"{set_name:28s} {len(items):4d} {refused:8d} {counts.get('weak', 0):5d}  {rng}")
    passed = []
    if not args.sets or any("non" in s for s in args.sets):
        for shape in ((512, 640), (256, 320), (1024, 1280)):
            for name, img in non_finger_images(shape):
                outcome, q, msg = run_one(img, args.fast)
                if outcome != "refused":
                    passed.append(f"{name}@{shape[1]}x{shape[0]}: {outcome}")
                elif args.verbose:
                    print(f"    {name}@{shape[1]}x{shape[0]}: {msg}")
        print(f"non-finger images not refused: {len(passed)}" + "".join(f"\n    {p}" for p in passed))
    print(f"finger photos refused: {total_refused}; {time.perf_counter() - t0:.0f} s")
    return 1 if (total_refused or passed) else 0


if __name__ == "__main__":
    raise SystemExit(main())
