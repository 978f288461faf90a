"""The training loop, after torchvision's detection references: ``train_one_epoch`` and ``evaluate``
composed by one :func:`train`.

* AdamW (or SGD), no weight decay on norms and biases; per-iteration linear warm-up, then cosine.
* An exponential moving average (EMA) of the weights; validation, ``best.pt`` and export use it.
* Gradient clipping; a non-finite loss stops the run with a message that says where.
* Seeded everything: model init, the sampler (seed + epoch) and each sample's augmentation
  (seed, epoch, index). With ``workers=0`` on the CPU an interrupted and resumed run ends with the
  same weights as an uninterrupted one.
* The last ``final_fraction`` of the epochs train with ``final_augment`` (a preset that keeps box
  heights) when ``augment`` rescales: the box edges settle at the images' own scale.
* Mixed precision (``amp``): float16 on CUDA, bfloat16 on CPUs with native bfloat16 (AVX512-BF16,
  AMX), where the forward and backward passes take two thirds of the float32 time.
* Several processes (``torchrun``): DistributedDataParallel
  (gloo on the CPU, NCCL on GPUs), a distributed sampler, ``batch`` split across processes, and
  rank 0 alone evaluating and writing files.
* Outputs under ``out``: ``last.pt``, ``best.pt`` (by mAP50-95), ``results.csv`` (one row per
  epoch), ``results.png`` (every ``PLOT_EVERY`` epochs and at the end), ``settings.yaml``.
"""

from __future__ import annotations

import csv
import math
import os
import random
import time
from collections.abc import Callable
from copy import deepcopy
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from workbench.annotations import Dataset
from workbench.config import dump_yaml, from_mapping, to_dict
from workbench.errors import ConfigError, InputError, WorkbenchError
from workbench.plotting import subplots

from .checkpoint import read_checkpoint, save_checkpoint
from .data import DetectionDataset, collate, leave_out_undecodable, make_augmenter, split_train_val
from .evaluate import evaluate
from .loss import DetectionLoss, TaskAlignedAssigner
from .model import Detector, DetectorConfig, build_model, config_for
from .settings import TrainSettings

# Settings a resumed run may change: they affect where and how fast it runs, not what it computes.
RESUME_OVERRIDABLE = ("device", "workers", "threads", "plots", "amp")


class TrainingError(WorkbenchError):
    """A run that cannot go on (a non-finite loss, a resumed run that is already finished)."""


# --------------------------------------------------------------------------------------------
# Runtime: device, processes, threads
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Runtime:
    device: torch.device
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def amp_device(self) -> str:
        return self.device.type


def autocast_dtype(settings: TrainSettings, device: torch.device) -> torch.dtype | None:
    """The reduced precision the forward pass runs in, or ``None`` for float32.

    CUDA: float16 (with a gradient scaler). CPU: bfloat16, but only where the cores compute it
    natively (AVX512-BF16 or AMX); elsewhere oneDNN emulates it and it is slower than float32.
    Measured on this project's 2-core Xeon (AMX): the detector's forward and backward at batch 8
    take 138 ms in bfloat16 against 212 ms in float32. The loss always runs in float32, and the
    weights, the EMA, validation and export stay float32.
    """
    if not settings.amp:
        return None
    if device.type == "cuda":
        return torch.float16
    if device.type == "cpu" and cpu_has_native_bf16():
        return torch.bfloat16
    return None


def cpu_has_native_bf16() -> bool:
    try:
        return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
    except AttributeError:  # a torch without these probes: stay in float32
        return False


