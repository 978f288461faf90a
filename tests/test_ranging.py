"""Ranging: pinhole closed forms, the off-axis factor, centre offsets, the projective model and gating."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from workbench.core.boxes import Box
from workbench.core.camera import Calibration, Camera, Pose, load_camera
from workbench.core.detection import DetectedBox
from workbench.core.errors import ConfigError, InputError
from workbench.core.site import load_site, site_from_mapping
from workbench.localize.ranging.boxes import (
    RangingSettings,
    face_offset,
    floor_diameter,
    observations_from_boxes,
    off_axis_factor,
    project_box,
    provisional_pose,
    range_boxes,
    range_from_size,
    range_sigma,
)


def _camera(**over) -> Camera:
    kw = dict(name="c", width=640, height=480, fx=500.0, fy=500.0, cx=319.5, cy=239.5, mount_height=1.0)
    kw.update(over)
    return Camera(**kw)


def _site(**lm_over):
    lm = {"class": "post", "x": 5, "y": 3, "width": 0.4, "depth": 0.2, "height": 2.0}
    lm.update(lm_over)
    return site_from_mapping({
        "name": "t",
        "floor": {"width": 10, "depth": 6},
        "landmarks": [lm, {"class": "box", "x": 8, "y": 1, "width": 0.5, "depth": 0.5, "height": 1.5}],
    })


def _centred_box(cam: Camera, h: float, w: float = 40.0) -> Box:
    u, v = cam.cx + 0.5, cam.cy + 0.5
    return Box(u - w / 2, v - h / 2, u + w / 2, v + h / 2)


def test_range_from_size_closed_form():
    assert range_from_size(100.0, 2.0, 500.0) == pytest.approx(10.0)
    np.testing.assert_allclose(range_from_size([50, 200], 1.0, 500.0), [10.0, 2.5])
    with pytest.raises(ValueError, match=r"size_px must be positive and finite\. Got 0"):
        range_from_size(0, 1.0, 500.0)


def test_range_sigma_matches_finite_difference():
    f, H, h, s = 525.0, 1.8, 90.0, 1.0
    D = range_from_size(h, H, f)
    numeric = (range_from_size(h - 1e-4, H, f) - range_from_size(h + 1e-4, H, f)) / 2e-4 * s
    assert range_sigma(D, f, H, s) == pytest.approx(numeric, rel=1e-6)
    assert range_sigma(D, f, H, s) == pytest.approx(D**2 * s / (f * H))


def test_centred_box_ranges_by_pinhole_with_focal_choice():
    cam, site = _camera(fy=600.0), _site()
    box = _centred_box(cam, 120.0)
    assert off_axis_factor(cam, box) == pytest.approx(1.0, abs=1e-9)
    s = RangingSettings(offset="none")
    (r,) = range_boxes([DetectedBox("post", box)], cam, site, s)
    assert r.ok and r.range == pytest.approx(2.0 * 600 / 120) and r.bearing == pytest.approx(0, abs=1e-12)
    assert r.sigma_range == pytest.approx(r.range**2 / (600 * 2.0))
    # a detector's noise grows with the box: the proportional part adds to the fixed one as hypot
    (r,) = range_boxes([DetectedBox("post", box)], cam, site, RangingSettings(offset="none", sigma_h_rel=0.05,
                                                                           sigma_u=2.0, sigma_u_rel=0.0))
    assert r.sigma_range == pytest.approx(r.range**2 * np.hypot(1.0, 0.05 * 120) / (600 * 2.0))
    assert r.sigma_bearing == pytest.approx(2.0 / cam.fx)
    calibrated = cam.with_calibration(Calibration(focal_px={"post": 660.0}))
    (r,) = range_boxes([DetectedBox("post", box)], calibrated, site, s)
    assert r.focal_px == 660.0 and r.range == pytest.approx(2.0 * 660 / 120)
    (r,) = range_boxes([DetectedBox("post", box)], calibrated, site, RangingSettings(offset="none",
                                                                                  use_calibration=False))
    assert r.range == pytest.approx(10.0)
    # widths: W f / w with fx
    (r,) = range_boxes([DetectedBox("post", box)], cam, site,
                       RangingSettings(offset="none", dimension="width"))
    assert r.range == pytest.approx(0.4 * 500 / 40, rel=1e-3)


def test_huber_calibration_fit_ranges_with_its_offset():
    cam, site = _camera(), _site()
    cal = Calibration(method="huber", fits={"post": {"slope": 1000.0, "intercept": 5.0}})
    (r,) = range_boxes([DetectedBox("post", _centred_box(cam, 105.0))], cam.with_calibration(cal), site,
                       RangingSettings(offset="none"))
    assert r.range == pytest.approx(1000.0 / 100.0)


def test_off_axis_factor_is_one_over_cos_bearing_for_a_level_camera():
    cam = _camera()
    for u in (50.0, 200.0, 600.0):
        box = Box(u - 10, 200, u + 10, 280)
        b = math.atan2(cam.cx + 0.5 - u, cam.fx)
        assert off_axis_factor(cam, box) == pytest.approx(1 / math.cos(b), rel=1e-9)


@pytest.mark.parametrize("pitch", [0.0, math.radians(-8), math.radians(12)])
def test_off_axis_corrected_range_is_exact_for_a_thin_post(pitch):
    """A thin post (negligible footprint) anywhere in view is ranged exactly, pitch included."""
    cam = _camera(pitch=pitch)
    site = site_from_mapping({"floor": {"width": 10, "depth": 10}, "landmarks": [
        {"class": "pole", "x": 5, "y": 5, "width": 1e-4, "depth": 1e-4, "height": 2.2}]})
    lm = site.landmark("pole")
    for pose in (Pose(1.0, 2.0, math.atan2(3, 4) + 0.4), Pose(8.0, 1.0, math.atan2(4, -3) - 0.3)):
        box = project_box(lm, cam, pose)
        (r,) = range_boxes([DetectedBox("pole", box)], cam, site, RangingSettings(offset="none"))
        assert r.range == pytest.approx(np.hypot(*(pose.position - lm.position)), rel=1e-4)
        (plain,) = range_boxes([DetectedBox("pole", box)], cam, site, RangingSettings(offset="none",
                                                                                   off_axis=False))
        assert abs(plain.range - r.range) > 0.01  # the factor matters off-axis


def test_geometric_offset_face_on_and_at_45_degrees():
    site = _site(width=0.6, depth=0.3, yaw=0)
    lm = site.landmark("post")
    assert face_offset(lm, (0, -1)) == pytest.approx(0.15)  # the front face: depth / 2
    assert face_offset(lm, (1, 0)) == pytest.approx(0.3)  # the side: width / 2
    square = _site(width=0.5, depth=0.5, yaw=0).landmark("post")
    assert face_offset(square, (1, 1)) == pytest.approx(math.hypot(0.25, 0.25))  # half the diagonal
    # a thin sign at 45 degrees: its near edge stands (w/2) cos 45 + (d/2) sin 45 in front of the centre
    sign = _site(width=1.0, depth=0.04, yaw=30).landmark("post")
    u = np.array([math.sin(math.radians(30 + 45)), -math.cos(math.radians(30 + 45))])
    assert face_offset(sign, u) == pytest.approx((0.5 + 0.02) * math.sqrt(0.5))
    with pytest.raises(ValueError, match="toward_camera must be a non-zero vector"):
        face_offset(lm, (0, 0))


def test_offsets_added_to_the_face_range():
    cam, site = _camera(), _site()
    box = _centred_box(cam, 100.0)
    hint = Pose(5.0, 0.0, math.pi / 2)  # straight in front of the post's front face
    face = range_boxes([DetectedBox("post", box)], cam, site, RangingSettings(offset="none"))[0].range
    geo = range_boxes([DetectedBox("post", box)], cam, site, RangingSettings(offset="geometric"),
                      pose_hint=hint)[0]
    ref = range_boxes([DetectedBox("post", box)], cam, site, RangingSettings(offset="reference"))[0]
    assert geo.offset_method == "geometric (pose hint)"
    assert geo.range == pytest.approx(face + 0.1)
    assert ref.range == pytest.approx(face + site.landmark("post").reference_offset())
    # without any viewing direction a floor landmark falls back to the reference offset, and says so
    for method in ("geometric", "projective"):
        alone = range_boxes([DetectedBox("post", box)], cam, site, RangingSettings(offset=method))[0]
        assert alone.offset_method == "reference (no viewing direction known)"


def _views(site, cam, pose):
    return [DetectedBox(lm.class_name, b, 0.9) for lm in site
            if (b := project_box(lm, cam, pose)) is not None]


@pytest.mark.parametrize(("where", "pinhole_misses"), [((2.5, 3.5, -20), 0), ((6.0, 2.0, 120), 1)])
def test_projective_model_ranges_landmarks_below_and_above_the_camera(where, pinhole_misses):
    """Boxes of landmarks that do not span the camera height (a cabinet, a high sign) come out right."""
    site, cam = load_site("ward"), load_camera("robot-cam")
    pose = Pose(where[0], where[1], math.radians(where[2]))
    dets = _views(site, cam, pose)
    proj = range_boxes(dets, cam, site, RangingSettings(offset="projective", border_margin=0.5))
    geo = range_boxes(dets, cam, site, RangingSettings(offset="geometric", border_margin=0.5))
    ok = [(p, g) for p, g in zip(proj, geo) if p.ok]
    assert len(ok) >= 2
    worse = 0
    for p, g in ok:
        true = np.hypot(*(pose.position - site.landmark(p.class_name).position))
        assert p.offset_method.startswith("projective (provisional pose")
        assert abs(p.range - true) < 0.01 * true
        assert abs(p.range - true) <= abs(g.range - true) + 1e-3
        worse += abs(g.range - true) > 0.03 * true
    assert worse >= pinhole_misses  # the high exit sign: pinhole + geometric offset is off by over 3 %


def test_provisional_pose_recovers_an_exact_pose():
    lms = np.array([[0.0, 0.0], [4.0, 1.0], [2.0, 5.0]])
    p, theta = np.array([1.5, 2.0]), 0.7
    d = lms - p
    ranges, bearings = np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0]) - theta
    pose = provisional_pose(ranges, bearings, lms)
    assert pose.x == pytest.approx(1.5) and pose.y == pytest.approx(2.0) and pose.theta == pytest.approx(0.7)


@pytest.mark.parametrize(
    ("cut_box", "settings", "where"),
    [
        (Box(0.0, 100, 40, 300), RangingSettings(border_margin=2, truncated="gate"), "left (x1=0)"),
        (Box(0.0, 100, 40, 300), RangingSettings(border_margin=2, offset="geometric"), "left (x1=0)"),
        (Box(100, 0.5, 140, 300), RangingSettings(border_margin=2, truncated="gate"), "top (y1=0.5)"),
        (Box(100, 0.0, 140, 480), RangingSettings(), "top (y1=0), bottom (y2=480 of height 480)"),  # no edge
        (Box(100, 300, 140, 480), RangingSettings(offset="reference"), "bottom (y2=480 of height 480)"),
    ],
)
def test_border_touching_box_is_gated_with_its_reason(cut_box, settings, where):
    cam, site = _camera(), _site()
    dets = [DetectedBox("post", cut_box), DetectedBox("box", _centred_box(cam, 80))]
    obs, gated = observations_from_boxes(dets, cam, site, settings=settings)
    assert [o.landmark for o in obs] == ["box"]
    assert len(gated) == 1 and gated[0].class_name == "post"
    assert gated[0].gate.startswith(f"truncated: touches the {where} image border within")
    assert "too long" in gated[0].gate


def _visible_box(lm, cam: Camera, pose: Pose) -> Box | None:
    """The box of the projected hull cut to the image, by OpenCV's polygon intersection (independent)."""
    import cv2

    pts = cam.to_camera_frame(lm.corners(), pose)
    if np.any(pts[:, 2] <= 1e-6):
        return None
    hull = cv2.convexHull(cam.project(pts).astype(np.float32))
    frame = np.array([[0, 0], [cam.width, 0], [cam.width, cam.height], [0, cam.height]], np.float32)
    area, inter = cv2.intersectConvexConvex(hull, frame)
    if area <= 0 or inter is None:
        return None
    (x1, y1), (x2, y2) = inter.reshape(-1, 2).min(0), inter.reshape(-1, 2).max(0)
    return Box(float(x1), float(y1), float(x2), float(y2))


