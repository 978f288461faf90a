"""Static int8 quantization with onnxruntime's tools, calibrated on training images; torch-free.

``quantize_static`` in QDQ format, weights per channel (int8) and activations uint8 (the U8S8
combination onnxruntime's x86 kernels run fastest), MinMax calibration over letterboxed training
images (:class:`LetterboxCalibrationReader`, the same preprocessing as the runtime). The head's
final 1x1 convolutions (the logits of the edge distributions and classes: the only convolutions
not followed by an activation) stay float by default: their output *is* the box edge, and 8 bits
over a logit range cost sub-pixel box precision, while they are a small share of the work.

:func:`compare_accuracy` and :func:`measure_latency` give the export report its before/after figures.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from onnxruntime.quantization import CalibrationDataReader

from workbench.core.detection.decode import CONF, IOU, DecodeSettings
from workbench.core.detection.letterbox import letterbox
from workbench.core.detection.metrics import evaluate_detections

from .metadata import INPUT_NAME
from .runtime import OnnxDetector, as_rgb_uint8

ACTIVATIONS = ("Sigmoid", "Relu", "Mul", "HardSwish", "LeakyRelu", "Clip")


class LetterboxCalibrationReader(CalibrationDataReader):
    """A calibration reader: letterboxed images (paths or RGB arrays), one batch per call."""

    def __init__(
        self, images: Sequence[Any], imgsz: int, *, input_name: str = INPUT_NAME, batch: int = 1
    ) -> None:
        if not len(images):
            raise ValueError("calibration needs at least one image. Got 0 instead.")
        self.images, self.imgsz, self.input_name, self.batch = (
            list(images),
            int(imgsz),
            input_name,
            int(batch),
        )
        self._it: Iterator[dict[str, np.ndarray]] | None = None

    def _batches(self) -> Iterator[dict[str, np.ndarray]]:
        for start in range(0, len(self.images), self.batch):
            chunk = [
                letterbox(as_rgb_uint8(im), self.imgsz)[0] for im in self.images[start : start + self.batch]
            ]
            x = np.stack(chunk).transpose(0, 3, 1, 2).astype(np.float32) / np.float32(255)
            yield {self.input_name: np.ascontiguousarray(x)}

    def get_next(self) -> dict[str, np.ndarray] | None:
        if self._it is None:
            self._it = self._batches()
        return next(self._it, None)

    def rewind(self) -> None:
        self._it = None

    def __len__(self) -> int:
        return -(-len(self.images) // self.batch)


def logit_convs(model: Any) -> list[str]:
    """Names of the Conv nodes whose output no activation follows (the head's logit layers)."""
    consumers: dict[str, list[str]] = {}
    for node in model.graph.node:
        for name in node.input:
            consumers.setdefault(name, []).append(node.op_type)
    return [
        n.name
        for n in model.graph.node
        if n.op_type == "Conv" and not any(op in ACTIVATIONS for op in consumers.get(n.output[0], []))
    ]


def quantize_int8(
    model: Any,
    out: str | Path,
    images: Sequence[Any],
    *,
    imgsz: int,
    per_channel: bool = True,
    keep_logits_float: bool = True,
    method: str = "minmax",
) -> dict[str, Any]:
    """Quantize a raw fp32 graph (``onnx.ModelProto`` or path) to ``out``; returns what was done.

    ``images``: calibration images (paths or RGB arrays), letterboxed to ``imgsz``.
    """
    import onnx
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    methods = {
        "minmax": CalibrationMethod.MinMax,
        "entropy": CalibrationMethod.Entropy,
        "percentile": CalibrationMethod.Percentile,
    }
    if method not in methods:
        raise ValueError(f"method must be one of {', '.join(map(repr, methods))}. Got {method!r} instead.")
    proto = model if isinstance(model, onnx.ModelProto) else onnx.load(str(model))
    reader = LetterboxCalibrationReader(images, imgsz)
    with tempfile.TemporaryDirectory(prefix="lwb-quant-") as tmp:
        src, pre = Path(tmp) / "fp32.onnx", Path(tmp) / "fp32-pre.onnx"
        onnx.save(proto, str(src))
        quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
        exclude = logit_convs(onnx.load(str(pre))) if keep_logits_float else []
        quantize_static(
            str(pre),
            str(out),
            reader,
            quant_format=QuantFormat.QDQ,
            per_channel=per_channel,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            nodes_to_exclude=exclude,
            calibrate_method=methods[method],
            extra_options={"ActivationSymmetric": False},
        )
    return {
        "format": "QDQ",
        "weights": "int8 per-channel" if per_channel else "int8 per-tensor",
        "activations": "uint8",
        "calibration": method,
        "calibration_images": len(reader.images),
        "float_nodes": exclude,
    }


def measure_latency(
    path: str | Path,
    imgsz: int,
    *,
    batch: int = 1,
    threads: int = 1,
    runs: int = 30,
    warmup: int = 3,
) -> dict[str, float]:
    """onnxruntime latency of one run on a fixed batch (CPU): ``{"p50_ms", "p90_ms", "images_per_s"}``."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads, opts.inter_op_num_threads = threads, 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    x = np.random.default_rng(0).random((batch, 3, imgsz, imgsz), dtype=np.float32)
    name = sess.get_inputs()[0].name
    for _ in range(warmup):
        sess.run(None, {name: x})
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        sess.run(None, {name: x})
        times.append(time.perf_counter() - t0)
    t = np.asarray(times) * 1e3
    return {
        "p50_ms": float(np.median(t)),
        "p90_ms": float(np.percentile(t, 90)),
        "images_per_s": float(batch * 1e3 / np.median(t)),
    }


def compare_accuracy(
    models: dict[str, str | Path],
    dataset: Any,
    *,
    conf: float = CONF,
    iou: float = IOU,
    decode: str | None = None,
) -> dict[str, dict[str, float]]:
    """mAP50, mAP50-95 and median |height error| % of each ONNX model (by label) on ``dataset``."""
    out = {}
    for label, path in models.items():
        decoding = DecodeSettings(conf=0.001, iou=iou, decode=decode)
        det = OnnxDetector(path, decoding=decoding, providers=["CPUExecutionProvider"])
        s = evaluate_detections(dataset, det.predict_dataset(dataset), conf=conf)["summary"]
        out[label] = {k: float(s[k]) for k in ("map50", "map50_95", "height_err_pct_median", "fp_per_image")}
    return out
