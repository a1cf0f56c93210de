"""finger3d.evaluation.reconstruction: the depth error figures on hand-made maps."""
import numpy as np

from finger3d.evaluation.reconstruction import (_erode, capture_errors, pitch_only_rmse,
                                                 tilt_aligned_rmse)
from finger3d.units import PIXEL_MM


def _truth(h=80, w=60):
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    mask = (((xx - 30) / 25) ** 2 + ((yy - 40) / 35) ** 2) < 1
    depth = (0.002 * ((xx - 30) ** 2 + (yy - 40) ** 2)).astype(np.float32)
    gy, gx = np.gradient(depth)
    return {"valid": mask, "depth": depth, "gradient": np.stack([gx, gy]).astype(np.float32)}, xx, yy


def test_tilt_aligned_rmse_removes_a_plane_only():
    t, xx, yy = _truth()
    plane = 0.05 * xx * PIXEL_MM - 0.1 * yy * PIXEL_MM + 3.0
    assert tilt_aligned_rmse(plane, t["valid"]) < 1e-6
    bump = np.where(t["valid"], np.sin(xx / 5.0), 0.0)
    m = t["valid"]
    expected = np.sqrt(np.mean((bump[m] - bump[m].mean()) ** 2))
    # a sine is nearly orthogonal to a plane over the ellipse: the tilt fit removes little of it
    assert abs(tilt_aligned_rmse(bump + plane, m) - expected) < 0.1 * expected


def test_capture_errors_tilted_reconstruction():
    """A reconstruction that is the truth tilted by 5 deg about the x axis (a pitch): the paper's
    figure sees the tilt, the tilt-aligned figure does not."""
    t, xx, yy = _truth()
    start = (30, 40)
    d0 = t["depth"] - t["depth"][40, 30]
    tilt = np.tan(np.radians(5.0)) * (yy - 40) * PIXEL_MM
    est = (d0 + tilt).astype(np.float32)
    r = capture_errors(t, t["gradient"], est, start, margin_px=3)
    assert r.dep > 0.05
    assert r.dep_aligned > 0.05
    assert r.dep_tilt < 1e-6


def test_pitch_only_rmse_is_the_error_of_the_untilted_truth():
    """The floor of a pitch-blind method: the truth reconstructed exactly but without the pitch
    (what the tilted-reconstruction test builds) has exactly that offset-removed error."""
    t, xx, yy = _truth()
    tilt = np.tan(np.radians(5.0)) * (yy - 40) * PIXEL_MM
    d0 = t["depth"] - t["depth"][40, 30]
    r = capture_errors(t, t["gradient"], (d0 + tilt).astype(np.float32), (30, 40), margin_px=3)
    region = _erode(t["valid"], 3) & t["valid"]
    assert abs(pitch_only_rmse(region, 5.0, PIXEL_MM) - r.dep_aligned) < 1e-3 * r.dep_aligned
    assert pitch_only_rmse(region, -5.0, PIXEL_MM) == pitch_only_rmse(region, 5.0, PIXEL_MM)
    assert pitch_only_rmse(region, 0.0, PIXEL_MM) == 0.0
    # rows 0..99: sd 28.87 px; tan(5 deg) x 28.87 px x 0.05 mm/px = 0.1263 mm
    assert abs(pitch_only_rmse(np.ones((100, 7), bool), 5.0, 0.05) - 0.1263) < 1e-3
