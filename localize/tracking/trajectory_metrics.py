"""Trajectory metrics without alignment (the map frame is known) and the trajectory plot on the site map.

:func:`evaluate_trajectory` matches an estimated :class:`~.trajectory.Trajectory` with the truth by time
(:func:`~.trajectory.match_times`) and reports, in metres, seconds and degrees:

- ``ate_*``: absolute trajectory error, the position error of each matched pose, RMSE / median / max
  over every matched pose; ``*_after_fix`` from the first fix on, leaving out each kidnap's recovery
  window (from the kidnap until it is recovered, or the end), ``ate_rmse_tracking_m`` over the poses whose
  status is ``tracking``;
- ``heading_*_deg``: absolute heading error (wrapped), from the first fix on, recovery windows left out;
- ``rpe_per_m``: relative pose error per metre travelled: over every segment of ``segment`` metres along
  the truth (none across a kidnap), the translation of ``(T_i^-1 T_j)^-1 (E_i^-1 E_j)`` (SE(2)), its mean
  divided by ``segment``; ``rpe_heading_deg_per_m`` likewise for the heading;
- ``first_fix_s``: the first ``tracking`` status after the truth's start; ``converged_s``: the first
  time from which the error stays within ``threshold`` with status ``tracking`` for ``hold`` seconds;
- per kidnap, the recovery time: from the kidnap to the first such time after it (NaN: never);
- shares of poses ``tracking`` and ``lost``, and ``wrong_confident_share``: tracking but farther than
  ``wrong_distance`` from the truth.

A trajectory without status (a TUM file) counts every pose as ``tracking``.

A pose without a finite position (the tracker had none: NaN, or inf in memory) is matched and counted like
any other: it is not localized, so it never counts as ``tracking`` (nor as a first fix, nor as converged);
the ATE figures are over the matched poses with a position (``n_positioned``), and ``n_no_position`` /
``no_position_share`` say how many had none. A pose whose status is ``tracking`` without a position
(``n_tracking_no_position``) is a confident claim with nothing behind it: it counts in
``wrong_confident_share``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.config import require
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_open
from workbench.core.plotting import subplots
from workbench.core.site import Site

from .trajectory import Trajectory, match_times

METRIC_KEYS = (
    "n_truth",
    "n_estimates",
    "n_matched",
    "n_positioned",
    "n_no_position",
    "no_position_share",
    "n_tracking_no_position",
    "ate_rmse_m",
    "ate_median_m",
    "ate_max_m",
    "ate_rmse_after_fix_m",
    "ate_median_after_fix_m",
    "ate_max_after_fix_m",
    "ate_rmse_tracking_m",
    "heading_rmse_deg",
    "heading_median_deg",
    "heading_max_deg",
    "segment_m",
    "rpe_segments",
    "rpe_per_m",
    "rpe_heading_deg_per_m",
    "first_fix_s",
    "converged_s",
    "n_kidnaps",
    "recovery_max_s",
    "tracking_share",
    "lost_share",
    "wrong_confident_share",
)
ERROR_COLUMNS = (
    "time",
    "x",
    "y",
    "heading_deg",
    "true_x",
    "true_y",
    "true_heading_deg",
    "error_m",
    "heading_error_deg",
    "status",
)


@dataclass(frozen=True)
class TrajectoryEvaluation:
    """``metrics`` (:data:`METRIC_KEYS`), ``errors`` (one dict per matched pose, :data:`ERROR_COLUMNS`),
    ``recoveries`` (per kidnap: ``kidnap_s``, ``recovered_s``, ``recovery_s``), the unmatched estimates."""

    metrics: dict[str, Any]
    errors: list[dict[str, Any]]
    recoveries: list[dict[str, float]] = field(default_factory=list)
    n_unmatched: int = 0


def _stats(v: np.ndarray, prefix: str, suffix: str) -> dict[str, float]:
    v = v[np.isfinite(v)]
    if not v.size:
        return {
            f"{prefix}_rmse{suffix}": math.nan,
            f"{prefix}_median{suffix}": math.nan,
            f"{prefix}_max{suffix}": math.nan,
        }
    return {
        f"{prefix}_rmse{suffix}": float(np.sqrt(np.mean(v**2))),
        f"{prefix}_median{suffix}": float(np.median(v)),
        f"{prefix}_max{suffix}": float(v.max()),
    }


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2 * math.pi) - math.pi


def settled_from(
    t: np.ndarray, good: np.ndarray, hold: float, start: float = -math.inf, stop: float = math.inf
) -> float:
    """The first time ``t_i >= start`` (and ``< stop``) from which ``good`` holds at every pose up to
    ``t_i + hold`` (or ``stop``, or the end); NaN if none."""
    window = (t >= start) & (t < stop)
    idx = np.flatnonzero(window)
    if not len(idx):
        return math.nan
    g = good[idx]
    tt = t[idx]
    # the time of the next bad pose at or after each pose
    bad_after = np.minimum.accumulate(np.where(g, math.inf, tt)[::-1])[::-1]
    ok = g & (bad_after > np.minimum(tt + hold, stop))
    ok &= (tt + hold <= tt[-1]) | (bad_after == math.inf)  # a run that reaches the end counts
    first = np.flatnonzero(ok)
    return float(tt[first[0]]) if len(first) else math.nan


def relative_errors(
    e: np.ndarray, g: np.ndarray, s: np.ndarray, breaks: np.ndarray, segment: float
) -> tuple[np.ndarray, np.ndarray]:
    """SE(2) relative errors (translation m, heading rad) of the segments ``segment`` metres long along the
    truth's travelled distance ``s`` (poses ``e``, ``g`` ``(N, 3)``); ``breaks (N,)`` the index of the
    stretch between kidnaps each pose is in (segments do not cross one)."""
    j = np.searchsorted(s, s + segment, side="left")
    i = np.flatnonzero(j < len(s))
    j = j[i]
    i, j = i[breaks[i] == breaks[j]], j[breaks[i] == breaks[j]]
    ok = (
        np.isfinite(e[i]).all(1)
        & np.isfinite(e[j]).all(1)
        & np.isfinite(g[i]).all(1)
        & np.isfinite(g[j]).all(1)
    )
    i, j = i[ok], j[ok]

    def rel(p: np.ndarray) -> np.ndarray:
        d = p[j, :2] - p[i, :2]
        c, sn = np.cos(p[i, 2]), np.sin(p[i, 2])
        return np.column_stack(
            [c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1], _wrap(p[j, 2] - p[i, 2])]
        )

    re, rg = rel(e), rel(g)
    c, sn = np.cos(rg[:, 2]), np.sin(rg[:, 2])
    d = re[:, :2] - rg[:, :2]
    trans = np.hypot(c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1])
    return trans, np.abs(_wrap(re[:, 2] - rg[:, 2]))


def evaluate_trajectory(
    estimate: Trajectory,
    truth: Trajectory,
    *,
    segment: float = 1.0,
    threshold: float = 0.5,
    hold: float = 0.5,
    wrong_distance: float = 1.0,
    max_dt: float | None = None,
    kidnaps: Sequence[float] | None = None,
) -> TrajectoryEvaluation:
    """The metrics of the module docstring; ``kidnaps`` (seconds) overrides the truth's own."""
    _check_settings(segment, threshold, wrong_distance, hold, max_dt, kidnaps)
    ei, ti = match_times(estimate, truth, max_dt)
    if len(estimate) and not len(ei):
        raise InputError(
            f"no estimate's time matches a truth time: estimates span {estimate.t[0]:.3f} .. "
            f"{estimate.t[-1]:.3f} "
            f"s, the truth {truth.t[0]:.3f} .. {truth.t[-1]:.3f} s"
            if len(truth)
            else "the truth has no poses",
            file=estimate.source,
            field="time",
            show_value=False,
        )
    kid = np.sort(np.asarray(truth.kidnaps if kidnaps is None else kidnaps, dtype=float))
    t = estimate.t[ei]
    e = np.column_stack([estimate.x[ei], estimate.y[ei], estimate.heading[ei]])
    g = np.column_stack([truth.x[ti], truth.y[ti], truth.heading[ti]])
    status = np.array(estimate.statuses(), dtype=object)[ei] if len(ei) else np.zeros(0, object)
    err = np.hypot(e[:, 0] - g[:, 0], e[:, 1] - g[:, 1])
    herr = np.degrees(np.abs(_wrap(e[:, 2] - g[:, 2])))
    positioned = np.isfinite(e[:, 0]) & np.isfinite(e[:, 1])
    err[~positioned] = np.nan  # inf - inf is NaN already; inf - 8 is not
    claims = status == "tracking"
    tracking = claims & positioned  # no position is not localized, whatever the status says
    good = tracking & (err <= threshold)
    t0 = float(truth.t[0]) if len(truth) else math.nan
    fix = np.flatnonzero(tracking)
    t_fix = float(t[fix[0]]) if len(fix) else math.inf
    recoveries, window = [], np.zeros(len(t), bool)
    for k, tk in enumerate(kid):
        stop = float(kid[k + 1]) if k + 1 < len(kid) else math.inf
        back = settled_from(t, good, hold, tk, stop)
        recoveries.append(
            {
                "kidnap_s": float(tk),
                "recovered_s": back,
                "recovery_s": back - float(tk) if math.isfinite(back) else math.nan,
            }
        )
        window |= (t >= tk) & (t < (back if math.isfinite(back) else stop))
    after = (t >= t_fix) & ~window
    metrics: dict[str, Any] = {
        "n_truth": len(truth),
        "n_estimates": len(estimate),
        "n_matched": len(ei),
        "n_positioned": int(positioned.sum()),
        "n_no_position": int((~positioned).sum()),
        "no_position_share": float((~positioned).mean()) if len(t) else math.nan,
        "n_tracking_no_position": int((claims & ~positioned).sum()),
    }
    metrics |= _stats(err, "ate", "_m")
    metrics |= _stats(err[after], "ate", "_after_fix_m")
    metrics["ate_rmse_tracking_m"] = _stats(err[tracking], "ate", "")["ate_rmse"]
    metrics |= _stats(herr[after], "heading", "_deg")
    metrics |= _rpe(e, g, kid, t, segment)
    metrics["first_fix_s"] = t_fix - t0 if math.isfinite(t_fix) else math.nan
    metrics["converged_s"] = (
        settled_from(t, good, hold, -math.inf, float(kid[0]) if len(kid) else math.inf) - t0
    )
    metrics["n_kidnaps"] = len(kid)
    rec = [r["recovery_s"] for r in recoveries]
    metrics["recovery_max_s"] = math.nan if not rec or any(not math.isfinite(r) for r in rec) else max(rec)
    n = max(len(t), 1)
    metrics["tracking_share"] = float(tracking.sum()) / n if len(t) else math.nan
    metrics["lost_share"] = float((status == "lost").sum()) / n if len(t) else math.nan
    wrong = claims & (~positioned | (err > wrong_distance))
    metrics["wrong_confident_share"] = float(wrong.sum()) / n if len(t) else math.nan
    errors = [
        {
            "time": float(t[k]),
            "x": float(e[k, 0]),
            "y": float(e[k, 1]),
            "heading_deg": math.degrees(e[k, 2]),
            "true_x": float(g[k, 0]),
            "true_y": float(g[k, 1]),
            "true_heading_deg": math.degrees(g[k, 2]),
            "error_m": float(err[k]),
            "heading_error_deg": float(herr[k]),
            "status": str(status[k]),
        }
        for k in range(len(t))
    ]
    return TrajectoryEvaluation(metrics, errors, recoveries, len(estimate) - len(ei))


