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

Nothing in it is a pickled Python object, so ``torch.load(path, weights_only=True)`` reads it.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from workbench.errors import InputError
from workbench.io_utils import atomic_open

from .model import Detector, DetectorConfig, build_model

FORMAT = "landmark-workbench-detector"
VERSION = 1
REQUIRED = ("format", "version", "model_config", "classes", "imgsz", "model")


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """Write ``state`` (see the module docstring) atomically: a crash never leaves half a file."""
    state = {"format": FORMAT, "version": VERSION, **state}
    with atomic_open(path, "wb") as fh:
        torch.save(state, fh)


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The raw checkpoint dict, checked to be ours; a corrupt or foreign file raises ``InputError``."""
    path = Path(path)
    if not path.is_file():
        raise InputError("checkpoint file not found", file=path, show_value=False)
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, zipfile.BadZipFile, ValueError, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(
            f"not a readable checkpoint (corrupt, truncated, or not saved by torch; {first[:200]})",
            file=path,
            show_value=False,
        ) from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        found = type(state).__name__ if not isinstance(state, dict) else f"keys {sorted(state)[:8]}"
        raise InputError(
            f"not a Landmark Workbench detector checkpoint (expected format {FORMAT!r}, found {found})",
            file=path,
            show_value=False,
        )
    missing = [k for k in REQUIRED if k not in state]
    if missing:
        raise InputError(f"checkpoint lacks the entries {missing}", file=path, show_value=False)
    if state["version"] > VERSION:
        raise InputError(
            f"checkpoint version {state['version']} is newer than this workbench reads ({VERSION}); upgrade",
            file=path,
            show_value=False,
        )
    return state


def load_checkpoint(
    path: str | Path, device: str | torch.device = "cpu", *, weights: str = "ema"
) -> tuple[Detector, dict[str, Any]]:
    """The detector of a checkpoint, in eval mode on ``device``, and its metadata.

    ``weights``: ``"ema"`` (the averaged weights, what validation scored; the default) or ``"model"``.
    ``meta`` holds ``classes`` (tuple), ``imgsz``, ``model_config`` (:class:`DetectorConfig`),
    ``epoch``, ``metrics``, ``settings`` (dict) and ``path``.
    """
    state = read_checkpoint(path, map_location="cpu")
    try:
        cfg = DetectorConfig.from_dict(dict(state["model_config"]))
        model = build_model(cfg)
        weights_state = state.get("ema") if weights == "ema" and state.get("ema") else state["model"]
        model.load_state_dict(weights_state)
    except (ValueError, TypeError, RuntimeError, KeyError) as exc:
        raise InputError(
            f"checkpoint does not match its model config ({str(exc)[:300]})", file=path, show_value=False
        ) from None
    if len(state["classes"]) != cfg.num_classes:
        raise InputError(
            f"checkpoint names {len(state['classes'])} classes but its model has {cfg.num_classes}",
            file=path,
            show_value=False,
        )
    model.to(device).eval()
    meta = {
        "path": str(path),
        "classes": tuple(state["classes"]),
        "imgsz": int(state["imgsz"]),
        "model_config": cfg,
        "epoch": int(state.get("epoch", -1)),
        "metrics": dict(state.get("metrics", {})),
        "settings": dict(state.get("settings", {})),
    }
    return model, meta
