"""Settings dataclasses: one frozen dataclass per stage, filled from the CLI, a YAML file or a dict.

Unknown keys are refused with the nearest valid names, and values are checked with messages that
read like scikit-learn's ("imgsz must be a multiple of 32. Got 300 instead.").
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from .errors import ConfigError

T = TypeVar("T")


def suggest(name: str, valid: typing.Iterable[str]) -> str:
    """' Did you mean ...?' with the nearest valid names, or '' when nothing is close."""
    close = difflib.get_close_matches(name, list(valid), n=3, cutoff=0.5)
    return f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def check_keys(
    keys: typing.Iterable[str], valid: typing.Iterable[str], *, what: str, file: str | None = None
) -> None:
    valid = list(valid)
    for key in keys:
        if key not in valid:
            raise ConfigError(
                f"unknown {what} key {key!r}.{suggest(key, valid)} Valid keys: {', '.join(sorted(valid))}",
                file=file,
                field=key,
                show_value=False,
            )


def _coerce(value: Any, annotation: Any, name: str, file: str | None) -> Any:
    """Convert YAML/CLI values to the field's type where that is unambiguous (list -> tuple, str -> Path)."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        return _coerce(value, non_none[0], name, file) if len(non_none) == 1 else value
    if annotation is Path and isinstance(value, str):
        return Path(value)
    if origin is tuple and isinstance(value, list | tuple):
        inner = args[0] if args else Any
        return tuple(_coerce(v, inner, name, file) for v in value)
    if annotation is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if annotation in (int, float, str, bool) and not isinstance(value, annotation):
        raise ConfigError(f"{name} must be of type {annotation.__name__}", file=file, field=name, value=value)
    return value


def from_mapping(cls: type[T], mapping: Mapping[str, Any], *, file: str | Path | None = None) -> T:
    """Build the frozen settings dataclass ``cls`` from ``mapping``, refusing unknown keys."""
    file_s = None if file is None else str(file)
    if not isinstance(mapping, Mapping):
        raise ConfigError("settings must be a mapping", file=file_s, value=type(mapping).__name__)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    check_keys(mapping, fields, what=f"{cls.__name__}", file=file_s)
    hints = typing.get_type_hints(cls)
    kwargs = {k: _coerce(v, hints[k], k, file_s) for k, v in mapping.items()}
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        if file_s and exc.file is None:
            raise ConfigError(exc.reason, file=file_s, field=exc.field, value=exc.value,
                              show_field=exc.show_field) from None
        raise


def load_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """Read a YAML file holding one mapping (``yaml.safe_load``: no Python objects from files)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("file not found", file=path, show_value=False) from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"not valid YAML ({exc})", file=path, show_value=False) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError("must hold a mapping at top level", file=path, value=type(data).__name__)
    return data


def load_settings(cls: type[T], path: str | Path, **overrides: Any) -> T:
    """Settings from a YAML file, with ``overrides`` (e.g. from the CLI) taking precedence."""
    data = load_yaml_mapping(path)
    data.update({k: v for k, v in overrides.items() if v is not None})
    return from_mapping(cls, data, file=path)


def to_dict(settings: Any) -> dict[str, Any]:
    """A JSON/YAML-friendly dict of a settings dataclass (Paths as strings, tuples as lists)."""

    def plain(v: Any) -> Any:
        if isinstance(v, Path):
            return str(v)
        if isinstance(v, tuple | list):
            return [plain(x) for x in v]
        if isinstance(v, Mapping):
            return {k: plain(x) for k, x in v.items()}
        return v

    return {f.name: plain(getattr(settings, f.name)) for f in dataclasses.fields(settings)}


# --- validators used in __post_init__ --------------------------------------------------------

def require(condition: bool, name: str, requirement: str, value: Any) -> None:
    """Raise ``ConfigError("<name> must <requirement>. Got <value> instead.")`` unless ``condition``."""
    if not condition:
        raise ConfigError(f"{name} must {requirement}", field=name, value=value, show_field=False)


def require_choice(value: Any, name: str, choices: typing.Iterable[Any]) -> None:
    choices = list(choices)
    if value not in choices:
        hint = suggest(str(value), [str(c) for c in choices])
        raise ConfigError(
            f"{name} must be one of {', '.join(repr(c) for c in choices)}.{hint}",
            field=name,
            value=value,
            show_field=False,
        )
