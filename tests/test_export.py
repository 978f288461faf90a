"""Export: the graph (checker, dynamic batch, OpenCV), metadata, the in-graph decoding, parity, lwb export,
and ``lwb val`` / ``lwb predict`` giving the same results for an ONNX file as for its checkpoint.

Also the home of the helpers the runtime and quantization tests import: a seeded model whose head
gives varied boxes and scores (an untrained one in eval mode outputs constants), its checkpoint, and
a synthetic dataset on disk.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from test_train import RECT_CLASSES, make_rect_dataset

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.detection.decode import DecodeSettings
from workbench.core.errors import ConfigError, InputError

pytestmark = pytest.mark.slow  # every test here trains, exports or runs processes

IMGSZ = 64


def seeded_model(num_classes: int = len(RECT_CLASSES), seed: int = 0, size: str = "n"):
    """A detector with calibrated BatchNorm statistics and a head spread so detections vary."""
    from workbench.training.model import build_model, config_for

    torch.manual_seed(seed)
    model = build_model(config_for(size, num_classes))
    model.train()
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.momentum = None  # a cumulative average over the calibration batches
            m.reset_running_stats()
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for _ in range(3):
            model(torch.rand(4, 3, IMGSZ, IMGSZ, generator=gen))
        r = model.cfg.reg_max
        peak = -0.5 * (torch.arange(r, dtype=torch.float32) - 2.0) ** 2  # edges about 2 strides away
        for branch in model.head.box:
            branch[-1].weight.normal_(0, 0.05, generator=gen)
            branch[-1].bias.copy_(peak.repeat(4))
        for branch in model.head.cls:
            branch[-1].weight.normal_(0, 0.1, generator=gen)
            branch[-1].bias.add_(5.0)
    return model.eval()


def save_tiny_checkpoint(
    path: Path, model, *, classes=RECT_CLASSES, data: str = "", decode: str = "nms"
) -> Path:
    from workbench.core.config import to_dict
    from workbench.training.checkpoint import save_checkpoint
    from workbench.training.settings import TrainSettings

    settings = TrainSettings(data=data, model="n", imgsz=IMGSZ, decode=decode, seed=0)
    save_checkpoint(
        path,
        {
            "model_config": model.cfg.to_dict(),
            "classes": list(classes),
            "imgsz": IMGSZ,
            "settings": to_dict(settings),
            "epoch": 0,
            "total_epochs": 1,
            "model": model.state_dict(),
            "metrics": {"val/map50": 0.5},
        },
    )
    return path


def write_voc(ds: Dataset, out: Path) -> Path:
    from workbench.datasets.io import save_dataset

    return save_dataset(ds, out, format="voc")


def rgb_images(n: int = 3, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    sizes = [(72, 96), (100, 50), (64, 64), (37, 81)]
    return [rng.integers(0, 256, size=(*sizes[i % 4], 3), dtype=np.uint8) for i in range(n)]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A seeded model, its checkpoint (pointing at a synthetic VOC dataset on disk) and its exports."""
    from workbench.export.onnx_export import OnnxSettings, export_onnx

    root = tmp_path_factory.mktemp("export")
    data = write_voc(make_rect_dataset(root / "src", 12, seed=5), root / "data")
    model = seeded_model()
    ckpt = save_tiny_checkpoint(root / "best.pt", model, data=str(data))
    paths = {"ckpt": ckpt, "data": data, "root": root}
    for name, kw in {
        "raw": {},
        "nms": dict(postprocess=True, decode="nms"),
        "unique": dict(postprocess=True, decode="unique"),
        "nms_plain": dict(postprocess=True, decode="nms", merge=False),
        # the untrained model's best boxes overlap their neighbours by less than 0.6: merge at 0.3
        "unique_03": dict(postprocess=True, decode="unique", iou=0.3),
    }.items():
        paths[name] = root / f"{name}.onnx"
        export_onnx(model, paths[name], OnnxSettings(imgsz=IMGSZ, **kw), classes=RECT_CLASSES)
    return model, paths


# --- the graph -------------------------------------------------------------------------------


