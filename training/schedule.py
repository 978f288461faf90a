"""The optimizer, the learning-rate schedule, the final augmentation phase, and the clock of ``time_limit``.

The schedule is per iteration: a linear warm-up, then a cosine down to ``lr * lr_final``. With a
``time_limit`` the run's length is only known after its first epochs, so the cosine is refitted
(:meth:`WarmupCosine.refit`) to end where the clock says the run will.
"""

from __future__ import annotations

import math
import statistics
import time

import torch
from torch import nn

from .settings import TrainSettings


def build_optimizer(model: nn.Module, s: TrainSettings) -> torch.optim.Optimizer:
    """AdamW (or SGD with Nesterov momentum); no weight decay on norms and biases."""
    decay, no_decay = [], []
    for m in model.modules():
        for name, p in m.named_parameters(recurse=False):
            (no_decay if isinstance(m, nn.BatchNorm2d) or name == "bias" else decay).append(p)
    groups = [{"params": decay, "weight_decay": s.weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    if s.optimizer == "sgd":
        return torch.optim.SGD(groups, lr=s.lr, momentum=s.momentum, nesterov=True)
    return torch.optim.AdamW(groups, lr=s.lr, betas=(s.momentum, 0.999))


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

    def refit(self, total_iters: int) -> None:
        """End the cosine at ``total_iters`` instead; the warm-up stays within the first half."""
        self.total_iters = total_iters
        self.warmup_iters = min(self.warmup_iters, total_iters // 2)


def build_scheduler(
    optimizer: torch.optim.Optimizer, s: TrainSettings, iters_per_epoch: int, epochs: int
) -> torch.optim.lr_scheduler.LambdaLR:
    """A LambdaLR over :class:`WarmupCosine` (its ``lr_lambdas[0]``), stepped once per iteration."""
    total = iters_per_epoch * epochs
    warmup = (
        min(max(round(s.warmup_epochs * iters_per_epoch), s.warmup_min_iters), total // 2)
        if s.warmup_epochs
        else 0
    )
    return torch.optim.lr_scheduler.LambdaLR(optimizer, WarmupCosine(warmup, total, s.lr_final))


def in_final_phase(epoch: int, total_epochs: int, s: TrainSettings) -> bool:
    """Whether 0-based ``epoch`` is among the last ``final_fraction`` of the run (at least one epoch)."""
    if s.final_fraction <= 0:
        return False
    return epoch >= total_epochs - max(1, round(s.final_fraction * total_epochs))


# The epochs a time-limited run's pace is read from: the median of the latest few, so one slow epoch
# (the first, with start-up; one beside another process's burst) neither ends a run nor stretches it.
RECENT_EPOCHS = 3
# The fewest iterations an epoch's latest pace is read from; shorter epochs count as they took.
TAIL_STEPS = 3


class RunClock:
    """Seconds spent so far and per epoch, for fitting a run to ``time_limit``.

    Started before the data is loaded: loading is part of the run, and the limit counts it. Each
    epoch reports its training (:meth:`trained`), its validation (:meth:`validated`) and its end
    (:meth:`epoch_ended`, after checkpoints and plots); the pace of an epoch is the median of the
    latest :data:`RECENT_EPOCHS` of each part, so the length is re-estimated after every epoch from
    the recent speed, never from the mean of a run that a slow start dragged down.
    """

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.train_times: list[float] = []
        self.val_times: list[float] = []
        self.epoch_times: list[float] = []  # whole epochs: training, validation, checkpoints, plots

    @property
    def epochs(self) -> int:
        return len(self.train_times)

    def trained(self, seconds: float, step_seconds: list[float] | None = None) -> None:
        """An epoch's training took ``seconds``; with its iterations' ``step_seconds``, the epoch is
        counted at the pace of its latest iterations (the last third), so a slow start within it, or
        another process's burst that ended before it did, does not count as its pace."""
        self.train_times.append(_latest_pace(seconds, step_seconds))

    def validated(self, seconds: float) -> None:
        self.val_times.append(seconds)

    def epoch_ended(self, seconds: float) -> None:
        self.epoch_times.append(seconds)

    def validation_estimate(self) -> float:
        """A validation's seconds: the recent median, or 10 % of a training epoch before the first."""
        if self.val_times:
            return _recent(self.val_times)
        return 0.1 * _recent(self.train_times) if self.train_times else 0.0

    def _overhead_estimate(self) -> float:
        """An epoch's seconds beside training and validation (checkpoints, plots, precise BN)."""
        n = min(len(self.epoch_times), len(self.train_times))
        if not n:
            return 0.0
        vals = dict(enumerate(self.val_times))  # an epoch without validation has none to subtract
        rest = [self.epoch_times[i] - self.train_times[i] - vals.get(i, 0.0) for i in range(n)]
        return max(0.0, _recent(rest))

    def epoch_estimate(self) -> float:
        """The seconds of one more epoch at the recent pace."""
        return max(_recent(self.train_times) + self.validation_estimate() + self._overhead_estimate(), 1e-6)

    def epochs_that_fit(self, minutes: float, done: int, most: int) -> int:
        """How many epochs (``done`` or more, ``most`` at most) end within ``minutes`` of the start.

        Called after epoch ``done``'s training: its validation and checkpoint are still to come.
        The rest of the budget is divided by :meth:`epoch_estimate`, so an epoch is added whenever
        one at the recent pace still fits; a tenth of an epoch is kept in hand (epochs vary by a few
        per cent, and a limit is a limit).
        """
        per_epoch = self.epoch_estimate()
        finishing = self.validation_estimate() + self._overhead_estimate()  # the rest of this epoch
        spent = time.perf_counter() - self.start + finishing
        left = minutes * 60 - spent - 0.1 * per_epoch
        return max(done, min(most, done + int(max(0.0, left) // per_epoch)))


def _latest_pace(seconds: float, steps: list[float] | None) -> float:
    """An epoch's seconds at the pace of its last third of iterations (at least 3 of them)."""
    if not steps or len(steps) < 3 * TAIL_STEPS:
        return seconds
    tail = steps[-max(TAIL_STEPS, len(steps) // 3) :]
    beside = max(0.0, seconds - sum(steps))  # not in any iteration: set-up, precise BN statistics
    return beside + len(steps) * sum(tail) / len(tail)


def _recent(values: list[float]) -> float:
    """The median of the latest :data:`RECENT_EPOCHS` values."""
    return statistics.median(values[-RECENT_EPOCHS:])
