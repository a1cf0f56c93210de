"""`finger3d synth`: write a synthetic contactless fingerprint dataset with exact ground truth.

    finger3d synth --fingers 100 --captures 2 --views front,left,right --contact 1 \\
        --seed 0 --out data/synth --workers 2

``--pitch-sd`` / ``--roll-sd`` set the pose jitter (deg; defaults 5 and 4, ``SynthConfig``); with
the same --seed a set made with other values holds the same fingers, textures, distances and
yaws, only the pitch and the roll jitter differ (``--pitch-sd 0 --roll-sd 0``: a rig with a
finger guide). ``--side-cameras`` (default rig) says how the side views' cameras sit: round the
rig's axis, as in a real rig, where a pitched finger leans sideways in the side pictures, or
round the finger's own pitched axis (finger: how sets before 24 Dec 2026 were made; the same
photos where the pitch is 0). ``--period-variation`` scales the variation of the ridge period over each finger
(default 1; 0: one target period per finger; the same fingers otherwise). The settings are
recorded in ``synth.json``; resuming with other ones is refused.

Deterministic: finger i is made from a seed derived from (--seed, i) alone, so the bytes do not
depend on --workers. Resumable: finished fingers (all files + a done marker) are skipped on a
re-run; every file is written atomically, so an interrupt never leaves a partial file.
"""
from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

from ..synth.dataset import SynthConfig

