"""``lwb demo``: all six steps on the built-in synthetic ward, with no download.

Render the site (training images, separate evaluation poses, calibration captures), validate and split
the data, train the detector, export it to ONNX, detect on the evaluation images with onnxruntime, fit
the detector's box noise, calibrate ranging, and then run the very same report as ``lwb report``
(:func:`workbench.app.pipeline.run_report`). Every intermediate is kept under the output folder.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from workbench.app import analysis
from workbench.app.demo_checks import (
    Expectations,
    TrainingRun,
    demo_warnings,
    held_out_warnings,
    look_figures,
    looks_table,
    training_run,
)
from workbench.app.demo_tracking import (
    TrackPathSettings,
    onnx_detect,
    render_path,
    track_path,
)
from workbench.app.pipeline import ReportResult, ReportSettings, for_site, measure, run_report
from workbench.app.report_context import ReportContext, ReportExtras, TrackingSummary
from workbench.app.report_tracking import tracking_lines
from workbench.core.camera import Camera, load_camera, save_camera
from workbench.core.config import require
from workbench.core.detection.decode import CONF
from workbench.core.detection.metrics import box_error_rows
from workbench.core.detection.predictions import detections_from_json, read_predictions, write_predictions
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_write_json, json_safe
from workbench.core.output_folders import check_not_another_output
from workbench.core.site import Site, load_site
from workbench.datasets.io import load_dataset
from workbench.datasets.split import SplitSettings, split_dataset, write_split
from workbench.datasets.stats import compute_stats, write_stats
from workbench.datasets.synth import SynthSettings, render_calibration, render_dataset
from workbench.datasets.synth.look import get_look, training_looks
from workbench.datasets.synth_limits import MAX_LOOKS
from workbench.datasets.validation.report import write_json
from workbench.datasets.validation.validate import validate
from workbench.export.loader import load_detector
from workbench.export.run import ExportSettings, run_export
from workbench.localize.ranging.calibrate import (
    calibrate,
    captures_from_dataset,
    plot_fits,
    read_distances_csv,
)
from workbench.training.settings import TrainSettings

# The default run's training budget: what the demo's 15-minute goal on a 2-core CPU leaves after its
# other stages (renders, checks, export, detection, calibration, the held-out look, localizing with
# every solver, the report). benchmarks/demo_pipeline.py prints each stage's seconds;
# benchmarks/RESULTS.md keeps them.
DEFAULT_TRAIN_MINUTES = 10.0
# The tracking stage's walk (10 frames a second): a length that fits, render and detection included,
# in what the training budget above leaves of the 15 minutes (its seconds: benchmarks/RESULTS.md).
TRACK_FRAMES, QUICK_TRACK_FRAMES, MIN_TRACK_FRAMES = 300, 100, 20
# Randomized looks of the training renders (domain randomization): a scene build each, about 0.6 s on
# the ward, for the training and the evaluation renders.
DEFAULT_LOOKS = 32


@dataclass(frozen=True)
class DemoSettings:
    """``lwb demo``: sizes of the synthetic sets and the training budget; ``quick`` shrinks all.

    Parameters
    ----------
    out : Path, default=Path("demo_out")
        The folder every intermediate is kept in (renders, checks, the run, the ONNX model, the report).
    quick : bool, default=False
        Small data and a short training run, for a first look in minutes: the defaults of the three
        sizes below become their quick values. benchmarks/demo_pipeline.py (``--quick``) times either
        run against its time goals.
    site : str, default="ward"
        Site preset or file; the built-in ward needs no download.
    camera : str, default="robot-cam"
        Camera preset or file.
    seed : int, default=0
        Seeds the training renders, the calibration captures, the split and the training run.
    train_minutes : float or None, default=None
        The training budget (``TrainSettings.time_limit``); None: DEFAULT_TRAIN_MINUTES (quick: 1.5),
        what leaves the whole default demo within 15 minutes on a 2-core CPU (see that constant).
    train_images : int or None, default=None
        Rendered training images, a sixth of them for validation; None: 1200 (quick: 240).
    eval_images : int or None, default=None
        Evaluation poses, rendered with another seed (poses the detector was not trained on); None:
        200 (quick: 60).
    imgsz : int, default=320
        The detector's input side, a multiple of 32 (checked before anything is rendered).
    looks : int or None, default=None
        Domain randomization: the training images are rendered in this many randomized looks
        (``lwb synth --looks``), and the evaluation poses in the same looks; 0: all in the default
        look. The held-out look is never one of them. None: DEFAULT_LOOKS (quick: 8; each look is a
        scene build, about 0.6 s on the ward, twice: training and evaluation renders).
    held_out_look : str or None, default="evening-shift"
        The evaluation poses are also rendered in this look (other walls, floors, lighting, people and
        camera photometrics; the same landmarks), and the report shows its detector and pose figures
        beside the training look's. None: the training look only.
    min_epochs : int or None, default=None
        Fewer training epochs than this and the console and the report say so first; None: 8 (quick:
        2), a little under what the default run fits on an idle 2-core AVX2 CPU without bfloat16
        (benchmarks/RESULTS.md).
    track_frames : int or None, default=None
        Frames of the tracking stage's walk through the site (10 per second, drifting odometry, one
        kidnap), detected with the ONNX model and tracked with the particle filter (``lwb track``);
        the report and the summary show its trajectory error. None: TRACK_FRAMES (quick:
        QUICK_TRACK_FRAMES); 0: no tracking stage.
    """

    out: Path = Path("demo_out")
    quick: bool = False
    site: str = "ward"
    camera: str = "robot-cam"
    seed: int = 0
    train_minutes: float | None = None  # default: 10 (quick: 1.5)
    train_images: int | None = None  # default: 1200 (quick: 240), a sixth of them for validation
    eval_images: int | None = None  # default: 200 (quick: 60), rendered with another seed
    imgsz: int = 320
    looks: int | None = None  # default: 32 (quick: 8)
    held_out_look: str | None = "evening-shift"
    min_epochs: int | None = None
    track_frames: int | None = None  # default: 300 (quick: 100); 0: no tracking stage

    def __post_init__(self) -> None:
        for name in ("train_minutes", "train_images", "eval_images"):
            v = getattr(self, name)
            require(v is None or v > 0, name, "be positive", v)
        require(self.imgsz >= 32 and self.imgsz % 32 == 0, "imgsz", "be a multiple of 32", self.imgsz)
        require(
            self.min_epochs is None or self.min_epochs >= 1, "min_epochs", "be at least 1", self.min_epochs
        )
        require(self.looks is None or (isinstance(self.looks, int) and 0 <= self.looks <= MAX_LOOKS), "looks",
                f"be an integer in [0, {MAX_LOOKS}]", self.looks)
        require(self.held_out_look != "", "held_out_look", "name a look (or be None)", self.held_out_look)
        v = self.track_frames
        whole = isinstance(v, int) and not isinstance(v, bool)
        require(
            v is None or (whole and (v == 0 or v >= MIN_TRACK_FRAMES)),
            "track_frames",
            f"be 0 (no tracking stage) or an integer of at least {MIN_TRACK_FRAMES}",
            v,
        )
        if self.held_out_look is not None:
            get_look(self.held_out_look)  # refuses a bad "seed:N" before anything is rendered

    @property
    def sizes(self) -> tuple[int, int, float]:
        n_train, n_eval, minutes = (240, 60, 1.5) if self.quick else (1200, 200, DEFAULT_TRAIN_MINUTES)
        return (
            self.train_images or n_train,
            self.eval_images or n_eval,
            self.train_minutes if self.train_minutes is not None else minutes,
        )

    @property
    def n_looks(self) -> int:
        """The randomized training looks (0: the default look only)."""
        if self.looks is not None:
            return self.looks
        return 8 if self.quick else DEFAULT_LOOKS

    @property
    def tracked_frames(self) -> int:
        """The tracking stage's frames (0: none)."""
        if self.track_frames is not None:
            return self.track_frames
        return QUICK_TRACK_FRAMES if self.quick else TRACK_FRAMES

    @property
    def expectations(self) -> Expectations:
        """What the run is expected to reach: the README's goals for the default run (median position
        error <= 10 cm, >= 95 % localized, and in the held-out look <= 15 cm, >= 85 %; on a site whose
        classes repeat, a median <= 15 cm over the localized frames); a quick run, a first look, has
        an epoch floor only."""
        floor = self.min_epochs or (2 if self.quick else 8)
        if self.quick:
            return Expectations(min_epochs=floor)
        if not load_site(self.site).unique_classes:  # the look-alike goal; many clinic views see one landmark
            return Expectations(min_epochs=floor, max_position_error=0.15)
        return Expectations(
            min_epochs=floor, max_position_error=0.10, min_localized=0.95, held_out=(0.15, 0.85)
        )


