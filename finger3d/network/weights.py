"""Saving and loading network weights (``assets/weights/gradnet.pt`` by default).

File format: a ``torch.save`` dict ``{"format": "finger3d-gradnet", "version": 1,
"spec": ModelSpec.to_dict(), "state_dict": ..., "meta": {...}}``, loaded with
``weights_only=True`` (no pickled code is executed). An optional ``"refiner"`` entry
``{"spec": RefinerSpec.to_dict(), "state_dict": ..., "meta": {...}}`` holds the whole-finger
refiner (``finger3d.network.refine``) trained on this network's outputs: it lives in the same
file because it fits only these weights. Every failure raises
``finger3d.errors.WeightsError`` naming the file.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from ..config import ASSETS_DIR
from ..errors import WeightsError

DEFAULT_WEIGHTS = ASSETS_DIR / "weights" / "gradnet.pt"
FORMAT = "finger3d-gradnet"
VERSION = 1


def default_weights_path() -> Path:
    """The shipped weights (``assets/weights/gradnet.pt``)."""
    return DEFAULT_WEIGHTS


def save_weights(model, path: str | Path, meta: dict[str, Any] | None = None,
                 refiner=None, refiner_meta: dict[str, Any] | None = None) -> Path:
    """Write ``model`` (a ``GradNet``) and its spec atomically to ``path``, with the
    ``refiner`` (a ``refine.Refiner`` trained on this network's outputs) if given."""
    import os
    import tempfile

    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": FORMAT, "version": VERSION, "spec": model.spec.to_dict(),
               "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
               "meta": dict(meta or {})}
    if refiner is not None:
        payload["refiner"] = {
            "spec": refiner.spec.to_dict(), "meta": dict(refiner_meta or {}),
            "state_dict": {k: v.detach().cpu() for k, v in refiner.state_dict().items()}}
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    os.close(fd)
    try:
        torch.save(payload, tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def _read_payload(path: Path) -> dict:
    """The checked payload dict of a weights file (``WeightsError`` naming it otherwise)."""
    import torch

    if not path.exists():
        raise WeightsError("network weights file not found (train with `finger3d train` or "
                           "restore assets/weights/gradnet.pt)", path)
    if path.is_dir():
        raise WeightsError("network weights path is a directory, expected a .pt file", path)
    if path.stat().st_size == 0:
        raise WeightsError("network weights file is empty", path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt files
        raise WeightsError(f"network weights file is corrupt or not a torch file "
                           f"({type(exc).__name__})", path) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise WeightsError(f"not a finger3d gradient-network weights file (format "
                           f"{payload.get('format') if isinstance(payload, dict) else None!r})",
                           path)
    if int(payload.get("version", -1)) > VERSION:
        raise WeightsError(f"weights file version {payload.get('version')} is newer than this "
                           f"finger3d supports ({VERSION})", path)
    return payload


def load_weights(path: str | Path | None = None):
    """Load a ``GradNet`` in eval mode from ``path`` (None = the shipped weights).

    Returns ``(model, meta)``. Raises ``WeightsError`` (with the path) when the file is
    missing, empty, truncated, not a torch file, of another format, or does not fit the model.
    """
    from .model import GradNet, ModelSpec

    path = Path(path) if path is not None else DEFAULT_WEIGHTS
    payload = _read_payload(path)
    try:
        spec = ModelSpec.from_dict(payload["spec"])
        model = GradNet(spec)
        model.load_state_dict(payload["state_dict"], strict=True)
    except Exception as exc:
        raise WeightsError(f"weights do not fit the network ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0][:200]})", path) from None
    model.eval()
    return model, dict(payload.get("meta", {}))


def load_refiner(path: str | Path | None = None):
    """The refiner stored with the weights in ``path`` (None = the shipped weights) in eval
    mode, with its meta: ``(refiner, meta)``, or ``(None, {})`` when the file has none.
    Raises ``WeightsError`` naming the file when it is unreadable or the refiner does not fit."""
    from .refine import Refiner, RefinerSpec

    path = Path(path) if path is not None else DEFAULT_WEIGHTS
    entry = _read_payload(path).get("refiner")
    if entry is None:
        return None, {}
    try:
        refiner = Refiner(RefinerSpec(**entry["spec"]))
        refiner.load_state_dict(entry["state_dict"], strict=True)
    except Exception as exc:
        raise WeightsError(f"the refiner stored with the weights does not fit "
                           f"({type(exc).__name__}: {str(exc).splitlines()[0][:200]})",
                           path) from None
    return refiner.eval(), dict(entry.get("meta", {}))
