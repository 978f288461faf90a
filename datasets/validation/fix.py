"""``lwb validate --fix OUT``: a cleaned copy of a dataset, with every change counted and listed.

What the fix does, box by box (it never drops a whole image for a bad box):

- a box with a NaN or infinite coordinate, an inverted box and a zero-area box are dropped, and so
  is a box wholly outside the image or reaching past it by more than the image's size (``1e308``);
- a box outside the image is clipped to it; if what is left is under ``min_box_size`` px wide or
  high, it is dropped (so are tiny boxes inside the image);
- an annotation whose size disagrees with its image file gets the file's size (its boxes are then
  judged against that size), unless it matches the stored size of an EXIF-rotated photo: its
  boxes are then likely in the unrotated frame, and that is left unfixed;
- of two same-class boxes with IoU >= ``duplicate_iou``, the later one is dropped (as Ultralytics
  drops duplicate labels), unless ``drop_duplicates=False``.

An image that is missing or cannot be decoded cannot be copied, so it is left out of the copy and
listed. Findings no fix can resolve (an unknown class, a repeated unique landmark, an unparsable
file, two COCO images with one id) are listed as ``unfixed``; :func:`repair` with
``skip_invalid=True`` (``--skip-invalid`` of the writing commands) leaves those out. The source is never
written to: the output folder may not be the source or lie inside it, and every image path is
checked with :func:`workbench.core.io_utils.safe_join` before anything is written, so a ``../../x.jpg``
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

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_write_json, safe_join

from ..findings import Finding, Severity
from ..imageinfo import read_image_info
from ..io import check_out_folder, dataset_folder, save_dataset
from .box_checks import box_problem, duplicate_pairs, far_outside, outside_by
from .report import json_safe
from .validate import ValidationReport, dropped_by_reader

FIX_REPORT_NAME = "fix_report.json"


@dataclass(frozen=True)
class FixChange:
    """One change: ``action`` is ``clipped``, ``dropped``, ``resized`` (the image's real size replaced
    the annotation's), ``image_excluded`` or ``skipped`` (left out by ``--skip-invalid``); ``reason``
    is a finding code.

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
        problem = box_problem(fmt, obj.box) or far_outside(obj.box, im.width, im.height, fmt)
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
    done = repair(report, drop_duplicates=drop_duplicates)
    return done.dataset, list(done.changes)


@dataclass(frozen=True)
class Repair:
    """What :func:`repair` made of a report: the dataset to write, every change, what is left.

    ``unresolved``: the fatal findings still true of ``dataset`` (a writing command stops on them).
    """

    dataset: Dataset
    changes: tuple[FixChange, ...]
    unresolved: tuple[Finding, ...]

    def counts(self, action: str | None = None) -> dict[str, int]:
        picked = [c for c in self.changes if action is None or c.action == action]
        return dict(Counter(f"{c.action}:{c.reason}" for c in picked).most_common())


class _Ledger:
    """The changes made so far and the findings they resolve (by their index in the report)."""

    def __init__(self, report: ValidationReport) -> None:
        self.report = report
        n = len(report.findings)
        self.subjects = report.subjects if len(report.subjects) == n else ((None, None),) * n
        self.changes: list[FixChange] = []
        self.resolved: set[int] = set()
        self.fatal: dict[tuple[str | None, int | None], list[int]] = {}
        for i, (f, subject) in enumerate(zip(report.findings, self.subjects)):
            if f.severity is Severity.FATAL:
                self.fatal.setdefault(subject, []).append(i)

    def open(self, subject: tuple[str | None, int | None]) -> list[Finding]:
        """The fatal findings about ``subject`` that no change resolved yet."""
        return [self.report.findings[i] for i in self.fatal.get(subject, []) if i not in self.resolved]

    def resolve(self, path: str, positions: Sequence[int | None] | None = None) -> None:
        """Mark resolved the fatal findings about image ``path`` (all, or those of ``positions``)."""
        for (p, pos), idxs in self.fatal.items():
            if p == path and (positions is None or pos in positions):
                self.resolved.update(idxs)

    def unresolved(self) -> tuple[Finding, ...]:
        left = sorted(i for idxs in self.fatal.values() for i in idxs if i not in self.resolved)
        return tuple(self.report.findings[i] for i in left)


def repair(
    report: ValidationReport, *, fix: bool = True, skip_invalid: bool = False, drop_duplicates: bool = True
) -> Repair:
    """Apply ``--fix`` (repairs, as the module docstring lists) and/or ``--skip-invalid`` to a report.

    ``skip_invalid`` leaves out each object with a fatal finding (the image's other objects stay)
    and each image with a fatal finding of its own (missing, undecodable, size disagreeing with the
    file, a path outside the dataset); what the reader already left out is counted as ``skipped``.
    With both, a fix comes first and ``skip_invalid`` takes what no fix can resolve. With neither,
    nothing changes and every fatal finding is ``unresolved``.
    """
    ds = report.dataset
    if ds is None:
        raise InputError("the report holds no dataset to fix", file=report.source, show_value=False)
    ledger = _Ledger(report)
    if fix or skip_invalid:
        _reader_drops(ledger, "dropped" if fix else "skipped", skip_invalid)
    images: list[ImageAnnotation] = []
    for im in ds.images:
        kept = _repair_image(ledger, im, fix=fix, skip_invalid=skip_invalid, drop_duplicates=drop_duplicates)
        if kept is not None:
            images.append(kept)
    return Repair(ds.with_images(images), tuple(ledger.changes), ledger.unresolved())


def _repair_image(ledger: _Ledger, im: ImageAnnotation, *, fix: bool, skip_invalid: bool,
                  drop_duplicates: bool) -> ImageAnnotation | None:
    """One image after the fix and/or skip (None: left out), recording changes in ``ledger``."""
    report = ledger.report
    ds = report.dataset
    assert ds is not None
    if (fix or skip_invalid) and im.path in report.unreadable_images:
        ledger.changes.append(FixChange("image_excluded" if fix else "skipped", _image_reason(report, im),
                                        im.path, im.source, detail="the image cannot be copied, so it is "
                                        "left out"))
        ledger.resolve(im.path)
        return None
    if fix and any(f.code == "size_mismatch" for f in ledger.open((im.path, None))):
        im = _true_size(ledger, im)
    if skip_invalid and ledger.open((im.path, None)):
        reasons = sorted({f.code for f in ledger.open((im.path, None))})
        ledger.changes.append(FixChange("skipped", reasons[0], im.path, im.source,
                                        detail=f"left out: {', '.join(reasons)}"))
        ledger.resolve(im.path)
        return None
    ix = first_ix = list(report.object_indices.get(im.path, range(len(im.objects))))
    if fix:
        settings = report.settings
        fixed, changes = fix_image(im, im.attributes.get("format", ds.format),
                                   min_box_size=settings.min_box_size, duplicate_iou=settings.duplicate_iou,
                                   drop_duplicates=drop_duplicates, indices=ix)
        ledger.changes.extend(changes)
        gone = {c.object_index for c in changes if c.action == "dropped"}
        ledger.resolve(im.path, [pos for pos, i in enumerate(ix) if i in gone])
        ix = [i for i in ix if i not in gone]  # the file index of each object of `fixed`, in order
        im = fixed
    if skip_invalid:
        im = _skip_objects(ledger, im, ix, first_ix)
    return im


def _true_size(ledger: _Ledger, im: ImageAnnotation) -> ImageAnnotation:
    """``im`` with the size of its image file, unless the annotation matches the stored, unrotated
    size of an EXIF-rotated photo (its boxes are then likely in that frame: no size is a fix)."""
    ds = ledger.report.dataset
    assert ds is not None
    try:
        info = read_image_info(ds.image_path(im))
    except InputError:
        return im
    if info.swaps_axes and (im.width, im.height) == (info.raw_width, info.raw_height):
        return im
    ledger.changes.append(FixChange("resized", "size_mismatch", im.path, im.source,
                                    detail=f"size {im.width}x{im.height} -> {info.width}x{info.height}, "
                                           "the image file's"))
    # the size finding is resolved, and so are the boxes judged against the wrong size (box_far_outside):
    # fix_image judges them again against the true one
    for (path, _), idxs in ledger.fatal.items():
        if path == im.path:
            ledger.resolved.update(i for i in idxs
                                   if ledger.report.findings[i].code in ("size_mismatch", "box_far_outside"))
    return dataclasses.replace(im, width=info.width, height=info.height)


def _skip_objects(ledger: _Ledger, im: ImageAnnotation, ix: Sequence[int], first_ix: Sequence[int]
                  ) -> ImageAnnotation:
    """``im`` without the objects that still have a fatal finding. ``ix``: the file index of each
    object of ``im``; ``first_ix``: that of each object as the report read it (findings' positions)."""
    position = {i: pos for pos, i in enumerate(first_ix)}
    kept = []
    for obj, i in zip(im.objects, ix):
        problems = ledger.open((im.path, position[i]))
        if problems:
            ledger.changes.append(FixChange("skipped", problems[0].code, im.path, im.source, i,
                                            _box_tuple(obj.box), detail=problems[0].message))
            ledger.resolve(im.path, [position[i]])
        else:
            kept.append(obj)
    return im.with_objects(kept)


def _reader_drops(ledger: _Ledger, action: str, skip_invalid: bool) -> None:
    """What the reader left out, as changes: objects it could not read (a fix counts them as dropped)
    and, with ``skip_invalid``, the files and entries it could not use at all."""
    report = ledger.report
    by_source = {im.source: im.path for im in report.dataset.images} if report.dataset else {}
    for i, f in enumerate(report.findings[: report.reader_findings]):
        unattributed = ledger.subjects[i] == (None, None) and f.severity is Severity.FATAL
        if dropped_by_reader(f) or (skip_invalid and unattributed):
            where = f" [{f.field}]" if f.field else ""
            kind = action if dropped_by_reader(f) else "skipped"
            ledger.changes.append(FixChange(kind, f.code, by_source.get(f.file, ""), f.file, f.object_index,
                                            detail=f"left out by the reader: {f.message or f.code}{where}"))
            ledger.resolved.add(i)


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
    ds = report.dataset
    if ds is None:
        raise InputError("the report holds no dataset to fix", file=report.source, show_value=False)
    out = Path(out)
    check_output_folder(ds.root, out)
    check_out_folder(out, if_exists, "validate --fix")
    done = repair(report, drop_duplicates=drop_duplicates)
    fixed = done.dataset
    check_paths(fixed, out)
    fmt = to or (ds.format if ds.format in ("voc", "yolo", "coco") else "coco")  # CVAT XML is read only
    if layout is None and fmt == ds.format:
        layout = ds.info.get("layout")
    fix = FixReport(out, fmt, done.changes, done.unresolved, len(fixed), fixed.num_objects)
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
    lines += [f"  {change_line(c)}" for c in fix.changes[:max_rows]]
    if max_rows and len(fix.changes) > max_rows:
        lines.append(f"  ... and {len(fix.changes) - max_rows} more changes (all in {FIX_REPORT_NAME})")
    if fix.unfixed:
        lines.append(f"{len(fix.unfixed)} fatal findings no fix can resolve remain in the copy")
    return "\n".join(lines)


def change_line(c: FixChange) -> str:
    """One change as the terminal shows it: action (reason) where: before -> after detail."""
    obj = "" if c.object_index is None else f" object {c.object_index}"
    after = f" -> {_fmt(c.after)}" if c.after else ""
    before = f" {_fmt(c.before)}" if c.before else ""
    return f"{c.action} ({c.reason}) {c.file or c.image}{obj}:{before}{after} {c.detail}".rstrip()


def _fmt(box: tuple[float, ...] | None) -> str:
    return "" if box is None else "[" + ", ".join(f"{v:g}" for v in box) + "]"
