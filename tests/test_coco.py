"""COCO instances JSON: arbitrary category ids, iscrowd, exact float round trips, crafted bad files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.errors import InputError
from workbench.datasets.findings import Findings
from workbench.datasets.formats.coco import coco_annotation
from workbench.datasets.io import load_dataset, save_dataset
from workbench.datasets.layout import split_from_name


def coco_doc() -> dict:
    return {
        "info": {"description": "crafted"},
        "licenses": [{"id": 1, "name": "MIT"}],
        "images": [
            {"id": 0, "file_name": "a.jpg", "width": 100, "height": 50, "license": 1},
            {"id": 7, "file_name": "b.jpg", "width": 100, "height": 50},
        ],
        "annotations": [
            {
                "id": 1,
                "image_id": 0,
                "category_id": 0,
                "bbox": [0.1, 0.2, 10.3, 20.7],
                "area": 213.21,
                "iscrowd": 0,
                "segmentation": [[0.1, 0.2, 10.4, 0.2, 10.4, 20.9]],
            },
            {
                "id": 5,
                "image_id": 0,
                "category_id": 9,
                "bbox": [33.3, 11.1, 22.2, 7.7],
                "area": 170.94,
                "iscrowd": 1,
                "attributes": {"occluded": True, "pose": "Left"},
            },
            {
                "id": 9,
                "image_id": 7,
                "category_id": 0,
                "bbox": [1, 2, 3, 4],
                "area": 12,
                "iscrowd": 0,
                "score": 0.5,
            },
        ],
        "categories": [
            {"id": 9, "name": "door", "supercategory": "site"},
            {"id": 0, "name": "sign", "supercategory": "site"},
            {"id": 4, "name": "unused", "supercategory": "site"},
        ],
    }


def write_coco(root: Path, doc: dict | None = None, name: str = "annotations/instances.json") -> Path:
    (root / "images").mkdir(parents=True, exist_ok=True)
    for im in (doc or coco_doc())["images"]:
        Image.new("RGB", (100, 50)).save(root / "images" / im["file_name"])
    path = root / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc or coco_doc()))
    return path


def test_read_categories_flags_and_attributes(tmp_path):
    path = write_coco(tmp_path)
    ds = load_dataset(path)
    assert ds.classes == ("sign", "unused", "door")  # category id order 0, 4, 9; unused kept
    assert [c["id"] for c in ds.info["coco_categories"]] == [0, 4, 9]
    a, b = ds.images
    assert (a.path, a.width, a.height, a.attributes["coco_id"]) == ("images/a.jpg", 100, 50, 0)
    assert b.attributes["coco_id"] == 7 and b.split is None
    sign, door = a.objects
    assert sign.box == Box(0.1, 0.2, 0.1 + 10.3, 0.2 + 20.7) and not sign.difficult
    assert door.difficult and door.attributes["iscrowd"] == 1 and door.occluded
    assert door.attributes["pose"] == "Left"
    assert load_dataset(tmp_path).images == ds.images  # the folder finds the same file


def test_round_trip_gives_the_same_json(tmp_path):
    src = write_coco(tmp_path / "src")
    out = save_dataset(load_dataset(src), tmp_path / "out", format="coco")
    written = json.loads((out / "annotations" / "instances.json").read_text())
    original = coco_doc()
    assert (
        written["categories"]
        == original["categories"][1:2] + original["categories"][2:] + (original["categories"][:1])
    )  # in id order, ids kept
    assert written["images"] == original["images"]
    by_id = {a["id"]: a for a in written["annotations"]}
    for ann in original["annotations"]:
        assert by_id[ann["id"]]["bbox"] == ann["bbox"]  # the same floats, bit for bit
        assert by_id[ann["id"]]["area"] == ann["area"] and by_id[ann["id"]]["iscrowd"] == ann["iscrowd"]
    assert by_id[1]["segmentation"] == original["annotations"][0]["segmentation"]
    assert by_id[5]["attributes"] == {"occluded": True, "pose": "Left"} and by_id[9]["score"] == 0.5
    assert written["info"] == original["info"] and written["licenses"] == original["licenses"]
    again = save_dataset(load_dataset(out), tmp_path / "again", format="coco")
    assert (again / "annotations/instances.json").read_text() == (
        out / "annotations/instances.json"
    ).read_text()


def test_new_files_number_ids_from_zero_and_one(tmp_path):
    Image.new("RGB", (20, 20)).save(tmp_path / "x.jpg")
    Image.new("RGB", (20, 20)).save(tmp_path / "y.jpg")
    objs = [ObjectAnnotation("b", Box(1, 1, 5, 5), truncated=True), ObjectAnnotation("a", Box(2, 2, 9, 9))]
    ds = Dataset(
        tmp_path, [ImageAnnotation("x.jpg", 20, 20, objs), ImageAnnotation("y.jpg", 20, 20)], ["a", "b"]
    )
    out = save_dataset(ds, tmp_path / "out", format="coco")
    doc = json.loads((out / "annotations/instances.json").read_text())
    assert [im["id"] for im in doc["images"]] == [0, 1]
    assert [a["id"] for a in doc["annotations"]] == [1, 2]
    assert doc["categories"] == [
        {"id": 1, "name": "a", "supercategory": ""},
        {"id": 2, "name": "b", "supercategory": ""},
    ]
    assert doc["annotations"][0] == {
        "id": 1,
        "image_id": 0,
        "category_id": 2,
        "bbox": [1.0, 1.0, 4.0, 4.0],
        "area": 16.0,
        "iscrowd": 0,
        "segmentation": [],
        "attributes": {"truncated": True},
    }
    back = load_dataset(out)
    assert back.images[0].objects[0].truncated and back.images[0].path == "images/x.jpg"


def test_changed_box_gets_new_bbox_area_and_no_segmentation():
    obj = ObjectAnnotation(
        "a",
        Box(0, 0, 2, 2),
        attributes={"coco_bbox": [0, 0, 3, 3], "area": 9, "segmentation": [[0, 0, 3, 0, 3, 3]]},
    )
    ann = coco_annotation(obj, 1, 0, 4)
    assert (ann["bbox"], ann["area"], ann["segmentation"]) == ([0.0, 0.0, 2.0, 2.0], 4.0, [])


def test_splits_from_file_names(tmp_path):
    doc = coco_doc()
    write_coco(tmp_path, doc, "annotations/instances_train2017.json")
    val = {
        **doc,
        "images": [{"id": 100, "file_name": "c.jpg", "width": 100, "height": 50}],
        "annotations": [],
    }
    write_coco(tmp_path, val, "annotations/instances_val2017.json")
    ds = load_dataset(tmp_path)
    assert [(im.stem, im.split) for im in ds] == [("a", "train"), ("b", "train"), ("c", "val")]
    out = save_dataset(ds, tmp_path / "out", format="coco")
    assert sorted(p.name for p in (out / "annotations").iterdir()) == [
        "instances_train.json",
        "instances_val.json",
    ]
    assert (out / "images/train/a.jpg").is_file() and (out / "images/val/c.jpg").is_file()
    assert [(im.stem, im.split) for im in load_dataset(out)] == [(im.stem, im.split) for im in ds]


@pytest.mark.parametrize(
    ("path", "split"),
    [
        ("instances_train2017.json", "train"),
        ("instances_val.json", "val"),
        ("valid/_annotations.coco.json", "val"),
        ("instances.json", None),
        ("instances_default.json", None),
        ("test/x.json", "test"),
    ],
)
def test_split_from_name(path, split):
    assert split_from_name(Path(path)) == split


def _break(doc: dict, where: str, value) -> dict:
    kind, index, key = where.split(".")
    doc[kind][int(index)][key] = value
    return doc


@pytest.mark.parametrize(
    ("where", "value", "code", "match"),
    [
        ("annotations.0.bbox", [1, 2, 3], "field_invalid", r"annotations\[0\]\.bbox: bbox must be 4 numbers"),
        (
            "annotations.0.bbox",
            [1, float("nan"), 3, 4],
            "value_not_finite",
            r"annotations\[0\]\.bbox: bbox is not",
        ),
        (
            "annotations.1.category_id",
            77,
            "class_id_out_of_range",
            r"category_id is not a category of this file",
        ),
        (
            "annotations.2.image_id",
            55,
            "field_invalid",
            r"annotations\[2\]\.image_id: image_id is not an image",
        ),
        ("images.1.id", "seven", "field_invalid", r"images\[1\]: image needs an integer id and a file_name"),
    ],
)
def test_bad_entries_strict_and_lenient(tmp_path, where, value, code, match):
    path = write_coco(tmp_path, _break(coco_doc(), where, value))
    with pytest.raises(InputError, match=match):
        load_dataset(path)
    findings = Findings()
    ds = load_dataset(path, findings=findings)
    assert {f.code for f in findings} == {code}
    if where.startswith("images"):  # the image is left out, and so (reported too) is its annotation
        assert len(ds) == 1 and ds.num_objects == 2 and len(findings) == 2
    else:  # only the bad annotation is left out
        assert len(ds) == 2 and ds.num_objects == 2 and len(findings) == 1


def test_unparsable_and_wrong_categories(tmp_path):
    path = tmp_path / "x.json"
    path.write_text("{not json")
    with pytest.raises(InputError, match=r"x\.json: not valid JSON"):
        load_dataset(path)
    path.write_text(
        json.dumps({"images": [], "categories": [{"id": 1, "name": "a"}, {"id": 2, "name": "a"}]})
    )
    with pytest.raises(InputError, match="categories: category names must be unique"):
        load_dataset(path)
    path.write_text(json.dumps({"images": [], "categories": [{"name": "a"}]}))
    with pytest.raises(InputError, match=r"categories\[0\]: category needs an integer id and a name"):
        load_dataset(path)
    path.write_text(json.dumps({"annotations": []}))
    with pytest.raises(InputError, match=r"not a COCO instances file \(no 'images' list\)"):
        load_dataset(path)


def test_missing_size_is_read_from_header(tmp_path):
    doc = coco_doc()
    del doc["images"][1]["width"]
    findings = Findings()
    ds = load_dataset(write_coco(tmp_path, doc), findings=findings)
    assert (ds.images[1].width, ds.images[1].height) == (100, 50)
    assert [f.code for f in findings] == ["size_from_header"]
