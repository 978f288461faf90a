"""Safety suite, lwb track: hostile sources, detections lines, odometry and timestamps CSVs, outputs.

Each case runs under the ``guarded`` harness (exit code, one error line naming the file, field and
value, inputs unchanged, nothing written outside OUT).
"""

from __future__ import annotations

import csv
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from workbench.core.camera import Pose, load_camera
from workbench.core.errors import InputError
from workbench.core.site import load_site
from workbench.localize.ranging.projective import whole_boxes

SITE, CAMERA = load_site("clinic"), load_camera("robot-cam")


@pytest.fixture
def detections(tmp_path) -> Path:
    lines = []
    for i in range(3):
        pose = Pose(7.0 + 0.08 * i, 7.0, 0.0)
        seen = whole_boxes(SITE, CAMERA, pose)
        boxes = [{"class_name": lm.class_name, "box": list(b.to_array())} for lm, b in seen]
        lines.append(json.dumps({"frame": i, "detections": boxes}))
    path = tmp_path / "d.jsonl"
    path.write_text("\n".join(lines) + "\n")
    return path


def track(*extra) -> list:
    return ["track", "clinic", "robot-cam", *extra]


def test_a_missing_video_is_one_line_naming_it(tmp_path, detections, guarded):
    out = tmp_path / "out"
    r = guarded(track(tmp_path / "nowhere.mp4", "--detections", detections, "--out", out),
                inputs=[detections], outputs=[out])
    r.expect_error(2, "nowhere.mp4", "not found")
    assert not out.exists()


def test_a_fifo_source_is_refused_without_opening_it(tmp_path, detections, guarded):
    fifo = tmp_path / "cam.mp4"
    os.mkfifo(fifo)
    out = tmp_path / "out"
    guarded(track(fifo, "--detections", detections, "--out", out), inputs=[detections],
            outputs=[out]).expect_error(2, "cam.mp4")


def test_a_text_file_named_like_a_video_is_refused(tmp_path, detections, guarded):
    fake = tmp_path / "walk.mp4"
    fake.write_text("not a video\n")
    out = tmp_path / "out"
    guarded(track(fake, "--detections", detections, "--out", out), inputs=[fake, detections],
            outputs=[out]).expect_error(2, "walk.mp4", "cannot be opened as a video")


def test_a_video_of_another_size_than_the_camera_is_refused(tmp_path, detections, guarded):
    import cv2

    video = tmp_path / "small.mp4"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (320, 240))
    w.write(np.zeros((240, 320, 3), np.uint8))
    w.release()
    out = tmp_path / "out"
    guarded(track(video, "--detections", detections, "--out", out), inputs=[video, detections],
            outputs=[out]).expect_error(2, "small.mp4", "320 x 240", "640 x 480")


@pytest.mark.parametrize(
    "text, needles",
    [
        ("frame,dx,dy,dtheta_deg\n0,0,0,0\n1,0.1,oops,0\n", ("line 3: dy", "'oops'")),
        ("frame,dx,dy,dtheta_deg\n0,0,0,0\n1,0.1,0," + "9" * 400 + "\n",
         ("line 3: dtheta_deg", "characters")),
        ("frame,dx,dy,dtheta_deg\n0,0,0,0\n1,0.1,0," + "x" * 200_000 + "\n", ("line",)),
        ("a,b\n1,2\n", ("columns", "dx, dy, dtheta_deg")),
        ("\xff\xfe\x00bad", ("not UTF-8",)),
    ],
)
def test_a_bad_odometry_csv_names_file_line_and_field(tmp_path, detections, guarded, text, needles):
    odo = tmp_path / "odo.csv"
    odo.write_bytes(text.encode("latin-1") if text.startswith("\xff") else text.encode())
    out = tmp_path / "out"
    r = guarded(track("--detections", detections, "--odometry", odo, "--out", out),
                inputs=[odo, detections], outputs=[out])
    r.expect_error(2, "odo.csv", *needles)


