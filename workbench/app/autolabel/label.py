"""A frame's labels: the map's projections, given the detector's edges where it sees them.

With a detector, each projection is paired with at most one detection of its class (the pairing of
largest total IoU, :func:`scipy.optimize.linear_sum_assignment`); a pair of IoU at least
``settings.iou`` supports the projection, and the label takes the detection's box (a detector's
edges follow the pixels; a projection's follow the pose, off by its error; by default the mean of the
two, whose errors are independent). A projection without
support is flagged (see :class:`~.settings.AutolabelSettings`), never silently kept; once the walk is
done, :mod:`.appearance` keeps the flagged ones that look like their instance as labels. Detections
that no projection explains are counted: a landmark the map does not hold, or a false alarm.

Confidence per box: without a detector, the projection's rank under the pose's sigmas ``p``
(:meth:`.project.MapProjector.project`); with one, a supported box ``1 - (1 - p)(1 - score)``
(either source alone could be right), an unsupported one ``p / 2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from workbench.core.annotations import ObjectAnnotation
from workbench.core.boxes import Box, box_iou
from workbench.core.detection import Detections

from .project import Projection
from .settings import AutolabelSettings

FLAGGED_SHARE = 0.5  # a flagged label's confidence: this share of its projection's


@dataclass(frozen=True)
class Label:
    """One box of a frame: the instance it projects, its box, where the box came from and how sure."""

    class_name: str
    instance: str
    box: Box
    projected: Box
    confidence: float
    supported: bool | None  # None: no detector was run
    detection_iou: float | None
    detection_score: float | None
    visible_fraction: float
    truncated: bool
    box_source: str = "projection"  # whose box: "projection", "detector" or "mean" (of the two)
    supported_by: str = ""  # "detector", or "appearance" (:mod:`.appearance`) where supported
    appearance: float | None = None  # the NCC that supported it by appearance

    def to_object(self) -> ObjectAnnotation:
        attrs = {
            "confidence": round(self.confidence, 4),
            "landmark_id": self.instance,
            "box_source": self.box_source,
            "visible_fraction": round(self.visible_fraction, 4),
            "coco": {"score": round(self.confidence, 4)},
        }
        if self.supported is not None:
            attrs["supported"] = self.supported
        if self.supported_by:
            attrs["supported_by"] = self.supported_by
        return ObjectAnnotation(self.class_name, self.box, difficult=self.supported is False,
                                truncated=self.truncated, attributes=attrs)

    def record(self) -> dict:
        return {
            "class": self.class_name, "id": self.instance,
            "box": [round(v, 3) for v in self.box.to_array()],
            "projected_box": [round(v, 3) for v in self.projected.to_array()],
            "confidence": round(self.confidence, 4), "supported": self.supported,
            "detection_iou": None if self.detection_iou is None else round(self.detection_iou, 4),
            "detection_score": None if self.detection_score is None else round(self.detection_score, 4),
            "visible_fraction": round(self.visible_fraction, 4), "truncated": self.truncated,
            "box_source": self.box_source, "supported_by": self.supported_by or None,
            "appearance": None if self.appearance is None else round(self.appearance, 4),
        }


@dataclass(frozen=True)
class FrameLabels:
    labels: list[Label]
    unsupported: int  # projections no detection supports (kept flagged, or dropped)
    unexplained: int  # detections no projection explains


def match(projections: list[Projection], detections: Detections, names: tuple[str, ...], min_iou: float
          ) -> dict[int, int]:
    """``{projection index: detection index}`` for the same-class pairs of IoU >= ``min_iou``."""
    if not projections or not len(detections):
        return {}
    boxes = np.array([p.truth.box.to_array() for p in projections])
    iou = box_iou(boxes, detections.boxes)
    classes = np.array([p.truth.class_name for p in projections])
    iou = np.where(classes[:, None] == np.asarray(names, dtype=object)[None, :], iou, 0.0)
    rows, cols = linear_sum_assignment(-iou)
    return {int(r): int(c) for r, c in zip(rows, cols) if iou[r, c] >= min_iou}


def label_frame(projections: list[Projection], detections: Detections | None,
                settings: AutolabelSettings) -> FrameLabels:
    """The labels of one frame (see the module docstring)."""
    if detections is None:
        return FrameLabels([_label(p, p.pose_rank, None, None, None) for p in projections], 0, 0)
    names = detections.class_names or ()
    pairs = match(projections, detections, names, settings.iou)
    labels, unsupported = [], 0
    for i, p in enumerate(projections):
        if i in pairs:
            j = pairs[i]
            score = float(detections.scores[j])
            conf = 1 - (1 - p.pose_rank) * (1 - score)
            found = Box(*(float(v) for v in detections.boxes[j]))
            box = {"detector": found, "projection": None,
                   "mean": Box(*((found.to_array() + p.truth.box.to_array()) / 2))}[settings.edges]
            labels.append(_label(p, conf, True, p.truth.box.iou(found), score, box, settings.edges))
            continue
        unsupported += 1
        if settings.unsupported == "flag":
            labels.append(_label(p, p.pose_rank * FLAGGED_SHARE, False, None, None))
    return FrameLabels(labels, unsupported, len(detections) - len(pairs))


def _label(p: Projection, confidence: float, supported: bool | None, iou: float | None, score: float | None,
           box: Box | None = None, source: str = "projection") -> Label:
    t = p.truth
    return Label(t.class_name, t.id, box or t.box, t.box, float(confidence), supported, iou, score,
                 float(t.visible_fraction), bool(t.truncated), source, "detector" if supported else "")
