"""The report's three-view fusion section (issue 21, item 4): ds1 and a synthetic set."""
from __future__ import annotations

import json

import pytest

from finger3d.errors import ConfigError
from finger3d.evaluation import protocols as P
from finger3d.evaluation.fusion import synthetic_fusion


def test_synthetic_fusion_refuses_a_set_without_three_views():
    one_view = [P.Sample("contactless/0/front/0", "a.png", "0", 0, "front", "contactless", "a.npz"),
                P.Sample("contact/0/contact/0", "c.png", "0", 0, "contact", "contact", "c.npz")]
    with pytest.raises(ConfigError, match="front, right, left"):
        synthetic_fusion(one_view)


def test_synthetic_fusion_leaves_out_a_finger_it_cannot_fuse(tmp_path):
    """A finger whose front view shows no finger is named among the skipped, with the reason,
    and the figures are over the others (here the bundled samples, one front blanked)."""
    import shutil
    from pathlib import Path

    import cv2
    import numpy as np

    root = Path(__file__).resolve().parents[1] / "assets" / "samples"
    shutil.copytree(root, tmp_path / "s")
    front = tmp_path / "s" / "finger00001_c0_front.png"
    cv2.imwrite(str(front), np.full(cv2.imread(str(front), cv2.IMREAD_GRAYSCALE).shape, 128, np.uint8))
    result = synthetic_fusion(P.load_manifest(tmp_path / "s"), oracle=False)
    assert set(result.skipped) == {"1"} and "front" in result.skipped["1"]
    assert result.fingers == 2 and len(result.per_finger_mm) == 2
    assert result.position_error_mm < 1.0
    assert "finger 1 left out" in result.markdown() and result.to_dict()["skipped"] == result.skipped


@pytest.mark.slow
def test_report_fusion_section_scores_ds1_and_a_synthetic_set(tmp_path):
    """Only the fusion section: the shipped half-size ds1 fingers and one synthetic finger.
    The fused print separates genuine from impostor on ds1 and the device's own print scores
    above it (device 188, fused 97 measured); the synthetic figures are those of the section."""
    from finger3d.evaluation.report import ReportConfig, run_report
    from finger3d.synth import SynthConfig

    skip = ("fvc", "unsw", "unwarp", "cl2c", "ds1", "recon", "gallery")
    small = SynthConfig(image_shape=(560, 420), ppi_range=(420.0, 630.0), contact_shape=(400, 340))
    cfg = ReportConfig(out=tmp_path / "rep", workers=0, n_fusion=1, skip=skip,
                       ds1_full=tmp_path / "absent", synth_config=small)
    text = run_report(cfg, log=lambda m: None).read_text()
    numbers = json.loads((tmp_path / "rep" / "numbers.json").read_text())["numbers"]["fusion"]
    assert set(numbers) == {"ds1 half size", "synthetic"}
    ds1 = numbers["ds1 half size"]
    assert len(ds1["fingers"]) == 9 and set(ds1["views"]) == {"front", "side1", "side2"}
    fused = ds1["fused"]
    assert fused["eer_percent"] <= 12.0 and fused["median_genuine"] > 2 * fused["impostor_max"]
    assert ds1["device"]["median_genuine"] > fused["median_genuine"]
    syn = numbers["synthetic"]
    assert syn["fingers"] == 1 and 0.0 < syn["position_error_rms_mm"] < 1.0
    assert set(syn["cl_c"]) == {"fused", "oracle", "exact"}
    assert "Three-view fusion" in text and "fused position error" in text
    assert "ds1 half size: fused median genuine >= 150" in text
