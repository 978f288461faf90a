"""What the report's sections read: :class:`ReportContext` (measured once by
:func:`workbench.app.pipeline.run_report`), :class:`ReportExtras` (what a caller adds), the tracked walk of
:class:`TrackingSummary`, and :func:`in_units`. A leaf the pipeline and every section module import, so
that none of them imports another for its types."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import pandas as pd

from workbench.app import analysis
from workbench.app.report_settings import ReportSettings
from workbench.core.annotations import Dataset
from workbench.core.camera import Camera, Pose
from workbench.core.detection import Detections
from workbench.core.site import Site
from workbench.localize.tracking.trajectory import Trajectory

if TYPE_CHECKING:
    from workbench.localize.ranging.boxes import RangingSettings


@dataclass(frozen=True)
class TrackingSummary:
    """One tracked path: what the filter did and how far it was from the truth.

    Parameters
    ----------
    metrics : mapping
        :func:`~.tracking.trajectory_metrics.evaluate_trajectory`'s metrics (metres, seconds).
    truth, estimate : Trajectory
        The path's truth and the tracked trajectory (metres, radians), for the plot.
    seconds : float
        Wall time of the tracking loop: detection and the filter's steps of every frame.
    fps : float
        The path's frame rate (frames per second of the rendered walk).
    recoveries : tuple of dict
        Per kidnap: ``kidnap_s``, ``recovered_s``, ``recovery_s`` (NaN: never recovered).
    source : str
        Where the boxes came from (``detector``: the demo's ONNX model).
    """

    metrics: Mapping[str, Any]
    truth: Trajectory = field(repr=False)
    estimate: Trajectory = field(repr=False)
    seconds: float
    fps: float
    recoveries: tuple[dict[str, float], ...] = ()
    source: str = "detector"

    @property
    def n_frames(self) -> int:
        return len(self.estimate)

    @property
    def frames_per_second(self) -> float:
        """Frames tracked per second of wall time (detection included)."""
        return self.n_frames / self.seconds if self.seconds > 0 else math.nan

    def figures(self) -> dict[str, float]:
        """The figures of the table, console and demo_summary.json (metres, seconds, shares 0..1)."""
        m = self.metrics
        keys = ("ate_rmse_after_fix_m", "ate_median_after_fix_m", "ate_max_after_fix_m", "ate_rmse_m",
                "first_fix_s", "recovery_max_s", "noticed_max_s", "tracking_share", "n_kidnaps")
        return {
            "frames": self.n_frames,
            "path_seconds": self.n_frames / self.fps if self.fps > 0 else math.nan,
            **{k: _float(m.get(k)) for k in keys},
            "seconds": float(self.seconds),
            "frames_per_second": self.frames_per_second,
        }


def _float(v: Any) -> float:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


@dataclass(frozen=True)
class ReportExtras:
    """What a caller adds to the page beside the measurements: ``warnings`` (its first lines),
    ``looks`` (:func:`workbench.app.demo_checks.looks_table`: the figures per look, the demo's
    training look beside a held-out one) and ``tracking`` (a tracked walk against its truth:
    :mod:`workbench.app.report_tracking`)."""

    warnings: tuple[str, ...] = ()
    looks: pd.DataFrame | None = None
    tracking: TrackingSummary | None = None


@dataclass(frozen=True)
class ReportContext:
    """Everything the sections show, measured once by ``run_report``.

    ``detections`` are one per image of ``dataset``, ids indexing ``dataset.classes``; ``metrics`` is
    ``evaluate_detections``' result; ``summary`` is ``analysis.pose_summary``; ``boxes`` is
    ``analysis.box_range_table``; ``ranging`` is ``analysis.ranging_comparison`` (range MAPE per
    landmark and ranging model); ``visible`` counts each image's whole landmarks (by image key);
    ``detector_ranging`` is what the solvers ranged the detector's boxes with, so the site maps draw
    the rings the solvers saw; ``extras`` what the caller adds (:class:`ReportExtras`); ``breakdown``
    is :func:`~workbench.core.detection.breakdown.detection_breakdown`'s recall and height error by range
    and box height (empty: not measured).
    """

    settings: ReportSettings
    site: Site
    camera: Camera
    dataset: Dataset
    detections: Sequence[Detections]
    truth: dict[str, Pose]
    metrics: dict[str, Any]
    runs: analysis.PoseRuns
    summary: pd.DataFrame
    boxes: pd.DataFrame
    ranging: pd.DataFrame
    visible: dict[str, int]
    detector_ranging: RangingSettings
    extras: ReportExtras = field(default_factory=ReportExtras)
    breakdown: dict[str, Any] = field(default_factory=dict)

    @property
    def primary_records(self) -> pd.DataFrame:
        """The pose records of the headline solver from the detector's boxes."""
        records = self.runs.records
        return records[(records["source"] == "detector") & (records["solver"] == self.settings.primary)]


def in_units(frame: pd.DataFrame, cols: Sequence[str], site: Site) -> pd.DataFrame:
    """``cols`` of ``frame`` from metres into the site's units (the tables speak the user's units)."""
    out = frame.copy()
    for c in cols:
        if c in out:
            out[c] = out[c] / site.scale
    return out
