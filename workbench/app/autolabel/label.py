"""A frame's labels: the map's projections, given the detector's edges where it sees them.

With a detector, each projection is paired with at most one detection of its class (the pairing of
largest total IoU, :func:`scipy.optimize.linear_sum_assignment`); a pair of IoU at least
``settings.iou`` supports the projection, and the label takes the detection's box (a detector's
edges follow the pixels; a projection's follow the pose, off by its error; by default the mean of the
two, whose errors are independent). A projection the pose's error moved off its landmark (a small
one, a degree or two of heading) is then paired within the pose's pixel sigmas (:func:`gated_match`,
``settings.shift_gate``) and takes the detection's box. A projection without
support is flagged (see :class:`~.settings.AutolabelSettings`), never silently kept; once the walk is
done, :mod:`.appearance` keeps the flagged ones that look like their instance as labels. Detections
that no projection explains are counted: a landmark the map does not hold, or a false alarm.

Confidence per box: without a detector, the projection's rank under the pose's sigmas ``p``
(:meth:`.project.MapProjector.project`); with one, a supported box ``1 - (1 - p)(1 - score)``
(either source alone could be right), an unsupported one ``p / 2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from workbench.core.annotations import ObjectAnnotation
from workbench.core.boxes import Box, box_iou
from workbench.core.detection import Detections

from .project import Projection
from .settings import AutolabelSettings

FLAGGED_SHARE = 0.5  # a flagged label's confidence: this share of its projection's
SIZE_RATIO = 1.25  # a detection paired within the pose's sigmas: its height within this factor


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


def gated_match(projections: list[Projection], detections: Detections, names: tuple[str, ...],
                free_p: list[int], free_d: list[int], gate: float) -> dict[int, int]:
    """``{projection index: detection index}`` among ``free_p`` and ``free_d``: same class, the centres
    within ``gate`` of the projection's pixel sigmas ``shift_px`` apart on each axis, heights within a
    quarter of each other; one-to-one by the least total normalized distance."""
    if gate <= 0 or not free_p or not free_d or not names:
        return {}
    boxes = detections.boxes[free_d]
    centres, heights = (boxes[:, :2] + boxes[:, 2:]) / 2, boxes[:, 3] - boxes[:, 1]
    classes = np.asarray(names, dtype=object)[free_d]
    cost = np.full((len(free_p), len(free_d)), np.inf)
    for a, i in enumerate(free_p):
        p = projections[i]
        if not (math.isfinite(p.shift_px) and p.shift_px > 0):
            continue
        b = p.truth.box.to_array()
        dist = np.abs(centres - (b[:2] + b[2:]) / 2) / p.shift_px  # (D, 2) in sigmas
        ratio = heights / max(b[3] - b[1], 1e-9)
        sized = (ratio >= 1 / SIZE_RATIO) & (ratio <= SIZE_RATIO)
        ok = (classes == p.truth.class_name) & (dist.max(1) <= gate) & sized
        cost[a] = np.where(ok, np.hypot(dist[:, 0], dist[:, 1]), np.inf)
    finite = np.isfinite(cost)
    if not finite.any():
        return {}
    rows, cols = linear_sum_assignment(np.where(finite, cost, 1e9))
    return {free_p[r]: free_d[c] for r, c in zip(rows, cols) if finite[r, c]}


def label_frame(projections: list[Projection], detections: Detections | None,
                settings: AutolabelSettings) -> FrameLabels:
    """The labels of one frame (see the module docstring)."""
    if detections is None:
        return FrameLabels([_label(p, p.pose_rank, None, None, None) for p in projections], 0, 0)
    names = detections.class_names or ()
    pairs = match(projections, detections, names, settings.iou)
    used = set(pairs.values())
    free_p = [i for i in range(len(projections)) if i not in pairs]
    free_d = [j for j in range(len(detections)) if j not in used]
    shifted = gated_match(projections, detections, names, free_p, free_d, settings.shift_gate)
    labels, unsupported = [], 0
    for i, p in enumerate(projections):
        if i in pairs or i in shifted:
            j = pairs.get(i, shifted.get(i))
            score = float(detections.scores[j])
            conf = 1 - (1 - p.pose_rank) * (1 - score)
            found = Box(*(float(v) for v in detections.boxes[j]))
            edges = settings.edges if i in pairs else "detector"  # a shifted projection lends no edge
            box = {"detector": found, "projection": None,
                   "mean": Box(*((found.to_array() + p.truth.box.to_array()) / 2))}[edges]
            labels.append(_label(p, conf, True, p.truth.box.iou(found), score, box, edges))
            continue
        unsupported += 1
        if settings.unsupported == "flag":
            labels.append(_label(p, p.pose_rank * FLAGGED_SHARE, False, None, None))
    return FrameLabels(labels, unsupported, len(detections) - len(pairs) - len(shifted))


def _label(p: Projection, confidence: float, supported: bool | None, iou: float | None, score: float | None,
           box: Box | None = None, source: str = "projection") -> Label:
    t = p.truth
    return Label(t.class_name, t.id, box or t.box, t.box, float(confidence), supported, iou, score,
                 float(t.visible_fraction), bool(t.truncated), source, "detector" if supported else "")
