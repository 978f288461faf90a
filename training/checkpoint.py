"""Checkpoints: plain dicts of tensors and JSON-like values, written atomically, read with ``weights_only``.

A checkpoint (``last.pt``, ``best.pt``) holds::

    format          "landmark-workbench-detector"      version  1
    model_config    DetectorConfig.to_dict()           classes  [names in class-id order]
    imgsz           int                                settings TrainSettings as a dict
    epoch           last completed epoch (0-based)     total_epochs  planned epochs of the run
    model           state_dict of the trained weights  ema      state_dict of the EMA weights
    ema_updates     int                                optimizer, scheduler  their state_dicts
    scaler          GradScaler state (or {})           rng      {"torch": ByteTensor, "python": [...]}
    metrics         {name: float} of that epoch        best_fitness  best mAP50-95 so far
    thresholds      per-class score thresholds fitted on the validation split (best.pt, optional;
                    workbench.core.detection.thresholds.ClassThresholds.to_dict())

Nothing in it is a pickled Python object, so ``torch.load(path, weights_only=True)`` reads it, and
nothing else ever reads it. :func:`check_state` checks every entry of what it read (type, range, the
settings through ``TrainSettings``) in one place, so a crafted or damaged file is refused with the
file, the field and the value, before any of it is used.
"""

from __future__ import annotations

import pickle
import re
import warnings
from collections import Counter
from collections.abc import Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any

import torch

from workbench.core.detection.thresholds import ClassThresholds, check_record
from workbench.core.errors import ConfigError, InputError
from workbench.core.io_utils import atomic_open, enospc_names

from .model import HEAD_STRIDES, Detector, DetectorConfig, build_model
from .settings import MAX_IMGSZ, recorded_settings

FORMAT = "landmark-workbench-detector"
VERSION = 1
REQUIRED = ("format", "version", "model_config", "classes", "imgsz", "model")


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """Write ``state`` (see the module docstring) atomically: a crash never leaves half a file."""
    state = {"format": FORMAT, "version": VERSION, **state}
    with enospc_names(path), atomic_open(path, "wb") as fh:  # a full disk: one line naming the file
        torch.save(state, fh)


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The raw checkpoint dict, checked by :func:`check_state`; anything else raises ``InputError``."""
    path = Path(path)
    if not path.is_file():
        raise InputError("checkpoint file not found", file=path, show_value=False)
    try:
        with warnings.catch_warnings():  # e.g. "Detected pickle protocol 4": the error below says more
            warnings.simplefilter("ignore")
            state = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        raise InputError(_pickle_refusal(str(exc)), file=path, show_value=False) from None
    except MemoryError:
        raise InputError("not a readable checkpoint: it does not fit in memory", file=path,
                         show_value=False) from None
    except Exception as exc:  # torch raises RuntimeError, EOFError, BadZipFile, ... for foreign bytes
        text = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise InputError(
            f"not a readable checkpoint (corrupt, truncated, or not saved by torch; {text})",
            file=path,
            show_value=False,
        ) from None
    check_state(state, path)
    return state


# What torch says about weights_only=False; kept whole in the refusal (the user must read it).
_TORCH_WARNING = re.compile(
    r"Re-running `torch\.load` with `weights_only` set to `False`.*?trusted source\.", re.S
)
_GLOBAL = re.compile(r"(?:Unsupported global: GLOBAL|unsupported GLOBAL) ([\w.]+)")


def _pickle_refusal(text: str) -> str:
    """One line for a file that ``weights_only=True`` refuses: why, and torch's warning whole."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", text)
    found = _GLOBAL.search(text)
    if found:
        why = f"it holds a pickled Python object ({found.group(1)[:80]}), not only tensors and plain values"
    else:
        detail = re.search(r"WeightsUnpickler error:\s*(\S[^\n]*)", text)
        why = detail.group(1).strip()[:80] if detail else "its pickle is not one of plain data"
    warning = _TORCH_WARNING.search(text)
    sentence = " ".join(warning.group(0).split()) if warning else (
        "Loading it with `torch.load(weights_only=False)` can result in arbitrary code execution."
    )
    return (
        f"not a readable checkpoint: torch's safe loader (weights_only=True) refuses it ({why}); the "
        f"workbench never loads a file any other way. torch says: {sentence}"
    )


# --- the structure of a checkpoint, checked in one place ---------------------------------------

_NUMBER = (int, float)
# Optional entries and the type each must have when present (resume reads the last four).
_OPTIONAL = {
    "settings": Mapping, "epoch": int, "total_epochs": int, "ema": Mapping, "ema_updates": int,
    "metrics": Mapping, "best_fitness": _NUMBER,
    "optimizer": Mapping, "scheduler": Mapping, "scaler": Mapping, "rng": Mapping, "thresholds": Mapping,
}
_NULLABLE = ("ema", "scaler")  # None: no EMA weights / no mixed-precision scaler
# Upper bounds that keep a crafted model_config from allocating a model of many gigabytes.
_CONFIG_LIMITS = {"num_classes": 100_000, "widths": 4096, "depths": 64, "neck_depth": 64,
                  "head_width": 4096, "reg_max": 256}


