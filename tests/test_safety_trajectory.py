"""Hostile inputs to ``lwb evaluate-poses`` on trajectories: refused in one line, nothing written."""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from workbench.core.errors import InputError
from workbench.localize.tracking.trajectory import (
    MAX_ANGLE,
    MAX_COORD,
    MAX_TIME,
    Trajectory,
    read_trajectory_csv,
    read_tum,
)
from workbench.localize.tracking.trajectory_metrics import evaluate_trajectory
from workbench.localize.tracking.truth import read_truth_trajectory

TRUTH = "image,x,y,heading_deg,frame,time,kidnapped\na.jpg,8,7,0,0,0.0,0\nb.jpg,8.1,7,0,1,0.1,0\n"
TRAJ = "time,x,y,heading_deg,status\n0.0,8,7,0,tracking\n0.1,8.1,7,0,tracking\n"


def _make(path, case):
    if case == "fifo":
        os.mkfifo(path)
    elif case == "binary":
        path.write_bytes(b"\xff\xfe\x00garbage\x00" * 50)
    elif case == "folder":
        path.mkdir()
    elif case == "short-lines":
        path.write_text("0 1 2\n")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
@pytest.mark.parametrize(
    ("case", "name", "needle"),
    [
        ("fifo", "est.tum", "not a regular file"),
        ("binary", "est.tum", "is not UTF-8 text"),
        ("folder", "est.tum", "found a folder"),
        ("short-lines", "est.tum", "line 1"),
        ("fifo", "est.csv", "not a regular file"),
    ],
)
def test_hostile_estimates(tmp_path, guarded, case, name, needle):
    truth = tmp_path / "poses.csv"
    truth.write_text(TRUTH)
    est = tmp_path / name
    _make(est, case)
    out = tmp_path / "eval"
    result = guarded(
        ["evaluate-poses", str(est), str(truth), "--out", str(out)], inputs=[truth], outputs=[out]
    )
    result.expect_error(2, needle)
    assert not out.exists()


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
@pytest.mark.parametrize(("case", "needle"), [("fifo", "not a regular file"), ("folder", "found a folder")])
def test_hostile_truth(tmp_path, guarded, case, needle):
    est = tmp_path / "trajectory.csv"
    est.write_text(TRAJ)
    truth = tmp_path / "poses.csv"
    _make(truth, case)
    out = tmp_path / "eval"
    result = guarded(["evaluate-poses", str(est), str(truth), "--out", str(out)], inputs=[est], outputs=[out])
    result.expect_error(2, needle)


# --- hostile numbers: one line naming the file, the line (row) and the column -----------------------

TRUTH3 = (
    "image,x,y,heading_deg,frame,time,kidnapped\n"
    "a.jpg,8,7,0,0,0.0,0\nb.jpg,8.1,7,0,1,0.1,0\nc.jpg,8.2,7,0,2,0.2,0\n"
)
EST_HEADER = "time,x,y,heading_deg,cov_xx,cov_xy,cov_yy,cov_tt,status\n"
EST_ROWS = [
    "0.0,8,7,0,0.01,0,0.01,4,tracking",
    "0.1,8.1,7,0,0.01,0,0.01,4,tracking",
    "0.2,8.2,7,0,0.01,0,0.01,4,tracking",
]
TUM_ROWS = ["0.0 8 7 1.2 0 0 0 1", "0.1 8.1 7 1.2 0 0 0 1", "0.2 8.2 7 1.2 0 0 0 1"]
DIGITS = "1" * 400  # float() makes it inf


def _replace(row: str, sep: str, column: int, text: str) -> str:
    parts = row.split(sep)
    parts[column] = text
    return sep.join(parts)


def _evaluate(tmp_path, guarded, est_name, est_text, truth_text=TRUTH3, *extra, manifest=None):
    truth = tmp_path / "truth" / "poses.csv"
    truth.parent.mkdir()
    truth.write_text(truth_text)
    if manifest is not None:
        (truth.parent / "manifest.json").write_text(manifest)
    est = tmp_path / est_name
    est.write_text(est_text)
    out = tmp_path / "eval"
    result = guarded(
        ["evaluate-poses", est, truth, "--out", out, *extra], inputs=[est, truth.parent], outputs=[out]
    )
    return result, out


