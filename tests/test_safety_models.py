"""Safety suite, models: checkpoints, ONNX metadata, the training images, a full disk on export.

Each class of hostile input runs through every command that reads it (``guarded``: exit code 2, one
error line naming the file, the field and the value, no traceback, no input changed, nothing
written outside OUT), and each message has a ``pytest.raises`` unit test of the one checker behind
it (:func:`workbench.training.checkpoint.check_state`, :func:`workbench.export.metadata.check_document`).
"""

from __future__ import annotations

import errno
import json
import os
import pickle
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from test_export import IMGSZ, RECT_CLASSES, save_tiny_checkpoint, seeded_model, write_voc
from test_train import make_rect_dataset

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.errors import InputError

MARKER = "PAYLOAD_RAN"


# --- shared inputs: one seeded model, its checkpoint, an ONNX export, a tiny dataset -------------


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    from workbench.export.onnx_export import OnnxSettings, export_onnx

    root = tmp_path_factory.mktemp("safety_models")
    model = seeded_model()
    ckpt = save_tiny_checkpoint(root / "good.pt", model)
    onnx_path = root / "good.onnx"
    export_onnx(model, onnx_path, OnnxSettings(imgsz=IMGSZ), classes=RECT_CLASSES)
    data = write_voc(make_rect_dataset(root / "src", 4, seed=7), root / "data")
    return {
        "state": torch.load(ckpt, map_location="cpu", weights_only=True),
        "ckpt_bytes": ckpt.read_bytes(),
        "onnx_bytes": onnx_path.read_bytes(),
        "data": data,
    }


@pytest.fixture
def case(tmp_path, base):
    """A sandbox under tmp_path with a copy of the dataset (an input of every command)."""
    import shutil

    data = tmp_path / "data"
    shutil.copytree(base["data"], data)
    (tmp_path / "site.yaml").write_text(SITE, encoding="utf-8")  # the model's classes, for localize
    return tmp_path, data


SITE = """name: rects
units: m
floor: {width: 6, depth: 5}
landmarks:
  - {class: red, x: 5.5, y: 4.5, width: 0.6, depth: 0.6, height: 1.8}
  - {class: green, x: 0.4, y: 4.6, width: 0.8, depth: 0.4, height: 2.0}
  - {class: blue, x: 3.0, y: 0.4, width: 0.6, depth: 0.5, height: 1.5}
"""


def _command(kind: str, model: Path, data: Path, tmp: Path) -> tuple[list, list[Path]]:
    """argv and the outputs it may write, for a command that reads ``model``."""
    out = tmp / "out"
    if kind == "val":
        return ["val", model, data, "--out", out, "--no-plots", "--device", "cpu"], [out]
    if kind == "predict":
        return ["predict", model, data / "JPEGImages", "--out", out, "--device", "cpu"], [out]
    if kind == "export":
        onnx_out = tmp / "exported.onnx"
        return ["export", model, "--out", onnx_out], [onnx_out, onnx_out.with_suffix(".json")]
    if kind == "resume":
        return ["train", "--resume", model, "--device", "cpu"], []
    if kind == "localize":
        return ["localize", "--model", model, data / "JPEGImages", "--site", tmp / "site.yaml",
                "--camera", "robot-cam", "--out", tmp / "poses.csv", "--quiet"], [tmp / "poses.csv"]
    raise AssertionError(kind)


# --- checkpoints: what the file holds ------------------------------------------------------------


def _edited(d: dict, nested: str, changes: dict) -> dict:
    """A copy of ``d`` with ``changes``: ``"<nested>.key"`` edits inside d[nested], _DROP removes."""
    out = dict(d)
    for key, value in changes.items():
        if key.startswith(f"{nested}."):
            out[nested] = {**out[nested], key.split(".", 1)[1]: value}
        elif value is _DROP:
            out.pop(key)
        else:
            out[key] = value
    return out


def _edit(state: dict, **changes) -> dict:
    return _edited(state, "settings", changes)


_DROP = object()


def _thresholds(name: str = "red", **row_changes) -> dict:
    """A valid thresholds record (workbench.core.detection.thresholds) with one class's row changed."""
    row = {"conf": 0.4, "instances": 3, "precision": 1.0, "recall": 1.0, "fp_per_image": 0.0,
           "miss_rate": 0.0, "fitted": True}
    return {"target_precision": 0.95, "images": 4, "per_class": {name: {**row, **row_changes}},
            "fp_per_image": 0.0, "miss_rate": 0.0, "tp_per_image": 1.0, "source": ""}

