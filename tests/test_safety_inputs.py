"""Safety suite, inputs: YAML bombs and tags, long values in messages, site and camera files, sites of
thousands of landmarks and hostile numbers in every numeric site field.

Each hostile input class runs through every command that reads it, under the ``guarded`` harness
(exit code, one error line naming the file, field and value, inputs unchanged, nothing written
outside OUT); each message also has a ``pytest.raises(match=...)`` unit test.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from workbench.core.camera import MAX_IMAGE_PIXELS, camera_from_mapping, check_mount_height, load_camera
from workbench.core.config import MAX_ALIAS_NODES, dump_yaml, finite_number, load_yaml_mapping, parse_yaml
from workbench.core.errors import InputError, value_excerpt
from workbench.core.site import load_site, site_from_mapping

PRESETS = Path(__file__).resolve().parent.parent / "workbench" / "core" / "presets"
CAMERA_TEXT = (PRESETS / "camera-robot-cam.yaml").read_text()
SITE_BODY = """units: m
floor: {width: 6, depth: 5, wall_height: 2.8}
landmarks:
  - {class: fridge, x: 5.5, y: 4.5, width: 0.6, depth: 0.6, height: 1.8}
  - {class: shelf, x: 1.0, y: 1.0, width: 0.8, depth: 0.4, height: 1.5}
