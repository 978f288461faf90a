"""``lwb track SITE CAMERA [SOURCE] (--model M.onnx | --detections D.jsonl) --out OUT``.

Registration is argparse only; the handler imports OpenCV, onnxruntime and the filter inside, and
nothing here imports torch (a robot runs it with onnxruntime, numpy and OpenCV).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from workbench.core.errors import InputError, WorkbenchError
from workbench.localize.cli import _param as parse
from workbench.localize.cli import check_model_conf


def _param(text: str) -> tuple[str, Any]:
    return parse(text)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "track",
        help="track a moving camera (video, image folder or camera) with a particle filter: trajectory out",
        description="Detect landmarks in every frame (the ONNX model, or a detections file), fuse them "
        "with the odometry (if given) in a particle filter on the site map, and write trajectory.csv "
        "(time, x, y, heading, covariance, status) in the site's units and trajectory.tum (evo reads "
        "it); optionally an annotated video with the boxes and a map inset.",
    )
    p.add_argument("site", metavar="SITE", help="site file or preset name (clinic, ward, lab-room)")
    p.add_argument("camera", metavar="CAMERA", help="camera file or preset name (robot-cam, phone-cam)")
    p.add_argument("source", metavar="SOURCE", nargs="?",
                   help="a video file, a folder of images (sorted by name) or a camera index (0, 1, ...); "
                   "optional with --detections")
    det = p.add_mutually_exclusive_group(required=True)
    det.add_argument("--model", type=Path, help="ONNX detector (lwb export, or the model.onnx of lwb demo)")
    det.add_argument("--detections", type=Path,
                     help="detections per frame: JSON lines ({frame, time, image, detections: [...]}) or an "
                     "lwb predict JSON; with a SOURCE folder a line belongs to the image it names")
    p.add_argument("--conf", type=float,
                   help="with --model: one score threshold for every class instead of the model's fitted "
                   "per-class thresholds (the filter's clutter then stays its default, unless --param "
                   "clutter=...)")
    p.add_argument("--odometry", type=Path,
                   help="odometry CSV: dx, dy, dtheta_deg per row, or poses x, y, heading_deg; by frame or "
                   "time (lwb synth --mode path writes odometry.csv)")
    when = p.add_mutually_exclusive_group()
    when.add_argument("--timestamps", type=Path, help="CSV with a time column (seconds), one row per frame")
    when.add_argument("--fps", type=float,
                      help="frame rate, 0.1 to 1000 (default: the video's own; 30 for image folders and "
                      "detections)")
    p.add_argument("--out", required=True, type=Path, help="output folder (new or empty, unless --overwrite)")
    p.add_argument("--video", nargs="?", const="annotated.mp4", metavar="NAME",
                   help="also write an annotated video into OUT (default name: annotated.mp4; .mp4, .m4v, "
                   ".mov, .mkv or .avi)")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="KEY=VALUE",
                   help="particle filter setting (MCLSettings field), repeatable, e.g. n_particles=3000")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the particle filter (default: MCLSettings')")
    p.add_argument("--prior", metavar="X,Y,HEADING,SIGMA",
                   help="start around a known pose instead of the whole free floor: site units and degrees "
                   "(HEADING '-': unknown; a fifth value is the heading's sigma, 15 by default)")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier output of lwb track in OUT")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(func=_track)


FPS_RANGE = (0.1, 1000.0)  # frames per second; a slower or irregular source gives --timestamps
MAX_SEED = 2**32 - 1  # what numpy's seeding and MCLSettings.seed take


def _check_args(args: argparse.Namespace) -> None:
    from workbench.localize.tracking.inputs import MAX_FRAME

    if args.model is not None and args.source is None:
        raise InputError("--model needs SOURCE (a video, an image folder or a camera index)", field="SOURCE",
                         show_value=False)
    lo, hi = FPS_RANGE
    if args.fps is not None and not (lo <= args.fps <= hi):  # NaN fails this too
        raise InputError(f"must be a frame rate in [{lo:g}, {hi:g}] frames per second (with --timestamps "
                         "for a slower or irregular source)", field="--fps", value=args.fps)
    if args.max_frames is not None and not 1 <= args.max_frames < MAX_FRAME:
        raise InputError(f"must be an integer in [1, {MAX_FRAME:,})", field="--max-frames",
                         value=args.max_frames)
    check_model_conf(args)
    if args.seed is not None and not 0 <= args.seed <= MAX_SEED:
        raise InputError(f"--seed must be an integer in [0, {MAX_SEED:,}]", field="--seed", value=args.seed,
                         show_field=False)
    if args.video is not None:
        _check_video_name(args)


def _check_video_name(args: argparse.Namespace) -> None:
    """``--video``: one file in OUT that OpenCV can write, and none of the command's other outputs."""
    import os

    from workbench.core.io_utils import check_path_component
    from workbench.core.output_folders import MANIFEST_NAME

    from ..track_video import VIDEO_SUFFIXES

    check_path_component(args.video, field="--video")
    if args.source is None:
        raise InputError("needs SOURCE: the video shows its frames", field="--video", show_value=False)
    if args.video.lower() in ("trajectory.csv", "trajectory.tum", MANIFEST_NAME.lower()):
        raise InputError("names a file lwb track writes itself into OUT", field="--video", value=args.video)
    if Path(args.video).suffix.lower() not in VIDEO_SUFFIXES:
        raise InputError(f"must end in one of {', '.join(VIDEO_SUFFIXES)} (an MP4 video OpenCV writes)",
                         field="--video", value=args.video)
    target = os.path.realpath(args.out / args.video)
    for name in ("source", "detections", "odometry", "timestamps", "model", "site", "camera"):
        given = getattr(args, name, None)
        if given is not None and os.path.realpath(str(given)) == target:
            raise InputError(f"is the input {name.upper() if name == 'source' else '--' + name} (inputs are "
                             "never modified)", field="--video", value=args.video)


