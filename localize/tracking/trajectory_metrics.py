"""Trajectory metrics, without alignment (the map frame is known) or aligned in the plane, and the
trajectory plot on the site map.

:func:`evaluate_trajectory` matches an estimated :class:`~.trajectory.Trajectory` with the truth by time
(:func:`~.trajectory.match_times`: evo's association, within ``max_dt``, 0.01 s by default), aligns the
estimate when asked (``align="se2"``: :func:`align_se2`, Umeyama's least-squares rotation and translation
in the plane, no scale, over every matched pose with a position, as ``evo_ape --align`` does in 3D) and
reports, in metres, seconds and degrees:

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
- per kidnap, the recovery time: from the kidnap to the first such time after it (NaN: never), and the
  time it was noticed (``noticed_s``): from the kidnap to the first pose that is not ``tracking`` farther
  than ``wrong_distance`` from the truth (the filter says it is lost, or it is right; NaN: never);
  ``noticed_max_s`` the longest;
- shares of poses ``tracking`` and ``lost``, and ``wrong_confident_share``: tracking but farther than
  ``wrong_distance`` from the truth;
- ``nees_in_band_share``: over the ``tracking`` poses with a position and a covariance (``n_nees``), the
  share whose normalized estimation error squared ``e^T C^-1 e`` (``e`` the position error, ``C`` the
  reported 2 x 2 position covariance) lies inside the chi-square 95 % band of 2 degrees of freedom
  (:data:`NEES_BAND`, 2.5 % to 97.5 %): about 0.95 when the covariance is honest, lower when it is too
  small (``nees_above_band_share``) or too large (``nees_below_band_share``). A pose without a
  covariance (none in the file, or NaN) is left out and counted (``n_nees_no_covariance``); one that is
  not positive definite (a zero variance) claims a certainty it cannot have and counts as outside the band.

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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from workbench.core.config import require
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_open
from workbench.core.plotting import subplots
from workbench.core.site import Site

from .trajectory import T_MAX_DIFF, Trajectory, match_times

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
    "noticed_max_s",
    "tracking_share",
    "lost_share",
    "wrong_confident_share",
    "nees_in_band_share",
    "nees_below_band_share",
    "nees_above_band_share",
    "n_nees",
    "n_nees_no_covariance",
    "nees_band_low",
    "nees_band_high",
    "t_max_diff_s",
    "align",
    "align_rotation_deg",
    "align_tx_m",
    "align_ty_m",
)
ALIGNMENTS = ("none", "se2")
NEES_DOF = 2  # the position in the plane
NEES_BAND = (float(chi2.ppf(0.025, NEES_DOF)), float(chi2.ppf(0.975, NEES_DOF)))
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
    ``recoveries`` (per kidnap: ``kidnap_s``, ``recovered_s``, ``recovery_s``, ``noticed_s``), the unmatched
    estimates."""

    metrics: dict[str, Any]
    errors: list[dict[str, Any]]
    recoveries: list[dict[str, float]] = field(default_factory=list)
    n_unmatched: int = 0
    aligned: Trajectory | None = None  # the estimate moved into the truth's frame (align="se2")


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


