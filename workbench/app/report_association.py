"""The report's data-association section, on a site whose landmark classes repeat.

Association accuracy (boxes assigned to their true instance, frames wholly right), the shares of frames
that are ambiguous, failed, and wrong but confident, the pose error by how many distinct instances a
frame shows, and maps that draw each sample frame's ranked alternatives. What is measured is
:mod:`workbench.app.association_analysis`'s; this module only lays it out.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from workbench.app import figures
from workbench.app.analysis import image_key
from workbench.app.association_analysis import (
    WRONG_CONFIDENT_M,
    Association,
    association_summary,
    error_by_instances,
    wrong_but_confident,
)
from workbench.app.report_context import ReportContext, in_units
from workbench.core.camera import Pose
from workbench.core.plotting import subplots
from workbench.core.site import Site

if TYPE_CHECKING:
    from workbench.app.report import Report

MAX_MAPS = 4


def association_section(rep: Report, ctx: ReportContext) -> None:
    """Added to the page only where the site's classes repeat (else the solvers' sections say it all)."""
    if ctx.site.unique_classes:
        return
    records, site = ctx.runs.records, ctx.site
    sec = rep.section("Data association")
    rep.text(
        sec,
        f"Site {site.name!r} repeats landmark classes ({_repeats(site)}), so a box's class does not name "
        "its landmark: each frame's boxes are assigned to instances together with the pose (solver "
        "associate). A box's true instance is the one whose box, projected from the true pose, it overlaps "
        "best; a frame is right when every such box is assigned to it and no other box to any instance. "
        f"Wrong but confident: status ok and a position error above {WRONG_CONFIDENT_M:g} m. Ambiguous: "
        "another pose, farther than the ambiguity distance, explains the boxes about as well (twin rooms).",
    )
    lengths = ("median", "p90")
    rep.table(sec, "association_summary", in_units(association_summary(records), lengths, site))
    rep.table(
        sec,
        "error_by_instances",
        in_units(error_by_instances(records), lengths, site),
        caption="By the distinct instances a frame's truth boxes show",
    )
    for assoc in sample_frames(records, ctx.runs.associations, MAX_MAPS):
        key = image_key(assoc.image)
        row = records[(records["image"] == assoc.image) & (records["source"] == assoc.source)].iloc[0]
        rep.figure(
            sec,
            f"alternatives_{key}",
            alternatives_map(site, ctx.truth.get(key), assoc, row),
            f"{assoc.image}: {row['status']}, the ranked alternatives",
        )


def sample_frames(records: pd.DataFrame, associations: Any, n: int) -> list[Association]:
    """Detector frames worth a map: wrong but confident first, then ambiguous, then the median ok one."""
    det = records[records["source"] == "detector"]
    if det.empty:
        det = records
    picks = list(det[wrong_but_confident(det)].sort_values("error", ascending=False)["image"][:1])
    picks += list(det[det["status"] == "ambiguous"]["image"][:2])
    ok = det[(det["status"] == "ok") & np.isfinite(det["error"])].sort_values("error")
    if len(ok):
        picks.append(ok["image"].iloc[len(ok) // 2])
    source = det["source"].iloc[0] if len(det) else "detector"
    by_image = {a.image: a for a in associations if a.source == source}
    return [by_image[i] for i in dict.fromkeys(picks) if i in by_image][:n]


def alternatives_map(site: Site, truth: Pose | None, assoc: Association, row: pd.Series) -> Any:
    """The floor plan with walls, the true pose, and each ranked hypothesis: its pose, heading and the
    instances it assigns the boxes to (the best solid, the others dashed), labelled with its likelihood
    ratio to the best."""
    s = site.scale
    fig, ax = subplots(figsize=(9, 5))
    figures.draw_site(ax, site, s, labels=False)
    colours = ("tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:olive")
    for k, ((x, y, h), ids, llr) in enumerate(assoc.alternatives):
        c = colours[k % len(colours)]
        style = "-" if k == 0 else "--"
        for lm_id in (i for i in ids if i):
            lm = site.landmark(lm_id)
            ax.plot([x / s, lm.x / s], [y / s, lm.y / s], style, color=c, lw=0.8, alpha=0.8)
        ratio = "best" if k == 0 else f"1/{math.exp(min(-llr, 700)):.3g}"
        ax.plot(x / s, y / s, "o", color=c, ms=6, label=f"#{k + 1} ({ratio})")
        ax.arrow(x / s, y / s, 0.5 / s * math.cos(h), 0.5 / s * math.sin(h), width=0.03 / s, color=c)
    for lm_id in {i for i in assoc.truth if i}:
        lm = site.landmark(lm_id)
        ax.plot(lm.x / s, lm.y / s, "s", mfc="none", mec="k", ms=9)
    if truth is not None:
        ax.plot(truth.x / s, truth.y / s, "k*", ms=13, label="true pose (squares: true instances)")
    err = row.get("error", math.nan)
    ax.set_title(
        f"{assoc.image} ({assoc.source}): {assoc.status}"
        + (f", error {err:.2f} m" if math.isfinite(err) else ""),
        fontsize=9,
    )
    ax.set_xlabel(f"x ({site.units})")
    ax.set_ylabel(f"y ({site.units})")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig


def _repeats(site: Site) -> str:
    counts = {c: len(site.instances(c)) for c in site.classes}
    return ", ".join(f"{n} {c}" for c, n in counts.items() if n > 1)
