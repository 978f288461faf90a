"""``lwb evaluate-poses`` on trajectories: the handler's trajectory branch (:mod:`~.cli` dispatches here)."""

from __future__ import annotations

import argparse
import math
from typing import Any

from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_write_json, json_safe
from workbench.core.output_folders import output_folder

from ..evaluate import evaluate_trajectory_files
from ..io import write_csv
from ..tracking.trajectory import MAX_TIME
from ..tracking.trajectory_metrics import (
    ERROR_COLUMNS,
    MAX_DISTANCE,
    MAX_SECONDS,
    MIN_DISTANCE,
    plot_trajectory,
)
from ..tracking.truth import FPS_RANGE


def parse_times(text: str | None) -> list[float] | None:
    """``"12.5,40"`` -> ``[12.5, 40.0]`` (seconds, finite, within :data:`~.trajectory.MAX_TIME`); None
    stays None. Whether each lies within the truth is checked when the truth is read."""
    if text is None:
        return None
    out = []
    for part in (p.strip() for p in text.split(",")):
        try:
            v = float(part)
        except ValueError:
            raise InputError(
                "must be times in seconds, comma-separated", field="--kidnaps", value=text
            ) from None
        if not (math.isfinite(v) and abs(v) <= MAX_TIME):
            raise InputError(
                f"must be finite times in seconds (within +-{MAX_TIME:g})", field="--kidnaps", value=text
            )
        out.append(v)
    return out


def check_options(args: argparse.Namespace) -> None:
    """``--fps``, ``--segment``, ``--threshold`` and ``--t-max-diff`` within their ranges, before any file
    is read (``--align`` is a choice argparse checks)."""
    lo, hi = FPS_RANGE
    if args.fps is not None and not lo <= args.fps <= hi:
        raise InputError(
            f"must be a frame rate from {lo:g} to {hi:g} frames per second", field="--fps", value=args.fps
        )
    for flag, v in (("--segment", args.segment), ("--threshold", args.threshold)):
        if not (math.isfinite(v) and MIN_DISTANCE <= v <= MAX_DISTANCE):
            raise InputError(
                f"must be a length from {MIN_DISTANCE:g} to {MAX_DISTANCE:g} site units", field=flag, value=v
            )
    dt = args.t_max_diff
    if not (math.isfinite(dt) and 0 < dt <= MAX_SECONDS):
        raise InputError(
            f"must be a time difference above 0 and at most {MAX_SECONDS:g} seconds", field="--t-max-diff",
            value=dt,
        )


SHOWN = (
    ("ate_rmse_m", "ATE RMSE", "m"),
    ("ate_median_m", "ATE median", "m"),
    ("ate_max_m", "ATE max", "m"),
    ("ate_rmse_after_fix_m", "ATE RMSE after the first fix", "m"),
    ("ate_max_after_fix_m", "ATE max after the first fix", "m"),
    ("heading_rmse_deg", "heading RMSE after the first fix", "deg"),
    ("rpe_per_m", "relative error per metre", "m/m"),
    ("rpe_heading_deg_per_m", "relative heading error per metre", "deg/m"),
    ("first_fix_s", "time to first fix", "s"),
    ("converged_s", "time to a fix within the threshold", "s"),
    ("recovery_max_s", "longest recovery after a kidnap", "s"),
    ("noticed_max_s", "longest wait to notice a kidnap", "s"),
    ("tracking_share", "share tracking", ""),
    ("lost_share", "share lost", ""),
    ("wrong_confident_share", "share tracking but > 1 m off", ""),
    ("nees_in_band_share", "share tracking with NEES in 95% band", ""),
)


