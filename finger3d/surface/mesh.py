"""Triangle mesh of a depth map (mm), vertex-coloured with a texture, and its PLY / GLB bytes.

``depth_to_mesh`` gives a ``trimesh.Trimesh``; ``mesh_arrays`` the same vertices, faces and
colours as numpy arrays; ``ply_bytes`` and ``glb_bytes`` write them in one vectorised pass each
(binary little-endian PLY with float32 x y z and uchar RGBA, the layout trimesh writes; glTF 2.0
binary with POSITION, COLOR_0 and uint32 indices), without building a trimesh object.
"""
from __future__ import annotations

import json
import struct

import numpy as np

from ..units import PIXEL_MM


def mesh_arrays(depth: np.ndarray, mask: np.ndarray, texture: np.ndarray | None = None,
                pixel_mm: float = PIXEL_MM
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(vertices float64 (N, 3) mm, faces int64 (M, 3), colours uint8 (N, 4) RGBA or None) of
    the surface: see :func:`depth_to_mesh`."""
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
    return vertices, faces, colours


def depth_to_mesh(depth: np.ndarray, mask: np.ndarray, texture: np.ndarray | None = None,
                  pixel_mm: float = PIXEL_MM):
    """``trimesh.Trimesh`` of the surface, one vertex per mask pixel.

    Vertices (mm, camera frame): (x * pixel_mm, y * pixel_mm, depth), x = col, y = row, depth
    +away from the camera. Faces: two triangles per 2x2 pixel block fully inside the mask, one
    where exactly three corners are inside (smooth border); wound so normals face the camera (-z).
    texture: (H, W) grey in [0, 1] (or uint8), or (H, W, 3) RGB; vertex colours RGBA uint8.
    """
    import trimesh

    vertices, faces, colours = mesh_arrays(depth, mask, texture, pixel_mm)
    return trimesh.Trimesh(vertices=vertices, faces=faces, vertex_colors=colours, process=False)


def ply_bytes(vertices: np.ndarray, faces: np.ndarray, colours: np.ndarray | None = None) -> bytes:
    """Binary little-endian PLY: float32 x y z (+ uchar red green blue alpha), faces as
    ``list uchar int vertex_indices`` (three each)."""
    v = np.asarray(vertices)
    f = np.asarray(faces)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    props = ["property float x", "property float y", "property float z"]
    if colours is not None:
        fields += [("rgba", "u1", (4,))]
        props += [f"property uchar {c}" for c in ("red", "green", "blue", "alpha")]
    vert = np.empty(len(v), dtype=fields)
    vert["x"], vert["y"], vert["z"] = v[:, 0], v[:, 1], v[:, 2]
    if colours is not None:
        vert["rgba"] = np.asarray(colours, np.uint8)[:, :4]
    face = np.empty(len(f), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    face["n"] = 3
    face["idx"] = f
    header = "\n".join(["ply", "format binary_little_endian 1.0", "comment finger3d",
                        f"element vertex {len(v)}", *props, f"element face {len(f)}",
                        "property list uchar int vertex_indices", "end_header"]) + "\n"
    return header.encode("ascii") + vert.tobytes() + face.tobytes()


def _pad4(data: bytes, fill: bytes = b"\0") -> bytes:
    return data + fill * (-len(data) % 4)


def glb_bytes(vertices: np.ndarray, faces: np.ndarray, colours: np.ndarray | None = None) -> bytes:
    """glTF 2.0 binary (GLB) of one triangle mesh: POSITION float32 (mm, as given), COLOR_0
    normalised uint8 RGBA (when ``colours``), uint32 indices; one node, one scene."""
    pos = np.ascontiguousarray(vertices, "<f4")
    idx = np.ascontiguousarray(faces, "<u4").ravel()
    chunks = [idx.tobytes(), pos.tobytes()]
    accessors = [
        {"bufferView": 0, "componentType": 5125, "count": int(idx.size), "type": "SCALAR",
         "min": [int(idx.min())] if idx.size else [0], "max": [int(idx.max())] if idx.size else [0]},
        {"bufferView": 1, "componentType": 5126, "count": int(len(pos)), "type": "VEC3",
         "min": pos.min(0).tolist() if len(pos) else [0.0] * 3,
         "max": pos.max(0).tolist() if len(pos) else [0.0] * 3},
    ]
    attributes = {"POSITION": 1}
    if colours is not None:
        col = np.ascontiguousarray(np.asarray(colours, np.uint8)[:, :4])
        chunks.append(col.tobytes())
        accessors.append({"bufferView": 2, "componentType": 5121, "normalized": True,
                          "count": int(len(col)), "type": "VEC4"})
        attributes["COLOR_0"] = 2
    views, offset = [], 0
    for data in chunks:
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(data)})
        offset += len(data) + (-len(data) % 4)
    binary = b"".join(_pad4(c) for c in chunks)
    gltf = {"asset": {"version": "2.0", "generator": "finger3d"}, "scene": 0,
            "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0, "name": "finger"}],
            "meshes": [{"name": "finger", "primitives": [{"attributes": attributes,
                                                          "indices": 0, "mode": 4}]}],
            "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": len(binary)}]}
    js = _pad4(json.dumps(gltf, separators=(",", ":")).encode(), b" ")
    total = 12 + 8 + len(js) + 8 + len(binary)
    return b"".join([struct.pack("<III", 0x46546C67, 2, total),
                     struct.pack("<II", len(js), 0x4E4F534A), js,
                     struct.pack("<II", len(binary), 0x004E4942), binary])
