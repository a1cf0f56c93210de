"""The Fused tab: one rolled print from all the views of a gallery capture.

A ds1 gallery sample brings its capture's three photos (``Sample.views``); an analyst can also
upload a capture's views one by one (``Source.views``, grey arrays). They are fused once
per loaded photo by :func:`finger3d.reconstruct_views` (the fusion does not depend on the
single-view parameters, so a slider move does not redo it). Each run then compares the fused
print with the reference like the unwarps (NBIS score, residual), and scores each view's own
print in the fused geometry against it (NBIS), so the tab shows what the fusion adds.
"""
from __future__ import annotations

import html
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from finger3d.fusion import SOURCE_PALETTE

from . import adapter, imaging
from .reference import ReferencePrint, compare
from .results import UnwarpCard

FUSED = "fused"


@dataclass
class Fusion:
    """One capture fused (shared by every run on the same loaded photo).

    cards: ``"fused"`` (the fused print, 500 ppi) then each view's own print in the fused
    geometry, by view name; source_view: int8 print-frame index into ``view_names``;
    contributions: {view: share of the print it is the main source of}; error: why the fusion
    failed (then no cards)."""

    cards: dict[str, UnwarpCard] = field(default_factory=dict)
    source_view: np.ndarray | None = None
    view_names: tuple[str, ...] = ()
    contributions: dict[str, float] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0
    mv: Any = None
    error: str | None = None
    views: tuple = field(default=(), repr=False)   # the photos fused (Source.views when made)
    scored: tuple | None = field(default=None, repr=False)  # (reference, FusedScores) last made


_lock = threading.Lock()


def fusion_of(source) -> Fusion | None:
    """The fusion of ``source``'s capture (made on first call and kept on the source, made again
    when its views were replaced since), or None when it has no views."""
    with _lock:
        views = source.views
        if not views:
            return None
        if getattr(source, "fusion", None) is None or source.fusion.views is not views:
            source.fusion = fuse(views, source.rig or "ds1")
            source.fusion.views = views
        return source.fusion


def fuse(views, rig: str) -> Fusion:
    """:func:`finger3d.reconstruct_views` of the photos ``views`` (paths or grey arrays, rig
    order); never raises."""
    import warnings

    from finger3d.errors import Finger3DError
    from finger3d.fusion import reconstruct_views

    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # left-out views are listed in mv.skipped
            mv = reconstruct_views([v if isinstance(v, np.ndarray) else str(v) for v in views],
                                   rig=rig)
    except Finger3DError as exc:
        return Fusion(seconds=time.perf_counter() - t0, error=str(exc))
    seconds = time.perf_counter() - t0
    cards = {FUSED: UnwarpCard(FUSED, mv.print.image, mv.print.mask, seconds)}
    for v in mv.views:
        image, mask = mv.view_print(v.name)
        cards[v.name] = UnwarpCard(v.name, np.asarray(image, np.float32), mask, 0.0)
    return Fusion(cards, mv.print.source_view, tuple(mv.print.view_names), mv.contributions(),
                  dict(mv.skipped), seconds, mv)


@dataclass
class FusedScores:
    """One run's figures of a :class:`Fusion` against its reference print: the fused print's
    comparison (as the unwarps') and each view print's NBIS score."""

    fusion: Fusion
    outcome: Any = None                 # app.reference.ComparisonOutcome of the fused print
    view_scores: dict[str, int | None] = field(default_factory=dict)


def score(fusion: Fusion, reference: ReferencePrint | None, polarity: str = "auto") -> FusedScores:
    """Compare the fused print with ``reference`` and score each view's print (NBIS); the
    fusion's last scores are reused when ``reference`` is the same (a slider move changes
    neither)."""
    if fusion.scored is not None and fusion.scored[0] is reference:
        return fusion.scored[1]
    out = FusedScores(fusion)
    if reference is None or FUSED not in fusion.cards:
        return out
    card = fusion.cards[FUSED]
    out.outcome = compare(card.image, card.mask, reference, polarity)
    ref_template = reference.prepared().template
    for name, c in fusion.cards.items():
        if name != FUSED:
            out.view_scores[name] = adapter.match_score(adapter.extract_template(c.image, c.mask),
                                                        ref_template)
    fusion.scored = (reference, out)
    return out


