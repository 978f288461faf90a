"""lwb track (issue 17 item 1): frame sources, detections lines, odometry and timestamps, the loop, outputs.

The end-to-end cases track a straight walk down the clinic's corridor from an ideal detector's
boxes (:func:`workbench.localize.ranging.projective.whole_boxes`); the loop's own cases use a stand-in
filter that records what it was given.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.app.cli import main
from workbench.app.track import TRAJECTORY_COLUMNS, trajectory_rows
from workbench.core.camera import Pose, load_camera
from workbench.core.detection import Detections
from workbench.core.errors import InputError
from workbench.core.site import load_site
from workbench.localize.ranging.projective import whole_boxes
from workbench.localize.tracking.inputs import (
    FrameSource,
    read_detection_lines,
    read_odometry,
    read_timestamps,
)
from workbench.localize.tracking.tracker import TrackFrame, frames_from_lines, run_track

SITE, CAMERA = load_site("clinic"), load_camera("robot-cam")
STEP, FPS = 0.08, 10.0


def walk(n: int) -> list[Pose]:
    """Down the corridor, east, from reception's side."""
    return [Pose(7.0 + STEP * i, 7.0, 0.0) for i in range(n)]


def detection_line(i: int, pose: Pose, **extra) -> dict:
    boxes = [{"class_name": lm.class_name, "score": 0.9, "box": list(b.to_array())}
             for lm, b in whole_boxes(SITE, CAMERA, pose)]
    return {"frame": i, "image": f"f-{i:06d}.jpg", "detections": boxes, **extra}


def write_lines(path: Path, entries: list[dict]) -> Path:
    path.write_text("".join(json.dumps(e) + "\n" for e in entries))
    return path


def write_odometry(path: Path, poses: list[Pose], *, relative: bool = True) -> Path:
    from workbench.datasets.synth.odometry import relative_motion

    m = relative_motion(poses)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        if relative:
            w.writerow(["frame", "time", "dx", "dy", "dtheta_deg"])
            w.writerows([i, i / FPS, *m[i, :2], math.degrees(m[i, 2])] for i in range(len(poses)))
        else:
            w.writerow(["time", "x", "y", "heading_deg"])
            w.writerows([i / FPS, p.x, p.y, math.degrees(p.theta)] for i, p in enumerate(poses))
    return path


@dataclass(frozen=True)
class State:
    t: float
    x: float
    y: float
    heading: float
    covariance: np.ndarray
    status: str
    n_particles: int
    n_detections: int


class StandIn:
    """A filter with MonteCarloLocalizer's step signature that records its inputs."""

    def __init__(self) -> None:
        self.calls: list[tuple[float, Detections | None, Pose | None]] = []
        self.particles_ = np.array([[8.0, 7.0, 0.0], [8.1, 7.1, 0.1]])

    def reset(self, prior=None, sigma=None):
        self.prior = (prior, sigma)

    def step(self, t, detections, odometry=None):
        self.calls.append((t, detections, odometry))
        n = 0 if detections is None else len(detections)
        return State(t, 8.0, 7.0, 0.1, np.diag([0.01, 0.0, math.radians(2) ** 2]), "tracking", 2, n)


# ---- the loop, with the stand-in ---------------------------------------------------------------


def test_the_loop_gives_each_step_its_time_detections_and_the_odometry_since_the_frame_before(tmp_path):
    poses = walk(6)
    lines = read_detection_lines(write_lines(tmp_path / "d.jsonl", [detection_line(i, p) for i, p in
                                                                       enumerate(poses)]), SITE, CAMERA)
    odo = read_odometry(write_odometry(tmp_path / "o.csv", poses), SITE)
    f = StandIn()
    result = run_track(frames_from_lines(lines, np.arange(6) / FPS), f, odometry=odo, progress=False)
    assert [c[0] for c in f.calls] == pytest.approx(np.arange(6) / FPS)
    assert f.calls[0][2] is None  # no motion before the first frame
    for _, dets, motion in f.calls[1:]:
        assert len(dets) == len(whole_boxes(SITE, CAMERA, poses[0])) or len(dets) > 0
        assert (motion.x, motion.y, motion.theta) == pytest.approx((STEP, 0.0, 0.0), abs=1e-9)
    assert len(result.records) == 6 and result.statuses() == {"tracking": 6}


