"""What ``lwb plan-site`` writes: per-cell maps (PNG), a CSV of the cells, the totals (JSON) and one HTML page
that needs no server (the maps are inlined).

Every file is written into the folder :func:`~workbench.core.output_folders.output_folder` builds, so the
command's output appears whole or not at all.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.core.io_utils import atomic_write_json, atomic_write_text, json_safe
from workbench.core.plotting import subplots

from .grid import SitePlan

CELL_COLUMNS = (
    "x",
    "y",
    "localized_share",
    "ambiguous_share",
    "two_boxes_share",
    "median_bound_m",
    "lookalikes",
    "mean_boxes",
)
PANELS = (
    ("localized", "localized share of headings", "viridis", (0.0, 1.0)),
    ("ambiguous", "ambiguous share of headings", "magma", (0.0, 1.0)),
    ("bound", "median CRLB where localized (m)", "cividis_r", (0.0, None)),
    ("lookalikes", "look-alike poses (most, any heading)", "plasma", (0.0, None)),
)


def cell_rows(plan: SitePlan) -> list[dict]:
    """One row per planned cell (metres in the site's units as the other commands write them)."""
    sc = plan.site.scale
    xy = plan.centres()
    rows = []
    for ix, iy in zip(*np.nonzero(plan.planned)):
        b = plan.bound[ix, iy]
        rows.append(
            {
                "x": f"{xy[ix, iy, 0] / sc:.6g}",
                "y": f"{xy[ix, iy, 1] / sc:.6g}",
                "localized_share": f"{plan.localized[ix, iy]:.4f}",
                "ambiguous_share": f"{plan.ambiguous[ix, iy]:.4f}",
                "two_boxes_share": f"{plan.fixable[ix, iy]:.4f}",
                "median_bound_m": "" if not math.isfinite(b) else f"{b:.4f}",
                "lookalikes": str(int(plan.lookalikes[ix, iy])),
                "mean_boxes": f"{plan.boxes[ix, iy]:.3f}",
            }
        )
    return rows


def write_csv(plan: SitePlan, path: Path) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CELL_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(cell_rows(plan))
    atomic_write_text(path, buf.getvalue())


def _draw_site(ax, site, placed: Sequence[str] = ()) -> None:
    fl = np.vstack([site.floor, site.floor[:1]])
    ax.plot(fl[:, 0], fl[:, 1], color="black", lw=1.5)
    for w in site.walls:
        for a, b in w.pieces(w.solid_intervals()):
            ax.plot([a[0], b[0]], [a[1], b[1]], color="black", lw=1.5)
    for lm in site.landmarks:
        new = lm.id in placed
        fp = np.vstack([lm.footprint(), lm.footprint()[:1]])
        ax.plot(fp[:, 0], fp[:, 1], color="red" if new else "white", lw=2.5 if new else 1.0)
        if new:
            ax.plot(lm.x, lm.y, marker="*", color="red", markersize=12, markeredgecolor="black")


def map_png(plan: SitePlan, title: str, placed: Sequence[str] = ()) -> bytes:
    """The four per-cell maps of a plan as one PNG."""
    x0, y0, x1, y1 = plan.site.bounds
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig, axes = subplots(2, 2, figsize=(13, 2.2 + 10 * aspect), dpi=90)
    c = plan.settings.grid
    extent = (
        plan.origin[0],
        plan.origin[0] + plan.shape[0] * c,
        plan.origin[1],
        plan.origin[1] + plan.shape[1] * c,
    )
    for ax, (key, label, cmap, (lo, hi)) in zip(np.ravel(axes), PANELS):
        data = np.where(plan.planned, getattr(plan, key), np.nan)
        top = hi if hi is not None else max(float(np.nanmax(data)) if np.isfinite(data).any() else 1.0, 1e-6)
        im = ax.imshow(
            data.T, origin="lower", extent=extent, cmap=cmap, vmin=lo, vmax=top, interpolation="nearest"
        )
        _draw_site(ax, plan.site, placed)
        ax.set_title(label, fontsize=10)
        ax.set_aspect("equal")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        fig.colorbar(im, ax=ax, shrink=0.8)
    t = plan.totals
    fig.suptitle(
        f"{title}: predicted single-frame localized share {t['localized']:.1%}, ambiguous "
        f"{t['ambiguous']:.1%} ({t['poses']:,} poses)",
        fontsize=11,
    )
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _table(rows: Sequence[dict], columns: Sequence[str]) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_fmt(r.get(c, '')))}</td>" for c in columns) + "</tr>"
        for r in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if math.isfinite(v) else "-"
    return str(v)


