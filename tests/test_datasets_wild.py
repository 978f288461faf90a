"""Datasets as they come (issue 13): a Roboflow COCO export and the COCO identity through VOC and YOLO,
unused classes, ``--classes`` that names a missing file, unreadable images, and the smaller items
(EXIF orientation, VOC number format, COCO findings, ``--json -``, missing report folders, clipping)."""

from __future__ import annotations

import json
import os
import shutil
import struct
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from workbench.app.cli import main
from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box, coco_to_xyxy, xyxy_to_coco, xyxy_to_yolo, yolo_to_xyxy
from workbench.core.errors import InputError
from workbench.datasets.categories import SIDECAR_NAME, drop_empty_classes, read_sidecar
from workbench.datasets.cli.args import parse_classes
from workbench.datasets.formats.coco import new_bbox
from workbench.datasets.imageinfo import read_image_info
from workbench.datasets.io import load_dataset, save_dataset
from workbench.datasets.layout import detect_layout
from workbench.datasets.validation.validate import validate

DATA = Path(__file__).parent / "data"
ROBOFLOW = DATA / "roboflow-coco"
RACCOON = DATA / "raccoon"
CATEGORIES = [{"id": 0, "name": "amenity", "supercategory": "none"},
              {"id": 1, "name": "bed", "supercategory": "amenity"},
              {"id": 2, "name": "chair", "supercategory": "amenity"},
              {"id": 3, "name": "sofa", "supercategory": "amenity"}]


def coco_files(folder: Path) -> dict[str, dict]:
    """split -> COCO document, for a folder holding COCO JSONs (ours or Roboflow's)."""
    out = {}
    for path in sorted(folder.rglob("*.json")):
        if path.name.startswith("."):
            continue
        doc = json.loads(path.read_text())
        roboflow = path.name == "_annotations.coco.json"
        split = path.parent.name if roboflow else path.stem.removeprefix("instances_")
        out[{"valid": "val"}.get(split, split)] = doc
    return out


def identity(doc: dict) -> tuple:
    """What a round trip must keep: categories (ids, names, supercategories, order), images and boxes."""
    cats = [(c["id"], c["name"], c["supercategory"]) for c in doc["categories"]]
    name_of = {c["id"]: c["name"] for c in doc["categories"]}
    images = []
    for im in doc["images"]:
        boxes = [(name_of[a["category_id"]], a["bbox"], a["area"]) for a in doc["annotations"]
                 if a["image_id"] == im["id"]]
        images.append((Path(im["file_name"]).name, im["width"], im["height"], boxes))
    return cats, sorted(images)


# --- the Roboflow COCO export --------------------------------------------------------------------

def test_roboflow_coco_is_detected_without_flags():
    found = detect_layout(ROBOFLOW)
    assert (found.name, found.format) == ("coco", "coco")
    ds = load_dataset(ROBOFLOW)
    assert len(ds) == 4 and ds.num_objects == 4 and ds.classes == ("amenity", "bed", "chair", "sofa")
    assert ds.info["coco_categories"] == CATEGORIES
    assert sorted({im.split for im in ds}) == ["train", "val"]


def _coco_with(tmp_path: Path, doc: dict) -> Path:
    root = tmp_path / "src"
    (root / "images").mkdir(parents=True)
    for im in doc["images"]:
        Image.new("RGB", (im["width"], im["height"])).save(root / "images" / im["file_name"])
    (root / "annotations").mkdir()
    (root / "annotations" / "instances.json").write_text(json.dumps(doc))
    return root / "annotations" / "instances.json"


EMPTY_COCO = {"images": [], "annotations": [], "categories": [  # in id order, as the COCO reader orders them
    {"id": 3, "name": "door", "supercategory": "site"}, {"id": 7, "name": "sign", "supercategory": "site"}]}