def test_trajectory_rows_are_in_site_units_with_the_heading_variance_in_degrees_squared():
    frame = TrackFrame(3, 0.3, "f.jpg", None, None)
    from workbench.localize.tracking.tracker import TrackRecord

    state = StandIn().step(0.3, None)
    inches = replace(SITE, units="in")
    row = trajectory_rows([TrackRecord(frame, state)], inches)[0]
    assert list(row) == list(TRAJECTORY_COLUMNS)
    assert float(row["x"]) == pytest.approx(8.0 / 0.0254)
    assert float(row["cov_xx"]) == pytest.approx(0.01 / 0.0254**2)
    assert float(row["cov_tt"]) == pytest.approx(4.0)
    assert (row["frame"], row["status"], row["n_detections"]) == (3, "tracking", 0)


def test_source_frames_without_a_detections_line_carry_no_measurement(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    import cv2

    for i in range(3):  # the names the lines give: a line pairs with the image it names
        cv2.imwrite(str(folder / f"f-{i:06d}.jpg"), np.zeros((480, 640, 3), np.uint8))
    path = write_lines(tmp_path / "d.jsonl", [detection_line(1, walk(2)[1])])
    lines = read_detection_lines(path, SITE, CAMERA)
    source = FrameSource(str(folder), CAMERA, fps=5.0)
    frames = list(frames_from_lines(lines, np.array([0.2]), source))
    assert [f.detections is None for f in frames] == [True, False, True]
    assert [f.time for f in frames] == pytest.approx([0.0, 0.2, 0.4])
    assert frames[0].image.shape == (480, 640, 3)


def test_lines_past_a_videos_last_frame_are_counted_in_the_notes(tmp_path):
    import cv2

    video = tmp_path / "walk.mp4"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (640, 480))
    for _ in range(3):
        w.write(np.zeros((480, 640, 3), np.uint8))
    w.release()
    path = write_lines(tmp_path / "d.jsonl", [detection_line(i, p) for i, p in enumerate(walk(5))])
    notes: list[str] = []
    frames = list(frames_from_lines(read_detection_lines(path, SITE, CAMERA), None,
                                    FrameSource(str(video), CAMERA), notes=notes))
    assert [f.index for f in frames] == [0, 1, 2] and all(f.detections is not None for f in frames)
    assert notes == ["2 detections lines past the source's last frame (2) were not used (the first: line 4, "
                     "frame 3)"]


# ---- readers -----------------------------------------------------------------------------------


@given(st.lists(st.tuples(st.floats(0.0, 0.2), st.floats(-0.05, 0.05), st.floats(-0.3, 0.3)), min_size=2,
                max_size=12))
@settings(max_examples=25, deadline=None)
def test_relative_and_pose_odometry_files_give_the_same_motions(tmp_path_factory, steps):
    from workbench.datasets.synth.odometry import integrate

    tmp = tmp_path_factory.mktemp("odo")
    motion = np.array([(0.0, 0.0, 0.0), *steps])
    poses = [Pose(*p) for p in integrate(motion)]
    rel = read_odometry(write_odometry(tmp / "r.csv", poses), SITE)
    abs_ = read_odometry(write_odometry(tmp / "a.csv", poses, relative=False), SITE)
    for i in range(1, len(poses)):
        a = rel.between(i - 1, (i - 1) / FPS, i, i / FPS)
        b = abs_.between(i - 1, (i - 1) / FPS, i, i / FPS)
        assert (a.x, a.y, a.theta) == pytest.approx(tuple(motion[i]), abs=1e-6)
        assert (b.x, b.y, b.theta) == pytest.approx(tuple(motion[i]), abs=1e-6)


