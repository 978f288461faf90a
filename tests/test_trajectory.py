"""Trajectories: TUM and CSV files, timestamped truth, metrics without alignment, evaluate-poses on them."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.core.camera import Pose
from workbench.core.errors import ConfigError, InputError
from workbench.localize.tracking.trajectory import (
    Trajectory,
    is_trajectory_file,
    match_times,
    read_trajectory,
    read_trajectory_csv,
    read_tum,
    write_trajectory_csv,
    write_tum,
)
from workbench.localize.tracking.trajectory_metrics import (
    evaluate_trajectory,
    settled_from,
    trajectory_figure,
)
from workbench.localize.tracking.truth import is_timestamped_truth, read_truth_trajectory


def traj(t, x, y, h=None, status=None, kidnaps=()) -> Trajectory:
    t = np.asarray(t, float)
    h = np.zeros(len(t)) if h is None else np.asarray(h, float)
    return Trajectory(t, np.asarray(x, float), np.asarray(y, float), h, status, None, tuple(kidnaps))


def straight(n=21, dt=0.1, speed=1.0, **kw) -> Trajectory:
    t = np.arange(n) * dt
    return traj(t, speed * t, np.zeros(n), **kw)


# --- TUM -------------------------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-math.pi + 1e-6, math.pi - 1e-6)),
        min_size=1,
        max_size=20,
    )
)
def test_tum_round_trip(tmp_path_factory, poses):
    path = tmp_path_factory.mktemp("tum") / "t.tum"
    t = np.arange(len(poses)) * 0.1
    a = traj(t, [p[0] for p in poses], [p[1] for p in poses], [p[2] for p in poses])
    write_tum(path, a, z=1.2)
    b = read_tum(path)
    np.testing.assert_allclose(b.t, a.t, atol=1e-6)
    np.testing.assert_allclose(np.column_stack([b.x, b.y]), a.xy, atol=1e-6)
    np.testing.assert_allclose(np.cos(b.heading - a.heading), 1.0, atol=1e-9)
    assert b.status is None and b.statuses() == ("tracking",) * len(poses)


def test_tum_lines_and_poses_form(tmp_path):
    path = write_tum(
        tmp_path / "a.txt", [0.0, 0.5], [Pose(1.0, 2.0, math.pi / 2), Pose(3.0, 4.0, 0.0)], z=1.2
    )
    lines = [ln.split() for ln in path.read_text().splitlines() if not ln.startswith("#")]
    assert lines[0][:4] == ["0.000000", "1.000000", "2.000000", "1.200000"]
    qx, qy, qz, qw = map(float, lines[0][4:])
    assert (
        (qx, qy) == (0, 0)
        and qz == pytest.approx(math.sin(math.pi / 4))
        and qw == pytest.approx(math.cos(math.pi / 4))
    )
    assert read_trajectory(path).heading[0] == pytest.approx(math.pi / 2)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "has no poses"),
        ("# only a comment\n", "has no poses"),
        ("0 1 2 3 0 0 0\n", "line 1: must have 8 numbers"),
        ("0 1 2 3 0 0 0 one\n", r"line 1: qw: must be a number\. Got 'one'"),
        ("0 1 2 nan 0 0 0 1\n", r"line 1: tz: must be a finite number within \+-1e\+09\. Got 'nan'"),
        ("0 1 2 3 0 0 0 0\n", r"line 1: qx qy qz qw: must be a rotation: the quaternion .* has norm 0"),
        ("1 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n", "timestamps must increase: line 2 is earlier than line 1"),
        ("# c\n1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", "line 3 repeats the time of line 2"),
    ],
)
def test_bad_tum_files_are_refused(tmp_path, text, message):
    path = tmp_path / "bad.tum"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        read_tum(path)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_is_refused_not_opened(tmp_path):
    fifo = tmp_path / "pipe.tum"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match="not a regular file"):
        read_tum(fifo)


# --- the trajectory CSV and the truth --------------------------------------------------------


def test_csv_round_trip_in_site_units(tmp_path):
    cov = np.tile(np.diag([0.01, 0.04, math.radians(2) ** 2]), (3, 1, 1))
    a = Trajectory(
        np.array([0.0, 0.1, 0.2]),
        np.array([1.0, 1.1, np.nan]),
        np.array([2.0, 2.0, np.nan]),
        np.array([0.1, 0.2, np.nan]),
        ("initializing", "tracking", "lost"),
        cov,
    )
    path = write_trajectory_csv(tmp_path / "t.csv", a, scale=0.3048)  # a site in feet
    b = read_trajectory_csv(path, scale=0.3048)
    np.testing.assert_allclose(b.x[:2], a.x[:2])
    assert np.isnan(b.x[2]) and b.status == a.status
    np.testing.assert_allclose(b.covariance[:, [0, 1, 2], [0, 1, 2]], cov[:, [0, 1, 2], [0, 1, 2]], rtol=1e-5)
    assert is_trajectory_file(path) and not is_timestamped_truth(tmp_path / "missing.csv")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("x,y\n1,2\n", "missing required column 'time'"),
        ("time,x,y\n", "has no rows"),
        ("time,x,y\nsoon,1,2\n", r"row 2: time: must be a number"),
        ("time,x,y\n,1,2\n", r"row 2: time: must be a number"),
        ("time,x,y,status\n0,1,2,confused\n", r"row 2: status: must be one of"),
        ("time,x,y\n1,1,2\n0,1,2\n", "timestamps must increase: row 3 is earlier than row 2"),
    ],
)
def test_bad_trajectory_csvs_are_refused(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        read_trajectory_csv(path)


def test_truth_from_frames_manifest_and_kidnapped_column(tmp_path):
    rows = ["image,x,y,heading_deg,frame,kidnapped"] + [
        f"f{k}.jpg,{0.1 * k},0,0,{k},{int(k == 5)}" for k in range(10)
    ]
    (tmp_path / "poses.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "manifest.json").write_text(json.dumps({"fps": 10.0}))
    truth = read_truth_trajectory(tmp_path / "poses.csv")
    np.testing.assert_allclose(truth.t, np.arange(10) / 10)
    assert truth.kidnaps == (0.5,)
    assert is_timestamped_truth(tmp_path / "poses.csv")


@pytest.mark.parametrize(
    ("manifest", "expected"),
    [
        ({"fps": 10, "kidnaps": [{"frame": 3, "time": 0.3}]}, (0.3,)),
        ({"fps": 10, "kidnaps": [0.7]}, (0.7,)),
        ({"fps": 10}, (0.6,)),
    ],  # no list: the jump in the truth
)
def test_kidnaps_from_the_manifest_or_the_jump(tmp_path, manifest, expected):
    xs = [0.1 * k if k < 6 else 9 + 0.1 * k for k in range(10)]
    rows = ["image,x,y,frame"] + [f"f{k}.jpg,{x},0,{k}" for k, x in enumerate(xs)]
    (tmp_path / "poses.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    assert read_truth_trajectory(tmp_path / "poses.csv").kidnaps == pytest.approx(expected)


@pytest.mark.parametrize(
    ("text", "manifest", "message"),
    [
        ("image,x,y\na,1,2\n", None, "needs a time or a frame column"),
        ("image,x,y,frame\na,1,2,0\n", None, "has frames but no time"),
        ("image,x,y,frame\na,1,2,0\n", {"fps": 10, "kidnaps": "soon"}, "kidnaps: must be a list of times"),
    ],
)
def test_bad_truth_is_refused(tmp_path, text, manifest, message):
    (tmp_path / "poses.csv").write_text(text)
    if manifest is not None:
        (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match=message):
        read_truth_trajectory(tmp_path / "poses.csv")


def test_match_times_within_t_max_diff_one_to_one():
    truth = straight(5, dt=0.1)
    # 0.004 s would meet truth 0 too: one to one, the nearer (0.0) keeps it; 0.26 is 0.04 s off
    est = traj([0.0, 0.004, 0.1095, 0.26, 0.5, 1.0], np.zeros(6), np.zeros(6))
    ei, ti = match_times(est, truth)
    assert ei.tolist() == [0, 2] and ti.tolist() == [0, 1]
    ei, ti = match_times(est, truth, max_dt=0.05)
    assert ei.tolist() == [0, 2, 3] and ti.tolist() == [0, 1, 3]
    assert [len(a) for a in match_times(traj([], [], []), truth)] == [0, 0]


def test_match_times_walks_the_shorter_trajectory_as_evo_does():
    """evo pairs each pose of the shorter trajectory with the nearest of the longer; so do we, either way."""
    dense = straight(31, dt=0.01)  # 100 Hz
    sparse = traj([0.004, 0.1, 0.196, 0.3], np.zeros(4), np.zeros(4))
    ei, ti = match_times(sparse, dense)  # the estimate is the shorter
    assert ei.tolist() == [0, 1, 2, 3] and ti.tolist() == [0, 10, 20, 30]
    ei, ti = match_times(dense, sparse)  # the truth is the shorter
    assert ei.tolist() == [0, 10, 20, 30] and ti.tolist() == [0, 1, 2, 3]
    # a tie goes to the earlier pose, as numpy's argmin does in evo
    ei, ti = match_times(traj([0.005], [0], [0]), straight(3, dt=0.01))
    assert ti.tolist() == [0]


# --- metrics ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("offset", "ate_rmse", "ate_max"),
    [((0.0, 0.0), 0.0, 0.0), ((0.3, 0.4), 0.5, 0.5), ((0.0, -0.1), 0.1, 0.1)],
)
def test_constant_offset_gives_ate_and_no_relative_error(offset, ate_rmse, ate_max):
    truth = straight()
    est = traj(truth.t, truth.x + offset[0], truth.y + offset[1])
    m = evaluate_trajectory(est, truth).metrics
    assert m["ate_rmse_m"] == pytest.approx(ate_rmse) and m["ate_max_m"] == pytest.approx(ate_max)
    assert m["rpe_per_m"] == pytest.approx(0.0, abs=1e-12) and m["rpe_segments"] > 0
    assert m["n_matched"] == len(truth) and m["first_fix_s"] == 0.0


def test_scale_drift_shows_as_relative_error_per_metre():
    truth = straight(41)
    est = traj(truth.t, 1.1 * truth.x, truth.y)  # 10 % too far every metre
    m = evaluate_trajectory(est, truth, segment=1.0).metrics
    assert m["rpe_per_m"] == pytest.approx(0.1, rel=0.05)


def test_heading_error_wraps():
    truth = straight(5, h=np.full(5, math.pi - 0.01))
    est = traj(truth.t, truth.x, truth.y, h=np.full(5, -math.pi + 0.01))
    assert evaluate_trajectory(est, truth).metrics["heading_max_deg"] == pytest.approx(math.degrees(0.02))


def test_first_fix_after_fix_metrics_and_shares():
    truth = straight(20)
    status = ("initializing",) * 5 + ("tracking",) * 15
    x = truth.x.copy()
    x[:5] += 5.0  # far off before the fix
    m = evaluate_trajectory(traj(truth.t, x, truth.y, status=status), truth).metrics
    assert m["first_fix_s"] == pytest.approx(0.5) and m["ate_max_m"] == pytest.approx(5.0)
    assert m["ate_max_after_fix_m"] == pytest.approx(0.0) and m["tracking_share"] == pytest.approx(0.75)
    assert m["wrong_confident_share"] == 0.0 and m["lost_share"] == 0.0


def test_recovery_time_after_each_kidnap():
    truth = straight(60, kidnaps=(2.0, 4.0))
    x = truth.x.copy()
    status = ["tracking"] * 60
    for k in range(20, 27):  # 0.7 s off after the first kidnap
        x[k] += 3.0
        status[k] = "lost"
    x[40:] += 3.0  # never back after the second
    ev = evaluate_trajectory(traj(truth.t, x, truth.y, status=tuple(status), kidnaps=truth.kidnaps), truth)
    assert ev.recoveries[0]["recovery_s"] == pytest.approx(0.7)
    assert math.isnan(ev.recoveries[1]["recovery_s"]) and math.isnan(ev.metrics["recovery_max_s"])
    assert ev.metrics["ate_max_after_fix_m"] == pytest.approx(0.0)  # recovery windows left out
    assert ev.metrics["wrong_confident_share"] == pytest.approx(20 / 60)
    kid = evaluate_trajectory(traj(truth.t, x, truth.y, status=tuple(status)), truth, kidnaps=[2.0])
    assert kid.metrics["n_kidnaps"] == 1


def test_a_kidnap_is_noticed_when_the_estimate_stops_claiming_a_wrong_pose():
    """From the kidnap to the first pose that is not ``tracking`` more than 1 m off: 0.3 s tracking 3 m
    off then lost; 0 s when the filter is lost at once; NaN, and so the longest, when it never is."""
    truth = straight(60, kidnaps=(1.0, 3.0, 5.0))
    x = truth.x.copy()
    status = ["tracking"] * 60
    x[10:20] += 3.0
    status[13:20] = ["lost"] * 7  # noticed 0.3 s after the first kidnap
    x[30:40] += 3.0
    status[30:40] = ["lost"] * 10  # at once after the second
    x[50:] += 3.0  # the third: tracking 3 m off to the end
    ev = evaluate_trajectory(traj(truth.t, x, truth.y, status=tuple(status), kidnaps=truth.kidnaps), truth)
    noticed = [r["noticed_s"] for r in ev.recoveries]
    assert noticed[:2] == pytest.approx([0.3, 0.0]) and math.isnan(noticed[2])
    assert math.isnan(ev.metrics["noticed_max_s"])
    two = evaluate_trajectory(traj(truth.t, x, truth.y, status=tuple(status)), truth, kidnaps=[1.0, 3.0])
    assert two.metrics["noticed_max_s"] == pytest.approx(0.3)
    from workbench.localize.cli.trajectory import summary_lines

    text = "\n".join(summary_lines(ev))
    assert "kidnap 1 at 1.00 s: recovered after 1.00 s, noticed after 0.30 s" in text
    assert "kidnap 3 at 5.00 s: not recovered, never noticed" in text
    assert "\n".join(summary_lines(two)).count("longest wait to notice a kidnap        0.3 s") == 1


@pytest.mark.parametrize(
    ("good", "hold", "expected"),
    [
        ([0, 0, 1, 1, 1, 1], 0.2, 0.2),
        ([0, 1, 0, 1, 1, 1], 0.2, 0.3),
        ([1, 1, 1, 1, 1, 0], 0.2, 0.0),
        ([0, 0, 0, 0, 0, 0], 0.2, math.nan),
        ([0, 0, 0, 0, 0, 1], 0.2, 0.5),  # a run that reaches the end counts
    ],
)
def test_settled_from(good, hold, expected):
    t = np.arange(6) * 0.1
    got = settled_from(t, np.array(good, bool), hold)
    assert (math.isnan(got) and math.isnan(expected)) or got == pytest.approx(expected)


def test_empty_and_unmatched_cases():
    truth = straight(5)
    empty = evaluate_trajectory(traj([], [], []), truth)
    assert empty.metrics["n_matched"] == 0 and math.isnan(empty.metrics["ate_rmse_m"]) and empty.errors == []
    with pytest.raises(InputError, match="no estimate's time matches a truth time"):
        evaluate_trajectory(traj([10.0, 11.0], [0, 0], [0, 0]), truth)
    with pytest.raises(ConfigError, match="segment must be a distance from 1e-06 to 1e"):
        evaluate_trajectory(truth, truth, segment=0)


def test_figure_draws_the_site_and_the_statuses():
    from workbench.core.site import load_site

    truth = straight(10, kidnaps=(0.5,))
    est = traj(
        truth.t, truth.x, truth.y + 0.1, status=("initializing",) * 3 + ("tracking",) * 4 + ("lost",) * 3
    )
    fig = trajectory_figure(truth, est, site=load_site("clinic"), title="t")
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert {"truth", "estimate (tracking)", "estimate (lost)", "estimate (initializing)", "kidnap"} <= set(
        labels
    )


# --- lwb evaluate-poses on trajectories -------------------------------------------------------


def _sequence(tmp_path):
    rows = ["image,x,y,heading_deg,split,camera_height,frame,time,kidnapped"]
    rows += [f"f{k}.jpg,{8 + 0.05 * k:.3f},7.0,0,train,1.2,{k},{k / 10:.6f},0" for k in range(30)]
    truth = tmp_path / "seq" / "poses.csv"
    truth.parent.mkdir()
    truth.write_text("\n".join(rows) + "\n")
    t = np.arange(30) / 10
    est = Trajectory(t, 8 + 0.05 * np.arange(30) + 0.02, np.full(30, 7.0), np.zeros(30), ("tracking",) * 30)
    return truth, write_trajectory_csv(tmp_path / "trajectory.csv", est), write_tum(tmp_path / "t.tum", est)


@pytest.mark.parametrize("kind", ["csv", "tum"])
def test_evaluate_poses_on_a_trajectory(tmp_path, capsys, kind):
    from workbench.app.cli import main

    truth, csv_path, tum_path = _sequence(tmp_path)
    out = tmp_path / "eval"
    est = csv_path if kind == "csv" else tum_path
    assert main(["evaluate-poses", str(est), str(truth), "--site", "clinic", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "ATE RMSE" in text and "30 of 30 poses matched" in text
    metrics = json.loads((out / "trajectory_metrics.json").read_text())["metrics"]
    assert metrics["ate_rmse_m"] == pytest.approx(0.02, abs=1e-6)
    assert (out / "trajectory.png").stat().st_size > 0 and (out / "trajectory_errors.csv").is_file()


def test_evaluate_poses_per_image_is_unchanged(tmp_path, capsys):
    from workbench.app.cli import main

    (tmp_path / "truth.csv").write_text("image,x,y,heading_deg\na.jpg,1,2,0\n")
    (tmp_path / "est.csv").write_text("image,solver,x,y,heading_deg,status\na.jpg,ransac,1.1,2,0,ok\n")
    assert main(["evaluate-poses", str(tmp_path / "est.csv"), str(tmp_path / "truth.csv")]) == 0
    assert "ransac" in capsys.readouterr().out


def test_evaluate_poses_refuses_a_trajectory_against_untimed_truth(tmp_path, capsys):
    from workbench.app.cli import main

    _, csv_path, _ = _sequence(tmp_path)
    (tmp_path / "truth.csv").write_text("image,x,y\na.jpg,1,2\n")
    assert main(["evaluate-poses", str(csv_path), str(tmp_path / "truth.csv")]) == 2
    assert "needs a time or a frame column" in capsys.readouterr().err


# --- poses without a position, quaternions, duplicates, settings ---------------------------------


def test_poses_without_a_position_are_counted_not_dropped():
    truth = straight(20)
    x, y = truth.x + 0.1, truth.y.copy()
    x[10:], y[10:] = np.nan, np.nan  # the tracker lost its position half-way
    status = ("tracking",) * 10 + ("lost",) * 5 + ("tracking",) * 5
    m = evaluate_trajectory(traj(truth.t, x, y, status=status), truth).metrics
    assert m["n_matched"] == 20 and m["n_positioned"] == 10 and m["n_no_position"] == 10
    assert m["no_position_share"] == pytest.approx(0.5) and m["n_tracking_no_position"] == 5
    assert m["ate_rmse_m"] == pytest.approx(0.1)  # over the 10 poses with a position
    assert m["tracking_share"] == pytest.approx(0.5)  # the 5 "tracking" without a position do not count
    assert m["wrong_confident_share"] == pytest.approx(0.25)  # ... they count as confident and wrong
    assert m["lost_share"] == pytest.approx(0.25)


def test_a_trajectory_without_any_position_has_no_fix_and_no_tracking():
    truth = straight(20)
    nan = np.full(20, np.nan)
    m = evaluate_trajectory(traj(truth.t, nan, nan, status=("lost",) * 20), truth).metrics
    assert m["n_no_position"] == 20 and m["tracking_share"] == 0.0 and math.isnan(m["first_fix_s"])
    assert math.isnan(m["ate_rmse_m"]) and math.isnan(m["converged_s"]) and m["wrong_confident_share"] == 0
    inf = np.full(20, np.inf)  # what a diverged filter may hold in memory
    m = evaluate_trajectory(traj(truth.t, inf, nan, status=("tracking",) * 20), truth).metrics
    assert m["n_no_position"] == 20 and m["tracking_share"] == 0.0 and m["wrong_confident_share"] == 1.0


def test_summary_says_how_many_poses_have_no_position():
    from workbench.localize.cli.trajectory import summary_lines

    truth = straight(4)
    est = traj(truth.t, [0.0, np.nan, np.nan, 0.3], [0, np.nan, np.nan, 0], status=("tracking",) * 4)
    text = "\n".join(summary_lines(evaluate_trajectory(est, truth)))
    assert "4 of 4 poses matched" in text and "2 of the 4 matched poses (50.0%) have no position" in text
    assert "the ATE is over the 2 with one" in text and "2 of them have status tracking" in text


def test_csv_poses_without_a_position_read_as_nan(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("time,x,y,status\n0,1,2,tracking\n0.1,,,lost\n0.2,nan,NaN,lost\n")
    a = read_trajectory_csv(path)
    assert np.isnan(a.x[1:]).all() and np.isnan(a.y[1:]).all() and a.x[0] == 1.0


@pytest.mark.parametrize("scale", [1.0, 2.0, 1e-3])
def test_tum_quaternions_are_normalised(tmp_path, scale):
    h = math.radians(50)
    path = tmp_path / "q.tum"
    q = np.array([0.0, 0.0, math.sin(h / 2), math.cos(h / 2)]) * scale
    path.write_text("0 1 2 0 " + " ".join(f"{v:.12g}" for v in q) + "\n")
    assert read_tum(path).heading[0] == pytest.approx(h)


def test_tum_yaw_of_a_tilted_unnormalised_quaternion(tmp_path):
    from scipy.spatial.transform import Rotation

    q = Rotation.from_euler("ZYX", [0.7, 0.1, -0.2]).as_quat()  # x, y, z, w
    path = tmp_path / "q.tum"
    path.write_text("0 1 2 0 " + " ".join(f"{3 * v:.12g}" for v in q) + "\n")
    assert read_tum(path).heading[0] == pytest.approx(0.7, abs=1e-9)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("image,x,y,time\na,1,2,0\nb,1,2,0.1\nc,1,2,0\n", "row 4 repeats the time of row 2"),
        ("image,x,y,frame\na,1,2,0\nb,1,2,0\n", "row 3 repeats the time of row 2"),
        ("image,x,y,time\na,1,2,0\nb,1,nan,0.1\n", r"row 3: y: must be a finite number"),
        ("image,x,y,time,kidnapped\na,1,2,0,0\nb,1,2,0.1,2\n", r"row 3: kidnapped: must be 1 or 0"),
        ("image,x,y,time,kidnapped\na,1,2,0,yes\nb,1,2,0.1,0\n", r"row 2: kidnapped: must be a time after"),
    ],
)
def test_bad_truth_numbers_and_times_are_refused(tmp_path, text, message):
    (tmp_path / "poses.csv").write_text(text)
    (tmp_path / "manifest.json").write_text(json.dumps({"fps": 10}))
    with pytest.raises(InputError, match=message):
        read_truth_trajectory(tmp_path / "poses.csv")


@pytest.mark.parametrize(
    ("kw", "fps", "message"),
    [
        ({"kidnaps": [math.nan]}, None, r"--kidnaps: must be a time after .* Got nan"),
        ({"kidnaps": [-1.0]}, None, r"0 < time <= 0\.9 s\)\. Got -1\.0"),
        ({}, 1e-300, r"fps: must be a frame rate from 0\.001 to 10000"),
        ({}, math.nan, r"fps: must be a frame rate"),
    ],
)
def test_truth_fps_and_kidnap_ranges(tmp_path, kw, fps, message):
    rows = ["image,x,y,frame"] + [f"f{k}.jpg,{0.1 * k},0,{k}" for k in range(10)]
    (tmp_path / "poses.csv").write_text("\n".join(rows) + "\n")
    with pytest.raises(InputError, match=message):
        read_truth_trajectory(tmp_path / "poses.csv", fps=10.0 if fps is None else fps, **kw)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"segment": math.nan}, "segment must be a distance"),
        ({"segment": 1e-300}, "segment must be a distance"),
        ({"threshold": math.inf}, "threshold must be a distance"),
        ({"wrong_distance": -1.0}, "wrong_distance must be a distance"),
        ({"hold": math.nan}, "hold must be 0 to"),
        ({"max_dt": math.nan}, "max_dt must be a positive time"),
        ({"max_dt": 0.0}, "max_dt must be a positive time"),
        ({"kidnaps": [math.nan]}, "kidnaps must be finite times"),
    ],
)
def test_metric_settings_have_ranges(kw, message):
    truth = straight(5)
    with pytest.raises(ConfigError, match=message):
        evaluate_trajectory(truth, truth, **kw)
