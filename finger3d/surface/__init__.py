"""3D surface from the gradient: integration (Algorithm 2 and least squares), shape from
silhouette (Algorithm 1) and the ellipse prior, MLS smoothing, meshing.

Modules (import the functions from them, e.g. ``from finger3d.surface.integrate import
integrate``): :mod:`.integrate`, :mod:`.silhouette`, :mod:`.smooth`, :mod:`.mesh`.
"""
