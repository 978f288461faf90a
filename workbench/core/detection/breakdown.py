"""Recall and box-height error by range and by box height, and false boxes per image (torch-free).

Where a detector fails matters more than how often: a site's small, distant landmarks are the ones it
misses, and a false box beside a true one makes a confidently wrong pose. :func:`detection_breakdown`
takes a dataset, one :class:`Detections` per image (down to any score) and the score threshold the
detector uses, one for every class or one per class name. At those thresholds it matches each image's
detections one-to-one to the labels of their class (:func:`~.metrics.match_detections`, IoU >=
``match_iou``, VOC ``difficult`` labels ignored as in :mod:`.metrics`) and counts, per bin of the
label's box height in pixels (:data:`HEIGHT_BINS_PX`) and, where ``ranges`` are given, of its range in
metres (:data:`RANGE_BINS_M`):

* ``instances`` (labels in the bin), ``found`` (matched), ``recall`` (NaN for an empty bin);
* ``height_err_pct_median``: the median |height error| % of the labels found (the range error of a
  pinhole range is the same %);
* by box height also ``false_boxes``: detections matched to no label, binned by their own height.

``ranges[i][j]`` is the range of object ``j`` of image ``i`` (NaN where not known): a synthetic render
records every landmark's (:mod:`workbench.datasets.synth.truth_ranges` reads them); a real set has
none, and its range table is left out (``by_range`` None, ``range_note`` says why).
:func:`format_breakdown` prints the tables; :func:`format_breakdowns` puts several evaluation sets
side by side; :func:`plot_breakdown` draws recall against range and box height.
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.annotations import Dataset
from workbench.core.detection.detections import Detections
from workbench.core.detection.metrics import match_detections
from workbench.core.io_utils import atomic_open
from workbench.core.plotting import subplots

RANGE_BINS_M = (0.0, 3.0, 6.0, 10.0, math.inf)  # edges: [0, 3), [3, 6), [6, 10), [10, inf) metres
HEIGHT_BINS_PX = (0.0, 16.0, 32.0, 64.0, 128.0, math.inf)  # edges of the label's box height, pixels
WITHIN_M = (8.0,)  # the ranges "recall within R m" is given for (the clinic detector's goal reads 8 m)

Thresholds = float | Mapping[str, float] | Sequence[float]


def class_thresholds(classes: Sequence[str], thresholds: Thresholds) -> np.ndarray:
    """One score threshold per class of ``classes``: ``thresholds`` for all, looked up by class name
    (a mapping), or one per class in their order (a sequence)."""
    if isinstance(thresholds, Mapping):
        missing = [c for c in classes if c not in thresholds]
        if missing:
            raise ValueError(
                f"thresholds must name every class; {missing} missing. Got {sorted(thresholds)} instead."
            )
        values = np.array([thresholds[c] for c in classes], dtype=np.float64)
    elif np.ndim(thresholds):
        values = np.asarray(thresholds, dtype=np.float64)
        if values.shape != (len(classes),):
            raise ValueError(
                f"thresholds must hold one score per class ({len(classes)}). Got {values.shape[0]} instead."
            )
    else:
        values = np.full(len(classes), thresholds, dtype=np.float64)
    if not np.all((values >= 0) & (values <= 1)):
        raise ValueError(f"thresholds must lie in [0, 1]. Got {values.tolist()} instead.")
    return values


def _outcomes(
    dataset: Dataset, detections: Sequence[Detections], thr: np.ndarray, match_iou: float
) -> dict[str, np.ndarray]:
    """Per label (not ignored): image, object index, box height, found, |height error| %; and the
    heights of the false boxes."""
    img, obj, height, found, err, false_h = [], [], [], [], [], []
    for i, (im, det) in enumerate(zip(dataset.images, detections)):
        det = det.take(np.flatnonzero(det.scores >= thr[det.class_ids])) if len(det) else det
        boxes = np.array([o.box.to_array() for o in im.objects], dtype=np.float64).reshape(-1, 4)
        labels = np.array([dataset.class_id(o.class_name) for o in im.objects], dtype=np.int64)
        ignore = np.array([o.difficult for o in im.objects], dtype=bool)
        pairs, ignored = match_detections(boxes, labels, ignore, det, match_iou)
        by_label = {g: d for d, g in pairs}
        gh = boxes[:, 3] - boxes[:, 1]
        for j in np.flatnonzero(~ignore):
            d = by_label.get(int(j))
            img.append(i)
            obj.append(int(j))
            height.append(gh[j])
            found.append(d is not None)
            ph = det.boxes[d, 3] - det.boxes[d, 1] if d is not None else math.nan
            err.append(abs(ph - gh[j]) / gh[j] * 100 if d is not None and gh[j] > 0 else math.nan)
        matched = np.zeros(len(det), dtype=bool)
        matched[[d for d, _ in pairs]] = True
        false_h.extend((det.boxes[~matched & ~ignored, 3] - det.boxes[~matched & ~ignored, 1]).tolist())
    return {
        "image": np.array(img, dtype=np.int64),
        "object": np.array(obj, dtype=np.int64),
        "height": np.array(height, dtype=np.float64),
        "found": np.array(found, dtype=bool),
        "err": np.array(err, dtype=np.float64),
        "false_height": np.array(false_h, dtype=np.float64),
    }


def bin_label(lo: float, hi: float, unit: str) -> str:
    """``"3-6 m"``, ``"< 16 px"`` (the first bin from 0), ``">= 10 m"`` (the last, open bin)."""
    if math.isinf(hi):
        return f">= {lo:g} {unit}"
    return f"< {hi:g} {unit}" if lo == 0 and unit == "px" else f"{lo:g}-{hi:g} {unit}"


def _rows(
    values: np.ndarray, found: np.ndarray, err: np.ndarray, edges: Sequence[float], unit: str
) -> list[dict[str, Any]]:
    rows = []
    for lo, hi in itertools.pairwise(edges):
        inside = (values >= lo) & (values < hi)
        n, k = int(inside.sum()), int(found[inside].sum())
        errs = err[inside & found]
        rows.append(
            {
                "bin": bin_label(lo, hi, unit),
                "lo": float(lo),
                "hi": float(hi),
                "instances": n,
                "found": k,
                "recall": k / n if n else math.nan,
                "height_err_pct_median": float(np.median(errs)) if errs.size else math.nan,
            }
        )
    return rows


def _object_ranges(
    out: dict[str, np.ndarray], ranges: Sequence[Sequence[float]] | None, n_images: int
) -> np.ndarray | None:
    if ranges is None:
        return None
    if len(ranges) != n_images:
        raise ValueError(f"ranges must hold one entry per image ({n_images}). Got {len(ranges)} instead.")
    return np.array([float(ranges[i][j]) for i, j in zip(out["image"], out["object"])], dtype=np.float64)


def detection_breakdown(
    dataset: Dataset,
    detections: Sequence[Detections],
    *,
    thresholds: Thresholds,
    ranges: Sequence[Sequence[float]] | None = None,
    range_note: str = "",
    match_iou: float = 0.5,
    range_bins: Sequence[float] = RANGE_BINS_M,
    height_bins: Sequence[float] = HEIGHT_BINS_PX,
) -> dict[str, Any]:
    """The tables of the module docstring for ``detections`` (one per image of ``dataset``, in order).

    Returns ``{"thresholds": {class: score}, "images", "instances", "found", "recall", "false_boxes",
    "fp_per_image", "by_height": [row per bin], "by_range": [row per bin] or None, "range_note",
    "recall_within": {metres: recall}, "no_range": labels without a range}``. ``range_note`` says where
    the ranges came from, or why there are none.
    """
    if len(detections) != len(dataset.images):
        raise ValueError(
            f"detections must hold one entry per image ({len(dataset.images)}). "
            f"Got {len(detections)} instead."
        )
    thr = class_thresholds(dataset.classes, thresholds)
    out = _outcomes(dataset, detections, thr, match_iou)
    found, err, fh = out["found"], out["err"], out["false_height"]
    by_height = _rows(out["height"], found, err, height_bins, "px")
    for row in by_height:
        row["false_boxes"] = int(((fh >= row["lo"]) & (fh < row["hi"])).sum())
    rng = _object_ranges(out, ranges, len(dataset.images))
    known = np.isfinite(rng) if rng is not None else np.zeros(len(found), dtype=bool)
    n = len(found)
    return {
        "thresholds": dict(zip(dataset.classes, thr.tolist())),
        "match_iou": match_iou,
        "images": len(dataset.images),
        "instances": n,
        "found": int(found.sum()),
        "recall": _recall(found),
        "false_boxes": len(fh),
        "fp_per_image": len(fh) / max(len(dataset.images), 1),
        "by_height": by_height,
        "by_range": None if rng is None else _rows(rng[known], found[known], err[known], range_bins, "m"),
        "range_note": range_note or ("" if rng is not None else "no ranges given"),
        "no_range": int((~known).sum()),
        "recall_within": {} if rng is None else {r: _recall(found[known & (rng < r)]) for r in WITHIN_M},
    }


def _recall(found: np.ndarray) -> float:
    return float(found.mean()) if found.size else math.nan


# --------------------------------------------------------------------------------------------
# Tables and the figure
# --------------------------------------------------------------------------------------------


def thresholds_text(thresholds: Mapping[str, float]) -> str:
    """``score >= 0.25``, or the per-class thresholds when they differ."""
    values = set(thresholds.values())
    if len(values) <= 1:
        return f"score >= {next(iter(values), math.nan):g}"
    return "per-class scores " + ", ".join(f"{c} {v:.3g}" for c, v in thresholds.items())


def _cell(v: float, fmt: str) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)


def _table(title: str, named: Mapping[str, Sequence[dict[str, Any]]], false_boxes: bool) -> list[str]:
    """One line per bin; per evaluation set: labels, found, recall, median |dh| % (and false boxes)."""
    cols = ("labels", "found", "recall", "|dh|%med") + (("false",) if false_boxes else ())
    width = 9 * len(cols)
    lines = []
    if len(named) > 1 or any(named):
        lines.append(f"{'':<12}" + "".join(f"{name[: width - 2]:>{width}}" for name in named))
    lines.append(f"{title:<12}" + "".join(f"{c:>9}" for c in cols) * len(named))
    first = next(iter(named.values()))
    for k, row in enumerate(first):
        cells = []
        for rows in named.values():
            r = rows[k]
            cells += [
                f"{r['instances']:>9}",
                f"{r['found']:>9}",
                f"{_cell(r['recall'], '.3f'):>9}",
                f"{_cell(r['height_err_pct_median'], '.2f'):>9}",
            ]
            if false_boxes:
                cells.append(f"{r['false_boxes']:>9}")
        lines.append(f"{row['bin']:<12}" + "".join(cells))
    return lines


def format_breakdowns(named: Mapping[str, dict[str, Any]]) -> str:
    """The tables of several evaluation sets side by side (``{name: detection_breakdown(...)}``)."""
    lines = []
    for name, b in named.items():
        within = "".join(f", within {r:g} m {_cell(v, '.3f')}" for r, v in b["recall_within"].items())
        lines.append(
            f"{name + ': ' if name else ''}{b['images']} images, {b['instances']} labels; at "
            f"{thresholds_text(b['thresholds'])} (IoU >= {b['match_iou']:g}): recall "
            f"{_cell(b['recall'], '.3f')}{within}; false boxes {b['fp_per_image']:.3f} per image "
            f"({b['false_boxes']})"
        )
    with_range = {k: b["by_range"] for k, b in named.items() if b["by_range"] is not None}
    if with_range:
        lines += _table("range", with_range, false_boxes=False)
    for name, b in named.items():
        if b["by_range"] is None:
            lines.append(f"{name + ': ' if name else ''}no table by range: {b['range_note']}")
        elif b["no_range"]:
            lines.append(
                f"{name + ': ' if name else ''}{b['no_range']} labels without a range left out of it"
            )
    lines += _table("box height", {k: b["by_height"] for k, b in named.items()}, false_boxes=True)
    return "\n".join(lines)


def format_breakdown(b: dict[str, Any]) -> str:
    """:func:`detection_breakdown`'s tables for the terminal."""
    return format_breakdowns({"": b})


