"""The page ``lwb report`` writes: one function per section, all reading one :class:`ReportContext`.

:func:`workbench.app.pipeline.run_report` measures (detect, range, localize, compare with the truth) and
puts every result in a :class:`ReportContext`; :func:`write_report` lays it out, section by section,
with :class:`workbench.app.report.Report`. Nothing here measures: a section only formats and draws what
the context holds, so a new section is a new function in :data:`SECTIONS`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from workbench.app import analysis, figures
from workbench.app.report import Report, Section
from workbench.app.report_association import association_section
from workbench.app.report_context import ReportContext, in_units
from workbench.app.report_tracking import tracking_section
from workbench.core.camera import Camera
from workbench.core.detection.breakdown import breakdown_figure, thresholds_text
from workbench.core.site import Site
from workbench.localize.ranging.boxes import observations_from_boxes
from workbench.localize.solvers.registry import make_solver
from workbench.localize.solvers.uncertainty import confidence_ellipse

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from workbench.localize.io import ImageDetections


def write_report(ctx: ReportContext, out: Path) -> tuple[Path, dict[str, str]]:
    """Write report.html, report.md, a CSV per table and a PNG per figure into ``out``.

    Returns the path of report.html and the headline figures.
    """
    rep = Report(f"Landmark Workbench report: {ctx.site.name}", out)
    rep.headline = headline(ctx)
    rep.warnings = list(ctx.extras.warnings)
    for section in SECTIONS:
        section(rep, ctx)
    return rep.write(), rep.headline


def headline(ctx: ReportContext) -> dict[str, str]:
    """The few figures at the top of the page; the primary solver's where a solver is meant."""
    s, summary, det = ctx.settings, ctx.metrics["summary"], ctx.summary
    row = det[(det["source"] == "detector") & (det["solver"] == s.primary)]
    r = row.iloc[0] if len(row) else None
    heading = det[(det["source"] == "detector") & det["heading_median_deg"].notna()]
    # a primary solver that estimates no heading gives way to the first solver that does
    hrow = heading[heading["solver"] == s.primary] if (heading["solver"] == s.primary).any() else heading
    return {
        "mAP50": f"{summary['map50']:.3f}",
        "mAP50-95": f"{summary['map50_95']:.3f}",
        "median |box height error|": f"{summary.get('height_err_pct_median', math.nan):.2f} %",
        f"median position error ({s.primary}, detector boxes)": _fmt_len(r["median"], ctx.site)
        if r is not None
        else "n/a",
        "median heading error": f"{hrow['heading_median_deg'].iloc[0]:.2f}°" if len(hrow) else "n/a",
        f"localized (images with ≥ {s.min_landmarks} landmarks)": f"{r['success_rate'] * 100:.1f} %"
        if r is not None
        else "n/a",
    }


def _looks(rep: Report, ctx: ReportContext) -> None:
    looks = ctx.extras.looks
    if looks is None:
        return
    sec = rep.section("Training look and held-out look")
    rep.text(
        sec,
        "The same evaluation poses rendered in the look the detector was trained on and in a look it never "
        "saw (other walls, floors, lighting, people and camera photometrics; the landmarks keep their "
        "appearance), as a real site looks on another day. The sections below are the training look's.",
    )
    rep.table(sec, "looks", looks)


def _detector(rep: Report, ctx: ReportContext) -> None:
    metrics = ctx.metrics
    sec = rep.section("1. Detector")
    rep.text(
        sec,
        f"{len(ctx.dataset)} images, {metrics['summary']['instances']} landmark instances; precision and "
        f"recall at score >= {ctx.settings.conf}. A false positive is worse than a miss for localization.",
    )
    keys = ("map50", "map50_95", "precision", "recall", "fp_per_image", "tp", "fp", "fn")
    rep.table(sec, "detector_summary", pd.DataFrame([{k: metrics["summary"][k] for k in keys}]))
    rep.table(sec, "per_class_ap", pd.DataFrame(metrics["per_class"]))
    rep.figure(sec, "pr_curves", figures.pr_curves(metrics), "Precision-recall per class")
    rep.figure(sec, "confusion", figures.confusion(metrics), "Confusion between landmark classes")
    if ctx.breakdown:
        _recall_breakdown(rep, sec, ctx.breakdown)


def _recall_breakdown(rep: Report, sec: Section, b: dict) -> None:
    """Recall and median |height error| by range and by box height: where the detector misses."""
    within = "".join(f", within {r:g} m {v:.3f}" for r, v in b["recall_within"].items() if v == v)
    rep.text(
        sec,
        f"Where it misses: at {thresholds_text(b['thresholds'])}, recall {b['recall']:.3f}{within}; "
        f"{b['fp_per_image']:.3f} false boxes per image. Per bin: labels, labels found (IoU >= "
        f"{b['match_iou']:g}), recall, and the median |box height error| % of those found.",
    )
    cols = ["bin", "instances", "found", "recall", "height_err_pct_median"]
    if b["by_range"] is not None:
        rep.table(sec, "recall_by_range", pd.DataFrame(b["by_range"])[cols], "By range to the landmark")
    else:
        rep.text(sec, f"No table by range: {b['range_note']}.")
    rep.table(sec, "recall_by_height", pd.DataFrame(b["by_height"])[[*cols, "false_boxes"]],
              "By box height (false boxes: by their own height)")
    rep.figure(sec, "recall_breakdown", breakdown_figure(b), "Recall against range and box height")