NO_OBJECTS = {"images": [{"id": 1, "file_name": "a.jpg", "width": 40, "height": 30}], "annotations": [],
              "categories": [{"id": 0, "name": "sign", "supercategory": "site"}]}


@pytest.mark.parametrize("via", ["voc", "yolo"])
@pytest.mark.parametrize("case", ["roboflow", "no images", "no objects"])
def test_coco_through_voc_and_yolo_comes_back_exactly(tmp_path, via, case):
    src = {"roboflow": lambda: ROBOFLOW, "no images": lambda: _coco_with(tmp_path, EMPTY_COCO),
           "no objects": lambda: _coco_with(tmp_path, NO_OBJECTS)}[case]()
    middle = save_dataset(load_dataset(src), tmp_path / via, format=via)
    back = save_dataset(load_dataset(middle), tmp_path / "back", format="coco")
    original = coco_files(src if src.is_dir() else src.parent)
    again = coco_files(back)
    if case != "roboflow":  # unsplit: one instances.json each
        original, again = {"": next(iter(original.values()))}, {"": next(iter(again.values()))}
    assert again.keys() == original.keys()
    for split in original:
        assert identity(again[split]) == identity(original[split]), split


@pytest.mark.parametrize("via", ["voc", "yolo"])
def test_lwb_convert_round_trip_of_the_roboflow_export(tmp_path, guarded, via):
    middle, back = tmp_path / via, tmp_path / "back"
    for src, fmt, out in ((ROBOFLOW, via, middle), (middle, "coco", back)):
        r = guarded(["convert", src, "--to", fmt, out, "-q"], inputs=[src], outputs=[out])
        assert r.code == 0, r.err
    original, again = coco_files(ROBOFLOW), coco_files(back)
    assert again.keys() == original.keys() == {"train", "val"}
    assert all(identity(again[s]) == identity(original[s]) for s in original)


def test_the_sidecar_leaves_the_files_other_tools_read_as_they_expect_them(tmp_path):
    ds = load_dataset(ROBOFLOW)
    voc = save_dataset(ds, tmp_path / "voc", format="voc")
    yolo = save_dataset(ds, tmp_path / "yolo", format="yolo")
    assert (voc / "classes.txt").read_text().splitlines() == list(ds.classes)  # LabelImg: a class a line
    cfg = yaml.safe_load((yolo / "data.yaml").read_text())
    assert set(cfg) == {"train", "val", "names"}  # nothing Ultralytics would trip on
    assert read_sidecar(voc) == read_sidecar(yolo) == CATEGORIES
    assert detect_layout(voc).format == "voc" and detect_layout(yolo).format == "yolo"


@pytest.mark.parametrize(("categories", "sidecar"), [
    ([{"id": 1, "name": "a", "supercategory": ""}, {"id": 2, "name": "b", "supercategory": ""}], False),
    ([{"id": 1, "name": "a", "supercategory": "x"}, {"id": 2, "name": "b", "supercategory": ""}], True),
    ([{"id": 0, "name": "a", "supercategory": ""}, {"id": 1, "name": "b", "supercategory": ""}], True),
    ([], False),
])
def test_a_sidecar_is_written_only_when_it_says_something(tmp_path, categories, sidecar):
    ds = Dataset(tmp_path, [], [c["name"] for c in categories], format="coco",
                 info={"coco_categories": categories})
    out = save_dataset(ds, tmp_path / "out", format="voc")
    assert (out / SIDECAR_NAME).is_file() == sidecar


def test_a_sidecar_that_no_longer_matches_the_classes_is_not_used(tmp_path):
    voc = save_dataset(load_dataset(ROBOFLOW), tmp_path / "voc", format="voc")
    (voc / "classes.txt").write_text("project\nbed\nchair\nsofa\n")  # renamed by hand since
    back = save_dataset(load_dataset(voc), tmp_path / "c", format="coco")
    cats = coco_files(back)["train"]["categories"]
    assert [(c["id"], c["name"], c["supercategory"]) for c in cats] == [
        (1, "project", ""), (2, "bed", ""), (3, "chair", ""), (4, "sofa", "")]  # new numbering, as before


