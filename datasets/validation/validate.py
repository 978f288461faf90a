"""Dataset validation: read everything, report every problem (``lwb validate``).

:func:`validate` loads a dataset leniently (the readers record file-level problems such as an
unparsable file or a label without an image in a :class:`~workbench.datasets.findings.Findings`
instead of raising) and then checks every image and every box. Nothing stops at the first
problem; each finding carries a stable code, the file, the object index, the field, the value and a
severity (codes and severities live in :mod:`workbench.datasets.findings`).

Degenerate boxes are judged in the coordinates the user wrote. A LabelImg box with ``xmin == xmax``
is a click without a drag: in the workbench's continuous convention it is one pixel wide
(``x1 = xmin - 1``), but in the file it has zero width, and that is what the user must go and fix.
So for VOC sources the width checked for ``box_zero_area``/``box_inverted`` is ``xmax - xmin``;
``box_tiny`` and ``box_outside_image`` use the continuous box (pixels are pixels).

Image checks read only headers (:func:`~workbench.datasets.imageinfo.read_image_info`) and the
last 4 KB of each JPEG (a JPEG cut short has no end marker there, and only such a file is then
decoded) unless ``decode_images=True``, which decodes every image in full on a few threads (slow,
but it also finds corrupt data in complete files and truncated PNGs).
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.config import to_dict

from ..categories import describe_class, empty_classes
from ..findings import CODES, Finding, Findings, Severity, _finding
from ..io import load_dataset
from .box_checks import object_findings
from .image_checks import check_image
from .report import SEVERITY_ORDER, findings_frame, format_report, json_safe, write_csv, write_json
from .settings import ValidateSettings

__all__ = [
    "ValidateSettings", "ValidationReport", "findings_frame", "format_report", "validate", "write_csv",
    "write_json",
]

@dataclass(frozen=True)
class ValidationReport:
    """Everything :func:`validate` found. ``exit_code`` is 1 when any finding is fatal, else 0.

    ``object_indices`` maps an image ``path`` to the index in its annotation file of each of its
    objects, for the images from which the reader left out objects it could not read (elsewhere
    object ``i`` is the file's object ``i``). ``unreadable_images`` holds the ``path`` of each image
    that is missing, cannot be decoded or lies outside the dataset folder (a fix cannot copy those).
    ``reader_findings``: how many of the first findings came from the reader. ``subjects`` holds,
    for each finding, what it is about: ``(image path, position in that image's objects)``, ``(image
    path, None)`` for the image itself, or ``(None, None)`` for what is not in the dataset (a file
    the reader could not use, an object it left out); fixes and ``--skip-invalid`` act on these.
    ``fix`` is filled by :func:`workbench.datasets.validation.fix.write_fixed`.
    """

    source: str
    dataset: Dataset | None
    findings: tuple[Finding, ...]
    settings: ValidateSettings
    unreadable_images: frozenset[str] = frozenset()
    reader_findings: int = 0  # the first ones came from the reader
    object_indices: Mapping[str, tuple[int, ...]] = field(default_factory=dict)
    fix: Any = None  # FixReport, kept untyped here so that fix.py can import this module
    subjects: tuple[tuple[str | None, int | None], ...] = ()

    @property
    def num_images(self) -> int:
        return 0 if self.dataset is None else len(self.dataset)

    @property
    def num_objects(self) -> int:
        return 0 if self.dataset is None else self.dataset.num_objects

    @property
    def fatal(self) -> list[Finding]:
        return [f for f in self.findings if f.severity is Severity.FATAL]

    @property
    def ok(self) -> bool:
        return not self.fatal

    @property
    def exit_code(self) -> int:
        return 0 if self.ok else 1

    def counts(self) -> dict[str, int]:
        """Findings per code, fatal codes first, then by count."""
        by_code = Counter(f.code for f in self.findings)
        return dict(sorted(by_code.items(), key=lambda kv: (SEVERITY_ORDER[CODES[kv[0]][0]], -kv[1], kv[0])))

    def codes(self) -> set[str]:
        return {f.code for f in self.findings}

    def of_code(self, code: str) -> list[Finding]:
        return [f for f in self.findings if f.code == code]

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "format": None if self.dataset is None else self.dataset.format,
            "summary": {
                "images": self.num_images,
                "objects": self.num_objects,
                "findings": len(self.findings),
                "fatal": len(self.fatal),
                "by_code": {
                    code: {"count": n, "severity": CODES[code][0].value, "description": CODES[code][1]}
                    for code, n in self.counts().items()
                },
            },
            "settings": to_dict(self.settings),
            "findings": [json_safe(f.to_dict()) for f in self.findings],
            "fix": None if self.fix is None else self.fix.to_dict(),
        }


# --- the entry point ---------------------------------------------------------------------------


def validate(
    src: str | os.PathLike[str] | Dataset,
    settings: ValidateSettings | None = None,
    *,
    format: str | None = None,
    layout: str | None = None,
    classes: Sequence[str] | None = None,
    progress: bool = False,
) -> ValidationReport:
    """Read ``src`` (a dataset folder in any supported layout, or a :class:`Dataset`) and check it all.

    ``settings`` (default ``ValidateSettings()``) say what is checked and how; ``format``, ``layout``
    and ``classes`` go to :func:`workbench.datasets.io.load_dataset`. Folder-level checks (unparsable
    files, images without labels, labels without images, classes of the class list that no object
    uses) are only made when ``src`` is a path.
    """
    settings = settings or ValidateSettings()
    findings = Findings()
    if isinstance(src, Dataset):
        ds, source = src, str(src.root)
    else:
        ds = load_dataset(
            src, format=format, layout=layout, classes=classes, findings=findings, progress=progress
        )
        source = str(src)
    unique = settings.unique_set(ds.classes)
    n_reader = len(findings)
    indices = source_indices(ds, findings)
    out = _Collector(findings, reader_subjects(ds, findings, indices))
    unreadable = _check_images(ds, settings, out, progress=progress)
    for im in ds.images:
        for pos, kwargs in object_findings(ds, im, settings, unique, indices.get(im.path)):
            out.add(subject=(im.path, pos), **kwargs)
    if not isinstance(src, Dataset):  # a check of the source's class list (a file's categories, names)
        for kwargs in unused_class_findings(ds):
            out.add(**kwargs)
    return ValidationReport(source, ds, tuple(findings), settings, frozenset(unreadable), n_reader, indices,
                            subjects=tuple(out.subjects))


def unused_class_findings(ds: Dataset) -> list[dict[str, Any]]:
    """A ``class_unused`` (info) finding for each class that no object of ``ds`` uses.

    Often on purpose (a landmark not captured yet), but Roboflow writes its project's name as an
    unused category 0, which becomes class 0 of every YOLO or VOC export: say so, never silently.
    """
    empty = empty_classes(ds)
    if not empty or not ds.images:
        return []
    file = str(ds.info.get("source") or ds.root)
    field = "categories" if ds.format == "coco" else "classes"
    return [_finding("class_unused", file, field=field, value=name,
                     message=f"class {describe_class(ds, name)} has no objects in any image; lwb convert "
                             "--drop-empty-classes leaves it out (and renumbers the classes after it)")
            for name in empty]


_DROPPING = frozenset({"value_not_finite", "class_id_out_of_range", "field_invalid", "id_duplicate"})
_KEPT_FIELDS = frozenset({"truncated", "difficult", "occluded"})  # a bad flag is reported, the object kept


def dropped_by_reader(finding: Finding) -> bool:
    """Whether a reader finding says the object was left out (its box or class could not be read)."""
    if finding.code not in _DROPPING:
        return False
    if finding.object_index is not None:
        return finding.field not in _KEPT_FIELDS
    return (finding.field or "").startswith("annotations[")  # COCO: the annotation entry is left out


def source_indices(ds: Dataset, findings: Iterable[Finding]) -> dict[str, tuple[int, ...]]:
    """For each image whose reader left objects out: the file index of each object it kept."""
    dropped: dict[str, set[int]] = {}
    for f in findings:
        if f.object_index is not None and f.file is not None and dropped_by_reader(f):
            dropped.setdefault(f.file, set()).add(f.object_index)
    out = {}
    for im in ds.images:
        gone = dropped.get(im.source or "")
        if gone:
            kept = [i for i in range(len(im.objects) + len(gone)) if i not in gone]
            out[im.path] = tuple(kept[: len(im.objects)])
    return out


def reader_subjects(ds: Dataset, findings: Iterable[Finding], indices: Mapping[str, Sequence[int]]
                    ) -> list[tuple[str | None, int | None]]:
    """What each reader finding is about (see :class:`ValidationReport`'s ``subjects``).

    A finding names its annotation file; that file is an image's only when no other image was read
    from it (a COCO JSON holds many images, so its findings stay unattributed).
    """
    owners: dict[str, list[ImageAnnotation]] = {}
    for im in ds.images:
        if im.source:
            owners.setdefault(im.source, []).append(im)
    subjects: list[tuple[str | None, int | None]] = []
    for f in findings:
        ims = owners.get(f.file or "", [])
        if len(ims) != 1 or dropped_by_reader(f):
            subjects.append((None, None))
            continue
        im = ims[0]
        if f.object_index is None:
            subjects.append((im.path, None))
            continue
        kept = list(indices.get(im.path, range(len(im.objects))))
        subjects.append((im.path, kept.index(f.object_index)) if f.object_index in kept else (None, None))
    return subjects


class _Collector:
    """Adds findings, skipping one the reader already recorded (same code, file, object and field),
    and keeps what each one is about (``subjects``, parallel to the findings)."""

    def __init__(self, findings: Findings, subjects: list[tuple[str | None, int | None]]) -> None:
        self.findings = findings
        self.subjects = subjects
        self.seen = {(f.code, f.file, f.object_index, f.field) for f in findings}
        self.files_missing = {f.file for f in findings if f.code in ("label_orphan", "image_missing")}

    def add(self, code: str, subject: tuple[str | None, int | None] = (None, None), **kwargs: Any) -> None:
        # Only the reader's findings are skipped: a COCO file holds many images, so two images' object 0
        # share code, file, index and field, and both are findings (adding the key here hid the second).
        key = (code, kwargs.get("file"), kwargs.get("object_index"), kwargs.get("field"))
        if key in self.seen:
            return
        self.findings.add(code, **kwargs)
        self.subjects.append(subject)


# --- image checks ------------------------------------------------------------------------------


def _check_images(ds: Dataset, settings: ValidateSettings, out: _Collector, *, progress: bool) -> set[str]:
    """Run :func:`check_image` on every image (threads when decoding); return the unreadable paths."""
    images = ds.images
    follow = settings.follow_symlinks
    if progress:
        from tqdm import tqdm

        # disable=None: a bar on a terminal only, never in logs
        images = tqdm(images, desc="validate", unit="img", leave=False, disable=None)
    if settings.decode_images:
        workers = settings.workers or min(8, os.cpu_count() or 1)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(lambda im: check_image(ds, im, decode=True, follow_symlinks=follow),
                                    images))
    else:
        results = [check_image(ds, im, follow_symlinks=follow) for im in images]
    unreadable: set[str] = set()
    for im, found in zip(ds.images, results):
        for kwargs in found:
            if kwargs["code"] in ("image_missing", "image_undecodable") or kwargs["field"] == "path":
                unreadable.add(im.path)
                if kwargs["code"] == "image_missing" and (im.source in out.files_missing):
                    continue  # the reader already said this label has no image
            out.add(subject=(im.path, None), **kwargs)
    return unreadable