def _longest(times: list[float]) -> float:
    """The longest of the per-kidnap ``times``; NaN when there are none or one never happened."""
    return math.nan if not times or any(not math.isfinite(v) for v in times) else max(times)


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
    max_dt: float = T_MAX_DIFF,
    kidnaps: Sequence[float] | None = None,
    align: str = "none",
) -> TrajectoryEvaluation:
    """The metrics of the module docstring; ``kidnaps`` (seconds) overrides the truth's own; ``align``
    one of :data:`ALIGNMENTS`."""
    _check_settings(segment, threshold, wrong_distance, hold, max_dt, kidnaps)
    require(align in ALIGNMENTS, "align", f"be one of {', '.join(ALIGNMENTS)}", align)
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
    alignment, aligned = (math.nan, math.nan, math.nan), None
    if align == "se2":
        alignment = align_se2(estimate.xy[ei], truth.xy[ti], estimate.source)
        estimate = aligned = transform_se2(estimate, *alignment)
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
    wrong = claims & (~positioned | (err > wrong_distance))
    recoveries, window = [], np.zeros(len(t), bool)
    for k, tk in enumerate(kid):
        stop = float(kid[k + 1]) if k + 1 < len(kid) else math.inf
        back = settled_from(t, good, hold, tk, stop)
        noticed = np.flatnonzero((t >= tk) & (t < stop) & ~wrong)
        recoveries.append(
            {
                "kidnap_s": float(tk),
                "recovered_s": back,
                "recovery_s": back - float(tk) if math.isfinite(back) else math.nan,
                "noticed_s": float(t[noticed[0]]) - float(tk) if len(noticed) else math.nan,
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
    metrics["recovery_max_s"] = _longest(rec)
    metrics["noticed_max_s"] = _longest([r["noticed_s"] for r in recoveries])
    n = max(len(t), 1)
    metrics["tracking_share"] = float(tracking.sum()) / n if len(t) else math.nan
    metrics["lost_share"] = float((status == "lost").sum()) / n if len(t) else math.nan
    metrics["wrong_confident_share"] = float(wrong.sum()) / n if len(t) else math.nan
    cov = estimate.covariance[ei] if estimate.covariance is not None else None
    metrics |= nees_share(e[:, :2] - g[:, :2], cov, tracking)
    metrics |= {
        "t_max_diff_s": max_dt,
        "align": align,
        "align_rotation_deg": math.degrees(alignment[0]),
        "align_tx_m": alignment[1],
        "align_ty_m": alignment[2],
    }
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
    return TrajectoryEvaluation(metrics, errors, recoveries, len(estimate) - len(ei), aligned)


def nees(error: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``e^T C^-1 e`` of each position error ``(N, 2)`` with its covariance ``(N, 2, 2)`` (or larger: the
    top-left 2 x 2 block); NaN where the covariance has a NaN, inf where it is not positive definite."""
    cxx, cxy, cyy = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    det = cxx * cyy - cxy**2
    ex, ey = error[:, 0], error[:, 1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        out = (cyy * ex**2 - 2 * cxy * ex * ey + cxx * ey**2) / det
    out = np.where((cxx > 0) & (det > 0) & np.isfinite(out), out, math.inf)
    return np.where(np.isnan(det), math.nan, out)


def nees_share(error: np.ndarray, cov: np.ndarray | None, tracking: np.ndarray) -> dict[str, Any]:
    """The NEES figures of the module docstring over the poses ``tracking`` (with a position)."""
    n_tracking = int(tracking.sum())
    if cov is None:
        v = np.zeros(0)
    else:
        v = nees(error[tracking], cov[tracking])
        v = v[~np.isnan(v)]
    lo, hi = NEES_BAND
    inside = (v >= lo) & (v <= hi)
    return {
        "nees_in_band_share": float(inside.mean()) if len(v) else math.nan,
        "nees_below_band_share": float((v < lo).mean()) if len(v) else math.nan,
        "nees_above_band_share": float((v > hi).mean()) if len(v) else math.nan,
        "n_nees": len(v),
        "n_nees_no_covariance": n_tracking - len(v),
        "nees_band_low": lo,
        "nees_band_high": hi,
    }


def align_se2(src: np.ndarray, dst: np.ndarray, file: str = "") -> tuple[float, float, float]:
    """``(angle, tx, ty)`` (radians, metres) of the rotation and translation in the plane, no scale,
    that bring the points ``src (N, 2)`` nearest to ``dst`` in the least-squares sense (Umeyama, 1991,
    with scale 1); pairs without a finite position are left out. At least two distinct positions are
    needed, else an InputError naming ``file``."""
    ok = np.isfinite(src).all(1) & np.isfinite(dst).all(1)
    src, dst = src[ok], dst[ok]
    mu_s, mu_d = src.mean(0) if len(src) else np.zeros(2), dst.mean(0) if len(dst) else np.zeros(2)
    spread = min(np.abs(src - mu_s).max(initial=0.0), np.abs(dst - mu_d).max(initial=0.0))
    if len(src) < 2 or not spread > 1e-9 * max(1.0, float(np.abs(mu_s).max()), float(np.abs(mu_d).max())):
        raise InputError(
            "--align se2 needs at least 2 matched poses with a position at distinct places "
            f"(got {len(src)} with a position)",
            file=file,
            field="--align",
            show_value=False,
        )
    sigma = (dst - mu_d).T @ (src - mu_s) / len(src)
    u, _, vt = np.linalg.svd(sigma)
    w = np.diag([1.0, np.sign(np.linalg.det(u) * np.linalg.det(vt)) or 1.0])
    r = u @ w @ vt
    t = mu_d - r @ mu_s
    return math.atan2(r[1, 0], r[0, 0]), float(t[0]), float(t[1])


def transform_se2(trajectory: Trajectory, angle: float, tx: float, ty: float) -> Trajectory:
    """``trajectory`` rotated by ``angle`` about the origin, then moved by ``(tx, ty)``: positions,
    headings and the position covariance (``R C R^T``)."""
    c, s = math.cos(angle), math.sin(angle)
    x = c * trajectory.x - s * trajectory.y + tx
    y = s * trajectory.x + c * trajectory.y + ty
    cov = trajectory.covariance
    if cov is not None:
        r = np.eye(3)
        r[:2, :2] = [[c, -s], [s, c]]
        cov = r @ cov @ r.T
    return replace(trajectory, x=x, y=y, heading=trajectory.heading + angle, covariance=cov)


# a segment, threshold or distance outside these (metres) is a typo, not a setting; 1e-300 m segments
# would divide the relative error into infinity
MIN_DISTANCE, MAX_DISTANCE = 1e-6, 1e6
MAX_SECONDS = 1e6  # a hold or a matching tolerance past this (11 days) likewise


def _check_settings(
    segment: float,
    threshold: float,
    wrong_distance: float,
    hold: float,
    max_dt: float,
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
