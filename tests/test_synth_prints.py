"""Master prints and contact impressions behave like real prints for NBIS (mindtct, bozorth3)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from finger3d.io import encode_png
from finger3d.synth import generate_finger

nbis = pytest.importorskip("nbis")

SEEDS = (101, 102, 103, 104)


@pytest.fixture(scope="module")
def prints():
    cv2.setNumThreads(1)
    ex = nbis.new_nbis_extractor(nbis.NbisExtractorSettings(
        min_quality=0.0, get_center=False, check_fingerprint=False, compute_nfiq2=False, ppi=500.0))
    out = []
    for seed in SEEDS:
        s = generate_finger(seed, views=(), captures=0, contact=1)
        out.append((s, ex.extract_minutiae(encode_png(s.master_capture.image, dpi=500)),
                    ex.extract_minutiae(encode_png(s.contacts[0].image, dpi=500))))
    return out


def test_minutiae_counts_in_the_range_of_real_prints(prints):
    for s, master, contact in prints:
        n_m, n_c = len(master.get()), len(contact.get())
        assert 30 <= n_m <= 120, (s.seed, s.master.pattern, n_m)
        assert 20 <= n_c <= 70, (s.seed, s.master.pattern, n_c)


def test_contact_matches_its_own_master_and_not_others(prints):
    scores = np.array([[c.compare(m) for _, m, _ in prints] for _, _, c in prints])
    genuine = np.diag(scores)
    impostor = scores[~np.eye(len(prints), dtype=bool)]
    assert genuine.min() > impostor.max(), scores
    assert np.median(genuine) >= 40 and impostor.max() < 30, scores


def test_contact_truth_maps_into_the_master(prints):
    s, _, _ = prints[0]
    t = s.contacts[0].truth
    h, w = s.master.shape
    u, v = t.uv[0][t.mask], t.uv[1][t.mask]
    assert t.meta["kind"] == "contact" and t.mask.mean() > 0.2
    assert np.all((u >= 0) & (u < w) & (v >= 0) & (v < h))
    assert np.nanmax(np.abs(t.depth)) == 0.0
    # the true period of the impression stays close to the master's (elastic distortion only)
    ratio = np.nanmedian(t.period) / np.nanmedian(s.master.period_px[s.master.mask])
    assert 0.85 < ratio < 1.15
