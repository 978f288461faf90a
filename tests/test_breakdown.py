"""Recall and box-height error by range and by box height: crafted detections, the tables, the files,
and the ranges read from a render's groundtruth.jsonl."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.detection import Detections
from workbench.core.detection.breakdown import (
    bin_label,
    class_thresholds,
    detection_breakdown,
    format_breakdown,
    format_breakdowns,
    write_breakdown,
)
from workbench.core.errors import InputError
from workbench.datasets.synth.truth_ranges import label_ranges

o = ObjectAnnotation


def _dataset(root: Path) -> Dataset:
    """Labels 10, 20, 40, 100 and 200 px tall (one per height bin) at 2, 4, 7, 12 and 5 m; a difficult one."""
    images = (
        ImageAnnotation(
            "a.png", 640, 480, (o("sign", Box(0, 0, 10, 10)), o("shelf", Box(100, 100, 120, 120)))
        ),
        ImageAnnotation(
            "b.png",
            640,
            480,
            (o("sign", Box(0, 0, 40, 40)), o("sofa", Box(300, 0, 400, 100), difficult=True)),
        ),
        ImageAnnotation(
            "c.png", 640, 480, (o("shelf", Box(0, 0, 100, 100)), o("sofa", Box(200, 0, 400, 200)))
        ),
    )
    return Dataset(root, images, ("sign", "shelf", "sofa"))


RANGES = [[2.0, 4.0], [7.0, 1.0], [12.0, 5.0]]  # the difficult sofa's range counts nowhere


def _detections() -> list[Detections]:
    return [
        # the 10 px sign found exactly; the 20 px shelf missed
        Detections([[0, 0, 10, 10]], [0.9], [0]),
        # the 40 px sign found 10 % too tall; a box on the difficult sofa (ignored); a 30 px false box
        Detections([[0, 0, 40, 44], [300, 0, 400, 100], [500, 0, 530, 30]], [0.8, 0.9, 0.7], [0, 2, 1]),
        # the 100 px shelf at score 0.3 (below the shelf's own threshold in one test); the sofa 5 % short
        Detections([[0, 0, 100, 100], [200, 0, 400, 190]], [0.3, 0.95], [1, 2]),
    ]


def test_counts_recall_and_height_error_per_bin(tmp_path):
    b = detection_breakdown(_dataset(tmp_path), _detections(), thresholds=0.25, ranges=RANGES)
    assert (b["images"], b["instances"], b["found"]) == (3, 5, 4)
    assert b["recall"] == pytest.approx(0.8)
    assert (b["false_boxes"], b["fp_per_image"]) == (1, pytest.approx(1 / 3))
    height = {r["bin"]: r for r in b["by_height"]}
    assert list(height) == ["< 16 px", "16-32 px", "32-64 px", "64-128 px", ">= 128 px"]
    assert [r["instances"] for r in b["by_height"]] == [1, 1, 1, 1, 1]
    assert [r["found"] for r in b["by_height"]] == [1, 0, 1, 1, 1]
    assert height["16-32 px"]["recall"] == 0.0 and math.isnan(height["16-32 px"]["height_err_pct_median"])
    assert height["32-64 px"]["height_err_pct_median"] == pytest.approx(10.0)
    assert height[">= 128 px"]["height_err_pct_median"] == pytest.approx(5.0)
    assert [r["false_boxes"] for r in b["by_height"]] == [0, 1, 0, 0, 0]  # binned by their own height
    rng = {r["bin"]: r for r in b["by_range"]}
    assert list(rng) == ["0-3 m", "3-6 m", "6-10 m", ">= 10 m"]
    assert [(r["instances"], r["found"]) for r in b["by_range"]] == [(1, 1), (2, 1), (1, 1), (1, 1)]
    assert rng["3-6 m"]["recall"] == 0.5 and rng["3-6 m"]["height_err_pct_median"] == pytest.approx(5.0)
    assert b["recall_within"] == {8.0: pytest.approx(3 / 4)}
    assert b["no_range"] == 0


def test_per_class_thresholds(tmp_path):
    ds = _dataset(tmp_path)
    b = detection_breakdown(ds, _detections(), thresholds={"sign": 0.25, "shelf": 0.5, "sofa": 0.25})
    assert b["found"] == 3  # the shelf at 0.3 is below its class's 0.5
    assert b["false_boxes"] == 1  # the false shelf box at 0.7 stays
    assert b["thresholds"] == {"sign": 0.25, "shelf": 0.5, "sofa": 0.25}
    assert "per-class scores sign 0.25, shelf 0.5, sofa 0.25" in format_breakdown(b)
    with pytest.raises(ValueError, match=r"thresholds must name every class; \['sofa'\] missing"):
        class_thresholds(ds.classes, {"sign": 0.2, "shelf": 0.2})
    assert class_thresholds(ds.classes, [0.1, 0.2, 0.3]).tolist() == [0.1, 0.2, 0.3]  # in class order
    with pytest.raises(ValueError, match=r"one score per class \(3\). Got 2 instead."):
        class_thresholds(ds.classes, (0.1, 0.2))
    with pytest.raises(ValueError, match=r"thresholds must lie in \[0, 1\]. Got \[1.5, 1.5, 1.5\] instead."):
        class_thresholds(ds.classes, 1.5)


def test_without_ranges_and_unknown_ranges(tmp_path):
    ds = _dataset(tmp_path)
    b = detection_breakdown(ds, _detections(), thresholds=0.25, range_note="no groundtruth.jsonl")
    assert b["by_range"] is None and b["recall_within"] == {} and b["range_note"] == "no groundtruth.jsonl"
    text = format_breakdown(b)
    assert "no table by range: no groundtruth.jsonl" in text and "box height" in text
    partial = [[2.0, math.nan], [7.0, 1.0], [math.nan, 5.0]]
    b = detection_breakdown(ds, _detections(), thresholds=0.25, ranges=partial)
    assert b["no_range"] == 2 and sum(r["instances"] for r in b["by_range"]) == 3
    assert "2 labels without a range left out of it" in format_breakdown(b)
    with pytest.raises(ValueError, match=r"ranges must hold one entry per image \(3\). Got 1 instead."):
        detection_breakdown(ds, _detections(), thresholds=0.25, ranges=[[1.0]])
    with pytest.raises(ValueError, match=r"detections must hold one entry per image \(3\). Got 0 instead."):
        detection_breakdown(ds, [], thresholds=0.25)


def test_empty_dataset_and_no_detections(tmp_path):
    empty = Dataset(tmp_path, (), ("sign",))
    b = detection_breakdown(empty, [], thresholds=0.25, ranges=[])
    assert b["instances"] == 0 and math.isnan(b["recall"]) and b["fp_per_image"] == 0.0
    assert all(r["instances"] == 0 and math.isnan(r["recall"]) for r in b["by_range"])
    ds = _dataset(tmp_path)
    b = detection_breakdown(ds, [Detections()] * 3, thresholds=0.25)
    assert b["recall"] == 0.0 and b["false_boxes"] == 0
    format_breakdown(b)


def test_side_by_side_and_files(tmp_path):
    ds = _dataset(tmp_path)
    a = detection_breakdown(ds, _detections(), thresholds=0.25, ranges=RANGES)
    b = detection_breakdown(ds, [Detections()] * 3, thresholds=0.25, range_note="real photos")
    text = format_breakdowns({"training look": a, "held-out": b})
    lines = text.splitlines()
    assert any(line.startswith("training look: 3 images, 5 labels") for line in lines)
    assert "held-out: no table by range: real photos" in text
    row = next(line for line in lines if line.startswith("32-64 px"))
    assert row.split()[2:6] == ["1", "1", "1.000", "10.00"]  # the first set's columns, then the second's
    (tmp_path / "out0").mkdir()
    paths = write_breakdown(a, tmp_path / "out0", plots=True)
    assert paths["by_range"].read_text().splitlines()[1] == "0-3 m,0.0,3.0,1,1,1.0,0.0"
    assert paths["by_height"].read_text().startswith("bin,lo,hi,instances,found,recall,height_err_pct_median")
    assert paths["breakdown_plot"].stat().st_size > 1000
    (tmp_path / "out1").mkdir()
    assert set(write_breakdown(b, tmp_path / "out1", plots=False)) == {"by_height"}


def test_bin_labels():
    assert [
        bin_label(0, 16, "px"),
        bin_label(16, 32, "px"),
        bin_label(0, 3, "m"),
        bin_label(10, np.inf, "m"),
    ] == [
        "< 16 px",
        "16-32 px",
        "0-3 m",
        ">= 10 m",
    ]


# --- ranges from a render ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def render(tmp_path_factory):
    from workbench.datasets.synth import SynthSettings, render_dataset

    out = tmp_path_factory.mktemp("breakdown") / "ward"
    return render_dataset("ward", "robot-cam", out, SynthSettings(n_images=4, seed=3, progress=False))


def test_ranges_from_the_render_agree_across_formats(render):
    from workbench.datasets.io import load_dataset

    voc = load_dataset(render.dataset_paths["voc"])
    yolo = load_dataset(render.dataset_paths["yolo"] / "data.yaml")
    coco = load_dataset(render.dataset_paths["coco"])
    got = {}
    for name, ds in (("voc", voc), ("yolo", yolo), ("coco", coco)):
        r = label_ranges(ds)
        assert r.ranges is not None and len(r.ranges) == len(ds.images)
        got[name] = {
            (Path(im.path).name, ob.class_name): rr
            for im, rs in zip(ds.images, r.ranges)
            for ob, rr in zip(im.objects, rs)
        }
        assert all(np.isfinite(list(got[name].values())))
    assert "from the labels' attributes" in label_ranges(coco).note
    assert "groundtruth.jsonl" in label_ranges(voc).note
    assert got["voc"] == pytest.approx(got["yolo"]) and got["voc"] == pytest.approx(got["coco"])


def test_real_set_has_no_ranges(raccoon_subset):
    from workbench.datasets.io import load_dataset

    r = label_ranges(load_dataset(raccoon_subset))
    assert r.ranges is None and "records no ranges" in r.note


def test_another_renders_truth_is_not_used(render, tmp_path):
    from workbench.datasets.io import load_dataset

    voc = tmp_path / "copy" / "voc"
    shutil.copytree(render.dataset_paths["voc"], voc)
    lines = (render.out / "groundtruth.jsonl").read_text().splitlines()
    (tmp_path / "copy" / "groundtruth.jsonl").write_text("\n".join(lines[:2]) + "\n")
    ds = load_dataset(voc)
    found = label_ranges(ds)
    assert found.ranges is None and "lists 2 of the 4 images: not this data's render" in found.note
    with pytest.raises(InputError, match=r"groundtruth.jsonl: image: lists 2 of the 4 images; not listed"):
        label_ranges(ds, tmp_path / "copy" / "groundtruth.jsonl")


def _truth_with(tmp_path: Path, render, edit) -> Path:
    records = [json.loads(line) for line in (render.out / "groundtruth.jsonl").read_text().splitlines()]
    text = edit(records)
    path = tmp_path / "truth.jsonl"
    path.write_bytes(text) if isinstance(text, bytes) else path.write_text(text)
    return path


def _lines(records) -> str:
    return "\n".join(json.dumps(r) for r in records) + "\n"


def _bad_range(records):
    records[1]["landmarks"].insert(
        0, {"class": "clock", "annotated": True, "box": [1, 2, 30, 40], "range_center": "far"}
    )
    return _lines(records)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda r: "{not json\n", r"truth.jsonl: line 1: not valid JSON"),
        (lambda r: "[1, 2]\n", r"truth.jsonl: line 1: image: must be an object with an 'image' name"),
        (_bad_range, r"truth.jsonl: line 2: landmarks\[0\].range_center: must be a finite number. Got 'far'"),
        (lambda r: _lines([r[0], r[0]]), r"truth.jsonl: line 2: image: names an image listed before"),
        (lambda r: b"\xff\xfe\x00garbage", r"truth.jsonl: is not UTF-8 text"),
    ],
    ids=["not_json", "not_an_object", "range_not_a_number", "repeated_image", "not_utf8"],
)
def test_bad_truth_files(render, tmp_path, edit, message):
    from workbench.datasets.io import load_dataset

    ds = load_dataset(render.dataset_paths["voc"])
    with pytest.raises(InputError, match=message):
        label_ranges(ds, _truth_with(tmp_path, render, edit))
