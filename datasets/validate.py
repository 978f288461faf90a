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

import math
import os
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.boxes import Box, box_iou, xyxy_to_coco, xyxy_to_voc
from workbench.core.config import require, suggest, to_dict
from workbench.core.errors import ConfigError, InputError
from workbench.core.images import check_image_size, check_regular_file, image_format
from workbench.core.io_utils import escapes_lexically, safe_join

from .findings import CODES, Finding, Findings, Severity
from .imageinfo import ImageInfo, read_image_info
from .validate_report import SEVERITY_ORDER, findings_frame, format_report, json_safe, write_csv, write_json

__all__ = [
    "ValidateSettings", "ValidationReport", "box_problem", "check_image", "check_objects", "decode_problem",
    "duplicate_pairs", "far_outside", "findings_frame", "format_report", "object_findings", "outside_by",
    "source_box", "validate", "write_csv", "write_json",
]

_EPS = 1e-6  # coordinates are floats; a box ending at width + 1e-9 is not outside the image
# YOLO's 6 decimals put a box that ends at the border up to ~1e-6 * size past it (0.0003 px at 640 px):
# that is the format's rounding, not an annotator's slip, and must not drown the real findings.
_OUTSIDE_TOLERANCE_PX = 0.01
_MODE_NAMES = {
    "1": "bilevel (1-bit)", "L": "grayscale", "LA": "grayscale with alpha", "P": "palette",
    "PA": "palette with alpha", "RGBA": "RGB with alpha", "CMYK": "CMYK", "YCbCr": "YCbCr",
    "I": "32-bit integer grayscale", "I;16": "16-bit grayscale", "I;16B": "16-bit grayscale",
    "I;16L": "16-bit grayscale", "F": "32-bit float grayscale", "RGB;16": "16-bit RGB",
    "RGBA;16": "16-bit RGB with alpha",
}


@dataclass(frozen=True)
class ValidateSettings:
    """How strict :func:`validate` is.

    Parameters
    ----------
    unique_classes : bool or tuple of str, default=False
        True when every class is a unique site landmark (at most one per image), or the names of the
        unique ones; a repeat is a fatal ``unique_class_repeated`` finding. False, since an ordinary
        dataset may show several objects of a class in one image.
    decode_images : bool, default=False
        Decode every image in full, on ``workers`` threads: slow, but it also finds corrupt data in
        complete files and truncated PNGs. False reads headers only, and the last 4 KB of each JPEG
        (see the module docstring). benchmarks/import_speed.py (``--decode``) times both against
        issue 2's goal.
    duplicate_iou : float, default=0.95
        Two boxes of one class with at least this IoU are duplicates (``box_duplicate``; ``--fix``
        drops the later one). 0.95 takes (nearly) identical boxes only, not two objects that overlap.
    min_box_size : float, default=2.0
        Boxes narrower or lower than this (px) are tiny (``box_tiny``; ``--fix`` drops them).
    workers : int, default=0
        Threads for full decoding (``decode_images``); 0 = one per CPU, at most 8.
    follow_symlinks : bool, default=True
        An image that is a link leading outside the dataset is read when it is an image by its content
        (``image_symlink``, info); False refuses it (``field_invalid``), as before links were followed.
    """

    unique_classes: bool | tuple[str, ...] = False
    decode_images: bool = False
    duplicate_iou: float = 0.95
    min_box_size: float = 2.0
    workers: int = 0
    follow_symlinks: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.unique_classes, bool):
            object.__setattr__(self, "unique_classes", tuple(self.unique_classes))
        require(0.0 < self.duplicate_iou <= 1.0, "duplicate_iou", "be in (0, 1]", self.duplicate_iou)
        require(self.min_box_size >= 0.0, "min_box_size", "be >= 0", self.min_box_size)
        require(self.workers >= 0, "workers", "be >= 0", self.workers)

    def unique_set(self, classes: Sequence[str]) -> frozenset[str]:
        if self.unique_classes is True:
            return frozenset(classes)
        if self.unique_classes is False:
            return frozenset()
        for name in self.unique_classes:
            if name not in classes:
                raise ConfigError(
                    f"unique_classes names a class that is not in the class list.{suggest(name, classes)}",
                    field="unique_classes",
                    value=name,
                )
        return frozenset(self.unique_classes)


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
    ``fix`` is filled by :func:`workbench.datasets.fix.write_fixed`.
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
        from .io import load_dataset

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
    from .categories import describe_class, empty_classes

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