def _box_accuracy(rep: Report, ctx: ReportContext) -> None:
    summary = ctx.metrics["summary"]
    sec = rep.section("2. Box accuracy")
    rep.text(sec, "Per matched detection (IoU >= 0.5): a 2 % error in box height is a 2 % error in range.")
    keys = [k for k in summary if k.startswith(("iou_", "height_err", "width_err", "center_err"))]
    rep.table(sec, "box_summary", pd.DataFrame([{k: summary[k] for k in keys}]))
    rep.figure(
        sec,
        "box_errors",
        figures.box_errors(ctx.boxes),
        "Box height error against range, truncation and occlusion",
    )


def _ranging(rep: Report, ctx: ReportContext) -> None:
    ranges, camera = ctx.runs.ranges, ctx.camera
    sec = rep.section("3. Ranging")
    ok = ranges[~ranges["gated"].astype(bool)] if not ranges.empty else ranges
    mape = ok.groupby("source")["range_err_pct"].apply(lambda v: v.abs().mean()).reset_index(name="mape_pct")
    rep.text(
        sec,
        "Distance mean absolute percentage error (MAPE), as the relative-coordinate paper and the "
        "Salas Pacheco thesis report it, from truth boxes and from detector boxes; gated boxes "
        "(truncated, implausible) left out.",
    )
    rep.table(sec, "range_mape", mape)
    rep.figure(
        sec,
        "range_vs_height",
        figures.range_vs_height(ctx.boxes),
        "Range error against box-height error, with the predicted relation",
    )
    rep.figure(sec, "range_vs_distance", figures.range_vs_distance(ranges), "Range error against distance")
    rep.text(
        sec,
        f"Intrinsic focal length fy = {camera.fy:.1f} px against the Salas Pacheco thesis' "
        f"per-landmark calibration{' (none in this camera file)' if camera.calibration is None else ''}.",
    )
    calibration = _calibration_table(camera)
    if calibration is not None:
        rep.table(sec, "calibration", calibration)
    rep.table(sec, "ranging_models", ctx.ranging)
    rep.figure(
        sec, "ranging_models", figures.calibration_fit(ctx.ranging), "Range MAPE per landmark and model"
    )
    gated = ranges[ranges["gated"].astype(bool)] if not ranges.empty else ranges
    if len(gated):
        rep.table(
            sec,
            "gated_reasons",
            _gated_reasons(gated),
            caption="Boxes left out of ranging, by reason (ranges_all.csv gives each one and why)",
        )


def _calibration_table(camera: Camera) -> pd.DataFrame | None:
    """The camera file's per-landmark focal lengths beside the intrinsic fy (None without any)."""
    if camera.calibration is None or not camera.calibration.focal_px:
        return None
    return pd.DataFrame(
        [
            {"landmark": k, "focal_px": v, "vs_fy_pct": (v / camera.fy - 1) * 100}
            for k, v in camera.calibration.focal_px.items()
        ]
    )


def _gated_reasons(gated: pd.DataFrame) -> pd.DataFrame:
    """Gated boxes counted per source and reason (the text before the ``:`` of the ``gated`` column)."""
    return (
        gated.assign(reason=gated["gated"].str.split(":").str[0])
        .groupby(["source", "reason"])
        .size()
        .reset_index(name="boxes")
    )


def _pose(rep: Report, ctx: ReportContext) -> None:
    s, records = ctx.settings, ctx.runs.records
    solvers = list(dict.fromkeys(records["solver"])) if not records.empty else []
    sec = rep.section("4. Pose")
    rep.text(
        sec,
        f"Position errors in {ctx.site.units}; success rate over images that see at least "
        f"{s.min_landmarks} whole (not truncated) landmarks in their truth boxes; localized_all counts "
        "the localized images among all_images, those that see fewer whole landmarks included (cut "
        "boxes are ranged by the clipped projective model, from the part in view); crlb_median is the "
        "median Cramer-Rao bound sqrt(tr J^-1) of the estimates. The solvers weight and gate the "
        "detector's boxes with its noise "
        f"model, height sigma = hypot({s.sigma_h:g} px, {s.sigma_h_rel * 100:.2f} % of h) and centre "
        f"sigma = hypot({s.sigma_u:g} px, {s.sigma_u_rel * 100:.2f} % of w); truth boxes with 1 px.",
    )
    lengths = ("mean", "median", "p90", "max", "crlb_median")
    rep.table(sec, "pose_summary", in_units(ctx.summary, lengths, ctx.site))
    rep.figure(sec, "error_cdfs", figures.error_cdfs(records, solvers), "Position-error CDFs per source")


