"""Subcommands of the localization stage: localize, trilaterate, calibrate-ranging, evaluate-poses.

Registration is argparse only; handlers import numpy, scipy, scikit-learn and OpenCV inside, and
nothing here ever imports torch (a robot runs this with onnxruntime, numpy and OpenCV only). Lengths
on the command line are in the site's units, like every file the commands read and write.
``lwb localize --associate`` (:mod:`.associate`) assigns boxes to instances first, for sites whose
classes repeat; without it a box's class names its landmark, as before.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from workbench.core.config import from_mapping, load_yaml_mapping, parse_yaml
from workbench.core.errors import ConfigError, InputError, WorkbenchError, value_excerpt

from .camera_calibration import register as register_calibrate_camera  # lwb calibrate-camera
from .images import image_files
from .plan import register as register_plan_site  # lwb plan-site


def _param(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE. Got {value_excerpt(text)} instead.")
    try:  # a YAML value, as in a settings file: 3, 1e-3, huber, [1, 2]
        return key.strip(), parse_yaml(value)
    except InputError as exc:
        raise argparse.ArgumentTypeError(f"{key.strip()}: {exc}") from None


def _add_site_solver(p: argparse.ArgumentParser) -> None:
    p.add_argument("--site", required=True, help="site file or preset name (ward, lab-room)")
    p.add_argument("--solver",
                   help="solver name, a comma list, or 'all' (default: ransac)")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="KEY=VALUE",
                   help="solver parameter, repeatable (given to every solver that has it), e.g. loss=huber")
    p.add_argument("--out", required=True, type=Path, help="poses CSV to write (site units)")
    _add_overwrite(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary table")


def _add_overwrite(p: argparse.ArgumentParser) -> None:
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing files at the outputs named (without it an existing file is "
                        "refused; a device such as /dev/null is written through)")


def register(sub: argparse._SubParsersAction) -> None:
    """Add this stage's subcommands to ``sub``. Heavy imports belong inside the handlers."""
    _add_localize(sub)
    _add_trilaterate(sub)
    _add_calibrate(sub)
    _add_evaluate_poses(sub)
    register_calibrate_camera(sub)
    register_plan_site(sub)