@pytest.mark.parametrize(
    ("column", "text", "needles"),
    [
        (0, "nan", ["row 3: time", "'nan'"]),
        (0, "inf", ["row 3: time", "'inf'"]),
        (0, "1e308", ["row 3: time", "1e308"]),
        (0, DIGITS, ["row 3: time", "11111"]),
        (1, "inf", ["row 3: x", "must be a finite number"]),
        (1, "-1e308", ["row 3: x", "-1e308"]),
        (1, DIGITS, ["row 3: x", "characters"]),
        (2, "1e300", ["row 3: y", "1e300"]),
        (1, "", ["row 3: x, y", "both numbers or both empty"]),
        (3, "inf", ["row 3: heading_deg", "'inf'"]),
        (3, "1e308", ["row 3: heading_deg"]),
        (4, "-inf", ["row 3: cov_xx", "'-inf'"]),
        (4, "-1", ["row 3: cov_xx", "variance"]),
        (5, "1e300", ["row 3: cov_xy"]),
        (7, "-4", ["row 3: cov_tt", "variance"]),
        (8, "nan", ["row 3: status", "one of"]),
    ],
)
def test_hostile_numbers_in_a_trajectory_csv(tmp_path, guarded, column, text, needles):
    rows = list(EST_ROWS)
    rows[1] = _replace(rows[1], ",", column, text)
    result, out = _evaluate(tmp_path, guarded, "trajectory.csv", EST_HEADER + "\n".join(rows) + "\n")
    result.expect_error(2, "trajectory.csv", *needles)
    assert not out.exists()


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        (EST_HEADER + EST_ROWS[0] + "\n" + EST_ROWS[0] + "\n", ["row 3: time", "repeats the time of row 2"]),
        ("time,x,x,y\n0,1,2,3\n", ["x", "repeated column"]),
        (EST_HEADER + "0.0," + "9" * 200_000 + ",7,0,,,,,tracking\n", ["not a readable CSV", "field limit"]),
    ],
    ids=["duplicated-time", "repeated-column", "huge-field"],
)
def test_hostile_trajectory_csv_layouts(tmp_path, guarded, text, needles):
    result, out = _evaluate(tmp_path, guarded, "trajectory.csv", text)
    result.expect_error(2, "trajectory.csv", *needles)
    assert not out.exists()


@pytest.mark.parametrize(
    ("column", "text", "needles"),
    [
        (0, "nan", ["line 2: timestamp", "'nan'"]),
        (0, "1e308", ["line 2: timestamp"]),
        (1, "inf", ["line 2: tx", "'inf'"]),
        (2, DIGITS, ["line 2: ty"]),
        (3, "-1e300", ["line 2: tz"]),
        (4, "nan", ["line 2: qx", "'nan'"]),
        (7, "1e308", ["line 2: qw"]),
        (7, "zero", ["line 2: qw", "must be a number"]),
    ],
)
def test_hostile_numbers_in_a_tum_file(tmp_path, guarded, column, text, needles):
    rows = list(TUM_ROWS)
    rows[1] = _replace(rows[1], " ", column, text)
    result, out = _evaluate(tmp_path, guarded, "est.tum", "\n".join(rows) + "\n")
    result.expect_error(2, "est.tum", *needles)
    assert not out.exists()


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        ("0 8 7 1.2 0 0 0 0\n", ["line 1: qx qy qz qw", "norm 0", "0 0 0 0"]),
        ("0 8 7 1.2 0 0 1e-12 0\n", ["line 1: qx qy qz qw", "norm 0"]),
        ("# t\n0 8 7 1.2 0 0 0 1\n0 8 7 1.2 0 0 0 1\n", ["line 3: time", "repeats the time of line 2"]),
        ("0.1 8 7 1.2 0 0 0 1\n0.0 8 7 1.2 0 0 0 1\n", ["line 2: time", "earlier than line 1"]),
    ],
    ids=["zero-quaternion", "tiny-quaternion", "duplicated-time", "backwards"],
)
def test_hostile_tum_poses(tmp_path, guarded, text, needles):
    result, out = _evaluate(tmp_path, guarded, "est.tum", text)
    result.expect_error(2, "est.tum", *needles)
    assert not out.exists()


