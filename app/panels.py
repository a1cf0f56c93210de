"""HTML for the 2D panels (maps, error heatmaps, unwarps, timings) from a :class:`Result`.

Each picture is an ``<img>`` with a lossless PNG data URI inside a ``<figure data-panel=...>``
so the page (and the browser tests) can find it by name.
"""
from __future__ import annotations

import html
import math

import numpy as np

from . import adapter, imaging
from .results import Result, UnwarpCard, rmse

MAX_PANEL_PX = 480  # maps are shrunk to this width before sending (unwarps are sent at full size)

UNWARP_TITLES = {
    "raw": "raw", "cylindrical": "cylindrical", "ellipsoidal": "ellipsoidal",
    "nonparametric": "non-parametric", "rotate": "rotate", "rotate+unwarp": "rotate + unwarp",
}


def figure(name: str, rgb: np.ndarray | str, title: str, lines: tuple[str, ...] = ()) -> str:
    """One captioned picture (``rgb``: uint8 image, or an already encoded data URI)."""
    cap = "".join(f"<div>{html.escape(t)}</div>" for t in lines)
    uri = rgb if isinstance(rgb, str) else imaging.data_uri(rgb)
    return (f'<figure data-panel="{html.escape(name)}" style="margin:0">'
            f'<img alt="{html.escape(title)}" src="{uri}" '
            f'style="width:100%;image-rendering:auto;border:1px solid #ddd"/>'
            f'<figcaption style="font-size:12px;line-height:1.3">'
            f'<b>{html.escape(title)}</b>{cap}</figcaption></figure>')


def grid(cells: list[str], columns: int) -> str:
    """Cells in a CSS grid of ``columns`` equal columns."""
    return (f'<div style="display:grid;grid-template-columns:repeat({columns},minmax(0,1fr));'
            f'gap:8px;padding:4px">{"".join(cells)}</div>')


def note(text: str) -> str:
    """A grey explanatory line."""
    return f'<div style="color:#666;font-size:12px;padding:4px">{html.escape(text)}</div>'


def _map_picture(values: np.ndarray, cmap: str, unit: str, symmetric: bool = False,
                 vrange: tuple[float, float] | None = None, text: str | None = None) -> np.ndarray:
    rgb, rng = imaging.colorize(values, cmap, vrange=vrange, symmetric=symmetric)
    rgb = imaging.fit_width(rgb, MAX_PANEL_PX)
    if text:
        rgb = imaging.caption(rgb, text)
    return imaging.with_colorbar(rgb, cmap, rng, unit)