@settings(max_examples=30, deadline=None, derandomize=True)
@given(x=st.floats(0.5, 9.5), y=st.floats(0.5, 9.5), turn=st.floats(0.3, 0.75), side=st.sampled_from([-1, 1]),
       yaw=st.floats(0, 90))
def test_property_side_cut_box_is_ranged_to_the_centre_by_the_clipped_projection(x, y, turn, side, yaw):
    """Seeded property: a landmark cut by the left or right border, whose visible box is shorter than
    its whole projection, is ranged to its centre and the centre's bearing (out of view) is recovered."""
    site = site_from_mapping({"floor": {"width": 10, "depth": 10, "wall_height": 3.5}, "landmarks": [
        {"class": "a", "x": 5, "y": 5, "width": 1.2, "depth": 0.6, "height": 1.4, "yaw": yaw}]})
    lm, cam = site.landmark("a"), _camera(pitch=0.05)
    d = lm.position - np.array([x, y])
    assume(np.hypot(*d) > 1.5)
    pose = Pose(x, y, math.atan2(d[1], d[0]) + side * turn)
    box, whole = project_box(lm, cam, pose), project_box(lm, cam, pose, clip=False)
    assume(box is not None and (whole.x1 < -2 or whole.x2 > cam.width + 2) and box.width > 8)
    assume(box.y1 > 2 and box.y2 < cam.height - 2)
    reference = _visible_box(lm, cam, pose)
    np.testing.assert_allclose(box.to_array(), reference.to_array(), atol=2e-3)  # float32 in OpenCV
    (r,) = range_boxes([DetectedBox("a", box)], cam, site, pose_hint=pose)
    assert r.ok and r.cut in (("left",), ("right",))
    assert r.range == pytest.approx(np.hypot(*d), rel=1e-3)
    assert r.bearing == pytest.approx(math.atan2(d[1], d[0]) - pose.theta, abs=1e-4)
    gate = RangingSettings(truncated="gate")
    (gated,) = range_boxes([DetectedBox("a", box)], cam, site, gate, pose_hint=pose)
    assert not gated.ok


