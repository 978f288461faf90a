"""Where a run executes: threads, denormals, the device, the process group, mixed precision.

Everything here is set when a run starts (:func:`setup_runtime`), never at import: a caller (the
demo pipeline, a notebook) may have set threads or a device before, and importing must not undo it.
"""

from __future__ import annotations

import os
import random
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from workbench.core.errors import ConfigError

from .cpuload import CpuLoad, free_threads, measure_load
from .model import Detector
from .settings import TrainSettings


@dataclass(frozen=True)
class Runtime:
    """The device and this process's place among those ``torchrun`` started (one process: rank 0 of 1)."""

    device: torch.device
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    # what the threads were chosen from: other processes' use of the cores when the run started
    # (None: ``threads`` was set, or the run is on a GPU)
    load: CpuLoad | None = None

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        """Rank 0 alone evaluates, prints and writes files."""
        return self.rank == 0

    @property
    def amp_device(self) -> str:
        return self.device.type

    def wrap(self, model: nn.Module) -> nn.Module:
        """``model`` in DistributedDataParallel when several processes train, else as it is."""
        if not self.distributed:
            return model
        ids = [self.device.index] if self.device.type == "cuda" else None
        return nn.parallel.DistributedDataParallel(model, device_ids=ids)

    def broadcast_int(self, value: int) -> int:
        """Rank 0's ``value`` on every rank: decisions from one clock keep the processes in step."""
        if not self.distributed:
            return value
        t = torch.tensor([value], device=self.device)
        torch.distributed.broadcast(t, 0)
        return int(t.item())

    def barrier(self) -> None:
        if self.distributed:
            torch.distributed.barrier()

    def close(self) -> None:
        if self.distributed and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def setup_runtime(settings: TrainSettings) -> Runtime:
    """Threads, denormals, the device, and the process group when launched by ``torchrun``."""
    # Denormal floats take a slow path on x86; a small detector's weights and gradients hit it often
    # (training is many times slower without this: benchmarks/RESULTS.md).
    torch.set_flush_denormal(True)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank, local_rank = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    local_world = int(os.environ.get("LOCAL_WORLD_SIZE", str(world)))
    device = _device(settings.device, world, local_rank)
    load = None if settings.threads or device.type != "cpu" else measure_load()
    torch.set_num_threads(settings.threads or auto_threads(load, local_world))
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return Runtime(device, rank, world, local_rank, load)


def auto_threads(load: CpuLoad | None, local_world: int = 1) -> int:
    """Torch threads per process when ``threads`` is 0: the usable cores that other processes
    (``load``; None: none measured) leave free, shared among the ``local_world`` local processes."""
    cpus = usable_cpus()
    free = free_threads(cpus, load.busy_cores) if load is not None else cpus
    return max(1, free // max(local_world, 1))


def _device(want: str, world: int, local_rank: int) -> torch.device:
    """``auto``, ``cpu``, ``cuda`` or ``cuda:N`` -> a device; ``cuda`` under torchrun: one GPU per process."""
    if want == "auto":
        want = "cuda" if torch.cuda.is_available() else "cpu"
    if not want.startswith("cuda"):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise ConfigError(
            "device is 'cuda' but no CUDA device is available (use --device cpu or auto)",
            field="device",
            value=want,
            show_value=False,
        )
    device = torch.device(f"cuda:{local_rank}" if want == "cuda" and world > 1 else want)
    torch.cuda.set_device(device)
    return device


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


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def autocast_dtype(settings: TrainSettings, device: torch.device) -> torch.dtype | None:
    """The reduced precision the forward pass runs in, or ``None`` for float32.

    CUDA: float16 (with a gradient scaler). CPU: bfloat16, but only where the cores compute it
    natively (AVX512-BF16 or AMX); elsewhere oneDNN emulates it and it is slower than float32.
    ``benchmarks/train_synthetic.py`` against ``--set amp=false`` measures the difference on a
    machine (its images/s column). The loss always runs in float32, and the weights, the EMA,
    validation and export stay float32.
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


def to_model_input(images: torch.Tensor, device: torch.device) -> torch.Tensor:
    """uint8 ``(B, 3, S, S)`` -> float in ``[0, 1]``, channels-last, on ``device``."""
    images = images.to(device, non_blocking=True).float().div_(255)
    return images.contiguous(memory_format=torch.channels_last)


def unwrap(model: nn.Module) -> Detector:
    """The detector inside a DistributedDataParallel wrapper (checkpoints save it unwrapped)."""
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model
