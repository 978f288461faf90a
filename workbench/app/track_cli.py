"""``lwb track SITE CAMERA [SOURCE] (--model M.onnx | --detections D.jsonl) --out OUT``.

Registration is argparse only; the handler imports OpenCV, onnxruntime and the filter inside, and
nothing here imports torch (a robot runs it with onnxruntime, numpy and OpenCV).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def _param(text: str) -> tuple[str, Any]:
    from workbench.localize.cli import _param as parse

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
                     "lwb predict JSON")
    p.add_argument("--odometry", type=Path,
                   help="odometry CSV: dx, dy, dtheta_deg per row, or poses x, y, heading_deg; by frame or "
                   "time (lwb synth --mode path writes odometry.csv)")
    when = p.add_mutually_exclusive_group()
    when.add_argument("--timestamps", type=Path, help="CSV with a time column (seconds), one row per frame")
    when.add_argument("--fps", type=float,
                      help="frame rate (default: the video's own; 30 for image folders and detections)")
    p.add_argument("--out", required=True, type=Path, help="output folder (new or empty, unless --overwrite)")
    p.add_argument("--video", nargs="?", const="annotated.mp4", metavar="NAME",
                   help="also write an annotated video into OUT (default name: annotated.mp4)")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="KEY=VALUE",
                   help="particle filter setting (TrackSettings field), repeatable, e.g. n_particles=3000")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the particle filter (default: TrackSettings')")
    p.add_argument("--prior", metavar="X,Y,HEADING,SIGMA",
                   help="start around a known pose instead of the whole free floor: site units and degrees "
                   "(HEADING '-': unknown; a fifth value is the heading's sigma, 15 by default)")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier output of lwb track in OUT")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(func=_track)


def _check_args(args: argparse.Namespace) -> None:
    from workbench.core.errors import InputError
    from workbench.core.io_utils import check_path_component

    if args.model is not None and args.source is None:
        raise InputError("--model needs SOURCE (a video, an image folder or a camera index)", field="SOURCE",
                         show_value=False)
    if args.fps is not None and not (0 < args.fps < 10_000):
        raise InputError("must be a positive frame rate", field="--fps", value=args.fps)
    if args.max_frames is not None and args.max_frames < 1:
        raise InputError("must be a positive integer", field="--max-frames", value=args.max_frames)
    if args.video is not None:
        check_path_component(args.video, field="--video")
        if args.source is None:
            raise InputError("needs SOURCE: the video shows its frames", field="--video", show_value=False)


def _frames(args: argparse.Namespace, site: Any, camera: Any) -> tuple[Any, int | None, float]:
    """The frames to track, their count if known, and their frame rate (for the video)."""
    from .track import frames_from_lines, frames_from_model
    from .track_io import FrameSource, detection_times, read_detection_lines, read_timestamps

    times = read_timestamps(args.timestamps) if args.timestamps else None
    label = str(args.timestamps)
    source = None
    if args.source is not None:
        source = FrameSource(args.source, camera, fps=args.fps, times=times, times_file=label,
                             max_frames=args.max_frames)
    if args.model is not None:
        detector = _detector(args.model, site)
        return frames_from_model(source, detector), source.known_length(), source.fps
    lines = read_detection_lines(args.detections, site, camera)
    if args.max_frames:
        lines = lines[: args.max_frames]
    fps = args.fps or (source.fps if source is not None else 30.0)
    stamps = detection_times(lines, fps, times, label)
    total = source.known_length() if source is not None else len(lines)
    return frames_from_lines(lines, stamps, source), total, fps


def _detector(model: Path, site: Any) -> Any:
    from workbench.core.errors import WorkbenchError

    try:
        from workbench.export import OnnxDetector
    except ImportError:
        raise WorkbenchError("--model needs workbench.export.OnnxDetector (onnxruntime); use --detections") \
            from None
    detector = OnnxDetector(model)
    site.check_classes(detector.classes, what="model")
    return detector


def _start_at(localizer: Any, text: str, site: Any) -> None:
    """``--prior``: particles around the pose (``lwb localize --associate --prior``'s form)."""
    import math

    from workbench.core.camera import Pose
    from workbench.localize.associate_cli import parse_prior

    x, y, heading, sigma, sigma_h = parse_prior(text, site.scale)
    # an unknown heading: a spread of pi, about uniform once wrapped
    localizer.reset(Pose(x, y, heading or 0.0), (sigma, sigma_h if heading is not None else math.pi))


def _track(args: argparse.Namespace) -> int:
    from workbench.core.camera import check_mount_height, load_camera
    from workbench.core.io_utils import check_output_folder, output_folder
    from workbench.core.site import load_site

    from . import track
    from .track_io import read_odometry
    from .track_video import AnnotatedVideo

    _check_args(args)
    check_output_folder(args.out, overwrite=args.overwrite, command="track")  # before the tracking, not after
    site, camera = load_site(args.site), load_camera(args.camera)
    check_mount_height(camera, site)
    settings = dict(args.param)
    if args.seed is not None:
        settings["seed"] = args.seed
    localizer = track.make_localizer(site, camera, settings)
    if args.prior is not None:
        _start_at(localizer, args.prior, site)
    odometry = read_odometry(args.odometry, site) if args.odometry else None
    frames, total, fps = _frames(args, site, camera)
    progress = not args.quiet and sys.stderr.isatty()
    with output_folder(args.out, overwrite=args.overwrite, command="track") as build:
        video = AnnotatedVideo(build / args.video, site, fps, localizer) if args.video else None
        try:
            result = track.run_track(frames, localizer, odometry=odometry, total=total, progress=progress,
                                     on_frame=video)
        finally:
            if video is not None:
                video.close()
        notes = track.write_trajectory(build, result, site, camera)
    if not args.quiet:
        print("\n".join(track.summary(result, args.out, notes)))
    return 0
