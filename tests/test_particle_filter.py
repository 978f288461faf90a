"""Monte Carlo localization on the clinic: global fix, twin rooms, kidnapping, frames without boxes."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose, load_camera
from workbench.core.detection import DetectedBox, Detections
from workbench.core.errors import ConfigError
from workbench.core.site import load_site
from workbench.localize.ranging.projective import project_box, whole_boxes
from workbench.localize.tracking.measurement import BoxLikelihood, LikelihoodSettings, instance_boxes
from workbench.localize.tracking.particle_filter import MonteCarloLocalizer, TrackState
from workbench.localize.tracking.sampling import (
    dominant_mode,
    kld_bound,
    kld_count,
    low_variance,
    sample_gaussian,
    sample_odometry,
)
from workbench.localize.tracking.settings import MCLSettings

FPS = 30.0


@pytest.fixture(scope="module")
def clinic():
    return load_site("clinic")  # one object: its sight grid is computed once for the module


@pytest.fixture(scope="module")
def camera():
    return load_camera("robot-cam")


def boxes(site, camera, pose: Pose) -> Detections:
    """What an ideal detector sees from ``pose``."""
    return Detections.from_boxes(
        DetectedBox(lm.class_name, b, 1.0, None) for lm, b in whole_boxes(site, camera, pose)
    )


def relative(a: Pose, b: Pose) -> Pose:
    """The motion from ``a`` to ``b`` in ``a``'s frame (what odometry reports)."""
    c, s = math.cos(a.theta), math.sin(a.theta)
    dx, dy = b.x - a.x, b.y - a.y
    return Pose(c * dx + s * dy, -s * dx + c * dy, math.remainder(b.theta - a.theta, 2 * math.pi))


def line(start: Pose, step: float, n: int, turn: float = 0.0) -> list[Pose]:
    """``n`` poses from ``start``, ``step`` metres forward and ``turn`` radians a frame."""
    out, p = [], start
    for _ in range(n):
        out.append(p)
        th = p.theta + turn
        p = Pose(p.x + step * math.cos(th), p.y + step * math.sin(th), th)
    return out


def run(loc, site, camera, poses, *, odometry=True, blind=(), t0=0.0, odo_from=None) -> list[TrackState]:
    """Step ``loc`` along ``poses`` (truth); ``blind``: frame numbers without detections; ``odo_from``: the
    poses odometry is computed from (default the truth: a teleport is then invisible to it)."""
    src = odo_from or poses
    states = []
    for k, p in enumerate(poses):
        odo = relative(src[k - 1], src[k]) if odometry and k else None
        dets = None if k in blind else boxes(site, camera, p)
        states.append(loc.step(t0 + k / FPS, dets, odo))
    return states


def err(state: TrackState, pose: Pose) -> float:
    return math.hypot(state.x - pose.x, state.y - pose.y)


# --- the filter on the clinic -------------------------------------------------------------------


def test_converges_from_global_init(clinic, camera):
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=1))
    poses = line(Pose(7.5, 7.0, 0.0), 0.04, 60)
    states = run(loc, clinic, camera, poses)
    first = next(k for k, s in enumerate(states) if s.status == "tracking")
    assert first / FPS <= 2.0
    assert all(err(s, p) < 0.3 for s, p in zip(states[first:], poses[first:]))
    assert err(states[-1], poses[-1]) < 0.1
    assert abs(math.remainder(states[-1].heading - poses[-1].theta, 2 * math.pi)) < math.radians(3)
    assert states[-1].covariance.shape == (3, 3) and np.all(
        np.linalg.eigvalsh(states[-1].covariance) >= -1e-12
    )
    assert loc.particles_.shape == (len(loc.weights_), 3) and math.isclose(loc.weights_.sum(), 1.0)
    assert states[-1].n_particles < 2000  # KLD-sampling shrank the cloud once it was tracking


