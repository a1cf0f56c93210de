"""Shape from silhouette (paper Algorithm 1) and the monocular ellipse prior."""
import numpy as np

from finger3d.surface.silhouette import ellipse_prior, ellipse_view_depth, shape_from_silhouette
from finger3d.units import PIXEL_MM


def _three_views(h=400, w=480, x0=12.0):
    """Finger of per-row ellipses (a, b varying, centre depth varying), seen at 0 / +45 / -45 deg."""
    y = np.arange(h)
    t = np.clip((y - 40) / 120.0, 0, 1)                     # rounded tip over the first rows
    a = 7.5 * np.sqrt(1 - (1 - t) ** 2) + 1e-9 + 0.002 * y  # mm
    b = 0.8 * a
    c_x = np.full(h, 11.5)
    c_z = 0.5 + 0.003 * y
    a = np.where(y >= 40, a, np.nan)
    x = np.arange(w) * PIXEL_MM
    views = {al: ellipse_view_depth(x, a, b, c_x, c_z, al, x0) for al in (0.0, 45.0, -45.0)}
    return a, b, c_x, c_z, views


def test_sfs_recovers_ellipses_and_depth():
    a, b, c_x, c_z, views = _three_views()
    masks = {k: np.isfinite(v) for k, v in views.items()}
    shape = shape_from_silhouette(masks[0.0], masks[45.0], masks[-45.0])
    rows = np.isfinite(shape.a) & (np.arange(len(a)) > 120)
    # per-row ellipse parameters within about a pixel
    assert np.nanmax(np.abs(shape.a - a)[rows]) < 1.5 * PIXEL_MM
    assert np.nanmax(np.abs(shape.b - b)[rows]) < 3 * PIXEL_MM
    assert abs(shape.axis_x_mm - 12.0) < 2 * PIXEL_MM
    dz = (shape.c_z - c_z)[rows]
    assert np.nanstd(dz) < 2 * PIXEL_MM
    np.testing.assert_allclose(shape.theta_deg[rows], np.degrees(np.arctan(shape.b ** 2 / shape.a ** 2))[rows])
    for al, est in ((0.0, shape.depth_front), (45.0, shape.depth_right), (-45.0, shape.depth_left)):
        truth = views[al] - np.nanmin(views[al])
        both = np.isfinite(truth) & np.isfinite(est)
        assert both.sum() > 0.9 * np.isfinite(truth).sum()
        rmse = np.sqrt(np.mean((est - truth)[both] ** 2))
        assert rmse < 0.1, (al, rmse)   # mm


def test_ellipse_prior_front():
    a, b, c_x, c_z, views = _three_views()
    mask = np.isfinite(views[0.0])
    depth, grad = ellipse_prior(mask, depth_ratio=0.8)
    assert np.nanmin(depth) == 0.0 and np.isnan(depth[~mask]).all()
    row = 300
    cols = np.flatnonzero(mask[row])
    mid = cols[len(cols) // 2]
    # depth across a row is the ellipse of ratio 0.8: the rim is b = 0.8 a deeper than the middle
    assert abs((depth[row, cols[3]] - depth[row, mid]) - 0.8 * a[row] * (1 - np.sqrt(1 - ((cols[3] - mid) * PIXEL_MM / a[row]) ** 2))) < 0.15
    # analytic gx agrees with finite differences of the depth in the interior
    fd = np.gradient(depth.astype(float), axis=1)
    sel = mask[:, 2:-2] & mask[:, :-4] & mask[:, 4:]
    inner = np.zeros_like(mask)
    inner[:, 2:-2] = sel
    inner[:200] = False
    assert np.nanmedian(np.abs(grad[0] - fd)[inner]) < 1e-3


def _synthetic_three_views(finger: int):
    import cv2
    import pytest

    from surface_helpers import SAMPLES

    try:
        from finger3d.synth.truth import load_truth
    except ImportError:  # pragma: no cover
        pytest.skip("finger3d.synth missing")
    tr = {}
    for v in ("front", "right", "left"):
        p = SAMPLES / f"finger{finger:05d}_c0_{v}.npz"
        if not p.exists():
            pytest.skip(f"{p.name} missing")
        tr[v] = load_truth(p)
    h, w = tr["front"].mask.shape
    yaw = float(tr["front"].meta["pose"]["yaw_deg"])
    rot = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), -yaw, 1.0)
    masks = {v: cv2.warpAffine(tr[v].mask.astype(np.uint8), rot, (w, h), flags=cv2.INTER_NEAREST) > 0
             for v in tr}
    depths = {v: cv2.warpAffine(np.where(tr[v].mask, tr[v].depth, np.nan).astype(np.float32), rot, (w, h),
                                flags=cv2.INTER_LINEAR, borderValue=np.nan) for v in tr}
    mm_px = float(np.mean([tr[v].meta["mm_per_px_at_pad"] for v in tr]))
    return masks, depths, mm_px


def test_sfs_on_synthetic_three_views():
    """Depth RMSE vs the generator's truth (true silhouettes, yaw undone; orthographic model)."""
    import scipy.ndimage as ndi

    masks, depths, mm_px = _synthetic_three_views(0)
    shape = shape_from_silhouette(masks["front"], masks["right"], masks["left"], pixel_mm=mm_px)
    for v, est in (("front", shape.depth_front), ("right", shape.depth_right), ("left", shape.depth_left)):
        both = np.isfinite(depths[v]) & np.isfinite(est) & ndi.binary_erosion(masks[v], iterations=3)
        assert both.sum() > 0.8 * masks[v].sum()
        diff = (est - depths[v])[both]
        rmse = float(np.sqrt(np.mean((diff - np.median(diff)) ** 2)))
        assert rmse < 0.7, (v, rmse)   # measured 0.32 / 0.41 / 0.32 mm on finger 0