@pytest.mark.parametrize(("text", "match"), [
    ("categories: 3\n", r"coco_categories\.yaml: categories: must hold a list 'categories'"),
    ("categories:\n- {id: a, name: x}\n",
     r"coco_categories\.yaml: categories\[0\]: category needs an integer id and a name"),
    ("categories:\n- {id: 1, name: x}\n- {id: 1, name: y}\n",
     r"coco_categories\.yaml: categories\[1\]\.id: categories\[0\] and categories\[1\] both have id 1"),
])
def test_a_broken_sidecar_is_refused(tmp_path, text, match):
    voc = save_dataset(load_dataset(ROBOFLOW), tmp_path / "voc", format="voc")
    (voc / SIDECAR_NAME).write_text(text)
    with pytest.raises(InputError, match=match):
        load_dataset(voc)


# --- classes no object uses ----------------------------------------------------------------------

def test_an_unused_category_is_an_info_finding():
    report = validate(ROBOFLOW)
    (f,) = report.of_code("class_unused")
    assert f.severity.value == "info" and f.value == "amenity" and f.field == "categories"
    assert "COCO id 0" in f.message and "--drop-empty-classes" in f.message
    assert report.exit_code == 0


@pytest.mark.parametrize(("classes", "objects", "kept", "messages"), [
    (("amenity", "bed", "sofa"), ["bed", "sofa"], ("bed", "sofa"),
     ["dropped 1 class with no objects: 'amenity' (class 0)", "class indices renumbered: 'bed' 1 -> 0, "
      "'sofa' 2 -> 1"]),
    (("bed", "x", "sofa"), ["bed", "sofa"], ("bed", "sofa"),
     ["dropped 1 class with no objects: 'x' (class 1)", "class indices renumbered: 'sofa' 2 -> 1"]),
    (("bed", "sofa", "x", "y"), ["sofa", "bed"], ("bed", "sofa"),
     ["dropped 2 classes with no objects: 'x' (class 2), 'y' (class 3)"]),
    (("bed", "sofa"), ["bed", "sofa"], ("bed", "sofa"), []),
    ((), [], (), []),
])
def test_drop_empty_classes_table(tmp_path, classes, objects, kept, messages):
    im = ImageAnnotation("x.jpg", 10, 10, [ObjectAnnotation(c, Box(1, 1, 5, 5)) for c in objects])
    out, said = drop_empty_classes(Dataset(tmp_path, [im], classes))
    assert out.classes == kept and said == messages
    assert [o.class_name for o in out.images[0].objects] == objects  # no object is touched


def test_convert_drop_empty_classes_renumbers_and_says_so(tmp_path, guarded):
    out = tmp_path / "yolo"
    r = guarded(["convert", ROBOFLOW, "--to", "yolo", out, "--drop-empty-classes", "-q"], inputs=[ROBOFLOW],
                outputs=[out])
    assert r.code == 0, r.err
    assert "dropped 1 class with no objects: 'amenity' (COCO id 0, supercategory 'none')" in r.out
    assert "'bed' 1 -> 0, 'chair' 2 -> 1, 'sofa' 3 -> 2" in r.out
    assert yaml.safe_load((out / "data.yaml").read_text())["names"] == {0: "bed", 1: "chair", 2: "sofa"}
    back = save_dataset(load_dataset(out), tmp_path / "coco", format="coco")
    cats = coco_files(back)["train"]["categories"]
    assert cats == CATEGORIES[1:]  # the others keep their ids and supercategories


def test_convert_without_the_flag_keeps_the_class_and_says_so(tmp_path, guarded):
    out = tmp_path / "voc"
    r = guarded(["convert", ROBOFLOW, "--to", "voc", out, "-q"], inputs=[ROBOFLOW], outputs=[out])
    assert r.code == 0 and "1 class with no objects kept: 'amenity' (COCO id 0" in r.out
    assert "--drop-empty-classes leaves it out" in r.out


