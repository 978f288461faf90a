"""``lwb validate --fix OUT``: a cleaned copy of a dataset, with every change counted and listed.

What the fix does, box by box (it never drops a whole image for a bad box):

- a box with a NaN or infinite coordinate, an inverted box and a zero-area box are dropped;
- a box outside the image is clipped to it; if what is left is under ``min_box_size`` px wide or
  high, it is dropped (so are tiny boxes inside the image);
- of two same-class boxes with IoU >= ``duplicate_iou``, the later one is dropped (as Ultralytics
  drops duplicate labels), unless ``drop_duplicates=False``.

An image that is missing or cannot be decoded cannot be copied, so it is left out of the copy and
listed. Findings no fix can resolve (an unknown class, a size that disagrees with the image, a
repeated unique landmark, an unparsable file) are listed as ``unfixed``. The source is never
written to: the output folder may not be the source or lie inside it, and every image path is
checked with :func:`workbench.io_utils.safe_join` before anything is written, so a ``../../x.jpg``
in an annotation cannot make a write land outside OUT.
"""

from __future__ import annotations

import dataclasses
import os
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.errors import InputError
from workbench.io_utils import atomic_write_json, safe_join

from .findings import Finding, Severity
from .validate import ValidationReport, box_problem, dropped_by_reader, duplicate_pairs, outside_by
from .validate_report import json_safe

FIX_REPORT_NAME = "fix_report.json"


@dataclass(frozen=True)
class FixChange:
    """One change: ``action`` is ``clipped``, ``dropped`` or ``image_excluded``; ``reason`` a finding code.

    ``object_index`` is the object's index in the source file; ``before``/``after`` are xyxy boxes
    in the workbench's continuous convention.
    """

    action: str
    reason: str
    image: str
    file: str | None
    object_index: int | None = None
    before: tuple[float, float, float, float] | None = None
    after: tuple[float, float, float, float] | None = None
    detail: str = ""

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for key in ("before", "after"):
            if d[key] is not None:
                d[key] = [v if v == v and abs(v) != float("inf") else repr(v) for v in d[key]]
        return d


@dataclass(frozen=True)
class FixReport:
    """What :func:`write_fixed` wrote and changed."""

    out: Path
    format: str
    changes: tuple[FixChange, ...]
    unfixed: tuple[Finding, ...]
    images_written: int
    objects_written: int

    def counts(self) -> dict[str, int]:
        """Changes per ``action:reason`` (e.g. ``dropped:box_zero_area``)."""
        return dict(Counter(f"{c.action}:{c.reason}" for c in self.changes).most_common())

    @property
    def exit_code(self) -> int:
        """1 when fatal problems are left in the copy, else 0."""
        return 1 if self.unfixed else 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "out": str(self.out),
            "format": self.format,
            "images_written": self.images_written,
            "objects_written": self.objects_written,
            "counts": self.counts(),
            "changes": [c.to_dict() for c in self.changes],
            "unfixed": [json_safe(f.to_dict()) for f in self.unfixed],
        }


def _box_tuple(box: Any) -> tuple[float, float, float, float]:
    return (box.x1, box.y1, box.x2, box.y2)