def _frames(args: argparse.Namespace, site: Any, camera: Any, odometry: Any, notes: list[str]
            ) -> tuple[Any, int | None, float]:
    """The frames to track, their count if known, and their frame rate (for the video); what the
    reader leaves out is added to ``notes``."""
    from workbench.localize.tracking.inputs import (
        FrameSource,
        check_odometry_meets,
        detection_times,
        read_detection_lines,
        read_timestamps,
    )
    from workbench.localize.tracking.tracker import frames_from_lines, frames_from_model

    times = read_timestamps(args.timestamps) if args.timestamps else None
    label = str(args.timestamps)
    source = None
    if args.source is not None:
        source = FrameSource(args.source, camera, fps=args.fps, times=times, times_file=label,
                             max_frames=args.max_frames)
        if odometry is not None and source.kind == "folder":  # a video's or camera's frames are not known yet
            indices = range(len(source))
            check_odometry_meets(odometry, indices, [source.time(i) for i in indices])
    if args.model is not None:
        detector = _detector(args.model, site, args.conf)
        if getattr(detector, "conf_source", None):
            notes.append(f"detector: decode {detector.decode}; thresholds: {detector.conf_source}")
        return frames_from_model(source, detector), source.known_length(), source.fps
    lines = read_detection_lines(args.detections, site, camera)
    fps = args.fps or (source.fps if source is not None else 30.0)
    if source is not None:
        return (frames_from_lines(lines, None, source, file=str(args.detections), notes=notes),
                source.known_length(), fps)
    if args.max_frames:
        lines = lines[: args.max_frames]
    stamps = detection_times(lines, fps, times, label, str(args.detections))
    if odometry is not None:
        check_odometry_meets(odometry, [ln.frame for ln in lines], stamps)
    return frames_from_lines(lines, stamps), len(lines), fps


def _detector(model: Path, site: Any, conf: float | None) -> Any:
    try:
        from workbench.export import OnnxDetector
    except ImportError:
        raise WorkbenchError("--model needs workbench.export.OnnxDetector (onnxruntime); use --detections") \
            from None
    from workbench.core.detection.decode import DecodeSettings

    detector = OnnxDetector(model, decoding=DecodeSettings(conf=conf))  # None: the model's thresholds
    site.check_classes(detector.classes, what="model")
    return detector


