"""``workbench.localize`` exports the names the README shows and its public API, from the subpackages that
hold them, so that users' scripts keep importing them from ``workbench.localize`` itself."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

import workbench.localize

README = Path(__file__).resolve().parent.parent / "README.md"


def _readme_names() -> list[str]:
    """Every ``workbench.localize.NAME`` or ``localize.NAME`` (dotted) the README shows in backticks."""
    text = README.read_text(encoding="utf-8")
    return sorted(set(re.findall(r"`(?:workbench\.)?localize\.([A-Za-z_][\w.]*\w)`", text)))


def test_the_readme_shows_some_localize_names():
    assert _readme_names(), "the README names no workbench.localize name: the test below tests nothing"


@pytest.mark.parametrize("name", _readme_names())
def test_every_localize_name_the_readme_shows_is_importable(name):
    """A module (workbench.localize.tracking.particle_filter), or a name exported by a module above it."""
    parts = f"workbench.localize.{name}".split(".")
    for cut in range(len(parts), 1, -1):
        try:
            value = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attribute in parts[cut:]:
            value = getattr(value, attribute)
        return
    pytest.fail(f"the README shows workbench.localize.{name}, which does not import")


@pytest.mark.parametrize("name", ["particle_filter", "projective_batch"])
def test_the_modules_the_readme_named_before_the_subpackages_still_import(name):
    namespace: dict[str, object] = {}
    exec(f"from workbench.localize import {name}", namespace)
    assert namespace[name].__name__.endswith(f".{name}")


@pytest.mark.parametrize("name", workbench.localize.__all__)
def test_each_exported_name_imports_from_workbench_localize(name):
    namespace: dict[str, object] = {}
    exec(f"from workbench.localize import {name}", namespace)
    assert namespace[name] is getattr(workbench.localize, name)


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        workbench.localize.no_such_name  # noqa: B018


def test_importing_the_package_imports_no_subpackage():
    # the exports are imported on first use: `lwb --help` imports workbench.localize.cli, and with it this
    # package, and must stay argparse-only
    code = ("import sys, workbench.localize; "
            "print(sorted(m for m in sys.modules if m.startswith('workbench.localize.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("name", [n for n in workbench.localize.__all__ if isinstance(
    getattr(workbench.localize, n), type)])
def test_each_exported_class_comes_from_the_module_that_defines_it(name):
    # a class re-imported by another module would still import through a stale entry of the name table
    where = workbench.localize._EXPORTS[name]
    assert getattr(workbench.localize, name).__module__ == f"workbench.localize.{where}"
