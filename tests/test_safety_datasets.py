"""Safety suite, datasets (issue 12, items 6, 7, 9 and 10): what lwb validate calls fatal is never written.

Each hostile input is crafted in tmp_path from two real raccoon photos: ``x`` carries the problem,
``y`` is clean. Every writing command (convert to each format, augment) must stop with exit 1, the
findings listed and one error line naming the file, the field and the value; ``--fix`` and
``--skip-invalid`` must write a copy that lwb validate finds clean, counting what they changed. The
readers' own refusals (``InputError``) are checked message by message below.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from workbench.core.errors import InputError
from workbench.datasets.io import load_dataset
from workbench.datasets.validation.validate import validate

RACCOON = Path(__file__).resolve().parent / "data" / "raccoon"
X_SIZE, Y_SIZE = (650, 417), (450, 495)  # raccoon-1.jpg, raccoon-10.jpg

# ---- hostile datasets -----------------------------------------------------------------------------

GOOD = ("raccoon", (20, 30, 200, 300))


def _obj(name: str, box) -> str:
    return (f"<object><name>{name}</name><pose>Unspecified</pose><truncated>0</truncated><difficult>0"
            f"</difficult><bndbox><xmin>{box[0]}</xmin><ymin>{box[1]}</ymin><xmax>{box[2]}</xmax>"
            f"<ymax>{box[3]}</ymax></bndbox></object>")


def _voc_xml(image: str, size, objects: str, extra: str = "") -> str:
    return (f"<annotation><folder>images</folder><filename>{image}</filename><size><width>{size[0]}</width>"
            f"<height>{size[1]}</height><depth>3</depth></size>{extra}{objects}</annotation>")


def voc_dataset(root: Path, bad_object=None, *, x_size=X_SIZE, x_text: str | None = None) -> Path:
    """annotations/ + images/: x.xml (a good object, then ``bad_object``) and a clean y.xml."""
    (root / "annotations").mkdir(parents=True)
    (root / "images").mkdir()
    shutil.copy(RACCOON / "images" / "raccoon-1.jpg", root / "images" / "x.jpg")
    shutil.copy(RACCOON / "images" / "raccoon-10.jpg", root / "images" / "y.jpg")
    objects = _obj(*GOOD) + ("" if bad_object is None else _obj(*bad_object))
    (root / "annotations" / "x.xml").write_text(x_text if x_text is not None else
                                                _voc_xml("x.jpg", x_size, objects))
    (root / "annotations" / "y.xml").write_text(_voc_xml("y.jpg", Y_SIZE, _obj(*GOOD)))
    return root


def yolo_dataset(root: Path, x_rows: str, *, names: str = "[raccoon]") -> Path:
    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    shutil.copy(RACCOON / "images" / "raccoon-1.jpg", root / "images" / "x.jpg")
    shutil.copy(RACCOON / "images" / "raccoon-10.jpg", root / "images" / "y.jpg")
    (root / "labels" / "x.txt").write_text("0 0.3 0.4 0.2 0.3\n" + x_rows)
    (root / "labels" / "y.txt").write_text("0 0.5 0.5 0.4 0.4\n")
    (root / "data.yaml").write_text(f"train: images\nval: images\nnames: {names}\n")
    return root


def _coco_doc(**change) -> dict:
    doc = {
        "images": [{"id": 1, "file_name": "x.jpg", "width": X_SIZE[0], "height": X_SIZE[1]},
                   {"id": 2, "file_name": "y.jpg", "width": Y_SIZE[0], "height": Y_SIZE[1]}],
        "categories": [{"id": 1, "name": "raccoon"}],
        "annotations": [{"id": 10, "image_id": 1, "category_id": 1, "bbox": [20, 30, 180, 270]},
                        {"id": 11, "image_id": 2, "category_id": 1, "bbox": [20, 30, 180, 270]}],
    }
    doc.update(change)
    return doc


def coco_dataset(root: Path, doc: dict | None = None, *, text: str | None = None) -> Path:
    (root / "images").mkdir(parents=True)
    shutil.copy(RACCOON / "images" / "raccoon-1.jpg", root / "images" / "x.jpg")
    shutil.copy(RACCOON / "images" / "raccoon-10.jpg", root / "images" / "y.jpg")
    (root / "instances.json").write_text(text if text is not None else json.dumps(doc or _coco_doc()))
    return root


def _with(root: Path, rel: str, data: bytes) -> Path:
    (root / rel).parent.mkdir(parents=True, exist_ok=True)
    (root / rel).write_bytes(data)
    return root


def _ann(ann_id, image_id, bbox, category_id=1) -> dict:
    return {"id": ann_id, "image_id": image_id, "category_id": category_id, "bbox": bbox}


DEEP = 100_000  # far past Python's recursion limit
GOOD_ANNS = [_ann(10, 1, [20, 30, 180, 270]), _ann(11, 2, [20, 30, 180, 270])]

# case -> (builder, the error line's needles beyond the file, the finding code)
FATAL_CASES = {
    # VOC (LabelImg) boxes
    "voc-inverted": (lambda r: voc_dataset(r, ("raccoon", (300, 50, 100, 200))),
                     ["x.xml", "object[1].xmax", "'[300, 50, 100, 200]'"], "box_inverted"),
    "voc-zero-area": (lambda r: voc_dataset(r, ("raccoon", (100, 50, 100, 200))),
                      ["x.xml", "object[1].box", "'[100, 50, 100, 200]'"], "box_zero_area"),
    "voc-outside": (lambda r: voc_dataset(r, ("raccoon", (700, 50, 800, 200))),
                    ["x.xml", "object[1].box", "wholly outside the 650x417 image"], "box_far_outside"),
    "voc-1e308": (lambda r: voc_dataset(r, ("raccoon", (10, 10, "1e308", 200))),
                  ["x.xml", "object[1].box", "more than the image's own size"], "box_far_outside"),
    "voc-nan": (lambda r: voc_dataset(r, ("raccoon", (10, 10, "nan", 200))),
                ["x.xml", "object[1].xmax", "'nan'"], "value_not_finite"),
    "voc-size-100x100": (lambda r: voc_dataset(r, x_size=(100, 100)),
                         ["x.xml", "size", "'100x100'", "the image is 650x417"], "size_mismatch"),
    "voc-name-newline": (lambda r: voc_dataset(r, ("rac\ncoon", (10, 10, 50, 50))),
                         ["x.xml", "object[1].name", "control character", r"'rac\ncoon'"], "field_invalid"),
    "voc-deep-xml": (lambda r: voc_dataset(r, x_text=_voc_xml("x.jpg", X_SIZE, _obj(*GOOD),
                                                              "<a>" * DEEP + "</a>" * DEEP)),
                     ["x.xml", "nesting is too deep"], "file_unparsable"),
    "voc-split-list-not-utf8": (lambda r: _with(voc_dataset(r), "ImageSets/Main/train.txt", b"\xff\xfex\n"),
                                ["train.txt", "cannot read the split list", "utf-8"], "file_unparsable"),
    # YOLO rows
    "yolo-negative-width": (lambda r: yolo_dataset(r, "0 0.5 0.5 -0.2 0.2\n"),
                            ["x.txt", "object[1].x2"], "box_inverted"),
    "yolo-zero-width": (lambda r: yolo_dataset(r, "0 0.5 0.5 0 0.2\n"), ["x.txt", "object[1].box"],
                        "box_zero_area"),
    "yolo-far-outside": (lambda r: yolo_dataset(r, "0 3.5 7.0 0.2 0.2\n"),
                         ["x.txt", "object[1].box", "wholly outside"], "box_far_outside"),
    # COCO entries
    "coco-negative-width": (lambda r: coco_dataset(r, _coco_doc(annotations=[
        _ann(10, 1, [20, 30, 180, 270]), _ann(12, 1, [300, 30, -50, 100]), _ann(11, 2, [20, 30, 180, 270])])),
        ["instances.json", "object[1].width", "'[300, 30, -50, 100]'", "(COCO annotation id 12)"],
        "box_inverted"),
    "coco-bool-bbox": (lambda r: coco_dataset(r, _coco_doc(annotations=[*GOOD_ANNS,
        _ann(12, 1, [True, 30, 180, 270])])),
        ["instances.json", "annotations[2].bbox", "[True, 30, 180, 270]"], "field_invalid"),
    "coco-shared-image-id": (lambda r: coco_dataset(r, _coco_doc(images=[
        {"id": 1, "file_name": "x.jpg", "width": 650, "height": 417},
        {"id": 1, "file_name": "y.jpg", "width": 450, "height": 495}],
        annotations=[_ann(10, 1, [20, 30, 180, 270]), _ann(11, 1, [20, 30, 180, 270])])),
        ["instances.json", "images[1].id", "images[0] and images[1] both have id 1"], "id_duplicate"),
    "coco-shared-annotation-id": (lambda r: coco_dataset(r, _coco_doc(annotations=[*GOOD_ANNS,
        _ann(10, 1, [300, 30, 80, 70])])),
        ["instances.json", "annotations[2].id", "annotations[0] and annotations[2] both have id 10"],
        "id_duplicate"),
    "coco-unknown-image-id": (lambda r: coco_dataset(r, _coco_doc(annotations=[*GOOD_ANNS,
        _ann(12, 9, [20, 30, 180, 270])])),
        ["instances.json", "annotations[2].image_id", "not an image of this file", "Got 9"], "field_invalid"),
    "coco-unknown-category": (lambda r: coco_dataset(r, _coco_doc(annotations=[*GOOD_ANNS,
        _ann(12, 2, [20, 30, 180, 270], category_id=7)])),
        ["instances.json", "annotations[2].category_id", "not a category of this file", "Got 7"],
        "class_id_out_of_range"),
    "coco-deep-json": (lambda r: coco_dataset(r, text='{"images": ' + "[" * DEEP + "]" * DEEP + "}"),
                       ["instances.json", "nesting is too deep"], "file_unparsable"),
    "coco-long-integer": (lambda r: coco_dataset(r, text='{"images": [], "x": ' + "9" * 5000 + "}"),
                          ["instances.json", "not valid JSON"], "file_unparsable"),
}

COMMANDS = {
    "convert-yolo": lambda src, out: ["convert", src, "--to", "yolo", out, "-q"],
    "convert-coco": lambda src, out: ["convert", src, "--to", "coco", out, "-q"],
    "convert-voc": lambda src, out: ["convert", src, "--to", "voc", out, "-q"],
    "augment": lambda src, out: ["augment", src, out, "-k", "1", "--preset", "none", "-q"],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("case", sorted(FATAL_CASES))
def test_writing_commands_stop_on_what_validate_calls_fatal(tmp_path, guarded, case, command):
    build, needles, code = FATAL_CASES[case]
    src, out = build(tmp_path / "src"), tmp_path / "out"
    r = guarded(COMMANDS[command](src, out), inputs=[src], outputs=[out])
    r.expect_error(1, *needles, "nothing was written", "--fix", "--skip-invalid")
    assert code in r.err  # the findings are listed above the error line, as lwb validate lists them
    assert not out.exists()


@pytest.mark.parametrize("case", sorted(FATAL_CASES))
def test_validate_reports_each_case_as_a_fatal_finding(tmp_path, guarded, case):
    build, _, code = FATAL_CASES[case]
    src = build(tmp_path / "src")
    r = guarded(["validate", src, "-q", "--json", tmp_path / "r.json"], inputs=[src],
                outputs=[tmp_path / "r.json"])
    assert r.code == 1 and "Traceback" not in r.err, r.err
    report = json.loads((tmp_path / "r.json").read_text())
    assert code in report["summary"]["by_code"] and report["summary"]["fatal"] >= 1


# what each case leaves with --skip-invalid: (images, objects) of the 2 images and 2 good boxes
SKIPPED = {"voc-size-100x100": (1, 1), "voc-deep-xml": (1, 1), "coco-shared-image-id": (0, 0),
           "coco-deep-json": (0, 0), "coco-long-integer": (0, 0)}
# cases no fix can resolve (--fix alone stops; --fix --skip-invalid leaves them out)
UNFIXABLE = {"voc-deep-xml", "coco-shared-image-id", "coco-deep-json", "coco-long-integer",
             "voc-split-list-not-utf8"}


@pytest.mark.parametrize("case", sorted(FATAL_CASES))
def test_skip_invalid_leaves_out_the_bad_object_and_counts_it(tmp_path, guarded, case):
    build, _, code = FATAL_CASES[case]
    src, out = build(tmp_path / "src"), tmp_path / "out"
    r = guarded(["convert", src, "--to", "yolo", out, "-q", "--skip-invalid"], inputs=[src], outputs=[out])
    assert r.code == 0, r.err
    assert f"--skip-invalid: 1 change (skipped {code} 1)" in r.out
    again = validate(out)
    assert again.exit_code == 0, again.findings
    assert (again.num_images, again.num_objects) == SKIPPED.get(case, (2, 2))


@pytest.mark.parametrize("case", sorted(FATAL_CASES))
def test_fix_repairs_what_it_can_and_refuses_the_rest(tmp_path, guarded, case):
    build, needles, _ = FATAL_CASES[case]
    src, out = build(tmp_path / "src"), tmp_path / "out"
    r = guarded(["convert", src, "--to", "yolo", out, "-q", "--fix"], inputs=[src], outputs=[out])
    if case in UNFIXABLE:
        r.expect_error(1, *needles, "no fix can resolve it", "--skip-invalid as well")
        r = guarded(["convert", src, "--to", "yolo", out, "-q", "--fix", "--skip-invalid"], inputs=[src],
                    outputs=[out])
    assert r.code == 0, r.err
    assert "--fix: " in r.out or "--skip-invalid: " in r.out
    assert validate(out).exit_code == 0


@pytest.mark.parametrize("flag", ["--fix", "--skip-invalid"])
def test_augment_writes_a_clean_copy_with_fix_or_skip(tmp_path, guarded, flag):
    src, out = voc_dataset(tmp_path / "src", ("raccoon", (300, 50, 100, 200))), tmp_path / "out"
    r = guarded([*COMMANDS["augment"](src, out), flag], inputs=[src], outputs=[out])
    assert r.code == 0, r.err
    assert f"{flag}: 1 change (" in r.out and "box_inverted 1)" in r.out
    again = validate(out)
    assert again.exit_code == 0 and (again.num_images, again.num_objects) == (2, 2)


def test_fix_uses_the_image_size_not_the_annotation_size(tmp_path, guarded):
    src, out = voc_dataset(tmp_path / "src", x_size=(100, 100)), tmp_path / "out"
    r = guarded(["convert", src, "--to", "yolo", out, "-q", "--fix"], inputs=[src], outputs=[out])
    assert r.code == 0, r.err
    assert "resized size_mismatch 1" in r.out and "size 100x100 -> 650x417, the image file's" in r.out
    values = [float(v) for v in (out / "labels" / "x.txt").read_text().split()[1:]]
    assert values and max(values) <= 1.0  # not the 3.5 to 7.0 that normalising by 100 px gave
    ds = load_dataset(out)
    assert {(im.width, im.height) for im in ds} == {X_SIZE, Y_SIZE}


def test_bccd_zero_area_boxes_no_longer_become_1px_boxes(bccd_subset, tmp_path, guarded):
    out = tmp_path / "out"
    r = guarded(["convert", bccd_subset, "--to", "yolo", out, "-q"], inputs=[bccd_subset], outputs=[out])
    r.expect_error(1, "BloodImage_00338.xml", "object[12].box", "'[504, 337, 504, 337]'",
                   "first of 2 fatal findings")
    r = guarded(["convert", bccd_subset, "--to", "yolo", out, "-q", "--fix"], inputs=[bccd_subset],
                outputs=[out])
    assert r.code == 0 and "dropped box_zero_area 2" in r.out
    assert load_dataset(out).num_objects == load_dataset(bccd_subset).num_objects - 2


def test_warnings_are_written_and_counted(raccoon_subset, tmp_path, guarded):
    out = tmp_path / "out"
    r = guarded(["convert", raccoon_subset, "--to", "yolo", out, "-q"], inputs=[raccoon_subset],
                outputs=[out])
    assert r.code == 0, r.err
    assert "3 warnings in the source (color_mode 3)" in r.out  # three grayscale photos


def test_many_findings_are_listed_up_to_a_limit_and_counted(tmp_path, guarded):
    objects = _obj(*GOOD) + "".join(_obj("raccoon", (100 + i, 50, 100 + i, 200)) for i in range(30))
    src = voc_dataset(tmp_path / "src", x_text=_voc_xml("x.jpg", X_SIZE, objects))
    r = guarded(["convert", src, "--to", "yolo", tmp_path / "out"], inputs=[src], outputs=[tmp_path / "out"])
    r.expect_error(1, "x.xml", "first of 30 fatal findings")
    assert "... and 22 more findings (lwb validate" in r.err  # 8 of one code are listed


# ---- class names that are not names ----------------------------------------------------------------

BAD_NAMES = {  # data.yaml names -> needles
    "[yes, no]": ["names[0]", "unquoted yes, true or on as True", "in quotes", "Got True"],
    "[raccoon, null]": ["names[1]", "null", "in quotes", "Got None"],
    "{0: raccoon, 1: off}": ["names[1]", "Got False"],
    "[1.5]": ["names[0]", "not float; quote it"],
    '["rac\\ncoon"]': ["names[0]", "control character", r"'rac\ncoon'"],
    '["rac\\tcoon"]': ["names[0]", "control character"],
    '[""]': ["names[0]", "must not be empty"],
}


@pytest.mark.parametrize("command", ["convert-voc", "augment"])
@pytest.mark.parametrize("names", sorted(BAD_NAMES))
def test_yaml_names_that_are_not_strings_are_refused(tmp_path, guarded, names, command):
    src, out = yolo_dataset(tmp_path / "src", "", names=names), tmp_path / "out"
    r = guarded(COMMANDS[command](src, out), inputs=[src], outputs=[out])
    r.expect_error(2, "data.yaml", *BAD_NAMES[names])


@pytest.mark.parametrize(
    ("names", "match"),
    [
        ([True, "x"], r"data\.yaml: names\[0\]: class name must be a string: YAML reads an unquoted yes, "
                      r"true or on as True; put the name in quotes \('no', not no\)\. Got True instead\."),
        ({0: "x", 1: None}, r"names\[1\]: .*unquoted null, ~ or nothing as None.*Got None instead"),
        ({True: "x"}, r"names: names keys must be class ids"),
        (["x", 2.5], r"names\[1\]: class name must be a string, not float; quote it\. Got 2\.5 instead"),
        (["a\u2028b"], r"names\[0\]: class name must not hold a control character or line break"),
    ],
)
def test_names_from_yaml_messages(names, match):
    from workbench.datasets.formats.yolo import names_from_yaml

    with pytest.raises(InputError, match=match):
        names_from_yaml(names, Path("data.yaml"))


def test_integer_names_are_digit_classes(tmp_path):
    ds = load_dataset(yolo_dataset(tmp_path / "src", "", names="[0, 1]"))
    assert ds.classes == ("0", "1")


@pytest.mark.parametrize(
    ("command", "write", "needles"),
    [
        ("convert-yolo", lambda r: (r / "classes.txt").write_text("raccoon\nrac\tcoon\n"),
         ["classes.txt", "names[1]", "control character"]),
        ("convert-voc", lambda r: (r / "instances.json").write_text(json.dumps(_coco_doc(
            categories=[{"id": 1, "name": "rac\ncoon"}]))), ["instances.json", "categories[0].name"]),
        ("convert-voc", lambda r: (r / "instances.json").write_text(json.dumps(_coco_doc(
            categories=[{"id": 1, "name": "raccoon"}, {"id": 1, "name": "sign"}]))),
         ["instances.json", "categories[1].id", "categories[0] and categories[1] both have id 1"]),
        ("convert-voc", lambda r: (r / "instances.json").write_text(json.dumps(_coco_doc(
            categories=[{"id": True, "name": "raccoon"}]))), ["instances.json", "categories[0]"]),
        ("convert-voc", lambda r: (r / "instances.json").write_text(json.dumps(_coco_doc(
            categories=[{"id": 1, "name": False}]))),
         ["instances.json", "categories[0].name", "must be a string, not bool. Got False"]),
    ],
)
def test_class_lists_with_bad_names_are_refused(tmp_path, guarded, command, write, needles):
    if "classes.txt" in needles[0]:
        src = voc_dataset(tmp_path / "src")
    else:
        src = coco_dataset(tmp_path / "src")
    write(src)
    out = tmp_path / "out"
    r = guarded(COMMANDS[command](src, out), inputs=[src], outputs=[out])
    r.expect_error(2, *needles)


# ---- the readers' own messages (strict reading) -----------------------------------------------------


@pytest.mark.parametrize(
    ("case", "match"),
    [
        ("voc-deep-xml", r"x\.xml: not valid XML: nesting is too deep \(more than 32 levels of elements\)"),
        ("voc-name-newline", r"x\.xml: object\[1\]\.name: class name must not hold a control character "
                             r"or line break \('\\n'\)\. Got 'rac\\ncoon' instead\."),
        ("voc-nan", r"x\.xml: object\[1\]\.xmax: bndbox/xmax is not finite\. Got 'nan' instead\."),
        ("coco-shared-image-id", r"instances\.json: images\[1\]\.id: images\[0\] and images\[1\] both have "
                                 r"id 1: both images and the 2 annotations with image_id 1 are left out"),
        ("coco-shared-annotation-id", r"instances\.json: annotations\[2\]\.id: annotations\[0\] and "
                                      r"annotations\[2\] both have id 10: annotations\[2\] is left out"),
        ("coco-bool-bbox", r"instances\.json: annotations\[2\]\.bbox: bbox must be 4 numbers "
                           r"\[x, y, w, h\]\. Got \[True, 30, 180, 270\] instead\."),
        ("coco-unknown-image-id", r"annotations\[2\]\.image_id: image_id is not an image of this file\. "
                                  r"Got 9 instead\."),
        ("coco-unknown-category", r"annotations\[2\]\.category_id: category_id is not a category of this "
                                  r"file \(its ids: 1\)\. Got 7 instead\."),
        ("coco-deep-json", r"instances\.json: not valid JSON: nesting is too deep"),
        ("coco-long-integer", r"instances\.json: not valid JSON \(Exceeds the limit"),
    ],
)
def test_strict_reading_names_file_field_and_value(tmp_path, case, match):
    src = FATAL_CASES[case][0](tmp_path / "src")
    with pytest.raises(InputError, match=match):
        load_dataset(src)


def test_coco_ids_that_are_booleans_are_not_ids(tmp_path):
    doc = _coco_doc(annotations=[_ann(10, True, [20, 30, 180, 270])])  # JSON true == 1 in Python
    with pytest.raises(InputError, match=r"annotations\[0\]\.image_id: image_id must be an integer\. "
                                         r"Got True"):
        load_dataset(coco_dataset(tmp_path / "src", doc))


def test_shallow_nesting_in_voc_extras_is_kept(tmp_path):
    extra = "<object><name>raccoon</name><bndbox><xmin>1</xmin><ymin>1</ymin><xmax>9</xmax><ymax>9</ymax>" \
            "</bndbox><note>" + "<a>" * 20 + "x" + "</a>" * 20 + "</note></object>"
    ds = load_dataset(voc_dataset(tmp_path / "src", x_text=_voc_xml("x.jpg", X_SIZE, extra)))
    note = next(im for im in ds if im.path.endswith("x.jpg")).objects[0].attributes["note"]
    for _ in range(19):
        note = note["a"]
    assert note == {"a": "x"}


# ---- JSON read by other commands ---------------------------------------------------------------------


@pytest.mark.parametrize("text", ["[" * DEEP + "]" * DEEP, '[{"path": "a.png", "detections": ' + "[" * 80
                                  + "]" * 80 + "}]", "[" + "9" * 5000 + "]", "\xff\xfe{"])
def test_localize_detections_that_cannot_be_read_are_one_line(tmp_path, guarded, text):
    path = tmp_path / "d.json"
    path.write_bytes(text.encode("latin-1"))
    out = tmp_path / "poses.csv"
    r = guarded(["localize", "--detections", path, "--site", "lab-room", "--camera", "robot-cam",
                 "--out", out, "--quiet"], inputs=[path], outputs=[out])
    r.expect_error(2, "d.json", "not valid JSON")
    assert not out.exists()


def test_localize_annotations_with_deep_xml_are_one_line(tmp_path, guarded):
    src = FATAL_CASES["voc-deep-xml"][0](tmp_path / "src")
    out = tmp_path / "poses.csv"
    r = guarded(["localize", "--annotations", src, "--site", "lab-room", "--camera", "robot-cam",
                 "--out", out, "--quiet"], inputs=[src], outputs=[out])
    r.expect_error(2, "x.xml", "nesting is too deep")


def test_predictions_json_reader(tmp_path):
    from workbench.core.detection.predictions import read_predictions

    path = tmp_path / "predictions.json"
    path.write_text("[" * DEEP + "]" * DEEP)
    with pytest.raises(InputError, match=r"predictions\.json: not valid JSON: nesting is too deep"):
        read_predictions(path)
    path.write_text('{"path": "a.jpg"}')
    with pytest.raises(InputError, match=r"must hold a list of entries, each with a list of detections"):
        read_predictions(path)
    path.write_text('[{"path": "a.jpg", "detections": []}]')
    assert read_predictions(path) == [{"path": "a.jpg", "detections": []}]


@pytest.mark.parametrize(("depth", "deep"), [(1, False), (64, False), (65, True), (5000, True)])
def test_too_deep_counts_containers_iteratively(depth, deep):
    from workbench.core.json_input import too_deep

    data: object = 1
    for i in range(depth):
        data = [data] if i % 2 else {"k": data}
    assert too_deep(data) is deep
    assert too_deep("just a string") is False


def test_a_resized_image_keeps_its_other_fatal_findings(tmp_path):
    from workbench.datasets.validation.fix import repair

    src = voc_dataset(tmp_path / "src", ("sofa", (10, 10, 50, 50)), x_size=(100, 100))
    done = repair(validate(src, classes=["raccoon"]), fix=True)
    assert [f.code for f in done.unresolved] == ["class_unknown"]  # a new size is no class
    assert [(c.action, c.reason) for c in done.changes] == [("resized", "size_mismatch")]
    skipped = repair(validate(src, classes=["raccoon"]), fix=True, skip_invalid=True)
    assert skipped.unresolved == () and skipped.counts("skipped") == {"skipped:class_unknown": 1}
    assert skipped.dataset.num_objects == 2
