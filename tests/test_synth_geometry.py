"""Geometry of the synthetic renderer: pinhole heights, occlusion, distortion, culling, free-space poses."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.core.camera import Camera, Pose, load_camera
from workbench.core.errors import InputError
from workbench.core.site import load_site, site_from_mapping
from workbench.datasets.synth import (
    SceneSettings,
    build_scene,
    calibration_captures,
    path_poses,
    random_pose,
    render,
)
from workbench.datasets.synth.geometry import clip_rect, convex_hull, convex_mask, make_lens, polygon_area
from workbench.datasets.synth.scene import Person


def small_site(landmarks=None, size=(6.0, 6.0)):
    lms = landmarks or [
        {"class": "box", "x": 3.0, "y": 4.5, "z": 0.0, "width": 0.6, "depth": 0.4, "height": 1.0, "yaw": 0}
    ]
    return site_from_mapping(
        {
            "name": "t",
            "units": "m",
            "floor": {"width": size[0], "depth": size[1], "wall_height": 2.5},
            "landmarks": lms,
        }
    )


def pinhole(height=0.5, distortion=(0.0, 0.0, 0.0, 0.0, 0.0), w=160, h=120, f=150.0, pitch=0.0):
    return Camera("test", w, h, f, f, (w - 1) / 2, (h - 1) / 2, distortion, height, pitch)


def clean_scene(site, camera):
    return build_scene(site, camera, "clean", SceneSettings(clutter=0))


def view_of(scene, pose, people=(), seed=0):
    return render(scene, pose, np.random.default_rng(seed), people=list(people))


@pytest.mark.parametrize("dist", [1.5, 2.0, 3.5])
def test_landmark_straight_ahead_projects_to_pinhole_height(dist):
    # camera at the landmark's centre height, facing its front face squarely from `dist` metres
    site, cam = small_site(), pinhole(height=0.5)
    scene = clean_scene(site, cam)
    front_y = 4.5 - 0.2
    v = view_of(scene, Pose(3.0, front_y - dist, math.pi / 2))
    (t,) = v.annotated
    assert t.class_name == "box"
    assert t.box.height == pytest.approx(cam.fy * 1.0 / dist, abs=1.0)
    assert t.box.width == pytest.approx(cam.fx * 0.6 / dist, abs=1.0)
    assert t.amodal_box.height == pytest.approx(cam.fy * 1.0 / dist, abs=1e-6)
    assert (t.box.x1 + t.box.x2) / 2 == pytest.approx(cam.width / 2, abs=0.5)
    assert t.range_face == pytest.approx(dist, abs=1e-9)
    assert t.range_center_2d == pytest.approx(dist + 0.2, abs=1e-9)
    assert t.bearing == pytest.approx(0.0, abs=1e-9)
    assert t.visible_fraction > 0.97 and t.occlusion < 0.03 and not t.truncated


def test_bearing_is_positive_to_the_left():
    site, cam = small_site(), pinhole()
    scene = clean_scene(site, cam)
    v = view_of(scene, Pose(3.0, 2.0, math.pi / 2 - 0.2))  # turned right: the landmark appears left
    (t,) = v.annotated
    assert t.bearing == pytest.approx(0.2 - math.atan2(0.0, 2.5), abs=1e-9)
    assert (t.box.x1 + t.box.x2) / 2 < cam.width / 2


def test_landmark_behind_the_camera_is_not_annotated():
    scene = clean_scene(small_site(), pinhole())
    v = view_of(scene, Pose(3.0, 2.0, -math.pi / 2))  # facing away
    assert v.truths == () and v.annotated == []
    assert not (v.ids == 1).any()


def test_landmark_hidden_by_a_nearer_landmark_is_not_annotated():
    site = small_site(
        [
            {"class": "far", "x": 3.0, "y": 5.0, "z": 0.0, "width": 0.4, "depth": 0.3, "height": 0.6},
            {"class": "near", "x": 3.0, "y": 3.5, "z": 0.0, "width": 1.0, "depth": 0.3, "height": 1.2},
        ]
    )
    scene = clean_scene(site, pinhole(height=0.3))
    v = view_of(scene, Pose(3.0, 1.5, math.pi / 2))
    names = [t.class_name for t in v.annotated]
    assert names == ["near"]
    far = next(t for t in v.truths if t.class_name == "far")
    assert far.visible_px == 0 and far.box is None and far.occlusion == 1.0 and far.occluded


@pytest.mark.parametrize("width, annotated", [(1.2, False), (0.25, True)])
def test_people_occlude_landmarks(width, annotated):
    scene = clean_scene(small_site(), pinhole())
    pose = Pose(3.0, 2.0, math.pi / 2)
    alone = view_of(scene, pose).annotated[0]
    v = view_of(scene, pose, [Person(3.0, 3.0, width, 1.9)])
    t = next(t for t in v.truths if t.class_name == "box")
    assert t.annotated is annotated
    assert t.visible_px < alone.visible_px
    assert (v.ids >= 2000).any()
    if annotated:  # a thin person hides part of it: the visible fraction drops, the amodal box does not move
        assert t.occluded and 0.3 < t.visible_fraction < alone.visible_fraction
        assert t.amodal_box == alone.amodal_box


def test_depth_buffer_does_not_depend_on_drawing_order():
    site = load_site("ward")
    cam = pinhole(height=1.2)
    scene = build_scene(site, cam, "clean", SceneSettings(clutter=2))
    flipped = replace(scene, faces=scene.faces[::-1])
    rng = np.random.default_rng(5)
    for _ in range(3):
        pose = random_pose(scene, rng)
        a, b = view_of(scene, pose), view_of(flipped, pose)
        assert np.array_equal(a.ids, b.ids)
        assert [t.box for t in a.truths] == [t.box for t in b.truths]


def test_back_faces_are_culled_and_walls_hide_nothing_inside():
    scene = clean_scene(small_site(), pinhole())
    v = view_of(scene, Pose(3.0, 2.0, math.pi / 2))
    drawn = set(np.unique(v.ids).tolist())
    assert drawn == {0, 1}  # background and the landmark, nothing else
    # from the front only the front face can be seen (the camera is at its centre height)
    (t,) = v.annotated
    assert t.box.height == pytest.approx(150 * 1.0 / 2.3, abs=1.0)


def test_distorted_boxes_match_the_distorted_projection():
    cam = pinhole(height=0.5, distortion=(-0.15, 0.02, 0.001, -0.001, 0.0))
    scene = clean_scene(small_site(), cam)
    for theta, x in [(math.pi / 2, 3.0), (math.pi / 2 + 0.3, 3.6), (math.pi / 2 - 0.3, 2.4)]:
        v = view_of(scene, Pose(x, 2.3, theta))
        (t,) = v.annotated
        assert not t.truncated
        # tight box from the remapped ID buffer vs amodal box from Camera.project of the outline
        for a, b in zip(
            (t.box.x1, t.box.y1, t.box.x2, t.box.y2),
            (t.amodal_box.x1, t.amodal_box.y1, t.amodal_box.x2, t.amodal_box.y2),
        ):
            assert a == pytest.approx(b, abs=1.0)
        corners = scene.site.landmarks[0].corners()
        uv = cam.project(cam.to_camera_frame(corners, v.pose))
        assert t.amodal_box.x1 <= uv[:, 0].min() + 1e-6 and t.amodal_box.x2 >= uv[:, 0].max() - 1e-6


def test_lens_canvas_covers_the_distorted_field_of_view():
    for dist in [(-0.2, 0.03, 0, 0, 0), (0.05, -0.01, 0, 0, 0)]:
        cam = pinhole(distortion=dist)
        lens = make_lens(cam)
        import cv2

        mx, my = cv2.convertMaps(*lens.map_linear, cv2.CV_32FC1)
        assert mx.min() >= 0 and my.min() >= 0
        assert mx.max() <= lens.size[0] - 1 and my.max() <= lens.size[1] - 1


def test_truncated_landmark_is_flagged_and_its_box_stays_inside():
    scene = clean_scene(small_site(), pinhole())
    v = view_of(scene, Pose(3.0, 3.3, math.pi / 2 - 0.35))  # close and turned: cut by the left border
    (t,) = [t for t in v.truths if t.box is not None]
    assert t.truncated and t.amodal_box.x1 < 0 and t.box.x1 == 0
    assert 0 < t.visible_fraction < 1


def test_annotated_boxes_lie_inside_the_image_with_people_and_noise():
    site = load_site("ward")
    cam = pinhole(height=1.2, distortion=(-0.05, 0.01, 0, 0, 0), w=200, h=150, f=160.0)
    scene = build_scene(site, cam, "cheap", SceneSettings(clutter=3))
    rng = np.random.default_rng(11)
    n = 0
    for _ in range(6):
        v = render(scene, random_pose(scene, rng), rng)
        assert v.image.shape == (150, 200, 3) and v.image.dtype == np.uint8
        for t in v.annotated:
            n += 1
            b = t.box
            assert 0 <= b.x1 < b.x2 <= 200 and 0 <= b.y1 < b.y2 <= 150
            big_cut = t.truncated and min(b.width, b.height) >= 24 and 1 - t.occlusion >= scene.min_visible
            assert (scene.min_visible <= t.visible_fraction or big_cut) and t.visible_fraction <= 1
            assert b.x1 == int(b.x1) and b.y2 == int(b.y2)
            ids = v.ids[int(b.y1) : int(b.y2), int(b.x1) : int(b.x2)] == t.index + 1
            # tight: the landmark's pixels touch all four sides of its box
            assert ids[0].any() and ids[-1].any() and ids[:, 0].any() and ids[:, -1].any()
    assert n > 0


@pytest.mark.parametrize("name", ["ward", "lab-room"])
def test_poses_are_never_inside_a_landmark_or_off_the_floor(name):
    site = load_site(name)
    scene = build_scene(site, pinhole(height=1.2), "clean", SceneSettings(clutter=3))
    rng = np.random.default_rng(0)
    poses = [random_pose(scene, rng) for _ in range(150)] + path_poses(scene, rng, 150)
    pts = np.array([p.position for p in poses])
    assert site.on_floor(pts).all()
    for lm in (*site.landmarks, *scene.clutter):
        assert not lm.contains(pts, 0.05).any(), lm.class_name
    steps = np.hypot(*np.diff(pts[150:], axis=0).T)  # chords of 0.08 m arcs
    assert (steps <= 0.08 + 1e-9).all() and np.median(steps) == pytest.approx(0.08, abs=1e-3)


def test_a_camera_above_the_ceiling_is_refused():
    cam = replace(pinhole(height=3.0), source="cam.yaml")
    with pytest.raises(InputError, match=r"^cam\.yaml: mount_height: the camera must be mounted between the "
                       r"floor and the ceiling of site 't' \(wall height 2\.5 m; a higher room declares "
                       r"floor\.wall_height\)\. Got 3\.0 instead"):
        build_scene(small_site(), cam, "clean")


@pytest.mark.parametrize(
    ("name", "camera"), [("ward", "robot-cam"), ("lab-room", "robot-cam"), ("lab-room", "phone-cam")]
)
@pytest.mark.slow
def test_random_views_annotate_every_landmark_of_the_presets(name, camera):
    # a landmark the cameras can never frame (a low table in the middle of a small room, seen from
    # chest height) would be a class without training boxes
    cam = load_camera(camera)
    k = 160 / cam.width  # the same field of view, mount and pitch at a fraction of the pixels
    cam = replace(cam, width=160, height=round(cam.height * k), fx=cam.fx * k, fy=cam.fy * k,
                  cx=(cam.cx + 0.5) * k - 0.5, cy=(cam.cy + 0.5) * k - 0.5)
    scene = build_scene(load_site(name), cam, "clean", SceneSettings(clutter=3, min_size=2.0))
    rng = np.random.default_rng(4)
    counts = dict.fromkeys(scene.site.classes, 0)
    for _ in range(50):
        for t in render(scene, random_pose(scene, rng), rng, people=[], effects=False).annotated:
            counts[t.class_name] += 1
    assert min(counts.values()) >= 3, counts


@pytest.mark.parametrize("name", ["ward", "lab-room"])
def test_every_preset_landmark_can_be_calibrated_from_free_floor(name):
    scene = build_scene(load_site(name), load_camera("robot-cam"), "clean", SceneSettings(clutter=3))
    distances = [d * 0.0254 for d in range(40, 101, 5)]
    captures, _ = calibration_captures(scene, distances)
    per_class = {c: sum(cap.class_name == c for cap in captures) for c in scene.site.classes}
    assert min(per_class.values()) >= 8, per_class


# --- polygon helpers --------------------------------------------------------------------------


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.integers(-20, 180), st.integers(-20, 180)), min_size=3, max_size=8))
def test_convex_mask_is_centre_sampled(points):
    # quarter-pixel vertices: many pixel centres fall exactly on an edge, and edges are inclusive
    hull = convex_hull(np.array(points) / 4.0)
    if len(hull) < 3 or polygon_area(hull) < 1e-3:
        return
    mask = convex_mask(hull, 0, 0, 40, 40).astype(bool)
    u, v = np.meshgrid(np.arange(40.0), np.arange(40.0))
    inside = np.ones((40, 40), bool)
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        inside &= (b[0] - a[0]) * (v - a[1]) - (b[1] - a[1]) * (u - a[0]) >= -1e-9
    assert np.array_equal(mask, inside)


@pytest.mark.parametrize(
    "poly, area",
    [
        (np.array([[-1.0, -1.0], [2.0, -1.0], [2.0, 2.0], [-1.0, 2.0]]), 1.0),  # covers the square
        (np.array([[0.5, 0.5], [3.0, 0.5], [3.0, 3.0], [0.5, 3.0]]), 0.25),  # one corner in
        (np.array([[2.0, 2.0], [3.0, 2.0], [3.0, 3.0]]), 0.0),  # outside
        (np.array([[0.0, 0.0], [0.5, 0.5], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]), 0.75),  # non-convex
    ],
)
def test_clip_rect_area(poly, area):
    assert polygon_area(clip_rect(poly, 0, 0, 1, 1)) == pytest.approx(area, abs=1e-12)


def test_a_big_landmark_cut_by_the_border_is_labelled_truncated():
    from workbench.core.site import load_site
    from workbench.datasets.synth.raster import TRUNCATED_MIN_PX

    scene = build_scene(load_site("ward"), load_camera("robot-cam"), "clean", SceneSettings(clutter=0))
    shelf = scene.site.landmark("shelf")  # 2 m tall against the west wall, facing +x
    # close and looking past it: most of the shelf falls outside the image
    view = render(scene, Pose(shelf.x + 1.2, shelf.y, math.pi + 0.45), np.random.default_rng(0), people=())
    truth = next(t for t in view.truths if t.class_name == "shelf")
    assert truth.truncated and truth.visible_fraction < scene.min_visible
    assert truth.annotated and min(truth.box.width, truth.box.height) >= TRUNCATED_MIN_PX
