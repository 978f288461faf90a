"""Fisher information, the Cramer-Rao bound, GDOP, ellipses, and the estimators' covariance against them."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from workbench.localize.observations import SimulatedCamera, simulate_observations
from workbench.localize.solvers.registry import PixelMLE, RangeBearing
from workbench.localize.solvers.uncertainty import (
    ObservationModel,
    check_geometry,
    condition_number,
    confidence_ellipse,
    crlb,
    fisher_information,
    gdop,
    position_error_bound,
)

F = 500.0
L = np.array([[7.5, 2.0], [6.0, 5.5], [4.5, 5.8], [7.2, 4.4], [5.2, 1.0]])
H = np.array([1.2, 0.5, 1.8, 0.9, 0.4])
POSE = (3.1, 2.2, 0.35)


def numeric_information(pose, sigma_h=1.0, sigma_u=1.0, with_heading=False):
    """J = G^T G / sigma^2 with G the finite-difference Jacobian of the predicted pixels."""

    def predict(state):
        x, y, th = state
        d = np.hypot(L[:, 0] - x, L[:, 1] - y)
        b = np.arctan2(L[:, 1] - y, L[:, 0] - x) - th
        return np.concatenate([F * H / d / sigma_h, -F * np.tan(b) / sigma_u])

    n = 3 if with_heading else 2
    G = np.zeros((2 * len(L) if with_heading else len(L), n))
    for k in range(n):
        e = np.zeros(3)
        e[k] = 1e-6
        diff = (predict(np.array(pose) + e) - predict(np.array(pose) - e)) / 2e-6
        G[:, k] = diff if with_heading else diff[: len(L)]
    return G.T @ G


def test_fisher_information_of_box_heights_matches_the_numeric_jacobian():
    J = fisher_information(POSE[:2], L, ObservationModel(fH=F * H, sigma_h=2.0))
    np.testing.assert_allclose(J, numeric_information(POSE, sigma_h=2.0), rtol=1e-6)
    # the textbook form, term by term
    d = np.hypot(*(np.array(POSE[:2]) - L).T)
    u = (np.array(POSE[:2]) - L) / d[:, None]
    textbook = sum((F * H[i]) ** 2 / (4.0 * d[i] ** 4) * np.outer(u[i], u[i]) for i in range(len(L)))
    np.testing.assert_allclose(J, textbook, rtol=1e-12)


def test_fisher_information_with_pixel_bearings_matches_the_numeric_jacobian():
    model = ObservationModel(fH=F * H, fx=F, sigma_u=1.5, sigma_h=1.0)
    J = fisher_information(POSE[:2], L, model, heading=POSE[2])
    np.testing.assert_allclose(J, numeric_information(POSE, sigma_u=1.5, with_heading=True), rtol=1e-5)


def test_bearings_in_radians_and_ranges():
    model = ObservationModel(sigma_range=0.1, sigma_bearing=0.01)
    J = fisher_information(POSE[:2], L[:2], model, heading=0.0)
    d = np.hypot(*(np.array(POSE[:2]) - L[:2]).T)
    assert J.shape == (3, 3)
    assert J[2, 2] == pytest.approx(2 / 0.01**2)
    assert np.trace(J[:2, :2]) == pytest.approx(2 / 0.1**2 + np.sum(1 / (0.01 * d) ** 2))


def test_crlb_bound_and_gdop():
    J = fisher_information(POSE[:2], L, ObservationModel(fH=F * H))
    cov = crlb(J)
    np.testing.assert_allclose(cov @ J, np.eye(2), atol=1e-9)
    assert position_error_bound(J) == pytest.approx(math.sqrt(np.trace(cov)))
    square = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    assert gdop((0.0, 0.0), square) == pytest.approx(1.0)  # G^T G = 2 I
    assert math.isinf(position_error_bound(np.zeros((2, 2))))
    assert np.isinf(crlb(np.zeros((2, 2)))).all()


def test_collinear_camera_and_landmarks_are_degenerate():
    line = np.array([[1.0, 3.0], [6.0, 3.0], [7.0, 3.0]])
    J = fisher_information((3.0, 3.0), line, ObservationModel(fH=np.full(3, 500.0)))
    assert math.isinf(condition_number(J))
    assert "degenerate geometry" in check_geometry(J)
    J = fisher_information(POSE[:2], L, ObservationModel(fH=F * H))
    assert check_geometry(J) is None and 1 <= condition_number(J) < 1e3
    # a narrow spread: everything far away in one direction
    far = np.array([[100.0, 0.0], [100.0, 0.01], [100.0, -0.01]])
    far_model = ObservationModel(fH=np.full(3, 500.0))
    assert check_geometry(fisher_information((0.0, 0.0), far, far_model), 1e6) is not None


def test_confidence_ellipse_uses_the_chi_square_quantile():
    center, semi, angle = confidence_ellipse(np.diag([4.0, 1.0]), p=0.95, center=(1.0, 2.0))
    np.testing.assert_allclose(center, [1.0, 2.0])
    np.testing.assert_allclose(semi, [math.sqrt(5.991464547 * 4), math.sqrt(5.991464547)], rtol=1e-8)
    assert angle == pytest.approx(0.0)
    c, s = math.cos(0.7), math.sin(0.7)
    R = np.array([[c, -s], [s, c]])
    _, semi_r, angle_r = confidence_ellipse(R @ np.diag([4.0, 1.0]) @ R.T)
    np.testing.assert_allclose(semi_r, semi)
    assert angle_r == pytest.approx(0.7)
    with pytest.raises(ValueError, match=re.escape("p must lie strictly between 0 and 1. Got 1.5 instead.")):
        confidence_ellipse(np.eye(2), p=1.5)


def test_confidence_ellipse_covers_its_mass():
    rng = np.random.default_rng(0)
    cov = np.array([[2.0, 0.8], [0.8, 0.6]])
    pts = rng.multivariate_normal([0, 0], cov, 20000)
    _, (a, b), ang = confidence_ellipse(cov, p=0.9)
    c, s = math.cos(ang), math.sin(ang)
    local = pts @ np.array([[c, -s], [s, c]])
    inside = (local[:, 0] / a) ** 2 + (local[:, 1] / b) ** 2 <= 1
    assert inside.mean() == pytest.approx(0.9, abs=0.01)


def test_pixel_mle_covariance_matches_the_crlb_by_monte_carlo():
    """300 seeded trials: the empirical covariance of PixelMLE is the CRLB within 20 %."""
    rng = np.random.default_rng(42)
    J = fisher_information(POSE[:2], L, ObservationModel(fH=F * H, sigma_h=1.0))
    bound = crlb(J)
    pixels_only = SimulatedCamera(focal_px=F, bearings=False)
    est = np.array([PixelMLE().fit(simulate_observations(L, H, POSE, pixels_only, rng=rng))
                    .position_ for _ in range(300)])
    emp = np.cov(est.T)
    assert np.trace(emp) == pytest.approx(np.trace(bound), rel=0.2)
    ev = np.linalg.eigvalsh(np.linalg.solve(np.linalg.cholesky(bound), np.linalg.solve(
        np.linalg.cholesky(bound), emp).T))  # whitened: eigenvalues near 1
    assert ev.min() > 0.75 and ev.max() < 1.3
    # and the estimator reports the same covariance at each estimate
    one = PixelMLE().fit(simulate_observations(L, H, POSE, SimulatedCamera(focal_px=F)))
    np.testing.assert_allclose(one.covariance_, bound, rtol=1e-6)


def test_range_bearing_heading_variance_matches_the_crlb():
    rng = np.random.default_rng(7)
    J = fisher_information(POSE[:2], L, ObservationModel(fH=F * H, fx=F), heading=POSE[2])
    bound = crlb(J)
    camera = SimulatedCamera(focal_px=F)
    fits = [RangeBearing().fit(simulate_observations(L, H, POSE, camera, rng=rng)) for _ in range(300)]
    states = np.array([[*f.position_, f.heading_] for f in fits])
    emp = np.cov(states.T)
    assert emp[2, 2] == pytest.approx(bound[2, 2], rel=0.25)
    assert np.trace(emp[:2, :2]) == pytest.approx(np.trace(bound[:2, :2]), rel=0.2)