@pytest.mark.parametrize(
    "line, needles",
    [
        ("[" * 5000 + "]" * 5000, ("line 1", "nesting")),
        ('{"detections": [{"class_name": "' + "x" * 100_000 + '", "box": [1, 2, 3, 4]}]}',
         ("line 1.detections[0].class_name", "characters")),
        ('{"detections": [{"class_name": "bed", "box": [1e400, 2, 3, 4]}]}', ("line 1.detections[0].box",)),
        ('{"detections": "' + "y" * 2_000_000 + '"}', ("line 1", "longer than")),
        ('{"frame": 99999999999999999999999}\n{"frame": 0}',
         ("line 1.frame", "below 1,000,000,000", "99999999999999999999999")),
    ],
)
def test_a_hostile_detections_file_is_one_line(tmp_path, guarded, line, needles):
    dets = tmp_path / "hostile.jsonl"
    dets.write_text(line + "\n")
    out = tmp_path / "out"
    guarded(track("--detections", dets, "--out", out), inputs=[dets], outputs=[out]).expect_error(
        2, "hostile.jsonl", *needles)


def test_a_fifo_as_detections_or_odometry_is_refused(tmp_path, detections, guarded):
    fifo = tmp_path / "odo.csv"
    os.mkfifo(fifo)
    out = tmp_path / "out"
    guarded(track("--detections", detections, "--odometry", fifo, "--out", out), inputs=[detections],
            outputs=[out]).expect_error(2, "odo.csv")
    guarded(track("--detections", fifo, "--out", out), inputs=[], outputs=[out]).expect_error(2, "odo.csv")


def test_decreasing_timestamps_are_refused(tmp_path, detections, guarded):
    times = tmp_path / "t.csv"
    times.write_text("time\n0\n0.2\n0.1\n")
    out = tmp_path / "out"
    guarded(track("--detections", detections, "--timestamps", times, "--out", out),
            inputs=[times, detections], outputs=[out]).expect_error(2, "t.csv", "line 4: time", "0.1")


def test_too_few_timestamps_name_the_file(tmp_path, detections, guarded):
    times = tmp_path / "t.csv"
    times.write_text("time\n0\n")
    out = tmp_path / "out"
    guarded(track("--detections", detections, "--timestamps", times, "--out", out),
            inputs=[times, detections], outputs=[out]).expect_error(2, "t.csv", "1 rows")


def test_out_inside_the_image_folder_is_refused(tmp_path, detections, guarded):
    import cv2

    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "0.png"), np.zeros((480, 640, 3), np.uint8))
    out = folder / "out"
    guarded(track(folder, "--detections", detections, "--out", out), inputs=[folder, detections],
            outputs=[out]).expect_error(2, "out", "SOURCE")


@pytest.mark.parametrize("name", ["../escape.mp4", "a/b.mp4", ""])
def test_a_video_name_that_is_not_one_file_in_out_is_refused(tmp_path, detections, guarded, name):
    import cv2

    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "0.png"), np.zeros((480, 640, 3), np.uint8))
    out = tmp_path / "out"
    guarded(track(folder, "--detections", detections, "--out", out, "--video", name),
            inputs=[folder, detections], outputs=[out]).expect_error(2, "--video")


def test_an_unknown_filter_setting_is_one_line(tmp_path, detections, guarded):
    out = tmp_path / "out"
    guarded(track("--detections", detections, "--out", out, "--param", "n_particle=10"),
            inputs=[detections], outputs=[out]).expect_error(2, "n_particle")


def test_model_without_source_is_refused(tmp_path, guarded):
    model = tmp_path / "m.onnx"
    model.write_bytes(b"x")
    out = tmp_path / "out"
    guarded(track("--model", model, "--out", out), inputs=[model], outputs=[out]).expect_error(2, "SOURCE")


@pytest.mark.parametrize("conf, needles", [
    ("0", ("--conf must be a score in (0, 1]", "Got 0.0 instead")),
    ("1.5", ("--conf must be a score in (0, 1]", "Got 1.5 instead")),
    ("nan", ("--conf must be a score in (0, 1]", "nan")),
    ("-inf", ("--conf must be a score in (0, 1]", "-inf")),
])
def test_a_hostile_conf_is_one_line(tmp_path, guarded, conf, needles):
    model, folder, out = tmp_path / "m.onnx", tmp_path / "frames", tmp_path / "out"
    model.write_bytes(b"x")
    folder.mkdir()
    guarded(track(folder, "--model", model, f"--conf={conf}", "--out", out), inputs=[model, folder],
            outputs=[out]).expect_error(2, *needles)


def test_conf_without_a_model_is_refused(tmp_path, detections, guarded):
    out = tmp_path / "out"
    guarded(track("--detections", detections, "--conf", "0.3", "--out", out), inputs=[detections],
            outputs=[out]).expect_error(2, "--conf goes with --model")