def _add_localize(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("localize", help="camera poses from landmark boxes (model, detections or annotations)",
                       description="Range every landmark box and trilaterate the camera on the site map.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--model", type=Path, help="ONNX detector; give IMAGES (files or folders)")
    src.add_argument("--detections", type=Path, help="detections JSON as `lwb predict` writes it")
    src.add_argument("--annotations", type=Path, help="a dataset's ground-truth boxes (the oracle case)")
    p.add_argument("images", nargs="*", type=Path, help="images for --model")
    p.add_argument("--conf", type=float,
                   help="with --model: one score threshold for every class instead of the model's fitted "
                   "per-class thresholds")
    p.add_argument("--camera", required=True, help="camera file or preset name (robot-cam, phone-cam)")
    _add_site_solver(p)
    p.add_argument("--ranges-out", type=Path, help="also write every box's range (and why gated) as CSV")
    p.add_argument("--config", type=Path,
                   help="YAML of ranging settings (RangingSettings fields, lengths in metres)")
    p.add_argument("--offset", choices=("auto", "projective", "geometric", "reference", "none"),
                   default="auto",
                   help="centre correction (auto: projective, as lwb demo/report range; it uses the "
                        "camera's intrinsics, geometric and reference use its calibration section)")
    p.add_argument("--dimension", choices=("height", "width"), help="box side to range with (height)")
    p.add_argument("--sigma-h", type=float, help="box height noise in px (1)")
    p.add_argument("--sigma-u", type=float, help="box centre noise in px (1)")
    p.add_argument("--sigma-h-rel", type=float,
                   help="box height noise proportional to the height, a fraction (0); adds as hypot")
    p.add_argument("--sigma-u-rel", type=float,
                   help="box centre noise proportional to the width, a fraction (0); adds as hypot")
    p.add_argument("--border-margin", type=float, help="px from the border that count as truncated (1)")
    p.add_argument("--truncated", choices=("fit", "gate"),
                   help="boxes cut by the border: fit the clipped projective model, or gate them (fit)")
    p.add_argument("--hidden", choices=("fit", "ignore"),
                   help="boxes whose lower edge a nearer landmark hides: range by the top edge (fit)")
    p.add_argument("--min-score", type=float, help="ignore detections below this score (0)")
    p.add_argument("--min-range", type=float, help="shortest plausible range, site units")
    p.add_argument("--max-range", type=float, help="longest plausible range, site units")
    p.add_argument("--duplicates", choices=("best", "keep"), help="several boxes of one class (best)")
    p.add_argument("--skip-unknown-classes", action="store_true",
                   help="gate boxes of classes the site lacks instead of stopping")
    p.add_argument("--no-calibration", action="store_true",
                   help="ignore the camera's calibration section (geometric and reference offsets use it)")
    p.add_argument("--no-off-axis", action="store_true",
                   help="no off-axis correction, as the Salas Pacheco thesis (pinhole offsets: geometric, "
                        "reference, none; projective models the whole camera)")
    p.add_argument("--associate", action="store_true",
                   help="assign each box to a landmark instance and fit the pose with them (sites whose "
                        "classes repeat need it); --param sets gate_sigma, ambiguity_ratio, "
                        "ambiguity_distance, max_hypotheses, loss, f_scale")
    p.add_argument("--prior", metavar="X,Y,HEADING,SIGMA",
                   help="with --associate: the pose roughly known, site units and degrees (HEADING '-': "
                        "unknown; a fifth value is the heading's sigma, 15 by default)")
    p.add_argument("--json", type=Path,
                   help="with --associate: also write per image the assignment and the ranked alternatives")
    p.set_defaults(func=_localize, file_outputs=("out", "ranges_out", "json"))


def _add_trilaterate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("trilaterate", help="camera poses straight from measured ranges (CSV)",
                       description="Run the solvers on ranges from any sensor: CSV columns image, landmark, "
                                   "range, optional bearing (degrees), sigma, sigma_bearing, in site units.")
    p.add_argument("--ranges", required=True, type=Path, help="ranges CSV")
    _add_site_solver(p)
    p.set_defaults(func=_trilaterate, file_outputs=("out",))


def _add_calibrate(sub: argparse._SubParsersAction) -> None:
    # `calibrate` is the command's old name, kept as an alias that names the new one (see _calibrate_ranging)
    p = sub.add_parser("calibrate-ranging", aliases=["calibrate"],
                       help="per-landmark ranging calibration from captures at known distances",
                       description="Fit FL = h D / H (the Salas Pacheco thesis) and h = a / D + b (robust) "
                                   "per landmark, and write the camera file's calibration section.")
    p.add_argument("captures", type=Path, help="dataset (VOC, YOLO, COCO) of calibration captures")
    p.add_argument("--site", required=True)
    p.add_argument("--camera", required=True)
    p.add_argument("--out", required=True, type=Path, help="calibrated camera YAML to write")
    p.add_argument("--method", choices=("reference", "huber", "ransac"), default="reference",
                   help="what ranging will use: the mean focal length, or the robust fit with its offset")
    p.add_argument("--distances", type=Path,
                   help="CSV image, landmark, distance[, unit] (site units); default: the calibration.csv "
                        "that lwb synth --mode calibration writes beside the dataset, if there is one")
    p.add_argument("--distance-attribute", default="distance",
                   help="object attribute holding the distance in metres (distance)")
    p.add_argument("--distance-to", choices=("center", "face"), default="center",
                   help="whether the known distances reach the landmark's centre or its front face")
    p.add_argument("--offset", choices=("geometric", "reference", "none"), default="geometric",
                   help="centre-to-face correction for --distance-to center")
    p.add_argument("--residual-threshold", type=float, default=3.0, help="RANSAC inlier threshold, px")
    p.add_argument("--plot", type=Path, help="PNG of the fits (default: beside --out; none when --out is a "
                                             "device)")
    p.add_argument("--seed", type=int, default=0)
    _add_overwrite(p)
    p.set_defaults(func=_calibrate_ranging, file_outputs=("out", "plot"))


def _add_evaluate_poses(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate-poses", help="pose errors against the truth, per solver",
                       description="Mean, median, p90 and max position error, heading error, success rate, "
                                   "a CDF plot, and the two reference works' figures. For a trajectory: "
                                   "the ATE (as evo_ape), relative error, fix and recovery times, and the "
                                   "share of tracking frames whose NEES (position error against the "
                                   "reported covariance, 2 dof) lies in the chi-square 95 % band.")
    p.add_argument("estimates", type=Path,
                   help="poses CSV from lwb localize or trilaterate, or a trajectory (lwb track's "
                        "trajectory.csv or a TUM file)")
    p.add_argument("truth", type=Path,
                   help="CSV image, x, y[, heading_deg] in site units; for a trajectory, with time (or "
                        "frame: the poses.csv of lwb synth --mode path), or a TUM file (.txt, .tum: "
                        "timestamp tx ty tz qx qy qz qw, metres, as evo and the TUM RGB-D benchmark "
                        "write it), taken on the x-y plane: tz dropped, heading = yaw about z")
    p.add_argument("--out", type=Path, help="folder for metrics JSON/CSV, errors CSV and the CDF plot "
                                            "(trajectories: metrics, errors and the trajectory plot); a "
                                            "rerun replaces its own earlier output, nothing else")
    p.add_argument("--ranges", type=Path, help="ranges CSV (lwb localize --ranges-out) for the distance MAPE")
    p.add_argument("--site", help="site, to compute true ranges from the truth poses (trajectories: the map "
                                  "of the plot and the units)")
    p.add_argument("--fps", type=float, help="trajectories: the truth's frame rate, when it has frames but "
                                             "no time and no manifest.json beside it")
    p.add_argument("--kidnaps", help="trajectories: kidnap times in seconds, comma-separated (default: the "
                                     "truth's kidnapped column or manifest)")
    p.add_argument("--segment", type=float, default=1.0,
                   help="trajectories: segment length of the relative error, site units (1)")
    p.add_argument("--threshold", type=float, default=0.5,
                   help="trajectories: error within which a fix counts as found, site units (0.5)")
    p.add_argument("--t-max-diff", type=float, default=0.01,
                   help="trajectories: largest time difference of an estimate and its truth pose, seconds "
                        "(0.01, as evo's --t_max_diff; > 0, at most 1e6): each pose of the shorter "
                        "trajectory meets the nearest in time of the other, one to one")
    p.add_argument("--align", choices=("none", "se2"), default="none",
                   help="trajectories: none (the map frame is known), or se2: the estimate is given in "
                        "another frame and is first aligned to the truth by the least-squares rotation "
                        "and translation in the plane, no scale (Umeyama), over every matched pose")
    p.set_defaults(func=_evaluate)


# --- handlers --------------------------------------------------------------------------------


def _ranging_settings(args: argparse.Namespace, site: Any) -> Any:
    from ..ranging.boxes import RangingSettings

    data: dict[str, Any] = load_yaml_mapping(args.config) if args.config else {}
    flags = {"dimension": args.dimension, "sigma_h": args.sigma_h, "sigma_u": args.sigma_u,
             "sigma_h_rel": args.sigma_h_rel, "sigma_u_rel": args.sigma_u_rel,
             "border_margin": args.border_margin, "truncated": args.truncated, "hidden": args.hidden,
             "min_score": args.min_score,
             "duplicates": args.duplicates}
    data.update({k: v for k, v in flags.items() if v is not None})
    lo, hi = args.min_range, args.max_range
    if lo is not None and not lo >= 0:
        raise ConfigError(f"--min-range must be >= 0 ({site.units}). Got {lo:g} instead.", field="min_range",
                          show_value=False)
    if hi is not None and not hi > (lo if lo is not None else 0.0):
        raise ConfigError(f"--max-range must exceed --min-range ({lo or 0:g} {site.units}). Got {hi:g} "
                          "instead.", field="max_range", show_value=False)
    for key in ("min_range", "max_range"):  # checked here, in the site's units the user typed
        if getattr(args, key) is not None:
            data[key] = getattr(args, key) * site.scale
    # auto is projective even for a calibrated camera: on the rendered ward (24 images, oracle boxes)
    # projective ranged with 2.7 % MAPE, geometric 6.8 % with or without the calibration, and
    # lwb demo/report range projectively with the calibrated camera too
    if args.offset != "auto":
        data["offset"] = args.offset
    elif "offset" not in data:
        data["offset"] = "projective"
    if args.skip_unknown_classes:
        data["unknown_classes"] = "gate"
    if args.no_calibration:
        data["use_calibration"] = False
    if args.no_off_axis:
        data["off_axis"] = False
    return from_mapping(RangingSettings, data, file=args.config)


def _write_pose_evaluation(ev: Any, out: Path) -> None:
    from workbench.core.io_utils import atomic_write_json, json_safe

    from ..evaluate import METRIC_COLUMNS, plot_error_cdf
    from ..io import write_csv

    atomic_write_json(out / "pose_metrics.json", json_safe({
        "metrics": ev.metrics, "range_mape_pct": ev.range_mape_pct, "n_ranges": ev.n_ranges,
        "unmatched": ev.unmatched, "units": ev.units or None}))
    write_csv(out / "pose_metrics.csv", ev.metrics, METRIC_COLUMNS)
    write_csv(out / "pose_errors.csv", ev.errors, ("image", "solver", "status", "error", "heading_error_deg"))
    plot_error_cdf(ev, out / "pose_error_cdf.png")


def check_model_conf(args: argparse.Namespace) -> None:
    """``--conf`` (``lwb localize``, ``lwb track``): a score in (0, 1], and only with ``--model``."""
    if args.conf is None:
        return
    if args.model is None:
        raise InputError("--conf goes with --model (detections and annotations hold their own scores)",
                         field="--conf", value=args.conf, show_value=False, show_field=False)
    if not 0 < args.conf <= 1:  # NaN fails this too
        raise InputError("--conf must be a score in (0, 1]", field="--conf", value=args.conf,
                         show_field=False)


def _frames_from_model(model: Path, images: list[Path], site: Any, quiet: bool = False,
                       conf: float | None = None) -> list[Any]:
    from ..io import ImageDetections

    if not images:
        raise InputError("--model needs IMAGES (files or folders)", field="images", show_value=False)
    try:
        from workbench.export import OnnxDetector
    except ImportError:
        raise WorkbenchError("--model needs workbench.export.OnnxDetector (the ONNX runtime detector), "
                             "which this installation does not have yet; use --detections or --annotations"
                             ) from None
    import cv2

    from workbench.core.detection.decode import DecodeSettings
    from workbench.core.images import read_bgr

    # the decoding and per-class thresholds the model records, unless --conf gives one threshold
    detector = OnnxDetector(model, decoding=DecodeSettings(conf=conf))
    site.check_classes(detector.classes, what="model")
    if not quiet:
        print(f"detector: decode {detector.decode}; thresholds: {detector.conf_source}")
    frames = []
    for path, name in image_files(images):
        bgr = read_bgr(path)  # regular files only, size checked from the header, InputError naming it
        found = detector.predict(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))  # named by the model's classes
        frames.append(ImageDetections(name, bgr.shape[1], bgr.shape[0], found, str(path)))
    return frames


