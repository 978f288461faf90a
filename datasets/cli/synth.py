"""``lwb synth SITE CAMERA OUT --images N --seed S``: render a synthetic site with exact ground truth.

The handler imports the renderer (OpenCV) lazily so that ``lwb --help`` stays fast.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

from workbench.core.errors import InputError

from ..synth.settings import SynthSettings
from ..synth_limits import (
    FPS_RANGE,
    MAX_CLUTTER,
    MAX_DISTANCE_IN,
    MAX_DISTANCES,
    MAX_FLOOR,
    MAX_IMAGES,
    MAX_LOOKS,
    MAX_SEED,
    MAX_VIEWS,
    MAX_WALK,
    MIN_KIDNAP_GAP,
    MIN_STEP,
    SPEED_RANGE,
    SUPERSAMPLE,
)
from .synth_board import add_board_arguments, run_board

MODES = ("random", "path", "calibration", "calibration-board")
PROFILE_NAMES = ("clean", "robot", "cheap")
FORMATS = ("voc", "yolo", "coco")
#: The options' defaults: SynthSettings' own (the settings module imports none of the renderer).
DEFAULTS = SynthSettings()


def _span(values: tuple[float, ...]) -> str:
    """``START:STOP:STEP`` of evenly spaced values (``--distances``' form of a default)."""
    return f"{values[0]:g}:{values[-1]:g}:{values[1] - values[0]:g}"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synth",
        help="render a synthetic site (VOC, YOLO and COCO with exact boxes, ranges and poses)",
        description="Render the room of SITE (a site file or preset: ward, lab-room) through CAMERA "
        "(a camera file or preset: robot-cam, phone-cam): textured walls, floor and landmarks, people "
        "walking by, the camera's distortion and the profile's lighting, noise, blur and JPEG. Writes "
        "images/, voc/, yolo/, coco/, poses.csv, groundtruth.jsonl (every landmark's tight and amodal "
        "box, visible fraction, ranges, bearing; the look-alike distractors seen, which are never "
        "annotated), copies of the site and camera files and manifest.json. The same seed and look give "
        "byte-identical files.",
    )
    p.add_argument("site", metavar="SITE", help="site file or preset name")
    p.add_argument("camera", metavar="CAMERA", help="camera file or preset name")
    p.add_argument("out", metavar="OUT", type=Path, help="output folder (new or empty, unless --overwrite)")
    p.add_argument(
        "--images",
        type=int,
        help=f"number of images, 1 to {MAX_IMAGES} (random and path modes; calibration-board: views, 0 "
        f"to {MAX_VIEWS}, default 20)",
    )
    _add_mode(p)
    _add_dataset_and_room(p)
    _add_calibration(p)
    _add_path(p)
    _add_output(p)
    add_board_arguments(p)  # --mode calibration-board
    p.set_defaults(func=_run)


def _add_mode(p: argparse.ArgumentParser) -> None:
    """The seed of the poses, the mode and the camera profile."""
    p.add_argument(
        "--seed",
        type=int,
        default=DEFAULTS.seed,
        help=f"seed of poses, people and effects, 0 to {MAX_SEED} (default: {DEFAULTS.seed})",
    )
    p.add_argument(
        "--mode",
        choices=MODES,
        default=DEFAULTS.mode,
        help="random poses facing landmarks, one smooth path (tracking), calibration captures "
        "at known distances, or calibration-board: photos of a chessboard through CAMERA for lwb "
        f"calibrate-camera (SITE is not used there; write -) (default: {DEFAULTS.mode})",
    )
    p.add_argument(
        "--profile",
        choices=PROFILE_NAMES,
        default=DEFAULTS.profile,
        help="camera quality: clean, robot or cheap (default: robot; clean for calibration)",
    )