def totals_rows(plans: dict[str, SitePlan]) -> list[dict]:
    out = []
    for name, p in plans.items():
        t = p.totals
        out.append(
            {
                "site": name,
                "poses": t["poses"],
                "localized": f"{t['localized']:.1%}",
                "ambiguous": f"{t['ambiguous']:.1%}",
                "failed": f"{t['failed']:.1%}",
                "median CRLB (m)": t["median_bound_m"],
                "predicted median error (m)": t["median_error_m"],
            }
        )
    return out


def write_html(
    path: Path, plans: dict[str, SitePlan], pngs: dict[str, bytes], picks: Sequence[dict], command: str
) -> None:
    """One self-contained page: totals, the maps, the ambiguous stretches and the placed landmarks."""
    parts = [
        f"<h1>Site plan: {html.escape(next(iter(plans.values())).site.name)}</h1>",
        f"<p><code>{html.escape(command)}</code></p>",
        "<p>Predicted from the site map, the camera and the box-noise model alone: per floor cell and "
        "heading, which landmarks are seen, the Cramer-Rao bound of one frame's position, and whether "
        "another pose of the map shows the same classes at the same boxes (ambiguous).</p>",
        "<h2>Totals</h2>",
        _table(totals_rows(plans), list(totals_rows(plans)[0])),
    ]
    for name, png in pngs.items():
        parts.append(
            f"<h2>{html.escape(name)}</h2><img alt='{html.escape(name)} maps' "
            f"src='data:image/png;base64,{base64.b64encode(png).decode()}'>"
        )
        st = plans[name].stretches[:10] if name in plans else []
        if st:
            parts.append("<h3>Ambiguous stretches (largest first)</h3>")
            parts.append(_table(st, ["room", "cells", "area_m2", "x0", "y0", "x1", "y1", "ambiguous"]))
    if picks:
        parts += ["<h2>Planned landmarks</h2>", _table(picks, list(picks[0]))]
    style = (
        "body{font-family:sans-serif;margin:2em;max-width:1200px}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}img{max-width:100%}"
    )
    atomic_write_text(
        path,
        f"<!doctype html><html><head><meta charset='utf-8'><title>Site plan</title>"
        f"<style>{style}</style></head><body>{''.join(parts)}</body></html>\n",
    )


def write_totals(path: Path, plans: dict[str, SitePlan], picks: Sequence[dict]) -> None:
    from workbench.core.config import to_dict

    out = {name: {**p.totals, "stretches": p.stretches} for name, p in plans.items()}
    out["settings"] = to_dict(next(iter(plans.values())).settings)
    out["placed"] = list(picks)
    atomic_write_json(path, json_safe(out))


def before_after_png(before: SitePlan, after: SitePlan, placed: Sequence[str]) -> bytes:
    """The localized share per cell before and after the placed landmarks (red stars), one above the other."""
    x0, y0, x1, y1 = before.site.bounds
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig, axes = subplots(2, 1, figsize=(8, 1.6 + 10 * aspect), dpi=90)
    c = before.settings.grid
    for ax, plan, name in zip(axes, (before, after), ("before", "after")):
        extent = (
            plan.origin[0],
            plan.origin[0] + plan.shape[0] * c,
            plan.origin[1],
            plan.origin[1] + plan.shape[1] * c,
        )
        data = np.where(plan.planned, plan.localized, np.nan)
        im = ax.imshow(
            data.T, origin="lower", extent=extent, cmap="viridis", vmin=0, vmax=1, interpolation="nearest"
        )
        _draw_site(ax, plan.site, placed if name == "after" else ())
        ax.set_title(
            f"{name}: localized share of headings per cell (total {plan.totals['localized']:.1%})",
            fontsize=10,
        )
        ax.set_aspect("equal")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
