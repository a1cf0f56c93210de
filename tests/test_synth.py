"""The synthetic generator's truth is self-consistent and its physical cue is there.

One finger (three views, one capture, one contact print) is generated once per module.
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from finger3d.synth import SynthConfig, generate_finger, load_truth
from finger3d.synth.camera import Camera, Pose
from finger3d.synth.dataset import write_finger, finger_seed
from finger3d.synth.truth import truth_to_bytes

SEED = 12345


@pytest.fixture(scope="module")
def sample():
    cv2.setNumThreads(1)
    return generate_finger(SEED, views=("front", "left", "right"), captures=1, contact=1)


def _pose(meta: dict) -> Pose:
    p = meta["pose"]
    return Pose(p["yaw_deg"], p["roll_deg"], p["pitch_deg"], p["tip_direction"], tuple(p["translation"]),
                p.get("rig_deg", 0.0))


def _camera(meta: dict) -> Camera:
    return Camera(**meta["camera"])


def test_shapes_dtypes_and_conventions(sample):
    cap = sample.captures[0]["front"]
    t = cap.truth
    assert cap.image.dtype == np.uint8 and cap.image.shape == (800, 600)
    assert t.mask.dtype == bool and 0.2 < t.mask.mean() < 0.7
    for name, arr in [("depth", t.depth), ("orientation", t.orientation), ("period", t.period)]:
        assert arr.dtype == np.float32 and arr.shape == (800, 600), name
        assert np.isnan(arr[~t.mask]).all() and np.isfinite(arr[t.mask]).all(), name
    assert t.gradient.shape == (2, 800, 600) and t.uv.shape == (2, 800, 600)
    assert t.normals.shape == (3, 800, 600)
    assert np.nanmin(t.depth) == 0.0 and np.nanmax(t.depth) > 3.0
    assert np.nanmin(t.orientation) >= 0.0 and np.nanmax(t.orientation) < 180.0
    assert np.all(t.normals[2][t.mask] < 0)  # visible normals face the camera
    assert 600.0 * 0.9 < t.meta["ppi_at_pad"] < 900.0 * 1.1
    # the finger is brighter than the background (threshold segmentation works)
    assert np.median(cap.image[t.mask]) > np.median(cap.image[~t.mask]) + 30


def test_gradient_is_the_derivative_of_depth(sample):
    for view in ("front", "left", "right"):
        t = sample.captures[0][view].truth
        inner = cv2.erode(t.mask.astype(np.uint8), np.ones((7, 7), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
        d = t.depth.astype(np.float64)
        fd_x = (np.roll(d, -1, 1) - np.roll(d, 1, 1)) / 2.0
        fd_y = (np.roll(d, -1, 0) - np.roll(d, 1, 0)) / 2.0
        err = np.hypot(fd_x - t.gradient[0], fd_y - t.gradient[1])[inner]
        mag = np.hypot(t.gradient[0], t.gradient[1])[inner]
        assert np.median(err) < 2e-4, view            # mm per px
        assert np.percentile(err / np.maximum(mag, 1e-3), 99) < 0.02, view


def test_same_skin_point_has_same_uv_in_two_views(sample):
    front = sample.captures[0]["front"].truth
    for other in ("left", "right"):
        side = sample.captures[0][other].truth
        cam_f, cam_s = _camera(front.meta), _camera(side.meta)
        pose_f, pose_s = _pose(front.meta), _pose(side.meta)
        yy, xx = np.nonzero(front.mask)
        pick = np.random.default_rng(0).choice(yy.size, 4000, replace=False)
        yy, xx = yy[pick], xx[pick]
        z = front.depth[yy, xx] + front.meta["depth_offset_mm"]
        pts_c = cam_f.rays(xx.astype(float), yy.astype(float)) * z
        pts_s = pose_s.to_camera(pose_f.to_finger(pts_c))
        px = cam_s.project(pts_s)
        xi, yi = np.rint(px).astype(int)
        inside = (xi > 2) & (yi > 2) & (xi < cam_s.width - 3) & (yi < cam_s.height - 3)
        xi, yi, pts_s, px, sel = xi[inside], yi[inside], pts_s[:, inside], px[:, inside], np.nonzero(inside)[0]
        inner = cv2.erode(side.mask.astype(np.uint8), np.ones((5, 5), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
        depth_s = side.depth[yi, xi] + side.meta["depth_offset_mm"]
        visible = inner[yi, xi] & (np.abs(depth_s - pts_s[2]) < 0.05)
        assert visible.sum() > 1000, other
        # uv of the side view at the projected (fractional) position, bilinear
        uv_s = np.stack([cv2.remap(side.uv[c], px[0][visible].astype(np.float32)[None],
                                   px[1][visible].astype(np.float32)[None], cv2.INTER_LINEAR)[0]
                         for c in range(2)])
        uv_f = front.uv[:, yy[sel[visible]], xx[sel[visible]]]
        err = np.hypot(*(uv_s - uv_f))
        assert np.median(err) < 0.05, other           # master px (0.05 px = 2.5 um)
        assert np.percentile(err, 99) < 0.3, other


def _local_period(image: np.ndarray, cx: int, cy: int, half: int = 32) -> float:
    """Local Fourier estimate of the ridge period (px) in a window centred at (cx, cy)."""
    try:
        from finger3d.ridges import mean_ridge_period
    except ImportError:  # pragma: no cover - the preprocessing engineer's module
        mean_ridge_period = None
    win = image[cy - half:cy + half, cx - half:cx + half].astype(np.float32) / 255.0
    if mean_ridge_period is not None:
        return float(mean_ridge_period(win, None))
    win = (win - win.mean()) * np.outer(np.hanning(2 * half), np.hanning(2 * half))
    spec = np.abs(np.fft.fftshift(np.fft.fft2(win, s=(256, 256)))) ** 2
    fy, fx = np.meshgrid(np.fft.fftshift(np.fft.fftfreq(256)), np.fft.fftshift(np.fft.fftfreq(256)),
                         indexing="ij")
    r = np.hypot(fx, fy)
    spec[(r < 1 / 30) | (r > 1 / 3)] = 0
    return float(1.0 / r.flat[np.argmax(spec)])


def _most_frontal_pixel(truth) -> tuple[int, int]:
    """(x, y) of the mask pixel, at least 60 px inside, whose normal faces the camera most."""
    inner = cv2.erode(truth.mask.astype(np.uint8), np.ones((121, 121), np.uint8),
                      borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    cos = np.where(inner, -truth.normals[2], -np.inf)
    y, x = np.unravel_index(np.argmax(cos), cos.shape)
    return int(x), int(y)


def test_rendered_period_matches_true_period_at_pad_centre(sample):
    """The ridge period measured on the photo (classical local Fourier estimate) agrees with
    the true image-space period within 10% where the surface faces the camera."""
    for view in ("front", "left", "right"):
        cap = sample.captures[0][view]
        t = cap.truth
        cx, cy = _most_frontal_pixel(t)
        true = float(np.nanmedian(t.period[cy - 32:cy + 32, cx - 32:cx + 32]))
        measured = _local_period(cap.image, cx, cy)
        assert abs(measured - true) / true < 0.10, (view, measured, true)


def test_true_period_falls_toward_the_border(sample):
    """Ridges compress where the surface slants away: binned by the slant cosine |n_z|, the
    median true period falls monotonically (both views' foreshortening and perspective)."""
    for view in ("front", "left"):
        t = sample.captures[0][view].truth
        m = t.mask
        cos = -t.normals[2]
        centre = np.nanmedian(t.period[m & (cos > 0.97)])
        edges = [0.97, 0.9, 0.7, 0.5, 0.3, 0.0]
        med = [np.nanmedian(t.period[m & (cos <= hi) & (cos > lo)]) / centre
               for hi, lo in zip(edges[:-1], edges[1:])]
        assert all(a > b for a, b in zip(med[:-1], med[1:])), (view, med)
        assert med[2] < 0.92 and med[-1] < 0.6, (view, med)
        assert np.corrcoef(t.period[m] / centre, cos[m])[0, 1] > 0.5


def test_truth_roundtrip_and_determinism(sample, tmp_path):
    cap = sample.captures[0]["front"]
    data = truth_to_bytes(cap.truth)
    assert data == truth_to_bytes(cap.truth)
    path = tmp_path / "x.npz"
    path.write_bytes(data)
    back = load_truth(path)
    assert np.array_equal(back.mask, cap.truth.mask)
    for key in ("depth", "gradient", "uv"):
        a, b = getattr(back, key), getattr(cap.truth, key)
        assert a.dtype == np.float32
        np.testing.assert_allclose(a[..., cap.truth.mask], b[..., cap.truth.mask], rtol=2e-5, atol=1e-6)
    assert back.meta["view"] == "front" and back.meta["seed"] == SEED


def test_same_seed_same_bytes_different_seed_different(tmp_path):
    cfg = SynthConfig()
    a = generate_finger(7, views=("front",), captures=1, contact=1, config=cfg)
    b = generate_finger(7, views=("front",), captures=1, contact=1, config=cfg)
    c = generate_finger(8, views=("front",), captures=1, contact=1, config=cfg)
    ra = write_finger(a, tmp_path / "a")
    write_finger(b, tmp_path / "b")
    write_finger(c, tmp_path / "c")
    for row in ra:
        for key in ("image", "truth"):
            assert (tmp_path / "a" / row[key]).read_bytes() == (tmp_path / "b" / row[key]).read_bytes()
    assert not np.array_equal(a.master.image, c.master.image)
    assert not np.array_equal(a.captures[0]["front"].image, c.captures[0]["front"].image)
    assert finger_seed(0, 1) != finger_seed(0, 2) and finger_seed(0, 1) == finger_seed(0, 1)


def test_true_orientation_matches_the_rendered_ridges(sample):
    """The classical structure-tensor orientation of the photo agrees with the true one (deg,
    CCW on screen from +x) on the camera-facing part of every view."""
    from finger3d.ridges import orientation_field

    for view in ("front", "left", "right"):
        cap = sample.captures[0][view]
        t = cap.truth
        est = orientation_field(cap.image.astype(np.float32) / 255.0, t.mask, 1.0, 8.0)
        sel = t.mask & (-t.normals[2] > 0.8)
        diff = np.abs((est[sel] - t.orientation[sel] + 90.0) % 180.0 - 90.0)
        assert np.median(diff) < 5.0, (view, np.median(diff))
        assert np.percentile(diff, 90) < 15.0, (view, np.percentile(diff, 90))


def test_side_cameras_turn_about_the_rig_axis_whatever_the_pitch():
    """A rig's side camera sits ``rig_deg`` round the rig's axis from the front camera: the turn
    from the front camera's pose to its pose keeps the rig's axis (the front's upright finger
    axis) fixed, by the rig angle, whatever the pitch. Turning with the finger instead (rig_deg
    0, the generator before 24 Dec) keeps the pitched finger's axis fixed. Without pitch both
    are the same pose."""
    yaw, pitch, roll0, turn = 7.0, -9.0, 3.0, 45.0
    front = Pose(yaw, roll0, pitch, "up", (0.0, 0.0, 0.0))
    rig = Pose(yaw, roll0 + turn, pitch, "up", (0.0, 0.0, 0.0), rig_deg=turn)
    along = Pose(yaw, roll0 + turn, pitch, "up", (0.0, 0.0, 0.0))
    rig_axis = Pose(yaw, 0.0, 0.0, "up", (0.0, 0.0, 0.0)).rotation @ np.array([0.0, 1.0, 0.0])
    finger_axis = front.rotation @ np.array([0.0, 1.0, 0.0])
    rel = rig.rotation @ front.rotation.T
    assert np.allclose(rel @ rig_axis, rig_axis)
    assert np.degrees(np.arccos((np.trace(rel) - 1) / 2)) == pytest.approx(turn)
    rel_along = along.rotation @ front.rotation.T
    assert np.allclose(rel_along @ finger_axis, finger_axis)
    assert not np.allclose(rel_along @ rig_axis, rig_axis, atol=1e-2)
    flat = dict(yaw_deg=yaw, roll_deg=roll0 + turn, pitch_deg=0.0, tip_direction="up",
                translation=(0.0, 0.0, 0.0))
    assert np.allclose(Pose(**flat, rig_deg=turn).rotation, Pose(**flat).rotation)


def test_generated_side_views_record_their_rig_angle(sample):
    rig = {v: sample.captures[0][v].truth.meta["pose"]["rig_deg"] for v in ("front", "left", "right")}
    assert rig == {"front": 0.0, "left": -45.0, "right": 45.0}
    with pytest.raises(ValueError, match="side_cameras"):
        generate_finger(SEED, views=("front",), captures=1, contact=0,
                        config=SynthConfig(side_cameras="tripod"))
