"""No false refusals: finger photos at three sizes run (weak ridges warn), non-fingers are refused.

The finger sets are those of ``tests/refusal_cases.py``: the bundled ds1 raw views at quarter,
half and full size (and the real full-size photos of ../shared/data when present), every
FVC2002 print, the ds1 device prints, the synthetic captures, and FVC2002 prints wrapped on a
rendered finger (10 prints, one per FVC finger, to keep the rendering within ~30 s; all 20 with
``tools/refusal_check.py``). Measured counts: ``tools/refusal_check.py``.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

import finger3d
from finger3d.errors import NoFingerError
from finger3d.quality import FingerQuality, WeakRidgesWarning, assess_ridges
from pipeline_helpers import needs_stages
from refusal_cases import REAL, WRAP_PRINTS, finger_sets, non_finger_images

# the segmentation (bright finger on a dark background) takes the blank paper of these two
# contact prints for the finger: a segmentation limit on contact prints, not a ridge check
KNOWN = {"fvc2002/104_8.png", "fvc2002/109_8.png"}
SETS = finger_sets()
WRAPPED = WRAP_PRINTS[::2]


def _cases():
    for set_name, items in SETS.items():
        if set_name.startswith("wrapped-fvc"):
            items = [it for it in items if it[0] in WRAPPED]
        for name, load in items:
            key = f"{set_name.split('/')[0]}/{name}" if "/" not in set_name else f"{set_name}/{name}"
            marks = [pytest.mark.xfail(reason="segmentation picks the blank paper", strict=True)] \
                if key in KNOWN else []
            yield pytest.param(load, id=f"{set_name}/{name}", marks=marks)


@needs_stages
@pytest.mark.slow
@pytest.mark.parametrize("load", list(_cases()))
def test_finger_photo_is_not_refused(load):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", WeakRidgesWarning)
        rec = finger3d.reconstruct(load())
    q = rec.quality
    assert isinstance(q, FingerQuality) and q.finger and 0.0 <= q.score <= 1.0
    assert (q.warning is not None) == q.weak
    assert np.isfinite(rec.depth[rec.mask]).any()


@needs_stages
@pytest.mark.parametrize("shape", [(512, 640), (256, 320), (1024, 1280)], ids=lambda s: f"{s[1]}x{s[0]}")
def test_non_finger_images_are_refused(shape):
    for name, img in non_finger_images(shape):
        with pytest.raises(NoFingerError) as exc:
            finger3d.reconstruct(img)
        msg = str(exc.value)
        assert msg and "\n" not in msg, (name, msg)


@needs_stages
def test_weak_ridges_warn_and_report():
    """A ds1 side view with faint ridges (2_9_1_1, quality 0.31) runs, warns and carries the
    figure. (Quarter-size views warned too until small photos were measured enlarged: their
    period is now found, e.g. 1_1_1_0 no longer warns.)"""
    photo = REAL / "ds1" / "raw" / "2_9_1_1.png"
    with pytest.warns(WeakRidgesWarning, match="weak ridges"):
        rec = finger3d.reconstruct(photo)
    assert rec.quality.weak and rec.quality.score < 0.4
    assert "\n" not in rec.quality.warning


def test_fixed_scale_does_not_refuse_weak_ridges():
    load = dict(SETS["ds1/quarter"])["1_1_1_0.png"]
    from finger3d.io import load_image
    from finger3d.preprocess import preprocess

    img, _ = load_image(load())
    cfg = finger3d.PreprocessConfig(fixed_scale=0.64 * 4 * 9.04 / 10)
    prep = preprocess(img, cfg)
    assert prep.quality.finger


def test_quality_figures_separate_ridges_from_flat_and_noise():
    yy, xx = np.mgrid[0:300, 0:240].astype(np.float32)
    mask = ((xx - 120) / 110) ** 2 + ((yy - 150) / 140) ** 2 <= 1
    rings = 0.5 + 0.3 * np.cos(2 * np.pi * np.hypot(xx - 120, yy - 200) / 9.0)
    q = assess_ridges(np.where(mask, rings, 0).astype(np.float32), mask, 9.0)
    assert q.finger and not q.weak and q.score > 0.9
    flat = assess_ridges(np.where(mask, 0.6, 0).astype(np.float32), mask, 9.0)
    assert not flat.finger and "texture" in flat.reason
    noise = np.random.default_rng(0).random(mask.shape).astype(np.float32)
    assert not assess_ridges(noise * mask, mask, 9.0).finger
    assert set(q.to_dict()) >= {"score", "weak", "warning", "coherence", "ridge_share"}
