"""Autolabels against the renderer's truth (``groundtruth.jsonl`` of a rendered walk).

Per kept box: its IoU with its own instance's true visible box (0 where that instance shows no pixel),
and whether it lies on the wrong instance (another landmark's true box overlaps it more, by at least
``min_iou``) or on nothing (no true box overlaps it by ``min_iou``). Per kept frame the true annotated
boxes that got no label are counted as missed. The frames meet their truth by the source image name.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.boxes import box_iou
from workbench.core.errors import InputError
from workbench.core.json_input import loads_json

MIN_IOU = 0.5


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    text = Path(path).read_text(encoding="utf-8")
    return [loads_json(line, file=f"{path}:{i}") for i, line in enumerate(text.splitlines(), 1)
            if line.strip()]


def compare(labels_jsonl: str | Path, truth_jsonl: str | Path, *,
            only_supported: bool = False) -> dict[str, Any]:
    """Median IoU, wrong-instance and on-nothing shares and recall of ``labels.jsonl`` vs the truth."""
    truth = {r["image"]: r for r in read_jsonl(truth_jsonl)}
    ious: list[float] = []
    wrong = nothing = missed = annotated = 0
    for rec in read_jsonl(labels_jsonl):
        t = truth.get(rec["source_name"]) or truth.get(rec["image"])
        if t is None:
            raise InputError("names an image the truth does not hold", file=labels_jsonl, field="source_name",
                             value=rec["source_name"])
        shown = [lm for lm in t["landmarks"] if lm.get("box") is not None]
        ids = [lm["id"] for lm in shown]
        tboxes = np.array([lm["box"] for lm in shown], dtype=float).reshape(-1, 4)
        labels = [lb for lb in rec["labels"] if lb["supported"] is not False or not only_supported]
        for lb in labels:
            iou = box_iou(np.array([lb["box"]], dtype=float), tboxes)[0] if len(tboxes) else np.zeros(0)
            own = float(iou[ids.index(lb["id"])]) if lb["id"] in ids else 0.0
            ious.append(own)
            best = int(np.argmax(iou)) if len(iou) else -1
            if best < 0 or iou[best] < MIN_IOU:
                nothing += 1
            elif ids[best] != lb["id"]:
                wrong += 1
        got = {lb["id"] for lb in labels}
        want = [lm["id"] for lm in t["landmarks"] if lm.get("annotated")]
        annotated += len(want)
        missed += sum(i not in got for i in want)
    n = len(ious)
    return {
        "boxes": n,
        "median_iou": float(np.median(ious)) if n else float("nan"),
        "iou_below_0.5": float(np.mean(np.array(ious) < 0.5)) if n else float("nan"),
        "wrong_instance": wrong / n if n else float("nan"),
        "on_nothing": nothing / n if n else float("nan"),
        "wrong_or_nothing": (wrong + nothing) / n if n else float("nan"),
        "truth_annotated": annotated,
        "truth_missed": missed,
    }
