"""Datasets as third-party tools write them (tests/data/wild): each is detected without flags, converts
to every format and back exactly, and every YOLO export loads under Ultralytics' own path rules (the
``loads_in_ultralytics`` fixture of conftest.py)."""

from __future__ import annotations

import pickle
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from workbench.app.cli import main
from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.errors import InputError
from workbench.datasets.findings import Findings
from workbench.datasets.formats.output_names import output_plan
from workbench.datasets.io import RENAMED_NAME, load_dataset, save_dataset
from workbench.datasets.layout import detect_layout

WILD = Path(__file__).resolve().parent / "data" / "wild"


# ---------------------------------------------------------------------------------------------- the table
@dataclass(frozen=True)
class Case:
    folder: str
    layout: str
    format: str
    classes: tuple[str, ...]
    splits: dict[str, int]
    objects: int


CASES = [
    Case("roboflow-yolov8", "ultralytics", "yolo", ("raccoon", "sign"), {"train": 3, "val": 1, "test": 1}, 6),
    Case("cvat-yolo11", "darknet", "yolo", ("sign", "raccoon"), {"train": 3}, 4),
    Case("label-studio-yolo", "label-studio", "yolo", ("raccoon", "sign"), {}, 4),
    Case("darknet", "darknet", "yolo", ("raccoon", "sign"), {"train": 2, "val": 1}, 4),
    Case("ultralytics-cache", "ultralytics", "yolo", ("raccoon", "sign"), {"train": 2, "val": 1}, 4),
    Case("cvat-images-xml", "cvat-xml", "cvat", ("sign", "raccoon", "door"), {"train": 2, "val": 1}, 5),
]
IDS = [c.folder for c in CASES]


def key(ds: Dataset, flags: bool) -> tuple:
    """What a conversion must keep: classes in order, and per image (by file name) its split, size, and
    objects in order (class, flags); the boxes are compared apart, to YOLO's 6 decimals."""
    def obj(o: ObjectAnnotation) -> tuple:
        return (o.class_name, (o.difficult, o.truncated, o.occluded) if flags else None)

    images = sorted((Path(im.path).name, im.split, im.width, im.height, tuple(obj(o) for o in im.objects))
                    for im in ds)
    return ds.classes, images


def boxes(ds: Dataset) -> np.ndarray:
    ordered = sorted(ds, key=lambda im: Path(im.path).name)
    return np.array([o.box.to_array() for im in ordered for o in im.objects]).reshape(-1, 4)


def assert_same(got: Dataset, want: Dataset, *, flags: bool) -> None:
    assert key(got, flags) == key(want, flags)
    np.testing.assert_allclose(boxes(got), boxes(want), atol=1e-3)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_detected_without_flags(case):
    src = WILD / case.folder
    found = detect_layout(src)
    assert (found.name, found.format) == (case.layout, case.format)
    assert (src / "README.md").read_text().startswith("Imitates ")
    ds = load_dataset(src)  # strict: no fatal problem in any of them
    assert ds.classes == case.classes and ds.num_objects == case.objects
    assert {s: len(ds.subset(s)) for s in ds.splits} == case.splits
    assert len(ds) == sum(case.splits.values()) or not case.splits