def _finding(code: str, file: str | None, *, object_index: int | None = None, field: str | None = None,
             value: Any = None, message: str = "") -> dict[str, Any]:
    return {"code": code, "file": file, "object_index": object_index, "field": field, "value": value,
            "message": message}


def check_image(ds: Dataset, im: ImageAnnotation, *, decode: bool = False,
                follow_symlinks: bool = True) -> list[dict[str, Any]]:
    """Findings about one image file: missing, undecodable, size disagreeing, not RGB.

    An image reached through a symbolic link that leads outside the dataset folder (the workbench's
    own ``--link symlink`` output, an ``images/`` folder on shared storage) is followed and noted
    (``image_symlink``), and must be an image by its content; with ``follow_symlinks=False`` it is
    refused, as a path written with ``..`` always is.
    """
    ann_file = im.source or im.path
    leaves = escapes_lexically(im.path)
    linked = False
    if not leaves:
        try:
            safe_join(ds.root, im.path, source=ann_file)
        except InputError:
            linked, leaves = True, not follow_symlinks
    if leaves:
        how = " through a symbolic link (--no-follow-symlinks)" if linked else ""
        return [_finding("field_invalid", ann_file, field=_entry_field(im, "path"), value=im.path,
                         message=f"image path leads outside the dataset folder{how}; it is not read, and a "
                                 "fix leaves the image out")]
    path = ds.image_path(im)  # unresolved, as the user wrote it (symlinked images stay readable)
    image_file = str(path)
    if linked and path.is_file():
        target = os.path.realpath(path)
        if image_format(path) is None:
            return [_finding("image_undecodable", image_file, field="path", value=target,
                             message="a symbolic link to a file that is not an image by its content; it is "
                                     "never copied or linked into an output")]
    notes = [_finding("image_symlink", image_file, field="link", value=os.path.realpath(path),
                      message="image is a symbolic link to a file outside the dataset folder (followed)")
             ] if linked and path.is_file() else []
    return notes + _check_image_file(ds, im, path, ann_file, decode)


def _check_image_file(ds: Dataset, im: ImageAnnotation, path: Path, ann_file: str,
                      decode: bool) -> list[dict[str, Any]]:
    image_file = str(path)
    if path.exists() and not path.is_file():  # a FIFO would block the read forever
        try:
            check_regular_file(path)
        except InputError as exc:
            return [_finding("image_undecodable", image_file, field="path", value=im.path,
                             message=exc.reason)]
    if not path.is_file():
        return [_finding("image_missing", ann_file, field=_entry_field(im, "path"), value=im.path,
                         message=f"the annotated image {im.path} does not exist under {ds.root}")]
    try:
        info = read_image_info(path)
    except Exception as exc:  # InputError from the header reader, or anything Pillow throws
        reason = getattr(exc, "reason", None) or str(exc)
        return [_finding("image_undecodable", image_file, field="header", value=im.path, message=reason)]
    try:
        check_image_size(path, info.raw_width, info.raw_height)
    except InputError as exc:
        return [_finding("image_undecodable", image_file, field="size", value=f"{info.width}x{info.height}",
                         message=exc.reason)]
    found = []
    # Without --decode, a JPEG with no end marker in its last 4 KB (a cut download or copy) is decoded
    # to be sure: data appended after the image (motion photos) decodes fine and is no finding.
    if decode or (info.format == "JPEG" and not _jpeg_has_end_marker(path)):
        problem = decode_problem(path, info)
        if problem:
            found.append(_finding("image_undecodable", image_file, field="pixels", value=im.path,
                                  message=problem))
    mismatch = _size_mismatch(im, info)
    if mismatch:
        if _coco_entry(im):  # one JSON holds every image: name the image, and its entry in the JSON
            found.append(_finding("size_mismatch", image_file, field=_entry_field(im, "size"),
                                  value=f"{im.width}x{im.height}", message=f"{mismatch} (COCO entry "
                                  f"{_entry_field(im, 'size')} in {ann_file})"))
        else:
            found.append(_finding("size_mismatch", ann_file, field="size", value=f"{im.width}x{im.height}",
                                  message=mismatch))
    if info.invalid_orientation is not None:
        found.append(_finding("exif_orientation_invalid", image_file, field="exif_orientation",
                              value=info.invalid_orientation,
                              message=f"EXIF orientation {info.invalid_orientation!r} is not one of 1..8: "
                                      "read as 1 (not rotated), as Pillow, OpenCV and Ultralytics read it; "
                                      "check that the image is shown the right way up"))
    mode = _colour_mode(path, info)
    if mode != "RGB":
        name = _MODE_NAMES.get(mode, mode)
        found.append(_finding("color_mode", image_file, field="mode", value=mode,
                              message=f"image is {name} ({mode}), not 8-bit RGB"))
    return found


