"""Per-class score thresholds: the fit at a target precision, the record, and where it travels
(best.pt at the end of lwb train, lwb val --fit-thresholds, the ONNX metadata, the detectors'
defaults, the particle filter's clutter term)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.detection import Detections
from workbench.core.detection.decode import CONF, select_detections
from workbench.core.detection.thresholds import (
    CLUTTER_RANGE,
    ClassThresholds,
    check_record,
    class_threshold,
    clutter_from_model,
    fit_thresholds,
    operating_conf,
)
from workbench.core.errors import InputError

# --- the fit on crafted detections -------------------------------------------------------------


def _dataset(n: int = 10) -> Dataset:
    """``n`` images, each with one "a" and one "b" box."""
    o = ObjectAnnotation
    images = tuple(
        ImageAnnotation(f"{i}.png", 200, 100, (o("a", Box(10, 10, 50, 60)), o("b", Box(100, 20, 180, 90))))
        for i in range(n)
    )
    return Dataset(Path("."), images, ("a", "b"))


def _detections(ds: Dataset, fp_scores: dict[int, list[float]], tp_scores: dict[int, list[float]]):
    """Per image: class a's true box at tp_scores[0][i], b's at tp_scores[1][i], and one false box of
    class c at fp_scores[c][i] (where given)."""
    out = []
    for i, _ in enumerate(ds.images):
        boxes, scores, cls = [], [], []
        for c, true_box in ((0, [10, 10, 50, 60]), (1, [100, 20, 180, 90])):
            boxes.append(true_box), scores.append(tp_scores[c][i]), cls.append(c)
            if i < len(fp_scores.get(c, [])):
                boxes.append([60, 60, 90, 95]), scores.append(fp_scores[c][i]), cls.append(c)
        out.append(Detections(boxes, scores, cls))
    return out


def test_fit_picks_each_class_its_own_threshold():
    ds = _dataset(10)
    tp = {0: [0.9] * 10, 1: [0.4] * 10}
    # class a: false boxes at 0.3 (below every true one); class b: false boxes at 0.6, above its true ones
    dets = _detections(ds, {0: [0.3] * 10, 1: [0.6]}, tp)
    rec = fit_thresholds(ds, dets, 0.9)
    a, b = rec.per_class["a"], rec.per_class["b"]
    assert 0.3 < a["conf"] < 0.9 and a["precision"] == 1.0 and a["recall"] == 1.0 and a["fitted"]
    # b: 10 true at 0.4 and one false at 0.6: precision 10/11 >= 0.9 keeps them all
    assert b["conf"] <= 0.4 and b["recall"] == 1.0 and b["fp_per_image"] == pytest.approx(0.1)
    assert rec.fp_per_image == pytest.approx(0.1) and rec.miss_rate == 0.0 and rec.tp_per_image == 2.0
    assert rec.images == 10 and rec.target_precision == 0.9


def test_fit_at_a_stricter_target_gives_up_recall():
    ds = _dataset(10)
    dets = _detections(ds, {1: [0.6]}, {0: [0.9] * 10, 1: [0.4] * 10})
    rec = fit_thresholds(ds, dets, 0.95)  # 10/11 < 0.95: only the false box's cut is left above ...
    b = rec.per_class["b"]
    assert not b["fitted"] and b["conf"] <= 0.4  # ... which is worse: the best precision is kept
    assert rec.describe().endswith("target not reached or no instances for 1 class(es)")


def test_fit_thresholds_are_measured_as_evaluate_measures():
    from workbench.core.detection.metrics import evaluate_detections

    ds = _dataset(12)
    rng = np.random.default_rng(0)
    dets = _detections(ds, {0: list(rng.uniform(0, 1, 12)), 1: list(rng.uniform(0, 1, 6))},
                       {0: list(rng.uniform(0.2, 1, 12)), 1: list(rng.uniform(0.2, 1, 12))})
    rec = fit_thresholds(ds, dets, 0.8)
    m = evaluate_detections(ds, dets, conf=rec.conf_for(ds.classes))
    assert m["summary"]["fp_per_image"] == pytest.approx(rec.fp_per_image)
    assert 1 - m["summary"]["recall"] == pytest.approx(rec.miss_rate)
    for row in m["per_class"]:
        assert row["precision"] == pytest.approx(rec.per_class[row["class_name"]]["precision"])


@pytest.mark.parametrize(
    ("scores", "true", "target", "expect"),
    [
        ([0.9, 0.8, 0.7], [True, True, True], 0.95, 0.7),  # every box true: the lowest score
        ([0.9, 0.8, 0.2], [True, True, False], 0.95, 0.5),  # halfway to the first false one
        ([0.9, 0.9, 0.5], [True, False, True], 0.95, 0.5),  # ties cut together: 1/2, then 2/3 at 0.5
        ([0.5, 0.4], [False, False], 0.95, CONF),  # no true box: the default
        ([0.03, 0.02], [True, True], 0.95, 0.05),  # never below the floor
    ],
)
def test_class_threshold_cases(scores, true, target, expect):
    conf, _ = class_threshold(np.array(scores), np.array(true), target)
    assert conf == pytest.approx(expect)


def test_class_without_instances_keeps_the_default():
    o = ObjectAnnotation
    ds = Dataset(Path("."), (ImageAnnotation("x.png", 50, 50, (o("a", Box(1, 1, 20, 20)),)),), ("a", "b"))
    rec = fit_thresholds(ds, [Detections([[1, 1, 20, 20]], [0.8], [0])], 0.95)
    assert rec.per_class["b"] == {"conf": CONF, "instances": 0, "precision": 0.0, "recall": 0.0,
                                  "fp_per_image": 0.0, "miss_rate": 0.0, "fitted": False}
    assert rec.conf_for(("b", "a", "unknown"))[[0, 2]].tolist() == [CONF, CONF]


def test_fit_refuses_bad_arguments():
    ds = _dataset(2)
    with pytest.raises(ValueError, match=r"target_precision must be in \(0, 1\]. Got 0 instead."):
        fit_thresholds(ds, [Detections(np.zeros((0, 4)), [], [])] * 2, 0)
    with pytest.raises(ValueError, match=r"detections must hold one entry per image \(2\). Got 0 instead."):
        fit_thresholds(ds, [], 0.9)


# --- the record ------------------------------------------------------------------------------


def _record() -> ClassThresholds:
    ds = _dataset(4)
    return fit_thresholds(ds, _detections(ds, {0: [0.3]}, {0: [0.9] * 4, 1: [0.8] * 4}), 0.95, source="x")


def test_record_round_trips_through_json():
    rec = _record()
    back = ClassThresholds.from_dict(json.loads(json.dumps(rec.to_dict())))
    assert back == rec


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(target_precision=2),
         r"thresholds.target_precision: must be a number in \[0, 1\]"),
        (lambda d: d.update(images=-1), r"thresholds.images: must be a non-negative integer"),
        (lambda d: d.update(per_class={}), r"thresholds.per_class: must be a non-empty JSON object"),
        (lambda d: d["per_class"]["a"].update(conf="high"),
         r"thresholds.per_class\['a'\].conf: must be a number in \[0, 1\]. Got 'high' instead."),
        (lambda d: d["per_class"]["a"].pop("fitted"), r"thresholds.per_class\['a'\]: must be a JSON object"),
        (lambda d: d["per_class"]["b"].update(fitted="yes"),
         r"per_class\['b'\].fitted: must be true or false"),
        (lambda d: d.update(fp_per_image=float("nan")), r"thresholds.fp_per_image: must be a number"),
    ],
)
def test_record_check_names_the_field(edit, message):
    d = _record().to_dict()
    edit(d)
    with pytest.raises(InputError, match=message):
        check_record(d, file="m.onnx")


def test_operating_conf_given_recorded_default():
    rec = _record()
    conf, per_class, why = operating_conf(0.3, rec, ("a", "b"))
    assert (conf, per_class, why) == (0.3, None, "conf 0.3 (given)")
    conf, per_class, why = operating_conf(None, rec, ("b", "a"))
    assert per_class.tolist() == [rec.per_class["b"]["conf"], rec.per_class["a"]["conf"]]
    assert conf == per_class.min() and why.endswith("recorded in the model")
    assert operating_conf(None, None, ("a",))[:2] == (CONF, None)


def test_select_detections_takes_per_class_thresholds():
    boxes = np.array([[0, 0, 10, 10], [50, 50, 60, 60]], dtype=float)
    scores = np.array([[0.5, 0.0], [0.0, 0.5]])
    for mode in ("nms", "unique"):
        det = select_detections(boxes, scores, conf=np.array([0.4, 0.6]), mode=mode, merge=False)
        assert det.class_ids.tolist() == [0]
    assert Detections(boxes, [0.5, 0.5], [0, 1]).above(np.array([0.6, 0.4])).class_ids.tolist() == [1]


def test_clutter_from_model():
    rec = _record()
    rec = ClassThresholds(0.95, 50, rec.per_class, fp_per_image=0.1, miss_rate=0.0, tp_per_image=2.0)
    c, why = clutter_from_model(rec)  # 5 false boxes against 100 true ones, each count plus one half
    assert c == pytest.approx(5.5 / 100.5) and "clutter 0.05473" in why
    assert clutter_from_model(rec.to_dict())[0] == pytest.approx(5.5 / 100.5)
    assert clutter_from_model(type("M", (), {"thresholds": rec.to_dict()})())[0] == pytest.approx(5.5 / 100.5)
    assert clutter_from_model(type("M", (), {"thresholds": None})()) == (
        None, "the model records no measured false-box rate")
    clean = ClassThresholds(0.95, 1000, rec.per_class, 0.0, 0.0, 20.0)  # none in 20,000 true boxes
    assert clutter_from_model(clean)[0] == CLUTTER_RANGE[0]
    assert clutter_from_model(ClassThresholds(0.95, 50, rec.per_class, 10.0, 1.0, 2.0))[0] == CLUTTER_RANGE[1]


@pytest.mark.parametrize(("images", "tp_per_image", "rate"), [(13, 2.154, False), (49, 2.0, False),
                                                               (50, 2.0, True), (200, 2.35, True)])
def test_a_split_of_few_true_boxes_measures_no_clutter(images, tp_per_image, rate):
    """Three false boxes against 28 true ones (a fine-tuning's 13 validation frames) are not a rate:
    the filter keeps its default."""
    rec = ClassThresholds(0.95, images, _record().per_class, 3 / images, 0.0, tp_per_image)
    c, why = clutter_from_model(rec)
    assert (c is not None) == rate
    if not rate:
        assert why == (f"the model's false boxes were measured against {images * tp_per_image:.0f} true ones "
                       f"on {images} validation images, fewer than the 100 a rate needs")


# --- where the record travels: best.pt, lwb val, lwb export, the detectors, lwb track --------------


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A tiny run trained with decode=unique (its best.pt holds fitted thresholds) and its data on disk."""
    from test_train import make_rect_dataset, tiny_settings

    from workbench.datasets.io import save_dataset
    from workbench.training.train import train

    root = tmp_path_factory.mktemp("thr")
    train_ds = make_rect_dataset(root / "imgs", 8, seed=4, split="train")
    val_ds = make_rect_dataset(root / "imgs", 4, seed=5, split="val")
    result = train(tiny_settings(root / "run", epochs=1, decode="unique", target_precision=0.9),
                   dataset=train_ds, val_dataset=val_ds)
    data = save_dataset(train_ds.with_images(train_ds.images + val_ds.images), root / "yolo", format="yolo")
    return Path(result["best"]), data, root


@pytest.mark.slow
def test_training_stores_thresholds_and_the_detectors_default_to_them(run, tmp_path, capsys):
    import torch

    from workbench.app.cli import main
    from workbench.export.loader import load_detector
    from workbench.export.metadata import model_clutter, read_metadata
    from workbench.export.runtime import OnnxDetector

    best, data, _ = run
    rec = ClassThresholds.from_dict(torch.load(best, weights_only=True)["thresholds"])
    assert rec.target_precision == 0.9 and rec.images == 4 and "validation split" in rec.source
    det = load_detector(best)
    assert det.decode == "unique" and det.class_conf.tolist() == rec.conf_for(det.classes).tolist()
    assert load_detector(best, conf=0.3).class_conf is None  # a conf given wins

    assert main(["val", str(best), str(data), "--out", str(tmp_path / "val"), "--no-plots"]) == 0
    printed = capsys.readouterr().out
    assert "decode unique; thresholds: per-class thresholds" in printed and "recorded in the model" in printed
    assert main(["val", str(best), str(data), "--out", str(tmp_path / "v2"), "--no-plots", "--conf", "0.2",
                 "--decode", "nms"]) == 0
    assert "decode nms; thresholds: conf 0.2 (given)" in capsys.readouterr().out

    onnx = tmp_path / "m.onnx"
    assert main(["export", str(best), "--out", str(onnx), "--no-parity"]) == 0
    assert "thresholds: per-class thresholds" in capsys.readouterr().out
    assert ClassThresholds.from_dict(read_metadata(onnx).thresholds) == rec
    runtime = OnnxDetector(onnx)
    assert runtime.decode == "unique" and runtime.class_conf.tolist() == det.class_conf.tolist()
    assert model_clutter(onnx) == clutter_from_model(rec)


def test_track_takes_the_clutter_from_the_model_unless_given(tmp_path, monkeypatch):
    import argparse

    import workbench.export.metadata as metadata
    from workbench.app.cli.track import _model_clutter

    (tmp_path / "m.onnx").write_bytes(b"x")
    monkeypatch.setattr(metadata, "model_clutter", lambda path: (0.05, "clutter 0.05 from the model"))
    args = argparse.Namespace(model=tmp_path / "m.onnx", conf=None)
    settings: dict = {}
    assert _model_clutter(args, settings) == ["particle filter: clutter 0.05 from the model"]
    assert settings == {"clutter": 0.05}
    given = {"clutter": 0.2}
    assert _model_clutter(args, given) == [] and given == {"clutter": 0.2}
    monkeypatch.setattr(metadata, "model_clutter", lambda path: (None, "the model records none"))
    settings = {}
    assert _model_clutter(args, settings) == ["particle filter: default clutter (the model records none)"]
    assert settings == {}
    monkeypatch.setattr(metadata, "model_clutter", lambda path: (0.05, "clutter 0.05 from the model"))
    assert _model_clutter(argparse.Namespace(model=tmp_path / "m.onnx", conf=0.3), settings) == [
        "particle filter: default clutter (--conf replaces the thresholds its false boxes were measured at)"]
    assert settings == {}


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["raw", "unique", "nms"])
def test_onnx_detector_applies_recorded_thresholds_per_class(tmp_path, variant):
    """Every variant (raw decoded in numpy, the graphs that select) keeps a class's boxes only from
    its own recorded threshold up; a conf given replaces them."""
    from test_export import IMGSZ, seeded_model
    from test_train import RECT_CLASSES

    from workbench.core.detection.decode import DecodeSettings
    from workbench.export.loader import store_thresholds
    from workbench.export.onnx_export import OnnxSettings, export_onnx
    from workbench.export.runtime import OnnxDetector

    kw = {} if variant == "raw" else dict(postprocess=True, decode=variant)
    plain = tmp_path / "plain.onnx"
    export_onnx(seeded_model(seed=2), plain, OnnxSettings(imgsz=IMGSZ, **kw), classes=RECT_CLASSES)
    images = [np.random.default_rng(i).integers(0, 255, (IMGSZ, IMGSZ, 3), dtype=np.uint8) for i in range(3)]
    everything = [d for det in OnnxDetector(plain, decoding=DecodeSettings(conf=0.001)).predict(images)
                  for d in det]
    scores = {c: sorted(d.score for d in everything if d.class_name == c) for c in RECT_CLASSES}
    conf = {c: float(np.median(s)) if s else 0.5 for c, s in scores.items()}
    rows = {c: {"conf": v, "instances": 1, "precision": 1.0, "recall": 1.0, "fp_per_image": 0.0,
                "miss_rate": 0.0, "fitted": True} for c, v in conf.items()}
    rec = ClassThresholds(0.95, 3, rows, 0.0, 0.0, 1.0)
    fitted = store_thresholds(plain, rec, tmp_path / "fitted.onnx")
    assert OnnxDetector(plain).class_conf is None  # the model given is left as it was
    det = OnnxDetector(fitted)
    assert det.conf_source.endswith("recorded in the model")
    kept = [d for dets in det.predict(images) for d in dets]
    assert kept and all(d.score >= conf[d.class_name] for d in kept)
    want = sum(1 for d in everything if d.score >= conf[d.class_name])
    assert len(kept) == want
    given = OnnxDetector(fitted, decoding=DecodeSettings(conf=0.001))
    assert given.class_conf is None and len([d for x in given.predict(images) for d in x]) == len(everything)
