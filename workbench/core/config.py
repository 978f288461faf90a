"""Settings dataclasses: one frozen dataclass per stage, filled from the CLI, a YAML file or a dict.

Unknown keys are refused with the nearest valid names, and values are checked with messages that
read like scikit-learn's ("imgsz must be a multiple of 32. Got 300 instead.").
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import re
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from workbench.core.errors import ConfigError, InputError, value_excerpt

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
            # a close match is what a typo needs; the whole list only when nothing is close (a long
            # settings class's list would bury the suggestion)
            hint = suggest(str(key), valid)
            listing = "" if hint else f" Valid keys: {', '.join(sorted(valid))}"
            raise ConfigError(
                f"unknown {what} key {value_excerpt(key)}.{hint}{listing}",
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


# --- reading YAML ----------------------------------------------------------------------------
# Every YAML the workbench reads goes through parse_yaml: yaml.SafeLoader (no Python objects, so
# ``!!python/...`` tags stay refused) with two changes. Aliases may repeat at most MAX_ALIAS_NODES
# nodes in all: a 1 KB "billion laughs" file (``&a [..]`` / ``*a`` nested nine deep) expands to 10^9
# strings, minutes and gigabytes before a MemoryError (benchmarks/RESULTS.md). And floats with an
# exponent but no dot or no sign (``1e-9``, ``1.5e3``) are floats, as in YAML 1.2: YAML 1.1 reads them
# as strings.
MAX_ALIAS_NODES = 10_000
MAX_DEPTH = 100  # nested [ and {: PyYAML's scanner is quadratic in the depth, its composer recursive
_FLOAT_EXPONENT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$")


class _AliasBudgetExceeded(yaml.YAMLError):
    pass


class _TooDeep(yaml.YAMLError):
    pass


class SafeYamlLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses alias bombs and reads ``1e-9`` as a float (see parse_yaml)."""

    def fetch_flow_collection_start(self, TokenClass: type) -> None:
        if self.flow_level >= MAX_DEPTH:  # deep nesting is slow to reach a RecursionError
            raise _TooDeep
        super().fetch_flow_collection_start(TokenClass)

    def compose_document(self) -> yaml.Node:
        node = super().compose_document()
        _check_alias_expansion(node)
        return node


class SafeYamlDumper(yaml.SafeDumper):
    """``yaml.SafeDumper`` that quotes strings SafeYamlLoader would read as floats (``'1e5'``)."""


_PLAIN_FLOAT = re.compile(r"[-+]?[0-9]+\.[0-9]*\Z")
_PLAIN_INT = re.compile(r"[-+]?(?:0|[1-9][0-9]*)\Z")
_CSafeLoader = getattr(yaml, "CSafeLoader", None)  # libyaml's parser, when PyYAML was built with it
_FastSafeYamlLoader: type | None = None
if _CSafeLoader is not None:

    class _FastSafeYamlLoader(_CSafeLoader):  # type: ignore[no-redef,valid-type,misc]
        """SafeYamlLoader's rules on libyaml's parser, several times faster than the pure-Python
        scanner on a large site. Its composer is C, so the depth and alias checks walk the composed
        document before anything is constructed."""

        def resolve(self, kind: type, value: Any, implicit: tuple[bool, bool]) -> str:
            # most scalars of a large site are plain decimals: tag them without trying every regex
            # of YAML 1.1 (1.5, 1., 01.5 are floats, 0 and 10 integers there too; 08 and 1_0 go on)
            if kind is yaml.ScalarNode and implicit[0]:
                if _PLAIN_FLOAT.match(value):
                    return "tag:yaml.org,2002:float"
                if _PLAIN_INT.match(value):
                    return "tag:yaml.org,2002:int"
            return super().resolve(kind, value, implicit)

        def get_single_data(self) -> Any:
            node = self.get_single_node()
            if node is None:
                return None
            _check_alias_expansion(node)
            return self.construct_document(node)


for _cls in (SafeYamlLoader, SafeYamlDumper, _FastSafeYamlLoader):
    if _cls is not None:
        _cls.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_EXPONENT, list("-+0123456789."))