def _coco_entry(im: ImageAnnotation) -> bool:
    """Whether ``im`` was read from a COCO JSON (which holds many images), not a file of its own."""
    return im.attributes.get("coco_id") is not None and (im.source or "").lower().endswith(".json")


def _entry_field(im: ImageAnnotation, field: str) -> str:
    """``field``, or for an image of a COCO JSON where in the JSON it is (``images[id=7].file_name``),
    so that the findings of two images of one file differ and each can be found there."""
    if not _coco_entry(im):
        return field
    key = {"path": "file_name", "size": "width/height"}.get(field, field)
    return f"images[id={im.attributes['coco_id']}].{key}"


def _size_mismatch(im: ImageAnnotation, info: ImageInfo) -> str:
    if (im.width, im.height) == (info.width, info.height):
        return ""
    text = f"annotation says {im.width}x{im.height}, the image is {info.width}x{info.height}"
    if info.exif_orientation != 1:
        raw = f"{info.raw_width}x{info.raw_height}"
        text += f" as shown (EXIF orientation {info.exif_orientation}; stored {raw})"
        if (im.width, im.height) == (info.raw_width, info.raw_height) and info.swaps_axes:
            text += "; the annotation matches the stored, unrotated size"
    return text


def _colour_mode(path: Path, info: ImageInfo) -> str:
    """Pillow's mode, except that a 16-bit-per-channel PNG (which Pillow opens as RGB) says so."""
    if info.format == "PNG" and info.mode in ("RGB", "RGBA"):
        with open(path, "rb") as fh:
            head = fh.read(26)
        # PNG signature (8) + IHDR length/type (8) + width/height (8), then the bit depth byte
        if len(head) == 26 and head[:8] == b"\x89PNG\r\n\x1a\n" and head[24] == 16:
            return f"{info.mode};16"
    return info.mode


def decode_problem(path: str | os.PathLike[str], info: ImageInfo | None = None) -> str:
    """Decode the whole image; return why it failed ('' when it decodes cleanly)."""
    from PIL import Image, ImageFile

    # If some library set ImageFile.LOAD_TRUNCATED_IMAGES, load() no longer fails on a cut JPEG;
    # the end-marker check below still catches it. Otherwise a clean load() is the proof: a file
    # with data after its end marker (a phone's motion photo) is not truncated.
    try:
        with Image.open(path) as img:
            fmt = img.format
            img.load()
    except Exception as exc:
        return f"cannot decode the pixels ({exc})"
    jpeg = (fmt or (info.format if info else None)) == "JPEG"
    if jpeg and ImageFile.LOAD_TRUNCATED_IMAGES and not _jpeg_has_end_marker(path):
        return "JPEG has no end-of-image marker: the file is truncated"
    return ""


def _jpeg_has_end_marker(path: str | os.PathLike[str]) -> bool:
    # Cameras pad some files after the EOI marker (FFD9), so look in the last 4 KB, not the last 2 bytes
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        size = fh.tell()
        fh.seek(max(0, size - 4096))
        return b"\xff\xd9" in fh.read()


# --- box checks --------------------------------------------------------------------------------


def source_box(fmt: str, box: Box) -> tuple[float, float, float, float]:
    """The box as the source format writes it (VOC: 1-based xmin, ymin, xmax, ymax; COCO: x, y, w, h)."""
    if fmt == "voc":
        return tuple(float(v) for v in xyxy_to_voc(box.to_array()))  # type: ignore[return-value]
    if fmt == "coco":
        return tuple(float(v) for v in xyxy_to_coco(box.to_array()))  # type: ignore[return-value]
    return (box.x1, box.y1, box.x2, box.y2)


def _names(fmt: str) -> tuple[str, str, str, str]:
    return {"voc": ("xmin", "ymin", "xmax", "ymax"), "coco": ("x", "y", "width", "height")}.get(
        fmt, ("x1", "y1", "x2", "y2"))


