"""Capture-rig profiles: what a contactless rig's cameras know about the finger they photograph.

A rig profile is a small versioned JSON file (``assets/rigs/<name>.json`` for the bundled ones):

.. code-block:: json

    {"format": "finger3d-rig", "version": 1, "name": "ds1",
     "views": [{"name": "front", "index": 0, "input_ppi": 862.0, "roll_deg": 0.0,
                "tip_direction": "left", "image_size": [1280, 1024]}, ...],
     "view_pattern": "_(?P<view>\\\\d+)$", "calibration": {...}}

Per view: ``input_ppi`` (pixels per inch on the finger in photos of ``image_size`` = [width,
height] px), ``roll_deg`` (the camera's roll about the finger axis, deg, the rotate methods take
it; + = the camera sits to the finger's right as in the synthetic "right" view), and
``tip_direction`` (where the fingertip points in its photos; a photo turned a quarter turn from
``image_size`` reads its own). ``view_pattern`` (optional) is a
regular expression whose ``view`` group reads the view's name or index from a file stem.
An optional ``geometry`` block (kept as a dict, :attr:`Rig.geometry`) records the cameras'
angles about the finger axis (``angles_deg`` per view name) as measured by
``tools/ds1_sfs_labels.py --geometry`` (finger3d.surface.multiview).
An optional ``network`` block, ``{"weights": "gradnet-ds1.pt"}``, names the gradient network made
for this rig's photos: a bare file name is looked up in ``assets/weights/``, any other relative
path is taken from the profile's folder. The pipeline runs it for the rig's photos unless the
config names weights of its own (:meth:`Rig.config_for`).

A photo of another size with the same aspect ratio (or turned a quarter turn) is taken as
resized (its ppi scaled by the size ratio: the shipped half-size ds1 copies get half the ppi);
with another aspect ratio, as a crop (the ppi unchanged).

    rig = finger3d.load_rig("ds1")
    rec = finger3d.reconstruct("1_1_1_0.png", rig=rig, view="front")   # or view=0
"""
from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .config import ASSETS_DIR, PipelineConfig
from .errors import ConfigError, InputNotFoundError

__all__ = ["Rig", "RigView", "RIGS_DIR", "RIG_FORMAT", "RIG_VERSION", "load_rig", "bundled_rigs"]

RIGS_DIR = ASSETS_DIR / "rigs"
WEIGHTS_DIR = ASSETS_DIR / "weights"
RIG_FORMAT = "finger3d-rig"
RIG_VERSION = 1
TIP_DIRECTIONS = ("auto", "up", "down", "left", "right")
ASPECT_TOLERANCE = 0.01       # relative; closer aspect ratios count as a resized photo


@dataclass(frozen=True)
class RigView:
    """One camera of a rig. ``input_ppi``: px per inch on the finger in photos of
    ``image_size`` (width, height) px; ``roll_deg``: the camera's roll about the finger axis (deg,
    None = estimate from the shape); ``tip_direction``: where the fingertip points."""

    name: str
    index: int
    input_ppi: float
    roll_deg: float | None = 0.0
    tip_direction: str = "auto"
    image_size: tuple[int, int] | None = None
    ppi_interval: tuple[float, float] | None = None   # calibration's 95% bootstrap interval

    def turned(self, image_shape: tuple[int, int] | None) -> bool:
        """Whether a photo of ``image_shape`` (rows, cols) is turned a quarter turn from the
        rig's ``image_size`` (portrait where the rig writes landscape): its tip direction is
        then read from the photo, not taken from the profile."""
        if image_shape is None or self.image_size is None or self.image_size[0] == self.image_size[1]:
            return False
        return (image_shape[1] > image_shape[0]) != (self.image_size[0] > self.image_size[1])

    def ppi_for(self, image_shape: tuple[int, int] | None) -> float:
        """The ppi of a photo of ``image_shape`` (rows, cols): scaled by the size ratio when the
        photo is a resized copy (the aspect ratio of ``image_size``, or of it turned a quarter
        turn), else ``input_ppi`` (a crop)."""
        if image_shape is None or self.image_size is None:
            return float(self.input_ppi)
        long0, short0 = max(self.image_size), min(self.image_size)
        long, short = max(image_shape[:2]), min(image_shape[:2])
        if abs((long / short) / (long0 / short0) - 1.0) > ASPECT_TOLERANCE:
            return float(self.input_ppi)
        return float(self.input_ppi) * long / long0


