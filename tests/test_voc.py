"""Pascal VOC (LabelImg) reading and writing: the real subsets, crafted bad files, exact integers."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image

from workbench.core.errors import InputError
from workbench.datasets.findings import Findings
from workbench.datasets.formats.voc import format_voc_box, format_voc_coordinate, voc_xml
from workbench.datasets.io import load_dataset, save_dataset

OBJ = """<object><name>{name}</name><pose>Unspecified</pose><truncated>{trunc}</truncated>
<difficult>0</difficult><bndbox><xmin>{x1}</xmin><ymin>{y1}</ymin><xmax>{x2}</xmax><ymax>{y2}</ymax></bndbox>
</object>"""


def voc_file(
    folder: Path,
    stem: str,
    objects=(),
    *,
    size=(64, 48),
    filename=None,
    path="/home/x/a.jpg",
    extra="",
    image=True,
    mode="RGB",
) -> Path:
    """A LabelImg file in ``folder/annotations`` and its image in ``folder/images``."""
    (folder / "annotations").mkdir(parents=True, exist_ok=True)
    (folder / "images").mkdir(parents=True, exist_ok=True)
    if image:
        Image.new(mode, (64, 48)).save(folder / "images" / f"{stem}.jpg")
    size_xml = (
        ""
        if size is None
        else f"<size><width>{size[0]}</width><height>{size[1]}</height><depth>3</depth></size>"
    )
    objs = "".join(
        OBJ.format(name=n, x1=b[0], y1=b[1], x2=b[2], y2=b[3], trunc=t)
        for n, b, t in ((*o, 0)[:3] for o in objects)
    )
    fname = f"{stem}.jpg" if filename is None else filename
    head = f"<folder>images</folder><filename>{fname}</filename><path>{path}</path>"
    text = f"<annotation>{head}{size_xml}{extra}{objs}</annotation>"
    xml = folder / "annotations" / f"{stem}.xml"
    xml.write_text(text)
    return xml


def test_raccoon_subset_loads_with_grayscale_and_verified(raccoon_subset):
    ds = load_dataset(raccoon_subset)
    assert (len(ds), ds.num_objects, ds.classes, ds.format) == (10, 10, ("raccoon",), "voc")
    assert ds.info["layout"] == "split-dirs"
    gray = sorted(im.stem for im in ds if im.channels == 1)
    assert gray == ["raccoon-150", "raccoon-152", "raccoon-161"]
    first = next(im for im in ds if im.stem == "raccoon-1")
    assert first.path == "images/raccoon-1.jpg" and first.source.endswith("annotations/raccoon-1.xml")
    assert first.attributes["verified"] == "yes"
    assert first.attributes["voc_path"].startswith("/Users/")  # kept for reference, never opened
    assert first.objects[0].box.to_array().tolist() == [
        80.0,
        87.0,
        522.0,
        408.0,
    ]  # xmin-1, ymin-1, xmax, ymax
    assert first.objects[0].attributes["pose"] == "Unspecified"


def test_bccd_subset_devkit_with_splits(bccd_subset):
    ds = load_dataset(bccd_subset)
    assert ds.info["layout"] == "voc-devkit" and len(ds) == 10
    assert set(ds.classes) == {"RBC", "WBC", "Platelets"}
    assert {im.stem: im.split for im in ds}["BloodImage_00007"] == "test"
    assert sorted(len(ds.subset(s)) for s in ds.splits) == [3, 3, 4]
    assert any(o.truncated for im in ds for o in im.objects)


@pytest.mark.realdata
def test_full_real_sets_load_completely(realdata):
    raccoon = load_dataset(realdata / "raccoon")
    assert (len(raccoon), raccoon.num_objects) == (200, 217)
    assert sum(im.channels == 1 for im in raccoon) == 3
    bccd = load_dataset(realdata / "bccd")  # the devkit is one folder down: bccd/BCCD
    assert (len(bccd), bccd.num_objects) == (364, 4888)
    assert sum(len(bccd.subset(s)) for s in bccd.splits) == 364
    for ds in (raccoon, bccd):
        assert all((ds.root / im.path).is_file() for im in ds)  # found by <filename>, not by <path>


def test_absolute_path_is_ignored_filename_is_trusted(tmp_path):
    voc_file(tmp_path, "a", [("sign", (1, 1, 10, 10))], path="/nowhere/else/b.jpg")
    im = load_dataset(tmp_path).images[0]
    assert im.path == "images/a.jpg" and (tmp_path / im.path).is_file()


def test_decimal_coordinates_are_accepted(tmp_path):
    voc_file(tmp_path, "a", [("sign", (1.5, 2.25, 10.5, 20.75))])
    box = load_dataset(tmp_path).images[0].objects[0].box
    assert box.to_array().tolist() == [0.5, 1.25, 10.5, 20.75]


@pytest.mark.parametrize("size", [None, (0, 0)])
def test_missing_size_is_read_from_header(tmp_path, size):
    voc_file(tmp_path, "a", [("sign", (1, 1, 10, 10))], size=size, mode="L")
    findings = Findings()
    im = load_dataset(tmp_path, findings=findings).images[0]
    assert (im.width, im.height, im.channels) == (64, 48, 1)
    assert [f.code for f in findings] == ["size_from_header"]
    strict = load_dataset(tmp_path)  # informational: strict reading does not raise
    assert strict.info["notes"] == {"size_from_header": 1}


def test_missing_size_and_missing_image(tmp_path):
    voc_file(tmp_path, "a", [("sign", (1, 1, 10, 10))], size=None, image=False)
    with pytest.raises(
        InputError, match=r"a\.xml: filename: no <size> in the annotation and the image header"
    ):
        load_dataset(tmp_path, format="voc", layout="split-dirs")
    findings = Findings()
    ds = load_dataset(tmp_path, layout="split-dirs", findings=findings)
    assert len(ds) == 0 and [f.code for f in findings] == ["image_missing"]


BOMB = """<?xml version="1.0"?>
<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">]>
<annotation><filename>a.jpg</filename><object><name>&lol3;</name></object></annotation>"""


def test_entity_bomb_is_refused(tmp_path):
    voc_file(tmp_path, "a", [("sign", (1, 1, 10, 10))])
    (tmp_path / "annotations" / "a.xml").write_text(BOMB)
    with pytest.raises(InputError, match=r"a\.xml: XML refused for safety: EntitiesForbidden"):
        load_dataset(tmp_path)
    findings = Findings()
    load_dataset(tmp_path, format="voc", findings=findings)
    assert [f.code for f in findings] == ["file_unparsable"]


@pytest.mark.parametrize(
    ("xml", "match"),
    [
        ("<annotation><filename>a.jpg", r"a\.xml: not well-formed XML"),
        ("<notvoc/>", r"a\.xml: root element must be <annotation>. Got 'notvoc' instead"),
    ],
)
def test_unparsable_files(tmp_path, xml, match):
    voc_file(tmp_path, "a")
    (tmp_path / "annotations" / "a.xml").write_text(xml)
    with pytest.raises(InputError, match=match):
        load_dataset(tmp_path, format="voc")


@pytest.mark.parametrize(
    ("box", "code", "match"),
    [
        (("1", "x", "5", "5"), "field_invalid", r"object\[1\]\.ymin: bndbox/ymin must be a number. Got 'x'"),
        (("1", "nan", "5", "5"), "value_not_finite", r"object\[1\]\.ymin: bndbox/ymin is not finite"),
        (("1", "1", "inf", "5"), "value_not_finite", r"object\[1\]\.xmax: bndbox/xmax is not finite"),
    ],
)
def test_bad_coordinates_strict_and_lenient(tmp_path, box, code, match):
    voc_file(tmp_path, "a", [("ok", (1, 1, 9, 9)), ("bad", box), ("ok", (2, 2, 8, 8))])
    with pytest.raises(InputError, match=match):
        load_dataset(tmp_path)
    findings = Findings()
    ds = load_dataset(tmp_path, findings=findings)
    assert [(f.code, f.object_index) for f in findings] == [(code, 1)]
    assert [o.class_name for o in ds.images[0].objects] == ["ok", "ok"]  # only the bad object is left out


def test_invalid_flag_and_missing_name(tmp_path):
    voc_file(tmp_path, "a", [("sign", (1, 1, 9, 9), 2)])
    with pytest.raises(InputError, match=r"object\[0\]\.truncated: truncated must be 0 or 1. Got '2'"):
        load_dataset(tmp_path)
    voc_file(tmp_path, "a", extra="<object><bndbox><xmin>1</xmin></bndbox></object>")
    with pytest.raises(InputError, match=r"object\[0\]\.name: object has no <name>"):
        load_dataset(tmp_path)


def test_class_order_first_appearance_or_explicit(tmp_path):
    voc_file(tmp_path, "a", [("zebra", (1, 1, 9, 9)), ("apple", (1, 1, 9, 9))])
    voc_file(tmp_path, "b", [("mango", (1, 1, 9, 9)), ("apple", (1, 1, 9, 9))])
    assert load_dataset(tmp_path).classes == ("zebra", "apple", "mango")
    assert load_dataset(tmp_path, classes=["mango", "zebra", "apple", "kiwi"]).classes == (
        "mango",
        "zebra",
        "apple",
        "kiwi",
    )
    (tmp_path / "classes.txt").write_text("apple\nmango\nzebra\n")
    assert load_dataset(tmp_path).classes == ("apple", "mango", "zebra")


def test_class_not_in_explicit_list(tmp_path):
    voc_file(tmp_path, "a", [("zebra", (1, 1, 9, 9))])
    with pytest.raises(
        InputError, match=r"object\[0\]\.name: class name is not in the class list. Got 'zebra'"
    ):
        load_dataset(tmp_path, classes=["apple"])
    lenient = load_dataset(tmp_path, classes=["apple"], findings=Findings())
    assert lenient.images[0].objects[0].class_name == "zebra"  # kept: validation reports class_unknown


def test_unannotated_images_are_counted(tmp_path):
    voc_file(tmp_path, "a", [("sign", (1, 1, 9, 9))])
    Image.new("RGB", (8, 8)).save(tmp_path / "images" / "extra.jpg")
    findings = Findings()
    ds = load_dataset(tmp_path, findings=findings)
    assert len(ds) == 1 and [f.code for f in findings] == ["image_unlabeled"]
    assert load_dataset(tmp_path).info["notes"] == {"image_unlabeled": 1}


def test_labelimg_output_matches_the_original(raccoon_subset, tmp_path):
    ds = load_dataset(raccoon_subset)
    save_dataset(ds, tmp_path / "out", format="voc", layout="split-dirs")
    for name in ("raccoon-1.xml", "raccoon-150.xml"):
        original = (raccoon_subset / "annotations" / name).read_text().splitlines()
        written = (tmp_path / "out" / "annotations" / name).read_text().splitlines()
        assert [line for line in written if "<path>" not in line] == [
            line for line in original if "<path>" not in line
        ]


@pytest.mark.parametrize(
    ("value", "size", "text"),
    [
        (10.0, 640, "10"),
        (10.0005, 640, "10"),  # YOLO's 6 decimals at 640 px carry ~0.0005 px
        (10.5, 640, "10.500000"),  # not integral: a fixed 6 decimals
        (10.25, 640, "10.250000"),
        (10.004, 4000, "10"),
        (580.0095, 640, "580.009500"),  # 0.0095 px off is no rounding of a 640 px image (was "580")
        (0.123456789, 100, "0.123457"),
        (-3.0, 10, "-3"),
        (-1e-9, 10, "0"),
    ],
)
def test_coordinate_formatting(value, size, text):
    assert format_voc_coordinate(value, size, size) == text


@pytest.mark.parametrize(
    ("box", "size", "text"),
    [
        ((5, 7, 34, 26), 64, ["5", "7", "34", "26"]),
        ((4.9999995, 7.0000004, 34, 26), 640, ["5", "7", "34", "26"]),  # back from YOLO: integral
        ((576.765452, 10, 580.0095, 40), 640, ["576.765452", "10.000000", "580.009500", "40.000000"]),
        ((41.5, 11.25, 56.25, 40.75), 64, ["41.500000", "11.250000", "56.250000", "40.750000"]),
        ((), 64, []),
    ],
)
def test_a_box_is_written_all_integers_or_all_with_six_decimals(box, size, text):
    assert format_voc_box(box, size, size) == text


def test_xml_escapes_names(raccoon_subset):
    im = load_dataset(raccoon_subset).images[0]
    obj = im.objects[0]
    from dataclasses import replace

    im = im.with_objects([replace(obj, class_name="a<b&c", occluded=True)])
    text = voc_xml(im, folder="images", filename="x&y.jpg", path="/o/x&y.jpg")
    assert "<name>a&lt;b&amp;c</name>" in text and "<filename>x&amp;y.jpg</filename>" in text
    assert "<occluded>1</occluded>" in text


@pytest.mark.parametrize(
    ("filename", "expected"),
    [
        ("a.jpg", "images/a.jpg"),
        ("a", "images/a.jpg"),
        ("/Users/x/Desktop/a.jpg", "images/a.jpg"),
        ("C:\\Users\\x\\a.jpg", "images/a.jpg"),
        (None, "images/a.jpg"),
    ],
)
def test_filename_forms(tmp_path, filename, expected):
    xml = voc_file(tmp_path, "a", [("sign", (1, 1, 9, 9))])
    if filename is None:
        xml.write_text(xml.read_text().replace("<filename>a.jpg</filename>", ""))
    else:
        xml.write_text(
            xml.read_text().replace("<filename>a.jpg</filename>", f"<filename>{filename}</filename>")
        )
    assert load_dataset(tmp_path).images[0].path == expected


def test_no_filename_and_no_image(tmp_path):
    xml = voc_file(tmp_path, "a", [("sign", (1, 1, 9, 9))], image=False)
    xml.write_text(xml.read_text().replace("<filename>a.jpg</filename>", ""))
    with pytest.raises(
        InputError, match=r"a\.xml: filename: no <filename> and no image named like the annotation"
    ):
        load_dataset(tmp_path, layout="split-dirs")
