"""A multi-camera capture uploaded one view at a time (Load > Three-view capture).

The analyst uploads each photo of one capture of a rig (ds1: front, side1, side2) with its own
button. The front is reconstructed as soon as it arrives (like any upload, at the rig's scale
for the front camera); once every view is there, the run also fuses them (the Fused tab). A
view uploaded again replaces the earlier one (the page lists each view's file); "Clear views"
forgets them all.
"""
from __future__ import annotations

import html
from dataclasses import dataclass, field

import numpy as np


@dataclass
class CaptureUpload:
    """The views of one capture uploaded so far.

    rig: the bundled rig's name; view_names: its views in rig order (the first is the front);
    images: {view: grey float32 photo}; files: {view: uploaded file name}."""

    rig: str
    view_names: tuple[str, ...]
    images: dict[str, np.ndarray] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)

    @property
    def front(self) -> str:
        return self.view_names[0]

    def put(self, view: str, file_name: str, image: np.ndarray) -> None:
        """Keep ``image`` as ``view`` (replacing an earlier upload of it)."""
        if view not in self.view_names:
            raise ValueError(f"rig {self.rig} has no view {view!r} ({', '.join(self.view_names)})")
        self.images[view] = image
        self.files[view] = file_name

    def clear(self) -> None:
        """Forget every view."""
        self.images.clear()
        self.files.clear()

    def missing(self) -> tuple[str, ...]:
        """The views not uploaded yet, in rig order."""
        return tuple(v for v in self.view_names if v not in self.images)

    def views(self) -> tuple[np.ndarray, ...]:
        """Every view's photo in rig order, or () while one is missing."""
        return () if self.missing() else tuple(self.images[v] for v in self.view_names)

    def label(self) -> str:
        """The capture's name in the page: its front's file name and the rig."""
        return f"{self.files.get(self.front, '(no front yet)')} ({self.rig} capture)"

    def status_html(self) -> str:
        """One line per view: its file name or that it is still needed (``data-role="capture"``)."""
        rows = []
        for v in self.view_names:
            name = self.files.get(v)
            text = html.escape(name) if name else "<i>not uploaded</i>"
            rows.append(f"<div>{html.escape(v)}: {text}</div>")
        missing = self.missing()
        if not missing:
            tail = "All views: the Fused tab fuses them."
        elif self.front in missing:
            tail = "Upload the front first: it is reconstructed at once."
        else:
            tail = f"Still needed for the fused print: {', '.join(missing)}."
        return (f'<div data-role="capture" style="font-size:12px;line-height:1.5">{"".join(rows)}'
                f'<div style="color:#555">{html.escape(tail)}</div></div>')
