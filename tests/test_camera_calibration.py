"""lwb calibrate-camera (issue 18): boards, the renderer's truth, intrinsics, the floor mount, messages."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from workbench.core.board import Board, board_from_text, parse_inner, parse_length
from workbench.core.camera import Camera, Pose, load_camera
from workbench.core.errors import InputError
from workbench.datasets.synth.board import BoardRenderer, floor_views, random_views
from workbench.localize.camera_calibration.calibration import (
    BoardDetection,
    BoardDetector,
    CalibrationSettings,
    CameraCalibration,
    distortion_difference,
    mount_from_floor,
)
from workbench.localize.camera_calibration.report import distortion_shift

ROBOT = load_camera("robot-cam")
# robot-cam's lens at half the size (fast), mounted 0.8 m high looking 25 degrees down
SMALL = Camera(
    "small", 320, 240, ROBOT.fx / 2, ROBOT.fy / 2, 159.5, 119.5, ROBOT.distortion, 0.8, math.radians(-25)
)
BOARD = Board("chessboard", 9, 6, 0.025)


@pytest.fixture(scope="module")
def renderer() -> BoardRenderer:
    return BoardRenderer(SMALL, BOARD, supersample=3)


@pytest.fixture(scope="module")
def views(renderer) -> list[BoardDetection]:
    rng = np.random.default_rng(3)
    detector = BoardDetector(BOARD)
    found = [
        detector.detect(renderer.render(R, t, rng), f"v{i}")
        for i, (R, t) in enumerate(random_views(renderer, 12, rng))
    ]
    return [d for d in found if d is not None]


@pytest.fixture(scope="module")
def fitted(views) -> CameraCalibration:
    return CameraCalibration(CalibrationSettings(k3="fix")).fit(views, SMALL.image_size)


# ---- boards and their text ------------------------------------------------------------------


def test_board_corners_are_opencv_charuco_order():
    board = Board("charuco", 5, 4, 0.03)
    np.testing.assert_allclose(board.corners(), board.charuco().getChessboardCorners(), atol=1e-7)


def test_texture_top_left_square_is_black_inside_a_white_margin():
    tex = Board("chessboard", 3, 2, 0.01).texture(10, margin=1)
    assert tex.shape == (5 * 10, 6 * 10)
    assert tex[5, 5] == 255 and tex[15, 15] == 0 and tex[15, 25] == 255


@pytest.mark.parametrize("text, expected", [("9x6", (9, 6)), (" 7 X 5 ", (7, 5)), ("4×3", (4, 3))])
def test_parse_inner(text, expected):
    assert parse_inner(text) == expected


@pytest.mark.parametrize(
    "text, expected", [("25mm", 0.025), ("2.5 cm", 0.025), ("1in", 0.0254), ("0.03m", 0.03)]
)
def test_parse_length(text, expected):
    assert parse_length(text) == pytest.approx(expected)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: parse_inner("9"), r"--inner: must be COLSxROWS inner corners.*Got '9' instead"),
        (lambda: parse_inner("1x6"), r"must count 2 to 60 inner corners each way"),
        (lambda: parse_inner("61x6"), r"must count 2 to 60"),
        (
            lambda: parse_length("25"),
            r"--square: must be a length with its unit \(m, cm, mm, in, ft\).*Got '25'",
        ),
        (lambda: parse_length("25 furlongs"), r"must be a length with its unit"),
        (lambda: parse_length("-5mm"), r"must be a length with its unit"),
        (lambda: parse_length("0mm"), r"must be a positive length up to 2 m"),
        (lambda: parse_length("3m"), r"must be a positive length up to 2 m"),
        (
            lambda: parse_length("1m", field="--board-thickness", largest=0.2, zero=True),
            r"--board-thickness: must be a length from 0 up to 0.2 m",
        ),
        (
            lambda: board_from_text("checkers", "9x6", "25mm"),
            r"--pattern must be one of 'chessboard', 'charuco'",
        ),
        (
            lambda: Board("charuco", 9, 6, 0.02, dictionary="DICT_NOPE").charuco(),
            r"is not a cv2.aruco dictionary",
        ),
        (
            lambda: Board("charuco", 20, 20, 0.02, dictionary="DICT_4X4_50").charuco(),
            r"holds 50 markers; a board of 21 x 21 squares needs 220",
        ),
        (lambda: CalibrationSettings(max_error=0), r"--max-error must be a positive number of px"),
    ],
)
def test_bad_board_input_messages(call, match):
    with pytest.raises(InputError, match=match):
        call()


# ---- the renderer's truth -------------------------------------------------------------------


def test_same_seed_same_photo(renderer):
    ((R, t),) = random_views(renderer, 1, np.random.default_rng(5))
    a = renderer.render(R, t, np.random.default_rng(9))
    b = renderer.render(R, t, np.random.default_rng(9))
    assert np.array_equal(a, b)


def test_found_corners_match_the_rendered_truth_to_a_fraction_of_a_pixel(renderer):
    rng = np.random.default_rng(11)
    detector = BoardDetector(BOARD)
    for R, t in random_views(renderer, 3, rng):
        found = detector.detect(renderer.render(R, t, rng))
        truth = renderer.corners_px(R, t)
        err = min(np.abs(found.image_points - truth).max(), np.abs(found.image_points[::-1] - truth).max())
        assert err < 0.3  # squares of 10-25 px


def test_no_board_is_none():
    assert BoardDetector(BOARD).detect(np.full((120, 160, 3), 128, np.uint8)) is None


def test_a_partly_hidden_charuco_board_is_still_found():
    board = Board("charuco", 5, 4, 0.045, dictionary="DICT_4X4_50")
    r = BoardRenderer(SMALL, board, supersample=3)
    rng = np.random.default_rng(2)
    (bw, bh), z = board.size, SMALL.fx * board.size[0] / (0.7 * SMALL.width)  # 70 % of the width
    R = np.array([[1.0, 0, 0], [0, math.cos(0.3), -math.sin(0.3)], [0, math.sin(0.3), math.cos(0.3)]])
    t = np.array([0.0, 0.0, z]) - R @ [bw / 2, bh / 2, 0]
    image = r.render(R, t, rng)
    truth = r.corners_px(R, t)
    assert len(BoardDetector(board).detect(image).image_points) == len(truth)
    image[:, int(np.percentile(truth[:, 0], 70)) :] = 128  # hide the right part of the board
    found = BoardDetector(board).detect(image)
    assert found is not None and 6 <= len(found.image_points) < len(truth)
    ids = np.rint(found.object_points[:, :2] / board.square - 1).astype(int)
    expected = truth[ids[:, 1] * board.cols + ids[:, 0]]
    assert np.abs(found.image_points - expected).max() < 0.3


# ---- intrinsics --------------------------------------------------------------------------------


def test_calibration_recovers_the_true_camera(fitted, views):
    assert len(views) >= 10
    est = fitted.intrinsics()
    for key in ("fx", "fy"):
        assert est[key] == pytest.approx(getattr(SMALL, key), rel=0.01)
    for key in ("cx", "cy"):
        assert est[key] == pytest.approx(getattr(SMALL, key), abs=2.0)
    assert fitted.rms_ < 0.2 and fitted.view_rms_.shape == (len(views),)
    assert set(fitted.std_) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}
    assert all(v >= 0 for v in fitted.std_.values())
    diff = distortion_difference(
        SMALL.K, SMALL.dist_coeffs, fitted.camera_matrix_, fitted.dist_coeffs_, SMALL.image_size
    )
    assert diff.max() < 0.5
    u, v, shift = distortion_shift(SMALL.K, SMALL.dist_coeffs, SMALL.image_size)
    assert shift.shape == u.shape == v.shape and shift.max() > 1  # the lens moves the corners by pixels


def test_a_high_error_view_is_named_and_dropped_on_request(views):
    bad = replace(
        views[0],
        name="shaky.png",
        image_points=views[0].image_points
        + np.random.default_rng(0).normal(0, 3, views[0].image_points.shape),
    )
    kept = CameraCalibration(CalibrationSettings(max_error=1.0)).fit([bad, *views[1:]], SMALL.image_size)
    assert kept.high_error_ == ["shaky.png"] and not kept.dropped_
    assert any("shaky.png" in w and "--drop-high-error" in w for w in kept.warnings_)
    dropped = CameraCalibration(CalibrationSettings(max_error=1.0, drop_high_error=True)).fit(
        [bad, *views[1:]], SMALL.image_size
    )
    assert dropped.dropped_ == ["shaky.png"] and "shaky.png" not in [v.name for v in dropped.views_]
    assert dropped.rms_ < kept.rms_


def test_few_views_and_poor_coverage_warn(views):
    cal = CameraCalibration(CalibrationSettings(k3="fix")).fit(views[:3], SMALL.image_size)
    assert any("only 3 views" in w for w in cal.warnings_)
    assert any("cover" in w and "add views with the board near the edges" in w for w in cal.warnings_)
    assert cal.dist_coeffs_[4] == 0.0


def test_fewer_than_three_views_is_an_input_error(views):
    with pytest.raises(
        InputError, match=r"IMAGES: the board was found in 2 distinct photo\(s\); calibration needs at least"
    ):
        CameraCalibration().fit(views[:2], SMALL.image_size)


# ---- the mount ---------------------------------------------------------------------------------


def test_floor_photo_gives_height_and_pitch(fitted):
    board = Board("chessboard", 7, 5, 0.06)  # from 0.8 m up at 320x240, a 25 mm board is a few pixels
    renderer = BoardRenderer(SMALL, board, supersample=3)
    rng = np.random.default_rng(4)
    detector = BoardDetector(board)
    for R, t in floor_views(renderer, 2, rng):
        found = detector.detect(renderer.render(R, t, rng), "floor")
        m = mount_from_floor(found, fitted.camera_matrix_, fitted.dist_coeffs_)
        assert m.height == pytest.approx(SMALL.mount_height, abs=0.01)
        assert math.degrees(m.pitch) == pytest.approx(-25.0, abs=0.3)
        assert abs(math.degrees(m.roll)) < 0.3


@pytest.mark.parametrize("pitch, roll", [(-30.0, 0.0), (-10.0, 5.0), (10.0, -8.0)])
def test_mount_conventions_match_the_camera_file(renderer, pitch, roll):
    """Exact corners of a board on the floor from a camera at a known pitch and roll: the sign conventions."""
    cam = replace(SMALL, pitch=math.radians(pitch), distortion=(0.0,) * 5)
    R_wc, C = cam.world_to_camera(Pose(0.0, 0.0, 0.0))
    a = math.radians(roll)
    M = np.array(
        [[math.cos(a), math.sin(a), 0], [-math.sin(a), math.cos(a), 0], [0, 0, 1]]
    )  # right side down
    B = np.column_stack([[0, -1, 0], [-1, 0, 0], [0, 0, -1]]).astype(float)
    origin = np.array([2.0, 0.1, 0.0])
    R, t = M @ R_wc @ B, M @ R_wc @ (origin - C)
    pts = BOARD.corners() @ R.T + t
    uv = pts[:, :2] / pts[:, 2:] * [cam.fx, cam.fy] + [cam.cx, cam.cy]
    m = mount_from_floor(
        BoardDetection("f", cam.image_size, uv, BOARD.corners()), cam.K, cam.dist_coeffs, thickness=0.004
    )
    assert m.height == pytest.approx(0.804, abs=1e-6)
    assert math.degrees(m.pitch) == pytest.approx(pitch, abs=1e-6)
    assert math.degrees(m.roll) == pytest.approx(roll, abs=1e-6)


# ---- the commands ------------------------------------------------------------------------------


def _camera_file(tmp_path) -> str:
    from workbench.core.camera import save_camera

    path = tmp_path / "small.yaml"
    save_camera(SMALL, path)
    return str(path)


def test_synth_board_set_is_deterministic(tmp_path):
    from workbench.datasets.synth.board import BoardSetSettings, render_board_set

    board = Board("chessboard", 7, 5, 0.06)
    settings = BoardSetSettings(board=board, n_views=2, n_floor=1, seed=4, supersample=2, progress=False)
    for name in ("a", "b"):
        render_board_set(SMALL, tmp_path / name, settings)
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert {"truth.yaml", "board.yaml", "poses.csv"} <= {str(f) for f in files}
    assert len([f for f in files if f.suffix == ".png"]) == 3
    for f in files:
        if f.name != ".lwb-manifest.json":
            assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    assert load_camera(tmp_path / "a" / "truth.yaml").fx == SMALL.fx


@pytest.mark.slow
def test_calibrate_camera_command_end_to_end(tmp_path, capsys):
    import json

    import cv2

    from workbench.app.cli import main

    cam = _camera_file(tmp_path)
    board_set = tmp_path / "set"
    assert (
        main(
            [
                "synth",
                "-",
                cam,
                str(board_set),
                "--mode",
                "calibration-board",
                "--images",
                "10",
                "--floor-images",
                "1",
                "--board-inner",
                "7x5",
                "--board-square",
                "6cm",
                "--supersample",
                "3",
                "--no-progress",
            ]
        )
        == 0
    )
    cv2.imwrite(str(board_set / "views" / "blank.png"), np.full((240, 320), 128, np.uint8))
    out = tmp_path / "calibrated.yaml"
    capsys.readouterr()
    code = main(
        [
            "calibrate-camera",
            str(board_set / "views"),
            "--inner",
            "7x5",
            "--square",
            "60mm",
            "--floor",
            str(board_set / "floor"),
            "--k3",
            "fix",
            "--out",
            str(out),
            "--json",
            str(tmp_path / "cal.json"),
            "--name",
            "mine",
        ]
    )
    text = capsys.readouterr().out
    assert code == 0
    assert "found the board in 10 of 11 photos; skipped 1: blank.png" in text
    assert "mount from 1 floor photo(s)" in text and "roll" in text
    got = load_camera(out)
    assert got.name == "mine" and got.image_size == SMALL.image_size
    assert got.fx == pytest.approx(SMALL.fx, rel=0.01) and got.fy == pytest.approx(SMALL.fy, rel=0.01)
    assert got.mount_height == pytest.approx(0.8, abs=0.01)
    assert math.degrees(got.pitch) == pytest.approx(-25, abs=0.3)
    assert (tmp_path / "calibrated.png").stat().st_size > 10_000
    report = json.loads((tmp_path / "cal.json").read_text())
    assert report["skipped"] == ["blank.png"] and len(report["views"]) == 10 and report["mount"]["height"] > 0


def test_k3_auto_holds_a_k3_within_its_noise(views):
    auto = CameraCalibration().fit(views, SMALL.image_size)  # the true lens has k3 = 0
    assert auto.k3_fixed_ and auto.dist_coeffs_[4] == 0 and "not significant" in auto.k3_note_
    fit = CameraCalibration(CalibrationSettings(k3="fit")).fit(views, SMALL.image_size)
    assert not fit.k3_fixed_ and fit.dist_coeffs_[4] != 0 and fit.k3_note_.startswith("k3 fitted")
    with pytest.raises(InputError, match=r"--k3 must be one of auto, fit, fix. Got 'maybe' instead"):
        CalibrationSettings(k3="maybe")


# ---- --k3 auto: dropping k3 must not move the intrinsics unnoticed ----------------------------------

_FULL = {"fx": 457.0, "fy": 455.0, "cx": 320.0, "cy": 240.0, "k3": 0.4}
_STD = {"fx": 20.0, "fy": 20.0, "cx": 5.0, "cy": 5.0, "k3": 0.3}


@pytest.mark.parametrize(
    "held, std, hold, needle",
    [
        ({"fx": 447.0, "fy": 450.0, "cx": 321.0, "cy": 239.0}, _STD, True, "not significant"),
        ({"fx": 417.0, "fy": 455.0, "cx": 320.0, "cy": 240.0}, _STD, True, "not significant"),  # 2.0 sd
        ({"fx": 331.0, "fy": 330.0, "cx": 320.0, "cy": 240.0}, _STD, False, "fx 457.0 -> 331.0 px (6.3 sd)"),
        ({"fx": 457.0, "fy": 455.0, "cx": 320.0, "cy": 229.0}, _STD, False, "cy 240.0 -> 229.0 px (2.2 sd)"),
        ({"fx": 456.0, "fy": 455.0, "cx": 320.0, "cy": 240.0}, {**_STD, "fx": 0.0}, False, "fx"),
        ({"fx": 456.0, "fy": 455.0, "cx": 320.0, "cy": 240.0}, {**_STD, "fx": math.nan}, False, "fx"),
        ({"fx": 457.0, "fy": 455.0, "cx": 320.0, "cy": 240.0}, {**_STD, "fx": math.nan}, True, "held at 0"),
    ],
)
def test_k3_decision_keeps_k3_where_holding_it_moves_the_intrinsics(held, std, hold, needle):
    from workbench.localize.camera_calibration.calibration import k3_decision

    got_hold, note, warning = k3_decision(_FULL, std, {**held, "k3": 0.0}, 2.0)
    assert got_hold is hold and (warning is None) is hold
    assert needle in note
    if not hold:
        assert note.startswith("k3 fitted: 0.4 ± 0.3, kept although not significant")
        assert "more than 2 standard deviations" in warning and "add views" in warning


@pytest.fixture(scope="module")
def wide_views() -> list[BoardDetection]:
    """Three views through a wide lens (k3 = -0.06), as ``lwb synth --mode calibration-board --seed 6
    --images 3 --floor-images 0`` renders them: too few to pin the lens down."""
    cam = replace(SMALL, distortion=(-0.4, 0.2, 0.0, 0.0, -0.06))
    board = Board("chessboard", 7, 5, 0.04)
    r, rng = BoardRenderer(cam, board, supersample=2), np.random.default_rng(6)
    detector = BoardDetector(board)
    return [detector.detect(r.render(R, t, rng), f"v{i}") for i, (R, t) in enumerate(random_views(r, 3, rng))]


def test_k3_auto_keeps_k3_when_holding_it_would_move_fx(wide_views):
    auto = CameraCalibration().fit(wide_views, SMALL.image_size)
    fit = CameraCalibration(CalibrationSettings(k3="fit")).fit(wide_views, SMALL.image_size)
    fix = CameraCalibration(CalibrationSettings(k3="fix")).fit(wide_views, SMALL.image_size)
    k3, sd = fit.dist_coeffs_[4], fit.std_["k3"]
    assert abs(k3) < 3 * sd  # not significant: the old rule held it at 0 ...
    assert abs(fix.intrinsics()["fx"] - fit.intrinsics()["fx"]) > 3 * fit.std_["fx"]  # ... and moved fx
    assert not auto.k3_fixed_ and auto.intrinsics() == fit.intrinsics() and auto.std_ == fit.std_
    assert auto.k3_note_.startswith("k3 fitted") and "kept although not significant" in auto.k3_note_
    assert any("the intrinsics depend on k3" in w and "fx " in w for w in auto.warnings_)
    assert fix.dist_coeffs_[4] == 0 and not any("depend on k3" in w for w in fix.warnings_)


def test_k3_auto_still_holds_a_k3_that_moves_nothing(views):
    auto = CameraCalibration().fit(views, SMALL.image_size)
    fit = CameraCalibration(CalibrationSettings(k3="fit")).fit(views, SMALL.image_size)
    for key in ("fx", "fy", "cx", "cy"):
        assert abs(auto.intrinsics()[key] - fit.intrinsics()[key]) <= 2 * fit.std_[key]
    assert auto.k3_fixed_ and not any("depend on k3" in w for w in auto.warnings_)


# ---- the board's unit, repeated views ----------------------------------------------------------------


@pytest.mark.parametrize("square", [1e-6, 1e-4, 2.0])
def test_the_estimates_and_their_deviations_do_not_depend_on_the_boards_unit(views, square):
    """OpenCV's standard deviations collapsed to 0 for boards of micrometres (and k3 auto with them)."""
    k = square / BOARD.square
    scaled = [replace(v, object_points=v.object_points * k) for v in views]
    a = CameraCalibration(CalibrationSettings(k3="fit")).fit(views, SMALL.image_size)
    b = CameraCalibration(CalibrationSettings(k3="fit")).fit(scaled, SMALL.image_size)
    for key, value in a.intrinsics().items():
        assert b.intrinsics()[key] == pytest.approx(value, rel=1e-5, abs=1e-7)
        assert b.std_[key] == pytest.approx(a.std_[key], rel=1e-3, abs=1e-9)
    np.testing.assert_allclose(np.ravel(b.tvecs_), np.ravel(a.tvecs_) * k, rtol=1e-5)


