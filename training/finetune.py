"""Start a run from another run's weights: a synthetic pretrain of a site, tuned on a few real photos.

The backbone, neck and box branches carry over whole. The class branch's last layer has one output
row per class: rows of classes the two runs share (matched by name, whatever their order) carry
over, a class the checkpoint lacks keeps the fresh row the model was built with (the low prior of
``Head._init_biases``), and a checkpoint class the data lacks is dropped. Every one of these is said.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

import torch

from workbench.core.errors import InputError

from .checkpoint import read_checkpoint
from .model import DetectorConfig


def load_pretrained(model: torch.nn.Module, path: str | Path, classes: tuple[str, ...]) -> list[str]:
    """Fill ``model`` (built for ``classes``) from the checkpoint at ``path``; return what was done.

    The checkpoint's EMA weights are used when it has them: they are what its validation scored.
    A checkpoint of another model size or shape is refused, naming the first field that differs.
    """
    ckpt = read_checkpoint(path)
    _check_same_shape(DetectorConfig.from_dict(ckpt["model_config"]), model.cfg, Path(path))
    source = ckpt.get("ema") or ckpt["model"]
    old = list(ckpt["classes"])
    rows = [old.index(c) if c in old else -1 for c in classes]
    class_params = _class_rows(model)
    target = model.state_dict()
    for name, tensor in target.items():
        if name in class_params:
            for i, j in enumerate(rows):
                if j >= 0:
                    tensor[i] = source[name][j]
        else:
            tensor.copy_(source[name])
    model.load_state_dict(target)
    kept = [c for c in classes if c in old]
    lines = [f"fine-tuning from {path}: every layer loaded; {len(kept)} of {len(classes)} classes "
             "matched by name"]
    new = [c for c in classes if c not in old]
    if new:
        lines.append(f"  new classes (fresh class rows): {', '.join(new)}")
    dropped = [c for c in old if c not in classes]
    if dropped:
        lines.append(f"  checkpoint classes not in the data (dropped): {', '.join(dropped)}")
    return lines


def _class_rows(model: torch.nn.Module) -> set[str]:
    """Names of the parameters with one row per class: the last layer of each class branch."""
    names = set()
    for i, branch in enumerate(model.head.cls):
        last = len(branch) - 1
        names |= {f"head.cls.{i}.{last}.{p}" for p, _ in branch[last].named_parameters()}
    return names


def _check_same_shape(old: DetectorConfig, new: DetectorConfig, path: Path) -> None:
    for f in fields(DetectorConfig):
        if f.name == "num_classes":
            continue
        a, b = getattr(old, f.name), getattr(new, f.name)
        if a != b:
            flag = "--strides" if f.name == "strides" else "--model size"
            raise InputError(
                f"the checkpoint's model differs from this run's ({_value(b)}): pass the {flag} it "
                "was trained with", file=path, field=f"model_config.{f.name}", value=_value(a))


def _value(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v
