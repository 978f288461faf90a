"""Layout detection, save_dataset's safety rules, merge_datasets, and lossless round trips."""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box, voc_to_xyxy, xyxy_to_voc, xyxy_to_yolo, yolo_to_xyxy
from workbench.core.errors import InputError
from workbench.datasets.formats.coco import coco_annotation
from workbench.datasets.formats.output_names import output_names, output_plan
from workbench.datasets.formats.voc import format_voc_coordinate
from workbench.datasets.io import load_dataset, merge_datasets, save_dataset
from workbench.datasets.layout import detect_layout


def digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def touch_image(path: Path, size=(40, 30)) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", size).save(path)


# ---------------------------------------------------------------------------------------------- detection
def _tree(root: Path, files: list[str]) -> Path:
    for f in files:
        p = root / f
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.suffix == ".jpg":
            touch_image(p)
        elif p.suffix == ".json":
            p.write_text('{"images": [], "annotations": [], "categories": []}')
        else:
            p.write_text("names: [a]\n" if p.suffix == ".yaml" else "")
    return root


@pytest.mark.parametrize(
    ("files", "name", "fmt", "sub"),
    [
        (["Annotations/a.xml", "JPEGImages/a.jpg"], "voc-devkit", "voc", ""),
        (["VOC2007/Annotations/a.xml", "VOC2007/JPEGImages/a.jpg"], "voc-devkit", "voc", "VOC2007"),
        (["annotations/a.xml", "images/a.jpg"], "split-dirs", "voc", ""),
        (["annots/a.xml", "images/a.jpg"], "split-dirs", "voc", ""),
        (["annotations/a.txt", "images/a.jpg", "classes.txt"], "split-dirs", "yolo", ""),
        (["a.xml", "a.jpg"], "side-by-side", "voc", ""),
        (["a.txt", "a.jpg", "obj.names"], "side-by-side", "yolo", ""),
        (["data.yaml", "images/train/a.jpg", "labels/train/a.txt"], "ultralytics", "yolo", ""),
        (["images/a.jpg", "labels/a.txt"], "ultralytics", "yolo", ""),
        (["annotations/instances_val.json", "images/val/a.jpg"], "coco", "coco", ""),
        (["_annotations.coco.json", "a.jpg"], "coco", "coco", ""),
    ],
)
def test_detect_layout(tmp_path, files, name, fmt, sub):
    found = detect_layout(_tree(tmp_path, files))
    assert (found.name, found.format, found.root) == (name, fmt, tmp_path / sub)


def test_detect_files_and_forced_choices(tmp_path):
    _tree(tmp_path, ["data.yaml", "a.xml", "a.jpg", "images/x.jpg", "labels/x.txt"])
    assert detect_layout(tmp_path / "data.yaml").name == "ultralytics"
    assert detect_layout(tmp_path).name == "ultralytics"  # the most specific match first
    assert detect_layout(tmp_path, format="voc").name == "side-by-side"
    assert detect_layout(tmp_path, layout="side-by-side", format="yolo").format == "yolo"  # forced
    (tmp_path / "x.json").write_text("{}")
    assert detect_layout(tmp_path / "x.json").name == "coco"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {},
            r"no dataset found. Looked for a VOC devkit \(Annotations/ \+ JPEGImages/\), an Ultralytics tree",
        ),
        ({"format": "coco"}, r"no format 'coco' dataset found. Looked for"),
        ({"format": "pascal"}, r"format: format must be one of voc, yolo, coco, cvat. Got 'pascal' instead"),
        ({"layout": "devkit"}, r"layout: layout must be one of voc-devkit, split-dirs, side-by-side"),
        (
            {"layout": "ultralytics", "format": "voc"},
            r"format: layout 'ultralytics' holds only yolo. Got 'voc'",
        ),
    ],
)
def test_detect_errors(tmp_path, kwargs, match):
    (tmp_path / "notes.md").write_text("nothing here")
    with pytest.raises(InputError, match=match):
        detect_layout(tmp_path, **kwargs)


