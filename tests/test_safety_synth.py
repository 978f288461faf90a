"""Hostile numbers to ``lwb synth`` (random, path, calibration and calibration-board modes): one line
naming the option and the value, exit 2, nothing written, and never a traceback, a hang or an
allocation sized by the number. The property tests feed random finite and non-finite numbers into
the parser and the checks (not into renders) and hold what they accept to the renderer's own rules.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.core.errors import InputError
from workbench.datasets.cli.synth import _path_options, check_numbers, parse_distances
from workbench.datasets.synth.odometry import OdometryNoise, kidnap_frames
from workbench.datasets.synth_limits import (
    FPS_RANGE,
    MAX_CLUTTER,
    MAX_DISTANCE_IN,
    MAX_DISTANCES,
    MAX_IMAGES,
    MAX_SEED,
    MAX_WALK,
    MIN_STEP,
    SPEED_RANGE,
)

HUGE = str(10**400)  # more digits than a float holds

# (mode, extra arguments, needles of the one error line)
CASES = [
    # seeds: numpy refuses negatives; a huge one made an image name too long for the file system
    ("random", ["--images", "2", "--seed=-1"], ["--seed", "-1", "4294967295"]),
    ("random", ["--images", "2", "--seed", str(2**32)], ["--seed", "4294967296"]),
    ("random", ["--images", "2", "--seed", HUGE], ["--seed", "an integer of"]),
    ("random", ["--images", "2", "--site-seed=-1"], ["--site-seed", "-1"]),
    ("path", ["--images", "5", "--seed=-1"], ["--seed", "-1"]),
    ("calibration", ["--seed=-1"], ["--seed", "-1"]),
    # how many images
    ("path", ["--images", "1000000000"], ["--images", "1000000000", str(MAX_IMAGES)]),
    ("random", ["--images", "100001"], ["--images", "100001"]),
    ("random", ["--images", "0"], ["--images", "Got 0"]),
    ("random", ["--images=-5"], ["--images", "-5"]),
    ("random", ["--images", HUGE], ["--images", "an integer of"]),
    # path mode: frame rate, speed, and the walk they make
    ("path", ["--images", "5", "--fps", "1e9"], ["--fps", "1000000000.0"]),
    ("path", ["--images", "5", "--fps", "1e-9"], ["--fps", "1e-09"]),
    ("path", ["--images", "5", "--fps", "0"], ["--fps", "0.0"]),
    ("path", ["--images", "5", "--fps", "nan"], ["--fps", "nan"]),
    ("path", ["--images", "5", "--fps", "inf"], ["--fps", "inf"]),
    ("path", ["--images", "5", "--fps=-10"], ["--fps", "-10.0"]),
    ("path", ["--images", "5", "--speed", "1e9"], ["--speed", "1000000000.0"]),
    ("path", ["--images", "5", "--speed", "0"], ["--speed", "0.0"]),
    ("path", ["--images", "5", "--speed", "nan"], ["--speed", "nan"]),
    ("path", ["--images", "5", "--speed", "inf"], ["--speed", "inf"]),
    ("path", ["--images", "5", "--speed", "1e308"], ["--speed", "1e+308"]),
    ("path", ["--images", "5", "--speed=-0.8"], ["--speed", "-0.8"]),
    ("path", ["--images", "100000", "--speed", "10", "--fps", "0.1"], ["--speed", "--fps", "1e+07 m"]),
    ("path", ["--images", "5", "--speed", "0.01", "--fps", "1000"], ["--speed", "--fps", "0.01 mm"]),
    # kidnaps: times past the walk (1e308 overflowed when rounded to a frame), counts past it
    ("path", ["--images", "20", "--kidnap-at", "1e308"], ["--kidnap-at", "'1e308'", "0.1 to 1.9 s"]),
    ("path", ["--images", "20", "--kidnap-at", "nan"], ["--kidnap-at", "'nan'"]),
    ("path", ["--images", "20", "--kidnap-at", "inf"], ["--kidnap-at", "'inf'"]),
    ("path", ["--images", "20", "--kidnap-at=-1"], ["--kidnap-at", "'-1'"]),
    ("path", ["--images", "20", "--kidnap-at", "0"], ["--kidnap-at", "'0'"]),
    ("path", ["--images", "20", "--kidnap-at", "2.0"], ["--kidnap-at", "'2.0'"]),
    ("path", ["--images", "20", "--kidnap-at", "1,1e400"], ["--kidnap-at", "'1,1e400'"]),
    ("path", ["--images", "20", "--kidnap-at", "1,,2"], ["--kidnap-at", "'1,,2'"]),
    ("path", ["--images", "20", "--kidnap", "1000000000000"], ["--kidnap", "1000000000000", "[0, 1]"]),
    ("path", ["--images", "20", "--kidnap=-1"], ["--kidnap", "-1"]),
    ("path", ["--images", "20", "--kidnap", HUGE], ["--kidnap", "an integer of"]),
    ("path", ["--images", "5", "--kidnap", "1"], ["--kidnap", "Got 1"]),
    # odometry drift
    ("path", ["--images", "5", "--odometry-noise", "nan"], ["--odometry-noise", "'nan'"]),
    ("path", ["--images", "5", "--odometry-noise", "inf"], ["--odometry-noise", "'inf'"]),
    ("path", ["--images", "5", "--odometry-noise=-0.1"], ["--odometry-noise", "'-0.1'"]),
    ("path", ["--images", "5", "--odometry-noise", "1e308"], ["--odometry-noise", "'1e308'"]),
    ("path", ["--images", "5", "--odometry-noise", "0,0,0,nan"], ["--odometry-noise", "'0,0,0,nan'"]),
    ("path", ["--images", "5", "--odometry-noise", "0,0,0,0,0"], ["--odometry-noise", "'0,0,0,0,0'"]),
    # the rest: shares, fractions, counts
    ("random", ["--images", "2", "--val-fraction", "nan"], ["--val-fraction", "nan"]),
    ("random", ["--images", "2", "--val-fraction", "1"], ["--val-fraction", "1.0"]),
    ("random", ["--images", "2", "--val-fraction=-0.1"], ["--val-fraction", "-0.1"]),
    ("random", ["--images", "2", "--min-visible", "inf"], ["--min-visible", "inf"]),
    ("random", ["--images", "2", "--min-visible", "5"], ["--min-visible", "5.0"]),
    ("random", ["--images", "2", "--clutter", "1000000000"], ["--clutter", "1000000000", str(MAX_CLUTTER)]),
    ("random", ["--images", "2", "--clutter=-1"], ["--clutter", "-1"]),
    ("random", ["--images", "2", "--distractors", "nan"], ["--distractors", "nan"]),
    ("random", ["--images", "2", "--distractors", "1e308"], ["--distractors", "1e+308"]),
    # seed:N looks: N is a seed (int() refused 5000 digits with a traceback, and a superscript two)
    ("random", ["--images", "2", "--look", "seed:" + "9" * 5000], ["--look", "5,005 characters"]),
    ("random", ["--images", "2", "--look", "seed:\u00b2"], ["--look", "'seed:\u00b2'"]),
    ("random", ["--images", "2", "--look", "seed:4294967296"], ["--look", "'seed:4294967296'"]),
    # randomized looks: a count within range, random mode only, instead of --look
    ("random", ["--images", "2", "--looks", "0"], ["--looks", "'0'"]),
    ("random", ["--images", "2", "--looks", "nan"], ["--looks", "'nan'"]),
    ("random", ["--images", "2", "--looks", "9" * 5000], ["--looks", "5,000 characters"]),
    ("random", ["--images", "2", "--looks=-3"], ["--looks", "'-3'"]),
    ("random", ["--images", "2", "--looks", "3", "--look", "evening"], ["--looks", "one of the two"]),
    ("path", ["--images", "5", "--looks", "3"], ["--looks", "needs --mode random"]),
    # calibration distances: a range of 10^300 steps was a list built in memory
    ("calibration", ["--distances", "1:1e308:1e-300"], ["--distances", "1:1e308:1e-300", "1000"]),
    ("calibration", ["--distances", "1:1000:0.001"], ["--distances", "'1:1000:0.001'"]),
    ("calibration", ["--distances", "1e308:1e308:1"], ["--distances", "'1e308:1e308:1'"]),
    ("calibration", ["--distances", "1:inf:1"], ["--distances", "'1:inf:1'"]),
    ("calibration", ["--distances", "nan"], ["--distances", "'nan'"]),
    ("calibration", ["--distances", "40,1e300"], ["--distances", "'40,1e300'"]),
    ("calibration", ["--distances", "0"], ["--distances", "'0'"]),
    # calibration-board mode
    ("calibration-board", ["--images", "2000"], ["--images", "2000", "1000"]),
    ("calibration-board", ["--images=-1"], ["--images", "-1"]),
    ("calibration-board", ["--floor-images", "1000000"], ["--floor-images", "1000000"]),
    ("calibration-board", ["--floor-images=-1"], ["--floor-images", "-1"]),
    ("calibration-board", ["--supersample", "100"], ["--supersample", "100"]),
    ("calibration-board", ["--supersample", "0"], ["--supersample", "Got 0"]),
    ("calibration-board", ["--seed=-1"], ["--seed", "-1"]),
    ("calibration-board", ["--seed", HUGE], ["--seed", "an integer of"]),
    ("calibration-board", ["--board-inner", "1000000x1000000"], ["--board-inner", "'1000000x1000000'"]),
    ("calibration-board", ["--board-square", "1e308mm"], ["--board-square", "'1e308mm'"]),
    ("calibration-board", ["--board-square", "nanmm"], ["--board-square", "'nanmm'"]),
    ("calibration-board", ["--board-square", "1e-300mm", "--supersample", "1"],
     ["--board-square", "'1e-300mm'"]),
]


def _id(case) -> str:
    mode, extra, _ = case
    return f"{mode}:{' '.join(extra)}"[:60]


@pytest.mark.parametrize(("mode", "extra", "needles"), CASES, ids=[_id(c) for c in CASES])
def test_hostile_numbers(tmp_path, guarded, mode, extra, needles):
    out = tmp_path / "out"
    site = "-" if mode == "calibration-board" else "ward"
    argv = ["synth", site, "robot-cam", out, "--mode", mode, "--no-progress", *extra]
    if mode == "calibration-board":
        argv += ["--floor-images", "0"] if "--floor-images" not in " ".join(extra) else []
    start = time.perf_counter()
    result = guarded(argv, inputs=[], outputs=[out])
    result.expect_error(2, *needles)
    assert not out.exists()
    assert time.perf_counter() - start < 30, "a refusal must come before the work"


_BIG_SITE = """name: big
units: m
floor: {{width: {w}, depth: {d}, wall_height: 2.8}}
walls:
  - {{points: [[10, 0], [10, 0.9]], thickness: 0.12}}