"""


def bomb_anchors(levels: int = 9) -> list[str]:
    """``&a0 [9 strings]``, ``&a1 [9 x *a0]`` ...: under 1 KB, and ``*a8`` stands for 9^9 strings."""
    items = ["&a0 [" + ", ".join(['"lol"'] * 9) + "]"]
    items += [f"&a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, levels)]
    return items


def bomb_mapping(levels: int = 9) -> str:
    return "{" + ", ".join(f"l{i}: {a}" for i, a in enumerate(bomb_anchors(levels))) + "}"


BOMB_REF = "*a8"


# ---- fixtures ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ward(tmp_path_factory) -> Path:
    """Three rendered ward images in VOC and YOLO: real annotations for localize, validate, convert."""
    from workbench.datasets.synth import SynthSettings, render_dataset

    out = tmp_path_factory.mktemp("ward") / "render"
    render_dataset(
        "ward",
        "robot-cam",
        out,
        SynthSettings(n_images=3, seed=0, formats=("voc", "yolo"), progress=False),
    )
    return out


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def site_file(tmp_path: Path, head: str, body: str = SITE_BODY) -> Path:
    return write(tmp_path / "site.yaml", head + "\n" + body)


def camera_file(tmp_path: Path, **changes: str) -> Path:
    text = CAMERA_TEXT
    for key, value in changes.items():
        lines = [ln for ln in text.splitlines() if not ln.startswith(f"{key}:")]
        text = "\n".join([*lines, f"{key}: {value}"]) + "\n"
    return write(tmp_path / "cam.yaml", text)


def site_commands(tmp_path: Path, ward: Path, site: Path, camera: str | Path = "robot-cam"):
    """Every command that reads a site file: (argv, outputs)."""
    out = tmp_path / "w" / "out"  # two levels down: a name with ../ would land inside tmp_path
    out.parent.mkdir(exist_ok=True)
    ranges = write(tmp_path / "ranges.csv", "image,landmark,range\na,fridge,2.0\na,shelf,3.0\n")
    poses = tmp_path / "w" / "poses.csv"
    dets = write(tmp_path / "dets.jsonl", '{"frame": 0, "detections": []}\n')
    return {
        "synth": (["synth", site, camera, out, "--images", "2", "--no-progress"], [out]),
        "synth-path": (["synth", site, camera, out, "--images", "2", "--mode", "path", "--no-progress"],
                       [out]),
        "synth-calibration": (["synth", site, camera, out, "--mode", "calibration", "--distances", "40,60",
                               "--no-progress"], [out]),
        "localize": (["localize", "--annotations", ward / "voc", "--site", site, "--camera", camera,
                      "--out", poses, "--quiet"], [poses]),
        "trilaterate": (["trilaterate", "--ranges", ranges, "--site", site, "--out", poses, "--quiet"],
                        [poses]),
        "track": (["track", site, camera, "--detections", dets, "--out", out, "--quiet"], [out]),
        "synth-board": (["synth", "-", camera, out, "--mode", "calibration-board", "--images", "2",
                         "--floor-images", "0", "--no-progress"], [out]),
    }


SITE_COMMANDS = ("synth", "synth-path", "synth-calibration", "localize", "trilaterate", "track")
CAMERA_COMMANDS = ("synth", "synth-calibration", "localize", "track", "synth-board")


# ---- 1. names from input files steer output paths (item 1) -----------------------------------------

# (case, the site file's head, field, a needle of the message); {notes} is a folder inside tmp_path
NAME_CASES = {
    "absolute-name": ('name: "{notes}/notes"', "name", "path separator"),
    "dotdot-name": ('name: "x/../../../../ESCAPED"', "name", "x/../../../../ESCAPED"),
    "backslash-name": ('name: "x\\\\..\\\\ESCAPED"', "name", "path separator"),
    "dot-name": ('name: ".."', "name", "must not be '.' or '..'"),
    "newline-name": ('name: "a\\nb"', "name", "control character"),
    "nul-name": ('name: "a\\0b"', "name", "control character"),
    "long-name": ("name: " + "n" * 300, "name", "at most 200 bytes"),
    "number-name": ("name: 2024", "name", "quote it"),
}
CLASS_CASES = {
    "slash-class": ("a/b", "path separator"),
    "dotdot-class": ("..", "must not be '.' or '..'"),
    "newline-class": ('"a\\nb"', "control character"),
    "yes-class": ("yes", "quote it"),
}


@pytest.mark.parametrize("command", SITE_COMMANDS)
@pytest.mark.parametrize("case", sorted(NAME_CASES))
def test_a_site_name_that_is_not_one_path_component_is_refused_before_any_write(
    case, command, tmp_path, ward, guarded
):
    notes = tmp_path / "notesdir"
    notes.mkdir()
    head, field, needle = NAME_CASES[case]
    site = site_file(tmp_path, head.format(notes=notes))
    argv, outputs = site_commands(tmp_path, ward, site)[command]
    r = guarded(argv, inputs=[site], outputs=outputs)
    r.expect_error(2, str(site), f" {field}: ", needle)
    assert not any(notes.iterdir())
    assert not list(tmp_path.rglob("ESCAPED*")) and not list(tmp_path.parent.glob("ESCAPED*"))


@pytest.mark.parametrize("command", SITE_COMMANDS)
@pytest.mark.parametrize("case", sorted(CLASS_CASES))
def test_a_class_name_that_is_not_one_path_component_is_refused(case, command, tmp_path, ward, guarded):
    name, needle = CLASS_CASES[case]
    body = SITE_BODY.replace("class: shelf", f"class: {name}")
    site = site_file(tmp_path, "name: lab", body)
    argv, outputs = site_commands(tmp_path, ward, site)[command]
    guarded(argv, inputs=[site], outputs=outputs).expect_error(2, str(site), "landmarks[1].class", needle)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("/some/dir/notes",
         r"^s\.yaml: name: must not hold a path separator .*Got '/some/dir/notes' instead\.$"),
        ("x/../../ESCAPED", r"^s\.yaml: name: must not hold a path separator"),
        ("..", r"^s\.yaml: name: must not be '\.' or '\.\.'"),
        ("a\tb", r"^s\.yaml: name: must not hold a NUL, newline or other control character\. Got 'a\\tb'"),
        (True, r"^s\.yaml: name: must be a string \(quote it in YAML\)\. Got True instead\.$"),
    ],
)
def test_site_name_messages(name, message):
    data = {"name": name, **parse_yaml(SITE_BODY)}
    with pytest.raises(InputError, match=message):
        site_from_mapping(data, file="s.yaml")


def test_class_name_messages():
    data = parse_yaml(SITE_BODY)
    data["landmarks"][0]["class"] = "../fridge"
    with pytest.raises(InputError, match=r"^s\.yaml: landmarks\[0\]\.class: must not hold a path separator"):
        site_from_mapping(data, file="s.yaml")
    data["landmarks"][0]["class"] = False  # `class: no`
    with pytest.raises(InputError, match=r"landmarks\[0\]\.class: must be a string \(quote it in YAML\)"):
        site_from_mapping(data, file="s.yaml")


def test_a_site_built_in_python_is_checked_before_rendering(tmp_path):
    from workbench.datasets.synth import SynthSettings, render_calibration, render_dataset

    site = replace(load_site("lab-room"), name=str(tmp_path / "notes"))
    out = tmp_path / "out"
    with pytest.raises(InputError, match=r"name: must not hold a path separator"):
        render_dataset(site, "robot-cam", out, SynthSettings(n_images=1, seed=0, progress=False))
    lm = replace(site.landmarks[0], class_name="../x")
    site = replace(load_site("lab-room"), landmarks=(lm, *site.landmarks[1:]))
    with pytest.raises(InputError, match=r"landmarks\[0\]\.class: must not hold a path separator"):
        render_calibration(site, "robot-cam", out, SynthSettings(progress=False))
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# ---- 2. YAML alias bombs, tags, nesting (item 8) ---------------------------------------------------


def _timed(run):
    start = time.perf_counter()
    result = run()
    # A guard against a regression to the minute-long expansion, not a speed goal: refusing takes ms.
    assert time.perf_counter() - start < 10
    return result


SITE_BOMBS = {
    "name-alias-bomb": f"description: {bomb_mapping()}\nname: {BOMB_REF}",
    "recursive-alias": "name: &n [*n]",
    "python-tag": 'name: !!python/object/apply:os.system ["touch PWNED"]',
    "deep-nesting": "description: " + "[" * 20000 + "]" * 20000,
}
SITE_BOMB_NEEDLES = {
    "name-alias-bomb": f"aliases (*name) would repeat more than {MAX_ALIAS_NODES:,} values",
    "recursive-alias": "alias bomb, or an alias inside its own anchor",
    "python-tag": "the YAML tag !!python/object/apply:os.system at line 1, column 7 is refused",
    "deep-nesting": "not valid YAML: nested too deeply",
}


@pytest.mark.parametrize("command", SITE_COMMANDS)
@pytest.mark.parametrize("case", sorted(SITE_BOMBS))
def test_a_hostile_site_yaml_is_refused_at_once(case, command, tmp_path, ward, guarded, monkeypatch):
    monkeypatch.chdir(tmp_path)
    site = site_file(tmp_path, SITE_BOMBS[case])
    argv, outputs = site_commands(tmp_path, ward, site)[command]
    r = _timed(lambda: guarded(argv, inputs=[site], outputs=outputs))
    r.expect_error(2, str(site), SITE_BOMB_NEEDLES[case])
    assert not (tmp_path / "PWNED").exists()


@pytest.mark.parametrize("command", CAMERA_COMMANDS)
@pytest.mark.parametrize("case", ["name-alias-bomb", "python-tag"])
def test_a_hostile_camera_yaml_is_refused_at_once(case, command, tmp_path, ward, guarded, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = {
        "name-alias-bomb": f"description: {bomb_mapping()}\nname: {BOMB_REF}\n",
        "python-tag": 'name: !!python/object/apply:os.system ["touch PWNED"]\n',
    }[case]
    cam = write(tmp_path / "cam.yaml", text + CAMERA_TEXT.split("\n", 2)[2])
    site = site_file(tmp_path, "name: lab")
    argv, outputs = site_commands(tmp_path, ward, site, camera=cam)[command]
    r = _timed(lambda: guarded(argv, inputs=[site, cam], outputs=outputs))
    r.expect_error(2, str(cam), "aliases (*name)" if case == "name-alias-bomb" else "!!python/object")
    assert not (tmp_path / "PWNED").exists()


DATA_YAML_BOMBS = {
    "names-alias-bomb": "\n".join(f"l{i}: {a}" for i, a in enumerate(bomb_anchors()))
    + f"\ntrain: images/train\nval: images/val\nnames: {BOMB_REF}\n",
    "python-tag": "train: images/train\nval: images/val\n"
    "names: !!python/object/apply:os.system [touch PWNED]\n",
}


@pytest.mark.parametrize(
    "command",
    ["validate", "convert", "stats", "augment"],
)
@pytest.mark.parametrize("case", sorted(DATA_YAML_BOMBS))
def test_a_hostile_data_yaml_is_refused_at_once(case, command, tmp_path, ward, guarded, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ds = tmp_path / "ds"
    shutil.copytree(ward / "yolo", ds)
    data_yaml = write(ds / "data.yaml", DATA_YAML_BOMBS[case])
    out = tmp_path / "out"
    argv = {
        "validate": ["validate", ds],
        "convert": ["convert", ds, "--to", "voc", out],
        "stats": ["stats", ds],
        "augment": ["augment", ds, out, "--copies", "1"],
    }[command]
    r = _timed(lambda: guarded(argv, inputs=[ds], outputs=[out]))
    bomb = case == "names-alias-bomb"
    needle = "aliases (*name) would repeat" if bomb else "!!python/object/apply:os.system"
    r.expect_error(2, "data.yaml", needle)
    assert data_yaml.read_text() == DATA_YAML_BOMBS[case]
    assert not (tmp_path / "PWNED").exists()


@pytest.mark.parametrize("case", ["alias-bomb", "python-tag"])
def test_a_hostile_settings_yaml_is_refused_at_once(case, tmp_path, ward, guarded):
    text = {
        "alias-bomb": "sigma_h: [" + ", ".join(bomb_anchors()) + "]\n",
        "python-tag": "sigma_h: !!python/object/apply:os.system [touch PWNED]\n",
    }[case]
    cfg = write(tmp_path / "ranging.yaml", text)
    poses = tmp_path / "poses.csv"
    argv = ["localize", "--annotations", ward / "voc", "--site", "ward", "--camera", "robot-cam",
            "--out", poses, "--config", cfg, "--quiet"]
    r = _timed(lambda: guarded(argv, inputs=[cfg], outputs=[poses]))
    r.expect_error(2, str(cfg), "aliases (*name)" if case == "alias-bomb" else "!!python/object")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (f"description: {bomb_mapping()}\nname: {BOMB_REF}",
         rf"^b\.yaml: YAML aliases \(\*name\) would repeat more than {MAX_ALIAS_NODES:,} values: an alias "
         r"bomb, or an alias inside its own anchor; write the values out$"),
        ("a: &a [*a]", r"^b\.yaml: YAML aliases \(\*name\) would repeat more than"),
        ("a: !!python/object/apply:os.system [echo]",
         r"^b\.yaml: the YAML tag !!python/object/apply:os\.system at line 1, column 4 is refused: only "
         r"plain data \(no Python objects\)$"),
        ("a: !!python/name:os.system",
         r"the YAML tag !!python/name:os\.system at line 1, column 4 is refused"),
        ("[" * 20000, r"^b\.yaml: not valid YAML: nested too deeply \(more than 100 levels\)$"),
        ("".join(" " * i + "a:\n" for i in range(2000)), r"^b\.yaml: not valid YAML: nested too deeply"),
        ("a: [1, 2\nb: 3", r"^b\.yaml: not valid YAML: expected ',' or '\]', but got ':' \(while parsing a "
                           r"flow sequence\) at line 2, column 2$"),
        ("a: *missing", r"^b\.yaml: not valid YAML: found undefined alias 'missing' at line 1, column 4$"),
        ("a: " + "1" * 5000, r"^b\.yaml: not valid YAML: Exceeds the limit \(4300 digits\)"),
    ],
    ids=["alias-bomb", "recursive-alias", "python-object", "python-name", "deep-nesting", "deep-blocks",
         "syntax", "undefined-alias", "huge-int"],
)
def test_parse_yaml_messages(text, message):
    with pytest.raises(InputError, match=message) as info:
        _timed(lambda: parse_yaml(text, file="b.yaml"))
    assert "\n" not in str(info.value)


def test_aliases_within_the_budget_still_work(tmp_path):
    text = "base: &b {lr: 0.1, epochs: 3}\nrun: {<<: *b, epochs: 5}\nsame: *b\n"
    assert parse_yaml(text) == {"base": {"lr": 0.1, "epochs": 3}, "run": {"lr": 0.1, "epochs": 5},
                                "same": {"lr": 0.1, "epochs": 3}}
    four = "\n".join(f"k{i}: {a}" for i, a in enumerate(bomb_anchors(4)))
    assert len(parse_yaml(four)["k3"]) == 9  # about 8,300 repeated values: within the budget
    with pytest.raises(InputError, match="would repeat more than"):
        parse_yaml("\n".join(f"k{i}: {a}" for i, a in enumerate(bomb_anchors(6))))
    assert load_yaml_mapping(write(tmp_path / "e.yaml", "")) == {}
    deep = parse_yaml("[" * 100 + "]" * 100)  # 100 levels: still read
    for _ in range(99):
        (deep,) = deep
    assert deep == []


# ---- 3. YAML 1.2 floats: 1e-9 is a number (item 10) ------------------------------------------------


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("1e-9", 1e-9), ("1E+3", 1000.0), ("1.5e3", 1500.0), ("-2e2", -200.0), (".5e1", 5.0),
        ("1_0e1", 100.0),
        ("1.0", 1.0), ("1.0e+5", 1e5), ("10", 10), ("0x1F", 31), ("08", "08"), ("1e5x", "1e5x"), ("e5", "e5"),
        ("2001-12-14", __import__("datetime").date(2001, 12, 14)), ("yes", True), ("'1e5'", "1e5"),
    ],
)
def test_yaml_floats_with_an_exponent_are_numbers(text, value):
    got = parse_yaml(f"v: {text}")["v"]
    assert got == value and type(got) is type(value)


def test_dump_yaml_quotes_strings_that_would_read_back_as_floats():
    data = {"names": ["1e5", "1.5e3", "08", "x"], "width": 1e-9, "ok": True}
    text = dump_yaml(data)
    assert "'1e5'" in text and "'1.5e3'" in text
    assert parse_yaml(text) == data


def test_a_width_of_1e_9_is_read_as_a_number_and_judged_on_its_merits(tmp_path):
    floor = site_file(tmp_path, "name: lab", SITE_BODY.replace("width: 6,", "width: 6e0,"))
    assert load_site(floor).bounds == (0.0, 0.0, 6.0, 5.0)
    tiny = site_file(tmp_path, "name: lab", SITE_BODY.replace("width: 0.6", "width: 1e-9"))
    with pytest.raises(InputError, match=r"site\.yaml: landmarks\[0\]\.width: must be at least 1 micrometre, "
                                         r"the map's tolerance \(are the site's units right\?\)\. Got 1e-09"):
        load_site(tiny)
    no_floor = site_file(tmp_path, "name: lab", SITE_BODY.replace("width: 6,", "width: 1e-9,"))
    with pytest.raises(InputError, match=r"landmarks\[0\]: landmark lies outside the floor"):
        load_site(no_floor)


@pytest.mark.parametrize("command", ["synth", "localize"])
def test_a_1e_9_landmark_width_is_refused_as_too_small_not_as_a_string(command, tmp_path, ward, guarded):
    site = site_file(tmp_path, "name: lab", SITE_BODY.replace("width: 0.6", "width: 1e-9"))
    argv, outputs = site_commands(tmp_path, ward, site)[command]
    r = guarded(argv, inputs=[site], outputs=outputs)
    r.expect_error(2, str(site), "landmarks[0].width", "at least 1 micrometre", "Got 1e-09 instead")


def test_localize_param_values_are_read_as_yaml(tmp_path):
    from workbench.localize.cli import _param

    assert _param("f_scale=1e-1") == ("f_scale", 0.1)
    assert _param("loss=huber") == ("loss", "huber")
    with pytest.raises(argparse.ArgumentTypeError, match=r"^loss: not valid YAML: .* at line 1, column 4$"):
        _param("loss=[1,")
    with pytest.raises(argparse.ArgumentTypeError, match=r"^x: YAML aliases \(\*name\) would repeat"):
        _param("x=[" + ", ".join(bomb_anchors()) + "]")
    with pytest.raises(argparse.ArgumentTypeError, match=r"^expected KEY=VALUE\. Got '=+…=+' \(1,000 char"):
        _param("=" * 1000)


# ---- 4. values in error messages are cut (item 8) --------------------------------------------------


@pytest.mark.parametrize(
    "value",
    [None, True, 1.5, -1, "abc", "it's", b"ab", (), (1,), [1, (2, 3)], {1: {2: [3]}}, set(), {4},
     frozenset(), frozenset({5}), "x" * 100, list(range(30)), Path("a  b"), "a\nb"],
)
def test_a_short_value_is_shown_as_its_repr(value):
    assert value_excerpt(value) == repr(value)


@pytest.mark.parametrize(
    ("value", "shown"),
    [
        ("a" * 1_000_000, "'" + "a" * 60 + "…" + "a" * 20 + "' (1,000,000 characters)"),
        (b"b" * 500, "b'" + "b" * 60 + "'… (500 bytes)"),
        (list(range(100_000)),
         "[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 2… "
         "(list of 100,000 items)"),
        (10**5000, "<an integer of 16,610 bits>"),
    ],
    ids=["str", "bytes", "list", "int"],
)
def test_a_long_value_is_cut_to_an_excerpt_with_its_size(value, shown):
    assert value_excerpt(value) == shown


def test_an_input_error_cuts_a_huge_value_quickly():
    nested: list = ["lol"] * 9
    for _ in range(8):
        nested = [nested] * 9  # 9^9 strings, shared: the repr would be 3.9 GB
    exc = _timed(lambda: InputError("must be a string", file="s.yaml", field="name", value=nested))
    assert str(exc).startswith("s.yaml: name: must be a string. Got [[[[[[[[['lol', 'lol',")
    assert str(exc).endswith("… (list of 9 items) instead.") and len(str(exc)) < 200
    loop: list = []
    loop.append(loop)
    assert len(str(InputError("bad", value=loop))) < 200
    long_field = InputError("unknown key", file="s.yaml", field="k" * 10_000, show_value=False)
    assert str(long_field) == "s.yaml: " + "k" * 60 + "…" + "k" * 20 + ": unknown key"


@pytest.mark.parametrize("command", ["synth", "localize"])
def test_a_megabyte_value_in_a_site_gives_a_short_message(command, tmp_path, ward, guarded):
    site = site_file(tmp_path, "name: lab", SITE_BODY.replace("width: 0.6", "width: " + "a" * 1_000_000))
    argv, outputs = site_commands(tmp_path, ward, site)[command]
    r = guarded(argv, inputs=[site], outputs=outputs)
    r.expect_error(2, str(site), "landmarks[0].width", "must be a finite number", "(1,000,000 characters)")


# ---- 5. a declared image size above the limit (item 8) ---------------------------------------------


@pytest.mark.parametrize("command", CAMERA_COMMANDS)
@pytest.mark.parametrize("size", ["[100000, 100000]", "[20000, 5001]"])
def test_a_huge_camera_image_size_is_refused_before_rendering(size, command, tmp_path, ward, guarded):
    cam = camera_file(tmp_path, image_size=size)
    site = site_file(tmp_path, "name: lab")
    argv, outputs = site_commands(tmp_path, ward, site, camera=cam)[command]
    r = guarded(argv, inputs=[cam, site], outputs=outputs)
    r.expect_error(2, str(cam), "image_size", f"at most {MAX_IMAGE_PIXELS / 1e6:g} megapixels", size)


def test_image_size_messages():
    data = parse_yaml(CAMERA_TEXT)
    with pytest.raises(InputError, match=r"^c\.yaml: image_size: must be at most 100 megapixels; this is "
                                         r"100000 x 100000 = 10,000,000,000 pixels\. Got \[100000, 100000\] "
                                         r"instead\.$"):
        camera_from_mapping({**data, "image_size": [100000, 100000]}, file="c.yaml")
    at_limit = {**data, "image_size": [10000, 10000], "cx": 4999.5, "cy": 4999.5}
    assert camera_from_mapping(at_limit).width == 10000


# ---- 6. a camera mounted above the ceiling (item 9) ------------------------------------------------


@pytest.mark.parametrize("command", ["localize", "synth"])
def test_a_camera_above_the_ceiling_is_one_line_in_every_command(command, tmp_path, ward, guarded):
    cam = camera_file(tmp_path, mount_height="100")
    poses, out = tmp_path / "poses.csv", tmp_path / "out"
    argv, outputs = {
        "localize": (["localize", "--annotations", ward / "voc", "--site", "ward", "--camera", cam,
                      "--out", poses, "--quiet"], [poses]),
        "synth": (["synth", "ward", cam, out, "--images", "2", "--no-progress"], [out]),
    }[command]
    r = guarded(argv, inputs=[cam], outputs=outputs)
    r.expect_error(2, str(cam), "mount_height", "between the floor and the ceiling of site 'ward'",
                   "Got 100.0 instead")


def test_mount_height_messages():
    site, cam = load_site("ward"), replace(load_camera("robot-cam"), source="c.yaml")
    check_mount_height(replace(cam, mount_height=0.0), site)  # on the floor: fine for ranging
    check_mount_height(replace(cam, mount_height=2.8), site)
    message = (r"^c\.yaml: mount_height: the camera must be mounted between the floor and the ceiling of "
               r"site 'ward' \(wall height 2\.8 m; a higher room declares floor\.wall_height\)\. "
               r"Got 100\.0 instead\.$")
    with pytest.raises(InputError, match=message):
        check_mount_height(replace(cam, mount_height=100.0), site)
    with pytest.raises(InputError, match=r"Got 0\.0 instead"):
        check_mount_height(replace(cam, mount_height=0.0), site, rendering=True)


def test_a_box_that_puts_corners_behind_the_camera_is_gated_not_a_traceback(tmp_path, ward, guarded):
    """The root cause: Brent's method settled on the jump where corners pass behind the camera."""
    import csv

    site = write(tmp_path / "tall.yaml", (PRESETS / "site-ward.yaml").read_text()
                 .replace("wall_height: 2.8", "wall_height: 200"))
    cam = camera_file(tmp_path, mount_height="100")
    poses = tmp_path / "poses.csv"
    r = guarded(["localize", "--annotations", ward / "voc", "--site", site, "--camera", cam,
                 "--out", poses, "--quiet"], inputs=[site, cam], outputs=[poses])
    assert r.code == 0, r.err
    rows = list(csv.DictReader(poses.open()))
    assert len(rows) == 3 and all(row["status"] for row in rows)


