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
from workbench.localize.trajectory import CSV_COLUMNS

from .track_io import DetectionLine, FrameSource, Odometry, pair_with_folder, where_of

# the trajectory CSV's columns, and per frame what the filter left out: boxes past its per-frame cap or
# no detection at all (dropped_boxes), an odometry step beyond max_speed (skipped_motion, 0 or 1)
TRAJECTORY_COLUMNS = (*CSV_COLUMNS, "dropped_boxes", "skipped_motion")
LONG_GAP = 10.0  # seconds between frames that the summary names: the filter predicts across them at once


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
    dropped_boxes: int = 0
    skipped_motion: bool = False


@dataclass
class TrackResult:
    """What :func:`run_track` did: the records, its wall time, why it stopped early (if it did)."""

    records: list[TrackRecord] = field(default_factory=list)
    seconds: float = 0.0
    interrupted: bool = False
    odometry_steps: int = 0  # steps that had odometry to give (frames after the first)
    odometry_missing: int = 0  # ... of which the odometry's record did not reach one end
    counts: dict[str, int] = field(default_factory=dict)  # the filter's own tallies (see run_track)
    notes: list[str] = field(default_factory=list)  # what the frames' reader left out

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
    lines: list[DetectionLine], times: np.ndarray | None, source: FrameSource | None = None, *,
    file: str = "--detections", notes: list[str] | None = None,
) -> Iterator[TrackFrame]:
    """Frames of a detections file; with ``source``, its images matched to the lines.

    A folder's images are matched by the image a line names, else by its frame (see
    :func:`~workbench.app.track_io.pair_with_folder`: a line that matches no image is an error, found
    before the first frame); a video's or camera's by frame, and lines past the video's last frame
    are counted in ``notes``. A source frame without a detections line gets ``None`` (no measurement:
    the motion model carries it), unlike a line with no boxes (the detector saw nothing).
    """
    if source is None:
        return (TrackFrame(ln.frame, float(t), ln.name, None, ln.detections)
                for ln, t in zip(lines, times if times is not None else []))
    if source.kind == "folder":  # paired here, before the first frame: a mismatch stops nothing half-way
        by_index = pair_with_folder(lines, source.files, source.root, file)
    else:
        by_index = {ln.frame: ln for ln in lines}
    return _paired(source, by_index, notes)


def _paired(source: FrameSource, by_index: dict[int, DetectionLine], notes: list[str] | None
            ) -> Iterator[TrackFrame]:
    last = -1
    for f in source:
        ln = by_index.get(f.index)
        last = f.index
        yield TrackFrame(f.index, f.time, ln.name if ln else f.name, f.image, ln.detections if ln else None)
    past = [ln for i, ln in by_index.items() if i > last]
    stopped = source.max_frames is not None and last + 1 >= source.max_frames  # --max-frames: on purpose
    if past and not stopped and notes is not None:
        notes.append(f"{len(past)} detections lines past the source's last frame ({last}) were not used "
                     f"(the first: {where_of(past[0])}, frame {past[0].frame})")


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
    Each record carries what the filter left out of its frame, read from the filter's running
    tallies (:data:`FILTER_COUNTS`; a filter without one counts nothing there).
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
                result.odometry_steps += 1
                result.odometry_missing += motion is None
            before = _tallies(localizer)
            state = localizer.step(f.time, f.detections, motion)
            after = _tallies(localizer)
            result.records.append(TrackRecord(f, state, after["dropped_boxes_"] - before["dropped_boxes_"],
                                              after["skipped_motion_"] > before["skipped_motion_"]))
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
    result.counts = _tallies(localizer)
    return result


# the filter's running tallies (ints), read with getattr: a filter without one counts 0 there
FILTER_COUNTS = {
    "dropped_boxes_": "boxes left out (beyond max_boxes, or no detection: not finite, empty, off the image)",
    "skipped_motion_": "odometry steps skipped as glitches (beyond max_speed)",
    "restarts_": "restarts after a time gap without odometry",
}


def _tallies(localizer: Any) -> dict[str, int]:
    return {name: int(getattr(localizer, name, 0) or 0) for name in FILTER_COUNTS}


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