HELP = "generate synthetic contactless fingerprints (+ contact and master prints) with ground truth"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fingers", type=int, default=10, help="number of fingers (default 10)")
    parser.add_argument("--captures", type=int, default=2, help="captures per finger (default 2)")
    parser.add_argument("--views", default="front,left,right",
                        help="comma-separated views among front,left,right (default all three)")
    parser.add_argument("--contact", type=int, default=1, help="contact impressions per finger")
    parser.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--workers", type=int, default=1, help="parallel processes (default 1)")
    parser.add_argument("--start", type=int, default=0, help="index of the first finger")
    parser.add_argument("--tip-direction", default="up", choices=["up", "left", "down", "right"],
                        help="where the fingertip points in the photos (default up)")
    parser.add_argument("--compress", default="1", choices=[str(i) for i in range(10)] + ["lzma"],
                        metavar="{0-9,lzma}",
                        help="zlib level of the truth files (default 1: fast), or lzma (smallest)")
    parser.add_argument("--pitch-sd", type=float, default=SynthConfig.pitch_sd_deg, metavar="DEG",
                        help=f"pitch jitter, normal sd in deg (default {SynthConfig.pitch_sd_deg:g})")
    parser.add_argument("--roll-sd", type=float, default=SynthConfig.roll_sd_deg, metavar="DEG",
                        help=f"finger roll jitter shared by the views, normal sd in deg "
                             f"(default {SynthConfig.roll_sd_deg:g})")
    parser.add_argument("--period-variation", type=float, default=SynthConfig.period_variation,
                        metavar="F", help="scale of the ridge period's variation over a finger "
                        f"(default {SynthConfig.period_variation:g}; 0: one period per finger)")
    parser.add_argument("--imaging", default="default", choices=["default", "ds1"],
                        help="imaging profile: the generator's own ranges, or ds1-like ridge "
                             "contrast and sensor noise (docs/synth.md, 'Against real photos')")
    parser.add_argument("--side-cameras", default=SynthConfig.side_cameras, choices=["rig", "finger"],
                        help="the side views' cameras turn about the rig's axis, so a pitched finger "
                             "leans in their pictures (rig, default: a real multi-camera rig), or "
                             "about the finger's own pitched axis (finger: sets made before 24 Dec "
                             "2026, e.g. assets/samples)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _record_settings(out: Path, settings: dict) -> None:
    """Write ``synth.json`` (seed, tip direction, pose jitter), or check it against a set that
    is there already: a resumed run must make the same kind of fingers."""
    import json

    from ..errors import ConfigError
    from ..io import write_bytes_atomic

    path = out / "synth.json"
    if path.exists():
        try:
            old = json.loads(path.read_text())
            old = {"period_variation": 1.0, "imaging": "default", "side_cameras": "finger",
                   **old}                  # records from before the options existed
        except (ValueError, TypeError):
            raise ConfigError(f"{path}: not a readable settings record (JSON); remove it or "
                              "choose another --out") from None
        if old != settings:
            diff = ", ".join(f"{k} {old.get(k)!r} there vs {v!r} now" for k, v in settings.items()
                             if old.get(k) != v)
            raise ConfigError(f"{out} holds a set made with other settings ({diff}); "
                              "use another --out")
        return
    if any(out.glob(".finger*.done.json")):
        return          # a set from before the record existed: leave it as it is
    write_bytes_atomic(path, (json.dumps(settings, indent=1) + "\n").encode())


def _init_worker() -> None:
    import cv2

    cv2.setNumThreads(1)


def _make_one(index: int, seed: int, views: tuple[str, ...], captures: int, contact: int,
              settings: dict, out: str, compress: str) -> list[dict]:
    from ..synth.dataset import finger_seed, generate_finger, write_finger

    cfg = replace(SynthConfig(), tip_direction=settings["tip_direction"],
                  pitch_sd_deg=settings["pitch_sd_deg"], roll_sd_deg=settings["roll_sd_deg"],
                  period_variation=settings["period_variation"],
                  imaging_profile=settings.get("imaging", "default"),
                  side_cameras=settings.get("side_cameras", "finger"))
    sample = generate_finger(finger_seed(seed, index), views=views, captures=captures,
                             contact=contact, config=cfg, finger=index)
    return write_finger(sample, out, compresslevel=compress if compress == "lzma" else int(compress))


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..errors import ConfigError
    from ..io import check_writable_dir
    from ..synth.dataset import VIEW_ROLLS_DEG, finished_rows, write_manifest

    views = tuple(v.strip() for v in args.views.split(",") if v.strip())
    bad = [v for v in views if v not in VIEW_ROLLS_DEG]
    if bad or not views:
        raise ConfigError(f"--views: unknown view(s) {bad}; use front,left,right")
    for name in ("fingers", "captures", "contact", "start"):
        if getattr(args, name) < 0:
            raise ConfigError(f"--{name} must be >= 0")
    if args.workers < 1:
        raise ConfigError("--workers must be >= 1")
    for name in ("pitch_sd", "roll_sd"):
        if not 0.0 <= getattr(args, name) <= 30.0:
            raise ConfigError(f"--{name.replace('_', '-')} must be in [0, 30] deg")
    if not 0.0 <= args.period_variation <= 2.0:
        raise ConfigError("--period-variation must be in [0, 2]")
    out = check_writable_dir(args.out)
    settings = {"seed": args.seed, "tip_direction": args.tip_direction,
                "pitch_sd_deg": float(args.pitch_sd), "roll_sd_deg": float(args.roll_sd),
                "period_variation": float(args.period_variation), "imaging": args.imaging,
                "side_cameras": args.side_cameras}
    _record_settings(Path(out), settings)
    indices = range(args.start, args.start + args.fingers)
    rows: list[dict] = []
    todo = []
    for i in indices:
        done = finished_rows(out, i)
        if done is None:
            todo.append(i)
        else:
            rows.extend(done)
    job = (args.seed, views, args.captures, args.contact, settings, str(out), args.compress)
    bar = tqdm(total=len(indices), initial=len(indices) - len(todo), unit="finger",
               disable=args.no_progress, file=sys.stderr, desc="synth")
    try:
        if args.workers == 1:
            _init_worker()
            for i in todo:
                rows.extend(_make_one(i, *job))
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=args.workers, initializer=_init_worker) as pool:
                futures = [pool.submit(_make_one, i, *job) for i in todo]
                for fut in as_completed(futures):
                    rows.extend(fut.result())
                    bar.update()
    finally:
        bar.close()
        if rows:
            write_manifest(out, rows)
    print(f"{len(indices)} fingers, {len(rows)} images in {os.fspath(out)} (manifest.csv)")
    return 0
