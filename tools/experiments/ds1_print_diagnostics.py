"""Why do ds1 prints score what they score? Five checks on the prints of the 27 capture-1 photos.

    python tools/experiments/ds1_print_diagnostics.py prints        # make the prints (~15 s)
    python tools/experiments/ds1_print_diagnostics.py enhance       # Gabor-enhanced probes
    python tools/experiments/ds1_print_diagnostics.py min-quality 0.2
    python tools/experiments/ds1_print_diagnostics.py same-capture  # vs the device print they came from
    python tools/experiments/ds1_print_diagnostics.py side-vs-front # our side prints vs our front print

``prints`` runs the pipeline (bundled ds1 rig, full-size photos in ``--ds1``) and keeps the raw,
ellipsoidal, cylindrical and rotate+unwarp prints of every photo and the device prints of both
captures in ``--cache`` (an .npz). The other checks read it and print median genuine scores
(NBIS bozorth3) and EERs per view and method, each photo against the device print of the other
capture unless said otherwise:

- ``enhance``: contextual Gabor filtering (Hong, Wan and Jain 1998: 16 orientations x 4 periods,
  envelope sd 0.45 periods, the print's own orientation and period maps) of the probes
  (``--both``: of the device prints too) before mindtct;
- ``min-quality Q``: minutiae below NBIS reliability Q dropped, on both sides;
- ``same-capture``: against the device print of the *same* capture (made from these photos);
- ``side-vs-front``: each side view's print against the front view's print of the same capture.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
METHODS = ("raw", "ellipsoidal", "cylindrical", "rotate+unwarp")


def make_prints(ds1: Path, cache: Path) -> None:
    from finger3d.evaluation.protocols import ds1_samples
    from finger3d.evaluation.verification import PipelineSource, contact_print
    from finger3d.rig import load_rig

    source = PipelineSource(rig=load_rig("ds1"))
    out = {}
    for s in ds1_samples(ds1):
        if s.kind == "contact":
            p = contact_print(s)
            key = f"sire|{s.finger}|{s.capture}"
            out[f"{key}|img"], out[f"{key}|mask"] = p.image, p.mask
        elif s.capture == 1:
            for m, p in source(s, METHODS).items():
                out[f"photo|{s.finger}|{s.view}|{m}|img"] = p.image
                out[f"photo|{s.finger}|{s.view}|{m}|mask"] = p.mask
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(cache, **out)
    print(f"{cache}: {len(out) // 2} prints")


# ------------------------------------------------------------------- Gabor enhancement
def gabor_enhance(image: np.ndarray, mask: np.ndarray, n_orientations: int = 16,
                  periods=(6.5, 8.0, 10.0, 12.5), sigma_periods: float = 0.45) -> np.ndarray:
    """Contextual Gabor filtering of a 500 ppi print; float32 [0, 1], 1 outside ``mask``."""
    from finger3d.ridges import orientation_field, ridge_period_map

    img = np.asarray(image, np.float32)
    w = mask.astype(np.float32)
    blur = lambda a, s: cv2.GaussianBlur(a, (0, 0), s)  # noqa: E731
    n = np.maximum(blur(w, 16), 1e-6)
    mu = blur(img * w, 16) / n
    sd = np.sqrt(np.maximum(blur(img * img * w, 16) / n - mu ** 2, 0) + 1e-4)
    norm = np.where(mask, (img - mu) / sd, 0).astype(np.float32)
    orient = np.nan_to_num(orientation_field(norm, mask, smoothing_sigma_px=8.0))
    per = ridge_period_map(norm, mask, min_period_px=periods[0] * 0.8, max_period_px=periods[-1] * 1.2)
    per = np.where(np.isfinite(per), per, np.median(periods))
    pos_o = orient / (180.0 / n_orientations)
    o_lo = np.floor(pos_o).astype(int) % n_orientations
    o_fr = (pos_o - np.floor(pos_o)).astype(np.float32)
    pos_p = np.interp(per, periods, np.arange(len(periods)))
    p_lo = np.clip(np.floor(pos_p).astype(int), 0, len(periods) - 2)
    p_fr = np.clip(pos_p - p_lo, 0, 1).astype(np.float32)
    resp = np.zeros(img.shape, np.float32)
    for j, period in enumerate(periods):          # a bank of 64 kernels, not a pixel loop
        wp = np.where(p_lo == j, 1 - p_fr, 0) + np.where(p_lo + 1 == j, p_fr, 0)
        for i in range(n_orientations):
            wo = np.where(o_lo == i, 1 - o_fr, 0) + np.where((o_lo + 1) % n_orientations == i, o_fr, 0)
            wt = (wp * wo).astype(np.float32)
            if not wt.any():
                continue
            sig = sigma_periods * period
            half = int(np.ceil(3 * sig))
            yy, xx = np.mgrid[-half:half + 1, -half:half + 1].astype(np.float64)
            t = np.radians(i * 180.0 / n_orientations)
            across = xx * np.sin(t) + yy * np.cos(t)         # across the ridges
            k = np.exp(-(xx ** 2 + yy ** 2) / (2 * sig ** 2)) * np.cos(2 * np.pi * across / period)
            k -= k.mean()
            resp += wt * cv2.filter2D(norm, cv2.CV_32F, (k / (np.abs(k).sum() / 2)).astype(np.float32))
    out = np.clip(0.5 + resp / (3.0 * float(np.std(resp[mask]) or 1.0)), 0, 1)
    return np.where(mask, out, 1.0).astype(np.float32)


# ------------------------------------------------------------------- scoring
def score_table(probes: dict, refs: dict, label: str) -> None:
    """probes {(finger, view, method): template}, refs {finger: template}; prints medians/EERs."""
    from finger3d.evaluation import metrics

    res: dict = {}
    for (finger, view, method), t in probes.items():
        for f2, r in refs.items():
            res.setdefault((view, method), []).append((int(t.native.compare(r.native)), f2 == finger))
    print(label)
    for view in ("0", "1", "2", "all"):
        cells = []
        for m in METHODS:
            sc = [x for (v, mm), lst in res.items() if mm == m and view in ("all", v) for x in lst]
            if not sc:
                continue
            g = np.array([s for s, gen in sc if gen])
            i = np.array([s for s, gen in sc if not gen])
            cells.append(f"{m} {np.median(g):.0f} / {100 * metrics.eer(g, i).eer:.1f}%")
        print(f"  view {view}: " + " | ".join(cells))


def main(argv=None) -> int:
    from finger3d.evaluation import matching

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("check", choices=("prints", "enhance", "min-quality", "same-capture", "side-vs-front"))
    ap.add_argument("value", nargs="?", type=float, default=0.2, help="min-quality: the threshold")
    ap.add_argument("--ds1", type=Path, default=Path("/work/shared/data/ds1"))
    ap.add_argument("--cache", type=Path, default=ROOT / "data-cache" / "ds1-print-diagnostics.npz")
    ap.add_argument("--both", action="store_true", help="enhance: the device prints too")
    args = ap.parse_args(argv)
    if args.check == "prints":
        make_prints(args.ds1, args.cache)
        return 0
    d = np.load(args.cache)
    keys = {tuple(k.split("|")[:-1]) for k in d.files}
    photos = sorted(k for k in keys if k[0] == "photo")
    extract = matching.extract
    if args.check == "min-quality":
        import nbis
        ex = nbis.new_nbis_extractor(nbis.NbisExtractorSettings(
            min_quality=args.value, get_center=False, check_fingerprint=False, compute_nfiq2=False, ppi=500))

        class _T:                                   # minimal template for matching.compare
            def __init__(self, img, mask):
                self.native = ex.extract_minutiae(matching._png_bytes(img, 500, mask)[0])
        extract = lambda img, mask: _T(img, mask)  # noqa: E731
    prep = gabor_enhance if args.check == "enhance" else (lambda img, mask: img)

    def tmpl(key: tuple, enhance: bool = False):
        img, mask = d["|".join(key) + "|img"], d["|".join(key) + "|mask"]
        return extract(prep(img, mask) if enhance else img, mask=mask)

    if args.check == "side-vs-front":
        fronts = {k[1]: tmpl(k) for k in photos if k[2] == "0" and k[3] == "cylindrical"}
        probes = {(k[1], k[2], k[3]): tmpl(k) for k in photos if k[2] != "0"}
        score_table(probes, fronts, "side views vs the front view's cylindrical print, same capture")
        return 0
    capture = "1" if args.check == "same-capture" else "2"
    refs = {k[1]: tmpl(k, args.both) for k in keys if k[0] == "sire" and k[2] == capture}
    probes = {(k[1], k[2], k[3]): tmpl(k, True) for k in photos}
    score_table(probes, refs, f"{args.check}: photos of capture 1 vs device prints of capture {capture}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