def test_without_association_seeds_a_prior_converges(clinic, camera):
    settings = MCLSettings(associate=False, seed=2)
    loc = MonteCarloLocalizer(clinic, camera, settings)
    loc.reset(Pose(7.9, 7.3, 0.1), (0.5, math.radians(10)))
    poses = line(Pose(7.5, 7.0, 0.0), 0.04, 45)
    states = run(loc, clinic, camera, poses)
    assert states[-1].status == "tracking" and err(states[-1], poses[-1]) < 0.1


def test_resolves_twin_rooms_over_time(clinic, camera):
    """Inside ward-1 the view is ward-2's; out in the corridor the extinguishers tell them apart."""
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=5))
    poses = line(Pose(9.0, 3.0, -math.pi / 2), 0.0, 15)  # facing the beds (too near to be seen whole)
    poses += line(Pose(9.0, 3.0, -math.pi / 2), 0.0, 30, turn=math.pi / 30)  # turning to the door
    poses += line(poses[-1], 0.05, 80)[1:]  # out through the door, across the corridor
    poses += line(poses[-1], 0.0, 30, turn=-math.pi / 60)[1:]  # turning east
    poses += line(poses[-1], 0.05, 40)[1:]
    states = run(loc, clinic, camera, poses)
    # through the door the exit sign and sanitizer across the corridor are those any door shows: no fix
    assert not any(s.status == "tracking" and err(s, p) > 1.0 for s, p in zip(states, poses))
    first = next(k for k, s in enumerate(states) if s.status == "tracking")
    assert first > 45
    assert states[-1].status == "tracking" and err(states[-1], poses[-1]) < 0.15


def test_recovers_after_a_kidnap(clinic, camera):
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=4))
    before = line(Pose(7.5, 7.0, 0.0), 0.04, 45)
    states = run(loc, clinic, camera, before)
    assert states[-1].status == "tracking"
    after = line(Pose(25.0, 7.2, math.pi), 0.04, 120)  # teleported to the corridor's east end, facing west
    planned = line(before[-1], 0.04, 120)  # what odometry says: on as before
    states = run(loc, clinic, camera, after, t0=len(before) / FPS, odo_from=planned)
    back = next(
        (k for k, (s, p) in enumerate(zip(states, after)) if s.status == "tracking" and err(s, p) < 0.3), None
    )
    assert back is not None and back / FPS <= 3.0
    assert err(states[-1], after[-1]) < 0.15


@pytest.mark.parametrize("seen", ["nothing", "no frame"])
def test_seeing_nothing_where_landmarks_are_expected_ends_the_fix(clinic, camera, seen):
    """Carried off in the dark: the detector runs and finds nothing where the estimate expects landmarks
    (negative information), so the fix ends within a third of a second; frames that are not there (None)
    are no evidence, and the fix stays."""
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=4))
    poses = line(Pose(7.5, 7.0, 0.0), 0.04, 45)
    states = run(loc, clinic, camera, poses)
    assert states[-1].status == "tracking"
    pose = np.array([states[-1].x, states[-1].y, states[-1].heading])
    assert loc.model_.evidence(pose, loc.model_.frame(None))[1][0] >= 2  # it expects landmarks
    frame = Detections.from_boxes([]) if seen == "nothing" else None
    states = [loc.step((45 + k) / FPS, frame, Pose(0.0, 0.0, 0.0)) for k in range(10)]
    statuses = [st.status for st in states]
    if seen == "nothing":
        assert "lost" in statuses
    else:
        assert statuses == ["tracking"] * 10


@pytest.mark.parametrize("odometry", [True, False], ids=["odometry", "constant-velocity"])
def test_frames_without_detections_carry_the_motion(clinic, camera, odometry):
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=5))
    poses = line(Pose(7.5, 7.0, 0.0), 0.03, 90)
    blind = set(range(60, 90))  # the last second: no boxes at all
    states = run(loc, clinic, camera, poses, odometry=odometry, blind=blind)
    assert states[59].status == "tracking"
    assert all(s.n_detections == 0 for s in states[60:])
    moved = math.hypot(states[-1].x - states[59].x, states[-1].y - states[59].y)
    assert moved == pytest.approx(0.03 * 30, abs=0.15)
    assert err(states[-1], poses[-1]) < 0.2