def fix_image(
    im: ImageAnnotation, fmt: str, *, min_box_size: float = 2.0, duplicate_iou: float = 0.95,
    drop_duplicates: bool = True, indices: Sequence[int] | None = None,
) -> tuple[ImageAnnotation, list[FixChange]]:
    """The image with its bad boxes clipped or dropped, and the list of changes made.

    ``indices``: each object's index in its annotation file (default: its position), for the changes.
    """
    ix = list(range(len(im.objects))) if indices is None else list(indices)
    changes: list[FixChange] = []
    kept: list[ObjectAnnotation] = []
    kept_idx: list[int] = []

    def change(action: str, reason: str, idx: int, before: Any, after: Any = None, detail: str = "") -> None:
        changes.append(FixChange(action, reason, im.path, im.source, ix[idx], _box_tuple(before),
                                 None if after is None else _box_tuple(after), detail))

    for idx, obj in enumerate(im.objects):
        problem = box_problem(fmt, obj.box)
        if problem:
            change("dropped", problem[0], idx, obj.box, detail=problem[3])
            continue
        box = obj.box
        if im.width > 0 and im.height > 0 and outside_by(box, im.width, im.height):
            box = box.clip(im.width, im.height)
            change("clipped", "box_outside_image", idx, obj.box, box)
        if min(box.width, box.height) < min_box_size - 1e-6:
            change("dropped", "box_tiny", idx, box, detail=f"{box.width:g} x {box.height:g} px after clipping"
                   if box is not obj.box else f"{box.width:g} x {box.height:g} px")
            continue
        kept.append(obj if box is obj.box else obj.with_box(box))
        kept_idx.append(idx)
    if drop_duplicates:
        dupes = {later: (first, iou) for first, later, iou in duplicate_pairs(kept, duplicate_iou, kept_idx)}
        for pos in range(len(kept) - 1, -1, -1):
            idx = kept_idx[pos]
            if idx in dupes:
                first, iou = dupes[idx]
                detail = f"duplicates object {ix[first]} (IoU {iou:.3f})"
                change("dropped", "box_duplicate", idx, kept[pos].box, detail=detail)
                del kept[pos], kept_idx[pos]
    changes.sort(key=lambda c: (c.object_index, c.action != "clipped"))
    return im.with_objects(kept), changes


def fix_dataset(
    report: ValidationReport, *, drop_duplicates: bool = True
) -> tuple[Dataset, list[FixChange]]:
    """The cleaned dataset (in memory) and every change, from a :class:`ValidationReport`.

    Objects the reader already left out (a box or class it could not read) are listed as dropped too,
    since they are not in the copy either.
    """
    ds = report.dataset
    if ds is None:
        raise InputError("the report holds no dataset to fix", file=report.source, show_value=False)
    settings = report.settings
    images: list[ImageAnnotation] = []
    changes = _reader_drops(report)
    for im in ds.images:
        if im.path in report.unreadable_images:
            reason = _image_reason(report, im)
            changes.append(FixChange("image_excluded", reason, im.path, im.source,
                                     detail="the image cannot be copied, so it is left out"))
            continue
        fixed, im_changes = fix_image(
            im, im.attributes.get("format", ds.format), min_box_size=settings.min_box_size,
            duplicate_iou=settings.duplicate_iou, drop_duplicates=drop_duplicates,
            indices=report.object_indices.get(im.path),
        )
        images.append(fixed)
        changes.extend(im_changes)
    return ds.with_images(images), changes


def _reader_drops(report: ValidationReport) -> list[FixChange]:
    by_source = {im.source: im.path for im in report.dataset.images} if report.dataset else {}
    changes = []
    for f in report.findings[: report.reader_findings]:
        if dropped_by_reader(f):
            where = f" [{f.field}]" if f.field else ""
            changes.append(FixChange("dropped", f.code, by_source.get(f.file, ""), f.file, f.object_index,
                                     detail=f"left out by the reader: {f.message or f.code}{where}"))
    return changes


def unfixed_findings(report: ValidationReport, changes: Sequence[FixChange]) -> tuple[Finding, ...]:
    """The fatal findings that no change resolved (they are still true of the copy)."""
    done = {(c.reason, c.file, c.object_index) for c in changes}
    gone: set[str] = set()  # files of images left out: what was wrong with them is moot
    for c in changes:
        if c.action == "image_excluded":
            gone.update(p for p in (c.file, c.image) if p)
            if report.dataset is not None:
                gone.add(str(report.dataset.root / c.image))
    return tuple(f for f in report.findings if f.severity is Severity.FATAL
                 and (f.code, f.file, f.object_index) not in done and f.file not in gone)


def _image_reason(report: ValidationReport, im: ImageAnnotation) -> str:
    image_file = str(report.dataset.image_path(im)) if report.dataset else im.path
    for f in report.findings:
        relevant = f.code in ("image_missing", "image_undecodable") or (f.code, f.field) == ("field_invalid",
                                                                                              "path")
        if relevant and f.file in (image_file, im.source, im.path):
            return f.code
    return "image_missing"


