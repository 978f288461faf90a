"""Evaluation metrics on crafted detections, reports, prediction outputs and the val/predict commands."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from defusedxml import ElementTree as DET
from test_train import RECT_CLASSES, make_rect_dataset, tiny_settings

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.detection import Detections
from workbench.core.detection.decode import DecodeSettings
from workbench.core.detection.metrics import evaluate_detections, match_detections
from workbench.training.evaluate import format_table, write_report


def _dataset(tmp_path: Path) -> Dataset:
    o = ObjectAnnotation
    images = (
        ImageAnnotation(
            "a.png", 200, 100, (o("sign", Box(10, 10, 50, 60)), o("shelf", Box(100, 20, 180, 90)))
        ),
        ImageAnnotation(
            "b.png",
            200,
            100,
            (o("sign", Box(20, 30, 40, 80)), o("sofa", Box(120, 10, 150, 40), difficult=True)),
        ),
        ImageAnnotation("c.png", 200, 100, ()),
    )
    return Dataset(tmp_path, images, ("sign", "shelf", "sofa"))


def _perfect(ds: Dataset) -> list[Detections]:
    return [
        Detections(
            [ob.box.to_array() for ob in im.objects if not ob.difficult],
            [0.9] * sum(not ob.difficult for ob in im.objects),
            [ds.class_id(ob.class_name) for ob in im.objects if not ob.difficult],
        )
        for im in ds.images
    ]


def test_perfect_detections_score_one(tmp_path):
    ds = _dataset(tmp_path)
    m = evaluate_detections(ds, _perfect(ds))
    s = m["summary"]
    assert s["map50"] == pytest.approx(1.0) and s["map50_95"] == pytest.approx(1.0)
    assert (s["precision"], s["recall"], s["fp"], s["fn"], s["instances"]) == (1.0, 1.0, 0, 0, 3)
    assert s["height_err_px_median"] == 0.0 and s["center_err_px_p90"] == 0.0 and s["iou_median"] == 1.0
    by = {r["class_name"]: r for r in m["per_class"]}
    assert by["sign"]["ap50"] == pytest.approx(1.0) and by["sign"]["instances"] == 2
    assert np.isnan(by["sofa"]["ap50"])  # only a difficult box: no AP, no penalty
    assert m["confusion"]["matrix"][0][0] == 2 and m["confusion"]["matrix"][1][1] == 1


def test_box_errors_false_positives_and_confusion(tmp_path):
    ds = _dataset(tmp_path)
    dets = [
        # sign 10 % taller (height 50 -> 55, the bottom edge moves 5 px); shelf labelled as sign
        Detections([[10, 10, 50, 65], [100, 20, 180, 90]], [0.9, 0.8], [0, 0]),
        # sign exact; a detection on the difficult sofa (ignored); a false positive far away
        Detections([[20, 30, 40, 80], [120, 10, 150, 40], [0, 0, 5, 5]], [0.9, 0.7, 0.6], [0, 2, 1]),
        Detections([[0, 0, 10, 10]], [0.1], [0]),  # below conf: counts for mAP only
    ]
    m = evaluate_detections(ds, dets, conf=0.25)
    s = m["summary"]
    assert (s["tp"], s["fp"], s["fn"]) == (2, 2, 1)
    assert s["fp_per_image"] == pytest.approx(2 / 3)
    assert s["height_err_pct_median"] == pytest.approx(5.0)  # median of 10 % and 0 %
    assert s["height_bias_pct"] == pytest.approx(5.0) and s["height_err_px_p90"] == pytest.approx(4.5)
    rows = {r["image"]: r for r in m["box_rows"]}
    assert rows["a.png"]["height_err_px"] == pytest.approx(5.0) and rows["a.png"]["width_err_px"] == 0.0
    assert rows["a.png"]["center_err_px"] == pytest.approx(2.5)
    cm = np.array(m["confusion"]["matrix"])
    assert cm[1, 0] == 1  # a shelf predicted as a sign
    assert cm[3, 1] == 1  # a background box predicted as shelf
    assert s["map50"] < 1.0
    table = format_table(m)
    assert "sign" in table and "false positives per image 0.667" in table


def test_matching_is_one_to_one_by_score():
    gt = np.array([[0, 0, 10, 10]], float)
    det = Detections([[0, 0, 10, 10], [0, 0, 10, 11]], [0.5, 0.9], [0, 0])
    pairs, ignored = match_detections(gt, np.array([0]), np.array([False]), det, 0.5)
    assert pairs == [(1, 0)] and not ignored.any()


def test_no_detections_and_length_check(tmp_path):
    ds = _dataset(tmp_path)
    m = evaluate_detections(ds, [Detections()] * 3)
    assert m["summary"]["map50"] == 0.0 and m["summary"]["recall"] == 0.0
    assert np.isnan(m["summary"]["height_err_pct_median"])
    with pytest.raises(ValueError, match=r"one entry per image \(3\). Got 1 instead."):
        evaluate_detections(ds, [Detections()])


def test_report_files(tmp_path):
    ds = _dataset(tmp_path)
    paths = write_report(evaluate_detections(ds, _perfect(ds)), tmp_path / "rep")
    data = json.loads(paths["json"].read_text())
    assert data["summary"]["map50"] == pytest.approx(1.0)
    assert data["per_class"][2]["ap50"] is None  # NaN written as null
    assert paths["pr_curve"].stat().st_size > 1000
    assert paths["per_class"].read_text().startswith("class_name,instances,ap50")
    assert len(paths["box_errors"].read_text().splitlines()) == 4


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny trained checkpoint and a YOLO copy of its data on disk."""
    from workbench.datasets.io import save_dataset
    from workbench.training.train import train

    root = tmp_path_factory.mktemp("evalrun")
    train_ds = make_rect_dataset(root / "imgs", 8, seed=4, split="train")
    val_ds = make_rect_dataset(root / "imgs", 4, seed=5, split="val")
    result = train(tiny_settings(root / "run", epochs=1), dataset=train_ds, val_dataset=val_ds)
    data = save_dataset(train_ds.with_images(train_ds.images + val_ds.images), root / "yolo", format="yolo")
    return Path(result["best"]), data, root


