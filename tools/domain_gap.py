"""The generator against real photos: the figures of ``finger3d.evaluation.domain`` for ds1 and
for synthetic photos, side by side, and a figure (issue 19, step 3).

    python tools/domain_gap.py --ds1 ../shared/data/ds1 --synthetic data-cache/eval-sets/unsw \
        --figure docs/figures/domain_gap.png --json data-cache/domain-gap.json

Real photos get the bundled ds1 rig's ppi (``assets/rigs/ds1.json``), synthetic ones their
camera's true ppi at the pad (``meta.ppi_at_pad`` of the truth file beside each PNG). Views:
ds1 view 0 and synthetic "front" are the front group, the rest the side group. Prints a table
(median [10th-90th percentile] per group) and writes the JSON and the figure.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def real_photos(ds1: Path) -> list[tuple[str, Path, float, str]]:
    """(group, path, ppi, tip direction) of every ds1 photo, the rig's ppi."""
    from finger3d.io import read_image
    from finger3d.rig import load_rig

    rig = load_rig("ds1")
    out = []
    for p in sorted((ds1 / "raw").rglob("*_*_*_*.png")):
        view = p.stem.split("_")[-1]
        shape = read_image(p).shape
        out.append(("real " + ("front" if view == "0" else "side"), p, rig.view(view).ppi_for(shape),
                    rig.view(view).tip_direction or "auto"))
    return out


def synthetic_photos(folders: list[Path], limit: int) -> list[tuple[str, Path, float, str]]:
    """(group, path, ppi, tip direction) of up to ``limit`` synthetic photos per group."""
    from finger3d.synth import load_truth

    out, count = [], {"synthetic front": 0, "synthetic side": 0}
    for folder in folders:
        for p in sorted(folder.glob("finger*_c*_*.png")):
            group = "synthetic " + ("front" if p.stem.endswith("_front") else "side")
            truth = p.with_suffix(".npz")
            if count[group] >= limit or not truth.exists():
                continue
            count[group] += 1
            out.append((group, p, float(load_truth(truth).meta["ppi_at_pad"]), "auto"))
    return out


def table(groups: dict[str, list]) -> str:
    from finger3d.evaluation.domain import ANGLE_BINS_DEG, PROFILE_MM, SCALARS, summarise

    names = list(groups)
    lines = ["| figure | " + " | ".join(f"{g} ({len(groups[g])})" for g in names) + " |",
             "|---|" + "---|" * len(names)]
    summaries = {g: summarise(v) for g, v in groups.items()}
    fmt = lambda m, lo, hi: f"{m:.3f} [{lo:.3f}-{hi:.3f}]"  # noqa: E731
    for key in SCALARS:
        lines.append(f"| {key} | " + " | ".join(fmt(*summaries[g][key]) for g in names) + " |")
    edges = ANGLE_BINS_DEG + (90.0,)
    for i in range(len(edges) - 2):
        cells = []
        for g in names:
            v = np.array([s.contrast_by_angle[i] for s in groups[g]], float)
            v = v[np.isfinite(v)]
            cells.append(f"{np.median(v):.3f} ({v.size})" if v.size else "-")
        lines.append(f"| ridge contrast, surface angle {edges[i]:.0f}-{edges[i + 1]:.0f} deg | "
                     + " | ".join(cells) + " |")
    for i, d in enumerate(PROFILE_MM):
        cells = [f"{np.median([s.width_profile_mm[i] for s in groups[g]]):.1f}" for g in names]
        lines.append(f"| width {d:g} mm behind the tip, mm | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(groups: dict[str, list], crops: dict[str, list[np.ndarray]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"real front": "C0", "real side": "C9", "synthetic front": "C3", "synthetic side": "C1"}
    fig = plt.figure(figsize=(12, 7.5))
    n = max(len(v) for v in crops.values())
    for r, (g, imgs) in enumerate(crops.items()):
        for c, crop in enumerate(imgs):
            ax = fig.add_subplot(4, n + 3, r * (n + 3) + c + 1)
            ax.imshow(crop, cmap="gray", vmin=0, vmax=1)
            ax.set_xticks([]), ax.set_yticks([])
            if c == 0:
                ax.set_ylabel(g, fontsize=8)
    ax = fig.add_axes((0.60, 0.56, 0.37, 0.38))
    for g, stats in groups.items():
        p = np.array([s.spectrum_power / s.spectrum_power[1:].sum() for s in stats])
        ax.semilogy(stats[0].spectrum_cpmm[1:], np.median(p, 0)[1:], colours[g], label=g)
    ax.set_xlabel("cycles / mm"), ax.set_ylabel("power (share)")
    ax.set_title("pad window spectrum", fontsize=9)
    ax.legend(fontsize=7)
    ax = fig.add_axes((0.60, 0.08, 0.17, 0.36))
    from finger3d.evaluation.domain import ANGLE_BINS_DEG
    mids = 0.5 * (np.array(ANGLE_BINS_DEG) + np.array(ANGLE_BINS_DEG[1:] + (90.0,)))
    for g, stats in groups.items():
        ax.plot(mids, np.nanmedian([s.contrast_by_angle for s in stats], 0), "o-", color=colours[g])
    ax.set_xlabel("surface angle, deg"), ax.set_ylabel("ridge contrast")
    ax.set_title("contrast vs slope", fontsize=9)
    ax = fig.add_axes((0.81, 0.08, 0.17, 0.36))
    for g, stats in groups.items():
        ax.plot((np.arange(16) + 0.5) / 16, np.median([s.histogram for s in stats], 0), color=colours[g])
    ax.set_xlabel("grey in the pad"), ax.set_title("histogram", fontsize=9)
    fig.suptitle("Real ds1 photos (rig scale) and synthetic photos (true scale): 5 mm of pad, same mm per px",
                 fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)


def main(argv=None) -> int:
    from finger3d.evaluation.domain import PIXEL_MM, TIP_ROW, WINDOW_CENTRE_MM, photo_statistics
    from finger3d.io import read_image
    from finger3d.surface.multiview import register_view

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ds1", type=Path, default=ROOT / "assets" / "real" / "ds1")
    ap.add_argument("--synthetic", type=Path, nargs="*", default=[ROOT / "assets" / "samples"])
    ap.add_argument("--limit", type=int, default=40, help="synthetic photos per group at most")
    ap.add_argument("--crops", type=int, default=3, help="pad crops per group in the figure")
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    photos = real_photos(args.ds1) + synthetic_photos(args.synthetic, args.limit)
    groups: dict[str, list] = {}
    crops: dict[str, list] = {}
    for group, path, ppi, tip in photos:
        img = read_image(path)
        try:
            stats = photo_statistics(img, ppi, tip, name=path.name)
        except ValueError as exc:
            print(f"{path}: skipped ({exc})", file=sys.stderr)
            continue
        groups.setdefault(group, []).append(stats)
        if len(crops.setdefault(group, [])) < args.crops:
            reg = register_view(img, ppi, tip, pixel_mm=PIXEL_MM)
            half, cy = int(2.5 / PIXEL_MM), int(TIP_ROW + WINDOW_CENTRE_MM / PIXEL_MM)
            cx = int(reg.axis_col)
            crops[group].append(reg.image[cy - half:cy + half, cx - half:cx + half])
    order = [g for g in ("real front", "real side", "synthetic front", "synthetic side") if g in groups]
    groups = {g: groups[g] for g in order}
    print(table(groups))
    print(f"{sum(len(v) for v in groups.values())} photos, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    if args.figure:
        figure(groups, {g: crops[g] for g in order}, args.figure)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({g: [s.as_dict() for s in v] for g, v in groups.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