def test_side_cut_boxes_in_a_ward_view_are_ranged_without_a_hint():
    """From the boxes of one view alone (no pose hint), the cut landmarks' ranges come out right."""
    site, cam = load_site("ward"), load_camera("robot-cam")
    cuts = []
    for where in [(2.0, 3.0, 10), (6.5, 2.5, 60), (4.0, 4.5, -100), (1.5, 1.5, 35)]:
        pose = Pose(where[0], where[1], math.radians(where[2]))
        ranged = range_boxes(_views(site, cam, pose), cam, site, RangingSettings(border_margin=0.5))
        for r in ranged:
            true = np.hypot(*(pose.position - site.landmark(r.class_name).position))
            assert r.ok, (where, r.class_name, r.gate)
            assert abs(r.range - true) < 1e-3 * true, (where, r.class_name, r.cut)
            cuts += [(r.class_name, r.cut)] if r.cut else []
    # the bed, the monitor cart and the cabinet are cut at one side; the armchair at a side and the bottom
    assert sorted(cuts) == [("armchair", ("left", "bottom")), ("bed", ("right",)), ("cabinet", ("right",)),
                            ("monitor_cart", ("left",))]


@settings(max_examples=30, deadline=None, derandomize=True)
@given(rho=st.floats(1.0, 2.0), turn=st.floats(-0.3, 0.3), yaw=st.floats(0, 90), pitch=st.floats(-0.08, 0.08),
       top=st.sampled_from([0.5, 1.6]))