# name -> (how to change a good checkpoint, needles of the one error line besides the file name)
CHECKPOINT_CASES = {
    "a_string": (lambda s: "hello", ["not a Landmark Workbench detector checkpoint", "'hello'"]),
    "a_list": (lambda s: [1, 2, 3], ["not a Landmark Workbench detector checkpoint", "[1, 2, 3]"]),
    "plain_state_dict": (lambda s: dict(s["model"]), ["format", "not a Landmark Workbench detector"]),
    "imgsz_negative": (lambda s: _edit(s, imgsz=-5), ["imgsz", "-5"]),
    "imgsz_a_string": (lambda s: _edit(s, imgsz="320"), ["imgsz", "'320'"]),
    "imgsz_huge": (lambda s: _edit(s, imgsz=2**20), ["imgsz", str(2**20)]),
    "version_a_string": (lambda s: _edit(s, version="x"), ["version", "'x'"]),
    "version_newer": (lambda s: _edit(s, version=99), ["version", "newer", "99"]),
    "imgsz_missing": (lambda s: _edit(s, imgsz=_DROP), ["lacks the entries", "imgsz"]),
    "settings_imgsz": (lambda s: _edit(s, **{"settings.imgsz": -5}), ["settings", "imgsz", "-5"]),
    "settings_decode": (
        lambda s: _edit(s, **{"settings.decode": "bogus"}), ["settings", "decode", "'bogus'"]
    ),
    "settings_iou_type": (lambda s: _edit(s, **{"settings.iou": "high"}), ["settings", "iou", "'high'"]),
    "settings_a_string": (lambda s: _edit(s, settings="hello"), ["settings", "'hello'"]),
    "model_config_a_string": (lambda s: _edit(s, model_config="hello"), ["model_config", "'hello'"]),
    "model_config_widths": (
        lambda s: _edit(s, model_config={**s["model_config"], "widths": [16, 16, 32, 48, 10**7]}),
        ["model_config.widths", str(10**7)],
    ),
    "model_config_strides": (
        lambda s: _edit(s, model_config={**s["model_config"], "strides": [2, 10**9]}),
        ["model_config.strides", str(10**9)],
    ),
    "settings_strides": (lambda s: _edit(s, **{"settings.strides": [1e300]}), ["settings", "strides"]),
    "classes_not_strings": (lambda s: _edit(s, classes=[1, 2, 3]), ["classes[0]", "1"]),
    "classes_a_string": (lambda s: _edit(s, classes="red"), ["classes", "'red'"]),
    "classes_repeated": (lambda s: _edit(s, classes=["red", "red", "blue"]), ["classes", "'red'"]),
    "classes_empty_name": (lambda s: _edit(s, classes=["", "g", "b"]), ["classes[0]", "''"]),
    "imgsz_long_string": (lambda s: _edit(s, imgsz="x" * 100_000), ["imgsz", "characters)"]),
    "weights_a_string": (lambda s: _edit(s, model="hello"), ["model", "'hello'"]),
    "weights_not_tensors": (lambda s: _edit(s, model={"w": [1.0] * 1000}), ["model['w']", "[1.0, 1.0"]),
    "epoch_a_string": (lambda s: _edit(s, epoch="x"), ["epoch", "'x'"]),
    "metrics_a_string": (lambda s: _edit(s, metrics="x"), ["metrics", "'x'"]),
    "metric_not_a_number": (
        lambda s: _edit(s, metrics={"val/map50": "high"}), ["metrics['val/map50']", "'high'"]
    ),
    "class_count": (lambda s: _edit(s, classes=["red", "green"]), ["classes", "names 2 classes", "has 3"]),
    "thresholds_a_string": (lambda s: _edit(s, thresholds="x"), ["thresholds", "must be a dict", "'x'"]),
    "thresholds_conf": (lambda s: _edit(s, thresholds=_thresholds(conf=2.0)),
                        ["thresholds.per_class['red'].conf", "must be a number in [0, 1]", "2.0"]),
    "thresholds_unknown_class": (lambda s: _edit(s, thresholds=_thresholds("cyan")),
                                 ["thresholds.per_class", "only the checkpoint's classes", "['cyan']"]),
}


def _write_checkpoint(base: dict, tmp: Path, name: str) -> Path:
    path = tmp / f"{name}.pt"
    torch.save(CHECKPOINT_CASES[name][0](base["state"]), path)
    return path


@pytest.mark.parametrize("command", ["val", "export", "predict"])
@pytest.mark.parametrize("name", sorted(CHECKPOINT_CASES))
def test_checkpoint_contents_get_one_line(guarded, case, base, name, command):
    tmp, data = case
    ckpt = _write_checkpoint(base, tmp, name)
    argv, outputs = _command(command, ckpt, data, tmp)
    r = guarded(argv, inputs=[ckpt, data], outputs=outputs)
    r.expect_error(2, str(ckpt), *CHECKPOINT_CASES[name][1])


@pytest.mark.parametrize("name", ["imgsz_negative", "version_a_string", "a_string", "settings_imgsz"])
def test_resume_of_a_bad_checkpoint_gets_one_line(guarded, case, base, name):
    tmp, data = case
    ckpt = _write_checkpoint(base, tmp, name)
    argv, outputs = _command("resume", ckpt, data, tmp)
    guarded(argv, inputs=[ckpt, data], outputs=outputs).expect_error(2, str(ckpt), *CHECKPOINT_CASES[name][1])


# --- files that are not checkpoints at all, and pickles that must never run ------------------------


