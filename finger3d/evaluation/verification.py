"""The paper's matching experiments (sections 4.3-4.4) and the matcher validation on FVC2002.

Entry points:

- :func:`fvc_validation` — NBIS + the project's EER on FVC2002 DB2_B (FVC protocol).
- :func:`score_pairs` — bozorth3 score of every pair of a protocol, given templates.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from . import matching, metrics
from .protocols import FVC_PPI, Pair, fvc_pairs, fvc_samples

ASSETS_REAL = Path(__file__).resolve().parents[2] / "assets" / "real"
FVC_ROOT = ASSETS_REAL / "fvc2002_db2b"


@dataclass
class ScoredPairs:
    """Scores of a protocol's pairs, aligned with ``pairs``."""

    pairs: list[Pair]
    scores: np.ndarray  # float64, one per pair

    def select(self, group: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(genuine scores, impostor scores), restricted to ``group`` unless None."""
        keep = np.array([group is None or p.group == group for p in self.pairs], bool)
        gen = np.array([p.genuine for p in self.pairs], bool)
        return self.scores[keep & gen], self.scores[keep & ~gen]

    def groups(self) -> list[str]:
        seen: dict[str, None] = {}
        for p in self.pairs:
            seen.setdefault(p.group, None)
        return list(seen)

    def eer(self, group: str | None = None) -> metrics.Eer:
        g, i = self.select(group)
        return metrics.eer(g, i)


def score_pairs(templates: Mapping[str, matching.Template], pairs: Sequence[Pair]) -> ScoredPairs:
    """bozorth3 score (probe vs reference) of every pair; a missing template scores 0."""
    scores = np.zeros(len(pairs), np.float64)
    for k, p in enumerate(pairs):
        a, b = templates.get(p.probe), templates.get(p.reference)
        if a is not None and b is not None:
            scores[k] = matching.compare(a, b)
    return ScoredPairs(list(pairs), scores)


@dataclass
class FvcResult:
    """Matcher validation on an FVC set."""

    eer: metrics.Eer
    scored: ScoredPairs
    seconds_extract: float
    seconds_compare: float
    n_images: int
    root: str


def fvc_validation(root: str | os.PathLike = FVC_ROOT, ppi: float = FVC_PPI) -> FvcResult:
    """Extract every image of the FVC set at 500 ppi (rescaled from ``ppi``), run the FVC
    protocol (280 genuine, 45 impostor) and return its EER. Expected for DB2_B: about 2%."""
    samples = fvc_samples(root)
    t0 = time.perf_counter()
    templates = {s.key: matching.extract(s.image, ppi=ppi) for s in samples}
    t1 = time.perf_counter()
    scored = score_pairs(templates, fvc_pairs(samples))
    t2 = time.perf_counter()
    g, i = scored.select()
    return FvcResult(metrics.eer(g, i), scored, t1 - t0, t2 - t1, len(samples), str(root))
