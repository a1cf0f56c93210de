"""Shape-from-silhouette labels of the ds1 three-view captures (issue 19, item 1).

    python tools/ds1_sfs_labels.py --ds1 /work/shared/data/ds1 --out data-cache/sfs-ds1-full
    python tools/ds1_sfs_labels.py            # the shipped half-size copies (assets/real/ds1)

For every finger with views 0, 1, 2 (capture 1): registration of the three photos into the
common frame (finger3d.surface.multiview, the rig's ppi per view), per-row ellipses with the
rig's camera angles (``geometry.angles_deg`` of the rig profile, or --angles), each view's
surface smoothed by MLS. Writes ``<photo stem>.npz`` per view into --out:

- ``depth`` (H, W) float32 mm, ``gradient`` (2, H, W) float32 mm per common px, ``mask`` bool:
  the common frame (upright, ``pixel_mm`` mm per px);
- ``to_common`` (2, 3): the photo's input px -> common px; ``pixel_mm``; ``angle_deg``;
- ``depth_input``, ``gradient_input`` (mm per input px), ``mask_input``: the same label in
  the photo's own frame;

and ``consistency.json``: per finger, where two views label the same skin, the RMS of their
disagreement (mm) through the shared ellipses (checks the chain); the shape from the front and
side 1 against the front and side 2 (independent evidence, mm, raw and best plane removed); the
ridge-texture agreement of the front and each side through the shape (NCC and the residual
shift, mm). Prints the medians.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def ds1_captures(ds1: Path) -> dict[str, list[Path]]:
    """finger id ("1_1") -> the photos of views 0, 1, 2 of capture 1 (either ds1 layout)."""
    out: dict[str, list[Path]] = {}
    for p0 in sorted((ds1 / "raw").rglob("*_1_0.png")):
        finger = p0.stem[: -len("_1_0")]
        views = [p0.with_name(f"{finger}_1_{v}.png") for v in range(3)]
        if all(v.is_file() for v in views):
            out[finger] = views
    return out


def label_finger(paths: list[Path], rig, angles: list[float], mls_k: int = 225,
                 mls_epsilon: float = 5.0):
    """Registered views and the MultiviewShape of one finger."""
    from finger3d.io import read_image
    from finger3d.surface import multiview as MV

    ims = [read_image(p) for p in paths]
    views = [rig.view(k) for k in range(3)]
    ppis = [v.ppi_for(im.shape) for v, im in zip(views, ims)]
    tips = ["auto" if v.turned(im.shape) else v.tip_direction for v, im in zip(views, ims)]
    regs = MV.register_views(ims, ppis, tips, names=[v.name for v in views])
    return regs, MV.shape_from_views(regs, angles, mls_k=mls_k, mls_epsilon=mls_epsilon)


def measure_geometry(captures: dict[str, list], nominal_deg: float = 45.0) -> dict:
    """The rig geometry block from registered captures (finger -> registrations): the side
    cameras' signs and what the silhouettes say about their angles (see docs/real-photos.md)."""
    from finger3d.surface import multiview as MV

    cents, yaws = [], {k: [] for k in range(3)}
    for regs in captures.values():
        prof = MV.row_profiles(regs, smooth_rows_px=0.0)
        cents.append(prof.centre[:, prof.valid])
        for k, r in enumerate(regs):
            if r.input_shape[1] > r.input_shape[0]:          # photos in the rig's landscape layout
                yaws[k].append(((r.yaw_deg + 180.0) % 360.0) - 180.0)
    fit = MV.estimate_angles(cents)
    x = np.concatenate(cents, 1)
    ratio = float(np.sum(x[1] * x[2]) / np.sum(x[2] ** 2))
    per_finger = [float(np.sum(c[1] * c[2]) / np.sum(c[2] ** 2)) for c in cents]
    s1 = 1.0 if fit.angles_deg[1] > 0 else -1.0
    return {
        "angles_deg": {"front": 0.0, "side1": s1 * nominal_deg, "side2": -s1 * nominal_deg},
        "angles_source": (f"signs measured (silhouette centres, anatomy prior: towards the tip the "
                          f"cross-sections move away from the front camera); magnitude the nominal "
                          f"{nominal_deg:g} deg of the data notes and the paper, which the silhouettes "
                          "do not determine here (see plane_fit, centre_ratio)"),
        "axis": {"frame": "each photo's finger axis is the least-squares line of its silhouette "
                          "mid-points over the rows all three views see whole; rows registered at "
                          "the fingertip (orthographic cameras about the axis keep the axial coordinate)",
                 "yaw_deg_median": {str(k): float(np.median(v)) for k, v in yaws.items() if v},
                 "yaw_deg_range": {str(k): [float(np.min(v)), float(np.max(v))] for k, v in yaws.items() if v}},
        "plane_fit": {"angles_deg": [round(float(a), 2) for a in fit.angles_deg],
                      "singular_values_mm": [round(float(v), 2) for v in fit.singular_values],
                      "rms_mm": round(fit.rms_mm, 3), "rows": fit.rows,
                      "note": "centre vectors (m0, m1, m2) of every row; the third singular value is "
                              "not well apart from the second: the absolute angles are not identifiable"},
        "centre_ratio": {"sin_side1_over_sin_side2": round(ratio, 3),
                         "per_finger": [round(r, 2) for r in per_finger],
                         "note": "m1 = r m2 over all rows (c_x ~ 0): symmetric cameras give -1"},
        "fingers": len(captures),
    }


