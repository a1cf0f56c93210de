"""The whole method behind one call: ``reconstruct(image_or_path, config) -> Reconstruction``.

Stages (paper section 3), each written once in its own module and only *called* here:

1. ``load``        – :func:`finger3d.io.load_image` (any dtype / path -> float32 grey [0, 1])
2. ``preprocess``  – :func:`finger3d.preprocess.preprocess` (segmentation, CLAHE, scale, yaw)
3. ``network``     – :class:`finger3d.network.infer.GradientEstimator` (orientation, period,
   gradient in the preprocessed frame)
4. ``integration`` – :func:`finger3d.surface.integrate.integrate` (depth, mm)
5. ``unwarp:<method>`` – :func:`finger3d.unwarp.unwarp`, computed lazily on request and cached

All maps of a :class:`Reconstruction` live in the *preprocessed* frame (upright, mean ridge
period 10 px, 0.05 mm per pixel, see :mod:`finger3d.units`); ``rec.to_input(map_)`` sends any
of them back to the input photo. ``rec.rerun(new_config)`` re-runs only the stages downstream of
the first stage whose configuration changed.

Example::

    import finger3d
    rec = finger3d.reconstruct("finger.png")
    print(rec.depth.shape, rec.timings)
    print_500ppi = rec.unwarp("ellipsoidal").image

Every failure a user can cause raises a :class:`finger3d.errors.Finger3DError` subclass with a
one-line message naming the file; an unexpected failure inside a stage is re-raised as
:class:`~finger3d.errors.ProcessingError` (the original exception is chained).
"""
from __future__ import annotations

import dataclasses
import os
import threading
import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from .config import ASSETS_DIR, IntegrationConfig, NetworkConfig, PipelineConfig, UnwarpConfig
from .errors import Finger3DError, NoFingerError, ProcessingError
from .io import decode_image, load_image
from .units import NETWORK_RIDGE_PERIOD_PX, PIXEL_MM

DEFAULT_WEIGHTS = ASSETS_DIR / "weights" / "gradnet.pt"
UNWARP_METHODS = ("raw", "ellipsoidal", "cylindrical", "nonparametric", "rotate", "rotate+unwarp")
STAGES = ("load", "preprocess", "finger_check", "network", "integration")  # unwarps are "unwarp:<method>"

# Guards against inputs with no finger (checked before and after preprocessing).
MIN_GREY_RANGE = 0.04        # p99 - p1 of the input grey levels; below it the image is blank
MIN_MASK_FRACTION = 0.02     # finger mask / preprocessed frame area
MIN_MASK_PIXELS = 48 * 48    # preprocessed px (0.05 mm): a finger holds far more than 2.4x2.4 mm
# ridge evidence (weak ridges warn, no ridges refuse): finger3d.quality


