"""The range of every label of a dataset, from the render's ground truth: what the breakdown by range needs.

A synthetic render records each landmark's range in its ``groundtruth.jsonl`` (one line per image:
``{"image": name, "landmarks": [{"class", "box", "annotated", "range_center", ...}]}``, written by
:mod:`.records`); its COCO export keeps ``range_center`` as an object attribute, its VOC and YOLO exports
keep none. :func:`label_ranges` gives ``ranges[i][j]``, the range in metres of object ``j`` of image ``i``
(:data:`RANGE_KEY`: camera centre to the landmark's 3D centre), for
:func:`workbench.core.detection.breakdown.detection_breakdown` (:func:`breakdown_with_ranges` calls both):

1. from the labels' own ``range_center`` attributes when every label has one;
2. else from ``truth`` (a groundtruth.jsonl), or the one found beside the data (:func:`find_truth_file`):
   a label takes the range of the annotated landmark of its class whose recorded box it overlaps most
   (IoU >= :data:`MATCH_IOU`, one-to-one); a label that matches none has NaN;
3. else none (a real VOC or YOLO set): ``ranges`` None, and the note says so.

An explicit ``truth`` that does not list every image is refused; a found one is left unused, and the
note says why (it belongs to another render).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scipy.optimize import linear_sum_assignment

from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.boxes import box_iou
from workbench.core.config import finite_number
from workbench.core.detection.breakdown import Thresholds, detection_breakdown
from workbench.core.detection.detections import Detections
from workbench.core.errors import InputError
from workbench.core.json_input import loads_json

TRUTH_FILE = "groundtruth.jsonl"
RANGE_KEY = "range_center"
MATCH_IOU = 0.5  # a label and a recorded box this close are one landmark (exports round to 1e-6)
MAX_LINE_CHARS = 10_000_000  # a line longer than this is no image's record


@dataclass(frozen=True)
class LabelRanges:
    """``ranges[i][j]`` (metres, NaN: unknown) or None, and where they came from (or why none)."""

    ranges: list[list[float]] | None
    note: str


def find_truth_file(dataset: Dataset, near: Iterable[str | Path] = ()) -> Path | None:
    """The groundtruth.jsonl in the dataset's root or the folder above it (a render's ``voc/``,
    ``yolo/`` and ``coco/`` sit beside it), or beside any of ``near`` (files or folders)."""
    folders = [Path(dataset.root), Path(dataset.root).parent]
    for p in near:
        p = Path(p)
        folders += [p, p.parent] if p.is_dir() else [p.parent, p.parent.parent]
    for folder in folders:
        if (folder / TRUTH_FILE).is_file():
            return folder / TRUTH_FILE
    return None


def _number(v: Any, file: str, field: str) -> float:
    if not finite_number(v):
        raise InputError("must be a finite number", file=file, field=field, value=v)
    return float(v)


def _landmarks(entry: Any, where: str) -> tuple[str, list[tuple[str, list[float], float]]]:
    """An image record's name and its annotated landmarks: (class, box, range)."""
    if not isinstance(entry, dict) or not isinstance(entry.get("image"), str):
        raise InputError(
            "must be an object with an 'image' name",
            file=where,
            field="image",
            value=entry if not isinstance(entry, dict) else entry.get("image"),
        )
    items = entry.get("landmarks", [])
    if not isinstance(items, list):
        raise InputError("must be a list", file=where, field="landmarks", value=items)
    out = []
    for k, lm in enumerate(items):
        field = f"landmarks[{k}]"
        if not isinstance(lm, dict) or not isinstance(lm.get("class"), str):
            raise InputError("must be an object with a 'class' name", file=where, field=field, value=lm)
        if not lm.get("annotated", True) or lm.get("box") is None:
            continue
        box = lm["box"]
        if not isinstance(box, list) or len(box) != 4:
            raise InputError(
                "must be a list of 4 numbers (x1, y1, x2, y2)", file=where, field=f"{field}.box", value=box
            )
        xyxy = [_number(v, where, f"{field}.box") for v in box]
        out.append((lm["class"], xyxy, _number(lm.get(RANGE_KEY), where, f"{field}.{RANGE_KEY}")))
    return entry["image"], out