def test_one_false_box_does_not_break_tracking(clinic, camera):
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=6))
    poses = line(Pose(7.5, 7.0, 0.0), 0.04, 50)
    run(loc, clinic, camera, poses[:30])
    for k, p in enumerate(poses[30:], start=30):
        d = boxes(clinic, camera, p)
        fake = DetectedBox("bed", Box(500.0, 300.0, 600.0, 360.0), 0.9, None)
        state = loc.step(k / FPS, Detections.from_boxes([*d, fake]), relative(poses[k - 1], p))
    assert state.status == "tracking" and err(state, poses[-1]) < 0.1


def test_same_seed_same_track(clinic, camera):
    poses = line(Pose(7.5, 7.0, 0.0), 0.04, 12)
    a = run(MonteCarloLocalizer(clinic, camera, MCLSettings(seed=7)), clinic, camera, poses)
    b = run(MonteCarloLocalizer(clinic, camera, MCLSettings(seed=7)), clinic, camera, poses)
    assert [(s.x, s.y, s.heading, s.status) for s in a] == [(s.x, s.y, s.heading, s.status) for s in b]


def test_fixed_particle_count(clinic, camera):
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(adaptive=False, n_particles=800, seed=8))
    states = run(loc, clinic, camera, line(Pose(7.5, 7.0, 0.0), 0.04, 20))
    assert {s.n_particles for s in states} == {800}


def test_class_ids_name_the_sites_classes(clinic, camera):
    pose = Pose(8.0, 7.0, 0.0)
    named = boxes(clinic, camera, pose)
    ids = Detections(named.boxes, named.scores, [clinic.classes.index(n) for n in named.class_names])
    a = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=9))
    b = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=9))
    sa, sb = a.step(0.0, named), b.step(0.0, ids)
    assert (sa.x, sa.y, sa.heading, sa.status, sa.n_detections) == (
        sb.x,
        sb.y,
        sb.heading,
        sb.status,
        sb.n_detections,
    )


# --- the measurement model and the sampling steps ----------------------------------------------


@pytest.mark.parametrize("pitch_deg", [0.0, -5.0, 8.0])
def test_vectorised_projection_matches_project_box(clinic, pitch_deg):
    cam = Camera(
        "pinhole", 640, 480, 525.0, 525.0, 319.5, 239.5, mount_height=1.2, pitch=math.radians(pitch_deg)
    )
    model = BoxLikelihood(clinic, cam)
    for pose in (Pose(8.0, 7.0, 0.0), Pose(9.0, 3.0, -1.2), Pose(20.0, 7.0, math.pi)):
        ids = list(range(len(clinic.landmarks)))
        got, ok = instance_boxes(model, np.array([pose.x, pose.y, pose.theta]), ids)
        for k in ids:
            want = project_box(clinic.landmarks[k], cam, pose, clip=False)
            if want is None:
                assert not ok[k]
            else:
                assert ok[k]
                if np.abs(want.to_array()).max() < 1e4:  # a corner at a millimetre's depth: off in float32
                    np.testing.assert_allclose(got[k], want.to_array(), rtol=1e-5, atol=2e-3)


