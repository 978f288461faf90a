"""Trilateration solvers: exact on noiseless data, invariant, honest about failure, robust to an outlier."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.core.errors import ConfigError
from workbench.core.site import Landmark, Site, load_site
from workbench.localize.observations import (
    Observation,
    SimulatedCamera,
    observations_to_arrays,
    simulate_observations,
)
from workbench.localize.solvers.registry import (
    SOLVERS,
    LinearLS,
    LocalizationError,
    PixelMLE,
    RangeBearing,
    Ransac,
    ThreeCircles,
    linear_ls_batch,
    localize,
    make_solver,
)

F = 500.0
POSE = (3.1, 2.2, 0.35)
# five landmarks in front of the camera at POSE (all within +-60 degrees of its heading)
LANDMARKS = np.array([[7.5, 2.0], [6.0, 5.5], [4.5, 5.8], [7.2, 4.4], [5.2, 1.0]])
HEIGHTS = np.array([1.2, 0.5, 1.8, 0.9, 0.4])


def scene(rng: np.random.Generator | None = None, bearings: bool = True, pose=POSE, L=LANDMARKS, H=HEIGHTS):
    return simulate_observations(L, H, pose, SimulatedCamera(focal_px=F, bearings=bearings), rng=rng)


def rect_site(width: float = 8.0, depth: float = 6.0, landmarks=()) -> Site:
    floor = np.array([[0, 0], [width, 0], [width, depth], [0, depth]], dtype=float)
    return Site("test", floor, tuple(landmarks))


def err(est, pose=POSE) -> float:
    return float(np.hypot(*(est.position_ - pose[:2])))


# --- exact on noiseless data ------------------------------------------------------------------

EXACT = [
    (LinearLS(), 1e-9),
    (LinearLS(reference="nearest"), 1e-9),
    (ThreeCircles(), 1e-9),
    (PixelMLE(), 1e-6),
    (PixelMLE(loss="linear", backend="least_squares"), 1e-6),
    (RangeBearing(), 1e-6),
    (Ransac(), 1e-6),
    (Ransac(solver=PixelMLE()), 1e-6),
]


@pytest.mark.parametrize(("solver", "tol"), EXACT, ids=lambda v: repr(v) if not isinstance(v, float) else "")
def test_every_solver_is_exact_on_noiseless_data(solver, tol):
    est = solver.fit(scene())
    assert est.status_ == "ok", est.message_
    assert err(est) < tol
    if est.heading_ is not None:
        assert abs(est.heading_ - POSE[2]) < tol
    assert np.all(np.abs(est.residuals_) < 1e-6)
    assert est.covariance_.shape == ((3, 3) if est.heading_ is not None else (2, 2))


def test_closed_form_and_iterative_agree_on_exact_ranges():
    obs = [Observation(o.landmark, o.position, range=float(np.hypot(*(np.array(o.position) - POSE[:2]))),
                       sigma_range=0.05) for o in scene(bearings=False)]
    lin, tri, mle = LinearLS().fit(obs), ThreeCircles().fit(obs), PixelMLE().fit(obs)
    np.testing.assert_allclose(lin.position_, POSE[:2], atol=1e-9)
    np.testing.assert_allclose(tri.position_, lin.position_, atol=1e-9)
    np.testing.assert_allclose(mle.position_, lin.position_, atol=1e-7)


def test_heading_from_bearings_in_radians():
    obs = [replace(o, fx=None, sigma_bearing=0.01) for o in scene()]
    est = RangeBearing().fit(obs)
    assert est.status_ == "ok" and err(est) < 1e-6 and abs(est.heading_ - POSE[2]) < 1e-6


@pytest.mark.parametrize("loss", ["linear", "soft_l1", "huber", "cauchy"])
def test_both_backends_find_the_same_minimiser(loss):
    obs = scene(np.random.default_rng(3))
    a = PixelMLE(loss=loss).fit(obs)
    b = PixelMLE(loss=loss, backend="least_squares").fit(obs)
    np.testing.assert_allclose(a.position_, b.position_, atol=1e-6)
    ra, rb = RangeBearing(loss=loss).fit(obs), RangeBearing(loss=loss, backend="least_squares").fit(obs)
    np.testing.assert_allclose([*ra.position_, ra.heading_], [*rb.position_, rb.heading_], atol=1e-6)


@pytest.mark.parametrize("reference", ["cyclic", "nearest"])
def test_linear_ls_batch_matches_the_estimator(reference):
    rng = np.random.default_rng(0)
    L = rng.uniform(0, 8, (50, 5, 2))
    D = np.linalg.norm(L - rng.uniform(0, 6, (50, 1, 2)), axis=2) + rng.normal(0, 0.05, (50, 5))
    batch = linear_ls_batch(L, D, reference=reference)
    for i in (0, 17, 49):
        obs = [Observation(f"l{j}", tuple(L[i, j]), range=float(D[i, j])) for j in range(5)]
        np.testing.assert_allclose(batch[i], LinearLS(reference=reference).fit(obs).position_, atol=1e-9)
    L[3] = np.column_stack([np.arange(5.0), np.zeros(5)])  # collinear
    assert np.isnan(linear_ls_batch(L, D, reference=reference)[3]).all()


def test_linear_ls_batch_refuses_bad_shapes():
    with pytest.raises(ValueError, match=r"landmarks must be \(B, N, 2\)"):
        linear_ls_batch(np.zeros((4, 2)), np.zeros(4))
    with pytest.raises(ValueError, match="3 landmarks needed, 2 given"):
        linear_ls_batch(np.zeros((1, 2, 2)), np.zeros((1, 2)))


# --- invariance -------------------------------------------------------------------------------

ORDER_FREE = [LinearLS(reference="nearest"), ThreeCircles(), PixelMLE(), RangeBearing(), Ransac()]


@settings(max_examples=15, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), solver=st.sampled_from(ORDER_FREE))
def test_order_of_the_landmarks_does_not_matter(seed, solver):
    rng = np.random.default_rng(seed)
    obs = scene(rng)
    perm = rng.permutation(len(obs))
    a = type(solver)(**solver.get_params()).fit(obs)
    b = type(solver)(**solver.get_params()).fit([obs[i] for i in perm])
    np.testing.assert_allclose(a.position_, b.position_, atol=1e-7)


@settings(max_examples=15, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 10_000),
    angle=st.floats(-math.pi, math.pi),
    shift=st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
    name=st.sampled_from(["linear_ls", "pixel_mle", "range_bearing"]),
)
def test_shifting_or_rotating_the_map_moves_the_estimate_with_it(seed, angle, shift, name):
    rng = np.random.default_rng(seed)
    noise_h = rng.normal(0, 1, len(LANDMARKS))
    noise_u = rng.normal(0, 1, len(LANDMARKS))
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, -s], [s, c]])

    def noisy(L, pose):
        obs = simulate_observations(L, HEIGHTS, pose, SimulatedCamera(focal_px=F))
        return [replace(o, h_px=o.h_px + nh, bearing=math.atan(math.tan(o.bearing) + nu / F))
                for o, nh, nu in zip(obs, noise_h, noise_u)]

    a = make_solver(name).fit(noisy(LANDMARKS, POSE))
    moved = np.array(POSE[:2]) @ R.T + shift
    b = make_solver(name).fit(noisy(LANDMARKS @ R.T + shift, (*moved, POSE[2] + angle)))
    np.testing.assert_allclose(b.position_, a.position_ @ R.T + shift, atol=1e-6)
    if a.heading_ is not None:
        assert abs(math.remainder(b.heading_ - a.heading_ - angle, 2 * math.pi)) < 1e-7


# --- failure is a status, with counts; the single-call API raises the same message --------------


def test_too_few_landmarks_is_a_status_with_counts_and_the_raising_api_says_the_same():
    obs = scene()[:2]
    est = LinearLS().fit(obs)
    assert est.status_ == "too_few_landmarks"
    assert est.message_ == "LinearLS: 3 landmarks needed, 2 given"
    assert np.isnan(est.position_).all()
    with pytest.raises(LocalizationError, match="LinearLS: 3 landmarks needed, 2 given") as info:
        localize(obs, "linear_ls")
    assert info.value.status == "too_few_landmarks"
    with pytest.raises(LocalizationError, match="RangeBearing: 2 landmarks needed, 1 given"):
        RangeBearing().fit(obs[:1], raise_on_failure=True)


def test_unusable_observations_are_counted_not_dropped_silently():
    obs = [*scene(bearings=False)[:2], Observation("mystery", (1.0, 1.0))]
    est = PixelMLE().fit([*obs, Observation("other", (2.0, 1.0))])
    assert est.status_ in ("ok", "degenerate")
    assert any(f.startswith("unused:2 observation(s)") for f in est.flags_)
    est = LinearLS().fit(obs)
    assert est.message_ == (
        "LinearLS: 3 landmarks needed, 2 given (1 observation without a range or a box height)"
    )


COLLINEAR = np.array([[1.0, 5.5], [3.0, 5.5], [5.0, 5.5], [7.0, 5.5]])


@pytest.mark.parametrize("solver", [LinearLS(), LinearLS(reference="nearest"), ThreeCircles(), PixelMLE()])
def test_collinear_landmarks_are_degenerate_without_a_site(solver):
    est = solver.fit(scene(L=COLLINEAR, H=np.ones(4), pose=(4.0, 2.0, math.pi / 2), bearings=False))
    assert est.status_ == "degenerate"
    assert "collinear" in est.message_ or "mirror ambiguity" in est.message_


def test_the_site_resolves_the_mirror_of_collinear_landmarks():
    # landmarks along the back wall: the mirror solution lies outside the room
    obs = scene(L=COLLINEAR, H=np.ones(4), pose=(4.0, 2.0, math.pi / 2), bearings=False)
    est = PixelMLE().fit(obs, rect_site())
    assert est.status_ == "ok" and err(est, (4.0, 2.0)) < 1e-6
    # the bearings resolve it too, without a site
    obs = scene(L=COLLINEAR, H=np.ones(4), pose=(4.0, 2.0, math.pi / 2))
    est = PixelMLE().fit(obs)
    assert est.status_ == "ok" and err(est, (4.0, 2.0)) < 1e-6


def test_two_landmarks_pick_the_intersection_on_the_free_floor():
    L = np.array([[2.0, 5.0], [6.0, 5.0]])
    obs = scene(L=L, H=np.ones(2), pose=(3.0, 1.5, math.pi / 2), bearings=False)
    est = PixelMLE().fit(obs, rect_site())
    assert est.status_ == "ok" and err(est, (3.0, 1.5)) < 1e-6
    est = PixelMLE().fit(obs)
    assert est.status_ == "degenerate" and "mirror ambiguity: 2 solutions" in est.message_


def test_two_ranges_without_sigma_give_no_covariance_rather_than_a_perfect_one():
    """Two ranges fit exactly: their residual variance is 0 / 0, not a covariance of 1e-31 m^2."""
    site = rect_site()
    obs = [Observation("a", (2.0, 5.0), range=math.hypot(1.0, 3.5)),
           Observation("b", (6.0, 5.0), range=math.hypot(3.0, 3.5))]
    est = PixelMLE().fit(obs, site)
    assert est.status_ == "ok" and err(est, (3.0, 1.5)) < 1e-9
    assert np.isnan(est.covariance_).all()
    assert "sigma_range unknown and no redundancy: covariance unknown" in est.flags_
    est = PixelMLE().fit([*obs, Observation("c", (0.5, 0.5), range=math.hypot(2.5, 1.0) + 0.01)], site)
    assert np.isfinite(est.covariance_).all() and np.trace(est.covariance_) > 1e-8
    assert "sigma_range unknown: covariance scaled by the residual variance" in est.flags_


def test_camera_on_the_landmarks_line_is_degenerate():
    L = np.array([[1.0, 3.0], [6.0, 3.0], [7.0, 3.0]])
    obs = [Observation(f"l{i}", tuple(p), range=abs(p[0] - 3.0), sigma_range=0.1) for i, p in enumerate(L)]
    est = PixelMLE().fit(obs, rect_site())
    assert est.status_ == "degenerate"


def test_estimates_off_the_floor_or_inside_a_landmark_are_flagged():
    sofa = Landmark("sofa", 3.1, 2.2, 0.0, 1.0, 0.6, 0.8)
    est = PixelMLE().fit(scene(), rect_site(landmarks=[sofa]))
    assert est.status_ == "ok" and est.flags_ == ["inside_landmark:sofa"]
    est = PixelMLE().fit(scene(), rect_site(width=3.0))
    assert est.flags_ == ["outside_floor"]


# --- RANSAC -------------------------------------------------------------------------------------


@pytest.mark.parametrize("bearings", [False, True])
def test_one_false_positive_among_five_does_not_move_the_estimate(bearings):
    clean = scene(bearings=bearings)
    bad = list(clean)
    bad[2] = replace(bad[2], h_px=bad[2].h_px * 1.4)  # a gross outlier
    est = Ransac().fit(bad)
    assert est.status_ == "ok" and err(est) < 1e-6
    assert est.inliers_.tolist() == [True, True, False, True, True]
    assert any(f.startswith("rejected:1 outlier") for f in est.flags_)
    # without RANSAC, the plain least squares moves
    assert err(PixelMLE(loss="linear").fit(bad)) > 0.01


def test_ransac_with_noise_equals_the_fit_on_the_inliers():
    rng = np.random.default_rng(11)
    obs = scene(rng)
    bad = list(obs)
    bad[0] = replace(bad[0], h_px=bad[0].h_px * 0.6)
    est = Ransac(solver=RangeBearing()).fit(bad)
    ref = RangeBearing().fit([o for i, o in enumerate(obs) if i != 0])
    np.testing.assert_allclose(est.position_, ref.position_, atol=1e-9)
    assert not est.inliers_[0] and est.inliers_[1:].all()
    assert err(est) < 2 * err(RangeBearing().fit(obs)) + 0.02


def test_ransac_gates_in_sigmas_of_each_observation():
    obs = scene()
    off = list(obs)
    off[1] = replace(off[1], h_px=off[1].h_px + 6.0)  # 6 px: an outlier at 1 px noise, 2 sigma at 3 px
    assert not Ransac().fit(off).inliers_[1]
    noisy = [replace(o, sigma_h=3.0) for o in off]
    est = Ransac().fit(noisy)
    assert est.status_ == "ok" and est.inliers_.all()
    assert est.residuals_[1] == pytest.approx(2.0, abs=0.7)


def test_observation_bearing_noise_weights_the_bearing_rows():
    obs = scene()
    ref = RangeBearing().fit(obs)
    # sigma_bearing as ranging sets it (sigma_u cos^2 b / fx) for 1 px: the same fit as the solver's 1 px
    own = [replace(o, sigma_bearing=math.cos(o.bearing) ** 2 / o.fx) for o in obs]
    np.testing.assert_allclose(RangeBearing().fit(own).covariance_, ref.covariance_, rtol=1e-9)
    loose = [replace(o, sigma_bearing=10 * math.cos(o.bearing) ** 2 / o.fx) for o in obs]
    assert np.trace(RangeBearing().fit(loose).covariance_[:2, :2]) > np.trace(ref.covariance_[:2, :2])


def test_ransac_refuses_too_few_inliers():
    est = Ransac(min_inliers=5, threshold=0.01).fit(scene(np.random.default_rng(0)))
    assert est.status_ == "no_solution"
    assert "5 needed (threshold 0.01 sigma)" in est.message_


# --- units: inches in, inches out -------------------------------------------------------------


def test_a_site_in_inches_gives_the_pose_back_in_inches():
    site = load_site("lab-room")
    assert site.units == "in"
    truth_in = np.array([60.0, 110.0])
    pose = (*(truth_in * site.scale), -0.6)
    visible = [
        lm for lm in site.landmarks
        if abs(math.remainder(math.atan2(lm.y - pose[1], lm.x - pose[0]) - pose[2], 2 * math.pi)) < 1.2
    ]
    assert len(visible) >= 3
    obs = simulate_observations([lm.position for lm in visible], [lm.height for lm in visible], pose,
                                SimulatedCamera(focal_px=F), names=[lm.class_name for lm in visible])
    est = localize(obs, "range_bearing", site)
    np.testing.assert_allclose(site.to_file_units(est.position_), truth_in, atol=1e-5)


# --- API ----------------------------------------------------------------------------------------


def test_make_solver_refuses_unknown_names_and_parameters():
    assert set(SOLVERS) == {"linear_ls", "three_circles", "region", "pixel_mle", "range_bearing", "ransac"}
    with pytest.raises(ConfigError, match=re.escape("unknown solver 'pixel_ml'. Did you mean 'pixel_mle'")):
        make_solver("pixel_ml")
    with pytest.raises(ConfigError, match=re.escape("no parameter 'los'. Did you mean 'loss'")):
        make_solver("pixel_mle", los="huber")
    assert isinstance(make_solver("ransac", solver="range_bearing").solver, RangeBearing)


def test_parameters_are_checked_at_fit_time_with_clear_messages():
    with pytest.raises(ValueError, match=r"loss must be one of .* Did you mean 'huber'"):
        PixelMLE(loss="hubber").fit(scene())
    msg = "reference must be 'cyclic' or 'nearest'. Got 'first' instead."
    with pytest.raises(ValueError, match=re.escape(msg)):
        LinearLS(reference="first").fit(scene())
    with pytest.raises(TypeError, match=r"observations\[0\] must be an Observation"):
        PixelMLE().fit([(1, 2)])
    assert repr(PixelMLE()).startswith("PixelMLE(loss='soft_l1', f_scale=3.0")


def test_observation_validation_and_arrays():
    msg = "h_px of 'sign' must be a positive finite number. Got -3 instead."
    with pytest.raises(ValueError, match=re.escape(msg)):
        Observation("sign", (0, 0), h_px=-3)
    a = observations_to_arrays([Observation("a", (1, 2), h_px=50, real_height=1, focal_px=500),
                                Observation("b", (3, 4), range=2.0)])
    np.testing.assert_allclose(a["D"], [10.0, 2.0])
    assert np.isnan(a["bearing"]).all() and a["landmarks"].shape == (2, 2)
    assert observations_to_arrays([])["landmarks"].shape == (0, 2)


@pytest.mark.slow
def test_localize_never_imports_torch(without_torch):
    without_torch("import workbench.localize.solvers.registry, workbench.localize.solvers.uncertainty, "
                  "workbench.localize.solvers.region")