def test_property_box_cut_at_the_bottom_is_ranged_by_its_top_edge(rho, turn, yaw, pitch, top):
    """Seeded property: a near landmark cut by the bottom border (its height lost) is ranged to its
    centre from the row of its top edge, below or above the camera's height."""
    site = site_from_mapping({"floor": {"width": 10, "depth": 10, "wall_height": 3.5}, "landmarks": [
        {"class": "a", "x": 5, "y": 5, "width": 1.0, "depth": 0.5, "height": top, "yaw": yaw}]})
    lm, cam = site.landmark("a"), _camera(pitch=pitch)
    pose = Pose(5 - rho * math.cos(turn), 5 - rho * math.sin(turn), turn)
    box = project_box(lm, cam, pose)
    assume(box is not None and box.y2 >= cam.height - 1 and box.y1 > 2)
    assume(box.x1 > 2 and box.x2 < cam.width - 2)
    (r,) = range_boxes([DetectedBox("a", box)], cam, site, pose_hint=pose)
    assert r.ok and r.cut == ("bottom",) and "from its top edge" in r.offset_method
    assert r.range == pytest.approx(rho, rel=1e-3)
    assert r.bearing == pytest.approx(0.0, abs=1e-4)
    gate = RangingSettings(truncated="gate")
    (gated,) = range_boxes([DetectedBox("a", box)], cam, site, gate, pose_hint=pose)
    assert not gated.ok and "bottom" in gated.gate


