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
      "thresholds": null | {"target_precision": 0.95, "images": ..., "fp_per_image": ...,
                            "miss_rate": ..., "tp_per_image": ..., "source": "...",
                            "per_class": {"exit_sign": {"conf": ..., "instances": ..., "precision": ...,
                                          "recall": ..., "fp_per_image": ..., "miss_rate": ...,
                                          "fitted": true}, ...}},
                                                # per-class score thresholds fitted on the validation
                                                # split, and the false boxes and misses they leave
                                                # (workbench.core.detection.thresholds); the runtime
                                                # applies them when no conf is given
      "quantization": null | {"format": "QDQ", ...}
    }

The output layouts (``OUTPUT_LAYOUTS``) are fixed; the runtime and any other client rely on them.
:func:`check_document` checks every field a reader relies on, in one place, before any is used.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from workbench import __version__
from workbench.core.detection.decode import IOU, MAX_DET, STRIDES
from workbench.core.detection.letterbox import PAD_VALUE
from workbench.core.detection.thresholds import check_record, clutter_from_model
from workbench.core.errors import InputError

METADATA_KEY = "landmark_workbench"
FORMAT = "landmark-workbench-onnx"
SCHEMA = 1
INPUT_NAME = "images"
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
        "workbench.core.detection.decode.decode_raw, then select_detections (with decode.merge).",
    },
    "unique": {
        "name": "detections",
        "shape": ["batch", "num_classes", 6],
        "layout": "row c is class c's best anchor: x1, y1, x2, y2 (letterbox pixels), score, class_id; "
        "keep rows with score >= conf; with decode.merge the box is the merged one "
        "(workbench.core.detection.decode.merge_boxes)",
    },
    "nms": {
        "name": "detections",
        "shape": ["K", 7],
        "layout": "one row per kept box of the whole batch: batch_index, x1, y1, x2, y2 (letterbox pixels), "
        "score, class_id; per-class NonMaxSuppression with the decode settings baked in, at most "
        "max_det boxes per class and image (sort by score and keep max_det per image); with "
        "decode.merge the boxes are the merged ones (workbench.core.detection.decode.merge_boxes)",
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
        default_factory=lambda: {"mode": "nms", "conf": 0.001, "iou": IOU, "max_det": MAX_DET, "merge": True}
    )
    strides: tuple[int, ...] = STRIDES
    opset: int = 17
    dynamic_batch: bool = True
    training: dict[str, Any] = field(default_factory=dict)
    quantization: dict[str, Any] | None = None
    workbench_version: str = ""
    thresholds: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.variant not in ("raw", "postprocess"):
            raise ValueError(f"variant must be one of 'raw', 'postprocess'. Got {self.variant!r} instead.")
        if self.decode.get("mode") not in ("nms", "unique"):
            raise ValueError(
                f"decode mode must be one of 'nms', 'unique'. Got {self.decode.get('mode')!r} instead."
            )
        if not self.workbench_version:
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
        """Parse and check a metadata document (:func:`check_document`, then the class hash)."""
        try:
            d = json.loads(text)
        except (json.JSONDecodeError, RecursionError) as exc:
            why = exc if isinstance(exc, json.JSONDecodeError) else "nested too deeply"
            raise InputError(
                f"metadata {METADATA_KEY!r} is not valid JSON ({why})", file=source, show_value=False
            ) from None
        check_document(d, source)
        meta = cls(**{k: d[k] for k in _FIELDS if k in d})
        if d.get("classes_sha256") != class_hash(meta.classes):
            raise InputError(
                "metadata class names do not match their recorded sha256 (edited or corrupt file)",
                file=source,
                field="classes_sha256",
                value=d.get("classes_sha256"),
            )
        return meta


_FIELDS = ("classes", "imgsz", "reg_max", "variant", "decode", "strides", "opset", "dynamic_batch",
           "training", "quantization", "workbench_version", "thresholds")
MAX_IMGSZ = 8192  # TrainSettings' limit (not imported: this module runs without torch)