class _Stages:
    """Numbered stage banners with timings, so a user sees where the minutes go."""

    def __init__(self, total: int) -> None:
        self.total, self.index, self.timings = total, 0, {}
        self._start = time.perf_counter()
        self._name: str | None = None

    def next(self, name: str) -> None:
        self._close()
        self.index += 1
        self._name, self._start = name, time.perf_counter()
        print(f"[{self.index}/{self.total}] {name}", flush=True)

    def _close(self) -> None:
        if self._name is not None:
            self.timings[self._name] = time.perf_counter() - self._start
            print(f"      done in {self.timings[self._name]:.1f} s", flush=True)

    def finish(self) -> dict[str, float]:
        self._close()
        self._name = None
        return self.timings


def run_demo(s: DemoSettings) -> ReportResult:
    """All six steps on the built-in site; every intermediate is kept under ``s.out``."""
    out = Path(s.out)
    check_not_another_output(out, "demo")  # its parts replace only their own earlier outputs under OUT
    site, camera = load_site(s.site), load_camera(s.camera)
    n_train, n_eval, minutes = s.sizes
    look = s.held_out_look
    n_track = s.tracked_frames
    # no calibration on a clinic
    st = _Stages((9 if look else 8) - (0 if site.unique_classes else 1) + (1 if n_track else 0))
    also = f" (also in the held-out look {look!r})" if look else ""
    also = (f" in {s.n_looks} randomized looks" if s.n_looks else "") + also
    st.next(
        f"render site {site.name!r}: {n_train} train/val images, {n_eval} evaluation poses{also}, calibration"
    )
    data, evalset, calib, held_out = _render(site, camera, out, s, n_train, n_eval)
    st.next("validate, summarise and split the data")
    data_yaml = _check_and_split(data.dataset_paths["yolo"], out / "checks", s.seed)
    st.next(f"train the detector (budget {minutes:g} min)")
    best, run = _train(data_yaml, out / "train", s, minutes)
    st.next("export to ONNX, with the parity check")
    onnx_path, export_report = _export(best, out / "model.onnx")
    st.next("detect on the evaluation images with the ONNX model (onnxruntime, no torch); fit its box noise")

    # one session for the evaluation poses, the noise fit and the walk; at the report's score threshold
    # (CONF), not the model's thresholds fitted at precision 0.95, which drop boxes the solvers use
    detector = load_detector(onnx_path, conf=CONF)
    _, detections, classes = _detect_eval(detector, evalset.dataset_paths["voc"], out / "detections")
    noise = fit_detector_noise(detector, data_yaml)
    camera_file: Path | str = s.camera
    if calib is not None:
        st.next("calibrate ranging from the calibration captures")
        camera_file = _calibrate(calib.dataset_paths["voc"], calib.calibration_csv, site, camera, out)
    settings = ReportSettings(
        model=onnx_path,
        annotations=evalset.dataset_paths["voc"],
        truth=evalset.poses_csv,
        site=s.site,
        camera=str(camera_file),
        out=out / "report",
        **noise,
    )
    settings, _ = for_site(settings, site)  # a clinic's poses come from data association
    columns: dict[str, dict[str, float]] = {}
    if held_out is not None:
        st.next(
            f"detect and localize ({settings.primary}) the evaluation poses in the held-out look {look!r}"
        )
        columns[f"held-out look ({look})"] = _measure_held_out(detector, held_out, settings, out)
    tracking = None
    if n_track:
        st.next(
            f"track a {n_track}-frame walk through the site (odometry, one kidnap) with the particle filter, "
            "from the ONNX model's boxes"
        )
        tracking = _track(detector, site, camera, out, n_track, s.seed)
    st.next(
        "localize every evaluation image with every solver, from detector boxes, truth boxes and true ranges"
        if site.unique_classes
        else "associate and localize every evaluation image, from detector boxes and truth boxes"
    )
    label = f"training looks ({s.n_looks} randomized)" if s.n_looks else "training look"
    extras = _Extras(run, s.expectations, columns, tracking, label)
    result = run_report(
        settings,
        detections=detections,
        model_classes=classes,
        on_report=lambda: st.next("write the report: HTML, Markdown, CSVs and PNGs"),
        extras=extras,
    )
    timings = st.finish()
    print_demo_summary(extras.made, site)
    _write_demo_summary(out, timings, result, export_report, run, extras.made)
    return result


