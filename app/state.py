"""Per-client session state: the photo being inspected, the last result, and the job counter.

Every browser tab is one viser client with its own :class:`Session`; nothing here is shared
between clients, so two tabs never see each other's image or settings.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field

from finger3d.config import PipelineConfig

from .results import Result, Source


@dataclass
class Session:
    """What one client is looking at. ``generation`` grows with every requested run; a job whose
    generation is no longer current is stale and its output is dropped."""

    client_id: int
    config: PipelineConfig
    source: Source | None = None
    result: Result | None = None
    generation: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def next_generation(self) -> int:
        """Start a new run: returns its generation number (older jobs become stale)."""
        with self.lock:
            self.generation += 1
            return self.generation

    def is_current(self, generation: int) -> bool:
        """True while no newer run was requested."""
        return generation == self.generation
