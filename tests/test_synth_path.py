"""lwb synth --mode path as a sequence with truth (issue 17 item 3): routes through a building,
odometry with drift, kidnapping events."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from workbench.core.camera import Pose, load_camera
from workbench.core.errors import InputError
from workbench.core.site import load_site
from workbench.datasets.synth import SynthSettings, render_dataset
from workbench.datasets.synth.odometry import (
    OdometryNoise,
    integrate,
    kidnap_frames,
    noisy,
    odometry_rows,
    path_with_kidnaps,
    relative_motion,
)
from workbench.datasets.synth.poses import path_poses
from workbench.datasets.synth.profiles import get_profile
from workbench.datasets.synth.scene import build_scene


@pytest.fixture(scope="module")
def clinic():
    return build_scene(load_site("clinic"), load_camera("robot-cam"), get_profile("robot"))


def xy(poses: list[Pose]) -> np.ndarray:
    return np.array([[p.x, p.y] for p in poses])


def test_a_clinic_path_goes_through_the_doors_from_room_to_room_on_free_floor(clinic):
    poses = path_poses(clinic, np.random.default_rng(0), 2000, step=0.08)
    p = xy(poses)
    assert len(poses) == 2000
    steps = np.hypot(*np.diff(p, axis=0).T)  # 0.08 m of arc: a chord at a corner is shorter
    assert steps.max() <= 0.08 + 1e-6 and np.mean(steps > 0.075) > 0.97
    assert clinic.is_free(p, 0.15, height=clinic.camera.mount_height).all()
    rooms = set(clinic.site.room_of(p))
    assert "corridor" in rooms and len(rooms) >= 4, rooms
    turn = np.abs(np.angle(np.exp(1j * np.diff([q.theta for q in poses]))))
    assert turn.max() < math.radians(20)  # a turn at a door or a goal takes several frames


def test_a_path_is_deterministic_by_seed(clinic):
    a = path_poses(clinic, np.random.default_rng(5), 300)
    b = path_poses(clinic, np.random.default_rng(5), 300)
    c = path_poses(clinic, np.random.default_rng(6), 300)
    assert a == b and a != c


def test_kidnaps_teleport_far_and_nowhere_else(clinic):
    poses = path_with_kidnaps(clinic, np.random.default_rng(1), 400, 0.08, [150, 300])
    jumps = np.hypot(*np.diff(xy(poses), axis=0).T)
    assert set(np.flatnonzero(jumps > 0.1) + 1) == {150, 300}
    assert jumps[149] >= 2.0 and jumps[299] >= 2.0


@pytest.mark.parametrize(
    "kwargs, frames",
    [
        ({"times": (1.5, 0.2)}, [2, 15]),
        ({"count": 0}, []),
    ],
)
def test_kidnap_frames_from_times(kwargs, frames):
    assert kidnap_frames(100, 10.0, np.random.default_rng(0), **kwargs) == frames


def test_random_kidnaps_are_spread_over_the_walk():
    frames = kidnap_frames(2000, 10.0, np.random.default_rng(3), count=3)
    assert len(frames) == 3
    for k, f in enumerate(frames):
        assert abs(f - (k + 1) * 500) <= 100


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"times": (0.0,)}, r"kidnap_at must lie inside the walk"),
        ({"times": (12.0,)}, r"inside the walk, after the first frame \(1/fps \.\. 9\.9 s\)"),
        ({"times": (math.nan,)}, r"kidnap_at must lie inside the walk"),
        ({"times": (1e308,)}, r"kidnap_at must lie inside the walk"),  # an overflow when rounded
        ({"times": (1.0, math.inf)}, r"kidnap_at must lie inside the walk"),
        ({"times": (-1e308,)}, r"kidnap_at must lie inside the walk"),
        ({"count": 11}, r"kidnap must leave at least 10 frames between kidnaps"),
        ({"count": -1}, r"kidnap must be a non-negative integer"),
        ({"count": 1, "times": (1.0,)}, r"kidnap must be given as a count or as times, not both"),
    ],
)
def test_kidnap_frame_errors(kwargs, match):
    with pytest.raises(InputError, match=match):
        kidnap_frames(100, 10.0, np.random.default_rng(0), **kwargs)


def test_exact_odometry_integrates_to_the_true_relative_trajectory(clinic):
    poses = path_poses(clinic, np.random.default_rng(2), 200)
    odo = integrate(relative_motion(poses))
    # the truth moved into the odometry frame of its first pose
    p0 = poses[0]
    c, s = math.cos(p0.theta), math.sin(p0.theta)
    d = xy(poses) - [p0.x, p0.y]
    local = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])
    assert odo[:, :2] == pytest.approx(local, abs=1e-9)


def test_a_kidnap_step_reports_the_motion_of_the_step_before(clinic):
    poses = path_with_kidnaps(clinic, np.random.default_rng(1), 60, 0.08, [30])
    rows = odometry_rows(poses, 10.0, [30], OdometryNoise(0, 0, 0, 0), np.random.default_rng(0), 1.0)
    step = [float(rows[i]["dx"]) ** 2 + float(rows[i]["dy"]) ** 2 for i in (29, 30, 31)]
    assert np.sqrt(step) == pytest.approx([0.08, 0.08, 0.08], abs=1e-6)
    assert float(rows[30]["dtheta_deg"]) == pytest.approx(float(rows[29]["dtheta_deg"]))


def test_odometry_noise_has_the_asked_standard_deviation():
    motion = np.tile([0.1, 0.0, 0.0], (20000, 1))  # straight, 10 cm a step
    out = noisy(motion, OdometryNoise(0.0, 0.0, 0.05, 0.0), np.random.default_rng(0))
    assert np.std(np.hypot(out[:, 0], out[:, 1])) == pytest.approx(0.005, rel=0.05)
    assert np.abs(out[:, 2]).max() == 0.0
    turning = noisy(np.tile([0.0, 0.0, 0.5], (20000, 1)), OdometryNoise(0.1, 0.0, 0.0, 0.0),
                    np.random.default_rng(0))
    assert np.std(turning[:, 2]) == pytest.approx(0.05, rel=0.05)


@pytest.mark.parametrize(
    "text, match",
    [
        ("x", r"--odometry-noise: must be one number or four"),
        ("0.1,0.2", r"must be one number or four comma-separated numbers in \[0, 1\]"),
        ("-0.1", r"Got '-0\.1' instead"),
        ("nan", r"--odometry-noise"),
    ],
)
def test_odometry_noise_parse_errors(text, match):
    with pytest.raises(InputError, match=match):
        OdometryNoise.parse(text)


def test_odometry_noise_parse():
    assert OdometryNoise.parse("0") == OdometryNoise(0, 0, 0, 0)
    assert OdometryNoise.parse("0.1,0.2,0.3,0.4") == OdometryNoise(0.1, 0.2, 0.3, 0.4)


def test_path_render_writes_timestamps_odometry_and_kidnaps(clinic, tmp_path):
    settings = SynthSettings(n_images=12, seed=4, mode="path", formats=(), progress=False, fps=5.0,
                             kidnap_at=(1.2,))
    r = render_dataset("clinic", "robot-cam", tmp_path / "a", settings, scene=clinic)
    rows = list(csv.DictReader(r.poses_csv.open()))
    assert [float(q["time"]) for q in rows] == pytest.approx(np.arange(12) / 5.0)
    assert [q["kidnapped"] for q in rows] == ["0"] * 6 + ["1"] + ["0"] * 5
    manifest = json.loads(r.manifest.read_text())
    assert manifest["kidnaps"] == [{"frame": 6, "time": 1.2}]
    assert manifest["odometry_noise"] == {"rot_rot": 0.02, "rot_trans": 0.02, "trans_trans": 0.02,
                                          "trans_rot": 0.005}
    odo = list(csv.DictReader((r.out / "odometry.csv").open()))
    assert [int(q["frame"]) for q in odo] == list(range(12))
    step = np.hypot([float(q["dx"]) for q in odo[1:]], [float(q["dy"]) for q in odo[1:]])
    assert step == pytest.approx(np.full(11, 0.16), rel=0.1)  # 0.8 m/s at 5 fps, 2 % noise
    again = render_dataset("clinic", "robot-cam", tmp_path / "b", settings, scene=clinic)
    for name in ("odometry.csv", "poses.csv"):
        assert (again.out / name).read_bytes() == (r.out / name).read_bytes()


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--mode", "random", "--kidnap", "1"], "--kidnap: goes with --mode path only"),
        (["--mode", "random", "--odometry-noise", "0.1"], "--odometry-noise: goes with --mode path only"),
        (["--mode", "path", "--odometry-noise", "2"], "--odometry-noise: must be one number or four"),
        (["--mode", "path", "--kidnap-at", "1,x"], "--kidnap-at: must be a comma-separated list of seconds"),
        (["--mode", "path", "--kidnap-at", "100"], "--kidnap-at: must lie inside the walk"),
    ],
)
def test_cli_path_options_are_checked_before_rendering(tmp_path, capsys, extra, needle):
    from workbench.app.cli import main

    out = tmp_path / "out"
    assert main(["synth", "clinic", "robot-cam", str(out), "--images", "5", *extra]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not out.exists()


def test_the_shortest_step_lwb_synth_accepts_keeps_a_smooth_walk(clinic):
    """At MIN_STEP between frames the heading's smoothing kernel is 0.5 / step frames wide: the walk
    still has every pose, finite, moving by one step a frame (the step's range bounds that kernel)."""
    from workbench.datasets.synth_limits import MIN_STEP

    poses = path_poses(clinic, np.random.default_rng(3), 3000, step=MIN_STEP)
    assert len(poses) == 3000
    p = np.array([[q.x, q.y, q.theta] for q in poses])
    assert np.isfinite(p).all()
    assert np.hypot(*np.diff(p[:, :2], axis=0).T) == pytest.approx(MIN_STEP, rel=1e-3, abs=1e-9)
    assert clinic.is_free(p[:, :2], 0.3).all()


@pytest.mark.slow
def test_the_longest_walk_lwb_synth_accepts_is_planned(clinic):
    """MAX_WALK metres in the fewest frames the step allows: the route planner walks it to the end."""
    from workbench.datasets.synth_limits import MAX_WALK

    n = 1001
    poses = path_poses(clinic, np.random.default_rng(4), n, step=MAX_WALK / (n - 1))
    assert len(poses) == n and clinic.is_free(xy(poses), 0.3).all()
