"""3D surface from the gradient: integration (Algorithm 2 and least squares), shape from
silhouette (Algorithm 1) and the ellipse prior, MLS smoothing, meshing.

Modules: :mod:`.integrate`, :mod:`.silhouette`, :mod:`.smooth`, :mod:`.mesh`.
"""
from .integrate import Integration, find_start_point, integrate

__all__ = ["Integration", "find_start_point", "integrate"]
