"""Fallback used only while the network weights (``assets/weights/gradnet.pt``) are missing.

It builds a genuine :class:`finger3d.pipeline.Reconstruction` from the project's own stage
functions — ``preprocess``, classical ``ridges`` orientation / period, the monocular
``surface.silhouette.ellipse_prior`` gradient in place of the network, ``surface.integrate`` —
so unwarps, mesh and exports are the real ones. The page says that the prior is in use. When the
weights exist the adapter calls ``finger3d.reconstruct`` and this module is not used.
"""
from __future__ import annotations

import time

import numpy as np

from finger3d.config import PipelineConfig

PRIOR_NOTE = "network weights missing: gradient from the ellipse prior (monocular baseline)"


def prior_reconstruct(image: np.ndarray, config: PipelineConfig, source: str | None = None):
    """A Reconstruction whose gradient comes from the ellipse prior instead of the network."""
    from finger3d.network.infer import NetworkOutput
    from finger3d.pipeline import Reconstruction, check_finger, check_not_blank
    from finger3d.preprocess import preprocess
    from finger3d.ridges import orientation_field, ridge_period_map
    from finger3d.surface.integrate import integrate
    from finger3d.surface.silhouette import ellipse_prior

    timings: dict[str, float] = {}
    check_not_blank(image, source)
    t0 = time.perf_counter()
    prep = preprocess(image, config.preprocess)
    check_finger(prep.image, prep.mask, source)
    t1 = time.perf_counter()
    mask = prep.mask
    _depth, gradient = ellipse_prior(mask)
    orientation = np.where(mask, orientation_field(prep.image, mask), np.nan).astype(np.float32)
    period = np.where(mask, ridge_period_map(prep.image, mask), np.nan).astype(np.float32)
    gradient = np.where(mask[None], gradient, np.nan).astype(np.float32)
    t2 = time.perf_counter()
    net = NetworkOutput(orientation, period, gradient, t2 - t1)
    integration = integrate(gradient[0], gradient[1], mask, method=config.integration.method)
    t3 = time.perf_counter()
    timings.update({"preprocess": t1 - t0, "network (ellipse prior)": t2 - t1, "integration": t3 - t2})
    return Reconstruction(image, prep, net, integration, config, source, timings)