def _check_alias_expansion(root: yaml.Node) -> None:
    """Walk the document as if every alias were written out; stop once aliases repeat too much."""
    seen: set[int] = set()
    repeated = 0
    stack = [(root, 0)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_DEPTH and id(node) not in seen:  # libyaml's composer allows 1,000 levels
            raise _TooDeep
        if id(node) in seen:  # reached again: through an alias (the composer shares the node)
            repeated += 1
            if repeated > MAX_ALIAS_NODES:
                raise _AliasBudgetExceeded(
                    f"YAML aliases (*name) would repeat more than {MAX_ALIAS_NODES:,} values: an alias "
                    "bomb, or an alias inside its own anchor; write the values out"
                )
        seen.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            stack.extend((item, depth + 1) for item in node.value)
        elif isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                stack.extend(((key, depth + 1), (value, depth + 1)))


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """One line: PyYAML's messages span several lines, with a snippet of the file."""
    if not isinstance(exc, yaml.MarkedYAMLError):
        return "not valid YAML: " + re.sub(r' in "<unicode string>",', " at", " ".join(str(exc).split()))
    mark = exc.problem_mark or exc.context_mark
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    tag = re.search(r"constructor for the tag '([^']*)'", exc.problem or "")
    if tag:  # !!python/object/apply:os.system, and any other tag that would build an object
        name = re.sub(r"^tag:yaml\.org,2002:", "!!", tag[1])
        return f"the YAML tag {name}{where} is refused: only plain data (no Python objects)"
    problem = exc.problem or exc.context or "syntax error"
    context = f" ({exc.context})" if exc.context and exc.problem else ""
    return f"not valid YAML: {problem}{context}{where}"


def parse_yaml(text: str, *, file: str | Path | None = None) -> Any:
    """Parse YAML ``text`` (from ``file``, named in errors) safely; any problem is one InputError line."""
    try:
        return _load_yaml_text(text)
    except _AliasBudgetExceeded as exc:
        raise InputError(str(exc), file=file, show_value=False) from None
    except (_TooDeep, RecursionError):
        raise InputError(
            f"not valid YAML: nested too deeply (more than {MAX_DEPTH} levels)", file=file, show_value=False
        ) from None
    except yaml.YAMLError as exc:
        raise InputError(_yaml_problem(exc), file=file, show_value=False) from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise InputError(f"not valid YAML: {exc}", file=file, show_value=False) from None


def _load_yaml_text(text: str) -> Any:
    """libyaml's parser where PyYAML has it; on any complaint, the pure-Python one, whose messages
    (and line numbers) the errors quote."""
    if _FastSafeYamlLoader is not None:
        try:
            return yaml.load(text, Loader=_FastSafeYamlLoader)
        except (_AliasBudgetExceeded, _TooDeep):
            raise
        except yaml.YAMLError:
            pass
    return yaml.load(text, Loader=SafeYamlLoader)  # a SafeLoader subclass


def dump_yaml(data: Any) -> str:
    """``yaml.safe_dump`` (keys in order, Unicode as is) that parse_yaml reads back to the same data."""
    return yaml.dump(data, Dumper=SafeYamlDumper, sort_keys=False, allow_unicode=True)


def load_yaml(path: str | Path) -> Any:
    """Read and parse the YAML file ``path`` (see parse_yaml)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ConfigError("file not found", file=path, show_value=False) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read the file ({exc})", file=path, show_value=False) from None
    return parse_yaml(text, file=path)


def load_yaml_mapping(path: str | Path) -> dict[str, Any]:
    """Read a YAML file holding one mapping (parse_yaml: no Python objects, no alias bombs)."""
    data = load_yaml(path)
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

def finite_number(value: Any) -> bool:
    """A real, finite number that a float can hold: Python's or numpy's, never a bool (True is no
    number of particles) and never an integer past a float's range (``math.isfinite(10**400)``
    overflows instead of answering)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or type(value).__name__ == "bool_":
        return False
    if isinstance(value, numbers.Integral):
        return abs(int(value)) < 2.0**1023
    return math.isfinite(value)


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