def test_an_image_of_another_size_in_the_folder_names_it(tmp_path, detections, guarded):
    import cv2

    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "0.png"), np.zeros((480, 640, 3), np.uint8))
    cv2.imwrite(str(folder / "1.png"), np.zeros((100, 100, 3), np.uint8))
    cv2.imwrite(str(folder / "2.png"), np.zeros((480, 640, 3), np.uint8))
    out = tmp_path / "out"
    guarded(track(folder, "--detections", detections, "--out", out), inputs=[folder, detections],
            outputs=[out]).expect_error(2, "1.png", "100 x 100")
    assert not out.exists()


PRESETS = Path(__file__).resolve().parent.parent / "workbench" / "core" / "presets"
ANCHORS = [f"l0: &a0 [{', '.join(['lol'] * 9)}]"] + [
    f"l{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)
]
ALIAS_BOMB = "description: {" + ", ".join(ANCHORS) + "}\nname: *a8\n"  # 9^9 strings in under 1 KB


@pytest.mark.parametrize(
    "case, needle",
    [
        ("alias-bomb", "aliases (*name)"),
        ("python-tag", "!!python/object"),
        ("deep-nesting", "nested too deeply"),
    ],
)
def test_a_hostile_site_yaml_is_refused_at_once(tmp_path, detections, guarded, case, needle):
    head = {
        "alias-bomb": ALIAS_BOMB,
        "python-tag": 'name: !!python/object/apply:os.system ["touch PWNED"]\n',
        "deep-nesting": "description: " + "[" * 20000 + "]" * 20000 + "\n",
    }[case]
    body = (PRESETS / "site-clinic.yaml").read_text().split("\n", 1)[1]  # less its name line
    site = tmp_path / "site.yaml"
    site.write_text(head + body)
    out = tmp_path / "out"
    guarded(["track", site, "robot-cam", "--detections", detections, "--out", out], inputs=[site, detections],
            outputs=[out]).expect_error(2, "site.yaml", needle)
    assert not (tmp_path / "PWNED").exists()


@pytest.mark.parametrize(
    "line, needles",
    [
        ("mount_height: 100", ("mount_height", "between the floor and the ceiling", "100")),
        ("image_size: [100000, 100000]", ("image_size", "megapixels")),
    ],
)
def test_a_hostile_camera_file_is_one_line(tmp_path, detections, guarded, line, needles):
    key = line.split(":")[0]
    text = [ln for ln in (PRESETS / "camera-robot-cam.yaml").read_text().splitlines()
            if not ln.startswith(f"{key}:")]
    cam = tmp_path / "cam.yaml"
    cam.write_text("\n".join([*text, line]) + "\n")
    out = tmp_path / "out"
    guarded(["track", "clinic", cam, "--detections", detections, "--out", out], inputs=[cam, detections],
            outputs=[out]).expect_error(2, "cam.yaml", *needles)


@pytest.mark.parametrize("prior", ["8,7", "8,7,90,-1", "8,x,90,1", "1e999,7,0,1"])
def test_a_bad_prior_is_one_line(tmp_path, detections, guarded, prior):
    out = tmp_path / "out"
    guarded(track("--detections", detections, "--out", out, "--prior", prior), inputs=[detections],
            outputs=[out]).expect_error(2, "--prior", prior)


# ---- hostile numbers against a rendered walk ------------------------------------------------------
# The baseline: a 60-frame `lwb synth clinic robot-cam W --mode path --kidnap 1`, its truth boxes as
# --detections, its odometry.csv and its poses.csv (as --timestamps); each case changes one thing.

FAST = ["--param", "n_particles=300", "--param", "min_particles=100", "--param", "max_particles=300",
        "--quiet"]


@pytest.fixture(scope="session")
def walk(tmp_path_factory) -> dict:
    """The rendered walk W and its truth boxes as detection lines (built once per session)."""
    from workbench.app.cli import main

    root = tmp_path_factory.mktemp("walk")
    w = root / "W"
    assert main(["synth", "clinic", "robot-cam", str(w), "--mode", "path", "--kidnap", "1", "--images", "60",
                 "--formats", "none", "--no-progress"]) == 0
    lines = []
    for i, text in enumerate((w / "groundtruth.jsonl").read_text().splitlines()):
        e = json.loads(text)
        boxes = [{"class_name": lm["class"], "score": 0.9, "box": lm["box"]} for lm in e["landmarks"]
                 if lm["annotated"]]
        lines.append({"frame": i, "image": e["image"], "detections": boxes})
    detections = root / "truth.jsonl"
    detections.write_text("".join(json.dumps(e) + "\n" for e in lines))
    return {"W": w, "lines": lines, "detections": detections, "odometry": w / "odometry.csv",
            "poses": w / "poses.csv", "images": w / "images"}


