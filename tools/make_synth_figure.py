"""Figure for the README: one synthetic finger's three views, contact print, master print and
true depth (docs/figures/synth_sample.png), drawn from the bundled samples.

    .venv/bin/python tools/make_synth_figure.py [--samples assets/samples] [--finger 0]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from finger3d.io import read_image  # noqa: E402
from finger3d.synth import load_truth  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", default=str(ROOT / "assets" / "samples"))
    ap.add_argument("--finger", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures" / "synth_sample.png"))
    args = ap.parse_args()
    d = Path(args.samples)
    stem = f"finger{args.finger:05d}"
    panels = [(f"{stem}_c0_left", "left view (-45 deg)"), (f"{stem}_c0_front", "front view"),
              (f"{stem}_c0_right", "right view (+45 deg)"), (f"{stem}_contact0", "contact print, 500 ppi"),
              (f"{stem}_master", "master print (true unwarp), 500 ppi")]
    fig, axes = plt.subplots(1, 6, figsize=(19, 5.2), gridspec_kw={"width_ratios": [3, 3, 3, 2.6, 3, 3.4]})
    for ax, (name, title) in zip(axes, panels):
        ax.imshow(read_image(d / f"{name}.png"), cmap="gray", vmin=0, vmax=1)
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    truth = load_truth(d / f"{stem}_c0_front.npz")
    depth = np.where(truth.mask, truth.depth, np.nan)
    im = axes[5].imshow(depth, cmap="viridis")
    levels = np.arange(1.0, np.nanmax(depth), 1.0)
    axes[5].contour(depth, levels=levels, colors="white", linewidths=0.5)
    axes[5].set_title("true depth of the front view (mm)", fontsize=10)
    axes[5].axis("off")
    fig.colorbar(im, ax=axes[5], fraction=0.05, pad=0.02)
    meta = truth.meta
    fig.suptitle(f"finger3d synth: finger {args.finger} ({meta.get('pattern', '?')}, "
                 f"{meta['ppi_at_pad']:.0f} ppi at the pad, ridge period "
                 f"{meta.get('mean_period_mm', 0):.2f} mm); every pixel carries exact depth, "
                 "gradient, normals, ridge orientation/period and master-print (u, v)", fontsize=11)
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    print(out)


if __name__ == "__main__":
    main()