# ---- photos the renderer reads: a site's appearance: and lwb synth --backgrounds (issue 15) -------------


def _hostile_photo(case: str, folder: Path, huge_png) -> Path:
    """A file named like a photo that is not one a reader may decode."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / ("front.png" if case == "huge-png" else "front.jpg")
    if case == "fifo":
        os.mkfifo(path)
    elif case == "huge-png":
        huge_png(path)
    elif case == "text-as-jpg":
        path.write_text("not an image\n", encoding="utf-8")
    elif case == "link-to-text":
        target = write(folder / "notes.txt", "not an image\n")
        path.symlink_to(target)
    return path


PHOTO_CASES = ("fifo", "huge-png", "text-as-jpg", "link-to-text")


@pytest.mark.parametrize("case", PHOTO_CASES)
def test_a_hostile_appearance_photo_is_refused_naming_the_field(case, tmp_path, huge_png, guarded):
    photo = _hostile_photo(case, tmp_path / "photos", huge_png)
    body = SITE_BODY.replace(
        "height: 1.8}", f"height: 1.8, appearance: {{front: photos/{photo.name}}}}}"
    )
    site = site_file(tmp_path, "name: lab", body)
    out = tmp_path / "out"
    argv = ["synth", site, "robot-cam", out, "--images", "2", "--no-progress"]
    guarded(argv, inputs=[site], outputs=[out]).expect_error(2, str(site), "landmarks[0].appearance.front")


@pytest.mark.parametrize("case", PHOTO_CASES)
def test_a_backgrounds_folder_of_hostile_files_is_refused(case, tmp_path, huge_png, guarded):
    folder = tmp_path / "backgrounds"
    _hostile_photo(case, folder, huge_png)
    out = tmp_path / "out"
    argv = ["synth", "ward", "robot-cam", out, "--images", "2", "--no-progress", "--backgrounds", folder]
    # one line naming the folder (no photo in it) or the photo that is a decompression bomb
    guarded(argv, inputs=[folder], outputs=[out]).expect_error(2, str(folder))


# ---- sites of many landmarks and wall points, and hostile numbers in every numeric field (issue 23) -------


def generated_site(n: int, wall_points: int = 0, *, rooms: bool = True) -> str:
    """A grid of ``n`` one-metre-apart landmarks between straight walls (and, with ``wall_points``, one
    wall of that many points along the far side), as a site file's text."""
    side = int(n**0.5) + 1
    w = side + 2.0
    lines = ["name: big", "units: m", f"floor: {{width: {w}, depth: {w + 1}}}", "landmarks:"]
    lines += [f"  - {{class: c{i}, x: {1 + i % side}, y: {1 + i // side}, width: 0.3, depth: 0.3, height: 1}}"
              for i in range(n)]
    lines.append("walls:")
    lines += [f"  - {{points: [[0.5, {r + 0.5}], [{w - 0.5}, {r + 0.5}]], thickness: 0.1}}"
              for r in range(side)]
    if wall_points:
        pts = ", ".join(f"[{0.25 + (w - 0.5) * k / wall_points:.6f}, {w + 0.5}]" for k in range(wall_points))
        lines.append(f"  - {{points: [{pts}], thickness: 0.05}}")
    if rooms:
        lines += ["rooms:", f"  - {{name: south, polygon: [[0, 0], [{w}, 0], [{w}, {w / 2}], [0, {w / 2}]]}}",
                  f"  - {{name: north, polygon: [[0, {w / 2}], [{w}, {w / 2}], [{w}, {w + 1}], "
                  f"[0, {w + 1}]]}}"]
    return "\n".join(lines) + "\n"


