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
        ("--inner", "2x2", "--inner must count 3 to 60 inner corners each way"),  # OpenCV needs 3
        ("--inner", "2x9", "Got '2x9' instead"),
        ("--inner", "9x2", "Got '9x2' instead"),
        ("--inner", "61x6", "--inner: must count 2 to 60"),
        ("--inner", f"{10**30}x6", "--inner"),
        ("--square", "25", "--square: must be a length with its unit"),
        ("--square", "=-25mm", "--square"),
        ("--square", "0mm", "--square: must be a positive length"),
        ("--square", "nanmm", "--square"),
        ("--square", "1e-300mm", "--square must be the side of one square from 0.001 mm to 2 m"),
        ("--square", "0.0000001mm", "Got '1e-10 m' instead"),
        ("--square", "0", "--square: must be a length with its unit"),
        ("--square", "=-1mm", "--square"),
        ("--square", "infmm", "--square"),
        ("--square", "1e400mm", "--square: must be a positive length up to 2 m"),
        ("--square", "3m", "--square: must be a positive length up to 2 m"),
        ("--square", "25furlongs", "--square: must be a length with its unit"),
        ("--square", "25 mm mm", "--square"),
        ("--max-error", "inf", "--max-error"),
        ("--max-error", "1e308", None),  # a huge threshold is a valid one: the photos are refused next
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
    if needle is None:
        r.expect_error(2, "IMAGES", "found in 0 of 3")
    else:
        r.expect_error(2, needle)
    assert not out.exists()


@pytest.mark.parametrize("inner", ["2x2", "2x5", "5x2"])
def test_a_charuco_board_too_small_to_find_is_refused(photos, tmp_path, guarded, inner):
    out = tmp_path / "cam.yaml"
    argv = _argv([photos], out, "--pattern", "charuco")
    argv[argv.index("9x6")] = inner
    r = guarded(argv, inputs=[photos], outputs=[out])
    r.expect_error(2, "--inner must count 3 to 60", f"Got '{inner}' instead")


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


# ---- plausible-looking nonsense: a run that finishes, and warns ---------------------------------------


@pytest.fixture(scope="module")
def board_set(tmp_path_factory) -> Path:
    """``lwb synth --mode calibration-board``: 6 views and 2 floor photos of a 7x5 board of 6 cm squares
    through a 320x240 camera mounted 0.8 m high, pitched 25 degrees down."""
    import math

    from workbench.app.cli import main
    from workbench.core.camera import Camera, load_camera, save_camera

    robot = load_camera("robot-cam")
    root = tmp_path_factory.mktemp("boards")
    cam = Camera("small", 320, 240, robot.fx / 2, robot.fy / 2, 159.5, 119.5, robot.distortion, 0.8,
                 math.radians(-25))
    save_camera(cam, root / "small.yaml")
    argv = ["synth", "-", root / "small.yaml", root / "set", "--mode", "calibration-board", "--images", "6",
            "--floor-images", "2", "--board-inner", "7x5", "--board-square", "6cm", "--supersample", "2",
            "--seed", "7", "--no-progress"]
    assert main([str(a) for a in argv]) == 0
    return root / "set"


def _copies(folder: Path, photo: Path, n: int) -> Path:
    import shutil

    folder.mkdir()
    for i in range(n):
        shutil.copyfile(photo, folder / f"copy-{i}.png")
    return folder


def _warned(r, *needles: str) -> None:
    assert r.code == 0, r.err
    assert "Traceback" not in r.err and ": error: " not in r.err
    warnings = [line for line in r.out.splitlines() if line.startswith("warning: ")]
    for needle in needles:
        assert any(needle in w for w in warnings), (needle, warnings)


@pytest.mark.parametrize(
    "case, extra, needles",
    [
        ("sane", [], []),
        (
            "floor-at-views",
            ["--floor", "VIEWS"],
            ["6 floor photo(s) are also calibration views", "the 6 floor photos disagree (heights"],
        ),
        ("square-0.001mm", ["--square", "0.001mm"], ["lies outside 5 cm - 5 m: check --square"]),
        ("square-40in", ["--square", "40in"], ["the mount height 13.", "m lies outside 5 cm - 5 m"]),
        ("copied-floor", ["--floor", "FLOORCOPIES"], ["3 floor photo(s) repeat another", "(identical)"]),
        ("copied-views", ["COPIES"], ["6 photo(s) repeat another", "copy-0.png = view-000.png (identical)"]),
    ],
)
def test_implausible_results_are_written_with_a_warning(
    board_set, tmp_path, guarded, monkeypatch, case, extra, needles
):
    import json

    from workbench.localize import camera_calibration_report

    # the PNG report takes most of a run and is not what is tested: its text is cal.warnings_ too
    monkeypatch.setattr(camera_calibration_report, "plot_report", lambda cal, path, **kw: Path(path).touch())

    views, floor = board_set / "views", board_set / "floor"
    out, report = tmp_path / "out", tmp_path / "out" / "cal.json"
    out.mkdir()
    inputs = [board_set]
    extra = list(extra)
    if "COPIES" in extra:
        extra[extra.index("COPIES")] = _copies(tmp_path / "copies", views / "view-000.png", 6)
        inputs.append(tmp_path / "copies")
    if "FLOORCOPIES" in extra:
        extra[extra.index("FLOORCOPIES")] = _copies(tmp_path / "floorcopies", floor / "floor-000.png", 4)
        inputs.append(tmp_path / "floorcopies")
    extra = [views if a == "VIEWS" else a for a in extra]
    square = extra[extra.index("--square") + 1] if "--square" in extra else "60mm"
    extra = [a for i, a in enumerate(extra) if "--square" not in (a, extra[i - 1] if i else None)]
    floor_arg = [] if "--floor" in extra else ["--floor", floor]
    argv = ["calibrate-camera", views, *extra, "--inner", "7x5", "--square", square, *floor_arg,
            "--out", out / "cam.yaml", "--json", report, "--quiet"]
    r = guarded(argv, inputs=inputs, outputs=[out])
    _warned(r, *needles)
    written = json.loads(report.read_text())["warnings"]
    for needle in needles:
        assert any(needle in w for w in written), (needle, written)
    if case == "sane":
        assert not any("mount" in w or "repeat" in w or "k3" in w for w in written), written
    if case == "copied-views":
        assert "found the board in 12 of 12 photos (6 repeating another, counted once)" in r.out


def test_six_copies_of_one_photo_are_one_view(board_set, tmp_path, guarded):
    copies = _copies(tmp_path / "copies", board_set / "views" / "view-000.png", 6)
    out = tmp_path / "cam.yaml"
    r = guarded(["calibrate-camera", copies, "--inner", "7x5", "--square", "60mm", "--out", out],
                inputs=[copies], outputs=[out])
    r.expect_error(2, "IMAGES", "found in 1 distinct photo(s) (5 more repeat one of them")
    assert not out.exists()
