"""compute_stats numbers, the written tables and plots, and the ``lwb stats`` / ``lwb split`` commands."""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import defusedxml.ElementTree as ET
import pandas as pd
import pytest
import yaml

from workbench.app.cli import main
from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.datasets import dedup
from workbench.datasets.cli import stats as cli_stats
from workbench.datasets.io import load_dataset
from workbench.datasets.stats import compute_stats, format_table, write_stats


def _obj(name: str, x1: float, y1: float, x2: float, y2: float) -> ObjectAnnotation:
    return ObjectAnnotation(name, Box(x1, y1, x2, y2))


@pytest.fixture()
def tiny() -> Dataset:
    images = [
        ImageAnnotation("a.jpg", 100, 50, [_obj("cat", 0, 0, 10, 20), _obj("dog", 10, 10, 40, 20)],
                        split="train"),
        ImageAnnotation("b.jpg", 200, 100, [_obj("cat", 5, 5, 25, 5), _obj("cat", 0, 0, 40, 10)],
                        split="val"),
        ImageAnnotation("c.jpg", 200, 100, [], split="val"),
        ImageAnnotation("d.jpg", 80, 40, [_obj("fox", 0, 0, 8, 4)], split="train"),
    ]
    return Dataset("/data", images, ["dog", "cat", "bird"])


def test_per_class_numbers_exact(tiny: Dataset) -> None:
    stats = compute_stats(tiny)
    assert stats.classes == ("dog", "cat", "bird", "fox")  # list order, then unlisted classes as met
    all_ = stats.class_table("all")
    assert all_.index.tolist() == ["dog", "cat", "bird", "fox"]
    assert all_["instances"].tolist() == [1, 3, 0, 1]
    assert all_["images"].tolist() == [1, 2, 0, 1]
    cat = all_.loc["cat"]
    widths = (cat["width_min"], cat["width_max"], cat["width_median"], cat["width_mean"])
    assert widths == (10, 40, 20, 70 / 3)
    assert (cat["height_min"], cat["height_max"]) == (0, 20)
    assert (cat["area_min"], cat["area_max"], cat["area_mean"]) == (0, 400, 200)
    assert cat["rel_area_max"] == pytest.approx(200 / 5000)  # 10 x 20 in 100 x 50
    assert cat["rel_width_max"] == pytest.approx(0.2) and cat["rel_height_max"] == pytest.approx(0.4)
    assert (cat["aspect_min"], cat["aspect_max"]) == (0.5, 4.0)  # the zero-height box has no aspect
    assert all_.loc["dog", "aspect_median"] == 3.0 and all_.loc["fox", "rel_area_mean"] == pytest.approx(0.01)
    assert math.isnan(all_.loc["bird", "width_mean"])
    val = stats.class_table("val")
    assert val["instances"].tolist() == [0, 2, 0, 0] and val.loc["cat", "height_median"] == 5.0


def test_per_split_and_boxes_tables(tiny: Dataset) -> None:
    stats = compute_stats(tiny)
    assert stats.per_split.to_dict("records") == [
        {"split": "all", "images": 4, "empty_images": 1, "instances": 5, "classes_present": 3},
        {"split": "train", "images": 2, "empty_images": 0, "instances": 3, "classes_present": 3},
        {"split": "val", "images": 2, "empty_images": 1, "instances": 2, "classes_present": 1},
    ]
    assert stats.boxes["width"].tolist() == [10, 30, 20, 40, 8]
    assert stats.boxes["area"].tolist() == [200, 300, 0, 400, 32]
    assert stats.images["empty"].tolist() == [False, False, True, False]
    assert stats.per_class["split"].unique().tolist() == ["all", "train", "val"]


def test_unassigned_images_and_no_splits() -> None:
    images = [ImageAnnotation("a.jpg", 10, 10, [_obj("x", 0, 0, 5, 5)], split="train"),
              ImageAnnotation("b.jpg", 10, 10, [_obj("x", 0, 0, 5, 5)])]
    stats = compute_stats(Dataset("/d", images, ["x"]))
    assert stats.splits == ("all", "train", "unassigned")
    unsplit = compute_stats(Dataset("/d", [im.with_objects(im.objects) for im in images[1:]], ["x"]))
    assert unsplit.splits == ("all",) and unsplit.per_class["split"].tolist() == ["all"]


