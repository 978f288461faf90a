"""``lwb track``'s outputs: follow a moving camera through a video, an image folder or a live camera.

The frames and the filter's loop are :mod:`workbench.localize.tracking.tracker`'s. Writes into OUT:

* ``trajectory.csv``: :data:`TRAJECTORY_COLUMNS`, one row per frame, in the site's units
  (covariances in units squared, ``cov_tt`` the heading variance in deg^2);
* ``trajectory.tum``: the TUM format (``time tx ty tz qx qy qz qw``), which evo reads;
* optionally an annotated video: the boxes and a map inset with the particles and the estimate.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.camera import Camera, Pose
from workbench.core.site import Site
from workbench.localize.io import write_csv
from workbench.localize.tracking.tracker import FILTER_COUNTS, TrackRecord, TrackResult
from workbench.localize.tracking.trajectory import CSV_COLUMNS, write_tum

# the trajectory CSV's columns, and per frame what the filter left out: boxes past its per-frame cap or
# no detection at all (dropped_boxes), an odometry step beyond max_speed (skipped_motion, 0 or 1)
TRAJECTORY_COLUMNS = (*CSV_COLUMNS, "dropped_boxes", "skipped_motion")
LONG_GAP = 10.0  # seconds between frames that the summary names: the filter predicts across them at once



# --- outputs -----------------------------------------------------------------------------------


def _num(v: float) -> str:
    return f"{v:.10g}" if math.isfinite(v) else ""


def trajectory_rows(records: Iterable[TrackRecord], site: Site) -> list[dict[str, Any]]:
    """The trajectory CSV's rows in the site's units (see :data:`TRAJECTORY_COLUMNS`)."""
    u = site.scale
    rows = []
    for r in records:
        s = r.state
        c = np.asarray(s.covariance, dtype=float).reshape(3, 3)
        rows.append({
            "time": f"{float(s.t):.6f}",
            "x": _num(float(s.x) / u),
            "y": _num(float(s.y) / u),
            "heading_deg": _num(math.degrees(float(s.heading))),
            "cov_xx": _num(c[0, 0] / u**2),
            "cov_xy": _num(c[0, 1] / u**2),
            "cov_yy": _num(c[1, 1] / u**2),
            "cov_tt": _num(math.degrees(math.degrees(c[2, 2]))),  # rad^2 -> deg^2
            "status": s.status,
            "n_detections": int(s.n_detections),
            "frame": r.frame.index,
            "image": r.frame.name,
            "n_particles": int(s.n_particles),
            "dropped_boxes": int(r.dropped_boxes),
            "skipped_motion": int(r.skipped_motion),
        })
    return rows


def write_trajectory(build: Path, result: TrackResult, site: Site, camera: Camera) -> list[str]:
    """trajectory.csv (site units) and trajectory.tum (metres, the mount height as z); notes to print."""
    write_csv(build / "trajectory.csv", trajectory_rows(result.records, site), TRAJECTORY_COLUMNS)

    states = [r.state for r in result.records]
    poses = [Pose(float(s.x), float(s.y), float(s.heading)) for s in states]
    write_tum(build / "trajectory.tum", [float(s.t) for s in states], poses, camera.mount_height)
    missing = sum(not np.isfinite([p.x, p.y, p.theta]).all() for p in poses)
    return [f"{missing} frames without an estimate are left out of trajectory.tum"] if missing else []


def summary(result: TrackResult, out: Path, notes: list[str]) -> list[str]:
    """What ``lwb track`` prints after the run."""
    counts = ", ".join(f"{k} {v}" for k, v in result.statuses().items()) or "none"
    lines = [f"tracked {len(result.records)} frames in {result.seconds:.1f} s ({result.fps:.1f} frames/s); "
             f"status: {counts}"]
    if result.interrupted:
        lines.append("  stopped by Ctrl-C: the frames tracked so far are written")
    first = next((r.state.t for r in result.records if r.state.status == "tracking"), None)
    if first is not None:
        lines.append(f"  first fix {first - result.records[0].state.t:.2f} s after the first frame")
    lines.append(f"  wrote {out / 'trajectory.csv'} and {out / 'trajectory.tum'}")
    return lines + [f"  {n}" for n in [*input_notes(result), *notes]]


def input_notes(result: TrackResult) -> list[str]:
    """What the run left out or stepped over, each counted: the filter's tallies, the steps the
    odometry did not reach, the long time gaps, and what the frames' reader noted."""
    notes = [f"{v} {FILTER_COUNTS[k]}" for k, v in result.counts.items() if v]
    if result.odometry_missing:
        notes.append(f"{result.odometry_missing} of {result.odometry_steps} steps outside the odometry's "
                     "record (they ran without odometry)")
    times = np.array([r.frame.time for r in result.records])
    gaps = np.diff(times) if len(times) > 1 else np.zeros(0)
    if (gaps > LONG_GAP).any():
        notes.append(f"{int((gaps > LONG_GAP).sum())} gaps of more than {LONG_GAP:g} s between frames (the "
                     f"longest {gaps.max():,.0f} s), each predicted across in one step")
    return notes + result.notes
