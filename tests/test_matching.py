"""NBIS wrapper: conventions, exports, NFIQ2 fallback, and the matcher validation on FVC2002."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from finger3d.evaluation import matching
from finger3d.evaluation.protocols import fvc_pairs, fvc_samples

FVC = Path(__file__).resolve().parents[1] / "assets" / "real" / "fvc2002_db2b"


def _fvc(name: str) -> np.ndarray:
    return cv2.imread(str(FVC / f"{name}.png"), cv2.IMREAD_GRAYSCALE)


def test_fvc_protocol_counts():
    pairs = fvc_pairs(fvc_samples(FVC))
    assert sum(p.genuine for p in pairs) == 280
    assert sum(not p.genuine for p in pairs) == 45
    assert len({(p.probe, p.reference) for p in pairs}) == 325


@pytest.mark.slow
def test_fvc2002_db2b_eer_within_one_point_of_two_percent():
    from finger3d.evaluation.verification import fvc_validation

    r = fvc_validation(FVC)
    g, i = r.scored.select()
    assert (len(g), len(i)) == (280, 45)
    assert abs(r.eer.percent - 2.0) <= 1.0, r.eer
    assert r.eer.low <= r.eer.eer <= r.eer.high


def test_rescale_to_500ppi_and_input_kinds():
    img = _fvc("101_1")
    t = matching.extract(img, ppi=569)
    assert t.shape == (round(560 * 500 / 569), round(296 * 500 / 569))
    from_path = matching.extract(FVC / "101_1.png", ppi=569)
    from_float = matching.extract(img.astype(np.float32) / 255.0, ppi=569)
    assert len(t) == len(from_path) == len(from_float) > 20
    png = (FVC / "101_1.png").read_bytes()
    assert len(matching.extract(png)) > 20          # bytes at 500 ppi go straight to NBIS


def test_coordinates_origin_top_left_and_angles_ccw_on_screen():
    img = _fvc("101_1")
    full = matching.extract(img)
    cropped = matching.extract(img[60:])
    # y is the row from the top: cropping 60 rows off the top moves minutiae up by 60
    a = np.array([(m.x, m.y - 60) for m in full.minutiae if m.y > 120], float)
    b = np.array([(m.x, m.y) for m in cropped.minutiae if m.y > 60], float)
    nearest = np.hypot(*(a[:, None, :] - b[None, :, :]).transpose(2, 0, 1)).min(axis=1)
    assert np.mean(nearest <= 2.0) >= 0.8
    # transposing swaps x and y; a direction at angle t (CCW with y up) becomes 270 - t
    tr = matching.extract(np.ascontiguousarray(img.T))
    fa, ta = full.as_array(), tr.as_array()
    dist = np.hypot(fa[:, None, 0] - ta[None, :, 1], fa[:, None, 1] - ta[None, :, 0])
    diffs = []
    for i, j in enumerate(dist.argmin(axis=1)):
        if dist[i, j] <= 2.0:
            d = (ta[j, 2] - (270.0 - fa[i, 2])) % 360.0
            diffs.append(min(d, 360.0 - d))
    assert len(diffs) > 10 and np.median(diffs) < 12.0


def test_exports_and_iso_roundtrip(tmp_path):
    t = matching.extract(_fvc("101_1"), ppi=569)
    lines = t.to_xyt().splitlines()
    assert len(lines) == len(t)
    x, y, th, q = (int(v) for v in lines[0].split())
    assert (x, y) == (t.minutiae[0].x, t.minutiae[0].y) and 0 <= th < 360 and 0 <= q <= 100
    iso = t.to_iso()
    assert iso[:4] == b"FMR\x00"
    back = matching.load_iso(iso)
    assert len(back) == len(t)
    other = matching.extract(_fvc("101_2"), ppi=569)
    assert abs(matching.compare(back, other) - matching.compare(t, other)) <= 2
    assert t.write_xyt(tmp_path / "a.xyt").read_text() == t.to_xyt()
    assert t.write_iso(tmp_path / "a.ist").read_bytes() == iso
    arr = t.as_array()
    assert arr.shape == (len(t), 5) and set(np.unique(arr[:, 3])) <= {1.0, 2.0}


def test_scores_separate_genuine_from_impostor():
    a = matching.extract(_fvc("101_1"), ppi=569)
    b = matching.extract(_fvc("101_2"), ppi=569)
    c = matching.extract(_fvc("102_1"), ppi=569)
    assert matching.compare(a, b) > matching.MATCH_THRESHOLD > matching.compare(a, c)
    assert matching.mated_pairs(a, b) > 2 * matching.mated_pairs(a, c)
    assert matching.mated_pairs(a, a) == len(a)


def test_mated_pairs_survive_rotation():
    img = _fvc("101_1")
    h, w = img.shape
    m = cv2.getRotationMatrix2D((w / 2, h / 2), 20.0, 1.0)
    rot = cv2.warpAffine(img, m, (w, h), borderValue=255)
    a, b = matching.extract(img), matching.extract(rot)
    assert matching.mated_pairs(a, b) >= 0.5 * min(len(a), len(b))


def test_blank_and_masked_images():
    assert len(matching.extract(np.ones((200, 200), np.float32))) == 0
    img = _fvc("101_1").astype(np.float32) / 255.0
    img[:100] = np.nan                                   # NaN becomes white background
    mask = np.ones(img.shape, bool)
    mask[:, :50] = False
    t = matching.extract(img, mask=mask)
    assert all(m.y >= 90 and m.x >= 40 for m in t.minutiae)


def test_iso_roundtrip_of_a_print_without_minutiae():
    """NBIS writes a 26-byte record without a finger view and cannot read it back itself; it
    must load as an empty template scoring 0 (a blank unwarp once crashed the report)."""
    blank = matching.extract(np.ones((200, 200), np.float32))
    loaded = matching.load_iso(blank.to_iso())
    assert len(loaded) == 0
    real = matching.extract(_fvc("101_1"))
    assert len(real) > 10 and matching.compare(loaded, real) == 0
    assert len(matching.load_iso(real.to_iso())) == len(real)


def test_nfiq2_ok_and_unavailable(monkeypatch):
    q = matching.nfiq2(_fvc("101_1"), ppi=569)
    assert q.status == "ok" and 0 <= q.score <= 100
    import nbis

    real = matching._extractor

    class Failing:
        def extract_minutiae(self, data):
            raise nbis.NbisError.Nfiq2ComputeFailed(1)

    monkeypatch.setattr(matching, "_extractor", lambda nfiq: Failing() if nfiq else real(False))
    t = matching.extract(_fvc("101_1"), ppi=569, nfiq2=True)
    assert t.quality.status == "unavailable" and t.quality.score is None and len(t) > 20


def test_annotate_returns_rgb():
    out = matching.annotate(_fvc("101_1"))
    assert out.ndim == 3 and out.shape[2] == 3 and out.dtype == np.uint8
