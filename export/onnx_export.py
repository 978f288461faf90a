"""Export a detector to ONNX: the raw graph, an optional in-graph decoding, metadata, ``onnx.checker``.

Which exporter: torch 2.13's ``torch.onnx.export`` defaults to ``dynamo=True`` (the torch.export
based exporter), which needs ``onnxscript``, not one of our dependencies, and emits a graph that
OpenCV DNN reads less reliably. We call the same public function with ``dynamo=False`` (the
TorchScript exporter) and ``dynamic_axes`` for the batch: a plain, constant-folded graph of Conv,
Sigmoid, Mul, Add, Concat, MaxPool, Resize, Slice, Reshape and Transpose that onnxruntime and
``cv2.dnn.readNetFromONNX`` both run.

The ``--postprocess`` variant appends the decoding and the selection to the raw graph
(:mod:`workbench.export.graph`). ``lwb export`` (checkpoint -> model files, parity, int8, report)
is :mod:`workbench.export.run`.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.config import require, require_choice
from workbench.core.detection.decode import IOU, MAX_DET, STRIDES
from workbench.core.io_utils import atomic_write_bytes, enospc_names

from .graph import RAW_OUTPUT, add_postprocess
from .metadata import INPUT_NAME, ModelMetadata, write_metadata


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
# Writing a model file
# --------------------------------------------------------------------------------------------


def finalize(model: Any, meta: ModelMetadata, out: str | Path) -> Path:
    """Set the metadata, run ``onnx.checker`` (full check, with shape inference), write ``out`` atomically."""
    import onnx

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


@dataclass(frozen=True)
class OnnxSettings:
    """The graph :func:`export_onnx` writes for an in-memory model (``lwb export``: ``ExportSettings``).

    The defaults are :class:`~workbench.training.settings.TrainSettings`' (where a checkpoint would
    record them), so that a model exported without settings decodes as a fresh training run would.

    Parameters
    ----------
    imgsz : int, default=320
        Input side, a multiple of 32.
    opset : int, default=17
        ONNX opset, 11 to 20.
    postprocess : bool, default=False
        Decode and select the detections inside the graph (output ``detections``); False: the graph
        returns the raw head output.
    decode : str, default="nms"
        ``"nms"`` or ``"unique"``, baked into a ``postprocess`` graph, recorded in the metadata.
    conf : float, default=0.001
        Score threshold baked into a ``postprocess`` graph.
    iou : float, default=IOU
        NMS (and merging) IoU threshold.
    max_det : int, default=MAX_DET
        At most this many detections per image.
    dynamic_batch : bool, default=True
        A dynamic batch dimension; False fixes it to 1.
    merge : bool, default=True
        Box merging (in the graph with ``postprocess``; otherwise the runtime's default).
    """

    imgsz: int = 320
    opset: int = 17
    postprocess: bool = False
    decode: str = "nms"
    conf: float = 0.001
    iou: float = IOU
    max_det: int = MAX_DET
    dynamic_batch: bool = True
    merge: bool = True

    def __post_init__(self) -> None:
        require(self.imgsz >= 32 and self.imgsz % 32 == 0, "imgsz", "be a multiple of 32", self.imgsz)
        require(11 <= self.opset <= 20, "opset", "be in [11, 20]", self.opset)
        require_choice(self.decode, "decode", ("nms", "unique"))
        require(0 <= self.conf <= 1, "conf", "be in [0, 1]", self.conf)
        require(0 < self.iou <= 1, "iou", "be in (0, 1]", self.iou)
        require(self.max_det >= 1, "max_det", "be at least 1", self.max_det)


def export_onnx(
    model: Any,
    out: str | Path,
    settings: OnnxSettings | None = None,
    *,
    classes: tuple[str, ...] | list[str],
    training: dict[str, Any] | None = None,
) -> ModelMetadata:
    """Export a torch :class:`~workbench.training.model.Detector` to ``out``; returns the metadata written.

    ``settings`` (default :class:`OnnxSettings()`) says which graph; ``training`` is the metadata's
    training summary (:func:`training_summary`).
    """
    s = settings or OnnxSettings()
    cfg = model.cfg
    if len(classes) != cfg.num_classes:
        raise ValueError(
            f"classes must name the model's {cfg.num_classes} classes. Got {len(classes)} instead."
        )
    meta = ModelMetadata(
        classes=tuple(classes),
        imgsz=int(s.imgsz),
        reg_max=cfg.reg_max,
        strides=tuple(cfg.strides),
        opset=s.opset,
        variant="postprocess" if s.postprocess else "raw",
        dynamic_batch=s.dynamic_batch,
        training=training or {},
        decode={
            "mode": s.decode,
            "conf": float(s.conf),
            "iou": float(s.iou),
            "max_det": int(s.max_det),
            "merge": bool(s.merge),
        },
    )
    proto = export_raw_proto(model, meta.imgsz, opset=s.opset, dynamic_batch=s.dynamic_batch)
    if s.postprocess:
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
