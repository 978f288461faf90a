"""The recall breakdown in ``lwb report`` (by range from the render's groundtruth.jsonl, by box height)
and in ``lwb val`` (its printout, metrics.json, CSVs and PNG; a real set gets no table by range)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest
from test_pipeline_report import _fake_detections

from workbench.app.pipeline import ReportSettings, run_report


@pytest.fixture(scope="module")
def ward(tmp_path_factory):
    from workbench.datasets.synth import SynthSettings, render_dataset

    out = tmp_path_factory.mktemp("breakdown_report") / "eval"
    settings = SynthSettings(n_images=6, seed=11, val_fraction=0.0, formats=("voc",), progress=False)
    return render_dataset("ward", "robot-cam", out, settings)


def _report(ward, annotations, out):
    from workbench.core.site import load_site
    from workbench.datasets.io import load_dataset

    classes = load_site("ward").classes
    ds = load_dataset(annotations, classes=list(classes))
    s = ReportSettings(annotations=annotations, truth=ward.poses_csv, site="ward", camera="robot-cam",
                       out=out, progress=False, sample_maps=1, solvers="linear_ls", primary="linear_ls")
    return run_report(s, detections=_fake_detections(ds, np.random.default_rng(0)), model_classes=classes)


@pytest.mark.slow
def test_report_shows_recall_by_range_and_by_box_height(ward, tmp_path):
    result = _report(ward, ward.dataset_paths["voc"], tmp_path / "rep")
    html, out = result.html.read_text(), tmp_path / "rep"
    assert "Where it misses" in html and "Recall against range and box height" in html
    by_range = pd.read_csv(out / "recall-by-range.csv")
    assert list(by_range["bin"]) == ["0-3 m", "3-6 m", "6-10 m", ">= 10 m"]
    by_height = pd.read_csv(out / "recall-by-height.csv")
    assert by_height["instances"].sum() == by_range["instances"].sum() > 0
    assert by_height["false_boxes"].sum() == 1  # the planted false positive
    assert (out / "recall-breakdown.png").is_file()


@pytest.fixture(scope="module")
def tiny_model(ward, tmp_path_factory):
    """A one-epoch detector on the render (its boxes do not matter: the breakdown's plumbing does)."""
    from test_train import tiny_settings

    from workbench.datasets.io import load_dataset
    from workbench.training.train import train

    ds = load_dataset(ward.dataset_paths["voc"])
    root = tmp_path_factory.mktemp("breakdown_model")
    return train(tiny_settings(root / "run", epochs=1), dataset=ds, val_dataset=ds)["best"]


@pytest.mark.slow
def test_val_writes_the_breakdown_and_leaves_out_ranges_a_real_set_lacks(ward, tiny_model, tmp_path, capsys):
    from workbench.app.cli import main

    voc = ward.dataset_paths["voc"]
    argv = ["val", str(tiny_model), str(voc), "--conf", "0.001", "--device", "cpu"]
    assert main([*argv, "--out", str(tmp_path / "val")]) == 0
    printed = capsys.readouterr().out
    assert "range" in printed and "6-10 m" in printed and ">= 128 px" in printed and "false boxes" in printed
    metrics = json.loads((tmp_path / "val" / "metrics.json").read_text())
    b = metrics["breakdown"]
    assert "groundtruth.jsonl" in b["range_note"] and b["no_range"] == 0
    assert sum(r["instances"] for r in b["by_range"]) == b["instances"] == metrics["summary"]["instances"]
    assert set(b["thresholds"].values()) == {0.001}
    for name in ("recall_by_range.csv", "recall_by_height.csv", "recall_breakdown.png"):
        assert (tmp_path / "val" / name).is_file(), name

    alone = tmp_path / "alone" / "voc"  # the same labels without the render's groundtruth.jsonl
    shutil.copytree(voc, alone)
    assert main(["val", str(tiny_model), str(alone), "--device", "cpu", "--out", str(tmp_path / "v2")]) == 0
    assert "no table by range: the data records no ranges" in capsys.readouterr().out
    assert not (tmp_path / "v2" / "recall_by_range.csv").exists()
    assert (tmp_path / "v2" / "recall_by_height.csv").is_file()
    truth = str(ward.out / "groundtruth.jsonl")
    assert main(["val", str(tiny_model), str(alone), "--device", "cpu", "--out", str(tmp_path / "v3"),
                 "--truth", truth]) == 0
    assert json.loads((tmp_path / "v3" / "metrics.json").read_text())["breakdown"]["by_range"] is not None
