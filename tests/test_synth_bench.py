"""Speed of the generator (run with `pytest -m benchmark tests/test_synth_bench.py -s`)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest


@pytest.mark.benchmark
def test_synth_speed_per_finger():
    """3 views x 2 captures + 1 contact print per finger, one core; CPU seconds reported."""
    spec = importlib.util.spec_from_file_location(
        "bench_synth", Path(__file__).resolve().parent.parent / "tools" / "bench_synth.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    res = bench.speed(2)
    print(res)
    assert res["generate_cpu_s"] < 30.0  # sanity bound only; the goal (3 s) is reported, not asserted