# --- --classes -------------------------------------------------------------------------------------

@pytest.mark.parametrize(("value", "expected"), [
    (None, None),
    ("sign,fridge", ["sign", "fridge"]),
    (" sign , fridge ,", ["sign", "fridge"]),
    ("traffic light/red,", ["traffic light/red"]),  # a trailing comma: names, not a path
    ("sofa", ["sofa"]),
])
def test_parse_classes_names(value, expected):
    assert parse_classes(value) == expected


def test_parse_classes_reads_a_file(tmp_path):
    (tmp_path / "obj.names").write_text("sign\nfridge\n\n")
    assert parse_classes(str(tmp_path / "obj.names")) == ["sign", "fridge"]


@pytest.mark.parametrize(("value", "match"), [
    ("/nonexistent.names", r"^/nonexistent\.names: --classes: class list file not found"),
    ("classes.txt", r"^classes\.txt: --classes: class list file not found"),
    ("some/dir/list", r"^some/dir/list: --classes: class list file not found"),
    (",", r"^--classes: names no class: give comma-separated names or a class list file\. Got ',' instead"),
])
def test_parse_classes_errors(value, match):
    with pytest.raises(InputError, match=match):
        parse_classes(value)


def test_parse_classes_refuses_a_folder(tmp_path):
    with pytest.raises(InputError, match=r": --classes: is a folder; --classes takes a class list file"):
        parse_classes(str(tmp_path))


@pytest.mark.parametrize("command", ["convert", "validate", "stats", "split", "augment", "preview"])
def test_every_command_names_a_missing_classes_file(tmp_path, guarded, command):
    out = tmp_path / "out"
    argv = {"convert": ["convert", RACCOON, "--to", "yolo", out], "validate": ["validate", RACCOON],
            "stats": ["stats", RACCOON], "split": ["split", RACCOON, out],
            "augment": ["augment", RACCOON, out, "-k", "1"],
            "preview": ["preview", RACCOON, tmp_path / "p.png"]}
    r = guarded([*argv[command], "--classes", "/nonexistent.names"], inputs=[RACCOON], outputs=[out])
    r.expect_error(2, "/nonexistent.names: --classes: class list file not found")
    assert "class_id_out_of_range" not in r.out + r.err and not out.exists()


# --- an unreadable image does not stop a command ----------------------------------------------------

@pytest.fixture
def cut(tmp_path) -> Path:
    """The raccoon subset with raccoon-2.jpg cut in half (its header still reads)."""
    root = tmp_path / "cut"
    shutil.copytree(RACCOON, root)
    path = root / "images" / "raccoon-2.jpg"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    return root


def _warnings(err: str) -> list[str]:
    return [line for line in err.splitlines() if ": warning: " in line]


def test_split_leaves_out_an_unreadable_image_and_counts_it(tmp_path, cut, guarded):
    out = tmp_path / "split"
    r = guarded(["split", cut, out, "-q"], inputs=[cut], outputs=[out])
    assert r.code == 0, r.err
    (line,) = _warnings(r.err)
    assert "raccoon-2.jpg: image_undecodable:" in line and "left out of the split" in line
    assert "9 images in" in r.out and "1 unreadable image left out" in r.out
    listed = {line for p in (out / "ImageSets" / "Main").glob("*.txt") for line in p.read_text().split()}
    assert "raccoon-2" not in listed and {"raccoon-3", "raccoon-200"} <= listed


def test_split_leaves_out_a_missing_image_too(tmp_path, cut, guarded):
    (cut / "images" / "raccoon-3.jpg").unlink()
    out = tmp_path / "split"
    r = guarded(["split", cut, out, "-q"], inputs=[cut], outputs=[out])
    assert r.code == 0 and "2 unreadable images left out" in r.out
    assert any("raccoon-3.jpg: image_missing:" in line for line in _warnings(r.err))


