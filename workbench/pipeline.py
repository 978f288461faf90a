"""The end-to-end job: boxes -> ranges -> poses, measured against ground truth, written as a report.

There is one pipeline: ``lwb report`` runs :func:`run_report` on a user's recordings, and ``lwb demo``
prepares the built-in synthetic ward (render, check, train, export, calibrate) and then calls the very
same :func:`run_report`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import analysis, figures
from .camera import Camera, load_camera
from .config import require, require_choice
from .errors import InputError
from .io_utils import check_output_folder, output_folder, published_path
from .report import Report
from .site import Site, load_site


@dataclass(frozen=True)
class ReportSettings:
    """What ``lwb report`` needs. ``images`` may be None when the annotations locate their images."""

    model: Path
    annotations: Path
    truth: Path
    site: str
    camera: str
    out: Path
    images: Path | None = None
    solvers: str = "all"
    primary: str = "ransac"
    conf: float = 0.25
    sample_maps: int = 4
    min_landmarks: int = 2
    # the detector's box noise (px, plus fractions of the box height and width): weights and gates
    # its boxes in the solvers; truth boxes keep 1 px. The demo fits it on the validation split.
    sigma_h: float = 1.0
    sigma_h_rel: float = 0.0
    sigma_u: float = 1.0
    sigma_u_rel: float = 0.0
    # A detector's box of a landmark cut at the bottom often ends a few px short of the border (the
    # demo's: 61 % within 1 px of it, 94 % within 8 px; 3 of its 377 whole boxes end that close). A box
    # counted as cut is ranged by its other edge, so counting a whole one costs little; missing a cut
    # one costs a range tens of per cent long. Truth boxes keep the ranging default (1 px).
    border_margin: float = 8.0
    progress: bool = True

    def __post_init__(self) -> None:
        require(0 <= self.conf <= 1, "conf", "be in [0, 1]", self.conf)
        for name in ("sigma_h", "sigma_u"):
            require(getattr(self, name) > 0, name, "be positive", getattr(self, name))
        for name in ("sigma_h_rel", "sigma_u_rel"):
            require(getattr(self, name) >= 0, name, "be at least 0", getattr(self, name))
        require(self.border_margin >= 0, "border_margin", "be at least 0", self.border_margin)
        require(self.sample_maps >= 0, "sample_maps", "be at least 0", self.sample_maps)
        require(self.min_landmarks >= 1, "min_landmarks", "be at least 1", self.min_landmarks)


@dataclass
class ReportResult:
    out: Path
    html: Path
    headline: dict[str, str]
    figures: dict[str, Any] = field(default_factory=dict)


def _attach_images(ds: Any, images: Path | None) -> Any:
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


def detect(model: Path, dataset: Any, *, progress: bool) -> tuple[list, tuple[str, ...]]:
    """Run the model on every image (ONNX through onnxruntime, no torch; a checkpoint through torch)."""
    from .detection.predictions import predict_dataset
    from .export.loader import load_detector

    detector = load_detector(model)
    return predict_dataset(detector, dataset, progress=progress), tuple(detector.classes)


def run_report(
    s: ReportSettings,
    *,
    detections: Sequence[Any] | None = None,
    model_classes: Sequence[str] | None = None,
    on_report: Callable[[], None] | None = None,
) -> ReportResult:
    """Detect, range, localize and measure every image; write the report. See the module docstring.

    ``detections`` (one per annotated image, ids indexing ``model_classes``) skip the detection step;
    ``on_report`` is called when the measuring is done and the writing starts (the demo's banner).
    """
    from .datasets.io import load_dataset
    from .detection.metrics import evaluate_detections

    site, camera = load_site(s.site), load_camera(s.camera)
    names = _solvers(s.solvers)
    require_choice(s.primary, "primary", names)
    check_output_folder(s.out, overwrite=True)  # before the long work: OUT holds only an earlier report
    if detections is None:
        probe = _model_classes(s.model)
        site.check_classes(probe, what="model")
        ds = _attach_images(load_dataset(s.annotations, classes=list(probe)), s.images)
        detections, model_classes = detect(s.model, ds, progress=s.progress)
    else:
        ds = _attach_images(load_dataset(s.annotations, classes=list(model_classes)), s.images)
    detections = analysis.remap_detections(detections, model_classes, ds.classes)
    truth = analysis.read_truth_poses(str(s.truth), site)
    missing = [im.path for im in ds.images if analysis.image_key(im.path) not in truth]
    if missing:
        raise InputError(
            f"{len(missing)} annotated images have no truth pose, e.g. {missing[:3]}",
            file=s.truth,
            field="image",
            show_value=False,
        )
    metrics = evaluate_detections(ds, detections, conf=s.conf)
    runs = analysis.run_solvers(
        ds, detections, truth, site, camera, names, detector_ranging=detector_ranging(s), progress=s.progress
    )
    # the success rate counts images that see enough whole landmarks: a cut one is ranged only by the
    # projective model, from the part in view (localized_all counts every image)
    visible = {
        analysis.image_key(im.path): len({o.class_name for o in im.objects if not o.truncated})
        for im in ds.images
    }
    summary = analysis.pose_summary(runs.records, visible, min_landmarks=s.min_landmarks)
    boxes = analysis.box_range_table(metrics, runs.ranges, ds)
    ranging = analysis.ranging_comparison(ds, truth, site, camera)
    if on_report is not None:
        on_report()
    # built beside OUT and renamed in: a rerun replaces only its own earlier report, an interrupted one
    # leaves OUT as it was
    with output_folder(s.out, overwrite=True, command="report") as build:
        result = _write(replace(s, out=build), site, camera, ds, detections, truth, metrics, runs, summary,
                        boxes, ranging, visible)
        _write_tables(build, runs, metrics)
    return replace(result, out=Path(s.out), html=published_path(result.html))


def detector_ranging(s: ReportSettings) -> Any:
    """Ranging settings for the detector's boxes: the gating defaults plus its noise model."""
    from .localize.ranging import RangingSettings

    return RangingSettings(
        unknown_classes="gate",
        sigma_h=s.sigma_h,
        sigma_h_rel=s.sigma_h_rel,
        sigma_u=s.sigma_u,
        sigma_u_rel=s.sigma_u_rel,
        border_margin=s.border_margin,
    )


def _solvers(spec: str) -> list[str]:
    from .localize.batch import solver_names

    return solver_names(spec)


def _model_classes(model: Path) -> tuple[str, ...]:
    from .export.loader import load_detector

    return tuple(load_detector(model).classes)


def _write_tables(out: Path, runs: analysis.PoseRuns, metrics: dict[str, Any]) -> None:
    from .io_utils import atomic_open, atomic_write_json

    for name, frame in (("poses_all", runs.records), ("ranges_all", runs.ranges)):
        with atomic_open(Path(out) / f"{name}.csv", "w") as fh:
            frame.to_csv(fh, index=False)
    atomic_write_json(
        Path(out) / "detector_metrics.json", _json_safe({k: v for k, v in metrics.items() if k != "box_rows"})
    )


def _json_safe(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_safe(x) for x in v]
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def _fmt_len(v: float, site: Site) -> str:
    if not math.isfinite(v):
        return "n/a"
    if site.units == "m":
        return f"{v * 100:.1f} cm"
    return f"{v / site.scale:.2f} {site.units}"


def _headline(s: ReportSettings, site: Site, metrics: dict, summary: pd.DataFrame) -> dict[str, str]:
    row = summary[(summary["source"] == "detector") & (summary["solver"] == s.primary)]
    r = row.iloc[0] if len(row) else None
    heading = summary[(summary["source"] == "detector") & summary["heading_median_deg"].notna()]
    hrow = heading[heading["solver"] == s.primary] if (heading["solver"] == s.primary).any() else heading
    return {
        "mAP50": f"{metrics['summary']['map50']:.3f}",
        "mAP50-95": f"{metrics['summary']['map50_95']:.3f}",
        "median |box height error|": f"{metrics['summary'].get('height_err_pct_median', math.nan):.2f} %",
        f"median position error ({s.primary}, detector boxes)": _fmt_len(r["median"], site)
        if r is not None
        else "n/a",
        "median heading error": f"{hrow['heading_median_deg'].iloc[0]:.2f}°" if len(hrow) else "n/a",
        f"localized (images with ≥ {s.min_landmarks} landmarks)": f"{r['success_rate'] * 100:.1f} %"
        if r is not None
        else "n/a",
    }


def _in_units(frame: pd.DataFrame, cols: Sequence[str], site: Site) -> pd.DataFrame:
    out = frame.copy()
    for c in cols:
        if c in out:
            out[c] = out[c] / site.scale
    return out


def _write(
    s: ReportSettings,
    site: Site,
    camera: Camera,
    ds: Any,
    detections: Sequence[Any],
    truth: dict,
    metrics: dict,
    runs: analysis.PoseRuns,
    summary: pd.DataFrame,
    boxes: pd.DataFrame,
    ranging: pd.DataFrame,
    visible: dict,
) -> ReportResult:
    rep = Report(f"Landmark Workbench report: {site.name}", s.out)
    rep.headline = _headline(s, site, metrics, summary)
    u = site.units
    solvers = list(dict.fromkeys(runs.records["solver"])) if not runs.records.empty else []

    sec = rep.section("1. Detector")
    rep.text(
        sec,
        f"{len(ds)} images, {metrics['summary']['instances']} landmark instances; precision and "
        f"recall at score >= {s.conf}. A false positive is worse than a miss for localization.",
    )
    keys = ("map50", "map50_95", "precision", "recall", "fp_per_image", "tp", "fp", "fn")
    rep.table(sec, "detector_summary", pd.DataFrame([{k: metrics["summary"][k] for k in keys}]))
    rep.table(sec, "per_class_ap", pd.DataFrame(metrics["per_class"]))
    rep.figure(sec, "pr_curves", figures.pr_curves(metrics), "Precision-recall per class")
    rep.figure(sec, "confusion", figures.confusion(metrics), "Confusion between landmark classes")

    sec = rep.section("2. Box accuracy")
    rep.text(sec, "Per matched detection (IoU >= 0.5): a 2 % error in box height is a 2 % error in range.")
    keys = [k for k in metrics["summary"] if k.startswith(("iou_", "height_err", "width_err", "center_err"))]
    rep.table(sec, "box_summary", pd.DataFrame([{k: metrics["summary"][k] for k in keys}]))
    rep.figure(
        sec,
        "box_errors",
        figures.box_errors(boxes),
        "Box height error against range, truncation and occlusion",
    )

    sec = rep.section("3. Ranging")
    ok = runs.ranges[~runs.ranges["gated"].astype(bool)] if not runs.ranges.empty else runs.ranges
    mape = ok.groupby("source")["range_err_pct"].apply(lambda v: v.abs().mean()).reset_index(name="mape_pct")
    rep.text(
        sec,
        "Distance mean absolute percentage error (MAPE), as the reference works report it, from "
        "truth boxes and from detector boxes; gated boxes (truncated, implausible) left out.",
    )
    rep.table(sec, "range_mape", mape)
    rep.figure(
        sec,
        "range_vs_height",
        figures.range_vs_height(boxes),
        "Range error against box-height error, with the predicted relation",
    )
    rep.figure(
        sec, "range_vs_distance", figures.range_vs_distance(runs.ranges), "Range error against distance"
    )
    rep.text(
        sec,
        f"Intrinsic focal length fy = {camera.fy:.1f} px against the reference works' "
        f"per-landmark calibration{' (none in this camera file)' if camera.calibration is None else ''}.",
    )
    if camera.calibration is not None and camera.calibration.focal_px:
        cal = pd.DataFrame(
            [
                {"landmark": k, "focal_px": v, "vs_fy_pct": (v / camera.fy - 1) * 100}
                for k, v in camera.calibration.focal_px.items()
            ]
        )
        rep.table(sec, "calibration", cal)
    rep.table(sec, "ranging_models", ranging)
    rep.figure(sec, "ranging_models", figures.calibration_fit(ranging), "Range MAPE per landmark and model")
    gated = runs.ranges[runs.ranges["gated"].astype(bool)] if not runs.ranges.empty else runs.ranges
    if len(gated):
        rep.table(
            sec,
            "gated_reasons",
            gated.assign(reason=gated["gated"].str.split(":").str[0])
            .groupby(["source", "reason"])
            .size()
            .reset_index(name="boxes"),
            caption="Boxes left out of ranging, by reason (ranges_all.csv gives each one and why)",
        )

    sec = rep.section("4. Pose")
    rep.text(
        sec,
        f"Position errors in {u}; success rate over images that see at least {s.min_landmarks} whole (not "
        "truncated) landmarks in their truth boxes; localized_all counts the localized images among "
        "all_images, those that see fewer whole landmarks included (cut boxes are ranged by the clipped "
        "projective model, from the part in view); crlb_median is the median Cramer-Rao bound "
        "sqrt(tr J^-1) of the estimates. The solvers weight and gate the detector's boxes with its noise "
        f"model, height sigma = hypot({s.sigma_h:g} px, {s.sigma_h_rel * 100:.2f} % of h) and centre "
        f"sigma = hypot({s.sigma_u:g} px, {s.sigma_u_rel * 100:.2f} % of w); truth boxes with 1 px.",
    )
    rep.table(sec, "pose_summary", _in_units(summary, ("mean", "median", "p90", "max", "crlb_median"), site))
    rep.figure(sec, "error_cdfs", figures.error_cdfs(runs.records, solvers), "Position-error CDFs per source")

    sec = rep.section("5. Error budget")
    rep.text(
        sec,
        f"Median (p90) position error in {u} of each solver with true ranges (geometry only), with "
        "ranges from truth boxes (ranging model) and from detector boxes (detector).",
    )
    budget = analysis.error_budget(summary)
    rep.table(sec, "error_budget", _in_units(budget, [c for c in budget.columns if c != "solver"], site))

    sec = rep.section("6. Site maps")
    _site_maps(rep, sec, s, site, camera, {f.image: f for f in analysis.frames(ds, detections)}, truth, runs)
    det = runs.records[(runs.records["source"] == "detector") & (runs.records["solver"] == s.primary)]
    rep.figure(
        sec,
        "error_heatmap",
        figures.error_heatmap(site, det, title=f"{s.primary}, detector boxes"),
        "Median position error over the floor",
    )

    sec = rep.section("7. Failures")
    fails = runs.records[(runs.records["status"] != "ok") & (runs.records["source"] != "true")]
    lonely = [k for k, n in visible.items() if n < s.min_landmarks]
    rep.text(
        sec,
        f"{len(lonely)} images see fewer than {s.min_landmarks} whole landmarks (not counted in the "
        f"success rate). {len(fails)} estimates failed:",
    )
    rep.table(
        sec,
        "failures",
        fails[["image", "source", "solver", "status", "message", "n_detections", "n_gated"]],
        max_rows=200,
    )
    html = rep.write()
    return ReportResult(Path(s.out), html, rep.headline)


def _site_maps(
    rep: Report,
    sec: Any,
    s: ReportSettings,
    site: Site,
    camera: Camera,
    det_frames: dict[str, Any],
    truth: dict[str, Any],
    runs: analysis.PoseRuns,
) -> None:
    """Sample poses (median, quartile and worst error) drawn like the reference works' figures."""
    from .localize.ranging import observations_from_boxes
    from .localize.solvers import make_solver
    from .localize.uncertainty import confidence_ellipse

    det = runs.records[(runs.records["source"] == "detector") & (runs.records["solver"] == s.primary)]
    det = det[np.isfinite(det["error"])].sort_values("error")
    if det.empty or s.sample_maps == 0:
        return
    order = [len(det) // 2, len(det) // 4, len(det) - 1, 3 * len(det) // 4]
    picks = list(dict.fromkeys(det["image"].iloc[order]))[: s.sample_maps]
    for image in picks:
        recs = runs.records[(runs.records["image"] == image) & (runs.records["source"] == "detector")]
        est = {r.solver: (r.x, r.y, r.heading) for r in recs.itertuples() if r.status == "ok"}
        frame = det_frames[image]
        obs, _ = observations_from_boxes(
            frame.detections,
            camera,
            site,
            image_size=frame.size,
            settings=detector_ranging(s),  # the rings the solvers saw: the detector's noise and margin
        )
        rings = [(o.landmark, o.range, o.sigma_range) for o in obs if o.range and o.sigma_range]
        region = getattr(make_solver("region").fit(obs, site), "region_", None) if len(obs) >= 2 else None
        ellipse = None
        p = recs[recs["solver"] == s.primary].iloc[0]
        cov = np.array([[p["cov_xx"], p["cov_xy"]], [p["cov_xy"], p["cov_yy"]]])
        if np.isfinite(cov).all():
            ellipse = confidence_ellipse(cov, 0.95, center=np.array([p["x"], p["y"]]))
        fig = figures.site_map(
            site,
            truth[analysis.image_key(image)],
            est,
            rings,
            region=region,
            ellipse=ellipse,
            title=f"{image}: {s.primary} error {_fmt_len(p['error'], site)}",
        )
        rep.figure(sec, f"map_{analysis.image_key(image)}", fig, f"Sample pose {image}")


# --- the demo --------------------------------------------------------------------------------


@dataclass(frozen=True)
class DemoSettings:
    """``lwb demo``: sizes of the synthetic sets and the training budget; ``quick`` shrinks all."""

    out: Path = Path("demo_out")
    quick: bool = False
    site: str = "ward"
    camera: str = "robot-cam"
    seed: int = 0
    train_minutes: float | None = None  # default: 10 (quick: 1.5)
    train_images: int | None = None  # default: 1200 (quick: 240), a sixth of them for validation
    eval_images: int | None = None  # default: 200 (quick: 60), rendered with another seed
    imgsz: int = 320

    def __post_init__(self) -> None:
        for name in ("train_minutes", "train_images", "eval_images"):
            v = getattr(self, name)
            require(v is None or v > 0, name, "be positive", v)
        require(self.imgsz >= 32 and self.imgsz % 32 == 0, "imgsz", "be a multiple of 32", self.imgsz)

    @property
    def sizes(self) -> tuple[int, int, float]:
        n_train, n_eval, minutes = (240, 60, 1.5) if self.quick else (1200, 200, 10.0)
        return (
            self.train_images or n_train,
            self.eval_images or n_eval,
            self.train_minutes if self.train_minutes is not None else minutes,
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
    from .datasets.synth import render_calibration, render_dataset

    out = Path(s.out)
    site, camera = load_site(s.site), load_camera(s.camera)
    n_train, n_eval, minutes = s.sizes
    st = _Stages(8)
    st.next(f"render site {site.name!r}: {n_train} train/val images, {n_eval} evaluation poses, calibration")
    data = render_dataset(
        site, camera, out / "data", n_images=n_train, seed=s.seed, val_fraction=1 / 6, overwrite=True
    )
    evalset = render_dataset(
        site,
        camera,
        out / "eval",
        n_images=n_eval,
        seed=s.seed + 1000,
        val_fraction=0.0,
        formats=("voc",),
        overwrite=True,
    )
    calib = render_calibration(site, camera, out / "calib", seed=s.seed, formats=("voc",), overwrite=True)
    st.next("validate, summarise and split the data")
    data_yaml = _check_and_split(data.dataset_paths["yolo"], out / "checks", s.seed)
    st.next(f"train the detector (budget {minutes:g} min)")
    best = _train(data_yaml, out / "train", s, minutes)
    st.next("export to ONNX, with the parity check")
    onnx_path, export_report = _export(best, out / "model.onnx")
    st.next("detect on the evaluation images with the ONNX model (onnxruntime, no torch); fit its box noise")
    from .export.loader import load_detector

    detector = load_detector(onnx_path)  # one session for the evaluation poses and the noise fit
    _, detections, classes = _detect_eval(detector, evalset.dataset_paths["voc"], out)
    noise = _box_noise(detector, data_yaml)
    st.next("calibrate ranging from the calibration captures")
    camera_file = _calibrate(calib.dataset_paths["voc"], calib.calibration_csv, site, camera, out)
    st.next(
        "localize every evaluation image with every solver, from detector boxes, truth boxes and true ranges"
    )
    settings = ReportSettings(
        model=onnx_path,
        annotations=evalset.dataset_paths["voc"],
        truth=evalset.poses_csv,
        site=s.site,
        camera=str(camera_file),
        out=out / "report",
        **noise,
    )
    result = run_report(
        settings,
        detections=detections,
        model_classes=classes,
        on_report=lambda: st.next("write the report: HTML, Markdown, CSVs and PNGs"),
    )
    timings = st.finish()
    _write_demo_summary(out, timings, result, export_report)
    return result


def _check_and_split(src: Path, out: Path, seed: int) -> Path:
    from .datasets.io import load_dataset
    from .datasets.split import split_dataset, write_split
    from .datasets.stats import compute_stats, write_stats
    from .datasets.validate import validate, write_json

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
    split = split_dataset(ds, val=1 / 6, seed=seed, dedup=False)
    paths = write_split(split, out / "split")
    counts = {k: sum(im.split == k for im in split.images) for k in ("train", "val")}
    print(f"      split: {counts['train']} train / {counts['val']} val images, every class in val")
    return Path(paths["data.yaml"])


def _train(data_yaml: Path, out: Path, s: DemoSettings, minutes: float) -> Path:
    from .training.settings import TrainSettings
    from .training.train import train

    settings = TrainSettings(
        data=str(data_yaml),
        out=str(out),
        exist_ok=True,
        imgsz=s.imgsz,
        epochs=200,
        time_limit=minutes,
        decode="unique",
        seed=s.seed,
        plots=True,
    )
    train(settings)
    return out / "best.pt"


def _export(checkpoint: Path, out: Path) -> tuple[Path, dict[str, Any]]:
    from .export.onnx_export import ExportSettings, run_export

    report = run_export(ExportSettings(model=str(checkpoint), out=str(out)))
    for line in report.get("parity", {}).get("lines", ["parity: not run"]):
        print(f"      {line}")
    return out, report


def _detect_eval(detector: Any, voc: Path, out: Path) -> tuple[Any, list, tuple[str, ...]]:
    """Predictions as ``lwb predict`` writes them (JSON, VOC, YOLO, drawn images), in dataset order."""
    from .datasets.io import load_dataset
    from .detection.predictions import detections_from_json, read_predictions, write_predictions

    ds = load_dataset(voc, classes=list(detector.classes))
    images = {ds.image_path(im).parent for im in ds.images}
    if len(images) != 1:
        raise InputError("evaluation images must lie in one folder", file=voc, value=sorted(map(str, images)))
    write_predictions(detector, images.pop(), out / "detections", progress=True)
    entries = read_predictions(out / "detections" / "predictions.json")
    by_name = {Path(e["path"]).name: d for e, d in zip(entries, detections_from_json(entries))}
    return ds, [by_name[Path(im.path).name] for im in ds.images], tuple(detector.classes)


def _box_noise(detector: Any, data_yaml: Path) -> dict[str, float]:
    """The detector's box noise model, fitted on the validation split (never on the evaluation poses)."""
    from .datasets.io import load_dataset
    from .detection.metrics import box_error_rows

    val = load_dataset(data_yaml, classes=list(detector.classes)).subset("val")
    detections = [detector.predict(val.image_path(im)) for im in val.images]
    rows = box_error_rows(val, detections, conf=0.25, match_iou=0.5)[3]
    noise = analysis.fit_box_noise(rows)
    print(
        f"      box noise on {len(val)} validation images ({len(rows)} matched boxes): height "
        f"{noise['sigma_h_rel'] * 100:.2f} % of h, centre {noise['sigma_u_rel'] * 100:.2f} % of w (plus 1 px)"
    )
    return noise


def _calibrate(captures: Path, distances_csv: Path, site: Site, camera: Camera, out: Path) -> Path:
    from .camera import save_camera
    from .datasets.io import load_dataset
    from .localize.calibrate import calibrate, captures_from_dataset, plot_fits, read_distances_csv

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


def _write_demo_summary(out: Path, timings: dict[str, float], result: ReportResult, export: dict) -> None:
    from .io_utils import atomic_write_json

    atomic_write_json(
        out / "demo_summary.json",
        _json_safe(
            {
                "stage_seconds": timings,
                "total_seconds": sum(timings.values()),
                "headline": result.headline,
                "report": str(result.html),
                "export": {k: export.get(k) for k in ("model", "size_mb", "parity")},
            }
        ),
    )


def print_headline(result: ReportResult) -> None:
    print(f"report: {result.html}")
    for k, v in result.headline.items():
        print(f"  {k}: {v}")
