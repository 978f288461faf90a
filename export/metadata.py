"""What an exported model carries: one JSON document in the ONNX ``metadata_props``, torch-free.

The document lives under the key :data:`METADATA_KEY` (``"landmark_workbench"``), as JSON (never a
Python repr), so any client (C++, a phone, ``onnx.load``) can read it::

    {
      "format": "landmark-workbench-onnx", "schema": 1, "workbench_version": "0.1.0",
      "variant": "raw" | "postprocess",
      "classes": ["exit_sign", ...],            # class id = position
      "classes_sha256": "...",                  # sha256 of json.dumps(classes) (compact, UTF-8)
      "imgsz": 320, "strides": [8, 16, 32], "reg_max": 16, "opset": 17, "dynamic_batch": true,
      "input": {"name": "images", "layout": "NCHW", "dtype": "float32", "channels": "RGB",
                "scale": 1/255, "mean": [0, 0, 0], "std": [1, 1, 1]},
      "letterbox": {"pad_value": 114, "centered": true, "rule": "..."},
      "outputs": [{"name": ..., "shape": [...], "layout": "..."}],
      "decode": {"mode": "nms" | "unique", "conf": ..., "iou": ..., "max_det": ..., "merge": true},
      "training": {...},                        # data, epochs, metrics of the checkpoint
      "quantization": null | {"format": "QDQ", ...}
    }

The output layouts (``OUTPUT_LAYOUTS``) are fixed; the runtime and any other client rely on them.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from workbench.errors import InputError

METADATA_KEY = "landmark_workbench"
FORMAT = "landmark-workbench-onnx"
SCHEMA = 1
INPUT_NAME = "images"
PAD_VALUE = 114
STRIDES = (8, 16, 32)
LETTERBOX_RULE = (
    "scale s = min(S / w, S / h); resize to round(w * s) x round(h * s) (cv2.INTER_AREA when shrinking, "
    "else INTER_LINEAR); paste at pad = ((S - new_w) // 2, (S - new_h) // 2) on an S x S canvas of "
    "pad_value; "
    "a letterbox box maps back with x = (x' - pad_x) / (new_w / w), y = (y' - pad_y) / (new_h / h)"
)

# The fixed output layouts, by variant and decode mode.
OUTPUT_LAYOUTS: dict[str, dict[str, Any]] = {
    "raw": {
        "name": "raw",
        "shape": ["batch", "anchors", "4*reg_max+num_classes"],
        "layout": "rows: anchor points, stride 8 then 16 then 32, row-major (y outer, x inner); columns "
        "0..4*reg_max-1: logits of the left, top, right, bottom edge distributions (reg_max bins "
        "each, bin k = k strides); then num_classes class logits (sigmoid). Decode with "
        "workbench.training.postprocess.decode_raw, then select_detections (with decode.merge).",
    },
    "unique": {
        "name": "detections",
        "shape": ["batch", "num_classes", 6],
        "layout": "row c is class c's best anchor: x1, y1, x2, y2 (letterbox pixels), score, class_id; "
        "keep rows with score >= conf; with decode.merge the box is the merged one "
        "(workbench.training.postprocess.merge_boxes)",
    },
    "nms": {
        "name": "detections",
        "shape": ["K", 7],
        "layout": "one row per kept box of the whole batch: batch_index, x1, y1, x2, y2 (letterbox pixels), "
        "score, class_id; per-class NonMaxSuppression with the decode settings baked in, at most "
        "max_det boxes per class and image (sort by score and keep max_det per image); with "
        "decode.merge the boxes are the merged ones (workbench.training.postprocess.merge_boxes)",
    },
}


def class_hash(classes: Sequence[str]) -> str:
    """sha256 (hex) of the class list as compact UTF-8 JSON: order matters, as class ids do."""
    text = json.dumps(list(classes), ensure_ascii=False, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class ModelMetadata:
    """The metadata document of an exported model (see the module docstring)."""

    classes: tuple[str, ...]
    imgsz: int
    reg_max: int
    variant: str = "raw"
    decode: dict[str, Any] = field(
        default_factory=lambda: {"mode": "nms", "conf": 0.001, "iou": 0.6, "max_det": 100, "merge": True}
    )
    strides: tuple[int, ...] = STRIDES
    opset: int = 17
    dynamic_batch: bool = True
    training: dict[str, Any] = field(default_factory=dict)
    quantization: dict[str, Any] | None = None
    workbench_version: str = ""

    def __post_init__(self) -> None:
        if self.variant not in ("raw", "postprocess"):
            raise ValueError(f"variant must be one of 'raw', 'postprocess'. Got {self.variant!r} instead.")
        if self.decode.get("mode") not in ("nms", "unique"):
            raise ValueError(
                f"decode mode must be one of 'nms', 'unique'. Got {self.decode.get('mode')!r} instead."
            )
        if not self.workbench_version:
            from workbench import __version__

            object.__setattr__(self, "workbench_version", __version__)
        object.__setattr__(self, "classes", tuple(self.classes))
        object.__setattr__(self, "strides", tuple(self.strides))

    @property
    def num_classes(self) -> int:
        return len(self.classes)

    @property
    def merges(self) -> bool:
        """Whether boxes are merged: in the graph (``postprocess``) or, by default, by the runtime.

        Models exported before merging existed have no ``merge`` key: their graphs do not merge.
        """
        return bool(self.decode.get("merge", self.variant == "raw"))

    @property
    def output_layout(self) -> dict[str, Any]:
        return OUTPUT_LAYOUTS["raw" if self.variant == "raw" else self.decode["mode"]]

    def with_quantization(self, info: dict[str, Any] | None) -> ModelMetadata:
        return replace(self, quantization=info)

    def to_json_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["classes"], d["strides"] = list(self.classes), list(self.strides)
        return {
            "format": FORMAT,
            "schema": SCHEMA,
            **d,
            "classes_sha256": class_hash(self.classes),
            "input": {
                "name": INPUT_NAME,
                "layout": "NCHW",
                "dtype": "float32",
                "channels": "RGB",
                "scale": 1 / 255,
                "mean": [0.0, 0.0, 0.0],
                "std": [1.0, 1.0, 1.0],
            },
            "letterbox": {"pad_value": PAD_VALUE, "centered": True, "rule": LETTERBOX_RULE},
            "outputs": [self.output_layout],
        }

    def to_json(self) -> str:
        return json.dumps(self.to_json_dict(), ensure_ascii=False, allow_nan=False, sort_keys=True)

    @classmethod
    def from_json(cls, text: str, *, source: str | Path | None = None) -> ModelMetadata:
        """Parse and check a metadata document (format, schema, the class hash)."""
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(
                f"metadata {METADATA_KEY!r} is not valid JSON ({exc})", file=source, show_value=False
            ) from None
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise InputError(
                f"metadata {METADATA_KEY!r} is not a {FORMAT} document", file=source, show_value=False
            )
        if int(d.get("schema", 0)) > SCHEMA:
            raise InputError(
                f"metadata schema {d.get('schema')} is newer than this workbench reads ({SCHEMA})",
                file=source,
                show_value=False,
            )
        try:
            meta = cls(
                **{
                    k: d[k]
                    for k in (
                        "classes",
                        "imgsz",
                        "reg_max",
                        "variant",
                        "decode",
                        "strides",
                        "opset",
                        "dynamic_batch",
                        "training",
                        "quantization",
                        "workbench_version",
                    )
                    if k in d
                }
            )
        except (TypeError, ValueError) as exc:
            raise InputError(
                f"metadata {METADATA_KEY!r} is incomplete or invalid ({exc})", file=source, show_value=False
            ) from None
        if d.get("classes_sha256") != class_hash(meta.classes):
            raise InputError(
                "metadata class names do not match their recorded sha256 (edited or corrupt file)",
                file=source,
                field="classes_sha256",
                value=d.get("classes_sha256"),
            )
        return meta


def write_metadata(model: Any, meta: ModelMetadata, extra: Mapping[str, str] | None = None) -> None:
    """Set ``meta`` (and ``extra`` string entries) in an ``onnx.ModelProto``'s metadata_props, in place."""
    entries = {METADATA_KEY: meta.to_json(), **(extra or {})}
    keep = [p for p in model.metadata_props if p.key not in entries]
    del model.metadata_props[:]
    for p in keep:
        model.metadata_props.add(key=p.key, value=p.value)
    for key, value in entries.items():
        model.metadata_props.add(key=key, value=value)


