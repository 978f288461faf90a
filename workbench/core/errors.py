"""Exceptions shared by every stage.

Every error about user input names the file, the field and the value, so that a user can go straight
to the line that is wrong.
"""

from __future__ import annotations

from pathlib import Path

MAX_VALUE_REPR = 120  # characters of a value's repr an error message shows in full


class _Full(Exception):
    pass


def _bounded_repr(value: object, budget: int) -> str:
    """``repr(value)``, built piece by piece; raises _Full with what it has once past ``budget``.

    Lists, tuples, dicts and sets are walked here, so a list of 10^8 strings costs ``budget``
    characters, not the repr of the whole (that was a 226 MB error message).
    """
    parts: list[str] = []
    used = 0

    def emit(text: str) -> None:
        nonlocal used
        parts.append(text)
        used += len(text)
        if used > budget:
            raise _Full("".join(parts))

    def walk(x: object) -> None:
        kind = type(x)
        if kind in (list, tuple, set, frozenset):
            items = list(x) if kind in (set, frozenset) else x  # type: ignore[call-overload]
            if kind in (set, frozenset) and not items:
                emit(f"{kind.__name__}()")
                return
            opening, closing = {list: "[]", tuple: "()"}.get(kind, "{}")
            emit(f"frozenset({opening}" if kind is frozenset else opening)
            for i, item in enumerate(items):  # type: ignore[arg-type]
                emit(", " if i else "")
                walk(item)
            emit("," if kind is tuple and len(items) == 1 else "")  # type: ignore[arg-type]
            emit(f"{closing})" if kind is frozenset else closing)
        elif kind is dict:
            emit("{")
            for i, (k, v) in enumerate(x.items()):  # type: ignore[attr-defined]
                emit(", " if i else "")
                walk(k)
                emit(": ")
                walk(v)
            emit("}")
        elif kind in (str, bytes, bytearray) and len(x) > budget:  # type: ignore[arg-type]
            emit(repr(x[: budget + 1]))  # type: ignore[index]
        elif kind is int and x.bit_length() > 4 * budget:  # type: ignore[attr-defined]
            emit(f"<an integer of {x.bit_length():,} bits>")  # type: ignore[attr-defined]
        else:
            text = repr(x)
            emit(" ".join(text.split()) if "\n" in text else text)  # numpy arrays: one line

    walk(value)
    return "".join(parts)


def value_excerpt(value: object, limit: int = MAX_VALUE_REPR) -> str:
    """``repr(value)``, or, past ``limit`` characters, its start (and end, for a string) and its size.

    >>> value_excerpt("a" * 1000)
    "'aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa…aaaaaaaaaaaaaaaaaaaa' (1,000 characters)"
    >>> value_excerpt([1, 2])
    '[1, 2]'
    """
    try:
        return _bounded_repr(value, limit)
    except _Full as full:
        head = str(full)
    if isinstance(value, str):
        cut = value[: limit // 2] + "…" + value[-(limit // 6) :]
        return f"{cut!r} ({len(value):,} characters)"
    if isinstance(value, bytes | bytearray):
        return f"{bytes(value[: limit // 2])!r}… ({len(value):,} bytes)"
    text = head[: limit * 2 // 3] + "…"
    try:
        size = len(value)  # type: ignore[arg-type]
    except TypeError:
        return f"{text} (cut at {limit * 2 // 3} characters)"
    return f"{text} ({type(value).__name__} of {size:,} item{'' if size == 1 else 's'})"


class WorkbenchError(Exception):
    """Base class of every error the workbench raises on purpose."""


class InputError(WorkbenchError, ValueError):
    """Bad user input: a file, a field in it, and the offending value.

    >>> raise InputError("must be positive", file="site.yaml", field="landmarks[2].height", value=-1)
    Traceback (most recent call last):
    ...
    workbench.core.errors.InputError: site.yaml: landmarks[2].height: must be positive. Got -1 instead.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | Path | None = None,
        field: str | None = None,
        value: object = None,
        show_value: bool = True,
        show_field: bool = True,
    ) -> None:
        self.file = None if file is None else str(file)
        self.field = field
        self.value = value
        self.reason = message
        self.show_field = show_field
        # show_field=False: the message already names the field ("imgsz must be ...")
        shown = None if field is None else str(field)  # a YAML key can be a number
        if shown and len(shown) > MAX_VALUE_REPR:  # a field path can hold a key from the input
            shown = f"{shown[: MAX_VALUE_REPR // 2]}…{shown[-(MAX_VALUE_REPR // 6) :]}"
        parts = [p for p in (self.file, shown if show_field else None) if p]
        if show_value:
            sep = " " if message.endswith("?") else ". "
            text = f"{message.rstrip('.')}{sep}Got {value_excerpt(value)} instead."
        else:
            text = message
        super().__init__(": ".join([*parts, text]))


class ConfigError(InputError):
    """A settings mapping (CLI, YAML) holds an unknown key or an invalid value."""