def _summary(records: list[Any], site: Any) -> str:
    import numpy as np

    from ..io import format_table

    rows = []
    for solver in dict.fromkeys(r.solver for r in records):
        mine = [r for r in records if r.solver == solver]
        ok = [r for r in mine if r.status == "ok"]
        crlb = [r.crlb_bound / site.scale for r in ok if np.isfinite(r.crlb_bound)]
        statuses = {s: sum(r.status == s for r in mine) for s in dict.fromkeys(r.status for r in mine)}
        rows.append({"solver": solver, "images": len(mine), "ok": len(ok),
                     "median_crlb": float(np.median(crlb)) if crlb else float("nan"),
                     "statuses": ", ".join(f"{k}: {v}" for k, v in statuses.items())})
    return format_table(rows, ["solver", "images", "ok", "median_crlb", "statuses"])


def _solve_and_write(args: argparse.Namespace, site: Any, records: list[Any]) -> int:
    from ..io import write_poses_csv

    write_poses_csv(args.out, records, site)
    if not args.quiet:
        print(_summary(records, site))
        print(f"wrote {args.out} ({len(records)} rows, lengths in {site.units})")
    return 0


def _localize(args: argparse.Namespace) -> int:
    from workbench.core.camera import check_mount_height, load_camera
    from workbench.core.site import load_site

    from ..batch import localize_frames, make_solvers, solver_names
    from ..io import RANGE_COLUMNS, frames_from_dataset, read_detections_json, write_csv

    site, camera = load_site(args.site), load_camera(args.camera)
    check_mount_height(camera, site)
    settings = _ranging_settings(args, site)
    if args.associate:
        estimator = _associator(args, site, camera, settings)
    else:
        _refuse_association_flags(args)
        site.require_unique_classes("lwb localize without --associate (a box's class names its landmark)")
        solvers = make_solvers(solver_names(args.solver or "ransac"), dict(args.param))
    if args.images and args.model is None:
        raise InputError("IMAGES go with --model only", field="images", show_value=False)
    check_model_conf(args)
    if args.detections is not None:
        frames = read_detections_json(args.detections, None if args.skip_unknown_classes else site)
    elif args.annotations is not None:
        frames = frames_from_dataset(args.annotations, site)
    else:
        frames = _frames_from_model(args.model, args.images, site, args.quiet, args.conf)
    progress = not args.quiet and sys.stderr.isatty()
    if args.associate:
        from .associate import run_associate

        records, notes = run_associate(frames, estimator, site, out=args.out, ranges_out=args.ranges_out,
                                       json_out=args.json, progress=progress)
        if not args.quiet:
            print(_summary(records, site))
            print("\n".join(notes))
        return 0
    records, table = localize_frames(frames, camera, site, solvers, settings, progress=progress)
    if args.ranges_out:
        write_csv(args.ranges_out, table, RANGE_COLUMNS)
        if not args.quiet:
            gated = sum(bool(r["gated"]) for r in table)
            print(f"wrote {args.ranges_out} ({len(table)} boxes, {gated} gated)")
    return _solve_and_write(args, site, records)


