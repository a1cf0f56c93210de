"""compare_prints (issue 20, part 1): synthetic pairs of known warp, identical and impostor
pairs, and the `finger3d compare` command."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from finger3d.cli import main
from finger3d.evaluation.alignment import Similarity, align_images, fit_similarity
from finger3d.evaluation.compare import compare_prints, prepare_reference
from finger3d.evaluation.distortion import lucas_kanade
from finger3d.io import read_image
from finger3d.units import PRINT_PIXEL_MM
from pipeline_helpers import contactless_sample, needs_stages, needs_weights

ROOT = Path(__file__).resolve().parent.parent
FVC = ROOT / "assets" / "real" / "fvc2002_db2b"
FVC_PPI = 569.0
SYNTH_CONTACT = ROOT / "assets" / "samples" / "finger00000_contact0.png"


def fvc_500(name: str) -> np.ndarray:
    img = read_image(FVC / name)
    return cv2.resize(img, None, fx=500 / FVC_PPI, fy=500 / FVC_PPI, interpolation=cv2.INTER_AREA)


def sinusoid(xx, yy):
    """A smooth non-rigid field (px): up to 3 px, wavelengths 150-200 px (7.5-10 mm)."""
    return 3.0 * np.sin(2 * np.pi * yy / 160.0 + 0.5), 2.5 * np.cos(2 * np.pi * xx / 190.0)


def swelling(xx, yy, cx=240.0, cy=200.0, sigma=70.0, amp=0.06):
    """A radial swelling (px): points pushed out from (cx, cy), at most ~2.5 px."""
    dx, dy = xx - cx, yy - cy
    g = amp * np.exp(-(dx * dx + dy * dy) / (2 * sigma * sigma))
    return g * dx, g * dy


def warped_pair(reference: np.ndarray, sim: Similarity, field):
    """A print of ``reference`` under a known warp.

    The reference pixel y shows the print point q(y) = S^-1(y + w(y)). The print is rendered by
    inverting q per print pixel p: y = S(p) - w(y) (fixed point; |grad w| << 1). Returns the
    print (white outside) and the function q.
    """
    h, w = reference.shape
    hp, wp = int(h * 1.15), int(w * 1.15)
    yy, xx = np.mgrid[0:hp, 0:wp].astype(np.float64)
    sp = sim.apply(np.stack([xx.ravel(), yy.ravel()], 1))
    sx, sy = sp[:, 0].reshape(hp, wp), sp[:, 1].reshape(hp, wp)
    x, y = sx.copy(), sy.copy()
    for _ in range(30):
        wx, wy = field(x, y)
        x, y = sx - wx, sy - wy
    moving = cv2.remap(reference.astype(np.float32), x.astype(np.float32), y.astype(np.float32),
                       cv2.INTER_CUBIC, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0)

    def q(xr, yr):
        wx, wy = field(xr, yr)
        pts = sim.inverse().apply(np.stack([(xr + wx).ravel(), (yr + wy).ravel()], 1))
        return pts[:, 0].reshape(xr.shape), pts[:, 1].reshape(xr.shape)

    return np.clip(moving, 0, 1), q


def true_residual(result, q):
    """The residual the comparison should find: S_f(q(y)) - y in its overlap (px, (2, N))."""
    yy, xx = np.nonzero(result.overlap)
    qx, qy = q(xx.astype(np.float64), yy.astype(np.float64))
    mapped = result.alignment.apply(np.stack([qx, qy], 1))
    return np.stack([mapped[:, 0] - xx, mapped[:, 1] - yy]), np.stack([qx, qy], 1), np.stack([xx, yy], 1)


CASES = {
    "fvc-sinusoid": (lambda: fvc_500("101_1.png"), Similarity.from_params(1.04, 8.0, -30.0, 15.0), sinusoid),
    "synthetic-swelling": (lambda: read_image(SYNTH_CONTACT), Similarity.from_params(0.97, -5.0, 20.0, -10.0), swelling),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_known_warp_is_recovered_within_0_05_mm(case):
    make_ref, sim, field = CASES[case]
    ref = make_ref()
    moving, q = warped_pair(ref, sim, field)
    res = compare_prints(moving, ref)
    assert res.alignment_method == "minutiae" and res.n_pairs >= 15, res.summary()
    assert not res.polarity_inverted
    assert res.overlap_mm2 > 150.0
    # the similarity: the least-squares similarity of the true correspondences in the overlap
    r_true, qxy, yxy = true_residual(res, q)
    expected = fit_similarity(qxy, yxy)
    assert abs(res.alignment.scale - expected.scale) < 0.005
    assert abs(res.alignment.rotation_deg - expected.rotation_deg) < 0.3
    centre = qxy.mean(0, keepdims=True)
    assert np.hypot(*(res.alignment.apply(centre) - expected.apply(centre))[0]) < 0.5  # px
    # and the nominal similarity, loosely (the field has a small similarity part)
    assert abs(res.alignment.scale - sim.scale) < 0.02
    assert abs(res.alignment.rotation_deg - sim.rotation_deg) < 1.0
    # the recovered residual field against the true one, in the overlap
    yy, xx = np.nonzero(res.overlap)
    r = res.displacement[:, yy, xx]
    err_mm = np.sqrt(np.mean(np.sum((r - r_true) ** 2, 0))) * PRINT_PIXEL_MM
    true_rms_mm = np.sqrt(np.mean(np.sum(r_true ** 2, 0))) * PRINT_PIXEL_MM
    assert true_rms_mm > 0.04  # the warp is not trivial: the test could fail
    assert err_mm < 0.05, (err_mm, true_rms_mm)
    assert abs(res.residual_rms_mm - true_rms_mm) < 0.05
    assert res.residual_p90_mm >= res.residual_rms_mm * 0.9
    # the heatmap is the field's magnitude, NaN outside the overlap
    assert np.all(np.isnan(res.residual_mm[~res.overlap]))
    assert np.all(np.isfinite(res.residual_mm[res.overlap]))


def test_identical_pair_has_near_zero_residual_and_a_high_score():
    ref = fvc_500("101_1.png")
    res = compare_prints(ref, ref)
    assert res.score > 200
    assert res.residual_rms_mm < 0.01 and res.residual_p90_mm < 0.015
    assert abs(res.alignment.scale - 1) < 1e-3 and abs(res.alignment.rotation_deg) < 0.1
    assert np.allclose(res.alignment.translation_px, 0, atol=0.3)


def test_impostor_pair_scores_low_and_genuine_high():
    genuine = compare_prints(FVC / "101_1.png", FVC / "101_2.png", ppi=FVC_PPI, reference_ppi=FVC_PPI)
    impostor = compare_prints(FVC / "101_1.png", FVC / "102_1.png", ppi=FVC_PPI, reference_ppi=FVC_PPI)
    assert impostor.score < 25 < 60 < genuine.score
    assert genuine.n_pairs > 2 * impostor.n_pairs
    assert genuine.residual_rms_mm < 0.2  # two contact impressions: a few tenths of a mm at most


def test_reference_ppi_rescales_the_reference():
    ref = fvc_500("101_1.png")
    big = cv2.resize(ref, None, fx=1.25, fy=1.25, interpolation=cv2.INTER_LINEAR)
    res = compare_prints(ref, big, reference_ppi=625.0)
    assert res.reference_image.shape == pytest.approx(ref.shape, abs=1)
    assert abs(res.alignment.scale - 1) < 0.01 and res.residual_rms_mm < 0.03


def test_inverted_polarity_is_detected():
    ref = fvc_500("101_1.png")
    moving, _ = warped_pair(ref, Similarity.from_params(1.0, 4.0, 10.0, 5.0), sinusoid)
    inv = np.where(moving < 0.999, 1.0 - moving, 1.0)  # ridges bright, background still white
    res = compare_prints(inv, ref)
    assert res.polarity_inverted
    assert res.residual_rms_mm < 0.2 and res.score > 40


def test_a_prepared_reference_gives_the_same_comparison():
    """prepare_reference (500 ppi, mask, minutiae once) changes nothing but the time."""
    prepared = prepare_reference(FVC / "101_2.png", ppi=FVC_PPI)
    assert prepared.template is not None and len(prepared.template) > 20
    once = compare_prints(FVC / "101_1.png", prepared, ppi=FVC_PPI)
    each = compare_prints(FVC / "101_1.png", FVC / "101_2.png", ppi=FVC_PPI, reference_ppi=FVC_PPI)
    assert once.score == each.score > 60
    assert once.residual_rms_mm == pytest.approx(each.residual_rms_mm, abs=1e-6)
    assert np.array_equal(once.reference_mask, each.reference_mask)


def test_lucas_kanade_recovers_a_subpixel_shift_and_a_smooth_field():
    ref = fvc_500("101_1.png")[100:300, 100:300].astype(np.float32)
    h, w = ref.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    d_row = 0.8 + 0.5 * np.sin(2 * np.pi * xx / 120.0)   # px: the true flow, ref y ~ mov(y + d)
    d_col = -0.6 + 0.4 * np.cos(2 * np.pi * yy / 150.0)
    # mov(p) = ref(p - d(p)) to first order in grad d: mov(y + d(y)) = ref(y)
    mov = cv2.remap(ref, xx - d_col, yy - d_row, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    v_row, v_col = lucas_kanade(ref, mov, radius=7, num_warp=3)
    inner = (slice(20, -20), slice(20, -20))
    err = np.hypot(v_row - d_row, v_col - d_col)[inner]
    assert np.median(err) < 0.1 and np.percentile(err, 90) < 0.3, (np.median(err), np.percentile(err, 90))


def test_image_registration_recovers_rotation_and_shift():
    ref = fvc_500("101_1.png")
    sim = Similarity.from_params(1.0, 6.0, 12.0, -7.0)
    moving, _ = warped_pair(ref, sim, lambda x, y: (0 * x, 0 * y))
    est, resp = align_images(moving, ref, moving < 0.999, None)
    assert resp > 0.05
    assert abs(est.rotation_deg - sim.rotation_deg) < 1.0
    p = np.array([[150.0, 200.0]])
    assert np.hypot(*(est.apply(p) - sim.apply(p))[0]) < 3.0


def test_masks_and_nan_outside_are_respected():
    ref = fvc_500("101_1.png")
    mask = np.zeros(ref.shape, bool)
    mask[40:-40, 40:-40] = True
    nan_print = np.where(mask, ref, np.nan).astype(np.float32)
    res = compare_prints(nan_print, ref, reference_mask=mask)
    assert not res.print_mask[:40].any() and not res.reference_mask[:40].any()
    assert not res.overlap[~mask].any()
    assert res.residual_rms_mm < 0.01


def test_pictures_have_the_reference_shape():
    res = compare_prints(FVC / "101_1.png", FVC / "101_2.png", ppi=FVC_PPI, reference_ppi=FVC_PPI)
    h, w = res.reference_image.shape
    assert res.checkerboard().shape == (h, w, 3) and res.overlay_rgb().shape == (h, w, 3)
    assert res.blend(0.3).shape == (h, w, 3)
    heat = res.heatmap_rgb()
    assert heat.dtype == np.uint8 and heat.shape[0] >= h and heat.shape[1] > w  # + colour bar
    assert res.pairs_rgb().shape[1] == res.print_image.shape[1] + w


# ----------------------------------------------------------------------------- CLI
def test_cli_compare_writes_json_and_pictures(tmp_path, capsys):
    out = tmp_path / "cmp"
    code = main(["compare", str(FVC / "101_1.png"), str(FVC / "101_2.png"), "--out", str(out),
                 "--print-ppi", "569", "--reference-ppi", "569"])
    assert code == 0, capsys.readouterr().err
    data = json.loads((out / "compare.json").read_text())
    assert {"score", "residual_rms_mm", "residual_p90_mm", "n_pairs", "alignment"} <= set(data)
    assert data["score"] > 60 and 0 < data["residual_rms_mm"] < 0.2 and data["n_pairs"] > 20
    assert {"scale", "rotation_deg", "tx_px", "ty_px", "matrix"} <= set(data["alignment"])
    for name in ("heatmap.png", "checkerboard.png", "overlay.png", "pairs.png"):
        with Image.open(out / name) as im:
            assert im.mode == "RGB" and im.width > 100
    assert "score" in capsys.readouterr().out


def test_cli_compare_missing_or_corrupt_file_is_one_line_error(tmp_path, capsys):
    code = main(["compare", str(tmp_path / "nope.png"), str(FVC / "101_2.png"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 3 and err.count("\n") == 1 and "nope.png: no such file" in err
    assert "Traceback" not in err
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n not really")
    code = main(["compare", str(FVC / "101_1.png"), str(bad), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 4 and err.count("\n") == 1 and "bad.png" in err
    code = main(["compare", str(FVC / "101_1.png"), str(FVC / "101_2.png"), "--out", str(tmp_path / "o"),
                 "--reference-ppi", "0"])
    assert code == 2 and "--reference-ppi" in capsys.readouterr().err
    assert not (tmp_path / "o" / "compare.json").exists()


@needs_stages
@needs_weights
def test_run_with_reference_puts_the_comparison_in_report_json(tmp_path, capsys):
    photo = contactless_sample()
    contact = Path(str(photo).replace("_c0_front", "_contact0"))
    if not contact.is_file():
        pytest.skip(f"no contact print beside {photo}")
    out = tmp_path / "run"
    code = main(["run", str(photo), "--out", str(out), "--unwarp", "raw,ellipsoidal", "--no-mesh",
                 "--no-nfiq2", "--reference", str(contact), "--quiet"])
    assert code == 0, capsys.readouterr().err
    report = json.loads((out / "report.json").read_text())
    for method in ("raw", "ellipsoidal"):
        cmp_ = report["prints"][method]["comparison"]
        assert {"score", "residual_rms_mm", "residual_p90_mm", "n_pairs", "alignment"} <= set(cmp_)
        assert isinstance(cmp_["score"], int) and cmp_["n_pairs"] >= 0
        stem = method
        assert (out / f"compare_{stem}_heatmap.png").is_file()
        assert f"compare_{stem}_heatmap.png" in report["files"]
    # a missing reference is a one-line error before any work
    code = main(["run", str(photo), "--out", str(tmp_path / "run2"), "--reference",
                 str(tmp_path / "none.png")])
    err = capsys.readouterr().err
    assert code == 3 and err.count("\n") == 1 and "none.png: no such file" in err
    assert not (tmp_path / "run2" / "report.json").exists()


@needs_stages
def test_residual_table_of_one_ds1_finger():
    """finger3d.evaluation.residuals on one bundled ds1 front photo against its other capture's
    device print: every method scored, the common area inside every overlap, the counts said."""
    import finger3d
    from finger3d.evaluation.residuals import ResidualTable, finger_residuals

    ds1 = ROOT / "assets" / "real" / "ds1"
    rec = finger3d.reconstruct(ds1 / "raw" / "2_6_1_0.png", rig="ds1")
    methods = ("cylindrical", "raw")
    row = finger_residuals(rec, ds1 / "sire" / "SIRE-2_6_2.png", methods)
    for m in methods:
        assert row[m]["score"] > 40 and 0.05 < row[m]["rms_mm"] < 0.5
        assert row[m]["rms_common_mm"] is not None and row[m]["overlap_mm2"] >= row["common_overlap_mm2"] > 100
    assert row["lowest_rms"] in methods and row["lowest_common_rms"] in methods
    table = ResidualTable(methods, [{"photo": "2_6_1_0.png", **row}])
    assert table.agreement() == (int(row["lowest_rms_is_highest_score"]), 1)
    md = table.markdown()
    assert "| cylindrical |" in md and "| raw |" in md and "of 1 fingers" in md
