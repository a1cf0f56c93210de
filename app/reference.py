"""The reference print an analyst compares the unwarped prints with (a contact / device print).

The comparison itself is :func:`finger3d.evaluation.compare.compare_prints` (NBIS score,
similarity alignment, minutiae pairs, residual distortion in mm); this module only holds the
reference and calls it once per unwarped print.
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from finger3d.units import PRINT_PPI

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReferencePrint:
    """A contact print: float32 grey [0, 1] at ``ppi`` (resampled to 500 ppi by the comparison);
    ``origin``: "sample" (the gallery sample's device / contact print) or "upload"."""

    label: str
    image: np.ndarray
    ppi: float = PRINT_PPI
    origin: str = "sample"
    _prepared: list = field(default_factory=list, init=False, repr=False, compare=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False, compare=False)

    def prepared(self):
        """The :class:`~finger3d.evaluation.compare.PreparedReference` (500 ppi, mask, NBIS
        template), made on first call and shared by every comparison (thread-safe)."""
        from finger3d.evaluation.compare import prepare_reference

        with self._lock:
            if not self._prepared:
                self._prepared.append(prepare_reference(self.image, ppi=float(self.ppi)))
            return self._prepared[0]


@dataclass
class ComparisonOutcome:
    """One print against the reference: the :class:`~finger3d.evaluation.compare.Comparison`
    (None when it failed, with ``error``) and the seconds it took."""

    comparison: Any | None
    seconds: float
    error: str | None = None

    @property
    def score(self) -> int | None:
        return None if self.comparison is None else int(self.comparison.score)


def compare(image: np.ndarray, mask: np.ndarray | None, reference: ReferencePrint,
            polarity: str = "auto") -> ComparisonOutcome:
    """``compare_prints(print, reference)`` for one 500 ppi unwarped print (never raises)."""
    from finger3d.evaluation.compare import compare_prints

    t0 = time.perf_counter()
    try:
        comparison = compare_prints(image, reference.prepared(), print_mask=mask, polarity=polarity)
    except Exception as exc:  # noqa: BLE001 - one failed comparison must not hide the prints
        log.warning("comparison with %s failed: %s", reference.label, exc)
        return ComparisonOutcome(None, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}")
    return ComparisonOutcome(comparison, time.perf_counter() - t0)