def _kind(value: Any) -> str:
    return type(value).__name__


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _bad(path: Path, field: str, message: str, value: Any) -> InputError:
    return InputError(message, file=path, field=field, value=value)


def check_state(state: Any, path: str | Path) -> None:
    """Refuse, with the file, the field and the value, any checkpoint dict that is not one of ours.

    Checks everything the module docstring lists: the format and version, the required entries,
    the type of every entry, the model config (types and sane sizes), the class names, ``imgsz``,
    the weights (a dict of tensors) and the training settings (through :class:`TrainSettings`).
    """
    path = Path(path)
    if not isinstance(state, Mapping):
        raise InputError(
            f"not a Landmark Workbench detector checkpoint: it holds a {_kind(state)}, not a dict with "
            f"format {FORMAT!r}", file=path, value=state)
    if state.get("format") != FORMAT:
        keys = sorted(map(str, state))[:8]
        raise _bad(path, "format", "not a Landmark Workbench detector checkpoint (expected format "
                   f"{FORMAT!r}; the dict has keys {keys})", state.get("format"))
    version = state.get("version")
    if not _is_int(version) or version < 1:
        raise _bad(path, "version", "must be a positive integer", version)
    if version > VERSION:
        raise _bad(path, "version", f"is newer than this workbench reads ({VERSION}); upgrade", version)
    missing = [k for k in REQUIRED if k not in state]
    if missing:
        raise InputError(f"checkpoint lacks the entries {missing}", file=path, show_value=False)
    for key, kind in _OPTIONAL.items():
        if key in state and not (state[key] is None and key in _NULLABLE) and not _is_a(state[key], kind):
            raise _bad(path, key, f"must be {_type_name(kind)}, not a {_kind(state[key])}", state[key])
    _check_model_config(state["model_config"], path)
    _check_classes(state["classes"], path)
    imgsz = state["imgsz"]
    if not _is_int(imgsz) or imgsz < 32 or imgsz % 32 or imgsz > MAX_IMGSZ:
        raise _bad(path, "imgsz", f"must be a multiple of 32 from 32 to {MAX_IMGSZ}", imgsz)
    for key in ("model", "ema"):
        if key in state and state[key] is not None:
            _check_weights(state[key], key, path)
    for key, low in (("epoch", -1), ("total_epochs", 1), ("ema_updates", 0)):
        if key in state and state[key] < low:
            raise _bad(path, key, f"must be at least {low}", state[key])
    for name, value in dict(state.get("metrics") or {}).items():
        if not isinstance(name, str) or isinstance(value, bool) or not isinstance(value, _NUMBER):
            raise _bad(path, f"metrics[{name!r}]", "must be a number", value)
    if "best_fitness" in state and isinstance(state["best_fitness"], bool):
        raise _bad(path, "best_fitness", "must be a number", state["best_fitness"])
    if "rng" in state:
        _check_rng(state["rng"], path)
    if "thresholds" in state:
        check_record(state["thresholds"], file=path, field="thresholds")
        unknown = sorted(set(state["thresholds"]["per_class"]) - set(state["classes"]))
        if unknown:
            raise _bad(path, "thresholds.per_class", "must name only the checkpoint's classes", unknown[:5])
    _check_settings(state.get("settings") or {}, path)


def _is_a(value: Any, kind: Any) -> bool:
    if kind is int or kind == _NUMBER:
        return isinstance(value, kind) and not isinstance(value, bool)
    return isinstance(value, kind)


def _type_name(kind: Any) -> str:
    names = {Mapping: "a dict", int: "an integer", _NUMBER: "a number"}
    return names.get(kind, f"a {getattr(kind, '__name__', kind)}")


