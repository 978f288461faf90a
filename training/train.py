"""The training loop, after torchvision's detection references: :func:`train_one_epoch` and
``evaluate`` (:mod:`.evaluate`) composed by one :func:`train`, which builds a run then loops over it.

* AdamW (or SGD), no weight decay on norms and biases; per-iteration linear warm-up, then cosine.
* An exponential moving average (EMA) of the weights; validation, ``best.pt`` and export use it.
* Gradient clipping; a non-finite loss stops the run with a message that says where.
* Seeded everything: model init, the sampler (seed + epoch) and each sample's augmentation
  (seed, epoch, index). With ``workers=0`` on the CPU an interrupted and resumed run ends with the
  same weights as an uninterrupted one.
* The last ``final_fraction`` of the epochs train with ``final_augment`` (a preset that keeps box
  heights) when ``augment`` rescales: the box edges settle at the images' own scale.
* Mixed precision (``amp``): float16 on CUDA, bfloat16 on CPUs with native bfloat16 (AVX512-BF16,
  AMX); see :func:`.runtime.autocast_dtype`.
* Several processes (``torchrun``): DistributedDataParallel
  (gloo on the CPU, NCCL on GPUs), a distributed sampler, ``batch`` split across processes, and
  rank 0 alone evaluating and writing files.
* Outputs under ``out``: ``last.pt``, ``best.pt`` (by mAP50-95), ``results.csv`` (one row per
  epoch), ``results.png`` (every ``PLOT_EVERY`` epochs and at the end), ``settings.yaml``,
  ``run.json`` (:mod:`.summary`: epochs done and planned, threads, the load seen, each epoch's
  seconds, warnings such as a time limit that fit fewer than ``warn_below_epochs`` epochs).
* Threads (``threads`` 0): the cores other processes leave free, at the start and after every
  epoch (:mod:`.cpuload`); ``time_limit``: re-estimated after every epoch (:class:`.schedule.RunClock`).

The parts: :mod:`.runtime` (threads, device, processes, precision), :mod:`.state` (the
:class:`~.state.TrainState` the loop threads through and checkpoints), :mod:`.averages` (EMA and
BatchNorm statistics), :mod:`.schedule` (optimizer, LR schedule, the ``time_limit`` clock),
:mod:`.data` (datasets and loader), :mod:`.history` (``results.csv`` / ``.png``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from workbench.core.annotations import Dataset
from workbench.core.errors import ConfigError, InputError, WorkbenchError
from workbench.core.output_folders import check_not_another_output

from .checkpoint import save_checkpoint
from .cpuload import CpuLoad, CpuWatch, free_threads, loadavg
from .data import TrainData, leave_out_undecodable, training_datasets
from .evaluate import evaluate
from .finetune import load_pretrained
from .history import print_row, read_history, write_history, write_settings
from .model import DetectorConfig, build_model, config_for
from .runtime import (
    Runtime,
    autocast_dtype,
    seed_everything,
    setup_runtime,
    to_model_input,
    unwrap,
    usable_cpus,
)
from .schedule import RunClock
from .settings import TrainSettings
from .state import RESUME_OVERRIDABLE, TrainState, read_resume
from .summary import RunRecord, run_summary, write_summary
from .thresholds import fit_run_thresholds

__all__ = ["RESUME_OVERRIDABLE", "VAL_COLUMNS", "TrainingError", "train", "train_one_epoch"]

# The validation metrics results.csv records (as val/<name>); mAP50-95 also picks best.pt.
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


class TrainingError(WorkbenchError):
    """A run that cannot go on (a non-finite loss, a resumed run that is already finished)."""


@dataclass
class Run:
    """The parts of a run that stay put from epoch to epoch (what changes is in :class:`TrainState`)."""

    s: TrainSettings
    rt: Runtime
    out: Path
    data: TrainData
    clock: RunClock
    fit_to_time: bool  # refit the length to time_limit after each epoch (a resumed run keeps its own)
    record: RunRecord  # per epoch: seconds, threads, other processes' load (for run.json)
    watch: CpuWatch  # other processes' load during each epoch

    @property
    def adapts_threads(self) -> bool:
        """Whether the threads follow the free cores epoch by epoch: ``threads`` 0, one process on a CPU."""
        return not self.s.threads and self.rt.device.type == "cpu" and not self.rt.distributed


def train(
    settings: TrainSettings,
    *,
    dataset: Dataset | None = None,
    val_dataset: Dataset | None = None,
    resume: str | Path | None = None,
    resume_overrides: dict[str, Any] | None = None,
    epoch_callback: Callable[[int, dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Train a detector; returns ``{"out", "best", "last", "best_fitness", "epochs", "history"}`` and
    the fields of ``run.json`` (:func:`.summary.run_summary`: ``epochs_done``, ``epochs_planned``,
    ``warn_below_epochs``, ``time_limit``, ``seconds``, ``threads``, ``threads_per_epoch``,
    ``load_seen``, ``epoch_seconds``, ``warnings``).

    ``dataset``/``val_dataset`` replace ``settings.data``/``val_data`` (programmatic use, tests).
    ``resume`` (a run folder or its ``last.pt``) continues that run with its own settings
    (``resume_overrides`` may change only :data:`RESUME_OVERRIDABLE`). ``epoch_callback(epoch,
    row)`` is called after every epoch, on every process.
    """
    clock = RunClock()  # the time limit counts from here: loading the data is part of the run
    ckpt = None
    if resume is not None:
        ckpt, settings = read_resume(resume, resume_overrides or {})
    rt = setup_runtime(settings)
    try:
        run, state = build(settings, rt, clock, ckpt, dataset, val_dataset)
        return run_epochs(run, state, epoch_callback)
    finally:
        rt.close()