def test_empty_dataset_stats_and_files(tmp_path: Path) -> None:
    stats = compute_stats(Dataset("/d", [], []))
    assert stats.per_split.to_dict("records") == [
        {"split": "all", "images": 0, "empty_images": 0, "instances": 0, "classes_present": 0}
    ]
    assert stats.per_class.empty and stats.boxes.empty
    assert "classes_present" in format_table(stats)
    written = write_stats(stats, tmp_path)
    assert all(p.is_file() and p.stat().st_size > 0 for p in written)
    no_boxes = compute_stats(Dataset("/d", [ImageAnnotation("e.jpg", 5, 5)], ["a"]))
    assert no_boxes.per_split.loc[0, "empty_images"] == 1
    assert no_boxes.class_table().loc["a", "instances"] == 0
    write_stats(no_boxes, tmp_path / "nb")


@pytest.mark.slow
def test_write_stats_files(tiny: Dataset, tmp_path: Path) -> None:
    stats = compute_stats(tiny, near_duplicates=[["a.jpg", "b.jpg"]])
    names = {p.name for p in write_stats(stats, tmp_path)}
    assert names == {"per_class.csv", "per_split.csv", "boxes.csv", "images.csv", "near_duplicates.csv",
                     "stats.json", "hist_width.png", "hist_height.png", "hist_area.png", "hist_aspect.png"}
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names)  # no temporary file left
    for png in tmp_path.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    per_class = pd.read_csv(tmp_path / "per_class.csv")
    pd.testing.assert_frame_equal(per_class, stats.per_class, check_dtype=False)
    report = json.loads((tmp_path / "stats.json").read_text())
    assert report["near_duplicates"] == [["a.jpg", "b.jpg"]]
    bird = next(r for r in report["per_class"] if r["split"] == "all" and r["class"] == "bird")
    assert bird["instances"] == 0 and bird["width_mean"] is None  # NaN becomes null
    assert pd.read_csv(tmp_path / "near_duplicates.csv").to_dict("list") == {
        "cluster": [0, 0], "image": ["a.jpg", "b.jpg"], "split": ["train", "val"]}
    assert report["near_duplicates_across_splits"] == [["a.jpg", "b.jpg"]]
    write_stats(compute_stats(tiny), tmp_path)  # again without hashing: the old clusters must go
    assert not (tmp_path / "near_duplicates.csv").exists()


def test_straddling_clusters(tiny: Dataset) -> None:
    stats = compute_stats(tiny, near_duplicates=[["a.jpg", "d.jpg"], ["b.jpg", "c.jpg"], ["a.jpg", "c.jpg"]])
    assert stats.straddling() == [["a.jpg", "c.jpg"]]
    assert compute_stats(tiny).straddling() == []


def _voc_objects(folder: Path) -> dict[str, list[tuple[str, int, int]]]:
    """Per annotation file: (name, width, height) of every object, read here with defusedxml."""
    out = {}
    for xml in sorted(folder.glob("*.xml")):
        root = ET.parse(xml).getroot()
        objs = []
        for o in root.iter("object"):
            b = o.find("bndbox")
            x1, y1, x2, y2 = (int(float(b.find(k).text)) for k in ("xmin", "ymin", "xmax", "ymax"))
            objs.append((o.find("name").text, x2 - x1 + 1, y2 - y1 + 1))  # VOC indices are inclusive
        out[xml.stem] = objs
    return out


def _check_against_xml(src: Path, ann: Path) -> None:
    ds = load_dataset(src)
    stats = compute_stats(ds)
    objs = _voc_objects(ann)
    names = Counter(name for v in objs.values() for name, _, _ in v)
    table = stats.class_table()
    assert table["instances"].to_dict() == dict(names)
    holding = {c: sum(any(n == c for n, _, _ in v) for v in objs.values()) for c in names}
    assert table["images"].to_dict() == holding
    assert stats.per_split.loc[0, "images"] == len(objs)
    assert stats.per_split.loc[0, "empty_images"] == sum(not v for v in objs.values())
    widths = sorted(w for v in objs.values() for _, w, _ in v)
    heights = sorted(h for v in objs.values() for _, _, h in v)
    assert sorted(stats.boxes["width"]) == widths and sorted(stats.boxes["height"]) == heights


def test_bccd_subset_matches_xml(bccd_subset: Path) -> None:
    _check_against_xml(bccd_subset, bccd_subset / "Annotations")
    stats = compute_stats(load_dataset(bccd_subset))
    # the subset's two "zero-area" boxes (xmin == xmax in VOC's inclusive indices) cover one pixel
    assert (stats.boxes["area"] == 1).sum() == 2 and stats.boxes["area"].min() == 1
    sets = bccd_subset / "ImageSets" / "Main"
    lists = {s: (sets / f"{s}.txt").read_text().split() for s in ("train", "val", "test")}
    per_split = stats.per_split.set_index("split")["images"]
    assert {s: per_split[s] for s in lists} == {s: len(v) for s, v in lists.items()}