def test_likelihood_prefers_the_true_pose_and_floors_clutter(clinic, camera):
    model = BoxLikelihood(clinic, camera)
    pose = Pose(8.0, 7.0, 0.0)
    frame = model.frame(boxes(clinic, camera, pose))
    X = np.array([[8.0, 7.0, 0.0], [8.3, 7.0, 0.0], [8.0, 7.0, 0.2], [20.0, 3.0, 1.0]])
    ll = model.log_likelihood(X, frame)
    assert np.argmax(ll) == 0 and ll[0] > ll[1] and ll[0] > ll[2]
    assert ll[3] >= len(frame) * math.log(model.clutter) + len(clinic.landmarks) * math.log(model.miss) - 1e-9
    # a frame without boxes costs each pose the miss factor per instance it expects whole in view
    _, expected, missed = model.evidence(X, model.frame(None))
    assert np.array_equal(missed, expected) and expected[0] > 0
    np.testing.assert_allclose(model.log_likelihood(X, model.frame(None)), math.log(model.miss) * expected)
    certain = BoxLikelihood(clinic, camera, LikelihoodSettings(miss=1.0))
    assert np.all(certain.log_likelihood(X, model.frame(None)) == 0)


def test_a_flat_sign_seen_at_a_grazing_angle_is_not_expected(clinic, camera):
    """Down the corridor a sanitizer 10 m off is 3 px wide: no detector finds it, so its absence is no
    evidence (it was counted as missed at the true pose); with a 0.5 px minimum it is expected."""
    k = [lm.id for lm in clinic.landmarks].index("sanitizer-ward-3")
    X = np.array([[19.6876, 7.1875, math.radians(178.62)]], dtype=np.float32)
    assert BoxLikelihood(clinic, camera)._gates(X)[0][0, k]  # in view
    assert not BoxLikelihood(clinic, camera)._gates(X)[1][0, k]
    assert BoxLikelihood(clinic, camera, LikelihoodSettings(min_width_px=0.5))._gates(X)[1][0, k]
    near_only = LikelihoodSettings(min_width_px=0.5, max_range=5.0)
    assert not BoxLikelihood(clinic, camera, near_only)._gates(X)[1][0, k]


def test_unknown_classes_are_left_out(clinic, camera):
    model = BoxLikelihood(clinic, camera)
    d = Detections.from_boxes([DetectedBox("unicorn", Box(10, 10, 50, 50), 1.0, None)])
    assert len(model.frame(d)) == 0


def test_low_variance_resampling_is_proportional():
    rng = np.random.default_rng(0)
    w = np.array([0.1, 0.0, 0.6, 0.3])
    counts = np.bincount(low_variance(w, 1000, rng), minlength=4)
    np.testing.assert_allclose(counts, w * 1000, atol=1)


def test_kld_count_grows_with_the_spread():
    rng = np.random.default_rng(0)
    tight = np.column_stack([rng.normal(5, 0.02, 5000), rng.normal(5, 0.02, 5000), rng.normal(0, 0.01, 5000)])
    wide = np.column_stack([rng.uniform(0, 30, 5000), rng.uniform(0, 14, 5000), rng.uniform(-3, 3, 5000)])
    small = kld_count(tight, (0.25, math.radians(10)), 0.05, 2.33, 300, 5000)
    large = kld_count(wide, (0.25, math.radians(10)), 0.05, 2.33, 300, 5000)
    assert small == 300 and large == 5000
    assert kld_bound(np.array([2, 10, 100]), 0.05, 2.33).tolist() == sorted(
        kld_bound(np.array([2, 10, 100]), 0.05, 2.33).tolist()
    )


def test_odometry_model_noise_free_moves_exactly():
    X = np.array([[1.0, 2.0, 0.5], [0.0, 0.0, -1.0]])
    out = sample_odometry(X, (0.4, 0.1, 0.2), (0, 0, 0, 0), np.random.default_rng(0))
    for (x, y, th), (ox, oy, oth) in zip(X, out):
        assert ox == pytest.approx(x + 0.4 * math.cos(th) - 0.1 * math.sin(th))
        assert oy == pytest.approx(y + 0.4 * math.sin(th) + 0.1 * math.cos(th))
        assert oth == pytest.approx(th + 0.2)
    back = sample_odometry(X, (-0.3, 0.0, 0.0), (0, 0, 0, 0), np.random.default_rng(0))
    assert back[0, 0] == pytest.approx(1.0 - 0.3 * math.cos(0.5)) and back[0, 2] == pytest.approx(0.5)


