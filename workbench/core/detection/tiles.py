"""Tiled inference: a frame's small, distant landmarks seen at the detector's own resolution (torch-free).

A 640 x 480 frame letterboxed to a 320 input halves every box: a landmark 24 px tall in the frame
reaches the detector at 12 px, where its stride-8 head finds little. Tiled inference (SAHI's sliced
prediction, Akyon et al., 2022) runs the detector on overlapping square windows of the frame as well
as on the whole frame, shifts each window's boxes back into the frame, leaves out the boxes a window
cut (an edge within :attr:`TileSettings.edge_px` of a window side that lies inside the frame: a
neighbouring window, or the whole frame, sees that landmark whole) and merges the rest by the
detector's own rule: per-class NMS at its IoU, or the best box of each class for unique landmarks.
Each window is one more detector run: the frame costs ``1 + len(tile_windows(...))`` runs.

:class:`TiledDetector` wraps any detector with ``predict(images)`` (the ONNX and the torch one) and
has the same ``predict``, so ``lwb val --tiles`` and :func:`~.predictions.predict_dataset` take it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from workbench.core.detection.decode import batched_nms
from workbench.core.detection.detections import Detections

__all__ = ["TileSettings", "TiledDetector", "tile_windows"]


@dataclass(frozen=True)
class TileSettings:
    """How a frame is cut into windows.

    Parameters
    ----------
    size : int
        A window's side in frame pixels (the detector letterboxes each window to its input size: a
        window as large as the input is seen at scale 1).
    overlap : float, default=0.25
        The least share of a window's side that neighbouring windows share: a landmark up to
        ``overlap * size`` across lies whole inside some window.
    full_frame : bool, default=True
        Also run the whole frame, for the landmarks larger than the overlap.
    edge_px : float, default=2.0
        A window's box with an edge this close to a window side inside the frame is a cut one.
    """

    size: int
    overlap: float = 0.25
    full_frame: bool = True
    edge_px: float = 2.0

    def __post_init__(self) -> None:
        if not (isinstance(self.size, int) and self.size >= 32):
            raise ValueError(f"size must be an integer of at least 32 pixels. Got {self.size!r} instead.")
        if not 0.0 <= self.overlap < 1.0:
            raise ValueError(f"overlap must be in [0, 1). Got {self.overlap!r} instead.")
        if not (math.isfinite(self.edge_px) and self.edge_px >= 0):
            raise ValueError(f"edge_px must be a finite number >= 0. Got {self.edge_px!r} instead.")


def _starts(length: int, size: int, overlap: float) -> NDArray[np.int64]:
    """Window starts along one side: evenly spread, neighbours sharing at least ``overlap * size``."""
    if length <= size:
        return np.zeros(1, dtype=np.int64)
    n = math.ceil((length - size) / (size * (1.0 - overlap))) + 1
    return np.rint(np.linspace(0, length - size, n)).astype(np.int64)


def tile_windows(width: int, height: int, settings: TileSettings) -> NDArray[np.int64]:
    """``(K, 4)`` windows ``x0, y0, x1, y1`` covering a ``width x height`` frame, row by row; a side
    shorter than ``settings.size`` is one window of the frame's extent there."""
    xs, ys = _starts(width, settings.size, settings.overlap), _starts(height, settings.size, settings.overlap)
    return np.array([[x, y, min(x + settings.size, width), min(y + settings.size, height)]
                     for y in ys for x in xs], dtype=np.int64).reshape(-1, 4)


def _uncut(boxes: NDArray, window: NDArray, width: int, height: int, edge_px: float) -> NDArray[np.bool_]:
    """Of a window's boxes (frame pixels), those no inner window side cuts."""
    x0, y0, x1, y1 = window
    cut = np.zeros(len(boxes), dtype=bool)
    if x0 > 0:
        cut |= boxes[:, 0] <= x0 + edge_px
    if y0 > 0:
        cut |= boxes[:, 1] <= y0 + edge_px
    if x1 < width:
        cut |= boxes[:, 2] >= x1 - edge_px
    if y1 < height:
        cut |= boxes[:, 3] >= y1 - edge_px
    return ~cut


class TiledDetector:
    """``detector`` run on :func:`tile_windows` of each frame (and on the whole frame), merged.

    Every other attribute (``classes``, ``conf``, ``imgsz`` ...) is the wrapped detector's.
    """

    def __init__(self, detector: Any, settings: TileSettings) -> None:
        self.detector, self.settings = detector, settings

    _OWN = ("detector", "settings")

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["detector"], name)

    def __setattr__(self, name: str, value: Any) -> None:
        # the operating thresholds (``conf``, ``class_conf``) are the wrapped detector's to change
        if name in self._OWN:
            object.__setattr__(self, name, value)
        else:
            setattr(self.detector, name, value)

    def runs_per_frame(self, width: int, height: int) -> int:
        """Detector runs a ``width x height`` frame costs."""
        return len(tile_windows(width, height, self.settings)) + int(self.settings.full_frame)

    def predict(self, images: Any) -> Detections | list[Detections]:
        """As the wrapped detector's ``predict``: one :class:`Detections` for one image (an RGB array or
        a path), a list for a list of them."""
        single = isinstance(images, str | Path) or (isinstance(images, np.ndarray) and images.ndim in (2, 3))
        batch = [images] if single else list(images)
        if any(not isinstance(im, np.ndarray) for im in batch):
            from workbench.core.detection.letterbox import read_rgb  # OpenCV: only for paths

            batch = [im if isinstance(im, np.ndarray) else read_rgb(str(im)) for im in batch]
        out = [self._frame(im) for im in batch]
        return out[0] if single else out

    def _frame(self, image: np.ndarray) -> Detections:
        height, width = image.shape[:2]
        windows = tile_windows(width, height, self.settings)
        crops = [image[y0:y1, x0:x1] for x0, y0, x1, y1 in windows]
        found = self.detector.predict(([image] if self.settings.full_frame else []) + crops)
        parts = found[:1] if self.settings.full_frame else []
        for window, dets in zip(windows, found[-len(windows):]):
            shifted = dets.boxes + np.tile(window[:2], 2)
            keep = _uncut(shifted, window, width, height, self.settings.edge_px)
            parts.append(Detections(shifted[keep], dets.scores[keep], dets.class_ids[keep]))
        return self._merge(parts)

    def _merge(self, parts: Sequence[Detections]) -> Detections:
        boxes = np.concatenate([p.boxes for p in parts])
        scores = np.concatenate([p.scores for p in parts])
        ids = np.concatenate([p.class_ids for p in parts])
        if self.detector.decode == "unique":  # the best box of each class
            order = np.argsort(-scores, kind="stable")
            _, first = np.unique(ids[order], return_index=True)
            keep = order[first]
            keep = keep[np.argsort(-scores[keep], kind="stable")]
        else:
            keep = batched_nms(boxes, scores, ids, self.detector.iou)
        keep = keep[: self.detector.max_det]
        return Detections(boxes[keep], scores[keep], ids[keep]).named(self.detector.classes)