def _with_box(walk, tmp_path, **change) -> Path:
    """The detections with the first box of the first line that has one changed (``box``, ``score``)."""
    lines = json.loads(json.dumps(walk["lines"]))
    first = next(e for e in lines if e["detections"])
    first["detections"][0].update(change)
    path = tmp_path / "hostile.jsonl"
    path.write_text("".join(json.dumps(e) + "\n" for e in lines))
    return path


def _first_box_line(walk) -> int:
    return next(i for i, e in enumerate(walk["lines"]) if e["detections"]) + 1


def test_the_baseline_walk_tracks_and_writes_the_filters_tallies(walk, tmp_path, guarded):
    out = tmp_path / "out"
    r = guarded(track("--detections", walk["detections"], "--odometry", walk["odometry"], "--timestamps",
                      walk["poses"], "--out", out, *FAST[:-1]),
                inputs=[walk["W"], walk["detections"]], outputs=[out])
    assert r.code == 0, r.err
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    assert len(rows) == 60 and {r["skipped_motion"] for r in rows} <= {"0", "1"}
    assert all(r["dropped_boxes"].isdigit() for r in rows)
    assert "tracked 60 frames" in r.out and "outside the odometry" not in r.out


def test_synth_truth_lines_track_as_perfect_boxes(walk, tmp_path, guarded):
    out = tmp_path / "out"
    truth = walk["W"] / "groundtruth.jsonl"
    r = guarded(track("--detections", truth, "--out", out, *FAST), inputs=[walk["W"]], outputs=[out])
    assert r.code == 0, r.err
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    seen = [sum(1 for lm in e["detections"]) for e in walk["lines"]]
    assert [int(row["n_detections"]) for row in rows] == seen


def test_a_line_without_detections_or_truth_boxes_is_refused(tmp_path, guarded):
    dets = tmp_path / "other.jsonl"
    dets.write_text('{"frame": 0, "boxes": []}\n')
    out = tmp_path / "out"
    guarded(track("--detections", dets, "--out", out, *FAST), inputs=[dets],
            outputs=[out]).expect_error(2, "other.jsonl", "line 1", "no 'detections' list")


@pytest.mark.parametrize(
    "change, needles",
    [
        ({"box": [300, 200, 100, 250]}, (".box", "x1 < x2", "[300.0, 200.0, 100.0, 250.0]")),
        ({"box": [100, 200, 100, 250]}, (".box", "positive size")),
        ({"box": [100, 250, 300, 200]}, (".box", "y1 < y2")),
        ({"box": [-60, -50, -10, -5]}, (".box", "inside the camera's 640 x 480 image", "-60.0")),
        ({"box": [1e300, 1e300, 2e300, 2e300]}, (".box", "inside the camera's", "1e+300")),
        ({"score": -5}, (".score", "confidence in [0, 1]", "-5")),
        ({"score": 1e308}, (".score", "confidence in [0, 1]", "1e+308")),
        ({"score": float("nan")}, (".score", "finite number", "nan")),
    ],
)
def test_a_hostile_box_or_score_is_one_line_naming_its_line(walk, tmp_path, guarded, change, needles):
    dets = _with_box(walk, tmp_path, **change)
    out = tmp_path / "out"
    r = guarded(track("--detections", dets, "--out", out, *FAST), inputs=[dets], outputs=[out])
    r.expect_error(2, "hostile.jsonl", f"line {_first_box_line(walk)}.detections[0]", *needles)
    assert not out.exists()


@pytest.mark.parametrize(
    "text, needles",
    [
        ('{"frame": ' + "9" * 400 + "}\n", ("line 1.frame", "below 1,000,000,000", "bits")),
        ('{"frame": 0, "time": NaN}\n', ("line 1.time", "finite number of seconds", "nan")),
        ('{"frame": 0, "time": 1e300}\n', ("line 1.time", "1e+300")),
        ('{"frame": 0, "time": 5, "detections": []}\n{"frame": 1, "time": 4, "detections": []}\n',
         ("line 2.time", "times must increase", "4.0")),
        ('{"frame": 0, "time": 5, "detections": []}\n{"frame": 1, "time": 5, "detections": []}\n',
         ("line 2.time", "times must increase")),
        ("", ("holds no frames",)),
        ("\n\n  \n", ("holds no frames",)),
    ],
)
def test_a_hostile_detections_frame_or_time_is_one_line(tmp_path, guarded, text, needles):
    dets = tmp_path / "hostile.jsonl"
    dets.write_text(text)
    out = tmp_path / "out"
    guarded(track("--detections", dets, "--out", out, *FAST), inputs=[dets], outputs=[out]).expect_error(
        2, "hostile.jsonl", *needles)