def box_problem(fmt: str, box: Box) -> tuple[str, str, Any, str] | None:
    """(code, field, value, message) for a box that is non-finite, inverted or of zero area, else None.

    Judged in the source's own coordinates (see the module docstring), so that LabelImg's
    ``xmin == xmax`` is zero width, as the user sees it in the file.
    """
    names = _names(fmt)
    values = source_box(fmt, box)
    for name, v in zip(names, values):
        if not math.isfinite(v):
            return ("value_not_finite", name, v, f"{name} is {v}")
    if fmt == "coco":  # x, y, w, h: the extent is written, not the far corner
        return _coco_problem(values, names)
    x1, y1, x2, y2 = values
    for lo, hi, i in ((x1, x2, 0), (y1, y2, 1)):
        if hi < lo - _EPS:
            return ("box_inverted", names[i + 2], _fmt_box(values),
                    f"{names[i + 2]} {hi:g} < {names[i]} {lo:g}")
    if x2 - x1 <= _EPS or y2 - y1 <= _EPS:
        what = [f"{names[i + 2]} == {names[i]} ({hi:g})" for lo, hi, i in ((x1, x2, 0), (y1, y2, 1))
                if hi - lo <= _EPS]
        return ("box_zero_area", "box", _fmt_box(values), " and ".join(what) + ": the box has no area")
    return None


def _coco_problem(values: Sequence[float], names: Sequence[str]) -> tuple[str, str, Any, str] | None:
    for name, v in zip(names[2:], values[2:]):
        if v < -_EPS:
            return ("box_inverted", name, _fmt_box(values), f"{name} {v:g} < 0")
    zero = [name for name, v in zip(names[2:], values[2:]) if v <= _EPS]
    if zero:
        return ("box_zero_area", "bbox", _fmt_box(values), " and ".join(f"{n} == 0" for n in zero)
                + ": the box has no area")
    return None


def _fmt_box(values: Sequence[float]) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"


def outside_by(box: Box, width: float, height: float) -> dict[str, float]:
    """How far (px) each side of ``box`` lies outside a ``width`` x ``height`` image; empty if inside
    (or past it by no more than 0.01 px, the rounding of normalised coordinates)."""
    over = {"left": -box.x1, "top": -box.y1, "right": box.x2 - width, "bottom": box.y2 - height}
    return {side: px for side, px in over.items() if px > _OUTSIDE_TOLERANCE_PX}


def duplicate_pairs(objects: Sequence[Any], iou: float, indices: Sequence[int] | None = None
                    ) -> list[tuple[int, int, float]]:
    """``(first, later, iou)`` for each pair of same-class boxes with IoU >= ``iou`` (or identical).

    ``objects`` are :class:`ObjectAnnotation`; ``indices`` (default ``range``) names them.
    Each later box is reported once, against the first box it duplicates.
    """
    indices = list(range(len(objects))) if indices is None else list(indices)
    by_class: dict[str, list[int]] = {}
    for pos, obj in enumerate(objects):
        by_class.setdefault(obj.class_name, []).append(pos)
    pairs = []
    for members in by_class.values():
        if len(members) < 2:
            continue
        arr = np.array([objects[p].box.to_array() for p in members])
        m = box_iou(arr, arr)
        identical = (arr[:, None, :] == arr[None, :, :]).all(-1)
        hit = (m >= iou - 1e-12) | identical
        for j in range(1, len(members)):
            firsts = np.flatnonzero(hit[:j, j])
            if firsts.size:
                i = int(firsts[0])
                pairs.append((indices[members[i]], indices[members[j]], float(m[i, j])))
    return sorted(pairs, key=lambda p: p[1])


def far_outside(box: Box, width: float, height: float, fmt: str = "internal"
                ) -> tuple[str, str, Any, str] | None:
    """(code, field, value, message) for a box with nothing inside a ``width`` x ``height`` image, or
    reaching past it by more than the image's own size (``xmax = 1e308``), else None. The value is
    the box as ``fmt`` writes it (:func:`source_box`).

    Clipping such a box would invent one the annotator never drew, and YOLO coordinates past 1 make
    Ultralytics refuse the whole label file; so it is dropped, not clipped, by a fix.
    """
    if not (width > 0 and height > 0):
        return None
    value = _fmt_box(source_box(fmt, box))
    if box.x2 <= _EPS or box.y2 <= _EPS or box.x1 >= width - _EPS or box.y1 >= height - _EPS:
        return ("box_far_outside", "box", value, f"the box lies wholly outside the {width}x{height} image")
    over = {"left": -box.x1, "top": -box.y1, "right": box.x2 - width, "bottom": box.y2 - height}
    limit = {"left": width, "right": width, "top": height, "bottom": height}
    far = [f"{side} {px:g} px" for side, px in over.items() if px > limit[side]]
    if far:
        return ("box_far_outside", "box", value, f"the box reaches past the {width}x{height} image by "
                f"{', '.join(far)}: more than the image's own size")
    return None


