"""What the demo says about its own run: the training run's health, warnings when the figures fall below
what the demo expects, and the figures of the training look beside a held-out look.

Nothing here trains or measures: :func:`training_run` reads what ``train()`` returned, :func:`look_figures`
reads what the report measured, and :func:`demo_warnings` turns both into the lines the console and the
report print first. Torch-free, so the report side imports it freely.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from workbench.core.config import require


@dataclass(frozen=True)
class Expectations:
    """What the demo expects of its run; a figure short of it is said first, with the likely reason.

    Parameters
    ----------
    min_epochs : int
        The fewest epochs a detector worth its figures trains for in the demo; fewer means the time
        budget met a slower or busier machine than it was sized for.
    max_position_error : float or None
        The most median position error (m, primary solver, detector boxes); None: no goal (quick run).
    min_localized : float or None
        The least share of the evaluation images localized (0..1); None: no goal.
    held_out : (float, float) or None
        The held-out look's most median position error (m) and least share localized; None: no goal.
    """

    min_epochs: int
    max_position_error: float | None = None
    min_localized: float | None = None
    held_out: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        require(self.min_epochs >= 1, "min_epochs", "be at least 1", self.min_epochs)


@dataclass(frozen=True)
class TrainingRun:
    """How a time-limited training run went, from ``train()``'s result."""

    minutes: float
    epochs_done: int
    epochs_planned: int
    threads: int | None = None
    load_seen: str | None = None
    epoch_seconds: tuple[float, ...] = ()
    warnings: tuple[str, ...] = ()
    warn_below_epochs: int | None = None  # the floor train() warned below itself (None: none)

    def why(self) -> str:
        """The circumstances, for a warning: epochs fit, seconds per epoch, threads, load seen."""
        parts = [f"{self.epochs_done} epochs fit in the {self.minutes:g}-minute budget"]
        if self.epoch_seconds:
            parts.append(f"{sum(self.epoch_seconds) / len(self.epoch_seconds):.0f} s per epoch")
        if self.threads:
            parts.append(f"{self.threads} torch threads")
        if self.load_seen:
            parts.append(self.load_seen)
        return ", ".join(parts)


def _load_text(value: Any) -> str | None:
    """The load a run saw, in words: train()'s ``load_seen`` (a dict: ``cpus``, ``busy_cores_median``,
    ``start``/``end`` with ``loadavg``), or a plain number or triple."""
    if value is None:
        return None
    if isinstance(value, Mapping):
        parts = []
        busy, cpus = value.get("busy_cores_median"), value.get("cpus")
        if busy is not None:
            parts.append(f"other processes kept {busy:.1f} of {cpus or '?'} cores busy")
        loads = [(value.get(k) or {}).get("loadavg") for k in ("start", "end")]
        if any(v is not None for v in loads):
            parts.append("load average " + " -> ".join("?" if v is None else f"{v:.2f}" for v in loads))
        return ", ".join(parts) or None
    if isinstance(value, (int, float)):
        return f"load average {value:.2f}"
    if isinstance(value, Sequence) and not isinstance(value, str):
        return "load average " + " ".join(
            f"{v:.2f}" if isinstance(v, (int, float)) else str(v) for v in value
        )
    return str(value)


def training_run(result: Mapping[str, Any], minutes: float) -> TrainingRun:
    """A :class:`TrainingRun` from ``train()``'s result (``epochs_done``, ``epochs_planned``, ``threads``,
    ``load_seen``, ``epoch_seconds``, ``warnings``, ``warn_below_epochs``), else from the run folder's
    ``run.json``; older results without those fields fall back on the epoch history."""
    if "epochs_done" not in result and result.get("out"):
        path = Path(result["out"]) / "run.json"
        if path.is_file():
            result = {**json.loads(path.read_text(encoding="utf-8")), **result}
    history = result.get("history") or []
    seconds = result.get("epoch_seconds")
    if seconds is None:
        seconds = [r["seconds"] for r in history if "seconds" in r]
    done = result.get("epochs_done")
    return TrainingRun(
        minutes=minutes,
        epochs_done=int(done if done is not None else (len(history) or result.get("epochs", 0))),
        epochs_planned=int(result.get("epochs_planned", result.get("epochs", 0))),
        threads=result.get("threads"),
        load_seen=_load_text(result.get("load_seen")),
        epoch_seconds=tuple(float(s) for s in seconds),
        warnings=tuple(str(w) for w in result.get("warnings") or ()),
        warn_below_epochs=result.get("warn_below_epochs"),
    )


