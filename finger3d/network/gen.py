"""Generate a synthetic training / test set with the project's generator, in parallel.

``generate_dataset(out, n_fingers, seed)`` writes ``finger3d.synth`` photos + truth
(``write_finger`` layout, ``manifest.csv``) and, for every contactless capture, the prepared
training ``Sample`` into ``out/.gradnet-cache`` (so that training starts without
re-preprocessing). Finished fingers are skipped on a rerun (resumable).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable


def _one(args: tuple[str, int, int, tuple[str, ...], int, str]) -> list[dict]:
    out, index, dataset_seed, views, captures, side_cameras = args
    import cv2

    cv2.setNumThreads(1)
    from ..groundtruth import load_truth_file as load_truth
    from ..synth import SynthConfig, finger_seed, generate_finger, write_finger
    from ..synth.dataset import finished_rows
    from .data import prepare_synthetic
    from .train import cache_name

    rows = finished_rows(out, index)
    if rows is None:
        sample = generate_finger(finger_seed(dataset_seed, index), views=views, captures=captures,
                                 contact=0, finger=index,
                                 config=SynthConfig(side_cameras=side_cameras))
        rows = write_finger(sample, out, compresslevel=1)
        caps = {f"{r['image']}": c for r, c in zip(
            [r for r in rows if r["kind"] == "contactless"],
            [c for views_ in sample.captures for c in views_.values()])}
    else:
        caps = {}
    cache = Path(out) / ".gradnet-cache"
    cache.mkdir(exist_ok=True)
    for r in rows:
        if r["kind"] != "contactless":
            continue
        tpath = Path(out) / r["truth"]
        cpath = cache / cache_name(r["image"], tpath)
        if cpath.exists():
            continue
        cap = caps.get(r["image"])
        if cap is None:
            from ..io import read_image
            image, truth = read_image(Path(out) / r["image"]), load_truth(tpath)
        else:
            image, truth = cap.image, cap.truth
        meta = {"view": r["view"], "finger": str(r["finger"]), "capture": str(r["capture"]),
                "image": r["image"]}
        try:
            s = prepare_synthetic(image, truth, meta=meta)
        except Exception as exc:
            print(f"skipping {r['image']}: {type(exc).__name__}: {exc}", flush=True)
            continue
        s.save(cpath)
    return rows


def generate_dataset(out: str | Path, n_fingers: int, seed: int, views: Iterable[str] =
                     ("front", "left", "right"), captures: int = 2, workers: int = 2,
                     start: int = 0, progress: bool = True, side_cameras: str = "rig") -> Path:
    """Generate fingers ``start .. start+n_fingers-1`` of dataset ``seed`` into ``out``
    (``side_cameras``: ``SynthConfig.side_cameras``; "finger" remakes the sets made before
    24 Dec 2026, such as the shipped network's training sets)."""
    import multiprocessing as mp

    from tqdm import tqdm

    from ..synth import write_manifest

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    jobs = [(str(out), i, int(seed), tuple(views), int(captures), str(side_cameras))
            for i in range(start, start + n_fingers)]
    # keep the fingers written by earlier runs in the manifest while this run adds its own
    rows = [r for r in _rows_on_disk(out, start)
            if not start <= int(r["finger"]) < start + n_fingers]
    ctx = mp.get_context("spawn")
    with ctx.Pool(max(1, workers)) as pool:
        for r in tqdm(pool.imap_unordered(_one, jobs), total=len(jobs), desc="fingers",
                      disable=not progress):
            rows.extend(r)
            write_manifest(out, rows)
    return write_manifest(out, _rows_on_disk(out, start + n_fingers))


def _rows_on_disk(out: Path, at_least: int) -> list[dict]:
    """Manifest rows of every finished finger ``0, 1, ...`` up to the first missing one at or
    past index ``at_least``."""
    from ..synth.dataset import finished_rows

    rows: list[dict] = []
    i = 0
    while True:
        finished = finished_rows(out, i)
        if finished is None and i >= at_least:
            return rows
        rows.extend(finished or [])
        i += 1