def test_a_site_of_thousands_of_landmarks_and_a_long_wall_loads_at_once(tmp_path):
    # A guard against the pairwise checks coming back (2,000 landmarks took minutes), not a speed goal:
    # benchmarks are for figures; this loads in well under a second.
    site = _timed(lambda: load_site(write(tmp_path / "big.yaml", generated_site(2000, 20000))))
    assert len(site) == 2000 and len(site.walls[-1].points) == 20000


def test_the_checks_of_a_large_site_still_name_the_first_problem(tmp_path):
    data = parse_yaml(generated_site(2000))
    data["landmarks"][1500]["x"] = data["landmarks"][1499]["x"] + 0.1  # onto its neighbour
    data["landmarks"][1700]["y"] = data["landmarks"][1700]["y"] - 0.5  # onto a wall
    with pytest.raises(InputError, match=r"landmarks\[1500\]: landmark overlaps landmarks\[1499\] \('c14"):
        _timed(lambda: site_from_mapping(data, file="s.yaml"))
    data["landmarks"][1500]["x"] += 0.5
    with pytest.raises(InputError, match=r"landmarks\[1700\]: walls\[\d+\] cuts through the landmark"):
        _timed(lambda: site_from_mapping(data, file="s.yaml"))


ROUND_FLOOR = "floor: {polygon: [" + ", ".join(
    f"[{3 + 3 * math.cos(k / 10):.5f}, {2.5 + 2.5 * math.sin(k / 10):.5f}]" for k in range(63)) + "]}"