class _Extras:
    """``run_report``'s ``extras``: the warnings and the looks table, made from the training look's
    measurements (kept in ``made`` for the console and demo_summary.json)."""

    def __init__(
        self,
        run: TrainingRun,
        expect: Expectations,
        held_out: dict[str, dict[str, float]],
        tracking: TrackingSummary | None = None,
        label: str = "training look",
    ) -> None:
        self.run, self.expect, self.held_out, self.tracking = run, expect, held_out, tracking
        self.label = label  # the training column: one look, or the randomized looks' distribution
        self.made = ReportExtras(tracking=tracking)

    def __call__(self, ctx: ReportContext) -> ReportExtras:
        primary = ctx.settings.primary
        trained = look_figures(ctx.metrics, ctx.summary, primary)
        columns = {self.label: trained, **self.held_out}
        warnings = demo_warnings(self.run, trained, self.expect)
        for name, figures in self.held_out.items():
            warnings += held_out_warnings(name, figures, self.expect)
        looks = looks_table(columns, primary) if self.held_out else None
        self.made = ReportExtras(warnings=tuple(warnings), looks=looks, tracking=self.tracking)
        return self.made


def print_demo_summary(extras: ReportExtras, site: Site | None = None) -> None:
    """The demo's closing lines: its warnings first, then the training and held-out looks side by side,
    then the tracked walk's figures."""
    print()
    for w in extras.warnings:
        print(f"WARNING: {w}")
    if extras.looks is not None:
        print(extras.looks.to_string(index=False))
    if extras.tracking is not None:
        print("\n".join(tracking_lines(extras.tracking, site)))