# --------------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------------
@dataclass
class Reconstruction:
    """Everything one photo gives, in the preprocessed frame (0.05 mm per pixel).

    Attributes
    ----------
    input_image : float32 (H, W) grey [0, 1], the photo as loaded (input frame)
    prep : the :class:`finger3d.preprocess.Preprocessed` record (image, mask, grey, transform…)
    network : the :class:`finger3d.network.infer.NetworkOutput` (orientation, period, gradient)
    integration : the :class:`finger3d.surface.integrate.Integration` (depth mm, start_xy)
    config : the :class:`PipelineConfig` that produced this result
    source : the input path as given, or None for an array
    timings : seconds per stage (``load``, ``preprocess``, ``network``, ``integration``,
        ``unwarp:<method>`` once computed); stages reused by :meth:`rerun` keep the time they
        took when they ran, and are listed in ``reused``
    cpu_seconds : CPU seconds per stage (the whole process, all threads: on a busy machine the
        wall-clock ``timings`` grow, these much less)
    """

    input_image: np.ndarray
    prep: Any
    network: Any
    integration: Any
    config: PipelineConfig
    source: str | None = None
    timings: dict[str, float] = field(default_factory=dict)
    reused: tuple[str, ...] = ()
    cpu_seconds: dict[str, float] = field(default_factory=dict)
    _unwarps: dict[str, Any] = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)
    _method_locks: dict[str, threading.Lock] = field(default_factory=dict, repr=False, compare=False)
    _mesh: Any = field(default=None, repr=False, compare=False)
    rig_view: str | None = None

    @property
    def scale_source(self) -> str:
        """Where the physical scale came from: "rig <name>, view <view>", "ppi", "fixed scale"
        or "ridge period" (the period rule: expect ``units.PERIOD_RULE_SCALE_ERROR``)."""
        return self.rig_view or self.prep.scale_source

    @property
    def input_ppi(self) -> float:
        """px per inch on the finger in the photo (given, or implied by the period rule)."""
        return self.prep.input_ppi

    @property
    def ridge_period_mm(self) -> float:
        """Mean ridge period of the central disk, mm (a measurement when the scale is known)."""
        return self.prep.ridge_period_mm

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_lock", None)  # locks do not pickle (Dask, process pools)
        state["_method_locks"] = {}
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    # ---- maps (preprocessed frame) --------------------------------------------------------
    @property
    def preprocessed(self) -> np.ndarray:
        """Enhanced image, float32 [0, 1], preprocessed frame (network and unwarp input)."""
        return self.prep.image

    @property
    def grey(self) -> np.ndarray:
        """Un-enhanced grey image, float32 [0, 1], preprocessed frame (mesh texture)."""
        return self.prep.grey

    @property
    def mask(self) -> np.ndarray:
        """Finger mask, bool, preprocessed frame."""
        return self.prep.mask

    @property
    def orientation(self) -> np.ndarray:
        """Ridge orientation, deg in [0, 180) from +x, CCW as seen on screen; NaN outside."""
        return self.network.orientation

    @property
    def period(self) -> np.ndarray:
        """Ridge period, preprocessed px; NaN outside the mask."""
        return self.network.period

    @property
    def gradient(self) -> np.ndarray:
        """(gx, gy) = d depth / dx, d depth / dy, float32 (2, H, W), mm per preprocessed px."""
        return self.network.gradient

    @property
    def depth(self) -> np.ndarray:
        """Depth, float32 mm, + away from the camera, 0 at ``start_xy``, NaN outside."""
        return self.integration.depth

    @property
    def start_xy(self) -> tuple[float, float]:
        """Integration start point, (x, y) preprocessed px: depth 0 there and the unwarps'
        origin (``IntegrationConfig.start``)."""
        return tuple(self.integration.start_xy)

    @property
    def quality(self):
        """The :class:`finger3d.quality.FingerQuality` of the photo's ridges (``score`` 0-1,
        ``weak``, one-line ``warning``), measured by the finger check."""
        return getattr(self.prep, "quality", None)

    @property
    def transform(self) -> np.ndarray:
        """2x3 float64 affine, input (x, y, 1) -> preprocessed (x, y) (scale, yaw, crop)."""
        return self.prep.transform

    @property
    def input_shape(self) -> tuple[int, int]:
        """(rows, cols) of the input photo."""
        return tuple(self.input_image.shape[:2])

    @property
    def pixel_mm(self) -> float:
        """Size of one preprocessed pixel, mm (0.05)."""
        return PIXEL_MM

    @property
    def total_seconds(self) -> float:
        """Sum of all recorded stage timings, s."""
        return float(sum(self.timings.values()))

    # ---- derived products -----------------------------------------------------------------
    def to_input(self, map_: np.ndarray) -> np.ndarray:
        """Resample a preprocessed-frame map ((H, W) or (C, H, W)) into the input frame.

        Pixels of the input that fall outside the preprocessed frame are NaN.
        """
        from .preprocess import to_input

        return to_input(map_, self.transform, self.input_shape)

    def unwarp(self, method: str = "ellipsoidal"):
        """The unwarped 500 ppi print for ``method`` (computed on first request, then cached).

        Returns the :class:`finger3d.unwarp.UnwarpResult` (``image``, ``mask``, forward ``u``,
        ``v`` and backward ``map_x``, ``map_y``). Methods: raw, ellipsoidal, cylindrical,
        nonparametric, rotate, rotate+unwarp.
        """
        method = check_unwarp_method(method)
        with self._lock:  # one lock per method: a slow method does not block the others
            if method in self._unwarps:
                return self._unwarps[method]
            lock = self._method_locks.setdefault(method, threading.Lock())
        with lock:
            if method not in self._unwarps:
                with guarded_stage(f"unwarp:{method}", self.source, self.timings, self.cpu_seconds):
                    from .unwarp import unwarp

                    self._unwarps[method] = unwarp(
                        self.prep.image, self.gradient, self.mask, method, self.config.unwarp,
                        depth=self.depth, start=self.start_xy)
            return self._unwarps[method]

    @property
    def unwarped_methods(self) -> tuple[str, ...]:
        """Methods already computed (and cached)."""
        return tuple(self._unwarps)

    def mesh(self, texture: np.ndarray | None = None):
        """The surface as a ``trimesh.Trimesh`` in mm, vertex-coloured with the (grey) photo.

        ``texture`` (preprocessed frame) defaults to the un-enhanced grey image; that default
        mesh is built once and a copy returned on each call.
        """
        from .surface.mesh import depth_to_mesh

        if texture is None and self._mesh is not None:
            return self._mesh.copy()
        with guarded_stage("mesh", self.source, None):
            mesh = depth_to_mesh(self.depth, self.mask,
                                 texture=self.grey if texture is None else texture,
                                 pixel_mm=PIXEL_MM)
        if texture is None:
            self._mesh = mesh
            return mesh.copy()
        return mesh

    def to_pyvista(self, scalars: dict[str, np.ndarray] | None = None):
        """The surface as a ``pyvista.PolyData`` in mm (point data ``depth_mm``, ``photo`` and
        any preprocessed-frame ``scalars``), for notebooks; needs the ``render`` extra
        (:func:`finger3d.render.to_pyvista`)."""
        from .render import to_pyvista

        return to_pyvista(self, scalars)

    # ---- re-running after a config change -------------------------------------------------
    def rerun(self, config: PipelineConfig) -> "Reconstruction":
        """A new result for ``config``, re-running only what the change affects.

        preprocess changed -> everything; network -> network, integration, unwarps;
        integration -> integration and unwarps; unwarp -> unwarps only (cleared, lazy);
        nothing changed -> a copy sharing every stage and the unwarp cache.
        """
        first = first_changed_stage(self.config, config)
        if first == "preprocess":
            rec = _run(self.input_image, config, self.source, load_seconds=self.timings.get("load", 0.0))
            if config.preprocess.input_ppi == self.config.preprocess.input_ppi:
                rec.rig_view = self.rig_view
            return rec
        timings = {k: v for k, v in self.timings.items() if not k.startswith("unwarp:")}
        cpu = {k: v for k, v in self.cpu_seconds.items() if not k.startswith("unwarp:")}
        network, integration = self.network, self.integration
        reused = ["load", "preprocess", "finger_check"]
        if first == "network":
            network = _run_network(self.prep, config.network, self.source, timings, cpu)
        else:
            reused.append("network")
        if first in ("network", "integration"):
            integration = _run_integration(self.prep, network, config.integration, self.source,
                                           timings, cpu)
        else:
            reused.append("integration")
        rec = Reconstruction(self.input_image, self.prep, network, integration, config, self.source,
                             timings, tuple(reused), cpu_seconds=cpu, rig_view=self.rig_view)
        if first is None:  # identical config: the unwarps are still valid
            rec._unwarps = dict(self._unwarps)
            rec.timings.update({k: v for k, v in self.timings.items() if k.startswith("unwarp:")})
            rec.cpu_seconds.update({k: v for k, v in self.cpu_seconds.items() if k.startswith("unwarp:")})
        return rec