# --------------------------------------------------------------------------------------------
# Build: data, folder and state, fresh or resumed
# --------------------------------------------------------------------------------------------


def build(
    s: TrainSettings,
    rt: Runtime,
    clock: RunClock,
    ckpt: dict[str, Any] | None,
    dataset: Dataset | None,
    val_dataset: Dataset | None,
) -> tuple[Run, TrainState]:
    """A run and its state: fresh from ``s`` (from ``s.weights`` when given), or where ``ckpt`` (the
    checkpoint resumed) ended."""
    if s.weights and ckpt is None and not Path(s.weights).is_file():  # before the data is read
        raise InputError("checkpoint file not found", file=s.weights, field="weights", show_value=False)
    train_ds, val_ds = training_datasets(s, dataset, val_dataset)
    train_ds, val_ds = leave_out_undecodable(train_ds, val_ds, report=rt.is_main)
    classes = tuple(train_ds.classes)
    if ckpt is not None and tuple(ckpt["classes"]) != classes:
        raise InputError(
            "the data's classes differ from the checkpoint's", field="classes", value=list(classes)
        )
    out = _prepare_out(s, ckpt is not None) if rt.is_main else Path(s.out)
    seed_everything(s.seed)  # before the model: its initial weights come from the seed
    cfg = (
        DetectorConfig.from_dict(ckpt["model_config"])
        if ckpt
        else config_for(s.model, len(classes), s.reg_max, s.strides)
    )
    model = build_model(cfg)
    if s.weights and ckpt is None:
        notes = load_pretrained(model, s.weights, classes)
        if rt.is_main:
            print("\n".join(notes))
    model = model.to(rt.device).to(memory_format=torch.channels_last)
    data = TrainData.create(train_ds, val_ds, s, rt)
    total_epochs = int(ckpt.get("total_epochs", s.epochs)) if ckpt else s.epochs
    state = TrainState.create(model, classes, s, rt.device, len(data.loader), total_epochs)
    if ckpt is not None:
        _resume(state, ckpt, out)
    if rt.is_main:
        write_settings(out, s)
        print(
            f"training {cfg.num_classes} classes on {len(train_ds)} images (val {len(val_ds)}), "
            f"{model.num_parameters() / 1e6:.2f} M parameters, {rt.device}, world size {rt.world_size}"
            + _threads_note(rt)
        )
    state.model = rt.wrap(model)  # after the EMA copied it and the checkpoint filled it
    record = RunRecord(usable_cpus(), rt.load)
    fit = ckpt is None and s.time_limit > 0
    return Run(s, rt, out, data, clock, fit, record, CpuWatch()), state


def _threads_note(rt: Runtime) -> str:
    if rt.device.type != "cpu":
        return ""
    seen = "" if rt.load is None else f" (other processes: {rt.load.busy_cores:.1f} busy cores)"
    return f", {torch.get_num_threads()} threads on {usable_cpus()} cores{seen}"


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
    if out.exists() and not out.is_dir():
        raise InputError("output must be a folder (the run's); it is an existing file", file=out, field="out",
                         show_value=False)
    check_not_another_output(out, "train")  # a run folder is written in place: never into another's output
    out.mkdir(parents=True, exist_ok=True)
    return out