@pytest.mark.parametrize("target", ["voc", "yolo", "coco"])
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_converts_to_every_format_and_back_exactly(case, target, tmp_path, loads_in_ultralytics):
    ds = load_dataset(WILD / case.folder)
    there = load_dataset(save_dataset(ds, tmp_path / target, format=target))
    assert_same(there, ds, flags=target != "yolo" and case.format != "yolo")
    home = case.format if case.format in ("voc", "yolo", "coco") else "coco"  # CVAT XML is read only
    back = load_dataset(save_dataset(there, tmp_path / "back", format=home))
    assert_same(back, ds, flags=target != "yolo" and case.format != "yolo")
    assert len(back) == len(ds) and back.classes == case.classes
    if target == "yolo":
        loads_in_ultralytics(tmp_path / target, ds)
    if home == "yolo":
        loads_in_ultralytics(tmp_path / "back", ds)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_yolo_export_is_flat_and_named_as_ultralytics_expects(case, tmp_path, capsys, loads_in_ultralytics):
    out = tmp_path / "out"
    assert main(["convert", str(WILD / case.folder), "--to", "yolo", str(out), "-q"]) == 0
    printed = capsys.readouterr().out
    labels = sorted(p.relative_to(out).as_posix() for p in (out / "labels").rglob("*.txt"))
    images = sorted(p.relative_to(out).as_posix() for p in (out / "images").rglob("*.jpg"))
    assert all(len(Path(p).parts) == (3 if case.splits else 2) for p in labels + images)  # flat
    assert [p.replace("labels/", "images/", 1).replace(".txt", ".jpg") for p in labels] == images
    cfg = yaml.safe_load((out / "data.yaml").read_text())
    assert {"train", "val"} <= set(cfg) and "path" not in cfg
    if case.splits and "val" not in case.splits:  # CVAT's YOLO 1.1 has only a train subset
        assert cfg["val"] == "images/train" and "warning: the source has no validation split" in printed
        assert "# Note: the source has no validation split" in (out / "data.yaml").read_text()
    loads_in_ultralytics(out, load_dataset(WILD / case.folder))


# --------------------------------------------------------------------------------------------- Roboflow paths
def test_roboflow_split_paths_resolve_as_ultralytics_does(tmp_path):
    ds = load_dataset(WILD / "roboflow-yolov8")
    assert ds.root == WILD / "roboflow-yolov8"
    assert {im.path.split("/")[0] for im in ds} == {"train", "valid", "test"}
    assert all(im.source.endswith(".txt") and "/labels/" in im.source
               for im in ds if Path(im.source or "").is_file())
    src = tmp_path / "rf"
    shutil.copytree(WILD / "roboflow-yolov8", src)
    shutil.rmtree(src / "valid")
    with pytest.raises(InputError, match=r"data\.yaml: val: split path does not exist \(tried "
                                         + f"{tmp_path}/valid/images, then {src}/valid/images" + r"\)"):
        load_dataset(src)
    findings = Findings()
    load_dataset(src, findings=findings)
    fatal = [(f.code, f.field, f.value) for f in findings.fatal]
    assert fatal == [("field_invalid", "val", "../valid/images")]


def test_a_split_above_the_yaml_that_exists_is_used_first(tmp_path):
    """Ultralytics tries ``path / '../train/images'`` before ``train/images``: the dataset then spans
    the folder above, and image paths stay relative to a common root, without ``..``."""
    (tmp_path / "train").mkdir()
    shutil.copytree(WILD / "roboflow-yolov8" / "train", tmp_path / "train", dirs_exist_ok=True)
    (tmp_path / "proj").mkdir()
    shutil.copy(WILD / "roboflow-yolov8" / "data.yaml", tmp_path / "proj" / "data.yaml")
    shutil.copytree(WILD / "roboflow-yolov8" / "valid", tmp_path / "proj" / "valid")
    shutil.copytree(WILD / "roboflow-yolov8" / "test", tmp_path / "proj" / "test")
    ds = load_dataset(tmp_path / "proj")
    assert ds.root == tmp_path and sorted({im.path.split("/")[0] for im in ds}) == ["proj", "train"]
    assert {s: len(ds.subset(s)) for s in ds.splits} == {"train": 3, "val": 1, "test": 1}