def test_dominant_mode_takes_the_heavier_cluster():
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.normal(3, 0.05, 300), rng.normal(3, 0.05, 300), rng.normal(3.1, 0.02, 300)])
    b = np.column_stack([rng.normal(9, 0.05, 300), rng.normal(3, 0.05, 300), rng.normal(0, 0.02, 300)])
    w = np.concatenate([np.full(300, 0.3), np.full(300, 0.7)]) / 300
    mode = dominant_mode(np.vstack([a, b]), w, 0.5, 2.0)
    assert mode.pose[0] == pytest.approx(9, abs=0.02) and mode.weight == pytest.approx(0.7)
    wrapped = dominant_mode(a, np.full(300, 1 / 300), 0.5, 2.0)  # headings around +-pi average to pi
    assert abs(math.remainder(wrapped.pose[2] - 3.1, 2 * math.pi)) < 0.01 and wrapped.spread < 0.1


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"n_particles": 0}, r"n_particles must be an integer in \[10, 100000\]. Got 0 instead"),
        ({"min_particles": 600, "max_particles": 500}, "min_particles must be at most max_particles"),
        ({"clutter": 0.0}, r"clutter must be a finite number in \(0, 1\)"),
        ({"alpha_slow": 0.5, "alpha_fast": 0.1}, "alpha_slow must satisfy"),
        ({"motion_noise": (0.1, 0.1, -1.0, 0.1)}, r"motion_noise must be four finite numbers \(alpha1 in"),
        ({"kld_bin": (0.25, 0.0)}, r"kld_bin must be two finite numbers \(position in \[0.01, 10\], heading"),
        ({"lost_spread": 0.0}, r"lost_spread must be a finite number in \(0, 10\]"),
        ({"min_fix_boxes": 50, "max_boxes": 40}, "min_fix_boxes must be at most max_boxes"),
    ],
)
def test_bad_settings_are_refused(change, message):
    with pytest.raises(ConfigError, match=message):
        replace(MCLSettings(), **change)


def test_time_must_not_go_back(clinic, camera):
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(n_particles=300, associate=False))
    loc.step(1.0, None)
    with pytest.raises(ConfigError, match="t must be finite and not before"):
        loc.step(0.5, None)


def test_the_covariance_takes_back_the_tempering(clinic, camera):
    """The tempered likelihood widens the cloud; the reported covariance is the mode's times the power."""
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=4, likelihood_power=0.3))
    loc.reset(Pose(7.5, 7.0, 0.0), (0.3, math.radians(5)))
    state = loc.step(0.0, None, None)
    state = loc.step(0.1, None, Pose(0.05, 0.0, 0.0))  # no frame: uniform weights, no resampling
    mode = dominant_mode(loc.particles_, loc.weights_, 0.5, loc.settings.mode_radius)
    assert np.allclose(state.covariance, 0.3 * mode.covariance)
    assert np.allclose(loc.covariance_, state.covariance)


def test_two_boxes_of_unique_classes_make_a_fix_three_of_look_alikes(clinic, camera):
    ward = load_site("ward")
    loc = MonteCarloLocalizer(ward, camera, MCLSettings(seed=0))
    two = Detections.from_boxes(DetectedBox(c, Box(10, 10, 60, 90), 1.0, None) for c in ward.classes[:2])
    assert loc._fix_boxes(loc.model_.frame(two)) == 2
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=0))
    many = next(c for c in clinic.classes if len(clinic.instances(c)) > 1)
    frame = loc.model_.frame(Detections.from_boxes(
        DetectedBox(c, Box(10, 10, 60, 90), 1.0, None) for c in (many, clinic.classes[0])
    ))
    assert loc._fix_boxes(frame) == 3