@pytest.mark.parametrize(
    ("column", "text", "needles"),
    [
        (1, "nan", ["row 3: x", "'nan'"]),
        (1, "", ["row 3: x", "must be a number"]),
        (2, "inf", ["row 3: y", "'inf'"]),
        (2, "1e308", ["row 3: y"]),
        (3, "-inf", ["row 3: heading_deg"]),
        (5, "nan", ["row 3: time", "'nan'"]),
        (5, DIGITS, ["row 3: time"]),
        (5, "0.0", ["row 3: time", "repeats the time of row 2"]),
        (6, "maybe", ["row 3: kidnapped", "'maybe'"]),
    ],
)
def test_hostile_numbers_in_the_truth(tmp_path, guarded, column, text, needles):
    rows = TRUTH3.splitlines()
    rows[2] = _replace(rows[2], ",", column, text)
    result, out = _evaluate(
        tmp_path, guarded, "trajectory.csv", EST_HEADER + "\n".join(EST_ROWS) + "\n", "\n".join(rows) + "\n"
    )
    result.expect_error(2, "poses.csv", *needles)
    assert not out.exists()


FRAMES = "image,x,y,frame\na.jpg,8,7,0\nb.jpg,8.1,7,1\nc.jpg,8.2,7,2\n"


@pytest.mark.parametrize(
    ("truth", "manifest", "extra", "needles"),
    [
        (FRAMES, None, ["--fps", "1e-300"], ["--fps", "1e-300"]),
        (FRAMES, None, ["--fps", "nan"], ["--fps", "nan"]),
        (FRAMES, None, ["--fps", "inf"], ["--fps", "inf"]),
        (FRAMES, None, ["--fps", "-10"], ["--fps", "-10"]),
        (FRAMES, None, ["--fps", "1e9"], ["--fps", "1000000000.0"]),
        (FRAMES, '{"fps": 1e-300}', [], ["manifest.json", "fps", "1e-300"]),
        (FRAMES, '{"fps": NaN}', [], ["manifest.json", "fps", "nan"]),
        (FRAMES, '{"fps": 1e400}', [], ["manifest.json", "fps", "inf"]),
        (FRAMES, '{"fps": ' + "9" * 400 + "}", [], ["manifest.json", "fps", "bits"]),
        (FRAMES.replace(",2\n", "," + "9" * 400 + "\n"), '{"fps": 10}', [], ["poses.csv", "row 4: frame"]),
        (FRAMES.replace(",2\n", ",1\n"), '{"fps": 10}', [], ["poses.csv", "row 4 repeats the time of row 3"]),
        (TRUTH3, None, ["--kidnaps", "nan"], ["--kidnaps", "nan"]),
        (TRUTH3, None, ["--kidnaps", "inf"], ["--kidnaps", "inf"]),
        (TRUTH3, None, ["--kidnaps", "0.1,,0.2"], ["--kidnaps", "0.1,,0.2"]),
        (TRUTH3, None, ["--kidnaps", "-1"], ["poses.csv", "--kidnaps", "after the truth's first", "-1.0"]),
        (TRUTH3, None, ["--kidnaps", "0"], ["poses.csv", "--kidnaps", "0 < time <= 0.2 s"]),
        (TRUTH3, None, ["--kidnaps", "1e9"], ["poses.csv", "--kidnaps", "1000000000.0"]),
        (FRAMES, '{"fps": 10, "kidnaps": [NaN]}', [], ["manifest.json", "kidnaps[0]", "nan"]),
        (FRAMES, '{"fps": 10, "kidnaps": [-5]}', [], ["manifest.json", "kidnaps[0]", "-5"]),
        (FRAMES, '{"fps": 10, "kidnaps": [0.1, 1e308]}', [], ["manifest.json", "kidnaps[1]", "1e+308"]),
        (FRAMES, '{"fps": 10, "kidnaps": [' + "9" * 400 + "]}", [], ["manifest.json", "kidnaps[0]"]),
        (
            FRAMES,
            '{"fps": 10, "kidnaps": [{"frame": 1, "time": Infinity}]}',
            [],
            ["manifest.json", "kidnaps[0]", "inf"],
        ),
        (TRUTH3.replace(",0\nb", ",1\nb"), None, [], ["poses.csv", "row 2: kidnapped", "after the truth"]),
        (TRUTH3, None, ["--segment", "nan"], ["--segment", "nan"]),
        (TRUTH3, None, ["--segment", "1e-300"], ["--segment", "1e-300"]),
        (TRUTH3, None, ["--segment", "inf"], ["--segment", "inf"]),
        (TRUTH3, None, ["--threshold", "-1"], ["--threshold", "-1"]),
        (TRUTH3, None, ["--threshold", "nan"], ["--threshold", "nan"]),
    ],
)
def test_hostile_times_and_options(tmp_path, guarded, truth, manifest, extra, needles):
    result, out = _evaluate(
        tmp_path,
        guarded,
        "trajectory.csv",
        EST_HEADER + "\n".join(EST_ROWS) + "\n",
        truth,
        *extra,
        manifest=manifest,
    )
    result.expect_error(2, *needles)
    assert not out.exists()


