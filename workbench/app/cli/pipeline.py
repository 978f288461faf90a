"""``lwb demo`` and ``lwb report``: the end-to-end jobs (one pipeline, see workbench.app.pipeline and
workbench.app.demo).

Handlers import the pipeline lazily so that ``lwb --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from workbench.core.cli_help import defaults_help, field_defaults


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="render the built-in ward, train, export, localize and report: all six steps, no download",
        description="Runs every stage on the built-in synthetic ward site and writes an HTML report. "
        "--quick makes a short first look (minutes); the default run trains for up to 10 minutes.",
        formatter_class=defaults_help(_demo_defaults),
    )
    p.add_argument("out", nargs="?", default="demo_out", type=Path,
                   help="output folder (default: demo_out); a rerun replaces its own parts there, and a "
                        "folder another command wrote is refused")
    p.add_argument("--quick", action="store_true", help="small data and a short training run")
    p.add_argument("--site", default="ward", help="site preset or file (default: ward)")
    p.add_argument("--camera", default="robot-cam", help="camera preset or file (default: robot-cam)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--train-minutes", type=float, default=None, help="training budget (default 10, quick 1.5)"
    )
    p.add_argument("--imgsz", type=int, default=None, help="detector input size, a multiple of 32 (320)")
    p.add_argument(
        "--looks",
        type=int,
        default=None,
        metavar="K",
        help="render the training images and the evaluation poses in K randomized looks (lwb synth "
        "--looks, domain randomization); 0: the default look only (default: 32, quick 8)",
    )
    p.add_argument(
        "--held-out-look",
        default=None,
        metavar="NAME",
        help="the evaluation poses are also rendered in this look (lwb synth --look) and the report shows "
        "both; 'none' for the training look only (default: DemoSettings.held_out_look, evening-shift)",
    )
    p.add_argument(
        "--track-frames",
        type=int,
        default=None,
        metavar="N",
        help="frames of the tracking stage: a walk through the site with odometry and one kidnap, tracked "
        "with the particle filter from the ONNX model's boxes; 0: no tracking stage (default {default})",
    )
    p.set_defaults(func=_demo)

    p = sub.add_parser(
        "report",
        help="detector-to-pose error analysis of a model on your own annotated recordings",
        description="Detects with MODEL on the annotated images, ranges every box, localizes every image "
        "with every solver from detector boxes, truth boxes and true ranges, and writes report.html.",
        formatter_class=defaults_help(_report_defaults),
    )
    p.add_argument("out", type=Path,
                   help="output folder (a rerun replaces its own earlier report, nothing else)")
    p.add_argument("--model", required=True, type=Path, help="ONNX model (or a .pt checkpoint)")
    p.add_argument("--annotations", required=True, type=Path, help="truth boxes (VOC folder, YOLO, COCO)")
    p.add_argument("--truth", required=True, type=Path, help="truth poses CSV: image, x, y[, heading_deg]")
    p.add_argument("--site", required=True, help="site file or preset")
    p.add_argument("--camera", required=True, help="camera file (with a calibration section, if any)")
    p.add_argument("--images", type=Path, default=None, help="image folder, when not beside the annotations")
    # no defaults here: a flag left out takes ReportSettings' own, which the help shows
    p.add_argument("--solvers", help="comma list of solvers, or all (default {default})")
    p.add_argument("--primary", help="solver of the headline figures (default {default})")
    p.add_argument("--conf", type=float,
                   help="score threshold of the detector metrics: precision, recall, box errors "
                   "(default {default})")
    p.add_argument("--sigma-h", type=float,
                   help="detector box-height noise, fixed part in px (default {default})")
    p.add_argument("--sigma-h-rel", type=float,
                   help="detector box-height noise as a fraction of the height (default {default}; lwb demo "
                   "fits it)")
    p.add_argument("--sigma-u", type=float,
                   help="detector box-centre noise, fixed part in px (default {default})")
    p.add_argument("--sigma-u-rel", type=float,
                   help="detector box-centre noise as a fraction of the width (default {default})")
    p.add_argument("--border-margin", type=float,
                   help="px from the image border within which a detector box counts as cut "
                   "(default {default})")
    p.set_defaults(func=_report)


_REPORT_FLAGS = ("solvers", "primary", "conf", "sigma_h", "sigma_h_rel", "sigma_u", "sigma_u_rel",
                 "border_margin")


def _demo_defaults() -> dict[str, Any]:
    from workbench.app.demo import QUICK_TRACK_FRAMES, TRACK_FRAMES, DemoSettings

    return {**field_defaults(DemoSettings), "track_frames": f"{TRACK_FRAMES}, quick {QUICK_TRACK_FRAMES}"}


def _report_defaults() -> dict[str, Any]:
    from workbench.app.pipeline import ReportSettings

    return field_defaults(ReportSettings)


def _report(args: argparse.Namespace) -> int:
    from workbench.app.pipeline import ReportSettings, print_headline, run_report

    given = {k: getattr(args, k) for k in _REPORT_FLAGS if getattr(args, k) is not None}
    settings = ReportSettings(
        model=args.model,
        annotations=args.annotations,
        truth=args.truth,
        site=args.site,
        camera=args.camera,
        out=args.out,
        images=args.images,
        **given,
    )
    print_headline(run_report(settings))
    return 0


def _held_out(name: str | None) -> dict[str, Any]:
    if name is None:
        return {}
    return {"held_out_look": None if name.strip().lower() == "none" else name}


def _demo(args: argparse.Namespace) -> int:
    from workbench.app.demo import DemoSettings, run_demo
    from workbench.app.pipeline import print_headline

    settings = DemoSettings(
        out=args.out,
        quick=args.quick,
        site=args.site,
        camera=args.camera,
        seed=args.seed,
        train_minutes=args.train_minutes,
        **({} if args.imgsz is None else {"imgsz": args.imgsz}),
        **({} if args.looks is None else {"looks": args.looks}),
        **_held_out(args.held_out_look),
        track_frames=args.track_frames,
    )
    print_headline(run_demo(settings))
    return 0
