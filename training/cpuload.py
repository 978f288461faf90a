"""Other processes' use of the cores a run may use, and the torch threads that leave them room.

A torch thread that waits for a descheduled sibling at every convolution's barrier stalls the whole
step: on a busy machine two threads train slower than one, and several other processes on the cores
make a step many times slower (benchmarks/RESULTS.md has the figures). So a run takes only the cores
nobody else is using.

Other processes' use is the busy time of the usable cores in ``/proc/stat`` (summed over the CPUs
of this process's affinity mask) less this process's own CPU time and its children's (data-loader
workers), over a short interval; where ``/proc/stat`` cannot be read, the 1-minute load average.
"""

from __future__ import annotations

import math
import os
import resource
import time
from dataclasses import dataclass
from pathlib import Path

# /proc/stat columns that are busy time: user, nice, system, irq, softirq, steal (not idle, iowait)
_BUSY_COLUMNS = (0, 1, 2, 5, 6, 7)


@dataclass(frozen=True)
class CpuCounters:
    """CPU counters at one instant: busy seconds of the affinity mask's cores (all processes), this
    process's CPU seconds (its children's included), and the wall clock."""

    busy: float
    own: float
    at: float


@dataclass(frozen=True)
class CpuLoad:
    """What other processes used: ``busy_cores`` (cores kept busy, on average, over the interval),
    the 1-minute ``loadavg`` and ``method`` (``"proc_stat"`` or ``"loadavg"``)."""

    busy_cores: float
    loadavg: float
    method: str

    def to_dict(self) -> dict[str, float | str]:
        return {
            "busy_cores": round(self.busy_cores, 2),
            "loadavg": round(self.loadavg, 2),
            "method": self.method,
        }


def read_counters() -> CpuCounters | None:
    """The counters now, or None where ``/proc/stat`` cannot be read (not Linux, a sandbox)."""
    try:
        cpus = {f"cpu{i}" for i in os.sched_getaffinity(0)}
        lines = Path("/proc/stat").read_text(encoding="ascii").splitlines()
        ticks = os.sysconf("SC_CLK_TCK")
    except (AttributeError, OSError, ValueError):
        return None
    busy = 0
    for line in lines:
        parts = line.split()
        if parts and parts[0] in cpus:
            busy += sum(int(parts[1 + c]) for c in _BUSY_COLUMNS if 1 + c < len(parts))
    return CpuCounters(busy / ticks, own_cpu_seconds(), time.perf_counter())


def own_cpu_seconds() -> float:
    """CPU seconds of this process's threads, of its children that ended, and of those still running
    (data-loader workers), so that a run never counts its own workers as someone else's load."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = time.process_time() + children.ru_utime + children.ru_stime
    ticks = os.sysconf("SC_CLK_TCK")
    for pid in _live_children():
        try:  # utime and stime are fields 14 and 15, counted after the command's closing parenthesis
            fields = Path(f"/proc/{pid}/stat").read_text(encoding="ascii").rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / ticks
        except (OSError, ValueError, IndexError):
            continue  # it ended meanwhile: its time moves to RUSAGE_CHILDREN
    return total


def _live_children() -> list[str]:
    pids: list[str] = []
    try:
        for task in Path("/proc/self/task").iterdir():
            pids += (task / "children").read_text(encoding="ascii").split()
    except OSError:
        pass
    return pids


def others_between(a: CpuCounters, b: CpuCounters) -> float:
    """Cores other processes kept busy, on average, between ``a`` and ``b`` (never below 0)."""
    wall = b.at - a.at
    if wall <= 0:
        return 0.0
    return max(0.0, ((b.busy - a.busy) - (b.own - a.own)) / wall)


def measure_load(seconds: float = 0.4) -> CpuLoad:
    """Other processes' use of the usable cores over ``seconds`` (this process idle meanwhile)."""
    avg = loadavg()
    a = read_counters()
    if a is None:
        return CpuLoad(avg, avg, "loadavg")
    time.sleep(seconds)
    b = read_counters()
    return CpuLoad(others_between(a, b), avg, "proc_stat") if b else CpuLoad(avg, avg, "loadavg")


def loadavg() -> float:
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return 0.0


def free_threads(cpus: int, busy_cores: float) -> int:
    """Threads for ``cpus`` usable cores of which others keep ``busy_cores`` busy: at least 1.

    Half a busy core counts as a busy core: with it, 2 threads are no faster than 1, and above it
    slower (benchmarks/RESULTS.md).
    """
    return max(1, cpus - math.floor(busy_cores + 0.5))


class CpuWatch:
    """Other processes' use of the cores since the last :meth:`lap` (the first lap: since creation).

    Read from counters at each lap, so watching an epoch costs no waiting: it is the load an epoch
    ran beside, from which the next epoch's threads are chosen.
    """

    def __init__(self) -> None:
        self.last = read_counters()

    def lap(self) -> float | None:
        """Cores others kept busy since the last lap, or None without ``/proc/stat``."""
        now = read_counters()
        busy = others_between(self.last, now) if self.last and now else None
        self.last = now
        return busy