def _resume(state: TrainState, ckpt: dict[str, Any], out: Path) -> None:
    state.restore(ckpt)
    state.history = read_history(out / "results.csv", upto=state.epoch)
    if state.epoch >= state.total_epochs:
        raise TrainingError(
            f"the run in {out} already finished ({state.total_epochs} epochs); nothing to resume"
        )


# --------------------------------------------------------------------------------------------
# Loop: train, validate, save, one epoch after another
# --------------------------------------------------------------------------------------------


def run_epochs(
    run: Run, st: TrainState, epoch_callback: Callable[[int, dict[str, Any]], None] | None = None
) -> dict[str, Any]:
    """Train ``st`` from its epoch to the end of the run; returns what :func:`train` does."""
    s, rt = run.s, run.rt
    while st.epoch < st.total_epochs:  # not a range: time_limit refits the run's length after every epoch
        t0 = time.perf_counter()
        threads = torch.get_num_threads()
        run.data.set_epoch(st.epoch, st.total_epochs, s)
        row: dict[str, Any] = {"epoch": st.epoch + 1}
        steps: list[float] = []
        row |= train_one_epoch(st, run.data.loader, rt, s, step_seconds=steps)
        if rt.is_main:  # before validating and saving, so a resumed run continues from the same EMA
            st.precise_bn.apply(st.ema.module, lambda x: to_model_input(x, rt.device))
        run.clock.trained(time.perf_counter() - t0, steps)
        if run.fit_to_time:
            _fit_to_time(run, st)
        if rt.is_main and ((st.epoch + 1) % s.val_interval == 0 or st.epoch + 1 == st.total_epochs):
            t1 = time.perf_counter()
            row |= _validate(run, st.ema.module)
            run.clock.validated(time.perf_counter() - t1)
        row["seconds"] = time.perf_counter() - t0
        if rt.is_main:
            _save(run, st, row)
        if epoch_callback is not None:
            epoch_callback(st.epoch, row)
        rt.barrier()
        _epoch_ended(run, time.perf_counter() - t0, threads, last=st.epoch + 1 >= st.total_epochs)
        st.epoch += 1
    out = run.out
    if rt.is_main:  # per-class score thresholds at the target precision, into best.pt
        print(fit_run_thresholds(out / "best.pt", run.data.val, s.target_precision, device=rt.device,
                                 batch=max(run.data.loader.batch_size, 8)))
    rt.barrier()  # every process returns once best.pt holds them
    summary = _summary(run, st)
    return {
        "out": str(out),
        "last": str(out / "last.pt"),
        "best": str(out / "best.pt"),
        "best_fitness": st.best_fitness,
        "epochs": st.total_epochs,
        "history": st.history,
    } | summary


def train_one_epoch(
    st: TrainState,
    loader: torch.utils.data.DataLoader,
    rt: Runtime,
    s: TrainSettings,
    *,
    step_seconds: list[float] | None = None,
) -> dict[str, float]:
    """One pass over ``loader`` (epoch ``st.epoch``); returns the mean loss terms and the last LR.

    ``step_seconds``, when given, receives each iteration's seconds (loading its batch included):
    the clock reads the epoch's latest pace from them.
    """
    from tqdm import tqdm

    st.model.train()
    amp_dtype = autocast_dtype(s, rt.device)
    sums = {"loss": 0.0, "box": 0.0, "cls": 0.0, "dfl": 0.0}
    n = 0
    desc = f"epoch {st.epoch + 1}/{st.total_epochs}"
    bar = tqdm(loader, desc=desc, unit="batch", disable=not rt.is_main, leave=True)
    tick = time.perf_counter()
    for i, (images, targets) in enumerate(bar):
        st.precise_bn.add(images)
        images = to_model_input(images, rt.device)
        targets = {k: v.to(rt.device, non_blocking=True) for k, v in targets.items()}
        st.bn_ramp.step(st.scheduler.last_epoch)  # the scheduler counts the run's steps (also after a resume)
        with torch.autocast(rt.amp_device, dtype=amp_dtype or torch.float32, enabled=amp_dtype is not None):
            raw = st.model(images)
        loss, parts = st.criterion(raw, targets, s.imgsz)  # in float32: outside autocast
        if not torch.isfinite(loss):
            raise TrainingError(
                f"loss is not finite ({float(loss.detach())}) at epoch {st.epoch + 1}, iteration {i + 1} "
                f"(box={parts['box']:.4g}, cls={parts['cls']:.4g}, dfl={parts['dfl']:.4g}); "
                f"lower the learning rate (lr={s.lr}) or check the data for broken boxes (`lwb validate`)"
            )
        _step(st, loss, s.grad_clip)
        n += 1
        sums["loss"] += float(loss.detach())
        for k, v in parts.items():
            sums[k] += v
        lr = {"lr": f"{st.scheduler.get_last_lr()[0]:.2e}"}
        bar.set_postfix({k: f"{v / n:.3f}" for k, v in sums.items()} | lr)
        if step_seconds is not None:
            step_seconds.append(time.perf_counter() - tick)
            tick = time.perf_counter()
    means = {f"train/{k}": v / max(n, 1) for k, v in sums.items()}
    return means | {"lr": st.scheduler.get_last_lr()[0]}


