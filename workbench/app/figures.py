"""The report's pictures: each function takes plain data and returns a matplotlib Figure (Agg backend)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from workbench.core.plotting import subplots
from workbench.core.site import Site
from workbench.core.walls import solid_segments


def _legend(ax: Any, **kwargs: Any) -> None:
    """A legend only when something is labelled (an empty panel says so instead of warning)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kwargs)
    else:
        ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes, color="gray")


def pr_curves(metrics: Mapping[str, Any]) -> Any:
    """Precision against recall per class (COCOeval at IoU 0.5)."""
    fig, ax = subplots(figsize=(6, 4.5))
    curve = metrics.get("pr_curve", {})
    recall = np.asarray(curve.get("recall", []), dtype=float)
    for name, prec in curve.get("precision", {}).items():
        p = np.asarray(prec, dtype=float)
        if p.size == recall.size and p.size and np.isfinite(p).any():
            ax.plot(recall, p, label=name, lw=1.3)
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    _legend(ax, fontsize=7, ncol=2)
    ax.set_title("PR curves (IoU 0.5)")
    return fig


def confusion(metrics: Mapping[str, Any]) -> Any:
    labels = metrics["confusion"]["labels"]
    m = np.asarray(metrics["confusion"]["matrix"], dtype=float)
    fig, ax = subplots(figsize=(0.5 * len(labels) + 2.5, 0.5 * len(labels) + 2))
    ax.imshow(np.log1p(m), cmap="Blues")
    ax.set_xticks(range(len(labels)), [*labels[:-1], "missed"], rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(len(labels)), labels, fontsize=7)
    for (i, j), v in np.ndenumerate(m):
        if v:
            ax.text(j, i, int(v), ha="center", va="center", fontsize=6)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true (last row: background = false positives)")
    return fig


def box_errors(table: pd.DataFrame) -> Any:
    """|height error| % against true range, coloured by truncation, and against visible fraction."""
    fig, axes = subplots(1, 2, figsize=(10, 4))
    if not table.empty:
        t = table[np.isfinite(table["true_range"])]
        for trunc, colour in ((False, "tab:blue"), (True, "tab:red")):
            s = t[t["truncated"] == trunc]
            axes[0].scatter(
                s["true_range"],
                s["height_err_pct"].abs(),
                s=8,
                c=colour,
                alpha=0.6,
                label="truncated" if trunc else "whole",
            )
        axes[1].scatter(table["visible_fraction"], table["height_err_pct"].abs(), s=8, alpha=0.6)
    axes[0].set_xlabel("true range")
    axes[0].set_ylabel("|box height error| (%)")
    _legend(axes[0], fontsize=8)
    axes[1].set_xlabel("visible fraction (occlusion)")
    axes[1].set_ylabel("|box height error| (%)")
    for ax in axes:
        ax.grid(alpha=0.3)
    return fig


def range_vs_height(table: pd.DataFrame) -> Any:
    """Range error % against box-height error %, with the predicted relation dD/D = -dh/h drawn over it."""
    fig, ax = subplots(figsize=(6, 4.5))
    t = (
        table[np.isfinite(table.get("range_err_det_pct", pd.Series(dtype=float)))]
        if not table.empty
        else table
    )
    if not t.empty:
        dh, dr = t["height_err_pct"].to_numpy(float), t["range_err_det_pct"].to_numpy(float)
        lim = float(np.nanpercentile(np.abs(dh), 99)) + 1
        # a few boxes cut by the border or hidden behind a nearer landmark range hundreds of % long;
        # drawn at the edge, they leave the scale to the relation the plot is about
        ylim = max(2 * lim, 1.2 * float(np.nanpercentile(np.abs(dr), 95)))
        out = np.abs(dr) > ylim
        ax.scatter(dh[~out], dr[~out], s=8, alpha=0.6, label="matched detections")
        if out.any():
            ax.scatter(dh[out], np.sign(dr[out]) * 0.97 * ylim, s=14, marker="^", color="C3",
                       label=f"{int(out.sum())} beyond ±{ylim:.0f} %, drawn at the edge")
            ax.set_ylim(-ylim, ylim)
        x = np.linspace(-lim, lim, 50)
        ax.plot(x, 100 * (1 / (1 + x / 100) - 1), "k--", lw=1, label="predicted: D ∝ 1/h")
        ax.set_xlim(-lim, lim)
    ax.set_xlabel("box height error (%)")
    ax.set_ylabel("range error (%)")
    ax.grid(alpha=0.3)
    _legend(ax, fontsize=8)
    return fig