def _start_at(localizer: Any, text: str, site: Any) -> None:
    """``--prior``: particles around the pose (``lwb localize --associate --prior``'s form)."""
    import math

    from workbench.core.camera import Pose
    from workbench.localize.cli.associate import parse_prior

    x, y, heading, sigma, sigma_h = parse_prior(text, site.scale)
    _check_prior(text, site, x, y, sigma, sigma_h)
    # an unknown heading: a spread of pi, about uniform once wrapped
    localizer.reset(Pose(x, y, heading or 0.0), (sigma, sigma_h if heading is not None else math.pi))


def _check_prior(text: str, site: Any, x: float, y: float, sigma: float, sigma_h: float | None) -> None:
    """The prior lies on the floor and is narrower than the site: a prior 1e5 m away or a sigma of 1e15
    spread the particles over a plane the site is a speck of. (Worded as the filter's own check of
    the same, which names the prior in metres and radians rather than as written.)"""
    import math

    import numpy as np

    x0, y0, x1, y1 = site.bounds
    extent = math.hypot(x1 - x0, y1 - y0)
    unit, u = site.units or "m", site.scale
    if not site.on_floor(np.array([[x, y]]))[0]:
        raise InputError(f"prior must lie within the site's bounds, on its floor ([{x0 / u:g}, {x1 / u:g}] x "
                         f"[{y0 / u:g}, {y1 / u:g}] {unit})", field="--prior", value=text)
    if not sigma <= extent or (sigma_h is not None and not sigma_h <= 2 * math.pi):
        shown = f"{sigma / u!r} {unit}" + ("" if sigma_h is None else f", {math.degrees(sigma_h)!r} degrees")
        raise InputError(f"sigma must be two positive numbers: {unit} up to the site's diagonal "
                         f"({extent / u:.4g}) and degrees up to 360 (without --prior the whole floor is "
                         f"searched). Got {shown} from {text!r} instead.", field="--prior", show_value=False)


def _track(args: argparse.Namespace) -> int:
    from workbench.core.camera import check_mount_height, load_camera
    from workbench.core.output_folders import check_output_folder, output_folder
    from workbench.core.site import load_site
    from workbench.localize.tracking import tracker
    from workbench.localize.tracking.inputs import read_odometry

    from .. import track
    from ..track_video import AnnotatedVideo

    _check_args(args)
    check_output_folder(args.out, overwrite=args.overwrite, command="track")  # before the tracking, not after
    site, camera = load_site(args.site), load_camera(args.camera)
    check_mount_height(camera, site)
    settings = dict(args.param)
    if args.seed is not None:
        settings["seed"] = args.seed
    clutter_note = _model_clutter(args, settings)
    localizer = tracker.make_localizer(site, camera, settings)
    if args.prior is not None:
        _start_at(localizer, args.prior, site)
    odometry = read_odometry(args.odometry, site) if args.odometry else None
    notes: list[str] = clutter_note
    frames, total, fps = _frames(args, site, camera, odometry, notes)
    progress = not args.quiet and sys.stderr.isatty()
    with output_folder(args.out, overwrite=args.overwrite, command="track") as build:
        video = AnnotatedVideo(build / args.video, site, fps, localizer) if args.video else None
        try:
            result = tracker.run_track(frames, localizer, odometry=odometry, total=total, progress=progress,
                                       on_frame=video)
        finally:
            if video is not None:
                video.close()
        result.notes += notes
        written = track.write_trajectory(build, result, site, camera)
    if not args.quiet:
        print("\n".join(track.summary(result, args.out, written)))
    return 0


def _model_clutter(args: argparse.Namespace, settings: dict[str, Any]) -> list[str]:
    """With --model and no clutter given: the filter's clutter term from the model's measured false boxes."""
    if args.model is None or "clutter" in settings or not Path(args.model).is_file():
        return []  # a missing model: the detector's reader says so, as without thresholds
    if args.conf is not None:  # the false boxes were measured at the model's own thresholds
        return ["particle filter: default clutter (--conf replaces the thresholds its false boxes were "
                "measured at)"]
    from workbench.export.metadata import model_clutter

    try:
        clutter, note = model_clutter(args.model)
    except WorkbenchError:  # not a model of ours: the detector's reader refuses it, naming why
        return []
    if clutter is not None:
        settings["clutter"] = clutter
    return [f"particle filter: {note}" if clutter is not None else
            f"particle filter: default clutter ({note})"]