def _track(detector: Any, site: Site, camera: Camera, out: Path, n_frames: int, seed: int) -> TrackingSummary:
    """The tracking stage: a walk rendered with another seed, detected and tracked (track/ holds the
    trajectory as lwb track writes it, track_evaluation/ what lwb evaluate-poses writes)."""
    path = render_path(site, camera, out / "track_path", n_frames, seed + 2000)
    tracked = track_path(
        site, camera, path, onnx_detect(detector), out / "track", evaluation_out=out / "track_evaluation",
        settings=TrackPathSettings(filter={"seed": seed}),
    )
    print(
        f"      {tracked.summary.n_frames} frames tracked in {tracked.summary.seconds:.1f} s "
        f"({tracked.detect_seconds:.1f} s of it detection)"
    )
    return tracked.summary


def _render(
    site: Site, camera: Camera, out: Path, s: DemoSettings, n_train: int, n_eval: int
) -> tuple[Any, ...]:
    """The training set (a sixth for validation), the evaluation poses and the calibration captures (None
    on a site whose classes repeat), and the evaluation poses in the held-out look (None without one).

    The training set is rendered in ``s.looks`` randomized looks; the evaluation poses, with another
    seed (poses the detector was not trained on), in the same looks.
    """
    seed, look = s.seed, s.held_out_look
    looks = tuple(training_looks(min(s.n_looks, n_train), seed)) if s.n_looks else None
    data = render_dataset(
        site,
        camera,
        out / "data",
        SynthSettings(n_images=n_train, seed=seed, val_fraction=1 / 6, overwrite=True, looks=looks),
    )
    evaluation = {"n_images": n_eval, "seed": seed + 1000, "val_fraction": 0.0, "formats": ("voc",)}
    evalset = render_dataset(
        site, camera, out / "eval", SynthSettings(overwrite=True, looks=looks, **evaluation)
    )
    held_out = None
    if look is not None:
        held_out = render_dataset(
            site,
            camera,
            out / "eval_held_out",
            SynthSettings(overwrite=True, look=look, **evaluation),
        )
    calib = None
    # the Salas Pacheco thesis' per-landmark focal calibration names a landmark by its class
    if site.unique_classes:
        calib = render_calibration(
            site,
            camera,
            out / "calib",
            SynthSettings(seed=seed, formats=("voc",), overwrite=True),
        )
    return data, evalset, calib, held_out


