"""``lwb calibrate-camera IMAGES --pattern chessboard --inner 9x6 --square 25mm --out camera.yaml``.

Registration is argparse only; the handler imports OpenCV and the maths of
:mod:`.camera_calibration.calibration`
inside. ``--inner`` and ``--square`` are read as text and checked in the
handler, so that a bad value is one ``InputError`` line naming the option and the value.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.core.errors import InputError

from ..camera_calibration.settings import K3_CHOICES, CalibrationSettings
from .images import image_files

_DEFAULTS = CalibrationSettings()


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate-camera",
        help="intrinsics, distortion and the mount's height and pitch from board photos",
        description="Find a chessboard or ChArUco board in IMAGES (files or folders), run OpenCV's "
        "calibrateCamera and write a camera file (fx, fy, cx, cy, distortion, image size). With "
        "--floor, photos from the mounted camera of the board lying flat on the floor give the "
        "camera's height and pitch (roll is reported). Photos without the board are skipped and "
        "counted; a PNG report shows the error per view, the corners' coverage and the "
        "parameters with their standard deviations.",
    )
    p.add_argument(
        "images",
        nargs="+",
        type=Path,
        metavar="IMAGES",
        help="board photos from varied angles (files or folders)",
    )
    p.add_argument(
        "--pattern",
        choices=("chessboard", "charuco"),
        default="chessboard",
        help="board type (chessboard; charuco tolerates a partly hidden board)",
    )
    p.add_argument(
        "--inner", required=True, help="inner corners across x down, 3x3 or more, e.g. 9x6 (10 x 7 squares)"
    )
    p.add_argument("--square", required=True, help="side of a square with its unit: 25mm, 2.5cm, 1in")
    p.add_argument("--marker", type=float, default=0.7, help="charuco: marker side / square side (0.7)")
    p.add_argument(
        "--dictionary", default="DICT_5X5_100", help="charuco: the ArUco dictionary (DICT_5X5_100)"
    )
    p.add_argument(
        "--floor",
        nargs="+",
        type=Path,
        metavar="IMAGES",
        help="photos from the mounted camera of the board lying flat on the floor: height and pitch",
    )
    p.add_argument(
        "--board-thickness", default="0mm", help="the board's thickness on the floor, with its unit (0mm)"
    )
    p.add_argument(
        "--max-error",
        type=float,
        default=_DEFAULTS.max_error,
        help=f"views above this RMS reprojection error (px) are named ({_DEFAULTS.max_error:g})",
    )
    p.add_argument(
        "--drop-high-error", action="store_true", help="leave the views above --max-error out and refit"
    )
    p.add_argument(
        "--k3",
        choices=K3_CHOICES,
        default=_DEFAULTS.k3,
        help="the radial k3 term: fit it, fix it at 0, or auto: hold it at 0 where it is not significant "
        f"and that moves none of fx, fy, cx, cy beyond {_DEFAULTS.k3_max_shift:g} standard deviations (auto)",
    )
    p.add_argument(
        "--base",
        metavar="CAMERA",
        help="camera file or preset whose name, units, mount height and pitch to keep (without --floor)",
    )
    p.add_argument(
        "--name", help="the camera's name in the file (default: --base's, else the --out file's stem)"
    )
    p.add_argument("--out", required=True, type=Path,
                   help="camera YAML to write (a device such as /dev/null is written through)")
    p.add_argument("--plot", type=Path,
                   help="PNG report (default: beside --out, .png; none when --out is a device)")
    p.add_argument("--json", type=Path, help="also write every estimate, view and warning as JSON")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing files at --out, --plot (or the default plot) and --json")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no per-view table")
    p.set_defaults(func=run, file_outputs=("out", "plot", "json"))


def _settings(args: argparse.Namespace) -> CalibrationSettings:
    """The settings from the command line; ``--inner`` and ``--square`` are read from their text here."""
    from workbench.core.board import parse_inner, parse_length

    return CalibrationSettings(
        inner=parse_inner(args.inner),
        square=parse_length(args.square),
        max_error=args.max_error,
        drop_high_error=args.drop_high_error,
        k3=args.k3,
    )


def _board(args: argparse.Namespace, settings: CalibrationSettings) -> Any:
    from workbench.core.board import Board

    if args.pattern == "chessboard" and (args.marker != 0.7 or args.dictionary != "DICT_5X5_100"):
        raise InputError(
            "--marker and --dictionary go with --pattern charuco", field="pattern", show_value=False
        )
    if not (math.isfinite(args.marker) and 0.2 <= args.marker <= 0.95):
        raise InputError(
            "must lie in [0.2, 0.95] (the marker's side over the square's)",
            field="--marker",
            value=args.marker,
        )
    board = Board(
        args.pattern, *settings.inner, settings.square, marker=args.marker, dictionary=args.dictionary
    )
    if board.pattern == "charuco":
        board.charuco()  # an unknown or too small dictionary: refused now, before any photo is read
    return board


def _floor_views(
    args: argparse.Namespace, board: Any, size: tuple[int, int], progress: bool
) -> tuple[list[Any], list[str]]:
    """The board found in the --floor photos (read before any fitting: a bad photo stops the run early)."""
    from ..camera_calibration.calibration import detect_files
    found, missed = detect_files(image_files(args.floor), board, progress=progress)
    if not found:
        raise InputError(
            f"the board was found in none of the {len(missed)} --floor photo(s); it must lie flat and "
            "whole in view",
            field="floor",
            show_value=False,
        )
    if size is not None and found[0].image_size != size:
        raise InputError(
            f"the floor photos are {found[0].image_size[0]}x{found[0].image_size[1]}, the views "
            f"{size[0]}x{size[1]}: one camera at one resolution",
            field="floor",
            show_value=False,
        )
    return found, missed


def _distinct_floor(
    floor: list[Any], views: list[Any], settings: CalibrationSettings
) -> tuple[list[Any], list[str]]:
    """The floor photos less those repeating another, and warnings naming the repeats and any floor
    photo that is one of the calibration views (not a photo of the board on the floor, then)."""
    from ..camera_calibration.calibration import repeat_warning, unique_views

    kept, repeats = unique_views(floor, settings.duplicate_px)
    notes = (
        [repeat_warning("floor", [(floor[i].name, floor[j].name, d) for i, j, d in repeats])]
        if repeats
        else []
    )
    _, shared = unique_views([*views, *kept], settings.duplicate_px)
    shared = [(kept[i - len(views)].name, views[j].name) for i, j, _ in shared if i >= len(views) > j]
    if shared:
        names = ", ".join(a if a == b else f"{a} = {b}" for a, b in shared[:5])
        names += " ..." if len(shared) > 5 else ""
        notes.append(
            f"{len(shared)} floor photo(s) are also calibration views ({names}): "
            "--floor takes photos of the board lying flat on the floor, from the camera as mounted"
        )
    return kept, notes


def _default_plot(out: Path, files: list[tuple[Path, str]], overwrite: bool) -> Path | None:
    """``--out``'s name with .png, never the camera file itself nor one of the photos read; None when
    ``--out`` is a device or a FIFO (``/dev/null.png`` is nobody's file). An existing file there is
    replaced only with ``--overwrite``."""
    import os

    from workbench.core.io_utils import beside, check_output_file

    plot = beside(out, ".png")
    if plot is None:
        return None
    if out.suffix.lower() == ".png":
        plot = out.with_name(f"{out.stem}-report.png")
    inputs = {os.path.realpath(p) for p, _ in files}
    if os.path.realpath(plot) in inputs:
        raise InputError(
            f"the report would go to {plot}, which is one of the photos read; give --plot",
            field="plot",
            show_value=False,
        )
    check_output_file(plot, overwrite=overwrite, field="--plot (the default, beside --out)")
    return plot


def _camera(args: argparse.Namespace, base: Any, cal: Any, mean: Any) -> tuple[Any, list[str]]:
    from workbench.core.camera import Camera

    notes = []
    if base is not None and base.calibration is not None:
        notes.append(
            f"the per-landmark calibration section of {args.base} is not kept: it was fitted to the old "
            "intrinsics (run lwb calibrate-ranging again)"
        )
    name = args.name or (base.name if base else args.out.stem)
    i = cal.intrinsics()
    mount = mean.height if mean else (base.mount_height if base else 1.2)
    pitch = mean.pitch if mean else (base.pitch if base else 0.0)
    if mean is None and base is None:
        notes.append(
            "no --floor and no --base: mount_height 1.2 m and pitch 0 are placeholders; measure them or "
            "photograph the board on the floor (--floor)"
        )
    w, h = cal.image_size_
    camera = Camera(
        name,
        w,
        h,
        i["fx"],
        i["fy"],
        i["cx"],
        i["cy"],
        tuple(cal.dist_coeffs_.tolist()),
        mount,
        pitch,
        base.units if base else "m",
    )
    return camera, notes


def run(args: argparse.Namespace) -> int:
    import sys

    from workbench.core.board import parse_length
    from workbench.core.camera import load_camera, save_camera
    from workbench.core.units import unit_scale

    from ..camera_calibration.calibration import (
        CameraCalibration,
        combine_mounts,
        detect_files,
        mount_from_floor,
        mount_warnings,
    )
    from ..camera_calibration.report import plot_report
    settings = _settings(args)
    board = _board(args, settings)
    base = load_camera(args.base) if args.base else None  # a bad file stops the run before any work
    thickness = parse_length(args.board_thickness, field="--board-thickness", largest=0.2, zero=True)
    progress = not args.quiet and sys.stderr.isatty()
    files = image_files(args.images)
    plot = args.plot or _default_plot(args.out, files, args.overwrite)
    views, missed = detect_files(files, board, progress=progress)
    size = views[0].image_size if views else None
    floor, floor_missed = _floor_views(args, board, size, progress) if args.floor else ([], [])
    if len(views) < 3:
        raise InputError(
            f"the board ({board.cols}x{board.rows} inner corners, {board.pattern}) was found in "
            f"{len(views)} of {len(files)} photo(s), and calibration needs 3 or more; check --inner "
            "(corners where four squares meet, not squares) and --pattern",
            field="IMAGES",
            show_value=False,
        )
    cal = CameraCalibration(settings).fit(views, size)
    floor, floor_notes = _distinct_floor(floor, views, settings)
    mounts = [mount_from_floor(f, cal.camera_matrix_, cal.dist_coeffs_, thickness=thickness) for f in floor]
    mean = combine_mounts(mounts) if mounts else None
    # the report, the JSON and the summary give cal.warnings_: the mount's go with them
    cal.warnings_ += floor_notes + (mount_warnings(mounts, mean, settings) if mean else [])
    camera, notes = _camera(args, base, cal, mean)
    save_camera(camera, args.out)
    scale = unit_scale(camera.units)
    if plot is not None:
        plot_report(cal, plot, mounts=mounts, mean=mean, units=camera.units, scale=scale,
                    skipped=len(missed))
    outcome = _Outcome(cal, mounts, mean, missed, floor_missed)
    if args.json:
        _write_json(args.json, outcome)
    _print_summary(args, outcome, notes, camera, plot)
    return 0


@dataclass(frozen=True)
class _Outcome:
    """What a calibration run found: the fitted calibration, the mounts from the floor photos and
    their mean, and the photos (board, floor) in which no board was found."""

    cal: Any
    mounts: list[Any]
    mean: Any
    missed: list[str]
    floor_missed: list[str]


def _write_json(path: Path, outcome: _Outcome) -> None:
    from dataclasses import asdict

    from workbench.core.io_utils import atomic_write_json, json_safe

    cal, mounts, mean = outcome.cal, outcome.mounts, outcome.mean
    missed, floor_missed = outcome.missed, outcome.floor_missed

    atomic_write_json(
        path,
        json_safe(
            {
                "image_size": list(cal.image_size_),
                "rms_px": cal.rms_,
                "intrinsics": cal.intrinsics(),
                "std": cal.std_,
                "coverage": cal.coverage_,
                "k3": cal.k3_note_,
                "views": [
                    {"image": v.name, "corners": len(v.image_points), "rms_px": e}
                    for v, e in zip(cal.views_, cal.view_rms_)
                ],
                "high_error": cal.high_error_,
                "dropped": cal.dropped_,
                "duplicates": [{"image": a, "repeats": b, "px": d} for a, b, d in cal.duplicates_],
                "skipped": missed,
                "floor": [
                    {**asdict(m), "pitch_deg": math.degrees(m.pitch), "roll_deg": math.degrees(m.roll)}
                    for m in mounts
                ],
                "floor_skipped": floor_missed,
                "mount": asdict(mean) if mean else None,
                "warnings": cal.warnings_,
            }
        ),
    )


def _print_summary(
    args: argparse.Namespace, outcome: _Outcome, notes: list[str], camera: Any, plot: Path
) -> None:
    from ..camera_calibration.report import mount_lines, parameter_lines
    from ..io import format_table

    cal, mounts, mean = outcome.cal, outcome.mounts, outcome.mean
    missed, floor_missed = outcome.missed, outcome.floor_missed

    n = len(cal.views_) + len(cal.dropped_) + len(cal.duplicates_) + len(missed)
    lines = [
        f"found the board in {n - len(missed)} of {n} photos"
        + (f" ({len(cal.duplicates_)} repeating another, counted once)" if cal.duplicates_ else "")
        + (
            f"; skipped {len(missed)}: {', '.join(missed[:5])}{' ...' if len(missed) > 5 else ''}"
            if missed
            else ""
        )
    ]
    if not args.quiet:
        rows = [
            {
                "view": v.name,
                "corners": len(v.image_points),
                "rms_px": float(e),
                "flag": "high" if v.name in cal.high_error_ else "",
            }
            for v, e in zip(cal.views_, cal.view_rms_)
        ]
        rows += [{"view": name, "flag": "dropped"} for name in cal.dropped_]
        rows += [{"view": name, "flag": f"repeats {earlier}"} for name, earlier, _ in cal.duplicates_]
        lines.append(format_table(rows, ["view", "corners", "rms_px", "flag"]))
    lines.append(
        f"RMS reprojection error {cal.rms_:.4g} px over {len(cal.views_)} views "
        f"({sum(len(v.image_points) for v in cal.views_)} corners); corners cover {cal.coverage_:.0%} "
        "of the image"
    )
    lines += parameter_lines(cal)
    lines += mount_lines(mounts, mean, camera.units, _scale(camera.units))
    if floor_missed:
        lines.append(
            f"the board was not found in {len(floor_missed)} floor photo(s): {', '.join(floor_missed[:5])}"
        )
    lines += [f"note: {note}" for note in notes] + [f"warning: {w}" for w in cal.warnings_]
    lines.append(
        f"wrote {args.out} (camera {camera.name!r}, {camera.width}x{camera.height})"
        + (f" and {plot}" if plot is not None else "")
        + (f" and {args.json}" if args.json else "")
    )
    print("\n".join(lines))


def _scale(units: str) -> float:
    from workbench.core.units import unit_scale

    return unit_scale(units)
