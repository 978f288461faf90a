"""The optimizer, the learning-rate schedule, the final augmentation phase, and the clock of ``time_limit``.

The schedule is per iteration: a linear warm-up, then a cosine down to ``lr * lr_final``. With a
``time_limit`` the run's length is only known after its first epochs, so the cosine is refitted
(:meth:`WarmupCosine.refit`) to end where the clock says the run will.
"""

from __future__ import annotations

import math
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


class RunClock:
    """Seconds spent training and validating so far, for fitting a run to ``time_limit``.

    Started before the data is loaded: loading is part of the run, and the limit counts it.
    """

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

    def epochs_that_fit(self, minutes: float, done: int, most: int) -> int:
        """How many epochs (``done`` or more, ``most`` at most) end within ``minutes`` of the start.

        From the mean epoch so far (training, validation, checkpoints), so a first epoch slowed by
        start-up, or other processes on the same cores, do not decide alone. A tenth of an epoch is
        kept in hand: epochs vary by a few per cent, and a limit is a limit.
        """
        spent = time.perf_counter() - self.start + self.validation_estimate()
        per_epoch = max(spent / max(done, 1), 1e-6)
        left = minutes * 60 - spent - 0.1 * per_epoch
        return max(done, min(most, done + int(max(0.0, left) // per_epoch)))
