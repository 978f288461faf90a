"""The report's tracking section and the demo's tracking lines: a path through the site,
tracked with the particle filter from the detector's boxes and the odometry, against the path's truth.

What is measured is :mod:`workbench.app.demo_tracking`'s (the filter's steps and
:func:`workbench.localize.tracking.trajectory_metrics.evaluate_trajectory`); this module only lays it out: the
table of :func:`tracking_table`, the trajectory plot, the console lines and the figures of
demo_summary.json.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import pandas as pd

from workbench.app.report_context import TrackingSummary
from workbench.core.site import Site
from workbench.localize.tracking.trajectory_metrics import trajectory_figure

if TYPE_CHECKING:
    from workbench.app.report import Report
    from workbench.app.report_context import ReportContext

# The tracking goals with odometry (on a 2000-frame path through the building preset: a reference for the
# demo's shorter path, not its pass mark)
GOALS = {"ate_rmse_after_fix_m": 0.10, "ate_max_after_fix_m": 0.50, "first_fix_s": 2.0, "recovery_max_s": 3.0,
         "noticed_max_s": 1.0}


def _length(v: float, site: Site | None) -> str:
    """cm on a metric site (or without one), else the site's own units, as the page's other lengths."""
    if not math.isfinite(v):
        return "n/a"
    if site is None or site.units == "m":
        return f"{v * 100:.1f} cm"
    return f"{v / site.scale:.2f} {site.units}"


def _seconds(v: float) -> str:
    return f"{v:.2f} s" if math.isfinite(v) else "never"


def _kidnaps(f: Mapping[str, float]) -> str:
    n = int(f["n_kidnaps"]) if math.isfinite(f["n_kidnaps"]) else 0
    return "no kidnap" if n == 0 else f"{n} kidnap" + ("s" if n > 1 else "")


def _recovery(summary: TrackingSummary, key: str = "recovery_max_s") -> str:
    """The longest recovery (or, ``key`` ``noticed_max_s``, the longest wait to say lost) over the kidnaps."""
    n = int(summary.metrics.get("n_kidnaps", 0) or 0)
    if n == 0:
        return "no kidnap"
    return _seconds(summary.figures()[key])


def tracking_table(summary: TrackingSummary, site: Site | None = None) -> pd.DataFrame:
    """One row per figure: its value on this path and the tracking goal with odometry."""
    f = summary.figures()
    rows = (
        ("ATE RMSE after the first fix", _length(f["ate_rmse_after_fix_m"], site),
         _length(GOALS["ate_rmse_after_fix_m"], site)),
        ("ATE median after the first fix", _length(f["ate_median_after_fix_m"], site), ""),
        ("ATE max after the first fix", _length(f["ate_max_after_fix_m"], site),
         _length(GOALS["ate_max_after_fix_m"], site)),
        ("ATE RMSE over every frame (the search before the first fix too)", _length(f["ate_rmse_m"], site),
         ""),
        ("first fix", _seconds(f["first_fix_s"]), _seconds(GOALS["first_fix_s"])),
        ("recovery after the kidnap", _recovery(summary), _seconds(GOALS["recovery_max_s"])),
        ("kidnap noticed after (tracking > 1 m off until then)", _recovery(summary, "noticed_max_s"),
         _seconds(GOALS["noticed_max_s"])),
        ("share of frames tracking",
         f"{f['tracking_share'] * 100:.1f} %" if math.isfinite(f["tracking_share"]) else "n/a", ""),
        ("frames per second (detection + filter)",
         f"{f['frames_per_second']:.1f}" if math.isfinite(f["frames_per_second"]) else "n/a", "30"),
    )
    return pd.DataFrame([{"figure": a, "value": b, "goal": c} for a, b, c in rows])


def tracking_lines(summary: TrackingSummary, site: Site | None = None) -> list[str]:
    """What the demo prints after its run."""
    f = summary.figures()
    return [
        f"tracking: {f['frames']} frames ({f['path_seconds']:.0f} s of path, {_kidnaps(f)}) in "
        f"{summary.seconds:.1f} s ({f['frames_per_second']:.1f} frames/s, detection included)",
        f"  after the first fix: ATE RMSE {_length(f['ate_rmse_after_fix_m'], site)}, median "
        f"{_length(f['ate_median_after_fix_m'], site)}, max {_length(f['ate_max_after_fix_m'], site)}; "
        f"first fix {_seconds(f['first_fix_s'])}, "
        f"recovery after the kidnap {_recovery(summary)} (noticed after "
        f"{_recovery(summary, 'noticed_max_s')}), tracking {f['tracking_share'] * 100:.1f} % of the frames",
    ]


def tracking_section(rep: Report, ctx: ReportContext) -> None:
    """Added to the page only when the caller tracked a path (``ctx.extras.tracking``)."""
    summary = getattr(ctx.extras, "tracking", None)
    if summary is None:
        return
    f = summary.figures()
    sec = rep.section("Tracking a moving camera")
    rep.text(
        sec,
        f"A {f['path_seconds']:.0f}-second walk through the site ({f['frames']} frames at {summary.fps:g} "
        f"frames per second, with drifting odometry and {_kidnaps(f)}: a teleport the odometry "
        "does not show), its every frame detected by the "
        f"{'ONNX model' if summary.source == 'detector' else summary.source} and tracked with the particle "
        "filter (lwb track; Monte Carlo localization over the free floor). Absolute trajectory error "
        "without alignment, the map frame being known; from the first fix on, each kidnap's recovery "
        "window left out, unless said. The goals are the tracking goals with odometry, set for a "
        "2000-frame path through the building preset: a reference here, not a pass mark.",
    )
    rep.table(sec, "tracking_summary", tracking_table(summary, ctx.site))
    title = f"{ctx.site.name}: ATE RMSE after the first fix {_length(f['ate_rmse_after_fix_m'], ctx.site)}"
    rep.figure(
        sec,
        "trajectory",
        trajectory_figure(summary.truth, summary.estimate, site=ctx.site, title=title),
        "The tracked trajectory (coloured by status) against the truth on the site map",
    )