def _measure_held_out(detector: Any, held_out: Any, settings: ReportSettings, out: Path) -> dict[str, float]:
    """The held-out look's detector and primary-solver figures (:func:`look_figures`)."""
    _, detections, classes = _detect_eval(
        detector, held_out.dataset_paths["voc"], out / "detections_held_out"
    )
    look = replace(
        settings,
        annotations=held_out.dataset_paths["voc"],
        truth=held_out.poses_csv,
        solvers=settings.primary,
        progress=False,
    )
    ctx = measure(look, detections=detections, model_classes=classes, sources=("detector",))
    return look_figures(ctx.metrics, ctx.summary, settings.primary)


def _check_and_split(src: Path, out: Path, seed: int) -> Path:
    report = validate(src)
    write_json(report, out / "validation.json")
    print(
        f"      validation: {report.num_images} images, {report.num_objects} objects, "
        f"{len(report.findings)} findings ({len(report.fatal)} fatal)"
    )
    if report.fatal:
        raise InputError(
            f"the rendered data has {len(report.fatal)} fatal findings; see {out / 'validation.json'}",
            file=src,
            show_value=False,
        )
    ds = load_dataset(src)
    stats = compute_stats(ds)
    write_stats(stats, out / "stats")
    split = split_dataset(ds, SplitSettings(val=1 / 6, seed=seed, dedup=False))
    paths = write_split(split, out / "split")
    counts = {k: sum(im.split == k for im in split.images) for k in ("train", "val")}
    print(f"      split: {counts['train']} train / {counts['val']} val images, every class in val")
    return Path(paths["data.yaml"])


def _train(data_yaml: Path, out: Path, s: DemoSettings, minutes: float) -> tuple[Path, TrainingRun]:
    """Train within ``minutes``; the best checkpoint and how the run went (said at once when it falls
    short of the epoch floor: the rest of the demo takes minutes more)."""
    from workbench.training.train import train  # torch, only when the demo trains a model

    settings = TrainSettings(
        data=str(data_yaml),
        out=str(out),
        exist_ok=True,
        imgsz=s.imgsz,
        epochs=200,
        time_limit=minutes,
        # one box a class where a class is one landmark; a clinic shows several beds at once
        decode="unique" if load_site(s.site).unique_classes else "nms",
        seed=s.seed,
        plots=True,
        warn_below_epochs=s.expectations.min_epochs,  # train() says it at once, and why
    )
    run = training_run(train(settings), minutes)
    # train() has printed its own warnings; these are the demo's (none where train() checked its floor)
    for line in demo_warnings(replace(run, warnings=()), {}, Expectations(s.expectations.min_epochs)):
        print(f"      WARNING: {line}")
    return out / "best.pt", run