# a segment, threshold or distance outside these (metres) is a typo, not a setting; 1e-300 m segments
# would divide the relative error into infinity
MIN_DISTANCE, MAX_DISTANCE = 1e-6, 1e6
MAX_SECONDS = 1e6  # a hold or a matching tolerance past this (11 days) likewise


def _check_settings(
    segment: float,
    threshold: float,
    wrong_distance: float,
    hold: float,
    max_dt: float | None,
    kidnaps: Sequence[float] | None,
) -> None:
    """Every setting finite and within its range."""
    for name, v in (("segment", segment), ("threshold", threshold), ("wrong_distance", wrong_distance)):
        require(
            math.isfinite(v) and MIN_DISTANCE <= v <= MAX_DISTANCE,
            name,
            f"be a distance from {MIN_DISTANCE:g} to {MAX_DISTANCE:g} metres",
            v,
        )
    require(math.isfinite(hold) and 0 <= hold <= MAX_SECONDS, "hold", f"be 0 to {MAX_SECONDS:g} s", hold)
    if max_dt is not None:
        require(
            math.isfinite(max_dt) and 0 < max_dt <= MAX_SECONDS,
            "max_dt",
            f"be a positive time up to {MAX_SECONDS:g} s",
            max_dt,
        )
    if kidnaps is not None:
        bad = [k for k in kidnaps if not math.isfinite(k)]
        require(not bad, "kidnaps", "be finite times in seconds", list(kidnaps))