def test_stats_of_a_roboflow_tree(tmp_path, capsys):
    assert main(["stats", str(WILD / "roboflow-yolov8"), "--no-dedup", "-q"]) == 0
    assert "5 images, 6 objects, 2 classes (yolo)" in capsys.readouterr().out
    src = tmp_path / "rf"
    shutil.copytree(WILD / "roboflow-yolov8", src)
    (src / "data.yaml").write_text("train: ../train/imgs\nval: ../valid/imgs\nnames: [raccoon, sign]\n")
    assert main(["stats", str(src), "--no-dedup", "-q"]) == 2  # not a table of zeros with exit 0
    err = capsys.readouterr().err
    assert "data.yaml: train: no image could be read; the first of 2 fatal problems: split path does not " \
           f"exist (tried {tmp_path}/train/imgs, then {src}/train/imgs)" in err


# ------------------------------------------------------------------------------------------ Ultralytics cache
def test_label_cache_is_never_unpickled(tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a label cache was unpickled")

    for name in ("load", "loads", "Unpickler"):
        monkeypatch.setattr(pickle, name, refuse)
    monkeypatch.setattr(np, "load", refuse)
    ds = load_dataset(WILD / "ultralytics-cache")
    assert ds.info["notes"] == {"label_cache_ignored": 2} and ds.num_objects == 4
    src = tmp_path / "ul"
    shutil.copytree(WILD / "ultralytics-cache", src)
    for label in (src / "labels" / "train").glob("*.txt"):
        label.unlink()
    with pytest.raises(InputError, match=r"labels/train\.cache: the only labels of these 2 images are in "
                                         r"Ultralytics' label cache, a pickle, which is never read"):
        load_dataset(src)
    findings = Findings()
    ds = load_dataset(src, findings=findings)
    assert [f.code for f in findings.fatal] == ["file_unparsable"] and len(ds) == 3
    assert sorted(f.code for f in findings if f.severity.value != "fatal") == ["image_unlabeled"] * 2


# ---------------------------------------------------------------------------------------------- darknet
def test_darknet_rules_and_errors(tmp_path):
    ds = load_dataset(WILD / "cvat-yolo11" / "obj.data")  # the data file itself is a SRC too
    assert ds.info["layout"] == "darknet" and len(ds) == 3
    assert ds.images[0].source.endswith("obj_train_data/frame_000000.txt")  # beside the image
    dk = load_dataset(WILD / "darknet")
    assert dk.images[0].source.endswith("darknet/labels/000001.txt")  # JPEGImages/ -> labels/
    src = tmp_path / "dk"
    shutil.copytree(WILD / "darknet", src)
    (src / "obj.data").write_text("classes = 3\ntrain = data/train.txt\nnames = data/obj.names\n")
    with pytest.raises(InputError, match=r"obj\.data: classes: obj\.data says classes = 3 but the class list "
                                         r"has 2 names. Got '3' instead"):
        load_dataset(src)
    (src / "obj.data").write_text("train = data/missing.txt\nnames = data/obj.names\n")
    with pytest.raises(InputError, match=r"obj\.data: train: image list does not exist: tried .*missing"):
        load_dataset(src)
    (src / "obj.data").write_text("train = data/train.txt\nnames = data/obj.names\n")
    (src / "train.txt").write_text("/home/me/darknet/data/JPEGImages/000001.jpg\n")  # another machine's
    assert load_dataset(src).images[0].path == "JPEGImages/000001.jpg"
    (src / "obj.data").unlink()  # obj.names + train.txt alone are darknet too
    (src / "train.txt").write_text("data/JPEGImages/000001.jpg\ndata/JPEGImages/000002.jpg\n")
    found = detect_layout(src)
    assert (found.name, found.annotations) == ("darknet", None)
    assert {s: len(load_dataset(src).subset(s)) for s in ("train", "val")} == {"train": 2, "val": 1}


# ---------------------------------------------------------------------------------------------- Label Studio
def test_label_studio_classes_come_from_notes_json_too(tmp_path):
    src = tmp_path / "ls"
    shutil.copytree(WILD / "label-studio-yolo", src)
    (src / "classes.txt").write_text("sign\nraccoon\n")
    with pytest.raises(InputError, match=r"classes\.txt: names: classes\.txt and notes\.json name different "
                                         r"classes \(notes\.json: \['raccoon', 'sign'\]\)"):
        load_dataset(src)
    (src / "classes.txt").unlink()
    assert load_dataset(src).classes == ("raccoon", "sign")
    shutil.rmtree(src / "images")  # exported without images
    with pytest.raises(InputError, match=r"images: no images/ folder: a Label Studio YOLO export holds"):
        load_dataset(src)


# ---------------------------------------------------------------------------------------------- CVAT XML
def test_cvat_xml_shapes_flags_and_attributes():
    ds = load_dataset(WILD / "cvat-images-xml")
    assert ds.format == "cvat" and ds.info["notes"] == {"polygon_converted": 2, "cvat_shape_without_box": 1}
    first, second, third = ds.images
    assert first.objects[0].box == Box(10.5, 8.0, 60.25, 70.0)  # xtl ytl xbr ybr, as they are
    assert first.objects[0].attributes == {"color": "grey"} and not first.objects[0].occluded
    assert first.objects[1].box == Box(5.0, 4.0, 22.0, 19.5) and first.objects[1].occluded  # a polygon
    assert first.objects[1].attributes == {"cvat_shape": "polygon"}
    assert second.objects[1].box == Box(2.0, 3.0, 40.0, 58.0)  # a polyline
    assert third.objects[0].truncated and third.split == "val"  # subset="Validation"


@pytest.mark.parametrize(
    ("xml", "match"),
    [
        ('<annotations><version>1.1</version><track id="0" label="a"><box frame="0" xtl="1" ytl="1" xbr="2" '
         'ybr="2"/></track></annotations>', r"annotations\.xml: track: this is a 'CVAT for video' export"),
        ('<?xml version="1.0"?><!DOCTYPE a [<!ENTITY x "y">]><annotations><version>1.1</version>'
         '</annotations>', r"annotations\.xml: XML refused for safety"),
        ("<annotations><version>1.1</version>" + "<meta>" * 40 + "</meta>" * 40 + "</annotations>",
         r"annotations\.xml: not valid XML: nesting is too deep \(more than 32 levels"),
        ('<annotations><version>1.1</version><image id="0" name="a.jpg" width="10" height="10">'
         '<box label="a" xtl="1" ytl="x" xbr="2" ybr="2"/></image></annotations>',
         r"annotations\.xml: image\[0\]\.box\[0\]: <box> coordinates must be finite numbers"),
    ],
    ids=["video", "entity", "deep", "bad-number"],
)
def test_cvat_xml_refusals(tmp_path, xml, match):
    (tmp_path / "images").mkdir()
    Image.new("RGB", (10, 10)).save(tmp_path / "images" / "a.jpg")
    (tmp_path / "annotations.xml").write_text(xml)
    with pytest.raises(InputError, match=match):
        load_dataset(tmp_path, format="cvat")


# ---------------------------------------------------------------------------------------------- flat names
def _nested_tree(root: Path) -> Path:
    """An Ultralytics tree whose train images lie in camera folders and share file names."""
    for k, cam in enumerate(("cam2", "cam1")):
        for split in ("train", "val"):
            (root / "images" / split / cam).mkdir(parents=True, exist_ok=True)
            (root / "labels" / split / cam).mkdir(parents=True, exist_ok=True)
            Image.new("RGB", (40 + k, 30)).save(root / "images" / split / cam / "001.jpg")
            (root / "labels" / split / cam / "001.txt").write_text(f"{k} 0.5 0.5 0.5 0.5\n")
    (root / "data.yaml").write_text("train: images/train\nval: images/val\nnames: [a, b]\n")
    return root


def test_clashing_file_names_are_renamed_and_recorded(tmp_path, capsys, loads_in_ultralytics):
    src = _nested_tree(tmp_path / "src")
    out = tmp_path / "out"
    assert main(["convert", str(src), "--to", "yolo", str(out), "-q"]) == 0
    printed = capsys.readouterr().out
    assert sorted(p.relative_to(out).as_posix() for p in (out / "images").rglob("*.jpg")) == [
        "images/train/cam1_001.jpg", "images/train/cam2_001.jpg", "images/val/cam1_001.jpg",
        "images/val/cam2_001.jpg"]
    assert ("4 images renamed, their file names clashing in the flat output folders "
            "(images/train/cam1/001.jpg -> cam1_001.jpg") in printed and str(out / RENAMED_NAME) in printed
    record = yaml.safe_load((out / RENAMED_NAME).read_text())
    assert record["renamed"][0] == {"image": "images/train/cam1/001.jpg", "split": "train",
                                    "name": "cam1_001.jpg"}
    ds = load_dataset(src)
    loads_in_ultralytics(out, ds)
    back = load_dataset(out)
    assert sorted((Path(im.path).name, im.objects[0].class_name) for im in back) == [
        ("cam1_001.jpg", "b"), ("cam1_001.jpg", "b"), ("cam2_001.jpg", "a"), ("cam2_001.jpg", "a")]
    voc = tmp_path / "voc"  # one JPEGImages/ for every split: the split folder becomes part of the name
    assert main(["convert", str(src), "--to", "voc", str(voc), "-q"]) == 0
    assert sorted(p.name for p in (voc / "JPEGImages").iterdir()) == [
        "train_cam1_001.jpg", "train_cam2_001.jpg", "val_cam1_001.jpg", "val_cam2_001.jpg"]
    assert (voc / "ImageSets" / "Main" / "val.txt").read_text() == "val_cam1_001\nval_cam2_001\n"


_PART = st.sampled_from(["a", "A", "cam1", "images", "train", "val", "valid", "x.y", "001", "cam1_001"])


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.lists(_PART, max_size=3), _PART, st.sampled_from([".jpg", ".JPG", ".png"]),
                          st.sampled_from([None, "train", "val"])), max_size=12, unique_by=lambda t: (
    "/".join([*t[0], t[1] + t[2]]))), st.booleans())
