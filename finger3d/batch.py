"""Many photos through the pipeline in parallel with Dask (``finger3d batch``).

- Local processes by default (``distributed.LocalCluster(n_workers=N, threads_per_worker=1,
  processes=True)``), or any ``distributed`` scheduler address for a cluster.
- Each image gets its own output folder ``OUT/<relative path without suffix>/`` written by
  :func:`finger3d.export.export_reconstruction` (atomic files, done marker last).
- Resumable: images whose folder holds the done marker are skipped; temporary files left by a
  killed run are removed at the start.
- One bad image never stops the batch: its reason goes to ``OUT/errors.jsonl`` (one JSON line
  per failed image, rewritten atomically as failures arrive) and the run's summary to
  ``OUT/batch.json``.
"""
from __future__ import annotations

import logging
import os
import resource
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterable

from .config import PipelineConfig
from .errors import ConfigError, Finger3DError, InputNotFoundError, ProcessingError
from .export import ERRORS_NAME, ExportOptions, error_record, is_done, write_errors
from .io import IMAGE_SUFFIXES, check_writable_dir, write_json_atomic

SUMMARY_NAME = "batch.json"
#: exit status of ``finger3d batch`` when at least one image failed (the others were written)
SOME_FAILED_EXIT = 10


@dataclass(frozen=True)
class BatchItem:
    """One input image and the folder its outputs go to."""

    source: Path
    dest: Path
    views: tuple[str, ...] | None = None   # a multi-view capture: its photos in the rig's order


@dataclass
class BatchSummary:
    """What a batch did. ``seconds`` is wall time of the processing (cluster start excluded)."""

    total: int = 0
    ok: int = 0
    skipped: int = 0
    failed: int = 0
    seconds: float = 0.0
    startup_seconds: float = 0.0
    workers: int = 0
    errors: list[dict[str, Any]] = field(default_factory=list)
    peak_rss_mb: dict[str, float] = field(default_factory=dict)  # worker pid -> peak RSS, MB
    cpu_seconds: float = 0.0  # CPU seconds of the workers on the processed images, summed

    @property
    def images_per_second(self) -> float:
        """Throughput over the processed (not skipped) images."""
        done = self.ok + self.failed
        return done / self.seconds if self.seconds > 0 else 0.0


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------
def list_inputs(input_dir_or_list: str | Path, out_dir: str | Path) -> list[BatchItem]:
    """The images of a folder (recursive) or of a list file (one path per line, ``#`` comments,
    relative paths taken from the list's folder), each with its output folder under ``out_dir``.
    """
    src = Path(input_dir_or_list)
    out = Path(out_dir)
    if not src.exists():
        raise InputNotFoundError("no such input folder or list file", src)
    if src.is_dir():
        paths = sorted(p for p in src.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
                       and not _inside(p, out))
        root = src
    else:
        try:
            lines = src.read_text().splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise InputNotFoundError(f"cannot read the image list ({type(exc).__name__})", src) from None
        paths = []
        for line in lines:
            line = line.strip()
            if line and not line.startswith("#"):
                p = Path(line)
                paths.append(p if p.is_absolute() else src.parent / p)
        root = Path(os.path.commonpath([str(p.parent.resolve()) for p in paths])) if paths else src.parent
    if not paths:
        raise InputNotFoundError("no images found (PNG, JPEG, BMP, TIFF)", src)
    items, used = [], set()
    for p in paths:
        try:
            rel = p.resolve().relative_to(root.resolve())
        except ValueError:
            rel = Path(p.name)
        name = rel.with_suffix("")
        if name in used:  # a.png and a.jpg side by side
            name = rel.with_name(rel.name.replace(".", "_"))
        used.add(name)
        items.append(BatchItem(p, out / name))
    return items


