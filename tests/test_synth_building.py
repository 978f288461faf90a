"""The renderer in a building: interior walls and doors drawn and occluding, culling, poses, instance ids."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from workbench.core.camera import Camera, Pose, load_camera
from workbench.core.errors import InputError
from workbench.core.site import load_site, site_from_mapping
from workbench.datasets.synth import (
    SceneSettings,
    SynthSettings,
    build_scene,
    random_pose,
    render,
    render_calibration,
    render_dataset,
)
from workbench.datasets.synth.building import clear_of_walls
from workbench.datasets.synth.geometry import segment_distance
from workbench.datasets.synth.occlusion import Occluders, first_hit, hidden, site_occluders
from workbench.datasets.synth.poses import fov, sample_people

DOOR = (1.5, 2.5)  # the test wall's door, metres along it (y), 2.1 m high


def two_rooms(landmarks):
    """8 x 4 m, a wall at x = 4 with a door at y 1.5..2.5, two named rooms."""
    return site_from_mapping(
        {
            "name": "two-rooms",
            "units": "m",
            "floor": {"width": 8.0, "depth": 4.0, "wall_height": 2.8},
            "walls": [
                {"points": [[4, 0], [4, 4]], "thickness": 0.12, "openings": [{"start": 1.5, "end": 2.5}]}
            ],
            "rooms": [
                {"name": "west", "polygon": [[0, 0], [4, 0], [4, 4], [0, 4]]},
                {"name": "east", "polygon": [[4, 0], [8, 0], [8, 4], [4, 4]]},
            ],
            "landmarks": landmarks,
        }
    )


def crate(id_, x, y, height=0.8, cls="crate"):
    return {"class": cls, "id": id_, "x": x, "y": y, "z": 0, "width": 0.5, "depth": 0.5, "height": height}


CRATES = [crate("crate-1", 6.5, 3.3), crate("crate-2", 6.5, 2.0), crate("crate-3", 2.0, 0.6)]


def pinhole(height=1.3, w=160, h=120, f=150.0):
    return Camera("test", w, h, f, f, (w - 1) / 2, (h - 1) / 2, (0.0,) * 5, height, 0.0)


def clean(site, camera=None):
    return build_scene(site, camera or pinhole(), "clean", SceneSettings(clutter=0))


def truth_of(view, id_):
    return next((t for t in view.truths if t.id == id_), None)


def unculled(scene):
    """The same scene drawn without occlusion culling."""
    plain = replace(scene)
    plain.__dict__["occluders"] = Occluders(np.zeros((0, 2, 2)), np.zeros((0, 2)))
    return plain


@pytest.fixture(scope="module")
def rooms_scene():
    return clean(two_rooms(CRATES))


@pytest.fixture(scope="module")
def clinic():
    return build_scene(load_site("clinic"), load_camera("robot-cam"), "robot")


@pytest.fixture(scope="module")
def ward():
    return build_scene(load_site("ward"), load_camera("robot-cam"), "robot")


# --- truth: walls hide, doors do not -------------------------------------------------------------


@pytest.mark.parametrize(
    "pose, seen, hidden_ids",
    [
        (Pose(1.0, 3.3, 0.0), [], ["crate-1"]),  # straight at the solid wall
        (Pose(1.0, 2.0, 0.0), ["crate-2"], ["crate-1"]),  # through the door; crate-1 is behind the jamb
    ],
)
def test_wall_hides_and_door_shows(rooms_scene, pose, seen, hidden_ids):
    view = render(rooms_scene, pose, np.random.default_rng(0), people=[], effects=False)
    site = rooms_scene.site
    for id_ in seen:
        t = truth_of(view, id_)
        assert t.annotated and not t.occluded and t.class_name == "crate"  # pixel rounding only
        assert site.line_of_sight(pose.position, site.landmark(id_).position)[0, 0]
    for id_ in hidden_ids:
        t = truth_of(view, id_)
        assert t is not None, "its outline is in the image: it is listed, hidden"
        assert (t.visible_px, t.box, t.annotated) == (0, None, False)
        assert t.visible_fraction == 0.0 and t.occlusion == 1.0
        assert not site.line_of_sight(pose.position, site.landmark(id_).position)[0, 0]


def test_lintel_hides_the_top_of_a_tall_landmark_seen_through_the_door():
    site = two_rooms([{**crate("cabinet", 5.2, 2.0, height=2.6, cls="cabinet"), "width": 0.6, "depth": 0.4}])
    cam = pinhole(height=1.3)
    view = render(clean(site, cam), Pose(1.0, 2.0, 0.0), np.random.default_rng(0), people=[], effects=False)
    (t,) = view.truths
    assert t.annotated and t.occluded and t.occlusion < 0.3
    # the visible top is the far edge of the lintel's underside (a rising ray leaves there)
    lintel = cam.cy + 0.5 - cam.fy * (2.1 - 1.3) / (4.0 + 0.06 - 1.0)
    assert t.box.y1 == pytest.approx(lintel, abs=1.5)
    assert t.amodal_box.y1 < t.box.y1 - 5
    assert t.box.y2 == pytest.approx(t.amodal_box.y2, abs=1.0)


def test_interior_wall_faces_leave_the_door_open(rooms_scene):
    walls = [f for f in rooms_scene.faces if f.name.startswith("iwall")]
    assert walls and all(f.obj_id == 0 and f.exact for f in walls)
    for f in walls:
        p = f.polygon
        in_door = (p[:, 1] > DOOR[0] + 1e-9) & (p[:, 1] < DOOR[1] - 1e-9) & (p[:, 2] < 2.1 - 1e-9)
        assert not in_door.any(), f.name
        assert np.abs(p[:, 0] - 4.0).max() <= 0.06 + 1e-9  # inside the wall's thickness
    normals = {tuple(np.round(f.normal, 9)) for f in walls}
    assert {(1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0)} <= normals


# --- occlusion culling -----------------------------------------------------------------------------


def test_first_hit_and_hidden_outlines():
    seg = np.array([[[4.0, 0.0], [4.0, 4.0]]])
    d = first_hit(np.array([1.0, 2.0]), np.array([0.0, math.pi, math.atan2(2.0, 3.0)]), seg)
    assert d[0] == pytest.approx(3.0) and np.isinf(d[1]) and np.isinf(d[2])  # the last one passes its end
    occ = Occluders(seg, seg.reshape(-1, 2))
    behind = np.array([[[5.0, 1.0], [6.0, 1.0], [6.0, 2.0], [5.0, 2.0]]])
    beside = np.array([[[4.5, 4.0], [5.5, 4.0], [5.5, 5.0], [4.5, 5.0]]])  # seen past the wall's end
    near = np.array([[[2.0, 1.0], [3.0, 1.0], [3.0, 2.0], [2.0, 2.0]]])
    c = np.array([1.0, 2.0])
    assert hidden(occ, np.concatenate([behind, beside, near]), c).tolist() == [True, False, False]


@pytest.mark.parametrize("k", range(6))
def test_culling_changes_nothing_drawn(clinic, k):
    rng = np.random.default_rng([7, k])
    pose = random_pose(clinic, rng)
    a = render(clinic, pose, np.random.default_rng(k), people=[], effects=False)
    b = render(unculled(clinic), pose, np.random.default_rng(k), people=[], effects=False)
    assert np.array_equal(a.ids, b.ids)
    assert np.count_nonzero((a.image != b.image).any(-1)) <= 0.001 * a.ids.size
    assert [(t.id, t.visible_px) for t in a.truths] == [(t.id, t.visible_px) for t in b.truths]


def test_culling_drops_the_faces_behind_walls(clinic):
    # in ward-1 looking east at the partition: ward-2 and beyond are hidden
    R, C = clinic.camera.world_to_camera(Pose(7.0, 3.0, 0.0))
    culled, everything = clinic.visible_faces(R, C), unculled(clinic).visible_faces(R, C)
    assert len(culled) < 0.6 * len(everything)
    assert not [f for f in culled if f.obj_id and clinic.site.landmarks[f.obj_id - 1].x > 12.5]


def test_site_without_walls_culls_nothing():
    assert site_occluders(load_site("ward")).empty


# --- poses, people, distractors and clutter in a building ---------------------------------------------


def test_random_poses_stand_in_rooms_off_the_walls_and_see_landmarks(clinic):
    site, rng = clinic.site, np.random.default_rng(3)
    poses = [random_pose(clinic, rng) for _ in range(150)]
    xy = np.array([p.position for p in poses])
    assert clinic.is_free(xy, 0.3 - 1e-9, height=clinic.camera.mount_height).all()
    assert None not in site.room_of(xy)
    hfov, _ = fov(clinic.camera)
    sight = site.line_of_sight(xy, site.positions())
    seeing = 0
    for i, p in enumerate(poses):
        bearing = np.arctan2(site.positions()[:, 1] - p.y, site.positions()[:, 0] - p.x) - p.theta
        ahead = np.abs(np.angle(np.exp(1j * bearing))) < hfov / 2
        seeing += bool((ahead & sight[i]).any())
    assert seeing >= 0.95 * len(poses)


def test_people_distractors_and_clutter_keep_out_of_walls(clinic):
    site, rng = clinic.site, np.random.default_rng(5)
    assert clinic.distractors, "the robot profile places look-alikes"
    for d in clinic.distractors:
        assert clear_of_walls(site, d.box, 0.1), d.box
    for box in clinic.clutter:
        assert clear_of_walls(site, box, 0.1), box
    people = []
    for _ in range(40):
        pose = random_pose(clinic, rng)
        for q in sample_people(clinic, pose, rng, camera_height=1.2):
            people.append(q)
            assert site.line_of_sight(pose.position, np.array([q.x, q.y]))[0, 0]
    assert people
    assert site.is_free(np.array([[q.x, q.y] for q in people]), 0.3 - 1e-9).all()


def test_look_alike_instances_share_their_textures(clinic):
    site = clinic.site
    beds = [i + 1 for i, lm in enumerate(site.landmarks) if lm.class_name == "bed"]
    signs = [i + 1 for i, lm in enumerate(site.landmarks) if lm.class_name == "exit_sign"]
    for group in (beds, signs):
        first = clinic.landmark_faces[group[0]]
        for i in group[1:]:
            for fa, fb in zip(first, clinic.landmark_faces[i]):
                assert np.array_equal(fa.pyramid[0], fb.pyramid[0])


# --- datasets ----------------------------------------------------------------------------------------


def test_groundtruth_names_instances_and_formats_name_classes(tmp_path):
    site = two_rooms(CRATES)
    kw = dict(n_images=4, seed=2, profile="robot", progress=False, formats=("yolo", "coco"))
    r = render_dataset(site, pinhole(), tmp_path / "a", SynthSettings(**kw))
    lines = [json.loads(s) for s in r.groundtruth.read_text().splitlines()]
    listed = [(lm["class"], lm["id"]) for line in lines for lm in line["landmarks"]]
    assert listed and {c for c, _ in listed} == {"crate"} and {i for _, i in listed} <= set(site.ids)
    assert json.loads((r.out / "manifest.json").read_text())["classes"] == ["crate"]
    assert r.dataset.classes == ("crate",)
    again = render_dataset(site, pinhole(), tmp_path / "b", SynthSettings(**kw))
    assert again.groundtruth.read_bytes() == r.groundtruth.read_bytes()
    for a in sorted((r.out / "images").iterdir()):
        assert (again.out / "images" / a.name).read_bytes() == a.read_bytes()


def test_calibration_refuses_look_alike_instances(tmp_path):
    with pytest.raises(InputError, match="unique classes"):
        render_calibration(two_rooms(CRATES), pinhole(), tmp_path / "c", SynthSettings(progress=False))
    assert not (tmp_path / "c").exists()


@pytest.mark.slow
def test_clinic_dataset_renders_and_is_deterministic(tmp_path):
    kw = dict(n_images=3, seed=4, progress=False, formats=("voc",))
    r = render_dataset("clinic", "robot-cam", tmp_path / "a", SynthSettings(**kw))
    again = render_dataset("clinic", "robot-cam", tmp_path / "b", SynthSettings(**kw))
    assert r.groundtruth.read_bytes() == again.groundtruth.read_bytes()
    lines = [json.loads(s) for s in r.groundtruth.read_text().splitlines()]
    assert len(lines) == 3 and r.n_objects >= 3
    site = load_site("clinic")
    for line in lines:
        for lm in line["landmarks"]:
            assert site.landmark(lm["id"]).class_name == lm["class"]


# --- the shortcuts that keep a building fast decide exactly as the plain loops did ----------------------


def reference_is_free(scene, pts, margin, height=None):
    """Scene.is_free as it was: a loop over the boxes."""
    free = scene.site.is_free(pts, margin)
    free &= segment_distance(pts, scene.site.floor) >= margin
    for lm in scene.clutter:
        free &= ~lm.contains(pts, margin)
    for d in scene.distractors:
        if d.box.z < 1.0 or (height is not None and d.box.z <= height + margin):
            free &= ~d.box.contains(pts, margin)
    if height is not None:
        for lm in scene.site.landmarks:
            if lm.z <= height + margin:
                free &= ~lm.contains(pts, margin)
    return free


@pytest.mark.parametrize("height", [None, 1.2])
def test_scene_is_free_matches_the_per_box_loops(clinic, ward, height):
    for scene in (clinic, ward):
        x0, y0, x1, y1 = scene.site.bounds
        rng = np.random.default_rng(1)
        pts = np.column_stack([rng.uniform(x0, x1, 4000), rng.uniform(y0, y1, 4000)])
        for margin in (0.0, 0.3):
            assert np.array_equal(
                scene.is_free(pts, margin, height), reference_is_free(scene, pts, margin, height)
            )


def test_truths_skip_only_boxes_out_of_view(clinic, ward, monkeypatch):
    import importlib

    render_module = importlib.import_module("workbench.datasets.synth.raster")

    for scene in (clinic, ward):
        for k in range(8):
            pose = random_pose(scene, np.random.default_rng([9, k]))
            fast = render(scene, pose, np.random.default_rng(k), people=[], effects=False)
            with monkeypatch.context() as m:
                m.setattr(
                    render_module, "_may_be_seen", lambda scene, R, C: np.ones(len(scene.box_corners), bool)
                )
                slow = render(scene, pose, np.random.default_rng(k), people=[], effects=False)
            assert fast.truths == slow.truths and fast.distractors == slow.distractors


def test_a_low_wall_gets_a_top_and_hides_nothing_whole():
    site = site_from_mapping(
        {
            "name": "low",
            "floor": {"width": 6.0, "depth": 4.0},
            "walls": [{"points": [[3, 0], [3, 2]], "height": 1.0}],
            "landmarks": [crate("crate-1", 5.0, 1.0)],
        }
    )
    scene = clean(site)
    tops = [f for f in scene.faces if f.name.startswith("iwall") and f.name.endswith(":top")]
    assert tops and all(np.allclose(f.normal, [0, 0, 1]) and np.allclose(f.polygon[:, 2], 1.0) for f in tops)
    assert scene.occluders.empty  # the camera may look over it
