"""``lwb autolabel``'s outputs in DS: the labelled frames as VOC, YOLO and COCO, the summary, a preview.

* ``images/``: the kept frames; ``voc/``, ``yolo/``, ``coco/``: them with their labels, written by the
  workbench's own writers (:func:`workbench.datasets.io.save_dataset`; each box's confidence is the
  COCO annotation's ``score`` and, in every format that keeps attributes, ``confidence``);
* ``labels.jsonl``: per kept frame its pose and sigmas and each box with its instance id, projected box,
  confidence and detector support;
* ``frames.csv``: every frame of SOURCE, kept or left out, with its reason;
* ``summary.json``: the counts, and the reasons with how many frames each left out;
* ``preview.png``: a grid of kept frames with their boxes, as ``lwb preview`` draws it.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.io_utils import atomic_write_json, atomic_write_text
from workbench.core.site import Site
from workbench.datasets.io import save_dataset
from workbench.datasets.preview import render_preview
from workbench.localize.io import write_csv

from .run import FrameResult
from .settings import AutolabelSettings

FORMATS = ("voc", "yolo", "coco")
FRAME_COLUMNS = ("frame", "time", "image", "status", "sigma", "heading_sigma_deg", "kept", "reason", "boxes",
                 "unsupported", "unexplained_detections")
PREVIEW_N = 16


def dataset(build: Path, results: list[FrameResult], site: Site, settings: AutolabelSettings) -> Dataset:
    """The kept frames as a dataset rooted at ``build`` (the last ``val_fraction`` of them in val)."""
    kept = [r for r in results if r.reason is None]
    n_val = round(len(kept) * settings.val_fraction) if len(kept) > 1 else 0
    images = []
    for k, r in enumerate(kept):
        split = "val" if k >= len(kept) - n_val else "train"
        objects = tuple(lb.to_object() for lb in r.labels)
        images.append(ImageAnnotation(f"images/{r.image}", r.size[0], r.size[1], objects, 3, split,
                                      attributes={"frame": r.index, "time": round(r.pose.time, 6)}))
    return Dataset(build, tuple(images), site.classes, "autolabel", info={"generator": "lwb autolabel"})


def write_outputs(build: Path, results: list[FrameResult], site: Site, settings: AutolabelSettings,
                  inputs: dict[str, Any], appearance: dict[str, Any] | None = None) -> dict[str, Any]:
    """Everything in the module docstring; returns the summary (with ``appearance``: what
    :func:`.appearance.rescue` did)."""
    ds = dataset(build, results, site, settings)
    for f in FORMATS:
        save_dataset(ds, build / f, format=f, image_mode="hardlink")
    atomic_write_text(build / "labels.jsonl", "".join(json.dumps(_record(r), allow_nan=False) + "\n"
                                                      for r in results if r.reason is None))
    write_csv(build / "frames.csv", [_row(r) for r in results], FRAME_COLUMNS)
    summary = summarize(results, settings, inputs)
    if appearance is not None:
        summary["appearance"] = appearance
    atomic_write_json(build / "summary.json", summary)
    if len(ds):
        render_preview(ds, build / "preview.png", n=min(PREVIEW_N, len(ds)), cols=4)
    return summary


def summarize(results: list[FrameResult], settings: AutolabelSettings,
              inputs: dict[str, Any]) -> dict[str, Any]:
    kept = [r for r in results if r.reason is None]
    boxes = [lb for r in kept for lb in r.labels]
    return {
        "frames": len(results),
        "kept": len(kept),
        "left_out": len(results) - len(kept),
        "left_out_by_reason": dict(Counter(r.reason for r in results if r.reason is not None).most_common()),
        "boxes": len(boxes),
        "boxes_by_source": dict(Counter(lb.box_source for lb in boxes)),
        "supported_by": dict(Counter(lb.supported_by for lb in boxes if lb.supported_by)),
        "flagged_boxes": sum(lb.supported is False for lb in boxes),
        "unsupported_projections": sum(r.unsupported for r in kept),
        "unexplained_detections": sum(r.unexplained for r in kept),
        "empty_frames": sum(not r.labels for r in kept),
        "settings": {k: getattr(settings, k) for k in settings.__dataclass_fields__},
        "inputs": inputs,
    }


def _record(r: FrameResult) -> dict[str, Any]:
    p = r.pose.pose
    return {
        "image": r.image, "frame": r.index, "time": round(r.pose.time, 6), "source_name": r.name,
        "pose": {"x": p.x, "y": p.y, "theta": p.theta},
        "sigma": _finite(r.pose.sigma), "heading_sigma_deg": _finite(r.pose.heading_sigma),
        "unsupported": r.unsupported, "unexplained_detections": r.unexplained,
        "labels": [lb.record() for lb in r.labels],
    }


def _row(r: FrameResult) -> dict[str, Any]:
    return {
        "frame": r.index, "time": "" if not math.isfinite(r.pose.time) else f"{r.pose.time:.6f}",
        "image": r.name, "status": r.pose.status,
        "sigma": "" if not math.isfinite(r.pose.sigma) else f"{r.pose.sigma:.5g}",
        "heading_sigma_deg": "" if not math.isfinite(r.pose.heading_sigma) else f"{r.pose.heading_sigma:.5g}",
        "kept": int(r.reason is None), "reason": r.reason or "", "boxes": len(r.labels),
        "unsupported": r.unsupported, "unexplained_detections": r.unexplained,
    }


def _finite(v: float) -> float | None:
    return round(v, 6) if math.isfinite(v) else None


def summary_lines(summary: dict[str, Any], out: Path) -> list[str]:
    """What the command prints."""
    lines = [f"labelled {summary['kept']} of {summary['frames']} frames ({summary['boxes']} boxes, "
             f"{summary['empty_frames']} frames with no landmark in view) into {out}"]
    for reason, n in summary["left_out_by_reason"].items():
        lines.append(f"  left out {n}: {reason}")
    supported = summary["supported_by"].get("detector", 0)
    if supported:
        lines.append(f"  {supported} boxes supported by a detection ({summary['settings']['edges']} edges); "
                     f"{summary['unsupported_projections']} projections had no detection "
                     f"({summary['flagged_boxes']} kept flagged difficult), "
                     f"{summary['unexplained_detections']} detections no projection explains")
    app = summary.get("appearance")
    if app is not None and app["threshold"] is None:
        lines.append(f"  no appearance check: {app['references']} supported crops with a reference in the "
                     "walk (at least 20 needed)")
    elif app is not None:
        lines.append(f"  {app['rescued']} projections without a detection kept as labels: they look like "
                     f"their instance's supported crops (NCC >= {app['threshold']:.3f})")
    lines.append(f"  wrote {', '.join(FORMATS)}, labels.jsonl, frames.csv, summary.json"
                 + (", preview.png" if summary["kept"] else ""))
    return lines
