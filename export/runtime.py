"""The onnxruntime detector: onnxruntime, numpy and OpenCV only (a robot has no torch).

:class:`OnnxDetector` reads the model's metadata (:mod:`workbench.export.metadata`), letterboxes
with :mod:`workbench.core.detection.letterbox`, runs onnxruntime (CUDA when the provider is present, else
CPU) and decodes with :mod:`workbench.core.detection.decode`, so it returns the same
:class:`~workbench.core.detection.Detections`, in original-image pixels and named by the model's
classes, as the torch ``TorchDetector``; ``evaluate_detections`` and ``write_predictions`` take
either. Nothing here imports torch, not even inside a function: choosing between the two detectors
for a model file is :func:`workbench.export.loader.load_detector`'s job.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.detection import Detections
from workbench.core.detection.decode import REG_MAX, DecodeSettings, decode_raw, select_detections
from workbench.core.detection.letterbox import detections_from_letterbox, letterbox, read_rgb, to_rgb_uint8
from workbench.core.detection.predictions import predict_dataset
from workbench.core.detection.thresholds import ClassThresholds, operating_conf
from workbench.core.errors import InputError

from .metadata import METADATA_KEY, ModelMetadata, metadata_from_map


def default_providers() -> list[str]:
    """CUDA first when this onnxruntime build has it, then the CPU."""
    import onnxruntime as ort

    available = ort.get_available_providers()
    return [p for p in ("CUDAExecutionProvider", "CPUExecutionProvider") if p in available]


def as_rgb_uint8(image: Any, *, source: str = "image") -> np.ndarray:
    """An ``H x W x 3`` RGB uint8 copy of an RGB(-like) array, or of the image file at a path.

    The one converter of the detection contract (:func:`~workbench.core.detection.letterbox.to_rgb_uint8`)
    in the channel order callers pass: RGB.
    """
    if isinstance(image, str | Path):
        return read_rgb(str(image))
    return to_rgb_uint8(image, source=source, order="rgb")


def _session(path: Path, providers: Sequence[str] | None, threads: int | None) -> Any:
    import onnxruntime as ort

    if not path.is_file():
        raise InputError("ONNX model file not found", file=path, show_value=False)
    opts = ort.SessionOptions()
    if threads:
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
    opts.log_severity_level = 3  # onnxruntime's own warnings (e.g. unused initializers) are not the user's
    try:
        return ort.InferenceSession(str(path), opts, providers=list(providers or default_providers()))
    except Exception as exc:  # onnxruntime raises InvalidProtobuf, Fail, InvalidGraph, ...
        first = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise InputError(f"not a loadable ONNX model ({first})", file=path, show_value=False) from None


class OnnxDetector:
    """A detector exported by ``lwb export`` (or any model with the same raw layout), on onnxruntime.

    ``decoding`` (:class:`~workbench.core.detection.decode.DecodeSettings`) selects the detections;
    its ``decode``, ``merge`` and ``conf`` left None take the model's own (``conf``: the per-class
    thresholds its metadata records, else ``CONF``; ``conf_source`` says which). ``imgsz``, ``classes`` and
    ``reg_max`` are needed only for models without our metadata (they override nothing otherwise; a
    mismatch is refused).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        decoding: DecodeSettings | None = None,
        providers: Sequence[str] | None = None,
        threads: int | None = None,
        imgsz: int | None = None,
        classes: Sequence[str] | None = None,
        reg_max: int | None = None,
    ) -> None:
        d = DecodeSettings() if decoding is None else decoding
        self.path = Path(path)
        self.session = _session(self.path, providers, threads)
        self.input_name = self.session.get_inputs()[0].name
        self.metadata = self._metadata(imgsz, classes, reg_max)
        self.classes, self.imgsz = self.metadata.classes, self.metadata.imgsz
        self.iou, self.max_det = float(d.iou), int(d.max_det)
        rec = self.metadata.thresholds
        self.thresholds = None if rec is None else ClassThresholds.from_dict(rec, file=self.path,
                                                                             field=f"{METADATA_KEY}.thresholds")
        self.conf, self.class_conf, self.conf_source = operating_conf(d.conf, self.thresholds, self.classes)
        self.decode = self.metadata.decode["mode"] if d.decode is None else d.decode
        self.merge = self.metadata.merges if d.merge is None else bool(d.merge)
        if self.metadata.variant == "postprocess" and self.decode != self.metadata.decode["mode"]:
            raise InputError(
                f"this model selects detections in its graph with {self.metadata.decode['mode']!r}; "
                f"export a raw model to decode with {self.decode!r}",
                file=self.path,
                show_value=False,
            )
        if self.metadata.variant == "postprocess" and self.merge != self.metadata.merges:
            raise InputError(
                f"this model's graph {'merges' if self.metadata.merges else 'does not merge'} boxes; "
                f"export a raw model to decode with merge={self.merge}",
                file=self.path,
                field="merge",
                show_value=False,
            )
        shape = self.session.get_inputs()[0].shape
        self.max_batch = shape[0] if isinstance(shape[0], int) else None
        side = [d for d in shape[2:] if isinstance(d, int)] if len(shape) == 4 else []
        if any(d != self.imgsz for d in side):
            raise InputError(
                f"disagrees with the graph, whose input is {shape[2]} x {shape[3]}",
                file=self.path, field=f"{METADATA_KEY}.imgsz", value=self.imgsz,
            )
        self._output_checked = False

    def _metadata(
        self, imgsz: int | None, classes: Sequence[str] | None, reg_max: int | None
    ) -> ModelMetadata:
        props = self.session.get_modelmeta().custom_metadata_map
        meta = metadata_from_map(props, source=self.path)
        if meta is not None:
            given = {
                "imgsz": imgsz,
                "classes": None if classes is None else tuple(classes),
                "reg_max": reg_max,
            }
            for key, value in given.items():
                if value is not None and value != getattr(meta, key):
                    raise InputError(
                        f"the model's metadata says {key}={getattr(meta, key)!r}; it cannot be overridden",
                        file=self.path,
                        field=key,
                        value=value,
                    )
            return meta
        return self._foreign_metadata(imgsz, classes, reg_max)

    def _foreign_metadata(self, imgsz: int | None, classes: Sequence[str] | None, reg_max: int | None):
        inp, out = self.session.get_inputs()[0], self.session.get_outputs()[0]
        side = inp.shape[-1] if len(inp.shape) == 4 and isinstance(inp.shape[-1], int) else None
        imgsz = imgsz or side
        if imgsz is None or classes is None:
            raise InputError(
                f"the model has no Landmark Workbench metadata ({METADATA_KEY!r}); pass "
                + " and ".join(n for n, v in (("imgsz=...", imgsz), ("classes=[...]", classes)) if v is None)
                + f" (and reg_max=... if it is not {REG_MAX}) to use it as a raw-output detector",
                file=self.path,
                show_value=False,
            )
        reg_max = reg_max or REG_MAX
        shape = list(out.shape)
        if len(shape) != 3 or not isinstance(shape[-1], int):  # symbolic: one run on a blank image tells
            shape = list(
                self.session.run(None, {self.input_name: np.zeros((1, 3, imgsz, imgsz), np.float32)})[0].shape
            )
        cols = shape[-1]
        if len(shape) != 3:
            raise InputError(
                f"the model's output has shape {shape}; a raw-output detector gives (batch, anchors, "
                "4 * reg_max + classes)",
                file=self.path,
                show_value=False,
            )
        if cols != 4 * reg_max + len(classes):
            raise InputError(
                f"the model's output has {cols} columns, but 4 * reg_max + len(classes) = "
                f"{4 * reg_max + len(classes)}: check classes and reg_max",
                file=self.path,
                show_value=False,
            )
        return ModelMetadata(
            classes=tuple(classes),
            imgsz=int(imgsz),
            reg_max=int(reg_max),
            variant="raw",
            dynamic_batch=side is None or not isinstance(inp.shape[0], int),
        )

    @property
    def operating_conf(self) -> float | np.ndarray:
        """The threshold selection applies: the per-class one when set, else ``conf``."""
        return self.conf if self.class_conf is None else self.class_conf

    @property
    def providers(self) -> list[str]:
        return self.session.get_providers()

    def __repr__(self) -> str:
        return (
            f"OnnxDetector({str(self.path)!r}, variant={self.metadata.variant!r}, imgsz={self.imgsz}, "
            f"classes={len(self.classes)}, decode={self.decode!r}, providers={self.providers})"
        )

    # ----------------------------------------------------------------------------------------

    def preprocess(self, images: Sequence[Any]) -> tuple[np.ndarray, list]:
        """RGB images -> the model input ``(B, 3, S, S)`` float32 in [0, 1] and the letterbox geometries."""
        canvases, infos = [], []
        for i, im in enumerate(images):
            canvas, info = letterbox(as_rgb_uint8(im, source=f"image {i}"), self.imgsz)
            canvases.append(canvas)
            infos.append(info)
        x = np.stack(canvases).transpose(0, 3, 1, 2).astype(np.float32) / np.float32(255)
        return np.ascontiguousarray(x), infos

    def run(self, x: np.ndarray) -> np.ndarray:
        """The model's output for an input batch (in chunks when the model has a fixed batch size)."""
        if self.max_batch is None or len(x) == self.max_batch:
            return self.session.run(None, {self.input_name: x})[0]
        parts = [self.session.run(None, {self.input_name: x[i : i + 1]})[0] for i in range(len(x))]
        if self.metadata.variant == "postprocess" and self.metadata.decode["mode"] == "nms":
            for i, p in enumerate(parts):
                p[:, 0] = i
        return np.concatenate(parts)

    def raw(self, images: Sequence[Any]) -> tuple[np.ndarray, list]:
        """Raw output ``(B, N, 4R + C)`` of a raw model, and the geometries."""
        if self.metadata.variant != "raw":
            raise InputError(
                "this model decodes in its graph; it has no raw output", file=self.path, show_value=False
            )
        x, infos = self.preprocess(images)
        return self.run(x), infos

    def predict(self, images: Any) -> Detections | list[Detections]:
        """Detections in original-image pixels: one :class:`Detections` for one image (an array or a
        path), a list for a list of them."""
        single = isinstance(images, str | Path) or (isinstance(images, np.ndarray) and images.ndim in (2, 3))
        batch = [images] if single else list(images)
        if not batch:
            return []
        x, infos = self.preprocess(batch)
        out = self.run(x)
        dets = self._decode(out, infos)
        return dets[0] if single else dets

    def _check_output(self, out: np.ndarray) -> None:
        """Refuse metadata that does not describe the graph's output (once, on the first run)."""
        m, shape = self.metadata, tuple(out.shape)
        if m.variant == "raw":
            anchors, cols = sum((m.imgsz // s) ** 2 for s in m.strides), 4 * m.reg_max + m.num_classes
            fits = len(shape) == 3 and shape[1:] == (anchors, cols)
            need = f"(batch, {anchors}, {cols}) from imgsz, strides, reg_max and classes"
        elif m.decode["mode"] == "unique":
            fits, need = len(shape) == 3 and shape[1:] == (m.num_classes, 6), f"(batch, {m.num_classes}, 6)"
        else:
            fits, need = len(shape) == 2 and shape[1] == 7, "(K, 7)"
        if not fits:
            raise InputError(
                f"does not describe this graph: its output has shape {list(shape)}, the metadata implies "
                f"{need}",
                file=self.path, field=METADATA_KEY, show_value=False,
            )
        self._output_checked = True

    def _decode(self, out: np.ndarray, infos: list) -> list[Detections]:
        if not self._output_checked:
            self._check_output(out)
        m = self.metadata
        sel = dict(conf=self.operating_conf, iou=self.iou, mode=self.decode, max_det=self.max_det,
                   merge=self.merge)
        if m.variant == "raw":
            boxes, scores = decode_raw(out, self.imgsz, m.reg_max, m.strides)
            lb = [select_detections(b, s, **sel) for b, s in zip(boxes, scores)]
        elif m.decode["mode"] == "unique":  # (B, C, 6)
            lb = [self._rows(o[:, :4], o[:, 4], o[:, 5]) for o in out.astype(np.float64)]
        else:  # (K, 7), batch index first
            out = out.astype(np.float64)
            lb = [
                self._rows(out[out[:, 0] == i, 1:5], out[out[:, 0] == i, 5], out[out[:, 0] == i, 6])
                for i in range(len(infos))
            ]
        return [detections_from_letterbox(d, info).named(self.classes) for d, info in zip(lb, infos)]

    def _rows(self, boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray) -> Detections:
        ids = np.rint(classes).astype(np.int64)
        per_class = self.class_conf
        conf = self.conf if per_class is None else per_class[np.clip(ids, 0, len(per_class) - 1)]
        keep = np.nonzero(scores >= conf)[0]
        keep = keep[np.argsort(-scores[keep], kind="stable")][: self.max_det]
        return Detections(boxes[keep], scores[keep], ids[keep])

    def predict_dataset(self, dataset: Any, *, batch: int = 16, progress: bool = False) -> list[Detections]:
        return predict_dataset(self, dataset, batch=batch, progress=progress)

