"""The viser server: one :class:`~app.client.ClientApp` per connected browser tab.

Runs go to a shared thread pool, so one client's reconstruction never freezes another's GUI;
comparisons with a reference print go to a second, small pool (two at a time).
"""
from __future__ import annotations

import logging
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import viser

from .cache import ResultCache
from .client import AppOptions, ClientApp
from .samples import Sample, gallery

log = logging.getLogger(__name__)


COMPARE_NICE = 10  # comparisons run at a lower CPU priority than the interactive stages


def lower_priority(nice: int = COMPARE_NICE) -> None:
    """Lower the calling thread's CPU priority (Linux: per-thread nice), so a slow comparison
    still running from an older run does not delay the maps and prints of a newer one."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
    except (AttributeError, OSError):  # not Linux, or not allowed: keep the priority
        pass


class FingerApp:
    """Serve the inspection app on ``host:port`` (a busy port moves up; see :attr:`port`)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8080, initial: Sample | None = None,
                 options: AppOptions = AppOptions(), workers: int = 4,
                 samples: list[Sample] | None = None, compare_workers: int = 2) -> None:
        self.options = options
        self.gallery = gallery() if samples is None else samples
        self.initial = initial if initial is not None else (self.gallery[0] if self.gallery else None)
        if self.initial is not None and self.initial not in self.gallery:
            self.gallery = [self.initial] + self.gallery
        self.pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="finger3d-run")
        self.compare_pool = ThreadPoolExecutor(max_workers=compare_workers,
                                               thread_name_prefix="finger3d-compare",
                                               initializer=lower_priority)
        self.cache = ResultCache(8)
        self.clients: dict[int, ClientApp] = {}
        self._lock = threading.Lock()
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.gui.configure_theme(control_width="large", show_share_button=False)
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    @property
    def port(self) -> int:
        """The port actually bound."""
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{self.port}"

    def _connect(self, client: viser.ClientHandle) -> None:
        app = ClientApp(client, self.pool, self.gallery, self.options, self.initial, self.cache,
                        self.compare_pool)
        with self._lock:
            self.clients[client.client_id] = app

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            app = self.clients.pop(client.client_id, None)
        if app is not None:
            app.session.next_generation()  # any running job of this tab becomes stale

    def stop(self) -> None:
        """Stop serving and drop pending runs."""
        self.server.stop()
        self.pool.shutdown(wait=False, cancel_futures=True)
        self.compare_pool.shutdown(wait=False, cancel_futures=True)