def tinted(fusion: Fusion) -> np.ndarray:
    """The fused print as RGB (white outside its mask), each pixel tinted with its main source
    view's colour (:data:`finger3d.fusion.SOURCE_PALETTE`)."""
    card = fusion.cards[FUSED]
    src = fusion.source_view
    inside = np.asarray(card.mask, bool) & (src >= 0)
    grey = np.where(inside, np.clip(card.image, 0.0, 1.0), 1.0)[..., None]
    colour = SOURCE_PALETTE[np.clip(src, 0, len(SOURCE_PALETTE) - 1)].astype(np.float32) / 255.0
    tint = np.where(inside[..., None], 0.55 + 0.45 * colour, 1.0)
    return np.clip(grey * tint * 255.0 + 0.5, 0, 255).astype(np.uint8)


def fused_html(result, columns: int = 4) -> str:
    """The tab: the fused print tinted by source view beside each view's own print, with their
    scores against the reference. Cells are ``data-panel="unwarp-fused"`` and
    ``"unwarp-fused-<view>"`` (states as the unwarps' cells)."""
    from . import panels

    if result is None or not result.source.views:
        return panels.note("The fusion needs all the views of one capture: load a real ds1 "
                           "sample from the gallery, or upload each view under Load > "
                           "Three-view capture.")
    scores: FusedScores | None = result.fused
    if scores is None:
        return panels.grid([panels._cell(FUSED, result.run, "busy",
                                         panels._placeholder("⏳ fusing the views…", "#a15c00"))], 1)
    fusion = scores.fusion
    if fusion.error:
        return panels.grid([panels._cell(FUSED, result.run, "failed",
                                         panels._placeholder(f"fusion failed: {fusion.error}", "#b00"))], 1)
    cells = []
    for name, card in fusion.cards.items():
        if "panel" not in card.pictures:
            rgb = tinted(fusion) if name == FUSED else panels.unwarp_picture(card, False)
            card.pictures["panel"] = imaging.data_uri(panels.fit_height(rgb, panels.PRINT_DISPLAY_PX))
        img = (f'<img alt="{html.escape(name)} print" src="{card.pictures["panel"]}" '
               f'style="max-width:100%;max-height:100%;object-fit:contain"/>')
        if name == FUSED:
            share = ", ".join(f"{v} {100 * c:.0f}%" for v, c in fusion.contributions.items())
            lines = ("all views, 500 ppi", f"main source: {share}", f"fused in {fusion.seconds:.2f} s",
                     _fused_score(scores, result))
        else:
            value = scores.view_scores.get(name)
            if result.reference is None:
                state = "no reference print"
            elif scores.outcome is None:
                state = "scoring…"
            else:
                state = "not scored" if value is None else f"NBIS {value}"
            lines = (f"{name} alone, fused geometry", state)
        cells.append(panels._cell(FUSED if name == FUSED else f"{FUSED}-{name}", result.run, "ready",
                                  img, lines))
    legend = ", ".join(f"{n} rgb{tuple(int(x) for x in c)}"
                       for n, c in zip(fusion.view_names, SOURCE_PALETTE))
    skipped = f" Left out: {fusion.skipped}." if fusion.skipped else ""
    return panels.grid(cells, columns) + panels.note(
        f"The fused print is tinted by its main source view ({legend}).{skipped}")


def _fused_score(scores: FusedScores, result) -> str:
    if result.reference is None:
        return "no reference print"
    out = scores.outcome
    if out is None:
        return "comparing with the reference…"
    if out.comparison is None:
        return f"comparison failed: {out.error}"
    return f"NBIS {out.comparison.score} against {result.reference.label}"