def input_picture(result: Result) -> np.ndarray:
    """The photo with the finger outline (input frame)."""
    rgb = imaging.grey_rgb(result.source.image)
    mask = adapter.input_mask_of(result.rec)
    if mask is not None and mask.shape == rgb.shape[:2]:
        rgb = imaging.draw_mask_outline(rgb, mask, thickness=max(2, rgb.shape[1] // 300))
    return imaging.fit_width(rgb, MAX_PANEL_PX)


def preprocessed_picture(result: Result) -> np.ndarray:
    """Enhanced upright image with the segmentation (green) and the central period disk (red)."""
    rec = result.rec
    rgb = imaging.draw_mask_outline(imaging.grey_rgb(rec.preprocessed), rec.mask)
    disk = adapter.disk_of(rec)
    if disk is not None:
        rgb = imaging.draw_circle(rgb, disk[0], disk[1])
    return imaging.fit_width(rgb, MAX_PANEL_PX)


def scale_text(rec) -> str:
    """Where the scale came from, the photo's ppi and the measured ridge period."""
    source, ppi, period = adapter.scale_of(rec)
    return (f"scale: {source}" + (f", {ppi:.0f} ppi on the finger" if ppi else "")
            + (f"; ridge period {period:.3f} mm" if period else ""))


def maps_html(result: Result, columns: int = 2) -> str:
    """Input, preprocessed, orientation, period, gradient and depth panels (rendered once)."""
    key = f"maps{columns}"
    if key not in result.html:
        result.html[key] = (f'<div data-panel="maps" data-run="{result.run}">'
                            f"{_maps_html(result, columns)}</div>")
    return result.html[key]


def _maps_html(result: Result, columns: int) -> str:
    rec = result.rec
    yaw = adapter.yaw_of(rec)
    yaw_txt = f"yaw {yaw:+.1f} deg" if yaw is not None else ""
    disk = adapter.disk_of(rec)
    cells = [
        figure("input", input_picture(result), "input photo",
               (f"{result.source.image.shape[1]}x{result.source.image.shape[0]} px; "
                "green: segmentation",)),
        figure("preprocessed", preprocessed_picture(result), "preprocessed (upright, 0.05 mm per px)",
               (f"{yaw_txt}; red: central period disk" + (f" r={disk[1]:.0f} px" if disk else ""),
                scale_text(rec))),
        figure("orientation", _map_picture(rec.orientation, "twilight", "deg", vrange=(0.0, 180.0)),
               "ridge orientation", ("deg from +x, CCW on screen",)),
        figure("period", _map_picture(rec.period, "viridis", "px"), "ridge period",
               (f"mean {np.nanmean(rec.period):.2f} px",)),
        figure("gradient-x", _map_picture(rec.gradient[0], "coolwarm", "mm/px", symmetric=True),
               "gradient gx = d depth / dx", ()),
        figure("gradient-y", _map_picture(rec.gradient[1], "coolwarm", "mm/px", symmetric=True),
               "gradient gy = d depth / dy", ()),
        figure("depth", _map_picture(rec.depth, "magma", "mm"), "depth",
               (f"0 at the apex, max {np.nanmax(rec.depth):.2f} mm",)),
    ]
    return grid(cells, columns)


def errors_html(result: Result, columns: int = 2) -> str:
    """Error heatmaps with colour bar and RMSE, or a note when there is no ground truth."""
    done = sum(c.position_error is not None for c in result.unwarps.values())
    key = f"errors{columns}-{done}"
    if key not in result.html:
        result.html[key] = _errors_html(result, columns)
    return result.html[key]


def _errors_html(result: Result, columns: int) -> str:
    if result.source.truth is None:
        return note("No ground truth for this image: error maps are shown for synthetic samples.")
    if not result.errors and not any(c.position_error is not None for c in result.unwarps.values()):
        return note("Ground truth is present but could not be brought to the preprocessed frame.")
    cells = []
    for name, em in result.errors.items():
        text = f"{'mean' if em.unit == 'deg' else 'RMSE'} {em.rmse:.3g} {em.unit}"
        pic = _map_picture(em.values, "coolwarm" if name == "depth error" else "inferno", em.unit,
                           symmetric=name == "depth error", text=text)
        cells.append(figure(name.replace(" ", "-"), pic, name, (text,)))
    for method, card in result.unwarps.items():
        if card.position_error is None:
            continue
        text = f"RMSE {rmse(card.position_error):.3g} mm"
        pic = _map_picture(card.position_error, "inferno", "mm", text=text)
        cells.append(figure(f"unwarp-error-{method}", pic,
                            f"unwarp position error, {UNWARP_TITLES[method]}", (text,)))
    return grid(cells, columns)


def unwarp_picture(card: UnwarpCard, minutiae: bool) -> np.ndarray:
    """The print (white outside its mask) with the minutiae drawn when asked."""
    img = card.image.copy()
    if card.mask is not None:
        img[~np.asarray(card.mask, bool)] = 1.0
    rgb = imaging.grey_rgb(img)
    if minutiae and card.minutiae is not None and len(card.minutiae):
        rgb = imaging.draw_points(rgb, card.minutiae[:, :2], card.minutiae[:, 2])
    return rgb


def _fmt_optional(value, fmt: str, missing: str = "n/a") -> str:
    return missing if value is None or (isinstance(value, float) and math.isnan(value)) else fmt.format(value)


PRINT_BOX_PX = 300      # height of a print's picture box: the grid keeps its size while it fills
PRINT_DISPLAY_PX = 450  # prints are sent at most this tall (1.5x the box; full size: downloads)


def fit_height(rgb: np.ndarray, max_height: int) -> np.ndarray:
    """Shrink (never enlarge) so the height is at most ``max_height`` px."""
    h, w = rgb.shape[:2]
    return rgb if h <= max_height else imaging.fit_width(rgb, max(1, round(w * max_height / h)))


def _cell(method: str, run: int, state: str, body: str, lines: tuple[str, ...] = ()) -> str:
    """One print's cell: ``state`` is "ready", "busy" (being computed), "pending" or "failed"."""
    title = UNWARP_TITLES.get(method, method)
    cap = "".join(f"<div>{html.escape(t)}</div>" for t in lines)
    return (f'<figure data-panel="unwarp-{html.escape(method)}" data-run="{run}" data-state="{state}" '
            f'style="margin:0;min-width:0">'
            f'<div style="height:{PRINT_BOX_PX}px;display:flex;align-items:center;justify-content:center;'
            f'border:1px solid #ddd;background:#fff">{body}</div>'
            f'<figcaption style="font-size:12px;line-height:1.3"><b>{html.escape(title)}</b>{cap}'
            f'</figcaption></figure>')


def _placeholder(text: str, colour: str = "#888") -> str:
    return f'<div style="color:{colour};font-size:13px;padding:8px;text-align:center">{html.escape(text)}</div>'


def unwarp_cells(result: Result | None, methods: tuple[str, ...], minutiae: bool) -> list[str]:
    """One captioned print per method: the picture, or a busy mark / placeholder, each cell
    tagged with the run that made it (``data-run``) and its state (``data-state``)."""
    cells = []
    run = result.run if result is not None else 0
    source = adapter.scale_of(result.rec)[0] if result is not None else ""
    for method in methods:
        card = result.unwarps.get(method) if result is not None else None
        if card is None:
            busy = result is not None and method in result.busy
            cells.append(_cell(method, run, "busy" if busy else "pending",
                               _placeholder("⏳ computing…" if busy else "waiting…",
                                            "#a15c00" if busy else "#888")))
            continue
        if card.image is None:
            cells.append(_cell(method, run, "failed", _placeholder(f"failed: {card.error or ''}", "#b00")))
            continue
        if minutiae not in card.pictures:
            picture = fit_height(unwarp_picture(card, minutiae), PRINT_DISPLAY_PX)
            card.pictures[minutiae] = imaging.data_uri(picture)
        img = (f'<img alt="{html.escape(UNWARP_TITLES.get(method, method))}" src="{card.pictures[minutiae]}" '
               f'style="max-width:100%;max-height:100%;object-fit:contain"/>')
        lines = (f"500 ppi; scale: {source}", f"unwarped in {card.seconds:.2f} s")
        cells.append(_cell(method, run, "ready", img, lines))
    return cells


def unwarps_html(result: Result | None, methods: tuple[str, ...], minutiae: bool,
                 columns: int | None = None) -> str:
    """The prints of ``methods`` side by side (one row unless ``columns`` says otherwise)."""
    return grid(unwarp_cells(result, methods, minutiae), columns or max(1, len(methods)))


def figures_line(card: UnwarpCard | None) -> str:
    """One print's own figures: ridge-period spread and minutiae count (once measured)."""
    if card is None or card.image is None or (card.spread is None and card.minutiae is None):
        return ""
    return (f"period spread {_fmt_optional(card.spread, '{:.3f}')}"
            + (f"; {len(card.minutiae)} minutiae" if card.minutiae is not None else ""))


def score_line(card: UnwarpCard | None, result: Result | None) -> str:
    """One print's figures against the reference: NBIS score, residual RMS and p90 (mm)."""
    if result is None or result.reference is None:
        return "no reference print"
    if card is None or card.image is None:
        return ""
    out = card.outcome
    if out is None:
        return "not compared" if result.done else "comparing with the reference…"
    if out.comparison is None:
        return f"comparison failed: {out.error}"
    c = out.comparison
    return (f"NBIS {c.score}; residual RMS {_fmt_optional(c.residual_rms_mm, '{:.3f}')} mm, "
            f"p90 {_fmt_optional(c.residual_p90_mm, '{:.3f}')} mm ({c.n_pairs} pairs)")


def scores_html(result: Result | None, methods: tuple[str, ...]) -> str:
    """A row of score lines aligned under the prints of :func:`unwarps_html`."""
    run = result.run if result is not None else 0
    cells = []
    for m in methods:
        card = result.unwarps.get(m) if result is not None else None
        lines = "".join(f"<div>{html.escape(t)}</div>" for t in (figures_line(card), score_line(card, result)) if t)
        cells.append(f'<div data-panel="score-{html.escape(m)}" data-run="{run}" style="font-size:12px;'
                     f'line-height:1.3;color:#113">{lines}</div>')
    return grid(cells, max(1, len(methods)))


def timings_html(result: Result) -> str:
    """Stage timings table (s), with the stages a re-run reused marked."""
    reused = set(getattr(result.rec, "reused", ()) or ())
    rows = "".join(
        f"<tr><td>{html.escape(k)}</td><td style='text-align:right'>{v:.3f}</td>"
        f"<td style='color:#888'>{'reused' if k in reused else ''}</td></tr>"
        for k, v in result.timings.items())
    return (f'<table data-panel="timings" style="font-size:12px;width:100%">'
            f"<tr><th align=left>stage</th><th align=right>s</th><th></th></tr>{rows}"
            f"<tr><td><b>total</b></td><td style='text-align:right'><b>"
            f"{sum(result.timings.values()):.3f}</b></td><td></td></tr></table>")
