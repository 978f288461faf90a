"""Data association: boxes of look-alike landmarks assigned to their instances, with the pose and rivals."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose
from workbench.core.detection import DetectedBox
from workbench.core.errors import ConfigError
from workbench.core.site import Landmark, Site, load_site

pytestmark = pytest.mark.skipif(
    not hasattr(Site, "instances"), reason="needs the repeated-landmark site schema (issue 16, item 1)"
)

from cut_frames import frames_with_cuts, part_in_view  # noqa: E402

from workbench.localize.association.associator import AssociationSettings, Associator  # noqa: E402
from workbench.localize.association.hypotheses import project_rows  # noqa: E402
from workbench.localize.ranging.boxes import observations_from_boxes  # noqa: E402
from workbench.localize.ranging.projective import project_box, whole_boxes  # noqa: E402
from workbench.localize.solvers.registry import Ransac  # noqa: E402

CAMERA = Camera("test-cam", 640, 480, 525.0, 525.0, 319.5, 239.5, mount_height=1.2)


def _room(ox: float, tag: str) -> list[Landmark]:
    """One ward of the test building, its west wall at ``x = ox``: the same five look-alikes in each."""
    return [
        Landmark("exit_sign", ox + 3.0, 7.98, 2.0, 0.40, 0.04, 0.30, 0.0, "wall", id=f"exit-{tag}"),
        Landmark("bed", ox + 2.0, 6.2, 0.0, 2.0, 0.9, 0.6, math.pi / 2, id=f"bed-{tag}1"),
        Landmark("bed", ox + 4.0, 6.2, 0.0, 2.0, 0.9, 0.6, math.pi / 2, id=f"bed-{tag}2"),
        Landmark("hand_sanitizer", ox + 5.0, 7.98, 1.1, 0.15, 0.04, 0.30, 0.0, "wall", id=f"sanitizer-{tag}"),
        Landmark("fire_extinguisher", ox + 0.5, 7.5, 0.0, 0.25, 0.25, 0.6, id=f"extinguisher-{tag}"),
    ]


def building() -> Site:
    """12 x 8 m: a corridor (y < 2) with a desk and a vending machine, two identical wards north of it
    (x < 6 and x > 6) with a door each; only ward a has a clock (on its west wall)."""
    from workbench.core.site import Opening, Room, Wall

    landmarks = [
        *_room(0.0, "a"),
        *_room(6.0, "b"),
        Landmark("clock", 0.02, 5.0, 1.9, 0.35, 0.04, 0.35, math.pi / 2, "wall", id="clock-a"),
        Landmark("reception_desk", 3.0, 0.8, 0.0, 1.6, 0.6, 1.0),
        Landmark("vending_machine", 9.0, 0.45, 0.0, 0.9, 0.8, 1.8, math.pi),
    ]
    walls = (
        Wall(np.array([[0.0, 2.0], [12.0, 2.0]]), openings=(Opening(4.5, 5.4), Opening(10.5, 11.4))),
        Wall(np.array([[6.0, 2.0], [6.0, 8.0]])),
    )
    rooms = (
        Room("corridor", np.array([[0, 0], [12, 0], [12, 2], [0, 2]], dtype=float)),
        Room("ward-a", np.array([[0, 2], [6, 2], [6, 8], [0, 8]], dtype=float)),
        Room("ward-b", np.array([[6, 2], [12, 2], [12, 8], [6, 8]], dtype=float)),
    )
    floor = np.array([[0, 0], [12, 0], [12, 8], [0, 8]], dtype=float)
    return Site("test-building", floor, tuple(landmarks), walls=walls, rooms=rooms)


def frame(
    site: Site,
    pose: tuple[float, float, float],
    rng: np.random.Generator | None = None,
    sigma_px: float = 0.5,
) -> tuple[list[DetectedBox], list[str]]:
    """The whole boxes (none cut by the border, none hidden by a wall, no sign seen from behind) of the
    landmarks seen from ``pose``, their edges jittered by ``sigma_px`` with ``rng``; and their ids."""
    dets, ids = [], []
    for lm, box in whole_boxes(site, CAMERA, Pose(*pose)):
        if rng is not None:
            box = Box(*(box.to_array() + rng.normal(0.0, sigma_px, 4)))
        dets.append(DetectedBox(lm.class_name, box))
        ids.append(lm.id)
    return dets, ids


# ward a, looking north-west: the clock, a bed, the extinguisher and the exit sign (ward b has no clock)
CLOCK_VIEW = (4.5, 3.0, 2.3)
# ward a, looking north: what ward b shows from (9.0, 2.5) too
SYMMETRIC_VIEW = (3.0, 2.5, math.pi / 2)


def _ward(landmark_id: str) -> str:
    return landmark_id.split("-")[1][0]


def _error(est: Associator, pose: tuple[float, float, float]) -> float:
    return float(np.hypot(*(est.position_ - pose[:2])))


@pytest.mark.parametrize("rng", [None, np.random.default_rng(7)], ids=["exact", "noisy"])
def test_assigns_each_box_to_its_instance_and_fits_the_pose(rng):
    site = building()
    dets, truth = frame(site, CLOCK_VIEW, rng)
    assert len(dets) >= 4 and "clock-a" in truth
    est = Associator(site, CAMERA).fit(dets)
    assert est.status_ == "ok", est.message_
    assert est.assignment_ == truth
    assert _error(est, CLOCK_VIEW) < (0.01 if rng is None else 0.1)
    assert abs(est.heading_ - CLOCK_VIEW[2]) < (1e-3 if rng is None else 0.02)
    assert est.covariance_.shape == (3, 3) and np.all(np.isfinite(est.covariance_))
    assert est.alternatives_[0][2] == 0.0 and all(alt[2] <= 0 for alt in est.alternatives_)
    assert {o.landmark for o in est.observations_} == set(truth)


def test_two_identical_wards_are_ambiguous():
    site = building()
    dets, truth = frame(site, SYMMETRIC_VIEW)
    assert len(dets) >= 4 and {_ward(t) for t in truth} == {"a"}
    est = Associator(site, CAMERA).fit(dets)
    assert est.status_ == "ambiguous", est.message_
    (best, _, _), (runner_up, _, llr) = est.alternatives_[:2]
    twin = (SYMMETRIC_VIEW[0] + 6.0, SYMMETRIC_VIEW[1])
    found = sorted([best[:2], runner_up[:2]])
    np.testing.assert_allclose(found, [SYMMETRIC_VIEW[:2], twin], atol=0.05)
    assert llr > -math.log(100.0)
    # each explanation names its own ward's instances
    assert sorted("".join(sorted({_ward(i) for i in alt[1] if i})) for alt in est.alternatives_[:2]) == [
        "a",
        "b",
    ]


def test_a_prior_resolves_the_twin_wards():
    site = building()
    dets, truth = frame(site, SYMMETRIC_VIEW)
    prior = (3.2, 2.4, math.pi / 2, 1.0, 0.3)
    est = Associator(site, CAMERA, prior=prior).fit(dets)
    assert est.status_ == "ok", est.message_
    assert est.assignment_ == truth
    assert _error(est, SYMMETRIC_VIEW) < 0.02


def test_one_box_fails_without_raising():
    site = building()
    dets, _ = frame(site, CLOCK_VIEW)
    est = Associator(site, CAMERA).fit(dets[:1])
    assert est.status_ == "failed"
    assert "two boxes" in est.message_
    assert est.assignment_ == [None]
    assert np.isnan(est.position_).all() and est.heading_ is None


def test_clutter_and_unknown_classes_are_left_unassigned():
    site = building()
    dets, truth = frame(site, CLOCK_VIEW, np.random.default_rng(3))
    extra = [
        DetectedBox("bed", Box(20.0, 300.0, 90.0, 330.0)),
        DetectedBox("stretcher", Box(400, 200, 440, 260)),
    ]
    est = Associator(site, CAMERA).fit(dets + extra)
    assert est.status_ == "ok", est.message_
    assert est.assignment_ == [*truth, None, None]
    assert _error(est, CLOCK_VIEW) < 0.1


def test_unique_classes_give_todays_answer():
    """On a site of one landmark per class the pose is the one the RANSAC solver finds today."""
    site = load_site("ward")
    pose = (1.5, 1.5, 0.7)
    dets, truth = frame(site, pose, np.random.default_rng(11))
    assert len(dets) >= 3
    obs, _ = observations_from_boxes(dets, CAMERA, site)
    today = Ransac().fit(obs, site)
    est = Associator(site, CAMERA).fit(dets)
    assert est.status_ == "ok", est.message_
    assert est.assignment_ == truth
    np.testing.assert_allclose(est.position_, today.position_, atol=1e-3)
    assert abs(est.heading_ - today.heading_) < 1e-3


def test_projected_rows_match_project_box():
    site = building()
    lms = site.landmarks[:5]
    poses = np.array([[3.0, 2.6, 1.5], [4.5, 3.0, 2.3], [2.0, 3.0, 1.2], [3.5, 3.5, 1.8], [1.0, 3.0, 1.0]])
    h, u, _ = project_rows(CAMERA, np.array([lm.corners() for lm in lms]), poses[:, :2], poses[:, 2])
    for lm, (x, y, th), hk, uk in zip(lms, poses, h, u):
        box = project_box(lm, CAMERA, Pose(x, y, th), clip=False)
        assert box is not None
        assert hk == pytest.approx(box.height, abs=1e-9)
        assert uk == pytest.approx(box.center[0], abs=1e-9)


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"gate_sigma": 0.0}, "gate_sigma"),
        ({"ambiguity_ratio": 0.5}, "ambiguity_ratio"),
        ({"ambiguity_distance": -1.0}, "ambiguity_distance"),
        ({"max_hypotheses": 0}, "max_hypotheses"),
        ({"prior": (1.0, 2.0, 0.0)}, "prior"),
        ({"prior": (1.0, 2.0, 0.0, 0.0, 0.1)}, "prior"),
        ({"loss": "hubr"}, r"loss must be one of .*Did you mean .huber.\?"),
        ({"f_scale": 0.0}, "f_scale"),
    ],
)
def test_bad_parameters_are_refused(params, match):
    params = dict(params)
    prior = params.pop("prior", None)
    with pytest.raises(ConfigError, match=match):
        Associator(building(), CAMERA, settings=AssociationSettings(**params), prior=prior).fit([])


def test_timing_eight_boxes(capsys):
    """Association plus pose with eight boxes (five seen, three clutter of repeated classes); printed,
    not asserted: the machine's load decides."""
    site = building()
    rng = np.random.default_rng(5)
    dets, _ = frame(site, SYMMETRIC_VIEW, rng)
    clutter = [
        DetectedBox(c, Box(x, 250.0, x + 40.0, 250.0 + hgt))
        for c, x, hgt in [("bed", 30.0, 25.0), ("exit_sign", 500.0, 12.0), ("fire_extinguisher", 200.0, 30.0)]
    ]
    dets = (dets + clutter)[:8]
    est = Associator(site, CAMERA)
    est.fit(dets)  # warm
    n = 20
    t0 = time.perf_counter()
    for _ in range(n):
        est.fit(dets)
    ms = (time.perf_counter() - t0) / n * 1e3
    with capsys.disabled():
        print(
            f"\nassociation + pose, {len(dets)} boxes: {ms:.1f} ms/frame ({est.n_hypotheses_} hypotheses, "
            f"status {est.status_})"
        )