def range_vs_distance(ranges: pd.DataFrame) -> Any:
    """Range error % against true range, for truth boxes and detector boxes."""
    fig, ax = subplots(figsize=(6, 4.5))
    if not ranges.empty:
        ok = ranges[~ranges["gated"].astype(bool) & np.isfinite(ranges["range_err_pct"])]
        for source, marker in (("gt_boxes", "o"), ("detector", "x")):
            s = ok[ok["source"] == source]
            ax.scatter(s["true_range"], s["range_err_pct"], s=8, marker=marker, alpha=0.5, label=source)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("true range")
    ax.set_ylabel("range error (%)")
    ax.grid(alpha=0.3)
    _legend(ax, fontsize=8)
    return fig


def error_cdfs(records: pd.DataFrame, solvers: Sequence[str]) -> Any:
    """Position-error CDF per solver; one panel per source (true ranges, truth boxes, detector boxes)."""
    sources = [s for s in ("true", "gt_boxes", "detector") if s in set(records["source"])]
    fig, axes = subplots(
        1, max(len(sources), 1), figsize=(4.2 * max(len(sources), 1), 3.8), squeeze=False
    )
    for ax, source in zip(axes[0], sources):
        for solver in solvers:
            g = records[(records["source"] == source) & (records["solver"] == solver)]
            e = np.sort(g["error"].dropna().to_numpy())
            if len(g) and e.size:
                ax.step(e, np.arange(1, e.size + 1) / len(g), where="post", label=solver)
        ax.set_xscale("log")
        ax.set_title(source)
        ax.set_xlabel("position error")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("fraction of images")
    _legend(axes[0][-1], fontsize=7)
    return fig


def draw_site(ax: Any, site: Site, s: float, *, labels: bool = True) -> None:
    """The floor outline, the walls with their door openings, room names and the landmarks' footprints
    (named by class when ``labels``) on ``ax``, in site units (``s`` metres a unit)."""
    floor = np.vstack([site.floor, site.floor[:1]]) / s
    ax.plot(floor[:, 0], floor[:, 1], "k-", lw=1.5)
    for a, b in solid_segments(site.walls) / s if site.walls else ():
        ax.plot([a[0], b[0]], [a[1], b[1]], "-", color="0.35", lw=1.6)
    for room in site.rooms:
        c = np.asarray(room.polygon, dtype=float).mean(0) / s
        ax.text(c[0], c[1], room.name, fontsize=6, color="0.45", ha="center", va="center", style="italic")
    for lm in site.landmarks:
        fp = np.vstack([lm.footprint(), lm.footprint()[:1]]) / s
        ax.fill(fp[:, 0], fp[:, 1], color="tab:gray", alpha=0.5)
        if labels:
            ax.text(lm.x / s, lm.y / s, lm.class_name, fontsize=6, ha="center", va="center")
    ax.set_aspect("equal")