@pytest.mark.slow
def test_torch_detector_matches_evaluate(trained):
    from workbench.training.checkpoint import load_checkpoint
    from workbench.training.evaluate import evaluate
    from workbench.training.predict import TorchDetector
    from workbench.training.settings import TrainSettings

    best, _, root = trained
    model, meta = load_checkpoint(best)
    ds = make_rect_dataset(root / "imgs", 4, seed=5)
    det = TorchDetector(model, meta["classes"], imgsz=meta["imgsz"], decoding=DecodeSettings(conf=0.001))
    m1 = evaluate_detections(ds, det.predict_dataset(ds))
    m2 = evaluate(model, ds, TrainSettings(imgsz=meta["imgsz"]))
    assert m1["summary"]["map50_95"] == m2["summary"]["map50_95"]
    stored = torch.load(best, weights_only=True)["metrics"]["val/map50_95"]
    assert stored == pytest.approx(m2["summary"]["map50_95"], abs=1e-9)


@pytest.mark.slow
def test_val_and_predict_commands(trained, tmp_path, capsys):
    from workbench.app.cli import main

    best, data, root = trained
    yaml_path = data / "data.yaml" if (data / "data.yaml").exists() else data
    assert main(["val", str(best), str(yaml_path), "--out", str(tmp_path / "val"), "--conf", "0.05"]) == 0
    printed = capsys.readouterr().out
    assert "AP50-95" in printed and "false positives per image" in printed
    report = json.loads((tmp_path / "val" / "metrics.json").read_text())
    assert report["summary"]["images"] == 4 and report["conf"] == 0.05
    assert (tmp_path / "val" / "pr_curve.png").is_file()

    images = root / "imgs"
    assert (
        main(
            [
                "predict",
                str(best),
                str(images),
                "--out",
                str(tmp_path / "pred"),
                "--conf",
                "0.01",
                "--decode",
                "unique",
            ]
        )
        == 0
    )
    listing = json.loads((tmp_path / "pred" / "predictions.json").read_text())
    assert len(listing) == 12
    first = listing[0]
    assert set(first) == {"path", "width", "height", "detections"}
    assert (first["width"], first["height"]) == (96, 72)
    for entry in listing:
        names = [d["class_name"] for d in entry["detections"]]
        assert len(names) == len(set(names))  # unique decoding: one per class at most
        for d in entry["detections"]:
            assert d["class_name"] == RECT_CLASSES[d["class_id"]] and 0 <= d["score"] <= 1
            x1, y1, x2, y2 = d["box"]
            assert 0 <= x1 <= x2 <= 96 and 0 <= y1 <= y2 <= 72
    stem = Path(first["path"]).stem
    xml = DET.parse(tmp_path / "pred" / "voc" / f"{stem}.xml").getroot()
    assert len(xml.findall("object")) == len(first["detections"])
    rows = (tmp_path / "pred" / "yolo" / f"{stem}.txt").read_text().splitlines()
    assert len(rows) == len(first["detections"])
    assert (tmp_path / "pred" / "yolo" / "classes.txt").read_text().split() == list(RECT_CLASSES)
    assert (tmp_path / "pred" / "images" / f"{stem}.jpg").is_file()


def test_commands_report_bad_inputs(trained, tmp_path, capsys):
    from workbench.app.cli import main

    best, _, _ = trained
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    assert main(["predict", str(junk), str(tmp_path / "junk.pt"), "--out", str(tmp_path / "p")]) == 2
    assert "not a readable checkpoint" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["predict", str(best), str(empty), "--out", str(tmp_path / "p")]) == 2
    assert "no images found" in capsys.readouterr().err
