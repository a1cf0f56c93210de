"""Benchmark and quality figures of the synthetic generator (finger3d.synth).

    .venv/bin/python tools/bench_synth.py --fingers 5            # speed, one core
    .venv/bin/python tools/bench_synth.py --fingers 5 --quality  # + NBIS and period checks

Speed: seconds per finger with 3 views x 2 captures + 1 contact print (the issue's unit), on one
core (OpenCV and BLAS limited to one thread), as wall-clock and process CPU time (on a shared
machine the CPU time is the fairer figure), generation and file writing (zlib level 1) apart.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402


def speed(n: int, seed: int = 0) -> dict:
    """Median seconds per finger (generation, writing) over ``n`` fingers."""
    from finger3d.synth.dataset import finger_seed, generate_finger, write_finger

    cv2.setNumThreads(1)
    gen_wall, gen_cpu, wr_wall, wr_cpu = [], [], [], []
    generate_finger(finger_seed(seed, 10_000), views=("front",), captures=1, contact=0)  # warm-up
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n):
            t0, c0 = time.perf_counter(), time.process_time()
            sample = generate_finger(finger_seed(seed, i), captures=2, contact=1, finger=i)
            t1, c1 = time.perf_counter(), time.process_time()
            write_finger(sample, tmp, compresslevel=1)
            t2, c2 = time.perf_counter(), time.process_time()
            gen_wall.append(t1 - t0)
            gen_cpu.append(c1 - c0)
            wr_wall.append(t2 - t1)
            wr_cpu.append(c2 - c1)
    med = statistics.median
    return {"fingers": n, "unit": "s per finger (3 views x 2 captures + 1 contact + master)",
            "generate_wall_s": med(gen_wall), "generate_cpu_s": med(gen_cpu),
            "write_wall_s": med(wr_wall), "write_cpu_s": med(wr_cpu),
            "load_average": os.getloadavg()[0]}


def quality(n: int, seed: int = 0) -> dict:
    """NBIS minutiae counts, contact-vs-master scores and pad-centre period agreement."""
    import nbis

    from finger3d.io import encode_png
    from finger3d.ridges import mean_ridge_period
    from finger3d.synth.dataset import finger_seed, generate_finger

    ex = nbis.new_nbis_extractor(nbis.NbisExtractorSettings(
        min_quality=0.0, get_center=False, check_fingerprint=False, compute_nfiq2=False, ppi=500.0))
    masters, contacts, n_m, n_c, period_err, patterns = [], [], [], [], [], []
    for i in range(n):
        s = generate_finger(finger_seed(seed, i), captures=1, contact=1, finger=i)
        patterns.append(s.master.pattern)
        masters.append(ex.extract_minutiae(encode_png(s.master_capture.image, dpi=500)))
        contacts.append(ex.extract_minutiae(encode_png(s.contacts[0].image, dpi=500)))
        n_m.append(len(masters[-1].get()))
        n_c.append(len(contacts[-1].get()))
        for cap in s.captures[0].values():
            t = cap.truth
            inner = cv2.erode(t.mask.astype(np.uint8), np.ones((121, 121), np.uint8),
                              borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
            cos = np.where(inner, -t.normals[2], -np.inf)
            y, x = np.unravel_index(np.argmax(cos), cos.shape)
            win = cap.image[y - 32:y + 32, x - 32:x + 32].astype(np.float32) / 255.0
            true = float(np.nanmedian(t.period[y - 32:y + 32, x - 32:x + 32]))
            period_err.append(mean_ridge_period(win, None) / true - 1.0)
    scores = np.array([[c.compare(m) for m in masters] for c in contacts])
    off = ~np.eye(n, dtype=bool)
    return {"patterns": patterns, "master_minutiae": n_m, "contact_minutiae": n_c,
            "genuine_scores": np.diag(scores).tolist(),
            "impostor_max": int(scores[off].max()) if n > 1 else None,
            "impostor_median": float(np.median(scores[off])) if n > 1 else None,
            "pad_period_rel_error": {"median": float(np.median(period_err)),
                                     "max_abs": float(np.max(np.abs(period_err)))}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fingers", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quality", action="store_true", help="also NBIS and period figures")
    args = ap.parse_args()
    out = {"speed": speed(args.fingers, args.seed)}
    if args.quality:
        out["quality"] = quality(args.fingers, args.seed)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
