"""Export a detector to ONNX: the raw graph, an optional in-graph decoding, metadata, ``onnx.checker``.

Which exporter: torch 2.13's ``torch.onnx.export`` defaults to ``dynamo=True`` (the torch.export
based exporter), which needs ``onnxscript``, not one of our dependencies, and emits a graph that
OpenCV DNN reads less reliably. We call the same public function with ``dynamo=False`` (the
TorchScript exporter) and ``dynamic_axes`` for the batch: a plain, constant-folded graph of Conv,
Sigmoid, Mul, Add, Concat, MaxPool, Resize, Slice, Reshape and Transpose that onnxruntime and
``cv2.dnn.readNetFromONNX`` both run.

The ``--postprocess`` variant appends, with ``onnx.helper``, the decoding of
:mod:`workbench.core.detection.decode` to the raw graph (anchors and strides as constants), then the
selection: per-class top-1 (``unique``) or ONNX ``NonMaxSuppression`` (``nms``), then, with
``merge``, the box merging of :func:`workbench.core.detection.decode.merge_boxes` (a batched
MatMul of the weights with the candidate boxes). Its output layouts are
:data:`workbench.export.metadata.OUTPUT_LAYOUTS`.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.detection.decode import IOU, MAX_DET, MERGE_POWER, STRIDES, make_anchors
from workbench.training.settings import TrainSettings, recorded_settings

from .metadata import INPUT_NAME, ModelMetadata, write_metadata

RAW_OUTPUT = "raw"
DET_OUTPUT = "detections"


def export_raw_proto(model: Any, imgsz: int, *, opset: int = 17, dynamic_batch: bool = True) -> Any:
    """The raw graph of a torch detector as an ``onnx.ModelProto`` (input ``images``, output ``raw``)."""
    import onnx
    import torch

    if imgsz % max(STRIDES):
        raise ValueError(f"imgsz must be a multiple of {max(STRIDES)}. Got {imgsz} instead.")
    model = model.eval().float().to("cpu")
    x = torch.zeros(2 if dynamic_batch else 1, 3, imgsz, imgsz)
    buf = io.BytesIO()
    axes = {INPUT_NAME: {0: "batch"}, RAW_OUTPUT: {0: "batch"}} if dynamic_batch else None
    with warnings.catch_warnings(), torch.no_grad():
        # The TorchScript exporter is chosen on purpose (module docstring); silence its notice.
        warnings.filterwarnings("ignore", message=".*legacy TorchScript-based ONNX export.*")
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torch\.onnx")
        torch.onnx.export(
            model,
            (x,),
            buf,
            dynamo=False,
            opset_version=opset,
            input_names=[INPUT_NAME],
            output_names=[RAW_OUTPUT],
            dynamic_axes=axes,
            do_constant_folding=True,
        )
    return onnx.load_from_string(buf.getvalue())


# --------------------------------------------------------------------------------------------
# In-graph decoding and selection
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Writing a model file
# --------------------------------------------------------------------------------------------


def finalize(model: Any, meta: ModelMetadata, out: str | Path) -> Path:
    """Set the metadata, run ``onnx.checker`` (full check, with shape inference), write ``out`` atomically."""
    import onnx

    from workbench.core.io_utils import atomic_write_bytes, enospc_names

    write_metadata(model, meta)
    model.producer_name, model.doc_string = (
        "landmark-workbench",
        (
            f"Landmark Workbench detector ({meta.variant}); "
            "metadata under metadata_props['landmark_workbench']"
        ),
    )
    onnx.checker.check_model(model, full_check=True)
    out = Path(out)
    with enospc_names(out):  # a full disk: one line naming the file, and no half-written one
        atomic_write_bytes(out, model.SerializeToString())
    return out


def export_onnx(
    model: Any,
    out: str | Path,
    *,
    classes: tuple[str, ...] | list[str],
    imgsz: int = 320,
    opset: int = 17,
    postprocess: bool = False,
    decode: str = "nms",
    conf: float = 0.001,
    iou: float = IOU,
    max_det: int = MAX_DET,
    dynamic_batch: bool = True,
    training: dict[str, Any] | None = None,
    merge: bool = True,
) -> ModelMetadata:
    """Export a torch :class:`~workbench.training.model.Detector` to ``out``; returns the metadata written.

    ``postprocess`` puts decoding and selection (``decode`` ``"nms"`` or ``"unique"``, with ``conf``,
    ``iou``, ``max_det`` and ``merge`` baked in) into the graph; otherwise the graph returns the raw
    head output (and ``merge`` is the runtime's default).
    """
    cfg = model.cfg
    if len(classes) != cfg.num_classes:
        raise ValueError(
            f"classes must name the model's {cfg.num_classes} classes. Got {len(classes)} instead."
        )
    meta = ModelMetadata(
        classes=tuple(classes),
        imgsz=int(imgsz),
        reg_max=cfg.reg_max,
        strides=tuple(cfg.strides),
        opset=opset,
        variant="postprocess" if postprocess else "raw",
        dynamic_batch=dynamic_batch,
        training=training or {},
        decode={
            "mode": decode,
            "conf": float(conf),
            "iou": float(iou),
            "max_det": int(max_det),
            "merge": bool(merge),
        },
    )
    proto = export_raw_proto(model, meta.imgsz, opset=opset, dynamic_batch=dynamic_batch)
    if postprocess:
        add_postprocess(proto, meta)
    finalize(proto, meta, out)
    return meta


def training_summary(meta: dict[str, Any], path: str | Path) -> dict[str, Any]:
    """What a model file should say about its training, from ``load_checkpoint``'s metadata.

    Only what the checkpoint recorded: a setting it lacks is None here, not the current default.
    """
    s = meta.get("settings", {})
    return {
        "checkpoint": Path(path).name,
        "data": s.get("data") or None,
        "val_data": s.get("val_data"),
        "model": s.get("model"),
        "imgsz": meta.get("imgsz"),
        "epochs_done": int(meta.get("epoch", -1)) + 1,
        "epochs": s.get("epochs"),
        "seed": s.get("seed"),
        "augment": s.get("augment"),
        "metrics": {
            k: float(v)
            for k, v in meta.get("metrics", {}).items()
            if isinstance(v, int | float) and np.isfinite(v)
        },
    }


# --------------------------------------------------------------------------------------------
# `lwb export`: checkpoint -> model file(s), parity, int8, report
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExportSettings:
    """Everything ``lwb export`` depends on; None means: take it from the checkpoint.

    Parameters
    ----------
    model : str, default=""
        The checkpoint to export (a run's ``best.pt`` or ``last.pt``); required.
    out : str or None, default=None
        The ONNX file to write; None: the checkpoint's path with the suffix ``.onnx``. The report is
        written beside it (suffix ``.json``), the int8 twin as ``<stem>.int8.onnx``.
    imgsz : int or None, default=None
        Input side, a multiple of 32; None: the side the checkpoint trained at.
    opset : int, default=17
        ONNX opset, 11 to 20 (from 18 on, ReduceMax takes its axes as an input; the in-graph decoding
        writes either form).
    dynamic_batch : bool, default=True
        A dynamic batch dimension, so that one file serves any batch size; False fixes it to 1
        (``--static-batch``).
    postprocess : bool, default=False
        Decode and select the detections inside the graph (output ``detections``, described in the
        metadata). False writes the raw output, which the torch-free ``OnnxDetector`` decodes in numpy.
    decode : str or None, default=None
        ``"nms"`` or ``"unique"``; None: the checkpoint's training setting. Recorded in the metadata.
    merge : bool or None, default=None
        Box merging (in the graph with ``postprocess``); None: the checkpoint's setting.
    conf : float, default=0.001
        Score threshold baked into a ``postprocess`` graph. Low, so that a runtime can filter above it
        at any operating score, and mAP can be computed from its output (as evaluation does at 0.001).
    iou : float or None, default=None
        NMS IoU threshold; None: the checkpoint's.
    max_det : int, default=MAX_DET
        At most this many detections per image.
    parity : bool, default=True
        Compare the exported model with the torch model: raw outputs, detections, and OpenCV DNN as a
        second client (tolerances in :mod:`workbench.export.parity`); ``lwb export`` exits 1 when a
        check fails. On by default: an export must predict what the validated model predicted.
    parity_images : int, default=4
        Images for the parity checks: validation images when there are enough of them, else training
        images, else synthetic noise images.
    parity_conf : float, default=0.05
        The score at which the parity check compares detections (never below the graph's ``conf``).
        :func:`~workbench.export.parity.check_parity` lowers it for a model that scores lower, so that
        an untrained model still gives detections to compare.
    int8 : bool, default=False
        Also write a static int8 (QDQ, per-channel) model calibrated on training images, with its
        latency and accuracy beside the float32 model's in the report. benchmarks/export_latency.py
        measures both against its latency goals.
    calib_images : int, default=64
        Training images the int8 calibration reads (chosen by ``seed``; at most the training set);
        without reachable training data, at most 16 synthetic noise images.
    data : str or None, default=None
        Data for calibration and validation; None: the checkpoint's recorded data, found as recorded
        or relative to the checkpoint's folder.
    seed : int, default=0
        Seed of the image choices (parity and calibration).
    """

    model: str = ""
    out: str | None = None  # default: the checkpoint's path with the suffix .onnx
    imgsz: int | None = None
    opset: int = 17
    dynamic_batch: bool = True
    postprocess: bool = False
    decode: str | None = None  # "nms" or "unique"; default: the checkpoint's training setting
    merge: bool | None = None  # box merging (in the graph with postprocess); default: the checkpoint's
    conf: float = 0.001  # score threshold baked into a --postprocess graph (the runtime filters above it)
    iou: float | None = None
    max_det: int = MAX_DET
    parity: bool = True
    parity_images: int = 4
    parity_conf: float = 0.05
    int8: bool = False
    calib_images: int = 64
    data: str | None = None  # calibration / validation data; default: the checkpoint's
    seed: int = 0

    def __post_init__(self) -> None:
        from workbench.core.config import require, require_choice

        require(bool(self.model), "model", "name a checkpoint", self.model)
        if self.imgsz is not None:
            require(self.imgsz >= 32 and self.imgsz % 32 == 0, "imgsz", "be a multiple of 32", self.imgsz)
        require(11 <= self.opset <= 20, "opset", "be in [11, 20]", self.opset)
        if self.decode is not None:
            require_choice(self.decode, "decode", ("nms", "unique"))
        require(0 <= self.conf <= 1, "conf", "be in [0, 1]", self.conf)
        if self.iou is not None:
            require(0 < self.iou <= 1, "iou", "be in (0, 1]", self.iou)
        require(self.max_det >= 1, "max_det", "be at least 1", self.max_det)
        require(self.parity_images >= 1, "parity_images", "be at least 1", self.parity_images)
        require(self.calib_images >= 1, "calib_images", "be at least 1", self.calib_images)


def training_data(meta: dict[str, Any], override: str | None) -> tuple[Any, Any, str]:
    """(train, val, note): the checkpoint's data when it can be read here, else (None, None, why).

    Split as the run split it (:func:`workbench.training.data.training_datasets`, with the run's
    settings); ``override`` replaces the recorded data (and then no recorded ``val_data`` applies).
    """
    from workbench.core.errors import WorkbenchError
    from workbench.training.data import training_datasets

    s = recorded_settings(meta.get("settings", {}))
    given = override or s.data
    path, val_path = _locate(given, meta), _locate(None if override else s.val_data, meta)
    if path is None:
        return None, None, f"training data {given!r} not found here" if given else "no training data recorded"
    run = replace(s, data=str(path), val_data=None if val_path is None else str(val_path))
    try:
        train, val = training_datasets(run, classes=list(meta["classes"]))
    except WorkbenchError as exc:
        return None, None, f"training data {str(path)!r} cannot be read ({exc})"
    return train, val, f"{path} (val {val_path})" if val_path else str(path)


def _locate(path: str | None, meta: dict[str, Any]) -> Path | None:
    """``path`` as given (relative to the working folder) or relative to the checkpoint's folder."""
    if not path:
        return None
    for cand in (Path(path), Path(meta.get("path", ".")).parent / path):
        if cand.exists():
            return cand
    return None


def run_export(settings: ExportSettings) -> dict[str, Any]:
    """Export a checkpoint as ``lwb export`` does; returns the report (also written as ``<out>.json``)."""
    import tempfile

    from workbench.core.io_utils import atomic_write_json, enospc_names
    from workbench.training.checkpoint import load_checkpoint

    s = settings
    model, meta = load_checkpoint(s.model, "cpu")
    train_s = recorded_settings(meta.get("settings", {}))  # a default is TrainSettings', never retyped
    imgsz = s.imgsz or int(meta["imgsz"])
    decode = s.decode or train_s.decode
    iou = s.iou if s.iou is not None else train_s.iou
    merge = s.merge if s.merge is not None else train_s.merge
    out = Path(s.out) if s.out else Path(s.model).with_suffix(".onnx")
    md = ModelMetadata(
        classes=meta["classes"],
        imgsz=imgsz,
        reg_max=model.cfg.reg_max,
        strides=model.cfg.strides,
        variant="postprocess" if s.postprocess else "raw",
        opset=s.opset,
        dynamic_batch=s.dynamic_batch,
        training=training_summary(meta, s.model),
        decode={"mode": decode, "conf": s.conf, "iou": iou, "max_det": s.max_det, "merge": merge},
    )
    train_ds, val_ds, data_note = training_data(meta, s.data)
    report: dict[str, Any] = {
        "checkpoint": str(s.model),
        "model": str(out),
        "variant": md.variant,
        "decode": md.decode,
        "imgsz": imgsz,
        "opset": s.opset,
        "data": data_note,
    }
    raw = export_raw_proto(model, imgsz, opset=s.opset, dynamic_batch=s.dynamic_batch)
    with tempfile.TemporaryDirectory(prefix="lwb-export-") as tmp:
        raw_path = finalize(raw, replace(md, variant="raw"), Path(tmp) / "raw.onnx")
        import onnx

        final = add_postprocess(onnx.load(str(raw_path)), md) if s.postprocess else onnx.load(str(raw_path))
        finalize(final, md, out)
        report["size_mb"] = out.stat().st_size / 1e6
        if s.parity:
            report["parity"] = _parity(model, out, raw_path, md, s, _pool(val_ds, train_ds, s.parity_images))
        if s.int8:
            report["int8"] = _int8(raw_path, out, md, s, train_ds, val_ds, train_s)
    with enospc_names(out.with_suffix(".json")):
        atomic_write_json(out.with_suffix(".json"), _json_safe(report))
    return report


def _pool(val_ds: Any, train_ds: Any, n: int) -> Any:
    """The validation images when there are enough of them, else the training images."""
    if val_ds is not None and len(val_ds.images) >= n:
        return val_ds
    return train_ds if train_ds is not None and len(train_ds.images) else val_ds


def _parity(model: Any, out: Path, raw_path: Path, md: ModelMetadata, s: ExportSettings, ds: Any) -> dict:
    from .parity import check_parity, dataset_images, synthetic_images

    if ds is not None and len(ds.images):
        images, source = dataset_images(ds, s.parity_images, seed=s.seed), "images of the training data"
    else:
        images, source = synthetic_images(s.parity_images, seed=s.seed), "synthetic noise images"
    rep = check_parity(
        model,
        out,
        images,
        classes=md.classes,
        imgsz=md.imgsz,
        raw_onnx=raw_path,
        decode=md.decode["mode"],
        conf=max(s.parity_conf, md.decode["conf"]),
        iou=md.decode["iou"],
        max_det=md.decode["max_det"],
        merge=md.merges,
        source=source,
    )
    return {**rep.to_dict(), "lines": rep.lines()}


def _int8(
    raw_path: Path,
    out: Path,
    md: ModelMetadata,
    s: ExportSettings,
    train_ds: Any,
    val_ds: Any,
    train_s: TrainSettings,
) -> dict[str, Any]:
    import onnx

    from .parity import synthetic_images
    from .quantize import compare_accuracy, measure_latency, quantize_int8

    if train_ds is not None and len(train_ds.images):
        rng = np.random.default_rng(s.seed)
        pick = sorted(
            rng.choice(len(train_ds.images), min(s.calib_images, len(train_ds.images)), replace=False)
        )
        images = [str(train_ds.image_path(train_ds.images[i])) for i in pick]
        source = "training images"
    else:
        images, source = synthetic_images(min(s.calib_images, 16), seed=s.seed), "synthetic noise images"
    int8_path = out.with_name(out.stem + ".int8.onnx")
    q_raw = out.with_name(f".{out.stem}.int8-raw.onnx")
    from workbench.core.io_utils import enospc_names

    try:
        with enospc_names(q_raw):
            info = quantize_int8(raw_path, q_raw, images, imgsz=md.imgsz)
        q = onnx.load(str(q_raw))
    finally:
        q_raw.unlink(missing_ok=True)
    q_md = md.with_quantization({**info, "calibration_source": source})
    finalize(add_postprocess(q, q_md) if md.variant == "postprocess" else q, q_md, int8_path)
    rep: dict[str, Any] = {
        "model": str(int8_path),
        "size_mb": int8_path.stat().st_size / 1e6,
        "calibration": f"{len(images)} {source}",
    }
    fp, i8 = measure_latency(out, md.imgsz, threads=1), measure_latency(int8_path, md.imgsz, threads=1)
    rep["latency_ms_fp32"], rep["latency_ms_int8"] = fp["p50_ms"], i8["p50_ms"]
    rep["speedup"] = fp["p50_ms"] / i8["p50_ms"]
    if val_ds is not None and val_ds.num_objects:
        acc = compare_accuracy(
            {"fp32": out, "int8": int8_path},
            val_ds,
            conf=train_s.conf,
            iou=md.decode["iou"],
            decode=md.decode["mode"],
        )
        rep["accuracy"] = {
            **acc,
            "val_images": len(val_ds.images),
            "delta": {k: acc["int8"][k] - acc["fp32"][k] for k in acc["fp32"]},
        }
    else:
        rep["accuracy"] = None
        rep["accuracy_note"] = "no validation set reachable: accuracy before/after not measured"
    return rep


def _json_safe(v: Any) -> Any:
    from workbench.core.io_utils import json_safe

    return json_safe(v)
