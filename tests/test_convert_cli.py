"""``lwb convert``: the command end to end, its summary and its errors."""

from __future__ import annotations

import json

import pytest
import yaml
from PIL import Image

from workbench.app.cli import main


def test_convert_voc_to_yolo_prints_a_summary(bccd_subset, tmp_path, capsys):
    # bccd has two zero-area boxes, which lwb validate calls fatal: --fix drops them, and says so
    assert main(["convert", str(bccd_subset), "--to", "yolo", str(tmp_path / "y"), "--fix"]) == 0
    out = capsys.readouterr().out
    assert "read voc-devkit (voc)" in out
    assert "wrote yolo to" in out and "10 images, 168 objects, 3 classes (WBC, RBC, Platelets)" in out
    assert "--fix: 2 changes (dropped box_zero_area 2)" in out
    assert "splits: train 3, val 4, test 3" in out  # train, val, test: not the lists' file order
    assert "objects lose their difficult/truncated/occluded flags (YOLO has none)" in out
    cfg = yaml.safe_load((tmp_path / "y" / "data.yaml").read_text())
    assert cfg["names"] == {0: "WBC", 1: "RBC", 2: "Platelets"} and cfg["test"] == "images/test"


def test_convert_chain_with_links_and_classes(raccoon_subset, tmp_path, capsys):
    assert (
        main(
            [
                "convert",
                str(raccoon_subset),
                "--to",
                "coco",
                str(tmp_path / "c"),
                "--link",
                "symlink",
                "--classes",
                "raccoon,unused",
            ]
        )
        == 0
    )
    doc = json.loads((tmp_path / "c" / "annotations" / "instances.json").read_text())
    assert [c["name"] for c in doc["categories"]] == ["raccoon", "unused"]
    assert (tmp_path / "c" / "images" / "raccoon-1.jpg").is_symlink()
    assert (
        main(
            [
                "convert",
                str(tmp_path / "c" / "annotations" / "instances.json"),
                "--to",
                "voc",
                str(tmp_path / "v"),
                "--out-layout",
                "side-by-side",
            ]
        )
        == 0
    )
    assert (tmp_path / "v" / "raccoon-1.xml").is_file() and (tmp_path / "v" / "raccoon-1.jpg").is_file()
    assert "10 images, 10 objects, 2 classes (raccoon, unused)" in capsys.readouterr().out


def test_summary_counts_polygons(tmp_path, capsys):
    src = tmp_path / "src"
    (src / "images").mkdir(parents=True)
    (src / "labels").mkdir()
    Image.new("RGB", (10, 10)).save(src / "images" / "a.jpg")
    (src / "labels" / "a.txt").write_text("0 0.1 0.1 0.5 0.1 0.5 0.5\n")
    (src / "classes.txt").write_text("shelf\n")
    assert main(["convert", str(src), "--format", "yolo", "--to", "voc", str(tmp_path / "out")]) == 0
    assert "1 polygon rows converted to their bounding box" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["{src}", "--to", "voc", "{src}"], "OUT: output is the input SRC (inputs are never modified)"),
        (["{tmp}/nope", "--to", "voc", "{tmp}/o"], "nope: dataset path does not exist"),
        (["{src}", "--format", "coco", "--to", "voc", "{tmp}/o"], "no format 'coco' dataset found"),
    ],
)
def test_convert_errors_exit_2(raccoon_subset, tmp_path, capsys, args, message):
    argv = [a.format(src=raccoon_subset, tmp=tmp_path) for a in args]
    assert main(["convert", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lwb convert: error: ") and message in err


def test_convert_refuses_a_non_empty_out_unless_overwrite(raccoon_subset, bccd_subset, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["convert", str(bccd_subset), "--to", "yolo", str(out), "-q", "--skip-invalid"]) == 0
    assert main(["convert", str(raccoon_subset), "--to", "yolo", str(out), "-q"]) == 2
    assert "o: output folder is not empty: files of an earlier run would mix" in capsys.readouterr().err
    assert main(["convert", str(raccoon_subset), "--to", "yolo", str(out), "-q", "--overwrite"]) == 0
    assert sorted(p.name for p in (out / "images").iterdir()) == sorted(
        p.name for p in (raccoon_subset / "images").iterdir()
    )  # no train/ val/ test/ folders of the bccd tree are left
    assert main(["convert", str(raccoon_subset), "--to", "voc", str(raccoon_subset / "v")]) == 2
    assert "OUT: output lies inside the input folder SRC" in capsys.readouterr().err
    assert not (raccoon_subset / "v").exists()


def test_convert_merge_maps_classes_by_name_and_says_so(raccoon_subset, bccd_subset, tmp_path, capsys):
    coco = tmp_path / "c"
    assert main(["convert", str(bccd_subset), "--to", "coco", str(coco), "-q",
                 "--classes", "Platelets,RBC,WBC", "--fix"]) == 0  # bccd's two zero-area boxes dropped
    capsys.readouterr()
    out = tmp_path / "merged"
    assert main(["convert", str(bccd_subset), "--merge", str(coco), "--to", "coco", str(out), "-q",
                 "--fix"]) == 0
    text = capsys.readouterr().out
    assert "merged: dataset 2 (" in text and "class ids remapped by name: 'Platelets' 0 -> 2" in text
    assert "wrote coco to" in text and "20 images, 336 objects, 3 classes (WBC, RBC, Platelets)" in text
    assert main(["convert", str(raccoon_subset), "--merge", str(bccd_subset), "--to", "yolo",
                 str(tmp_path / "y"), "-q", "--fix"]) == 2  # raccoon has no splits, bccd has
    assert "images have no split while others do" in capsys.readouterr().err


def test_convert_requires_a_target(raccoon_subset, tmp_path):
    with pytest.raises(SystemExit):
        main(["convert", str(raccoon_subset), str(tmp_path / "o")])