def test_property_output_names_are_flat_unique_and_order_free(entries, per_split):
    images = [ImageAnnotation("/".join([*folders, stem + suffix]), 1, 1, split=split)
              for folders, stem, suffix, split in entries]
    splits = {im.split for im in images}
    if None in splits and len(splits) > 1:
        images = [ImageAnnotation(im.path, 1, 1, split=None) for im in images]
    plan = output_plan(images, per_split=per_split)
    seen = set()
    for im, name in zip(images, plan.names):
        assert "/" not in name and name.endswith(Path(im.path).suffix)  # flat, suffix kept
        scope = im.split if per_split else None
        stem = name.rsplit(".", 1)[0].casefold()
        assert (scope, stem) not in seen  # x.txt / x.xml never shared, whatever the file system's case
        seen.add((scope, stem))
    assert [r["image"] for r in plan.renamed] == [im.path for im, n in zip(images, plan.names)
                                                  if n != Path(im.path).name]
    shuffled = output_plan(images[::-1], per_split=per_split)
    assert dict(zip((im.path for im in images[::-1]), shuffled.names)) == dict(
        zip((im.path for im in images), plan.names))


# ---------------------------------------------------------------------------------------------- data.yaml val
def _train_only_coco(tmp_path: Path) -> Path:
    root = tmp_path / "src"
    root.mkdir()
    images = []
    for k in range(6):  # distinct pictures: near-duplicates would be kept together by the split
        name = f"im{k}.jpg"
        photo = sorted((WILD / "label-studio-yolo" / "images").iterdir())[k % 3]
        Image.open(photo).rotate(90 * (k // 3)).save(root / name)
        w, h = Image.open(root / name).size
        images.append(ImageAnnotation(name, w, h, [ObjectAnnotation("sign", Box(1, 1, w - 1, h - 1))],
                                      split="train"))
    return save_dataset(Dataset(root, images, ["sign"]), tmp_path / "coco", format="coco")


def test_a_source_without_val_gets_a_data_yaml_that_ultralytics_loads(tmp_path, capsys, loads_in_ultralytics):
    coco = _train_only_coco(tmp_path)
    assert (coco / "annotations" / "instances_train.json").is_file()
    out = tmp_path / "yolo"
    assert main(["convert", str(coco), "--to", "yolo", str(out), "-q"]) == 0
    printed = capsys.readouterr().out
    assert "warning: the source has no validation split: val names the train images" in printed
    assert yaml.safe_load((out / "data.yaml").read_text())["val"] == "images/train"
    ds = load_dataset(coco)
    loads_in_ultralytics(out, ds)
    back = load_dataset(out)  # and it is still a train-only set
    assert back.splits == ("train",) and len(back) == 6
    runs = []
    for k in range(2):
        split = tmp_path / f"split{k}"
        assert main(["convert", str(coco), "--to", "yolo", str(split), "-q", "--val-from", "split", "--val",
                     "0.34", "--seed", "3"]) == 0
        printed = capsys.readouterr().out
        assert "of the train images moved to val, as lwb split does (--val 0.34, seed 3)" in printed
        assert yaml.safe_load((split / "data.yaml").read_text())["val"] == "images/val"
        loads_in_ultralytics(split, ds)
        runs.append(sorted(p.name for p in (split / "images" / "val").iterdir()))
    assert runs[0] == runs[1] and len(runs[0]) == 2  # the same seed, the same split


def test_an_unsplit_source_names_its_images_twice(tmp_path, loads_in_ultralytics):
    out = save_dataset(load_dataset(WILD / "label-studio-yolo"), tmp_path / "out", format="yolo")
    cfg = yaml.safe_load((out / "data.yaml").read_text())
    assert (cfg["train"], cfg["val"]) == ("images", "images")
    loads_in_ultralytics(out, load_dataset(WILD / "label-studio-yolo"))


# --------------------------------------------------------------------------------------------- silent empties
def test_a_forced_layout_that_finds_no_images_is_an_error(raccoon_subset, tmp_path, capsys):
    with pytest.raises(InputError, match=r"raccoon: no images found reading it as layout 'side-by-side' "
                                         r"\(voc\); without --layout/--format it is detected as 'split-dirs' "
                                         r"\(voc\)"):
        load_dataset(raccoon_subset, layout="side-by-side")
    with pytest.raises(InputError, match=r"no format 'yolo' dataset found; without --layout/--format it is "
                                         r"detected as 'split-dirs' \(voc\)"):
        load_dataset(raccoon_subset, format="yolo")
    out = tmp_path / "out"
    assert main(["convert", str(raccoon_subset), "--layout", "side-by-side", "--to", "coco", str(out)]) == 2
    assert "no images found reading it as layout 'side-by-side'" in capsys.readouterr().err
    assert not out.exists()
    empty = save_dataset(Dataset(tmp_path, [], ["a"]), tmp_path / "empty", format="yolo")
    assert len(load_dataset(empty, format="yolo")) == 0  # an empty set we wrote is still one


def test_the_folder_above_a_dataset_names_the_subfolders_that_hold_one(tmp_path):
    for split in ("train", "valid"):
        shutil.copytree(WILD / "label-studio-yolo", tmp_path / "amenity" / split)
    (tmp_path / "amenity" / "README.roboflow.txt").write_text("exported via roboflow.com\n")
    with pytest.raises(InputError, match=r"amenity: no dataset found. Looked for .*These subfolders hold "
                                         r"a dataset: train/ \(label-studio, yolo\), valid/ \(label-studio, "
                                         r"yolo\)"):
        detect_layout(tmp_path / "amenity")