def test_raw_graph_passes_the_checker_and_has_a_dynamic_batch(work):
    model, p = work
    proto = onnx.load(str(p["raw"]))
    onnx.checker.check_model(proto, full_check=True)
    inp, out = proto.graph.input[0], proto.graph.output[0]
    assert (inp.name, out.name) == ("images", "raw")
    assert inp.type.tensor_type.shape.dim[0].dim_param == "batch"
    assert [d.dim_value for d in inp.type.tensor_type.shape.dim[1:]] == [3, IMGSZ, IMGSZ]
    sess = ort.InferenceSession(str(p["raw"]), providers=["CPUExecutionProvider"])
    n = sum((IMGSZ // s) ** 2 for s in (8, 16, 32))
    for b in (1, 3):
        x = np.random.default_rng(b).random((b, 3, IMGSZ, IMGSZ), dtype=np.float32)
        y = sess.run(None, {"images": x})[0]
        assert y.shape == (b, n, 4 * 16 + 3)
        with torch.inference_mode():
            np.testing.assert_allclose(y, model(torch.from_numpy(x)).numpy(), atol=1e-4, rtol=0)


def test_opencv_dnn_runs_the_raw_graph_like_onnxruntime(work):
    import cv2

    from workbench.export.parity import opencv_output, ort_output

    _, p = work
    x = np.random.default_rng(0).random((2, 3, IMGSZ, IMGSZ), dtype=np.float32)
    ref = ort_output(p["raw"], x)
    info = opencv_output(p["raw"], x, ref)
    assert info["ok"], info
    assert info["max_abs"] <= 1e-3 and info["version"] == cv2.__version__


def test_opencv_failure_is_reported_not_raised(work, tmp_path):
    from workbench.export.parity import opencv_output, ort_output

    _, p = work
    x = np.random.default_rng(0).random((1, 3, IMGSZ, IMGSZ), dtype=np.float32)
    ref = ort_output(p["nms"], x)
    broken = tmp_path / "broken.onnx"
    broken.write_bytes(b"not a graph")
    info = opencv_output(broken, x, ref)
    assert not info["ok"] and info["max_abs"] is None and info["error"]


# --- metadata --------------------------------------------------------------------------------


def test_metadata_is_a_json_document_with_the_class_hash(work):
    import hashlib

    from workbench import __version__
    from workbench.export.metadata import METADATA_KEY, read_metadata

    _, p = work
    props = {m.key: m.value for m in onnx.load(str(p["raw"])).metadata_props}
    doc = json.loads(props[METADATA_KEY])
    assert doc["classes"] == list(RECT_CLASSES)
    expected = hashlib.sha256(json.dumps(list(RECT_CLASSES), separators=(",", ":")).encode()).hexdigest()
    assert doc["classes_sha256"] == expected
    assert (doc["imgsz"], doc["strides"], doc["reg_max"], doc["variant"]) == (IMGSZ, [8, 16, 32], 16, "raw")
    assert doc["input"]["scale"] == pytest.approx(1 / 255) and doc["input"]["channels"] == "RGB"
    assert doc["letterbox"]["pad_value"] == 114 and doc["letterbox"]["centered"] is True
    assert doc["outputs"][0]["name"] == "raw" and doc["workbench_version"] == __version__
    meta = read_metadata(p["nms"])
    assert meta.variant == "postprocess" and meta.decode["mode"] == "nms" and meta.classes == RECT_CLASSES


def test_edited_class_names_are_caught_by_the_hash(work, tmp_path):
    from workbench.export.metadata import METADATA_KEY, read_metadata

    _, p = work
    proto = onnx.load(str(p["raw"]))
    for prop in proto.metadata_props:
        if prop.key == METADATA_KEY:
            doc = json.loads(prop.value)
            doc["classes"] = ["green", "red", "blue"]
            prop.value = json.dumps(doc)
    onnx.save(proto, str(tmp_path / "edited.onnx"))
    with pytest.raises(InputError, match="class names do not match their recorded sha256"):
        read_metadata(tmp_path / "edited.onnx")


def test_read_metadata_of_a_file_that_is_not_onnx(tmp_path):
    from workbench.export.metadata import read_metadata

    bad = tmp_path / "x.onnx"
    bad.write_text("hello")
    with pytest.raises(InputError, match="not an ONNX model"):
        read_metadata(bad)


def _site(classes):
    from workbench.core.site import site_from_mapping

    landmarks = [
        dict(x=1.0 + 2 * i, y=1.0, z=0.0, width=0.5, depth=0.5, height=1.0, yaw=0, **{"class": c})
        for i, c in enumerate(classes)
    ]
    return site_from_mapping({"name": "lab", "floor": {"width": 10.0, "depth": 4.0}, "landmarks": landmarks})


def test_check_site_accepts_the_same_names_and_lists_differences(work):
    from workbench.export.metadata import check_site, read_metadata

    _, p = work
    meta = read_metadata(p["raw"])
    check_site(meta, _site(["blue", "red", "green"]))  # same names, another order: fine
    with pytest.raises(
        InputError,
        match=r"model classes not in the site: \['blue'\]; "
        r"site landmarks the model does not know: \['sofa'\]",
    ):
        check_site(meta, _site(["red", "green", "sofa"]))


# --- the in-graph decoding -------------------------------------------------------------------


def test_unique_graph_returns_the_best_anchor_of_each_class(work):
    from workbench.core.detection.decode import decode_raw, merge_boxes
    from workbench.export.parity import ort_output

    _, p = work
    x = np.random.default_rng(3).random((2, 3, IMGSZ, IMGSZ), dtype=np.float32)
    raw, det, det_03 = (ort_output(p[name], x) for name in ("raw", "unique", "unique_03"))
    assert det.shape == det_03.shape == (2, 3, 6)
    boxes, scores = decode_raw(raw, IMGSZ, 16)
    for b in range(2):
        best = scores[b].argmax(axis=0)
        for out, iou in ((det, 0.6), (det_03, 0.3)):
            merged = merge_boxes(boxes[b, best], np.arange(3), boxes[b], scores[b], iou)
            np.testing.assert_allclose(out[b, :, :4], merged, atol=1e-3)
        assert np.abs(det_03[b, :, :4] - boxes[b, best]).max() > 1  # that merge moved the boxes
        np.testing.assert_allclose(det[b, :, 4], scores[b].max(axis=0), atol=1e-6)
        np.testing.assert_array_equal(det[b, :, 5], [0, 1, 2])


def test_nms_graph_selects_what_the_numpy_decoding_selects(work):
    from workbench.export.parity import match_detections
    from workbench.export.runtime import OnnxDetector

    _, p = work
    images = rgb_images(4)
    for graph_name, merge in (("nms", True), ("nms_plain", False)):
        decoding = DecodeSettings(conf=0.05, decode="nms", merge=merge)
        raw = OnnxDetector(p["raw"], decoding=decoding).predict(images)
        graph = OnnxDetector(p[graph_name], decoding=DecodeSettings(conf=0.05)).predict(images)
        assert sum(len(d) for d in raw) >= 4
        for a, b in zip(raw, graph):
            m = match_detections(a, b, conf=0.05)
            assert m["mismatched"] == 0 and m["box"] <= 0.01 and m["score"] <= 1e-4
            assert len(a) == len(b)


def test_merging_is_the_models_default_and_a_graph_cannot_change_it(work, tmp_path):
    from workbench.export.metadata import METADATA_KEY, read_metadata
    from workbench.export.runtime import OnnxDetector

    _, p = work
    assert OnnxDetector(p["raw"]).merge and OnnxDetector(p["nms"]).merge
    assert not OnnxDetector(p["nms_plain"]).merge
    assert not OnnxDetector(p["raw"], decoding=DecodeSettings(merge=False)).merge
    with pytest.raises(InputError, match=r"this model's graph does not merge boxes; export a raw model"):
        OnnxDetector(p["nms_plain"], decoding=DecodeSettings(merge=True))
    # a model exported before merging existed has no 'merge' key: its graph does not merge
    for name, merges in (("nms", False), ("raw", True)):
        proto = onnx.load(str(p[name]))
        for prop in proto.metadata_props:
            if prop.key == METADATA_KEY:
                doc = json.loads(prop.value)
                del doc["decode"]["merge"]
                prop.value = json.dumps(doc)
        onnx.save(proto, str(tmp_path / f"old_{name}.onnx"))
        assert read_metadata(tmp_path / f"old_{name}.onnx").merges is merges


# --- parity ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "decode"), [("raw", "nms"), ("raw", "unique"), ("nms", "nms"), ("unique", "unique")]
)
def test_parity_with_torch(work, name, decode):
    from workbench.export.parity import ParitySettings, check_parity

    model, p = work
    settings = ParitySettings(classes=RECT_CLASSES, imgsz=IMGSZ, decode=decode, conf=0.05)
    rep = check_parity(model, p[name], rgb_images(3), settings, raw_onnx=p["raw"], source="test")
    assert rep.passed, rep.lines()
    assert rep.raw_max_abs <= 1e-4 and rep.opencv_passed
    assert rep.detections_torch == rep.detections_onnx == rep.matched > 0
    assert rep.box_max_abs <= 0.01 and rep.score_max_abs <= 1e-4


def test_parity_fails_for_another_model(work):
    from workbench.export.parity import ParitySettings, check_parity

    _, p = work
    other = seeded_model(seed=1)
    settings = ParitySettings(classes=RECT_CLASSES, imgsz=IMGSZ, conf=0.05, opencv=False)
    rep = check_parity(other, p["raw"], rgb_images(2), settings)
    assert not rep.passed and rep.raw_max_abs > 1e-4


def test_borderline_scores_are_not_mismatches():
    from workbench.core.detection import Detections
    from workbench.export.parity import match_detections

    a = Detections([[0, 0, 10, 10], [5, 5, 20, 20]], [0.9, 0.25001], [0, 1])
    b = Detections([[0, 0, 10, 10.004]], [0.90003], [0])
    m = match_detections(a, b, conf=0.25)
    assert (m["matched"], m["mismatched"], m["borderline"]) == (1, 0, 1)
    assert m["box"] == pytest.approx(0.004) and m["score"] == pytest.approx(3e-5)
    c = Detections([[0, 0, 10, 10]], [0.9], [1])  # another class: a real mismatch both ways
    assert match_detections(b, c, conf=0.25)["mismatched"] == 2


# --- lwb export ------------------------------------------------------------------------------


def test_lwb_export_writes_the_model_and_a_passing_report(work, tmp_path, capsys):
    from workbench.app.cli import main

    _, p = work
    out = tmp_path / "m.onnx"
    assert main(["export", str(p["ckpt"]), "--out", str(out), "--postprocess", "--decode", "unique"]) == 0
    text = capsys.readouterr().out
    assert "parity on 4 images (images of the training data), detections at conf" in text
    assert "PASSED" in text
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["variant"] == "postprocess" and report["decode"]["mode"] == "unique"
    assert report["parity"]["passed"] and report["parity"]["opencv"]["ok"]
    from workbench.export.metadata import read_metadata

    meta = read_metadata(out)
    assert meta.training["data"] == str(p["data"]) and meta.training["metrics"] == {"val/map50": 0.5}
    assert meta.training["checkpoint"] == "best.pt"


def test_lwb_export_default_out_and_no_parity(work, tmp_path, capsys):
    import shutil

    from workbench.app.cli import main

    _, p = work
    ckpt = tmp_path / "last.pt"
    shutil.copy(p["ckpt"], ckpt)
    assert main(["export", str(ckpt), "--no-parity", "--imgsz", "96", "--static-batch"]) == 0
    assert "parity" not in capsys.readouterr().out
    proto = onnx.load(str(tmp_path / "last.onnx"))
    assert proto.graph.input[0].type.tensor_type.shape.dim[0].dim_value == 1
    assert json.loads(proto.metadata_props[0].value)["imgsz"] == 96


@pytest.mark.parametrize(
    ("argv", "mapping", "error"),
    [
        (["--imgsz", "300"], {"imgsz": 300}, r"imgsz must be a multiple of 32. Got 300 instead."),
        (["--opset", "9"], {"opset": 9}, r"opset must be in \[11, 20\]. Got 9 instead."),
        (["--max-det", "0"], {"max_det": 0}, r"max_det must be at least 1. Got 0 instead."),
    ],
)
def test_lwb_export_refuses_bad_settings(work, argv, mapping, error, capsys):
    from workbench.app.cli import main
    from workbench.core.config import from_mapping
    from workbench.export.run import ExportSettings

    _, p = work
    assert main(["export", str(p["ckpt"]), *argv]) == 2
    assert "lwb export: error:" in capsys.readouterr().err
    with pytest.raises(ConfigError, match=error):
        from_mapping(ExportSettings, {"model": "x.pt", **mapping})
    with pytest.raises(ConfigError, match=r"unknown ExportSettings key 'imgsize'. Did you mean 'imgsz'"):
        from_mapping(ExportSettings, {"model": "x.pt", "imgsize": 320})


def test_export_help_shows_the_defaults_of_the_settings(capsys, monkeypatch):
    from dataclasses import fields

    from test_train import help_defaults

    from workbench.export.run import ExportSettings

    shown = help_defaults("export", capsys, monkeypatch)
    defaults = {f.name: f.default for f in fields(ExportSettings)}
    assert set(shown) == {"opset", "conf", "max-det", "calib-images", "parity-images", "seed"}
    for flag, text in shown.items():
        assert text == str(defaults[flag.replace("-", "_")]), flag


def test_lwb_export_of_a_file_that_is_not_a_checkpoint(tmp_path, capsys):
    from workbench.app.cli import main

    bad = tmp_path / "model.pt"
    bad.write_bytes(b"\x00" * 100)
    assert main(["export", str(bad)]) == 2
    assert "not a readable checkpoint" in capsys.readouterr().err


# --- lwb val and lwb predict take the ONNX file ---------------------------------------------


@pytest.fixture(scope="module")
def pseudo_val(work):
    """Synthetic val images labelled with the torch model's confident detections (so mAP is not 0)."""
    from workbench.core.detection.letterbox import read_rgb
    from workbench.training.predict import TorchDetector

    model, p = work
    src = make_rect_dataset(p["root"] / "val_src", 8, seed=9)
    det = TorchDetector(model, RECT_CLASSES, imgsz=IMGSZ, decoding=DecodeSettings(conf=0.3, decode="nms"))
    images = []
    for im in src.images:
        d = det.predict([read_rgb(str(src.image_path(im)))])[0]
        objs = tuple(
            ObjectAnnotation(RECT_CLASSES[c], Box(*map(float, b)))
            for b, c in zip(d.boxes, d.class_ids)
            if b[2] - b[0] > 1 and b[3] - b[1] > 1
        )
        images.append(ImageAnnotation(im.path, im.width, im.height, objs + im.objects))
    ds = Dataset(src.root, tuple(images), RECT_CLASSES)
    assert ds.num_objects > len(src.images)
    return write_voc(ds, p["root"] / "pseudo_val")


@pytest.mark.parametrize("data_name", ["pseudo", "rects"])
def test_lwb_val_gives_the_same_map_for_onnx_and_checkpoint(work, pseudo_val, data_name, tmp_path):
    from workbench.app.cli import main

    _, p = work
    data = pseudo_val if data_name == "pseudo" else p["data"]
    results = {}
    for name in ("ckpt", "raw"):
        out = tmp_path / name
        assert main(["val", str(p[name]), str(data), "--out", str(out), "--no-plots", "--device", "cpu"]) == 0
        results[name] = json.loads((out / "metrics.json").read_text())["summary"]
    a, b = results["ckpt"], results["raw"]
    if data_name == "pseudo":
        assert a["map50"] > 0.3
    for key in ("map50", "map50_95", "precision", "recall"):
        assert round(a[key], 3) == round(b[key], 3), key


@pytest.mark.parametrize("name", ["ckpt", "raw", "nms", "nms_plain"])
def test_no_merge_flag_reaches_either_detector(work, name):
    import argparse

    from workbench.app.cli import build_parser
    from workbench.training.cli import load_detector

    _, p = work
    parser = build_parser()
    for flags in ([], ["--no-merge"]):
        args = parser.parse_args(["val", str(p[name]), "data", *flags])
        assert isinstance(args, argparse.Namespace)
        if name == "nms" and flags:  # a graph that merges cannot be told not to
            with pytest.raises(InputError, match="graph merges boxes; export a raw model"):
                load_detector(p[name], args)
        elif name == "nms_plain":  # its graph's own setting
            assert load_detector(p[name], args).merge is False
        else:
            assert load_detector(p[name], args).merge is not bool(flags)


@pytest.mark.parametrize("merge_flag", [[], ["--no-merge"]])
def test_lwb_predict_writes_the_same_detections_for_onnx_and_checkpoint(work, tmp_path, merge_flag):
    from workbench.app.cli import main

    _, p = work
    images = p["data"]
    got = {}
    for name in ("ckpt", "raw"):
        out = tmp_path / name
        argv = ["predict", str(p[name]), str(images), "--out", str(out), "--no-draw", "--conf", "0.1"]
        assert main([*argv, *merge_flag, "--device", "cpu"]) == 0
        got[name] = json.loads((out / "predictions.json").read_text())
    assert [e["path"] for e in got["ckpt"]] == [e["path"] for e in got["raw"]]
    n = 0
    for a, b in zip(got["ckpt"], got["raw"]):
        assert [d["class_id"] for d in a["detections"]] == [d["class_id"] for d in b["detections"]]
        for da, db in zip(a["detections"], b["detections"]):
            np.testing.assert_allclose(da["box"], db["box"], atol=0.01)
            assert abs(da["score"] - db["score"]) <= 1e-4
            n += 1
    assert n > 0