def test_raccoon_subset_matches_xml(raccoon_subset: Path) -> None:
    _check_against_xml(raccoon_subset, raccoon_subset / "annotations")
    assert compute_stats(load_dataset(raccoon_subset)).splits == ("all",)


@pytest.mark.realdata
def test_full_sets_match_xml(realdata: Path) -> None:
    _check_against_xml(realdata / "bccd" / "BCCD", realdata / "bccd" / "BCCD" / "Annotations")
    _check_against_xml(realdata / "raccoon", realdata / "raccoon" / "annotations")
    stats = compute_stats(load_dataset(realdata / "raccoon"))
    assert (stats.per_split.loc[0, "images"], stats.per_split.loc[0, "instances"]) == (200, 217)


def test_cli_default_distance_is_dedups() -> None:
    assert cli_stats.DEFAULT_MAX_DISTANCE == dedup.DEFAULT_MAX_DISTANCE


@pytest.mark.slow
def test_lwb_stats_prints_and_writes(bccd_subset: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture) -> None:
    assert main(["stats", str(bccd_subset), "--out", str(tmp_path / "st"), "-q"]) == 0
    text = capsys.readouterr().out
    assert "10 images, 170 objects, 3 classes" in text and "Platelets" in text
    assert "near-duplicates (pHash within 10 bits): 0 clusters" in text
    assert (tmp_path / "st" / "hist_aspect.png").is_file()
    per_split = pd.read_csv(tmp_path / "st" / "per_split.csv")
    assert per_split["split"].tolist() == ["all", "train", "val", "test"]


def test_lwb_stats_reports_duplicates_and_unreadable(tmp_path: Path, raccoon_subset: Path,
                                                     capsys: pytest.CaptureFixture) -> None:
    src = tmp_path / "side"
    src.mkdir()
    for stem in ("raccoon-1", "raccoon-10"):
        (src / f"{stem}.jpg").write_bytes((raccoon_subset / "images" / f"{stem}.jpg").read_bytes())
        (src / f"{stem}.xml").write_text((raccoon_subset / "annotations" / f"{stem}.xml").read_text())
    (src / "copy.jpg").write_bytes((src / "raccoon-1.jpg").read_bytes())
    (src / "copy.xml").write_text((src / "raccoon-1.xml").read_text().replace("raccoon-1.jpg", "copy.jpg"))
    assert main(["stats", str(src), "--layout", "side-by-side", "-q"]) == 0
    text = capsys.readouterr().out
    assert "1 clusters, 2 images" in text and "copy.jpg  raccoon-1.jpg" in text


def test_lwb_split_writes_lists(raccoon_subset: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "split"
    assert main(["split", str(raccoon_subset), str(out), "--val", "0.2", "--test", "0.1", "--seed", "4",
                 "--group", "folder", "-q"]) == 0
    text = capsys.readouterr().out
    assert "raccoon" in text and "grouped by 'folder'" in text
    assert "warning: val holds 0.0% of the images, not 20%: the 1 groups" in text  # not met silently
    assert "warning: test holds 0.0% of the images, not 10%" in text
    data = yaml.safe_load((out / "data.yaml").read_text())
    assert data["names"] == {0: "raccoon"} and data["test"] == "test.txt"
    # one folder (images/) is one group: everything lands in train
    train = (out / "train.txt").read_text().splitlines()
    assert len(train) == 10 and all(Path(p).is_absolute() and Path(p).is_file() for p in train)
    again = tmp_path / "again"
    assert main(["split", str(raccoon_subset), str(again), "--val", "0.3", "-q"]) == 0
    listed = {s: (again / f"{s}.txt").read_text().splitlines() for s in ("train", "val")}
    assert (len(listed["train"]), len(listed["val"])) == (7, 3)
    summary = pd.read_csv(again / "split_summary.csv")
    assert summary.to_dict("records")[0] == {"class": "(all)", "images_train": 7, "images_val": 3,
                                             "instances_train": 7, "instances_val": 3}
    # the lists load back as a dataset with those splits, and the source is untouched
    back = load_dataset(again / "data.yaml")
    assert Counter(im.split for im in back.images) == {"train": 7, "val": 3}


def test_lwb_split_errors(raccoon_subset: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["split", str(raccoon_subset), str(raccoon_subset / "out"), "--no-dedup"]) == 2
    assert "OUT: output lies inside the input folder SRC" in capsys.readouterr().err
    assert main(["split", str(raccoon_subset), str(tmp_path / "o"), "--val", "1.5", "--no-dedup"]) == 2
    assert "val must be a fraction in [0, 1). Got 1.5 instead." in capsys.readouterr().err
    assert not (raccoon_subset / "out").exists()