def test_box_cut_at_the_top_is_ranged_by_its_bottom_edge():
    site, cam = _site(z=1.5, height=1.0), _camera()  # a high sign, 2 m away: its top is out of view
    pose = Pose(3.0, 3.0, 0.0)
    box = project_box(site.landmark("post"), cam, pose)
    assert box.y1 == 0.0 and box.y2 < cam.height - 1
    (r,) = range_boxes([DetectedBox("post", box)], cam, site, pose_hint=pose)
    assert r.ok and r.cut == ("top",) and "from its bottom edge" in r.offset_method
    assert r.range == pytest.approx(2.0, rel=1e-3)


def _ranged(cls: str, box: Box, gate: str | None = None):
    from workbench.localize.ranging.boxes import RangedBox

    return RangedBox(0, cls, 1.0, box, box.height, gate=gate)


@pytest.mark.parametrize(
    ("behind", "front", "hidden_by"),
    [
        (Box(100, 50, 300, 250), Box(80, 200, 320, 480), "front"),  # lower edge inside, covered, nearer
        (Box(100, 50, 300, 250), Box(250, 200, 400, 480), ""),  # covers a quarter of its width: seen
        (Box(100, 50, 300, 250), Box(80, 256, 320, 480), "front"),  # starts just below it: its top outline
        (Box(100, 50, 300, 250), Box(80, 270, 320, 480), ""),  # starts well below its lower edge
        (Box(100, 50, 300, 250), Box(80, 200, 320, 255), ""),  # hardly reaches lower: not nearer
        (Box(100, 50, 300, 250), Box(80, 0, 320, 240), ""),  # ends above its lower edge
        (Box(100, 50, 300, 480), Box(80, 200, 320, 480), ""),  # cut at the bottom already
    ],
)
def test_find_hidden(behind, front, hidden_by):
    from workbench.localize.ranging.boxes import find_hidden

    cut = ("bottom",) if behind.y2 >= 480 else ()
    a = replace(_ranged("behind", behind), cut=cut)
    out = find_hidden([a, _ranged("front", front, gate="truncated: touches the bottom")])
    assert out[0].hidden_by == hidden_by
    assert out[1].hidden_by == ""  # the front box's lower edge is its own
    twin = find_hidden([a, _ranged("behind", front, gate="duplicate: detection 0 scores higher")])
    assert twin[0].hidden_by == ""  # a second box of the same landmark hides nothing


