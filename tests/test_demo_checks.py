"""The demo's own verdict on its run: training_run, the warning lines, the looks table, and that the
warnings are the first lines of the console summary and of the report."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import pandas as pd
import pytest

from workbench.app.demo_checks import Expectations, demo_warnings, look_figures, looks_table, training_run

GOOD = {"position_error": 0.06, "localized": 0.97}
EXPECT = Expectations(min_epochs=8, max_position_error=0.10, min_localized=0.95, held_out=(0.15, 0.85))
# what train() returns once it reports how the run went (issue 15 item 6)
BUSY = {
    "epochs": 1,
    "epochs_done": 1,
    "epochs_planned": 200,
    "threads": 2,
    "load_seen": {"cpus": 2, "busy_cores_median": 1.6, "start": {"loadavg": 3.9}, "end": {"loadavg": 2.1}},
    "epoch_seconds": [412.0],
    "warnings": ["only 1 epoch fit in the budget: the machine was busy (load 3.90 on 2 cores)"],
    "history": [{"epoch": 1, "seconds": 412.0}],
}


@pytest.mark.parametrize(
    "result, figures, expect, want",
    [
        # a healthy run says nothing
        ({"epochs": 9, "history": [{"seconds": 60.0}] * 9}, GOOD, EXPECT, []),
        # train()'s own warning, too few epochs, and both figures short: four lines, each saying why
        (
            BUSY,
            {"position_error": 1.56, "localized": 0.15},
            EXPECT,
            [
                "training: only 1 epoch fit",
                "training fit only 1 epochs (the demo expects at least 8)",
                "median position error 156.0 cm is above the 10.0 cm",
                "15.0 % of the evaluation images",
            ],
        ),
        # a run without the new fields: epochs from the history
        ({"epochs": 200, "history": [{"seconds": 90.0}] * 3}, GOOD, EXPECT, ["training fit only 3 epochs"]),
        # a figure that could not be measured (NaN) is short of any goal
        (
            {"epochs": 9, "history": [{}] * 9},
            {"position_error": math.nan, "localized": 0.99},
            EXPECT,
            ["median position error n/a"],
        ),
        # a quick run has an epoch floor only
        ({"epochs": 3, "history": [{}] * 3}, {"position_error": 0.8, "localized": 0.4}, Expectations(2), []),
    ],
)
def test_demo_warnings(result, figures, expect, want):
    lines = demo_warnings(training_run(result, 10.0), figures, expect)
    assert len(lines) == len(want)
    for line, start in zip(lines, want):
        assert start in line
    if result is BUSY:  # the reason: epochs fit, seconds per epoch, threads, load seen
        assert (
            "1 epochs fit in the 10-minute budget, 412 s per epoch, 2 torch threads, "
            "other processes kept 1.6 of 2 cores busy, load average 3.90 -> 2.10" in lines[1]
        )


def test_train_checked_its_own_floor_so_the_demo_does_not_repeat_it():
    lines = demo_warnings(training_run({**BUSY, "warn_below_epochs": 8}, 10.0), GOOD, EXPECT)
    assert lines == [f"training: {BUSY['warnings'][0]}"]
    # a lower floor of train()'s own leaves the demo's to say
    assert len(demo_warnings(training_run({**BUSY, "warn_below_epochs": 1}, 10.0), GOOD, EXPECT)) == 2


def test_training_run_reads_the_run_folders_run_json(tmp_path):
    import json

    fields = {k: v for k, v in BUSY.items() if k not in ("epochs", "history")}
    (tmp_path / "run.json").write_text(json.dumps(fields), encoding="utf-8")
    run = training_run({"out": str(tmp_path), "epochs": 200, "history": [{"seconds": 412.0}]}, 10.0)
    assert (run.epochs_done, run.epochs_planned, run.threads) == (1, 200, 2)
    assert run.warnings == tuple(BUSY["warnings"])


def test_expectations_refuse_a_zero_floor():
    with pytest.raises(Exception, match="min_epochs"):
        Expectations(min_epochs=0)


def _ctx(median: float, success: float) -> SimpleNamespace:
    summary = pd.DataFrame(
        [
            {"source": "detector", "solver": "ransac", "median": median, "success_rate": success},
            {"source": "gt_boxes", "solver": "ransac", "median": 0.01, "success_rate": 1.0},
        ]
    )
    metrics = {"summary": {"map50_95": 0.81, "height_err_pct_median": 1.4}}
    return SimpleNamespace(settings=SimpleNamespace(primary="ransac"), metrics=metrics, summary=summary)


def test_look_figures_and_table():
    ctx = _ctx(0.068, 0.964)
    f = look_figures(ctx.metrics, ctx.summary, "ransac")
    assert f == {"map50_95": 0.81, "height_err_pct_median": 1.4, "position_error": 0.068, "localized": 0.964}
    table = looks_table(
        {"training look": f, "held-out look (evening-shift)": {**f, "position_error": 0.12}}, "ransac"
    )
    assert list(table.columns) == ["figure", "training look", "held-out look (evening-shift)", "gap"]
    assert table["training look"].tolist() == ["0.810", "1.40 %", "6.8 cm", "96.4 %"]
    assert table["held-out look (evening-shift)"].tolist()[2] == "12.0 cm"
    assert table["gap"].tolist() == ["0.000", "0.00 %", "5.2 cm", "0.0 %"]  # held out minus trained on


def test_demo_console_and_summary_put_the_warnings_first(capsys):
    from workbench.app.demo import DemoSettings, _Extras, print_demo_summary

    extras = _Extras(
        training_run(BUSY, 10.0),
        DemoSettings().expectations,
        {
            "held-out look (x)": {
                "map50_95": 0.5,
                "height_err_pct_median": 3.0,
                "position_error": 0.3,
                "localized": 0.5,
            }
        },
    )
    made = extras(_ctx(1.56, 0.15))
    # two of the training look, two of the run, and the held-out look's error and share localized
    assert made is extras.made and len(made.warnings) == 6
    assert made.warnings[-2].startswith("in the held-out look (x), the median position error 30.0 cm")
    assert "50.0 % of the evaluation images were localized, below the 85.0 %" in made.warnings[-1]
    assert made.looks is not None
    assert list(made.looks.columns)[1:] == ["training look", "held-out look (x)", "gap"]
    print_demo_summary(made)
    out = [line for line in capsys.readouterr().out.splitlines() if line]
    assert all(line.startswith("WARNING: ") for line in out[:6])
    assert "training look" in out[6]


def test_demo_expectations_default_and_quick():
    from workbench.app.demo import DemoSettings

    assert DemoSettings().expectations == EXPECT
    assert DemoSettings(quick=True).expectations == Expectations(min_epochs=2)
    assert DemoSettings(min_epochs=5).expectations.min_epochs == 5
    with pytest.raises(Exception, match="min_epochs"):
        DemoSettings(min_epochs=0)


def test_report_writes_its_warnings_first(tmp_path):
    from workbench.app.report import Report

    rep = Report("T", tmp_path)
    rep.headline = {"mAP50": "0.9"}
    rep.warnings = ["training fit only 1 epochs <load>"]
    rep.text(rep.section("1. S"), "body")
    html = rep.write().read_text(encoding="utf-8")
    md = (tmp_path / "report.md").read_text(encoding="utf-8").splitlines()
    assert md[:3] == ["# T", "", "> **Warning:** training fit only 1 epochs <load>"]
    body = html[html.index("<body>") :]
    assert body.index("Warning:") < body.index('class="headline"') < body.index("body</p>")
    assert "&lt;load&gt;" in body  # escaped


@pytest.mark.parametrize(
    ("given", "want"),
    [
        (None, {}),
        ("none", {"held_out_look": None}),
        ("NONE ", {"held_out_look": None}),
        ("dusk", {"held_out_look": "dusk"}),
    ],
)
def test_demo_cli_held_out_look(given, want):
    from workbench.app.cli.pipeline import _held_out

    assert _held_out(given) == want


def test_demo_settings_refuse_a_bad_look_before_rendering():
    from workbench.app.demo import DemoSettings
    from workbench.core.errors import ConfigError

    with pytest.raises(ConfigError, match="seed:"):
        DemoSettings(held_out_look="seed:x")
    assert DemoSettings(held_out_look=None).held_out_look is None


def test_box_range_table_takes_a_detector_that_found_nothing():
    """No box ranged (an undertrained detector): an empty table, not a KeyError on 'source'."""
    from workbench.app.analysis import box_range_table
    from workbench.core.annotations import Dataset

    table = box_range_table({"box_rows": []}, pd.DataFrame(), Dataset(Path(), (), ("sign",), "synthetic"))
    assert table.empty