landmarks:
  - {{class: fridge, x: 3.0, y: 0.5, z: 0, width: 0.7, depth: 0.7, height: 1.8, yaw: 0}}
"""


@pytest.mark.parametrize(("w", "d", "needle"), [(3000, 3000, "3000 x 3000 m"), (400, 1, "400 x 1 m"),
                                                (80, 80, "80 x 80 m")])
@pytest.mark.parametrize("mode", ["random", "path", "calibration"])
def test_a_floor_too_large_to_render_is_refused(tmp_path, guarded, w, d, needle, mode):
    """A 3 km floor was one texture of 300,000 x 300,000 texels: a MemoryError of 1006 GiB."""
    site = tmp_path / "big.yaml"
    site.write_text(_BIG_SITE.format(w=w, d=d))
    out = tmp_path / "out"
    extra = ["--distances", "40"] if mode == "calibration" else ["--images", "2"]
    result = guarded(["synth", site, "robot-cam", out, "--mode", mode, "--no-progress", *extra],
                     inputs=[site], outputs=[out])
    result.expect_error(2, "big.yaml", "floor", needle, "300 m a side", "5000 m2")
    assert not out.exists()


_BIG_CAMERA = """name: big
units: m
image_size: [8000, 6000]
fx: 6000.0
fy: 6000.0
cx: 3999.5
cy: 2999.5
distortion: [-0.02, 0.005, 0.0, 0.0, 0.0]
mount_height: 1.2
pitch: -0.4
"""


@pytest.mark.parametrize(
    ("size", "supersample", "hint"),
    [((8000, 6000), "4", "use --supersample 1."), ((8000, 6000), "8", "use --supersample 1."),
     ((2000, 1500), "8", "use --supersample 4 or less")],
)
def test_board_rays_past_memory_are_refused(tmp_path, guarded, size, supersample, hint):
    """A 48 MP camera at 4 x 4 sub-pixels held 768 million rays: 24 GB before the first photo."""
    camera = tmp_path / "big.yaml"
    w, h = size
    camera.write_text(_BIG_CAMERA.replace("[8000, 6000]", f"[{w}, {h}]").replace("3999.5", f"{w / 2 - 0.5}")
                      .replace("2999.5", f"{h / 2 - 0.5}"))
    out = tmp_path / "out"
    argv = ["synth", "-", camera, out, "--mode", "calibration-board", "--images", "1", "--floor-images", "0",
            "--supersample", supersample, "--no-progress"]
    result = guarded(argv, inputs=[camera], outputs=[out])
    result.expect_error(2, "big.yaml", "--supersample", f"{w}x{h}", "million rays", hint,
                        f"Got {supersample} instead")
    assert not out.exists()


def test_a_board_no_view_shows_is_refused_in_bounded_time(tmp_path, guarded):
    """1 mm squares: every random pose puts the board nearer than the lens allows; the search stops
    after a bounded number of tries instead of 400 per view asked for."""
    out = tmp_path / "out"
    argv = ["synth", "-", "robot-cam", out, "--mode", "calibration-board", "--images", "1000",
            "--floor-images", "0", "--supersample", "1", "--board-square", "1mm", "--no-progress"]
    start = time.perf_counter()
    result = guarded(argv, inputs=[], outputs=[out])
    result.expect_error(2, "found only 0 of 1000 views", "9x6 board of 1 mm squares", "--board-square")
    assert time.perf_counter() - start < 30
    assert not out.exists()


# ---- the library's own checks: the same bounds for callers from Python --------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"seed": -1}, r"seed must be an integer in \[0, 4294967295\]\. Got -1 instead"),
        ({"seed": 2**32}, r"seed must be an integer in \[0, 4294967295\]"),
        ({"site_seed": -1}, r"site_seed must be an integer in \[0, 4294967295\]"),
        ({"n_images": 10**9}, r"n_images must be a positive integer, at most 100000\. Got 1000000000"),
        ({"mode": "path", "fps": 1e-9}, r"fps must lie in \[0\.1, 1000\] frames per second\. Got 1e-09"),
        ({"mode": "path", "fps": math.nan}, r"fps must lie in .* Got nan instead"),
        ({"mode": "path", "speed": 1e9}, r"speed must lie in \[0\.01, 10\] m/s\. Got 1000000000\.0"),
        ({"mode": "path", "speed": math.inf}, r"speed must lie in"),
        ({"mode": "path", "speed": 0.01, "fps": 1000.0}, r"speed / fps must be at least 0\.0001 m"),
        ({"mode": "path", "n_images": 100000, "speed": 10.0, "fps": 0.1}, r"walk at most 10000 m"),
        ({"mode": "path", "kidnap_at": (1e308,)}, r"kidnap_at must lie inside the walk"),
        ({"clutter": 10**9}, r"clutter must be an integer in \[0, 100\]\. Got 1000000000"),
    ],
)
def test_render_dataset_refuses_before_writing(tmp_path, kwargs, match):
    from workbench.core.config import ConfigError
    from workbench.datasets.synth import SynthSettings, render_dataset

    out = tmp_path / "out"
    args = {"n_images": 5, "seed": 0, "formats": (), "progress": False, **kwargs}
    with pytest.raises(ConfigError, match=match):
        render_dataset("ward", "robot-cam", out, SynthSettings(**args))
    assert not out.exists()


@pytest.mark.parametrize("name", ["seed:" + "9" * 5000, "seed:\u00b2", f"seed:{2**32}"])
def test_get_look_refuses_seeds_out_of_range(name):
    from workbench.core.config import ConfigError
    from workbench.datasets.synth import get_look

    with pytest.raises(ConfigError, match=r"look must be a name, seed:N or rand:N with N a non-negative"):
        get_look(name)
    assert get_look(f"seed:{MAX_SEED}").name == f"seed:{MAX_SEED}"
    assert get_look("seed:0007").name == "seed:7"


def test_render_calibration_refuses_far_and_many_distances(tmp_path):
    from workbench.core.config import ConfigError
    from workbench.datasets.synth import SynthSettings, render_calibration

    for distances in ([1e300], [math.inf], list(range(1, 2000))):
        with pytest.raises(ConfigError, match=r"distances_in must be a non-empty list of at most 1000"):
            render_calibration(
                "ward",
                "robot-cam",
                tmp_path / "out",
                SynthSettings(distances_in=distances, progress=False),
            )
    with pytest.raises(ConfigError, match=r"seed must be an integer in \[0, 4294967295\]"):
        render_calibration("ward", "robot-cam", tmp_path / "out", SynthSettings(seed=-3, progress=False))
    assert not (tmp_path / "out").exists()


def test_render_board_set_refuses_a_negative_seed(tmp_path):
    from workbench.core.camera import load_camera
    from workbench.core.config import ConfigError
    from workbench.datasets.synth.board import BoardSetSettings, render_board_set

    with pytest.raises(ConfigError, match=r"seed must be an integer in \[0, 4294967295\]\. Got -1"):
        settings = BoardSetSettings(n_views=1, n_floor=0, seed=-1)
        render_board_set(load_camera("robot-cam"), tmp_path / "out", settings)
    assert not (tmp_path / "out").exists()


# ---- properties: random numbers through the parser and the checks --------------------------------

_NASTY = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, 5e-324, 1e-300, -1.0]
floats = st.one_of(st.sampled_from(_NASTY), st.floats(allow_nan=True, allow_infinity=True),
                   st.floats(-1e4, 1e4))
ints = st.one_of(st.sampled_from([0, 1, -1, 2**32 - 1, 2**32, 2**63, -(2**63), 10**30, 10**400]),
                 st.integers(-(10**6), 10**6))


def _parse(*extra: str):
    from workbench.app.cli import build_parser

    return build_parser().parse_args(["synth", "ward", "robot-cam", "OUT", *extra])


def _number(value) -> str:
    return repr(value) if isinstance(value, float) else str(value)


# option -> (value strategy, mode, range the accepted values must lie in)
_OPTIONS = {
    "--seed": (ints, "random", (0, MAX_SEED)),
    "--site-seed": (ints, "random", (0, MAX_SEED)),
    "--images": (ints, "path", (1, MAX_IMAGES)),
    "--clutter": (ints, "random", (0, MAX_CLUTTER)),
    "--floor-images": (ints, "calibration-board", (0, 100)),
    "--supersample": (ints, "calibration-board", (1, 8)),
    "--fps": (floats, "path", FPS_RANGE),
    "--speed": (floats, "path", SPEED_RANGE),
    "--val-fraction": (floats, "random", (0, 1)),
    "--min-visible": (floats, "random", (0, 1)),
    "--distractors": (floats, "random", (0, 5)),
}


@settings(max_examples=60, deadline=2000, derandomize=True)
@given(data=st.data(), option=st.sampled_from(sorted(_OPTIONS)))
def test_each_number_is_refused_or_in_range(data, option):
    """One option at a time, any number: check_numbers raises InputError naming that option, or the
    number lies in its range (so that no loop or allocation is sized by a wild one)."""
    strategy, mode, (lo, hi) = _OPTIONS[option]
    inside = st.integers(int(lo), int(hi)) if strategy is ints else st.floats(lo, hi)
    value = data.draw(st.one_of(strategy, inside))  # the edges and inside too: accepted ones are checked
    images = [] if option == "--images" else ["--images", "3"]
    args = _parse("--mode", mode, *images, f"{option}={_number(value)}")
    try:
        check_numbers(args)
    except InputError as e:
        walk = ("--speed / --fps", "(--images - 1)")  # the step and the walk name the options they join
        named = str(e).startswith(f"{option}: ") or (option in ("--images", "--fps", "--speed")
                                                     and str(e).startswith(walk))
        assert named, str(e)
        assert len(str(e)) < 600
        return
    assert lo <= value <= hi and (option != "--val-fraction" or value < 1)


@settings(max_examples=60, deadline=2000, derandomize=True)
@given(images=st.one_of(ints, st.integers(1, MAX_IMAGES)), fps=floats, speed=floats)
def test_the_walk_is_refused_or_bounded(images, fps, speed):
    """--images, --fps and --speed together: accepted only where the library accepts them too, with a
    step of at least MIN_STEP and a walk of at most MAX_WALK metres (what the route planner walks)."""
    from workbench.core.config import ConfigError
    from workbench.datasets.synth.settings import check_path_numbers

    args = _parse("--mode", "path", f"--images={images}", f"--fps={fps!r}", f"--speed={speed!r}")
    try:
        check_numbers(args)
    except InputError as e:
        assert str(e).startswith(("--images: ", "--fps: ", "--speed: ", "--speed / --fps", "(--images - 1)"))
        if 1 <= images <= MAX_IMAGES:  # the library refuses the same walks
            with pytest.raises(ConfigError):
                check_path_numbers(images, fps, speed)
        return
    check_path_numbers(images, fps, speed)
    assert speed / fps >= MIN_STEP and (images - 1) * speed / fps <= MAX_WALK


@settings(max_examples=60, deadline=2000, derandomize=True)
@given(
    images=st.one_of(st.integers(1, 200), st.sampled_from([1, 2, 11, MAX_IMAGES])),
    fps=st.one_of(st.sampled_from([0.1, 1.0, 10.0, 1000.0]), st.floats(0.1, 1000.0)),
    times=st.lists(floats, min_size=1, max_size=4),
    count=ints,
)
def test_kidnaps_are_refused_or_inside_the_walk(images, fps, times, count):
    """--kidnap-at and --kidnap: refused with one line, or accepted by kidnap_frames too, each kidnap
    on a frame of the walk after the first."""
    text = ",".join(repr(float(t)) for t in times)
    speed = "0.01" if (images - 1) * 0.8 / fps > MAX_WALK else "0.8"
    for extra in ([f"--kidnap-at={text}"], [f"--kidnap={count}"]):
        args = _parse("--mode", "path", f"--images={images}", f"--fps={fps!r}", f"--speed={speed}", *extra)
        try:
            options = _path_options(args)
        except InputError as e:
            assert str(e).startswith(("--kidnap-at: ", "--kidnap: ")), str(e)
            continue
        frames = kidnap_frames(images, fps, np.random.default_rng(0), count=options["kidnap"],
                               times=options["kidnap_at"])
        assert all(1 <= f <= images - 1 for f in frames)
        assert len(frames) <= max(len(times), count if extra[0].startswith("--kidnap=") else 0)


@settings(max_examples=60, deadline=2000, derandomize=True)
@given(values=st.lists(floats, min_size=1, max_size=4), colon=st.booleans())
def test_odometry_noise_is_refused_or_valid(values, colon):
    text = ":".join(map(repr, values)) if colon else ",".join(map(repr, values))
    try:
        noise = OdometryNoise.parse(text)
    except InputError as e:
        assert str(e).startswith("--odometry-noise: ")
        return
    assert all(0 <= v <= 1 for v in (noise.rot_rot, noise.rot_trans, noise.trans_trans, noise.trans_rot))


@settings(max_examples=60, deadline=2000, derandomize=True)
@given(start=floats, stop=floats, step=floats, form=st.sampled_from(["range", "list"]))
def test_distances_are_refused_or_bounded(start, stop, step, form):
    """--distances: a range of any size or a list of any numbers is refused in one line, or gives at
    most MAX_DISTANCES distances in (0, MAX_DISTANCE_IN] inches (the list is never built first)."""
    text = f"{start!r}:{stop!r}:{step!r}" if form == "range" else f"{start!r},{stop!r},{step!r}"
    try:
        values = parse_distances(text)
    except InputError as e:
        assert str(e).startswith("--distances: ")
        return
    assert 0 < len(values) <= MAX_DISTANCES and all(0 < v <= MAX_DISTANCE_IN for v in values)


def test_the_help_states_the_ranges(capsys):
    from workbench.app.cli import main

    with pytest.raises(SystemExit):
        main(["synth", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for needle in (f"1 to {MAX_IMAGES}", f"0 to {MAX_SEED}", "0.1 to 1000", "0.01 to 10",
                   f"at most {MAX_WALK:g} m", f"0 to {MAX_CLUTTER}", "in [0, 1)", "0 to 100", "1 to 8"):
        assert needle in text, needle
