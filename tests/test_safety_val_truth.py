"""Safety suite, ``lwb val --truth``: a hostile groundtruth.jsonl (the ranges of the breakdown by range).

Each case runs through ``guarded``: exit code 2, one error line naming the file, the field and the value,
no traceback, no input changed, nothing written outside OUT (the check comes before the detection).
The messages' unit tests are in tests/test_breakdown.py.
"""

from __future__ import annotations

import json
import shutil

import pytest
from test_export import save_tiny_checkpoint, seeded_model, write_voc
from test_train import make_rect_dataset

pytestmark = pytest.mark.slow  # builds a model and runs the command


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    root = tmp_path_factory.mktemp("safety_val_truth")
    ds = make_rect_dataset(root / "src", 3, seed=2)
    return save_tiny_checkpoint(root / "m.pt", seeded_model()), write_voc(ds, root / "data"), ds


def _records(ds) -> list[dict]:
    return [
        {"image": im.path, "landmarks": [
            {"class": o.class_name, "annotated": True, "box": list(o.box.to_array()), "range_center": 2.5}
            for o in im.objects
        ]}
        for im in ds.images
    ]


def _lines(records) -> str:
    return "\n".join(json.dumps(r) for r in records) + "\n"


def _bad_range(records):
    records[1]["landmarks"][0]["range_center"] = "far"
    return _lines(records)


def _bad_box(records):
    records[0]["landmarks"][0]["box"] = [1, 2, 3]
    return _lines(records)


CASES = {
    "not_json": (lambda r: "{oops\n", ["truth.jsonl: line 1", "not valid JSON"]),
    "not_an_object": (lambda r: "[1, 2]\n", ["truth.jsonl: line 1: image", "must be an object"]),
    "range_not_a_number": (_bad_range, ["truth.jsonl: line 2: landmarks[0].range_center", "'far'"]),
    "box_of_three": (_bad_box, ["truth.jsonl: line 1: landmarks[0].box", "[1, 2, 3]"]),
    "images_missing": (lambda r: _lines(r[:1]), ["truth.jsonl: image: lists 1 of the 3 images"]),
    "not_utf8": (lambda r: b"\xff\xfe\x00junk", ["truth.jsonl", "not UTF-8"]),
    "folder": (None, ["truth.jsonl", "is not a file"]),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_val_refuses_a_bad_truth_file(name, base, guarded, tmp_path):
    ckpt, data, ds = base
    shutil.copytree(data, tmp_path / "data")
    shutil.copy(ckpt, tmp_path / "m.pt")
    edit, needles = CASES[name]
    truth = tmp_path / "truth.jsonl"
    if edit is None:
        truth.mkdir()
    else:
        text = edit(_records(ds))
        truth.write_bytes(text) if isinstance(text, bytes) else truth.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    argv = ["val", tmp_path / "m.pt", tmp_path / "data", "--truth", truth, "--out", out, "--device", "cpu"]
    result = guarded(argv, inputs=[tmp_path / "data", tmp_path / "m.pt", truth], outputs=[out])
    result.expect_error(2, *needles)


def test_val_takes_a_good_truth_file(base, tmp_path, capsys):
    from workbench.app.cli import main

    ckpt, data, ds = base
    truth = tmp_path / "truth.jsonl"
    truth.write_text(_lines(_records(ds)), encoding="utf-8")
    assert main(["val", str(ckpt), str(data), "--truth", str(truth), "--out", str(tmp_path / "out"),
                 "--device", "cpu", "--no-plots"]) == 0
    b = json.loads((tmp_path / "out" / "metrics.json").read_text())["breakdown"]
    assert [r["instances"] for r in b["by_range"]] == [b["instances"], 0, 0, 0]  # every label at 2.5 m