def _associator(args: argparse.Namespace, site: Any, camera: Any, settings: Any) -> Any:
    """The Associator of ``--associate``, its ``--prior`` and ``--param`` values checked."""
    from .associate import make_associator, parse_prior

    if args.solver is not None:
        raise ConfigError("--associate fits the pose itself: drop --solver (--param sets the association's "
                          "parameters)", field="solver", show_value=False)
    prior = None if args.prior is None else parse_prior(args.prior, site.scale)
    return make_associator(site, camera, settings, prior, dict(args.param))


def _refuse_association_flags(args: argparse.Namespace) -> None:
    for flag, value in (("--prior", args.prior), ("--json", args.json)):
        if value is not None:
            raise ConfigError(f"{flag} goes with --associate", field=flag.lstrip("-"), show_value=False)


def _trilaterate(args: argparse.Namespace) -> int:
    from workbench.core.site import load_site

    from ..batch import make_solvers, solve, solver_names
    from ..io import read_ranges_gated

    site = load_site(args.site)
    solvers = make_solvers(solver_names(args.solver or "ransac"), dict(args.param))
    per_image, gated = read_ranges_gated(args.ranges, site)
    records = [r for image, obs in per_image.items()
               for r in solve(image, obs, solvers, site, n_gated=gated.get(image, 0))]
    if gated and not args.quiet:
        print(f"skipped {sum(gated.values())} gated row(s) of {args.ranges}")
    return _solve_and_write(args, site, records)


