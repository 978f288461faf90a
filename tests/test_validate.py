"""lwb validate: one crafted bad input per finding code, the reports, the real data."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from workbench.app.cli import main
from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.errors import ConfigError
from workbench.datasets.findings import CODES
from workbench.datasets.validation.box_checks import duplicate_pairs
from workbench.datasets.validation.image_checks import decode_problem
from workbench.datasets.validation.report import format_report, write_csv, write_json
from workbench.datasets.validation.validate import ValidateSettings, validate

NAN, INF = float("nan"), float("inf")


def make_image(path: Path, size=(64, 48), mode="RGB", fmt=None, **save) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    if mode in ("I;16",):
        img = Image.fromarray(rng.integers(0, 65535, (size[1], size[0]), dtype=np.uint16))
    else:
        img = Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)).convert(mode)
    img.save(path, format=fmt, **save)
    return path


def dataset(tmp_path: Path, objects=(), *, size=(64, 48), fmt="internal", classes=("sign", "fridge"),
            image_size=None, name="a.jpg", **image_kw) -> Dataset:
    """One image (written to disk) holding ``objects`` given as (class, (x1, y1, x2, y2))."""
    make_image(tmp_path / "images" / name, image_size or size, **image_kw)
    objs = [ObjectAnnotation(c, Box(*b)) for c, b in objects]
    im = ImageAnnotation(f"images/{name}", size[0], size[1], objs, source=str(tmp_path / "a.xml"))
    return Dataset(tmp_path, [im], classes, format=fmt)


def codes(report) -> list[str]:
    return [f.code for f in report.findings]


# --- boxes -------------------------------------------------------------------------------------

BOX_CASES = [  # (format, box, code, field, value)
    ("internal", (10, 10, 5, 20), "box_inverted", "x2", "[10, 10, 5, 20]"),
    ("internal", (10, 30, 20, 20), "box_inverted", "y2", "[10, 30, 20, 20]"),
    ("internal", (10, 10, 10, 20), "box_zero_area", "box", "[10, 10, 10, 20]"),
    # LabelImg's click without a drag: xmin == xmax in the file, 1 px in the continuous form
    ("voc", (503, 36, 504, 37), "box_zero_area", "box", "[504, 37, 504, 37]"),
    ("voc", (9, 9, 9, 20), "box_inverted", "xmax", "[10, 10, 9, 20]"),
    ("internal", (10, 10, 11.5, 30), "box_tiny", "width", 1.5),
    ("internal", (10, 10, 30, 10.5), "box_tiny", "height", 0.5),
    ("internal", (NAN, 10, 30, 20), "value_not_finite", "x1", NAN),
    ("voc", (1, 2, INF, 20), "value_not_finite", "xmax", INF),
    ("internal", (-3, 0, 50, 40), "box_outside_image", "box", 3.0),
    ("internal", (10, 10, 64, 60.5), "box_outside_image", "box", 12.5),
]


@pytest.mark.parametrize(("fmt", "box", "code", "field", "value"), BOX_CASES)
def test_each_box_problem_is_reported_with_field_and_value(tmp_path, fmt, box, code, field, value):
    size = (640, 48) if fmt == "voc" else (64, 48)
    ds = dataset(tmp_path, [("sign", (1, 1, 30, 30)), ("sign", box)], size=size, fmt=fmt)
    report = validate(ds)
    found = report.of_code(code)
    assert len(found) == 1, report.findings
    f = found[0]
    assert (f.object_index, f.field, f.file) == (1, field, str(tmp_path / "a.xml"))
    if isinstance(value, float) and math.isnan(value):
        assert math.isnan(f.value)
    else:
        assert f.value == value
    assert f.severity is CODES[code][0]


def test_box_outside_message_says_by_how_much_per_side(tmp_path):
    report = validate(dataset(tmp_path, [("sign", (-2, 5, 70, 50))]))
    (f,) = report.of_code("box_outside_image")
    assert f.value == 6.0
    assert "left 2 px" in f.message and "right 6 px" in f.message and "bottom 2 px" in f.message


def test_yolo_rounding_past_the_border_is_no_finding(tmp_path):
    # 6-decimal YOLO coordinates of a box touching the border read back 0.0003 px past it
    boxes = [("sign", (-0.00032, 0, 64.0004, 47.995)), ("sign", (5, 5, 64.02, 9))]
    report = validate(dataset(tmp_path, boxes))
    (f,) = report.of_code("box_outside_image")
    assert f.object_index == 1 and "right 0.02 px" in f.message


def test_a_clean_dataset_has_no_findings_and_exit_code_zero(tmp_path):
    report = validate(dataset(tmp_path, [("sign", (0, 0, 64, 48)), ("fridge", (5, 5, 20, 20))]))
    assert report.findings == ()
    assert report.exit_code == 0 and report.ok
    assert "no problems found" in format_report(report)


def test_every_finding_is_reported_not_the_first_only(tmp_path):
    ds = dataset(tmp_path, [("sign", (10, 10, 5, 20)), ("ghost", (1, 1, 20, 20)), ("sign", (NAN, 1, 2, 3)),
                            ("fridge", (-5, 1, 20, 20))], size=(60, 48), image_size=(64, 48))
    report = validate(ds)
    assert sorted(codes(report)) == sorted(
        ["size_mismatch", "box_inverted", "class_unknown", "value_not_finite", "box_outside_image"]
    )
    assert report.exit_code == 1
    assert [f.object_index for f in report.findings if f.object_index is not None] == [0, 1, 2, 3]


def test_class_not_in_the_class_list_suggests_the_nearest(tmp_path):
    report = validate(dataset(tmp_path, [("fridg", (1, 1, 20, 20))]))
    (f,) = report.of_code("class_unknown")
    assert (f.object_index, f.field, f.value) == (0, "name", "fridg")
    assert "Did you mean 'fridge'" in f.message


@pytest.mark.parametrize(
    ("second", "other_class", "expected"),
    [
        ((1, 1, 20, 20), False, True),  # identical
        ((1, 1, 20, 20.3), False, True),  # IoU 0.985
        ((1, 1, 20, 21), False, True),  # IoU 0.95 exactly (361/380): the threshold is inclusive
        ((1, 1, 20, 21.5), False, False),  # IoU 0.93
        ((1, 1, 20, 20), True, False),  # same box, another class: two landmarks may touch
    ],
)
def test_duplicate_boxes_of_one_class(tmp_path, second, other_class, expected):
    objs = [("sign", (1, 1, 20, 20)), ("fridge" if other_class else "sign", second)]
    report = validate(dataset(tmp_path, objs))
    dups = report.of_code("box_duplicate")
    assert bool(dups) is expected
    if expected:
        assert dups[0].object_index == 1 and "duplicates object 0" in dups[0].message


def test_duplicate_threshold_is_a_setting(tmp_path):
    objs = [("sign", (1, 1, 20, 20)), ("sign", (1, 1, 20, 21.5))]
    assert validate(dataset(tmp_path, objs), ValidateSettings(duplicate_iou=0.9)).of_code("box_duplicate")


def test_duplicate_pairs_reports_each_later_box_once():
    objs = [ObjectAnnotation("a", Box(0, 0, 10, 10)) for _ in range(3)]
    assert [(i, j) for i, j, _ in duplicate_pairs(objs, 0.95)] == [(0, 1), (0, 2)]
    assert duplicate_pairs([], 0.95) == []


def test_unique_landmark_twice_in_one_image(tmp_path):
    objs = [("sign", (1, 1, 10, 10)), ("fridge", (20, 20, 40, 40)), ("sign", (30, 1, 40, 10)),
            ("fridge", (1, 20, 10, 40))]
    ds = dataset(tmp_path, objs)
    assert not validate(ds).of_code("unique_class_repeated")  # off by default
    every = validate(ds, ValidateSettings(unique_classes=True)).of_code("unique_class_repeated")
    assert [(f.object_index, f.value) for f in every] == [(2, "sign"), (3, "fridge")]
    only_sign = validate(ds, ValidateSettings(unique_classes=["sign"])).of_code("unique_class_repeated")
    assert [(f.object_index, f.value) for f in only_sign] == [(2, "sign")]
    assert "appears 2 times in this image (objects 0, 2)" in only_sign[0].message


def test_unique_classes_naming_an_unknown_class_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"unique_classes names a class .* Did you mean 'sign'"):
        validate(dataset(tmp_path), ValidateSettings(unique_classes=["sigh"]))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"duplicate_iou": 0.0}, r"duplicate_iou must be in \(0, 1\]. Got 0.0 instead."),
        ({"duplicate_iou": 1.5}, r"duplicate_iou must be in \(0, 1\]. Got 1.5 instead."),
        ({"min_box_size": -1.0}, r"min_box_size must be >= 0. Got -1.0 instead."),
        ({"workers": -2}, r"workers must be >= 0. Got -2 instead."),
    ],
)
def test_settings_are_checked(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        ValidateSettings(**kwargs)


# --- images ------------------------------------------------------------------------------------


def test_missing_image(tmp_path):
    ds = dataset(tmp_path, [("sign", (1, 1, 10, 10))])
    (tmp_path / "images" / "a.jpg").unlink()
    report = validate(ds)
    assert codes(report) == ["image_missing"]
    assert report.findings[0].value == "images/a.jpg" and report.unreadable_images == {"images/a.jpg"}


def test_image_that_is_not_an_image(tmp_path):
    ds = dataset(tmp_path)
    (tmp_path / "images" / "a.jpg").write_bytes(b"this is no jpeg")
    report = validate(ds)
    assert codes(report) == ["image_undecodable"]
    assert report.findings[0].field == "header"


def test_truncated_jpeg_is_found_when_decoding(tmp_path):
    ds = dataset(tmp_path, size=(256, 192))
    path = tmp_path / "images" / "a.jpg"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])
    decoding = ValidateSettings(decode_images=True, workers=2)
    for report in (validate(ds), validate(ds, decoding)):  # the tail gives it away
        assert codes(report) == ["image_undecodable"]
        assert report.findings[0].field == "pixels"
        assert "truncated" in report.findings[0].message


def test_data_after_the_jpeg_end_marker_is_not_truncation(tmp_path):
    ds = dataset(tmp_path, size=(64, 48))
    path = tmp_path / "images" / "a.jpg"
    path.write_bytes(path.read_bytes() + bytes(range(256)) * 40)  # a motion photo's appended video
    assert validate(ds).findings == () and validate(ds, ValidateSettings(decode_images=True)).findings == ()


def test_jpeg_without_end_marker_is_truncated_even_if_pillow_is_lenient(tmp_path, monkeypatch):
    from PIL import ImageFile

    path = make_image(tmp_path / "x.jpg", (128, 96))
    path.write_bytes(path.read_bytes()[:-2])  # only the EOI marker is gone
    monkeypatch.setattr(ImageFile, "LOAD_TRUNCATED_IMAGES", True)
    assert "no end-of-image marker" in decode_problem(path)
    assert decode_problem(make_image(tmp_path / "ok.jpg")) == ""


def test_size_mismatch(tmp_path):
    report = validate(dataset(tmp_path, size=(64, 48), image_size=(80, 48)))
    (f,) = report.findings
    assert (f.code, f.field, f.value) == ("size_mismatch", "size", "64x48")
    assert "the image is 80x48" in f.message


def test_size_mismatch_from_exif_orientation(tmp_path):
    exif = Image.Exif()
    exif[0x0112] = 6  # rotate 90 degrees: stored 64x48, shown 48x64
    ds = dataset(tmp_path, size=(64, 48), exif=exif.tobytes())
    (f,) = validate(ds).findings
    assert f.code == "size_mismatch"
    assert "EXIF orientation 6" in f.message and "matches the stored, unrotated size" in f.message
    # annotated as shown: no finding
    assert validate(dataset(tmp_path, size=(48, 64), image_size=(64, 48), exif=exif.tobytes())).findings == ()


@pytest.mark.parametrize(
    ("mode", "fmt", "expected"),
    [("L", "JPEG", "L"), ("CMYK", "JPEG", "CMYK"), ("RGBA", "PNG", "RGBA"), ("P", "PNG", "P"),
     ("I;16", "PNG", "I;16"), ("LA", "PNG", "LA")],
)
def test_colour_modes_other_than_rgb(tmp_path, mode, fmt, expected):
    report = validate(dataset(tmp_path, mode=mode, name=f"a.{fmt.lower()}"))
    (f,) = report.findings
    assert (f.code, f.field, f.value, f.severity.value) == ("color_mode", "mode", expected, "warning")
    assert report.exit_code == 0


def test_16_bit_rgb_png_is_not_rgb(tmp_path):
    # Pillow opens a 48-bit PNG as RGB; the IHDR bit depth tells the truth
    pytest.importorskip("cv2")
    import cv2

    (tmp_path / "images").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "b.png"), np.full((8, 8, 3), 40000, np.uint16))
    ds = Dataset(tmp_path, [ImageAnnotation("images/b.png", 8, 8)], ["x"])
    (f,) = validate(ds).findings
    assert (f.code, f.value) == ("color_mode", "RGB;16")


def test_image_path_leading_outside_the_dataset(tmp_path):
    make_image(tmp_path / "outside.jpg")
    root = tmp_path / "ds"
    root.mkdir()
    ds = Dataset(root, [ImageAnnotation("../outside.jpg", 64, 48, source="a.xml")], ["x"])
    report = validate(ds)
    (f,) = report.findings
    assert (f.code, f.field, f.value) == ("field_invalid", "path", "../outside.jpg")
    assert report.unreadable_images == {"../outside.jpg"}


# --- reports -----------------------------------------------------------------------------------


def _noisy(tmp_path: Path) -> Dataset:
    objs = [("sign", (-1, 15 * i, 10, 15 * i + 10)) for i in range(30)] + [("sign", (5, 5, 5, 9))]
    return dataset(tmp_path, objs, size=(640, 480))


def test_terminal_table_counts_per_code_and_truncates(tmp_path):
    report = validate(_noisy(tmp_path))
    assert report.counts() == {"box_zero_area": 1, "box_outside_image": 30}  # fatal first
    text = format_report(report, max_rows=40, per_code=8)
    assert "31 findings (1 fatal)" in text
    assert text.count("box_outside_image") == 1 + 8  # the count row, then 8 findings
    assert "... and 22 more findings" in text


def test_json_and_csv_hold_every_finding(tmp_path):
    ds = dataset(tmp_path / "d", [("sign", (NAN, 1, 2, 3)), ("sign", (-1, 0, 10, 10))])
    report = validate(ds)
    write_json(report, tmp_path / "r.json")
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["summary"]["by_code"]["value_not_finite"] == {
        "count": 1, "severity": "fatal", "description": CODES["value_not_finite"][1]}
    assert data["summary"]["fatal"] == 1 and data["summary"]["images"] == 1
    assert [f["code"] for f in data["findings"]] == ["value_not_finite", "box_outside_image"]
    assert data["findings"][0]["value"] == "nan"  # strict JSON has no NaN
    write_csv(report, tmp_path / "r.csv")
    df = pd.read_csv(tmp_path / "r.csv")
    assert list(df.columns) == ["severity", "code", "file", "object_index", "field", "value", "message"]
    assert df["code"].tolist() == ["value_not_finite", "box_outside_image"]
    assert df["object_index"].tolist() == [0, 1]


# --- files, through the readers ----------------------------------------------------------------

VOC = """<annotation><folder>images</folder><filename>{name}</filename><path>/home/someone/{name}</path>
<size><width>{w}</width><height>{h}</height><depth>3</depth></size><segmented>0</segmented>{objects}
</annotation>"""
OBJ = ("<object><name>{c}</name><pose>Unspecified</pose><truncated>0</truncated><difficult>0</difficult>"
       "<bndbox><xmin>{b[0]}</xmin><ymin>{b[1]}</ymin><xmax>{b[2]}</xmax><ymax>{b[3]}</ymax></bndbox></object>")


def write_voc(root: Path, stem: str, objects=(), *, size=(64, 48), image=True, text=None) -> Path:
    """annotations/<stem>.xml (+ images/<stem>.jpg) in the split-dirs layout."""
    (root / "annotations").mkdir(parents=True, exist_ok=True)
    if image:
        make_image(root / "images" / f"{stem}.jpg", size)
    objs = "".join(OBJ.format(c=c, b=b) for c, b in objects)
    xml = text if text is not None else VOC.format(name=f"{stem}.jpg", w=size[0], h=size[1], objects=objs)
    path = root / "annotations" / f"{stem}.xml"
    path.write_text(xml)
    return path


@pytest.fixture
def io():
    return pytest.importorskip("workbench.datasets.io")


def test_voc_files_every_problem_at_once(tmp_path, io):
    write_voc(tmp_path, "good", [("sign", (1, 1, 30, 30))])
    write_voc(tmp_path, "zero", [("sign", (1, 1, 30, 30)), ("sign", (20, 20, 20, 20))])
    write_voc(tmp_path, "broken", text="<annotation><filename>broken.jpg</filename>")
    write_voc(tmp_path, "noimage", [("sign", (1, 1, 30, 30))], image=False)
    make_image(tmp_path / "images" / "unlabeled.jpg")
    report = validate(tmp_path)
    by = {f.code: f for f in report.findings}
    assert {"box_zero_area", "file_unparsable", "image_unlabeled"} <= set(by)
    assert by["box_zero_area"].object_index == 1 and by["box_zero_area"].file.endswith("zero.xml")
    assert by["file_unparsable"].file.endswith("broken.xml")
    assert "image_missing" in by or "label_orphan" in by
    assert report.exit_code == 1


def test_xml_entity_bomb_is_refused(tmp_path, io):
    bomb = ('<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;">]>'
            "<annotation><filename>a.jpg</filename><folder>&lol2;</folder></annotation>")
    write_voc(tmp_path, "a", text=bomb)
    report = validate(tmp_path)
    (f,) = [f for f in report.findings if f.code == "file_unparsable"]
    assert f.file.endswith("a.xml")
    from workbench.core.errors import InputError

    with pytest.raises(InputError, match=r"a\.xml"):
        io.load_dataset(tmp_path)


def test_yolo_class_id_out_of_range_and_polygon(tmp_path, io):
    make_image(tmp_path / "images" / "a.jpg")
    (tmp_path / "labels").mkdir()
    (tmp_path / "labels" / "a.txt").write_text(
        "0 0.5 0.5 0.2 0.2\n7 0.5 0.5 0.2 0.2\n0 0.1 0.1 0.3 0.1 0.3 0.3 0.1 0.3\n0 nan 0.5 0.1 0.1\n")
    (tmp_path / "data.yaml").write_text("path: .\ntrain: images\nnames: [sign, fridge]\n")
    report = validate(tmp_path)
    found = {f.code: f for f in report.findings}
    assert found["class_id_out_of_range"].object_index == 1 and found["class_id_out_of_range"].value == 7
    assert "polygon_converted" in found and "value_not_finite" in found


def test_bccd_subset_zero_area_boxes(bccd_subset):
    report = validate(bccd_subset)
    zero = [(Path(f.file).name, f.object_index) for f in report.of_code("box_zero_area")]
    assert zero == [("BloodImage_00338.xml", 12), ("BloodImage_00343.xml", 3)]
    assert report.num_images == 10 and report.exit_code == 1


def test_raccoon_subset_grayscale_images(raccoon_subset):
    report = validate(raccoon_subset)
    grey = report.of_code("color_mode")
    assert len(grey) == 3 and {f.value for f in grey} == {"L"}
    assert report.num_images == 10


@pytest.mark.realdata
def test_full_bccd(realdata):
    report = validate(realdata / "bccd" / "BCCD")
    assert report.num_images == 364
    zero = sorted((Path(f.file).name, f.object_index) for f in report.of_code("box_zero_area"))
    assert zero == [("BloodImage_00338.xml", 12), ("BloodImage_00343.xml", 3)]


@pytest.mark.realdata
def test_full_raccoon(realdata):
    report = validate(realdata / "raccoon")
    assert (report.num_images, report.num_objects) == (200, 217)
    assert len(report.of_code("color_mode")) == 3


def test_cli_validate_exit_codes_and_outputs(bccd_subset, tmp_path, capsys):
    rc = main(["validate", str(bccd_subset), "--json", str(tmp_path / "r.json"),
               "--csv", str(tmp_path / "r.csv")])
    out = capsys.readouterr().out
    assert rc == 1
    assert "box_zero_area" in out and "2 fatal" in out
    assert json.loads((tmp_path / "r.json").read_text())["summary"]["by_code"]["box_zero_area"]["count"] == 2
    assert (tmp_path / "r.csv").is_file()
    assert main(["validate", str(bccd_subset), "--fail-on", "never", "-q"]) == 0


def test_cli_validate_missing_folder_is_a_clear_error(tmp_path, capsys):
    pytest.importorskip("workbench.datasets.io")
    assert main(["validate", str(tmp_path / "nope")]) == 2
    assert "lwb validate: error:" in capsys.readouterr().err


# --- one crafted bad file per code, through the readers ----------------------------------------


def _yolo(root: Path, rows: str, *, image=True, names="[sign, fridge]", stem="a") -> None:
    if image:
        make_image(root / "images" / f"{stem}.jpg")
    (root / "labels").mkdir(parents=True, exist_ok=True)
    (root / "labels" / f"{stem}.txt").write_text(rows)
    (root / "data.yaml").write_text(f"path: .\ntrain: images\nnames: {names}\n")


def _truncate(root: Path) -> None:
    write_voc(root, "a", [("sign", (1, 1, 30, 30))], size=(256, 192))
    path = root / "images" / "a.jpg"
    path.write_bytes(path.read_bytes()[:800])


def _garbage(root: Path) -> None:
    write_voc(root, "a", [("sign", (1, 1, 30, 30))])
    (root / "images" / "a.jpg").write_bytes(b"\x00" * 100)


def _grey(root: Path) -> None:
    write_voc(root, "a", [("sign", (1, 1, 30, 30))], image=False)
    make_image(root / "images" / "a.jpg", mode="L")


def _no_size(root: Path) -> None:
    objects = OBJ.format(c="sign", b=(1, 1, 9, 9))
    write_voc(root, "a", text=VOC.format(name="a.jpg", w="", h="", objects=objects))
    make_image(root / "images" / "a.jpg")


def _exif(root: Path) -> None:
    write_voc(root, "a", [("sign", (1, 1, 30, 30))], image=False)
    exif = Image.Exif()
    exif[0x0112] = 8
    make_image(root / "images" / "a.jpg", (64, 48), exif=exif.tobytes())


def _exif_invalid(root: Path) -> None:
    write_voc(root, "a", [("sign", (1, 1, 30, 30))], image=False)
    exif = Image.Exif()
    exif[0x0112] = 0  # not an orientation: read as 1, and said
    make_image(root / "images" / "a.jpg", (64, 48), exif=exif.tobytes())


def _voc(*objects):
    return lambda root: write_voc(root, "a", list(objects))


def _coco_shared_id(root: Path) -> None:
    make_image(root / "images" / "a.jpg")
    make_image(root / "images" / "b.jpg")
    (root / "instances.json").write_text(json.dumps({
        "images": [{"id": 5, "file_name": "a.jpg", "width": 64, "height": 48},
                   {"id": 5, "file_name": "b.jpg", "width": 64, "height": 48}],
        "categories": [{"id": 1, "name": "sign"}],
        "annotations": [{"id": 1, "image_id": 5, "category_id": 1, "bbox": [1, 1, 9, 9]}]}))


def _symlinked(root: Path) -> None:
    """images/a.jpg is a link to a real image on "shared storage" outside the dataset."""
    write_voc(root, "a", [("sign", (1, 1, 9, 9))], image=False)
    make_image(root.parent / "shared" / "a.jpg")
    (root / "images").mkdir(parents=True, exist_ok=True)
    (root / "images" / "a.jpg").symlink_to(root.parent / "shared" / "a.jpg")


FILE_CASES = {  # code -> (writer, validate kwargs, expected object index)
    "image_symlink": (_symlinked, {}, None),
    "file_unparsable": (lambda r: write_voc(r, "a", text="<annotation><size>"), {}, None),
    "image_missing": (lambda r: (write_voc(r, "a", [("sign", (1, 1, 9, 9))], image=False),
                                 write_voc(r, "b", [("sign", (1, 1, 9, 9))])), {}, None),
    "image_undecodable": (_garbage, {}, None),
    "size_mismatch": (lambda r: (write_voc(r, "a", [("sign", (1, 1, 9, 9))], size=(64, 48)),
                                 make_image(r / "images" / "a.jpg", (50, 48))), {}, None),
    "size_from_header": (_no_size, {}, None),
    "box_outside_image": (lambda r: write_voc(r, "a", [("sign", (1, 1, 70, 20))]), {}, 0),
    "box_far_outside": (lambda r: write_voc(r, "a", [("sign", (70, 1, 90, 20))]), {}, 0),
    "box_inverted": (_voc(("sign", (1, 1, 30, 30)), ("sign", (30, 1, 10, 20))), {}, 1),
    "box_zero_area": (lambda r: write_voc(r, "a", [("sign", (20, 20, 20, 30))]), {}, 0),
    "box_tiny": (lambda r: write_voc(r, "a", [("sign", (20, 20, 20.5, 30))]), {}, 0),
    "value_not_finite": (lambda r: write_voc(r, "a", [("sign", ("nan", 1, 9, 9))]), {}, 0),
    "class_id_out_of_range": (lambda r: _yolo(r, "0 0.5 0.5 0.2 0.2\n2 0.5 0.5 0.2 0.2\n"), {}, 1),
    "class_unknown": (lambda r: write_voc(r, "a", [("sign", (1, 1, 9, 9)), ("sofa", (1, 1, 9, 9))]),
                      {"classes": ["sign", "fridge"]}, 1),
    "box_duplicate": (_voc(("sign", (1, 1, 30, 30)), ("sign", (1, 1, 30, 30))), {}, 1),
    "unique_class_repeated": (_voc(("sign", (1, 1, 9, 9)), ("sign", (20, 1, 29, 9))),
                              {"settings": ValidateSettings(unique_classes=True)}, 1),
    "image_unlabeled": (lambda r: (write_voc(r, "a", [("sign", (1, 1, 9, 9))]),
                                   make_image(r / "images" / "b.jpg")), {}, None),
    "label_orphan": (lambda r: (_yolo(r, "0 0.5 0.5 0.2 0.2\n"),
                                _yolo(r, "0 0.5 0.5 0.2 0.2\n", image=False, stem="b")), {}, None),
    "color_mode": (_grey, {}, None),
    "polygon_converted": (lambda r: _yolo(r, "0 0.1 0.1 0.4 0.1 0.4 0.4\n"), {}, 0),
    "field_invalid": (lambda r: write_voc(r, "a", [("sign", ("one", 1, 9, 9))]), {}, 0),
    "id_duplicate": (_coco_shared_id, {}, None),
    "class_unused": (lambda r: _yolo(r, "0 0.5 0.5 0.2 0.2\n"), {}, None),  # fridge: no object
    "exif_orientation_invalid": (_exif_invalid, {}, None),
}


def test_every_code_has_a_crafted_file():
    assert set(FILE_CASES) == set(CODES)


@pytest.mark.parametrize("code", sorted(FILE_CASES))
def test_crafted_file_gives_its_code(tmp_path, io, code):
    write, kwargs, index = FILE_CASES[code]
    write(tmp_path)
    report = validate(tmp_path, **kwargs)
    found = report.of_code(code)
    assert found, report.findings
    assert found[0].object_index == index
    assert found[0].file is not None
    assert report.exit_code == (1 if report.fatal else 0)


def test_truncated_jpeg_file_is_found_with_and_without_decode(tmp_path, io):
    _truncate(tmp_path)
    for report in (validate(tmp_path), validate(tmp_path, ValidateSettings(decode_images=True))):
        (f,) = report.of_code("image_undecodable")
        assert f.file.endswith("a.jpg") and "truncated" in f.message


def test_exif_rotated_file_disagrees_with_its_annotation(tmp_path, io):
    _exif(tmp_path)
    (f,) = validate(tmp_path).of_code("size_mismatch")
    assert "EXIF orientation 8" in f.message


@pytest.mark.parametrize(
    ("code", "message"),
    [
        ("file_unparsable", r"a\.xml.*not well-formed XML"),
        ("value_not_finite", r"a\.xml.*bndbox/xmin is not finite"),
        ("class_id_out_of_range", r"a\.txt.*class id must be in 0\.\.1"),
        ("class_unknown", r"a\.xml.*class name is not in the class list"),
        ("field_invalid", r"a\.xml.*bndbox/xmin must be a number"),
    ],
)
def test_strict_reading_raises_on_the_same_files(tmp_path, io, code, message):
    from workbench.core.errors import InputError

    write, kwargs, _ = FILE_CASES[code]
    write(tmp_path)
    with pytest.raises(InputError, match=message):
        io.load_dataset(tmp_path, classes=kwargs.get("classes"))


def test_coco_boxes_are_judged_as_written_and_name_their_annotation_id(tmp_path, io):
    make_image(tmp_path / "images" / "a.jpg", (100, 80))
    anns = [[10, 10, 0, 20], [10, 10, -5, 20], [90, 10, 20, 20]]
    (tmp_path / "instances.json").write_text(json.dumps({
        "images": [{"id": 0, "file_name": "a.jpg", "width": 100, "height": 80}],
        "categories": [{"id": 0, "name": "sign"}],
        "annotations": [{"id": 7 + i, "image_id": 0, "category_id": 0, "bbox": b, "area": 0, "iscrowd": 0}
                        for i, b in enumerate(anns)],
    }))
    report = validate(tmp_path)
    got = [(f.code, f.object_index, f.field) for f in report.findings]
    assert got == [("box_zero_area", 0, "bbox"), ("box_inverted", 1, "width"),
                   ("box_outside_image", 2, "box")]
    assert report.findings[0].message.endswith("(COCO annotation id 7)")
    assert "width == 0" in report.findings[0].message


def test_cli_fail_on_and_unique_classes(raccoon_subset, bccd_subset, capsys):
    assert main(["validate", str(raccoon_subset)]) == 0  # grayscale is a warning
    assert main(["validate", str(raccoon_subset), "--fail-on", "warning"]) == 1
    assert main(["validate", str(raccoon_subset), "--unique-classes"]) == 0  # one raccoon per image
    capsys.readouterr()
    assert main(["validate", str(bccd_subset), "--unique-classes", "RBC", "--fail-on", "never"]) == 0
    assert "unique_class_repeated" in capsys.readouterr().out
    assert main(["validate", str(raccoon_subset), "--unique-classes", "racoon"]) == 2
    assert "Did you mean 'raccoon'" in capsys.readouterr().err