@pytest.mark.parametrize(
    "text, match",
    [
        ("frame,dx,dy,dtheta_deg\n0,0,0,0\n1,0.1,x,0\n",
         r"o\.csv: line 3: dy: must be a finite number\. Got 'x'"),
        ("frame,dx,dy,dtheta_deg\n0,0,0,0\n1,0.1,nan,0\n", r"line 3: dy: must be a finite number"),
        ("frame,dx,dy\n0,0,0\n", r"o\.csv: columns: needs columns dx, dy, dtheta_deg"),
        ("frame,dx,dy,dtheta_deg\n0,0,0,0\n0,0,0,0\n", r"line 3: frame: frames must increase"),
        ("frame,dx,dy,dtheta_deg\n", r"o\.csv: has no rows"),
    ],
)
def test_odometry_errors_name_the_file_line_and_field(tmp_path, text, match):
    (tmp_path / "o.csv").write_text(text)
    with pytest.raises(InputError, match=match):
        read_odometry(tmp_path / "o.csv", SITE)


@pytest.mark.parametrize(
    "text, match",
    [
        ("time\n0\n0.1\n0.05\n", r"t\.csv: line 4: time: times must increase \(this row goes back from the "
         r"row before's 0\.1\)\. Got '0\.05'"),
        ("frame\n0\n", r"t\.csv: columns: needs a 'time' column"),
        ("time\n0\ninf\n", r"line 3: time: must be a finite number"),
    ],
)
def test_timestamp_errors_name_the_file_line_and_field(tmp_path, text, match):
    (tmp_path / "t.csv").write_text(text)
    with pytest.raises(InputError, match=match):
        read_timestamps(tmp_path / "t.csv")


@pytest.mark.parametrize(
    "line, match",
    [
        ('{"detections": [{"class_name": "teapot", "box": [1, 2, 3, 4]}]}',
         r"d\.jsonl: line 1\.detections\[0\]\.class_name: is not a landmark class of site 'clinic'"),
        ('{"detections": [{"class_name": "bed", "box": [1, 2, 3]}]}',
         r"line 1\.detections\[0\]\.box: must be"),
        ('{"detections": [{"class_name": "bed", "box": [1, 2, 3, 4], "score": "high"}]}',
         r"\.score: must be"),
        ('{"frame": -1}', r"line 1\.frame: must be a non-negative integer"),
        ('{"width": 320}', r"line 1\.width: must be the camera's width, 640 px"),
        ('{"time": "soon"}', r"line 1\.time: must be a finite number of seconds"),
        ("[1, 2]", r"line 1: must be a JSON object"),
        ("{not json", r"d\.jsonl: line 1: not valid JSON"),
        ('{"frame": 3, "detections": []}\n{"frame": 2, "detections": []}',
         r"frame: frames must increase \(the line before is frame 3\)\. Got 2"),
    ],
)
def test_detection_line_errors_name_the_file_line_and_field(tmp_path, line, match):
    (tmp_path / "d.jsonl").write_text(line + "\n")
    with pytest.raises(InputError, match=match):
        read_detection_lines(tmp_path / "d.jsonl", SITE, CAMERA)


def test_blank_lines_are_skipped_and_a_line_without_frame_is_its_position(tmp_path):
    (tmp_path / "d.jsonl").write_text('{"time": 0.5, "detections": []}\n\n{"detections": []}\n')
    lines = read_detection_lines(tmp_path / "d.jsonl", SITE, CAMERA)
    assert [(ln.frame, ln.time, len(ln.detections)) for ln in lines] == [(0, 0.5, 0), (1, None, 0)]


# ---- end to end --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def corridor(tmp_path_factory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("corridor")
    poses = walk(30)
    return {
        "poses": poses,
        "detections": write_lines(tmp / "d.jsonl", [detection_line(i, p) for i, p in enumerate(poses)]),
        "odometry": write_odometry(tmp / "odometry.csv", poses),
    }


def read_trajectory(out: Path) -> list[dict[str, str]]:
    return list(csv.DictReader((out / "trajectory.csv").open()))