def _calibrate_ranging(args: argparse.Namespace) -> int:
    if args.command == "calibrate":
        print("lwb calibrate is now lwb calibrate-ranging (the old name still works)", file=sys.stderr)
    return _calibrate(args)


def _calibrate(args: argparse.Namespace) -> int:
    from workbench.core.camera import load_camera, save_camera
    from workbench.core.io_utils import beside, check_output_file
    from workbench.core.site import load_site
    from workbench.datasets.io import load_dataset

    from ..io import format_table
    from ..ranging.calibrate import (
        FIT_COLUMNS,
        calibrate,
        captures_from_dataset,
        plot_fits,
        read_distances_csv,
    )

    plot = args.plot or beside(args.out, ".png")  # checked before the fits, as --out and --plot are
    check_output_file(plot, overwrite=args.overwrite,
                      field="--plot" if args.plot else "--plot (the default, beside --out)")
    site, camera = load_site(args.site), load_camera(args.camera)
    ds = load_dataset(args.captures)
    csv_file = args.distances or _rendered_distances(args.captures)
    if csv_file is not None and args.distances is None:
        print(f"distances from {csv_file} (the renderer's; --distances to use another file)")
    distances = read_distances_csv(csv_file, site) if csv_file else None
    offset = args.offset if args.distance_to == "center" else "none"
    captures = captures_from_dataset(ds, site, camera, distances=distances, attribute=args.distance_attribute,
                                     distance_to=args.distance_to, offset=offset)
    source = f"lwb calibrate {args.captures} (distances to the {args.distance_to}, offset {offset})"
    calibrated, fits = calibrate(captures, camera, site, method=args.method,
                                 residual_threshold=args.residual_threshold, seed=args.seed, source=source)
    save_camera(calibrated, args.out)
    if plot is not None:
        plot_fits(fits, captures, plot, units=site.units, scale=site.scale)
    print(format_table([f.as_row() for f in fits], FIT_COLUMNS))
    print(f"camera fy = {camera.fy:g} px; wrote {args.out} (method {args.method})"
          + (f" and {plot}" if plot is not None else ""))
    return 0