SIZE_CASES = {  # case -> (the site text, the field, a needle), the cap lowered to 50 for the test
    "landmarks": (generated_site(60, rooms=False), "landmarks", "holds 60 landmarks; a site may hold at"),
    "wall-points": (generated_site(4, 80, rooms=False), "walls", "hold 86 points in all; a site may hold"),
    "floor-vertices": (SITE_BODY.replace("floor: {width: 6, depth: 5, wall_height: 2.8}", ROUND_FLOOR),
                       "floor.polygon", "holds 63 points; a site may hold at most 50"),
}


@pytest.mark.parametrize("command", ["localize", "trilaterate"])
@pytest.mark.parametrize("case", sorted(SIZE_CASES))
def test_a_site_past_the_size_caps_is_one_line(case, command, tmp_path, ward, guarded, monkeypatch):
    monkeypatch.setattr("workbench.core.site_parse.MAX_ITEMS", 50)
    text, field, needle = SIZE_CASES[case]
    site = write(tmp_path / "site.yaml", text)
    argv, outputs = site_commands(tmp_path, ward, site)[command]
    guarded(argv, inputs=[site], outputs=outputs).expect_error(2, str(site), f" {field}: ", needle)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("landmarks", 0, "x", 10**400), r"landmarks\[0\]\.x: must be a finite number\. Got <an integer of"),
        (("landmarks", 0, "width", 1e300), r"landmarks\[0\]\.width: must lie within 10,000 km \(1e7 m\)"),
        (("floor", "width", 2e7), r"floor\.width: must lie within 10,000 km"),
        (("landmarks", 1, "yaw", 1e308), r"landmarks\[1\]: landmark lies outside the floor|^$"),
    ],
    ids=["huge-int", "huge-width", "huge-floor", "huge-yaw"],
)
def test_huge_site_numbers_are_refused_in_one_line(change, message):
    data = parse_yaml(SITE_BODY)
    *path, key, value = change
    target = data
    for p in path:
        target = target[p]
    target[key] = value
    if message.endswith("|^$"):  # a yaw is an angle: any finite one is a turn
        load = site_from_mapping(data, file="s.yaml")
        assert len(load) == 2
        return
    with pytest.raises(InputError, match=message):
        site_from_mapping(data, file="s.yaml")