def test_track_follows_a_corridor_walk_from_ideal_boxes_and_odometry(corridor, tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["track", "clinic", "robot-cam", "--detections", corridor["detections"], "--odometry",
            corridor["odometry"], "--fps", "10", "--out", out, "--param", "n_particles=1000"]
    assert main([str(a) for a in argv]) == 0
    rows = read_trajectory(out)
    assert [r["frame"] for r in rows] == [str(i) for i in range(30)]
    assert float(rows[-1]["time"]) == pytest.approx(2.9)
    assert rows[-1]["status"] == "tracking"
    truth = corridor["poses"][-1]
    assert math.hypot(float(rows[-1]["x"]) - truth.x, float(rows[-1]["y"]) - truth.y) < 0.3
    assert "tracked 30 frames" in capsys.readouterr().out
    from workbench.localize.tracking.trajectory import read_tum

    tum = read_tum(out / "trajectory.tum")  # metres, what evo reads
    finite = [r for r in rows if r["x"]]
    assert tum.x == pytest.approx([float(r["x"]) for r in finite], abs=1e-5)
    assert tum.t == pytest.approx([float(r["time"]) for r in finite])
    assert main([str(a) for a in argv]) == 2  # OUT is not empty now
    assert main([str(a) for a in [*argv, "--overwrite"]]) == 0


def test_track_is_deterministic_by_seed(corridor, tmp_path):
    runs = []
    for name in ("a", "b"):
        argv = ["track", "clinic", "robot-cam", "--detections", corridor["detections"], "--out",
                tmp_path / name,
                "--param", "n_particles=500", "--seed", "3", "--max-frames", "8", "--quiet"]
        assert main([str(a) for a in argv]) == 0
        runs.append((tmp_path / name / "trajectory.csv").read_text())
    assert runs[0] == runs[1] and len(runs[0].splitlines()) == 9


def test_track_reads_a_video_and_writes_the_annotated_one(corridor, tmp_path, monkeypatch):
    import cv2

    video = tmp_path / "walk.mp4"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (640, 480))
    for i in range(5):
        w.write(np.full((480, 640, 3), 40 * i, np.uint8))
    w.release()
    import workbench.localize.tracking.tracker as track

    monkeypatch.setattr(track, "make_localizer", lambda *a, **k: StandIn())
    out = tmp_path / "out"
    argv = ["track", "clinic", "robot-cam", video, "--detections", corridor["detections"], "--out", out,
            "--video", "--quiet"]
    assert main([str(a) for a in argv]) == 0
    rows = read_trajectory(out)
    assert [float(r["time"]) for r in rows] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])  # the video's 10 fps
    cap = cv2.VideoCapture(str(out / "annotated.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 5
    cap.release()


def test_track_with_a_model_detects_every_image_of_a_folder(tmp_path, monkeypatch):
    import cv2

    import workbench.app.cli.track as track_cli
    import workbench.localize.tracking.tracker as track

    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(4):
        cv2.imwrite(str(folder / f"{i:03d}.png"), np.zeros((480, 640, 3), np.uint8))

    class Detector:
        classes = SITE.classes
        seen = 0

        def predict(self, rgb):
            assert rgb.shape == (480, 640, 3)
            Detector.seen += 1
            return Detections.from_boxes([])

    monkeypatch.setattr(track_cli, "_detector", lambda model, site, conf: Detector())
    monkeypatch.setattr(track, "make_localizer", lambda *a, **k: StandIn())
    (tmp_path / "m.onnx").write_bytes(b"")
    argv = ["track", "clinic", "robot-cam", folder, "--model", tmp_path / "m.onnx", "--fps", "4",
            "--out", tmp_path / "out", "--quiet"]
    assert main([str(a) for a in argv]) == 0
    assert Detector.seen == 4
    names = [r["image"] for r in read_trajectory(tmp_path / "out")]
    assert names == ["000.png", "001.png", "002.png", "003.png"]


def test_track_conf_replaces_the_models_thresholds_and_its_clutter(tmp_path, monkeypatch):
    """--conf reaches the detector, and the filter's clutter, measured at the model's own thresholds,
    stays the default."""
    import cv2

    import workbench.app.cli.track as track_cli
    import workbench.localize.tracking.tracker as track

    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "000.png"), np.zeros((480, 640, 3), np.uint8))
    given = []

    class Detector:
        classes = SITE.classes

        def predict(self, rgb):
            return Detections.from_boxes([])

    def detector(model, site, conf):
        given.append(conf)
        return Detector()

    seen = {}
    monkeypatch.setattr(track_cli, "_detector", detector)
    monkeypatch.setattr(track, "make_localizer", lambda site, camera, settings: seen.update(settings)
                        or StandIn())
    (tmp_path / "m.onnx").write_bytes(b"")
    argv = ["track", "clinic", "robot-cam", folder, "--model", tmp_path / "m.onnx", "--conf", "0.4",
            "--out", tmp_path / "out", "--quiet"]
    assert main([str(a) for a in argv]) == 0
    assert given == [0.4] and "clutter" not in seen