def demo_warnings(run: TrainingRun, figures: Mapping[str, float], expect: Expectations) -> list[str]:
    """The lines the console and the report print first: training's own warnings, too few epochs, and
    every figure of the training look (:func:`look_figures`) short of ``expect``, each saying why."""
    lines = [f"training: {w}" for w in run.warnings]
    # train() already said so where its own floor is at least the demo's
    said = run.warn_below_epochs is not None and run.warn_below_epochs >= expect.min_epochs
    if run.epochs_done < expect.min_epochs and not said:
        lines.append(
            f"training fit only {run.epochs_done} epochs (the demo expects at least {expect.min_epochs}): "
            f"{run.why()}. The figures below come from an undertrained detector; rerun on an idle machine "
            "or give it more --train-minutes."
        )
    err, loc = figures.get("position_error", math.nan), figures.get("localized", math.nan)
    if expect.max_position_error is not None and not err <= expect.max_position_error:
        lines.append(
            f"the median position error {_cm(err)} is above the {_cm(expect.max_position_error)} the demo "
            f"expects ({run.why()})."
        )
    if expect.min_localized is not None and not loc >= expect.min_localized:
        lines.append(
            f"{_pct(loc)} of the evaluation images were localized, below the {_pct(expect.min_localized)} "
            f"the demo expects ({run.why()})."
        )
    return lines


def held_out_warnings(label: str, figures: Mapping[str, float], expect: Expectations) -> list[str]:
    """The held-out look's figures short of ``expect.held_out``, one line each."""
    if expect.held_out is None:
        return []
    max_err, min_loc = expect.held_out
    err, loc = figures.get("position_error", math.nan), figures.get("localized", math.nan)
    lines = []
    if not err <= max_err:
        lines.append(f"in the {label}, the median position error {_cm(err)} is above the {_cm(max_err)} the "
                     "demo expects: the detector does not carry over to another day's look.")
    if not loc >= min_loc:
        lines.append(f"in the {label}, {_pct(loc)} of the evaluation images were localized, below the "
                     f"{_pct(min_loc)} the demo expects.")
    return lines


def look_figures(metrics: Mapping[str, Any], summary: pd.DataFrame, primary: str) -> dict[str, float]:
    """The figures compared across looks: detector mAP50-95 and median |box height error| %, and the
    primary solver's median position error (m) and share localized, from the detector's boxes."""
    s = metrics["summary"]
    row = summary[(summary["source"] == "detector") & (summary["solver"] == primary)]
    return {
        "map50_95": float(s["map50_95"]),
        "height_err_pct_median": float(s.get("height_err_pct_median", math.nan)),
        "position_error": float(row["median"].iloc[0]) if len(row) else math.nan,
        "localized": float(row["success_rate"].iloc[0]) if len(row) else math.nan,
    }


def looks_table(columns: Mapping[str, Mapping[str, float]], primary: str) -> pd.DataFrame:
    """One row per figure, one column per look (``columns``: look label -> :func:`look_figures`), and
    for two looks a ``gap`` column: the second (held out) minus the first (trained on)."""
    if len(columns) == 2:
        first, second = columns.values()
        columns = {**columns, "gap": {k: second.get(k, math.nan) - first.get(k, math.nan) for k in first}}
    rows = (
        ("detector mAP50-95", "map50_95", lambda v: f"{v:.3f}" if math.isfinite(v) else "n/a"),
        (
            "median |box height error|",
            "height_err_pct_median",
            lambda v: f"{v:.2f} %" if math.isfinite(v) else "n/a",
        ),
        (f"median position error ({primary})", "position_error", _cm),
        (f"localized ({primary})", "localized", _pct),
    )
    return pd.DataFrame(
        [
            {"figure": label, **{look: fmt(f.get(key, math.nan)) for look, f in columns.items()}}
            for label, key, fmt in rows
        ]
    )


def _cm(v: float) -> str:
    return f"{v * 100:.1f} cm" if math.isfinite(v) else "n/a"


def _pct(v: float) -> str:
    return f"{v * 100:.1f} %" if math.isfinite(v) else "n/a"