def test_an_id_that_is_another_landmarks_class_is_refused():
    data = parse_yaml(SITE_BODY)
    data["landmarks"][0]["id"] = "fridge-1"
    data["landmarks"][1]["id"] = "fridge"  # a shelf the fridge's detections would find
    with pytest.raises(InputError, match=r"^s\.yaml: landmarks\[1\]\.id: id is the class of landmarks\[0\] "
                                         r"\('fridge-1'\): that class's detections would name this landmark"):
        site_from_mapping(data, file="s.yaml")
    data["landmarks"][1]["id"] = "shelf-by-the-door"  # its own name: found by its class too
    site = site_from_mapping(data, file="s.yaml")
    assert site.landmark("shelf") is site.landmark("shelf-by-the-door")


def _ids_site(tmp_path: Path) -> Path:
    """The ward preset with an id on every landmark: its classes are still one landmark each."""
    text = (PRESETS / "site-ward.yaml").read_text()
    data = parse_yaml(text)
    for lm in data["landmarks"]:
        lm["id"] = f"{lm['class']}-1"
    return write(tmp_path / "ward-ids.yaml", dump_yaml(data))


@pytest.mark.parametrize("solver", ["ransac", "all"])
def test_localize_without_associate_on_a_site_whose_landmarks_carry_ids(solver, tmp_path, ward, guarded):
    import csv

    site = _ids_site(tmp_path)
    poses = tmp_path / "poses.csv"
    r = guarded(["localize", "--annotations", ward / "voc", "--site", site, "--camera", "robot-cam",
                 "--solver", solver, "--out", poses, "--quiet"], inputs=[site, ward], outputs=[poses])
    assert r.code == 0 and "Traceback" not in r.err, r.err
    rows = list(csv.DictReader(poses.open()))
    assert rows and any(row["status"] == "ok" for row in rows)


