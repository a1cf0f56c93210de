"""finger3d: monocular 3D fingerprint reconstruction and unwarping.

    import finger3d
    rec = finger3d.reconstruct("finger.png", config=finger3d.PipelineConfig())
    rec.depth, rec.gradient, rec.unwarp("ellipsoidal").image, rec.mesh()

Importing the package is cheap: numpy, OpenCV and torch load only when a stage runs.
"""
from .config import (IntegrationConfig, NetworkConfig, PipelineConfig, PreprocessConfig,
                     UnwarpConfig)

__version__ = "0.1.0"

__all__ = [
    "__version__", "reconstruct", "Reconstruction", "PipelineConfig", "PreprocessConfig",
    "NetworkConfig", "IntegrationConfig", "UnwarpConfig", "load_rig", "Rig",
    "reconstruct_views", "MultiViewReconstruction",
]

_LAZY = {"reconstruct": "pipeline", "Reconstruction": "pipeline", "load_rig": "rig", "Rig": "rig",
         "reconstruct_views": "fusion", "MultiViewReconstruction": "fusion"}


def __getattr__(name: str):
    """Load ``reconstruct`` / ``Reconstruction`` / ``load_rig`` / ``Rig`` on first use."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'finger3d' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
