"""The end-to-end report on a small rendered ward: structure, figures, tables and the error budget.

The detector is replaced by jittered truth boxes plus one false positive, so that the test checks the
pipeline's measuring, not a model's training (the demo and its benchmark do that).
"""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from workbench.app.pipeline import ReportSettings, run_report


@pytest.fixture(scope="module")
def ward_eval(tmp_path_factory):
    from workbench.datasets.synth import SynthSettings, render_dataset

    out = tmp_path_factory.mktemp("ward_eval")
    return render_dataset(
        "ward",
        "robot-cam",
        out / "eval",
        SynthSettings(n_images=14, seed=7, val_fraction=0.0, formats=("voc",), progress=False),
    )


def _fake_detections(ds, rng):
    from workbench.core.detection import Detections

    dets = []
    for k, im in enumerate(ds.images):
        boxes = np.array([o.box.to_array() for o in im.objects]).reshape(-1, 4)
        boxes = boxes + rng.normal(0, 0.7, boxes.shape)
        ids = np.array([ds.class_id(o.class_name) for o in im.objects], dtype=np.int64)
        scores = np.full(len(ids), 0.9)
        if k == 0:  # one false positive: a class that is not in this image
            missing = next(c for c in range(len(ds.classes)) if c not in ids)
            boxes = np.vstack([boxes, [[10, 10, 60, 90]]])
            ids, scores = np.append(ids, missing), np.append(scores, 0.8)
        dets.append(Detections(boxes, scores, ids))
    return dets


@pytest.mark.slow
def test_report_structure(ward_eval, tmp_path):
    from workbench.core.site import load_site
    from workbench.datasets.io import load_dataset

    classes = load_site("ward").classes
    ds = load_dataset(ward_eval.dataset_paths["voc"], classes=list(classes))
    dets = _fake_detections(ds, np.random.default_rng(0))
    s = ReportSettings(  # no model: the detections and their class names are given
        annotations=ward_eval.dataset_paths["voc"],
        truth=ward_eval.poses_csv,
        site="ward",
        camera="robot-cam",
        out=tmp_path / "rep",
        progress=False,
        sample_maps=2,
        sigma_h_rel=0.01,
    )
    result = run_report(s, detections=dets, model_classes=classes)

    out = tmp_path / "rep"
    html = result.html.read_text()
    md = (out / "report.md").read_text()
    for title in ("Detector", "Box accuracy", "Ranging", "Pose", "Error budget", "Site maps", "Failures"):
        assert title in html and title in md
    assert "height sigma = hypot(1 px, 1.00 % of h)" in md  # the detector's noise model is stated
    targets = re.findall(r"\]\(([^)]+)\)", md)
    assert any(t.startswith("map-") for t in targets) and "error-heatmap.png" in targets
    for target in targets:  # every image and table the report references exists
        assert (out / target).is_file(), target
    budget = pd.read_csv(out / "error-budget.csv")
    assert set(budget["solver"]) == {
        "linear_ls",
        "three_circles",
        "region",
        "pixel_mle",
        "range_bearing",
        "ransac",
    }
    # with exact ranges the geometry-only error is tiny; jittered boxes cost more
    rb = budget.set_index("solver").loc["range_bearing"]
    assert rb["true_median"] < 0.01 and rb["detector_median"] > rb["true_median"]
    pose = pd.read_csv(out / "pose-summary.csv")
    assert {"true", "gt_boxes", "detector"} <= set(pose["source"]) and len(pose) == 18
    per_class = pd.read_csv(out / "per-class-ap.csv")
    assert len(per_class) == len(classes)
    summary = pd.read_csv(out / "detector-summary.csv")
    assert summary["fp"].iloc[0] >= 1  # the planted false positive is counted
    assert result.headline["mAP50"] != "n/a"
    assert not list(out.glob(".*.tmp"))


def test_fit_box_noise_recovers_proportional_errors_and_falls_back_without_matches():
    from workbench.app.analysis import fit_box_noise

    rng = np.random.default_rng(3)
    rows = []
    for h in rng.uniform(20, 300, 4000):
        w = h / 2
        dh, du = rng.normal(0, 0.03 * h), rng.normal(0, 0.01 * w)
        gt = [100.0, 50.0, 100.0 + w, 50.0 + h]
        pred = [gt[0] + du, gt[1], gt[2] + du, gt[3] + dh]
        rows.append({"gt_box": gt, "pred_box": pred})
    noise = fit_box_noise(rows)
    assert noise["sigma_h_rel"] == pytest.approx(0.03, rel=0.06)
    assert noise["sigma_u_rel"] == pytest.approx(0.01, rel=0.06)
    assert fit_box_noise([]) == {"sigma_h": 1.0, "sigma_h_rel": 0.0, "sigma_u": 1.0, "sigma_u_rel": 0.0}