def list_captures(input_dir: str | Path, out_dir: str | Path, rig) -> list[BatchItem]:
    """The multi-view captures of a folder (recursive): photos grouped by their file name less the
    rig's view part (``view_pattern``), one output folder per capture; a capture lacking a view
    is still listed (its processing fails naming the view)."""
    import re

    from .rig import load_rig

    rig = load_rig(rig)
    if not rig.view_pattern:
        raise ConfigError(f"rig {rig.name!r} has no view_pattern: cannot group photos into captures")
    groups: dict[Path, dict[str, Path]] = {}
    for it in list_inputs(input_dir, out_dir):
        m = re.search(rig.view_pattern, it.source.stem)
        if not m:
            continue
        try:
            name = rig.view(m.group("view")).name
        except ConfigError:
            continue
        dest = it.dest.with_name(it.source.stem[:m.start()] + it.source.stem[m.end():])
        groups.setdefault(dest, {})[name] = it.source
    if not groups:
        raise InputNotFoundError(f"no photos named like rig {rig.name!r}'s views", input_dir)
    return [BatchItem(next(iter(v.values())), dest,
                      tuple(str(v.get(n, "")) for n in rig.view_names)) for dest, v in sorted(groups.items())]


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
        return True
    except (ValueError, OSError):
        return False


def remove_stale_temporaries(out_dir: Path) -> int:
    """Delete temporary files (``.<name>.<random>.part<suffix>``) a killed run left behind."""
    n = 0
    for p in out_dir.rglob(".*.part*"):
        if p.is_file():
            try:
                p.unlink()
                n += 1
            except OSError:
                pass
    return n


# --------------------------------------------------------------------------------------------
# The task (runs in a worker process)
# --------------------------------------------------------------------------------------------
_THREADS_LIMITED = False


def limit_threads() -> None:
    """One thread per worker for OpenCV and torch (Dask gives each worker one core)."""
    global _THREADS_LIMITED
    if _THREADS_LIMITED:
        return
    import cv2

    cv2.setNumThreads(1)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    _THREADS_LIMITED = True


def process_item(item: BatchItem, config: PipelineConfig, options: ExportOptions,
                 rig=None, view: str | None = None) -> dict[str, Any]:
    """Reconstruct and export one image; never raises (a failure is returned as a record).
    ``rig`` / ``view``: as for :func:`finger3d.reconstruct` (view None: from the file name)."""
    from .commands.run import process_image

    limit_threads()
    t0, c0 = time.perf_counter(), time.process_time()
    result: dict[str, Any] = {"image": str(item.source), "dest": str(item.dest)}
    if is_done(item.dest):
        result["status"] = "skipped"
    else:
        try:
            if item.views is not None:   # a multi-view capture: fused
                from .fusion_export import process_capture

                process_capture(item.views, item.dest, options, rig)
            else:
                process_image(item.source, item.dest, config, options, rig=rig, view=view)
            result["status"] = "ok"
        except Finger3DError as err:
            result.update(status="failed", error=error_record(str(item.source), err))
        except Exception as exc:  # noqa: BLE001 - one bad image never stops the batch
            err = ProcessingError(f"unexpected {type(exc).__name__}: {exc}", item.source)
            result.update(status="failed", error=error_record(str(item.source), err))
    result["seconds"] = time.perf_counter() - t0
    result["cpu_seconds"] = time.process_time() - c0
    result["pid"] = os.getpid()
    result["peak_rss_mb"] = peak_rss_mb()
    return result


