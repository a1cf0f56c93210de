"""Synthetic contactless fingerprints with exact ground truth.

    from finger3d.synth import generate_finger, load_truth
    sample = generate_finger(seed=7)                  # 2 captures x (front, left, right) + contact
    photo = sample.captures[0]["front"].image         # uint8, 800 x 600, tip up
    truth = sample.captures[0]["front"].truth         # GroundTruth: mask, depth, gradient, uv...

Modules: ``master`` (SFinGe-style master print), ``shape`` (3D finger surface, arc-length
coordinates), ``camera`` (pinhole camera, pose), ``render`` (ray casting, shading, truth maps),
``contact`` (plain contact impression), ``truth`` (GroundTruth and its npz form), ``dataset``
(one finger end to end, file writer, manifest).
"""
from .camera import Camera, Pose
from .contact import ContactParams, render_contact
from .dataset import (Capture, FingerSample, SynthConfig, finger_seed, generate_finger,
                      read_manifest, write_finger, write_manifest)
from .master import MasterPrint, generate_master_print
from .render import Imaging, random_imaging, ray_cast, render_capture
from .shape import FingerShape, random_finger_shape
from .truth import GroundTruth, load_truth, save_truth

__all__ = [
    "Camera", "Pose", "ContactParams", "render_contact", "Capture", "FingerSample",
    "SynthConfig", "finger_seed", "generate_finger", "read_manifest", "write_finger",
    "write_manifest", "MasterPrint", "generate_master_print", "Imaging", "random_imaging",
    "ray_cast", "render_capture", "FingerShape", "random_finger_shape", "GroundTruth",
    "load_truth", "save_truth",
]
