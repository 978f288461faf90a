"""Decoding of the detector's raw output and the selection of detections: numpy only (no torch).

The layout constants (:data:`STRIDES`, :data:`REG_MAX`) and the selection defaults are defined here
once: the torch model, its loss, the ONNX export and its metadata import them.

Raw output layout (what ``Detector.forward`` returns in eval mode, and the raw ONNX output)
----------------------------------------------------------------------------------------
``raw`` has shape ``(B, N, 4 * reg_max + C)``. The ``N`` rows are the anchor points of the three
feature maps, stride 8 first, then 16, then 32; inside a map row-major (``y`` outer, ``x`` inner),
so for input side ``S``: ``N = sum((S // s) ** 2 for s in (8, 16, 32))``. Row ``i`` holds

* ``raw[..., 0 : 4 * reg_max]``: logits of four distributions over ``reg_max`` bins (bin ``k`` is a
  distance of ``k`` strides), for the distances from the anchor point to the left, top, right and
  bottom edges, in that order (bins of one edge contiguous);
* ``raw[..., 4 * reg_max :]``: ``C`` class logits (sigmoid, not softmax: classes are independent).

The anchor point of cell ``(x, y)`` on a map of stride ``s`` is ``((x + 0.5) * s, (y + 0.5) * s)``
in letterbox pixels. Decoding: ``d = sum_k softmax(logits)_k * k`` per edge, then
``box = (ax - d_l * s, ay - d_t * s, ax + d_r * s, ay + d_b * s)`` and ``score = sigmoid(logit)``.
:func:`decode_raw` does exactly this; ``workbench.training.model.decode_raw_torch`` is its torch twin
(the loss and the torch detector decode tensors on the model's device), and the graph of
``lwb export --postprocess`` has it as ONNX nodes.

Box merging
-----------
Several neighbouring anchors predict the same landmark, each with its own small error on each
edge. Keeping only the best-scoring one (plain NMS or top-1) throws the others away; averaging
them is the cheap way to a steadier box height, which is what ranging needs. With ``merge=True``
(the default) each selected box ``b*`` of class ``c`` is replaced by

    b = sum_i w_i b_i / sum_i w_i,   w_i = s_ic ** MERGE_POWER  for every anchor i with IoU(b_i, b*) > iou

(its own anchor included; no score threshold, so the result does not depend on ``conf``). Scores
are trained to predict the IoU of their box (IoU-aware soft targets), so the power puts the weight
on the anchors that localise best: the merged boxes' height error is smaller than the kept anchor's,
while scores and selection stay as they are (benchmarks/RESULTS.md has the figures). This is YOLOv5's
``merge`` NMS with a sharper weight; powers 4 to 8 do alike.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from workbench.core.boxes import box_iou
from workbench.core.detection.detections import Detections

STRIDES = (8, 16, 32)  # the output maps' strides, in raw-output row order
REG_MAX = 16  # bins per edge distribution: distances up to 15 strides (a model's config may differ)
MERGE_POWER = 4.0  # box merging's score weight (module docstring)
# The selection defaults of every detector: the operating score, the NMS IoU, the boxes per image.
CONF = 0.25
IOU = 0.6
MAX_DET = 100


@dataclass(frozen=True)
class DecodeSettings:
    """How a detector selects its detections: shared by ``OnnxDetector`` and ``TorchDetector``.

    Parameters
    ----------
    conf : float or None, default=None
        The lowest score a detection keeps. None: the per-class thresholds the model records
        (:mod:`workbench.core.detection.thresholds`), else ``CONF``.
    iou : float, default=IOU
        NMS IoU threshold (and the overlap of the boxes merged into a selected one).
    max_det : int, default=MAX_DET
        At most this many detections per image.
    decode : {"nms", "unique"} or None, default=None
        ``"unique"`` keeps at most one detection per class; None: the model's own mode (an ONNX
        model's metadata; ``"nms"`` for a ``TorchDetector``).
    merge : bool or None, default=None
        Box merging (module docstring); None: the model's own (an ONNX model's metadata; on for a
        ``TorchDetector``).
    """

    conf: float | None = None
    iou: float = IOU
    max_det: int = MAX_DET
    decode: str | None = None
    merge: bool | None = None

    def __post_init__(self) -> None:
        from workbench.core.config import require

        require(self.conf is None or 0 <= self.conf <= 1, "conf", "be in [0, 1] or None", self.conf)
        require(0 <= self.iou <= 1, "iou", "be in [0, 1]", self.iou)
        require(self.max_det >= 1, "max_det", "be at least 1", self.max_det)
        choices = (None, "nms", "unique")
        require(self.decode in choices, "decode", "be one of 'nms', 'unique' or None", self.decode)


def make_anchors(size: int, strides: tuple[int, ...] = STRIDES) -> tuple[NDArray, NDArray]:
    """Anchor points ``(N, 2)`` in letterbox pixels and their strides ``(N,)``, in raw-output order."""
    if size % max(strides):
        raise ValueError(f"size must be a multiple of {max(strides)}. Got {size} instead.")
    points, stride_col = [], []
    for s in strides:
        n = size // s
        ys, xs = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        points.append(np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], axis=1) * s)
        stride_col.append(np.full(n * n, s, dtype=np.float64))
    return np.concatenate(points).astype(np.float64), np.concatenate(stride_col)


_TINY = 1e-280  # a total below this is recomputed with the edge's own shift


@functools.lru_cache(maxsize=16)
def _anchors(size: int, strides: tuple[int, ...]) -> tuple[NDArray, NDArray]:
    """:func:`make_anchors`, computed once per layout (read-only)."""
    points, stride_col = make_anchors(size, strides)
    points.setflags(write=False)
    stride_col.setflags(write=False)
    return points, stride_col


@functools.lru_cache(maxsize=8)
def _moments(reg_max: int) -> NDArray:
    """``(reg_max, 2)``: a bin distribution's weights times this give its total and its bin index's sum."""
    w = np.column_stack([np.ones(reg_max), np.arange(reg_max, dtype=np.float64)])
    w.setflags(write=False)
    return w


def _expected_bins(logits: NDArray, reg_max: int) -> NDArray:
    """``(B, N, 4)``: each edge's expected bin under the softmax of its ``reg_max`` logits.

    One shift per anchor (the largest of its four edges' logits) leaves every edge's softmax as it is
    and costs a quarter of one shift per edge; an edge whose logits all lie some 640 below that shift
    would lose precision to subnormal numbers (or underflow to nothing at 745) and takes its own.
    """
    b, n, _ = logits.shape
    x = (logits - logits.max(axis=-1, keepdims=True)).reshape(b, n, 4, reg_max)
    np.exp(x, out=x)
    m = x @ _moments(reg_max)  # (B, N, 4, 2): total weight, weighted bin index
    under = ~(m[..., 0] > _TINY)  # also catches NaN
    if under.any():
        own = logits.reshape(b, n, 4, reg_max)[under]
        e = np.exp(own - own.max(axis=-1, keepdims=True))
        m[under] = e @ _moments(reg_max)
    return m[..., 1] / m[..., 0]


def decode_raw(
    raw: NDArray, size: int, reg_max: int, strides: tuple[int, ...] = STRIDES
) -> tuple[NDArray, NDArray]:
    """Raw output ``(B, N, 4 * reg_max + C)`` -> boxes ``(B, N, 4)`` letterbox xyxy, scores ``(B, N, C)``."""
    raw = np.asarray(raw)
    if raw.ndim != 3 or raw.shape[2] <= 4 * reg_max:
        raise ValueError(f"raw output must be (B, N, 4 * reg_max + C) with reg_max {reg_max}. "
                         f"Got shape {raw.shape} instead.")
    n = raw.shape[1]
    points, stride_col = _anchors(size, tuple(strides))
    if n != len(points):
        raise ValueError(f"raw output must have {len(points)} rows for size {size}. Got {n} instead.")
    dist = _expected_bins(raw[..., : 4 * reg_max].astype(np.float64), reg_max)
    dist *= stride_col[None, :, None]  # (B, N, 4) ltrb in pixels
    boxes = np.concatenate([points[None] - dist[..., :2], points[None] + dist[..., 2:]], axis=-1)
    scores = 1.0 / (1.0 + np.exp(-raw[..., 4 * reg_max :].astype(np.float64)))
    return boxes, scores


def nms(
    boxes: NDArray, scores: NDArray, iou_threshold: float, max_keep: int | None = None
) -> NDArray[np.int64]:
    """Greedy non-maximum suppression; indices of the kept boxes, highest score first.

    A box is suppressed by a higher-scoring kept box when their IoU exceeds ``iou_threshold``;
    ``max_keep`` stops after that many boxes (the rest could only be kept after them).
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    order = np.argsort(-np.asarray(scores), kind="stable")
    area = np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 0, None)
    keep = []
    while order.size and (max_keep is None or len(keep) < max_keep):
        i, rest = order[0], order[1:]
        keep.append(i)
        lt = np.maximum(boxes[i, :2], boxes[rest, :2])
        rb = np.minimum(boxes[i, 2:], boxes[rest, 2:])
        inter = np.clip(rb - lt, 0, None).prod(axis=1)
        union = area[i] + area[rest] - inter
        iou = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
        order = rest[iou <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


def batched_nms(
    boxes: NDArray, scores: NDArray, class_ids: NDArray, iou_threshold: float, max_keep: int | None = None
) -> NDArray[np.int64]:
    """NMS within each class only: boxes of different classes never suppress one another.

    Each class is shifted by its own offset, larger than every coordinate, so one NMS does all.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if not len(boxes):
        return np.zeros(0, dtype=np.int64)
    offset = np.asarray(class_ids, dtype=np.float64)[:, None] * (np.abs(boxes).max() * 2 + 1)
    return nms(boxes + offset, scores, iou_threshold, max_keep)


def merge_boxes(
    kept: NDArray, class_ids: NDArray, boxes: NDArray, scores: NDArray, iou_threshold: float
) -> NDArray:
    """Selected boxes ``(K, 4)`` of classes ``(K,)`` -> their merged boxes (module docstring).

    ``boxes`` ``(N, 4)`` and ``scores`` ``(N, C)`` are every anchor's candidates of the image.
    """
    kept = np.asarray(kept, dtype=np.float64).reshape(-1, 4)
    if not len(kept):
        return kept
    overlap = box_iou(kept, boxes)  # (K, N)
    weight = np.where(overlap > iou_threshold, scores[:, class_ids].T ** MERGE_POWER, 0.0)  # (K, N)
    total = weight.sum(axis=1, keepdims=True)
    merged = weight @ boxes / np.where(total > 0, total, 1.0)
    return np.where(total > 0, merged, kept)


def select_detections(
    boxes: NDArray,
    scores: NDArray,
    *,
    conf: float | NDArray = CONF,
    iou: float = IOU,
    mode: str = "nms",
    max_det: int = MAX_DET,
    pre_nms: int = 3000,
    merge: bool = True,
) -> Detections:
    """Candidates of one image (``(N, 4)`` boxes, ``(N, C)`` scores) -> final :class:`Detections`.

    ``conf`` is one score or one per class ``(C,)`` (fitted thresholds).

    ``mode="nms"``: every (anchor, class) pair scoring at least ``conf`` is a candidate, then
    per-class NMS (the usual choice for ordinary datasets). ``mode="unique"``: at most one detection
    per class, the best-scoring anchor of that class (site landmarks are unique). ``merge``: each
    selected box becomes the weighted mean of its class's boxes overlapping it by more than ``iou``
    (module docstring); scores and which detections are kept do not change.
    """
    boxes, scores = np.asarray(boxes, dtype=np.float64), np.asarray(scores, dtype=np.float64)
    if mode == "unique":
        best = scores.argmax(axis=0)  # (C,) best anchor per class
        best_scores = scores[best, np.arange(scores.shape[1])]
        cls = np.nonzero(best_scores >= conf)[0]
        order = cls[np.argsort(-best_scores[cls], kind="stable")][:max_det]
        det = Detections(boxes[best[order]], best_scores[order], order)
        return _merged(det, boxes, scores, iou) if merge else det
    if mode != "nms":
        raise ValueError(f"mode must be one of 'nms', 'unique'. Got {mode!r} instead.")
    anchor, cls = np.nonzero(scores >= conf)
    cand = scores[anchor, cls]
    if len(cand) > pre_nms:
        top = np.argpartition(-cand, pre_nms)[:pre_nms]
        anchor, cls, cand = anchor[top], cls[top], cand[top]
    keep = batched_nms(boxes[anchor], cand, cls, iou, max_det)
    det = Detections(boxes[anchor[keep]], cand[keep], cls[keep])
    return _merged(det, boxes, scores, iou) if merge else det


def _merged(det: Detections, boxes: NDArray, scores: NDArray, iou: float) -> Detections:
    return Detections(merge_boxes(det.boxes, det.class_ids, boxes, scores, iou), det.scores, det.class_ids)