def peak_rss_mb() -> float:
    """This process's own peak resident memory, MB.

    Linux's ``VmHWM`` (the high-water mark of this address space) rather than ``ru_maxrss``:
    after fork + exec, as Dask's nanny starts its workers, ``ru_maxrss`` still carries the
    parent's peak, so every worker would report the size of whatever process launched it."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0  # kB -> MB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KB on Linux


def warm_up(config: PipelineConfig, options: ExportOptions) -> None:
    """Load what every image needs once per worker (network weights, NBIS extractors), so that
    the first image is not charged for it and throughput is measured at steady state."""
    limit_threads()
    from .pipeline import get_estimator

    get_estimator(config.network)
    if options.minutiae or options.nfiq2:
        try:
            from .evaluation import matching

            matching._extractor(False)
            if options.nfiq2:
                matching._extractor(True)
        except Exception:  # noqa: BLE001 - only a warm-up: the image task reports real errors
            pass


# --------------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------------
def run_batch(items: Iterable[BatchItem], out_dir: str | Path, config: PipelineConfig | None = None,
              options: ExportOptions = ExportOptions(), workers: int = 2, scheduler: str | None = None,
              progress: bool = True, on_result: Callable[[dict], None] | None = None,
              rig=None, view: str | None = None) -> BatchSummary:
    """Process ``items`` with Dask; write ``errors.jsonl`` and ``batch.json`` in ``out_dir``.

    Workers are warmed up (weights, NBIS) before the clock of ``summary.seconds`` starts; the
    cluster start and warm-up are ``summary.startup_seconds``.

    ``workers`` local worker processes (one thread each) unless ``scheduler`` names a running
    ``distributed`` scheduler (then its workers are used). ``workers=0`` runs in this process
    without Dask (debugging). The network runs with one torch thread per worker. ``rig`` (a
    :class:`finger3d.rig.Rig`) gives each photo its view's scale (``view``, or read from each
    file name with the rig's ``view_pattern``).
    """
    from tqdm import tqdm

    config = PipelineConfig() if config is None else config
    config = replace(config, network=replace(config.network, threads=1))
    out = check_writable_dir(out_dir)
    from .pipeline import get_estimator

    get_estimator(config.network)  # bad weights stop the batch once, before any image
    remove_stale_temporaries(out)
    items = list(items)
    summary = BatchSummary(total=len(items))
    todo = []
    for it in items:
        if is_done(it.dest):
            summary.skipped += 1
        else:
            todo.append(it)
    errors_path = out / ERRORS_NAME
    if errors_path.exists():
        errors_path.unlink()  # this run's failures only (finished images are never re-listed)

    bar = tqdm(total=len(items), initial=summary.skipped, unit="img", disable=not progress,
               dynamic_ncols=True, desc="finger3d batch")

    def collect(res: dict) -> None:
        status = res.get("status")
        if status == "ok":
            summary.ok += 1
        elif status == "skipped":
            summary.skipped += 1
        else:
            summary.failed += 1
            summary.errors.append(res["error"])
            write_errors(out, summary.errors)
        summary.cpu_seconds += float(res.get("cpu_seconds", 0.0))
        pid = str(res.get("pid"))
        summary.peak_rss_mb[pid] = max(summary.peak_rss_mb.get(pid, 0.0), res.get("peak_rss_mb", 0.0))
        bar.update(1)
        bar.set_postfix(ok=summary.ok, failed=summary.failed, refresh=False)
        if on_result is not None:
            on_result(res)

    try:
        if workers == 0 and scheduler is None:
            summary.workers = 0
            t0 = time.perf_counter()
            for it in todo:
                collect(process_item(it, config, options, rig, view))
            summary.seconds = time.perf_counter() - t0
        else:
            _run_dask(todo, config, options, workers, scheduler, summary, collect, rig, view)
    finally:
        bar.close()
        write_json_atomic(out / SUMMARY_NAME, {
            **{k: v for k, v in asdict(summary).items() if k != "errors"},
            "images_per_second": summary.images_per_second, "errors_file": ERRORS_NAME,
            "finished": time.time()})
    return summary


def _run_dask(todo: list[BatchItem], config: PipelineConfig, options: ExportOptions, workers: int,
              scheduler: str | None, summary: BatchSummary, collect: Callable[[dict], None],
              rig=None, view: str | None = None) -> None:
    from distributed import Client, LocalCluster, as_completed

    t0 = time.perf_counter()
    cluster = None
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")  # inherited by the local worker processes
    if scheduler:
        client = Client(scheduler)
    else:
        if workers < 1:
            from .errors import ConfigError

            raise ConfigError(f"--workers must be >= 1 (or 0 for no Dask), got {workers}")
        import warnings

        with warnings.catch_warnings():  # "port 8787 in use" when another cluster runs here
            warnings.filterwarnings("ignore", message="Port .* is already in use")
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        summary.workers = len(client.scheduler_info().get("workers", {})) or workers
        client.run(warm_up, config, options)
        summary.startup_seconds = time.perf_counter() - t0
        t1 = time.perf_counter()
        futures = [client.submit(process_item, it, config, options, rig, view, pure=False) for it in todo]
        by_key = {f.key: it for f, it in zip(futures, todo)}
        for fut in as_completed(futures):
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a worker died (killed, out of memory…)
                it = by_key[fut.key]
                err = ProcessingError(f"worker failed: {type(exc).__name__}: {exc}", it.source)
                res = {"image": str(it.source), "status": "failed",
                       "error": error_record(str(it.source), err)}
            collect(res)
            fut.release()
        summary.seconds = time.perf_counter() - t1
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