def read_truth_landmarks(path: str | Path) -> dict[str, list[tuple[str, list[float], float]]]:
    """groundtruth.jsonl's annotated landmarks per image name: ``{name: [(class, box, range)]}``."""
    path, records = Path(path), {}
    try:
        with path.open(encoding="utf-8-sig") as fh:
            for k, line in enumerate(iter(lambda: fh.readline(MAX_LINE_CHARS + 1), "")):
                where = f"{path}: line {k + 1}"
                if len(line) > MAX_LINE_CHARS:
                    raise InputError(
                        f"is longer than {MAX_LINE_CHARS:,} characters", file=where, show_value=False
                    )
                if line.strip():
                    name, landmarks = _landmarks(loads_json(line, file=where), where)
                    if name in records:
                        raise InputError(
                            "names an image listed before", file=where, field="image", value=name
                        )
                    records[name] = landmarks
    except UnicodeDecodeError as exc:
        raise InputError(
            f"is not UTF-8 text ({exc.reason} at byte {exc.start})", file=path, show_value=False
        ) from None
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", file=path, show_value=False) from None
    return records


def _match(im: ImageAnnotation, landmarks: Sequence[tuple[str, list[float], float]]) -> list[float]:
    """Each label's range: that of the same-class recorded box it overlaps most, one-to-one."""
    out = [math.nan] * len(im.objects)
    for cls in {o.class_name for o in im.objects}:
        mine = [j for j, o in enumerate(im.objects) if o.class_name == cls]
        theirs = [lm for lm in landmarks if lm[0] == cls]
        if not theirs:
            continue
        iou = box_iou([im.objects[j].box.to_array() for j in mine], [lm[1] for lm in theirs])
        rows, cols = linear_sum_assignment(iou, maximize=True)
        for r, c in zip(rows, cols):
            if iou[r, c] >= MATCH_IOU:
                out[mine[r]] = theirs[c][2]
    return out


def _from_attributes(dataset: Dataset) -> list[list[float]] | None:
    objects = [o for im in dataset.images for o in im.objects]
    if not objects or not all(finite_number(o.attributes.get(RANGE_KEY)) for o in objects):
        return None
    return [[float(o.attributes[RANGE_KEY]) for o in im.objects] for im in dataset.images]


def label_ranges(
    dataset: Dataset, truth: str | Path | None = None, *, near: Iterable[str | Path] = ()
) -> LabelRanges:
    """The ranges of the module docstring (``near``: where else to look for a groundtruth.jsonl)."""
    if truth is None and (attrs := _from_attributes(dataset)) is not None:
        return LabelRanges(attrs, f"ranges ({RANGE_KEY}) from the labels' attributes")
    path = Path(truth) if truth is not None else find_truth_file(dataset, near)
    if path is None:
        return LabelRanges(None, f"the data records no ranges (no {TRUTH_FILE} beside it, as for a real set)")
    if truth is not None and not path.is_file():
        raise InputError("is not a file" if path.exists() else "file not found", file=path, show_value=False)
    records = read_truth_landmarks(path)
    missing = [im.path for im in dataset.images if Path(im.path).name not in records]
    if missing:
        what = f"lists {len(dataset.images) - len(missing)} of the {len(dataset.images)} images"
        if truth is not None:
            raise InputError(f"{what}; not listed: {missing[:3]}", file=path, field="image", show_value=False)
        return LabelRanges(None, f"{path} {what}: not this data's render, ranges left out")
    ranges = [_match(im, records[Path(im.path).name]) for im in dataset.images]
    return LabelRanges(ranges, f"ranges ({RANGE_KEY}, metres) from {path}")


def breakdown_with_ranges(
    dataset: Dataset,
    detections: Sequence[Detections],
    *,
    thresholds: Thresholds,
    truth: str | Path | None = None,
    near: Iterable[str | Path] = (),
) -> dict[str, Any]:
    """:func:`~workbench.core.detection.breakdown.detection_breakdown` with the ranges :func:`label_ranges`
    finds (``truth``, ``near``: as there): the one call of the benchmarks."""
    found = label_ranges(dataset, truth, near=near)
    return detection_breakdown(
        dataset, detections, thresholds=thresholds, ranges=found.ranges, range_note=found.note
    )