def _lines_file(tmp_path, entries) -> Path:
    path = tmp_path / "lines.jsonl"
    path.write_text("".join(json.dumps(e) + "\n" for e in entries))
    return path


@pytest.mark.parametrize(
    "edit, needles",
    [
        ("past-the-end", ("line 61.frame", "past the end of the SOURCE folder (60 images)", "75")),
        ("unknown-image", ("line 4.image", "not in the SOURCE folder", "elsewhere.jpg")),
        ("same-image", ("line 5", "pairs with image 'clinic-s0-000003.jpg', as line 4 does")),
    ],
)
def test_lines_that_match_no_image_of_the_source_folder_are_refused(walk, tmp_path, guarded, edit, needles):
    lines = json.loads(json.dumps(walk["lines"]))
    if edit == "past-the-end":
        lines.append({"frame": 75, "detections": []})
    elif edit == "unknown-image":
        lines[3]["image"] = "elsewhere.jpg"
    else:
        lines[4]["image"] = lines[3]["image"]
    dets = _lines_file(tmp_path, lines)
    out = tmp_path / "out"
    guarded(track(walk["images"], "--detections", dets, "--out", out, *FAST),
            inputs=[walk["W"], dets], outputs=[out]).expect_error(2, "lines.jsonl", *needles)
    assert not out.exists()


def test_lines_pair_with_the_image_they_name_not_their_position(walk, tmp_path):
    """Every other frame's line, numbered 0, 1, 2, ...: each still belongs to the image it names."""
    from workbench.localize.tracking.inputs import FrameSource, read_detection_lines
    from workbench.localize.tracking.tracker import frames_from_lines

    kept = [dict(e, frame=k) for k, e in enumerate(walk["lines"][::2])]
    lines = read_detection_lines(_lines_file(tmp_path, kept), SITE, CAMERA)
    source = FrameSource(str(walk["images"]), CAMERA, fps=10.0, max_frames=12)
    frames = list(frames_from_lines(lines, None, source))
    assert [f.detections is not None for f in frames] == [True, False] * 6
    for f in frames[::2]:
        expected = walk["lines"][f.index]
        assert f.name == expected["image"] and len(f.detections) == len(expected["detections"])


def _odometry(walk, tmp_path, edit) -> Path:
    rows = list(csv.reader(walk["odometry"].open()))
    edit(rows)
    path = tmp_path / "odo.csv"
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    return path


def _set(row: int, column: str, value: str):
    def edit(rows):
        rows[row][rows[0].index(column)] = value
    return edit


def _shift_frames(by: int):
    def edit(rows):
        for r in rows[1:]:
            r[0] = str(int(r[0]) + by)
    return edit


def _duplicate_dx(rows):
    for r in rows:
        r.append(r[2])


@pytest.mark.parametrize(
    "edit, needles",
    [
        (_duplicate_dx, ("columns", "column 'dx' is given twice")),
        (_set(10, "dx", "nan"), ("line 11: dx", "finite number", "'nan'")),
        (_set(10, "dy", "-inf"), ("line 11: dy", "finite number", "'-inf'")),
        (_set(10, "dx", "1e154"), ("line 11: dx", "within ±1e+06 m", "'1e154'")),
        (_set(10, "dtheta_deg", "1e300"), ("line 11: dtheta_deg", "degrees", "'1e300'")),
        (_set(10, "frame", "9.5"), ("line 11: frame", "non-negative integer", "'9.5'")),
        (_set(10, "frame", "1e300"), ("line 11: frame", "non-negative integer", "'1e300'")),
        (_set(10, "frame", "8"), ("line 11: frame", "frames must increase", "'8'")),
        (_shift_frames(1000), ("frame", "frames 1000..1059 never meet the tracked frames 0..59")),
    ],
)
def test_hostile_odometry_is_one_line_naming_its_row(walk, tmp_path, guarded, edit, needles):
    odo = _odometry(walk, tmp_path, edit)
    out = tmp_path / "out"
    guarded(track("--detections", walk["detections"], "--odometry", odo, "--out", out, *FAST),
            inputs=[odo, walk["detections"]], outputs=[out]).expect_error(2, "odo.csv", *needles)


