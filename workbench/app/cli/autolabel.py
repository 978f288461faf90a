"""``lwb autolabel SITE CAMERA SOURCE --trajectory T --out DS``: label a tracked walk from the map.

Registration is argparse only; the handler imports the stages inside (``lwb --help`` loads no numpy).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from workbench.core.cli_help import defaults_help, field_defaults
from workbench.core.errors import InputError

# a detection only confirms a box the map proposes, so a weak one counts (a detector on a new look
# often still places its boxes well at a low score)
SUPPORT_CONF = 0.05


def _defaults() -> dict:
    from workbench.app.autolabel.settings import AutolabelSettings

    return field_defaults(AutolabelSettings)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "autolabel",
        help="label the frames of a tracked walk from the site map (VOC, YOLO, COCO): fine-tune on them",
        formatter_class=defaults_help(_defaults),
        description="For each frame of SOURCE whose pose in --trajectory is confident enough, project every "
        "landmark of the site map into it, hidden by walls and nearer landmarks as lwb synth's truth is, and "
        "keep the boxes visible enough. With --model, a detection of the same class at IoU >= --iou gives a "
        "box its edges and a projection no detection supports is flagged. Writes DS: images/, voc/, yolo/, "
        "coco/ (a confidence per box), labels.jsonl, frames.csv (every frame, kept or left out with its "
        "reason), summary.json and preview.png.",
    )
    p.add_argument("site", metavar="SITE", help="site file or preset name (clinic, ward, lab-room)")
    p.add_argument("camera", metavar="CAMERA", help="camera file or preset name (robot-cam, phone-cam)")
    p.add_argument("source", metavar="SOURCE", help="the walk: a video file or a folder of images, as lwb "
                   "track read it")
    p.add_argument("--trajectory", required=True, type=Path,
                   help="the walk's poses: lwb track's trajectory.csv (its image or frame column meets the "
                   "frames) or a TUM file (by time)")
    p.add_argument("--out", required=True, type=Path, help="output folder (new or empty, unless --overwrite)")
    det = p.add_mutually_exclusive_group()
    det.add_argument("--model", type=Path, help="detector (ONNX or .pt checkpoint) whose boxes support the "
                     "projections and lend them their edges")
    det.add_argument("--detections", type=Path,
                     help="or its boxes per frame, as lwb track reads them (JSON lines, lwb predict's JSON); "
                     "a frame without a line supports nothing")
    p.add_argument("--conf", type=float, default=SUPPORT_CONF,
                   help="the detector's score threshold for support: low, since the map proposes the box and "
                   "the detection only confirms it (default %(default)s)")
    p.add_argument("--max-sigma", type=float, help="largest position sigma of a labelled frame, site units "
                   "(default {default})")
    p.add_argument("--max-heading-sigma", type=float,
                   help="largest heading sigma, degrees (default {default})")
    p.add_argument("--min-visible", type=float, help="smallest unhidden share of a labelled landmark, in "
                   "[0, 1] (default {default})")
    p.add_argument("--min-size", type=float, help="smallest box side labelled, pixels (default {default})")
    p.add_argument("--iou", type=float, help="IoU at which a detection supports a projection (default "
                   "{default})")
    p.add_argument("--shift-gate", type=float,
                   help="a projection no detection overlaps by --iou: supported by a detection of its class "
                   "within this many of the pose's pixel sigmas, its height within a quarter; 0: off "
                   "(default {default})")
    p.add_argument("--unsupported", choices=("flag", "drop", "drop-frame"),
                   help="a projection no detection supports: keep it flagged difficult, drop the box, or "
                   "drop the frame (default {default})")
    p.add_argument("--appearance-quantile", type=float,
                   help="with flag: keep a flagged projection as a label when its crop looks like its "
                   "instance's supported crops elsewhere in the walk, as alike as all but this share of "
                   "them are to each other; 0: off (default {default})")
    p.add_argument("--edges", choices=("mean", "detector", "projection"),
                   help="whose box a supported label takes (default {default})")
    p.add_argument("--val-fraction", type=float, help="share of kept frames (the last) in val (default "
                   "{default})")
    p.add_argument("--min-gap", type=int, help="keep at most one frame in this many (default {default})")
    when = p.add_mutually_exclusive_group()
    when.add_argument("--timestamps", type=Path, help="CSV with a time column (seconds), one row per frame")
    when.add_argument("--fps", type=float, help="frame rate of SOURCE (default: the video's own; 30 for "
                      "image folders), to meet a trajectory by time")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an earlier output of lwb autolabel in OUT")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(func=_autolabel)


SETTING_ARGS = ("max_sigma", "max_heading_sigma", "min_visible", "min_size", "iou", "shift_gate",
                "unsupported", "appearance_quantile", "edges", "val_fraction", "min_gap")


def _settings(args: argparse.Namespace):
    from workbench.app.autolabel.settings import AutolabelSettings
    from workbench.core.config import from_mapping

    given = {k: getattr(args, k) for k in SETTING_ARGS if getattr(args, k) is not None}
    try:
        return from_mapping(AutolabelSettings, given)
    except InputError as exc:  # name the flag as the user wrote it
        flag = "--" + str(exc.field or "").replace("_", "-")
        raise InputError(exc.reason, field=flag, value=exc.value) from None


def _check_args(args: argparse.Namespace) -> None:
    from workbench.localize.tracking.inputs import MAX_FRAME

    from .track import FPS_RANGE

    lo, hi = FPS_RANGE
    if args.fps is not None and not (lo <= args.fps <= hi):
        raise InputError(f"must be a frame rate in [{lo:g}, {hi:g}] frames per second", field="--fps",
                         value=args.fps)
    if args.max_frames is not None and not 1 <= args.max_frames < MAX_FRAME:
        raise InputError(f"must be an integer in [1, {MAX_FRAME:,})", field="--max-frames",
                         value=args.max_frames)
    if args.conf is not None and not 0 <= args.conf <= 1:  # NaN fails this too
        raise InputError("must lie in [0, 1]", field="--conf", value=args.conf)
    if args.source.strip().isdigit():
        raise InputError("must be a video file or an image folder (a live camera cannot be labelled: its "
                         "frames are gone once tracked)", field="SOURCE", value=args.source)


def _detector(args: argparse.Namespace, site, camera, source):
    if args.detections is not None:
        return _file_detections(args, site, camera, source)
    if args.model is None:
        return None
    from workbench.export import load_detector

    detector = load_detector(args.model, conf=args.conf)
    site.check_classes(detector.classes, what="model")
    return detector


def _file_detections(args: argparse.Namespace, site, camera, source):
    from workbench.app.autolabel.run import FileDetections
    from workbench.localize.tracking.inputs import pair_with_folder, read_detection_lines

    lines = read_detection_lines(args.detections, site, camera)
    if source.kind == "folder":
        return FileDetections(pair_with_folder(lines, source.files, source.root, str(args.detections)))
    return FileDetections({ln.frame: ln for ln in lines})


def _autolabel(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from workbench.app.autolabel.poses import WalkPoses
    from workbench.app.autolabel.project import MapProjector
    from workbench.app.autolabel.run import autolabel_frames
    from workbench.app.autolabel.write import summary_lines, write_outputs
    from workbench.core.camera import check_mount_height, load_camera
    from workbench.core.output_folders import check_output_folder, output_folder
    from workbench.core.site import load_site
    from workbench.localize.tracking.inputs import FrameSource, read_timestamps

    _check_args(args)
    settings = _settings(args)
    check_output_folder(args.out, overwrite=args.overwrite, command="autolabel")
    site, camera = load_site(args.site), load_camera(args.camera)
    check_mount_height(camera, site, rendering=True)
    poses = WalkPoses(args.trajectory, site)
    times = read_timestamps(args.timestamps) if args.timestamps else None
    source = FrameSource(args.source, camera, fps=args.fps, times=times, times_file=str(args.timestamps),
                         max_frames=args.max_frames)
    detector = _detector(args, site, camera, source)
    projector = MapProjector(site, camera, settings)
    files = source.files if source.kind == "folder" else None
    bar = tqdm(total=source.known_length(), unit="frame", disable=args.quiet or not sys.stderr.isatty())
    inputs = {"site": str(args.site), "camera": str(args.camera), "source": str(args.source),
              "trajectory": str(args.trajectory), "model": None if args.model is None else str(args.model),
              "detections": None if args.detections is None else str(args.detections),
              "trajectory_has_covariance": poses.has_covariance}
    with output_folder(args.out, overwrite=args.overwrite, command="autolabel") as build:
        try:
            results = autolabel_frames(source, poses, projector, detector, settings, build, files, bar.update)
        finally:
            bar.close()
        _check_met(results, args)
        if args.detections is not None:
            inputs["labelled_frames_without_detections"] = detector.missing
        from workbench.app.autolabel.appearance import applies, rescue

        appearance = rescue(results, settings.appearance_quantile) if applies(detector, settings) else None
        summary = write_outputs(build, results, site, settings, inputs, appearance)
    if not args.quiet:
        print("\n".join(summary_lines(summary, args.out)))
        _notes(detector, poses)
    return 0


def _check_met(results: list, args: argparse.Namespace) -> None:
    """A trajectory that meets none of SOURCE's frames is another walk's (or another source's): an
    error, before any output is kept."""
    from workbench.app.autolabel.poses import NO_POSE

    if results and all(r.reason == NO_POSE for r in results):
        raise InputError(f"meets none of the {len(results)} frames of SOURCE (by the image column, the frame "
                         "column, or time within 0.01 s: give --fps or --timestamps as lwb track had them)",
                         file=args.trajectory, field="--trajectory", show_value=False)


def _notes(detector, poses) -> None:
    if getattr(detector, "missing", 0):
        print(f"  {detector.missing} labelled frames had no line in --detections (their projections are "
              "unsupported)")
    if not poses.has_covariance:
        print("  note: the trajectory has no covariance: every pose with a position counts as confident")
