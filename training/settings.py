"""The settings of a training run: one frozen dataclass, filled from the CLI, a YAML file or a dict.

>>> from workbench.core.config import from_mapping
>>> from_mapping(TrainSettings, {"imgsz": 300})
Traceback (most recent call last):
...
workbench.core.errors.ConfigError: imgsz must be a multiple of 32. Got 300 instead.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from workbench.core.config import from_mapping, require, require_choice
from workbench.core.detection.decode import CONF, IOU, MAX_DET, REG_MAX

MAX_IMGSZ = 8192  # a larger side is a typo or a crafted file (one 8192 x 8192 batch is 0.8 GB of input)


@dataclass(frozen=True)
class TrainSettings:
    """Everything a training run depends on (stored in every checkpoint).

    data / val_data: dataset paths (anything ``load_dataset`` reads); without ``val_data`` the data's
    ``val_split`` is used, or, when it has no splits, a seeded ``val_fraction`` hold-out.
    """

    data: str = ""
    val_data: str | None = None
    out: str = "runs/train"
    exist_ok: bool = False
    # model and input
    model: str = "s"
    imgsz: int = 320
    reg_max: int = REG_MAX
    # schedule
    epochs: int = 60
    # 8 rather than 16: in a time budget on a CPU, twice the updates at a little less speed per image.
    # benchmarks/train_synthetic.py compares them (--set batch=16, --set batch=4) on the machine at hand.
    batch: int = 8
    optimizer: str = "adamw"
    lr: float = 0.002
    lr_final: float = 0.05  # the cosine ends at lr * lr_final
    momentum: float = 0.9  # SGD momentum, AdamW beta1
    weight_decay: float = 0.05
    warmup_epochs: float = 2.0
    warmup_min_iters: int = 50
    ema_decay: float = 0.9995
    ema_tau: float = 500.0  # EMA decay ramps up as 1 - exp(-updates / tau)
    grad_clip: float = 10.0
    # loss and assignment
    box_gain: float = 7.5
    cls_gain: float = 0.5
    dfl_gain: float = 1.5
    topk: int = 10
    # data
    augment: str = "light"
    # The last final_fraction of the epochs train with final_augment, a preset that keeps box heights,
    # when augment does not: the box edges settle at the scale the images come in (as Ultralytics
    # closes mosaic for its last 10 epochs). 0 keeps augment to the end.
    final_augment: str = "photometric"
    final_fraction: float = 0.15
    no_flip_classes: tuple[str, ...] = ()
    train_split: str = "train"
    val_split: str = "val"
    val_fraction: float = 0.2
    workers: int = 0
    # evaluation during training and decoding
    val_interval: int = 1
    conf: float = CONF  # precision, recall and box metrics are reported at this score
    iou: float = IOU  # NMS IoU threshold
    decode: str = "nms"  # or "unique": at most one detection per class per image
    merge: bool = True  # each kept box becomes the weighted mean of its overlapping candidates
    max_det: int = MAX_DET
    # runtime
    device: str = "auto"
    amp: bool = True  # mixed precision: float16 on CUDA, bfloat16 on CPUs that compute it natively
    threads: int = 0  # torch CPU threads per process; 0 = all cores shared among local processes
    seed: int = 0
    time_limit: float = 0.0  # minutes; > 0 fits the number of epochs to this budget after epoch 1
    plots: bool = True

    def __post_init__(self) -> None:
        require(self.imgsz >= 32 and self.imgsz % 32 == 0, "imgsz", "be a multiple of 32", self.imgsz)
        require(self.imgsz <= MAX_IMGSZ, "imgsz", f"be at most {MAX_IMGSZ}", self.imgsz)
        # imported here, not at the top: `lwb train --help` reads this class's fields without torch
        from .model import MODEL_SIZES

        require_choice(self.model, "model", MODEL_SIZES)
        require(self.epochs >= 1, "epochs", "be at least 1", self.epochs)
        require(self.batch >= 1, "batch", "be at least 1", self.batch)
        require_choice(self.optimizer, "optimizer", ("adamw", "sgd"))
        require(self.lr > 0, "lr", "be positive", self.lr)
        require(0 < self.lr_final <= 1, "lr_final", "be in (0, 1]", self.lr_final)
        require(0 <= self.momentum < 1, "momentum", "be in [0, 1)", self.momentum)
        require(self.weight_decay >= 0, "weight_decay", "be non-negative", self.weight_decay)
        require(self.warmup_epochs >= 0, "warmup_epochs", "be non-negative", self.warmup_epochs)
        require(0 <= self.ema_decay < 1, "ema_decay", "be in [0, 1)", self.ema_decay)
        require(self.ema_tau > 0, "ema_tau", "be positive", self.ema_tau)
        require(self.grad_clip >= 0, "grad_clip", "be non-negative (0 = off)", self.grad_clip)
        require(self.reg_max >= 2, "reg_max", "be at least 2", self.reg_max)
        require(self.topk >= 1, "topk", "be at least 1", self.topk)
        require(0 < self.val_fraction < 1, "val_fraction", "be in (0, 1)", self.val_fraction)
        require(0 <= self.final_fraction < 1, "final_fraction", "be in [0, 1)", self.final_fraction)
        require(self.workers >= 0, "workers", "be non-negative", self.workers)
        require(self.val_interval >= 1, "val_interval", "be at least 1", self.val_interval)
        require(0 <= self.conf <= 1, "conf", "be in [0, 1]", self.conf)
        require(0 < self.iou <= 1, "iou", "be in (0, 1]", self.iou)
        require_choice(self.decode, "decode", ("nms", "unique"))
        require(self.max_det >= 1, "max_det", "be at least 1", self.max_det)
        require(
            self.device in ("auto", "cpu", "cuda") or self.device.startswith("cuda:"),
            "device",
            "be 'auto', 'cpu', 'cuda' or 'cuda:N'",
            self.device,
        )
        require(self.threads >= 0, "threads", "be non-negative (0 = automatic)", self.threads)
        require(self.seed >= 0, "seed", "be non-negative", self.seed)
        require(self.time_limit >= 0, "time_limit", "be non-negative (0 = none)", self.time_limit)


def recorded_settings(recorded: Mapping[str, Any]) -> TrainSettings:
    """The settings a checkpoint recorded, as :class:`TrainSettings`.

    Keys this version no longer has are left out; those it has added take their defaults, so a
    reader of an older checkpoint gets the same defaults as a new run (never retyped beside it).
    """
    known = {f.name for f in fields(TrainSettings)}
    return from_mapping(TrainSettings, {k: v for k, v in recorded.items() if k in known})
