"""One synthetic finger end to end (shape, master print, views, contact prints) and its files.

``generate_finger(seed)`` draws a finger (shape + master print), then for each capture a new
pose jitter, lighting, optics and noise, and renders the requested views of a three-camera rig
(front, and the rig rotated about the finger axis by +-45 deg: "right" / "left") at one instant,
plus ``contact`` plain impressions. Everything is a function of ``seed`` only.

On disk (``write_finger``): ``<name>.png`` + ``<name>.npz`` (``truth.py``) per image, with
names ``finger00012_c0_front``, ``finger00012_contact0``, ``finger00012_master``, and a manifest
``manifest.csv`` with columns ``image,truth,finger,capture,view,kind``.
"""
from __future__ import annotations

import csv
import io
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..io import encode_png, write_bytes_atomic
from ..units import PRINT_PIXEL_MM, PRINT_PPI
from .camera import TIP_ANGLES_DEG, Camera, place_finger
from .contact import render_contact
from .master import GaborGrowth, MasterPrint, generate_master_print
from .render import MasterTexture, random_imaging, render_capture
from .shape import ArcLengthTables, FingerShape, random_finger_shape
from .truth import GroundTruth, truth_to_bytes

VIEW_ROLLS_DEG = {"front": 0.0, "right": 45.0, "left": -45.0}
MANIFEST_COLUMNS = ("image", "truth", "finger", "capture", "view", "kind")


@dataclass(frozen=True)
class SynthConfig:
    """Knobs of the generator (defaults give 800 x 600 photos, tip up, 600-900 ppi)."""

    image_shape: tuple[int, int] = (800, 600)      # rows, cols for a vertical finger
    tip_direction: str = "up"                      # "up" | "left" | "down" | "right"
    yaw_jitter_deg: float = 20.0                   # uniform +- around the tip direction
    pitch_sd_deg: float = 5.0
    roll_sd_deg: float = 4.0                       # finger roll jitter, shared by the views
    side_roll_deg: float = 45.0                    # rig angle of the side cameras
    side_cameras: str = "rig"                      # "rig": the side cameras turn about the rig's
                                                   # axis, so a pitched finger leans in their
                                                   # pictures (a real rig); "finger": about the
                                                   # finger's own pitched axis (before 24 Dec)
    ppi_range: tuple[float, float] = (600.0, 900.0)
    distance_range_mm: tuple[float, float] = (70.0, 120.0)
    contact_shape: tuple[int, int] = (480, 400)
    rolled_phi_deg: float = 105.0                  # master print mask: nail to nail
    texture_phi_deg: float = 125.0                 # ridges drawn up to here (then fade)
    crease_mm: float = 22.0                        # ridges end this far below the pad centre
    growth: GaborGrowth = field(default_factory=GaborGrowth)
    period_variation: float = 1.0                  # scale of the ridge period's variation (0: flat)
    imaging_profile: str = "default"               # render.IMAGING_PROFILES: "ds1" = ds1-like
                                                   # ridge contrast and sensor noise


@dataclass
class Capture:
    """One image (uint8) and its ground truth."""

    image: np.ndarray
    truth: GroundTruth


@dataclass
class FingerSample:
    """A synthetic finger: shape, master print, captures[k][view], contact impressions."""

    seed: int
    finger: int
    shape: FingerShape
    master: MasterPrint
    master_capture: Capture
    captures: list[dict[str, Capture]]
    contacts: list[Capture]


def finger_seed(dataset_seed: int, index: int) -> int:
    """Seed of finger ``index`` of a dataset: independent of the worker that makes it."""
    return int(np.random.SeedSequence([int(dataset_seed), int(index)]).generate_state(1)[0])


def _master_layout(shape: FingerShape, tables: ArcLengthTables, cfg: SynthConfig
                   ) -> tuple[tuple[int, int], tuple[float, float], np.ndarray]:
    """Master print size, pad-centre pixel and rolled-area mask from the finger's arc lengths."""
    tex_phi = np.deg2rad(cfg.texture_phi_deg)
    alpha_max = np.deg2rad(80.0)
    p_top = shape.cap_length * alpha_max
    p_bot = shape.pad_centre_p - cfg.crease_mm
    ps = np.linspace(p_bot, p_top, 200)
    u_edge, _ = tables.uv(ps, np.full_like(ps, tex_phi))
    u_max = float(np.max(np.abs(u_edge)))
    v_top = float(np.interp(p_top, tables.ps, tables.v))
    v_bot = float(np.interp(p_bot, tables.ps, tables.v))
    margin = 24
    w = int(np.ceil(2 * u_max / PRINT_PIXEL_MM)) + 2 * margin
    h = int(np.ceil((v_top - v_bot) / PRINT_PIXEL_MM)) + 2 * margin
    cx = (w - 1) / 2.0
    cy = margin + v_top / PRINT_PIXEL_MM
    # rolled-area mask: |u| <= u(p(v), rolled_phi), v within [v_bot, v_top]
    rows = np.arange(h)
    v_rows = (cy - rows) * PRINT_PIXEL_MM
    p_rows = tables.p_of_v(v_rows)
    u_lim, _ = tables.uv(p_rows, np.full_like(p_rows, np.deg2rad(cfg.rolled_phi_deg)))
    inside_v = (v_rows >= v_bot + 1.0) & (v_rows <= v_top - 0.5)
    u_cols = (cx - np.arange(w)) * PRINT_PIXEL_MM
    mask = (np.abs(u_cols)[None, :] <= np.abs(u_lim)[:, None]) & inside_v[:, None]
    return (h, w), (cx, cy), mask


