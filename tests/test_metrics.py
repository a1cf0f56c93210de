"""EER / ROC / FMR / FNMR on hand-made score lists."""
from __future__ import annotations

import numpy as np
import pytest

from finger3d.evaluation import metrics


def test_perfect_separation_gives_zero_eer():
    e = metrics.eer([10, 11, 12], [1, 2, 3])
    assert e.eer == 0.0 and e.low == 0.0
    assert 3 < e.threshold <= 10


def test_total_overlap_gives_half():
    e = metrics.eer([5, 5, 5, 5], [5, 5, 5, 5])
    # every threshold is either "accept all" (FMR 1, FNMR 0) or "reject all" (FMR 0, FNMR 1)
    assert e.eer == pytest.approx(0.5)


def test_exact_crossing_at_an_operating_point():
    e = metrics.eer([3, 4, 5, 6], [0, 1, 2, 3.5])
    assert e.eer == pytest.approx(0.25)
    assert e.threshold == pytest.approx(3.5)
    assert e.low == e.high == pytest.approx(0.25)


def test_interpolated_crossing_between_operating_points():
    # genuine 10 scores, impostor 4: at t=5 FMR=2/4=0.5, FNMR=0; at t=6 FMR=0, FNMR=0.1
    gen = [6, 7, 7, 8, 8, 9, 9, 9, 9, 9]
    imp = [1, 2, 5, 5]
    r = metrics.roc(gen, imp)
    k5, k6 = list(r.thresholds).index(5), list(r.thresholds).index(6)
    assert (r.fmr[k5], r.fnmr[k5]) == (0.5, 0.0)
    assert (r.fmr[k6], r.fnmr[k6]) == (0.0, 0.0)
    # here a threshold in (5, 6] separates the sets perfectly
    assert metrics.eer(gen, imp).eer == 0.0
    gen2 = [5, 7, 7, 8, 8, 9, 9, 9, 9, 9]  # one genuine tied with two impostors
    e = metrics.eer(gen2, imp)
    # points: t=5 -> (FMR 0.5, FNMR 0.0); t=7 -> (0.0, 0.1); the segment crosses FMR=FNMR at
    # lam with 0.5 - 0.5 lam = 0.1 lam -> lam = 5/6, EER = 1/12
    assert e.eer == pytest.approx(1 / 12)
    assert e.low <= e.eer <= e.high


def test_roc_monotone_and_ends():
    rng = np.random.default_rng(0)
    gen = rng.normal(2, 1, 500)
    imp = rng.normal(0, 1, 2000)
    r = metrics.roc(gen, imp)
    assert np.all(np.diff(r.fmr) <= 0) and np.all(np.diff(r.fnmr) >= 0)
    assert r.fmr[0] == 1.0 and r.fnmr[0] == 0.0
    assert r.fmr[-1] == 0.0 and r.fnmr[-1] == 1.0
    # two unit Gaussians 2 apart: EER = Phi(-1) = 0.1587
    assert metrics.eer(gen, imp).eer == pytest.approx(0.1587, abs=0.025)


def test_rates_at_thresholds_and_fnmr_at_fmr():
    gen = [10, 20, 30, 40]
    imp = [0, 5, 10, 15]
    fmr, fnmr = metrics.rates_at(gen, imp, [10, 16, 41])
    assert list(fmr) == [0.5, 0.0, 0.0]
    assert list(fnmr) == [0.0, 0.25, 1.0]
    assert metrics.fnmr_at_fmr(gen, imp, 0.0) == 0.25
    assert metrics.fnmr_at_fmr(gen, imp, 0.5) == 0.0
    assert metrics.fmr_at_fnmr(gen, imp, 0.0) == 0.5


def test_summary_and_relative_reduction():
    s = metrics.summarize([3, 4, 5, 6], [0, 1, 2, 3.5])
    assert s.n_genuine == 4 and s.n_impostor == 4 and s.median_genuine == 4.5
    assert metrics.relative_reduction(0.2, 0.1) == pytest.approx(0.5)
    assert metrics.relative_reduction(0.0, 0.1) == 0.0


def test_empty_or_nan_scores_raise():
    with pytest.raises(ValueError):
        metrics.eer([], [1, 2])
    with pytest.raises(ValueError):
        metrics.eer([1, float("nan")], [1, 2])