class Payload:
    """Unpickling this runs ``os.system``: it must never happen."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _not_a_checkpoint(kind: str, path: Path, tmp: Path, good: bytes = b"") -> None:
    if kind == "random_bytes":
        path.write_bytes(np.random.default_rng(0).bytes(4096))
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "zip_not_torch":
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("readme.txt", "hello")
    elif kind == "zip_garbage_pickle":
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("archive/data.pkl", b"garbage")
            z.writestr("archive/version", "3\n")
    elif kind == "truncated":
        path.write_bytes(good[: len(good) // 2])
    elif kind == "payload_zip":
        torch.save({"format": "landmark-workbench-detector", "x": Payload(tmp / MARKER)}, path)
    elif kind == "payload_legacy":
        torch.save({"x": Payload(tmp / MARKER)}, path, _use_new_zipfile_serialization=False)
    elif kind == "payload_raw_pickle":
        path.write_bytes(pickle.dumps(Payload(tmp / MARKER)))
    elif kind == "whole_module":
        torch.save({"model": torch.nn.Linear(2, 2)}, path)
    else:
        raise AssertionError(kind)


NOT_CHECKPOINTS = ["random_bytes", "empty", "zip_not_torch", "zip_garbage_pickle", "truncated"]
PICKLES = ["payload_zip", "payload_legacy", "payload_raw_pickle", "whole_module", "zip_garbage_pickle"]


@pytest.mark.parametrize("command", ["val", "export", "predict", "resume"])
@pytest.mark.parametrize("kind", NOT_CHECKPOINTS + PICKLES[:-1])
def test_files_that_are_not_checkpoints(guarded, case, base, kind, command):
    tmp, data = case
    path = tmp / "model.pt"
    _not_a_checkpoint(kind, path, tmp, base["ckpt_bytes"])
    argv, outputs = _command(command, path, data, tmp)
    r = guarded(argv, inputs=[path, data, tmp / "site.yaml"], outputs=outputs)
    r.expect_error(2, str(path), "not a readable checkpoint")
    assert not (tmp / MARKER).exists(), "the pickle payload ran"


@pytest.mark.parametrize("kind", PICKLES)
def test_pickle_refusal_keeps_torchs_warning_whole(tmp_path, kind):
    """The refusal is one line that keeps torch's sentence that weights_only=False can run code."""
    from workbench.training.checkpoint import read_checkpoint

    path = tmp_path / "p.pt"
    _not_a_checkpoint(kind, path, tmp_path)
    with pytest.raises(InputError) as info:
        read_checkpoint(path)
    text = str(info.value)
    assert "\n" not in text and len(text) < 600
    assert "torch's safe loader (weights_only=True) refuses it" in text
    assert (
        "Re-running `torch.load` with `weights_only` set to `False` will likely succeed, but it can result "
        "in arbitrary code execution. Do it only if you got the file from a trusted source." in text
    )
    assert not (tmp_path / MARKER).exists()
    if kind in ("payload_zip", "payload_legacy"):
        assert "(posix.system)" in text or "(nt.system)" in text
    if kind == "whole_module":
        assert "torch.nn.modules.linear.Linear" in text


# --- unit tests of the checkpoint checker -----------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("a_string", r"x.pt: not a Landmark Workbench detector checkpoint: it holds a str, not a dict with "
                     r"format 'landmark-workbench-detector'. Got 'hello' instead."),
        ("plain_state_dict", r"x.pt: format: not a Landmark Workbench detector checkpoint \(expected format "
                             r"'landmark-workbench-detector'; the dict has keys \["),
        ("imgsz_negative", r"x.pt: imgsz: must be a multiple of 32 from 32 to 8192. Got -5 instead."),
        ("imgsz_a_string", r"x.pt: imgsz: must be a multiple of 32 from 32 to 8192. Got '320' instead."),
        ("version_a_string", r"x.pt: version: must be a positive integer. Got 'x' instead."),
        ("version_newer", r"x.pt: version: is newer than this workbench reads \(1\); upgrade. "
                          r"Got 99 instead."),
        ("imgsz_missing", r"x.pt: checkpoint lacks the entries \['imgsz'\]"),
        ("settings_imgsz", r"x.pt: settings: imgsz must be a multiple of 32. Got -5 instead."),
        ("settings_decode", r"x.pt: settings: decode must be one of 'nms', 'unique'. Got 'bogus' instead."),
        ("settings_iou_type", r"x.pt: settings: iou must be of type float. Got 'high' instead."),
        ("settings_a_string", r"x.pt: settings: must be a dict, not a str. Got 'hello' instead."),
        ("model_config_a_string", r"x.pt: model_config: must be a dict \(DetectorConfig.to_dict\(\)\), not a "
                                  r"str. Got 'hello' instead."),
        ("model_config_widths", r"x.pt: model_config.widths: must be a list of 5 integers from 1 to 4096. "
                                r"Got \[16, 16, 32, 48, 10000000\] instead."),
        ("model_config_strides", r"x.pt: model_config.strides: must be one of \[8, 16, 32\], "
                                 r"\[4, 8, 16, 32\]. Got \[2, 1000000000\] instead."),
        ("classes_not_strings", r"x.pt: classes\[0\]: must be a non-empty string. Got 1 instead."),
        ("classes_a_string", r"x.pt: classes: must be a list of class names, not a str. Got 'red' instead."),
        ("classes_repeated", r"x.pt: classes: names 'red' more than once. Got 'red' instead."),
        ("weights_a_string", r"x.pt: model: must be a state_dict \(a dict of tensors\), not a str. "
                             r"Got 'hello' instead."),
        ("weights_not_tensors", r"x.pt: model\['w'\]: must be a tensor in a state_dict. Got \[1.0, 1.0, "),
        ("epoch_a_string", r"x.pt: epoch: must be an integer, not a str. Got 'x' instead."),
        ("metrics_a_string", r"x.pt: metrics: must be a dict, not a str. Got 'x' instead."),
        ("metric_not_a_number", r"x.pt: metrics\['val/map50'\]: must be a number. Got 'high' instead."),
    ],
)
def test_check_state_messages(base, name, message):
    from workbench.training.checkpoint import check_state

    with pytest.raises(InputError, match=message):
        check_state(CHECKPOINT_CASES[name][0](base["state"]), "x.pt")


