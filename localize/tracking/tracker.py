"""The loop of ``lwb track``: frames (with their detections) through the particle filter, one step each.

Per frame: the detections (a detector on the image, or a detections file), the odometry
since the frame before (if given), then one step of the particle filter
(:class:`workbench.localize.tracking.particle_filter.MonteCarloLocalizer`). Frames without landmarks carry
the motion model. Writing the records out is the application's (``lwb track``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from workbench.core.camera import Camera
from workbench.core.config import from_mapping
from workbench.core.detection import Detections
from workbench.core.site import Site
from workbench.localize.tracking.particle_filter import MonteCarloLocalizer
from workbench.localize.tracking.settings import MCLSettings

from .inputs import DetectionLine, FrameSource, Odometry, pair_with_folder, where_of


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
    """The particle filter with ``settings`` (MCLSettings fields; unknown keys are refused)."""
    return MonteCarloLocalizer(site, camera, from_mapping(MCLSettings, dict(settings), file=file))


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
    :func:`~.inputs.pair_with_folder`: a line that matches no image is an error, found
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
