"""A real contact print wrapped on a synthetic 3D finger and photographed contactlessly.

``render_wrapped_print(print_image, seed)`` draws a finger shape, turns the given flat print
(e.g. an FVC2002 impression) into the master texture of that finger (resampled to 500 ppi and
centred on the pad), and renders one contactless view with the generator's camera, lighting and
noise (``render.render_capture``). Outside the print the skin is smooth (no ridges), as on a
real finger photographed beyond the area a contact sensor saw. It makes realistic test photos
whose ridges are real ones (minutiae, scars, breaks, uneven contrast), which the synthetic
master prints are not.

Example::

    import cv2
    from finger3d.synth.wrap import render_wrapped_print
    photo = render_wrapped_print(cv2.imread("101_1.png", 0), seed=3, print_ppi=569)
"""
from __future__ import annotations

import cv2
import numpy as np

from ..units import PRINT_PIXEL_MM, PRINT_PPI
from .camera import Camera, place_finger
from .dataset import VIEW_ROLLS_DEG, SynthConfig, _master_layout
from .master import MasterPrint
from .render import MasterTexture, random_imaging, render_capture
from .shape import random_finger_shape

__all__ = ["master_from_print", "render_wrapped_print"]


def _ridge_height(print_u8: np.ndarray, period_px: float = 9.0) -> tuple[np.ndarray, np.ndarray]:
    """Ridge height in [0, 1] (1 on crests; the print's dark lines) and its support (bool).

    Local mean / contrast normalisation over about two ridge periods; where the print has no
    ridge contrast (background, blank paper) the height is a neutral 0.5.
    """
    img = np.asarray(print_u8, np.float32) / 255.0
    sigma = 2.0 * period_px
    mean = cv2.GaussianBlur(img, (0, 0), sigma)
    sd = np.sqrt(np.maximum(cv2.GaussianBlur((img - mean) ** 2, (0, 0), sigma), 0.0))
    support = sd > 0.04
    support = cv2.erode(support.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    height = np.clip(0.5 + 0.5 * (mean - img) / np.maximum(2.0 * sd, 1e-3), 0.0, 1.0)
    fade = cv2.GaussianBlur(support.astype(np.float32), (0, 0), period_px / 2)
    return (0.5 + (height - 0.5) * fade).astype(np.float32), support


def master_from_print(print_u8: np.ndarray, canvas_hw: tuple[int, int],
                      centre_xy: tuple[float, float], mask: np.ndarray,
                      print_ppi: float = PRINT_PPI) -> MasterPrint:
    """A :class:`MasterPrint` of ``canvas_hw`` (500 ppi) holding ``print_u8`` centred at
    ``centre_xy``; the orientation / period maps are nominal (0 deg, 9 px): only the texture
    matters for rendering."""
    f = PRINT_PPI / float(print_ppi)
    flat = cv2.resize(np.asarray(print_u8, np.uint8), None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    height, support = _ridge_height(flat)
    h, w = canvas_hw
    ridge = np.full((h, w), 0.5, np.float32)
    ph, pw = height.shape
    x0 = int(round(centre_xy[0] - pw / 2))
    y0 = int(round(centre_xy[1] - ph / 2))
    ys, xs = slice(max(y0, 0), min(y0 + ph, h)), slice(max(x0, 0), min(x0 + pw, w))
    ridge[ys, xs] = height[ys.start - y0:ys.stop - y0, xs.start - x0:xs.stop - x0]
    image = (1.0 - ridge).astype(np.float32)
    ink = np.zeros((h, w), bool)
    ink[ys, xs] = support[ys.start - y0:ys.stop - y0, xs.start - x0:xs.stop - x0]
    return MasterPrint(image=image, ridge=ridge, orientation_deg=np.zeros((h, w), np.float32),
                       period_px=np.full((h, w), 9.0, np.float32), mask=mask & ink,
                       centre_xy=(float(centre_xy[0]), float(centre_xy[1])), pattern="real",
                       mean_period_mm=9.0 * PRINT_PIXEL_MM)


def render_wrapped_print(print_u8: np.ndarray, seed: int, print_ppi: float = PRINT_PPI,
                         view: str = "front", config: SynthConfig = SynthConfig()) -> np.ndarray:
    """One contactless photo (uint8, ``config.image_shape``, tip up) of a random finger whose
    skin carries ``print_u8`` (a flat print at ``print_ppi``). Deterministic in ``seed``."""
    rng = np.random.default_rng(int(seed))
    shape = random_finger_shape(rng)
    tables = shape.arc_length_tables()
    canvas, centre, mask = _master_layout(shape, tables, config)
    texture = MasterTexture.from_master(master_from_print(print_u8, canvas, centre, mask, print_ppi))
    rows, cols = config.image_shape
    distance = float(rng.uniform(*config.distance_range_mm))
    a_bottom, _ = shape.axes(np.array(shape.pad_centre_p - 25.0))   # the finger must fit
    fit_ppi = 0.85 * cols / (2 * float(a_bottom) * (distance + shape.half_depth) / distance) * 25.4
    ppi = float(rng.uniform(config.ppi_range[0], max(config.ppi_range[0],
                                                     min(config.ppi_range[1], fit_ppi))))
    camera = Camera(focal_px=ppi / 25.4 * distance, cx=(cols - 1) / 2.0, cy=(rows - 1) / 2.0,
                    width=cols, height=rows)
    _, b_pad = shape.axes(np.array(shape.pad_centre_p))
    target = (camera.cx + rng.normal(0, 0.03 * cols), camera.cy + 0.06 * rows)
    pose = place_finger(camera, np.array([0.0, shape.pad_centre_p, 0.0]),
                        float(rng.uniform(-config.yaw_jitter_deg, config.yaw_jitter_deg)),
                        VIEW_ROLLS_DEG[view] + float(rng.normal(0, config.roll_sd_deg)),
                        float(np.clip(rng.normal(0, config.pitch_sd_deg), -12, 12)),
                        config.tip_direction, target, distance + float(b_pad),
                        rig_deg=VIEW_ROLLS_DEG[view] if config.side_cameras == "rig" else 0.0)
    image, _ = render_capture(shape, tables, texture, camera, pose, random_imaging(rng), rng)
    return image
