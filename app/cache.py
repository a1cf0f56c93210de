"""A small shared cache of finished results for gallery samples.

Results are immutable once finished, so tabs that open the same bundled sample with the same
parameters share one result instead of running the pipeline again. Uploads are never cached
(they belong to one tab).
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Hashable

from .results import Result


class ResultCache:
    """Thread-safe LRU of finished :class:`Result` objects keyed by (sample, config, methods,
    extra)."""

    def __init__(self, size: int = 8) -> None:
        self.size = size
        self._items: OrderedDict[Hashable, Result] = OrderedDict()
        self._lock = threading.Lock()

    @staticmethod
    def key(result_or_sample, config, methods: tuple[str, ...], extra: Hashable = ()) -> Hashable:
        """``extra``: whatever else the result depends on (the scale, the reference print)."""
        sample = getattr(getattr(result_or_sample, "source", None), "sample", result_or_sample)
        return (str(sample.image), sample.kind, config, tuple(methods), extra)

    def get(self, key: Hashable) -> Result | None:
        with self._lock:
            hit = self._items.get(key)
            if hit is not None:
                self._items.move_to_end(key)
            return hit

    def put(self, key: Hashable, result: Result) -> None:
        if result.source.sample.kind == "upload":
            return
        with self._lock:
            self._items[key] = result
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)
