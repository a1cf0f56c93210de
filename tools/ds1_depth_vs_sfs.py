"""The network's depth on ds1 against the shape-from-silhouette labels, best plane removed
(issue 19, item 5), per view; the ellipse prior against the same labels for reference.

    python tools/ds1_depth_vs_sfs.py --ds1 /work/shared/data/ds1 --labels data-cache/sfs-ds1-full

Both shapes are compared in the pipeline's preprocessed frame of each photo (the label brought
there with ``finger3d.surface.multiview.common_to_frame``), over the pixels that both the label
and the reconstruction cover; RMS (mm) of the difference after the least-squares plane in
(x, y) is removed (a pitch and an offset are not observable in one photo).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    import finger3d
    from finger3d.config import NetworkConfig, PipelineConfig
    from finger3d.surface.multiview import common_to_frame, plane_removed_rms
    from finger3d.surface.silhouette import ellipse_prior
    from finger3d.units import PIXEL_MM

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ds1", type=Path, default=ROOT / "assets" / "real" / "ds1")
    ap.add_argument("--labels", type=Path, default=ROOT / "data-cache" / "sfs-ds1-half")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--ridge-share-floor", type=float, default=None,
                    help="NetworkConfig.ridge_share_floor (lift the ridges before the network)")
    ap.add_argument("--weights", type=Path, default=None,
                    help="network weights (default: the rig's own, assets/weights/gradnet-ds1.pt; "
                         "without a rig the shipped gradnet.pt)")
    args = ap.parse_args(argv)
    config = PipelineConfig(network=NetworkConfig(weights=args.weights,
                                                  ridge_share_floor=args.ridge_share_floor))
    rows: dict[str, dict[str, list[float]]] = {}
    per_photo = {}
    for lab in sorted(args.labels.glob("*_1_[012].npz")):
        photos = list((args.ds1 / "raw").rglob(lab.stem + ".png"))
        if not photos:
            continue
        view = lab.stem[-1]
        rec = finger3d.reconstruct(str(photos[0]), config, rig="ds1")
        with np.load(lab) as z:
            d_l, _, m_l = common_to_frame(z["depth"], z["gradient"], z["mask"], z["to_common"],
                                          rec.transform, rec.prep.shape)
        m = m_l & rec.mask & np.isfinite(rec.depth)
        net = plane_removed_rms(rec.depth, d_l, m)
        prior, _ = ellipse_prior(rec.mask, 0.8, PIXEL_MM)
        pri = plane_removed_rms(prior, d_l, m & np.isfinite(prior))
        per_photo[lab.stem] = {"network": net, "prior": pri, "pixels": int(m.sum())}
        r = rows.setdefault(view, {"network": [], "prior": []})
        r["network"].append(net)
        r["prior"].append(pri)
        print(f"{lab.stem}: network {net:.3f} mm, prior {pri:.3f} mm ({int(m.sum())} px)", file=sys.stderr)
    print("view  network-vs-SfS  prior-vs-SfS   (RMS mm, best plane removed; median [min-max] over fingers)")
    summary = {}
    for v, r in sorted(rows.items()):
        n, p = np.array(r["network"]), np.array(r["prior"])
        summary[v] = {"network_median": float(np.median(n)), "prior_median": float(np.median(p)),
                      "network_range": [float(n.min()), float(n.max())], "n": int(n.size)}
        print(f"{v:<5} {np.median(n):7.3f} [{n.min():.2f}-{n.max():.2f}]   {np.median(p):7.3f} "
              f"[{p.min():.2f}-{p.max():.2f}]   n={n.size}")
    if args.json:
        args.json.write_text(json.dumps({"summary": summary, "photos": per_photo}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
