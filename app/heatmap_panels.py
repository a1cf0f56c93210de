"""HTML of the Heatmaps tab: the ground-truth-free maps of :mod:`finger3d.evaluation.heatmaps`,
each with its one-line meaning (the registry's ``meaning``) and a summary figure.

These are what an analyst has on a real photo without ground truth: where the unwarped
prints are stretched or compressed, where the network's slopes are not integrable, where the
network and the classical estimators disagree, and where the ridges are poor.
"""
from __future__ import annotations

import html

import numpy as np

from . import adapter, imaging
from .panels import MAX_PANEL_PX, UNWARP_TITLES, grid, note
from .results import Result


def _summary(name: str, values: np.ndarray) -> str:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return "no values"
    if name.startswith("period_ratio"):
        return f"spread (sd) {np.std(v):.3f}; p5-p95 {np.percentile(v, 5):.2f}-{np.percentile(v, 95):.2f}"
    if name == "quality":
        return f"median {np.median(v):.2f}; below 0.3: {np.mean(v < 0.3):.0%} of the finger"
    return f"median |value| {np.median(np.abs(v)):.3g}; p90 {np.percentile(np.abs(v), 90):.3g}"


def _background(result: Result, name: str) -> np.ndarray | None:
    if ":" in name:
        card = result.unwarps.get(name.split(":", 1)[1])
        return None if card is None else card.image
    return result.rec.preprocessed


def heatmaps_html(result: Result | None, columns: int = 3) -> str:
    """Every computed heatmap with its meaning, rendered once per result."""
    if result is None or not result.heatmaps:
        return note("Heatmaps without ground truth appear here once the prints are done.")
    if "heatmaps" in result.html:
        return result.html["heatmaps"]
    registry = adapter.heatmap_registry()
    cells = []
    for key, values in result.heatmaps.items():
        name, _, method = key.partition(":")
        spec = registry.get(name)
        if spec is None:
            continue
        rgb = imaging.fit_width(spec.render(values, _background(result, key)), MAX_PANEL_PX)
        title = name.replace("_", " ") + (f", {UNWARP_TITLES.get(method, method)}" if method else "")
        cells.append(
            f'<figure data-panel="heatmap-{html.escape(key)}" data-run="{result.run}" style="margin:0">'
            f'<img alt="{html.escape(title)}" src="{imaging.data_uri(rgb)}" '
            f'style="width:100%;border:1px solid #ddd"/>'
            f'<figcaption style="font-size:12px;line-height:1.3"><b>{html.escape(title)}</b> '
            f'({html.escape(spec.unit)})<div data-role="meaning">{html.escape(spec.meaning)}</div>'
            f'<div>{html.escape(_summary(key, values))}</div></figcaption></figure>')
    result.html["heatmaps"] = grid(cells, columns)
    return result.html["heatmaps"]