def usable_cpus() -> int:
    """Cores this process may run on: its affinity mask, capped by a cgroup v2 CPU quota (containers).

    ``os.cpu_count()`` counts the host's cores; more torch threads than usable cores make every
    convolution wait on descheduled threads.
    """
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    try:
        quota, period = Path("/sys/fs/cgroup/cpu.max").read_text(encoding="ascii").split()[:2]
        if quota != "max":
            n = min(n, max(1, int(quota) // int(period)))
    except (OSError, ValueError):
        pass
    return max(1, n)


def setup_runtime(settings: TrainSettings) -> Runtime:
    """Threads, denormals, the device, and the process group when launched by ``torchrun``."""
    # Measured on this project's CPU: without flushing denormals a small detector trains up to 50x slower.
    torch.set_flush_denormal(True)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank, local_rank = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    local_world = int(os.environ.get("LOCAL_WORLD_SIZE", str(world)))
    # Set here, not at import: a caller (the demo pipeline, a notebook) may have changed it before.
    torch.set_num_threads(settings.threads or max(1, usable_cpus() // max(local_world, 1)))
    want = settings.device
    if want == "auto":
        want = "cuda" if torch.cuda.is_available() else "cpu"
    if want.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(
                "device is 'cuda' but no CUDA device is available (use --device cpu or auto)",
                field="device",
                value=settings.device,
                show_value=False,
            )
        device = torch.device(f"cuda:{local_rank}" if want == "cuda" and world > 1 else want)
        torch.cuda.set_device(device)
    else:
        device = torch.device("cpu")
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return Runtime(device, rank, world, local_rank)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


# --------------------------------------------------------------------------------------------
# EMA, optimizer, schedule
# --------------------------------------------------------------------------------------------


class ModelEMA:
    """Exponential moving average of the weights (and BN buffers), decay ramped up from 0."""

    def __init__(self, model: nn.Module, decay: float, tau: float, updates: int = 0) -> None:
        self.module = deepcopy(model).eval()
        for p in self.module.parameters():
            p.requires_grad_(False)
        self.decay, self.tau, self.updates = decay, tau, updates

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = self.decay * (1 - math.exp(-self.updates / self.tau))
        msd = model.state_dict()
        for k, v in self.module.state_dict().items():
            if v.dtype.is_floating_point:
                v.mul_(d).add_(msd[k].detach(), alpha=1 - d)
            else:
                v.copy_(msd[k])


NORMS = (nn.BatchNorm2d, nn.SyncBatchNorm)


class BatchNormRamp:
    """BatchNorm running statistics as a cumulative average at first, then the modules' own EMA.

    The running statistics start at mean 0 and variance 1, far from the real ones (the stem's
    output variance is about 0.003), and with the usual momentum of 0.03 that start still weighs
    ``0.97^n``: after the 90 steps of a 1.5-minute run, the stem's running variance was 20 times its
    batch variance, the evaluation-mode model gave every image the same scores (at most 0.0006)
    and mAP50 stayed 0 while the very same weights, with recomputed statistics, scored 0.58. With
    momentum ``max(base, 1 / (step + 1))`` the running statistics equal the average of the batches
    seen so far until ``1 / base`` steps, then follow the usual EMA; nothing of the start remains.
    """

    def __init__(self, model: nn.Module) -> None:
        # momentum None is PyTorch's cumulative average already: those modules are left alone
        self.bases = [(m, m.momentum) for m in model.modules() if isinstance(m, NORMS) and m.momentum]

    def step(self, step: int) -> None:
        """Set the momentum for training step ``step`` (0-based, counted over the whole run)."""
        for m, base in self.bases:
            m.momentum = max(base, 1.0 / (step + 1))


class PreciseBN:
    """Recompute the BatchNorm statistics of a model from the last training batches ("precise BN").

    Running statistics average batches of *earlier* weights; early in a run the weights move so fast
    that those averages no longer fit them. Measured on 200 ward images (batch 16): after 4 epochs
    the evaluation-mode model had mAP50 0.000 with its running statistics and 0.294 with
    statistics recomputed from 64 images; after 8 epochs 0.16 against 0.44. The last batches of
    each epoch are kept (uint8, about 5 MB per 16 images at 320) and run through the model in
    training mode, without gradients, before it is validated and saved.
    """

    def __init__(self, images: int = 64) -> None:
        self.images = images
        self.batches: list[torch.Tensor] = []

    def add(self, images: torch.Tensor) -> None:
        self.batches.append(images)
        while sum(len(b) for b in self.batches[1:]) >= self.images:
            self.batches.pop(0)

    @torch.no_grad()
    def apply(self, model: nn.Module, prepare: Callable[[torch.Tensor], torch.Tensor]) -> None:
        norms = [m for m in model.modules() if isinstance(m, NORMS)]
        if not norms or not self.batches:
            return
        saved = [m.momentum for m in norms]
        for m in norms:
            m.reset_running_stats()
            m.momentum = None  # a cumulative average over the kept batches
        was_training = model.training
        model.train()
        for images in self.batches:
            model(prepare(images))
        model.train(was_training)
        for m, momentum in zip(norms, saved):
            m.momentum = momentum
        self.batches.clear()


class WarmupCosine:
    """LR factor per iteration: linear warm-up to 1, then cosine down to ``final``.

    A plain object (not a closure), so LambdaLR's state_dict saves its fields and a resumed run
    (or one whose length ``time_limit`` shortened) continues on the same curve.
    """

    def __init__(self, warmup_iters: int, total_iters: int, final: float) -> None:
        self.warmup_iters, self.total_iters, self.final = warmup_iters, total_iters, final

    def __call__(self, it: int) -> float:
        if it < self.warmup_iters:
            return (it + 1) / self.warmup_iters
        t = min(1.0, (it - self.warmup_iters) / max(1, self.total_iters - self.warmup_iters))
        return self.final + (1 - self.final) * 0.5 * (1 + math.cos(math.pi * t))


def build_optimizer(model: nn.Module, s: TrainSettings) -> torch.optim.Optimizer:
    decay, no_decay = [], []
    for m in model.modules():
        for name, p in m.named_parameters(recurse=False):
            (no_decay if isinstance(m, nn.BatchNorm2d) or name == "bias" else decay).append(p)
    groups = [{"params": decay, "weight_decay": s.weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    if s.optimizer == "sgd":
        return torch.optim.SGD(groups, lr=s.lr, momentum=s.momentum, nesterov=True)
    return torch.optim.AdamW(groups, lr=s.lr, betas=(s.momentum, 0.999))


def build_scheduler(optimizer: torch.optim.Optimizer, s: TrainSettings, iters_per_epoch: int, epochs: int):
    total = iters_per_epoch * epochs
    warmup = (
        min(max(round(s.warmup_epochs * iters_per_epoch), s.warmup_min_iters), total // 2)
        if s.warmup_epochs
        else 0
    )
    return torch.optim.lr_scheduler.LambdaLR(optimizer, WarmupCosine(warmup, total, s.lr_final))


# --------------------------------------------------------------------------------------------
# One epoch
# --------------------------------------------------------------------------------------------


def train_one_epoch(
    model: nn.Module,
    criterion: DetectionLoss,
    optimizer: torch.optim.Optimizer,
    scheduler: Any,
    scaler: torch.amp.GradScaler,
    ema: ModelEMA,
    bn_ramp: BatchNormRamp,
    precise_bn: PreciseBN,
    loader: torch.utils.data.DataLoader,
    epoch: int,
    rt: Runtime,
    s: TrainSettings,
) -> dict[str, float]:
    """One pass over ``loader``; returns the mean loss terms and the last learning rate."""
    from tqdm import tqdm

    model.train()
    amp_dtype = autocast_dtype(s, rt.device)
    sums = {"loss": 0.0, "box": 0.0, "cls": 0.0, "dfl": 0.0}
    n = 0
    bar = tqdm(loader, desc=f"epoch {epoch + 1}/{s.epochs}", unit="batch", disable=not rt.is_main, leave=True)
    for i, (images, targets) in enumerate(bar):
        precise_bn.add(images)
        images = to_model_input(images, rt.device)
        targets = {k: v.to(rt.device, non_blocking=True) for k, v in targets.items()}
        bn_ramp.step(scheduler.last_epoch)  # the scheduler counts the run's steps (also after a resume)
        with torch.autocast(rt.amp_device, dtype=amp_dtype or torch.float32, enabled=amp_dtype is not None):
            raw = model(images)
        loss, parts = criterion(raw, targets, s.imgsz)
        if not torch.isfinite(loss):
            raise TrainingError(
                f"loss is not finite ({float(loss.detach())}) at epoch {epoch + 1}, iteration {i + 1} "
                f"(box={parts['box']:.4g}, cls={parts['cls']:.4g}, dfl={parts['dfl']:.4g}); "
                f"lower the learning rate (lr={s.lr}) or check the data for broken boxes (`lwb validate`)"
            )
        optimizer.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        if s.grad_clip:
            scaler.unscale_(optimizer)
            nn.utils.clip_grad_norm_(model.parameters(), s.grad_clip)
        scaler.step(optimizer)
        scaler.update()
        scheduler.step()
        ema.update(unwrap(model))
        n += 1
        sums["loss"] += float(loss.detach())
        for k, v in parts.items():
            sums[k] += v
        bar.set_postfix(
            {k: f"{v / n:.3f}" for k, v in sums.items()} | {"lr": f"{scheduler.get_last_lr()[0]:.2e}"}
        )
    means = {f"train/{k}": v / max(n, 1) for k, v in sums.items()}
    return means | {"lr": scheduler.get_last_lr()[0]}


def to_model_input(images: torch.Tensor, device: torch.device) -> torch.Tensor:
    """uint8 ``(B, 3, S, S)`` -> float in ``[0, 1]``, channels-last, on ``device``."""
    images = images.to(device, non_blocking=True).float().div_(255)
    return images.contiguous(memory_format=torch.channels_last)


def unwrap(model: nn.Module) -> Detector:
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


# --------------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------------


def _load_data(
    s: TrainSettings, dataset: Dataset | None, val_dataset: Dataset | None
) -> tuple[Dataset, Dataset]:
    if dataset is None:
        if not s.data:
            raise ConfigError(
                "data must name a dataset (a folder, a data.yaml or a COCO JSON)",
                field="data",
                value=s.data,
                show_value=False,
            )
        from workbench.datasets.io import load_dataset

        dataset = load_dataset(s.data)
        if s.val_data:
            val_dataset = load_dataset(s.val_data, classes=dataset.classes)
    if val_dataset is None:
        return split_train_val(
            dataset, train=s.train_split, val=s.val_split, fraction=s.val_fraction, seed=s.seed
        )
    if tuple(val_dataset.classes) != tuple(dataset.classes):
        raise InputError(
            "validation classes differ from training classes",
            field="val_data",
            value=list(val_dataset.classes),
        )
    train_ds = dataset.subset(s.train_split) if s.train_split in dataset.splits else dataset
    return train_ds, val_dataset


def _prepare_out(s: TrainSettings, resuming: bool) -> Path:
    out = Path(s.out)
    if not resuming and (out / "last.pt").exists() and not s.exist_ok:
        raise ConfigError(
            f"{out} already holds a run (last.pt); continue it with --resume {out}, or choose another --out "
            "(--exist-ok overwrites)",
            field="out",
            value=str(out),
            show_value=False,
        )
    out.mkdir(parents=True, exist_ok=True)
    return out


def _resume_state(resume: str | Path, overrides: dict[str, Any]) -> tuple[dict[str, Any], TrainSettings]:
    path = Path(resume)
    path = path / "last.pt" if path.is_dir() else path
    state = read_checkpoint(path)
    for key in ("optimizer", "scheduler", "ema", "settings", "epoch"):
        if key not in state:
            raise InputError(
                f"checkpoint cannot be resumed: it lacks {key!r} (a stripped or best-only file?)",
                file=path,
                show_value=False,
            )
    saved = dict(state["settings"])
    saved.update({k: v for k, v in overrides.items() if k in RESUME_OVERRIDABLE and v is not None})
    saved["out"] = str(path.parent)
    return state, from_mapping(TrainSettings, saved, file=path)


def train(
    settings: TrainSettings,
    *,
    dataset: Dataset | None = None,
    val_dataset: Dataset | None = None,
    resume: str | Path | None = None,
    resume_overrides: dict[str, Any] | None = None,
    epoch_callback: Callable[[int, dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Train a detector; returns ``{"out", "best", "last", "best_fitness", "epochs", "history"}``.

    ``dataset``/``val_dataset`` replace ``settings.data``/``val_data`` (programmatic use, tests).
    ``resume`` (a run folder or its ``last.pt``) continues that run with its own settings
    (``resume_overrides`` may change only :data:`RESUME_OVERRIDABLE`).
    """
    clock = RunClock()  # the time limit counts from here: loading the data is part of the run
    state = None
    if resume is not None:
        state, settings = _resume_state(resume, resume_overrides or {})
    s = settings
    rt = setup_runtime(s)
    try:
        return _run(s, rt, state, dataset, val_dataset, epoch_callback, clock)
    finally:
        if rt.distributed and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def _run(s, rt, state, dataset, val_dataset, epoch_callback, clock) -> dict[str, Any]:
    train_ds, val_ds = _load_data(s, dataset, val_dataset)
    train_ds, val_ds = leave_out_undecodable(train_ds, val_ds, report=rt.is_main)
    classes = tuple(train_ds.classes)
    if state is not None and tuple(state["classes"]) != classes:
        raise InputError(
            "the data's classes differ from the checkpoint's", field="classes", value=list(classes)
        )
    out = _prepare_out(s, state is not None) if rt.is_main else Path(s.out)

    seed_everything(s.seed)
    cfg = (
        DetectorConfig.from_dict(state["model_config"])
        if state
        else config_for(s.model, len(classes), s.reg_max)
    )
    model = build_model(cfg).to(rt.device).to(memory_format=torch.channels_last)
    augmenter = make_augmenter(s.augment, classes, s.no_flip_classes)
    final_augmenter = (
        make_augmenter(s.final_augment, classes, s.no_flip_classes)
        if s.final_fraction > 0 and augmenter is not None and not augmenter.preserves_box_heights
        else augmenter
    )
    data = DetectionDataset(train_ds, s.imgsz, augmenter=augmenter, seed=s.seed)
    sampler = torch.utils.data.DistributedSampler(
        data, num_replicas=rt.world_size, rank=rt.rank, shuffle=True, seed=s.seed, drop_last=False
    )
    per_rank = max(1, s.batch // rt.world_size)
    loader = torch.utils.data.DataLoader(
        data,
        batch_size=per_rank,
        sampler=sampler,
        num_workers=s.workers,
        collate_fn=collate,
        pin_memory=rt.device.type == "cuda",
    )
    criterion = DetectionLoss(
        cfg.num_classes,
        cfg.reg_max,
        box_gain=s.box_gain,
        cls_gain=s.cls_gain,
        dfl_gain=s.dfl_gain,
        assigner=TaskAlignedAssigner(topk=s.topk),
    )
    optimizer = build_optimizer(model, s)
    total_epochs = int(state.get("total_epochs", s.epochs)) if state else s.epochs
    scheduler = build_scheduler(optimizer, s, len(loader), total_epochs)
    scaler = torch.amp.GradScaler(rt.device.type, enabled=s.amp and rt.device.type == "cuda")
    ema = ModelEMA(model, s.ema_decay, s.ema_tau)
    bn_ramp, precise_bn = BatchNormRamp(model), PreciseBN()
    start, best_fitness, history = 0, -1.0, []
    if state is not None:
        start, best_fitness = _restore(state, model, ema, optimizer, scheduler, scaler)
        history = [r for r in _read_history(out / "results.csv") if int(r["epoch"]) <= start]
        if start >= total_epochs:
            raise TrainingError(
                f"the run in {out} already finished ({total_epochs} epochs); nothing to resume"
            )
    if rt.is_main:
        _write_settings(out, s)
        print(
            f"training {cfg.num_classes} classes on {len(train_ds)} images (val {len(val_ds)}), "
            f"{unwrap(model).num_parameters() / 1e6:.2f} M parameters, {rt.device}, "
            f"world size {rt.world_size}"
        )
    if rt.distributed:
        ddp_ids = [rt.device.index] if rt.device.type == "cuda" else None
        model = nn.parallel.DistributedDataParallel(model, device_ids=ddp_ids)

    epoch = start
    while epoch < total_epochs:  # not a range: time_limit refits the run's length after every epoch
        t0 = time.perf_counter()
        sampler.set_epoch(epoch)
        data.set_epoch(epoch)
        data.augmenter = final_augmenter if in_final_phase(epoch, total_epochs, s) else augmenter
        s_now = replace(s, epochs=total_epochs)
        row = {"epoch": epoch + 1}
        row |= train_one_epoch(
            model, criterion, optimizer, scheduler, scaler, ema, bn_ramp, precise_bn, loader, epoch, rt, s_now
        )
        if rt.is_main:  # before validating and saving, so a resumed run continues from the same EMA
            precise_bn.apply(ema.module, lambda x: to_model_input(x, rt.device))
        clock.trained(time.perf_counter() - t0)
        if state is None and s.time_limit:  # a resumed run keeps the length it had
            total_epochs = _fit_to_time(s, rt, clock, epoch + 1, total_epochs, scheduler, len(loader))
        if rt.is_main and ((epoch + 1) % s.val_interval == 0 or epoch + 1 == total_epochs):
            t1 = time.perf_counter()
            row |= _validate(ema.module, val_ds, s, rt, per_rank)
            clock.validated(time.perf_counter() - t1)
        row["seconds"] = time.perf_counter() - t0
        if rt.is_main:
            fitness = row.get("val/map50_95", float("nan"))
            improved = not math.isnan(fitness) and fitness > best_fitness
            best_fitness = fitness if improved else best_fitness
            parts = (model, ema, optimizer, scheduler, scaler)
            ckpt = _checkpoint(cfg, classes, s, epoch, total_epochs, *parts, row, best_fitness)
            save_checkpoint(out / "last.pt", ckpt)
            if improved:
                save_checkpoint(out / "best.pt", ckpt)
            history.append(row)
            plot = s.plots and ((epoch + 1) % PLOT_EVERY == 0 or epoch + 1 == total_epochs)
            _write_history(out, history, plots=plot)
            _print_row(row)
        if epoch_callback is not None:
            epoch_callback(epoch, row)
        if rt.distributed:
            torch.distributed.barrier()
        epoch += 1
    return {
        "out": str(out),
        "last": str(out / "last.pt"),
        "best": str(out / "best.pt"),
        "best_fitness": best_fitness,
        "epochs": total_epochs,
        "history": history,
    }


def in_final_phase(epoch: int, total_epochs: int, s: TrainSettings) -> bool:
    """Whether 0-based ``epoch`` is among the last ``final_fraction`` of the run (at least one epoch)."""
    if s.final_fraction <= 0:
        return False
    return epoch >= total_epochs - max(1, round(s.final_fraction * total_epochs))


def _validate(
    model: nn.Module, val_ds: Dataset, s: TrainSettings, rt: Runtime, batch: int
) -> dict[str, float]:
    m = evaluate(
        model,
        val_ds,
        imgsz=s.imgsz,
        device=rt.device,
        batch=max(batch, 8),
        conf=s.conf,
        iou=s.iou,
        decode=s.decode,
        max_det=s.max_det,
        merge=s.merge,
    )["summary"]
    return {f"val/{k}": m[k] for k in VAL_COLUMNS}


# results.png every this many epochs and at the end (results.csv every epoch): drawing it costs
# 0.6 s, a fiftieth of an epoch on the ward, every one of them out of a time-limited run.
PLOT_EVERY = 10

VAL_COLUMNS = (
    "map50",
    "map50_95",
    "precision",
    "recall",
    "fp_per_image",
    "iou_median",
    "height_err_pct_median",
    "height_err_pct_p90",
)


class RunClock:
    """Seconds spent training and validating so far, for fitting a run to ``time_limit``."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.train_s, self.epochs, self.val_s, self.vals = 0.0, 0, 0.0, 0

    def trained(self, seconds: float) -> None:
        self.train_s, self.epochs = self.train_s + seconds, self.epochs + 1

    def validated(self, seconds: float) -> None:
        self.val_s, self.vals = self.val_s + seconds, self.vals + 1

    def validation_estimate(self) -> float:
        """A validation's seconds: the mean so far, or 10 % of a training epoch before the first."""
        return self.val_s / self.vals if self.vals else 0.1 * self.train_s / max(self.epochs, 1)


def _fit_to_time(
    s: TrainSettings, rt: Runtime, clock: RunClock, done: int, current: int, scheduler: Any, iters: int
) -> int:
    """After each epoch's training: as many epochs as fit ``time_limit``; the cosine ends there.

    Refitted every epoch from the mean epoch so far (training, validation, checkpoints), so a
    first epoch slowed by start-up, or other processes on the same cores, do not decide alone.
    A tenth of an epoch is kept in hand: epochs vary by a few per cent, and a limit is a limit.
    """
    spent = time.perf_counter() - clock.start + clock.validation_estimate()
    per_epoch = max(spent / max(done, 1), 1e-6)
    left = s.time_limit * 60 - spent - 0.1 * per_epoch
    fit = max(done, min(s.epochs, done + int(max(0.0, left) // per_epoch)))
    if rt.distributed:
        t = torch.tensor([fit], device=rt.device)
        torch.distributed.broadcast(t, 0)
        fit = int(t.item())
    fn = scheduler.lr_lambdas[0]
    fn.total_iters = iters * fit
    fn.warmup_iters = min(fn.warmup_iters, fn.total_iters // 2)
    if rt.is_main and fit != current:
        print(f"time_limit {s.time_limit:g} min: {fit} epochs fit (of {s.epochs}); the schedule ends there")
    return fit


def _checkpoint(cfg, classes, s, epoch, total_epochs, model, ema, optimizer, scheduler, scaler, row, best):
    return {
        "model_config": cfg.to_dict(),
        "classes": list(classes),
        "imgsz": s.imgsz,
        "settings": to_dict(s),
        "epoch": epoch,
        "total_epochs": total_epochs,
        "model": unwrap(model).state_dict(),
        "ema": ema.module.state_dict(),
        "ema_updates": ema.updates,
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "scaler": scaler.state_dict(),
        "rng": {"torch": torch.get_rng_state(), "python": list(random.getstate()[1])},
        "metrics": {k: float(v) for k, v in row.items()},
        "best_fitness": float(best),
    }


def _restore(state, model, ema, optimizer, scheduler, scaler) -> tuple[int, float]:
    model.load_state_dict(state["model"])
    ema.module.load_state_dict(state["ema"])
    ema.updates = int(state.get("ema_updates", 0))
    optimizer.load_state_dict(state["optimizer"])
    scheduler.load_state_dict(state["scheduler"])
    if state.get("scaler"):
        scaler.load_state_dict(state["scaler"])
    if "rng" in state:
        torch.set_rng_state(state["rng"]["torch"])
        random.setstate((3, tuple(state["rng"]["python"]), None))
    return int(state["epoch"]) + 1, float(state.get("best_fitness", -1.0))


def _print_row(row: dict[str, Any]) -> None:
    val = "  ".join(
        f"{k[4:]} {v:.3f}"
        for k, v in row.items()
        if k.startswith("val/") and k[4:] in ("map50", "map50_95", "height_err_pct_median", "fp_per_image")
    )
    print(f"epoch {row['epoch']}: loss {row['train/loss']:.4f}  {val}  ({row['seconds']:.1f} s)")


def _write_settings(out: Path, s: TrainSettings) -> None:
    from workbench.io_utils import atomic_write_text

    atomic_write_text(out / "settings.yaml", dump_yaml(to_dict(s)))


def _read_history(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    with open(path, encoding="utf-8", newline="") as fh:
        return [
            {k: float(v) if v not in ("", None) else float("nan") for k, v in r.items()}
            for r in csv.DictReader(fh)
        ]


def _write_history(out: Path, history: list[dict[str, Any]], *, plots: bool) -> None:
    from workbench.io_utils import atomic_open

    columns = list(dict.fromkeys(k for r in history for k in r))
    with atomic_open(out / "results.csv", "w") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, lineterminator="\n", restval="")
        w.writeheader()
        for r in history:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    if plots:
        plot_history(history, out / "results.png")


def plot_history(history: list[dict[str, Any]], path: Path) -> None:
    """One small plot per column of results.csv against the epoch."""
    from workbench.io_utils import atomic_open

    keys = [k for k in dict.fromkeys(k for r in history for k in r) if k not in ("epoch", "seconds")]
    cols = 4
    rows = max(1, math.ceil(len(keys) / cols))
    fig, axes = subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), dpi=90, squeeze=False)
    for ax, key in zip(axes.flat, keys):
        pts = [(r["epoch"], r[key]) for r in history if key in r and not math.isnan(float(r[key]))]
        if pts:
            ax.plot(*zip(*pts), marker="o", ms=3)
        ax.set_title(key, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(keys) :]:
        ax.axis("off")
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png")
