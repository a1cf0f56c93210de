"""Contact-based (plain, live-scan) impression of a master print at 500 ppi.

The master print is pressed flat: an elliptical contact region with an irregular border, a
pressure that falls from the centre to the border, a rigid placement (rotation, translation)
plus an elastic distortion that is zero in the close-contact core and grows toward the border
(after Cappelli, Maio & Maltoni's skin-distortion model), and dryness / wetness that break or
merge ridges. Ridges are dark.

Frame: contact-image pixels (row, col) at 500 ppi; the truth's ``uv`` gives for each pixel the
master-print pixel (x, y) of the skin that touched it (float64 map, exact).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from ..units import PRINT_PIXEL_MM
from .fields import as_rng, smooth_noise
from .master import MasterPrint
from .render import _direction_maps, sample_master_direction
from .truth import GroundTruth


@dataclass(frozen=True)
class ContactParams:
    """Drawn parameters of one impression (lengths in mm unless noted)."""

    half_width_mm: float
    half_height_mm: float
    centre_offset_mm: tuple[float, float]   # contact centre in (u, v) mm from the pad centre
    rotation_deg: float
    scale: float
    distortion_px: float                    # max elastic displacement (master px)
    pressure: float                         # 0 light .. 1 heavy
    dryness: float                          # 0 wet .. 1 dry

    def to_dict(self) -> dict:
        return asdict(self)


def random_contact_params(rng_or_seed) -> ContactParams:
    """Draw placement, contact size, distortion, pressure and dryness."""
    rng = as_rng(rng_or_seed)
    return ContactParams(half_width_mm=float(rng.uniform(6.0, 8.0)),
                         half_height_mm=float(rng.uniform(8.0, 10.5)),
                         centre_offset_mm=(float(rng.normal(0, 0.8)), float(rng.normal(1.0, 1.0))),
                         rotation_deg=float(rng.uniform(-12, 12)), scale=float(rng.uniform(0.97, 1.03)),
                         distortion_px=float(rng.uniform(3.0, 12.0)),
                         pressure=float(rng.uniform(0.2, 1.0)), dryness=float(rng.uniform(0.0, 1.0)))


def render_contact(master: MasterPrint, rng_or_seed, shape: tuple[int, int] = (480, 400),
                   params: ContactParams | None = None, meta: dict | None = None
                   ) -> tuple[np.ndarray, GroundTruth]:
    """Render a 500 ppi contact impression (uint8) and its truth (flat: depth 0, gradient 0)."""
    rng = as_rng(rng_or_seed)
    if params is None:
        params = random_contact_params(rng)
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    cx_img, cy_img = (w - 1) / 2.0, (h - 1) / 2.0
    # normalised elliptic radius in the contact image (slightly irregular border)
    ax = params.half_width_mm / PRINT_PIXEL_MM
    ay = params.half_height_mm / PRINT_PIXEL_MM
    r_e = np.sqrt(((xx - cx_img) / ax) ** 2 + ((yy - cy_img) / ay) ** 2)
    r_b = r_e + 0.04 * smooth_noise(rng, shape, 60.0)
    mask = r_b <= 1.0
    # rigid placement + elastic distortion: contact pixel -> master pixel
    g = np.deg2rad(params.rotation_deg)
    c, s = np.cos(g), np.sin(g)
    dx, dy = (xx - cx_img) * params.scale, (yy - cy_img) * params.scale
    mcx = master.centre_xy[0] - params.centre_offset_mm[0] / PRINT_PIXEL_MM
    mcy = master.centre_xy[1] - params.centre_offset_mm[1] / PRINT_PIXEL_MM
    mx = mcx + c * dx + s * dy
    my = mcy - s * dx + c * dy
    ramp = np.clip((r_e - 0.45) / 0.55, 0.0, None) ** 2
    ex = smooth_noise(rng, shape, 120.0).astype(np.float64)
    ey = smooth_noise(rng, shape, 120.0).astype(np.float64)
    mx = mx + params.distortion_px * ramp * ex
    my = my + params.distortion_px * ramp * ey

    ridge = cv2.remap(master.ridge, mx.astype(np.float32), my.astype(np.float32),
                      cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.5)
    pressure = np.clip((1.0 - r_e ** 2) * (0.6 + 0.6 * params.pressure)
                       + 0.15 * smooth_noise(rng, shape, 60.0), 0.0, 1.2)
    # ridge crests touch first; more pressure (and moisture) widens the contact of each ridge
    thr = 0.72 - 0.3 * pressure - 0.08 * (1.0 - params.dryness)
    ink = np.clip((ridge - thr) / 0.15, 0.0, 1.0)
    if params.dryness > 0.6:  # dry skin: ridges break up into islands along the crests
        spots = smooth_noise(rng, shape, 3.0)
        ink = ink * np.clip((spots + 2.3 - 2.0 * (params.dryness - 0.6)) / 0.8, 0.0, 1.0)
    if params.dryness < 0.25:  # wet skin: narrow valleys fill in a little
        ink = np.clip(ink + 0.35 * cv2.GaussianBlur(ink, (0, 0), 1.2), 0.0, 1.0)
    ink = np.clip(ink, 0.0, 1.0) * mask
    ink = cv2.GaussianBlur(ink.astype(np.float32), (0, 0), 0.6)
    img = 0.93 - 0.8 * ink + 0.015 * rng.standard_normal(shape).astype(np.float32)
    image = (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)

    # truth: orientation / period through the Jacobian of the (smooth) map
    jac = np.array([[np.gradient(mx, axis=1), np.gradient(mx, axis=0)],
                    [np.gradient(my, axis=1), np.gradient(my, axis=0)]])
    sel = mask
    orient_m, period_m = sample_master_direction(master, mx[sel], my[sel])
    orient, period = _direction_maps(jac[:, :, sel], orient_m, period_m)

    def full(vals):
        out = np.full(shape, np.nan, np.float32)
        out[sel] = vals
        return out

    zeros = full(0.0)
    normals = np.stack([zeros, zeros, full(-1.0)])
    truth = GroundTruth(mask=mask, depth=zeros.copy(), gradient=np.stack([zeros, zeros]),
                        orientation=full(orient), period=full(period),
                        uv=np.stack([full(mx[sel]), full(my[sel])]), normals=normals,
                        meta=dict(meta or {}))
    truth.meta.update({"kind": "contact", "ppi": 500.0, "mm_per_px_at_pad": PRINT_PIXEL_MM,
                       "contact": params.to_dict(), "polarity": "dark"})
    return image, truth
