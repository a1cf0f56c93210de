"""Network inference with ONNX Runtime: the loaded torch modules exported to ONNX on first use.

The shipped ``.pt`` stays the one source of truth: ``OnnxNetwork`` and ``OnnxRefiner`` export
the ``GradNet`` and the ``Refiner`` that ``GradientEstimator`` loaded (torch's TorchScript
exporter, ``dynamo=False``, which needs neither ``onnx`` nor ``onnxscript``), with dynamic
height and width. The ONNX bytes are cached in memory and on disk under
``onnx_cache_dir()`` (``$FINGER3D_CACHE`` or ``$XDG_CACHE_HOME/finger3d`` or
``~/.cache/finger3d``, then ``onnx/``), keyed by a hash of the module's spec and weights and
of the torch version, so replaced weights are exported again and no stale file is run.
An unwritable cache directory only costs the export (about 1-2 s) in every new process.

Shapes are those of the torch path: the network takes the (C, H, W) input of
``infer.pad_to_stride`` (H, W multiples of 8) and returns 1/8 cells; the refiner takes the
(B, N_INPUTS, h, w) cells and the 1/64 mask ``pooled_cell_mask`` (the exporter cannot size
an adaptive pool from a dynamic input, so numpy computes it, as torch would).

>>> net = OnnxNetwork(model, threads=1)       # model: a GradNet in eval mode
>>> cells = net(x)                            # dict: mask8, slope, vector, period (numpy)
"""
from __future__ import annotations

import hashlib
import io
import os
import tempfile
import threading
import warnings
from pathlib import Path
from typing import Any

import numpy as np

#: bump when the exported graphs change (invalidates the disk cache)
GRAPH_VERSION = 2
OPSET = 17
#: the disk cache keeps this many newest graphs (tests export many small throw-away networks)
CACHE_KEEP = 24
_MEMORY_CACHE: dict[str, bytes] = {}
_LOCK = threading.Lock()


def onnxruntime_available() -> bool:
    """Whether ``onnxruntime`` can be imported."""
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def onnx_cache_dir() -> Path:
    """Folder of the exported ``.onnx`` files (see the module docstring)."""
    root = os.environ.get("FINGER3D_CACHE")
    if root:
        return Path(root) / "onnx"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "finger3d" / "onnx"


def module_key(name: str, module: Any) -> str:
    """Hex digest of ``name``, the module's spec, every tensor of its state dict, the torch
    version and ``GRAPH_VERSION``: the identity of an exported graph."""
    import torch

    h = hashlib.sha256(f"{name}|{GRAPH_VERSION}|{OPSET}|{torch.__version__}|"
                       f"{getattr(module, 'spec', None)!r}".encode())
    for key, tensor in module.state_dict().items():
        h.update(key.encode())
        h.update(str(tuple(tensor.shape)).encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:32]


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _prune(folder: Path, keep: int = CACHE_KEEP) -> None:
    """Delete all but the ``keep`` most recently written ``.onnx`` files of ``folder``."""
    files = sorted(folder.glob("*.onnx"), key=lambda f: f.stat().st_mtime, reverse=True)
    for old in files[keep:]:
        try:
            old.unlink()
        except OSError:
            pass


def cached_onnx(key: str, export: Any) -> bytes:
    """The ONNX bytes for ``key``: from memory, else the disk cache, else ``export()`` (then
    stored in both; a failed disk write is ignored)."""
    with _LOCK:
        data = _MEMORY_CACHE.get(key)
        if data is not None:
            return data
        path = onnx_cache_dir() / f"{key}.onnx"
        try:
            data = path.read_bytes()
        except OSError:
            data = None
        if not data:
            data = export()
            try:
                _write_atomic(path, data)
                _prune(path.parent)
            except OSError:
                pass
        _MEMORY_CACHE[key] = data
        return data


def export_onnx(module: Any, inputs: tuple, input_names: list[str], output_names: list[str],
                dynamic_axes: dict[str, dict[int, str]]) -> bytes:
    """``torch.onnx.export`` of ``module`` (eval mode) to bytes with the TorchScript exporter."""
    import torch

    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's deprecation and tracer notes
        with torch.no_grad():
            torch.onnx.export(module.eval(), inputs, buf, dynamo=False, opset_version=OPSET,
                              input_names=input_names, output_names=output_names,
                              dynamic_axes=dynamic_axes, do_constant_folding=True)
    return buf.getvalue()


