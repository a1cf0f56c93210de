"""Triangle mesh of a depth map (mm), vertex-coloured with a texture."""
from __future__ import annotations

import numpy as np

from ..units import PIXEL_MM


def depth_to_mesh(depth: np.ndarray, mask: np.ndarray, texture: np.ndarray | None = None,
                  pixel_mm: float = PIXEL_MM):
    """``trimesh.Trimesh`` of the surface, one vertex per mask pixel.

    Vertices (mm, camera frame): (x * pixel_mm, y * pixel_mm, depth), x = col, y = row, depth
    +away from the camera. Faces: two triangles per 2x2 pixel block fully inside the mask, one
    where exactly three corners are inside (smooth border); wound so normals face the camera (-z).
    texture: (H, W) grey in [0, 1] (or uint8), or (H, W, 3) RGB; vertex colours RGBA uint8.
    """
    import trimesh

    mask = np.asarray(mask, bool) & np.isfinite(depth)
    h, w = mask.shape
    index = np.full((h, w), -1, dtype=np.int64)
    n = int(mask.sum())
    index[mask] = np.arange(n)
    ys, xs = np.nonzero(mask)
    vertices = np.stack([xs * pixel_mm, ys * pixel_mm, depth[ys, xs]], 1).astype(np.float64)
    a = index[:-1, :-1]   # (x, y)
    b = index[:-1, 1:]    # (x+1, y)
    c = index[1:, :-1]    # (x, y+1)
    d = index[1:, 1:]     # (x+1, y+1)
    ia, ib, ic, id_ = a >= 0, b >= 0, c >= 0, d >= 0
    full = ia & ib & ic & id_
    tris = [
        np.stack([a[full], c[full], b[full]], 1),        # upper-left triangle
        np.stack([b[full], c[full], d[full]], 1),        # lower-right triangle
    ]
    three = (ia.astype(int) + ib + ic + id_) == 3
    for sel, (p, q, r) in (((~ia) & three, (b, c, d)), ((~ib) & three, (a, c, d)),
                           ((~ic) & three, (a, d, b)), ((~id_) & three, (a, c, b))):
        tris.append(np.stack([p[sel], q[sel], r[sel]], 1))
    faces = np.concatenate(tris, 0)
    colours = None
    if texture is not None:
        tex = np.asarray(texture)
        if tex.dtype != np.uint8:
            tex = (np.clip(np.nan_to_num(tex.astype(np.float64)), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
        rgb = tex[ys, xs]
        if rgb.ndim == 1:
            rgb = np.repeat(rgb[:, None], 3, 1)
        colours = np.concatenate([rgb[:, :3], np.full((n, 1), 255, np.uint8)], 1)
    return trimesh.Trimesh(vertices=vertices, faces=faces, vertex_colors=colours, process=False)