def consistency(regs, shape, angles) -> dict:
    """The label's own consistency figures of one finger (see the module docstring)."""
    from finger3d.surface import multiview as MV

    out: dict = {"cross_view_rms_mm": {}, "pair_rms_mm": {}, "pair_rms_plane_mm": {}, "texture": {}}
    for j, k in ((0, 1), (0, 2), (1, 2)):
        rms, n = MV.cross_view_residual(shape, j, k)
        out["cross_view_rms_mm"][f"{j}-{k}"] = rms
    for v in range(3):
        rms, rms_p, n = MV.pair_consistency(regs, angles, view=v)
        out["pair_rms_mm"][str(v)] = rms
        out["pair_rms_plane_mm"][str(v)] = rms_p
    for k in (1, 2):
        m = MV.texture_match(shape, k, 0)
        px = shape.registrations[0].pixel_mm
        out["texture"][f"{k}->0"] = {"ncc": m.ncc, "shift_mm": [m.shift_px[0] * px, m.shift_px[1] * px],
                                     "pixels": m.pixels}
    out["rows_mm"] = float(shape.rows.sum() * shape.registrations[0].pixel_mm)
    out["b_over_a"] = float(np.nanmedian(shape.b / shape.a))
    return out


def main(argv=None) -> int:
    from finger3d.rig import load_rig
    from finger3d.surface import multiview as MV

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ds1", type=Path, default=ROOT / "assets" / "real" / "ds1")
    ap.add_argument("--out", type=Path, default=None,
                    help="label folder (default data-cache/sfs-ds1-<full|half>)")
    ap.add_argument("--rig", default="ds1")
    ap.add_argument("--angles", default=None, help="camera angles of views 0,1,2 in deg "
                    "(default: the rig's geometry.angles_deg)")
    ap.add_argument("--no-consistency", action="store_true")
    ap.add_argument("--geometry", action="store_true",
                    help="measure the rig geometry from the silhouettes, print it and stop")
    ap.add_argument("--write-rig", type=Path, default=None,
                    help="with --geometry: write it as the \"geometry\" block of this rig JSON")
    args = ap.parse_args(argv)
    rig = load_rig(args.rig)
    if args.geometry:
        from finger3d.io import read_image

        caps = {}
        for finger, paths in ds1_captures(args.ds1).items():
            ims = [read_image(p) for p in paths]
            views = [rig.view(k) for k in range(3)]
            caps[finger] = MV.register_views(ims, [v.ppi_for(im.shape) for v, im in zip(views, ims)],
                                             ["auto" if v.turned(im.shape) else v.tip_direction
                                              for v, im in zip(views, ims)])
        geo = measure_geometry(caps)
        geo["command"] = "python tools/ds1_sfs_labels.py --geometry --ds1 " + str(args.ds1)
        print(json.dumps(geo, indent=1))
        if args.write_rig:
            data = json.loads(args.write_rig.read_text())
            data["geometry"] = geo
            args.write_rig.write_text(json.dumps(data, indent=2) + "\n")
        return 0
    if args.angles:
        angles = [float(a) for a in args.angles.split(",")]
    else:
        g = rig.geometry.get("angles_deg")
        if not g:
            ap.error(f"rig {rig.name!r} has no geometry.angles_deg: give --angles")
        angles = [float(g[v.name]) for v in rig.views]
    caps = ds1_captures(args.ds1)
    if not caps:
        ap.error(f"no three-view captures under {args.ds1 / 'raw'}")
    first = next(iter(caps.values()))[0]
    from finger3d.io import read_image
    full = max(read_image(first).shape) >= 1200
    out = args.out or ROOT / "data-cache" / f"sfs-ds1-{'full' if full else 'half'}"
    out.mkdir(parents=True, exist_ok=True)
    report: dict = {"ds1": str(args.ds1), "angles_deg": angles, "fingers": {}}
    t0 = time.perf_counter()
    for finger, paths in caps.items():
        regs, shape = label_finger(paths, rig, angles)
        for k, p in enumerate(paths):
            reg = regs[k]
            d_in, g_in, m_in = MV.label_in_frame(shape, k, None, reg.input_shape)
            np.savez_compressed(out / f"{p.stem}.npz", depth=shape.depth[k], gradient=shape.gradient[k],
                                mask=shape.mask[k], to_common=reg.to_common, pixel_mm=reg.pixel_mm,
                                angle_deg=angles[k], depth_input=d_in, gradient_input=g_in,
                                mask_input=m_in)
        if not args.no_consistency:
            report["fingers"][finger] = consistency(regs, shape, angles)
            c = report["fingers"][finger]
            print(f"{finger}: cross-view {c['cross_view_rms_mm']}, pairs "
                  f"{ {k: round(v, 3) for k, v in c['pair_rms_plane_mm'].items()} } (plane removed), "
                  f"texture {[round(t['ncc'], 3) for t in c['texture'].values()]}", file=sys.stderr)
    if report["fingers"]:
        f = report["fingers"].values()
        med = {
            "cross_view_rms_mm": {k: float(np.nanmedian([c["cross_view_rms_mm"][k] for c in f]))
                                  for k in ("0-1", "0-2", "1-2")},
            "pair_rms_mm": {k: float(np.nanmedian([c["pair_rms_mm"][k] for c in f])) for k in "012"},
            "pair_rms_plane_mm": {k: float(np.nanmedian([c["pair_rms_plane_mm"][k] for c in f]))
                                  for k in "012"},
            "texture_ncc": {k: float(np.nanmedian([c["texture"][k]["ncc"] for c in f])) for k in ("1->0", "2->0")},
        }
        report["median"] = med
        print(json.dumps(med, indent=1))
    (out / "consistency.json").write_text(json.dumps(report, indent=1))
    print(f"{len(caps)} fingers, labels in {out} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
