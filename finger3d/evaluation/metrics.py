"""Verification metrics from genuine and impostor score lists: ROC / DET, EER, FMR / FNMR.

Scores are similarities (higher = more alike, e.g. bozorth3). A comparison is *accepted* at
threshold ``t`` when ``score >= t``. So, at ``t``:

- FMR(t)  = fraction of impostor scores >= t  (false match rate),
- FNMR(t) = fraction of genuine scores  <  t  (false non-match rate).

The operating points are taken at every distinct score (plus one threshold above the highest
score, where FMR = 0 and FNMR = 1, and the lowest score, where FMR = 1 ... if every score is
accepted). The ROC is the polyline through these points; the EER is where that polyline crosses
FMR = FNMR, found by linear interpolation between the two operating points that bracket the
crossing. ``Eer.low`` / ``Eer.high`` give the FVC-style interval (Maio et al. 2002) for
reference; the interpolated value always lies inside it.

Example::

    >>> e = eer([3, 4, 5, 6], [0, 1, 2, 3.5])
    >>> round(e.eer, 3)
    0.25
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Roc:
    """Operating points, ordered by increasing threshold (FMR falls, FNMR rises)."""

    thresholds: np.ndarray  # float64 (K,)
    fmr: np.ndarray         # float64 (K,)
    fnmr: np.ndarray        # float64 (K,)
    n_genuine: int
    n_impostor: int

    @property
    def tmr(self) -> np.ndarray:
        """True match rate 1 - FNMR (the ROC's y axis)."""
        return 1.0 - self.fnmr


@dataclass(frozen=True)
class Eer:
    """Equal error rate (fraction, not %), the threshold where it is reached (interpolated
    between the bracketing scores), and the FVC interval ``[low, high]``."""

    eer: float
    threshold: float
    low: float
    high: float
    n_genuine: int
    n_impostor: int

    @property
    def percent(self) -> float:
        return 100.0 * self.eer


def _as_scores(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).ravel()
    if a.size == 0:
        raise ValueError(f"{name} score list is empty")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} scores contain NaN or infinite values")
    return a


def roc(genuine, impostor) -> Roc:
    """ROC / DET operating points at every distinct score (see module docstring)."""
    g = np.sort(_as_scores(genuine, "genuine"))
    i = np.sort(_as_scores(impostor, "impostor"))
    uniq = np.unique(np.concatenate([g, i]))
    thr = np.concatenate([uniq, [uniq[-1] + 1.0]])
    # FMR(t) = #(imp >= t) / n ; FNMR(t) = #(gen < t) / n
    fmr = 1.0 - np.searchsorted(i, thr, side="left") / i.size
    fnmr = np.searchsorted(g, thr, side="left") / g.size
    return Roc(thr, fmr, fnmr, g.size, i.size)


def eer(genuine, impostor) -> Eer:
    """Equal error rate by linear interpolation of the ROC polyline (see module docstring)."""
    r = roc(genuine, impostor)
    d = r.fnmr - r.fmr  # increases from <= 0 (first threshold: FNMR = 0) to >= 0 (last: FMR = 0)
    k = int(np.argmax(d >= 0))  # first point with FNMR >= FMR
    if d[k] == 0 or k == 0:
        value, t = float(r.fmr[k]), float(r.thresholds[k])
    else:
        # points k-1 (d < 0) and k (d > 0): where does the segment cross d = 0?
        lam = -d[k - 1] / (d[k] - d[k - 1])
        value = float(r.fmr[k - 1] + lam * (r.fmr[k] - r.fmr[k - 1]))
        t = float(r.thresholds[k - 1] + lam * (r.thresholds[k] - r.thresholds[k - 1]))
    low, high = _fvc_interval(r)
    return Eer(value, t, low, high, r.n_genuine, r.n_impostor)


def _fvc_interval(r: Roc) -> tuple[float, float]:
    """FVC2000 EER interval: t1 = last threshold with FNMR <= FMR, t2 = first with FNMR >= FMR."""
    le = np.nonzero(r.fnmr <= r.fmr)[0]
    ge = np.nonzero(r.fnmr >= r.fmr)[0]
    t1, t2 = le[-1], ge[0]
    if r.fnmr[t1] + r.fmr[t1] <= r.fmr[t2] + r.fnmr[t2]:
        lo, hi = r.fnmr[t1], r.fmr[t1]
    else:
        lo, hi = r.fmr[t2], r.fnmr[t2]
    return float(min(lo, hi)), float(max(lo, hi))


def rates_at(genuine, impostor, thresholds) -> tuple[np.ndarray, np.ndarray]:
    """(FMR, FNMR) arrays at the given thresholds (accept when score >= threshold)."""
    g = np.sort(_as_scores(genuine, "genuine"))
    i = np.sort(_as_scores(impostor, "impostor"))
    t = np.asarray(thresholds, dtype=np.float64)
    fmr = 1.0 - np.searchsorted(i, t, side="left") / i.size
    fnmr = np.searchsorted(g, t, side="left") / g.size
    return fmr, fnmr


def fnmr_at_fmr(genuine, impostor, target_fmr: float) -> float:
    """Lowest FNMR over thresholds whose FMR <= ``target_fmr`` (e.g. FNMR@FMR=1%)."""
    r = roc(genuine, impostor)
    ok = r.fmr <= target_fmr
    return float(r.fnmr[ok].min())


def fmr_at_fnmr(genuine, impostor, target_fnmr: float) -> float:
    """Lowest FMR over thresholds whose FNMR <= ``target_fnmr``."""
    r = roc(genuine, impostor)
    ok = r.fnmr <= target_fnmr
    return float(r.fmr[ok].min())


def relative_reduction(before: float, after: float) -> float:
    """(before - after) / before; 0 when ``before`` is 0."""
    return 0.0 if before == 0 else (before - after) / before


@dataclass(frozen=True)
class Summary:
    """Everything a table row needs about one score set."""

    eer: float
    eer_low: float
    eer_high: float
    threshold: float
    fnmr_at_fmr_1pct: float
    fnmr_at_fmr_01pct: float
    median_genuine: float
    median_impostor: float
    n_genuine: int
    n_impostor: int


def summarize(genuine, impostor) -> Summary:
    """EER with interval, FNMR at FMR 1% and 0.1%, medians and counts."""
    e = eer(genuine, impostor)
    return Summary(e.eer, e.low, e.high, e.threshold,
                   fnmr_at_fmr(genuine, impostor, 0.01), fnmr_at_fmr(genuine, impostor, 0.001),
                   float(np.median(genuine)), float(np.median(impostor)), e.n_genuine, e.n_impostor)
