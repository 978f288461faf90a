"""YOLO (Ultralytics, darknet) reading and writing on crafted trees made in tmp_path."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from PIL import Image

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.errors import InputError
from workbench.datasets.findings import Findings
from workbench.datasets.formats.yolo import label_path_ultralytics, names_from_yaml, yolo_rows
from workbench.datasets.io import load_dataset, save_dataset


def image(path: Path, size=(100, 50)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", size).save(path)
    return path


def label(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def ultralytics_tree(root: Path, names=None, **cfg) -> Path:
    """train: a.jpg (box), b.jpg (polygon), c.jpg (empty label), d.jpg (no label); val: e.jpg."""
    for split, stem in [("train", "a"), ("train", "b"), ("train", "c"), ("train", "d"), ("val", "e")]:
        image(root / "images" / split / f"{stem}.jpg")
    label(root / "labels/train/a.txt", "0 0.5 0.5 0.2 0.4\n1 0.25 0.25 0.1 0.1\n")
    label(root / "labels/train/b.txt", "1 0.1 0.1 0.5 0.1 0.5 0.3 0.1 0.3\n")
    label(root / "labels/train/c.txt", "")
    label(root / "labels/val/e.txt", "1 0.5 0.5 1 1\n")
    data = {
        "path": ".",
        "train": "images/train",
        "val": "images/val",
        "names": names or {0: "sign", 1: "door"},
    }
    data.update(cfg)
    (root / "data.yaml").write_text(yaml.safe_dump(data))
    return root / "data.yaml"


def test_ultralytics_tree(tmp_path):
    data_yaml = ultralytics_tree(tmp_path)
    findings = Findings()
    ds = load_dataset(tmp_path, findings=findings)
    assert ds.info["layout"] == "ultralytics" and ds.format == "yolo"
    assert ds.classes == ("sign", "door")
    by = {im.stem: im for im in ds}
    assert sorted(by) == ["a", "b", "c", "d", "e"]
    assert {s: len(ds.subset(s)) for s in ds.splits} == {"train": 4, "val": 1}
    assert by["a"].objects[0].box == Box(40.0, 15.0, 60.0, 35.0)
    assert by["a"].path == "images/train/a.jpg" and by["a"].source.endswith("labels/train/a.txt")
    assert by["b"].objects[0].box.to_array() == pytest.approx([10.0, 5.0, 50.0, 15.0])  # polygon -> its box
    assert by["c"].objects == () and by["d"].objects == ()
    assert sorted(f.code for f in findings) == ["image_unlabeled", "polygon_converted"]
    assert ds.info["notes"] == {"polygon_converted": 1, "image_unlabeled": 1}
    assert load_dataset(data_yaml).images == ds.images  # the yaml itself is a SRC too


def test_names_as_list_and_darknet_files(tmp_path):
    ultralytics_tree(tmp_path, names=["sign", "door"])
    assert load_dataset(tmp_path).classes == ("sign", "door")
    image(tmp_path / "dk" / "x.jpg")
    label(tmp_path / "dk" / "x.txt", "1 0.5 0.5 0.5 0.5\n")
    (tmp_path / "dk" / "obj.names").write_text("cat\ndog\n")
    ds = load_dataset(tmp_path / "dk")
    assert ds.info["layout"] == "side-by-side" and ds.classes == ("cat", "dog")
    assert ds.images[0].objects[0].class_name == "dog"


@pytest.mark.parametrize(
    ("names", "nc", "match"),
    [
        ({0: "a", 2: "b"}, None, r"names: names ids must be 0..n-1. Got \[0, 2\] instead"),
        ({"x": "a"}, None, r"names: names keys must be class ids"),
        ("a b", None, r"names: names must be a list or a mapping"),
        (["a", "a"], None, r"names: class names must be unique"),
        (["a", "b"], 3, r"nc: nc says 3 classes but names has 2"),
    ],
)
def test_bad_names(names, nc, match):
    with pytest.raises(InputError, match=match):
        names_from_yaml(names, Path("data.yaml"), nc)


@pytest.mark.parametrize(
    ("row", "code", "match"),
    [
        (
            "5 0.5 0.5 0.1 0.1",
            "class_id_out_of_range",
            r"b\.txt: object\[0\]\.class: class id must be in 0\.\.1. Got 5",
        ),
        ("0 0.5 nan 0.1 0.1", "value_not_finite", r"b\.txt: object\[0\]\.line 1: coordinate is not finite"),
        ("0 0.5 x 0.1 0.1", "field_invalid", r"b\.txt: object\[0\]\.line 1: row must hold numbers"),
        ("0.5 0.5 0.5 0.1 0.1", "field_invalid", r"class id must be an integer. Got '0.5'"),
        ("0 0.5 0.5 0.1", "field_invalid", r"row must be 'class cx cy w h' or a polygon"),
    ],
)
def test_bad_rows_strict_and_lenient(tmp_path, row, code, match):
    ultralytics_tree(tmp_path)
    label(tmp_path / "labels/train/b.txt", row + "\n1 0.5 0.5 0.2 0.2\n")
    with pytest.raises(InputError, match=match):
        load_dataset(tmp_path)
    findings = Findings()
    ds = load_dataset(tmp_path, findings=findings)
    assert [(f.code, f.object_index) for f in findings if f.code == code] == [(code, 0)]
    assert len(next(im for im in ds if im.stem == "b").objects) == 1  # the good row is kept


def test_orphan_label_and_missing_classes(tmp_path):
    ultralytics_tree(tmp_path)
    label(tmp_path / "labels/train/ghost.txt", "0 0.5 0.5 0.1 0.1\n")
    findings = Findings()
    ds = load_dataset(tmp_path, findings=findings)
    assert len(ds) == 5 and [f.file.endswith("ghost.txt") for f in findings if f.code == "label_orphan"] == [
        True
    ]
    (tmp_path / "data.yaml").unlink()
    with pytest.raises(InputError, match=r"no class names found: looked for data\.yaml 'names', obj\.names"):
        load_dataset(tmp_path)
    assert load_dataset(tmp_path, classes=["a", "b"]).classes == ("a", "b")  # images/ + labels/ without yaml


def test_split_entries_list_files_lists_and_foreign_path(tmp_path):
    ultralytics_tree(
        tmp_path, path="/content/datasets/elsewhere"
    )  # Colab path: falls back to the yaml's folder
    (tmp_path / "train.txt").write_text("./images/train/a.jpg\nimages/train/b.jpg\n")
    cfg = yaml.safe_load((tmp_path / "data.yaml").read_text())
    cfg.update(train="train.txt", val=["images/val"], test="missing_dir")
    (tmp_path / "data.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(
        InputError, match=r"data\.yaml: test: split path does not exist \(tried /.*/missing_dir\)"
    ):
        load_dataset(tmp_path)
    del cfg["test"]
    (tmp_path / "data.yaml").write_text(yaml.safe_dump(cfg))
    ds = load_dataset(tmp_path)
    assert [(im.stem, im.split) for im in ds] == [("a", "train"), ("b", "train"), ("e", "val")]


def test_a_relative_yaml_path_reads_absolute_entries_elsewhere(tmp_path, monkeypatch):
    """A data.yaml listing absolute folders outside its own (two sets side by side), read through a
    path relative to the working folder."""
    ultralytics_tree(tmp_path / "a")
    ultralytics_tree(tmp_path / "b")
    mix = tmp_path / "mix"
    mix.mkdir()
    cfg = {"names": {0: "sign", 1: "door"}, "val": str(tmp_path / "a/images/val"),
           "train": [str(tmp_path / "a/images/train"), str(tmp_path / "b/images/train")]}
    (mix / "data.yaml").write_text(yaml.safe_dump(cfg))
    monkeypatch.chdir(tmp_path)
    ds = load_dataset("mix/data.yaml")
    assert sorted((im.split, im.stem) for im in ds) == sorted(
        [("train", s) for s in "abcd" for _ in (0, 1)] + [("val", "e")])
    assert ds.image_path(ds.images[0]).is_file()


def test_pose_rows_use_the_box(tmp_path):
    ultralytics_tree(tmp_path, kpt_shape=[2, 3])
    label(tmp_path / "labels/train/a.txt", "0 0.5 0.5 0.2 0.4 0.1 0.1 2 0.2 0.2 2\n")
    ds = load_dataset(tmp_path)
    assert next(im for im in ds if im.stem == "a").objects[0].box == Box(40.0, 15.0, 60.0, 35.0)


def test_exif_rotated_image_normalises_by_the_shown_size(tmp_path):
    exif = Image.Exif()
    exif[0x0112] = 6
    (tmp_path / "images").mkdir()
    Image.new("RGB", (100, 50)).save(tmp_path / "images" / "r.jpg", exif=exif.tobytes())
    label(tmp_path / "labels" / "r.txt", "0 0.5 0.5 1 1\n")
    (tmp_path / "classes.txt").write_text("sign\n")
    im = load_dataset(tmp_path).images[0]
    assert (im.width, im.height) == (50, 100) and im.objects[0].box == Box(0.0, 0.0, 50.0, 100.0)


def test_label_path_rule():
    assert label_path_ultralytics(Path("/d/images/train/images/x.jpg")) == Path(
        "/d/images/train/labels/x.txt"
    )
    assert label_path_ultralytics(Path("d/images/a/x.png")) == Path("d/labels/a/x.txt")


def test_writer_rows_data_yaml_and_empty_files(tmp_path, loads_in_ultralytics):
    ultralytics_tree(tmp_path / "src")
    ds = load_dataset(tmp_path / "src")
    out = save_dataset(ds, tmp_path / "out", format="yolo")
    loads_in_ultralytics(out, ds)
    assert (out / "labels/train/a.txt").read_text() == "0 0.500000 0.500000 0.200000 0.400000\n" + (
        "1 0.250000 0.250000 0.100000 0.100000\n"
    )
    assert (out / "labels/train/c.txt").read_text() == "" and (out / "labels/train/d.txt").read_text() == ""
    cfg = yaml.safe_load((out / "data.yaml").read_text())
    assert cfg == {  # no `path`: Ultralytics and our reader then resolve splits from the YAML's folder
        "train": "images/train",
        "val": "images/val",
        "names": {0: "sign", 1: "door"},
    }
    back = load_dataset(out)
    assert [(im.path, im.split, len(im.objects)) for im in back] == [
        (im.path, im.split, len(im.objects)) for im in ds
    ]
    again = save_dataset(back, tmp_path / "again", format="yolo")  # YOLO -> internal -> YOLO: the same text
    for path in sorted((out / "labels").rglob("*.txt")):
        assert (again / path.relative_to(out)).read_text() == path.read_text()


def test_unsplit_dataset_reads_back_unsplit(tmp_path, loads_in_ultralytics):
    image(tmp_path / "src" / "x.jpg")
    ds = Dataset(
        tmp_path / "src",
        [ImageAnnotation("x.jpg", 100, 50, [ObjectAnnotation("a", Box(1, 2, 30, 40))])],
        ["a"],
    )
    out = save_dataset(ds, tmp_path / "out", format="yolo")
    assert "Not split yet" in (out / "data.yaml").read_text()
    loads_in_ultralytics(out, ds)
    back = load_dataset(out)
    assert back.splits == () and back.images[0].path == "images/x.jpg"
    assert back.images[0].objects[0].box.to_array() == pytest.approx([1, 2, 30, 40], abs=1e-4)


@pytest.mark.parametrize("layout", ["split-dirs", "side-by-side"])
def test_darknet_output_layouts(tmp_path, layout):
    image(tmp_path / "src" / "x.jpg")
    ds = Dataset(
        tmp_path / "src",
        [ImageAnnotation("x.jpg", 100, 50, [ObjectAnnotation("a", Box(1, 2, 30, 40))])],
        ["b", "a"],
    )
    out = save_dataset(ds, tmp_path / "out", format="yolo", layout=layout)
    assert (out / "classes.txt").read_text() == "b\na\n"
    back = load_dataset(out)
    assert back.info["layout"] == layout and back.classes == ("b", "a")
    assert back.images[0].objects[0].class_name == "a"
    with pytest.raises(InputError, match="only the ultralytics layout can hold splits"):
        save_dataset(
            ds.with_images([ds.images[0].__class__("x.jpg", 100, 50, split="train")]),
            tmp_path / "o2",
            format="yolo",
            layout=layout,
        )


@pytest.mark.parametrize(
    ("images", "match"),
    [
        ([("x.jpg", "train"), ("y.jpg", None)], r"1 images have no split while others do \(first: 'y.jpg'\)"),
        ([("x.jpg", "holdout")], r"split: YOLO splits must be among train, val, test. Got \['holdout'\]"),
    ],
)
def test_writer_refuses_splits_yolo_cannot_hold(tmp_path, images, match):
    for name, _ in images:
        image(tmp_path / "src" / name)
    ds = Dataset(tmp_path / "src", [ImageAnnotation(n, 100, 50, split=s) for n, s in images], ["a"])
    with pytest.raises(InputError, match=match):
        save_dataset(ds, tmp_path / "out", format="yolo")


def test_rows_need_size_and_known_class():
    im = ImageAnnotation("x.jpg", 0, 0, [ObjectAnnotation("a", Box(1, 2, 3, 4))], source="x.xml")
    with pytest.raises(InputError, match=r"x\.xml: size: YOLO needs the image size to normalise boxes"):
        yolo_rows(im, ("a",))
    im = ImageAnnotation("x.jpg", 10, 10, [ObjectAnnotation("z", Box(1, 2, 3, 4))], source="x.xml")
    with pytest.raises(InputError, match=r"x\.xml: name: class name is not in the class list. Got 'z'"):
        yolo_rows(im, ("a",))
    assert yolo_rows(im.with_objects([]), ("a",)) == ""