# --- a TUM truth (evo's and the TUM RGB-D benchmark's groundtruth.txt) and the evo-like options -------

TUM_TRUTH = "# timestamp tx ty tz qx qy qz qw\n" + "\n".join(TUM_ROWS) + "\n"


def _evaluate_tum_truth(tmp_path, guarded, truth_text, *extra, est_text=None):
    truth = tmp_path / "truth" / "groundtruth.txt"
    truth.parent.mkdir()
    truth.write_text(truth_text)
    est = tmp_path / "trajectory.csv"
    est.write_text(est_text if est_text is not None else EST_HEADER + "\n".join(EST_ROWS) + "\n")
    out = tmp_path / "eval"
    result = guarded(
        ["evaluate-poses", est, truth, "--out", out, *extra], inputs=[est, truth.parent], outputs=[out]
    )
    return result, out


def _tum_with(row: int, column: int, text: str) -> str:
    rows = list(TUM_ROWS)
    rows[row] = _replace(rows[row], " ", column, text)
    return "# timestamp tx ty tz qx qy qz qw\n" + "\n".join(rows) + "\n"


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        (_tum_with(1, 0, "nan"), ["line 3: timestamp", "'nan'"]),
        (_tum_with(1, 0, "inf"), ["line 3: timestamp", "'inf'"]),
        (_tum_with(1, 1, "-inf"), ["line 3: tx", "'-inf'"]),
        (_tum_with(1, 2, "1e308"), ["line 3: ty", "1e308"]),
        (_tum_with(1, 3, DIGITS), ["line 3: tz"]),
        (_tum_with(1, 6, "nan"), ["line 3: qz", "'nan'"]),
        (_tum_with(1, 0, "0.0"), ["line 3: time", "repeats the time of line 2"]),
        (_tum_with(2, 0, "0.05"), ["line 4: time", "earlier than line 3"]),
        (_tum_with(1, 7, "0"), ["line 3: qx qy qz qw", "norm 0", "0 0 0 0"]),
        (_tum_with(1, 7, "0 0"), ["line 3", "must have 8 numbers"]),
        ("0.0 8 7 1.2 0 0 1\n", ["line 1", "must have 8 numbers"]),
        ("0.0,8,7\n", ["line 1", "must have 8 numbers"]),
        ("# only comments\n", ["has no poses"]),
        (_tum_with(1, 1, "9" * 2_000_000), ["line 3: tx", "characters"]),
        ("# " + "c" * 2_000_000 + "\n" + "\n".join(TUM_ROWS[:1]) + "\n1e13 8 7 1.2 0 0 0 1\n", ["line 3"]),
    ],
    ids=[
        "nan-time", "inf-time", "inf-x", "huge-y", "digits-z", "nan-quaternion", "repeated-time",
        "decreasing-time", "zero-quaternion", "too-many-columns", "too-few-columns", "csv-like", "no-poses",
        "huge-field", "huge-comment-then-far-time",
    ],
)
def test_hostile_tum_truth(tmp_path, guarded, text, needles):
    result, out = _evaluate_tum_truth(tmp_path, guarded, text)
    result.expect_error(2, "groundtruth.txt", *needles)
    assert not out.exists()


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (["--t-max-diff", "nan"], ["--t-max-diff", "nan"]),
        (["--t-max-diff", "inf"], ["--t-max-diff", "inf"]),
        (["--t-max-diff", "0"], ["--t-max-diff", "above 0", "Got 0.0"]),
        (["--t-max-diff", "-0.01"], ["--t-max-diff", "-0.01"]),
        (["--t-max-diff", "1e9"], ["--t-max-diff", "at most 1e+06"]),
    ],
)
def test_hostile_evo_options(tmp_path, guarded, extra, needles):
    result, out = _evaluate_tum_truth(tmp_path, guarded, TUM_TRUTH, *extra)
    result.expect_error(2, *needles)
    assert not out.exists()


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (["--t-max-diff", "soon"], ["--t-max-diff", "invalid float value", "'soon'"]),
        (["--align", "sim3"], ["--align", "invalid choice", "'sim3'", "'none', 'se2'"]),
        (["--align", ""], ["--align", "invalid choice"]),
    ],
)
def test_evo_options_argparse_refuses(tmp_path, capsys, extra, needles):
    """What argparse refuses (a word for a number, an unknown alignment) exits 2 with its one error line."""
    from workbench.app.cli import main

    (tmp_path / "groundtruth.txt").write_text(TUM_TRUTH)
    (tmp_path / "trajectory.csv").write_text(EST_HEADER + "\n".join(EST_ROWS) + "\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(SystemExit) as exc:
        main(["evaluate-poses", str(tmp_path / "trajectory.csv"), str(tmp_path / "groundtruth.txt"),
              "--out", str(tmp_path / "eval"), *extra])
    assert exc.value.code == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if ": error: " in line]
    assert len(errors) == 1 and all(n in errors[0] for n in needles), errors
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_align_se2_without_two_distinct_positions_is_refused(tmp_path, guarded):
    est = EST_HEADER + "0.0,8,7,0,0.01,0,0.01,4,tracking\n0.1,,,,,,,,lost\n"
    result, out = _evaluate_tum_truth(tmp_path, guarded, TUM_TRUTH, "--align", "se2", est_text=est)
    result.expect_error(2, "trajectory.csv", "--align", "needs at least 2 matched poses", "got 1")
    assert not out.exists()


