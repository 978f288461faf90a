"""A run's account of itself: ``run.json`` beside ``results.csv``, and what :func:`~.train.train` returns.

How many epochs ran against how many were asked for and the time limit, the torch threads of each
epoch, the load other processes put on the cores (at the start, during every epoch, at the end), the
seconds of every epoch, and warnings in words: a run that a time limit cut short of
``TrainSettings.warn_below_epochs`` says so, and why, on the console and in ``run.json``, so that a
report built on it (``lwb demo``'s) can say it on its first lines.
"""

from __future__ import annotations

import statistics
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.core.io_utils import atomic_write_json, json_safe

from .cpuload import CpuLoad
from .settings import TrainSettings

SUMMARY_FILE = "run.json"

# Other processes' load (busy cores, on average) from which a short run blames a busy machine
BUSY_FROM = 0.5


@dataclass
class RunRecord:
    """What the loop records epoch by epoch, for the summary."""

    cpus: int
    load_start: CpuLoad | None
    epoch_seconds: list[float] = field(default_factory=list)
    epoch_threads: list[int] = field(default_factory=list)
    epoch_busy: list[float] = field(default_factory=list)  # others' busy cores during each epoch

    def add(self, seconds: float, threads: int, busy: float | None) -> None:
        self.epoch_seconds.append(round(seconds, 2))
        self.epoch_threads.append(threads)
        if busy is not None:
            self.epoch_busy.append(round(busy, 2))


def run_summary(
    s: TrainSettings, rec: RunRecord, *, epochs_done: int, seconds: float, load_end: CpuLoad | None
) -> dict[str, Any]:
    """The summary's fields (see the module docstring); ``warnings`` is a list of sentences."""
    load_seen = {
        "cpus": rec.cpus,
        "start": rec.load_start.to_dict() if rec.load_start else None,
        "end": load_end.to_dict() if load_end else None,
        "busy_cores_per_epoch": rec.epoch_busy,
        "busy_cores_median": round(statistics.median(rec.epoch_busy), 2) if rec.epoch_busy else None,
    }
    summary = {
        "epochs_done": epochs_done,
        "epochs_planned": s.epochs,
        "warn_below_epochs": s.warn_below_epochs,
        "time_limit": s.time_limit,
        "seconds": round(seconds, 1),
        "threads": rec.epoch_threads[0] if rec.epoch_threads else None,
        "threads_per_epoch": rec.epoch_threads,
        "load_seen": load_seen,
        "epoch_seconds": rec.epoch_seconds,
    }
    summary["warnings"] = run_warnings(s, rec, epochs_done, load_end)
    return summary


def run_warnings(s: TrainSettings, rec: RunRecord, epochs_done: int, load_end: CpuLoad | None) -> list[str]:
    """Sentences for what a reader of the run's figures must know: too few epochs, and why."""
    out = []
    floor = min(s.warn_below_epochs, s.epochs)  # a run asked for fewer epochs got what it asked for
    if s.warn_below_epochs and epochs_done < floor:
        budget = f"the {s.time_limit:g}-minute budget" if s.time_limit else "this run"
        out.append(
            f"only {epochs_done} epoch{'s' if epochs_done != 1 else ''} fit in {budget} "
            f"(fewer than {floor}; {_why(rec, load_end)}); "
            "accuracy will be below what a full run reaches"
        )
    if rec.load_start is not None and rec.load_start.busy_cores >= BUSY_FROM:
        out.append(
            f"other processes kept {rec.load_start.busy_cores:.1f} of {rec.cpus} cores busy at the "
            f"start (load {rec.load_start.loadavg:.1f}): training used "
            f"{rec.epoch_threads[0] if rec.epoch_threads else '?'} thread(s)"
        )
    return out


def _why(rec: RunRecord, load_end: CpuLoad | None) -> str:
    """The load behind a short run, in words."""
    busy = statistics.median(rec.epoch_busy) if rec.epoch_busy else None
    if busy is None and rec.load_start is not None:
        busy = rec.load_start.busy_cores
    per_epoch = statistics.median(rec.epoch_seconds) if rec.epoch_seconds else 0.0
    pace = f"{per_epoch:.0f} s an epoch"
    loadavg = load_end.loadavg if load_end else rec.load_start.loadavg if rec.load_start else None
    load = f", load {loadavg:.1f}" if loadavg is not None else ""
    if busy is not None and busy >= BUSY_FROM:
        return f"{pace}; the machine was busy: other processes used {busy:.1f} of {rec.cpus} cores{load}"
    return f"{pace} on {rec.cpus} core{'s' if rec.cpus != 1 else ''}{load}: this CPU is slow for it"


def write_summary(out: Path, summary: dict[str, Any], *, echo: bool = True) -> None:
    """``run.json`` in ``out``; with ``echo``, each warning as a ``warning:`` line on stderr."""
    atomic_write_json(out / SUMMARY_FILE, json_safe(summary))
    if echo:
        for w in summary["warnings"]:
            print(f"warning: {w}", file=sys.stderr)
