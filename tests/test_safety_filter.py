"""Safety suite, the particle filter: hostile settings, motions, time gaps, priors and boxes.

What is asserted: every MCLSettings field refuses NaN, inf and values out of its range with one
scikit-learn-like line (and ``lwb track --param`` prints it as one error line); no input makes the filter
allocate without bound (dense histograms sized by the cloud's spread took GB to TiB), run for long, or
report NaN poses; odometry glitches and boxes that are no detection are skipped and counted
(``skipped_motion_``, ``dropped_boxes_``), and a confident estimate that the boxes disagree with does not
stay ``tracking``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from workbench.core.camera import Pose, load_camera
from workbench.core.detection import DetectedBox, Detections
from workbench.core.errors import ConfigError
from workbench.core.site import load_site
from workbench.localize.ranging.projective import whole_boxes
from workbench.localize.tracking.measurement import (
    MAX_GRID_CELLS,
    BoxLikelihood,
    LikelihoodSettings,
    check_grid_size,
)
from workbench.localize.tracking.particle_filter import MonteCarloLocalizer
from workbench.localize.tracking.sampling import dominant_mode, kld_count, sample_odometry
from workbench.localize.tracking.settings import MCLSettings

SITE, CAMERA = load_site("clinic"), load_camera("robot-cam")
FPS = 30.0
STEP_SECONDS = 1.0  # the most one filter step may take on any input (a normal one takes ~20 ms)
PEAK_BYTES = 200e6  # the most one step may allocate on any input (tracemalloc's peak)


def truth_boxes(pose: Pose) -> Detections:
    return Detections.from_boxes(
        DetectedBox(lm.class_name, b, 1.0, None) for lm, b in whole_boxes(SITE, CAMERA, pose)
    )


def named(boxes, scores, names) -> Detections:
    names = tuple(names)
    return Detections(np.asarray(boxes, float).reshape(-1, 4), np.asarray(scores, float),
                      np.zeros(len(names), np.int64), names)


START = Pose(7.5, 7.0, 0.0)


def walk(n: int, start: Pose = START, step: float = 0.04) -> list[Pose]:
    return [Pose(start.x + step * k, start.y, start.theta) for k in range(n)]


def fixed(seed: int = 1, **change) -> tuple[MonteCarloLocalizer, list[Pose]]:
    """A localizer that has its fix on the clinic's corridor after 30 frames of ideal boxes."""
    loc = MonteCarloLocalizer(SITE, CAMERA, MCLSettings(seed=seed, **change))
    poses = walk(30)
    for k, p in enumerate(poses):
        state = loc.step(k / FPS, truth_boxes(p), Pose(0.04, 0.0, 0.0) if k else None)
    assert state.status == "tracking"
    return loc, poses


def err(state, pose: Pose) -> float:
    return math.hypot(state.x - pose.x, state.y - pose.y)


# --- lwb track --param: one line per bad setting ---------------------------------------------------


@pytest.fixture
def detections(tmp_path) -> Path:
    lines = [json.dumps({"frame": i, "detections": [
        {"class_name": lm.class_name, "box": list(b.to_array())}
        for lm, b in whole_boxes(SITE, CAMERA, Pose(7.0 + 0.05 * i, 7.0, 0.0))]}) for i in range(3)]
    path = tmp_path / "d.jsonl"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(
    "param, needles",
    [
        ("seed=-1", ("seed must be an integer in [0, 4294967295]", "-1")),
        ("n_particles=1000000000", ("n_particles must be an integer in [10, 100000]", "1000000000")),
        ("max_particles=1000000000", ("max_particles must be an integer", "1000000000")),
        ("grid_cell=1e-5", ("grid_cell must be a finite number in [0.02, 5]", "1e-05")),
        ("grid_cell=0.02", ("grid_cell must be at least 0.0205 m on this site", "1,050,000 cells")),
        ("motion_noise=[.nan, 0, 0, 0]", ("motion_noise must be four finite numbers", "nan")),
        ("diffusion=[.inf, 0]", ("diffusion must be two finite numbers", "inf")),
        ("velocity_noise=[0.5, .nan]", ("velocity_noise must be two finite numbers", "nan")),
        ("box_sigma_px=.inf", ("box_sigma_px must be a finite number in (0, 100]", "inf")),
        ("resample_ess=1e-300", ("resample_ess must be a finite number in [0.1, 1]", "1e-300")),
        ("lost_spread=.nan", ("lost_spread must be a finite number", "nan")),
        ("max_boxes=0", ("max_boxes must be an integer in [1, 1000]", "0")),
        ("max_speed=1e308", ("max_speed must be a finite number in (0, 100]", "1e+308")),
        ("kld_bin=3", ("kld_bin must be two finite numbers", "3")),
    ],
)
def test_a_bad_filter_setting_is_one_line(tmp_path, detections, guarded, param, needles):
    out = tmp_path / "out"
    r = guarded(["track", "clinic", "robot-cam", "--detections", detections, "--out", out, "--param", param],
                inputs=[detections], outputs=[out])
    r.expect_error(2, *needles)
    assert not out.exists()