def test_odometry_that_never_meets_the_source_folders_frames_is_refused(walk, tmp_path, guarded):
    odo = _odometry(walk, tmp_path, _shift_frames(500))
    out = tmp_path / "out"
    guarded(track(walk["images"], "--detections", walk["detections"], "--odometry", odo, "--out", out, *FAST),
            inputs=[walk["W"], odo, walk["detections"]], outputs=[out]).expect_error(
        2, "odo.csv", "frames 500..559 never meet the tracked frames 0..59")


def test_odometry_that_meets_part_of_the_frames_is_counted(walk, tmp_path, guarded):
    odo = _odometry(walk, tmp_path, _shift_frames(40))
    out = tmp_path / "out"
    r = guarded(track("--detections", walk["detections"], "--odometry", odo, "--out", out, *FAST[:-1]),
                inputs=[odo, walk["detections"]], outputs=[out])
    assert r.code == 0, r.err
    assert "40 of 59 steps outside the odometry's record" in r.out


@pytest.mark.parametrize("step", ["10000", "1e6"])
def test_an_odometry_step_no_robot_makes_is_skipped_and_flagged(walk, tmp_path, guarded, step):
    odo = _odometry(walk, tmp_path, _set(30, "dx", step))
    out = tmp_path / "out"
    r = guarded(track("--detections", walk["detections"], "--odometry", odo, "--out", out, *FAST[:-1]),
                inputs=[odo, walk["detections"]], outputs=[out])
    assert r.code == 0, r.err
    assert "1 odometry steps skipped as glitches (beyond max_speed)" in r.out
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    assert [r["frame"] for r in rows if r["skipped_motion"] == "1"] == ["29"]  # the step from 29 to 30


def _times(walk, tmp_path, edit) -> Path:
    rows = list(csv.reader(walk["poses"].open()))
    edit(rows)
    path = tmp_path / "times.csv"
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    return path


def _gap(seconds: float):
    def edit(rows):
        col = rows[0].index("time")
        for r in rows[31:]:
            r[col] = f"{float(r[col]) + seconds:.6f}"
    return edit


@pytest.mark.parametrize(
    "edit, needles",
    [
        (_set(20, "time", "1.0"), ("line 21: time", "times must increase", "goes back from", "'1.0'")),
        (_set(20, "time", "1.800000"), ("line 21: time", "repeats the row before's 1.8")),
        (_set(20, "time", "nan"), ("line 21: time", "finite number", "'nan'")),
        (_set(20, "time", "inf"), ("line 21: time", "finite number")),
        (_set(20, "time", "1e300"), ("line 21: time", "within ±1e+10 seconds", "'1e300'")),
        (_gap(1.7e18), ("line 32: time", "within ±1e+10 seconds")),  # nanoseconds, not seconds
    ],
)
def test_hostile_timestamps_are_one_line_naming_their_row(walk, tmp_path, guarded, edit, needles):
    times = _times(walk, tmp_path, edit)
    out = tmp_path / "out"
    guarded(track("--detections", walk["detections"], "--timestamps", times, "--out", out, *FAST),
            inputs=[times, walk["detections"]], outputs=[out]).expect_error(2, "times.csv", *needles)


@pytest.mark.parametrize("gap", [3600.0, 86400.0])
def test_a_gap_of_an_hour_or_a_day_is_predicted_across_once(walk, tmp_path, guarded, gap):
    times = _times(walk, tmp_path, _gap(gap))
    out = tmp_path / "out"
    r = guarded(track("--detections", walk["detections"], "--odometry", walk["odometry"], "--timestamps",
                      times, "--out", out, *FAST[:-1]),
                inputs=[times, walk["W"], walk["detections"]], outputs=[out])
    assert r.code == 0, r.err
    assert f"1 gaps of more than 10 s between frames (the longest {gap:,.0f} s)" in r.out
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    assert len(rows) == 60 and float(rows[30]["time"]) - float(rows[29]["time"]) == pytest.approx(gap + 0.1)