def breakdown_figure(b: dict[str, Any]) -> Any:
    """Recall (bars, with the labels per bin) and median |height error| % (line) against range and
    against box height: a matplotlib ``Figure``."""
    panels = [("box height (px)", b["by_height"])]
    if b["by_range"] is not None:
        panels.insert(0, ("range to the landmark (m)", b["by_range"]))
    fig, axes = subplots(1, len(panels), figsize=(5.5 * len(panels), 4), dpi=100, squeeze=False)
    for ax, (xlabel, rows) in zip(axes[0], panels):
        x = np.arange(len(rows))
        recall = [r["recall"] for r in rows]
        ax.bar(x, np.nan_to_num(recall), color="#4c78a8", alpha=0.85)
        for xi, r in zip(x, rows):
            ax.annotate(
                f"{_cell(r['recall'], '.2f')}\nn={r['instances']}",
                (xi, np.nan_to_num(r["recall"])),
                ha="center",
                va="bottom",
                fontsize=8,
            )
        err = ax.twinx()  # the box-height error of the labels found, on its own axis
        errs = [r["height_err_pct_median"] for r in rows]
        err.plot(x, errs, "o-", color="#e45756", lw=1.5)
        err.set_ylabel("median |height error| % (found)", color="#e45756")
        top = np.nanmax(errs) if np.isfinite(errs).any() else 1.0
        err.set_ylim(0, max(top, 1e-3) * 1.6)  # the line below the bars' labels
        ax.set(xticks=x, xlabel=xlabel, ylabel="recall (bars)", ylim=(0, 1.18))
        ax.set_xticklabels([r["bin"] for r in rows], fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(
        f"Recall at {thresholds_text(b['thresholds'])}; false boxes {b['fp_per_image']:.3f} per image",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def plot_breakdown(b: dict[str, Any], path: str | Path) -> None:
    """:func:`breakdown_figure` as a PNG at ``path``."""
    with atomic_open(Path(path), "wb") as fh:
        breakdown_figure(b).savefig(fh, format="png")


def _write_rows(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    with atomic_open(path, "w") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def write_breakdown(b: dict[str, Any], out: str | Path, *, plots: bool = True) -> dict[str, Path]:
    """``recall_by_height.csv``, ``recall_by_range.csv`` (with ranges) and ``recall_breakdown.png``."""
    out = Path(out)
    paths = {"by_height": out / "recall_by_height.csv"}
    _write_rows(paths["by_height"], b["by_height"])
    if b["by_range"] is not None:
        paths["by_range"] = out / "recall_by_range.csv"
        _write_rows(paths["by_range"], b["by_range"])
    if plots:
        paths["breakdown_plot"] = out / "recall_breakdown.png"
        plot_breakdown(b, paths["breakdown_plot"])
    return paths