def check_output_folder(src_root: Path, out: Path) -> None:
    """Refuse an output folder that is the source or inside it (the source is never modified)."""
    src_r, out_r = Path(src_root).resolve(), Path(out).resolve()
    if out_r == src_r or src_r in out_r.parents or out_r in src_r.parents:
        raise InputError("the output folder must not be the source folder, lie inside it or contain it "
                         "(the source is never modified)", field="out", value=str(out))
    if out_r.is_file():
        raise InputError("the output folder is an existing file", field="out", value=str(out))


def check_paths(ds: Dataset, out: Path) -> None:
    """Every image path must stay inside OUT; refuse before writing anything (validation already left
    out the images whose path leads outside the dataset, so this is the last guard, not the filter)."""
    for im in ds.images:
        safe_join(out, im.path, source=im.source or im.path)


def write_fixed(
    report: ValidationReport,
    out: str | os.PathLike[str],
    *,
    to: str | None = None,
    layout: str | None = None,
    image_mode: str = "copy",
    drop_duplicates: bool = True,
    if_exists: str = "append",
    progress: bool = False,
) -> ValidationReport:
    """Write the cleaned copy to ``out`` (format ``to``, default the source's) and ``fix_report.json``.

    ``layout`` defaults to the source's when the format stays the same, else to the format's default.
    ``if_exists`` (``fail``, ``replace``, ``append``) and ``progress``: as in
    :func:`~workbench.datasets.io.save_dataset`.

    Returns the report with ``fix`` filled in. Raises :class:`InputError` before writing anything
    when ``out`` is the source or inside it, or when an image path would escape ``out``.
    """
    from .io import check_out_folder, dataset_folder, save_dataset

    ds = report.dataset
    if ds is None:
        raise InputError("the report holds no dataset to fix", file=report.source, show_value=False)
    out = Path(out)
    check_output_folder(ds.root, out)
    check_out_folder(out, if_exists)
    fixed, changes = fix_dataset(report, drop_duplicates=drop_duplicates)
    check_paths(fixed, out)
    fmt = to or ds.format
    if layout is None and fmt == ds.format:
        layout = ds.info.get("layout")
    unfixed = unfixed_findings(report, changes)
    fix = FixReport(out, fmt, tuple(changes), unfixed, len(fixed), fixed.num_objects)
    with dataset_folder(out, if_exists, command="validate --fix") as build:  # renamed in at the end
        save_dataset(fixed, build, format=fmt, image_mode=image_mode, layout=layout, if_exists="append",
                     progress=progress)
        atomic_write_json(build / FIX_REPORT_NAME, {"source": report.source, **fix.to_dict()})
    return dataclasses.replace(report, fix=fix)


def format_fix(fix: FixReport, *, max_rows: int = 20) -> str:
    """The terminal view of a fix: counts per change, the first changes, what is left unfixed."""
    lines = [f"fixed copy written to {fix.out} ({fix.format}): {fix.images_written} images, "
             f"{fix.objects_written} objects, {len(fix.changes)} changes"]
    for key, n in fix.counts().items():
        lines.append(f"  {n:6d}  {key}")
    for c in fix.changes[:max_rows]:
        obj = "" if c.object_index is None else f" object {c.object_index}"
        after = f" -> {_fmt(c.after)}" if c.after else ""
        before = f" {_fmt(c.before)}" if c.before else ""
        where = f"{c.file or c.image}{obj}"
        lines.append(f"  {c.action} ({c.reason}) {where}:{before}{after} {c.detail}".rstrip())
    if max_rows and len(fix.changes) > max_rows:
        lines.append(f"  ... and {len(fix.changes) - max_rows} more changes (all in {FIX_REPORT_NAME})")
    if fix.unfixed:
        lines.append(f"{len(fix.unfixed)} fatal findings no fix can resolve remain in the copy")
    return "\n".join(lines)


def _fmt(box: tuple[float, ...] | None) -> str:
    return "" if box is None else "[" + ", ".join(f"{v:g}" for v in box) + "]"
