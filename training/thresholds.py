"""Fitting a checkpoint's per-class score thresholds on its validation split, and storing them in it.

The fit itself is torch-free (:func:`workbench.core.detection.thresholds.fit_thresholds`): here the
checkpoint's EMA model predicts the validation images down to score 0.001, decoded as the run
decodes (its ``decode``, ``iou``, ``merge``, ``max_det``), and the record goes into the checkpoint
under ``thresholds``, which ``lwb export`` copies into the ONNX metadata. ``lwb train`` does this
for ``best.pt`` at the end of a run; ``lwb val --fit-thresholds`` for any checkpoint.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from workbench.core.annotations import Dataset
from workbench.core.detection.decode import DecodeSettings
from workbench.core.detection.thresholds import ClassThresholds, fit_thresholds

from .checkpoint import load_checkpoint, read_checkpoint, save_checkpoint
from .predict import TorchDetector
from .settings import recorded_settings

SCORE_FLOOR = 0.001  # predictions are scored down to this, as for mAP


def fit_checkpoint(
    path: str | Path,
    dataset: Dataset,
    target_precision: float,
    *,
    device: Any = "cpu",
    batch: int = 16,
    source: str = "",
) -> ClassThresholds:
    """The thresholds of the checkpoint at ``path`` fitted at ``target_precision`` on ``dataset``."""
    model, meta = load_checkpoint(path, device)
    s = recorded_settings(meta.get("settings", {}))
    decoding = DecodeSettings(conf=SCORE_FLOOR, iou=s.iou, max_det=s.max_det, decode=s.decode, merge=s.merge)
    detector = TorchDetector(model, meta["classes"], imgsz=meta["imgsz"], device=device, decoding=decoding)
    ds = dataset if tuple(dataset.classes) == tuple(meta["classes"]) else _in_order(dataset, meta["classes"])
    detections = detector.predict_dataset(ds, batch=batch)
    return fit_thresholds(ds, detections, target_precision, source=source or f"{Path(path).name}, {s.decode}")


def _in_order(dataset: Dataset, classes: tuple[str, ...]) -> Dataset:
    from dataclasses import replace

    return replace(dataset, classes=tuple(classes))


def store_thresholds(path: str | Path, record: ClassThresholds, out: str | Path | None = None) -> Path:
    """Write the checkpoint at ``path`` with ``record`` as its ``thresholds`` to ``out`` (default: in
    place), atomically; the rest of the checkpoint is kept as it was."""
    state = read_checkpoint(path)
    target = Path(path if out is None else out)
    save_checkpoint(target, {**state, "thresholds": record.to_dict()})
    return target


def fit_run_thresholds(
    best: str | Path, val: Dataset, target_precision: float, *, device: Any = "cpu", batch: int = 16
) -> str:
    """End of ``lwb train``: fit ``best.pt``'s thresholds on the validation split and store them in it.

    Returns the line to print; a run without ``best.pt``, with fitting off (``target_precision`` 0)
    or without validation instances stores nothing and says why.
    """
    if not target_precision:
        return "thresholds: not fitted (target_precision 0)"
    if not Path(best).is_file():
        return "thresholds: not fitted (no best.pt: no validation scored)"
    if not val.num_objects:
        return "thresholds: not fitted (the validation split has no boxes)"
    record = fit_checkpoint(best, val, target_precision, device=device, batch=batch,
                            source=f"{Path(best).name}'s validation split")
    store_thresholds(best, record)
    return f"thresholds: {record.describe()}; stored in {best}"
