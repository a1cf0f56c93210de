"""The gallery of bundled samples: synthetic captures with ground truth, and real ds1 captures.

A sample is a contactless photo, optionally its ground truth (``.npz`` written by the synth
module) and optionally a reference print to match the unwarped prints against (the synthetic
contact print of the same finger, or the ds1 device print).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from finger3d.config import ASSETS_DIR


@dataclass(frozen=True)
class Sample:
    """One gallery entry; paths are absolute."""

    label: str
    image: Path
    truth: Path | None = None
    reference: Path | None = None
    kind: str = "synthetic"  # "synthetic" | "real" | "file"
    views: tuple[Path, ...] = ()  # the capture's photos in its rig's view order (for the fusion)
    rig: str | None = None        # the bundled rig those views were taken with


def synthetic_samples(root: Path = ASSETS_DIR / "samples") -> list[Sample]:
    """Contactless captures listed in ``root/manifest.csv`` with their truth and contact print."""
    manifest = root / "manifest.csv"
    if not manifest.is_file():
        return []
    with manifest.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    contact = {r.get("finger"): root / r["image"] for r in rows if r.get("kind") == "contact"}
    out = []
    for r in rows:
        if r.get("kind") != "contactless":
            continue
        truth = root / r["truth"] if r.get("truth") else None
        label = f"synthetic {r.get('finger')} {r.get('view')} #{r.get('capture')}"
        out.append(Sample(label, root / r["image"], truth if truth and truth.is_file() else None,
                          contact.get(r.get("finger")), "synthetic"))
    return out


def real_samples(root: Path = ASSETS_DIR / "real" / "ds1", limit: int = 6) -> list[Sample]:
    """Front views (``*_0.png``) of ds1 with the device print of the same finger as reference,
    and the capture's three views when all are bundled (the Fused tab)."""
    out = []
    for img in sorted((root / "raw").glob("*_*_*_0.png"))[:limit]:
        subject, finger, capture, _view = img.stem.split("_")
        ref = root / "sire" / f"SIRE-{subject}_{finger}_2.png"
        views = tuple(img.with_name(f"{subject}_{finger}_{capture}_{v}.png") for v in range(3))
        out.append(Sample(f"real ds1 {subject}_{finger} front", img, None,
                          ref if ref.is_file() else None, "real",
                          views if all(v.is_file() for v in views) else (), "ds1"))
    return out


def gallery() -> list[Sample]:
    """All bundled samples, synthetic first."""
    return synthetic_samples() + real_samples()


def sample_for_path(path: str | Path) -> Sample:
    """A gallery entry for a file given on the command line (matched to the gallery if bundled)."""
    p = Path(path).resolve()
    for s in gallery():
        if s.image.resolve() == p:
            return s
    return Sample(p.name, p, kind="file")