@dataclass(frozen=True)
class Rig:
    """A capture rig: named views with their physical scale, roll and tip direction."""

    name: str
    views: tuple[RigView, ...]
    view_pattern: str | None = None
    calibration: dict[str, Any] = field(default_factory=dict, compare=False)
    source: str | None = None
    # the cameras' geometry about the finger axis, as measured (finger3d.surface.multiview;
    # e.g. "angles_deg" per view name); {} when not known
    geometry: dict[str, Any] = field(default_factory=dict, compare=False)
    # the gradient network made for this rig's photos (absolute path); None = the shipped one
    network_weights: Path | None = None

    @property
    def view_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.views)

    def view(self, key: str | int | None = None, filename: str | Path | None = None) -> RigView:
        """The view named ``key`` (a name, or an index as int or digits); None reads it from
        ``filename`` with ``view_pattern``, or takes the only view of a one-camera rig."""
        if key is None and filename is not None and self.view_pattern:
            m = re.search(self.view_pattern, Path(filename).stem)
            if m:
                key = m.group("view")
        if key is None:
            if len(self.views) == 1:
                return self.views[0]
            raise ConfigError(f"rig {self.name!r} has views {', '.join(self.view_names)}: say which "
                              "one the photo is from (--view NAME or view=...)")
        for v in self.views:
            if str(key) == v.name or (str(key).isdigit() and int(key) == v.index):
                return v
        raise ConfigError(f"rig {self.name!r} has no view {key!r} (views: "
                          f"{', '.join(f'{v.name} ({v.index})' for v in self.views)})")

    def config_for(self, view: RigView, config: PipelineConfig | None = None,
                   image_shape: tuple[int, int] | None = None) -> PipelineConfig:
        """``config`` with the view's physical scale, tip direction and roll filled in, and the
        rig's network when it names one (a roll, tip or weights already set in ``config`` is
        kept)."""
        config = config or PipelineConfig()
        if self.network_weights is not None and config.network.weights is None:
            config = dataclasses.replace(
                config, network=dataclasses.replace(config.network, weights=self.network_weights))
        pre = dataclasses.replace(config.preprocess, input_ppi=view.ppi_for(image_shape))
        if pre.tip_direction == "auto" and view.tip_direction != "auto" and not view.turned(image_shape):
            pre = dataclasses.replace(pre, tip_direction=view.tip_direction)
        unw = config.unwarp
        if unw.roll_deg is None and view.roll_deg is not None:
            unw = dataclasses.replace(unw, roll_deg=float(view.roll_deg))
        return dataclasses.replace(config, preprocess=pre, unwarp=unw)

    def to_dict(self) -> dict[str, Any]:
        views = []
        for v in self.views:
            d = {"name": v.name, "index": v.index, "input_ppi": round(float(v.input_ppi), 2),
                 "roll_deg": v.roll_deg, "tip_direction": v.tip_direction}
            if v.image_size is not None:
                d["image_size"] = list(v.image_size)
            if v.ppi_interval is not None:
                d["ppi_interval"] = [round(float(x), 2) for x in v.ppi_interval]
            views.append(d)
        out: dict[str, Any] = {"format": RIG_FORMAT, "version": RIG_VERSION, "name": self.name,
                               "views": views}
        if self.view_pattern:
            out["view_pattern"] = self.view_pattern
        if self.calibration:
            out["calibration"] = self.calibration
        if self.geometry:
            out["geometry"] = self.geometry
        if self.network_weights is not None:
            w = self.network_weights
            out["network"] = {"weights": w.name if w.parent == WEIGHTS_DIR else str(w)}
        return out

    def save(self, path: str | Path) -> Path:
        """Write the profile as JSON (atomically)."""
        from .io import atomic_path

        with atomic_path(path) as tmp:
            Path(tmp).write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return Path(path)


def bundled_rigs() -> tuple[str, ...]:
    """Names of the rig profiles shipped in ``assets/rigs``."""
    return tuple(sorted(p.stem for p in RIGS_DIR.glob("*.json")))