def _error_budget(rep: Report, ctx: ReportContext) -> None:
    sec = rep.section("5. Error budget")
    rep.text(
        sec,
        f"Median (p90) position error in {ctx.site.units} of each solver with true ranges (geometry only), "
        "with ranges from truth boxes (ranging model) and from detector boxes (detector).",
    )
    budget = analysis.error_budget(ctx.summary)
    rep.table(sec, "error_budget", in_units(budget, [c for c in budget.columns if c != "solver"], ctx.site))


def _site_maps(rep: Report, ctx: ReportContext) -> None:
    sec = rep.section("6. Site maps")
    # on a site whose classes repeat, the data-association section draws its frames' alternatives instead
    if ctx.settings.sample_maps and ctx.site.unique_classes:
        by_image = {f.image: f for f in analysis.frames(ctx.dataset, ctx.detections)}
        for image in _sample_images(ctx.primary_records, ctx.settings.sample_maps):
            rep.figure(sec, f"map_{analysis.image_key(image)}", _site_map(ctx, image, by_image[image]),
                       f"Sample pose {image}")
    rep.figure(
        sec,
        "error_heatmap",
        figures.error_heatmap(ctx.site, ctx.primary_records, title=f"{ctx.settings.primary}, detector boxes"),
        "Median position error over the floor",
    )


def _sample_images(records: pd.DataFrame, n: int) -> list[str]:
    """Up to ``n`` images: the median, lower-quartile, worst and upper-quartile error, in that order."""
    ranked = records[np.isfinite(records["error"])].sort_values("error")
    if ranked.empty:
        return []
    k = len(ranked)
    return list(dict.fromkeys(ranked["image"].iloc[[k // 2, k // 4, k - 1, 3 * k // 4]]))[:n]


def _site_map(ctx: ReportContext, image: str, frame: ImageDetections) -> Figure:
    """One pose drawn like the relative-coordinate paper's and the Salas Pacheco thesis' figures: every
    solver's estimate, the range rings and region the detector's boxes give, and the primary solver's
    95 % ellipse."""

    site, primary, records = ctx.site, ctx.settings.primary, ctx.runs.records
    recs = records[(records["image"] == image) & (records["source"] == "detector")]
    est = {r.solver: (r.x, r.y, r.heading) for r in recs.itertuples() if r.status == "ok"}
    obs, _ = observations_from_boxes(
        frame.detections, ctx.camera, site, image_size=frame.size, settings=ctx.detector_ranging
    )
    rings = [(o.landmark, o.range, o.sigma_range) for o in obs if o.range and o.sigma_range]
    region = getattr(make_solver("region").fit(obs, site), "region_", None) if len(obs) >= 2 else None
    p = recs[recs["solver"] == primary].iloc[0]
    cov = np.array([[p["cov_xx"], p["cov_xy"]], [p["cov_xy"], p["cov_yy"]]])
    ellipse = None
    if np.isfinite(cov).all():
        ellipse = confidence_ellipse(cov, 0.95, center=np.array([p["x"], p["y"]]))
    return figures.site_map(
        site,
        ctx.truth[analysis.image_key(image)],
        est,
        rings,
        region=region,
        ellipse=ellipse,
        title=f"{image}: {primary} error {_fmt_len(p['error'], site)}",
    )


def _failures(rep: Report, ctx: ReportContext) -> None:
    s, records = ctx.settings, ctx.runs.records
    sec = rep.section("7. Failures")
    fails = records[(records["status"] != "ok") & (records["source"] != "true")]
    lonely = [k for k, n in ctx.visible.items() if n < s.min_landmarks]
    rep.text(
        sec,
        f"{len(lonely)} images see fewer than {s.min_landmarks} whole landmarks (not counted in the "
        f"success rate). {len(fails)} estimates failed:",
    )
    rep.table(
        sec,
        "failures",
        fails[["image", "source", "solver", "status", "message", "n_detections", "n_gated"]],
        max_rows=200,
    )


# The page, in order; each function adds one section (the numbers in the titles follow this order).
# _looks adds its unnumbered section only when the caller measured a held-out look, tracking_section
# its own only when the caller tracked a walk.
SECTIONS: tuple[Callable[[Report, ReportContext], None], ...] = (
    _looks,
    _detector,
    _box_accuracy,
    _ranging,
    _pose,
    association_section,
    _error_budget,
    _site_maps,
    _failures,
    tracking_section,
)


def _fmt_len(v: float, site: Site) -> str:
    """A length in metres as the page shows it: cm on a metric site, else the site's own units."""
    if not math.isfinite(v):
        return "n/a"
    if site.units == "m":
        return f"{v * 100:.1f} cm"
    return f"{v / site.scale:.2f} {site.units}"