def test_check_state_accepts_what_training_and_the_tests_write(base, rects_run):
    from workbench.training.checkpoint import check_state

    check_state(base["state"], "x.pt")
    check_state(torch.load(rects_run, map_location="cpu", weights_only=True), rects_run)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"rng": {"torch": torch.zeros(3), "python": []}}, r"rng.torch: must be a uint8 tensor"),
        ({"rng": {"torch": torch.zeros(3, dtype=torch.uint8), "python": [1]}},
         r"rng.python: must be 625 non-negative integers"),
        ({"optimizer": "hello"}, r"optimizer: must be a dict, not a str. Got 'hello' instead."),
        ({"ema_updates": -1}, r"ema_updates: must be at least 0. Got -1 instead."),
        ({"total_epochs": True}, r"total_epochs: must be an integer, not a bool. Got True instead."),
        ({"best_fitness": "x"}, r"best_fitness: must be a number, not a str"),
        ({"model_config": {"num_classes": 3, "colour": 1}},
         r"model_config.colour: is not a DetectorConfig field"),
        ({"model_config": {"num_classes": 3, "reg_max": 1}},
         r"model_config.reg_max: must be an integer from 2"),
    ],
)
def test_check_state_resume_entries(base, change, message):
    from workbench.training.checkpoint import check_state

    with pytest.raises(InputError, match=message):
        check_state({**base["state"], **change}, "x.pt")


def test_settings_keys_of_another_version_are_left_alone(base):
    """A settings key this workbench no longer has does not lock a user out of their model."""
    from workbench.training.checkpoint import check_state

    check_state(_edit(base["state"], **{"settings.some_old_key": 1}), "x.pt")


def test_weights_that_do_not_fit_the_config_name_the_entry(tmp_path, base):
    from workbench.training.checkpoint import load_checkpoint

    path = tmp_path / "x.pt"
    state = dict(base["state"])
    state["model"] = {k: v for k, v in state["model"].items() if "head" not in k}
    torch.save(state, path)
    with pytest.raises(InputError, match=r"x.pt: model: checkpoint does not match its model config \(Error"):
        load_checkpoint(path)
    text = ""
    try:
        load_checkpoint(path)
    except InputError as exc:
        text = str(exc)
    assert "\n" not in text and "\t" not in text


@pytest.fixture(scope="module")
def rects_run(tmp_path_factory):
    """A real last.pt of a one-epoch run (every entry training writes: optimizer, rng, ...)."""
    from test_train import tiny_settings

    from workbench.training.train import train

    root = tmp_path_factory.mktemp("rects_run")
    tr, va = make_rect_dataset(root / "a", 4, seed=1), make_rect_dataset(root / "b", 2, seed=2)
    return Path(train(tiny_settings(root / "run", epochs=1), dataset=tr, val_dataset=va)["last"])


# --- ONNX metadata --------------------------------------------------------------------------------


def _metadata_doc(onnx_bytes: bytes) -> dict:
    import onnx

    from workbench.export.metadata import METADATA_KEY

    model = onnx.load_from_string(onnx_bytes)
    return json.loads({p.key: p.value for p in model.metadata_props}[METADATA_KEY])


def _with_metadata(onnx_bytes: bytes, doc, path: Path) -> Path:
    import onnx

    from workbench.export.metadata import METADATA_KEY

    model = onnx.load_from_string(onnx_bytes)
    for p in model.metadata_props:
        if p.key == METADATA_KEY:
            p.value = doc if isinstance(doc, str) else json.dumps(doc)
    path.write_bytes(model.SerializeToString())
    return path


def _meta(d: dict, **changes) -> dict:
    return _edited(d, "decode", changes)


