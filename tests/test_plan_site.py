"""lwb plan-site: the per-pose prediction against the associator, the plan's maps, and placement."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from cut_frames import frames_with_cuts

from workbench.core.camera import Pose, load_camera
from workbench.core.detection import DetectedBox
from workbench.core.errors import ConfigError, InputError
from workbench.core.landmark import Landmark
from workbench.core.site import Site, load_site
from workbench.localize.association.associator import Associator
from workbench.localize.planning import PlanSettings, predict_poses
from workbench.localize.planning.grid import plan_site
from workbench.localize.planning.placement import BUILT_IN, Item, add_landmarks, candidates, load_catalogue
from workbench.localize.planning.views import ViewModel
from workbench.localize.ranging.projective import whole_boxes
from workbench.localize.ranging.types import RangingSettings

CAMERA = load_camera("robot-cam")
CLINIC = load_site("clinic")
FLOOR = np.array([[0, 0], [12, 0], [12, 6], [0, 6]], dtype=float)


def _sign(cls: str, x: float, id: str = "") -> Landmark:
    """A sign on the north wall (y = 6) facing south."""
    return Landmark(cls, x, 5.98, 1.2, 0.4, 0.04, 0.4, 0.0, "wall", id=id or cls)


def twin_site() -> Site:
    """Two identical pairs of signs 6 m apart along one wall: every view of one pair has a twin."""
    lms = [_sign("a", 2.0, "a1"), _sign("b", 3.5, "b1"), _sign("a", 8.0, "a2"), _sign("b", 9.5, "b2")]
    return Site("twins", FLOOR, tuple(lms))


def unique_site() -> Site:
    return Site("unique", FLOOR, (_sign("a", 2.0), _sign("b", 3.5), _sign("c", 8.0), _sign("d", 9.5)))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"grid": 0}, r"grid must be a positive number\. Got 0 instead"),
        ({"headings": 0}, r"headings must be an integer from 1 to 360\. Got 0 instead"),
        ({"headings": 2.5}, r"headings must be an integer"),
        ({"sigma_h_rel": -0.1}, r"sigma_h_rel must be a number >= 0\. Got -0\.1 instead"),
        ({"ambiguity_ratio": 0.5}, r"ambiguity_ratio must be >= 1\. Got 0\.5 instead"),
        ({"max_bound": float("nan")}, r"max_bound must be a positive number"),
    ],
)
def test_settings_refuse_bad_values(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        PlanSettings(**kwargs)


def test_usable_boxes_are_the_whole_boxes_in_view():
    rng = np.random.default_rng(3)
    vm = ViewModel(CLINIC, CAMERA, PlanSettings(min_box_px=8.0, border_margin=2.0))
    X = np.column_stack([rng.uniform(0.5, 29.5, 60), rng.uniform(0.5, 13.5, 60), rng.uniform(-3, 3, 60)])
    X = X[CLINIC.is_free(X[:, :2], 0.3)]
    v = vm.views(X)
    for k, x in enumerate(X):
        want = {lm.id for lm, b in whole_boxes(CLINIC, CAMERA, Pose(*x)) if min(b.width, b.height) >= 8.0}
        got = {CLINIC.landmarks[i].id for i in np.flatnonzero(v.usable[k])}
        cut = got - want  # besides the whole boxes: boxes cut at one or two borders, not opposite ones
        for i in [CLINIC.landmarks.index(lm) for lm in CLINIC.landmarks if lm.id in cut]:
            b = v.boxes[k, i]
            left, right, top, bottom = b[0] <= 2.0, b[2] >= 638.0, b[1] <= 2.0, b[3] >= 478.0
            assert (left or right or top or bottom) and not (left and right) and not (top and bottom)
        assert want <= got


@pytest.mark.parametrize(
    ("box", "usable"),
    [
        ((100, 100, 200, 200), True),
        ((-50, 100, 60, 200), True),  # cut at the left: its right edge and height are in view
        ((600, 100, 700, 200), True),  # cut at the right
        ((100, -10, 200, 200), True),  # cut at the top: its bottom edge and its sides are in view
        ((-50, 300, 200, 490), True),  # cut at the left and the bottom
        ((-50, 100, 700, 200), False),  # cut at both sides
        ((100, -10, 200, 490), False),  # cut above and below
        ((-50, 100, 3, 200), False),  # what is in view is narrower than min_box_px
        ((-50, 100, 20, 200), False),  # ... than CUT_MIN_PX: a sliver is neither labelled nor detected
        ((30, 100, 50, 200), True),  # a whole box needs min_box_px only
    ],
)
def test_a_box_cut_at_one_or_two_borders_is_usable(box, usable):
    vm = ViewModel(CLINIC, CAMERA, PlanSettings(min_box_px=8.0, border_margin=2.0))
    assert bool(vm.whole(np.array([box], dtype=float))[0]) is usable


def test_twin_pairs_are_ambiguous_and_unique_ones_localize():
    X = np.array([[2.75, 2.0, math.pi / 2], [8.75, 2.0, math.pi / 2]])
    twins = predict_poses(twin_site(), CAMERA, X)
    assert list(twins.status) == ["ambiguous", "ambiguous"]
    assert (twins.lookalikes >= 1).all()
    np.testing.assert_allclose(twins.lookalike_at[0], [8.75, 2.0], atol=0.05)
    unique = predict_poses(unique_site(), CAMERA, X)
    assert list(unique.status) == ["ok", "ok"] and (unique.lookalikes == 0).all()
    assert (unique.bound > 0).all() and (unique.bound <= PlanSettings().max_bound).all()


def test_a_pose_facing_away_fails():
    p = predict_poses(unique_site(), CAMERA, np.array([[3.0, 3.0, -math.pi / 2]]))
    assert p.status[0] == "failed" and p.n_boxes[0] == 0 and math.isnan(p.bound[0])


def test_the_prediction_agrees_with_the_associator_on_projected_boxes():
    """The associator on each pose's own projected boxes (cut ones too) localizes where the plan says it
    will (``ok``), and not where it says it will not (ambiguous and failed are both not localized: a pair
    along one line is too loose for the plan, and the associator may find its twin)."""
    rng = np.random.default_rng(11)
    site = twin_site()
    X = np.column_stack(
        [rng.uniform(0.5, 11.5, 40), rng.uniform(0.5, 4.0, 40), rng.normal(math.pi / 2, 0.4, 40)]
    )
    pred = predict_poses(site, CAMERA, X, PlanSettings(min_box_px=8.0, border_margin=2.0))
    assoc = Associator(site, CAMERA, ranging=RangingSettings(sigma_h_rel=0.03, sigma_u_rel=0.02))
    agree = 0
    for k, x in enumerate(X):
        whole, cut = frames_with_cuts(site, CAMERA, Pose(*x))
        dets = [DetectedBox(lm.class_name, b) for lm, b in whole + cut]
        agree += (assoc.fit(dets, image_size=CAMERA.image_size).status_ == "ok") == (pred.status[k] == "ok")
    assert agree >= 0.9 * len(X)


def test_plan_maps_and_totals_on_the_twin_site():
    plan = plan_site(twin_site(), CAMERA, PlanSettings(grid=0.5, headings=8))
    assert plan.planned.shape == plan.localized.shape == (24, 12)
    t = plan.totals
    assert t["poses"] == int(plan.planned.sum()) * 8
    assert math.isclose(t["localized"] + t["ambiguous"] + t["failed"], 1.0)
    assert t["ambiguous"] > 0 and plan.stretches
    assert np.nanmax(plan.localized) <= 1.0 and np.isnan(plan.localized[~plan.planned]).all()


def test_candidates_never_hang_in_a_door_or_inside_a_landmark():
    cands = candidates(CLINIC, BUILT_IN[:1])
    assert cands
    for w in CLINIC.walls:
        for o in w.openings:
            for lm in cands:  # no footprint corner over a door's span of its wall
                pts = lm.footprint()
                a, b = w.points[0], w.points[-1]
                d = (b - a) / np.linalg.norm(b - a)
                t = (pts - a) @ d
                off = np.abs((pts - a) @ np.array([-d[1], d[0]]))
                assert not ((off < w.thickness / 2 + 0.1) & (t > o.start) & (t < o.end)).any(), lm.id
    above = 0
    for lm in cands:  # inside another: footprints and heights overlapping (a picture may hang over a bed)
        for other in CLINIC.landmarks:
            if other.contains(lm.footprint(), margin=0.05).any():
                assert lm.z >= other.z + other.height or other.z >= lm.z + lm.height, (lm.id, other.id)
                above += 1
    assert above  # the wall over the beds is used


def test_adding_landmarks_raises_the_predicted_share():
    site = twin_site()
    s = PlanSettings(grid=0.5, headings=8)
    planned, picks = add_landmarks(site, CAMERA, 2, settings=s)
    assert len(picks) == 2 and len(planned.landmarks) == len(site.landmarks) + 2
    assert {p["class"] for p in picks}.isdisjoint(site.classes)
    before, after = plan_site(site, CAMERA, s).totals, plan_site(planned, CAMERA, s).totals
    assert after["localized"] > before["localized"]


def test_the_swap_pass_never_loses_and_names_the_placed_in_order():
    from workbench.localize.planning.placement import APART, scoring_poses
    from workbench.localize.planning.predict import predict_poses

    site, s = twin_site(), PlanSettings(grid=0.5, headings=8)
    X, _ = scoring_poses(site, s)
    shares = {}
    for refine in (False, True):
        planned, picks = add_landmarks(site, CAMERA, 3, settings=s, refine=refine)
        shares[refine] = predict_poses(planned, CAMERA, X, s, sees=None).p_localized.mean()
        names = sorted(p["class"] for p in picks)
        bases = {n.rsplit("_", 1)[0] for n in names}
        assert names == sorted(f"{b}_{k}" for b in bases for k in range(1, 1 + sum(
            n.rsplit("_", 1)[0] == b for n in names)))
        xy = np.array([[p["x"], p["y"]] for p in picks])
        assert (np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))[np.triu_indices(len(xy), 1)]
                >= APART - 1e-9).all()
        assert {p["id"] for p in picks} <= {lm.id for lm in planned.landmarks}
    assert shares[True] >= shares[False] - 1e-9


def test_a_swap_moves_a_poorly_placed_landmark_where_it_gains_more():
    from workbench.localize.planning.placement import (
        _Greedy,
        _trial,
        candidate_views,
        candidates,
        firm_boxes,
        scoring_poses,
    )
    from workbench.localize.planning.predict import predict_poses
    from workbench.localize.planning.views import ViewModel

    site, s = twin_site(), PlanSettings(grid=0.5, headings=8)
    X, sees = scoring_poses(site, s)
    cands = candidates(site, BUILT_IN)
    vm = ViewModel(site, CAMERA, s)
    g = _Greedy(site, CAMERA, s, X, cands, candidate_views(vm, ViewModel(site, CAMERA, s, landmarks=cands),
                                                          X, sees))
    g.loc = predict_poses(site, CAMERA, X, s, sees=sees, model=vm).p_localized.copy()
    g.nbox = firm_boxes(vm, X, sees)
    approx = ((1.0 - g.loc) * (g.nbox >= 1)) @ g.V
    worst = int(np.flatnonzero(approx > 0)[np.argmin(approx[approx > 0])])  # reaches the fewest poses
    trial = _trial(site, CAMERA, s, X, g.V[:, worst], g.loc, cands[worst])
    g.placed.append((g._commit(trial, worst), worst))
    g.picks.append({"id": g.placed[0][0].id})
    before = g.loc.sum()
    g.swap(0)
    assert g.placed[0][1] != worst and "moved_from" in g.picks[0]
    assert g.loc.sum() > before
    again = predict_poses(g.site, CAMERA, X, s).p_localized.sum()
    assert again == pytest.approx(g.loc.sum(), rel=1e-6)  # the state is the site's prediction


def test_an_instance_of_an_existing_class_gets_a_new_id():
    _, picks = add_landmarks(
        twin_site(), CAMERA, 1, (Item("extra", 0.4, 0.4, 0.04, 1.2, "a"),), PlanSettings(grid=0.5, headings=8)
    )
    assert picks and picks[0]["class"] == "a" and picks[0]["id"] == "a-planned-1"


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[]", "items"),
        ("- {name: p, width: 0.5, height: 0.5, depth: 0.01}", "items[0].z"),
        ("- {name: p, width: -1, height: 0.5, depth: 0.01, z: 1}", "items[0].width"),
        ("- {name: 'a b', width: 1, height: 0.5, depth: 0.01, z: 1}", "items[0].name"),
        ("- {name: p, width: 1, height: 0.5, depth: 0.01, z: 1, colour: red}", "items[0].colour"),
    ],
)
def test_a_bad_catalogue_names_the_field(tmp_path, text, field):
    path = tmp_path / "cat.yaml"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        load_catalogue(path)
    assert field in str(err.value) and "cat.yaml" in str(err.value)


def test_the_command_writes_maps_csv_html_and_the_planned_site(tmp_path, capsys):
    from workbench.app.cli import main

    site = tmp_path / "twins.yaml"
    from workbench.core.site import save_site

    save_site(twin_site(), site)
    out = tmp_path / "plan"
    assert (
        main(
            [
                "plan-site",
                str(site),
                "robot-cam",
                "--out",
                str(out),
                "--grid",
                "0.5",
                "--headings",
                "4",
                "--add",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    names = {p.name for p in out.iterdir()}
    assert {
        "index.html",
        "plan.png",
        "plan.csv",
        "plan-planned.png",
        "before-after.png",
        "plan-planned.csv",
        "totals.json",
        "site-planned.yaml",
    } <= names
    totals = json.loads((out / "totals.json").read_text())
    assert totals["planned site"]["localized"] >= totals["site"]["localized"]
    assert len(load_site(out / "site-planned.yaml").landmarks) == 5
    assert "data:image/png;base64," in (out / "index.html").read_text()


def test_negative_information_rules_out_a_twin_that_would_see_more():
    site = Site("twins+", FLOOR, (*twin_site().landmarks, _sign("c", 8.75)))
    X = np.array([[2.75, 2.0, math.pi / 2]])
    assert predict_poses(site, CAMERA, X).status[0] == "ambiguous"
    assert predict_poses(site, CAMERA, X, PlanSettings(negative_information=True)).status[0] == "ok"
