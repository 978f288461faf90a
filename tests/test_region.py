"""The error-bounded region: coarse-to-fine equals brute force, err grows, the free floor counts."""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np
import pytest

from workbench.core.site import Landmark, Site
from workbench.localize.observations import Observation
from workbench.localize.solvers.region import Region

L = np.array([[7.5, 2.0], [6.0, 5.5], [4.5, 5.8], [7.2, 4.4], [5.2, 1.0]])
TRUTH = np.array([3.1, 2.2])


def ranges_obs(D, landmarks=L):
    return [Observation(f"l{i}", tuple(p), range=float(d)) for i, (p, d) in enumerate(zip(landmarks, D))]


def exact(landmarks=L, p=TRUTH):
    return np.linalg.norm(landmarks - p, axis=1)


def rect_site(landmarks=()):
    return Site("test", np.array([[0, 0], [8, 0], [8, 6], [0, 6]], dtype=float), tuple(landmarks))


def brute_force(D, err, res, landmarks=L, bounds=(0, 0, 8, 6)):
    """Every cell centre of the same grid, tested directly."""
    lo, hi = np.maximum(D - err, 0), D + err
    x0 = max(bounds[0], float(np.max(landmarks[:, 0] - hi)))
    y0 = max(bounds[1], float(np.max(landmarks[:, 1] - hi)))
    x1 = min(bounds[2], float(np.min(landmarks[:, 0] + hi)))
    y1 = min(bounds[3], float(np.min(landmarks[:, 1] + hi)))
    n = 2 ** 5  # the coarse level is 32 cells of res: the grid covers [x0, x0 + k * 32 * res)
    nx, ny = int(np.ceil((x1 - x0) / (res * n))) * n, int(np.ceil((y1 - y0) / (res * n))) * n
    gx, gy = np.meshgrid(x0 + (np.arange(nx) + 0.5) * res, y0 + (np.arange(ny) + 0.5) * res, indexing="ij")
    c = np.column_stack([gx.ravel(), gy.ravel()])
    d2 = ((c[:, None, :] - landmarks[None]) ** 2).sum(2)
    keep = ((d2 > lo**2) & (d2 < hi**2)).all(1)
    return c[keep]


def as_set(cells, res):
    return {tuple(v) for v in np.rint(cells / res * 2).astype(int)}


def test_coarse_to_fine_finds_exactly_the_brute_force_cells():
    rng = np.random.default_rng(0)
    D = exact() + rng.normal(0, 0.05, len(L))
    est = Region(err=0.15, step=0.05, resolution=0.04, coarse=1.28).fit(ranges_obs(D), rect_site())
    assert est.status_ == "ok"
    assert est.err_ == pytest.approx(0.15)
    want = brute_force(D, 0.15, 0.04)
    assert len(want) > 10
    assert as_set(est.region_.cells, 0.04) == as_set(want, 0.04)


def test_noiseless_ranges_give_the_truth_within_a_cell():
    est = Region(resolution=0.01).fit(ranges_obs(exact()))
    assert est.status_ == "ok" and est.err_ == pytest.approx(0.05)
    assert np.hypot(*(est.position_ - TRUTH)) < 0.01
    r = est.region_
    assert r.area == pytest.approx(len(r.cells) * 1e-4)
    x0, y0, x1, y1 = r.bounds
    assert x0 < TRUTH[0] < x1 and y0 < TRUTH[1] < y1
    assert r.n_clusters == 1 and len(r.cluster_cells) == len(r.cells)
    assert np.allclose(est.residuals_, 0, atol=0.01)


def test_err_grows_until_the_region_is_not_empty():
    D = exact() + np.array([0.3, -0.3, 0.3, -0.3, 0.3])
    est = Region(err=0.05, step=0.05).fit(ranges_obs(D))
    assert est.status_ == "ok" and est.err_ > 0.2
    assert est.region_.err_used == est.err_
    est = Region(err=0.05, step=0.05, max_err=0.1).fit(ranges_obs(D))
    assert est.status_ == "no_solution"
    assert est.message_ == "Region: no floor point lies within err=0.1 m of all 5 range circles"


def test_only_the_free_floor_counts():
    box = Landmark("crate", TRUTH[0], TRUTH[1], 0.0, 0.3, 0.3, 0.5)
    est = Region(err=0.2).fit(ranges_obs(exact()), rect_site([box]))
    site = rect_site([box])
    assert est.status_ == "ok" and site.is_free(est.region_.cells).all()
    free = Region(err=0.2).fit(ranges_obs(exact()))
    assert len(est.region_.cells) < len(free.region_.cells)


def test_two_landmarks_give_two_lobes_and_the_site_removes_the_one_outside():
    two = np.array([[2.0, 5.0], [6.0, 5.0]])
    truth = np.array([3.0, 1.5])
    obs = ranges_obs(exact(two, truth), two)
    est = Region(err=0.05).fit(obs)  # two lobes of the same size, nothing to tell them apart
    assert est.status_ == "degenerate" and est.region_.n_clusters == 2 and est.region_.chosen == -1
    assert re.search(r"Region: mirror ambiguity: 2 solutions .*\(no site given to decide\).* \(clusters of "
                     r"\d+, \d+ cells\)", est.message_)
    # the bearings tell the mirror images apart (they reverse the landmarks' order)
    b = [math.atan2(y - truth[1], x - truth[0]) - math.pi / 2 for x, y in two]
    est = Region(err=0.05).fit([replace(o, bearing=bi) for o, bi in zip(obs, b)])
    assert est.status_ == "ok" and np.hypot(*(est.position_ - truth)) < 0.02
    assert any(f.startswith("clusters:2") for f in est.flags_)
    est = Region(err=0.05).fit(obs, rect_site())
    assert est.region_.n_clusters == 1
    assert np.hypot(*(est.position_ - truth)) < 0.02


def test_refining_stops_at_a_coarser_level_rather_than_exhaust_memory():
    est = Region(err=1.0, max_cells=2000).fit(ranges_obs(exact()))
    assert est.status_ == "ok" and est.region_.resolution > 0.01
    assert any(f.startswith("coarsened") for f in est.flags_)


def test_parameters_are_checked():
    with pytest.raises(ValueError, match=re.escape("resolution must be positive. Got 0 instead.")):
        Region(resolution=0).fit(ranges_obs(exact()))
    with pytest.raises(ValueError, match=r"err must lie in \[0, max_err=1.0\]. Got 2.0 instead."):
        Region(err=2.0, max_err=1.0).fit(ranges_obs(exact()))
    est = Region().fit(ranges_obs(exact()[:1], L[:1]))
    assert est.status_ == "too_few_landmarks" and est.message_ == "Region: 2 landmarks needed, 1 given"