def _rpe(e: np.ndarray, g: np.ndarray, kid: np.ndarray, t: np.ndarray, segment: float) -> dict[str, Any]:
    out: dict[str, Any] = {
        "segment_m": segment,
        "rpe_segments": 0,
        "rpe_per_m": math.nan,
        "rpe_heading_deg_per_m": math.nan,
    }
    if len(t) < 2:
        return out
    breaks = np.searchsorted(kid, t, side="right")
    step = np.hypot(*np.diff(g[:, :2], axis=0).T)
    step[np.diff(breaks) != 0] = 0.0  # a teleport is not travelled
    s = np.concatenate([[0.0], np.cumsum(np.nan_to_num(step))])
    trans, head = relative_errors(e, g, s, breaks, segment)
    if len(trans):
        out |= {
            "rpe_segments": len(trans),
            "rpe_per_m": float(trans.mean()) / segment,
            "rpe_heading_deg_per_m": float(np.degrees(head.mean())) / segment,
        }
    return out


# --- the plot --------------------------------------------------------------------------------


def draw_site(ax: Any, site: Site) -> None:
    """Floor, walls (solid pieces) and landmark footprints in metres."""
    floor = np.vstack([site.floor, site.floor[:1]])
    ax.plot(floor[:, 0], floor[:, 1], "k-", lw=1.2)
    for a, b in site.occluders:
        ax.plot([a[0], b[0]], [a[1], b[1]], "-", color="0.35", lw=1.6)
    for lm in site.landmarks:
        fp = np.vstack([lm.footprint(), lm.footprint()[:1]])
        ax.fill(fp[:, 0], fp[:, 1], color="tab:gray", alpha=0.6, lw=0)
    ax.set_aspect("equal")


