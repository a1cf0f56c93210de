"""Protocols, experiment runner, report: counts, determinism, and the direction of each claim.

The direction tests run on a small synthetic UNSW-like set generated once per machine with a
reduced image size (cached under pytest's cache folder, so later runs reuse it). Stand-ins
for the pipeline, named as such:

- ``TruthUvSource`` ("exact unwarp (truth uv)"): the photo resampled through the synthetic
  ground-truth uv map; uses no project unwarping code;
- ``OracleSource`` ("oracle (true shape)"): the project's preprocessing and unwarping fed with
  the *true* gradient and depth instead of the network's.

Tests that need the network (pipeline source, real ds1) are skipped while the weights are
missing.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from finger3d.evaluation import protocols as P
from finger3d.evaluation import verification as V

N_FINGERS = 8
N_CL2C = 4
SMALL = dict(image_shape=(560, 420), ppi_range=(420.0, 630.0), contact_shape=(400, 340))


def _fake_unsw(n: int) -> list[P.Sample]:
    out = []
    for f in range(n):
        for view in P.POSES:
            for c in (0, 1):
                out.append(P.Sample(f"contactless/{f}/{view}/{c}", "x.png", str(f), c, view, "contactless"))
        out.append(P.Sample(f"contact/{f}/contact/0", "x.png", str(f), 0, "contact", "contact"))
    return out


def _fake_cl2c(n: int) -> list[P.Sample]:
    out = []
    for f in range(n):
        for c in range(6):
            out.append(P.Sample(f"contactless/{f}/front/{c}", "x.png", str(f), c, "front", "contactless"))
            out.append(P.Sample(f"contact/{f}/contact/{c}", "x.png", str(f), c, "contact", "contact"))
    return out


# ----------------------------------------------------------------------------- protocols
def test_unsw_pair_counts_follow_the_paper():
    f = 7
    s = _fake_unsw(f)
    cc = P.unsw_cl_c_pairs(s)
    assert P.count(cc) == (3 * f, 3 * f * (f - 1))
    for pose in P.POSES:
        assert P.count([p for p in cc if p.group == pose]) == (f, f * (f - 1))
    assert all(p.probe.endswith("/0") for p in cc)          # first capture only
    cl = P.unsw_cl_cl_pairs(s)
    assert len(cl) == 9 * f * f and P.count(cl)[0] == 9 * f
    assert len({p.group for p in cl}) == 9
    assert all(p.probe.endswith("/1") and p.reference.endswith("/0") for p in cl)


def test_cl2c_pair_counts_follow_the_paper():
    f = 5
    cc, cl = P.cl2c_pairs(_fake_cl2c(f))
    assert P.count(cc) == (f * 36, f * 6 * (f - 1) * 6)
    assert P.count(cl) == (f * 15, 6 * f * (6 * f - 1) // 2 - 15 * f)


def test_ds1_pairs_use_the_other_capture():
    s = P.ds1_samples(V.DS1_ROOT)
    pairs = P.ds1_pairs(s)
    assert P.count(pairs) == (27, 27 * 8)
    assert all(p.reference.endswith("/2") and p.probe.endswith("/1") for p in pairs)


def _ridge_contrast(p) -> float:
    """Std of the print minus its Gaussian blur (sigma 4 px, about half a ridge period)."""
    import cv2
    return float(np.std((p.image - cv2.GaussianBlur(p.image, (0, 0), 4.0))[p.mask]))


def test_ds1_device_prints_are_masked_and_enhanced():
    """The SIRE prints are dim and flat: as they are, mindtct finds 14-47 minutiae on the prints
    of fingers 1_2, 1_3, 1_4 and 2_7 (their genuine scores were ~0 whatever the probe); after
    the print's own CLAHE every one gives the 150 that bozorth3 keeps. Both captures of 1_1 and
    1_3 have a grey block on their border (median border grey 0.15-0.18) and must still be
    recognised as device prints (masked)."""
    from finger3d.evaluation import matching

    s = {x.key: x for x in P.ds1_samples(V.DS1_ROOT)}
    for key in ("sire/1_2/2", "sire/1_3/2", "sire/1_1/2"):
        p = V.contact_print(s[key], V.DS1_SIRE_SCALE)
        assert p.mask is not None and 0.6 < p.mask.mean() < 0.95, key
        assert len(matching.extract(p.image, mask=p.mask)) >= 120, key
        flat = V.contact_print(s[key], V.DS1_SIRE_SCALE, device_clahe_clip=None)
        assert _ridge_contrast(p) > 1.5 * _ridge_contrast(flat), key
    n_flat = len(matching.extract(flat.image, mask=flat.mask))
    assert n_flat < 120


def test_contact_print_of_a_white_background_print_is_untouched(tmp_path):
    from finger3d.io import read_image

    img = np.full((200, 160), 1.0, np.float32)
    img[40:160, 30:130] = 0.5 + 0.3 * np.cos(np.arange(100) * 2 * np.pi / 9)[None, :]
    path = tmp_path / "c.png"
    import cv2
    cv2.imwrite(str(path), (img * 255 + 0.5).astype(np.uint8))
    p = V.contact_print(P.Sample("k", str(path), "f", 1, "contact", "contact"))
    assert p.mask is None and np.array_equal(p.image, read_image(path))


def test_pairs_csv_roundtrip_and_subsampling_is_seeded(tmp_path):
    pairs = P.unsw_cl_cl_pairs(_fake_unsw(5))
    P.write_pairs(tmp_path / "p.csv", pairs)
    assert P.read_pairs(tmp_path / "p.csv") == pairs
    a = P.subsample_impostors(pairs, 10, seed=3)
    b = P.subsample_impostors(pairs, 10, seed=3)
    assert a == b and P.count(a)[0] == P.count(pairs)[0]
    assert all(sum(1 for p in a if p.group == g and not p.genuine) == 10 for g in {p.group for p in a})


def test_eer_table_and_scores_csv(tmp_path):
    pairs = P.unsw_cl_c_pairs(_fake_unsw(4))
    rng = np.random.default_rng(0)
    good = np.array([60.0 if p.genuine else rng.uniform(0, 20) for p in pairs])
    bad = np.array([rng.uniform(0, 40) if p.genuine else rng.uniform(0, 30) for p in pairs])
    t = V.eer_table("t", {"raw": V.ScoredPairs(pairs, bad), "unwarp": V.ScoredPairs(pairs, good)},
                    {"front": ["front"], "all": None})
    assert t.value("all", "unwarp") == 0.0 and t.value("all", "raw") > 0.0
    assert t.counts["all"] == (12, 36) and t.counts["front"] == (4, 12)
    V.save_scores(tmp_path / "s.csv", t)
    rows = list(csv.DictReader(open(tmp_path / "s.csv")))
    assert len(rows) == len(pairs) and set(rows[0]) == {"probe", "reference", "genuine", "group", "raw", "unwarp"}
    from finger3d.evaluation.report import markdown_table, PAPER_CL_C
    md = markdown_table(t, PAPER_CL_C)
    assert "(15.79)" in md and "12 / 36" in md


# ----------------------------------------------------------------------------- synthetic sets
@pytest.fixture(scope="session")
def runner():
    """Two Dask worker processes (the report's parallel path) for the heavy fixtures."""
    with V.Runner(workers=2) as r:
        yield r


def _small_config():
    from finger3d.synth import SynthConfig
    return SynthConfig(**SMALL)


@pytest.fixture(scope="session")
def unsw_root(request) -> Path:
    return Path(request.config.cache.mkdir(f"finger3d-eval-unsw-small-{N_FINGERS}"))


@pytest.fixture(scope="session")
def unsw_small(unsw_root, runner) -> list[P.Sample]:
    return P.make_synthetic_set(unsw_root, P.UNSW_LAYOUT, N_FINGERS, runner, synth_config=_small_config())


@pytest.fixture(scope="session")
def cl2c_small(request, runner) -> list[P.Sample]:
    root = Path(request.config.cache.mkdir(f"finger3d-eval-cl2c-small-{N_CL2C}"))
    return P.make_synthetic_set(root, P.CL2C_LAYOUT, N_CL2C, runner, synth_config=_small_config())


@pytest.fixture(scope="session")
def truth_uv_templates(unsw_small, runner) -> V.Templates:
    return V.build_templates(unsw_small, V.TruthUvSource(), ("raw", "exact"), runner)


@pytest.mark.slow
def test_synthetic_set_layout_and_determinism(unsw_small, tmp_path):
    assert sum(s.kind == "contactless" for s in unsw_small) == 6 * N_FINGERS
    assert sum(s.kind == "contact" for s in unsw_small) == N_FINGERS
    again = P.make_synthetic_set(tmp_path, P.UNSW_LAYOUT, 1, synth_config=_small_config())
    first = [s for s in unsw_small if s.finger == "0"]
    assert [Path(s.image).read_bytes() for s in again] == [Path(s.image).read_bytes() for s in first]


@pytest.mark.slow
def test_one_set_folder_serves_every_size_and_records_its_seeds(unsw_small, unsw_root):
    """A smaller set is a prefix of a larger one (same folder, nothing regenerated); the folder
    records layout, dataset seed and per-finger seeds, and refuses another layout."""
    import json

    from finger3d.errors import ConfigError
    from finger3d.synth.dataset import finger_seed

    three = P.make_synthetic_set(unsw_root, P.UNSW_LAYOUT, 3, synth_config=_small_config())
    assert {s.finger for s in three} == {"0", "1", "2"} and len(three) == 3 * 7
    assert [s.key for s in three] == [s.key for s in P.first_fingers(unsw_small, 3)]
    assert len({s.finger for s in P.load_manifest(unsw_root)}) >= N_FINGERS   # the manifest keeps all
    rec = json.loads((unsw_root / P.SET_RECORD).read_text())
    assert rec["layout"]["seed"] == P.UNSW_SEED
    assert all(rec["fingers"][str(i)]["seed"] == finger_seed(P.UNSW_SEED, i) for i in range(N_FINGERS))
    with pytest.raises(ConfigError):
        P.make_synthetic_set(unsw_root, P.CL2C_LAYOUT, 1, synth_config=_small_config())


@pytest.mark.slow
def test_exact_unwarp_beats_raw(unsw_small, truth_uv_templates):
    """Claim: removing the perspective distortion lowers the EER (truth-uv stand-in)."""
    assert not truth_uv_templates.errors
    res = V.unsw_experiment(unsw_small, truth_uv_templates, ("raw", "exact"))
    for t in (res.cl_c, res.cl_cl):
        assert t.value("all", "exact") < t.value("all", "raw"), t.as_dict()
    inc = V.genuine_increase(res.pairs_cl_c, truth_uv_templates, "exact", max_pairs=60)
    assert np.median(inc.score_delta) > 0
    # mated pairs (the project's rigid-alignment count) are reported, not asserted: with a
    # 15 px tolerance the rigid alignment absorbs much of the raw distortion (median change 0)


@pytest.mark.slow
def test_oracle_unwarp_beats_raw(unsw_small, runner):
    """Claim of the paper's tables with the true shape through our unwarping (the oracle
    source): unwarp below raw, all poses, CL-C and CL-CL. (The side-pose claims are tested on
    the pipeline source below; the report runs the oracle with all four methods.)"""
    tp = V.build_templates(unsw_small, V.OracleSource(), ("raw", "ellipsoidal"), runner)
    assert len(tp.errors) <= 2, tp.errors
    res = V.unsw_experiment(unsw_small, tp, ("raw", "ellipsoidal"), runner=runner)
    for t in (res.cl_c, res.cl_cl):
        assert t.value("all", "unwarp") < t.value("all", "raw"), t.as_dict()


def test_runner_parallel_matches_serial(runner):
    """Dask workers give the same scores as the serial path, and report their CPU time."""
    s = _fake_unsw(2)
    pairs = P.unsw_cl_c_pairs(s)
    from finger3d.evaluation import matching
    fvc = Path(V.FVC_ROOT)
    imgs = sorted(fvc.glob("10[12]_[12].png"))
    tmpl = {p.key: matching.extract(str(imgs[k % len(imgs)]), ppi=569) for k, p in enumerate(s)}
    serial = V.score_pairs(tmpl, pairs)
    own0, wk0 = runner.cpu_seconds()
    par = V.score_pairs(tmpl, pairs, runner, chunk=5)
    own1, wk1 = runner.cpu_seconds()
    assert np.array_equal(serial.scores, par.scores)
    assert runner.parallel == 2 and wk1 > wk0 >= 0 and own1 >= own0


# ----------------------------------------------------------------------------- pipeline source
PIPE_METHODS = ("raw", "ellipsoidal", "rotate", "rotate+unwarp", "cylindrical")


@pytest.fixture(scope="session")
def pipeline_templates(unsw_small, runner) -> V.Templates:
    """Templates of the pipeline source; the rotate methods use the rig's known +-45 deg (the
    paper's protocol and the report's default), the photos the camera's true ppi (as a rig
    knows it, the report's default): the contact prints are true 500 ppi, and the generator's
    fingers have a 0.5 mm mean period, 10% above the real contact prints' the period rule
    assumes."""
    _pipeline_or_skip()
    return V.build_templates(unsw_small, V.PipelineSource(pose_roll=V.POSE_ROLL_DEG, true_ppi=True),
                             PIPE_METHODS, runner)


@pytest.fixture(scope="session")
def pipeline_unsw(unsw_small, pipeline_templates, runner) -> V.UnswResult:
    return V.unsw_experiment(unsw_small, pipeline_templates, runner=runner)


@pytest.mark.slow
def test_pipeline_unsw_unwarp_beats_raw(pipeline_unsw, pipeline_templates):
    """Claim (paper Tables of CL-C / CL-CL EER) with the real pipeline (photo -> preprocess ->
    network -> integration -> unwarp): unwarp EER below raw, all poses pooled."""
    assert len(pipeline_templates.errors) <= 2, pipeline_templates.errors
    res = pipeline_unsw
    assert res.cl_c.counts["all"] == (3 * N_FINGERS, 3 * N_FINGERS * (N_FINGERS - 1))
    assert res.cl_cl.counts["all"] == (9 * N_FINGERS, 9 * N_FINGERS * (N_FINGERS - 1))
    for t in (res.cl_c, res.cl_cl):
        assert t.value("all", "unwarp") < t.value("all", "raw"), t.as_dict()
    # CL-CL has 3x the genuine pairs of CL-C: there the gap is wide (8 fingers: 28.3% -> 11.7%)
    assert res.cl_cl.value("all", "unwarp") <= 0.75 * res.cl_cl.value("all", "raw"), res.cl_cl.as_dict()


@pytest.mark.slow
def test_pipeline_rotate_methods_beat_raw_on_side_poses(pipeline_unsw):
    """On the side poses (CL-C right and left pooled) both rotate methods are well below raw
    (8 small fingers, 17 Dec: raw 25.0%, rotate 6.25%, rotate+unwarp 6.25%; with the roll
    estimated from each shape instead of the rig's +-45 deg rotate was 18.8%)."""
    side = V.eer_table("side", pipeline_unsw.cl_c.scored, {"side": ["right", "left"]})
    for c in ("rotate", "rotate+unwarp"):
        assert side.value("side", c) < 0.6 * side.value("side", "raw"), side.as_dict()


def _side_genuine(table, groups) -> dict[str, np.ndarray]:
    """Genuine scores of ``groups`` pooled, per column of ``table``."""
    return {c: np.concatenate([table.scored[c].select(g)[0] for g in groups]) for c in table.columns}


@pytest.mark.slow
def test_pipeline_rotate_unwarp_highest_genuine_scores_on_side_poses(pipeline_unsw):
    """Paper claim behind the CL-C / CL-CL tables, in the form that 8 small fingers can resolve:
    on the side poses rotate+unwarp (the rig's +-45 deg) gives higher genuine scores than raw,
    unwarp and rotate, CL-C and CL-CL pose pairs with a side pose. At this size an EER moves in
    steps of one genuine pair (6.25% on CL-C): rotate+unwarp 6.25% vs unwarp 5.47% (one pair).
    Measured 17 Dec, mean genuine score on the side poses, CL-C: raw 16.8, unwarp 48.6, rotate
    40.6, rotate+unwarp 53.5; CL-CL: 42.8 / 62.7 / 55.5 / 67.7 (default report, 12 fingers:
    CL-C rotate+unwarp 54.0 vs unwarp 46.8, CL-CL 75.4 vs 69.7)."""
    t = pipeline_unsw.cl_cl
    for table, groups in ((pipeline_unsw.cl_c, ["right", "left"]),
                          (t, [g for g in t.row_groups if g not in ("all", "front-front")])):
        gen = _side_genuine(table, groups)
        means = {c: float(np.mean(v)) for c, v in gen.items()}
        print(f"\n{table.title}, side poses, mean genuine score:", means)
        for c in ("raw", "unwarp", "rotate"):
            assert means["rotate+unwarp"] > means[c], means


@pytest.mark.slow
def test_pipeline_rotate_unwarp_lowest_on_side_poses_cl_cl(pipeline_unsw):
    """Paper claim (Table of CL-CL EER) on pose pairs with a side pose, pooled (64 genuine
    pairs): rotate+unwarp below raw and rotate, and no more than one genuine pair (1/64) above
    unwarp, the resolution of 8 fingers. Measured 17 Dec (period rule): raw 28.7%, unwarp 14.6%,
    rotate 19.2%, rotate+unwarp 12.5%; 19 Dec at the camera's true ppi: 31.3 / 9.4 / 18.8 /
    10.9% (the default report's 24 fingers: rotate+unwarp lowest, 7.97 vs unwarp 8.33%)."""
    t = pipeline_unsw.cl_cl
    side = [g for g in t.row_groups if g not in ("all", "front-front")]
    pooled = V.eer_table("side", t.scored, {"side": side})
    print("\nCL-CL pairs with a side pose, EER %:", pooled.as_dict())
    best = pooled.value("side", "rotate+unwarp")
    for c in ("raw", "rotate"):
        assert best < pooled.value("side", c), pooled.as_dict()
    n_genuine = pooled.counts["side"][0]
    assert best <= pooled.value("side", "unwarp") + 1.0 / n_genuine + 1e-9, pooled.as_dict()


@pytest.mark.slow
def test_pipeline_unwarp_comparison_and_increase(unsw_small, pipeline_templates, pipeline_unsw, runner):
    """Paper Table of unwarping algorithms (non-parametric left out here: ~1.4 CPU s per image)
    and the increase histograms: columns, counts, times, reuse of the UNSW scores."""
    res = V.unwarp_comparison(unsw_small, pipeline_templates, ("raw", "cylindrical", "ellipsoidal"), runner,
                              reuse=pipeline_unsw)
    t = res.table
    assert t.columns == ["raw", "cylindrical (horizontal)", "unwarp"]
    assert t.counts["CL-C"] == pipeline_unsw.cl_c.counts["all"]
    assert t.counts["CL-CL"] == pipeline_unsw.cl_cl.counts["all"]
    assert t.value("CL-C", "unwarp") == pipeline_unsw.cl_c.value("all", "unwarp")
    assert all(0 <= res.seconds_per_image[c] < 5 and 0 <= res.cpu_per_image[c] < 5 for c in t.columns)
    # paper Fig. of score increases: unwarping raises most genuine CL-C scores
    inc = V.genuine_increase(pipeline_unsw.pairs_cl_c, pipeline_templates, "ellipsoidal", max_pairs=60)
    assert inc.score_delta.size == 3 * N_FINGERS
    assert np.median(inc.score_delta) > 0 and inc.fraction_increased > 0.6, inc


@pytest.mark.slow
def test_pipeline_cl2c(cl2c_small, runner):
    """Paper Table of PolyU CL2C EER with the pipeline: counts, and unwarp below raw."""
    _pipeline_or_skip()
    tp = V.build_templates(cl2c_small, V.PipelineSource(true_ppi=True), ("raw", "ellipsoidal"), runner)
    assert len(tp.errors) <= 1, tp.errors
    res = V.cl2c_experiment(cl2c_small, tp, runner=runner)
    f = N_CL2C
    assert res.table.counts["CL-C"] == (36 * f, 36 * f * (f - 1))
    assert res.table.counts["CL-CL"] == (15 * f, 6 * f * (6 * f - 1) // 2 - 15 * f)
    for row in ("CL-C", "CL-CL"):
        assert res.table.value(row, "unwarp") < res.table.value(row, "raw"), res.table.as_dict()


# ----------------------------------------------------------------------------- pipeline
def _pipeline_or_skip():
    from finger3d.evaluation.report import pipeline_available
    ok, why = pipeline_available()
    if not ok:
        pytest.skip(f"pipeline unavailable: {why}")


@pytest.fixture(scope="module")
def ds1_result():
    _pipeline_or_skip()
    return V.ds1_experiment(methods=("raw", "ellipsoidal"))


@pytest.mark.slow
def test_ds1_unwarp_raises_genuine_scores(ds1_result):
    """Issue 7 on real photos, front view: the ellipsoidal unwarp raises the median genuine
    score over raw. It did not (23 vs 28, all views 7 vs 3) while the device prints went to
    mindtct unenhanced (14-47 minutiae on several, genuine ~0 whatever the probe); after the
    fix: raw 61-62 -> unwarp 72-76 with the 14 Dec weights, 62 -> 69 with the 17 Dec ones; with
    the ds1 rig and the device prints at their own 500 ppi (19 Dec): 89 -> 105."""
    med = ds1_result.median_genuine
    assert med["view 0"]["unwarp"] > med["view 0"]["raw"]
    assert med["view 0"]["raw"] >= 40          # was 23 with the flat device prints


@pytest.mark.slow
def test_ds1_unwarp_lowers_the_eer_all_views(ds1_result):
    """Over all three views (shipped half-size photos, the ds1 rig, the device prints as they
    are) the ellipsoidal unwarp separates genuine from impostor pairs better than raw: EER 12.8%
    -> 3.7% measured (tools/ds1_eval.py). The all-view *median* genuine score does not rise
    (43 raw vs 40): the side views, 2/3 of the pairs, stay near the impostor level with either."""
    eer = {c: ds1_result.table.value("all", c) for c in ("raw", "unwarp")}
    print("\nds1 all-view EER:", eer, "median genuine:", ds1_result.median_genuine["all"])
    assert eer["unwarp"] < eer["raw"]


# ----------------------------------------------------------------------------- report
@pytest.mark.slow
def test_report_writes_pairs_seeds_and_numbers_traceable_to_eval_match(unsw_small, unsw_root, tmp_path):
    """The report saves the exact pair lists and the sets' seeds, and its scores are the ones
    ``finger3d eval-match`` gives for the same set (the command it names)."""
    import json

    from finger3d.cli import main
    from finger3d.evaluation.report import ReportConfig, run_report
    from finger3d.synth.dataset import finger_seed

    n = 2
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "unsw").symlink_to(unsw_root)   # the report's set folder: DATA/unsw
    cfg = ReportConfig(out=tmp_path / "rep", n_unsw=n, workers=0, data_dir=tmp_path / "data",
                       sources=("truth-uv",), skip=("fvc", "cl2c", "ds1", "fusion", "recon", "gallery", "unwarp"),
                       increase_pairs=0, synth_config=_small_config())
    path = run_report(cfg, log=lambda m: None)
    text = path.read_text()
    rep = tmp_path / "rep"
    assert "exact unwarp from the truth" in text and "| all |" in text and "Partial" not in text
    samples = P.first_fingers(unsw_small, n)
    assert P.read_pairs(rep / "pairs" / "unsw_cl_c.csv") == P.unsw_cl_c_pairs(samples)
    assert P.read_pairs(rep / "pairs" / "unsw_cl_cl.csv") == P.unsw_cl_cl_pairs(samples)
    sets = json.loads((rep / "sets.json").read_text())
    assert sets["unsw"]["dataset_seed"] == P.UNSW_SEED
    assert sets["unsw"]["finger_seeds"] == [finger_seed(P.UNSW_SEED, i) for i in range(n)]
    numbers = json.loads((rep / "numbers.json").read_text())
    assert numbers["stages"] and numbers["quiet_estimate_s"] > 0
    eer = numbers["numbers"]["unsw_truth-uv"]["cl_cl"]["eer"]["all"]
    assert f"{100 * eer['exact']:.2f}" in text
    # the command the report names recomputes the same scores
    assert f"eval-match unsw --data {tmp_path / 'data' / 'unsw'} --fingers {n} --source truth-uv" in text
    assert main(["eval-match", "unsw", "--data", str(unsw_root), "--fingers", str(n), "--source", "truth-uv",
                 "--out", str(tmp_path / "em")]) == 0
    a = list(csv.DictReader(open(rep / "unsw_truth-uv_cl_cl_scores.csv")))
    b = list(csv.DictReader(open(tmp_path / "em" / "unsw_cl_cl_scores.csv")))
    assert a == b and len(a) == 9 * n * n
    assert P.read_pairs(tmp_path / "em" / "unsw_cl_cl_pairs.csv") == P.unsw_cl_cl_pairs(samples)


def test_report_claim_and_goal_checks():
    """Checks of the report on hand-made scores: a claim that holds, a goal that is missed."""
    from finger3d.evaluation.report import checks_markdown, claim_checks, goal_checks

    pcc, pcl = P.unsw_cl_c_pairs(_fake_unsw(4)), P.unsw_cl_cl_pairs(_fake_unsw(4))
    rng = np.random.default_rng(1)

    def scores(pairs, sep):  # genuine ~ N(sep, 10), impostor ~ N(10, 10)
        return np.array([rng.normal(sep if p.genuine else 10, 10) for p in pairs])

    cols = {"raw": 15, "unwarp": 40, "rotate": 20, "rotate+unwarp": 60}
    cc = V.eer_table("cc", {c: V.ScoredPairs(pcc, scores(pcc, v)) for c, v in cols.items()},
                     {**{p: [p] for p in P.POSES}, "all": None})
    cl = V.eer_table("cl", {c: V.ScoredPairs(pcl, scores(pcl, v)) for c, v in cols.items()},
                     {**{f"{a}-{b}": [f"{a}-{b}"] for a in P.POSES for b in P.POSES}, "all": None})
    claims = claim_checks(cc, cl, "fake")
    assert [c.met for c in claims[:2]] == [True, True]
    goals = goal_checks(cc, cl, "fake")
    assert len(goals) == 4 and all(isinstance(g.met, bool) for g in goals)
    md = "\n".join(checks_markdown(claims + goals))
    assert "rotate+unwarp lowest EER" in md and "EER reduction by unwarp >= 25%" in md


def test_a_set_recorded_before_a_later_generator_field_is_still_recognised():
    """Sets recorded before SynthConfig.period_variation (then imaging_profile) existed were
    made with their defaults."""
    from finger3d.synth.dataset import SynthConfig

    want = P.set_record(P.UNSW_LAYOUT)
    before_profile = dict(want, synth_config=want["synth_config"].replace(", imaging_profile='default'", ""))
    assert before_profile != want and P._same_set(before_profile, want)
    legacy = dict(want, synth_config=before_profile["synth_config"].replace(", period_variation=1.0", ""))
    assert legacy != before_profile and P._same_set(legacy, want)
    ds1_like = SynthConfig(imaging_profile="ds1")
    assert not P._same_set(before_profile, P.set_record(P.UNSW_LAYOUT, ds1_like), ds1_like)
    other_layout = dict(legacy, layout=P.set_record(P.CL2C_LAYOUT)["layout"])
    assert not P._same_set(other_layout, want)
    flat = SynthConfig(period_variation=0.0)
    assert not P._same_set(legacy, P.set_record(P.UNSW_LAYOUT, flat), flat)
    assert P._same_set(P.set_record(P.UNSW_LAYOUT, flat), P.set_record(P.UNSW_LAYOUT, flat), flat)
