"""The in-graph decoding and selection of a ``--postprocess`` ONNX model, written with ``onnx.helper``.

:func:`add_postprocess` appends the decoding of :mod:`workbench.core.detection.decode` to the raw
graph (anchors and strides as constants), then the selection: per-class top-1 (``unique``) or ONNX
``NonMaxSuppression`` (``nms``), then, with ``merge``, the box merging of
:func:`workbench.core.detection.decode.merge_boxes` (a batched MatMul of the weights with the
candidate boxes). Its output layouts are :data:`workbench.export.metadata.OUTPUT_LAYOUTS`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench.core.detection.decode import MERGE_POWER, make_anchors

from .metadata import ModelMetadata

RAW_OUTPUT = "raw"
DET_OUTPUT = "detections"


def _anchor_constants(imgsz: int, strides: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    points, stride = make_anchors(imgsz, strides)
    return points.astype(np.float32), stride.astype(np.float32)[:, None]  # (N, 2), (N, 1)


class _Graph:
    """Collects nodes and initializers under a name prefix (so nothing clashes with the raw graph)."""

    def __init__(self, prefix: str = "pp/") -> None:
        self.prefix, self.nodes, self.inits, self._n = prefix, [], [], 0

    def const(self, name: str, value: np.ndarray) -> str:
        from onnx import numpy_helper

        full = self.prefix + name
        self.inits.append(numpy_helper.from_array(np.asarray(value), full))
        return full

    def op(self, op_type: str, inputs: list[str], out: str | None = None, **attrs: Any) -> str:
        from onnx import helper

        self._n += 1
        out = out or f"{self.prefix}{op_type.lower()}_{self._n}"
        self.nodes.append(
            helper.make_node(op_type, inputs, [out], name=f"{self.prefix}{op_type}_{self._n}", **attrs)
        )
        return out

    def slice_last(self, x: str, start: int, end: int, name: str) -> str:
        s = self.const(f"{name}_s", np.array([start], np.int64))
        e = self.const(f"{name}_e", np.array([end], np.int64))
        return self.op("Slice", [x, s, e, self.const(f"{name}_a", np.array([-1], np.int64))])


def _decode_nodes(g: _Graph, raw: str, meta: ModelMetadata) -> tuple[str, str]:
    """Nodes for ``decode_raw``: boxes ``(B, N, 4)`` letterbox xyxy and scores ``(B, N, C)``."""
    r, c = meta.reg_max, meta.num_classes
    points, stride = _anchor_constants(meta.imgsz, meta.strides)
    logits = g.slice_last(raw, 0, 4 * r, "box")
    bins = g.op("Reshape", [logits, g.const("bins_shape", np.array([0, 0, 4, r], np.int64))])  # (B, N, 4, R)
    prob = g.op("Softmax", [bins], axis=-1)
    dist = g.op("MatMul", [prob, g.const("proj", np.arange(r, dtype=np.float32))])  # (B, N, 4) in strides
    dist = g.op("Mul", [dist, g.const("stride", stride)])  # (B, N, 4) in pixels
    lt, rb = g.slice_last(dist, 0, 2, "lt"), g.slice_last(dist, 2, 4, "rb")
    pts = g.const("anchors", points)
    boxes = g.op("Concat", [g.op("Sub", [pts, lt]), g.op("Add", [pts, rb])], axis=-1)
    scores = g.op("Sigmoid", [g.slice_last(raw, 4 * r, 4 * r + c, "cls")])
    return boxes, scores


def _reduce_max(g: _Graph, x: str, axis: int, opset: int) -> str:
    if opset >= 18:  # ReduceMax takes its axes as an input from opset 18
        return g.op("ReduceMax", [x, g.const("rmax_axes", np.array([axis], np.int64))], keepdims=1)
    return g.op("ReduceMax", [x], axes=[axis], keepdims=1)


def _merge_nodes(g: _Graph, picked: str, cand: str, weight: str, iou: float) -> str:
    """``merge_boxes`` in the graph: picked ``(X, Y, 1, 4)``, candidates ``(X, 1|Y, N, 4)``, their
    scores ``(X, Y, N, 1)`` -> merged boxes ``(X, Y, 1, 4)`` (the picked box where no weight is left)."""

    def area(b: str, name: str) -> str:
        wh = g.op("Sub", [g.slice_last(b, 2, 4, f"{name}_rb"), g.slice_last(b, 0, 2, f"{name}_lt")])
        wh = g.op("Relu", [wh])
        return g.op("Mul", [g.slice_last(wh, 0, 1, f"{name}_w"), g.slice_last(wh, 1, 2, f"{name}_h")])

    lt = g.op("Max", [g.slice_last(picked, 0, 2, "mp_lt"), g.slice_last(cand, 0, 2, "mc_lt")])
    rb = g.op("Min", [g.slice_last(picked, 2, 4, "mp_rb"), g.slice_last(cand, 2, 4, "mc_rb")])
    inter = area(g.op("Concat", [lt, rb], axis=-1), "mi")  # (X, Y, N, 1)
    union = g.op("Sub", [g.op("Add", [area(picked, "mpa"), area(cand, "mca")]), inter])
    overlap = g.op("Div", [inter, g.op("Max", [union, g.const("m_eps", np.array(1e-9, np.float32))])])
    near = g.op("Cast", [g.op("Greater", [overlap, g.const("m_iou", np.array(iou, np.float32))])], to=1)
    power = g.const("m_power", np.array(MERGE_POWER, np.float32))
    w = g.op("Mul", [near, g.op("Pow", [weight, power])])  # (X, Y, N, 1)
    ones = g.op(
        "Add",
        [
            g.op("Mul", [g.slice_last(cand, 0, 1, "m_one"), g.const("m_zero", np.zeros((), np.float32))]),
            g.const("m_unit", np.ones((), np.float32)),
        ],
    )
    cand1 = g.op("Concat", [cand, ones], axis=-1)  # (X, 1|Y, N, 5)
    acc = g.op("MatMul", [g.op("Transpose", [w], perm=[0, 1, 3, 2]), cand1])  # (X, Y, 1, 5)
    num, den = g.slice_last(acc, 0, 4, "m_num"), g.slice_last(acc, 4, 5, "m_den")
    merged = g.op("Div", [num, g.op("Max", [den, g.const("m_tiny", np.array(1e-30, np.float32))])])
    return g.op("Where", [g.op("Greater", [den, g.const("m_nil", np.zeros((), np.float32))]), merged, picked])


def _reshape(g: _Graph, x: str, shape: list[int], name: str) -> str:
    return g.op("Reshape", [x, g.const(name, np.array(shape, np.int64))])


def _unique_nodes(g: _Graph, boxes: str, scores: str, meta: ModelMetadata) -> str:
    """Per-class top-1 (ties: the first anchor, as numpy's argmax): ``(B, C, 6)``."""
    idx = g.op("ArgMax", [scores], axis=1, keepdims=1)  # (B, 1, C)
    best = g.op("Transpose", [_reduce_max(g, scores, 1, meta.opset)], perm=[0, 2, 1])  # (B, C, 1)
    idx = g.op(
        "Expand", [g.op("Transpose", [idx], perm=[0, 2, 1]), g.const("four", np.array([1, 1, 4], np.int64))]
    )
    picked = g.op("GatherElements", [boxes, idx], axis=1)  # (B, C, 4)
    if meta.merges:
        scores_t = g.op("Transpose", [scores], perm=[0, 2, 1])  # (B, C, N)
        merged = _merge_nodes(
            g,
            _reshape(g, picked, [0, 0, 1, 4], "u_picked"),
            _reshape(g, boxes, [0, 1, -1, 4], "u_cand"),
            _reshape(g, scores_t, [0, 0, -1, 1], "u_weight"),
            float(meta.decode["iou"]),
        )
        picked = _reshape(g, merged, [0, 0, 4], "u_merged")
    cls = g.const("class_ids", np.arange(meta.num_classes, dtype=np.float32).reshape(1, -1, 1))
    cls = g.op("Expand", [cls, g.op("Shape", [best])])  # (B, C, 1)
    return g.op("Concat", [picked, best, cls], DET_OUTPUT, axis=2)


def _nms_nodes(g: _Graph, boxes: str, scores: str, meta: ModelMetadata) -> str:
    """Per-class ONNX NonMaxSuppression over the batch: ``(K, 7)``."""
    d = meta.decode
    scores_t = g.op("Transpose", [scores], perm=[0, 2, 1])  # (B, C, N)
    sel = g.op(
        "NonMaxSuppression",
        [
            boxes,
            scores_t,
            g.const("max_det", np.array([int(d["max_det"])], np.int64)),
            g.const("iou", np.array([float(d["iou"])], np.float32)),
            g.const("conf", np.array([float(d["conf"])], np.float32)),
        ],
    )  # (K, 3): batch, class, anchor
    cols = {
        k: g.const(f"col_{k}", np.array(v, np.int64)) for k, v in {"bn": [0, 2], "b": [0], "c": [1]}.items()
    }
    picked = g.op("GatherND", [boxes, g.op("Gather", [sel, cols["bn"]], axis=1)])  # (K, 4)
    if meta.merges:
        image = g.op("Gather", [sel, g.const("col_b0", np.array(0, np.int64))], axis=1)  # (K,)
        image_class = g.op("Gather", [sel, g.const("col_bc", np.array([0, 1], np.int64))], axis=1)
        merged = _merge_nodes(
            g,
            _reshape(g, picked, [-1, 1, 1, 4], "n_picked"),
            _reshape(g, g.op("Gather", [boxes, image], axis=0), [0, 1, -1, 4], "n_cand"),  # (K, 1, N, 4)
            _reshape(g, g.op("GatherND", [scores_t, image_class]), [0, 1, -1, 1], "n_weight"),
            float(d["iou"]),
        )
        picked = _reshape(g, merged, [-1, 4], "n_merged")
    score = g.op("Unsqueeze", [g.op("GatherND", [scores_t, sel]), g.const("ax1", np.array([1], np.int64))])
    batch = g.op("Cast", [g.op("Gather", [sel, cols["b"]], axis=1)], to=1)  # float32 (K, 1)
    cls = g.op("Cast", [g.op("Gather", [sel, cols["c"]], axis=1)], to=1)
    return g.op("Concat", [batch, picked, score, cls], DET_OUTPUT, axis=1)


def add_postprocess(model: Any, meta: ModelMetadata) -> Any:
    """Append decoding and selection to a raw ``onnx.ModelProto`` (in place; also returned).

    The output ``raw`` is replaced by ``detections`` (layout by ``meta.decode["mode"]``).
    """
    from onnx import TensorProto, helper

    outputs = [o.name for o in model.graph.output]
    if outputs != [RAW_OUTPUT]:
        raise ValueError(f"the graph must have the single output {RAW_OUTPUT!r}. Got {outputs} instead.")
    g = _Graph()
    boxes, scores = _decode_nodes(g, RAW_OUTPUT, meta)
    if meta.decode["mode"] == "unique":
        _unique_nodes(g, boxes, scores, meta)
        shape = ["batch", meta.num_classes, 6]
    else:
        _nms_nodes(g, boxes, scores, meta)
        shape = ["detections", 7]
    model.graph.node.extend(g.nodes)
    model.graph.initializer.extend(g.inits)
    del model.graph.output[:]
    model.graph.output.append(helper.make_tensor_value_info(DET_OUTPUT, TensorProto.FLOAT, shape))
    return model