def test_timing_clinic_corridor(capsys):
    """The same on the clinic preset's corridor (periodic doors: the hard case), printed, not asserted."""
    try:
        site = load_site("clinic")
    except Exception as exc:  # the preset is issue 16's item 2, written beside this module
        pytest.skip(f"no clinic preset yet: {exc}")
    pose = (7.0, 7.0, 0.0)
    dets, truth = frame(site, pose, np.random.default_rng(2))
    dets, truth = dets[:8], truth[:8]
    est = Associator(site, CAMERA)
    est.fit(dets)
    n = 10
    t0 = time.perf_counter()
    for _ in range(n):
        est.fit(dets)
    ms = (time.perf_counter() - t0) / n * 1e3
    right = sum(a == t for a, t in zip(est.assignment_, truth))
    with capsys.disabled():
        print(
            f"\nclinic corridor, {len(dets)} boxes: {ms:.1f} ms/frame ({est.n_hypotheses_} hypotheses, "
            f"status {est.status_}, {right}/{len(truth)} assigned right, error "
            f"{_error(est, pose):.3f} m)"
        )


# --- the batched refinement and the free-floor test are today's one-at-a-time answers ---------------


def _reference_gauss_newton(a, x0, prior=None, loss="soft_l1", f_scale=3.0, steps=8):
    """The one-hypothesis damped Gauss-Newton the batch replaced, as it was."""
    from workbench.localize.association.hypotheses import with_prior
    from workbench.localize.solvers.pixel import PixelModel, robust

    model = PixelModel(a, 1.0, 0.005)

    def stacked(x):
        r1, J1 = model.range_rows(x[:2])
        r2, J2 = model.bearing_rows(x[:2], x[2])
        J = np.zeros((len(r1) + len(r2), 3))
        J[: len(r1), :2], J[len(r1) :] = J1, J2
        rt, g = robust(np.concatenate([r1, r2]), loss, f_scale)
        return with_prior(prior, rt, g[:, None] * J, x)

    x, lam = np.asarray(x0, float).copy(), 1e-6
    r, J = stacked(x)
    for _ in range(steps):
        A = J.T @ J
        dx = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), -J.T @ r)
        r2, J2 = stacked(x + dx)
        if r2 @ r2 <= r @ r:
            x, r, J, lam = x + dx, r2, J2, lam * 0.1
            if np.abs(dx).max() < 1e-7:
                break
        else:
            lam *= 10
    return x, J


