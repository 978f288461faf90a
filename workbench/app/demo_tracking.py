"""``lwb demo``'s tracking stage: a walk through the demo's site, tracked from its detector.

:func:`render_path` films a path with drifting odometry and one kidnap (``lwb synth --mode path``);
:func:`track_path` detects every frame (the demo's ONNX model, in batches), steps the particle filter
with the odometry (:func:`~workbench.localize.tracking.tracker.run_track`, the loop of ``lwb track``),
writes the trajectory as ``lwb track`` does (trajectory.csv, trajectory.tum) and evaluates it against
the path's truth. Torch-free: it needs the ONNX runtime, OpenCV and the filter only.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.core.camera import Camera
from workbench.core.detection import Detections
from workbench.core.output_folders import output_folder
from workbench.core.site import Site
from workbench.datasets.synth import SynthSettings, render_dataset
from workbench.localize.cli.trajectory import write_trajectory_evaluation
from workbench.localize.io import read_poses_csv
from workbench.localize.tracking.inputs import read_odometry
from workbench.localize.tracking.tracker import TrackFrame, make_localizer, run_track
from workbench.localize.tracking.trajectory import from_states
from workbench.localize.tracking.trajectory_metrics import evaluate_trajectory
from workbench.localize.tracking.truth import read_truth_trajectory

from .report_context import TrackingSummary
from .track import write_trajectory

KIDNAPS = 1  # one teleport, about half way: the recovery is part of the table
DETECT_BATCH = 16  # images per detector call: onnxruntime's per-call overhead is shared by a batch

Detect = Callable[[Sequence[Path]], Sequence[Detections]]


@dataclass(frozen=True)
class TrackedPath:
    """The stage's outcome: the summary for the report and where its files are."""

    summary: TrackingSummary
    path: Path  # the rendered walk (images, poses.csv, odometry.csv)
    out: Path  # trajectory.csv and trajectory.tum
    detect_seconds: float


def render_path(
    site: Site, camera: Camera, out: Path, n_frames: int, seed: int, *, progress: bool = True
) -> Path:
    """A walk of ``n_frames`` through ``site`` with odometry and :data:`KIDNAPS` kidnap into ``out``
    (images and truth only: no dataset formats, which the tracker does not read)."""
    kidnap = KIDNAPS if n_frames > 10 * KIDNAPS else 0  # render_dataset keeps 10 frames between kidnaps
    result = render_dataset(
        site,
        camera,
        out,
        SynthSettings(
            n_images=n_frames,
            seed=seed,
            mode="path",
            val_fraction=0.0,
            formats=(),
            kidnap=kidnap,
            overwrite=True,
            progress=progress,
        ),
    )
    return Path(result.out)


def onnx_detect(detector: Any) -> Detect:
    """``detector.predict`` on a batch of image paths (an :class:`~workbench.export.OnnxDetector`)."""

    def detect(paths: Sequence[Path]) -> Sequence[Detections]:
        return detector.predict([str(p) for p in paths])

    return detect


def path_frames(path: Path, detect: Detect, *, batch: int = DETECT_BATCH, clock: list[float] | None = None
                ) -> Iterator[TrackFrame]:
    """The walk's frames in order (poses.csv's ``frame``, ``time``, ``image``), detected ``batch`` at a
    time; ``clock[0]`` sums the seconds spent detecting."""
    rows = read_poses_csv(path / "poses.csv", required=("image", "frame", "time"))
    for start in range(0, len(rows), batch):
        chunk = rows[start : start + batch]
        t0 = time.perf_counter()
        found = detect([path / "images" / r["image"] for r in chunk])
        if clock is not None:
            clock[0] += time.perf_counter() - t0
        for r, d in zip(chunk, found, strict=True):
            yield TrackFrame(int(r["frame"]), float(r["time"]), r["image"], None, d)


@dataclass(frozen=True)
class TrackPathSettings:
    """How :func:`track_path` tracks a walk.

    Parameters
    ----------
    filter : mapping or None, default=None
        The particle filter's settings (``MCLSettings`` fields); None: MCLSettings' defaults (one set
        for every site).
    progress : bool, default=True
        Show a progress bar.
    source : str, default="detector"
        What gave the boxes, as the tracking summary names it.
    """

    filter: Mapping[str, Any] | None = None
    progress: bool = True
    source: str = "detector"

    def __post_init__(self) -> None:
        from workbench.core.config import require

        require(self.filter is None or isinstance(self.filter, Mapping), "filter", "be a mapping or None",
                self.filter)
        require(isinstance(self.source, str) and bool(self.source), "source", "be a non-empty str",
                self.source)


def track_path(
    site: Site, camera: Camera, path: Path, detect: Detect, out: Path, *, evaluation_out: Path | None = None,
    settings: TrackPathSettings | None = None,
) -> TrackedPath:
    """Track the walk in ``path`` from ``detect``'s boxes and its odometry.csv, write the trajectory into
    ``out`` as ``lwb track`` does, and its evaluation against poses.csv (metres and seconds) into
    ``evaluation_out`` as ``lwb evaluate-poses`` does (None: not written)."""
    s = TrackPathSettings() if settings is None else settings
    progress, source = s.progress, s.source
    truth = read_truth_trajectory(path / "poses.csv", scale=site.scale)
    localizer = make_localizer(site, camera, {} if s.filter is None else s.filter)
    clock = [0.0]
    odometry = read_odometry(path / "odometry.csv", site)
    frames = path_frames(path, detect, clock=clock)
    result = run_track(frames, localizer, odometry=odometry, total=len(truth), progress=progress)
    estimate = from_states(r.state for r in result.records)
    evaluation = evaluate_trajectory(estimate, truth)
    with output_folder(out, overwrite=True, command="track") as build:
        write_trajectory(build, result, site, camera)
    if evaluation_out is not None:
        write_trajectory_evaluation(evaluation_out, evaluation, estimate, truth, site)
    fps = float(json.loads((path / "manifest.json").read_text(encoding="utf-8"))["fps"])
    summary = TrackingSummary(
        metrics=evaluation.metrics, truth=truth, estimate=estimate, seconds=result.seconds, fps=fps,
        recoveries=tuple(evaluation.recoveries), source=source,
    )
    return TrackedPath(summary, path, Path(out), clock[0])