def _rendered_distances(captures: Path) -> Path | None:
    """The calibration.csv of a rendered calibration set: OUT/ holds it beside voc/, yolo/, coco/.

    ``captures`` may be OUT, OUT/voc, OUT/yolo/data.yaml or OUT/coco/annotations/x.json.
    """
    start = captures if captures.is_dir() else captures.parent
    for folder in (start, *list(start.parents)[:2]):
        if (folder / "calibration.csv").is_file():
            return folder / "calibration.csv"
    return None


def _evaluate(args: argparse.Namespace) -> int:
    from workbench.core.site import load_site

    from ..evaluate import evaluate_poses
    from ..io import format_table
    from ..tracking.trajectory import is_trajectory_file

    site = load_site(args.site) if args.site else None
    if args.out:  # before the evaluation: a rerun replaces its own earlier output, and nothing else
        from workbench.core.output_folders import check_output_folder

        check_output_folder(args.out, overwrite=True, command="evaluate-poses")
    if is_trajectory_file(args.estimates):  # matched by time; the truth must have time or frames
        from .trajectory import evaluate_trajectories

        return evaluate_trajectories(args, site)
    ev = evaluate_poses(args.estimates, args.truth, ranges=args.ranges, site=site)
    shown = ["solver", "n_ok", "success_rate", "mean", "median", "p90", "max", "heading_median_deg",
             "mean_euclidean_all"]
    print(format_table(ev.metrics, shown))
    if ev.range_mape_pct is not None:
        print(f"distance MAPE: {ev.range_mape_pct:.3g} % over {ev.n_ranges} ranges")
    if ev.unmatched:
        print(f"{len(ev.unmatched)} estimated image(s) have no truth row and were not scored: "
              f"{', '.join(ev.unmatched[:5])}{' ...' if len(ev.unmatched) > 5 else ''}")
    if args.out:
        from workbench.core.output_folders import output_folder

        with output_folder(args.out, overwrite=True, command="evaluate-poses") as build:
            _write_pose_evaluation(ev, build)
        print(f"wrote {args.out}/pose_metrics.json, pose_metrics.csv, pose_errors.csv, pose_error_cdf.png")
    return 0