def test_a_negative_seed_option_is_one_line(tmp_path, detections, guarded):
    out = tmp_path / "out"
    guarded(["track", "clinic", "robot-cam", "--detections", detections, "--out", out, "--seed", "-1"],
            inputs=[detections], outputs=[out]).expect_error(2, "seed must be an integer", "-1")


@pytest.mark.parametrize(
    "prior, needles",
    [
        ("100000,7,0,1", ("prior must lie within the site's bounds", "100000")),
        ("8,7,0,1e15", ("sigma must be two positive numbers", "1000000000000000.0")),
        ("8,7,0,10000", ("sigma must be two positive numbers", "10000")),
    ],
)
def test_a_prior_far_away_or_too_wide_is_one_line(tmp_path, detections, guarded, prior, needles):
    out = tmp_path / "out"
    r = guarded(["track", "clinic", "robot-cam", "--detections", detections, "--out", out, "--prior", prior],
                inputs=[detections], outputs=[out])
    r.expect_error(2, *needles)


# --- unit level: the filter's own refusals and counts ----------------------------------------------


@pytest.mark.parametrize("seconds", [3600.0, 86400.0])
def test_a_time_gap_without_odometry_restarts_the_search_in_bounded_memory(seconds):
    loc, poses = fixed()
    tracemalloc.start()
    state = loc.step(30 / FPS + seconds, truth_boxes(poses[-1]))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < PEAK_BYTES
    assert state.restarted and loc.restarts_ == 1 and state.status in ("lost", "tracking")
    assert np.isfinite([state.x, state.y, state.heading]).all()


def test_a_time_gap_with_odometry_is_predicted_across_once():
    loc, _ = fixed()
    tracemalloc.start()
    state = loc.step(30 / FPS + 86400.0, truth_boxes(walk(30)[-1]), Pose(0.0, 0.0, 0.0))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < PEAK_BYTES and not state.restarted and loc.restarts_ == 0
    assert np.isfinite([state.x, state.y]).all()


@pytest.mark.parametrize(
    "motion",
    [(1000.0, 0.0, 0.0), (1e4, 0.0, 0.0), (1e6, 0.0, 0.0), (1e154, 0.0, 0.0), (math.nan, 0.0, 0.0),
     (0.0, math.inf, 0.0), (0.0, 0.0, math.nan), (-1e308, 1e308, 0.0)],
    ids=["1km", "10km", "1e6m", "1e154", "nan", "inf", "nan-turn", "1e308"],
)
def test_an_odometry_glitch_is_skipped_counted_and_flagged(motion):
    loc, poses = fixed()
    state = loc.step(30 / FPS, truth_boxes(poses[-1]), Pose(*motion))
    assert state.motion_skipped and loc.skipped_motion_ == 1
    assert np.isfinite(loc.particles_).all() and np.isfinite(loc.weights_).all()
    assert state.status == "tracking" and err(state, poses[-1]) < 0.3


def test_one_1000_m_odometry_glitch_does_not_leave_tracking_far_off():
    loc, _ = fixed()
    later = walk(30, Pose(7.5 + 0.04 * 30, 7.0, 0.0))
    states = []
    for k, p in enumerate(later, start=30):
        odo = Pose(1000.0, 0.0, 0.0) if k == 31 else Pose(0.04, 0.0, 0.0)
        states.append(loc.step(k / FPS, truth_boxes(p), odo))
    assert loc.skipped_motion_ == 1 and sum(s.motion_skipped for s in states) == 1
    assert all(err(s, p) < 0.3 for s, p in zip(states, later) if s.status == "tracking")
    assert states[-1].status == "tracking"


def test_sample_odometry_refuses_what_would_overflow():
    X = np.zeros((3, 3))
    with pytest.raises(ValueError, match="odometry must be three finite numbers"):
        sample_odometry(X, (1e154, 0.0, 0.0), (0.1, 0.05, 0.1, 0.05), np.random.default_rng(0))
    with pytest.raises(ValueError, match="odometry must be three finite numbers"):
        sample_odometry(X, (0.1, math.nan, 0.0), (0.1, 0.05, 0.1, 0.05), np.random.default_rng(0))