def test_detect_missing_and_odd_files(tmp_path):
    with pytest.raises(InputError, match="dataset path does not exist"):
        detect_layout(tmp_path / "nope")
    (tmp_path / "x.csv").write_text("")
    with pytest.raises(InputError, match=r"x\.csv: expected a dataset folder, a YOLO data\.yaml, a darkn"):
        detect_layout(tmp_path / "x.csv")


# ---------------------------------------------------------------------------------------------- save safety
def test_source_is_never_touched_and_out_cannot_be_source(raccoon_subset, tmp_path):
    src = tmp_path / "raccoon"
    shutil.copytree(raccoon_subset, src)
    before = digest(src)
    ds = load_dataset(src)
    for fmt in ("voc", "yolo", "coco"):
        save_dataset(ds, tmp_path / f"out_{fmt}", format=fmt)
    assert digest(src) == before
    for out in (src, tmp_path):
        with pytest.raises(InputError, match="output folder must not be the dataset's folder or contain it"):
            save_dataset(ds, out, format="yolo")
    assert digest(src) == before


@pytest.mark.parametrize("fmt", ["voc", "yolo", "coco"])
def test_annotation_path_cannot_escape_out(tmp_path, fmt):
    touch_image(tmp_path / "x.jpg")
    (tmp_path / "data" / "images").mkdir(parents=True)
    im = ImageAnnotation("images/../../x.jpg", 40, 30, source="evil.xml")
    ds = Dataset(tmp_path / "data", [im], ["a"])
    with pytest.raises(InputError, match=r"evil\.xml: path: path would escape the output folder"):
        save_dataset(ds, tmp_path / "out", format=fmt)
    assert not (tmp_path.parent / "x.jpg").exists()


def test_filename_with_dotdot_in_voc_file(tmp_path):
    (tmp_path / "annotations").mkdir()
    touch_image(tmp_path / "images" / "a.jpg")
    (tmp_path / "annotations" / "a.xml").write_text(
        "<annotation><filename>../../etc/x.jpg</filename><size><width>4</width><height>4</height></size>"
        "</annotation>"
    )
    ds = load_dataset(tmp_path, findings=None)
    with pytest.raises(InputError, match=r"a\.xml: path: path would escape the output folder"):
        save_dataset(ds, tmp_path / "out", format="voc")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"format": "tfrecord"}, r"format: format must be one of voc, yolo, coco. Got 'tfrecord'"),
        ({"format": "voc", "image_mode": "move"}, r"image_mode: image_mode must be one of copy, hardlink"),
        ({"format": "coco", "layout": "voc-devkit"}, r"layout: layout for coco must be one of coco. Got"),
    ],
)
def test_save_argument_errors(raccoon_subset, tmp_path, kwargs, match):
    with pytest.raises(InputError, match=match):
        save_dataset(load_dataset(raccoon_subset), tmp_path / "out", **kwargs)


def test_missing_source_image(tmp_path):
    ds = Dataset(tmp_path, [ImageAnnotation("gone.jpg", 40, 30)], ["a"])
    with pytest.raises(InputError, match=r"gone\.jpg: path: image file does not exist"):
        save_dataset(ds, tmp_path / "out", format="voc")


