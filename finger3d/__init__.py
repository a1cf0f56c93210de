"""finger3d: monocular 3D fingerprint reconstruction and unwarping."""
__version__ = "0.1.0"