# Every numeric field of a site file, with the value a hostile file puts there; the reader answers
# with a site or one InputError, never another exception, and quickly.
NUMERIC_FIELDS = [
    ("floor", "width"), ("floor", "depth"), ("floor", "wall_height"),
    ("landmarks", 0, "x"), ("landmarks", 0, "y"), ("landmarks", 0, "z"), ("landmarks", 0, "width"),
    ("landmarks", 0, "depth"), ("landmarks", 0, "height"), ("landmarks", 0, "yaw"),
    ("landmarks", 1, "center_offsets", "vertex"),
    ("walls", 0, "thickness"), ("walls", 0, "height"),
    ("walls", 0, "points", 1, 0), ("walls", 0, "points", 0, 1),
    ("walls", 0, "openings", 0, "start"), ("walls", 0, "openings", 0, "end"),
    ("walls", 0, "openings", 0, "height"),
    ("rooms", 0, "polygon", 2, 1), ("units",),
]
PROPERTY_SITE = SITE_BODY + """walls:
  - {points: [[0, 2.5], [6, 2.5]], thickness: 0.12, openings: [{start: 2, end: 3}]}
rooms:
  - {name: south, polygon: [[0, 0], [6, 0], [6, 2.5], [0, 2.5]]}
  - {name: north, polygon: [[0, 2.5], [6, 2.5], [6, 5], [0, 5]]}
"""


