"""What a run writes beside its checkpoints: ``settings.yaml``, ``results.csv`` and ``.png``, the epoch line.

One row per epoch: ``epoch``, the mean training losses (``train/...``), ``lr``, the validation
metrics (``val/...``, on the epochs that validate) and ``seconds``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from workbench.core.config import dump_yaml, to_dict
from workbench.core.io_utils import atomic_open, atomic_write_text
from workbench.core.plotting import subplots

from .settings import TrainSettings

# results.png every this many epochs and at the end (results.csv every epoch): drawing it costs
# 0.6 s, a fiftieth of an epoch on the ward, every one of them out of a time-limited run.
PLOT_EVERY = 10


def write_settings(out: Path, s: TrainSettings) -> None:
    atomic_write_text(out / "settings.yaml", dump_yaml(to_dict(s)))


def read_history(path: Path, upto: int) -> list[dict[str, Any]]:
    """The rows of ``results.csv`` for epochs ``1..upto`` (a resumed run drops what it will redo)."""
    if not path.is_file():
        return []
    with open(path, encoding="utf-8", newline="") as fh:
        rows = [
            {k: float(v) if v not in ("", None) else float("nan") for k, v in r.items()}
            for r in csv.DictReader(fh)
        ]
    return [r for r in rows if int(r["epoch"]) <= upto]


def write_history(out: Path, history: list[dict[str, Any]], *, last: bool, plots: bool) -> None:
    """``results.csv`` every epoch; with ``plots``, ``results.png`` every PLOT_EVERY epochs and the last."""
    columns = list(dict.fromkeys(k for r in history for k in r))
    with atomic_open(out / "results.csv", "w") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, lineterminator="\n", restval="")
        w.writeheader()
        for r in history:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    if plots and (int(history[-1]["epoch"]) % PLOT_EVERY == 0 or last):
        plot_history(history, out / "results.png")


def plot_history(history: list[dict[str, Any]], path: Path) -> None:
    """One small plot per column of results.csv against the epoch."""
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


def print_row(row: dict[str, Any]) -> None:
    """The epoch's line on the terminal: the training loss and the headline validation metrics."""
    val = "  ".join(
        f"{k[4:]} {v:.3f}"
        for k, v in row.items()
        if k.startswith("val/") and k[4:] in ("map50", "map50_95", "height_err_pct_median", "fp_per_image")
    )
    print(f"epoch {row['epoch']}: loss {row['train/loss']:.4f}  {val}  ({row['seconds']:.1f} s)")
