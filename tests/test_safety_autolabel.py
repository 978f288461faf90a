"""Safety suite, lwb autolabel: hostile trajectories, sources, settings, models and outputs.

Each case runs under the ``guarded`` harness (exit code, one error line naming the file, field and
value, inputs unchanged, nothing written outside OUT).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

HEADER = "time,x,y,heading_deg,cov_xx,cov_xy,cov_yy,cov_tt,status,frame,image\n"
CAMERA = """name: small
units: m
image_size: [160, 120]
fx: 130.0
fy: 130.0
cx: 79.5
cy: 59.5
distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
mount_height: 1.2
pitch: 0.0
"""


@pytest.fixture
def walk(tmp_path) -> dict[str, Path]:
    """Three grey 160 x 120 frames, a camera for them and a confident trajectory in the ward."""
    import cv2

    images = tmp_path / "frames"
    images.mkdir()
    for i in range(3):
        cv2.imwrite(str(images / f"f{i}.jpg"), np.full((120, 160, 3), 120, np.uint8))
    cam = tmp_path / "cam.yaml"
    cam.write_text(CAMERA)
    traj = tmp_path / "trajectory.csv"
    traj.write_text(HEADER + "".join(f"{i / 10},{2 + 0.1 * i},3,0,0.001,0,0.001,1,tracking,{i},f{i}.jpg\n"
                                     for i in range(3)))
    return {"images": images, "camera": cam, "trajectory": traj}


def autolabel(walk, out, *extra, trajectory=None) -> list:
    return ["autolabel", "ward", walk["camera"], walk["images"], "--trajectory",
            trajectory or walk["trajectory"], "--out", out, "--quiet", *extra]


def inputs_of(walk) -> list[Path]:
    return [walk["images"], walk["camera"], walk["trajectory"]]


def test_the_baseline_labels_every_frame(walk, tmp_path, guarded):
    out = tmp_path / "DS"
    r = guarded(autolabel(walk, out)[:-1], inputs=inputs_of(walk), outputs=[out])
    assert r.code == 0, r.err
    assert "labelled 3 of 3 frames" in r.out


@pytest.mark.parametrize("rows, needles", [
    ("0,oops,3,0,0.001,0,0.001,1,tracking,0,f0.jpg\n", ("row 2", "x", "'oops'")),
    ("0,2,3,0,-1,0,0.001,1,tracking,0,f0.jpg\n", ("row 2", "cov_xx", "variance")),
    ("0,2,3,0,0.001,0,0.001,1,asleep,0,f0.jpg\n", ("row 2: status", "'asleep'")),
    ("0,2,3,0,0.001,0,0.001,1,tracking,zero,f0.jpg\n", ("row 2: frame", "'zero'")),
    ("0,2,3,0,0.001,0,0.001,1,tracking,0,f0.jpg\n0,2,3,0,0.001,0,0.001,1,tracking,1,f1.jpg\n", ("time",)),
    ("0,2,3,0,0.001,0,0.001,1,tracking,0,f0.jpg\n", ()),  # placeholder: replaced by a binary file below
])
def test_a_broken_trajectory_is_refused_naming_row_and_column(walk, tmp_path, guarded, rows, needles):
    traj = tmp_path / "bad.csv"
    if not needles:
        traj.write_bytes(b"\xff\xfe\x00\x01binary")
        needles = ("bad.csv",)
    else:
        traj.write_text(HEADER + rows)
    out = tmp_path / "DS"
    guarded(autolabel(walk, out, trajectory=traj), inputs=[*inputs_of(walk), traj],
            outputs=[out]).expect_error(2, "bad.csv", *needles)
    assert not out.exists()


def test_a_trajectory_of_another_walk_is_refused(walk, tmp_path, guarded):
    traj = tmp_path / "other.tum"
    traj.write_text("100.0 2 3 1.2 0 0 0 1\n100.1 2 3 1.2 0 0 0 1\n")
    out = tmp_path / "DS"
    guarded(autolabel(walk, out, trajectory=traj), inputs=[*inputs_of(walk), traj],
            outputs=[out]).expect_error(2, "other.tum", "meets none of the 3 frames")
    assert not out.exists()


def test_a_missing_trajectory_is_named(walk, tmp_path, guarded):
    out = tmp_path / "DS"
    guarded(autolabel(walk, out, trajectory=tmp_path / "none.csv"), inputs=inputs_of(walk),
            outputs=[out]).expect_error(2, "none.csv")


@pytest.mark.parametrize("flag, value, needle", [
    ("--max-sigma", "0", "--max-sigma"),
    ("--max-sigma", "nan", "--max-sigma"),
    ("--min-visible", "2", "--min-visible"),
    ("--iou", "-1", "--iou"),
    ("--min-gap", "0", "--min-gap"),
    ("--val-fraction", "1", "--val-fraction"),
    ("--fps", "0", "--fps"),
    ("--conf", "7", "--conf"),
    ("--appearance-quantile", "0.7", "--appearance-quantile"),
    ("--appearance-quantile", "nan", "--appearance-quantile"),
    ("--shift-gate", "-1", "--shift-gate"),
    ("--shift-gate", "inf", "--shift-gate"),
    ("--shift-gate", "1000", "--shift-gate"),
    ("--max-frames", "0", "--max-frames"),
])
def test_settings_out_of_range_name_their_flag(walk, tmp_path, guarded, flag, value, needle):
    out = tmp_path / "DS"
    guarded(autolabel(walk, out, flag, value), inputs=inputs_of(walk), outputs=[out]).expect_error(
        2, needle, value)


@pytest.mark.parametrize("source, needle", [("0", "camera"), ("nowhere", "nowhere")])
def test_a_camera_index_or_a_missing_source_is_refused(walk, tmp_path, guarded, source, needle):
    out = tmp_path / "DS"
    argv = autolabel(walk, out)
    argv[3] = tmp_path / source if source != "0" else source
    guarded(argv, inputs=inputs_of(walk), outputs=[out]).expect_error(2, needle)


def test_a_frame_of_another_size_is_named(walk, tmp_path, guarded):
    import cv2

    cv2.imwrite(str(walk["images"] / "f1.jpg"), np.zeros((50, 60, 3), np.uint8))
    out = tmp_path / "DS"
    guarded(autolabel(walk, out), inputs=inputs_of(walk), outputs=[out]).expect_error(2, "f1.jpg", "60 x 50")
    assert not out.exists()


def test_a_model_that_is_no_model_is_refused(walk, tmp_path, guarded):
    model = tmp_path / "m.onnx"
    model.write_bytes(b"not a model at all")
    out = tmp_path / "DS"
    guarded(autolabel(walk, out, "--model", model), inputs=[*inputs_of(walk), model],
            outputs=[out]).expect_error(2, "m.onnx")


def test_a_detections_line_naming_another_image_is_refused(walk, tmp_path, guarded):
    dets = tmp_path / "d.jsonl"
    dets.write_text('{"frame": 0, "image": "elsewhere.jpg", "detections": []}\n')
    out = tmp_path / "DS"
    guarded(autolabel(walk, out, "--detections", dets), inputs=[*inputs_of(walk), dets],
            outputs=[out]).expect_error(2, "d.jsonl", "image", "elsewhere.jpg")


def test_out_inside_the_source_is_refused(walk, guarded):
    out = walk["images"] / "DS"
    guarded(autolabel(walk, out), inputs=inputs_of(walk), outputs=[out]).expect_error(2, "--out", "input")


def test_a_full_out_needs_overwrite_and_overwrite_replaces_only_its_own(walk, tmp_path, guarded):
    out = tmp_path / "DS"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    guarded(autolabel(walk, out), inputs=[*inputs_of(walk), out / "mine.txt"], outputs=[]).expect_error(
        2, "DS")
    guarded(autolabel(walk, out, "--overwrite"), inputs=[*inputs_of(walk), out / "mine.txt"],
            outputs=[]).expect_error(2, "DS")
    assert (out / "mine.txt").read_text() == "keep me"
    again = tmp_path / "again"
    assert guarded(autolabel(walk, again), inputs=inputs_of(walk), outputs=[again]).code == 0
    assert guarded(autolabel(walk, again, "--overwrite"), inputs=inputs_of(walk), outputs=[again]).code == 0
    assert sorted(os.listdir(again))[:3] == [".lwb-manifest.json", "coco", "frames.csv"]
