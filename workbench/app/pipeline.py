"""The end-to-end job: boxes -> ranges -> poses, measured against ground truth, written as a report.

There is one pipeline: ``lwb report`` runs :func:`run_report` on a user's recordings, and ``lwb demo``
(:mod:`workbench.app.demo`) prepares the built-in synthetic ward (render, check, train, export, calibrate)
and then calls the very same :func:`run_report`. :func:`run_report` measures; the page it writes is laid
out, one function per section, by :mod:`workbench.app.report_sections`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from workbench.app import analysis
from workbench.app.association_analysis import run_association
from workbench.app.report_context import ReportContext, ReportExtras
from workbench.app.report_sections import write_report
from workbench.app.report_settings import ReportSettings
from workbench.core.annotations import Dataset
from workbench.core.camera import load_camera
from workbench.core.config import require, require_choice
from workbench.core.detection import Detections
from workbench.core.detection.breakdown import detection_breakdown
from workbench.core.detection.metrics import evaluate_detections
from workbench.core.detection.predictions import predict_dataset
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_open, atomic_write_json, json_safe, published_path
from workbench.core.output_folders import check_output_folder, output_folder
from workbench.core.site import Site, load_site
from workbench.datasets.io import load_dataset
from workbench.datasets.synth.truth_ranges import label_ranges
from workbench.export.loader import load_detector
from workbench.localize.batch import solver_names
from workbench.localize.cli.associate import SOLVER as ASSOCIATE
from workbench.localize.ranging.boxes import RangingSettings

if TYPE_CHECKING:
    from workbench.localize.ranging.boxes import RangingSettings


@dataclass
class ReportResult:
    out: Path
    html: Path
    headline: dict[str, str]
    figures: dict[str, Any] = field(default_factory=dict)


def run_report(
    s: ReportSettings,
    *,
    detections: Sequence[Detections] | None = None,
    model_classes: Sequence[str] | None = None,
    on_report: Callable[[], None] | None = None,
    extras: Callable[[ReportContext], ReportExtras] | None = None,
) -> ReportResult:
    """Detect, range, localize and measure every image; write the report. See the module docstring.

    ``detections`` (one per annotated image, ids indexing ``model_classes``) skip the detection step;
    without ``model_classes`` the class names are read from ``s.model``. ``on_report`` is called when
    the measuring is done and the writing starts (the demo's banner). ``extras(ctx)`` adds what the
    caller makes of the measurements (the demo's warnings and held-out look) to the page.
    """
    site, camera = load_site(s.site), load_camera(s.camera)
    s, names = for_site(s, site)
    _require_boxes(s, detections, model_classes)
    truth = analysis.read_truth_poses(str(s.truth), site)  # before detecting: a bad row costs no minutes
    check_output_folder(s.out, overwrite=True, command="report")  # before the long work: only its own report
    ds, detections = _dataset_and_detections(s, site, detections, model_classes)
    ctx = _measure(s, analysis.PoseInputs(ds, detections, truth, site, camera), names)
    if extras is not None:
        ctx = replace(ctx, extras=extras(ctx))
    if on_report is not None:
        on_report()
    # built beside OUT and renamed in: a rerun replaces only its own earlier report, an interrupted one
    # leaves OUT as it was
    with output_folder(s.out, overwrite=True, command="report") as build:
        html, headline = write_report(ctx, build)
        _write_tables(build, ctx.runs, ctx.metrics)
    return ReportResult(Path(s.out), published_path(html), headline)


def measure(
    s: ReportSettings,
    *,
    detections: Sequence[Detections] | None = None,
    model_classes: Sequence[str] | None = None,
    sources: Sequence[str] = analysis.SOURCES,
) -> ReportContext:
    """What :func:`run_report` measures, without writing a report: ``s.solvers`` and ``sources`` only
    (the demo's held-out look: its primary solver from the detector's boxes). The ranging-model
    comparison, which reads the truth alone, is left out (an empty ``ranging``). ``s.out`` is not
    touched."""
    site, camera = load_site(s.site), load_camera(s.camera)
    s, names = for_site(s, site)
    _require_boxes(s, detections, model_classes)
    truth = analysis.read_truth_poses(str(s.truth), site)
    ds, detections = _dataset_and_detections(s, site, detections, model_classes)
    inputs = analysis.PoseInputs(ds, detections, truth, site, camera)
    return _measure(s, inputs, names, sources=sources, ranging_models=False)


def for_site(s: ReportSettings, site: Site) -> tuple[ReportSettings, list[str]]:
    """The settings and solver names for ``site``. Where its classes repeat, a box's class does not name
    its landmark: the one estimator is data association (``associate``), the headline's too; a solver
    list or primary naming others is refused in one line."""
    if site.unique_classes:
        names = _solvers(s.solvers)
        require_choice(s.primary, "primary", names)
        return s, names
    defaults = ReportSettings.__dataclass_fields__
    for name in ("solvers", "primary"):
        value = getattr(s, name)
        if value not in (defaults[name].default, ASSOCIATE):
            raise InputError(
                f"site {site.name!r} repeats landmark classes, so its poses come from data association "
                f"alone: {name} must be {ASSOCIATE!r}",
                field=name,
                value=value,
            )
    return replace(s, solvers=ASSOCIATE, primary=ASSOCIATE), [ASSOCIATE]


def _require_boxes(
    s: ReportSettings, detections: Sequence[Detections] | None, model_classes: Sequence[str] | None
) -> None:
    """Refuse, before any work, a run with no source of boxes or no names for their class ids."""
    require(
        s.model is not None or detections is not None,
        "model",
        "be given when no detections are passed",
        s.model,
    )
    require(
        s.model is not None or model_classes is not None,
        "model_classes",
        "be given with detections when there is no model to read the class names from",
        model_classes,
    )


def _dataset_and_detections(
    s: ReportSettings,
    site: Site,
    detections: Sequence[Detections] | None,
    model_classes: Sequence[str] | None,
) -> tuple[Dataset, list[Detections]]:
    """The truth dataset and one detections per image, their ids remapped to index ``ds.classes``."""

    if detections is None:
        probe = _model_classes(s.model)
        site.check_classes(probe, what="model")
        ds = _attach_images(load_dataset(s.annotations, classes=list(probe)), s.images)
        # the report's one score threshold, for its metrics and for the boxes the solvers take: a model's
        # thresholds fitted at a high precision drop boxes the solvers would have used
        detections, model_classes = detect(s.model, ds, progress=s.progress, conf=s.conf)
    else:
        if model_classes is None:
            model_classes = _model_classes(s.model)
        ds = _attach_images(load_dataset(s.annotations, classes=list(model_classes)), s.images)
    return ds, analysis.remap_detections(detections, model_classes, ds.classes)


def _measure(
    s: ReportSettings,
    inputs: analysis.PoseInputs,
    names: list[str],
    *,
    sources: Sequence[str] = analysis.SOURCES,
    ranging_models: bool = True,
) -> ReportContext:
    """Every measurement the report shows, against the truth poses read from ``s.truth``
    (:func:`measure` narrows it)."""
    ds, detections, truth, site, camera = (
        inputs.dataset, inputs.detections, inputs.truth, inputs.site, inputs.camera
    )

    missing = [im.path for im in ds.images if analysis.image_key(im.path) not in truth]
    if missing:
        raise InputError(
            f"{len(missing)} annotated images have no truth pose, e.g. {missing[:3]}",
            file=s.truth,
            field="image",
            show_value=False,
        )
    metrics = evaluate_detections(ds, detections, conf=s.conf)
    ranges = label_ranges(ds, near=[s.truth, s.annotations])  # a render's groundtruth.jsonl, if beside
    breakdown = detection_breakdown(ds, detections, thresholds=s.conf, ranges=ranges.ranges,
                                    range_note=ranges.note)
    ranging = detector_ranging(s)
    if site.unique_classes:
        runs = analysis.run_solvers(
            inputs,
            names,
            detector_ranging=ranging,
            progress=s.progress,
            sources=sources,
        )
        # the success rate counts images that see enough whole landmarks: a cut one is ranged only by
        # the projective model, from the part in view (localized_all counts every image)
        visible = {
            analysis.image_key(im.path): len({o.class_name for o in im.objects if not o.truncated})
            for im in ds.images
        }
    else:  # the instances each image's truth boxes show count as what it sees
        runs, visible = run_association(
            ds, detections, truth, site, camera,
            detector_ranging=ranging, sources=sources, progress=s.progress,
        )
        ranging_models = False  # the ranging models' comparison names landmarks by class
    return ReportContext(
        settings=s,
        site=site,
        camera=camera,
        dataset=ds,
        detections=detections,
        truth=truth,
        metrics=metrics,
        runs=runs,
        summary=analysis.pose_summary(runs.records, visible, min_landmarks=s.min_landmarks),
        boxes=analysis.box_range_table(metrics, runs.ranges, ds),
        ranging=analysis.ranging_comparison(ds, truth, site, camera) if ranging_models else pd.DataFrame(),
        visible=visible,
        detector_ranging=ranging,
        breakdown=breakdown,
    )


def _attach_images(ds: Dataset, images: Path | None) -> Dataset:
    """Point the truth dataset at ``images`` (matched by file name) when the user gives that folder."""
    if images is None:
        return ds
    images = Path(images)
    if not images.is_dir():
        raise InputError("image folder not found", file=images, show_value=False)
    by_name = {p.name: p for p in images.rglob("*") if p.is_file()}
    fixed = []
    for im in ds.images:
        name = Path(im.path).name
        if name not in by_name:
            raise InputError(
                f"no image of that name in {images}", file=im.source, field="filename", value=name
            )
        fixed.append(replace(im, path=by_name[name].relative_to(images).as_posix()))
    return ds.with_images(fixed).__class__(images, tuple(fixed), ds.classes, ds.format, ds.info)


def detect(
    model: Path, dataset: Dataset, *, progress: bool, conf: float | None = None
) -> tuple[list[Detections], tuple[str, ...]]:
    """Run the model on every image (ONNX through onnxruntime, no torch; a checkpoint through torch),
    keeping boxes from ``conf`` up (None: the thresholds the model records)."""

    detector = load_detector(model, conf=conf)
    return predict_dataset(detector, dataset, progress=progress), tuple(detector.classes)


def detector_ranging(s: ReportSettings) -> RangingSettings:
    """Ranging settings for the detector's boxes: the gating defaults plus its noise model."""

    noise = {k: getattr(s, k) for k in ("sigma_h", "sigma_h_rel", "sigma_u", "sigma_u_rel")}
    return noise_ranging(noise, border_margin=s.border_margin)


def noise_ranging(noise: dict[str, float], *, border_margin: float | None = None) -> RangingSettings:
    """Ranging settings for boxes of a fitted noise model (``analysis.fit_box_noise``'s keys), a box
    within ``border_margin`` px of the border counted as cut (None: :class:`ReportSettings`' default)."""
    if border_margin is None:
        border_margin = ReportSettings.__dataclass_fields__["border_margin"].default
    return RangingSettings(unknown_classes="gate", border_margin=border_margin, **noise)


def _solvers(spec: str) -> list[str]:

    return solver_names(spec)


def _model_classes(model: Path) -> tuple[str, ...]:

    return tuple(load_detector(model).classes)


def _write_tables(out: Path, runs: analysis.PoseRuns, metrics: dict[str, Any]) -> None:
    """The whole pose and range tables (the page shows summaries) and the detector's metrics."""

    for name, frame in (("poses_all", runs.records), ("ranges_all", runs.ranges)):
        with atomic_open(Path(out) / f"{name}.csv", "w") as fh:
            frame.to_csv(fh, index=False)
    atomic_write_json(
        Path(out) / "detector_metrics.json", json_safe({k: v for k, v in metrics.items() if k != "box_rows"})
    )


def print_headline(result: ReportResult) -> None:
    print(f"report: {result.html}")
    for k, v in result.headline.items():
        print(f"  {k}: {v}")