@pytest.mark.parametrize(
    "box",
    [[1e300, 1e300, 1e301, 1e301], [math.nan, 10, 50, 80], [10, 10, math.inf, 80], [50, 10, 40, 80],
     [10, 10, 10, 80], [-1e5, -1e5, -9e4, -9e4]],
    ids=["1e300", "nan", "inf", "inverted", "zero-width", "far-off"],
)
def test_a_box_that_is_no_detection_is_left_out_and_counted(box):
    loc, poses = fixed()
    d = truth_boxes(poses[-1])
    hostile = named(np.vstack([d.boxes, [box]]), np.append(d.scores, 1.0), [*d.class_names, d.class_names[0]])
    states = [loc.step((30 + k) / FPS, hostile, Pose(0.0, 0.0, 0.0)) for k in range(5)]
    assert loc.rejected_boxes_ == loc.dropped_boxes_ == 5 and all(s.dropped_boxes == 1 for s in states)
    assert all(s.n_detections == len(d) for s in states)
    assert all(np.isfinite([s.x, s.y, s.heading]).all() for s in states)
    assert states[-1].status == "tracking" and err(states[-1], poses[-1]) < 0.3


def test_boxes_beyond_max_boxes_are_capped_by_score():
    model = BoxLikelihood(SITE, CAMERA, LikelihoodSettings(max_boxes=40))
    x = np.arange(200.0)
    boxes = np.column_stack([x, x, x + 40, x + 80])
    scores = np.random.default_rng(0).permutation(200) / 200
    frame = model.frame(named(boxes, scores, ["bed"] * 200))
    assert len(frame) == 40 and frame.capped == 160 and frame.rejected == 0
    assert sorted(frame.order.tolist()) == frame.order.tolist()  # the input's order
    assert set(frame.order.tolist()) == set(np.argsort(-scores)[:40].tolist())
    nan_scores = model.frame(named(boxes[:50], np.full(50, math.nan), ["bed"] * 50))
    assert len(nan_scores) == 40 and nan_scores.capped == 10


def test_200_boxes_of_one_class_take_bounded_time_and_memory():
    loc = MonteCarloLocalizer(SITE, CAMERA, MCLSettings(max_particles=5000, associate=False))
    rng = np.random.default_rng(1)
    x, y = rng.uniform(0, 600, 200), rng.uniform(0, 400, 200)
    d = named(np.column_stack([x, y, x + 40, y + 80]), rng.random(200), ["bed"] * 200)
    tracemalloc.start()
    t0 = time.perf_counter()
    state = loc.step(0.0, d)
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert seconds < STEP_SECONDS and peak < PEAK_BYTES
    assert state.dropped_boxes == 160 and loc.dropped_boxes_ == 160 and state.n_detections == 40


def test_a_frame_without_any_finite_likelihood_is_no_information(monkeypatch):
    loc, poses = fixed()
    before = loc.particles_.copy()
    monkeypatch.setattr(loc.model_, "log_likelihood", lambda X, frame: np.full(len(X), math.nan))
    state = loc.step(30 / FPS, truth_boxes(poses[-1]), Pose(0.0, 0.0, 0.0))
    assert loc.uninformative_frames_ == 1 and np.isfinite(loc.weights_).all()
    assert np.isfinite([state.x, state.y]).all() and err(state, poses[-1]) < 0.3
    assert len(loc.particles_) == len(before)


def test_boxes_that_disagree_with_the_estimate_end_tracking():
    """Frames whose boxes the confident estimate explains fewer than half of (the corridor's far end
    looks like its near end: 3 of its 10 boxes are explained): after lost_after of them, no fix."""
    loc, _ = fixed(lost_after=5)
    there = Pose(25.0, 7.2, math.pi)  # the corridor's east end, facing west: the camera was carried there
    far = truth_boxes(there)
    assert len(far) >= 2
    states = [loc.step((30 + k) / FPS, far, Pose(0.0, 0.0, 0.0)) for k in range(12)]
    statuses = [s.status for s in states]
    # the confident cloud 16 m off stayed "tracking" until augmented MCL had moved it (lost_after=30 and
    # more); with lost_after=5 the fix ends after five frames, and a new one is made where the boxes say
    assert "lost" in statuses[:5] and err(states[0], there) > 10
    assert statuses[-1] == "tracking" and err(states[-1], there) < 0.3