K = "landmark_workbench"
METADATA_CASES = {
    "imgsz_negative": (lambda d: _meta(d, imgsz=-1), [f"{K}.imgsz", "-1"]),
    "imgsz_a_string": (lambda d: _meta(d, imgsz="64"), [f"{K}.imgsz", "'64'"]),
    "imgsz_not_the_graphs": (lambda d: _meta(d, imgsz=320), [f"{K}.imgsz", "320", "64 x 64"]),
    "imgsz_missing": (lambda d: _meta(d, imgsz=_DROP), ["lacks the entries", "imgsz"]),
    "reg_max_a_string": (lambda d: _meta(d, reg_max="16"), [f"{K}.reg_max", "'16'"]),
    "strides_a_number": (lambda d: _meta(d, strides=5), [f"{K}.strides", "5"]),
    "schema_a_string": (lambda d: _meta(d, schema="x"), [f"{K}.schema", "'x'"]),
    "schema_newer": (lambda d: _meta(d, schema=99), [f"{K}.schema", "newer", "99"]),
    "variant": (lambda d: _meta(d, variant="fancy"), [f"{K}.variant", "'fancy'"]),
    "decode_a_string": (lambda d: _meta(d, decode="x"), [f"{K}.decode", "'x'"]),
    "decode_mode": (lambda d: _meta(d, **{"decode.mode": "all"}), [f"{K}.decode.mode", "'all'"]),
    "decode_conf": (lambda d: _meta(d, **{"decode.conf": "high"}), [f"{K}.decode.conf", "'high'"]),
    "classes_a_string": (lambda d: _meta(d, classes="red"), [f"{K}.classes", "'red'"]),
    "classes_repeated": (lambda d: _meta(d, classes=["red", "red", "blue"]), [f"{K}.classes", "'red'"]),
    "classes_not_strings": (lambda d: _meta(d, classes=[1, 2, 3]), [f"{K}.classes[0]", "1"]),
    "classes_edited": (lambda d: _meta(d, classes=["red", "green", "cyan"]), ["classes_sha256"]),
    "a_list": (lambda d: [1, 2], [f"{K}.format", "[1, 2]"]),
    "not_json": (lambda d: "{not json", ["is not valid JSON"]),
    "nested_json": (lambda d: "[" * 100_000 + "]" * 100_000, ["is not valid JSON"]),
    "reg_max_not_the_graphs": (lambda d: _meta(d, reg_max=8), [K, "does not describe this graph", "67"]),
    "thresholds_a_list": (lambda d: _meta(d, thresholds=[1]), [f"{K}.thresholds", "JSON object", "[1]"]),
    "thresholds_conf": (lambda d: _meta(d, thresholds=_thresholds(conf="high")),
                        [f"{K}.thresholds.per_class['red'].conf", "'high'"]),
    "thresholds_unknown_class": (lambda d: _meta(d, thresholds=_thresholds("cyan")),
                                 [f"{K}.thresholds.per_class", "the model's classes", "['cyan']"]),
}


@pytest.mark.parametrize("command", ["val", "predict", "localize"])
@pytest.mark.parametrize("name", sorted(METADATA_CASES))
def test_onnx_metadata_gets_one_line(guarded, case, base, name, command):
    tmp, data = case
    doc = METADATA_CASES[name][0](_metadata_doc(base["onnx_bytes"]))
    path = _with_metadata(base["onnx_bytes"], doc, tmp / f"{name}.onnx")
    argv, outputs = _command(command, path, data, tmp)
    r = guarded(argv, inputs=[path, data, tmp / "site.yaml"], outputs=outputs)
    r.expect_error(2, str(path), *METADATA_CASES[name][1])


@pytest.mark.parametrize("command", ["val", "predict", "localize"])
@pytest.mark.parametrize("kind", ["random_bytes", "empty", "text", "a_checkpoints_zip_header"])
def test_files_that_are_not_onnx(guarded, case, kind, command):
    tmp, data = case
    path = tmp / "model.onnx"
    path.write_bytes({
        "random_bytes": np.random.default_rng(1).bytes(4096),
        "empty": b"",
        "text": b"this is not a model\n" * 10,
        "a_checkpoints_zip_header": b"PK\x03\x04" + b"\x00" * 100,
    }[kind])
    argv, outputs = _command(command, path, data, tmp)
    r = guarded(argv, inputs=[path, data, tmp / "site.yaml"], outputs=outputs)
    # a zip header makes val and predict take it for a checkpoint; localize reads ONNX only
    zip_as_checkpoint = kind == "a_checkpoints_zip_header" and command != "localize"
    needle = "not a readable checkpoint" if zip_as_checkpoint else "ONNX"
    r.expect_error(2, str(path), needle)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("imgsz_negative", r"m.onnx: landmark_workbench.imgsz: must be a multiple of 32 from 32 to 8192. "
                           r"Got -1 instead."),
        ("imgsz_a_string", r"landmark_workbench.imgsz: must be a multiple of 32 from 32 to 8192. Got '64'"),
        ("imgsz_missing", r"m.onnx: metadata 'landmark_workbench' lacks the entries \['imgsz'\]"),
        ("reg_max_a_string", r"landmark_workbench.reg_max: must be an integer from 2 to 256. "
                             r"Got '16' instead."),
        ("strides_a_number", r"landmark_workbench.strides: must be a list of increasing integers from 1 to "
                             r"1024. Got 5 instead."),
        ("schema_a_string", r"landmark_workbench.schema: must be a non-negative integer. Got 'x' instead."),
        ("schema_newer", r"landmark_workbench.schema: is newer than this workbench reads \(1\); upgrade. "
                         r"Got 99 instead."),
        ("variant", r"landmark_workbench.variant: must be one of 'raw', 'postprocess'. Got 'fancy' instead."),
        ("decode_a_string", r"landmark_workbench.decode: must be a JSON object \(mode, conf, iou, max_det, "
                            r"merge\). Got 'x' instead."),
        ("decode_mode", r"landmark_workbench.decode.mode: must be one of 'nms', 'unique'. "
                        r"Got 'all' instead."),
        ("decode_conf", r"landmark_workbench.decode.conf: must be a number in \[0, 1\]. Got 'high' instead."),
        ("classes_a_string", r"landmark_workbench.classes: must be a non-empty list of class names. "
                             r"Got 'red' instead."),
        ("classes_repeated", r"landmark_workbench.classes: must name each class once. "
                             r"Got \['red'\] instead."),
        ("classes_not_strings", r"landmark_workbench.classes\[0\]: must be a non-empty string. "
                                r"Got 1 instead."),
        ("classes_edited", r"m.onnx: classes_sha256: metadata class names do not match their "
                           r"recorded sha256"),
        ("a_list", r"m.onnx: landmark_workbench.format: metadata 'landmark_workbench' is not a "
                   r"landmark-workbench-onnx document. Got \[1, 2\] instead."),
        ("not_json", r"m.onnx: metadata 'landmark_workbench' is not valid JSON \(Expecting"),
        ("nested_json", r"m.onnx: metadata 'landmark_workbench' is not valid JSON \(nested too deeply\)"),
    ],
)
def test_metadata_messages(base, name, message):
    from workbench.export.metadata import ModelMetadata

    doc = METADATA_CASES[name][0](_metadata_doc(base["onnx_bytes"]))
    with pytest.raises(InputError, match=message):
        ModelMetadata.from_json(doc if isinstance(doc, str) else json.dumps(doc), source="m.onnx")