def first_changed_stage(old: PipelineConfig, new: PipelineConfig) -> str | None:
    """The first pipeline stage whose config differs: preprocess, network, integration, unwarp.

    The network's thread count does not change its output, so it does not count as a change.
    """
    for name in ("preprocess", "network", "integration", "unwarp"):
        a, b = getattr(old, name), getattr(new, name)
        if name == "network":
            a, b = dataclasses.replace(a, threads=1), dataclasses.replace(b, threads=1)
        if a != b:
            return name
    return None


def check_unwarp_method(method: str) -> str:
    """Validate an unwarp method name (raises ConfigError listing the valid ones)."""
    from .errors import ConfigError

    if method not in UNWARP_METHODS:
        raise ConfigError(f"unknown unwarp method {method!r}; choose from {', '.join(UNWARP_METHODS)}")
    return method


# --------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------
def reconstruct(image_or_path, config: PipelineConfig | None = None, *, rig=None,
                view: str | int | None = None) -> Reconstruction:
    """Reconstruct the 3D finger from one contactless photo.

    Parameters
    ----------
    image_or_path : a path (PNG, JPEG, BMP, TIFF), encoded image ``bytes``, or an array
        (grey (H, W) or colour (H, W, 3|4), uint8 / uint16 / float in [0, 1])
    config : :class:`PipelineConfig` (default: all defaults, shipped weights)
    rig : a :class:`finger3d.rig.Rig`, a bundled rig's name ("ds1") or a profile's path: the
        photo's physical scale, tip direction and roll come from the rig's ``view``
    view : the rig's view, by name or index (None: read from the file name with the rig's
        ``view_pattern``, or the only view of a one-camera rig)

    Without a rig, ``config.preprocess.input_ppi`` (when set) gives the scale, else the period
    rule (the central disk's ridge period scaled to that of 500 ppi contact prints).

    Returns
    -------
    Reconstruction with preprocessed image, mask, orientation, period, gradient and depth
    (preprocessed frame) and per-stage timings; unwarps are computed on request.
    """
    config = PipelineConfig() if config is None else config
    t0 = time.perf_counter()
    limit = config.preprocess.max_megapixels
    if isinstance(image_or_path, (bytes, bytearray, memoryview)):
        image, name = decode_image(bytes(image_or_path), "<bytes>", limit), "<bytes>"
    else:
        image, name = load_image(image_or_path, limit)
    rig_view = None
    if rig is not None:
        from .rig import load_rig

        rig = load_rig(rig)
        chosen = rig.view(view, filename=name if name not in (None, "<bytes>", "<array>") else None)
        config = rig.config_for(chosen, config, image.shape[:2])
        rig_view = f"rig {rig.name}, view {chosen.name}"
    elif view is not None:
        from .errors import ConfigError

        raise ConfigError(f"view={view!r} needs a rig (rig='ds1' or a profile's path)")
    rec = _run(image, config, name, load_seconds=time.perf_counter() - t0)
    rec.rig_view = rig_view
    return rec


