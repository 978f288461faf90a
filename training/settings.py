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
from workbench.core.detection.decode import CONF, IOU, MAX_DET, REG_MAX, STRIDES
from workbench.core.detection.thresholds import TARGET_PRECISION

MAX_IMGSZ = 8192  # a larger side is a typo or a crafted file (one 8192 x 8192 batch is 0.8 GB of input)


@dataclass(frozen=True)
class TrainSettings:
    """Everything a training run depends on (stored in every checkpoint).

    Filled from ``lwb train``'s flags, a ``--config`` YAML file or a mapping
    (:func:`~workbench.core.config.from_mapping`); the flags' help shows the defaults below.

    Parameters
    ----------
    data : str, default=""
        The dataset to train on: anything :func:`~workbench.datasets.io.load_dataset` reads (a folder,
        a ``data.yaml``, a COCO JSON). There is no sensible default: a run without data is refused.
    val_data : str or None, default=None
        A separate validation dataset, with the same classes. None: the data's ``val_split`` is used,
        or, when it has no splits, a seeded ``val_fraction`` hold-out.
    out : str, default="runs/train"
        The run folder: ``best.pt``, ``last.pt``, ``results.csv`` and, with ``plots``, ``results.png``.
    exist_ok : bool, default=False
        Let a new run overwrite the run in ``out`` (its ``last.pt``). False, so that no run is lost by
        accident: an interrupted one is continued with ``--resume``.
    model : str, default="s"
        Model size: ``"n"``, ``"s"`` or ``"m"`` (:data:`~workbench.training.model.MODEL_SIZES`). ``"s"``
        is the size benchmarks/train_synthetic.py measures against its detector goals.
    weights : str or None, default=None
        Start from this checkpoint's weights instead of a random initialisation (fine-tuning, e.g. a
        synthetic pretrain of the site on a few real photos): the model size must match, classes are
        matched by name, a new class gets a fresh class row (:mod:`workbench.training.finetune`).
        The schedule, warm-up included, starts anew.
    imgsz : int, default=320
        Square input side in pixels, a multiple of 32 (the largest stride) and at most ``MAX_IMGSZ``;
        images are letterboxed to it. Larger sides see smaller landmarks at a quadratic cost in time.
    reg_max : int, default=REG_MAX
        Bins of each box-edge distribution (DFL): an edge lies at most ``reg_max - 1`` strides from its
        anchor. The default is the one shared constant of :mod:`workbench.core.detection.decode` (16,
        as in YOLOv8); a checkpoint records its own and export and the runtimes read it from there.
    strides : tuple of int, default=(8, 16, 32)
        The output maps' strides; ``(4, 8, 16, 32)`` adds a stride-4 map for landmarks a few pixels
        tall, at about four times the anchor points (benchmarks/small_landmarks.py measures it).
    epochs : int, default=60
        Number of epochs; with ``time_limit`` the most the clock may fit (``lwb demo`` sets 200).
    batch : int, default=8
        Images per optimizer step, over all processes (``batch // K`` each of K). 8 rather than 16: in a
        time budget on a CPU, twice the updates at a little less speed per image.
        benchmarks/train_synthetic.py compares them (``--set batch=16``, ``--set batch=4``) on the
        machine at hand.
    optimizer : str, default="adamw"
        ``"adamw"`` or ``"sgd"`` (with Nesterov momentum); norms and biases get no weight decay.
    lr : float, default=0.002
        Peak learning rate, reached at the end of the warm-up.
    lr_final : float, default=0.05
        The cosine schedule ends at ``lr * lr_final``.
    momentum : float, default=0.9
        SGD momentum, AdamW beta1 (beta2 is 0.999).
    weight_decay : float, default=0.05
        Weight decay of every weight but the norms' and the biases (decoupled with AdamW).
    warmup_epochs : float, default=2.0
        Length of the linear learning-rate warm-up in epochs, at most half the run; 0 turns it off.
    warmup_min_iters : int, default=50
        The shortest warm-up in iterations, so that a small dataset (few iterations an epoch) still
        warms up.
    ema_decay : float, default=0.9995
        Decay of the exponential moving average of the weights. The EMA weights are what validation
        scores and what checkpoints load by default (so what ``lwb export`` exports).
    ema_tau : float, default=500.0
        The EMA decay ramps up as ``ema_decay * (1 - exp(-updates / ema_tau))``, so the first, random
        weights are soon forgotten.
    grad_clip : float, default=10.0
        The largest gradient norm of a step (larger ones are scaled down); 0 turns clipping off.
    box_gain : float, default=7.5
        Weight of the box-overlap (CIoU) loss (:mod:`workbench.training.loss`). The three gains are
        YOLOv8's.
    cls_gain : float, default=0.5
        Weight of the classification loss (binary cross-entropy against IoU-aware soft targets).
    dfl_gain : float, default=1.5
        Weight of the edge-distribution (DFL) loss, which fits every edge on its own, to sub-pixel
        resolution: what ranging by box height needs.
    topk : int, default=10
        Candidate anchors per true box in the task-aligned assigner (10, as in YOLOv8).
    augment : str, default="light"
        Augmentation preset (``none``, ``light``, ``medium``, ``heavy``, ``photometric``) or pipeline
        file, as :class:`~workbench.datasets.augmentation.augmenter.Augmenter` takes it.
    final_augment : str, default="photometric"
        The preset of the last ``final_fraction`` of the epochs when ``augment`` does not keep box
        heights: the box edges settle at the scale the images come in (as Ultralytics closes mosaic
        for its last 10 epochs). ``"photometric"`` keeps box heights.
    final_fraction : float, default=0.15
        The share of the epochs (at least one) that train with ``final_augment``; 0 keeps ``augment``
        to the end.
    no_flip_classes : tuple of str, default=()
        Classes whose meaning depends on side: an image holding any of them is never mirrored.
    train_split : str, default="train"
        The split trained on when the data has splits.
    val_split : str, default="val"
        The split validated on when the data has splits and no ``val_data`` is given; data that has
        ``train_split`` but not this split is refused, not split at random.
    val_fraction : float, default=0.2
        The share of the images held out (seeded by ``seed``) when the data has no splits.
    workers : int, default=0
        Data-loader worker processes; 0 loads in the training process.
    val_interval : int, default=1
        Validate every this many epochs (and always after the last).
    conf : float, default=CONF
        The score at which precision, recall and the box metrics are reported (mAP uses every score
        down to 0.001); the shared operating score of every detector.
    iou : float, default=IOU
        NMS IoU threshold; also the overlap of the boxes a merged box averages.
    decode : str, default="nms"
        ``"nms"`` (per-class NMS, the usual choice for ordinary datasets) or ``"unique"``: at most one
        detection per class per image (site landmarks are unique; ``lwb demo`` trains so). Recorded in
        the checkpoint: export and the loaders decode so unless told otherwise.
    merge : bool, default=True
        Each kept box becomes the weighted mean of its overlapping candidates: steadier edges. What it
        changed, and how that was measured: the :mod:`workbench.core.detection.decode` docstring.
    max_det : int, default=MAX_DET
        At most this many detections per image.
    target_precision : float, default=0.95
        At the end of the run each class gets the lowest score threshold at which its precision on
        the validation split reaches this (:mod:`workbench.core.detection.thresholds`), stored in
        ``best.pt`` and by ``lwb export`` in the ONNX metadata, with the false boxes per image and
        the miss rate measured there; the detectors apply them when no ``conf`` is given. 0: none.
    device : str, default="auto"
        ``"auto"`` (CUDA when there is one, else the CPU), ``"cpu"``, ``"cuda"`` (under ``torchrun``
        one GPU per process) or ``"cuda:N"``.
    amp : bool, default=True
        Mixed precision: float16 on CUDA, bfloat16 on CPUs that compute it natively (AVX512-BF16 or
        AMX), float32 elsewhere (emulated bfloat16 is slower than float32). The loss, the weights, the
        EMA, validation and export stay float32. benchmarks/train_synthetic.py against
        ``--set amp=false`` measures the difference on a machine (its images/s column).
    threads : int, default=0
        torch CPU threads per process; 0 = the usable cores (affinity mask, container CPU quota)
        that other processes leave free, measured at the start and again after every epoch
        (:mod:`~workbench.training.cpuload`), shared among the local processes: more threads than
        free cores make every convolution wait (benchmarks/RESULTS.md).
    seed : int, default=0
        Seeds the initial weights, the hold-out, the order of the images and their augmentation (by
        seed and epoch, so a resumed run draws the same).
    time_limit : float, default=0.0
        Minutes; > 0 fits the number of epochs to this budget (data loading counts) and ends the
        cosine schedule there, re-estimated after every epoch from the median of the latest three
        (:class:`~workbench.training.schedule.RunClock`), so one slow epoch does not decide the
        run's length. 0: no limit.
    warn_below_epochs : int, default=15
        A run that ends with fewer epochs than this (or than ``epochs``, when that is fewer) says so:
        a ``warning:`` line and an entry in ``run.json``'s ``warnings``, with the epochs' pace and
        the load other processes put on the cores. 15: below it a ``time_limit`` run of the demo's
        ward falls short of the demo's goals. 0: no warning.
    plots : bool, default=True
        Draw ``results.png`` (every 10 epochs and at the end) beside ``results.csv``.
    """

    data: str = ""
    val_data: str | None = None
    out: str = "runs/train"
    exist_ok: bool = False
    # model and input
    model: str = "s"
    weights: str | None = None
    imgsz: int = 320
    reg_max: int = REG_MAX
    strides: tuple[int, ...] = STRIDES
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
    target_precision: float = TARGET_PRECISION  # per-class thresholds fitted at the end; 0: none
    # runtime
    device: str = "auto"
    amp: bool = True  # mixed precision: float16 on CUDA, bfloat16 on CPUs that compute it natively
    threads: int = 0  # torch CPU threads per process; 0 = the free cores, shared among local processes
    seed: int = 0
    time_limit: float = 0.0  # minutes; > 0 fits the number of epochs to this budget, epoch by epoch
    warn_below_epochs: int = 15  # a run ending with fewer epochs warns (console and run.json)
    plots: bool = True

    def __post_init__(self) -> None:
        require(self.imgsz >= 32 and self.imgsz % 32 == 0, "imgsz", "be a multiple of 32", self.imgsz)
        require(self.imgsz <= MAX_IMGSZ, "imgsz", f"be at most {MAX_IMGSZ}", self.imgsz)
        # imported here, not at the top: `lwb train --help` reads this class's fields without torch
        from .model import HEAD_STRIDES, MODEL_SIZES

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
        require(tuple(self.strides) in HEAD_STRIDES, "strides",
                f"be one of {', '.join(','.join(map(str, h)) for h in HEAD_STRIDES)}", self.strides)
        require(self.topk >= 1, "topk", "be at least 1", self.topk)
        require(0 < self.val_fraction < 1, "val_fraction", "be in (0, 1)", self.val_fraction)
        require(0 <= self.final_fraction < 1, "final_fraction", "be in [0, 1)", self.final_fraction)
        require(self.workers >= 0, "workers", "be non-negative", self.workers)
        require(self.val_interval >= 1, "val_interval", "be at least 1", self.val_interval)
        require(0 <= self.conf <= 1, "conf", "be in [0, 1]", self.conf)
        require(0 < self.iou <= 1, "iou", "be in (0, 1]", self.iou)
        require_choice(self.decode, "decode", ("nms", "unique"))
        require(self.max_det >= 1, "max_det", "be at least 1", self.max_det)
        require(0 <= self.target_precision <= 1, "target_precision", "be in [0, 1] (0: no thresholds)",
                self.target_precision)
        require(
            self.device in ("auto", "cpu", "cuda") or self.device.startswith("cuda:"),
            "device",
            "be 'auto', 'cpu', 'cuda' or 'cuda:N'",
            self.device,
        )
        require(self.threads >= 0, "threads", "be non-negative (0 = automatic)", self.threads)
        require(self.seed >= 0, "seed", "be non-negative", self.seed)
        require(self.time_limit >= 0, "time_limit", "be non-negative (0 = none)", self.time_limit)
        require(
            self.warn_below_epochs >= 0,
            "warn_below_epochs",
            "be non-negative (0 = never)",
            self.warn_below_epochs,
        )


def recorded_settings(recorded: Mapping[str, Any]) -> TrainSettings:
    """The settings a checkpoint recorded, as :class:`TrainSettings`.

    Keys this version no longer has are left out; those it has added take their defaults, so a
    reader of an older checkpoint gets the same defaults as a new run (never retyped beside it).
    """
    known = {f.name for f in fields(TrainSettings)}
    return from_mapping(TrainSettings, {k: v for k, v in recorded.items() if k in known})
