"""Timing of the network on a 640 x 480 preprocessed image (run with -m benchmark)."""
import time

import numpy as np
import pytest

torch = pytest.importorskip("torch")


@pytest.mark.benchmark
def test_network_640x480_under_0_3_s():
    from finger3d.network.infer import GradientEstimator
    from finger3d.network.model import GradNet, ModelSpec

    est = GradientEstimator(model=GradNet(ModelSpec()), threads=1)
    yy, xx = np.mgrid[:480, :640]
    mask = ((xx - 320) / 200.0) ** 2 + ((yy - 240) / 230.0) ** 2 < 1
    img = (0.5 + 0.5 * np.cos(xx / 10.0 * 2 * np.pi)).astype(np.float32)
    est.predict(img, mask)
    best = min(est.predict(img, mask).seconds for _ in range(5))
    print(f"640x480: {best:.3f} s")
    assert best < 0.3