def site_map(
    site: Site,
    true_pose: Any,
    estimates: Mapping[str, tuple[float, float, float]],
    rings: Sequence[tuple[str, float, float]],
    *,
    region: Any = None,
    ellipse: tuple[np.ndarray, np.ndarray, float] | None = None,
    title: str = "",
) -> Any:
    """One pose on the map, like the relative-coordinate paper's and the Salas Pacheco thesis'
    figures: landmarks, range rings with their error
    bounds (``rings``: landmark, range, sigma in metres), the region, the estimates, the 95 % ellipse."""
    from matplotlib.patches import Ellipse

    s = site.scale
    fig, ax = subplots(figsize=(7.5, 5))
    draw_site(ax, site, s)
    if region is not None and getattr(region, "cells", None) is not None and len(region.cells):
        c = np.asarray(region.cells) / s
        ax.scatter(c[:, 0], c[:, 1], s=1, c="tab:orange", alpha=0.3, label="region", marker="s")
    t = np.linspace(0, 2 * math.pi, 200)
    for name, rng, sigma in rings:
        lm = site.landmark(name)
        for r, style in ((rng, "-"), (rng - 2 * sigma, ":"), (rng + 2 * sigma, ":")):
            if r > 0:
                ax.plot(
                    (lm.x + r * np.cos(t)) / s, (lm.y + r * np.sin(t)) / s, style, color="tab:blue", lw=0.7
                )
    ax.plot(true_pose.x / s, true_pose.y / s, "k*", ms=12, label="true pose")
    if math.isfinite(true_pose.theta):
        ax.arrow(
            true_pose.x / s,
            true_pose.y / s,
            0.4 / s * math.cos(true_pose.theta),
            0.4 / s * math.sin(true_pose.theta),
            width=0.02 / s,
            color="k",
        )
    markers = "ovs^Dp"
    for k, (solver, (x, y, _h)) in enumerate(estimates.items()):
        if math.isfinite(x) and math.isfinite(y):
            ax.plot(x / s, y / s, markers[k % len(markers)], ms=6, mfc="none", label=solver)
    if ellipse is not None:
        center, axes_len, angle = ellipse
        ax.add_patch(
            Ellipse(
                np.asarray(center) / s,
                2 * axes_len[0] / s,
                2 * axes_len[1] / s,
                angle=math.degrees(angle),
                fill=False,
                color="tab:red",
                lw=1.2,
                label="95 % ellipse",
            )
        )
    x0, y0, x1, y1 = site.bounds
    ax.set_xlim(x0 / s - 0.3 / s, x1 / s + 0.3 / s)
    ax.set_ylim(y0 / s - 0.3 / s, y1 / s + 0.3 / s)
    ax.set_xlabel(f"x ({site.units})")
    ax.set_ylabel(f"y ({site.units})")
    _legend(ax, fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title(title, fontsize=9)
    return fig


def error_heatmap(site: Site, records: pd.DataFrame, *, cell: float = 0.5, title: str = "") -> Any:
    """Median position error per floor cell (``cell`` metres) at the true camera positions."""
    s = site.scale
    x0, y0, x1, y1 = site.bounds
    nx, ny = max(1, math.ceil((x1 - x0) / cell)), max(1, math.ceil((y1 - y0) / cell))
    grid = np.full((ny, nx), np.nan)
    ok = records[np.isfinite(records["error"])]
    ix = np.clip(((ok["true_x"] - x0) / cell).astype(int), 0, nx - 1)
    iy = np.clip(((ok["true_y"] - y0) / cell).astype(int), 0, ny - 1)
    for (i, j), g in ok.groupby([iy, ix]):
        grid[i, j] = g["error"].median() / s
    fig, ax = subplots(figsize=(6, 5))
    im = ax.imshow(grid, origin="lower", extent=(x0 / s, x1 / s, y0 / s, y1 / s), cmap="viridis")
    fig.colorbar(im, ax=ax, label=f"median position error ({site.units})")
    draw_site(ax, site, s)
    ax.set_title(title, fontsize=9)
    return fig


def calibration_fit(comparison: pd.DataFrame) -> Any:
    """Range MAPE per landmark for each ranging model (bars)."""
    fig, ax = subplots(figsize=(8, 4))
    if not comparison.empty:
        pivot = comparison.pivot_table(index="landmark", columns="model", values="mape_pct")
        pivot.plot.bar(ax=ax)
    ax.set_ylabel("range MAPE (%) from truth boxes")
    ax.grid(alpha=0.3, axis="y")
    _legend(ax, fontsize=7)
    fig.tight_layout()
    return fig