# ---------------------------------------------------------------------------------------------- non-empty OUT
def test_if_exists_fail_refuses_a_non_empty_out_before_writing(raccoon_subset, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.md").write_text("mine")
    with pytest.raises(InputError, match=r"out: output folder is not empty: files of an earlier run"):
        save_dataset(load_dataset(raccoon_subset), out, format="yolo", if_exists="fail")
    assert sorted(p.name for p in out.iterdir()) == ["notes.md"]
    with pytest.raises(InputError, match=r"if_exists: if_exists must be one of fail, replace, append. Got"):
        save_dataset(load_dataset(raccoon_subset), tmp_path / "new", format="yolo", if_exists="x")
    save_dataset(load_dataset(raccoon_subset), tmp_path / "new", format="yolo", if_exists="fail")  # new: fine


def test_if_exists_replace_leaves_no_stale_files_of_any_format(raccoon_subset, bccd_subset, tmp_path):
    out = tmp_path / "out"
    save_dataset(load_dataset(bccd_subset), out, format="yolo")  # 10 images in images/<split>, labels/
    (out / "README.md").write_text("kept")
    with pytest.raises(InputError, match=r"replaces only files the workbench wrote.* 1 others .*README\.md"):
        save_dataset(load_dataset(raccoon_subset), out, format="voc", if_exists="replace")
    assert (out / "README.md").read_text() == "kept" and (out / "labels").is_dir()
    (out / "README.md").unlink()
    save_dataset(load_dataset(raccoon_subset), out, format="voc", if_exists="replace")
    assert sorted(p.name for p in out.iterdir()) == [".lwb-manifest.json", "Annotations", "JPEGImages",
                                                     "classes.txt"]
    back = load_dataset(out)
    assert len(back) == 10 and back.classes == ("raccoon",)


def test_if_exists_append_keeps_stale_files(raccoon_subset, tmp_path):
    out = tmp_path / "out"
    save_dataset(load_dataset(raccoon_subset), out, format="yolo")
    (out / "labels" / "stale.txt").write_text("0 0.5 0.5 0.1 0.1\n")
    save_dataset(load_dataset(raccoon_subset), out, format="yolo")  # the default: what lwb synth relies on
    assert (out / "labels" / "stale.txt").is_file()


def test_if_exists_replace_puts_the_old_dataset_back_when_writing_fails(raccoon_subset, tmp_path):
    out = tmp_path / "out"
    save_dataset(load_dataset(raccoon_subset), out, format="yolo")
    before = digest(out)
    ds = Dataset(tmp_path, [ImageAnnotation("gone.jpg", 40, 30)], ["a"])
    with pytest.raises(InputError, match=r"gone\.jpg: path: image file does not exist"):
        save_dataset(ds, out, format="voc", if_exists="replace")
    assert digest(out) == before and not [p for p in out.iterdir() if p.name.startswith(".lwb-")
                                          and p.name != ".lwb-manifest.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no build folder or lock file left


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bars_only_when_asked_and_on_a_terminal(raccoon_subset, tmp_path, monkeypatch):
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    ds = load_dataset(raccoon_subset)
    save_dataset(ds, tmp_path / "quiet", format="coco")
    assert terminal.getvalue() == ""
    ds = load_dataset(raccoon_subset, progress=True)
    save_dataset(ds, tmp_path / "loud", format="voc", progress=True)
    err = terminal.getvalue()
    assert "reading VOC" in err and "writing VOC" in err and "/10 [" in err  # one step per image
    logfile = io.StringIO()  # not a terminal: no bar, as in a CI log
    monkeypatch.setattr(sys, "stderr", logfile)
    save_dataset(ds, tmp_path / "logged", format="yolo", progress=True)
    assert logfile.getvalue() == ""


@pytest.mark.parametrize("mode", ["hardlink", "symlink"])
def test_linked_images(raccoon_subset, tmp_path, mode):
    out = save_dataset(load_dataset(raccoon_subset), tmp_path / "out", format="yolo", image_mode=mode)
    placed = out / "images" / "raccoon-1.jpg"
    assert placed.is_symlink() is (mode == "symlink")
    assert placed.read_bytes() == (raccoon_subset / "images" / "raccoon-1.jpg").read_bytes()


def test_output_names_are_flat_and_clashes_are_renamed_deterministically():
    ims = [
        ImageAnnotation("images/train/a.jpg", 1, 1, split="train"),
        ImageAnnotation("images/val/a.jpg", 1, 1, split="val"),
        ImageAnnotation("JPEGImages/b.jpg", 1, 1),
        ImageAnnotation("sub/c.jpg", 1, 1),
    ]
    assert output_names(ims) == ["a.jpg", "a.jpg", "b.jpg", "c.jpg"]  # YOLO, COCO: images/<split>/<file>
    voc = output_plan(ims, per_split=False)  # VOC: one JPEGImages/ for every split
    assert voc.names == ["train_a.jpg", "val_a.jpg", "b.jpg", "c.jpg"]
    assert voc.renamed == [{"image": "images/train/a.jpg", "split": "train", "name": "train_a.jpg"},
                           {"image": "images/val/a.jpg", "split": "val", "name": "val_a.jpg"}]
    clash = [ImageAnnotation(p, 1, 1) for p in ("cam2/001.jpg", "cam1/001.jpg", "001.png", "cam1_001.jpg",
                                                "X.jpg", "x.JPG")]
    names = dict(zip((im.path for im in clash), output_names(clash)))
    assert names == {"cam2/001.jpg": "cam2_001.jpg", "cam1/001.jpg": "cam1_001_2.jpg", "001.png": "001.png",
                     "cam1_001.jpg": "cam1_001.jpg", "X.jpg": "X.jpg", "x.JPG": "x_2.JPG"}
    assert dict(zip((im.path for im in clash[::-1]), output_names(clash[::-1]))) == names  # order-free
    with pytest.raises(InputError, match=r"evil\.xml: path: path would escape the output folder"):
        output_names([ImageAnnotation("../x.jpg", 1, 1, source="evil.xml")])


# ---------------------------------------------------------------------------------------------- round trips
def _crafted(root: Path, n_images: int, split: bool) -> Dataset:
    rng = np.random.default_rng(0)
    images = []
    for i in range(n_images):
        w, h = int(rng.integers(20, 300)), int(rng.integers(20, 300))
        touch_image(root / f"im{i}.jpg", (w, h))
        objs = []
        for k in range(int(rng.integers(0, 4))):
            x1, y1 = int(rng.integers(1, w // 2)), int(rng.integers(1, h // 2))
            vx = [x1, y1, int(rng.integers(x1, w + 1)), int(rng.integers(y1, h + 1))]
            objs.append(
                ObjectAnnotation(
                    ["door", "sign"][k % 2],
                    Box.from_array(voc_to_xyxy(vx)),
                    difficult=bool(k % 2),
                    truncated=k == 2,
                )
            )
        images.append(
            ImageAnnotation(f"im{i}.jpg", w, h, objs, split=("train", "val")[i % 2] if split else None)
        )
    return Dataset(root, images, ["sign", "door", "unused"])


def _key(ds: Dataset, flags: bool) -> list:
    def obj(o):
        vx = tuple(round(v) for v in xyxy_to_voc(o.box.to_array()))
        return (o.class_name, vx, (o.difficult, o.truncated, o.occluded) if flags else None)

    return sorted(
        (Path(im.path).name, im.width, im.height, im.split, tuple(obj(o) for o in im.objects)) for im in ds
    )


@pytest.mark.parametrize("n_images", [0, 1, 6])
@pytest.mark.parametrize(
    "chain",
    [
        ("voc",),
        ("yolo",),
        ("coco",),
        ("voc", "yolo", "voc"),
        ("coco", "voc", "coco"),
        ("yolo", "coco", "yolo"),
    ],
)
def test_round_trips(tmp_path, n_images, chain, loads_in_ultralytics):
    ds = _crafted(tmp_path / "src", n_images, split=n_images > 1)
    current = ds
    for k, fmt in enumerate(chain):
        written = save_dataset(current, tmp_path / f"step{k}", format=fmt)
        if fmt == "yolo" and n_images:  # Ultralytics finds every image and label of what we write
            loads_in_ultralytics(written, current)
        current = load_dataset(written, format=fmt)
    flags = "yolo" not in chain  # YOLO cannot hold the flags
    assert _key(current, flags) == _key(ds, flags)
    assert current.classes == ds.classes  # order and unused classes kept by every format
    assert len(current) == n_images


def test_voc_yolo_voc_gives_the_same_integers_on_real_data(bccd_subset, tmp_path):
    ds = load_dataset(bccd_subset)
    back = load_dataset(
        save_dataset(
            load_dataset(save_dataset(ds, tmp_path / "y", format="yolo")), tmp_path / "v", format="voc"
        )
    )
    for name in sorted(p.name for p in (bccd_subset / "Annotations").iterdir()):
        boxes = [
            line
            for line in (bccd_subset / "Annotations" / name).read_text().splitlines()
            if "min>" in line or "max>" in line
        ]
        again = [
            line
            for line in (tmp_path / "v" / "Annotations" / name).read_text().splitlines()
            if "min>" in line or "max>" in line
        ]
        assert [b.strip() for b in boxes] == [a.strip() for a in again]
    assert {im.stem: im.split for im in back} == {im.stem: im.split for im in ds}


SETTINGS = settings(
    deadline=None,
    max_examples=200,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


@st.composite
def voc_boxes(draw):
    w, h = draw(st.integers(1, 20000)), draw(st.integers(1, 20000))
    x1, y1 = draw(st.integers(1, w)), draw(st.integers(1, h))
    return w, h, (x1, y1, draw(st.integers(x1, w)), draw(st.integers(y1, h)))


@SETTINGS
@given(voc_boxes())
def test_property_voc_through_yolo_text_gives_the_same_integers(case):
    w, h, vx = case
    cxcywh = xyxy_to_yolo(voc_to_xyxy(vx), w, h)
    text = [float(f"{v:.6f}") for v in cxcywh]  # what the YOLO file holds
    back = xyxy_to_voc(yolo_to_xyxy(text, w, h))
    assert [format_voc_coordinate(v, w, h) for v in back] == [str(v) for v in vx]


finite = st.floats(0, 5000, allow_nan=False, allow_infinity=False)


@SETTINGS
@given(st.lists(finite, min_size=4, max_size=4))
def test_property_coco_bbox_floats_survive(bbox):
    from workbench.core.boxes import coco_to_xyxy

    obj = ObjectAnnotation("a", Box.from_array(coco_to_xyxy(bbox)), attributes={"coco_bbox": bbox})
    assert coco_annotation(obj, 1, 0, 0)["bbox"] == bbox


@SETTINGS
@given(st.lists(st.integers(0, 10**6), min_size=4, max_size=4), st.integers(1, 8000), st.integers(1, 8000))
def test_property_yolo_text_survives(micro, w, h):
    text = [f"{m / 1e6:.6f}" for m in micro]
    xyxy = yolo_to_xyxy([float(t) for t in text], w, h)
    assert [f"{v:.6f}" for v in xyxy_to_yolo(xyxy, w, h)] == text


# ---------------------------------------------------------------------------------------------- merging
def test_merge_maps_classes_by_name_and_says_so(tmp_path):
    a = Dataset(
        tmp_path / "a",
        [ImageAnnotation("x.jpg", 4, 4, [ObjectAnnotation("door", Box(0, 0, 1, 1))])],
        ["sign", "door"],
    )
    b = Dataset(
        tmp_path / "b",
        [ImageAnnotation("x.jpg", 4, 4, [ObjectAnnotation("door", Box(0, 0, 1, 1))])],
        ["door", "sofa", "sign"],
    )
    merged, messages = merge_datasets(a, b)
    assert merged.classes == ("sign", "door", "sofa")
    assert [im.path for im in merged] == ["a/x.jpg", "b/x.jpg"] and merged.root == tmp_path.resolve()
    assert messages == [
        f"dataset 2 ({tmp_path / 'b'}) adds classes ['sofa']",
        f"dataset 2 ({tmp_path / 'b'}): class ids remapped by name: 'door' 0 -> 1, 'sofa' 1 -> 2, "
        "'sign' 2 -> 0",
    ]
    same, none = merge_datasets(a, Dataset(tmp_path / "c", [], ["sign", "door"]))
    assert none == [] and same.classes == a.classes
    with pytest.raises(InputError, match=r"path: the same image is in datasets 1 and 2. Got 'x.jpg'"):
        merge_datasets(a, a)
    with pytest.raises(InputError, match="merge_datasets needs at least one dataset"):
        merge_datasets()


def test_merged_dataset_saves(tmp_path, raccoon_subset, bccd_subset):
    merged, messages = merge_datasets(load_dataset(raccoon_subset), load_dataset(bccd_subset))
    assert messages and merged.classes[0] == "raccoon"
    out = save_dataset(
        merged.with_images([replace_split(im) for im in merged]), tmp_path / "m", format="coco"
    )
    doc = json.loads((out / "annotations" / "instances.json").read_text())
    assert len(doc["images"]) == 20 and len(doc["categories"]) == 4


def replace_split(im: ImageAnnotation) -> ImageAnnotation:
    from dataclasses import replace

    return replace(im, split=None)