def test_metadata_the_graph_disagrees_with(base, tmp_path):
    from workbench.export.runtime import OnnxDetector

    d = _metadata_doc(base["onnx_bytes"])
    path = _with_metadata(base["onnx_bytes"], _meta(d, imgsz=320), tmp_path / "m.onnx")
    with pytest.raises(InputError, match=r"m.onnx: landmark_workbench.imgsz: disagrees with the graph, whose "
                                         r"input is 64 x 64. Got 320 instead."):
        OnnxDetector(path)
    path = _with_metadata(base["onnx_bytes"], _meta(d, reg_max=8), tmp_path / "m.onnx")
    det = OnnxDetector(path)
    with pytest.raises(InputError, match=r"m.onnx: landmark_workbench: does not describe this graph: its "
                                         r"output has shape \[1, 84, 67\], the metadata implies "
                                         r"\(batch, 84, 35\)"):
        det.predict(np.zeros((64, 64, 3), np.uint8))


def test_a_good_export_still_reads(base, tmp_path):
    from workbench.export.runtime import OnnxDetector

    path = tmp_path / "m.onnx"
    path.write_bytes(base["onnx_bytes"])
    det = OnnxDetector(path)
    assert det.imgsz == IMGSZ and det.classes == RECT_CLASSES
    det.predict(np.zeros((50, 70, 3), np.uint8))


# --- a full disk while lwb export writes the model -----------------------------------------------