def test_repeated_views_count_once(views):
    from workbench.localize.camera_calibration.calibration import unique_views

    rng = np.random.default_rng(1)
    copy = replace(views[0], name="copy.png")
    jitter = rng.normal(0, 0.05, views[1].image_points.shape)
    near = replace(views[1], name="near.png", image_points=views[1].image_points + jitter)
    moved = replace(views[2], name="moved.png", image_points=views[2].image_points + np.array([2.0, 0.0]))
    fewer = replace(  # other corners: another view
        views[3],
        name="fewer.png",
        image_points=views[3].image_points[:-1],
        object_points=views[3].object_points[:-1],
    )
    given = [*views[:4], copy, near, moved, fewer]
    kept, repeats = unique_views(given, 0.5)
    assert [v.name for v in kept] == [v.name for v in views[:4]] + ["moved.png", "fewer.png"]
    assert [(given[i].name, given[j].name) for i, j, _ in repeats] == [("copy.png", "v0"), ("near.png", "v1")]
    assert repeats[0][2] == 0 and 0 < repeats[1][2] < 0.5
    assert unique_views(given, 0.0)[1] == [(4, 0, 0.0)]  # 0: byte-identical photos only

    cal = CameraCalibration(CalibrationSettings(k3="fix", min_views=5)).fit(
        [*views[:4], copy, near], SMALL.image_size
    )
    assert len(cal.views_) == 4
    assert [d[:2] for d in cal.duplicates_] == [("copy.png", "v0"), ("near.png", "v1")]
    assert any("only 4 views" in w for w in cal.warnings_)
    assert any("2 photo(s) repeat another" in w and "copy.png = v0 (identical)" in w for w in cal.warnings_)
    with pytest.raises(InputError, match=r"found in 1 distinct photo\(s\) \(5 more repeat one of them"):
        CameraCalibration().fit([replace(views[0], name=f"c{i}") for i in range(6)], SMALL.image_size)


