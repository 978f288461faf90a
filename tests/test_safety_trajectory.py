"""Hostile inputs to ``lwb evaluate-poses`` on trajectories: refused in one line, nothing written."""

from __future__ import annotations

import os

import pytest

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