def master_truth(master: MasterPrint, meta: dict) -> GroundTruth:
    """Truth of the master print itself: flat, uv = its own pixel grid."""
    h, w = master.shape
    m = master.mask
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    nan = np.float32(np.nan)
    z = np.where(m, 0.0, nan).astype(np.float32)
    t = GroundTruth(mask=m, depth=z, gradient=np.stack([z, z]),
                    orientation=np.where(m, master.orientation_deg, nan).astype(np.float32),
                    period=np.where(m, master.period_px, nan).astype(np.float32),
                    uv=np.stack([np.where(m, xx, nan), np.where(m, yy, nan)]).astype(np.float32),
                    normals=np.stack([z, z, np.where(m, -1.0, nan).astype(np.float32)]),
                    meta=dict(meta))
    t.meta.update({"kind": "master", "ppi": PRINT_PPI, "mm_per_px_at_pad": PRINT_PIXEL_MM,
                   "pattern": master.pattern, "mean_period_mm": master.mean_period_mm,
                   "centre_xy": list(master.centre_xy), "singularities": master.singularities,
                   "polarity": "dark"})
    return t


def generate_finger(seed: int, views=("front", "left", "right"), captures: int = 2,
                    contact: int = 1, config: SynthConfig = SynthConfig(),
                    finger: int = 0) -> FingerSample:
    """Generate one finger with ``captures`` x ``views`` photos and ``contact`` impressions."""
    if config.side_cameras not in ("rig", "finger"):
        raise ValueError(f"side_cameras must be 'rig' or 'finger', not {config.side_cameras!r}")
    for v in views:
        if v not in VIEW_ROLLS_DEG:
            raise ValueError(f"unknown view {v!r}; expected one of {tuple(VIEW_ROLLS_DEG)}")
    if config.tip_direction not in TIP_ANGLES_DEG:
        raise ValueError(f"unknown tip_direction {config.tip_direction!r}")
    ss = np.random.SeedSequence(int(seed))
    s_shape, s_master, s_caps, s_contact = ss.spawn(4)
    shape = random_finger_shape(np.random.default_rng(s_shape))
    tables = shape.arc_length_tables()
    (mh, mw), centre, mask = _master_layout(shape, tables, config)
    master = generate_master_print(np.random.default_rng(s_master), (mh, mw), centre, mask,
                                   growth=config.growth, period_variation=config.period_variation)
    texture = MasterTexture.from_master(master)
    base_meta = {"seed": int(seed), "finger": int(finger), "shape": asdict(shape),
                 "pattern": master.pattern, "mean_period_mm": master.mean_period_mm}
    master_cap = Capture(np.asarray(np.clip(master.image * 255 + 0.5, 0, 255), np.uint8),
                         master_truth(master, {**base_meta, "capture": None, "view": "master"}))

    rows, cols = config.image_shape
    if config.tip_direction in ("left", "right"):
        rows, cols = cols, rows
    caps: list[dict[str, Capture]] = []
    for k, s_cap in enumerate(s_caps.spawn(captures)):
        rng = np.random.default_rng(s_cap)
        distance = rng.uniform(*config.distance_range_mm)
        a_bottom, _ = shape.axes(np.array(shape.pad_centre_p - 25.0))
        fit_ppi = 0.85 * cols / (2 * float(a_bottom) * (distance + shape.half_depth) / distance) * 25.4
        ppi = rng.uniform(config.ppi_range[0], max(config.ppi_range[0], min(config.ppi_range[1], fit_ppi)))
        focal = ppi / 25.4 * distance
        camera = Camera(focal_px=float(focal), cx=(cols - 1) / 2.0, cy=(rows - 1) / 2.0,
                        width=cols, height=rows)
        yaw = float(rng.uniform(-config.yaw_jitter_deg, config.yaw_jitter_deg))
        pitch = float(np.clip(rng.normal(0, config.pitch_sd_deg), -12, 12))
        roll0 = float(rng.normal(0, config.roll_sd_deg))
        # pad centre a little below the image centre (the tip needs room), in the tip frame
        ang = np.deg2rad(TIP_ANGLES_DEG[config.tip_direction] + yaw)
        shift = 0.06 * rows + rng.normal(0, 0.03 * rows)
        target = (camera.cx + shift * np.sin(ang) + rng.normal(0, 0.04 * cols),
                  camera.cy + shift * np.cos(ang))
        axis_pt = np.array([0.0, shape.pad_centre_p, 0.0])
        a_pad, b_pad = shape.axes(np.array(shape.pad_centre_p))
        per_view: dict[str, Capture] = {}
        for view in views:
            turn = config.side_roll_deg / 45.0 * VIEW_ROLLS_DEG[view]
            pose = place_finger(camera, axis_pt, yaw, roll0 + turn, pitch, config.tip_direction,
                                target, distance + float(b_pad),
                                rig_deg=turn if config.side_cameras == "rig" else 0.0)
            imaging = random_imaging(rng, config.imaging_profile)
            meta = {**base_meta, "capture": k, "view": view, "distance_mm": float(distance)}
            image, truth = render_capture(shape, tables, texture, camera, pose, imaging, rng, meta)
            per_view[view] = Capture(image, truth)
        caps.append(per_view)
    contacts = []
    for k, s_c in enumerate(s_contact.spawn(contact)):
        image, truth = render_contact(master, np.random.default_rng(s_c), config.contact_shape,
                                      meta={**base_meta, "capture": k, "view": "contact"})
        contacts.append(Capture(image, truth))
    return FingerSample(seed=int(seed), finger=int(finger), shape=shape, master=master,
                        master_capture=master_cap, captures=caps, contacts=contacts)


