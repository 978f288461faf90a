"""Evaluation as evo users expect: TUM truth, association within t_max_diff, --align se2, the NEES share."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.app.cli import main
from workbench.core.errors import InputError
from workbench.localize.tracking.trajectory import Trajectory, match_times, write_tum
from workbench.localize.tracking.trajectory_metrics import (
    NEES_BAND,
    align_se2,
    evaluate_trajectory,
    nees,
    transform_se2,
)
from workbench.localize.tracking.truth import read_truth_trajectory

# TUM RGB-D's groundtruth.txt layout: comment lines, then timestamp tx ty tz qx qy qz qw, space separated
TRUTH_TUM = (
    "# ground truth trajectory\n"
    "# file: 'rgbd_dataset_freiburg1_xyz.bag'\n"
    "# timestamp tx ty tz qx qy qz qw\n"
    "0.000000 0 0 1.2 0 0 0 1\n"
    "0.100000 1 0 1.2 0 0 0 1\n"
    "0.200000 2 0 1.2 0 0 0 1\n"
    "0.300000 3 0 1.2 0 0 0 1\n"
)
# errors 0.3, 0.4, 1.2 and 0 m: RMSE sqrt((0.09 + 0.16 + 1.44 + 0) / 4) = 0.65, median 0.35, max 1.2. The
# pose at 0.204 s would meet the truth's 0.2 too (one to one: 0.2 keeps it), the one at 0.35 s meets none
# within 0.01 s; 0.005 s and 0.3095 s are within it. evo_ape (same tz on both sides) reads the same.
EST_TUM = (
    "# timestamp tx ty tz qx qy qz qw\n"
    "0.005000 0 0.3 1.2 0 0 0 1\n"
    "0.100000 1.4 0 1.2 0 0 0 1\n"
    "0.200000 2 1.2 1.2 0 0 0 1\n"
    "0.204000 9 9 1.2 0 0 0 1\n"
    "0.309500 3 0 1.2 0 0 0 1\n"
    "0.350000 3 0 1.2 0 0 0 1\n"
)


@pytest.fixture
def pair(tmp_path):
    (tmp_path / "groundtruth.txt").write_text(TRUTH_TUM)
    (tmp_path / "est.tum").write_text(EST_TUM)
    return tmp_path / "est.tum", tmp_path / "groundtruth.txt"


def test_ate_of_a_hand_computed_tum_pair_as_evo_ape_gives_it(pair, capsys):
    est, truth = pair
    out = est.parent / "eval"
    assert main(["evaluate-poses", str(est), str(truth), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "4 of 6 poses matched with 4 truth poses by time (within 0.01 s)" in text
    assert "truth " + str(truth) + ": TUM, metres, taken on the x-y plane (tz dropped" in text
    m = json.loads((out / "trajectory_metrics.json").read_text())["metrics"]
    assert m["ate_rmse_m"] == pytest.approx(0.65, abs=5e-7)
    assert m["ate_median_m"] == pytest.approx(0.35, abs=5e-7)
    assert m["ate_max_m"] == pytest.approx(1.2, abs=5e-7)
    assert m["t_max_diff_s"] == 0.01 and m["align"] == "none"
    assert m["n_nees"] == 0 and m["n_nees_no_covariance"] == 4 and m["nees_in_band_share"] is None
    # aligned in the plane: what evo's Umeyama (evo.core.geometry.umeyama_alignment, no scale) gives on
    # these 2D points; evo_ape --align itself refuses the pair (a planar trajectory has a degenerate 3D
    # covariance)
    assert main(["evaluate-poses", str(est), str(truth), "--align", "se2", "--out", str(out)]) == 0
    assert "rotated -1.79 deg, moved (-0.1109, -0.3248) m" in capsys.readouterr().out
    m = json.loads((out / "trajectory_metrics.json").read_text())["metrics"]
    assert (m["ate_rmse_m"], m["ate_median_m"], m["ate_max_m"]) == pytest.approx(
        (0.5202917, 0.4506795, 0.8155069), abs=5e-7
    )
    # a wider window lets the pose at 0.35 s meet the truth's 0.3 (0.3095 s is nearer and keeps it)
    assert main(["evaluate-poses", str(est), str(truth), "--t-max-diff", "0.05"]) == 0
    assert "4 of 6 poses matched" in capsys.readouterr().out


def _evo_pairs(est_t, truth_t, max_diff):
    """evo's associate_trajectories, written out: the shorter walks, each stamp's nearest (the earlier on
    a tie) within max_diff; then one to one, the nearer (the earlier) keeping a pose met twice."""
    est_longer = len(est_t) > len(truth_t)
    short, long = (truth_t, est_t) if est_longer else (est_t, truth_t)
    best = {}
    for i, t in enumerate(short):
        d = np.abs(long - t)
        j = int(np.argmin(d))
        if d[j] <= max_diff and (j not in best or d[j] < best[j][0]):
            best[j] = (d[j], i)
    pairs = sorted((i, j) if not est_longer else (j, i) for j, (_, i) in best.items())
    return [p[0] for p in pairs], [p[1] for p in pairs]


@settings(max_examples=60, deadline=2000, derandomize=True)
@given(
    st.lists(st.integers(0, 400), min_size=0, max_size=30, unique=True),
    st.lists(st.integers(0, 400), min_size=1, max_size=30, unique=True),
    st.sampled_from([0.001, 0.01, 0.05]),
)
def test_property_association_is_evos_one_to_one(est_ms, truth_ms, max_diff):
    est_t, truth_t = np.sort(est_ms) / 1000.0, np.sort(truth_ms) / 1000.0
    zeros = np.zeros(len(est_t)), np.zeros(len(truth_t))
    ei, ti = match_times(Trajectory(est_t, *[zeros[0]] * 3), Trajectory(truth_t, *[zeros[1]] * 3), max_diff)
    assert (ei.tolist(), ti.tolist()) == _evo_pairs(est_t, truth_t, max_diff)
    assert len(set(ei.tolist())) == len(ei) and len(set(ti.tolist())) == len(ti)


def test_truth_in_tum_is_read_on_the_floor_plane(tmp_path):
    path = tmp_path / "truth.tum"
    h = math.radians(30)
    path.write_text(f"# t\n0 1 2 0.5 0 0 {math.sin(h / 2)} {math.cos(h / 2)}\n0.1 1 2.5 0.7 0 0 0 1\n"
                    "0.2 5 2.5 0.7 0 0 0 1\n")
    tr = read_truth_trajectory(path, scale=0.3048)  # metres: the site's scale does not apply
    assert tr.x.tolist() == [1, 1, 5] and tr.y.tolist() == [2, 2.5, 2.5]
    assert tr.heading[0] == pytest.approx(h) and tr.extra["z"].tolist() == [0.5, 0.7, 0.7]
    assert tr.kidnaps == (0.2,)  # the 4 m jump
    assert read_truth_trajectory(path, kidnaps=[0.1]).kidnaps == (0.1,)
    with pytest.raises(InputError, match=r"truth\.tum: --kidnaps: must be a time after"):
        read_truth_trajectory(path, kidnaps=[0.0])


def test_our_trajectory_csv_against_a_tum_truth(tmp_path, capsys):
    (tmp_path / "truth.txt").write_text(TRUTH_TUM)
    (tmp_path / "trajectory.csv").write_text(
        "time,x,y,heading_deg,status\n0.000000,0,0.3,0,tracking\n0.100000,1.4,0,0,tracking\n"
        "0.200000,2,1.2,0,tracking\n0.300000,3,0,0,tracking\n"
    )
    assert main(["evaluate-poses", str(tmp_path / "trajectory.csv"), str(tmp_path / "truth.txt")]) == 0
    text = capsys.readouterr().out
    assert "4 of 4 poses matched" in text and "0.65 m" in text


def test_align_se2_recovers_a_rotated_and_moved_copy(pair, capsys):
    est, truth = pair
    tru = read_truth_trajectory(truth)
    a, tx, ty = math.radians(30.0), 5.0, -2.0
    c, s = math.cos(a), math.sin(a)
    moved = Trajectory(tru.t, c * tru.x - s * tru.y + tx, s * tru.x + c * tru.y + ty, tru.heading + a)
    ev = evaluate_trajectory(moved, tru, align="se2")
    m = ev.metrics
    assert m["ate_rmse_m"] == pytest.approx(0.0, abs=1e-9) and m["ate_max_m"] == pytest.approx(0.0, abs=1e-9)
    assert m["heading_rmse_deg"] == pytest.approx(0.0, abs=1e-6)
    # the alignment undoes the move: rotate by -30 deg, then translate by -R^T t
    assert m["align_rotation_deg"] == pytest.approx(-30.0)
    assert (m["align_tx_m"], m["align_ty_m"]) == pytest.approx((-(c * tx + s * ty), -(-s * tx + c * ty)))
    assert evaluate_trajectory(moved, tru).metrics["ate_rmse_m"] > 1.0  # the default stays none
    path = write_tum(est.parent / "moved.tum", moved)
    assert main(["evaluate-poses", str(path), str(truth), "--align", "se2"]) == 0
    text = capsys.readouterr().out
    assert "aligned (--align se2: least-squares rotation and translation in the plane, no scale" in text
    assert "rotated -30 deg" in text


def test_umeyama_in_the_plane_by_hand():
    # two points: the rotation that turns (1, 0) - (-1, 0) into (0, 1) - (0, -1) is +90 deg, no scale
    angle, tx, ty = align_se2(np.array([[-1.0, 0], [1, 0]]), np.array([[3.0, -2], [3, 2]]))
    assert math.degrees(angle) == pytest.approx(90.0) and (tx, ty) == pytest.approx((3.0, 0.0))
    # scale is not fitted: a copy twice as large keeps the rotation 0 and a residual
    angle, tx, ty = align_se2(np.array([[0.0, 0], [1, 0]]), np.array([[0.0, 0], [2, 0]]))
    assert angle == pytest.approx(0.0) and (tx, ty) == pytest.approx((0.5, 0.0))
    with pytest.raises(InputError, match=r"e\.tum: --align: --align se2 needs at least 2 matched poses"):
        align_se2(np.array([[1.0, 1.0]]), np.array([[2.0, 2.0]]), "e.tum")
    with pytest.raises(InputError, match="at distinct places"):
        align_se2(np.array([[1.0, 1], [1, 1]]), np.array([[2.0, 2], [3, 3]]))


def test_transform_rotates_the_covariance():
    cov = np.zeros((1, 3, 3))
    cov[0, 0, 0], cov[0, 1, 1] = 4.0, 1.0
    tr = Trajectory(np.zeros(1), np.ones(1), np.zeros(1), np.zeros(1), covariance=cov)
    out = transform_se2(tr, math.pi / 2, 1.0, 0.0)
    assert (out.x[0], out.y[0]) == pytest.approx((1.0, 1.0)) and out.heading[0] == pytest.approx(math.pi / 2)
    assert np.diag(out.covariance[0])[:2] == pytest.approx([1.0, 4.0])


def test_nees_by_hand():
    cov = np.array(
        [[[2.0, 1.0], [1.0, 2.0]], [[0.01, 0], [0, 0.04]], [[0.0, 0], [0, 0]], [[np.nan, 0], [0, 1]]]
    )
    e = np.array([[1.0, 1.0], [0.1, 0.2], [0.1, 0.0], [0.1, 0.0]])
    v = nees(e, cov)
    # (1, 1) C^-1 (1, 1)^T with C^-1 = [[2, -1], [-1, 2]] / 3 is 2/3; 1 + 1; a zero covariance; unknown
    assert v[:2] == pytest.approx([2 / 3, 2.0]) and v[2] == math.inf and math.isnan(v[3])
    band = (-2 * math.log(0.975), -2 * math.log(0.025))  # the chi-square quantiles of 2 dof
    assert np.allclose(NEES_BAND, band)


def test_nees_share_over_tracking_poses_printed_and_saved(tmp_path, capsys):
    """Against sigma 0.1 m (x), 0.2 m (y): NEES 1 and 2 inside the band, 9 above, 1e-4 below; a tracking
    pose without a covariance is left out and counted, a lost one is not a tracking frame."""
    truth = tmp_path / "poses.csv"
    truth.write_text("image,x,y,time\n" + "".join(f"f{k}.jpg,{k},0,{k / 10:.6f}\n" for k in range(6)))
    rows = [
        "0.000000,0.1,0,0,0.01,0,0.04,1,tracking",
        "0.100000,1.1,0.2,0,0.01,0,0.04,1,tracking",
        "0.200000,2,0.6,0,0.01,0,0.04,1,tracking",
        "0.300000,3.001,0,0,0.01,0,0.04,1,tracking",
        "0.400000,4.5,0,0,,,,,tracking",
        "0.500000,9,0,0,0.01,0,0.04,1,lost",
    ]
    est = tmp_path / "trajectory.csv"
    est.write_text("time,x,y,heading_deg,cov_xx,cov_xy,cov_yy,cov_tt,status\n" + "\n".join(rows) + "\n")
    out = tmp_path / "eval"
    assert main(["evaluate-poses", str(est), str(truth), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    shown = {line[:40].strip(): line[40:].strip() for line in text.splitlines()}
    assert shown["share tracking with NEES in 95% band"] == "0.5"
    assert "1 of the tracking poses have no covariance: the NEES share leaves them out (it is over 4)" in text
    assert "below 25.0% (covariance too large), above 25.0% (too small)" in text
    m = json.loads((out / "trajectory_metrics.json").read_text())["metrics"]
    assert m["nees_in_band_share"] == 0.5 and m["n_nees"] == 4 and m["n_nees_no_covariance"] == 1
    assert m["nees_band_low"] == pytest.approx(0.0506356) and m["nees_band_high"] == pytest.approx(7.377759)


@pytest.mark.slow
def test_lwb_track_output_meets_every_frame_of_lwb_synth_truth(tmp_path, capsys):
    """lwb track's trajectory (times to the microsecond, from lwb synth's poses.csv) matches every frame of
    that truth within the default 0.01 s, as CSV and as TUM, and against the truth written as TUM."""
    w, t = tmp_path / "W", tmp_path / "T"
    synth = ["synth", "clinic", "robot-cam", str(w), "--mode", "path", "--images", "12", "--seed", "3"]
    assert main(synth) == 0
    track = ["track", "clinic", "robot-cam", str(w / "images"), "--detections", str(w / "groundtruth.jsonl"),
             "--odometry", str(w / "odometry.csv"), "--timestamps", str(w / "poses.csv"), "--out", str(t)]
    assert main(track) == 0
    write_tum(tmp_path / "groundtruth.txt", read_truth_trajectory(w / "poses.csv"), z=1.2)
    capsys.readouterr()
    rmse = []
    for est, truth in ((t / "trajectory.csv", w / "poses.csv"), (t / "trajectory.tum", w / "poses.csv"),
                       (t / "trajectory.tum", tmp_path / "groundtruth.txt")):
        out = tmp_path / f"eval-{len(rmse)}"
        assert main(["evaluate-poses", str(est), str(truth), "--site", "clinic", "--out", str(out)]) == 0
        assert "12 of 12 poses matched with 12 truth poses by time (within 0.01 s)" in capsys.readouterr().out
        rmse.append(json.loads((out / "trajectory_metrics.json").read_text())["metrics"]["ate_rmse_m"])
    assert rmse == pytest.approx([rmse[0]] * 3, abs=1e-6)
