"""lwb validate --fix: clip, drop only the bad box, count every change, never touch the source."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import pytest

from workbench.app.cli import main
from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.errors import InputError
from workbench.datasets.validation.fix import (
    FIX_REPORT_NAME,
    check_output_folder,
    fix_dataset,
    fix_image,
    write_fixed,
)
from workbench.datasets.validation.validate import validate

NAN = float("nan")


def image(objects, *, size=(100, 80), path="images/a.jpg") -> ImageAnnotation:
    objs = [ObjectAnnotation(c, Box(*b), truncated=(i % 2 == 1)) for i, (c, b) in enumerate(objects)]
    return ImageAnnotation(path, size[0], size[1], objs, source="a.xml")


FIX_CASES = [  # (box, expected kept box or None, [(action, reason)])
    ((10, 10, 50, 50), (10, 10, 50, 50), []),
    ((-5, 10, 50, 90), (0, 10, 50, 80), [("clipped", "box_outside_image")]),
    ((95, 10, 101, 50), (95, 10, 100, 50), [("clipped", "box_outside_image")]),
    ((98.5, 10, 101, 50), None, [("clipped", "box_outside_image"), ("dropped", "box_tiny")]),  # 1.5 px left
    ((10, 10, 11, 50), None, [("dropped", "box_tiny")]),
    ((10, 10, 5, 50), None, [("dropped", "box_inverted")]),
    ((10, 10, 10, 50), None, [("dropped", "box_zero_area")]),
    ((NAN, 10, 20, 50), None, [("dropped", "value_not_finite")]),
    ((120, 10, 130, 50), None, [("dropped", "box_far_outside")]),  # wholly outside: nothing to clip to
    ((10, 10, 1e308, 50), None, [("dropped", "box_far_outside")]),  # past the image by more than its size
]


@pytest.mark.parametrize(("box", "kept", "changes"), FIX_CASES)
def test_fix_one_box(box, kept, changes):
    im = image([("sign", (1, 1, 20, 20)), ("sign", box)])
    fixed, made = fix_image(im, "internal")
    assert [(c.action, c.reason) for c in made] == changes
    assert all(c.object_index == 1 for c in made)
    assert fixed.objects[0] == im.objects[0]  # the good box is untouched
    if kept is None:
        assert len(fixed.objects) == 1
    else:
        assert fixed.objects[1].box == Box(*kept)
        assert fixed.objects[1].truncated == im.objects[1].truncated  # flags survive
    assert (fixed.path, fixed.width, fixed.height, fixed.source) == (im.path, im.width, im.height, im.source)


def test_clip_change_records_before_and_after():
    _, (change,) = fix_image(image([("sign", (-5, -1, 50, 90))]), "internal")
    assert change.before == (-5, -1, 50, 90) and change.after == (0, 0, 50, 80)
    assert change.to_dict()["after"] == [0, 0, 50, 80]


def test_voc_click_without_drag_is_dropped():
    _, made = fix_image(image([("sign", (503, 336, 504, 337))], size=(640, 480)), "voc")
    assert [(c.action, c.reason) for c in made] == [("dropped", "box_zero_area")]


def test_duplicates_drop_the_later_box_unless_kept():
    objs = [("sign", (1, 1, 20, 20)), ("fridge", (1, 1, 20, 20)), ("sign", (1, 1, 20, 20.2))]
    fixed, made = fix_image(image(objs), "internal")
    assert [o.class_name for o in fixed.objects] == ["sign", "fridge"]
    assert [(c.action, c.reason, c.object_index) for c in made] == [("dropped", "box_duplicate", 2)]
    assert "duplicates object 0" in made[0].detail
    kept, none = fix_image(image(objs), "internal", drop_duplicates=False)
    assert len(kept.objects) == 3 and none == []


def test_an_image_whose_boxes_are_all_bad_is_kept_empty():
    fixed, made = fix_image(image([("sign", (5, 5, 5, 5)), ("sign", (NAN, 0, 1, 1))]), "internal")
    assert fixed.objects == () and len(made) == 2


def write_jpeg(path: Path, size=(100, 80)) -> None:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", size, (120, 30, 60)).save(path)


def test_fix_dataset_leaves_out_unreadable_images_and_lists_them(tmp_path):
    write_jpeg(tmp_path / "images" / "a.jpg")
    ds = Dataset(tmp_path, [image([("sign", (-1, 1, 20, 20))]), image([], path="images/gone.jpg")], ["sign"])
    report = validate(ds)
    fixed, changes = fix_dataset(report)
    assert [im.path for im in fixed.images] == ["images/a.jpg"]
    assert [(c.action, c.reason, c.image) for c in changes] == [
        ("clipped", "box_outside_image", "images/a.jpg"),
        ("image_excluded", "image_missing", "images/gone.jpg"),
    ]


def test_output_inside_the_source_is_refused(tmp_path):
    message = "must not be the source folder, lie inside it or contain it"
    for out in (tmp_path / "fixed", tmp_path, tmp_path.parent):
        with pytest.raises(InputError, match=message):
            check_output_folder(tmp_path, out)
    check_output_folder(tmp_path / "src", tmp_path / "out")  # a sibling is fine


# --- writing the copy (needs the writers) ------------------------------------------------------


def tree_hash(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def io():
    return pytest.importorskip("workbench.datasets.io")


def test_fix_bccd_subset_writes_a_clean_copy_and_leaves_the_source_alone(bccd_subset, tmp_path, io):
    before = tree_hash(bccd_subset)
    report = write_fixed(validate(bccd_subset), tmp_path / "out")
    assert tree_hash(bccd_subset) == before
    fix = report.fix
    assert fix.counts() == {"dropped:box_zero_area": 2}
    assert sorted((Path(c.file).name, c.object_index) for c in fix.changes) == [
        ("BloodImage_00338.xml", 12), ("BloodImage_00343.xml", 3)]
    assert fix.images_written == 10 and fix.exit_code == 0
    assert fix.objects_written == report.num_objects - 2
    data = json.loads((tmp_path / "out" / FIX_REPORT_NAME).read_text())
    assert data["counts"] == {"dropped:box_zero_area": 2} and len(data["changes"]) == 2
    again = validate(tmp_path / "out")
    assert again.num_images == 10 and not again.of_code("box_zero_area") and again.exit_code == 0


def test_fix_to_another_format(bccd_subset, tmp_path, io):
    report = write_fixed(validate(bccd_subset), tmp_path / "yolo", to="yolo")
    assert report.fix.format == "yolo"
    again = validate(tmp_path / "yolo")
    assert again.num_images == 10 and again.num_objects == report.num_objects - 2


def test_filename_escaping_the_folder_never_makes_a_write_outside_out(tmp_path, io):
    src, out = tmp_path / "a" / "b" / "src", tmp_path / "a" / "b" / "out"
    write_jpeg(src / "images" / "ok.jpg")
    write_jpeg(tmp_path / "a" / "x.jpg")  # what ../../x.jpg points at from src/images
    (src / "annotations").mkdir(parents=True)
    for stem, name in (("ok", "ok.jpg"), ("evil", "../../x.jpg")):
        (src / "annotations" / f"{stem}.xml").write_text(
            f"<annotation><folder>images</folder><filename>{name}</filename><size><width>100</width>"
            "<height>80</height><depth>3</depth></size><object><name>sign</name><bndbox><xmin>1</xmin>"
            "<ymin>1</ymin><xmax>30</xmax><ymax>30</ymax></bndbox></object></annotation>")
    outside_before = tree_hash(tmp_path)
    report = validate(src)
    (f,) = report.of_code("field_invalid")
    assert (Path(f.file).name, f.field) == ("evil.xml", "path")
    report = write_fixed(report, out)
    assert report.fix.images_written == 1
    assert [(c.action, c.reason, Path(c.file).name) for c in report.fix.changes] == [
        ("image_excluded", "field_invalid", "evil.xml")]
    after = tree_hash(tmp_path)
    new = {p for p in after if p not in outside_before or after[p] != outside_before[p]}
    assert new and all(p.startswith("a/b/out/") for p in new), new


def test_a_path_escaping_out_is_refused_before_anything_is_written(tmp_path):
    write_jpeg(tmp_path / "src" / "images" / "a.jpg")
    ds = Dataset(tmp_path / "src", [image([("sign", (1, 1, 20, 20))])], ["sign"], format="voc")
    report = validate(ds)
    evil = ds.with_images([image([], path="images/../../../x.jpg")])  # what a careless reader could make
    with pytest.raises(InputError, match="path would escape the output folder"):
        forged = dataclasses.replace(report, dataset=evil, unreadable_images=frozenset())
        write_fixed(forged, tmp_path / "out")
    assert not (tmp_path / "out").exists() and not (tmp_path.parent / "x.jpg").exists()


def test_cli_fix(bccd_subset, tmp_path, capsys, io):
    out_dir, json_path = str(tmp_path / "out"), str(tmp_path / "r.json")
    rc = main(["validate", str(bccd_subset), "--fix", out_dir, "--json", json_path])
    out = capsys.readouterr().out
    assert rc == 0  # both fatal findings were fixed
    assert "dropped:box_zero_area" in out
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["fix"]["counts"] == {"dropped:box_zero_area": 2}
    assert main(["validate", str(bccd_subset), "--fix", str(bccd_subset / "fixed")]) == 2
    assert "--fix: output lies inside the input folder SRC" in capsys.readouterr().err
    assert main(["validate", str(bccd_subset), "--fix", out_dir, "-q"]) == 2  # an earlier copy is there
    assert "out: output folder is not empty" in capsys.readouterr().err
    assert main(["validate", str(bccd_subset), "--fix", out_dir, "-q", "--overwrite"]) == 0


def _voc_file(root: Path, boxes, names=None) -> None:
    write_jpeg(root / "images" / "a.jpg")
    (root / "annotations").mkdir(parents=True, exist_ok=True)
    objs = "".join(
        f"<object><name>{(names or {}).get(i, 'sign')}</name><bndbox><xmin>{b[0]}</xmin><ymin>{b[1]}</ymin>"
        f"<xmax>{b[2]}</xmax><ymax>{b[3]}</ymax></bndbox></object>" for i, b in enumerate(boxes))
    (root / "annotations" / "a.xml").write_text(
        "<annotation><folder>images</folder><filename>a.jpg</filename><size><width>100</width>"
        f"<height>80</height><depth>3</depth></size>{objs}</annotation>")


def test_indices_are_the_files_even_when_the_reader_left_objects_out(tmp_path, io):
    src = tmp_path / "src"
    _voc_file(src, [(1, 1, 30, 30), ("nan", 1, 9, 9), (20, 20, 20, 30), (40, 40, 60, 60), (1, 1, 30, 30)])
    report = validate(src)
    got = [(f.code, f.object_index) for f in report.findings]
    assert got == [("value_not_finite", 1), ("box_zero_area", 2), ("box_duplicate", 4)]
    assert "duplicates object 0" in report.findings[2].message
    fix = write_fixed(report, tmp_path / "out").fix
    assert [(c.action, c.reason, c.object_index) for c in fix.changes] == [
        ("dropped", "value_not_finite", 1), ("dropped", "box_zero_area", 2), ("dropped", "box_duplicate", 4)]
    assert fix.changes[0].image == "images/a.jpg" and "left out by the reader" in fix.changes[0].detail
    assert fix.unfixed == () and fix.exit_code == 0 and fix.objects_written == 2


def test_what_no_fix_can_resolve_is_listed_and_fails_the_exit_code(tmp_path, io):
    src = tmp_path / "src"
    _voc_file(src, [(1, 1, 30, 30), (-4, 1, 30, 30)], names={0: "sofa"})
    report = validate(src, classes=["sign"])
    fix = write_fixed(report, tmp_path / "out").fix
    assert [(f.code, f.object_index) for f in fix.unfixed] == [("class_unknown", 0)]
    assert fix.exit_code == 1
    assert [(c.action, c.reason, c.object_index, c.after) for c in fix.changes] == [
        ("clipped", "box_outside_image", 1, (0, 0, 30, 30))]
    data = json.loads((tmp_path / "out" / FIX_REPORT_NAME).read_text())
    assert [f["code"] for f in data["unfixed"]] == ["class_unknown"]