# ------------------------------------------------------------------------------------ files

def finger_name(index: int) -> str:
    return f"finger{index:05d}"


def sample_items(sample: FingerSample) -> list[tuple[str, Capture, dict]]:
    """(file stem, capture, manifest fields) for every image of a sample."""
    stem = finger_name(sample.finger)
    items = [(f"{stem}_master", sample.master_capture,
              {"finger": sample.finger, "capture": "", "view": "master", "kind": "master"})]
    for k, views in enumerate(sample.captures):
        for view, cap in views.items():
            items.append((f"{stem}_c{k}_{view}", cap,
                          {"finger": sample.finger, "capture": k, "view": view, "kind": "contactless"}))
    for k, cap in enumerate(sample.contacts):
        items.append((f"{stem}_contact{k}", cap,
                      {"finger": sample.finger, "capture": k, "view": "contact", "kind": "contact"}))
    return items


def write_finger(sample: FingerSample, out_dir: str | Path, compresslevel: int | str = 6) -> list[dict]:
    """Write every image + truth of ``sample`` atomically; return its manifest rows.

    A marker ``.<finger>.done.json`` (holding the rows) is written last, so an interrupted run
    can tell finished fingers from unfinished ones.
    """
    out = Path(out_dir)
    rows = []
    for stem, cap, fields in sample_items(sample):
        dpi = cap.truth.meta.get("ppi_at_pad", cap.truth.meta.get("ppi", PRINT_PPI))
        write_bytes_atomic(out / f"{stem}.npz", truth_to_bytes(cap.truth, compresslevel))
        # zlib level 6: a set is written once and kept (the export's level 1 favours speed)
        write_bytes_atomic(out / f"{stem}.png", encode_png(cap.image, dpi=round(float(dpi)),
                                                           compress_level=6))
        rows.append({"image": f"{stem}.png", "truth": f"{stem}.npz", **fields})
    write_bytes_atomic(out / done_marker(sample.finger), json.dumps(rows).encode())
    return rows


def done_marker(index: int) -> str:
    return f".{finger_name(index)}.done.json"


def finished_rows(out_dir: str | Path, index: int) -> list[dict] | None:
    """Manifest rows of finger ``index`` if it was completely written, else None."""
    out = Path(out_dir)
    marker = out / done_marker(index)
    if not marker.exists():
        return None
    try:
        rows = json.loads(marker.read_text())
    except (OSError, ValueError):
        return None
    if all((out / r["image"]).exists() and (out / r["truth"]).exists() for r in rows):
        return rows
    return None


def write_manifest(out_dir: str | Path, rows: list[dict]) -> Path:
    """Write ``manifest.csv`` atomically (rows sorted by finger, kind, capture, view)."""
    buf = io.StringIO()
    wr = csv.DictWriter(buf, fieldnames=list(MANIFEST_COLUMNS), lineterminator="\n")
    wr.writeheader()
    for r in sorted(rows, key=lambda r: (int(r["finger"]), r["image"])):
        wr.writerow({k: r[k] for k in MANIFEST_COLUMNS})
    return write_bytes_atomic(Path(out_dir) / "manifest.csv", buf.getvalue().encode())


def read_manifest(path: str | Path) -> list[dict]:
    """Rows of a ``manifest.csv`` as dicts of strings."""
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))
