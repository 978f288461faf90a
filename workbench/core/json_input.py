"""Reading a JSON file that a user gave: every way it can fail becomes one :class:`InputError`.

Python's ``json`` module recurses once per ``[`` or ``{``: a file of 100,000 opening brackets
raises ``RecursionError``, and a structure that only just loads can still break the code that
later prints or writes it. So a document nested deeper than :data:`MAX_JSON_DEPTH` levels is
refused, and so are the ``ValueError`` s that are not ``JSONDecodeError`` (an integer of more than
4300 digits). No workbench file comes near that depth (a COCO polygon is 5 levels down).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from workbench.core.errors import InputError

MAX_JSON_DEPTH = 64
_CONTAINERS = (list, dict)


def too_deep(data: Any, limit: int = MAX_JSON_DEPTH) -> bool:
    """Whether ``data`` (parsed JSON: lists, dicts, scalars) nests more than ``limit`` containers.

    Iterative, so that it works on any depth the parser returned.
    """
    if type(data) not in _CONTAINERS:
        return False
    stack = [(data, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > limit:
            return True
        for child in node.values() if type(node) is dict else node:
            if type(child) in _CONTAINERS:
                stack.append((child, depth + 1))
    return False


def nesting_message(limit: int = MAX_JSON_DEPTH) -> str:
    return f"nesting is too deep (more than {limit} levels of lists and objects)"


def loads_json(text: str, *, file: str | Path | None, limit: int = MAX_JSON_DEPTH) -> Any:
    """``json.loads(text)``, with every parser failure as an :class:`InputError` naming ``file``."""
    try:
        data = json.loads(text)
    except RecursionError:
        raise InputError(f"not valid JSON: {nesting_message(limit)}", file=file, show_value=False) from None
    except ValueError as exc:  # JSONDecodeError, and the digit limit of int() on a 5000-digit number
        raise InputError(f"not valid JSON ({exc})", file=file, show_value=False) from None
    if too_deep(data, limit):
        raise InputError(f"not valid JSON: {nesting_message(limit)}", file=file, show_value=False)
    return data


def read_json(path: str | Path, *, limit: int = MAX_JSON_DEPTH) -> Any:
    """The parsed content of the JSON file ``path`` (UTF-8, a BOM allowed); :class:`InputError` else."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError("file not found", file=path, show_value=False) from None
    except IsADirectoryError:
        raise InputError("expected a JSON file, found a folder", file=path, show_value=False) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not valid JSON: not UTF-8 text ({exc.reason} at byte {exc.start})", file=path,
                         show_value=False) from None
    except OSError as exc:
        raise InputError(f"cannot read the file ({exc.strerror or exc})", file=path,
                         show_value=False) from None
    return loads_json(text, file=path, limit=limit)
