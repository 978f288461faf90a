"""The torch detector: a trained model with the shared letterbox and selection of
:mod:`workbench.core.detection`.

:class:`TorchDetector` and the ONNX detector of :mod:`workbench.export` share one call shape:
``detector.classes`` and ``detector.predict(images_rgb) -> list[Detections]`` in original pixels,
so :func:`workbench.core.detection.predictions.write_predictions` and
:func:`workbench.core.detection.metrics.evaluate_detections` take either.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.annotations import Dataset
from workbench.core.detection import Detections
from workbench.core.detection.decode import DecodeSettings, select_detections
from workbench.core.detection.letterbox import detections_from_letterbox, letterbox
from workbench.core.detection.predictions import predict_dataset
from workbench.core.detection.thresholds import ClassThresholds, operating_conf


class TorchDetector:
    """A torch :class:`~workbench.training.model.Detector` with its letterbox and decoding.

    ``decoding`` (:class:`~workbench.core.detection.decode.DecodeSettings`) selects the detections;
    its ``decode`` left None is ``"nms"``, its ``merge`` left None is on, its ``conf`` left None is
    ``thresholds`` (per class, :class:`~workbench.core.detection.thresholds.ClassThresholds`, what the
    checkpoint records) when given, else ``CONF``. ``conf_source`` says which applies.
    """

    def __init__(
        self,
        model: Any,
        classes: Sequence[str],
        *,
        imgsz: int,
        device: Any = "cpu",
        decoding: DecodeSettings | None = None,
        thresholds: ClassThresholds | None = None,
    ) -> None:
        d = DecodeSettings() if decoding is None else decoding
        self.model, self.classes, self.imgsz = model, tuple(classes), int(imgsz)
        self.device, self.iou, self.max_det, self.thresholds = device, d.iou, d.max_det, thresholds
        self.conf, self.class_conf, self.conf_source = operating_conf(d.conf, thresholds, self.classes)
        self.decode = "nms" if d.decode is None else d.decode
        self.merge = True if d.merge is None else bool(d.merge)

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: Any = "cpu", **kwargs: Any) -> TorchDetector:
        from .checkpoint import load_checkpoint  # torch: `lwb val MODEL.onnx` imports this module

        model, meta = load_checkpoint(path, device)
        kwargs.setdefault("imgsz", meta["imgsz"])
        kwargs.setdefault("thresholds", meta.get("thresholds"))
        return cls(model, meta["classes"], device=device, **kwargs)

    @property
    def operating_conf(self) -> float | np.ndarray:
        """The threshold selection applies: the per-class one when set, else ``conf``."""
        return self.conf if self.class_conf is None else self.class_conf

    def raw(self, images: Sequence[np.ndarray]) -> tuple[np.ndarray, list]:
        """Letterbox RGB images, run the model: raw output ``(B, N, 4R + C)`` (numpy) and the geometries."""
        import torch

        canvases, infos = zip(*(letterbox(im, self.imgsz) for im in images))
        x = torch.from_numpy(np.stack(canvases)).permute(0, 3, 1, 2).to(self.device).float().div_(255)
        self.model.eval()
        with torch.inference_mode(), torch.autocast("cuda", enabled=str(self.device).startswith("cuda")):
            raw = self.model(x).float()
        return raw, list(infos)

    def predict(self, images: Sequence[np.ndarray]) -> list[Detections]:
        """Detections per RGB uint8 image (named by ``classes``), in that image's pixels, sorted by score."""
        if not len(images):
            return []
        raw, infos = self.raw(images)
        boxes, scores = self.model.decode(raw, self.imgsz)
        boxes, scores = boxes.cpu().double().numpy(), scores.cpu().double().numpy()
        out = []
        for b, s, info in zip(boxes, scores, infos):
            det = select_detections(
                b, s, conf=self.operating_conf, iou=self.iou, mode=self.decode, max_det=self.max_det,
                merge=self.merge,
            )
            out.append(detections_from_letterbox(det, info).named(self.classes))
        return out

    def predict_dataset(
        self, dataset: Dataset, *, batch: int = 16, progress: bool = False
    ) -> list[Detections]:
        return predict_dataset(self, dataset, batch=batch, progress=progress)