def _enospc_for(name_part: str, monkeypatch) -> None:
    """Make writes to any file whose name holds ``name_part`` fail with ENOSPC after a few bytes."""
    import workbench.core.io_utils as io_utils

    real_fdopen = os.fdopen

    class Full:
        def __init__(self, fh):
            self.fh = fh

        def write(self, data):
            self.fh.write(data[:10])
            raise OSError(errno.ENOSPC, "No space left on device")

        def __getattr__(self, name):
            return getattr(self.fh, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return self.fh.__exit__(*exc)

    def fdopen(fd, *args, **kwargs):
        fh = real_fdopen(fd, *args, **kwargs)
        target = os.readlink(f"/proc/self/fd/{fd}")
        return Full(fh) if name_part in os.path.basename(target) else fh

    monkeypatch.setattr(io_utils.os, "fdopen", fdopen)


@pytest.mark.parametrize("target", ["model", "report"])
def test_disk_full_during_export_names_the_file_and_leaves_nothing(guarded, case, base, target, monkeypatch):
    tmp, data = case
    ckpt = tmp / "best.pt"
    ckpt.write_bytes(base["ckpt_bytes"])
    out = tmp / "exported.onnx"
    _enospc_for(".exported.onnx." if target == "model" else ".exported.json.", monkeypatch)
    r = guarded(["export", ckpt, "--out", out, "--no-parity"], inputs=[ckpt, data], outputs=[out])
    failed = out if target == "model" else out.with_suffix(".json")
    r.expect_error(2, str(failed), "no space left on device while writing")
    assert not failed.exists()
    assert [p.name for p in tmp.iterdir() if p.name.startswith(".")] == []  # no temporary file left


TINY_RUN = ["--model", "n", "--imgsz", "64", "--epochs", "1", "--batch", "4", "--augment", "none",
            "--threads", "1", "--device", "cpu", "--no-plots"]


def test_disk_full_during_training_names_the_checkpoint(guarded, tmp_path, monkeypatch):
    from workbench.datasets.io import save_dataset

    data = save_dataset(_jpeg_dataset(tmp_path / "src", 6), tmp_path / "data", format="voc")
    out = tmp_path / "run"
    _enospc_for(".last.pt.", monkeypatch)
    r = guarded(["train", data, "--out", out, *TINY_RUN], inputs=[data], outputs=[out])
    r.expect_error(2, str(out / "last.pt"), "no space left on device while writing")
    assert not (out / "last.pt").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary file left


# --- training: every image is decoded before the first epoch --------------------------------------


def _jpeg_dataset(root: Path, n: int = 6) -> Dataset:
    """``n`` JPEG images (72x96) with one box each, written under ``root``."""
    rng = np.random.default_rng(3)
    root.mkdir(parents=True, exist_ok=True)
    images = []
    for i in range(n):
        img = cv2.GaussianBlur(rng.integers(0, 256, (72, 96, 3), dtype=np.uint8), (5, 5), 0)
        img[10:40, 20:60] = (220, 40, 40)
        cv2.imwrite(str(root / f"im{i}.jpg"), img)
        images.append(ImageAnnotation(f"im{i}.jpg", 96, 72, (ObjectAnnotation("red", Box(20, 10, 60, 40)),)))
    return Dataset(root, tuple(images), RECT_CLASSES)


def _truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def test_undecodable_images_are_found_by_name(tmp_path):
    from workbench.training.data import undecodable_images

    ds = _jpeg_dataset(tmp_path / "d")
    _truncate(tmp_path / "d" / "im1.jpg")
    (tmp_path / "d" / "im2.jpg").write_bytes(b"not an image at all")
    (tmp_path / "d" / "im3.jpg").unlink()
    with open(tmp_path / "d" / "im4.jpg", "ab") as fh:  # data after the end marker: a motion photo, fine
        fh.write(b"\x00" * 5000)
    found = {im.path: why for im, why in undecodable_images(ds)}
    assert sorted(found) == ["im1.jpg", "im2.jpg", "im3.jpg"]
    assert "truncated" in found["im1.jpg"] and "does not exist" in found["im3.jpg"]
    assert cv2.imread(str(tmp_path / "d" / "im1.jpg")) is not None  # what OpenCV alone would train on


def test_training_names_and_leaves_out_a_truncated_jpeg(guarded, tmp_path):
    from workbench.datasets.io import save_dataset

    data = save_dataset(_jpeg_dataset(tmp_path / "src", 8), tmp_path / "data", format="voc")
    bad = next(data.rglob("im1.jpg"))
    _truncate(bad)
    out = tmp_path / "run"
    r = guarded(["train", data, "--out", out, *TINY_RUN], inputs=[data], outputs=[out])
    assert r.code == 0, r.err
    named = [line for line in r.err.splitlines() if "im1.jpg" in line]
    assert len(named) == 1 and "image_undecodable" in named[0] and "truncated" in named[0], r.err
    assert "left out of" in named[0]
    assert "1 of " in r.err and "cannot be decoded fully and are left out" in r.err
    assert (out / "last.pt").is_file()


def test_training_refuses_when_no_image_decodes(tmp_path):
    from test_train import tiny_settings

    from workbench.training.train import train

    ds = _jpeg_dataset(tmp_path / "d", 4)
    for im in ds.images:
        _truncate(ds.image_path(im), 0.3)
    with pytest.raises(InputError, match=r"d: images: none of the \d training images can be decoded fully"):
        train(tiny_settings(tmp_path / "run", epochs=1), dataset=ds,
              val_dataset=_jpeg_dataset(tmp_path / "v", 2))
    assert not (tmp_path / "run").exists()



# --- images the detector commands must not hang on or decode: a FIFO, a 50000 x 50000 header ------


@pytest.mark.parametrize("image", ["fifo", "huge"])
@pytest.mark.parametrize("command", ["predict", "localize"])
def test_detector_commands_refuse_unsafe_images(guarded, case, base, image, command, huge_png):
    import os

    tmp, data = case
    model = tmp / ("m.onnx" if command == "localize" else "m.pt")
    model.write_bytes(base["onnx_bytes"] if command == "localize" else base["ckpt_bytes"])
    images = tmp / "imgs"
    images.mkdir()
    name = "x.jpg" if image == "fifo" else "x.png"
    if image == "fifo":
        os.mkfifo(images / name)
    else:
        huge_png(images / name)
    argv, outputs = _command(command, model, data, tmp)
    argv = [images / name if a == data / "JPEGImages" else a for a in argv]  # named, not listed
    r = guarded(argv, inputs=[model, data], outputs=outputs)
    needle = "not a regular file" if image == "fifo" else "50000 x 50000 = 2500 megapixels, above the limit"
    r.expect_error(2, name, needle)


def _model_file(tmp: Path, base: dict, model: str) -> Path:
    """The base checkpoint (``"ckpt"``) or its ONNX export (``"onnx"``) written into ``tmp``."""
    path = tmp / ("m.pt" if model == "ckpt" else "m.onnx")
    path.write_bytes(base["ckpt_bytes"] if model == "ckpt" else base["onnx_bytes"])
    return path


# --- lwb val --fit-thresholds: its flags ---------------------------------------------------------

FIT_CASES = {
    "target_above_one": (["--fit-thresholds", "--target-precision", "2"],
                         ["--target-precision must be in (0, 1]. Got 2.0 instead."]),
    "target_nan": (["--fit-thresholds", "--target-precision", "nan"], ["--target-precision", "nan"]),
    "target_alone": (["--target-precision", "0.9"], ["--target-precision goes with --fit-thresholds"]),
    "with_conf": (["--fit-thresholds", "--conf", "0.3"], ["--conf and --fit-thresholds exclude each other"]),
}


@pytest.mark.parametrize("model", ["ckpt", "onnx"])
@pytest.mark.parametrize("name", sorted(FIT_CASES))
def test_val_fit_thresholds_flags_get_one_line(guarded, case, base, name, model):
    tmp, data = case
    path = _model_file(tmp, base, model)
    argv, outputs = _command("val", path, data, tmp)
    r = guarded([*argv, *FIT_CASES[name][0]], inputs=[path, data], outputs=outputs)
    r.expect_error(2, *FIT_CASES[name][1])


# --- lwb val / predict --tiles: its flags ----------------------------------------------------------

TILE_CASES = {
    "too_small": (["--tiles", "16"], ["--tiles must be an integer of at least 32 pixels. Got 16 instead."]),
    "negative": (["--tiles", "-320"], ["--tiles must be an integer of at least 32 pixels. Got -320"]),
    "overlap_one": (["--tiles", "320", "--tile-overlap", "1"], ["--tile-overlap must be in [0, 1). Got 1.0"]),
    "overlap_nan": (["--tiles", "320", "--tile-overlap", "nan"],
                    ["--tile-overlap must be in [0, 1). Got nan"]),
    "overlap_alone": (["--tile-overlap", "0.3"], ["--tile-overlap goes with --tiles"]),
}


@pytest.mark.parametrize("command", ["val", "predict"])
@pytest.mark.parametrize("name", sorted(TILE_CASES))
def test_tiles_flags_get_one_line(guarded, case, base, name, command):
    tmp, data = case
    path = _model_file(tmp, base, "onnx")
    argv, outputs = _command(command, path, data, tmp)
    r = guarded([*argv, *TILE_CASES[name][0]], inputs=[path, data], outputs=outputs)
    r.expect_error(2, *TILE_CASES[name][1])


LOCALIZE_CONF_CASES = {
    "zero": ("--conf=0", ["--conf must be a score in (0, 1]. Got 0.0 instead."]),
    "above_one": ("--conf=2", ["--conf must be a score in (0, 1]. Got 2.0 instead."]),
    "nan": ("--conf=nan", ["--conf must be a score in (0, 1]", "nan"]),
}


@pytest.mark.parametrize("name", sorted(LOCALIZE_CONF_CASES))
def test_localize_conf_gets_one_line(guarded, case, base, name):
    tmp, data = case
    path = _model_file(tmp, base, "onnx")
    argv, outputs = _command("localize", path, data, tmp)
    flag, needles = LOCALIZE_CONF_CASES[name]
    guarded([*argv, flag], inputs=[path, data], outputs=outputs).expect_error(2, *needles)


@pytest.mark.parametrize("model", ["ckpt", "onnx"])
def test_val_tiles_records_the_windows(guarded, case, base, model):
    """Tiled inference runs through lwb val on either detector and says so in its report."""
    tmp, data = case
    path = _model_file(tmp, base, model)
    argv, outputs = _command("val", path, data, tmp)
    r = guarded([*argv, "--tiles", "64", "--tile-overlap", "0.5"], inputs=[path, data], outputs=outputs)
    assert r.code == 0, r.err
    assert "tiled: 64 px windows, overlap 0.5, and the whole image" in r.out
    metrics = json.loads((tmp / "out" / "metrics.json").read_text())
    assert metrics["tiles"] == {"size": 64, "overlap": 0.5}


@pytest.mark.parametrize("model", ["ckpt", "onnx"])
def test_val_fit_thresholds_writes_a_copy_and_leaves_the_model(guarded, case, base, model):
    """The fitted model goes into the report folder; the model given is an input, never modified."""
    from workbench.core.detection.thresholds import ClassThresholds

    tmp, data = case
    path = _model_file(tmp, base, model)
    argv, outputs = _command("val", path, data, tmp)
    fit = ["--fit-thresholds", "--target-precision", "0.5"]
    r = guarded([*argv, *fit], inputs=[path, data], outputs=outputs)
    assert r.code == 0, r.err
    copy = tmp / "out" / path.name
    if model == "ckpt":
        record = torch.load(copy, weights_only=True)["thresholds"]
    else:
        record = _metadata_doc(copy.read_bytes())["thresholds"]
    fitted = ClassThresholds.from_dict(record)
    assert set(fitted.per_class) == set(RECT_CLASSES) and fitted.target_precision == 0.5
    assert "fitted now" in r.out and "thresholds:" in r.out


@pytest.mark.parametrize(
    ("value", "needles"),
    [
        ("abc", ["argument --strides: strides must be integers separated by commas. Got 'abc' instead."]),
        ("", ["argument --strides: strides must be integers separated by commas. Got '' instead."]),
        ("1e300", ["argument --strides:", "Got '1e300' instead."]),
    ],
)
def test_train_refuses_strides_that_are_no_integers_in_one_line(tmp_path, capsys, value, needles):
    """``lwb train --strides`` that argparse cannot read: its one usage error, exit 2, nothing written."""
    from workbench.app.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["train", str(tmp_path / "data"), "--out", str(tmp_path / "run"), f"--strides={value}"])
    errors = [line for line in capsys.readouterr().err.splitlines() if ": error: " in line]
    assert exc.value.code == 2 and len(errors) == 1 and all(n in errors[0] for n in needles), errors
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("value", "needles"),
    [
        ("4,8,16,32,64", ["strides must be one of 8,16,32, 4,8,16,32", "(4, 8, 16, 32, 64)"]),
        ("-8,16,32", ["strides must be one of", "(-8, 16, 32)"]),
        ("16,32", ["strides must be one of", "(16, 32)"]),
        ("9" * 400, ["strides must be one of"]),
    ],
)
def test_train_refuses_other_strides_in_one_line(guarded, tmp_path, value, needles):
    """``lwb train --strides`` takes one of the two sets of output maps; anything else is one line,
    before a run folder is made."""
    from workbench.datasets.io import save_dataset

    data = save_dataset(_jpeg_dataset(tmp_path / "src", 2), tmp_path / "data", format="voc")
    out = tmp_path / "run"
    r = guarded(["train", data, "--out", out, *TINY_RUN, f"--strides={value}"], inputs=[data], outputs=[out])
    r.expect_error(2, *needles)
    assert not out.exists()
