"""Safety suite, lwb track: hostile sources, detections lines, odometry and timestamps CSVs, outputs.

Each case runs under the ``guarded`` harness (exit code, one error line naming the file, field and
value, inputs unchanged, nothing written outside OUT).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from workbench.core.camera import Pose, load_camera
from workbench.core.site import load_site
from workbench.localize.projective import whole_boxes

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
        ('{"frame": 99999999999999999999999}\n{"frame": 0}', ("line 1.frame", "below 1,000,000,000", "99999999999999999999999")),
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
