"""``lwb demo``'s tracking stage (issue 17): the settings, the report section, the console lines and
demo_summary.json from a summary built by hand, and the stage itself on a short rendered walk with
ideal boxes (:func:`workbench.localize.ranging.projective.whole_boxes`) standing in for the ONNX model."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from workbench.app import demo
from workbench.app.demo import DemoSettings, print_demo_summary
from workbench.app.demo_checks import TrainingRun
from workbench.app.demo_tracking import (
    TrackPathSettings,
    path_frames,
    render_path,
    track_path,
)
from workbench.app.report import Report
from workbench.app.report_context import ReportExtras, TrackingSummary
from workbench.app.report_sections import SECTIONS
from workbench.app.report_tracking import tracking_lines, tracking_section, tracking_table
from workbench.core.camera import Pose, load_camera
from workbench.core.config import ConfigError
from workbench.core.detection import DetectedBox, Detections
from workbench.core.site import load_site
from workbench.localize.io import read_poses_csv
from workbench.localize.ranging.projective import whole_boxes
from workbench.localize.tracking.trajectory import Trajectory
from workbench.localize.tracking.trajectory_metrics import evaluate_trajectory

WARD = load_site("ward")
CAMERA = load_camera("robot-cam")


# --- settings ----------------------------------------------------------------------------------


@pytest.mark.parametrize("value", [-1, 5, 19, 2.5, True, "300"])
def test_track_frames_out_of_range_are_refused_in_one_line(value):
    with pytest.raises(ConfigError, match=r"track_frames must be 0 \(no tracking stage\) or an integer of "
                       r"at least 20") as err:
        DemoSettings(track_frames=value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "kwargs, frames",
    [({}, 300), ({"quick": True}, 100), ({"track_frames": 0}, 0), ({"quick": True, "track_frames": 40}, 40)],
)
def test_the_stage_tracks_300_frames_100_when_quick_and_none_with_0(kwargs, frames):
    assert DemoSettings(**kwargs).tracked_frames == frames


def test_the_cli_refuses_a_bad_track_frames_before_anything_is_written(guarded, tmp_path):
    res = guarded(["demo", tmp_path / "out", "--track-frames", "-1"], inputs=[], outputs=[])
    assert res.code == 2
    assert "track_frames must be 0 (no tracking stage)" in res.err
    assert len(res.err.strip().splitlines()) == 1


def test_the_cli_passes_track_frames_to_the_demo(monkeypatch, tmp_path):
    from workbench.app import pipeline
    from workbench.app.cli import main

    seen = {}
    monkeypatch.setattr(demo, "run_demo", lambda s: seen.setdefault("settings", s))
    monkeypatch.setattr(pipeline, "print_headline", lambda result: None)
    assert main(["demo", str(tmp_path / "out"), "--quick", "--track-frames", "0"]) == 0
    assert seen["settings"].tracked_frames == 0


def test_the_help_shows_the_default_from_the_settings(capsys):
    from workbench.app.cli import main

    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"(default {demo.TRACK_FRAMES}, quick {demo.QUICK_TRACK_FRAMES})" in text


# --- a summary by hand ---------------------------------------------------------------------------


def walk_summary(offset: float = 0.05, kidnap: bool = True) -> TrackingSummary:
    """A 10 s walk at 10 frames/s along the ward; the estimate ``offset`` metres to the side once fixed
    (after 0.5 s), searching for 1 s after a kidnap at 5 s."""
    t = np.arange(100) / 10.0
    x, y, h = 1.0 + 0.06 * np.arange(100), np.full(100, 3.0), np.zeros(100)
    kidnaps = (5.0,) if kidnap else ()
    status = ["initializing"] * 5 + ["tracking"] * 95
    ex, ey = x.copy(), y + offset
    ex[:5] = 7.0  # the search before the first fix: far off
    if kidnap:
        status[50:60] = ["lost"] * 10
        ex[50:60] = 7.0
    truth = Trajectory(t, x, y, h, kidnaps=kidnaps)
    estimate = Trajectory(t, ex, ey, h, tuple(status))
    ev = evaluate_trajectory(estimate, truth)
    return TrackingSummary(
        ev.metrics, truth, estimate, seconds=2.0, fps=10.0, recoveries=tuple(ev.recoveries)
    )


def test_the_figures_are_after_the_first_fix_with_the_recovery_and_the_speed():
    f = walk_summary().figures()
    assert f["frames"] == 100 and f["path_seconds"] == pytest.approx(10.0)
    assert f["ate_rmse_after_fix_m"] == pytest.approx(0.05)
    assert f["ate_median_after_fix_m"] == pytest.approx(0.05)
    assert f["ate_max_after_fix_m"] == pytest.approx(0.05)
    assert f["ate_rmse_m"] > 1.0  # the search and the lost second count over every frame
    assert f["first_fix_s"] == pytest.approx(0.5)
    assert f["recovery_max_s"] == pytest.approx(1.0) and f["noticed_max_s"] == pytest.approx(0.0)
    assert f["tracking_share"] == pytest.approx(0.85)
    assert f["n_kidnaps"] == 1 and f["frames_per_second"] == pytest.approx(50.0)
    json.dumps(f, allow_nan=True)


@pytest.mark.parametrize(
    "summary, rows",
    [
        (
            walk_summary(),
            {
                "ATE RMSE after the first fix": ("5.0 cm", "10.0 cm"),
                "ATE max after the first fix": ("5.0 cm", "50.0 cm"),
                "first fix": ("0.50 s", "2.00 s"),
                "recovery after the kidnap": ("1.00 s", "3.00 s"),
                "kidnap noticed after (tracking > 1 m off until then)": ("0.00 s", "1.00 s"),
                "share of frames tracking": ("85.0 %", ""),
                "frames per second (detection + filter)": ("50.0", "30"),
            },
        ),
        (walk_summary(kidnap=False), {"recovery after the kidnap": ("no kidnap", "3.00 s")}),
    ],
)
def test_the_table_gives_each_figure_beside_issue_17s_goal(summary, rows):
    table = tracking_table(summary, WARD).set_index("figure")
    for figure, (value, goal) in rows.items():
        assert (table.loc[figure, "value"], table.loc[figure, "goal"]) == (value, goal)


def test_a_kidnap_never_recovered_reads_never():
    s = walk_summary()
    never = TrackingSummary({**s.metrics, "recovery_max_s": math.nan}, s.truth, s.estimate, 2.0, 10.0)
    assert tracking_table(never).set_index("figure").loc["recovery after the kidnap", "value"] == "never"


def test_the_console_lines_and_demo_summary_json(tmp_path, capsys):
    s = walk_summary()
    print_demo_summary(ReportExtras(tracking=s), WARD)
    out = capsys.readouterr().out
    assert "tracking: 100 frames (10 s of path, 1 kidnap) in 2.0 s (50.0 frames/s" in out
    assert "after the first fix: ATE RMSE 5.0 cm, median 5.0 cm, max 5.0 cm; first fix 0.50 s" in out
    assert out.strip().splitlines() == ["", *tracking_lines(s, WARD)][1:]
    result = SimpleNamespace(headline={}, html=tmp_path / "report.html")
    run = TrainingRun(1.0, 1, 1)
    demo._write_demo_summary(tmp_path, {"track": 1.0}, result, {}, run, ReportExtras(tracking=s))
    written = json.loads((tmp_path / "demo_summary.json").read_text())
    assert written["tracking"]["ate_rmse_after_fix_m"] == pytest.approx(0.05)
    assert written["tracking"]["frames"] == 100
    demo._write_demo_summary(tmp_path, {}, result, {}, run, ReportExtras())
    assert json.loads((tmp_path / "demo_summary.json").read_text())["tracking"] is None


def test_the_section_is_on_the_page_only_with_a_tracked_walk(tmp_path):
    assert tracking_section in SECTIONS
    rep = Report("t", tmp_path / "without")
    tracking_section(rep, SimpleNamespace(extras=ReportExtras(), site=WARD))
    assert rep.sections == []
    rep = Report("t", tmp_path / "with")
    tracking_section(rep, SimpleNamespace(extras=ReportExtras(tracking=walk_summary()), site=WARD))
    rep.write()
    md = (tmp_path / "with" / "report.md").read_text()
    assert "Tracking a moving camera" in md and "ATE RMSE after the first fix" in md
    assert (tmp_path / "with" / "trajectory.png").stat().st_size > 10_000
    assert (tmp_path / "with" / "tracking-summary.csv").is_file()




# --- the stage on a rendered walk ----------------------------------------------------------------


def ideal_detect(path: Path, calls: list[int] | None = None):
    """What an ideal detector reports on each frame of the walk in ``path`` (its truth poses' whole boxes)."""
    poses = {
        r["image"]: Pose(float(r["x"]), float(r["y"]), math.radians(float(r["heading_deg"])))
        for r in read_poses_csv(path / "poses.csv")
    }

    def detect(paths):
        if calls is not None:
            calls.append(len(paths))
        return [
            Detections.from_boxes(
                DetectedBox(lm.class_name, b, 1.0, None) for lm, b in whole_boxes(WARD, CAMERA, poses[p.name])
            )
            for p in paths
        ]

    return detect


@pytest.fixture(scope="module")
def walk(tmp_path_factory) -> Path:
    return render_path(WARD, CAMERA, tmp_path_factory.mktemp("walk") / "track_path", 40, 2000, progress=False)


@pytest.mark.slow
def test_the_frames_come_in_order_detected_in_batches(walk):
    calls: list[int] = []
    frames = list(path_frames(walk, ideal_detect(walk, calls), batch=16))
    assert calls == [16, 16, 8]
    assert [f.index for f in frames] == list(range(40))
    assert [f.time for f in frames] == pytest.approx(np.arange(40) / 10.0)
    assert all(f.detections is not None for f in frames)


@pytest.mark.slow
def test_the_stage_tracks_the_walk_and_writes_what_lwb_track_and_evaluate_poses_write(walk, tmp_path):
    tracked = track_path(WARD, CAMERA, walk, ideal_detect(walk), tmp_path / "track",
                         evaluation_out=tmp_path / "track_evaluation",
                         settings=TrackPathSettings(progress=False))
    s = tracked.summary
    assert s.n_frames == 40 and s.fps == 10.0 and s.metrics["n_kidnaps"] == 1
    assert s.metrics["first_fix_s"] <= 1.0
    assert s.metrics["ate_median_after_fix_m"] < 0.15
    for name in ("trajectory.csv", "trajectory.tum"):
        assert (tmp_path / "track" / name).is_file()
    metrics = json.loads((tmp_path / "track_evaluation" / "trajectory_metrics.json").read_text())
    assert metrics["metrics"]["n_matched"] == 40
    assert tracked.detect_seconds >= 0.0