def _run(image: np.ndarray, config: PipelineConfig, name: str | None, load_seconds: float) -> Reconstruction:
    timings, cpu = {"load": float(load_seconds)}, {}
    check_not_blank(image, name)
    prep = _run_preprocess(image, config, name, timings, cpu)
    network = _run_network(prep, config.network, name, timings, cpu)
    integration = _run_integration(prep, network, config.integration, name, timings, cpu)
    return Reconstruction(image, prep, network, integration, config, name, timings, cpu_seconds=cpu)


def _run_preprocess(image: np.ndarray, config: PipelineConfig, name: str | None, timings: dict,
                    cpu: dict | None = None):
    with guarded_stage("preprocess", name, timings, cpu):
        from .preprocess import preprocess

        prep = preprocess(image, config.preprocess)
    with guarded_stage("finger_check", name, timings, cpu):
        prep.quality = check_finger(prep.image, prep.mask, name,
                                    prep.input_ridge_period_px * prep.scale, prep.quality,
                                    int(np.count_nonzero(prep.input_mask)))
    return prep


def _run_network(prep, config: NetworkConfig, name: str | None, timings: dict,
                 cpu: dict | None = None):
    from .network.frame import network_frame_factor, predict_in_network_frame

    estimator = get_estimator(config)
    with guarded_stage("network", name, timings, cpu):
        factor = network_frame_factor(prep.input_ridge_period_px * prep.scale, config.input_period_px)
        period = prep.input_ridge_period_px * prep.scale * factor   # in the frame it sees
        period = period if np.isfinite(period) and period > 0 else NETWORK_RIDGE_PERIOD_PX
        out = predict_in_network_frame(estimator, prep.image, prep.mask, factor,
                                       config.ridge_share_floor, period)
        # pin the NaN-outside-the-mask convention whatever the network returns there
        masked = {attr: _nan_outside(getattr(out, attr), prep.mask)
                  for attr in ("orientation", "period", "gradient")
                  if getattr(out, attr) is not None}  # the "plain" variant has no ori/period
        if dataclasses.is_dataclass(out):
            out = dataclasses.replace(out, **masked)
        else:
            for attr, arr in masked.items():
                setattr(out, attr, arr)
    return out


