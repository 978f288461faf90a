"""A torch model's metrics and its recall breakdown from one prediction pass (the benchmarks' helper).

:func:`evaluate_with_breakdown` is :func:`workbench.training.evaluate.evaluate` plus
:func:`workbench.datasets.synth.truth_ranges.breakdown_with_ranges` (recall and box-height error by range
and by box height, false boxes per image) on the same detections, at the score thresholds the
detector uses: its per-class ones where it records them, else the settings' ``conf``.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from workbench.core.annotations import Dataset
from workbench.core.detection.decode import DecodeSettings
from workbench.core.detection.metrics import evaluate_detections
from workbench.datasets.synth.truth_ranges import breakdown_with_ranges

from .predict import TorchDetector
from .settings import TrainSettings


def evaluate_with_breakdown(
    model: Any,
    dataset: Dataset,
    settings: TrainSettings,
    *,
    truth: str | Path | None = None,
    near: Iterable[str | Path] = (),
    device: Any = "cpu",
    batch: int = 16,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(evaluate_detections' metrics, detection_breakdown's tables)`` of ``model`` on ``dataset``.

    ``settings`` as :func:`~workbench.training.evaluate.evaluate` reads them; ``truth`` and ``near``
    (where to look for the render's groundtruth.jsonl) as
    :func:`~workbench.datasets.synth.truth_ranges.label_ranges` reads them.
    """
    s = settings
    decoding = DecodeSettings(conf=0.001, iou=s.iou, max_det=s.max_det, decode=s.decode, merge=s.merge)
    detector = TorchDetector(model, dataset.classes, imgsz=s.imgsz, device=device, decoding=decoding)
    detections = detector.predict_dataset(dataset, batch=batch)
    metrics = evaluate_detections(dataset, detections, conf=s.conf)
    return metrics, breakdown_with_ranges(dataset, detections, thresholds=s.conf, truth=truth, near=near)
