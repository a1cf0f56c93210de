"""Gradient-estimation network (paper section 3.2): model, losses, data, training, inference.

Importing this package does not import torch; ``model``, ``losses``, ``train`` do, and
``infer.GradientEstimator`` imports it on first use.
"""