def test_split_still_refuses_a_broken_annotation(tmp_path, cut, guarded):
    (cut / "annotations" / "raccoon-1.xml").write_text("<annotation><size>")
    out = tmp_path / "split"
    guarded(["split", cut, out, "-q"], inputs=[cut], outputs=[out]).expect_error(2, "raccoon-1.xml")


def test_preview_draws_the_others_and_names_the_unreadable_one(tmp_path, cut, guarded):
    out = tmp_path / "p.png"
    r = guarded(["preview", cut, out], inputs=[cut], outputs=[out])
    assert r.code == 0, r.err
    (line,) = _warnings(r.err)
    assert "raccoon-2.jpg: image_undecodable:" in line and "not shown" in line
    assert "9 of 10 images; 1 unreadable image not shown" in r.out and out.is_file()


def test_preview_of_only_unreadable_images_is_an_error(tmp_path, cut, guarded):
    for path in (cut / "images").glob("*.jpg"):
        path.write_bytes(path.read_bytes()[:300])
    out = tmp_path / "p.png"
    guarded(["preview", cut, out], inputs=[cut], outputs=[out]).expect_error(2, "none of the", "can be read")


def test_augment_leaves_out_an_image_that_fails_to_decode(tmp_path, monkeypatch):
    from workbench.datasets.augmentation import dataset as aug

    real = aug.read_image_rgb

    def read(path):
        if Path(path).name == "raccoon-2.jpg":  # passed the checks, fails in the middle of its data
            raise InputError("image cannot be decoded", file=path, show_value=False)
        return real(path)

    monkeypatch.setattr(aug, "read_image_rgb", read)
    manifest = aug.augment_dataset(load_dataset(RACCOON), tmp_path / "out", aug.Augmenter("none"),
                                   aug.AugmentSettings(copies=1, progress=False))
    assert [e["image"] for e in manifest["skipped_images"]] == ["images/raccoon-2.jpg"]
    assert len(manifest["images"]) == 9


# --- EXIF orientation --------------------------------------------------------------------------------

def _exif(value: int) -> bytes:
    """A little-endian TIFF block with one Orientation entry (LONG, so that 65537 fits)."""
    entry = struct.pack("<HHII", 0x0112, 4, 1, value)
    return b"Exif\0\0II*\0" + struct.pack("<IH", 8, 1) + entry + struct.pack("<I", 0)


@pytest.mark.parametrize(("value", "invalid"), [(0, 0), (65537, 65537), (6, None), (1, None)])
def test_invalid_exif_orientation_is_read_as_1_and_kept(tmp_path, value, invalid):
    Image.new("RGB", (40, 30)).save(tmp_path / "a.jpg", exif=_exif(value))
    info = read_image_info(tmp_path / "a.jpg")
    assert info.invalid_orientation == invalid
    assert info.exif_orientation == (6 if value == 6 else 1)


@pytest.mark.parametrize("value", [0, 65537])
def test_validate_warns_about_an_invalid_exif_orientation(tmp_path, value):
    root = tmp_path / "ds"
    save_dataset(load_dataset(RACCOON), root, format="voc")
    path = root / "JPEGImages" / "raccoon-1.jpg"
    with Image.open(path) as img:
        img.load()
        img.save(path, exif=_exif(value))
    (f,) = validate(root).of_code("exif_orientation_invalid")
    assert f.severity.value == "warning" and f.value == value and f.file.endswith("raccoon-1.jpg")
    assert f"EXIF orientation {value} is not one of 1..8: read as 1" in f.message


# --- VOC numbers, COCO findings, clipping ------------------------------------------------------------