def make_session(model: bytes, threads: int = 1):
    """An ONNX Runtime CPU session running on ``threads`` intra-op threads (one: the calling
    thread only), sequential execution, no spin-waiting (the machines are shared)."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = max(1, int(threads))
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.log_severity_level = 3
    return ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])


#: ONNX Runtime's blocked (NCHWc) convolutions take channel counts that are multiples of this
CHANNEL_BLOCK = 8


def blocked_widths(model: Any):
    """``model`` (a GradNet) widened without changing what it computes (``widen.widen`` with
    no noise: copied channels, the next layer's weights shared among the copies) so that every
    layer's channel count is a multiple of ``CHANNEL_BLOCK``; ``model`` itself when it is.
    The shipped 12-channel first stage runs as 16 channels: more arithmetic, but ONNX Runtime's
    blocked kernels instead of its generic ones (2 ms less on a full-size ds1 input, same
    outputs to 1e-6)."""
    from dataclasses import replace

    from .widen import widen

    def whole_blocks(channels: int) -> int:
        return -(-int(channels) // CHANNEL_BLOCK) * CHANNEL_BLOCK

    spec = model.spec
    blocked = replace(spec, widths=tuple(whole_blocks(c) for c in spec.widths),
                      head=whole_blocks(spec.head))
    return model if blocked == spec else widen(model, blocked, noise=0.0).eval()


def _gradnet_graph(model: Any):
    """``model`` (a GradNet) wrapped to return the cells ``predict_cells`` reads
    (``GradNet.cells``: mask8, slope, and for the multi-task variants the eq.-1 vector and the
    period), its channels widened to whole blocks (``blocked_widths``). The vector is computed
    from the orientation logits without their softmax, which with its layout conversions took
    ~4 ms of ~40 on a full-size ds1 input."""
    from torch import nn

    class GradNetGraph(nn.Module):
        def __init__(self, net: nn.Module):
            super().__init__()
            self.net = net

        def forward(self, x):
            return self.net.cells(x)

    return GradNetGraph(blocked_widths(model)).eval()


class OnnxNetwork:
    """A ``GradNet`` run by ONNX Runtime: ``net(x)`` with ``x`` (C, H, W) float32 (H, W
    multiples of 8, ``infer.pad_to_stride``) -> dict mask8 (h, w) bool, slope (2, h, w), and unless the variant is
    "plain" vector (2, h, w) and period (h, w) px, as ``GradientEstimator.predict_cells``."""

    def __init__(self, model: Any, threads: int = 1):
        import torch

        self.plain = model.spec.variant == "plain"
        self.outputs = ["mask8", "slope"] + ([] if self.plain else ["vector", "period"])
        graph = _gradnet_graph(model)
        example = torch.zeros(1, model.in_channels, 64, 48)
        axes = {"x": {2: "height", 3: "width"},
                **{name: {2: "h8", 3: "w8"} for name in self.outputs}}
        data = cached_onnx(module_key("gradnet", model), lambda: export_onnx(
            graph, (example,), ["x"], self.outputs, axes))
        self.session = make_session(data, threads)

    def __call__(self, x: np.ndarray) -> dict[str, np.ndarray]:
        got = dict(zip(self.outputs, self.session.run(self.outputs, {"x": np.ascontiguousarray(
            x[None], np.float32)})))
        res = {"mask8": got["mask8"][0, 0] > 0.5, "slope": got["slope"][0]}
        if not self.plain:
            res["vector"], res["period"] = got["vector"][0], got["period"][0, 0]
        return res


def pooled_cell_mask(inside: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``torch.nn.functional.adaptive_max_pool2d`` of (B, 1, h, w) ``inside`` (0/1) to
    ``shape`` in numpy: bin i spans [floor(i n / m), ceil((i + 1) n / m)) on each axis."""
    x = np.asarray(inside, np.float32)
    for axis, m in ((2, shape[0]), (3, shape[1])):
        n = x.shape[axis]
        parts = [x.take(range((i * n) // m, -((-(i + 1) * n) // m)), axis=axis).max(
            axis=axis, keepdims=True) for i in range(m)]
        x = np.concatenate(parts, axis=axis)
    return x


class OnnxRefiner:
    """A ``refine.Refiner`` run by ONNX Runtime: ``refiner(batch)`` with ``batch``
    (B, N_INPUTS, h, w) float32 -> refined slope (B, 2, h, w), for ``refine.run_refiner``."""

    def __init__(self, refiner: Any, threads: int = 1):
        import torch
        from torch import nn

        from .refine import N_INPUTS, coarse_shape

        class RefinerGraph(nn.Module):
            def __init__(self, net: nn.Module):
                super().__init__()
                self.net = net

            def forward(self, x: torch.Tensor, m3: torch.Tensor) -> torch.Tensor:
                return self.net.forward_pooled(x, m3)

        self._coarse_shape = coarse_shape
        example = torch.zeros(1, N_INPUTS, 20, 13)
        example[:, -1] = -1.0
        example[:, -1, 4:16, 3:10] = 1.0
        m3 = torch.from_numpy(pooled_cell_mask((example[:, -1:] > 0).numpy(),
                                               coarse_shape(example)))
        axes = {"x": {0: "batch", 2: "h8", 3: "w8"}, "m3": {0: "batch", 2: "h64", 3: "w64"},
                "slope": {0: "batch", 2: "h8", 3: "w8"}}
        data = cached_onnx(module_key("refiner", refiner), lambda: export_onnx(
            RefinerGraph(refiner), (example, m3), ["x", "m3"], ["slope"], axes))
        self.session = make_session(data, threads)

    def __call__(self, batch: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(batch, np.float32)
        m3 = pooled_cell_mask(x[:, -1:] > 0, self._coarse_shape(x))
        return self.session.run(["slope"], {"x": x, "m3": m3})[0]