# --- what keeps a fix: occlusion, the heavy tail, the seeding gate, the sticky mode ------------------


def _shifted(frame, side: int, pixels: float):
    """``frame`` with one side of its first box moved by ``pixels`` (positive: to the right / down)."""
    moved = frame.boxes.copy()
    moved[0, side] += pixels
    return replace(frame, boxes=moved)


@pytest.mark.parametrize("side", [0, 1, 2, 3])
def test_a_side_hidden_by_an_occluder_is_still_explained(clinic, camera, side):
    """A box a passer-by cuts to 40 % on one side is explained at the true pose; the same shift outwards
    (a box larger than the landmark) is not; within the noise, in and out cost the same (no bias)."""
    model = BoxLikelihood(clinic, camera)
    at = Pose(28.1, 11.4, -3.1)  # one landmark, 145 x 100 px, whole in view
    pose = np.array([[at.x, at.y, at.theta]])
    frame = model.frame(boxes(clinic, camera, at))
    assert len(frame) == 1 and not frame.cut.any()
    ids = [i for i, lm in enumerate(clinic.landmarks) if lm.class_name == clinic.classes[frame.cls[0]]]
    projected = np.array([instance_boxes(model, pose[0], [i])[0][0] for i in ids])
    k = ids[int(np.argmin(np.abs(projected - frame.boxes[0]).sum(1)))]
    frame = replace(frame, boxes=instance_boxes(model, pose[0], [k])[0])  # the model's own box: no residual
    inside = 1 if side < 2 else -1  # the direction that shrinks the box
    size = frame.boxes[0, 2 + side % 2] - frame.boxes[0, side % 2]
    assert model.explained(pose, _shifted(frame, side, 0.6 * size * inside))[0] == 1
    assert model.explained(pose, _shifted(frame, side, -0.6 * size * inside))[0] == 0
    small = frame.sigma[0, side]  # one sigma: the occlusion discount does not apply
    ll_in = model.log_likelihood(pose, _shifted(frame, side, small * inside))
    ll_out = model.log_likelihood(pose, _shifted(frame, side, -small * inside))
    assert ll_in[0] == pytest.approx(ll_out[0], abs=1e-4)


def test_the_likelihood_falls_with_the_heading_error_beyond_the_noise(clinic, camera):
    """The heavy-tailed cost keeps pulling a particle back from 2 to 5 degrees off in heading (a Gaussian
    cost had reached the clutter floor there: no particle was preferred to another)."""
    model = BoxLikelihood(clinic, camera)
    frame = model.frame(boxes(clinic, camera, Pose(8.0, 7.0, 0.0)))
    X = np.array([[8.0, 7.0, math.radians(d)] for d in (0, 1, 2, 3, 4, 5)])
    ll = model.log_likelihood(X, frame)
    assert np.all(np.diff(ll) < 0)


def test_a_lost_cloud_that_explains_the_frame_is_not_reseeded(clinic, camera):
    """Lost, but the cloud still explains the boxes: seeds from them would only add look-alike poses."""
    pose = Pose(8.0, 7.0, 0.0)
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=0))
    frame = loc.model_.frame(boxes(clinic, camera, pose))
    loc.particles_ = sample_gaussian(np.array([pose.x, pose.y, pose.theta]), 0.02, 0.002, 500,
                                     np.random.default_rng(0))
    loc._start(500)
    loc.status_ = "lost"
    assert loc._cloud_explains(frame)
    loc.particles_[:, 0] += 3.0  # the same cloud 3 m off explains nothing: seeds are wanted
    assert not loc._cloud_explains(frame)
    loc.status_ = "initializing"  # no fix to keep: always seeded
    loc.particles_[:, 0] -= 3.0
    assert not loc._cloud_explains(frame)


