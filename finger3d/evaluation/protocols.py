"""Matching protocols: which comparisons are genuine and which impostor, saved as CSV.

A protocol is a list of :class:`Pair` (probe id, reference id, genuine flag, group label);
ids are sample keys (strings) of a :class:`SampleSet`. Every list is built deterministically
(sorted keys, fixed seeds where sampling is involved), so the same call gives the same CSV.

Protocols here:

- :func:`fvc_pairs` — FVC2002 (Maio et al. 2002): all impression pairs i<j of each finger
  (genuine), first impression of each finger against the first of every other (impostor).
- :func:`unsw_cl_c_pairs` — UNSW-like contactless-contact: every first-capture contactless
  image of each pose against the first contact print of every finger (paper section 4.4.1).
- :func:`unsw_cl_cl_pairs` — UNSW-like contactless-contactless: capture 1 (reference) of every
  finger and pose against capture 2 (probe) of every finger and pose; same finger = genuine
  for any pose pair (nine pose groups).
- :func:`cl2c_pairs` — PolyU-CL2C-like: 6 front captures and 6 contact prints per finger;
  CL-C all captures x all contact prints; CL-CL all unordered pairs of contactless captures.
"""
from __future__ import annotations

import csv
import itertools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

POSES = ("front", "right", "left")


@dataclass(frozen=True)
class Pair:
    """One comparison: ``probe`` against ``reference`` (sample keys)."""

    probe: str
    reference: str
    genuine: bool
    group: str = "all"


@dataclass(frozen=True)
class Sample:
    """One image of a protocol: key, path, finger id, capture number, view/pose, kind
    (contactless | contact), and (optionally) the ground-truth file."""

    key: str
    image: str
    finger: str
    capture: int
    view: str
    kind: str
    truth: str | None = None


# ----------------------------------------------------------------------------- CSV
PAIR_FIELDS = ("probe", "reference", "genuine", "group")


def write_pairs(path: str | os.PathLike, pairs: Sequence[Pair]) -> Path:
    """Write pairs as CSV (probe,reference,genuine,group; genuine is 1/0), atomically."""
    from ..io import atomic_path
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(PAIR_FIELDS)
            for p in pairs:
                w.writerow((p.probe, p.reference, int(p.genuine), p.group))
    return Path(path)


def read_pairs(path: str | os.PathLike) -> list[Pair]:
    """Read a CSV written by :func:`write_pairs`."""
    with open(path, newline="") as fh:
        return [Pair(r["probe"], r["reference"], r["genuine"] in ("1", "True", "true"), r["group"])
                for r in csv.DictReader(fh)]


def count(pairs: Iterable[Pair]) -> tuple[int, int]:
    """(number of genuine, number of impostor) pairs."""
    g = i = 0
    for p in pairs:
        if p.genuine:
            g += 1
        else:
            i += 1
    return g, i


# ----------------------------------------------------------------------------- FVC2002
FVC_PPI = 569.0


def fvc_samples(root: str | os.PathLike) -> list[Sample]:
    """Samples of an FVC set laid out as ``<finger>_<impression>.png`` (sorted)."""
    out = []
    for p in sorted(Path(root).glob("*_*.png"), key=lambda q: tuple(int(s) for s in q.stem.split("_"))):
        finger, imp = p.stem.split("_")
        out.append(Sample(p.stem, str(p), finger, int(imp), "contact", "contact"))
    if not out:
        from ..errors import InputNotFoundError
        raise InputNotFoundError("no <finger>_<impression>.png images found", root)
    return out


def fvc_pairs(samples: Sequence[Sample]) -> list[Pair]:
    """FVC protocol: genuine = every impression pair i<j of a finger (10 fingers x 8
    impressions: 280); impostor = impression 1 of each finger vs impression 1 of every other
    finger, each unordered pair once (45)."""
    by_finger: dict[str, list[Sample]] = {}
    for s in samples:
        by_finger.setdefault(s.finger, []).append(s)
    fingers = sorted(by_finger, key=lambda f: (len(f), f))
    pairs = []
    for f in fingers:
        imps = sorted(by_finger[f], key=lambda s: s.capture)
        for a, b in itertools.combinations(imps, 2):
            pairs.append(Pair(a.key, b.key, True, "genuine"))
    firsts = [min(by_finger[f], key=lambda s: s.capture) for f in fingers]
    for a, b in itertools.combinations(firsts, 2):
        pairs.append(Pair(a.key, b.key, False, "impostor"))
    return pairs