def _nan_outside(arr: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """float32 (H, W) or (C, H, W) map with NaN outside ``mask`` (in place when ``arr`` already
    is float32: the estimator's fresh output, no copy)."""
    out = np.asarray(arr, dtype=np.float32)
    if not out.flags.writeable:
        out = out.copy()
    np.copyto(out, np.float32(np.nan), where=~mask)
    return out


def _run_integration(prep, network, config: IntegrationConfig, name: str | None, timings: dict,
                     cpu: dict | None = None):
    with guarded_stage("integration", name, timings, cpu):
        from .surface.integrate import integrate_config

        return integrate_config(network.gradient[0], network.gradient[1], prep.mask, config)


@contextmanager
def guarded_stage(stage: str, name: str | None, timings: dict | None,
           cpu: dict | None = None) -> Iterator[None]:
    """Time a stage into ``timings[stage]`` (wall s) and ``cpu[stage]`` (CPU s of the whole
    process, all threads); turn unexpected errors into ProcessingError naming the file."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        yield
    except Finger3DError as err:
        if err.path is None and name is not None:  # stages see arrays: name the file here
            err.path = str(name)
            err.args = (f"{name}: {err.args[0]}",) + tuple(err.args[1:])
        raise
    except MemoryError:
        raise ProcessingError(f"{stage}: out of memory", name) from None
    except Exception as exc:  # noqa: BLE001 - a stage bug must not crash a batch of thousands
        msg = " ".join(str(exc).split())[:200]
        raise ProcessingError(f"{stage} failed: {type(exc).__name__}: {msg}", name) from exc
    finally:
        if timings is not None:
            timings[stage] = time.perf_counter() - t0
        if cpu is not None:
            cpu[stage] = time.process_time() - c0


# --------------------------------------------------------------------------------------------
# No-finger guards
# --------------------------------------------------------------------------------------------
def check_not_blank(image: np.ndarray, name: str | None) -> None:
    """Raise NoFingerError for an image of (nearly) one grey level (all black, all white…)."""
    lo, hi = np.percentile(image[::2, ::2], [1, 99])
    if hi - lo < MIN_GREY_RANGE:
        level = float(np.median(image))
        kind = "all black" if level < 0.1 else "all white" if level > 0.9 else "uniform grey"
        raise NoFingerError(f"no finger: the image is blank ({kind}, grey levels {lo:.3f}-{hi:.3f})", name)


def check_finger(image: np.ndarray, mask: np.ndarray, name: str | None, period_px: float = float("nan"),
                 quality=None, input_area: int = 0):
    """The :class:`finger3d.quality.FingerQuality` of a preprocessed finger (``quality`` when the
    preprocessing already measured it, else measured here at ``period_px``).

    ``input_area``: the region's size in the input photo, px: a region large there but small
    here is a finger that the period rule mis-scaled (weak, not refused).
    Raises NoFingerError for a segmented region too small to be a finger or an image with no
    ridge pattern (blank, noise, text, a ramp, a plain disk); weak ridges are not refused: a
    :class:`finger3d.quality.WeakRidgesWarning` is issued and the figure returned.
    """
    from .quality import WeakRidgesWarning, assess_ridges

    area = int(np.count_nonzero(mask))
    if max(area, int(input_area)) < MIN_MASK_PIXELS or area < MIN_MASK_FRACTION * mask.size:
        raise NoFingerError(f"no finger found (segmented region of {area} px is too small)", name)
    q = quality if quality is not None else assess_ridges(image, mask, period_px)
    if not q.finger:
        raise NoFingerError(f"no fingerprint ridge pattern found: {q.reason}", name)
    if q.weak:
        warnings.warn(f"{name}: {q.warning}" if name else q.warning, WeakRidgesWarning, stacklevel=2)
    return q


# --------------------------------------------------------------------------------------------
# Weights cache (per process, keyed by the weights file; thread-safe)
# --------------------------------------------------------------------------------------------
_ESTIMATORS: dict[tuple, Any] = {}
_ESTIMATORS_LOCK = threading.Lock()


def weights_path(config: NetworkConfig) -> Path:
    """The weights file a network config uses (the shipped one when ``config.weights`` is None)."""
    return Path(config.weights) if config.weights is not None else DEFAULT_WEIGHTS


def get_estimator(config: NetworkConfig):
    """A loaded :class:`GradientEstimator` for ``config``, shared per weights file and content.

    The key includes the file's size and modification time, so a replaced file is reloaded.
    Missing or corrupt weights raise WeightsError naming the file.
    """
    from .network.infer import GradientEstimator

    path = weights_path(config).resolve()
    try:
        st = os.stat(path)
        stamp = (st.st_size, st.st_mtime_ns)
    except OSError:
        stamp = None  # let the estimator raise its WeightsError naming the file
    key = (str(path), stamp, int(config.threads), bool(config.refine), str(config.runtime))
    with _ESTIMATORS_LOCK:
        est = _ESTIMATORS.get(key)
        if est is None:
            est = _make_estimator(GradientEstimator, path, config)
            _ESTIMATORS[key] = est
    return est


def _make_estimator(cls, path: Path, config: NetworkConfig):
    from .errors import WeightsError

    try:
        return cls(weights_path=path, threads=config.threads, refine=config.refine,
                   runtime=config.runtime)
    except Finger3DError:
        raise
    except Exception as exc:  # noqa: BLE001 - torch raises assorted errors on a bad file
        raise WeightsError(f"cannot load network weights ({type(exc).__name__})", path) from exc


def clear_estimator_cache() -> None:
    """Forget loaded networks (frees their memory)."""
    with _ESTIMATORS_LOCK:
        _ESTIMATORS.clear()
