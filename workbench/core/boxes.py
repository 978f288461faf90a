"""The one box form used inside the workbench, and the conversions at the format boundaries.

Coordinate convention (the only place it is defined)
---------------------------------------------------
Boxes are absolute pixel ``xyxy`` floats in *continuous, 0-based* image coordinates: pixel ``i``
covers the interval ``[i, i + 1)``, the image spans ``[0, width] x [0, height]``, and a box that
covers pixels 0..9 in x is ``x1 = 0.0, x2 = 10.0`` (width 10).

Formats convert only at the boundary, with the format in the function name (as albumentations
does):

=============  ==============================================  ==========================
format         stored as                                       converter
=============  ==============================================  ==========================
``voc``        1-based inclusive pixel indices xmin..xmax      ``voc_to_xyxy`` / back
``yolo``       normalised centre x, y, width, height           ``yolo_to_xyxy`` / back
``coco``       absolute x, y (top-left), width, height         ``coco_to_xyxy`` / back
=============  ==============================================  ==========================

A VOC box ``xmin=1, xmax=10`` covers pixels 1..10 (1-based), i.e. 0..9 0-based, so it becomes
``x1 = xmin - 1 = 0``, ``x2 = xmax = 10``. The inverse is exact for integers, and decimal VOC
coordinates (VOC2012 has a few) pass through the same affine map.

All converters take and return arrays of shape ``(N, 4)`` (or a single box of shape ``(4,)``) and
never modify their input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def _as_boxes(boxes: ArrayLike) -> FloatArray:
    arr = np.array(boxes, dtype=np.float64)  # a copy: inputs are never modified
    if arr.shape[-1:] != (4,):
        raise ValueError(f"boxes must have shape (N, 4) or (4,). Got shape {arr.shape} instead.")
    return arr


def voc_to_xyxy(boxes: ArrayLike) -> FloatArray:
    """1-based inclusive VOC ``xmin, ymin, xmax, ymax`` -> continuous 0-based xyxy."""
    b = _as_boxes(boxes)
    b[..., 0] -= 1.0
    b[..., 1] -= 1.0
    return b


def xyxy_to_voc(boxes: ArrayLike) -> FloatArray:
    """Continuous 0-based xyxy -> 1-based inclusive VOC (round the result for LabelImg integers)."""
    b = _as_boxes(boxes)
    b[..., 0] += 1.0
    b[..., 1] += 1.0
    return b


def yolo_to_xyxy(boxes: ArrayLike, width: float, height: float) -> FloatArray:
    """Normalised ``cx, cy, w, h`` -> absolute xyxy in an image of ``width`` x ``height``."""
    b = _as_boxes(boxes)
    cx, cy, w, h = (b[..., i].copy() for i in range(4))
    b[..., 0] = (cx - w / 2) * width
    b[..., 1] = (cy - h / 2) * height
    b[..., 2] = (cx + w / 2) * width
    b[..., 3] = (cy + h / 2) * height
    return b


def xyxy_to_yolo(boxes: ArrayLike, width: float, height: float) -> FloatArray:
    """Absolute xyxy -> normalised ``cx, cy, w, h``."""
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive. Got {width}x{height} instead.")
    b = _as_boxes(boxes)
    x1, y1, x2, y2 = (b[..., i].copy() for i in range(4))
    b[..., 0] = (x1 + x2) / 2 / width
    b[..., 1] = (y1 + y2) / 2 / height
    b[..., 2] = (x2 - x1) / width
    b[..., 3] = (y2 - y1) / height
    return b


def coco_to_xyxy(boxes: ArrayLike) -> FloatArray:
    """COCO ``x, y, w, h`` (absolute, top-left) -> xyxy."""
    b = _as_boxes(boxes)
    b[..., 2] += b[..., 0]
    b[..., 3] += b[..., 1]
    return b


def xyxy_to_coco(boxes: ArrayLike) -> FloatArray:
    """xyxy -> COCO ``x, y, w, h``."""
    b = _as_boxes(boxes)
    b[..., 2] -= b[..., 0]
    b[..., 3] -= b[..., 1]
    return b


def box_iou(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Pairwise IoU of xyxy boxes: ``(N, 4) x (M, 4) -> (N, M)``; empty inputs give empty output."""
    a = _as_boxes(a).reshape(-1, 4)
    b = _as_boxes(b).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0, None).prod(-1)
    area_a = np.clip(a[:, 2:] - a[:, :2], 0, None).prod(-1)
    area_b = np.clip(b[:, 2:] - b[:, :2], 0, None).prod(-1)
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, 0.0)


@dataclass(frozen=True, slots=True)
class Box:
    """One box in the canonical form (see the module docstring for the convention)."""

    x1: float
    y1: float
    x2: float
    y2: float

    @classmethod
    def from_array(cls, values: ArrayLike) -> Box:
        x1, y1, x2, y2 = (float(v) for v in np.asarray(values, dtype=np.float64).reshape(4))
        return cls(x1, y1, x2, y2)

    def to_array(self) -> FloatArray:
        return np.array([self.x1, self.y1, self.x2, self.y2], dtype=np.float64)

    @property
    def width(self) -> float:
        return self.x2 - self.x1

    @property
    def height(self) -> float:
        return self.y2 - self.y1

    @property
    def area(self) -> float:
        return max(self.width, 0.0) * max(self.height, 0.0)

    @property
    def center(self) -> tuple[float, float]:
        return ((self.x1 + self.x2) / 2, (self.y1 + self.y2) / 2)

    def is_finite(self) -> bool:
        return bool(np.isfinite(self.to_array()).all())

    def clip(self, width: float, height: float) -> Box:
        """The part of the box inside a ``width`` x ``height`` image (may become degenerate)."""
        return Box(
            min(max(self.x1, 0.0), width),
            min(max(self.y1, 0.0), height),
            min(max(self.x2, 0.0), width),
            min(max(self.y2, 0.0), height),
        )

    def iou(self, other: Box) -> float:
        return float(box_iou(self.to_array(), other.to_array())[0, 0])
