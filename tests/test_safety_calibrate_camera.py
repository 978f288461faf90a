"""Safety suite, lwb calibrate-camera (issue 18): hostile photos, bad board options, outputs onto inputs.

Each case runs the command under the ``guarded`` harness: exit code 2, one error line naming the
file or option and the value, inputs unchanged, nothing written outside the outputs.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest


def _photo(path: Path, side: tuple[int, int] = (160, 120)) -> Path:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(cv2.imencode(path.suffix, np.full((side[1], side[0], 3), 128, np.uint8))[1].tobytes())
    return path


@pytest.fixture
def photos(tmp_path) -> Path:
    """Three grey photos with no board in them."""
    for i in range(3):
        _photo(tmp_path / "photos" / f"p{i}.png")
    return tmp_path / "photos"


def _argv(images, out, *extra):
    return ["calibrate-camera", *images, "--inner", "9x6", "--square", "25mm", "--out", out, *extra]


@pytest.mark.parametrize(
    "flag, value, needle",
    [
        ("--inner", "9", "--inner: must be COLSxROWS inner corners"),
        ("--inner", "1x1", "--inner: must count 2 to 60"),
        ("--inner", "9x6x2", "--inner"),
        ("--square", "25", "--square: must be a length with its unit"),
        ("--square", "=-25mm", "--square"),
        ("--square", "0mm", "--square: must be a positive length"),
        ("--square", "nanmm", "--square"),
        ("--board-thickness", "5", "--board-thickness"),
        ("--max-error", "-1", "--max-error must be a positive number of px"),
        ("--max-error", "nan", "--max-error"),
        ("--dictionary", "DICT_NOPE", "--marker and --dictionary go with --pattern charuco"),
    ],
)
def test_bad_options_are_one_line(photos, tmp_path, guarded, flag, value, needle):
    out = tmp_path / "cam.yaml"
    argv = _argv([photos], out, flag, value)
    if flag == "--inner":
        argv[argv.index("9x6")] = value
        argv = argv[:-2]
    elif flag == "--square":
        i = argv.index("25mm")
        argv[i - 1 : i + 1] = [f"--square{value}"] if value.startswith("=") else ["--square", value]
        argv = argv[:-2]
    r = guarded(argv, inputs=[photos], outputs=[out])
    r.expect_error(2, needle)
    assert not out.exists()


def test_an_unknown_charuco_dictionary_is_refused(photos, tmp_path, guarded):
    out = tmp_path / "cam.yaml"
    r = guarded(
        _argv([photos], out, "--pattern", "charuco", "--dictionary", "DICT_NOPE"),
        inputs=[photos],
        outputs=[out],
    )
    r.expect_error(2, "dictionary", "DICT_NOPE")


def test_photos_without_a_board_say_so(photos, tmp_path, guarded):
    out = tmp_path / "cam.yaml"
    r = guarded(_argv([photos], out), inputs=[photos], outputs=[out])
    r.expect_error(2, "IMAGES", "found in 0 of 3 photo(s)", "--inner")
    assert not out.exists()


def _hostile(case: str, folder: Path, huge_png) -> Path:
    path = folder / ("bad.png" if case != "text-as-jpg" else "bad.jpg")
    if case == "fifo":
        os.mkfifo(path)
    elif case == "huge-png":
        huge_png(path)
    elif case == "text-as-jpg":
        path.write_text("not an image\n", encoding="utf-8")
    elif case == "link-to-text":
        (folder / "notes.txt").write_text("not an image\n", encoding="utf-8")
        path.symlink_to(folder / "notes.txt")
    return path


@pytest.mark.parametrize("case", ["fifo", "huge-png", "text-as-jpg", "link-to-text"])
@pytest.mark.parametrize("where", ["views", "floor"])
def test_a_hostile_photo_is_refused_naming_it(photos, tmp_path, guarded, huge_png, case, where):
    bad = _hostile(
        case, photos if where == "views" else _photo(tmp_path / "floor" / "f.png").parent, huge_png
    )
    out = tmp_path / "cam.yaml"
    inputs = [photos] if where == "views" else [photos, bad.parent]
    argv = _argv([photos], out) if where == "views" else _argv([photos], out, "--floor", bad.parent)
    r = guarded(argv, inputs=inputs, outputs=[out])
    r.expect_error(2, str(bad))


def test_photos_of_two_sizes_are_refused(photos, tmp_path, guarded):
    other = _photo(photos / "z-large.png", (200, 150))
    out = tmp_path / "cam.yaml"
    r = guarded(_argv([photos], out), inputs=[photos], outputs=[out])
    r.expect_error(2, str(other), "200x150", "one camera at one resolution")


@pytest.mark.parametrize("flag", ["--out", "--plot", "--json"])
def test_an_output_onto_an_input_photo_is_refused(photos, tmp_path, guarded, flag):
    target = photos / "p0.png"
    out = tmp_path / "cam.yaml"
    argv = _argv([photos], out) if flag == "--out" else _argv([photos], out, flag, target)
    if flag == "--out":
        argv[argv.index(str(out)) if str(out) in argv else argv.index(out)] = target
    r = guarded(argv, inputs=[photos], outputs=[out])
    r.expect_error(2, flag)


def test_writing_over_the_base_camera_or_into_the_photo_folder_is_refused(photos, tmp_path, guarded):
    base = tmp_path / "base.yaml"
    presets = Path(__file__).resolve().parent.parent / "workbench" / "core" / "presets"
    base.write_text((presets / "camera-robot-cam.yaml").read_text())
    r = guarded(_argv([photos], base, "--base", base), inputs=[photos, base], outputs=[])
    r.expect_error(2, "--out", "--base")
    r = guarded(_argv([photos], photos / "cam.yaml"), inputs=[photos], outputs=[])
    r.expect_error(2, "--out", "IMAGES")
