"""Pinhole camera and finger pose.

Camera frame C (mm): X right, Y down (image rows), Z forward along the optical axis, so a point
(X, Y, Z) projects to pixel x = f X / Z + cx, y = f Y / Z + cy. Depth in the ground truth is Z.

The finger frame F (see ``shape.py``) is placed by ``Pose``: X_C = R X_F + T with
R = Rz(yaw) . R_tip . Ry(-rig) . Rx(pitch) . Ry(-(roll - rig)). ``R_tip`` turns the finger axis
(+y_F) to the on-screen tip direction (up by default) with the pad (-z_F) facing the camera;
roll turns the finger about its own axis (roll > 0: the camera sees more of the finger side
that is on the image right in the front view, as a camera placed to the right would); pitch
tilts the tip toward (+) or away from (-) the front camera; yaw is the in-plane rotation, CCW
on screen.

``rig`` is the part of the roll that is the camera's own turn about the rig's axis: a side
camera of a multi-camera rig sits ``rig`` deg round the axis from the front camera, which the
pitch does not move. Seen from it, a pitched finger leans sideways in the picture by about
atan(sin(rig) tan(pitch)) and tilts towards it by only about atan(cos(rig) tan(pitch)). With
``rig`` = 0 (one camera, or the roll taken as the finger's) the pitch acts in this camera's
own frame. Without pitch both read the same.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..units import MM_PER_INCH

TIP_ANGLES_DEG = {"up": 0.0, "left": 90.0, "down": 180.0, "right": 270.0}


@dataclass(frozen=True)
class Camera:
    """Pinhole camera. ``focal_px``: focal length in pixels; (cx, cy) principal point (px)."""

    focal_px: float
    cx: float
    cy: float
    width: int
    height: int

    def rays(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Ray directions (3, ...) with unit Z for pixel coordinates (x = col, y = row)."""
        return np.stack([(xs - self.cx) / self.focal_px, (ys - self.cy) / self.focal_px,
                         np.ones(np.broadcast(xs, ys).shape)])

    def project(self, xyz: np.ndarray) -> np.ndarray:
        """Pixel (x, y), shape (2, ...), of camera-frame points (3, ...)."""
        return np.stack([self.focal_px * xyz[0] / xyz[2] + self.cx,
                         self.focal_px * xyz[1] / xyz[2] + self.cy])

    def to_dict(self) -> dict:
        return asdict(self)


def _rx(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz_screen(deg: float) -> np.ndarray:
    """Rotation about the optical axis, counter-clockwise as seen on screen (y down)."""
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])


@dataclass(frozen=True)
class Pose:
    """Finger pose in the camera frame. Angles in degrees; translation in mm."""

    yaw_deg: float
    roll_deg: float
    pitch_deg: float
    tip_direction: str
    translation: tuple[float, float, float]
    rig_deg: float = 0.0

    @property
    def rotation(self) -> np.ndarray:
        """R (3x3) with X_C = R X_F + T."""
        r_tip = _rz_screen(TIP_ANGLES_DEG[self.tip_direction]) @ np.diag([-1.0, -1.0, 1.0])
        return (_rz_screen(self.yaw_deg) @ r_tip @ _ry(-self.rig_deg) @ _rx(self.pitch_deg)
                @ _ry(-(self.roll_deg - self.rig_deg)))

    def to_camera(self, xyz_f: np.ndarray) -> np.ndarray:
        """Finger-frame points (3, ...) to the camera frame."""
        r = self.rotation
        t = np.asarray(self.translation, np.float64)
        return np.tensordot(r, xyz_f, axes=1) + t.reshape((3,) + (1,) * (xyz_f.ndim - 1))

    def to_finger(self, xyz_c: np.ndarray) -> np.ndarray:
        """Camera-frame points (3, ...) to the finger frame."""
        r = self.rotation
        t = np.asarray(self.translation, np.float64)
        return np.tensordot(r.T, xyz_c - t.reshape((3,) + (1,) * (xyz_c.ndim - 1)), axes=1)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["rotation"] = self.rotation.tolist()
        return d


def place_finger(camera: Camera, axis_point_f: np.ndarray, yaw_deg: float, roll_deg: float,
                 pitch_deg: float, tip_direction: str, target_xy: tuple[float, float],
                 axis_depth_mm: float, rig_deg: float = 0.0) -> Pose:
    """Pose that puts the finger-frame point ``axis_point_f`` at pixel ``target_xy``, depth Z
    (``rig_deg``: the camera's turn about the rig axis, see :class:`Pose`)."""
    probe = Pose(yaw_deg, roll_deg, pitch_deg, tip_direction, (0.0, 0.0, 0.0), rig_deg)
    rotated = probe.rotation @ np.asarray(axis_point_f, np.float64)
    want = np.array([(target_xy[0] - camera.cx) / camera.focal_px * axis_depth_mm,
                     (target_xy[1] - camera.cy) / camera.focal_px * axis_depth_mm, axis_depth_mm])
    t = want - rotated
    return Pose(yaw_deg, roll_deg, pitch_deg, tip_direction, (float(t[0]), float(t[1]), float(t[2])),
                float(rig_deg))


def ppi_from(focal_px: float, distance_mm: float) -> float:
    """Image resolution (pixels per inch) on a fronto-parallel surface at ``distance_mm``."""
    return focal_px / distance_mm * MM_PER_INCH
