"""The onnxruntime detector: torch-free, original pixels like the torch detector, bad models and images."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest
from test_export import IMGSZ, rgb_images, save_tiny_checkpoint, seeded_model
from test_train import RECT_CLASSES

from workbench.core.detection.decode import DecodeSettings
from workbench.core.errors import InputError


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    from workbench.export.onnx_export import OnnxSettings, export_onnx

    root = tmp_path_factory.mktemp("runtime")
    model = seeded_model(seed=2)
    out = {"root": root, "ckpt": save_tiny_checkpoint(root / "m.pt", model)}
    for name, kw in {
        "raw": {},
        "unique": dict(postprocess=True, decode="unique"),
        "nms": dict(postprocess=True, decode="nms"),
        "static": dict(dynamic_batch=False),
        "static_nms": dict(dynamic_batch=False, postprocess=True),
    }.items():
        out[name] = root / f"{name}.onnx"
        export_onnx(model, out[name], OnnxSettings(imgsz=IMGSZ, **kw), classes=RECT_CLASSES)
    bare = onnx.load(str(out["raw"]))
    del bare.metadata_props[:]
    out["bare"] = root / "bare.onnx"
    onnx.save(bare, str(out["bare"]))
    return model, out


@pytest.mark.slow
def test_runtime_never_imports_torch(models, without_torch):
    """The detection contract and the ONNX detector run where torch cannot even be imported."""
    _, p = models
    without_torch(f"""
        import numpy as np
        import workbench.core.detection.decode, workbench.core.detection.letterbox
        import workbench.core.detection.metrics
        import workbench.core.detection.predictions
        from workbench.export import OnnxDetector, load_detector
        det = OnnxDetector({str(p['raw'])!r})
        img = np.full((48, 80, 3), 100, np.uint8)
        det.predict(img); det.predict([img, img])
        found = load_detector({str(p['nms'])!r}).predict(img)
        assert all(b.class_name in det.classes for b in found)  # named rows, as localize ranges them
    """)


@pytest.mark.parametrize(
    ("name", "decode"), [("raw", "nms"), ("raw", "unique"), ("unique", None), ("nms", None)]
)
def test_detections_are_in_original_pixels_like_the_torch_detector(models, name, decode):
    from workbench.core.detection import Detections
    from workbench.export.parity import match_detections
    from workbench.export.runtime import OnnxDetector
    from workbench.training.predict import TorchDetector

    model, p = models
    det = OnnxDetector(p[name], decoding=DecodeSettings(conf=0.05, decode=decode))
    mode = det.decode
    ref = TorchDetector(model, RECT_CLASSES, imgsz=IMGSZ, decoding=DecodeSettings(conf=0.05, decode=mode))
    images = rgb_images(4, seed=1)
    got = det.predict(images)
    assert all(isinstance(d, Detections) for d in got)
    total = 0
    for a, b, im in zip(ref.predict(images), got, images):
        m = match_detections(a, b, conf=0.05)
        assert m["mismatched"] == 0 and m["box"] <= 0.01 and m["score"] <= 1e-4
        assert len(a) == len(b)
        h, w = im.shape[:2]
        assert (b.boxes[:, [0, 2]] <= w).all() and (b.boxes[:, [1, 3]] <= h).all() and (b.boxes >= 0).all()
        assert np.all(np.diff(b.scores) <= 0)
        if mode == "unique":
            assert len(set(b.class_ids.tolist())) == len(b)
        total += len(b)
    assert total > 0


def test_single_image_list_and_path(models, tmp_path):
    import cv2

    from workbench.export.runtime import OnnxDetector

    _, p = models
    det = OnnxDetector(p["raw"], decoding=DecodeSettings(conf=0.05))
    img = rgb_images(1, seed=4)[0]
    one = det.predict(img)
    many = det.predict([img, img])
    assert len(many) == 2 and det.predict([]) == []
    np.testing.assert_array_equal(one.boxes, many[1].boxes)
    cv2.imwrite(str(tmp_path / "a.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    np.testing.assert_array_equal(det.predict(tmp_path / "a.png").boxes, one.boxes)
    assert det.classes == RECT_CLASSES and det.imgsz == IMGSZ and "CPUExecutionProvider" in det.providers


@pytest.mark.parametrize("name", ["static", "static_nms"])
def test_a_fixed_batch_model_runs_a_list_one_by_one(models, name):
    from workbench.export.runtime import OnnxDetector

    _, p = models
    images = rgb_images(3, seed=5)
    fixed = OnnxDetector(p[name], decoding=DecodeSettings(conf=0.05))
    dynamic = OnnxDetector(p["raw"], decoding=DecodeSettings(conf=0.05))
    assert fixed.max_batch == 1
    for a, b in zip(fixed.predict(images), dynamic.predict(images)):
        assert len(a) == len(b)
        np.testing.assert_allclose(a.boxes, b.boxes, atol=0.01)


# --- bad images ------------------------------------------------------------------------------


def _convert_cases():
    rng = np.random.default_rng(7)
    gray = rng.integers(0, 256, size=(60, 90), dtype=np.uint8)
    rgb = rng.integers(0, 256, size=(60, 90, 3), dtype=np.uint8)
    rgba = np.dstack([rgb, np.full((60, 90), 7, np.uint8)])
    return {
        "grayscale": (gray, np.dstack([gray] * 3)),
        "grayscale HxWx1": (gray[:, :, None], np.dstack([gray] * 3)),
        "RGBA": (rgba, rgb),
        "16-bit": (rgb.astype(np.uint16) * 257, rgb),
        "16-bit grayscale": (gray.astype(np.uint16) * 257, np.dstack([gray] * 3)),
    }


@pytest.mark.parametrize("case", list(_convert_cases()))
def test_grayscale_rgba_and_16_bit_images_are_converted(models, case):
    from workbench.export.runtime import OnnxDetector, as_rgb_uint8

    _, p = models
    image, expected = _convert_cases()[case]
    np.testing.assert_array_equal(as_rgb_uint8(image), expected)
    det = OnnxDetector(p["raw"], decoding=DecodeSettings(conf=0.05))
    a, b = det.predict(image), det.predict(expected)
    np.testing.assert_array_equal(a.boxes, b.boxes)
    np.testing.assert_array_equal(a.scores, b.scores)


@pytest.mark.parametrize(
    ("image", "message"),
    [
        (np.zeros((0, 0, 3), np.uint8), r"image 0: expected an image of shape H x W or H x W x C, not empty"),
        (np.zeros((5,), np.uint8), r"expected an image of shape H x W or H x W x C"),
        (np.zeros((8, 8, 2), np.uint8), r"expected 1, 3 or 4 channels, got 2"),
        (np.zeros((8, 8, 3), np.float32), r"unsupported pixel type float32: pass uint8 or uint16 pixels"),
    ],
)
def test_empty_and_unsupported_images_are_refused(models, image, message):
    from workbench.export.runtime import OnnxDetector

    _, p = models
    with pytest.raises(InputError, match=message):
        OnnxDetector(p["raw"]).predict(image)


def test_an_unreadable_image_file_is_refused(models, tmp_path):
    from workbench.export.runtime import OnnxDetector

    _, p = models
    (tmp_path / "broken.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match=r"broken.png: not an image file Pillow can read"):
        OnnxDetector(p["raw"]).predict(tmp_path / "broken.png")


# --- bad models ------------------------------------------------------------------------------


def test_a_file_that_is_not_onnx_is_refused(tmp_path):
    from workbench.export.runtime import OnnxDetector

    bad = tmp_path / "model.onnx"
    bad.write_bytes(b"\x08\x07garbage" * 10)
    with pytest.raises(InputError, match=r"model.onnx: not a loadable ONNX model"):
        OnnxDetector(bad)
    with pytest.raises(InputError, match=r"ONNX model file not found"):
        OnnxDetector(tmp_path / "missing.onnx")


def test_a_model_without_metadata_needs_explicit_settings(models):
    from workbench.export.runtime import OnnxDetector

    _, p = models
    # imgsz is read from the input's static side; the class names cannot be guessed
    with pytest.raises(
        InputError, match=r"no Landmark Workbench metadata .*; pass classes=\[\.\.\.\] \(and reg_max"
    ):
        OnnxDetector(p["bare"])
    with pytest.raises(InputError, match=r"output has 67 columns, but 4 \* reg_max \+ len\(classes\) = 66"):
        OnnxDetector(p["bare"], imgsz=IMGSZ, classes=["a", "b"])
    bare = OnnxDetector(p["bare"], classes=RECT_CLASSES, decoding=DecodeSettings(conf=0.05))
    assert bare.imgsz == IMGSZ and bare.metadata.reg_max == 16
    ours = OnnxDetector(p["raw"], decoding=DecodeSettings(conf=0.05))
    images = rgb_images(2, seed=8)
    for a, b in zip(bare.predict(images), ours.predict(images)):
        np.testing.assert_array_equal(a.boxes, b.boxes)


def test_metadata_settings_cannot_be_overridden(models):
    from workbench.export.runtime import OnnxDetector

    _, p = models
    with pytest.raises(
        InputError, match=r"imgsz: the model's metadata says imgsz=64; it cannot be overridden"
    ):
        OnnxDetector(p["raw"], imgsz=320)
    with pytest.raises(InputError, match=r"selects detections in its graph with 'nms'; export a raw model"):
        OnnxDetector(p["nms"], decoding=DecodeSettings(decode="unique"))
    with pytest.raises(
        InputError, match=r"decode must be one of 'nms', 'unique' or None. Got 'top1' instead."
    ):
        OnnxDetector(p["raw"], decoding=DecodeSettings(decode="top1"))


def test_load_detector_chooses_by_content(models, tmp_path):
    import shutil

    from workbench.export.loader import load_detector
    from workbench.export.runtime import OnnxDetector
    from workbench.training.predict import TorchDetector

    _, p = models
    assert isinstance(load_detector(p["ckpt"]), TorchDetector)
    assert isinstance(load_detector(p["raw"]), OnnxDetector)
    renamed = tmp_path / "model.pt"  # an ONNX file with a checkpoint's suffix
    shutil.copy(p["raw"], renamed)
    det = load_detector(renamed, conf=0.3, decode="unique")
    assert isinstance(det, OnnxDetector) and det.decode == "unique" and det.conf == 0.3
    torch_det = load_detector(p["ckpt"], decode=None)
    assert torch_det.decode == "nms" and torch_det.imgsz == IMGSZ
    with pytest.raises(InputError, match=r"model file not found"):
        load_detector(Path(tmp_path / "nope.onnx"))
    junk = tmp_path / "junk.bin"  # neither a zip nor ONNX: the checkpoint reader explains
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match=r"junk.bin: not a readable checkpoint"):
        load_detector(junk)


def test_predict_dataset_matches_evaluate_inputs(models, tmp_path):
    from test_train import make_rect_dataset

    from workbench.core.detection.metrics import evaluate_detections
    from workbench.export.runtime import OnnxDetector

    _, p = models
    ds = make_rect_dataset(tmp_path / "rects", 5, seed=3)
    det = OnnxDetector(p["raw"], decoding=DecodeSettings(conf=0.001))
    dets = det.predict_dataset(ds, batch=2)
    assert len(dets) == 5
    metrics = evaluate_detections(ds, dets, conf=0.25)
    assert metrics["summary"]["images"] == 5
