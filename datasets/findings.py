"""Findings: what validation (and lenient reading) reports about a dataset.

Readers take an optional :class:`Findings`. Without one they raise :class:`InputError` at the first
problem (strict); with one they record every problem and go on (lenient), which is what
``lwb validate`` uses so that it can report every finding, not only the first.

Codes are stable (users grep and filter on them); add new ones, never rename.
"""

from __future__ import annotations

import enum
import unicodedata
from collections import Counter
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from typing import Any

from workbench.core.errors import InputError


class Severity(str, enum.Enum):
    """``fatal`` findings make ``lwb validate`` exit non-zero; the others are reported only."""

    FATAL = "fatal"
    WARNING = "warning"
    INFO = "info"


# code -> (severity, one-line description). Readers and validators use only these codes.
CODES: dict[str, tuple[Severity, str]] = {
    "file_unparsable": (Severity.FATAL, "annotation file cannot be parsed"),
    "image_missing": (Severity.FATAL, "annotated image file does not exist"),
    "image_symlink": (Severity.INFO, "image is a symbolic link leading outside the dataset (followed)"),
    "image_undecodable": (Severity.FATAL, "image cannot be decoded or is truncated"),
    "size_mismatch": (Severity.FATAL, "annotation size disagrees with the image (EXIF orientation included)"),
    "size_from_header": (Severity.INFO, "annotation has no size; it was read from the image header"),
    "box_outside_image": (Severity.WARNING, "box extends outside the image"),
    "box_far_outside": (Severity.FATAL, "box lies wholly outside the image, or reaches past it by more than "
                                        "the image's own width or height"),
    "box_inverted": (Severity.FATAL, "box has x2 < x1 or y2 < y1"),
    "box_zero_area": (Severity.FATAL, "box has zero or negative area"),
    "box_tiny": (Severity.WARNING, "box is under 2 px wide or high"),
    "value_not_finite": (Severity.FATAL, "a coordinate is NaN or infinite"),
    "class_id_out_of_range": (Severity.FATAL, "class id is not an index of the class list"),
    "class_unknown": (Severity.FATAL, "class name is not in the class list"),
    "box_duplicate": (Severity.WARNING, "two boxes of one class are (nearly) identical"),
    "unique_class_repeated": (Severity.FATAL, "a unique landmark appears more than once in one image"),
    "image_unlabeled": (Severity.WARNING, "image has no label file"),
    "label_orphan": (Severity.WARNING, "label file has no image"),
    "color_mode": (Severity.WARNING, "image is not RGB (grayscale, CMYK, RGBA, palette, 16-bit)"),
    "polygon_converted": (Severity.INFO, "polygon row (segmentation export) converted to its bounding box"),
    "field_invalid": (Severity.FATAL, "a field holds a value of the wrong kind"),
    "id_duplicate": (Severity.FATAL, "two entries of one COCO file share an id"),
    "class_unused": (Severity.INFO, "class (COCO category) that no object uses; --drop-empty-classes removes "
                                    "it when converting"),
    "exif_orientation_invalid": (Severity.WARNING, "EXIF orientation is not 1..8; read as 1 (not rotated), "
                                                   "as Pillow, OpenCV and Ultralytics do"),
}


@dataclass(frozen=True)
class Finding:
    code: str
    file: str | None = None
    object_index: int | None = None
    field: str | None = None
    value: Any = None
    message: str = ""

    @property
    def severity(self) -> Severity:
        return CODES[self.code][0]

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["severity"] = self.severity.value
        v = d["value"]
        d["value"] = v if isinstance(v, str | int | float | bool | type(None)) else repr(v)
        return d

    def __str__(self) -> str:
        obj = None if self.object_index is None else f"object {self.object_index}"
        where = ":".join(p for p in (self.file, obj) if p)
        field = f" {self.field}={self.value!r}" if self.field else ""
        return f"[{self.severity.value}] {self.code} {where}{field}: {self.message or CODES[self.code][1]}"


class Findings:
    """An ordered collection of findings. ``add`` refuses unknown codes (codes are an API)."""

    def __init__(self) -> None:
        self._items: list[Finding] = []

    def add(
        self,
        code: str,
        *,
        file: str | None = None,
        object_index: int | None = None,
        field: str | None = None,
        value: Any = None,
        message: str = "",
    ) -> Finding:
        if code not in CODES:
            raise KeyError(f"unknown finding code {code!r}")
        finding = Finding(code, None if file is None else str(file), object_index, field, value, message)
        self._items.append(finding)
        return finding

    def extend(self, other: Findings) -> None:
        self._items.extend(other)

    def __iter__(self) -> Iterator[Finding]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def by_code(self) -> Counter[str]:
        return Counter(f.code for f in self._items)

    @property
    def fatal(self) -> list[Finding]:
        return [f for f in self._items if f.severity is Severity.FATAL]


_YAML_WORDS = {True: "yes, true or on", False: "no, false or off", None: "null, ~ or nothing"}


def class_name_problem(name: Any, *, yaml: bool = False) -> str | None:
    """Why ``name`` cannot be a class name, or None when it can (``yaml``: it was read from YAML).

    A class name is a non-empty string without control characters or line breaks: class lists are
    written one name a line (``classes.txt``), so a newline in a name makes a file that reads back
    as two classes. Any other character is allowed ("traffic light/red" is a fine class name).
    """
    if yaml and (isinstance(name, bool) or name is None):
        return (f"class name must be a string: YAML reads an unquoted {_YAML_WORDS[name]} as {name}; put "
                "the name in quotes ('no', not no)")
    if not isinstance(name, str):
        return f"class name must be a string, not {type(name).__name__}" + ("; quote it" if yaml else "")
    if not name.strip():
        return "class name must not be empty"
    bad = next((c for c in name if unicodedata.category(c) in ("Cc", "Zl", "Zp")), None)
    if bad is not None:
        return f"class name must not hold a control character or line break ({bad!r})"
    return None


def report_or_raise(
    findings: Findings | None,
    code: str,
    message: str,
    *,
    file: str | None,
    field: str | None = None,
    value: Any = None,
    object_index: int | None = None,
) -> None:
    """Record the problem when reading leniently, raise :class:`InputError` when reading strictly."""
    if findings is None:
        where = field
        if object_index is not None:
            where = f"object[{object_index}].{field}" if field else f"object[{object_index}]"
        raise InputError(message, file=file, field=where, value=value, show_value=value is not None)
    findings.add(code, file=file, object_index=object_index, field=field, value=value, message=message)


def _finding(code: str, file: str | None, *, object_index: int | None = None, field: str | None = None,
             value: Any = None, message: str = "") -> dict[str, Any]:
    return {"code": code, "file": file, "object_index": object_index, "field": field, "value": value,
            "message": message}