def _int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def check_document(d: Any, source: str | Path | None = None) -> None:
    """Refuse, naming the file, the field and the value, a metadata document that is not ours.

    Every field a reader relies on is checked here, in one place: format and schema, the class
    names, ``imgsz`` (a multiple of the largest stride), ``reg_max``, ``strides``, the variant, the
    decode settings, and the types of the informational fields.
    """

    def bad(field: str, message: str, value: Any) -> InputError:
        return InputError(message, file=source, field=f"{METADATA_KEY}.{field}", value=value)

    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise InputError(f"metadata {METADATA_KEY!r} is not a {FORMAT} document", file=source,
                         field=f"{METADATA_KEY}.format",
                         value=d.get("format") if isinstance(d, dict) else d)
    schema = d.get("schema", 0)
    if not _int(schema) or schema < 0:
        raise bad("schema", "must be a non-negative integer", schema)
    if schema > SCHEMA:
        raise bad("schema", f"is newer than this workbench reads ({SCHEMA}); upgrade", schema)
    missing = [k for k in ("classes", "imgsz", "reg_max") if k not in d]
    if missing:
        raise InputError(f"metadata {METADATA_KEY!r} lacks the entries {missing}", file=source,
                         show_value=False)
    classes = d["classes"]
    if not isinstance(classes, list) or not classes:
        raise bad("classes", "must be a non-empty list of class names", classes)
    for i, name in enumerate(classes):
        if not isinstance(name, str) or not name.strip():
            raise bad(f"classes[{i}]", "must be a non-empty string", name)
    twice = sorted(c for c, n in Counter(classes).items() if n > 1)
    if twice:
        raise bad("classes", "must name each class once", twice)
    strides = d.get("strides", list(STRIDES))
    if (not isinstance(strides, list) or not strides or not all(_int(v) and 1 <= v <= 1024 for v in strides)
            or strides != sorted(set(strides))):
        raise bad("strides", "must be a list of increasing integers from 1 to 1024", strides)
    imgsz = d["imgsz"]
    if not _int(imgsz) or not 32 <= imgsz <= MAX_IMGSZ or imgsz % max(strides):
        raise bad("imgsz", f"must be a multiple of {max(strides)} from 32 to {MAX_IMGSZ}", imgsz)
    if not _int(d["reg_max"]) or not 2 <= d["reg_max"] <= 256:
        raise bad("reg_max", "must be an integer from 2 to 256", d["reg_max"])
    if d.get("variant", "raw") not in ("raw", "postprocess"):
        raise bad("variant", "must be one of 'raw', 'postprocess'", d.get("variant"))
    _check_decode(d.get("decode", {"mode": "nms"}), bad)
    for key, ok, need in (
        ("opset", _int, "an integer"),
        ("dynamic_batch", lambda v: isinstance(v, bool), "true or false"),
        ("training", lambda v: isinstance(v, dict), "a JSON object"),
        ("quantization", lambda v: v is None or isinstance(v, dict), "null or a JSON object"),
        ("workbench_version", lambda v: isinstance(v, str), "a string"),
    ):
        if key in d and not ok(d[key]):
            raise bad(key, f"must be {need}", d[key])
    if d.get("thresholds") is not None:
        check_record(d["thresholds"], file=source, field=f"{METADATA_KEY}.thresholds")
        unknown = sorted(set(d["thresholds"]["per_class"]) - set(classes))
        if unknown:
            raise bad("thresholds.per_class", "name only the model's classes", unknown[:5])


def _check_decode(dec: Any, bad: Any) -> None:
    if not isinstance(dec, dict):
        raise bad("decode", "must be a JSON object (mode, conf, iou, max_det, merge)", dec)
    if dec.get("mode") not in ("nms", "unique"):
        raise bad("decode.mode", "must be one of 'nms', 'unique'", dec.get("mode"))
    for key, ok, need in (
        ("conf", lambda v: _number(v) and 0 <= v <= 1, "a number in [0, 1]"),
        ("iou", lambda v: _number(v) and 0 < v <= 1, "a number in (0, 1]"),
        ("max_det", lambda v: _int(v) and v >= 1, "an integer of at least 1"),
        ("merge", lambda v: isinstance(v, bool), "true or false"),
    ):
        if key in dec and not ok(dec[key]):
            raise bad(f"decode.{key}", f"must be {need}", dec[key])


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


def model_clutter(path: str | Path) -> tuple[float | None, str]:
    """The particle filter's clutter term from an ONNX model's measured false boxes, and a line saying
    where it came from (:func:`~workbench.core.detection.thresholds.clutter_from_model`); ``(None,
    why)`` for a model that records none."""
    meta = read_metadata(path)
    return clutter_from_model(meta) if meta is not None else (None, "the model has no workbench metadata")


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

    ``meta`` is a :class:`ModelMetadata` or a class list; ``site`` a :class:`workbench.core.site.Site`.
    Classes are paired by name (the order of ids does not matter to localization).
    """
    classes = meta.classes if isinstance(meta, ModelMetadata) else tuple(meta)
    site.check_classes(classes, what="model")
