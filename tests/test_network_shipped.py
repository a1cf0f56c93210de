"""The shipped weights: they load, and reconstruct the bundled synthetic samples accurately."""
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from finger3d.network.weights import DEFAULT_WEIGHTS, load_weights

SAMPLES = Path(__file__).resolve().parent.parent / "assets" / "samples"
needs_weights = pytest.mark.skipif(not DEFAULT_WEIGHTS.exists(), reason="no shipped weights")
needs_samples = pytest.mark.skipif(not (SAMPLES / "manifest.csv").exists(), reason="no samples")


@needs_weights
def test_shipped_weights_load_with_a_model_card():
    model, meta = load_weights()
    assert model.spec.variant == "ours"
    assert meta["epochs_done"] >= 1 and "train_config" in meta
    assert (DEFAULT_WEIGHTS.parent / "MODEL_CARD.md").exists()


@needs_weights
def test_shipped_weights_carry_the_refiner_with_its_training_record():
    from finger3d.network.weights import load_refiner

    refiner, meta = load_refiner()
    assert refiner is not None
    assert meta["train_config"]["steps"] == 2400 and meta["copies"] == 4
    assert meta["final"]["val_loss"] < meta["final"]["network_val_loss"]


@needs_weights
@needs_samples
@pytest.mark.slow
def test_shipped_model_beats_the_ellipse_prior_on_the_bundled_samples():
    from finger3d.evaluation.reconstruction import Method, evaluate_folder, summarise

    res = evaluate_folder(SAMPLES, [Method("ours", "network"), Method("ellipse-prior", "ellipse")],
                          progress=False)
    s = summarise(res)
    ours, ell = s[("ours", "all")], s[("ellipse-prior", "all")]
    # margins: about 1.5x the numbers measured on these samples when the weights were made
    # (see assets/weights/MODEL_CARD.md)
    assert ours["dep"] < ell["dep"]
    assert ours["ori"] < 6.0
    assert ours["ped"] < 0.8
    assert np.isfinite(ours["grad"])