def test_landmark_hidden_behind_a_nearer_one_is_ranged_by_its_top_edge():
    site = site_from_mapping({"floor": {"width": 10, "depth": 10}, "landmarks": [
        {"class": "shelf", "x": 5, "y": 8, "width": 1.2, "depth": 0.4, "height": 1.9},
        {"class": "chair", "x": 5, "y": 5.6, "width": 1.0, "depth": 0.8, "height": 0.9}]})
    cam, pose = _camera(), Pose(5.0, 4.0, math.pi / 2)
    shelf, chair = (project_box(site.landmark(c), cam, pose) for c in ("shelf", "chair"))
    # what a camera sees: the chair hides the shelf's lower part, down to the chair's top
    seen = Box(shelf.x1, shelf.y1, shelf.x2, chair.y1 + 2)
    dets = [DetectedBox("shelf", seen), DetectedBox("chair", chair)]
    fit = {r.class_name: r for r in range_boxes(dets, cam, site, pose_hint=pose)}
    assert fit["shelf"].hidden_by == "chair" and "from its top edge" in fit["shelf"].offset_method
    assert fit["shelf"].range == pytest.approx(4.0, rel=1e-3)
    assert fit["chair"].range == pytest.approx(1.6, rel=1e-3)
    ignore = range_boxes(dets, cam, site, RangingSettings(hidden="ignore"), pose_hint=pose)[0]
    assert ignore.hidden_by == "" and ignore.range > 1.2 * 4.0  # by its height: far too long


@pytest.mark.parametrize(
    ("h", "settings", "match"),
    [
        (2.0, RangingSettings(), r"too small: height 2 px < min_box_px 4"),
        (2000.0 / 0.1, RangingSettings(offset="none"), r"truncated"),
        (10.0, RangingSettings(offset="none"), r"range 100 m is longer than the floor's diameter"),
        (100.0, RangingSettings(offset="none", max_range=5.0), r"range 10 m is beyond max_range 5 m"),
        (100.0, RangingSettings(offset="none", min_range=11.0, max_range=20.0), r"below min_range 11 m"),
    ],
)
def test_implausible_boxes_are_gated(h, settings, match):
    cam, site = _camera(), _site()
    obs, gated = observations_from_boxes([DetectedBox("post", _centred_box(cam, h))], cam, site,
                                         settings=settings)
    assert not obs and len(gated) == 1
    assert gated[0].gate is not None and __import__("re").search(match, gated[0].gate)


def test_range_gates_speak_the_sites_units():
    """An inch site: --max-range 100 (inches) must not come back as 'max_range 2.54 m'."""
    cam = _camera()
    site = site_from_mapping({"name": "t", "units": "in", "floor": {"width": 400, "depth": 240},
                              "landmarks": [{"class": "post", "x": 200, "y": 120, "width": 16, "depth": 8,
                                             "height": 80}]})
    h = 500.0 * 80 * 0.0254 / (150 * 0.0254)  # 150 inches to the face
    settings = RangingSettings(offset="none", max_range=100 * 0.0254)
    _, gated = observations_from_boxes([DetectedBox("post", _centred_box(cam, h))], cam, site,
                                       settings=settings)
    assert gated[0].gate == "range 150 in is beyond max_range 100 in"


def test_low_scores_and_duplicates_are_gated():
    cam, site = _camera(), _site()
    dets = [DetectedBox("post", _centred_box(cam, 100), 0.5), DetectedBox("post", _centred_box(cam, 90), 0.9),
            DetectedBox("box", _centred_box(cam, 80), 0.1)]
    obs, gated = observations_from_boxes(dets, cam, site, settings=RangingSettings(min_score=0.2))
    assert [o.landmark for o in obs] == ["post"] and obs[0].h_px == pytest.approx(90)
    reasons = {g.index: g.gate for g in gated}
    assert reasons[0].startswith("duplicate: detection 1 of the same class scores higher")
    assert reasons[2].startswith("score 0.1 is below min_score 0.2")
    obs, _ = observations_from_boxes(dets[:2], cam, site, settings=RangingSettings(duplicates="keep"))
    assert len(obs) == 2