def _add_dataset_and_room(p: argparse.ArgumentParser) -> None:
    """The split and formats written, the room's look and clutter, which landmarks are annotated."""
    p.add_argument(
        "--val-fraction",
        type=float,
        default=DEFAULTS.val_fraction,
        help="share of images in the val split, in [0, 1) (path mode: the last frames) "
        f"(default: {DEFAULTS.val_fraction:g})",
    )
    p.add_argument(
        "--formats",
        default=",".join(DEFAULTS.formats),
        help=f"comma-separated dataset formats to write, or 'none' (default: {','.join(DEFAULTS.formats)})",
    )
    p.add_argument(
        "--site-seed",
        type=int,
        default=DEFAULTS.site_seed,
        help=f"the landmarks' appearance, 0 to {MAX_SEED} (keep it between train and test sets; with "
        f"--look it also seeds the room) (default: {DEFAULTS.site_seed})",
    )
    p.add_argument(
        "--look",
        default=DEFAULTS.look,
        help="the site on another day: walls, floor, ceiling, lights, people, clutter, distractors and "
        "the camera's exposure, white balance and noise change, the landmarks do not. Any name is a "
        "look (its parameters come from a hash of the name and --site-seed); seed:N is look number N "
        f"(0 to {MAX_SEED}), for sweeps; 'default' is the renderer's own room (default: {DEFAULTS.look})",
    )
    p.add_argument(
        "--looks",
        default=DEFAULTS.looks,
        metavar="K|random",
        help="domain randomization (random mode): render each image in one of K randomized looks, a "
        "far wider spread than named looks of everything that is not a landmark (lights, bounced light, "
        "noise surfaces, clutter, people, distractors, exposure, white balance, noise, blur, JPEG), drawn "
        f"from --seed; 'random': every image its own look (slower: a scene per image); 1 to {MAX_LOOKS}; "
        "named looks are never among them, so they stay held out (default: one look, --look)",
    )
    p.add_argument(
        "--distractors",
        type=float,
        default=DEFAULTS.distractors,
        metavar="RATE",
        help="look-alike objects per landmark that are not in the map, 0 to 5: hard negatives, never "
        "annotated, listed in groundtruth.jsonl (default: 0.3 for robot and cheap, 0 for clean)",
    )
    p.add_argument(
        "--backgrounds",
        type=Path,
        default=DEFAULTS.backgrounds,
        metavar="DIR",
        help="a folder of photos for the walls and floor instead of procedural ones (an input: OUT "
        "may not lie inside it)",
    )
    p.add_argument(
        "--clutter",
        type=int,
        default=DEFAULTS.clutter,
        help=f"static non-landmark boxes along the walls, 0 to {MAX_CLUTTER} (default: {DEFAULTS.clutter})",
    )
    p.add_argument(
        "--min-visible",
        type=float,
        default=DEFAULTS.min_visible,
        help="landmarks with a smaller visible fraction, in [0, 1], are not annotated "
        f"(default: {DEFAULTS.min_visible:g})",
    )


def _add_calibration(p: argparse.ArgumentParser) -> None:
    """--mode calibration: the distances and the camera height."""
    p.add_argument(
        "--distances",
        default=_span(DEFAULTS.distances_in),
        help="calibration distances to the landmark centre in inches: START:STOP:STEP or a "
        f"comma-separated list, up to {MAX_DISTANCES} distances of at most {MAX_DISTANCE_IN:g} in "
        f"(default: {_span(DEFAULTS.distances_in)}, as the reference thesis)",
    )
    p.add_argument(
        "--height",
        choices=("center", "mount"),
        default=DEFAULTS.height,
        help="calibration camera height: the landmark's centre (head-on) or the camera's mount",
    )


def _add_path(p: argparse.ArgumentParser) -> None:
    """--mode path: the walk, its odometry and kidnaps."""
    p.add_argument(
        "--fps",
        type=float,
        default=DEFAULTS.fps,
        help=f"path mode: frames per second, {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g} "
        f"(default: {DEFAULTS.fps:g})",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=DEFAULTS.speed,
        help=f"path mode: walking speed in m/s, {SPEED_RANGE[0]:g} to {SPEED_RANGE[1]:g}; the walk, "
        f"(images - 1) * speed / fps, is at most {MAX_WALK:g} m, and at least {MIN_STEP * 1000:g} mm "
        f"a frame (default: {DEFAULTS.speed:g})",
    )
    p.add_argument(
        "--odometry-noise",
        default=None,
        metavar="A|A1,A2,A3,A4",
        help="path mode: drift of odometry.csv, the std of each step's error per unit of motion: rotation "
        "per radian, rotation per metre, translation per metre, translation per radian (one value: all "
        "four; 0: exact odometry) (default: 0.02,0.02,0.02,0.005)",
    )
    kid = p.add_mutually_exclusive_group()
    kid.add_argument(
        "--kidnap",
        type=int,
        default=DEFAULTS.kidnap,
        metavar="N",
        help="path mode: teleport the robot N times, spread over the walk, to a random free pose; the "
        f"odometry does not show the jump; at least {MIN_KIDNAP_GAP} frames apart "
        f"(default: {DEFAULTS.kidnap})",
    )
    kid.add_argument(
        "--kidnap-at",
        metavar="T1,T2,...",
        help="path mode: teleport the robot at these times in seconds, inside the walk (1/fps to "
        "(images - 1)/fps)",
    )