def test_the_synth_path_odometry_is_read_as_written(tmp_path):
    """lwb synth --mode path's odometry.csv (frame, time, dx, dy, dtheta_deg, odom_*) is --odometry's."""
    from workbench.datasets.synth.odometry import OdometryNoise, odometry_rows
    from workbench.datasets.synth.records import write_csv

    poses = walk(5)
    rows = odometry_rows(poses, FPS, [], OdometryNoise(0, 0, 0, 0), np.random.default_rng(0), 1.0)
    from workbench.datasets.synth.odometry import ODOMETRY_COLUMNS

    write_csv(tmp_path / "odometry.csv", rows, ODOMETRY_COLUMNS)
    odo = read_odometry(tmp_path / "odometry.csv", SITE)
    m = odo.between(1, 0.1, 4, 0.4)
    assert (m.x, m.y, m.theta) == pytest.approx((3 * STEP, 0.0, 0.0), abs=1e-9)


@pytest.mark.slow
def test_track_with_a_real_onnx_model_never_imports_torch(corridor, tmp_path, without_torch):
    """Where torch cannot be imported: lwb track --model with a real exported ONNX file on an image
    folder, and --detections with the odometry (an untrained detector: the path matters, not the boxes)."""
    import cv2
    import torch

    from workbench.export.onnx_export import OnnxSettings, export_onnx
    from workbench.training.model import build_model, config_for

    torch.manual_seed(0)
    export_onnx(build_model(config_for("n", len(SITE.classes))).eval(), tmp_path / "m.onnx",
                OnnxSettings(imgsz=64), classes=SITE.classes)
    (tmp_path / "imgs").mkdir()
    for i in range(3):
        cv2.imwrite(str(tmp_path / "imgs" / f"f{i}.png"), np.full((480, 640, 3), 60 * i, np.uint8))
    m, imgs, d, o = (str(p) for p in (tmp_path / "m.onnx", tmp_path / "imgs", corridor["detections"],
                                      corridor["odometry"]))
    o1, o2 = str(tmp_path / "o1"), str(tmp_path / "o2")
    without_torch(f"""
        import workbench.localize.tracking.tracker, workbench.localize.tracking.inputs
        import workbench.app.track, workbench.app.track_video
        from workbench.app.cli import main
        common = ["--param", "n_particles=300", "--quiet"]
        assert main(["track", "clinic", "robot-cam", {imgs!r}, "--model", {m!r}, "--out", {o1!r},
                     "--video", *common]) == 0
        assert main(["track", "clinic", "robot-cam", "--detections", {d!r}, "--odometry", {o!r},
                     "--max-frames", "5", "--out", {o2!r}, *common]) == 0
    """)
    assert len(read_trajectory(Path(o1))) == 3 and (Path(o1) / "annotated.mp4").stat().st_size > 0
    assert len(read_trajectory(Path(o2))) == 5


@pytest.mark.parametrize(
    "prior, pose, sigma",
    [
        ("8,7,90,0.5", Pose(8.0, 7.0, math.pi / 2), (0.5, math.radians(15))),
        ("8,7,-,0.5", Pose(8.0, 7.0, 0.0), (0.5, math.pi)),
        ("8,7,180,1,5", Pose(8.0, 7.0, math.pi), (1.0, math.radians(5))),
    ],
)
def test_a_prior_starts_the_filter_around_the_pose(corridor, tmp_path, monkeypatch, prior, pose, sigma):
    import workbench.localize.tracking.tracker as track

    made = StandIn()
    monkeypatch.setattr(track, "make_localizer", lambda *a, **k: made)
    argv = ["track", "clinic", "robot-cam", "--detections", corridor["detections"], "--out", tmp_path / "o",
            "--prior", prior, "--max-frames", "2", "--quiet"]
    assert main([str(a) for a in argv]) == 0
    got_pose, got_sigma = made.prior
    assert (got_pose.x, got_pose.y, got_pose.theta) == pytest.approx((pose.x, pose.y, pose.theta))
    assert got_sigma == pytest.approx(sigma)
