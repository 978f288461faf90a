"""Exceptions shared by every stage.

Every error about user input names the file, the field and the value, so that a user can go straight
to the line that is wrong.
"""

from __future__ import annotations

from pathlib import Path


class WorkbenchError(Exception):
    """Base class of every error the workbench raises on purpose."""


class InputError(WorkbenchError, ValueError):
    """Bad user input: a file, a field in it, and the offending value.

    >>> raise InputError("must be positive", file="site.yaml", field="landmarks[2].height", value=-1)
    Traceback (most recent call last):
    ...
    workbench.errors.InputError: site.yaml: landmarks[2].height: must be positive. Got -1 instead.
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
        parts = [p for p in (self.file, field if show_field else None) if p]
        if show_value:
            sep = " " if message.endswith("?") else ". "
            text = f"{message.rstrip('.')}{sep}Got {value!r} instead."
        else:
            text = message
        super().__init__(": ".join([*parts, text]))


class ConfigError(InputError):
    """A settings mapping (CLI, YAML) holds an unknown key or an invalid value."""
