"""The poses of a walk's frames, and which of them are confident enough to label.

A trajectory (``lwb track``'s trajectory.csv, or a TUM file from any other source) gives a pose per
frame. Its rows meet the SOURCE's frames by the ``image`` column (an image folder), else by the
``frame`` column, else by time (within :data:`~workbench.localize.tracking.trajectory.T_MAX_DIFF`).
A frame is labelled when the filter was ``tracking`` there and its position and heading sigmas
(from the covariance) lie within the settings' bounds; every other frame is left out with its
reason, so the summary accounts for each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.core.camera import Pose
from workbench.core.errors import InputError
from workbench.core.site import Site
from workbench.localize.io import read_poses_csv
from workbench.localize.tracking.trajectory import T_MAX_DIFF, Trajectory, read_trajectory

from .settings import AutolabelSettings

# reasons a frame is left out, as the summary names them
NO_POSE = "no pose in the trajectory"
NO_POSITION = "the trajectory has no position or heading"
NOT_TRACKING = "not tracking"
SIGMA = "position sigma above --max-sigma"
HEADING_SIGMA = "heading sigma above --max-heading-sigma"
GAP = "within --min-gap of a kept frame"


@dataclass(frozen=True)
class FramePose:
    """A frame's pose (metres, radians), its sigmas (site units, degrees; NaN: no covariance), the
    filter's status, and why the frame is left out (None: it is labelled)."""

    pose: Pose | None
    time: float  # the trajectory's (NaN: no row)
    sigma: float
    heading_sigma: float
    status: str
    reason: str | None


class WalkPoses:
    """The trajectory of a walk, looked up per SOURCE frame (see the module docstring)."""

    def __init__(self, path: str | Path, site: Site) -> None:
        self.path, self.scale = str(path), site.scale
        self.traj: Trajectory = read_trajectory(path, scale=site.scale)
        self.has_covariance = self.traj.covariance is not None
        images, frames = _index_columns(path)
        self.by_image = {name: k for k, name in enumerate(images) if name} if images else {}
        self.by_frame = {f: k for k, f in enumerate(frames) if f is not None} if frames else {}

    def row(self, index: int, time: float, name: str) -> int | None:
        if self.by_image and name in self.by_image:
            return self.by_image[name]
        if self.by_frame:
            return self.by_frame.get(index)
        t = self.traj.t
        k = int(np.searchsorted(t, time))
        near = [j for j in (k - 1, k) if 0 <= j < len(t)]
        best = min(near, key=lambda j: abs(t[j] - time), default=None)
        return best if best is not None and abs(t[best] - time) <= T_MAX_DIFF else None

    def frame_pose(self, index: int, time: float, name: str, settings: AutolabelSettings) -> FramePose:
        k = self.row(index, time, name)
        if k is None:
            return FramePose(None, math.nan, math.nan, math.nan, "", NO_POSE)
        tr = self.traj
        status = tr.status[k] if tr.status is not None else "tracking"
        x, y, h = float(tr.x[k]), float(tr.y[k]), float(tr.heading[k])
        pose = Pose(x, y, h) if math.isfinite(x) and math.isfinite(y) and math.isfinite(h) else None
        sigma = heading_sigma = math.nan
        if tr.covariance is not None:
            c = tr.covariance[k]
            sigma = math.sqrt(max(float(np.linalg.eigvalsh(c[:2, :2]).max()), 0.0)) / self.scale
            heading_sigma = math.degrees(math.sqrt(max(float(c[2, 2]), 0.0)))
        reason = None
        if pose is None:
            reason = NO_POSITION
        elif status != "tracking":
            reason = f"{NOT_TRACKING} ({status})"
        elif sigma > settings.max_sigma:
            reason = SIGMA
        elif heading_sigma > settings.max_heading_sigma:
            reason = HEADING_SIGMA
        return FramePose(pose, float(tr.t[k]), sigma, heading_sigma, status, reason)


def _index_columns(path: str | Path) -> tuple[list[str] | None, list[int | None] | None]:
    """A trajectory CSV's ``image`` and ``frame`` columns (None where the file has none; TUM has none)."""
    if Path(path).suffix.lower() in (".tum", ".txt"):
        return None, None
    rows = read_poses_csv(path, required=("time", "x", "y"))  # the rows read_trajectory read, in order
    if not rows:
        return None, None
    images = [(r.get("image") or "").strip() for r in rows] if "image" in rows[0] else None
    frames = None
    if "frame" in rows[0]:
        frames = []
        for i, r in enumerate(rows, start=2):
            text = (r.get("frame") or "").strip()
            if not text:
                frames.append(None)
                continue
            if not text.isdigit() or len(text) > 9:
                raise InputError("must be a frame index (an integer >= 0)", file=path,
                                 field=f"row {i}: frame", value=text)
            frames.append(int(text))
    return images, frames