def metadata_from_map(props: Mapping[str, str], *, source: str | Path | None = None) -> ModelMetadata | None:
    """Our metadata from a ``{key: value}`` map (onnxruntime's ``custom_metadata_map``), or None."""
    text = props.get(METADATA_KEY)
    return None if text is None else ModelMetadata.from_json(text, source=source)


def read_metadata(path: str | Path) -> ModelMetadata | None:
    """Our metadata of an ONNX file (without loading its weights into a session), or None."""
    import onnx

    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as exc:  # onnx raises DecodeError, ValueError and others for non-ONNX bytes
        raise InputError(f"not an ONNX model ({type(exc).__name__})", file=path, show_value=False) from None
    return metadata_from_map({p.key: p.value for p in model.metadata_props}, source=path)


def class_differences(
    model_classes: Iterable[str], site_classes: Iterable[str]
) -> tuple[list[str], list[str]]:
    """(model classes the site lacks, site landmarks the model lacks), each in its own order."""
    model_classes, site_classes = list(model_classes), list(site_classes)
    return (
        [c for c in model_classes if c not in site_classes],
        [c for c in site_classes if c not in model_classes],
    )


def check_site(meta: ModelMetadata | Sequence[str], site: Any) -> None:
    """Refuse a model whose class names differ from the site's landmarks, listing the differences.

    ``meta`` is a :class:`ModelMetadata` or a class list; ``site`` a :class:`workbench.site.Site`.
    Classes are paired by name (the order of ids does not matter to localization).
    """
    classes = meta.classes if isinstance(meta, ModelMetadata) else tuple(meta)
    site.check_classes(classes, what="model")
