"""Fuzz: random byte strings and random arrays give success or one of the project's own error
types, never anything else (issue 5)."""
from __future__ import annotations

import io
import warnings
from collections import Counter

import numpy as np
import pytest
from PIL import Image

import finger3d
from finger3d.config import NetworkConfig, PipelineConfig
from finger3d.quality import WeakRidgesWarning
from finger3d.errors import Finger3DError
from pipeline_helpers import needs_stages, untrained_weights

SEED = 20261214


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    w = untrained_weights(tmp_path_factory.mktemp("w") / "untrained.pt")
    return PipelineConfig(network=NetworkConfig(weights=w))


def _seed_files(rng) -> list[bytes]:
    """Small valid images in every format, to mutate."""
    img = (rng.random((72, 80)) * 255).astype(np.uint8)
    out = []
    for fmt in ("PNG", "JPEG", "BMP", "TIFF"):
        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format=fmt)
        out.append(buf.getvalue())
    return out


def _random_bytes(rng, seeds: list[bytes]) -> bytes:
    kind = rng.integers(0, 4)
    if kind == 0:  # pure noise of random length
        return rng.bytes(int(rng.integers(0, 4096)))
    base = bytearray(seeds[int(rng.integers(0, len(seeds)))])
    if kind == 1:  # truncated valid file
        return bytes(base[: int(rng.integers(0, len(base)))])
    if kind == 2:  # bit flips / byte overwrites in a valid file
        for _ in range(int(rng.integers(1, 20))):
            base[int(rng.integers(0, len(base)))] = int(rng.integers(0, 256))
        return bytes(base)
    head = int(rng.integers(4, 64))  # a valid header followed by garbage
    return bytes(base[:head]) + rng.bytes(int(rng.integers(0, 3000)))


def _check(call) -> str:
    """Run ``call``; return "ok" or the project error's type name (anything else fails)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a warning would print more than one line
            # ... except the weak-ridge warning: an intended outcome (the run goes on and the
            # result carries the figure, finger3d.quality), not a failure
            warnings.simplefilter("ignore", WeakRidgesWarning)
            call()
    except Finger3DError as err:
        msg = str(err)
        assert msg and "\n" not in msg and "Traceback" not in msg
        return type(err).__name__
    return "ok"


@needs_stages
def test_random_bytes(config, tmp_path):
    rng = np.random.default_rng(SEED)
    seeds = _seed_files(rng)
    seen = Counter()
    for i in range(300):
        data = _random_bytes(rng, seeds)
        if i % 3 == 0:  # through a file, as the CLI reads it
            p = tmp_path / f"f{i}.{('png', 'jpg', 'bmp', 'tif')[i % 4]}"
            p.write_bytes(data)
            seen[_check(lambda: finger3d.reconstruct(p, config))] += 1
        else:
            seen[_check(lambda: finger3d.reconstruct(data, config))] += 1
    assert {"ImageDecodeError", "ImageSizeError"} <= set(seen), seen
    assert "ProcessingError" not in seen, seen  # a stage crashing on some input is a bug


def _random_array(rng) -> np.ndarray:
    dtype = [np.uint8, np.uint16, np.int8, np.int32, np.float32, np.float64, np.bool_,
             np.complex64, np.float16][int(rng.integers(0, 9))]
    big = rng.random() < 0.3
    h = int(rng.integers(64, 360)) if big else int(rng.integers(0, 90))
    w = int(rng.integers(64, 360)) if big else int(rng.integers(0, 90))
    chans = [(), (1,), (3,), (4,), (2,), (5,)][int(rng.integers(0, 6))]
    shape = (h, w) + chans
    if rng.random() < 0.05:
        shape = tuple(int(s) for s in rng.integers(0, 5, int(rng.integers(0, 5))))
    pattern = rng.integers(0, 4)
    if pattern == 0:
        a = rng.random(shape) * rng.choice([1.0, 255.0, 65535.0, 1e6, -1.0])
    elif pattern == 1:
        a = np.full(shape, rng.choice([0.0, 1.0, 255.0, np.nan, np.inf]))
    elif pattern == 2 and len(shape) >= 2:
        yy, xx = np.mgrid[: shape[0], : shape[1]]
        a = 0.5 + 0.5 * np.sin(xx / rng.uniform(1, 20) + yy / rng.uniform(1, 20))
        a = np.broadcast_to(a.reshape(a.shape + (1,) * (len(shape) - 2)), shape)
    else:
        a = rng.normal(0.5, rng.uniform(0, 2), shape)
    with np.errstate(all="ignore"):
        return np.asarray(a).astype(dtype)


@needs_stages
def test_random_arrays(config):
    rng = np.random.default_rng(SEED + 1)
    seen = Counter()
    for _ in range(300):
        arr = _random_array(rng)
        seen[_check(lambda: finger3d.reconstruct(arr, config))] += 1
    assert {"ImageDecodeError", "ImageSizeError", "NoFingerError"} <= set(seen), seen
    assert "ProcessingError" not in seen, seen
    print(dict(seen))


def test_odd_python_objects():
    for obj in (None, 3, 2.5, [], [[1, 2], [3, 4]], object(), {"a": 1}, "", b""):
        _check(lambda: finger3d.reconstruct(obj))