# --- properties: random numbers into every numeric field of the readers ----------------------------

HOSTILE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "inf", "-inf", "1e308", "-1e308", "1e309", "0", "-0", "", "NaN", "Infinity"]),
    st.integers(-(10**400), 10**400).map(str),
    st.integers(1, 2000).map(lambda n: "9" * n),
)
PROPERTY = settings(
    max_examples=40,
    deadline=2000,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
LIMIT_S = 2.0  # seconds a three-row file may take to be read or refused


def _read_or_refuse(reader, path):
    start = time.perf_counter()
    try:
        got = reader(path)
    except InputError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 600, str(exc)
        got = None
    assert time.perf_counter() - start < LIMIT_S
    return got


def _valid(tr: Trajectory, coord_limit: float = MAX_COORD) -> None:
    assert np.isfinite(tr.t).all() and (np.diff(tr.t) > 0).all() and (np.abs(tr.t) <= MAX_TIME).all()
    assert (np.isnan(tr.x) == np.isnan(tr.y)).all()
    for v in (tr.x, tr.y):
        assert (np.abs(v[~np.isnan(v)]) <= coord_limit).all()
    h = tr.heading[~np.isnan(tr.heading)]
    assert (np.abs(h) <= math.radians(MAX_ANGLE) + MAX_ANGLE).all()
    if tr.covariance is not None:
        c = tr.covariance
        assert not np.isinf(c).any()
        assert not (c[:, [0, 1, 2], [0, 1, 2]] < 0).any()
    assert all(math.isfinite(k) and tr.t[0] < k <= tr.t[-1] for k in tr.kidnaps)


@PROPERTY
@given(st.integers(0, 2), st.integers(0, 7), HOSTILE)
def test_property_trajectory_csv_numbers(tmp_path_factory, row, column, text):
    rows = list(EST_ROWS)
    rows[row] = _replace(rows[row], ",", column, text)
    path = tmp_path_factory.mktemp("csv") / "trajectory.csv"
    path.write_text(EST_HEADER + "\n".join(rows) + "\n")
    got = _read_or_refuse(lambda p: read_trajectory_csv(p, scale=0.3048), path)
    if got is not None:
        _valid(got)


@PROPERTY
@given(st.integers(0, 2), st.integers(0, 7), HOSTILE)
def test_property_tum_numbers(tmp_path_factory, row, column, text):
    rows = list(TUM_ROWS)
    rows[row] = _replace(rows[row], " ", column, text or "0")
    path = tmp_path_factory.mktemp("tum") / "est.tum"
    path.write_text("\n".join(rows) + "\n")
    got = _read_or_refuse(read_tum, path)
    if got is not None:
        _valid(got)
        assert np.isfinite(got.x).all() and np.isfinite(got.heading).all()


@PROPERTY
@given(st.integers(1, 3), st.integers(1, 6), HOSTILE, st.sampled_from([None, "10", "1e-300", "NaN", "[1]"]))
def test_property_truth_numbers(tmp_path_factory, row, column, text, fps):
    lines = TRUTH3.splitlines()
    if fps is not None:  # frames and the manifest's rate, no time column
        lines = [",".join(p for k, p in enumerate(line.split(",")) if k != 5) for line in lines]
        column = min(column, 5)
    lines[row] = _replace(lines[row], ",", column, text)
    folder = tmp_path_factory.mktemp("truth")
    (folder / "poses.csv").write_text("\n".join(lines) + "\n")
    if fps is not None:
        (folder / "manifest.json").write_text(f'{{"fps": {fps}}}')
    got = _read_or_refuse(read_truth_trajectory, folder / "poses.csv")
    if got is not None:
        _valid(got)
        assert np.isfinite(got.x).all() and np.isfinite(got.y).all()


@PROPERTY
@given(st.integers(0, 2), st.integers(0, 7), HOSTILE)
def test_property_tum_truth_numbers(tmp_path_factory, row, column, text):
    path = tmp_path_factory.mktemp("tumtruth") / "groundtruth.txt"
    path.write_text(_tum_with(row, column, text or "0"))
    got = _read_or_refuse(read_truth_trajectory, path)
    if got is not None:
        _valid(got)
        assert np.isfinite(got.x).all() and np.isfinite(got.y).all() and np.isfinite(got.heading).all()


COORD = st.floats(-1e6, 1e6)


@st.composite
def _pairs(draw):
    n = draw(st.integers(1, 25))
    steps = draw(st.lists(st.floats(1e-3, 10.0), min_size=n, max_size=n))
    t = np.cumsum(steps)
    xy = np.array(draw(st.lists(st.tuples(COORD, COORD), min_size=n, max_size=n)))
    h = np.array(draw(st.lists(st.floats(-10, 10), min_size=n, max_size=n)))
    truth = Trajectory(
        t,
        xy[:, 0],
        xy[:, 1],
        h,
        kidnaps=tuple(sorted(draw(st.sets(st.sampled_from(list(t[1:]) or [t[0]]), max_size=3)) - {t[0]})),
    )
    est_xy = xy + np.array(draw(st.lists(st.tuples(COORD, COORD), min_size=n, max_size=n)))
    lost = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    est_xy[lost] = np.nan
    status = tuple(
        draw(st.lists(st.sampled_from(["initializing", "tracking", "lost"]), min_size=n, max_size=n))
    )
    est = Trajectory(t + draw(st.floats(-1e-4, 1e-4)), est_xy[:, 0], est_xy[:, 1], h[::-1].copy(), status)
    return est, truth, draw(st.floats(1e-3, 100.0))


@PROPERTY
@given(_pairs())
def test_property_metrics_on_random_valid_trajectories_are_finite(pair):
    est, truth, segment = pair
    start = time.perf_counter()
    ev = evaluate_trajectory(est, truth, segment=segment)
    assert time.perf_counter() - start < LIMIT_S
    m = ev.metrics
    assert m["n_positioned"] + m["n_no_position"] == m["n_matched"] == len(est)
    for key, v in m.items():
        assert not (isinstance(v, float) and math.isinf(v)), (key, v)
    for key in ("tracking_share", "lost_share", "wrong_confident_share", "no_position_share"):
        assert 0.0 <= m[key] <= 1.0
    assert math.isfinite(m["ate_rmse_m"]) == (m["n_positioned"] > 0)
    assert m["tracking_share"] <= m["n_positioned"] / m["n_matched"]