def test_fit_box_noise_covers_the_shoulder_of_heavy_tailed_errors():
    """85 % of the boxes within a 2 % core, 15 % with 8 % errors: a 3-sigma gate should keep nearly
    all of them, as it would Gaussian errors (1.4826 x MAD would fit the core and gate a tenth)."""
    from workbench.app.analysis import fit_box_noise

    rng = np.random.default_rng(4)
    rows = []
    for h in rng.uniform(20, 300, 4000):
        rel = 0.02 if rng.random() < 0.85 else 0.08
        gt = [0.0, 0.0, h / 2, h]
        rows.append({"gt_box": gt, "pred_box": [0.0, 0.0, h / 2, h + rng.normal(0, rel * h)]})
    errors = np.array([abs(r["pred_box"][3] - r["gt_box"][3]) / r["gt_box"][3] for r in rows])
    sigma = fit_box_noise(rows)["sigma_h_rel"]
    mad_sigma = 1.4826 * np.median(errors)
    assert np.mean(errors > 3 * sigma) < 0.05 < np.mean(errors > 3 * mad_sigma)


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("sigma_h", 0.0, r"sigma_h must be positive\. Got 0\.0 instead"),
        ("sigma_u_rel", -0.5, r"sigma_u_rel must be at least 0\. Got -0\.5 instead"),
    ],
)
def test_report_settings_refuse_bad_noise(tmp_path, field, value, message):
    from workbench.core.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        ReportSettings(model=tmp_path, annotations=tmp_path, truth=tmp_path, site="ward", camera="robot-cam",
                       out=tmp_path, **{field: value})


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({}, r"^model must be given when no detections are passed\. Got None instead\.$"),
        (
            {"detections": []},
            r"^model_classes must be given with detections when there is no model to read the class names "
            r"from\. Got None instead\.$",
        ),
    ],
)
def test_run_report_without_model_refuses_a_run_it_cannot_name_boxes_for(tmp_path, kw, match):
    from workbench.core.errors import ConfigError

    s = ReportSettings(annotations=tmp_path / "voc", truth=tmp_path / "poses.csv", site="ward",
                       camera="robot-cam", out=tmp_path / "rep")
    with pytest.raises(ConfigError, match=match):
        run_report(s, **kw)
    assert not (tmp_path / "rep").exists()  # refused before any work


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"imgsz": 300}, r"imgsz must be a multiple of 32\. Got 300 instead\."),
        ({"train_minutes": 0}, r"train_minutes must be positive\. Got 0 instead\."),
        ({"eval_images": -5}, r"eval_images must be positive\. Got -5 instead\."),
    ],
)
def test_demo_settings_refuse_bad_values_before_any_work(kw, match):
    from workbench.app.demo import DemoSettings
    from workbench.core.errors import ConfigError

    with pytest.raises(ConfigError, match=match):
        DemoSettings(**kw)


def test_demo_sizes_default_quick_and_overridden():
    from workbench.app.demo import DemoSettings

    assert DemoSettings().sizes == (1200, 200, 10.0)
    assert DemoSettings(quick=True).sizes == (240, 60, 1.5)
    assert DemoSettings(quick=True, train_minutes=3, eval_images=20).sizes == (240, 20, 3)


def test_demo_cli_passes_imgsz_and_refuses_a_bad_one(monkeypatch, capsys):
    from workbench.app import demo, pipeline
    from workbench.app.cli import main

    seen = {}
    monkeypatch.setattr(demo, "run_demo", lambda s: seen.setdefault("s", s))
    monkeypatch.setattr(pipeline, "print_headline", lambda r: None)
    assert main(["demo", "--quick", "--imgsz", "384", "somewhere"]) == 0
    assert seen["s"].imgsz == 384 and seen["s"].quick and str(seen["s"].out) == "somewhere"
    assert main(["demo", "--imgsz", "100"]) != 0
    assert "imgsz must be a multiple of 32. Got 100 instead." in capsys.readouterr().err


def test_report_help_shows_the_defaults_of_the_settings(capsys, monkeypatch):
    from dataclasses import fields

    from test_train import help_defaults

    from workbench.app.cli.pipeline import _REPORT_FLAGS
    from workbench.app.pipeline import ReportSettings

    defaults = {f.name: f.default for f in fields(ReportSettings)}
    shown = help_defaults("report", capsys, monkeypatch)
    assert {flag.replace("-", "_"): text for flag, text in shown.items()} == {
        k: str(defaults[k]) for k in _REPORT_FLAGS}


def test_the_report_detects_at_its_own_score_threshold(monkeypatch):
    """The report's --conf is the threshold of its metrics and of the boxes its solvers take, not the
    model's thresholds fitted at a high precision (those leave out boxes the solvers use)."""
    from pathlib import Path
    from types import SimpleNamespace

    from workbench.app import pipeline

    seen = {}

    def fake_load(model, conf=None):
        seen["conf"] = conf
        return SimpleNamespace(classes=("sign",))

    monkeypatch.setattr(pipeline, "load_detector", fake_load)
    monkeypatch.setattr(pipeline, "predict_dataset", lambda det, ds, progress: [])
    assert pipeline.detect(Path("m.onnx"), None, progress=False, conf=0.25) == ([], ("sign",))
    assert seen["conf"] == 0.25
