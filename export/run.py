"""``lwb export``: a checkpoint -> the model file(s), the parity checks, the int8 twin, the report."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.config import require, require_choice
from workbench.core.detection.decode import MAX_DET
from workbench.core.errors import WorkbenchError
from workbench.core.io_utils import atomic_write_json, enospc_names, json_safe
from workbench.training.settings import TrainSettings, recorded_settings

from .graph import add_postprocess
from .metadata import ModelMetadata
from .onnx_export import export_raw_proto, finalize, training_summary
from .parity import ParitySettings, check_parity, dataset_images, synthetic_images
from .quantize import compare_accuracy, measure_latency, quantize_int8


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
    from workbench.training.data import training_datasets  # torch: app.demo imports this module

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

    from workbench.training.checkpoint import load_checkpoint  # torch: app.demo imports this module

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
        thresholds=None if meta.get("thresholds") is None else meta["thresholds"].to_dict(),
    )
    train_ds, val_ds, data_note = training_data(meta, s.data)
    report: dict[str, Any] = {
        "checkpoint": str(s.model),
        "model": str(out),
        "variant": md.variant,
        "decode": md.decode,
        "thresholds": md.thresholds,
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
    if ds is not None and len(ds.images):
        images, source = dataset_images(ds, s.parity_images, seed=s.seed), "images of the training data"
    else:
        images, source = synthetic_images(s.parity_images, seed=s.seed), "synthetic noise images"
    settings = ParitySettings(
        classes=md.classes,
        imgsz=md.imgsz,
        decode=md.decode["mode"],
        conf=max(s.parity_conf, md.decode["conf"]),
        iou=md.decode["iou"],
        max_det=md.decode["max_det"],
        merge=md.merges,
    )
    rep = check_parity(model, out, images, settings, raw_onnx=raw_path, source=source)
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
    return json_safe(v)