def test_a_floor_of_3_km_is_refused_before_its_grid_is_built():
    with pytest.raises(ConfigError, match=r"grid_cell must be at least 3 m on this site"):
        check_grid_size(30_000, 30_000, 35, 0.1, (3000.0, 3000.0))
    check_grid_size(1000, 1000, 35, 0.1, (100.0, 100.0))  # a million cells is the limit
    with pytest.raises(ConfigError, match="cell-landmark pairs"):
        check_grid_size(1000, 1000, 10_000, 0.1, (100.0, 100.0))
    assert MAX_GRID_CELLS == 1_000_000


@pytest.mark.parametrize("sigma", [1e4, 1e15, 1e300])
def test_mode_and_kld_count_of_a_scattered_cloud_are_bounded(sigma):
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.normal(0, sigma, 5000), rng.normal(0, sigma, 5000), rng.uniform(-3, 3, 5000)])
    tracemalloc.start()
    with np.errstate(over="ignore"):
        mode = dominant_mode(X, np.full(5000, 1 / 5000), 0.5, 2.0)
    n = kld_count(X, (0.25, math.radians(10)), 0.05, 2.33, 300, 5000)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20e6 and 0 < mode.weight <= 1 and n == 5000


# --- properties: random numbers into every numeric setting, random inputs into a few steps ---------

HOSTILE = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0, 0.0, -1, 10**30, 2**63, 1e-300]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**20), max_value=10**20),
)
FIELDS = {f.name: f for f in dataclasses.fields(MCLSettings)}
NUMERIC = [n for n, f in FIELDS.items() if f.type in ("int", "float")]
TUPLES = [n for n, f in FIELDS.items() if f.type.startswith("tuple")]


def _assert_refused_or_valid(change: dict) -> None:
    try:
        made = dataclasses.replace(MCLSettings(), **change)
    except ConfigError as exc:
        name = next(iter(change))
        text = str(exc)
        assert re.search(r" must .*\. Got .* instead\.$", text), text
        assert len(text) < 400 and "\n" not in text
        assert name in text or "min_particles" in text or "alpha_slow" in text or "fix_weight" in text \
            or "min_fix_boxes" in text
        return
    for name, v in change.items():
        values = v if isinstance(v, tuple) else (v,)
        assert all(math.isfinite(float(x)) for x in values), (name, v)
    made.check()


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(NUMERIC), value=HOSTILE)
def test_property_a_numeric_setting_is_refused_cleanly_or_valid(name, value):
    if FIELDS[name].type == "float" and isinstance(value, int):
        value = float(value) if abs(value) < 1e300 else value
    _assert_refused_or_valid({name: value})


@settings(max_examples=40, deadline=None, derandomize=True)
@given(name=st.sampled_from(TUPLES), values=st.lists(HOSTILE, min_size=1, max_size=5))
def test_property_a_tuple_setting_is_refused_cleanly_or_valid(name, values):
    _assert_refused_or_valid({name: tuple(values)})


COORD = st.one_of(
    st.floats(min_value=-50, max_value=700),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e308]),
)
BOX = st.tuples(COORD, COORD, COORD, COORD, st.one_of(st.floats(0, 1), st.just(math.nan)),
                st.sampled_from(SITE.classes))
MOTION = st.one_of(
    st.none(),
    st.tuples(*[st.one_of(st.floats(-0.2, 0.2), st.sampled_from([math.nan, math.inf, 1e154, -1e308, 1000.0]))
                for _ in range(3)]),
)
GAP = st.one_of(st.floats(0, 0.2), st.sampled_from([0.0, 1e-9, 30.0, 3600.0, 86400.0, 1e300]))


@settings(max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(steps=st.lists(st.tuples(GAP, MOTION, st.lists(BOX, max_size=60)), min_size=1, max_size=3))
def test_property_random_steps_give_a_finite_estimate_in_bounded_time_and_memory(steps):
    loc = MonteCarloLocalizer(SITE, CAMERA, MCLSettings(n_particles=500, seed=3))
    t = 0.0
    for gap, motion, boxes in steps:
        t += gap
        dets = named([b[:4] for b in boxes], [b[4] for b in boxes], [b[5] for b in boxes])
        odo = None if motion is None else Pose(*motion)
        tracemalloc.start()
        t0 = time.perf_counter()
        try:
            state = loc.step(t, dets, odo)
        except ConfigError as exc:  # a time past 1e308: the one input refused
            assert str(exc).startswith("t must be finite")
            tracemalloc.stop()
            return
        seconds = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert seconds < STEP_SECONDS and peak < PEAK_BYTES
        assert np.isfinite([state.x, state.y, state.heading]).all()
        assert np.isfinite(loc.particles_).all() and math.isclose(float(loc.weights_.sum()), 1.0)
        assert state.n_detections <= loc.settings.max_boxes