def _add_output(p: argparse.ArgumentParser) -> None:
    """How OUT is written."""
    p.add_argument(
        "--link",
        choices=("copy", "hardlink", "symlink"),
        default=DEFAULTS.image_mode,
        help=f"how the format folders get the images from images/ (default: {DEFAULTS.image_mode})",
    )
    p.add_argument("--overwrite", action="store_true",
                   help="OUT may hold an earlier output of lwb synth: replace it (only files listed in its "
                        "manifest; a folder holding others, or written by another command, is refused)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def parse_distances(text: str) -> list[float]:
    """``40:100:5`` (inclusive) or ``40,60,80``: at most MAX_DISTANCES distances in (0, MAX_DISTANCE_IN]."""
    import math

    try:
        if ":" in text:
            start, stop, step = (float(v) for v in text.split(":"))
            if not all(map(math.isfinite, (start, stop, step))) or step <= 0 or stop < start:
                raise ValueError
            count = (stop - start) / step  # counted before the list is built: 1:1e9:1e-9 is 10^18
            n = round(count) if count < MAX_DISTANCES else MAX_DISTANCES
            values = [start + k * step for k in range(n + 1) if start + k * step <= stop + 1e-9]
        else:
            values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(
            "must be START:STOP:STEP or a comma-separated list of inches", field="--distances", value=text
        ) from None
    if not values or not all(0 < v <= MAX_DISTANCE_IN for v in values):
        raise InputError(f"must hold positive distances up to {MAX_DISTANCE_IN:g} in", field="--distances",
                         value=text)
    if len(values) > MAX_DISTANCES:
        raise InputError(f"must hold at most {MAX_DISTANCES} distances", field="--distances", value=text)
    return values


def _number_in(value: float | int, option: str, lo: float, hi: float, what: str, *, integer: bool = False,
               below: bool = False) -> None:
    """``value`` of ``option`` lies in ``[lo, hi]`` (``[lo, hi)`` when ``below``), finite; else one line."""
    import math

    if isinstance(value, int):  # a 400-digit integer compares, but does not convert to a float
        ok = lo <= value and (value < hi if below else value <= hi)
    else:
        ok = not integer and math.isfinite(value) and lo <= value and (value < hi if below else value <= hi)
    if not ok:
        kind, a, b = ("an integer", f"{lo}", f"{hi}") if integer else ("a number", f"{lo:g}", f"{hi:g}")
        closing = ")" if below else "]"
        raise InputError(f"must be {kind} in [{a}, {b}{closing}{what}", field=option, value=value)


def check_numbers(args: argparse.Namespace) -> None:
    """Every number of ``lwb synth`` in its range (:mod:`.synth_limits`), before a file is read or a
    frame planned: a bad one is one line naming its option and value."""
    _number_in(args.seed, "--seed", 0, MAX_SEED, "", integer=True)
    _number_in(args.site_seed, "--site-seed", 0, MAX_SEED, "", integer=True)
    _number_in(args.clutter, "--clutter", 0, MAX_CLUTTER, " (boxes)", integer=True)
    _number_in(args.min_visible, "--min-visible", 0, 1, " (a visible fraction)")
    _number_in(args.val_fraction, "--val-fraction", 0, 1, " (a share of the images)", below=True)
    check_distractors(args.distractors)
    _number_in(args.fps, "--fps", *FPS_RANGE, " frames per second")
    _number_in(args.speed, "--speed", *SPEED_RANGE, " m/s")
    _number_in(args.floor_images, "--floor-images", 0, MAX_FLOOR, " (photos)", integer=True)
    _number_in(args.supersample, "--supersample", *SUPERSAMPLE, " (sub-pixels per pixel)", integer=True)
    if args.mode == "calibration-board":
        if args.images is not None:
            _number_in(args.images, "--images", 0, MAX_VIEWS, " (board views)", integer=True)
    elif args.mode != "calibration":
        if args.images is None:
            raise InputError("is required in random and path modes", field="--images", show_value=False)
        _number_in(args.images, "--images", 1, MAX_IMAGES, "", integer=True)
        if args.mode == "path":
            check_walk(args.images, args.fps, args.speed)


def check_walk(n: int, fps: float, speed: float) -> None:
    """Path mode: the step between frames and the whole walk lie in their ranges (:mod:`.synth_limits`)."""
    step = speed / fps
    if step < MIN_STEP:
        raise InputError(
            f"--speed / --fps, the step between frames, must be at least {MIN_STEP * 1000:g} mm",
            value=f"{speed:g} m/s / {fps:g} fps = {step * 1000:.3g} mm",
        )
    walk = (n - 1) * step
    if walk > MAX_WALK:
        raise InputError(
            f"(--images - 1) * --speed / --fps, the length of the walk, must be at most {MAX_WALK:g} m",
            value=f"({n} - 1) * {speed:g} m/s / {fps:g} fps = {walk:.4g} m",
        )


def parse_formats(text: str) -> tuple[str, ...]:
    if text.strip().lower() == "none":
        return ()
    names = tuple(f.strip() for f in text.split(",") if f.strip())
    bad = [f for f in names if f not in FORMATS]
    if bad:
        raise InputError(
            f"unknown format(s) {bad}; choose from {', '.join(FORMATS)} or 'none'",
            field="--formats",
            value=text,
        )
    return names


def check_look(text: str) -> str:
    """``--look``: any non-empty name; ``seed:N`` needs an integer N in [0, MAX_SEED]."""
    if not text.strip() or text != text.strip() or not text.isprintable():
        raise InputError(
            "must be a non-empty printable name without surrounding spaces", field="--look", value=text
        )
    digits = text[5:].lstrip("0") or "0"
    if text.startswith("seed:") and not (text[5:].isdecimal() and len(digits) <= len(str(MAX_SEED))
                                         and int(digits) <= MAX_SEED):
        raise InputError(f"seed:N needs a non-negative integer N up to {MAX_SEED}", field="--look",
                         value=text)
    return text


def check_looks(text: str | None, args: argparse.Namespace) -> int | str | None:
    """``--looks``: an integer K in [1, MAX_LOOKS] or ``random``, in random mode, instead of ``--look``."""
    if text is None:
        return None
    digits = text.lstrip("0") or "0"
    if text != "random" and not (text.isdecimal() and len(digits) <= len(str(MAX_LOOKS))
                                 and 1 <= int(digits) <= MAX_LOOKS):
        raise InputError(f"must be an integer in [1, {MAX_LOOKS}] or 'random'", field="--looks", value=text)
    if args.mode != "random":
        raise InputError(f"needs --mode random (a {args.mode} render is one look); drop --looks",
                         field="--looks", value=text)
    if args.look != DEFAULTS.look:
        raise InputError("replaces --look; give one of the two", field="--looks", value=text)
    return text if text == "random" else int(digits)


def check_distractors(rate: float | None) -> float | None:
    """``--distractors``: a finite rate in [0, MAX_DISTRACTORS] per landmark, or None (the profile's)."""
    import math

    from ..synth.profiles import MAX_DISTRACTORS

    if rate is not None and not (math.isfinite(rate) and 0 <= rate <= MAX_DISTRACTORS):
        raise InputError(
            f"must lie in [0, {MAX_DISTRACTORS:g}] (look-alikes per landmark)",
            field="--distractors",
            value=rate,
        )
    return rate


def check_backgrounds(folder: Path | None) -> Path | None:
    """``--backgrounds``: an existing folder (its photos are checked when the scene is built)."""
    if folder is not None and not folder.is_dir():
        what = "does not exist" if not folder.exists() else "is not a folder"
        raise InputError(
            f"{what}; give a folder of wall and floor photos", field="--backgrounds", value=str(folder)
        )
    return folder


def _run(args: argparse.Namespace) -> int:
    from workbench.core.camera import load_camera
    from workbench.core.site import load_site

    from ..synth import render_calibration, render_dataset

    check_numbers(args)
    if args.mode == "calibration-board":
        return run_board(args)
    formats = parse_formats(args.formats)
    path = _path_options(args)
    distances = parse_distances(args.distances) if args.mode == "calibration" else []
    look = check_look(args.look)
    site, camera = load_site(args.site), load_camera(args.camera)
    progress = not args.no_progress
    looks = check_looks(args.looks, args)
    common = {
        "look": look,
        **({"looks": looks} if looks is not None else {}),
        "distractors": args.distractors,
        "backgrounds": check_backgrounds(args.backgrounds),
        "formats": formats,
        "progress": progress,
        "site_seed": args.site_seed,
        "clutter": args.clutter,
        "image_mode": args.link,
        "overwrite": args.overwrite,
    }
    settings = SynthSettings(
        n_images=args.images if args.mode != "calibration" else None,
        seed=args.seed,
        mode=args.mode,
        profile=args.profile or ("clean" if args.mode == "calibration" else "robot"),
        val_fraction=args.val_fraction,
        min_visible=args.min_visible,
        fps=args.fps,
        speed=args.speed,
        distances_in=distances or SynthSettings.distances_in,
        height=args.height,
        **path,
        **common,
    )
    render = render_calibration if args.mode == "calibration" else render_dataset
    result = render(site, camera, args.out, settings)
    for line in summary(result):
        print(line)
    return 0


def _path_options(args: argparse.Namespace) -> dict:
    """``--odometry-noise``, ``--kidnap`` and ``--kidnap-at`` as render_dataset's arguments (path mode),
    checked against the walk that ``--images`` and ``--fps`` make."""
    from ..synth.odometry import OdometryNoise

    given = [f for f, v in (("--kidnap", args.kidnap), ("--kidnap-at", args.kidnap_at)) if v]
    if args.mode != "path":
        if given or args.odometry_noise is not None:
            flag = given[0] if given else "--odometry-noise"
            raise InputError("goes with --mode path only", field=flag, show_value=False)
        return {}
    n, fps = args.images, args.fps
    times: tuple[float, ...] = ()
    if args.kidnap_at:
        try:
            times = tuple(float(t) for t in args.kidnap_at.split(","))
        except ValueError:
            raise InputError("must be a comma-separated list of seconds", field="--kidnap-at",
                             value=args.kidnap_at) from None
        # the frame a time falls on, as render_dataset rounds it; a time past the walk (1e308 s, inf,
        # nan) is refused before it is rounded
        if not all(abs(t * fps) <= n and 1 <= round(t * fps) <= n - 1 for t in times):
            raise InputError(
                f"must lie inside the walk, after the first frame: {1 / fps:g} to {(n - 1) / fps:g} s at "
                f"--fps {fps:g} and --images {n}",
                field="--kidnap-at", value=args.kidnap_at,
            )
    most = max(0, (n - 1) // MIN_KIDNAP_GAP)
    if not 0 <= args.kidnap <= most:
        raise InputError(
            f"must be an integer in [0, {most}]: {MIN_KIDNAP_GAP} frames or more between kidnaps in a "
            f"walk of {n} frames",
            field="--kidnap", value=args.kidnap,
        )
    noise = OdometryNoise() if args.odometry_noise is None else OdometryNoise.parse(args.odometry_noise)
    return {"odometry_noise": noise, "kidnap": args.kidnap, "kidnap_at": times}


def summary(result) -> list[str]:
    """What ``lwb synth`` prints: counts per split and class, where everything went."""
    ds = result.dataset
    per_class = Counter(o.class_name for im in ds for o in im.objects)
    splits = ", ".join(f"{s} {len(ds.subset(s))}" for s in ds.splits) or "none"
    lines = [
        f"rendered {result.n_images} images with {result.n_objects} landmark boxes to {result.out} "
        f"(splits: {splits})",
        "  per class: " + (", ".join(f"{c} {per_class[c]}" for c in ds.classes) or "-"),
    ]
    if result.manifest is not None and result.manifest.is_file():
        import json

        m = json.loads(result.manifest.read_text())
        d = m.get("distractors", {})
        looks = m.get("looks_summary")
        what = f"{looks['count']} randomized looks" if looks else f"look {m.get('look')!r}"
        lines.append(
            f"  {what}; {d.get('placed', 0)} look-alike distractors placed, "
            f"{d.get('boxes', 0)} seen (not annotated; listed in groundtruth.jsonl)"
        )
    empty = sum(1 for im in ds if not im.objects)
    if empty:
        lines.append(f"  {empty} images show no landmark above the visibility threshold (kept as negatives)")
    for fmt, path in result.dataset_paths.items():
        lines.append(f"  {fmt}: {path}")
    lines.append(f"  poses: {result.poses_csv}; ground truth: {result.groundtruth}")
    if (result.out / "odometry.csv").is_file():
        lines.append(f"  odometry: {result.out / 'odometry.csv'}")
    if result.calibration_csv is not None:
        lines.append(f"  calibration distances: {result.calibration_csv}")
    if result.skipped:
        lines.append(
            f"  {len(result.skipped)} captures skipped (see manifest.json), e.g. {result.skipped[0]}"
        )
    return lines