def _view_from(d: dict, k: int, where: str) -> RigView:
    try:
        size = d.get("image_size")
        interval = d.get("ppi_interval")
        v = RigView(name=str(d["name"]), index=int(d.get("index", k)),
                    input_ppi=float(d["input_ppi"]),
                    roll_deg=None if d.get("roll_deg") is None else float(d["roll_deg"]),
                    tip_direction=str(d.get("tip_direction", "auto")),
                    image_size=None if size is None else (int(size[0]), int(size[1])),
                    ppi_interval=None if interval is None else (float(interval[0]), float(interval[1])))
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ConfigError(f"{where}: view {k} is malformed ({type(exc).__name__}: {exc}); each view "
                          "needs a name and an input_ppi") from None
    if not 25.0 <= v.input_ppi <= 20000.0:
        raise ConfigError(f"{where}: view {v.name!r} has input_ppi {v.input_ppi:g}, outside 25-20000")
    if v.tip_direction not in TIP_DIRECTIONS:
        raise ConfigError(f"{where}: view {v.name!r} has tip_direction {v.tip_direction!r} "
                          f"(choose from {', '.join(TIP_DIRECTIONS)})")
    return v


def rig_from_dict(data: Any, where: str = "<rig>") -> Rig:
    """A :class:`Rig` from the parsed JSON of a profile (ConfigError naming ``where`` if bad)."""
    if not isinstance(data, dict) or data.get("format") != RIG_FORMAT:
        raise ConfigError(f"{where}: not a finger3d rig profile (expected \"format\": \"{RIG_FORMAT}\")")
    if int(data.get("version", 0)) > RIG_VERSION:
        raise ConfigError(f"{where}: rig profile version {data.get('version')} is newer than this "
                          f"finger3d reads ({RIG_VERSION})")
    views = data.get("views")
    if not isinstance(views, list) or not views:
        raise ConfigError(f"{where}: a rig profile needs a non-empty list of views")
    parsed = tuple(_view_from(d if isinstance(d, dict) else {}, k, where) for k, d in enumerate(views))
    if len({v.name for v in parsed}) != len(parsed) or len({v.index for v in parsed}) != len(parsed):
        raise ConfigError(f"{where}: view names and indices must be unique")
    pattern = data.get("view_pattern")
    if pattern is not None:
        try:
            if "view" not in re.compile(pattern).groupindex:
                raise re.error("no (?P<view>...) group")
        except re.error as exc:
            raise ConfigError(f"{where}: bad view_pattern ({exc})") from None
    geometry = data.get("geometry") or {}
    if not isinstance(geometry, dict):
        raise ConfigError(f"{where}: \"geometry\" must be an object")
    return Rig(str(data.get("name", Path(where).stem)), parsed, pattern,
               dict(data.get("calibration") or {}), where, dict(geometry),
               _network_weights(data.get("network"), where))


def _network_weights(block: Any, where: str) -> Path | None:
    """The weights file a profile's ``network`` block names (see the module docstring), checked
    to exist; None without the block."""
    if block is None:
        return None
    if not isinstance(block, dict) or not isinstance(block.get("weights"), str) or not block["weights"]:
        raise ConfigError(f"{where}: \"network\" must be an object with a \"weights\" file name")
    name = Path(block["weights"])
    if name.is_absolute():
        path = name
    elif len(name.parts) == 1:
        path = WEIGHTS_DIR / name
    else:
        path = (Path(where).parent / name).resolve()
    if not path.is_file():
        raise ConfigError(f"{where}: the rig's network weights {path} do not exist")
    return path


def load_rig(name_or_path: str | Path | Rig) -> Rig:
    """A rig profile by bundled name ("ds1") or by the path of its JSON file."""
    if isinstance(name_or_path, Rig):
        return name_or_path
    text = str(name_or_path)
    path = Path(text)
    if not path.suffix and not path.exists():
        path = RIGS_DIR / f"{text}.json"
        if not path.exists():
            raise InputNotFoundError(f"no rig profile named {text!r} (bundled: "
                                     f"{', '.join(bundled_rigs()) or 'none'}; or give a JSON file)",
                                     text)
    if not path.is_file():
        raise InputNotFoundError("rig profile not found", path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the rig profile ({type(exc).__name__}: {exc})") from None
    return rig_from_dict(data, str(path))
