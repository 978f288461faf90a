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
