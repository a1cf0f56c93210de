"""Would an int8 network be fast and right enough? ONNX Runtime static quantization of the
shipped gradient network, timed and compared with the float32 graph on a full-size ds1 photo.

    python tools/experiments/int8_network.py [--ds1 ../shared/data/ds1]

Calibration: the network inputs of 6 ds1 photos (capture 1) and the 3 bundled synthetic front
views; QDQ and QOperator formats, per-channel int8 weights, uint8 activations. Prints the
one-thread forward time (median of 5) and the largest / RMS difference of each output from the
float32 graph on the first ds1 input (the slope's sd for scale).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def network_inputs(ds1: Path) -> list[np.ndarray]:
    """The (2, H, W) inputs the network gets for a few photos, caught at its ONNX call."""
    import finger3d
    from finger3d.network import onnx_runtime

    caught: list[np.ndarray] = []
    call = onnx_runtime.OnnxNetwork.__call__

    def spy(self, x):
        caught.append(np.array(x))
        return call(self, x)

    onnx_runtime.OnnxNetwork.__call__ = spy
    try:
        photos = sorted((ds1 / "raw").rglob("*_1_*.png"))[:6]
        for p in photos:
            finger3d.reconstruct(p, rig="ds1", view=p.stem[-1])
        for p in sorted((ROOT / "assets" / "samples").glob("finger*_c0_front.png"))[:3]:
            finger3d.reconstruct(p)
    finally:
        onnx_runtime.OnnxNetwork.__call__ = call
    return caught


def main(argv=None) -> int:
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    from finger3d.network import onnx_runtime
    from finger3d.pipeline import get_estimator
    from finger3d.config import NetworkConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ds1", type=Path, default=Path("/work/shared/data/ds1"))
    args = ap.parse_args(argv)
    xs = network_inputs(args.ds1)
    est = get_estimator(NetworkConfig())
    key = onnx_runtime.module_key("gradnet", est.model)
    tmp = Path(tempfile.mkdtemp())
    (tmp / "f32.onnx").write_bytes(onnx_runtime.cached_onnx(key, lambda: b""))
    quant_pre_process(str(tmp / "f32.onnx"), str(tmp / "pre.onnx"), skip_symbolic_shape=True)

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.it = iter(xs)

        def get_next(self):
            x = next(self.it, None)
            return None if x is None else {"x": x[None].astype(np.float32)}

    for fmt, name in ((QuantFormat.QDQ, "qdq"), (QuantFormat.QOperator, "qoperator")):
        quantize_static(str(tmp / "pre.onnx"), str(tmp / f"{name}.onnx"), Reader(), quant_format=fmt,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, per_channel=True)
    x = {"x": xs[0][None].astype(np.float32)}
    ref = None
    for name in ("f32", "qdq", "qoperator"):
        sess = onnx_runtime.make_session((tmp / f"{name}.onnx").read_bytes(), threads=1)
        out = sess.run(None, x)
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            sess.run(None, x)
            times.append(time.perf_counter() - t0)
        ref = out if ref is None else ref
        diff = [float(np.abs(a - b).max()) for a, b in zip(out, ref)]
        rms = float(np.sqrt(np.mean((out[1] - ref[1]) ** 2)))
        print(f"{name:>10}: {1e3 * np.median(times):6.1f} ms; max |diff| mask/slope/vector/period "
              + " / ".join(f"{d:.3g}" for d in diff)
              + f"; slope RMS diff {rms:.3f} (slope sd {ref[1].std():.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