def trajectory_figure(
    truth: Trajectory,
    estimate: Trajectory,
    *,
    site: Site | None = None,
    kidnaps: Sequence[float] | None = None,
    title: str = "",
) -> Any:
    """The estimated trajectory (coloured by status) against the truth, on the site map when given."""
    shown = np.isfinite(estimate.x) & np.isfinite(estimate.y)  # a pose without a position is not drawn
    x0 = min(np.nanmin(truth.x, initial=0), np.min(estimate.x[shown], initial=0))
    fig, ax = subplots(figsize=(9, 5) if site is None or _wide(site) else (6, 7), dpi=120)
    if site is not None:
        draw_site(ax, site)
    ax.plot(truth.x, truth.y, "-", color="k", lw=1.0, label="truth")
    status = np.array(estimate.statuses(), dtype=object)
    styles = {
        "tracking": ("tab:blue", "tracking"),
        "lost": ("tab:red", "lost"),
        "initializing": ("0.6", "initializing"),
    }
    for name, (colour, label) in styles.items():
        m = (status == name) & shown
        if m.any():
            ax.scatter(estimate.x[m], estimate.y[m], s=3, color=colour, label=f"estimate ({label})", zorder=3)
    kid = truth.kidnaps if kidnaps is None else tuple(kidnaps)
    for k, tk in enumerate(kid):
        i = int(np.clip(np.searchsorted(truth.t, tk), 0, len(truth) - 1)) if len(truth) else None
        if i is not None:
            ax.plot(
                truth.x[i], truth.y[i], "x", color="tab:red", ms=9, mew=2, label="kidnap" if k == 0 else None
            )
    if len(truth):
        ax.plot(truth.x[0], truth.y[0], "o", color="k", mfc="none", ms=8, label="start")
    if site is None:
        ax.set_aspect("equal")
        ax.set_xlim(left=x0 - 0.5)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def _wide(site: Site) -> bool:
    x0, y0, x1, y1 = site.bounds
    return (x1 - x0) >= (y1 - y0)


def plot_trajectory(path: str | Path, truth: Trajectory, estimate: Trajectory, **kwargs: Any) -> Path:
    """:func:`trajectory_figure` written to ``path`` (PNG, atomically)."""
    fig = trajectory_figure(truth, estimate, **kwargs)
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png")
    return Path(path)