def _step(st: TrainState, loss: torch.Tensor, grad_clip: float) -> None:
    """One iteration's update: backward, clipping, optimizer and LR step, then the EMA follows."""
    st.optimizer.zero_grad(set_to_none=True)
    st.scaler.scale(loss).backward()
    if grad_clip:
        st.scaler.unscale_(st.optimizer)  # clip the true gradients, not float16's scaled ones
        nn.utils.clip_grad_norm_(st.model.parameters(), grad_clip)
    st.scaler.step(st.optimizer)
    st.scaler.update()
    st.scheduler.step()
    st.ema.update(unwrap(st.model))


def _fit_to_time(run: Run, st: TrainState) -> None:
    """After each epoch's training: as many epochs as fit ``time_limit``; the cosine ends there."""
    s = run.s
    fit = run.clock.epochs_that_fit(s.time_limit, st.epoch + 1, s.epochs)
    fit = run.rt.broadcast_int(fit)  # rank 0's clock decides, so every process stops at the same epoch
    st.schedule.refit(len(run.data.loader) * fit)
    if run.rt.is_main and fit != st.total_epochs:
        print(f"time_limit {s.time_limit:g} min: {fit} epochs fit (of {s.epochs}); the schedule ends there")
    st.total_epochs = fit


def _validate(run: Run, model: nn.Module) -> dict[str, float]:
    """The EMA model's metrics on the validation set, as ``val/<name>`` columns."""
    s = run.s
    m = evaluate(
        model, run.data.val, s, device=run.rt.device, batch=max(run.data.loader.batch_size, 8)
    )["summary"]
    return {f"val/{k}": m[k] for k in VAL_COLUMNS}


def _save(run: Run, st: TrainState, row: dict[str, Any]) -> None:
    """Rank 0 after each epoch: ``last.pt``, ``best.pt`` when mAP50-95 improved, results, the epoch line."""
    fitness = row.get("val/map50_95", float("nan"))
    improved = not math.isnan(fitness) and fitness > st.best_fitness
    st.best_fitness = fitness if improved else st.best_fitness
    ckpt = st.checkpoint(run.s, row)
    save_checkpoint(run.out / "last.pt", ckpt)
    if improved:
        save_checkpoint(run.out / "best.pt", ckpt)
    st.history.append(row)
    write_history(run.out, st.history, last=st.epoch + 1 == st.total_epochs, plots=run.s.plots)
    print_row(row)


def _epoch_ended(run: Run, seconds: float, threads: int, *, last: bool) -> None:
    """Record the epoch; with automatic threads, take the cores other processes left free during it."""
    run.clock.epoch_ended(seconds)
    busy = run.watch.lap()
    run.record.add(seconds, threads, busy)
    if busy is None or last or not run.adapts_threads:
        return
    want = free_threads(usable_cpus(), busy)
    if want != torch.get_num_threads():
        if run.rt.is_main:
            print(
                f"threads {torch.get_num_threads()} -> {want}: other processes used {busy:.1f} of "
                f"{usable_cpus()} cores during the epoch"
            )
        torch.set_num_threads(want)


def _summary(run: Run, st: TrainState) -> dict[str, Any]:
    """The run's summary (:mod:`.summary`); rank 0 writes ``run.json`` and prints its warnings."""
    rec = run.record
    end = CpuLoad(rec.epoch_busy[-1], loadavg(), "proc_stat") if rec.epoch_busy else None
    seconds = time.perf_counter() - run.clock.start
    summary = run_summary(run.s, rec, epochs_done=st.epoch, seconds=seconds, load_end=end)
    if run.rt.is_main:
        write_summary(run.out, summary)
    return summary
