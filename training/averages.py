"""The running averages a run keeps beside its weights: the EMA of the weights and BatchNorm's statistics.

Validation, ``best.pt`` and export use the EMA; both BatchNorm helpers exist because the EMA model
is evaluated early in short runs, when the modules' own running statistics are still far off.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from copy import deepcopy

import torch
from torch import nn

NORMS = (nn.BatchNorm2d, nn.SyncBatchNorm)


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


class BatchNormRamp:
    """BatchNorm running statistics as a cumulative average at first, then the modules' own EMA.

    The running statistics start at mean 0 and variance 1, far from the real ones (the stem's
    output variance is about 0.003), and with the usual momentum of 0.03 that start still weighs
    ``0.97^n``: after the steps of a short run the running variance is still many times the batch
    variance, and the evaluation-mode model gives every image the same scores while the very same
    weights, with recomputed statistics, detect (benchmarks/RESULTS.md). With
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
    that those averages no longer fit them, and an early evaluation-mode model scores far below the
    same weights with statistics recomputed from a few batches (benchmarks/RESULTS.md). The last
    batches of each epoch are kept (uint8, about 5 MB per 16 images at 320) and run through the model in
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
