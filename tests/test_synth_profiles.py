"""The generator's imaging profiles: "ds1" maps the same draws to ds1-like contrast, noise and rims."""
import dataclasses

import pytest

from finger3d.synth.render import random_imaging


def test_ds1_profile_changes_only_contrast_and_noise_within_its_ranges():
    for seed in range(40):
        a, b = random_imaging(seed), random_imaging(seed, "ds1")
        da, db = dataclasses.asdict(a), dataclasses.asdict(b)
        changed = {k for k in da if da[k] != db[k]}
        assert changed <= {"ridge_contrast", "read_noise", "shot_noise", "wrap"}
        assert a.wrap == 0.0 and 0.5 <= b.wrap <= 1.0
        assert 0.07 <= b.ridge_contrast <= 0.17 and b.ridge_contrast < a.ridge_contrast
        assert 0.001 <= b.read_noise <= 0.004 and b.read_noise < a.read_noise
        assert 0.0001 <= b.shot_noise <= 0.0006


def test_unknown_profile_is_refused():
    with pytest.raises(ValueError, match="imaging profile"):
        random_imaging(0, "studio")


def test_cli_records_the_profile_and_refuses_to_mix_profiles(tmp_path):
    from finger3d.cli import main

    out = tmp_path / "set"
    args = ["synth", "--fingers", "1", "--captures", "1", "--views", "front", "--contact", "0",
            "--seed", "3", "--out", str(out), "--no-progress"]
    assert main(args + ["--imaging", "ds1"]) == 0
    assert '"imaging": "ds1"' in (out / "synth.json").read_text()
    assert main(args + ["--imaging", "default"]) != 0


def test_ds1_profile_lights_the_skin_up_to_the_silhouette():
    """Plain Lambertian light leaves a dim rim that the segmentation stops inside of (~0.3 mm
    on the generator's default photos, ~0.08 mm on the rig's, docs/synth.md); the ds1 profile's
    light wrap brings the same finger's rim to the rig's."""
    from finger3d.evaluation.domain import photo_statistics
    from finger3d.synth import SynthConfig, generate_finger

    offsets = {}
    for profile in ("default", "ds1"):
        cap = generate_finger(5, views=("front",), captures=1, contact=0,
                              config=SynthConfig(imaging_profile=profile)).captures[0]["front"]
        offsets[profile] = photo_statistics(cap.image, cap.truth.meta["ppi_at_pad"]).rim_offset_mm
    assert offsets["ds1"] < 0.2 and offsets["default"] > offsets["ds1"] + 0.1, offsets
