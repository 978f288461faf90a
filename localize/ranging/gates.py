"""The gates of ranging: which boxes are not ranged, or not trusted, and why (every gate says why).

In the order a box meets them: its class (:func:`unknown_class`); the box itself (:func:`box_gate`:
degenerate, low score, cut by the border, too small); the size model (:func:`model_gate`); the centre
offset (:func:`find_hidden` marks the boxes whose lower edge a nearer landmark hides,
:func:`hidden_cut_gate` and :func:`unfitted_gate` gate those and the cut boxes no model can range);
then the range (:func:`gate_ranges`: implausible ranges, duplicate classes). Which cuts the clipped
projective model can range is :func:`fittable`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from workbench.core.boxes import Box
from workbench.core.site import Site

from .types import RangedBox, RangingSettings


def unknown_class(class_name: str, site: Site) -> str:
    return f"class {class_name!r} is not in site {site.name!r}"


def floor_diameter(site: Site) -> float:
    """The longest straight line between two floor vertices: no range on the floor can be longer."""
    f = site.floor
    return float(np.max(np.linalg.norm(f[:, None, :] - f[None, :, :], axis=-1)))


def border_cuts(box: Box, width: int, height: int, margin: float) -> tuple[tuple[str, ...], str]:
    """The borders a box touches and the gate message for them (empty when it touches none)."""
    sides = [
        ("left", box.x1 <= margin, f"x1={box.x1:g}"),
        ("top", box.y1 <= margin, f"y1={box.y1:g}"),
        ("right", box.x2 >= width - margin, f"x2={box.x2:g} of width {width}"),
        ("bottom", box.y2 >= height - margin, f"y2={box.y2:g} of height {height}"),
    ]
    hit = [(name, where) for name, touches, where in sides if touches]
    if not hit:
        return (), ""
    return tuple(n for n, _ in hit), (
        f"truncated: touches the {', '.join(f'{n} ({w})' for n, w in hit)} image border within "
        f"{margin:g} px; the range would come out too long")


def fittable(cut: Sequence[str], dimension: str) -> bool:
    """Whether the clipped projective model can range a box cut at these borders (see :mod:`.boxes`)."""
    if dimension == "width":
        return set(cut) <= {"top", "bottom"}
    return not {"top", "bottom"} <= set(cut)


def box_gate(
    box: Box, score: float, settings: RangingSettings, image_size: tuple[int, int]
) -> tuple[tuple[str, ...], str | None]:
    """``(cut, gate)``: the borders a box is ranged despite touching, and why it is not ranged (or None)."""
    if not box.is_finite() or box.width <= 0 or box.height <= 0:
        return (), "degenerate box: zero or negative width or height"
    if score < settings.min_score:
        return (), f"score {score:.3g} is below min_score {settings.min_score:g}"
    cut, message = border_cuts(box, *image_size, settings.border_margin)
    if cut and not (settings.fits_cut_boxes and fittable(cut, settings.dimension)):
        return (), message
    size = box.height if settings.dimension == "height" else box.width
    if size < settings.min_box_px:
        return cut, f"too small: {settings.dimension} {size:.3g} px < min_box_px {settings.min_box_px:g}"
    return cut, None


def model_gate(size: float, g: float, bias: float, dimension: str) -> str | None:
    """Why the pinhole model cannot range a box of this ``size`` (px), off-axis factor and pixel bias."""
    if not (math.isfinite(g) and g > 0):
        return "degenerate box: its rays span no angle"
    if size / g - bias <= 0:
        return f"{dimension} {size:.3g} px is at or below the calibration's offset ({bias:.3g} px)"
    return None


def hidden_cut_gate(r: RangedBox) -> str | None:
    """Why a hidden box cut at the top gets no range: neither of its edges is its own."""
    if r.hidden_by and "top" in r.cut:
        return (f"hidden: its lower edge lies inside the box of {r.hidden_by!r}, nearer the camera, "
                "and it is cut at the top: neither edge is its own")
    return None


def unfitted_gate(r: RangedBox, why: str) -> str | None:
    """Why a cut or hidden box the projective model did not range (``why``) gets no range at all:
    the pinhole offsets would range what is left of it too long."""
    if r.cut:
        return (f"truncated: touches the {', '.join(r.cut)} image border, and {why} "
                "(a cut box is ranged only by the projective model)")
    if r.hidden_by:
        return (f"hidden: its lower edge lies inside the box of {r.hidden_by!r}, nearer the camera, "
                f"and {why}; its height would give too long a range")
    return None


def find_hidden(ranged: list[RangedBox], min_cover: float = 0.5) -> list[RangedBox]:
    """Mark the boxes whose lower edge a nearer landmark hides (``hidden_by``): they are ranged by
    their top edge, as boxes cut at the bottom are.

    A landmark behind another shows only its upper part, so its box is short and its range from the
    height long (30 to 55 % on the ward, truth boxes and all). Box ``A`` counts as hidden by box ``B``
    when ``A``'s lower edge lies inside ``B``'s rows (or up to a twentieth of ``A``'s height above
    them: that edge is ``B``'s upper outline, and a detector's edges are a few px off), ``B`` spans at
    least ``min_cover`` of ``A``'s width there, and ``B`` reaches lower in the image by a tenth of
    ``A``'s height (on a floor, the nearer of two objects reaches lower; a wall-mounted landmark is
    behind anything in front of it).
    Any box may hide one: gated ones too (the armchair cut by the border that hides a shelf).
    """
    if not ranged:
        return []
    xyxy = np.array([[r.box.x1, r.box.y1, r.box.x2, r.box.y2] for r in ranged], dtype=float)
    x1, y1, x2, y2 = (c[:, None] for c in xyxy.T)  # a's (rows); b's are the transposes (columns)
    finite = np.isfinite(xyxy).all(1)
    names = np.array([r.class_name for r in ranged], dtype=object)
    with np.errstate(invalid="ignore"):
        cover = (np.minimum(x2, x2.T) - np.maximum(x1, x1.T)) / np.maximum(x2 - x1, 1e-9)
        tol = np.maximum(2.0, 0.05 * (y2 - y1))  # a hidden box's lower edge is its hider's top, give or take
        hides = ((y1.T - tol < y2) & (y2 <= y2.T) & (y2.T - y2 >= 0.1 * (y2 - y1)) & (cover >= min_cover)
                 & finite[None, :] & (names[:, None] != names[None, :]))  # not itself, nor a duplicate of it
    out = []
    for i, a in enumerate(ranged):
        hider = np.flatnonzero(hides[i])
        if a.ok and "bottom" not in a.cut and finite[i] and hider.size:
            a = replace(a, hidden_by=ranged[hider[0]].class_name)
        out.append(a)
    return out


def gate_ranges(ranged: list[RangedBox], site: Site, settings: RangingSettings) -> list[RangedBox]:
    """Gate implausible ranges, then (``duplicates="best"``) all but the best box of each class."""
    limit = floor_diameter(site) * (1 + settings.diameter_slack)

    def say(metres: float) -> str:  # the site's units, as the user gave --min-range / --max-range
        return f"{metres / site.scale:.4g} {site.units}"

    out = []
    for r in ranged:
        if r.ok and r.range < settings.min_range:
            r = replace(r, gate=f"range {say(r.range)} is below min_range {say(settings.min_range)}")
        elif r.ok and settings.max_range is not None and r.range > settings.max_range:
            r = replace(r, gate=f"range {say(r.range)} is beyond max_range {say(settings.max_range)}")
        elif r.ok and r.range > limit:
            r = replace(r, gate=f"range {say(r.range)} is longer than the floor's diameter "
                                f"({say(limit)} with slack): implausible")
        out.append(r)
    return _keep_best(out) if settings.duplicates == "best" else out


def _keep_best(ranged: list[RangedBox]) -> list[RangedBox]:
    """Gate every passed box but the highest-scoring of its class (a site's landmarks are unique)."""
    best: dict[str, RangedBox] = {}
    for r in ranged:
        if r.ok and (r.class_name not in best or r.score > best[r.class_name].score):
            best[r.class_name] = r
    return [
        r if not r.ok or best[r.class_name] is r
        else replace(r, gate=f"duplicate: detection {best[r.class_name].index} of the same class "
                             f"scores higher ({best[r.class_name].score:.3g} >= {r.score:.3g})")
        for r in ranged
    ]