def _hostile_numbers():
    from hypothesis import strategies as st

    special = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0, 0.0, -0.0, 10**400, -(10**30),
                               2**63, 1e-300, 5e-324, True, "1e3", None])
    return st.one_of(special, st.floats(allow_nan=True, allow_infinity=True), st.integers(-(10**20), 10**20))


def test_hostile_numbers_in_every_numeric_site_field_give_a_site_or_one_line():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    base = parse_yaml(PROPERTY_SITE)
    base["landmarks"][1]["center_offsets"] = {"vertex": 0.3, "vertical_edge": 0.2, "horizontal_edge": 0.1}

    picks = st.lists(st.tuples(st.sampled_from(NUMERIC_FIELDS), _hostile_numbers()), min_size=1, max_size=3)

    @settings(max_examples=40, deadline=None, derandomize=True)
    @given(picks=picks)
    def check(picks):
        import copy

        data = copy.deepcopy(base)
        for path, value in picks:
            target = data
            for p in path[:-1]:
                target = target[p]
            target[path[-1]] = value
        start = time.perf_counter()
        try:
            site = site_from_mapping(data, file="s.yaml")
        except InputError as exc:
            text = str(exc)
            assert text.startswith("s.yaml: ") and "\n" not in text and len(text) < 600, text
        else:
            assert len(site) == 2 and np.isfinite(site.floor).all() and np.isfinite(site.positions()).all()
        assert time.perf_counter() - start < 2

    check()


# ---- solver parameters from --param: hostile values are one line, not a TypeError -----------------------

PARAM_CASES = {  # --param KEY=VALUE -> a needle of the one error line
    "f_scale=nan": "f_scale must be a finite number. Got 'nan' instead",  # YAML reads nan as a string
    "f_scale=.nan": "f_scale must be a finite number. Got nan instead",
    "threshold=.inf": "threshold must be a finite number. Got inf instead",
    "loss=1": "loss must be a string. Got 1 instead",
    "max_rounds=0": "max_rounds must be at least 1. Got 0 instead",
    "max_rounds=1e308": "max_rounds must be an integer. Got 1e+308 instead",
    "min_inliers=[1]": "min_inliers must be an integer. Got [1] instead",
    "tie_ratio=1e308": "tie_ratio must be in (0, 1]. Got 1e+308 instead",
    "tie_ratio=99999999999999999999999": "tie_ratio must be in (0, 1]",
    "coarse=1e308": "coarse must be at most 10000 m. Got 1e+308 instead",
    "max_cells=0": "max_cells must be at least 1",
    "err=abc": "err must be a finite number. Got 'abc' instead",
}


@pytest.mark.parametrize("param", sorted(PARAM_CASES))
def test_a_hostile_solver_parameter_is_one_line(param, tmp_path, ward, guarded):
    poses = tmp_path / "poses.csv"
    argv = ["localize", "--annotations", ward / "voc", "--site", "ward", "--camera", "robot-cam",
            "--solver", "all", "--param", param, "--out", poses, "--quiet"]
    guarded(argv, inputs=[ward], outputs=[poses]).expect_error(2, "param", PARAM_CASES[param])
    assert not poses.exists()


@pytest.mark.parametrize(
    "value, finite",
    [
        (1, True), (-2.5, True), (np.float32(2.0), True), (np.int64(3), True), (10**300, True),
        (10**400, False), (float("nan"), False), (float("inf"), False), (-math.inf, False),
        (True, False), (np.bool_(True), False), ("1", False), (None, False), ([1.0], False),
    ],
)
def test_a_finite_number_is_a_real_number_a_float_can_hold(value, finite):
    assert finite_number(value) is finite
