"""int8 quantization: a QDQ graph with float logit layers, the calibration reader, lwb export --int8."""

from __future__ import annotations

import json

import numpy as np
import onnx
import pytest
from test_export import IMGSZ, rgb_images, save_tiny_checkpoint, seeded_model, write_voc
from test_train import RECT_CLASSES, make_rect_dataset

from workbench.core.detection.decode import DecodeSettings

pytestmark = pytest.mark.slow  # every test here trains, exports or runs processes


@pytest.fixture(scope="module")
def fp32(tmp_path_factory):
    from workbench.export.onnx_export import export_raw_proto

    root = tmp_path_factory.mktemp("quant")
    model = seeded_model(seed=4)
    proto = export_raw_proto(model, IMGSZ)
    onnx.save(proto, str(root / "fp32.onnx"))
    return model, root


def test_calibration_reader_letterboxes_in_batches_and_rewinds():
    from workbench.export.quantize import LetterboxCalibrationReader

    images = rgb_images(5)
    reader = LetterboxCalibrationReader(images, IMGSZ, batch=2)
    shapes = []
    while (item := reader.get_next()) is not None:
        shapes.append(item["images"].shape)
        assert (
            item["images"].dtype == np.float32 and 0.0 <= item["images"].min() <= item["images"].max() <= 1.0
        )
    assert shapes == [(2, 3, IMGSZ, IMGSZ), (2, 3, IMGSZ, IMGSZ), (1, 3, IMGSZ, IMGSZ)] and len(reader) == 3
    reader.rewind()
    assert reader.get_next()["images"].shape == (2, 3, IMGSZ, IMGSZ)
    with pytest.raises(ValueError, match=r"calibration needs at least one image. Got 0 instead."):
        LetterboxCalibrationReader([], IMGSZ)


def test_int8_model_is_qdq_per_channel_with_float_logits(fp32):
    import onnxruntime as ort

    from workbench.export.quantize import logit_convs, quantize_int8

    _, root = fp32
    info = quantize_int8(root / "fp32.onnx", root / "int8.onnx", rgb_images(4), imgsz=IMGSZ)
    q = onnx.load(str(root / "int8.onnx"))
    ops = [n.op_type for n in q.graph.node]
    assert ops.count("QuantizeLinear") > 20 and ops.count("DequantizeLinear") > 20
    assert info["format"] == "QDQ" and info["calibration_images"] == 4
    # the six logit convolutions (box and class, three strides) keep float weights
    assert len(info["float_nodes"]) == 6 == len(logit_convs(onnx.load(str(root / "fp32.onnx"))))
    inits = {i.name: i for i in q.graph.initializer}
    dq_inputs = {n.output[0]: n.input for n in q.graph.node if n.op_type == "DequantizeLinear"}
    for node in q.graph.node:
        if node.name in info["float_nodes"]:
            assert node.input[1] in inits and inits[node.input[1]].data_type == onnx.TensorProto.FLOAT
    per_channel = [dq for dq in dq_inputs.values() if dq[0] in inits and len(inits[dq[1]].dims) == 1]
    assert per_channel, "weights should have one scale per output channel"
    x = np.random.default_rng(0).random((2, 3, IMGSZ, IMGSZ), dtype=np.float32)
    a = ort.InferenceSession(str(root / "fp32.onnx"), providers=["CPUExecutionProvider"]).run(
        None, {"images": x}
    )[0]
    b = ort.InferenceSession(str(root / "int8.onnx"), providers=["CPUExecutionProvider"]).run(
        None, {"images": x}
    )[0]
    assert a.shape == b.shape and np.isfinite(b).all()
    assert np.abs(a - b).mean() < 0.1 * np.abs(a).mean()


def test_quantize_refuses_an_unknown_calibration_method(fp32):
    from workbench.export.quantize import quantize_int8

    _, root = fp32
    with pytest.raises(
        ValueError, match=r"method must be one of 'minmax', 'entropy', 'percentile'. Got 'mse'"
    ):
        quantize_int8(root / "fp32.onnx", root / "x.onnx", rgb_images(1), imgsz=IMGSZ, method="mse")


def test_latency_measure_reports_percentiles(fp32):
    from workbench.export.quantize import measure_latency

    _, root = fp32
    lat = measure_latency(root / "fp32.onnx", IMGSZ, batch=2, runs=5, warmup=1)
    assert 0 < lat["p50_ms"] <= lat["p90_ms"] and lat["images_per_s"] > 0


@pytest.mark.parametrize("postprocess", [False, True])
def test_lwb_export_int8_reports_accuracy_and_speed(tmp_path, capsys, postprocess):
    from workbench.app.cli import main
    from workbench.export.metadata import read_metadata
    from workbench.export.runtime import OnnxDetector

    data = write_voc(make_rect_dataset(tmp_path / "src", 10, seed=6), tmp_path / "data")
    ckpt = save_tiny_checkpoint(tmp_path / "best.pt", seeded_model(seed=4), data=str(data))
    argv = ["export", str(ckpt), "--int8", "--calib-images", "6", "--no-parity"]
    assert main(argv + (["--postprocess"] if postprocess else [])) == 0
    text = capsys.readouterr().out
    assert "int8: wrote" in text and "calibrated on 6 training images" in text and "speed-up" in text
    report = json.loads((tmp_path / "best.json").read_text())
    q = report["int8"]
    assert q["speedup"] > 0 and q["latency_ms_int8"] > 0
    acc = q["accuracy"]
    assert acc["val_images"] == 2 and set(acc) >= {"fp32", "int8", "delta"}
    assert acc["delta"]["map50"] == pytest.approx(acc["int8"]["map50"] - acc["fp32"]["map50"])
    meta = read_metadata(tmp_path / "best.int8.onnx")
    assert (
        meta.quantization["format"] == "QDQ" and meta.quantization["calibration_source"] == "training images"
    )
    assert meta.variant == ("postprocess" if postprocess else "raw") and meta.classes == RECT_CLASSES
    det = OnnxDetector(tmp_path / "best.int8.onnx", decoding=DecodeSettings(conf=0.05))
    assert len(det.predict(rgb_images(2))) == 2
