"""A model file -> its detector: a ``TorchDetector`` for a checkpoint, an ``OnnxDetector`` for ONNX.

Kept apart from :mod:`workbench.export.runtime` because a checkpoint needs torch, and the runtime a
robot runs never imports it; this module imports torch only for a checkpoint.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from workbench.core.detection.decode import IOU, MAX_DET, DecodeSettings
from workbench.core.errors import InputError
from workbench.training.predict import TorchDetector
from workbench.training.settings import recorded_settings

from .runtime import OnnxDetector


def is_torch_checkpoint(path: str | Path) -> bool:
    """True for a torch checkpoint (``torch.save`` writes a zip archive), False for anything else."""
    with open(path, "rb") as fh:
        return fh.read(4) == b"PK\x03\x04"


def looks_like_onnx(path: str | Path) -> bool:
    """True for a ``.onnx`` file, or for any file that parses as an ONNX model with a graph."""
    if Path(path).suffix.lower() == ".onnx":
        return True
    import onnx

    try:
        return len(onnx.load(str(path), load_external_data=False).graph.node) > 0
    except Exception:  # not a protobuf, or not an ONNX one
        return False


def load_detector(
    path: str | Path,
    *,
    conf: float | None = None,
    iou: float = IOU,
    decode: str | None = None,
    max_det: int = MAX_DET,
    device: str = "cpu",
    imgsz: int | None = None,
    merge: bool | None = None,
) -> Any:
    """A ``TorchDetector`` for a checkpoint or an :class:`OnnxDetector` for an ONNX file.

    A zip archive is a checkpoint; a ``.onnx`` file or any file that parses as ONNX is an ONNX model;
    anything else goes to the checkpoint reader, whose error says why it is not one.

    ``decode``: ``"nms"``, ``"unique"`` or None (the checkpoint's settings / the model's metadata);
    ``merge`` (box merging, :mod:`workbench.core.detection.decode`) likewise; ``conf`` None: the
    per-class thresholds the checkpoint or the metadata records, else ``CONF`` (the detector's
    ``conf_source`` says which).
    ``device``: ``"cpu"``, ``"cuda[:N]"`` or ``"auto"`` (CUDA when present; for ONNX, onnxruntime's
    CUDA provider). torch is imported only for a checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(
            "model file not found (a checkpoint .pt or an exported .onnx)", file=path, show_value=False
        )
    if decode not in (None, "nms", "unique"):
        raise InputError("decode must be one of 'nms', 'unique'", field="decode", value=decode)
    if is_torch_checkpoint(path) or not looks_like_onnx(path):  # not ONNX: let the checkpoint reader say why
        import torch

        from workbench.training.checkpoint import load_checkpoint

        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        model, meta = load_checkpoint(path, device)
        train_s = recorded_settings(meta.get("settings", {}))
        decoding = DecodeSettings(
            conf=conf,
            iou=iou,
            max_det=max_det,
            decode=decode or train_s.decode,
            merge=train_s.merge if merge is None else merge,
        )
        imgsz = imgsz or meta["imgsz"]
        return TorchDetector(model, meta["classes"], imgsz=imgsz, device=device, decoding=decoding,
                             thresholds=meta.get("thresholds"))
    if device == "cpu":
        providers: list[str] | None = ["CPUExecutionProvider"]
    elif str(device).startswith("cuda"):
        providers = ["CUDAExecutionProvider", "CPUExecutionProvider"]
    else:
        providers = None  # auto: CUDA when this onnxruntime has it
    decoding = DecodeSettings(conf=conf, iou=iou, max_det=max_det, decode=decode, merge=merge)
    return OnnxDetector(path, decoding=decoding, providers=providers, imgsz=imgsz)


def store_thresholds(path: str | Path, record: Any, out: str | Path) -> Path:
    """Write the model at ``path`` (a checkpoint or an ONNX file) with the fitted thresholds ``record``
    (a :class:`~workbench.core.detection.thresholds.ClassThresholds`) to ``out``, atomically.

    A checkpoint gets them under ``thresholds``; an ONNX model in its metadata document, whose other
    entries are kept. ``path`` itself is left as it was.
    """
    from dataclasses import replace

    if is_torch_checkpoint(path) or not looks_like_onnx(path):
        from workbench.training.thresholds import store_thresholds as store_in_checkpoint

        return store_in_checkpoint(path, record, out)
    import onnx

    from workbench.core.io_utils import atomic_write_bytes, enospc_names

    from .metadata import read_metadata, write_metadata

    meta = read_metadata(path)
    if meta is None:
        raise InputError("has no Landmark Workbench metadata to record thresholds in; export the "
                         "checkpoint with lwb export", file=path, show_value=False)
    model = onnx.load(str(path))
    write_metadata(model, replace(meta, thresholds=record.to_dict()))
    with enospc_names(out):
        atomic_write_bytes(out, model.SerializeToString())
    return Path(out)