def _search_rows():
    """The clock view's rows and four of its search hypotheses (poses and assignments)."""
    from workbench.localize.association.hypotheses import build_rows

    site = building()
    dets, _ = frame(site, CLOCK_VIEW, np.random.default_rng(4))
    est = Associator(site, CAMERA)
    est.fit(dets)
    ranged = est.ranged_
    rows = build_rows(ranged, site, CAMERA, est._instances, est._settings("none"), est._corners)
    return site, rows, est._search(rows)


def test_stacked_rows_are_range_and_bearing_rows_at_each_pose():
    from workbench.localize.association.hypotheses import linearised

    site, rows, hyps = _search_rows()
    from workbench.localize.solvers.pixel import PixelModel

    a = linearised(rows, hyps[0].chosen[hyps[0].chosen >= 0], hyps[0].x, CAMERA, site)
    model = PixelModel(a, 1.0, 0.005)
    X = np.array([[4.4, 3.1, 2.2], [4.6, 2.9, 2.4], [3.0, 3.5, 1.9]])
    r, J = model.stacked_rows(X[:, :2], X[:, 2])
    for x, rk, Jk in zip(X, r, J):
        r1, J1 = model.range_rows(x[:2])
        r2, J2 = model.bearing_rows(x[:2], x[2])
        np.testing.assert_allclose(rk, np.concatenate([r1, r2]), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(Jk[: len(r1), :2], J1, rtol=1e-12, atol=1e-12)
        assert not Jk[: len(r1), 2].any()
        np.testing.assert_allclose(Jk[len(r1) :], J2, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("prior", [None, (4.4, 3.1, 2.2, 1.0, 0.3), (4.4, 3.1, None, 1.0, None)])
def test_batched_gauss_newton_matches_one_hypothesis_at_a_time(prior):
    from workbench.localize.association.refine import gauss_newton_batch, linearised_batch

    site, rows, hyps = _search_rows()
    # the search's hypotheses, each moved off its pose so that the steps have work to do
    X0 = np.array([h.x for h in hyps]) + np.array([0.05, -0.04, 0.02])
    sels = [h.chosen[h.chosen >= 0] for h in hyps]
    a, owner, ok = linearised_batch(rows, sels, X0, CAMERA, site)
    assert ok.all() and len(hyps) >= 2
    fit = gauss_newton_batch(a, owner, X0, prior=prior, loss="soft_l1", f_scale=3.0)
    for k in range(len(hyps)):
        ak = {key: v[owner == k] for key, v in a.items()}
        x, J = _reference_gauss_newton(ak, X0[k], prior)
        np.testing.assert_allclose(fit.X[k], x, atol=1e-9)
        np.testing.assert_allclose(fit.J[k].T @ fit.J[k], J.T @ J, rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("name", ["building", "clinic", "ward"])
def test_free_floor_is_site_is_free(name):
    from workbench.localize.association.refine import FreeFloor

    site = building() if name == "building" else load_site(name)
    x0, y0, x1, y1 = site.bounds
    pts = np.random.default_rng(1).uniform([x0 - 0.5, y0 - 0.5], [x1 + 0.5, y1 + 0.5], (4000, 2))
    pts = np.vstack([pts, site.positions(), site.floor])  # inside footprints, and on the floor's corners
    free = FreeFloor.from_site(site)
    np.testing.assert_array_equal(free(pts), site.is_free(pts))
    assert free(pts[:1]).shape == (1,)


@pytest.mark.parametrize(
    ("radius", "n", "scan"), [(0.5, 4, 512), (1.0, 16, 512), (0.2, 3, 10), (5.0, 8, 512)]
)
def test_spread_keeps_what_the_pose_by_pose_scan_kept(radius, n, scan):
    from workbench.localize.association.hypotheses import spread

    rng = np.random.default_rng(int(radius * 10) + n)
    P = np.vstack([rng.normal([3.0, 2.0], 0.05, (300, 2)), rng.uniform(0, 10, (300, 2))])
    order = rng.permutation(len(P))
    kept: list[int] = []
    for k in order[:scan]:
        if kept and np.min(np.hypot(*(P[kept] - P[k]).T)) < radius:
            continue
        kept.append(int(k))
        if len(kept) == n:
            break
    np.testing.assert_array_equal(spread(P, order, radius, n, scan), kept)


def test_a_cut_box_of_a_class_whose_instances_are_all_taken_is_left_unassigned():
    """A second, border-cut box of a class whose one instance already holds a box: nothing to name it
    (sight lines to no instance at all broke the broadcasting in the line-of-sight test)."""
    site = load_site("ward")
    cam = Camera("robot-cam", 640, 480, 525.0, 525.0, 319.5, 239.5, mount_height=1.2)
    for heading in np.linspace(0, 2 * math.pi, 24, endpoint=False):
        seen = whole_boxes(site, cam, Pose(4.0, 3.0, float(heading)))
        if len(seen) >= 3:
            break
    dets = [DetectedBox(lm.class_name, box) for lm, box in seen]
    dets.append(DetectedBox(seen[0][0].class_name, Box(0.0, 150.0, 40.0, 260.0)))  # cut by the left border
    est = Associator(site, cam).fit(dets)
    assert est.status_ == "ok", est.message_
    assert len(est.assignment_) == len(dets) and est.assignment_[-1] is None


def test_visible_boxes_are_the_clipped_hulls():
    """The box of a landmark's part in view is that of its projected hull clipped to the image."""
    from workbench.localize.association.projection import corner_pixels, visible_boxes

    site, rng, checked = building(), np.random.default_rng(11), 0
    lms = site.landmarks
    planes = np.ascontiguousarray(np.array([lm.corners() for lm in lms], float).transpose(2, 1, 0))
    for _ in range(300):
        x = np.array([rng.uniform(0.5, 11.5), rng.uniform(0.5, 7.5), rng.uniform(-math.pi, math.pi)])
        P, TH = np.tile(x[:2], (len(lms), 1)), np.full(len(lms), x[2])
        u, v, behind = corner_pixels(CAMERA, planes, P, TH)
        got = visible_boxes(CAMERA, planes, P, TH, (640, 480))
        for i in np.flatnonzero(~behind):
            hull = part_in_view(u[:, i], v[:, i], 640.0, 480.0)
            if len(hull) < 3:
                assert np.isnan(got[i]).all() or np.ptp(got[i, [0, 2]]) * np.ptp(got[i, [1, 3]]) < 1e-6
                continue
            np.testing.assert_allclose(got[i], [*hull.min(0), *hull.max(0)], atol=1e-6)
            checked += int((u[:, i].min() < 0) | (u[:, i].max() > 640) | (v[:, i].max() > 480))
    assert checked > 50


def test_a_box_cut_at_a_side_enters_the_fit_by_its_edge_in_view():
    """One whole box and one sign cut by the image border: two boxes, so the pose is fixed, and the cut
    box is named (left out, the frame would fail)."""
    site = building()
    found = None
    for x in np.arange(1.0, 11.0, 1.0):
        for y in np.arange(2.5, 7.5, 1.0):
            for th in np.linspace(-math.pi, math.pi, 24, endpoint=False):
                pose = Pose(float(x), float(y), float(th))
                if not site.is_free(np.array([[x, y]]), 0.3)[0]:
                    continue
                whole, cut = frames_with_cuts(site, CAMERA, pose, sides_only=True)
                if len(whole) == 1 and len(cut) == 1 and cut[0][0].mount == "wall":
                    found = pose, whole + cut
                    break
            if found:
                break
        if found:
            break
    assert found is not None
    pose, seen = found
    dets = [DetectedBox(lm.class_name, box) for lm, box in seen]
    est = Associator(site, CAMERA).fit(dets, image_size=(640, 480))
    # the test building's two wards are twins: the pose is found, and its twin makes it ambiguous
    assert est.status_ in ("ok", "ambiguous"), est.message_
    assert np.all(np.isfinite(est.covariance_))
    near = [(xy, ids) for (*xy, _), ids, _ in est.alternatives_ if math.dist(xy, (pose.x, pose.y)) < 0.05]
    assert near and near[0][1] == [lm.id for lm, _ in seen]
    before = Associator(site, CAMERA).fit(dets[:1], image_size=(640, 480))
    assert before.status_ == "failed"  # the whole box alone fixes nothing


def _cut_detections(site: Site, pose: Pose) -> tuple[list[DetectedBox], list[str]]:
    whole, cut = frames_with_cuts(site, CAMERA, pose)
    return [DetectedBox(lm.class_name, b) for lm, b in whole + cut], [lm.id for lm, _ in whole + cut]


def test_a_whole_box_and_a_cut_bed_seed_a_pose_on_the_ring():
    """A whole box puts the camera on a ring around its instance; the cut bed's part in view picks the
    heading (its own range, from its top edge, is metres off near the camera)."""
    from workbench.localize.association.cut import cut_row
    from workbench.localize.association.hypotheses import build_rows, ring_hypotheses

    site, pose = building(), Pose(1.25, 4.0, 1.9635)  # the extinguisher whole, a bed cut right and below
    dets, ids = _cut_detections(site, pose)
    assert ids == ["extinguisher-a", "bed-a1"]
    est = Associator(site, CAMERA)
    est.fit(dets, image_size=(640, 480))
    settings = est._settings("none")
    ranged = [cut_row(r, CAMERA, est._template, settings, (640, 480)) for r in est.ranged_]
    assert ranged[1].ok and set(ranged[1].cut) == {"right", "bottom"}
    rows = build_rows(ranged, site, CAMERA, est._instances, settings, est._corners, est._sight, (640, 480))
    S, P, TH = ring_hypotheses(rows, CAMERA, 3.0, est._free)
    true = [k for k, (a, c) in enumerate(S) if site.landmarks[rows.inst[a]].id == "extinguisher-a"
            and site.landmarks[rows.inst[c]].id == "bed-a1"]
    # a seed: the loose gates leave the ring flat over a few degrees, and the refinement finishes it
    assert any(math.dist(P[k], (pose.x, pose.y)) < 0.5 and abs(TH[k] - pose.theta) < 0.15 for k in true)


def test_a_pose_on_a_cut_box_in_a_twin_room_is_ambiguous_not_wrong():
    """Wards a and b are twins, and this frame shows no clock: the answer must name both (the search
    again from the fitted ranges finds the twin the cut box's loose seed missed)."""
    site, pose = building(), Pose(1.25, 4.0, 1.9635)
    dets, _ = _cut_detections(site, pose)
    est = Associator(site, CAMERA).fit(dets, image_size=(640, 480))
    assert est.status_ == "ambiguous", est.message_
    poses = [alt[0][:2] for alt in est.alternatives_]
    assert any(math.dist(p, (pose.x, pose.y)) < 0.05 for p in poses)
    assert any(math.dist(p, (pose.x + 6.0, pose.y)) < 0.05 for p in poses)


def test_the_fit_on_the_projection_converges_from_a_minimal_pairs_pose():
    from workbench.localize.association.cut import cut_row
    from workbench.localize.association.exact import refine_exact, residuals
    from workbench.localize.association.hypotheses import build_rows

    site, pose = building(), Pose(1.25, 3.0, 1.96)  # extinguisher and clock cut above, a bed cut below
    dets, ids = _cut_detections(site, pose)
    est = Associator(site, CAMERA)
    est.fit(dets, image_size=(640, 480))
    settings = est._settings("none")
    ranged = [cut_row(r, CAMERA, est._template, settings, (640, 480)) for r in est.ranged_]
    rows = build_rows(ranged, site, CAMERA, est._instances, settings, est._corners, est._sight, (640, 480))
    sel = np.array([int(np.flatnonzero((rows.det == j) & (rows.inst == site.landmarks.index(
        next(lm for lm in site.landmarks if lm.id == i))))[0]) for j, i in enumerate(ids)])
    assert rows.cut[sel].any()
    x0 = np.array([pose.x + 0.426, pose.y - 0.028, pose.theta + 0.1])  # a search pose, 0.43 m off
    x, J = refine_exact(rows, sel, x0, CAMERA, prior=None, loss="soft_l1", f_scale=3.0)
    assert math.dist(x[:2], (pose.x, pose.y)) < 0.01 and abs(x[2] - pose.theta) < 1e-3
    assert np.abs(residuals(rows, sel, x[None], CAMERA, None)).max() < 0.1
    assert np.all(np.isfinite(np.linalg.inv(J.T @ J)))


def test_a_landmark_beside_the_camera_is_in_view_through_the_near_plane():
    """A bed with corners behind the camera still shows its part in front: cut at the near plane, it
    reaches the image border."""
    from workbench.localize.association.projection import corner_pixels, visible_boxes

    bed = next(lm for lm in building().landmarks if lm.id == "bed-a1")
    planes = np.ascontiguousarray(np.asarray(bed.corners(), float)[None].transpose(2, 1, 0))
    P, TH = np.array([[bed.x + 0.2, bed.y - 0.9]]), np.array([math.pi / 2 + 0.6])
    _, _, behind = corner_pixels(CAMERA, planes, P, TH)
    box = visible_boxes(CAMERA, planes, P, TH, (640, 480))[0]
    assert behind[0] and np.all(np.isfinite(box))
    assert box[0] <= 1e-9 or box[2] >= 640 - 1e-9 or box[3] >= 480 - 1e-9