@pytest.mark.parametrize(
    "extra, needles",
    [
        (["--fps", "0.001"], ("--fps", "[0.1, 1000]", "0.001")),
        (["--fps", "1e-9"], ("--fps", "1e-09")),
        (["--fps", "1e9"], ("--fps", "1000000000.0")),
        (["--fps", "nan"], ("--fps", "nan")),
        (["--fps", "0"], ("--fps",)),
        (["--seed", "-1"], ("--seed must be an integer in [0, 4,294,967,295]", "Got -1 instead")),
        (["--seed", "1" + "0" * 30], ("--seed",)),
        (["--max-frames", "1" + "0" * 30], ("--max-frames",)),
        (["--prior", "8,7,90,1e4"], ("--prior", "sigma", "diagonal (33.11)", "10000.0 m", "'8,7,90,1e4'")),
        (["--prior", "8,7,90,1e15"], ("--prior", "sigma", "1000000000000000.0 m", "'8,7,90,1e15'")),
        (["--prior", "100008,7,90,1"], ("--prior", "on its floor ([0, 30] x [0, 14] m)", "100008,7,90,1")),
        (["--prior=-5,7,90,1"], ("--prior", "on its floor", "-5,7,90,1")),
        (["--prior", "8,7,90,1,1e15"], ("--prior", "degrees up to 360", "1000000000000000.0 degrees")),
    ],
)
def test_hostile_options_are_one_line_naming_the_option(walk, tmp_path, guarded, extra, needles):
    out = tmp_path / "out"
    guarded(track("--detections", walk["detections"], "--out", out, *extra, *FAST),
            inputs=[walk["detections"]], outputs=[out]).expect_error(2, *needles)
    assert not out.exists()


@pytest.mark.parametrize("index", ["1" + "0" * 23, "10000", "²"])
def test_a_camera_index_out_of_range_is_one_line(walk, tmp_path, guarded, index):
    out = tmp_path / "out"
    r = guarded(track(index, "--detections", walk["detections"], "--out", out, *FAST),
                inputs=[walk["detections"]], outputs=[out])
    r.expect_error(2, "SOURCE" if index.isascii() else "²")


@pytest.mark.parametrize(
    "name, needles",
    [
        ("x.txt", ("--video", ".mp4", "'x.txt'")),
        ("x", ("--video", ".mp4")),
        ("clip.webm", ("--video", "'clip.webm'")),
        ("trajectory.csv", ("--video", "writes itself", "'trajectory.csv'")),
        ("Trajectory.TUM", ("--video", "writes itself")),
        (".lwb-manifest.json", ("--video", "writes itself")),
    ],
)
def test_a_video_name_opencv_cannot_write_or_that_the_command_writes_is_refused(walk, tmp_path, guarded, name,
                                                                                needles):
    out = tmp_path / "out"
    guarded(track(walk["images"], "--detections", walk["detections"], "--out", out, "--video", name, *FAST),
            inputs=[walk["W"], walk["detections"]], outputs=[out]).expect_error(2, *needles)
    assert not out.exists()


def test_a_video_over_an_input_is_refused(walk, tmp_path, guarded):
    import shutil

    out = tmp_path / "out"
    out.mkdir()
    shutil.copy(walk["detections"], out / "annotated.mp4")  # an input where the video would go
    r = guarded(track(walk["images"], "--detections", out / "annotated.mp4", "--out", out, "--overwrite",
                      "--video", *FAST), inputs=[walk["W"], out / "annotated.mp4"], outputs=[out])
    r.expect_error(2, "annotated.mp4", "inputs are never modified")


# ---- seeded properties: every numeric field of the three readers ----------------------------------

NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from([0, -0.0, 1e308, -1e308, 1e-308, 10**400, -(10**400), 2**63, 639.5, 0.5]),
)
PROPERTY = settings(max_examples=40, deadline=2000, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def _clean(err: InputError, file: str, field: str) -> None:
    text = str(err)
    assert "\n" not in text and len(text) < 600, text
    assert file in text and field in text, text


@given(field=st.sampled_from(["frame", "time", "width", "height", "x1", "y1", "x2", "y2", "score"]),
       value=NUMBERS)
@PROPERTY
def test_any_number_in_any_detections_field_is_read_or_refused_cleanly(field, value):
    from workbench.localize.tracking.inputs import MAX_FRAME, MAX_SECONDS, read_detection_lines

    box = {"x1": 100, "y1": 100, "x2": 200, "y2": 220}
    entry = {"frame": 3, "time": 0.3, "width": 640, "height": 480}
    det = {"class_name": "bed", "score": 0.8}
    (box if field in box else det if field == "score" else entry)[field] = value
    det["box"] = [box[k] for k in ("x1", "y1", "x2", "y2")]
    text = json.dumps({**entry, "detections": [det]}) + "\n"  # NaN, Infinity, huge integers: as json writes
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "d.jsonl"
        path.write_text(text)
        try:
            (ln,) = read_detection_lines(path, SITE, CAMERA)
        except InputError as err:
            _clean(err, "d.jsonl", "line 1" + ("" if field in ("frame", "time", "width", "height")
                                               else ".detections[0]"))
            return
    assert 0 <= ln.frame < MAX_FRAME and abs(ln.time) <= MAX_SECONDS
    b = ln.detections.boxes[0]
    assert np.isfinite(b).all() and b[0] < b[2] and b[1] < b[3] and b.min() >= -1 and b.max() <= 641
    assert 0 <= ln.detections.scores[0] <= 1


@given(field=st.sampled_from(["frame", "time", "dx", "dy", "dtheta_deg"]), value=NUMBERS,
       poses=st.booleans())
@PROPERTY
def test_any_number_in_any_odometry_field_is_read_or_refused_cleanly(field, value, poses):
    from workbench.localize.tracking.inputs import read_odometry

    names = ("x", "y", "heading_deg") if poses else ("dx", "dy", "dtheta_deg")
    key = "frame" if field == "frame" else "time"
    column = dict(zip(("dx", "dy", "dtheta_deg"), names)).get(field, field)
    rows = [{key: k if key == "frame" else k / 10, names[0]: 0.1 * k, names[1]: 0.0, names[2]: 1.0}
            for k in range(4)]
    rows[2][column] = value
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "o.csv"
        with path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, [key, *names])
            w.writeheader()
            w.writerows(rows)
        try:
            odo = read_odometry(path, SITE)
        except InputError as err:
            _clean(err, "o.csv", f"line 4: {column}" if column in rows[2] and column != key else "")
            return
    assert np.isfinite(odo.poses).all() and np.isfinite(odo.key).all()
    m = odo.between(0, 0.0, 3, 0.3)
    assert m is None or np.isfinite([m.x, m.y, m.theta]).all()


@given(values=st.lists(NUMBERS, min_size=1, max_size=6))
@PROPERTY
def test_any_numbers_as_timestamps_are_read_or_refused_cleanly(values):
    from workbench.localize.tracking.inputs import MAX_SECONDS, read_timestamps

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "t.csv"
        path.write_text("frame,time\n" + "".join(f"{k},{v}\n" for k, v in enumerate(values)))
        try:
            times = read_timestamps(path)
        except InputError as err:
            _clean(err, "t.csv", ": time")
            return
    assert np.isfinite(times).all() and (np.abs(times) <= MAX_SECONDS).all() and (np.diff(times) > 0).all()


@pytest.mark.parametrize(
    "det, needles",
    [
        ({"class_name": "bed", "box": [10, 10, 700, 50], "score": 0.5},
         ("[1].detections[0].box", "640 x 480")),
        ({"class_name": "bed", "box": [10, 10, 50, 50], "score": 7}, ("[1].detections[0].score", "[0, 1]")),
    ],
)
def test_an_lwb_predict_json_is_held_to_the_same_box_rules(tmp_path, guarded, det, needles):
    dets = tmp_path / "pred.json"
    dets.write_text(json.dumps({"images": [{"image": "a.jpg", "detections": []},
                                           {"image": "b.jpg", "detections": [det]}]}))
    out = tmp_path / "out"
    guarded(track("--detections", dets, "--out", out, *FAST), inputs=[dets], outputs=[out]).expect_error(
        2, "pred.json", *needles)


def test_boxes_past_the_filters_cap_are_dropped_and_counted(walk, tmp_path, guarded):
    lines = json.loads(json.dumps(walk["lines"]))
    lines[5]["detections"] = [{"class_name": "bed", "score": 0.5, "box": [10 + 5 * k, 100, 60 + 5 * k, 200]}
                              for k in range(100)]
    dets = _lines_file(tmp_path, lines)
    out = tmp_path / "out"
    r = guarded(track("--detections", dets, "--out", out, "--param", "max_boxes=40", *FAST[:-1]),
                inputs=[dets], outputs=[out])
    assert r.code == 0, r.err
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    assert int(rows[5]["dropped_boxes"]) >= 60 and sum(int(r["dropped_boxes"]) for r in rows) >= 60
    assert "boxes left out (beyond max_boxes" in r.out