@pytest.mark.parametrize(("near_weight", "stays"), [(0.4, True), (0.2, False)])
def test_the_estimate_stays_with_its_cluster_unless_another_outweighs_it(clinic, camera, near_weight, stays):
    """Two clusters 6 m apart: the estimate stays at the one it was at while that holds at least half the
    other's weight (a corridor's twin clusters traded places frame by frame), else moves."""
    rng = np.random.default_rng(1)
    here = np.column_stack([rng.normal(8, 0.05, 300), rng.normal(7, 0.05, 300), rng.normal(0, 0.02, 300)])
    there = here + np.array([6.0, 0.0, 0.0])
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=0))
    loc.particles_ = np.vstack([here, there])
    loc.weights_ = np.concatenate([np.full(300, near_weight), np.full(300, 1 - near_weight)]) / 300
    loc.position_, loc.heading_ = np.array([8.0, 7.0]), 0.0
    mode = loc._mode()
    assert mode.pose[0] == pytest.approx(8.0 if stays else 14.0, abs=0.05)
    assert mode.weight == pytest.approx(near_weight if stays else 1 - near_weight)


@pytest.mark.parametrize(("hold", "fixes_at"), [(1.0, 1.0), (0.0, None)])
def test_a_steady_mode_over_one_box_a_frame_fixes_after_fix_hold(clinic, camera, hold, fixes_at):
    """No frame shows the two or three boxes a single-frame fix needs; a mode that stays heavy and tight
    and explains the one box of every frame fixes after ``fix_hold`` seconds (never with 0); a box it
    cannot explain starts the wait again."""
    at = Pose(28.1, 11.4, -3.1)  # the sofa alone in view
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=0, fix_hold=hold))
    frame = loc.model_.frame(boxes(clinic, camera, at))
    loc.particles_ = sample_gaussian(np.array([at.x, at.y, at.theta]), 0.02, 0.002, 500,
                                     np.random.default_rng(0))
    loc._start(500)
    mode = loc._mode()
    assert len(frame) == 1 and mode.weight == 1.0
    found = [t / 10 for t in range(15) if loc._fix_found(t / 10, mode, frame, True)]
    assert (found[0] if found else None) == pytest.approx(fixes_at, abs=1e-9) if fixes_at else not found
    far = loc.model_.frame(boxes(clinic, camera, Pose(20.9, 4.6, -2.0)))  # a box the mode cannot explain
    assert not loc._fix_found(2.0, mode, far, True) and loc._steady is None


@pytest.mark.parametrize(
    ("rival", "twin_share", "clear"),
    [(10.0, 0.0, True), (10.0, 0.3, False), (10.0, 0.04, True), (0.0, 0.0, False)],
)
def test_a_mode_is_clear_when_no_rival_cluster_holds_a_tenth_of_it(clinic, camera, rival, twin_share, clear):
    """Half the weight at one place, the rest spread thinly over the floor (random injection's dust) is a
    clear majority with ``fix_rival``; with a twin cluster 6 m away holding 0.3 it is not, nor without
    the rule (0) below ``fix_weight``."""
    rng = np.random.default_rng(2)
    here = np.column_stack([rng.normal(8, 0.05, 500), rng.normal(7, 0.05, 500), rng.normal(0, 0.02, 500)])
    twin = here[:100] + np.array([6.0, 0.0, 0.0])
    loc = MonteCarloLocalizer(clinic, camera, MCLSettings(seed=0, fix_rival=rival))
    dust = loc.particles_[np.hypot(loc.particles_[:, 0] - 8, loc.particles_[:, 1] - 7) > 3][:1500]
    loc.particles_ = np.vstack([here, twin, dust])
    loc.weights_ = np.concatenate([np.full(500, 0.5 / 500), np.full(100, twin_share / 100),
                                   np.full(len(dust), (0.5 - twin_share) / len(dust))])
    mode = loc._mode()
    assert mode.weight == pytest.approx(0.5, abs=0.01)
    assert loc._clear(mode) is clear
