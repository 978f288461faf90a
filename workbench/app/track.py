"""``lwb track``: follow a moving camera through a video, an image folder or a live camera.

Per frame: the detections (the ONNX detector on the image, or a detections file), the odometry
since the frame before (if given), then one step of the particle filter
(:class:`workbench.localize.particle_filter.MonteCarloLocalizer`). Frames without landmarks carry
the motion model. Writes into OUT:

* ``trajectory.csv``: :data:`TRAJECTORY_COLUMNS`, one row per frame, in the site's units
  (covariances in units squared, ``cov_tt`` the heading variance in deg^2);
* ``trajectory.tum``: the TUM format (``time tx ty tz qx qy qz qw``), which evo reads;
* optionally an annotated video: the boxes and a map inset with the particles and the estimate.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.camera import Camera, Pose
from workbench.core.detection import Detections
from workbench.core.site import Site
from workbench.localize.trajectory import CSV_COLUMNS as TRAJECTORY_COLUMNS

from .track_io import DetectionLine, FrameSource, Odometry


@dataclass(frozen=True)
class TrackFrame:
    """What one filter step takes: the frame's index, time, name, image (or None) and detections."""

    index: int
    time: float
    name: str
    image: np.ndarray | None
    detections: Detections | None


@dataclass(frozen=True)
class TrackRecord:
    """One frame's outcome: the frame and the filter's state after it."""

    frame: TrackFrame
    state: Any  # localize.particle_filter.TrackState


@dataclass
class TrackResult:
    """What :func:`run_track` did: the records, its wall time, why it stopped early (if it did)."""

    records: list[TrackRecord] = field(default_factory=list)
    seconds: float = 0.0
    interrupted: bool = False

    @property
    def fps(self) -> float:
        return len(self.records) / self.seconds if self.seconds > 0 else math.nan

    def statuses(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.records:
            out[r.state.status] = out.get(r.state.status, 0) + 1
        return out


def make_localizer(
    site: Site, camera: Camera, settings: Mapping[str, Any], *, file: str | None = None
) -> Any:
    """The particle filter with ``settings`` (TrackSettings fields; unknown keys are refused)."""
    from workbench.core.config import from_mapping
    from workbench.localize.particle_filter import MonteCarloLocalizer, TrackSettings

    return MonteCarloLocalizer(site, camera, from_mapping(TrackSettings, dict(settings), file=file))


# --- frames ------------------------------------------------------------------------------------


def frames_from_model(source: FrameSource, detector: Any) -> Iterator[TrackFrame]:
    """Each source frame with the detector's boxes (the image is given as RGB, as the detector expects)."""
    import cv2

    for f in source:
        found = detector.predict(cv2.cvtColor(f.image, cv2.COLOR_BGR2RGB))
        yield TrackFrame(f.index, f.time, f.name, f.image, found)


def frames_from_lines(
    lines: list[DetectionLine], times: np.ndarray, source: FrameSource | None = None
) -> Iterator[TrackFrame]:
    """Frames of a detections file; with ``source``, its images matched by frame index.

    A source frame without a detections line gets ``None`` (no measurement: the motion model
    carries it), unlike a line with no boxes (the detector saw nothing).
    """
    if source is None:
        for ln, t in zip(lines, times):
            yield TrackFrame(ln.frame, float(t), ln.name, None, ln.detections)
        return
    by_frame = {ln.frame: ln for ln in lines}
    for f in source:
        ln = by_frame.get(f.index)
        yield TrackFrame(f.index, f.time, ln.name if ln else f.name, f.image, ln.detections if ln else None)


# --- the loop ----------------------------------------------------------------------------------


def run_track(
    frames: Iterable[TrackFrame],
    localizer: Any,
    *,
    odometry: Odometry | None = None,
    total: int | None = None,
    progress: bool = True,
    on_frame: Any = None,
) -> TrackResult:
    """Step ``localizer`` through ``frames``; ``on_frame(frame, state)`` after each (the video).

    Ctrl-C stops a live camera cleanly: what was tracked so far is kept (``interrupted``).
    """
    from tqdm import tqdm

    result = TrackResult()
    prev: TrackFrame | None = None
    bar = tqdm(total=total, desc="track", unit="frame", disable=not progress, smoothing=0.1)
    t0 = time.perf_counter()
    try:
        for f in frames:
            motion = None
            if odometry is not None and prev is not None:
                motion = odometry.between(prev.index, prev.time, f.index, f.time)
            state = localizer.step(f.time, f.detections, motion)
            result.records.append(TrackRecord(f, state))
            if on_frame is not None:
                on_frame(f, state)
            bar.update(1)
            if len(result.records) % 10 == 0:
                bar.set_postfix_str(state.status, refresh=False)
            prev = f
    except KeyboardInterrupt:
        result.interrupted = True
    finally:
        bar.close()
    result.seconds = time.perf_counter() - t0
    return result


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
        })
    return rows


def write_trajectory(build: Path, result: TrackResult, site: Site, camera: Camera) -> list[str]:
    """trajectory.csv (site units) and trajectory.tum (metres, the mount height as z); notes to print."""
    from workbench.localize.io import write_csv

    write_csv(build / "trajectory.csv", trajectory_rows(result.records, site), TRAJECTORY_COLUMNS)
    from workbench.localize.trajectory import write_tum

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
    return lines + [f"  {n}" for n in notes]