def test_voc_writer_writes_each_box_in_one_format(tmp_path):
    Image.new("RGB", (640, 480)).save(tmp_path / "a.jpg")
    objs = [ObjectAnnotation("a", Box(575.765452, 10, 580.0095, 40)),
            ObjectAnnotation("a", Box(3.9999996, 5, 30.0000004, 20))]  # back from YOLO: integral
    out = save_dataset(Dataset(tmp_path, [ImageAnnotation("a.jpg", 640, 480, objs)], ["a"]),
                       tmp_path / "out", format="voc")
    xml = (out / "Annotations" / "a.xml").read_text()
    assert "<xmin>576.765452</xmin>" in xml and "<ymin>11.000000</ymin>" in xml
    assert "<xmax>580.009500</xmax>" in xml
    assert "<xmin>5</xmin>" in xml and "<xmax>30</xmax>" in xml


def _coco_two_images(tmp_path: Path, *, sizes=((64, 48), (64, 48)), boxes=((1, 1, 1.5, 9),) * 2) -> Path:
    root = tmp_path / "c"
    (root / "images").mkdir(parents=True)
    for name in ("a.jpg", "b.jpg"):
        Image.new("RGB", (64, 48)).save(root / "images" / name)
    doc = {"images": [{"id": 7 + k, "file_name": n, "width": w, "height": h}
                      for k, (n, (w, h)) in enumerate(zip(("a.jpg", "b.jpg"), sizes))],
           "annotations": [{"id": k + 1, "image_id": 7 + k, "category_id": 1, "bbox": list(b)}
                           for k, b in enumerate(boxes)],
           "categories": [{"id": 1, "name": "sign"}]}
    (root / "annotations").mkdir()
    (root / "annotations" / "instances.json").write_text(json.dumps(doc))
    return root


def test_coco_size_mismatch_names_the_image_and_its_entry(tmp_path):
    root = _coco_two_images(tmp_path, sizes=((64, 48), (100, 48)))
    (f,) = validate(root).of_code("size_mismatch")
    assert f.file.endswith("images/b.jpg") and f.field == "images[id=8].width/height"
    assert "instances.json" in f.message and "annotation says 100x48, the image is 64x48" in f.message


def test_findings_of_two_images_of_one_coco_file_are_both_reported(tmp_path):
    root = _coco_two_images(tmp_path)
    assert len(validate(root).of_code("box_tiny")) == 2  # object 0 of each image: two findings
    for name in ("a.jpg", "b.jpg"):
        (root / "images" / name).unlink()
    missing = validate(root).of_code("image_missing")
    assert [f.field for f in missing] == ["images[id=7].file_name", "images[id=8].file_name"]


def test_validate_our_coco_annotations_folder_finds_its_images(tmp_path, bccd_subset, guarded):
    out = save_dataset(load_dataset(bccd_subset), tmp_path / "coco", format="coco")
    report = validate(out / "annotations")
    assert report.num_images == 10 and not report.of_code("image_missing")
    r = guarded(["validate", out / "annotations", "-q"], inputs=[out])
    assert "10 images" in r.out and "image_missing" not in r.out


def _yolo_source(tmp_path: Path, rows: str, size=(640, 480)) -> Path:
    root = tmp_path / "y"
    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    Image.new("RGB", size).save(root / "images" / "a.jpg")
    (root / "labels" / "a.txt").write_text(rows)
    (root / "data.yaml").write_text("train: images\nval: images\nnames: [sign]\n")
    return root


@pytest.mark.parametrize(("row", "bbox"), [
    ("0 0.900001 0.500000 0.200001 0.300000", [512.0, 168.0, 128.0, 144.0]),  # 0.00096 px past: clipped
    ("0 0.100000 0.100000 0.200000 0.200000", [0.0, 0.0, 128.0, 96.0]),
    ("0 0.5 0.5 1.001 0.5", [-0.32, 120.0, 640.64, 240.0]),  # 0.32 px past: a real overshoot, kept
])
def test_yolo_into_coco_clips_rounding_at_the_image_edge(tmp_path, row, bbox):
    out = save_dataset(load_dataset(_yolo_source(tmp_path, row + "\n")), tmp_path / "c", format="coco")
    (ann,) = json.loads((out / "annotations" / "instances.json").read_text())["annotations"]
    assert ann["bbox"] == bbox and ann["area"] == bbox[2] * bbox[3]


