"""HTML of the Compare tab: one unwarped print against the reference print.

Every picture comes from the :class:`~finger3d.evaluation.compare.Comparison` itself (``blend``,
``checkerboard``, ``overlay_rgb``, ``pairs_rgb``, ``heatmap_rgb``); this module only lays them
out with their figures, and a table of every print's figures.
"""
from __future__ import annotations

import html

from . import imaging
from .panels import UNWARP_TITLES, _fmt_optional, figure, grid, note
from .results import Result

VIEWS = ("blend", "checkerboard", "overlay")
MAX_PX = 520  # pictures are shrunk to this width before sending


def aligned_picture(comparison, view: str, alpha: float):
    """The reference and the aligned print as a blend (``alpha`` 0 = reference, 1 = print),
    a checkerboard of both, or a colour overlay (magenta reference, green print)."""
    if view == "checkerboard":
        return comparison.checkerboard()
    if view == "overlay":
        return comparison.overlay_rgb()
    return comparison.blend(alpha)


def summary_table(result: Result | None) -> str:
    """Every print's NBIS score, residual RMS / p90 (mm), pairs and alignment."""
    if result is None or result.reference is None:
        return note("No reference print: upload a contact print (Reference folder) or pick the "
                    "sample's own.")
    rows = []
    for method, card in result.unwarps.items():
        out = card.outcome
        c = None if out is None else out.comparison
        if c is None:
            state = ("not compared" if result.done else "comparing…") if out is None else f"failed: {out.error}"
            rows.append(f'<tr data-method="{html.escape(method)}"><td>{UNWARP_TITLES[method]}</td>'
                        f'<td colspan="6" style="color:#888">{html.escape(state)}</td></tr>')
            continue
        a = c.alignment
        rows.append(
            f'<tr data-method="{html.escape(method)}"><td>{UNWARP_TITLES[method]}</td>'
            f'<td data-field="score" align=right>{c.score}</td>'
            f'<td data-field="rms" align=right>{_fmt_optional(c.residual_rms_mm, "{:.3f}")}</td>'
            f'<td data-field="p90" align=right>{_fmt_optional(c.residual_p90_mm, "{:.3f}")}</td>'
            f'<td align=right>{c.n_pairs}</td><td align=right>{a.rotation_deg:+.1f}°, x{a.scale:.3f}</td>'
            f'<td align=right>{out.seconds:.1f}</td></tr>')
    ref = result.reference
    return (f'<div style="font-size:12px;padding:4px">Reference: <b>{html.escape(ref.label)}</b> '
            f'({ref.ppi:g} ppi, {ref.image.shape[1]}x{ref.image.shape[0]} px)</div>'
            f'<table data-panel="compare-table" data-run="{result.run}" style="font-size:12px;width:100%">'
            f'<tr><th align=left>print</th><th align=right>NBIS</th><th align=right>RMS mm</th>'
            f'<th align=right>p90 mm</th><th align=right>pairs</th><th align=right>alignment</th>'
            f'<th align=right>s</th></tr>{"".join(rows)}</table>')


def comparison_html(result: Result | None, method: str, view: str, alpha: float) -> str:
    """The aligned pair (``view``), the paired minutiae and the residual distortion heatmap of
    ``method``'s print against the reference."""
    if result is None or result.reference is None:
        return ""
    card = result.unwarps.get(method)
    title = UNWARP_TITLES.get(method, method)
    if card is None or card.outcome is None:
        return note(f"{title}: " + ("not compared" if result.done else "comparing with the reference…"))
    c = card.outcome.comparison
    if c is None:
        return note(f"{title}: comparison failed ({card.outcome.error})")
    key = f"compare-{method}"
    if key not in result.html:  # the pictures that do not depend on the view controls
        pairs = imaging.fit_width(c.pairs_rgb(), 2 * MAX_PX)
        heat = imaging.fit_width(c.heatmap_rgb(), MAX_PX)
        rms, p90 = _fmt_optional(c.residual_rms_mm, "{:.3f}"), _fmt_optional(c.residual_p90_mm, "{:.3f}")
        result.html[key] = (
            figure(f"compare-heatmap-{method}", heat, f"residual distortion after alignment, {title}",
                   (f"RMS {rms} mm, p90 {p90} mm over {c.overlap_mm2:.0f} mm² of overlap "
                    f"(optical flow {c.flow_method})",))
            + figure(f"compare-pairs-{method}", pairs, f"paired minutiae, {title} (left) and reference (right)",
                     (f"{c.n_pairs} pairs of {c.n_print_minutiae} / {c.n_reference_minutiae} minutiae; "
                      f"aligned by {c.alignment_method}",)))
    aligned = imaging.fit_width(aligned_picture(c, view, alpha), MAX_PX)
    caption = {"blend": f"blend: {1 - alpha:.0%} reference, {alpha:.0%} aligned print",
               "checkerboard": "checkerboard: reference and aligned print in alternate tiles",
               "overlay": "overlay: reference magenta, aligned print green, shared ridges dark"}[view]
    head = (f'<div data-panel="compare-score-{html.escape(method)}" style="font-size:13px;padding:4px">'
            f'<b>{html.escape(title)}</b>: NBIS <b data-field="score">{c.score}</b>, residual RMS '
            f'<b data-field="rms">{_fmt_optional(c.residual_rms_mm, "{:.3f}")}</b> mm, p90 '
            f'<b data-field="p90">{_fmt_optional(c.residual_p90_mm, "{:.3f}")}</b> mm</div>')
    first = grid([figure(f"compare-aligned-{method}", aligned, f"aligned on the reference ({view})",
                         (caption,))], 1)
    return head + grid([first, result.html[key]], 2)
