"""run_report's extras: the caller's warnings are the page's first lines, and the looks table its first
section; ``measure`` measures a second set (the demo's held-out look) without writing a report."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.app.demo_checks import look_figures, looks_table
from workbench.app.pipeline import ReportSettings, measure, run_report
from workbench.app.report_context import ReportExtras


def _truth_detections(ds):
    from workbench.core.detection import Detections

    rng = np.random.default_rng(0)
    out = []
    for im in ds.images:
        boxes = np.array([o.box.to_array() for o in im.objects]).reshape(-1, 4)
        ids = np.array([ds.class_id(o.class_name) for o in im.objects], dtype=np.int64)
        out.append(Detections(boxes + rng.normal(0, 0.5, boxes.shape), np.full(len(ids), 0.9), ids))
    return out


@pytest.mark.slow
def test_run_report_puts_the_callers_warnings_and_looks_first(tmp_path):
    from workbench.core.site import load_site
    from workbench.datasets.io import load_dataset
    from workbench.datasets.synth import SynthSettings, render_dataset

    looks = {}
    for look in ("default", "evening-shift"):
        looks[look] = render_dataset(
            "ward",
            "robot-cam",
            tmp_path / look,
            SynthSettings(n_images=6, seed=7, val_fraction=0.0, formats=("voc",), progress=False, look=look),
        )
    classes = load_site("ward").classes

    def settings(r):
        voc = r.dataset_paths["voc"]
        return ReportSettings(
            annotations=voc,
            truth=r.poses_csv,
            site="ward",
            camera="robot-cam",
            out=tmp_path / "rep",
            progress=False,
            sample_maps=0,
        )

    def dets(r):
        return _truth_detections(load_dataset(r.dataset_paths["voc"], classes=list(classes)))

    held = settings(looks["evening-shift"])
    from dataclasses import replace

    ctx = measure(
        replace(held, solvers="ransac"),
        detections=dets(looks["evening-shift"]),
        model_classes=classes,
        sources=("detector",),
    )
    assert set(ctx.summary["solver"]) == {"ransac"} and set(ctx.summary["source"]) == {"detector"}
    assert ctx.ranging.empty and not (tmp_path / "rep").exists()
    held_out = look_figures(ctx.metrics, ctx.summary, "ransac")

    def extras(c):
        cols = {"training look": look_figures(c.metrics, c.summary, "ransac"), "held-out look": held_out}
        return ReportExtras(warnings=("training fit only 1 epochs",), looks=looks_table(cols, "ransac"))

    result = run_report(
        settings(looks["default"]), detections=dets(looks["default"]), model_classes=classes, extras=extras
    )
    md = (tmp_path / "rep" / "report.md").read_text(encoding="utf-8").splitlines()
    assert md[2] == "> **Warning:** training fit only 1 epochs"
    sections = [line for line in md if line.startswith("## ")]
    assert sections[:2] == ["## Training look and held-out look", "## 1. Detector"]
    assert (tmp_path / "rep" / "looks.csv").is_file()
    html = result.html.read_text(encoding="utf-8")
    assert html.index("<b>Warning:</b>") < html.index('<div class="headline">')
