"""Input files every reader opens: a text file, a class list, a JSON document."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from workbench.core.errors import InputError
from workbench.core.images import check_regular_file
from workbench.core.json_input import read_json

from ..findings import class_name_problem
from ..reporting import Reporter


def read_text_file(path: Path, what: str) -> str:
    """The UTF-8 text of a regular file (a FIFO named obj.names would block), or :class:`InputError`."""
    check_regular_file(path, what=what)
    try:
        return path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the {what} ({exc})", file=path, show_value=False) from None


def read_class_file(path: Path) -> list[str]:
    """One class name a line (darknet ``obj.names``, ``classes.txt``); blank lines ignored."""
    text = read_text_file(path, "class list")
    names = [line.strip() for line in text.splitlines() if line.strip()]
    for i, name in enumerate(names):
        problem = class_name_problem(name)
        if problem:
            raise InputError(problem, file=path, field=f"names[{i}]", value=name)
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise InputError("class names must be unique", file=path, field="names", value=dupes)
    return names


def load_json(path: Path, reporter: Reporter) -> Any:
    """The parsed file, or None after a ``file_unparsable`` finding (bad JSON, nesting too deep...)."""
    try:
        return read_json(path)
    except InputError as exc:
        reporter.problem("file_unparsable", exc.reason, file=path)
        return None
