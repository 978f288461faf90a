"""Issue 16 item 4: measuring data association against truth poses, and the report on a clinic."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from workbench.app.association_analysis import (
    association_summary,
    error_by_instances,
    true_instances,
)
from workbench.app.pipeline import ReportSettings, for_site, run_report
from workbench.core.boxes import Box
from workbench.core.camera import Pose, load_camera
from workbench.core.detection import DetectedBox
from workbench.core.errors import InputError
from workbench.core.site import load_site
from workbench.localize.ranging.projective import whole_boxes

CORRIDOR = Pose(7.0, 7.0, 0.0)


@pytest.fixture(scope="module")
def clinic():
    return load_site("clinic"), load_camera("robot-cam")


def test_true_instances_name_the_instance_each_projected_box_shows(clinic):
    site, camera = clinic
    seen = whole_boxes(site, camera, CORRIDOR)
    assert len({lm.class_name for lm, _ in seen}) < len(seen)  # a repeated class among them
    boxes = [DetectedBox(lm.class_name, box) for lm, box in seen]
    boxes.append(DetectedBox("bed", Box(5.0, 5.0, 15.0, 12.0)))  # no bed projects there
    assert true_instances(site, camera, CORRIDOR, boxes) == [lm.id for lm, _ in seen] + [None]


@pytest.mark.parametrize("boxes", [[], [DetectedBox("no_such_class", Box(0, 0, 10, 10))]])
def test_true_instances_of_no_boxes_or_an_unknown_class(clinic, boxes):
    site, camera = clinic
    assert true_instances(site, camera, CORRIDOR, boxes) == [None] * len(boxes)


def _records(rows):
    cols = ("source", "status", "error", "n_seen", "n_true_boxes", "n_correct", "association_right")
    return pd.DataFrame([dict(zip(cols, r)) for r in rows], columns=list(cols))


SUMMARY_CASES = [
    # (rows, expected summary fields)
    ([], {}),
    (
        [
            ("detector", "ok", 0.05, 3, 3, 3, True),
            ("detector", "ok", 2.50, 4, 4, 0, False),  # wrong but confident
            ("detector", "ambiguous", math.nan, 3, 3, 0, False),
            ("detector", "failed", math.nan, 1, 1, 0, False),
        ],
        {
            "frames": 4,
            "box_accuracy": 3 / 11,
            "frames_3plus": 3,
            "frames_3plus_right": 1 / 3,
            "ambiguous": 0.25,
            "failed": 0.25,
            "wrong_but_confident": 0.25,
            "localized": 2,
            "median": 1.275,
        },
    ),
]


@pytest.mark.parametrize("rows, expected", SUMMARY_CASES)
def test_association_summary(rows, expected):
    table = association_summary(_records(rows))
    if not expected:
        assert table.empty
        return
    row = table.iloc[0]
    for key, value in expected.items():
        assert row[key] == pytest.approx(value), key


def test_error_by_instances_bins_five_and_more_together():
    rows = [("gt_boxes", "ok", 0.01 * n, n, n, n, True) for n in (1, 2, 5, 6, 9)]
    table = error_by_instances(_records(rows))
    assert list(table["instances_seen"]) == ["1", "2", "5+"]
    assert list(table["frames"]) == [1, 1, 3]
    assert table["median"].iloc[-1] == pytest.approx(0.06)


def test_a_clinic_report_takes_association_and_refuses_unique_class_solvers(clinic, tmp_path):
    site, _ = clinic
    s = ReportSettings(
        annotations=tmp_path, truth=tmp_path / "t.csv", site="clinic", camera="robot-cam", out=tmp_path / "r"
    )
    chosen, names = for_site(s, site)
    assert (chosen.solvers, chosen.primary, names) == ("associate", "associate", ["associate"])
    from dataclasses import replace

    for field, value in (("solvers", "ransac"), ("primary", "lls")):
        with pytest.raises(InputError, match=f"repeats landmark classes.*{field} must be 'associate'"):
            for_site(replace(s, **{field: value}), site)
    ward = load_site("ward")
    assert for_site(s, ward)[1][0] != "associate"  # the ward keeps today's solvers


@pytest.mark.slow
def test_report_on_a_clinic_shows_association_figures(clinic, tmp_path):
    from workbench.core.detection import Detections
    from workbench.datasets.io import load_dataset
    from workbench.datasets.synth import SynthSettings, render_dataset

    site, _ = clinic
    ev = render_dataset(
        "clinic",
        "robot-cam",
        tmp_path / "eval",
        SynthSettings(n_images=16, seed=5, val_fraction=0.0, formats=("voc",), progress=False),
    )
    ds = load_dataset(ev.dataset_paths["voc"], classes=list(site.classes))
    dets = [Detections.from_truth(im.objects, ds.classes) for im in ds.images]
    result = run_report(
        ReportSettings(
            annotations=ev.dataset_paths["voc"],
            truth=ev.poses_csv,
            site="clinic",
            camera="robot-cam",
            out=tmp_path / "report",
            progress=False,
        ),
        detections=dets,
        model_classes=ds.classes,
    )
    html = result.html.read_text(encoding="utf-8")
    assert "Data association" in html and "association-summary.csv" in html
    summary = pd.read_csv(tmp_path / "report" / "association-summary.csv")
    assert set(summary["source"]) == {"gt_boxes", "detector"}
    assert np.all((summary["box_accuracy"] >= 0) & (summary["box_accuracy"] <= 1))
    poses = pd.read_csv(tmp_path / "report" / "poses_all.csv")
    assert set(poses["solver"]) == {"associate"}
    assert {"assignment", "n_seen", "association_right"} <= set(poses.columns)
    assert list((tmp_path / "report").glob("alternatives-*.png"))
    assert "median position error (associate, detector boxes)" in result.headline