def summary_lines(ev: Any) -> list[str]:
    m = ev.metrics
    lines = [
        f"trajectory: {m['n_matched']} of {m['n_estimates']} poses matched with {m['n_truth']} truth poses "
        f"by time (within {m['t_max_diff_s']:g} s)"
    ]
    if m.get("align") == "se2":
        lines.append(
            f"  aligned (--align se2: least-squares rotation and translation in the plane, no scale, over "
            f"{m['n_positioned']} poses): rotated {m['align_rotation_deg']:.4g} deg, moved "
            f"({m['align_tx_m']:.4g}, {m['align_ty_m']:.4g}) m"
        )
    if m.get("n_no_position"):
        lines.append(
            f"  {m['n_no_position']} of the {m['n_matched']} matched poses ({m['no_position_share']:.1%}) "
            f"have no position: not localized; the ATE is over the {m['n_positioned']} with one"
        )
    if m.get("n_tracking_no_position"):
        lines.append(
            f"  {m['n_tracking_no_position']} of them have status tracking: counted as tracking but wrong"
        )
    for key, label, unit in SHOWN:
        v = m.get(key)
        text = "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.4g}"
        lines.append(f"  {label:<38} {text} {unit}".rstrip())
    if m.get("n_nees_no_covariance"):
        lines.append(
            f"  {m['n_nees_no_covariance']} of the tracking poses have no covariance: the NEES share leaves "
            f"them out (it is over {m['n_nees']})"
        )
    if m.get("n_nees"):
        lines.append(
            f"  NEES band (chi-square, 2 dof, 95 %): {m['nees_band_low']:.4g} .. {m['nees_band_high']:.4g}; "
            f"below {m['nees_below_band_share']:.1%} (covariance too large), above "
            f"{m['nees_above_band_share']:.1%} (too small)"
        )
    for k, r in enumerate(ev.recoveries, start=1):
        rec, noticed = r["recovery_s"], r["noticed_s"]
        lines.append(
            f"  kidnap {k} at {r['kidnap_s']:.2f} s: "
            + (f"recovered after {rec:.2f} s" if math.isfinite(rec) else "not recovered")
            + (f", noticed after {noticed:.2f} s" if math.isfinite(noticed) else ", never noticed")
        )
    return lines


def plane_lines(est: Any, tru: Any) -> list[str]:
    """What became of a TUM file's third dimension: one line per TUM input."""
    from ..tracking.trajectory import TUM_PLANE

    lines = []
    for name, tr in (("estimate", est), ("truth", tru)):
        z = tr.extra.get("z") if tr.extra else None
        if z is not None and len(z):
            lines.append(
                f"{name} {tr.source}: TUM, metres, taken on {TUM_PLANE}; tz spans "
                f"{float(z.min()):.4g} .. {float(z.max()):.4g} m"
            )
    return lines


def evaluate_trajectories(args: argparse.Namespace, site: Any) -> int:
    """Evaluate ``args.estimates`` (a trajectory) against ``args.truth``; print, and write ``--out``."""
    if args.ranges is not None:
        raise InputError(
            "--ranges is for per-image poses, not trajectories", field="--ranges", value=str(args.ranges)
        )
    check_options(args)
    ev, est, tru = evaluate_trajectory_files(
        args.estimates,
        args.truth,
        site=site,
        fps=args.fps,
        kidnaps=parse_times(args.kidnaps),
        segment=args.segment,
        threshold=args.threshold,
        max_dt=args.t_max_diff,
        align=args.align,
    )
    print("\n".join(plane_lines(est, tru) + summary_lines(ev)))
    if ev.n_unmatched:
        print(f"{ev.n_unmatched} estimated pose(s) have no truth pose at their time and were not scored")
    if args.out:
        write_trajectory_evaluation(args.out, ev, est, tru, site)
        print(f"wrote {args.out}/trajectory_metrics.json, trajectory_errors.csv, trajectory.png")
    return 0


def write_trajectory_evaluation(out: Any, ev: Any, est: Any, tru: Any, site: Any) -> None:
    """trajectory_metrics.json (metrics, recoveries), trajectory_errors.csv and trajectory.png in ``out``."""
    with output_folder(out, overwrite=True, command="evaluate-poses") as build:
        atomic_write_json(
            build / "trajectory_metrics.json",
            json_safe(
                {
                    "metrics": ev.metrics,
                    "recoveries": ev.recoveries,
                    "n_unmatched": ev.n_unmatched,
                    "units": "m",
                }
            ),
        )
        write_csv(build / "trajectory_errors.csv", ev.errors, ERROR_COLUMNS)
        name = site.name if site is not None else ""
        plot_trajectory(
            build / "trajectory.png",
            tru,
            est,
            site=site,
            title=f"{name} trajectory: ATE RMSE {ev.metrics['ate_rmse_m']:.3f} m".strip(),
        )