def _check_model_config(raw: Any, path: Path) -> DetectorConfig:
    if not isinstance(raw, Mapping):
        raise _bad(path, "model_config", f"must be a dict (DetectorConfig.to_dict()), not a {_kind(raw)}",
                   raw)
    names = [f.name for f in fields(DetectorConfig)]
    defaults = DetectorConfig()
    for key, value in raw.items():
        if key not in names:
            raise _bad(path, f"model_config.{key}",
                       f"is not a DetectorConfig field (fields: {', '.join(names)})", value)
        limit, default = _CONFIG_LIMITS.get(key, 0), getattr(defaults, key)
        if key == "strides":
            ok = isinstance(value, list | tuple) and tuple(value) in HEAD_STRIDES
            need = f"must be one of {', '.join(str(list(h)) for h in HEAD_STRIDES)}"
        elif isinstance(default, tuple):
            ok = isinstance(value, list | tuple) and len(value) == len(default) and all(
                _is_int(v) and 1 <= v <= limit for v in value)
            need = f"must be a list of {len(default)} integers from 1 to {limit}"
        else:
            ok = _is_int(value) and (2 if key == "reg_max" else 1) <= value <= limit
            need = f"must be an integer from {2 if key == 'reg_max' else 1} to {limit}"
        if not ok:
            raise _bad(path, f"model_config.{key}", need, value)
    try:
        return DetectorConfig.from_dict(dict(raw))
    except (TypeError, ValueError) as exc:
        raise _bad(path, "model_config", f"is not a valid model config ({exc})", raw) from None


def _check_classes(classes: Any, path: Path) -> None:
    if not isinstance(classes, list | tuple):
        raise _bad(path, "classes", f"must be a list of class names, not a {_kind(classes)}", classes)
    for i, name in enumerate(classes):
        if not isinstance(name, str) or not name.strip():
            raise _bad(path, f"classes[{i}]", "must be a non-empty string", name)
    dup = sorted(c for c, n in Counter(classes).items() if n > 1)
    if dup:
        raise _bad(path, "classes", f"names {dup[0]!r} more than once", dup[0])


def _check_weights(weights: Any, key: str, path: Path) -> None:
    if not isinstance(weights, Mapping):
        raise _bad(path, key, f"must be a state_dict (a dict of tensors), not a {_kind(weights)}", weights)
    for name, value in weights.items():
        if not isinstance(name, str) or not isinstance(value, torch.Tensor):
            raise _bad(path, f"{key}[{name!r}]", "must be a tensor in a state_dict", value)


def _check_rng(rng: Mapping[str, Any], path: Path) -> None:
    """The random states a resumed run restores: torch's ByteTensor and Python's 625 words."""
    t, py = rng.get("torch"), rng.get("python")
    if not isinstance(t, torch.Tensor) or t.dtype != torch.uint8:
        raise _bad(path, "rng.torch", "must be a uint8 tensor (torch.get_rng_state())", t)
    if not isinstance(py, list | tuple) or len(py) != 625 or not all(_is_int(v) and v >= 0 for v in py):
        raise _bad(path, "rng.python", "must be 625 non-negative integers (random.getstate()[1])", py)


def _check_settings(settings: Mapping[str, Any], path: Path) -> None:
    """The recorded training settings, through :class:`TrainSettings` (keys it no longer has are left)."""
    for key in settings:
        if not isinstance(key, str):
            raise _bad(path, "settings", "must have string keys", key)
    try:
        recorded_settings(settings)
    except ConfigError as exc:
        # exc.reason names the setting ("imgsz must be a multiple of 32", "iou must be of type float")
        raise InputError(exc.reason, file=path, field="settings", value=exc.value) from None


def load_checkpoint(
    path: str | Path, device: str | torch.device = "cpu", *, weights: str = "ema"
) -> tuple[Detector, dict[str, Any]]:
    """The detector of a checkpoint, in eval mode on ``device``, and its metadata.

    ``weights``: ``"ema"`` (the averaged weights, what validation scored; the default) or ``"model"``.
    ``meta`` holds ``classes`` (tuple), ``imgsz``, ``model_config`` (:class:`DetectorConfig`),
    ``epoch``, ``metrics``, ``settings`` (dict), ``thresholds`` (a ``ClassThresholds`` or None) and
    ``path``.
    """
    state = read_checkpoint(path, map_location="cpu")
    cfg = DetectorConfig.from_dict(dict(state["model_config"]))  # checked by read_checkpoint
    key = "ema" if weights == "ema" and state.get("ema") else "model"
    try:
        model = build_model(cfg)
        model.load_state_dict(state[key])
    except (ValueError, TypeError, RuntimeError, KeyError) as exc:
        text = " ".join(str(exc).split())
        raise InputError(
            f"checkpoint does not match its model config ({text[:300]})", file=path, field=key,
            show_value=False,
        ) from None
    if len(state["classes"]) != cfg.num_classes:
        raise InputError(
            f"checkpoint names {len(state['classes'])} classes but its model has {cfg.num_classes}",
            file=path, field="classes", value=list(state["classes"]),
        )
    model.to(device).eval()
    meta = {
        "path": str(path),
        "classes": tuple(state["classes"]),
        "imgsz": int(state["imgsz"]),
        "model_config": cfg,
        "epoch": int(state.get("epoch", -1)),
        "metrics": dict(state.get("metrics") or {}),
        "settings": dict(state.get("settings") or {}),
        "thresholds": ClassThresholds.from_dict(state["thresholds"]) if "thresholds" in state else None,
    }
    return model, meta