def check_objects(
    ds: Dataset, im: ImageAnnotation, settings: ValidateSettings, unique: frozenset[str] = frozenset(),
    indices: Sequence[int] | None = None,
) -> list[dict[str, Any]]:
    """Findings about the boxes of one image (class, coordinates, duplicates, unique landmarks).

    ``indices``: the file index of each object (default: its position), used in every finding.
    """
    return [kwargs for _, kwargs in object_findings(ds, im, settings, unique, indices)]


def object_findings(
    ds: Dataset, im: ImageAnnotation, settings: ValidateSettings, unique: frozenset[str] = frozenset(),
    indices: Sequence[int] | None = None,
) -> list[tuple[int, dict[str, Any]]]:
    """:func:`check_objects`, each finding with the position of its object in ``im.objects``."""
    ix = list(range(len(im.objects))) if indices is None else list(indices)
    fmt = im.attributes.get("format", ds.format)
    file = im.source or im.path
    found: list[dict[str, Any]] = []
    healthy: list[int] = []
    known = set(ds.classes)
    for idx, obj in enumerate(im.objects):
        if obj.class_name not in known:
            found.append(_finding("class_unknown", file, object_index=idx, field="name", value=obj.class_name,
                                  message=f"class {obj.class_name!r} is not in the class list"
                                          f"{suggest(obj.class_name, ds.classes)}"))
        problem = box_problem(fmt, obj.box) or far_outside(obj.box, im.width, im.height, fmt)
        if problem:
            code, fld, value, message = problem
            found.append(_finding(code, file, object_index=idx, field=fld, value=value, message=message))
            continue
        found.extend(_geometry_findings(obj.box, im, idx, file, settings.min_box_size))
        healthy.append(idx)
    objs = [im.objects[i] for i in healthy]
    for first, later, iou in duplicate_pairs(objs, settings.duplicate_iou, healthy):
        found.append(_finding("box_duplicate", file, object_index=later, field="box", value=round(iou, 4),
                              message=f"duplicates object {ix[first]} ({im.objects[later].class_name}, "
                                      f"IoU {iou:.3f})"))
    found.extend(_unique_findings(im, unique, file, ix))
    located = []
    for f in found:  # positions -> the indices the user finds in the file
        pos = f["object_index"]
        f["message"] += _which(im.objects[pos])
        f["object_index"] = ix[pos]
        located.append((pos, f))
    return located


def _which(obj: Any) -> str:
    """Where to find the object in a file that holds many images (COCO: its annotation id)."""
    ann_id = obj.attributes.get("coco_id")
    return "" if ann_id is None else f" (COCO annotation id {ann_id})"


def _geometry_findings(box: Box, im: ImageAnnotation, idx: int, file: str, min_size: float
                       ) -> list[dict[str, Any]]:
    found = []
    if im.width > 0 and im.height > 0:
        over = outside_by(box, im.width, im.height)
        if over:
            sides = ", ".join(f"{side} {px:g} px" for side, px in over.items())
            found.append(_finding("box_outside_image", file, object_index=idx, field="box",
                                  value=round(max(over.values()), 6),
                                  message=f"box {_fmt_box((box.x1, box.y1, box.x2, box.y2))} is outside "
                                          f"the {im.width}x{im.height} image by {sides}"))
    small = min(box.width, box.height)
    if small < min_size - _EPS:
        side = "width" if box.width <= box.height else "height"
        found.append(_finding("box_tiny", file, object_index=idx, field=side, value=round(small, 6),
                              message=f"box is {box.width:g} x {box.height:g} px (under {min_size:g} px)"))
    return found


def _unique_findings(im: ImageAnnotation, unique: frozenset[str], file: str, ix: Sequence[int]
                     ) -> list[dict[str, Any]]:
    if not unique:
        return []
    seen: dict[str, list[int]] = {}
    for idx, obj in enumerate(im.objects):
        if obj.class_name in unique:
            seen.setdefault(obj.class_name, []).append(idx)
    found = []
    for name, idxs in seen.items():
        for idx in idxs[1:]:
            found.append(_finding("unique_class_repeated", file, object_index=idx, field="name", value=name,
                                  message=f"unique landmark {name!r} appears {len(idxs)} times in this image "
                                          f"(objects {', '.join(str(ix[i]) for i in idxs)})"))
    return found
