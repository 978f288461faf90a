"""benchmarks/compare_yolov8n.py's pure parts: the list-file split reader and the fixed-recall figure."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cmp():
    spec = importlib.util.spec_from_file_location(
        "compare_yolov8n", REPO / "benchmarks" / "compare_yolov8n.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    "scores, errs, n_gt, recall, want",
    [
        # top-scoring 2 of 4 boxes (recall 0.5): errors 1 and 3 (the 10 % box scores lowest)
        ([0.9, 0.8, 0.1, 0.7], [1.0, -3.0, 10.0, 5.0], 4, 0.5, {"boxes": 2, "median": 2.0, "score": 0.8}),
        # recall 0.75 of 4 boxes: 3 boxes, |errors| 1, 3, 5
        ([0.9, 0.8, 0.1, 0.7], [1.0, -3.0, 10.0, 5.0], 4, 0.75, {"boxes": 3, "median": 3.0, "score": 0.7}),
        # ceil: recall 0.5 of 3 boxes takes 2
        ([0.5, 0.4, 0.3], [2.0, 4.0, 6.0], 3, 0.5, {"boxes": 2, "median": 3.0, "score": 0.4}),
        # unmatched truth boxes count: 2 matches of 6 boxes never reach 0.5
        ([0.9, 0.8], [1.0, 2.0], 6, 0.5, {"boxes": 0, "median": math.nan, "reached": False}),
        # nothing matched, and no truth at all
        ([], [], 5, 0.5, {"boxes": 0, "median": math.nan, "reached": False}),
        ([], [], 0, 0.5, {"boxes": 0, "median": math.nan, "reached": False}),
        # recall 1 with every box matched
        ([0.2, 0.9], [-8.0, 2.0], 2, 1.0, {"boxes": 2, "median": 5.0, "score": 0.2}),
    ],
)
def test_height_error_at_recall(cmp, scores, errs, n_gt, recall, want):
    got = cmp.height_error_at_recall(scores, errs, n_gt, recall)
    assert got["boxes"] == want["boxes"]
    assert got["reached"] == want.get("reached", True)
    if math.isnan(want["median"]):
        assert math.isnan(got["height_err_pct_median"])
    else:
        assert got["height_err_pct_median"] == pytest.approx(want["median"])
        assert got["score"] == pytest.approx(want["score"])


@pytest.mark.parametrize(
    "args, match",
    [
        (([0.5], [1.0], 1, 0.0), "recall must lie"),
        (([0.5], [1.0], 1, 1.5), "recall must lie"),
        (([0.5, 0.4], [1.0], 2, 0.5), "as long as"),
    ],
)
def test_height_error_at_recall_refuses(cmp, args, match):
    with pytest.raises(ValueError, match=match):
        cmp.height_error_at_recall(*args)


def _images(tmp_path: Path, names: list[str]) -> list[Path]:
    (tmp_path / "images").mkdir()
    paths = [tmp_path / "images" / n for n in names]
    for p in paths:
        p.write_bytes(b"")
    return paths


@pytest.mark.parametrize("given", ["data.yaml", "folder", "lists-only"])
def test_read_list_split_as_lwb_split_writes_it(cmp, tmp_path, given):
    a, b, c = _images(tmp_path, ["a.jpg", "b.jpg", "c.jpg"])
    split = tmp_path / "split"
    split.mkdir()
    (split / "train.txt").write_text(f"{a}\n\n# a comment\n../images/b.jpg\n", encoding="utf-8")
    (split / "val.txt").write_text(f"{c}\n", encoding="utf-8")
    if given != "lists-only":
        (split / "data.yaml").write_text("train: train.txt\nval: val.txt\nnames:\n  0: x\n", encoding="utf-8")
    lists = cmp.read_list_split(split / "data.yaml" if given == "data.yaml" else split)
    assert lists == {"train": [a.resolve(), b.resolve()], "val": [c.resolve()]}


@pytest.mark.parametrize(
    "yaml_text, match",
    [
        ("train: images/train\nval: images/val\n", "must name a .txt list"),
        ("train: train.txt\n", "needs train and val"),
    ],
)
def test_read_list_split_refuses(cmp, tmp_path, yaml_text, match):
    (tmp_path / "train.txt").write_text("", encoding="utf-8")
    (tmp_path / "data.yaml").write_text(yaml_text, encoding="utf-8")
    with pytest.raises(SystemExit, match=match):
        cmp.read_list_split(tmp_path / "data.yaml")


def test_assign_splits_by_path_then_unique_name(cmp, tmp_path):
    a, b, c, d = _images(tmp_path, ["a.jpg", "b.jpg", "c.jpg", "d.jpg"])
    elsewhere = Path("/somewhere/else/b.jpg")  # a list written on another machine: matched by name
    got = cmp.assign_splits([a, b, c, d], {"train": [a.resolve(), elsewhere], "val": [c.resolve()]})
    assert got == ["train", "train", "val", None]
    with pytest.raises(SystemExit, match="1 images of the val list are not in the dataset"):
        cmp.assign_splits([a, b], {"train": [a.resolve()], "val": [Path("/x/zzz.jpg")]})
