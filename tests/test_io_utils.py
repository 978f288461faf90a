"""Atomic writes and the output-folder guard."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_open, atomic_write_text, safe_join


def test_atomic_write_replaces_and_leaves_nothing_on_failure(tmp_path):
    path = tmp_path / "a" / "out.txt"
    atomic_write_text(path, "one")
    with pytest.raises(RuntimeError), atomic_open(path) as fh:
        fh.write("half")
        raise RuntimeError("interrupted")
    assert path.read_text() == "one"  # the old file survives an interrupted write
    assert sorted(p.name for p in path.parent.iterdir()) == ["out.txt"]


def test_atomic_files_get_the_usual_mode(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "m.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "m.txt").stat().st_mode) == 0o644


@pytest.mark.parametrize("bad", ["../x.jpg", "a/../../x.jpg", "/etc/passwd", "C:\\\\x.jpg", "..\\\\x.jpg"])
def test_safe_join_refuses_escapes(tmp_path, bad):
    with pytest.raises(InputError, match=r"ann\.xml: path: path would escape the output folder"):
        safe_join(tmp_path, bad, source="ann.xml")


@pytest.mark.parametrize("good", ["x.jpg", "a/b/x.jpg", "a/./x.jpg"])
def test_safe_join_accepts_inside(tmp_path, good):
    assert tmp_path.resolve() in safe_join(tmp_path, good).parents


@pytest.mark.parametrize(
    ("value", "nonfinite", "expected"),
    [
        ({}, "null", {}),
        ([], "text", []),
        ({"a": float("nan"), 2: [float("inf"), -float("inf"), 1.5]}, "null",
         {"a": None, "2": [None, None, 1.5]}),
        ({"a": float("nan"), "b": (float("inf"),)}, "text", {"a": "nan", "b": ["inf"]}),
        ([np.float32(0.5), np.int64(3), np.array([1, 2]), np.bool_(True)], "null", [0.5, 3, [1, 2], True]),
        ([np.float64("nan")], "text", ["nan"]),
        ({"x": None, "y": "s", "z": True}, "null", {"x": None, "y": "s", "z": True}),
    ],
)
def test_json_safe_gives_strict_json(value, nonfinite, expected):
    import json

    from workbench.core.io_utils import json_safe

    out = json_safe(value, nonfinite=nonfinite)
    assert out == expected
    json.dumps(out, allow_nan=False)


def test_json_safe_summarises_large_arrays_and_maps_other_objects():
    from workbench.core.io_utils import json_safe

    summary = {"a": {"array_shape": [10, 10], "dtype": "float64"}}
    assert json_safe({"a": np.zeros((10, 10))}, max_array=64) == summary
    assert json_safe([object], other=lambda v: "obj") == ["obj"]
    with pytest.raises(ValueError, match=r"nonfinite must be 'null' or 'text'\. Got 'zero' instead\."):
        json_safe(1.0, nonfinite="zero")
