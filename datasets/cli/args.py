"""What the dataset commands share on the command line: ``--classes``, and the warning for an image
that cannot be read (the command goes on without it). The readers are imported lazily so that
``lwb --help`` stays fast."""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path

from workbench.core.errors import InputError

# A --classes value ending so names a class list file (darknet obj.names, classes.txt, labels.txt)
CLASS_FILE_SUFFIXES = (".names", ".txt", ".list", ".labels")
MAX_WARNINGS = 10  # unreadable images named one by one; the rest are counted


def parse_classes(value: str | None) -> list[str] | None:
    """``--classes``: a file with one name per line, or comma-separated names.

    A value that looks like a path (a path separator and no comma, or a class-file suffix such as
    ``.names``) must be an existing file: ``--classes /nonexistent.names`` is an error naming it, not
    one class called "/nonexistent.names" that every object is then out of range of.
    """
    if value is None:
        return None
    path = Path(value).expanduser()
    if path.is_file():
        from ..formats.inputs import read_class_file

        return read_class_file(path)
    looks_like_path = (("/" in value or os.sep in value) and "," not in value) or \
        value.strip().lower().endswith(CLASS_FILE_SUFFIXES)
    if path.is_dir():
        raise InputError("is a folder; --classes takes a class list file (one name a line) or "
                         "comma-separated names", file=value, field="--classes", show_value=False)
    if looks_like_path:
        raise InputError("class list file not found (a --classes value with a '/' or a "
                         f"{'/'.join(CLASS_FILE_SUFFIXES)} suffix names a file; to name a class holding "
                         "'/', end the list with a comma: 'a/b,')", file=value, field="--classes",
                         show_value=False)
    names = [name.strip() for name in value.split(",") if name.strip()]
    if not names:
        raise InputError("names no class: give comma-separated names or a class list file",
                         field="--classes", value=value)
    return names


def warn_unreadable(command: str, unreadable: Sequence[tuple[str, str, str]], what: str) -> None:
    """One warning line per image that could not be read (``(file, code, reason)``), then a count of
    the rest. ``what`` says what the command did instead ("left out of the split"). The lines read
    as the findings of ``lwb validate``: the file, the code, why."""
    for file, code, reason in unreadable[:MAX_WARNINGS]:
        print(f"lwb {command}: warning: {file}: {code}: {reason.rstrip('.')}; {what}", file=sys.stderr)
    if len(unreadable) > MAX_WARNINGS:
        print(f"lwb {command}: warning: ... and {len(unreadable) - MAX_WARNINGS} more images that cannot be "
              f"read ({what})", file=sys.stderr)


def image_problem(path: str | os.PathLike[str], reason: str) -> tuple[str, str, str]:
    """``(file, code, reason)`` for :func:`warn_unreadable`: missing, or there but not decodable."""
    return str(path), "image_undecodable" if os.path.lexists(path) else "image_missing", reason