@settings(deadline=None, max_examples=300, derandomize=True)
@given(st.integers(8, 4000), st.integers(8, 4000), st.data())
def test_property_coco_boxes_with_two_decimals_survive_yolo(w, h, data):
    def coord(limit):
        return data.draw(st.integers(0, limit * 100)) / 100

    x1, y1 = coord(w - 1), coord(h - 1)
    x2 = data.draw(st.integers(int(x1 * 100) + 1, w * 100)) / 100
    y2 = data.draw(st.integers(int(y1 * 100) + 1, h * 100)) / 100
    bbox = [float(v) for v in xyxy_to_coco([x1, y1, x2, y2])]
    bbox = [round(v, 2) + 0.0 for v in bbox]  # what the COCO file holds
    text = [float(f"{v:.6f}") for v in xyxy_to_yolo(coco_to_xyxy(bbox), w, h)]  # what the YOLO file holds
    back = new_bbox(Box.from_array(yolo_to_xyxy(text, w, h)), (w, h), snap=True)
    assert back == bbox


# --- report files named on the command line -----------------------------------------------------------

@pytest.mark.parametrize("flag", ["--json", "--csv"])
def test_validate_dash_writes_to_standard_output(tmp_path, guarded, monkeypatch, flag):
    monkeypatch.chdir(tmp_path)
    r = guarded(["validate", RACCOON, flag, "-"], inputs=[RACCOON])
    assert r.code == 0 and not (tmp_path / "-").exists()
    if flag == "--json":
        assert json.loads(r.out)["summary"]["images"] == 10
    else:
        assert r.out.splitlines()[0].startswith("severity,code,file")
    assert "10 images" in r.err  # the table goes to standard error


def test_validate_refuses_both_reports_on_standard_output(guarded):
    guarded(["validate", RACCOON, "--json", "-", "--csv", "-"], inputs=[RACCOON]).expect_error(
        2, "--csv", "cannot both go to standard output")


@pytest.mark.parametrize("flag", ["--json", "--csv"])
def test_validate_refuses_a_report_in_a_missing_folder(tmp_path, guarded, flag):
    target = tmp_path / "missing" / "dir" / "x.out"
    r = guarded(["validate", RACCOON, flag, target], inputs=[RACCOON], outputs=[target])
    r.expect_error(2, f"x.out: {flag}: the folder", "does not exist")
    assert not (tmp_path / "missing").exists() and "10 images" not in r.out  # refused before the work


def test_atomic_writes_can_refuse_a_missing_folder(tmp_path):
    from workbench.core.io_utils import atomic_write_text

    with pytest.raises(InputError, match=r"x\.txt: the folder .*nope does not exist; create it first"):
        atomic_write_text(tmp_path / "nope" / "x.txt", "hi", make_parents=False)
    atomic_write_text(tmp_path / "yes" / "x.txt", "hi")  # the default, for folders the workbench owns
    assert (tmp_path / "yes" / "x.txt").read_text() == "hi"


def test_a_non_empty_out_names_the_command_line_option(tmp_path, guarded):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.md").write_text("mine")
    r = guarded(["convert", RACCOON, "--to", "yolo", out, "-q"], inputs=[RACCOON, out], outputs=[out])
    r.expect_error(2, "out: output folder is not empty", "pass --overwrite")
    assert "if_exists" not in r.err


def test_a_file_named_dash_is_written_as_dot_slash_dash(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["validate", str(RACCOON), "--json", "./-", "-q"]) == 0
    assert json.loads((tmp_path / "-").read_text())["summary"]["images"] == 10
    os.remove(tmp_path / "-")
