"""Saving and loading network weights (``assets/weights/gradnet.pt`` by default).

File format: a ``torch.save`` dict ``{"format": "finger3d-gradnet", "version": 1,
"spec": ModelSpec.to_dict(), "state_dict": ..., "meta": {...}}``, loaded with
``weights_only=True`` (no pickled code is executed). Every failure raises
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


def save_weights(model, path: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """Write ``model`` (a ``GradNet``) and its spec atomically to ``path``."""
    import os
    import tempfile

    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": FORMAT, "version": VERSION, "spec": model.spec.to_dict(),
               "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
               "meta": dict(meta or {})}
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


def load_weights(path: str | Path | None = None):
    """Load a ``GradNet`` in eval mode from ``path`` (None = the shipped weights).

    Returns ``(model, meta)``. Raises ``WeightsError`` (with the path) when the file is
    missing, empty, truncated, not a torch file, of another format, or does not fit the model.
    """
    import torch

    from .model import GradNet, ModelSpec

    path = Path(path) if path is not None else DEFAULT_WEIGHTS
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
    try:
        spec = ModelSpec.from_dict(payload["spec"])
        model = GradNet(spec)
        model.load_state_dict(payload["state_dict"], strict=True)
    except Exception as exc:
        raise WeightsError(f"weights do not fit the network ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0][:200]})", path) from None
    model.eval()
    return model, dict(payload.get("meta", {}))
