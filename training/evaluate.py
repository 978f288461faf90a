"""Evaluating the torch model (the training loop, ``lwb val``) and the metrics' reports.

The metrics themselves are torch-free and shared with the ONNX detector:
:func:`workbench.core.detection.metrics.evaluate_detections`. Here: :func:`evaluate` runs a torch model
over a dataset and scores it; :func:`format_table`, :func:`write_report` and :func:`plot_pr_curve`
present any detector's metrics.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.annotations import Dataset
from workbench.core.detection.breakdown import write_breakdown
from workbench.core.detection.decode import DecodeSettings
from workbench.core.detection.metrics import evaluate_detections
from workbench.core.io_utils import atomic_open, atomic_write_json, json_safe
from workbench.core.plotting import subplots

from .predict import TorchDetector
from .settings import TrainSettings

# --------------------------------------------------------------------------------------------
# Evaluating a torch model (used by the training loop and `lwb val`)
# --------------------------------------------------------------------------------------------


def evaluate(
    model: Any,
    dataset: Dataset,
    settings: TrainSettings,
    *,
    device: Any = "cpu",
    batch: int = 16,
    progress: bool = False,
) -> dict[str, Any]:
    """Predict ``dataset`` with a torch ``model`` and score it (mAP on detections down to score 0.001).

    The run's ``settings`` give the input side and the decoding (``imgsz``, ``iou``, ``decode``,
    ``max_det``, ``merge``) and the score of the box metrics (``conf``).
    """
    s = settings
    decoding = DecodeSettings(conf=0.001, iou=s.iou, max_det=s.max_det, decode=s.decode, merge=s.merge)
    detector = TorchDetector(model, dataset.classes, imgsz=s.imgsz, device=device, decoding=decoding)
    detections = detector.predict_dataset(dataset, batch=batch, progress=progress)
    return evaluate_detections(dataset, detections, conf=s.conf)


# --------------------------------------------------------------------------------------------
# Reports: terminal table, JSON, CSV, PNG
# --------------------------------------------------------------------------------------------


def _fmt(v: Any, nd: int = 3) -> str:
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.{nd}f}"
    return str(v)


def _conf_text(conf: Any) -> str:
    """``conf 0.25``, or the range of per-class thresholds (a dict or an array of them)."""
    if isinstance(conf, dict):
        conf = list(conf.values())
    if np.ndim(conf) == 0:
        return f"conf {float(conf):g}"
    return f"per-class conf {float(np.min(conf)):.3f}-{float(np.max(conf)):.3f}"


def format_table(metrics: dict[str, Any]) -> str:
    """The per-class table and the summary, for the terminal."""
    s = metrics["summary"]
    head = (
        f"{'class':<20} {'inst':>5} {'AP50':>6} {'AP50-95':>8} {'P':>6} {'R':>6} {'FP':>4} "
        f"{'|dh|% med':>9} {'p90':>6}"
    )
    lines = [head, "-" * len(head)]
    for r in metrics["per_class"]:
        lines.append(
            f"{r['class_name'][:20]:<20} {r['instances']:>5} {_fmt(r['ap50']):>6} {_fmt(r['ap50_95']):>8} "
            f"{_fmt(r['precision']):>6} {_fmt(r['recall']):>6} {r['fp']:>4} "
            f"{_fmt(r['height_err_pct_median'], 2):>9} {_fmt(r['height_err_pct_p90'], 2):>6}"
        )
    lines += [
        "-" * len(head),
        f"{'all':<20} {s['instances']:>5} {_fmt(s['map50']):>6} {_fmt(s['map50_95']):>8} "
        f"{_fmt(s['precision']):>6} {_fmt(s['recall']):>6} {s['fp']:>4} "
        f"{_fmt(s['height_err_pct_median'], 2):>9} {_fmt(s['height_err_pct_p90'], 2):>6}",
        f"at {_conf_text(metrics['conf'])}: {s['matched']} matched (IoU >= {metrics['match_iou']}), "
        f"IoU median {_fmt(s['iou_median'])}, height error median {_fmt(s['height_err_px_median'], 2)} px "
        f"(p90 {_fmt(s['height_err_px_p90'], 2)}), "
        f"width error median {_fmt(s['width_err_pct_median'], 2)} %, "
        f"centre error median {_fmt(s['center_err_px_median'], 2)} px, "
        f"false positives per image {_fmt(s['fp_per_image'])}",
    ]
    return "\n".join(lines)


def _json_safe(v: Any) -> Any:
    return json_safe(v)


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    with atomic_open(path, "w") as fh:
        if not rows:
            return
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def write_report(metrics: dict[str, Any], out: str | Path, *, plots: bool = True) -> dict[str, Path]:
    """Write ``metrics.json``, ``per_class.csv``, ``box_errors.csv`` and ``pr_curve.png`` under ``out``
    (and :func:`~workbench.core.detection.breakdown.write_breakdown`'s files, where ``metrics`` holds
    a ``breakdown``)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "json": out / "metrics.json",
        "per_class": out / "per_class.csv",
        "box_errors": out / "box_errors.csv",
    }
    atomic_write_json(paths["json"], _json_safe({k: v for k, v in metrics.items()}))
    write_csv(paths["per_class"], metrics["per_class"])
    write_csv(
        paths["box_errors"],
        [
            {
                **r,
                "gt_box": " ".join(f"{x:.3f}" for x in r["gt_box"]),
                "pred_box": " ".join(f"{x:.3f}" for x in r["pred_box"]),
            }
            for r in metrics["box_rows"]
        ],
    )
    if plots:
        paths["pr_curve"] = out / "pr_curve.png"
        plot_pr_curve(metrics, paths["pr_curve"])
    if metrics.get("breakdown"):  # recall and height error by range and box height (`lwb val`)
        paths.update(write_breakdown(metrics["breakdown"], out, plots=plots))
    return paths


def plot_pr_curve(metrics: dict[str, Any], path: Path) -> None:
    """Precision-recall at IoU 0.5 per class (COCOeval's interpolated curves) and their mean."""
    rec = np.asarray(metrics["pr_curve"]["recall"])
    curves = metrics["pr_curve"]["precision"]
    fig, ax = subplots(figsize=(7, 5), dpi=100)
    for (name, prec), row in zip(curves.items(), metrics["per_class"]):
        if row["instances"]:
            ax.plot(rec, prec, lw=1, alpha=0.7, label=f"{name} {_fmt(row['ap50'])}")
    valid = [c for c, r in zip(curves.values(), metrics["per_class"]) if r["instances"]]
    if valid:
        ax.plot(
            rec,
            np.mean(valid, axis=0),
            color="k",
            lw=2.5,
            label=f"all mAP50 {_fmt(metrics['summary']['map50'])}",
        )
    ax.set(
        xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.02), title="Precision-recall (IoU 0.5)"
    )
    ax.legend(fontsize=7, loc="lower left", ncol=2 if len(valid) > 10 else 1)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png")
