"""Safety suite, lwb calibrate-camera (issue 18): hostile photos, bad board options, outputs onto inputs.

Each case runs the command under the ``guarded`` harness: exit code 2, one error line naming the
file or option and the value, inputs unchanged, nothing written outside the outputs.
"""

from __future__ import annotations

import math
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

    from workbench.localize.camera_calibration import report as camera_calibration_report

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


# ---- seeded properties: any number in any numeric setting is a clean error or valid settings ------

_HOSTILE = [0, -1, 1, 2, 3, 0.5, -0.0, 1e-300, 1e308, -1e308, 10**30, -(10**30)]
_HOSTILE += [math.nan, math.inf, -math.inf, True]


def _numbers():
    from hypothesis import strategies as st

    hostile = st.one_of(
        st.sampled_from(_HOSTILE),
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(-(10**40), 10**40),
    )
    plausible = st.one_of(st.floats(0, 10), st.integers(0, 20))  # many of them valid, some at the edges
    return st.one_of(hostile, plausible, plausible)


_SCALARS = [
    "square",
    "max_error",
    "k3_max_shift",
    "duplicate_px",
    "min_views",
    "min_coverage",
    "max_mount_spread",
    "max_angle_spread",
    "max_roll",
]
_PAIRS = ["inner", "coverage_grid", "mount_height_range", "pitch_range"]


def _settings_or_error(**fields):
    from workbench.core.errors import InputError
    from workbench.localize.camera_calibration.settings import CalibrationSettings

    try:
        settings = CalibrationSettings(**fields)
    except InputError as e:
        line = str(e)
        assert "\n" not in line and " must " in line and "Got " in line and line.endswith("instead."), line
        assert any(n in line or n.replace("_", "-") in line for n in fields), line  # it names the setting
        return None
    for name, value in fields.items():  # what is accepted is a finite number in its range
        if name == "k3":
            continue
        for v in value if isinstance(value, tuple) else (value,):
            assert math.isfinite(v), (name, value)
    return settings


def test_any_number_in_a_setting_is_a_clean_error_or_valid():
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    @settings(max_examples=60, deadline=2000, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(
        name=st.sampled_from(_SCALARS + _PAIRS),
        a=_numbers(),
        b=_numbers(),
        k3=st.sampled_from(["auto", "fit", "fix", "maybe", "", "AUTO"]),
    )
    def check(name, a, b, k3):
        value = (a, b) if name in _PAIRS else a
        got = _settings_or_error(**{name: value, "k3": k3})
        if got is not None:
            assert got.k3 in ("auto", "fit", "fix")
            if name == "inner":
                assert all(isinstance(v, int) and 3 <= v <= 60 for v in got.inner)
            if name == "square":
                assert 1e-6 <= got.square <= 2

    check()


def _text_settings(inner="9x6", square="25mm", max_error=1.0):
    """``_settings`` of the command line as typed: a settings object, or None after a clean error."""
    import argparse

    from workbench.core.errors import InputError
    from workbench.localize.cli.camera_calibration import _settings

    args = argparse.Namespace(inner=inner, square=square, max_error=max_error, drop_high_error=False)
    args.k3 = "auto"
    try:
        got = _settings(args)
    except InputError as e:
        line = str(e)
        assert "\n" not in line and any(f in line for f in ("--inner", "--square", "--max-error")), line
        return None
    assert min(got.inner) >= 3 and max(got.inner) <= 60 and 1e-6 <= got.square <= 2
    assert math.isfinite(got.max_error) and got.max_error > 0
    return got


def test_any_typed_square_is_a_clean_error_or_valid_settings():
    """--square as typed: numbers of any size and sign, with real and made-up units."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    units = st.sampled_from(["mm", "cm", "m", "in", "ft", "MM", " mm", "um", "furlongs", "", "mmm"])
    typed = st.sampled_from(["1e-300", "1e400", "nan", "inf", "-0", ".5", "5.", "0x10", "1_0", "1e-6"])
    number = st.one_of(_numbers().map(str), typed, st.floats(1e-8, 3).map(str))

    @settings(max_examples=60, deadline=2000, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(number=number, unit=units, error=_numbers())
    def check(number, unit, error):
        _text_settings(square=f"{number}{unit}", max_error=error)

    check()


def test_any_typed_inner_is_a_clean_error_or_valid_settings():
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    edges = st.sampled_from([-1, 0, 1, 2, 3, 60, 61, 10**30, 2**63])
    count = st.one_of(st.integers(3, 60), edges, st.integers(-(10**6), 10**6))

    @settings(max_examples=40, deadline=2000, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(cols=count, rows=count, sep=st.sampled_from(["x", "X", "×", " x ", "*", ""]))
    def check(cols, rows, sep):
        got = _text_settings(inner=f"{cols}{sep}{rows}")
        if got is not None:
            assert got.inner == (cols, rows)

    check()