def test_observations_are_consistent_with_the_pixel_model():
    site, cam = load_site("ward"), load_camera("robot-cam")
    obs, _ = observations_from_boxes(_views(site, cam, Pose(4.0, 2.5, math.radians(150))), cam, site)
    assert obs
    for o in obs:
        assert o.effective_range == pytest.approx(o.range)
        assert o.sigma_h * o.range / o.h_px == pytest.approx(o.sigma_range)
        assert o.u_px == pytest.approx(cam.cx - cam.fx * math.tan(o.bearing)) and o.fx == cam.fx


def test_unknown_class_and_image_size_errors():
    cam, site = _camera(), _site()
    with pytest.raises(InputError, match=r"d\.json: detections\[0\]\.class_name: class 'psot' is not a "
                                         r"landmark of site 't'\. Did you mean 'post'\?"):
        range_boxes([DetectedBox("psot", _centred_box(cam, 50))], cam, site, source="d.json")
    (r,) = range_boxes([DetectedBox("psot", _centred_box(cam, 50))], cam, site,
                       RangingSettings(unknown_classes="gate"))
    assert r.gate == "class 'psot' is not in site 't'"
    with pytest.raises(InputError, match=r"image size 1280x720 does not match camera 'c' \(640x480\)"):
        range_boxes([], cam, site, image_size=(1280, 720))


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"offset": "centre"}, r"offset must be one of 'projective', 'geometric', 'reference', 'none'"),
        ({"sigma_h": 0.0}, r"sigma_h must be a positive number\. Got 0\.0 instead"),
        ({"sigma_h_rel": -0.1}, r"sigma_h_rel must be a number >= 0\. Got -0\.1 instead"),
        ({"max_range": 0.1}, r"max_range must exceed min_range \(0\.2\)"),
        ({"dimension": "hieght"}, r"Did you mean 'height'\?"),
        ({"hidden": "gate"}, r"hidden must be one of 'fit', 'ignore'"),
    ],
)
def test_settings_errors(kw, match):
    with pytest.raises(ConfigError, match=match):
        RangingSettings(**kw)


def test_floor_diameter():
    assert floor_diameter(_site()) == pytest.approx(math.hypot(10, 6))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    x=st.floats(0.5, 9.5), y=st.floats(0.5, 9.5), turn=st.floats(-0.45, 0.45),
    height=st.floats(0.3, 2.5), z=st.floats(0.0, 0.5), pitch=st.floats(-0.15, 0.15),
)
def test_property_projective_range_is_exact_for_any_upright_box(x, y, turn, height, z, pitch):
    """Seeded property: a box anywhere in view, any size and pitch, is ranged to its centre within 0.1 %."""
    site = site_from_mapping({"floor": {"width": 10, "depth": 10, "wall_height": 3.5}, "landmarks": [
        {"class": "a", "x": 5, "y": 5, "z": z, "width": 0.6, "depth": 0.4, "height": height, "yaw": 25}]})
    lm = site.landmark("a")
    d = lm.position - np.array([x, y])
    assume(np.hypot(*d) > 1.0)
    cam = _camera(pitch=pitch)
    pose = Pose(x, y, math.atan2(d[1], d[0]) + turn)
    box = project_box(lm, cam, pose)
    assume(box is not None and box.x1 > 2 and box.y1 > 2 and box.x2 < 638 and box.y2 < 478)
    (r,) = range_boxes([DetectedBox("a", box)], cam, site, RangingSettings(offset="projective"),
                       pose_hint=pose)
    assert r.range == pytest.approx(np.hypot(*d), rel=1e-3)
    assert r.bearing == pytest.approx(math.atan2(d[1], d[0]) - pose.theta, abs=1e-4)