# ---- the mount's plausibility ---------------------------------------------------------------------


def _mount(height=0.8, pitch=-25.0, roll=0.0, name="f"):
    from workbench.localize.camera_calibration.calibration import MountEstimate

    return MountEstimate(name, height, math.radians(pitch), math.radians(roll), 0.1)


@pytest.mark.parametrize(
    "mounts, needles",
    [
        ([_mount()], []),
        ([_mount(0.80), _mount(0.81, -24.0, 1.0)], []),
        ([_mount(30e-6)], ["mount height 30 um lies outside 5 cm - 5 m", "check --square"]),
        ([_mount(30.5)], ["mount height 30.5 m lies outside", "check --square"]),
        ([_mount(0.45), _mount(1.05)], ["floor photos disagree (heights 45 cm to 1.05 m)", "did not move"]),
        ([_mount(pitch=-60.0), _mount(pitch=-45.0)], ["disagree (pitch -60.0 to -45.0 deg)"]),
        ([_mount(roll=-30.0), _mount(roll=40.0)], ["disagree (roll -30.0 to 40.0 deg)"]),
        ([_mount(pitch=-85.0)], ["pitch -85.0 deg lies outside [-70, 30] deg", "not held up to the camera"]),
        ([_mount(roll=20.0)], ["roll 20.0 deg exceeds 15 deg", "holds no roll"]),
    ],
)
def test_implausible_mounts_are_warned_of(mounts, needles):
    from workbench.localize.camera_calibration.calibration import combine_mounts, mount_warnings

    warnings = mount_warnings(mounts, combine_mounts(mounts), CalibrationSettings())
    assert len(warnings) == (1 if needles else 0), warnings
    for needle in needles:
        assert needle in warnings[0], (needle, warnings)