def _export(checkpoint: Path, out: Path) -> tuple[Path, dict[str, Any]]:
    report = run_export(ExportSettings(model=str(checkpoint), out=str(out)))
    for line in report.get("parity", {}).get("lines", ["parity: not run"]):
        print(f"      {line}")
    return out, report


def _detect_eval(detector: Any, voc: Path, out: Path) -> tuple[Any, list, tuple[str, ...]]:
    """Predictions as ``lwb predict`` writes them into ``out`` (JSON, VOC, YOLO, drawn images), in dataset
    order."""

    ds = load_dataset(voc, classes=list(detector.classes))
    images = {ds.image_path(im).parent for im in ds.images}
    if len(images) != 1:
        raise InputError("evaluation images must lie in one folder", file=voc, value=sorted(map(str, images)))
    write_predictions(detector, images.pop(), out, progress=True)
    entries = read_predictions(out / "predictions.json")
    by_name = {Path(e["path"]).name: d for e, d in zip(entries, detections_from_json(entries))}
    return ds, [by_name[Path(im.path).name] for im in ds.images], tuple(detector.classes)


def fit_detector_noise(detector: Any, data_yaml: Path) -> dict[str, float]:
    """The detector's box noise model, fitted on the validation split (never on the evaluation poses)."""

    val = load_dataset(data_yaml, classes=list(detector.classes)).subset("val")
    detections = [detector.predict(val.image_path(im)) for im in val.images]
    rows = box_error_rows(val, detections, conf=CONF, match_iou=0.5)[3]
    noise = analysis.fit_box_noise(rows)
    print(
        f"      box noise on {len(val)} validation images ({len(rows)} matched boxes): height "
        f"{noise['sigma_h_rel'] * 100:.2f} % of h, centre {noise['sigma_u_rel'] * 100:.2f} % of w (plus 1 px)"
    )
    return noise


def _calibrate(captures: Path, distances_csv: Path, site: Site, camera: Camera, out: Path) -> Path:
    ds = load_dataset(captures, classes=list(site.classes))
    caps = captures_from_dataset(ds, site, camera, distances=read_distances_csv(distances_csv, site))
    calibrated, fits = calibrate(caps, camera, site, method="reference", source=str(captures))
    path = out / "camera_calibrated.yaml"
    save_camera(calibrated, path)
    plot_fits(fits, caps, out / "calibration_fits.png")
    focal = calibrated.calibration.focal_px if calibrated.calibration else {}
    spread = (min(focal.values()), max(focal.values())) if focal else (math.nan, math.nan)
    print(f"      per-landmark focal lengths {spread[0]:.1f}..{spread[1]:.1f} px (fy = {camera.fy:.1f})")
    return path


def _write_demo_summary(
    out: Path,
    timings: dict[str, float],
    result: ReportResult,
    export: dict,
    run: TrainingRun,
    extras: ReportExtras,
) -> None:
    looks = None if extras.looks is None else extras.looks.to_dict(orient="records")
    tracking = None if extras.tracking is None else extras.tracking.figures()
    atomic_write_json(
        out / "demo_summary.json",
        json_safe(
            {
                "warnings": list(extras.warnings),
                "stage_seconds": timings,
                "total_seconds": sum(timings.values()),
                "headline": result.headline,
                "looks": looks,
                "tracking": tracking,
                "training": asdict(run),
                "report": str(result.html),
                "export": {k: export.get(k) for k in ("model", "size_mb", "parity")},
            }
        ),
    )
