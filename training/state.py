"""What a run threads from step to step and saves in every checkpoint: :class:`TrainState`.

Built from the settings (:meth:`TrainState.create`), restored from a checkpoint for ``--resume``
(:func:`read_resume`, :meth:`TrainState.restore`) and saved as one (:meth:`TrainState.checkpoint`,
whose entries :mod:`.checkpoint` lists and checks).
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from workbench.core.config import from_mapping, to_dict
from workbench.core.errors import InputError

from .averages import BatchNormRamp, ModelEMA, PreciseBN
from .checkpoint import read_checkpoint
from .loss import DetectionLoss, TaskAlignedAssigner
from .model import Detector, DetectorConfig
from .runtime import unwrap
from .schedule import WarmupCosine, build_optimizer, build_scheduler
from .settings import TrainSettings

# Settings a resumed run may change: they affect where and how fast it runs, not what it computes.
RESUME_OVERRIDABLE = ("device", "workers", "threads", "plots", "amp")


@dataclass
class TrainState:
    """The model and what trains it, and where the run stands."""

    cfg: DetectorConfig
    classes: tuple[str, ...]
    model: nn.Module  # in DistributedDataParallel when several processes train (see Runtime.wrap)
    ema: ModelEMA
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LambdaLR  # stepped per iteration; its factor is `schedule`
    scaler: torch.amp.GradScaler
    criterion: DetectionLoss
    bn_ramp: BatchNormRamp
    precise_bn: PreciseBN
    total_epochs: int
    epoch: int = 0  # the epoch being trained (0-based); epochs before it are done
    best_fitness: float = -1.0  # best validation mAP50-95 so far
    history: list[dict[str, Any]] = field(default_factory=list)  # the rows of results.csv

    @classmethod
    def create(
        cls,
        model: Detector,
        classes: tuple[str, ...],
        s: TrainSettings,
        device: torch.device,
        iters_per_epoch: int,
        total_epochs: int,
    ) -> TrainState:
        """A fresh state around ``model`` (already on ``device``): epoch 0, nothing validated yet."""
        cfg = model.cfg
        criterion = DetectionLoss(
            cfg.num_classes,
            cfg.reg_max,
            box_gain=s.box_gain,
            cls_gain=s.cls_gain,
            dfl_gain=s.dfl_gain,
            assigner=TaskAlignedAssigner(topk=s.topk),
            strides=cfg.strides,
        )
        optimizer = build_optimizer(model, s)
        scheduler = build_scheduler(optimizer, s, iters_per_epoch, total_epochs)
        # float16 needs loss scaling; bfloat16 (the CPU's reduced precision) has float32's range
        scaler = torch.amp.GradScaler(device.type, enabled=s.amp and device.type == "cuda")
        ema = ModelEMA(model, s.ema_decay, s.ema_tau)
        return cls(cfg, classes, model, ema, optimizer, scheduler, scaler, criterion,
                   BatchNormRamp(model), PreciseBN(), total_epochs)

    @property
    def schedule(self) -> WarmupCosine:
        """The LR factor the scheduler steps through (LambdaLR saves and restores its fields)."""
        return self.scheduler.lr_lambdas[0]

    def checkpoint(self, s: TrainSettings, row: dict[str, Any]) -> dict[str, Any]:
        """The checkpoint of the epoch just done (``row`` its results), before ``epoch`` moves on."""
        return {
            "model_config": self.cfg.to_dict(),
            "classes": list(self.classes),
            "imgsz": s.imgsz,
            "settings": to_dict(s),
            "epoch": self.epoch,
            "total_epochs": self.total_epochs,
            "model": unwrap(self.model).state_dict(),
            "ema": self.ema.module.state_dict(),
            "ema_updates": self.ema.updates,
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "scaler": self.scaler.state_dict(),
            "rng": {"torch": torch.get_rng_state(), "python": list(random.getstate()[1])},
            "metrics": {k: float(v) for k, v in row.items()},
            "best_fitness": float(self.best_fitness),
        }

    def restore(self, ckpt: dict[str, Any]) -> None:
        """Continue where ``ckpt`` ended: weights, optimizer, schedule, RNG; ``epoch`` is the next one."""
        unwrap(self.model).load_state_dict(ckpt["model"])
        self.ema.module.load_state_dict(ckpt["ema"])
        self.ema.updates = int(ckpt.get("ema_updates", 0))
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.scheduler.load_state_dict(ckpt["scheduler"])  # updates `schedule` in place
        if ckpt.get("scaler"):
            self.scaler.load_state_dict(ckpt["scaler"])
        if "rng" in ckpt:
            torch.set_rng_state(ckpt["rng"]["torch"])
            random.setstate((3, tuple(ckpt["rng"]["python"]), None))
        self.epoch = int(ckpt["epoch"]) + 1
        self.best_fitness = float(ckpt.get("best_fitness", -1.0))


def read_resume(resume: str | Path, overrides: dict[str, Any]) -> tuple[dict[str, Any], TrainSettings]:
    """The checkpoint a run resumes from (a run folder or its ``last.pt``) and the run's own settings.

    ``overrides`` may change only :data:`RESUME_OVERRIDABLE`; the run stays in the checkpoint's folder.
    """
    path = Path(resume)
    path = path / "last.pt" if path.is_dir() else path
    ckpt = read_checkpoint(path)
    for key in ("optimizer", "scheduler", "ema", "settings", "epoch"):
        if key not in ckpt:
            raise InputError(
                f"checkpoint cannot be resumed: it lacks {key!r} (a stripped or best-only file?)",
                file=path,
                show_value=False,
            )
    saved = dict(ckpt["settings"])
    saved.update({k: v for k, v in overrides.items() if k in RESUME_OVERRIDABLE and v is not None})
    saved["out"] = str(path.parent)
    return ckpt, from_mapping(TrainSettings, saved, file=path)