def test_k3_auto_on_three_synth_views_keeps_k3_and_says_why(tmp_path, capsys, monkeypatch):
    """``lwb synth --mode calibration-board`` renders of a wide lens, then ``lwb calibrate-camera``."""
    import json

    from workbench.app.cli import main
    from workbench.core.camera import save_camera
    from workbench.localize.camera_calibration import report as camera_calibration_report

    monkeypatch.setattr(camera_calibration_report, "plot_report", lambda cal, path, **kw: None)  # slow
    save_camera(replace(SMALL, distortion=(-0.4, 0.2, 0.0, 0.0, -0.06)), tmp_path / "wide.yaml")
    synth = ["synth", "-", tmp_path / "wide.yaml", tmp_path / "set", "--mode", "calibration-board"]
    synth += ["--images", "3", "--floor-images", "0", "--board-inner", "7x5", "--board-square", "4cm"]
    assert main([str(a) for a in [*synth, "--supersample", "2", "--seed", "6", "--no-progress"]]) == 0
    results = {}
    for k3 in ("auto", "fix"):
        out = tmp_path / k3
        argv = ["calibrate-camera", tmp_path / "set" / "views", "--inner", "7x5", "--square", "4cm"]
        argv += ["--k3", k3, "--out", out.with_suffix(".yaml"), "--json", out.with_suffix(".json")]
        assert main([str(a) for a in argv]) == 0
        results[k3] = json.loads(out.with_suffix(".json").read_text())
    text = capsys.readouterr().out
    auto, fix = results["auto"], results["fix"]
    assert "kept although not significant" in auto["k3"] and auto["intrinsics"]["k3"] != 0
    assert abs(auto["intrinsics"]["fx"] - fix["intrinsics"]["fx"]) > 3 * auto["std"]["fx"]
    assert any("the intrinsics depend on k3" in w for w in auto["warnings"])
    assert "warning: the intrinsics depend on k3" in text
