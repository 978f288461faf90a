"""Buildings: landmark ids and repeated classes, walls with doors, rooms, line of sight, the clinic preset."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from workbench.core.camera import Pose, load_camera
from workbench.core.errors import InputError
from workbench.core.site import (
    Landmark,
    Site,
    load_site,
    save_site,
    site_from_mapping,
    site_to_mapping,
)
from workbench.core.walls import (
    Opening,
    Wall,
    line_of_sight,
    polygon_edges,
    segment_distance,
    solid_segments,
    wall_boxes,
)


def _two_rooms(**over):
    """An 8 x 6 m floor cut by a wall at y = 3 with a door at x 1..2."""
    data = {
        "name": "t",
        "floor": {"width": 8, "depth": 6},
        "walls": [{"points": [[0, 3], [8, 3]], "thickness": 0.12, "openings": [{"start": 1, "end": 2}]}],
        "rooms": [
            {"name": "south", "polygon": [[0, 0], [8, 0], [8, 3], [0, 3]]},
            {"name": "north", "polygon": [[0, 3], [8, 3], [8, 6], [0, 6]]},
        ],
        "landmarks": [
            {"class": "bed", "id": "bed-1", "x": 2, "y": 1, "width": 2, "depth": 0.9, "height": 0.6},
            {"class": "bed", "id": "bed-2", "x": 5, "y": 1, "width": 2, "depth": 0.9, "height": 0.6},
            # flush on the wall's north face (0.06 off the centre line), facing north
            {
                "class": "sign",
                "x": 4,
                "y": 3.08,
                "z": 1.5,
                "width": 0.4,
                "depth": 0.04,
                "height": 0.3,
                "yaw": 180,
                "mount": "wall",
            },
        ],
    }
    data.update(over)
    return data


def _with_landmark(**lm):
    data = _two_rooms()
    data["landmarks"] = [*data["landmarks"], {"class": "x", "width": 0.3, "depth": 0.3, "height": 0.5, **lm}]
    return data


def _front(lm: Landmark) -> np.ndarray:
    return np.array([math.sin(lm.yaw), -math.cos(lm.yaw)])


# --- classes and instances --------------------------------------------------------------------


def test_classes_are_unique_and_ids_name_instances():
    site = site_from_mapping(_two_rooms())
    assert site.classes == ("bed", "sign")
    assert site.ids == ("bed-1", "bed-2", "sign")
    assert not site.unique_classes
    assert [lm.id for lm in site.instances("bed")] == ["bed-1", "bed-2"]
    assert site.instances("sofa") == ()
    assert site.landmark("bed-2").x == pytest.approx(5)
    np.testing.assert_allclose(site.positions(["sign", "bed-1"]), [[4, 3.08], [2, 1]])
    with pytest.raises(
        KeyError, match=r"no landmark 'bed' in site 't'\. It is the class of 2 landmarks: .*'bed-1'"
    ):
        site.landmark("bed")
    with pytest.raises(
        KeyError, match=r"no landmark 'bed-3' in site 't'\. Did you mean 'bed-[12]' or 'bed-[12]'"
    ):
        site.landmark("bed-3")
    site.check_classes(["sign", "bed"])  # a detector predicts each class once


def test_a_site_without_ids_means_what_it_meant():
    ward = load_site("ward")
    assert ward.unique_classes and ward.ids == ward.classes
    assert all(lm.id == lm.class_name for lm in ward)
    mapping = site_to_mapping(ward)
    assert not any("id" in item for item in mapping["landmarks"])
    assert "walls" not in mapping and "rooms" not in mapping
    assert ward.walls == () and ward.rooms == ()
    ward.require_unique_classes("ranging")  # no refusal


def test_landmark_id_defaults_to_the_class():
    assert Landmark("bed", 1, 1, 0, 2, 0.9, 0.6).id == "bed"
    assert Landmark("bed", 1, 1, 0, 2, 0.9, 0.6, id="bed-2").id == "bed-2"


def test_a_site_built_in_python_refuses_an_id_used_twice():
    lm = Landmark("bed", 1, 1, 0, 2, 0.9, 0.6)
    with pytest.raises(InputError, match=r"landmark id used twice in site 't'.*Got 'bed' instead"):
        Site("t", np.array([[0, 0], [8, 0], [8, 6], [0, 6]], float), (lm, lm))


def test_require_unique_classes_names_the_class_and_the_way_out():
    with pytest.raises(
        InputError,
        match=r"site 't' has 2 landmarks of class 'bed'; ranging needs unique "
        r"classes: use --associate$",
    ):
        site_from_mapping(_two_rooms()).require_unique_classes("ranging")


REFUSING = (
    "add_true_ranges",
    "calibrate",
    "captures_from_dataset",
    "range_boxes",
    "range_mape",
    "read_ranges_gated",
    "true_observations",
)


def _refusal(name: str, site: Site) -> None:
    import pandas as pd

    from workbench.app.analysis import add_true_ranges, true_observations
    from workbench.localize.evaluate import range_mape
    from workbench.localize.io import read_ranges_gated
    from workbench.localize.ranging.boxes import range_boxes
    from workbench.localize.ranging.calibrate import calibrate, captures_from_dataset

    cam = load_camera("robot-cam")
    row = {"image": "a.jpg", "landmark": "bed", "range": "2"}
    calls = {
        "range_boxes": lambda: range_boxes([], cam, site),
        "read_ranges_gated": lambda: read_ranges_gated("missing.csv", site),
        "captures_from_dataset": lambda: captures_from_dataset(None, site, cam),
        "calibrate": lambda: calibrate([], cam, site),
        "range_mape": lambda: range_mape([row], "r.csv", truth={"a.jpg": {"x": 1, "y": 1}}, site=site),
        "true_observations": lambda: true_observations(Pose(1, 1, 0), site, cam, ["bed"]),
        "add_true_ranges": lambda: add_true_ranges(pd.DataFrame([row]), {}, site),
    }
    calls[name]()


@pytest.mark.parametrize("name", REFUSING)
def test_class_keyed_callers_refuse_repeated_classes(name):
    with pytest.raises(
        InputError, match=r"site 'clinic' has 9 landmarks of class 'exit_sign'; .* needs unique"
    ):
        _refusal(name, load_site("clinic"))


def test_calibration_rendering_refuses_repeated_classes(tmp_path):
    from workbench.datasets.synth import SynthSettings, render_calibration

    with pytest.raises(InputError, match=r"has 9 landmarks of class 'exit_sign'; the calibration mode"):
        render_calibration("clinic", "robot-cam", tmp_path / "out", SynthSettings(progress=False))
    assert not (tmp_path / "out").exists()


# --- walls and line of sight ------------------------------------------------------------------


def test_wall_pieces_cut_out_the_openings():
    wall = Wall(np.array([[0, 0], [4, 0], [4, 3]]), 0.1, (Opening(1, 2), Opening(3.5, 4.5, 1.0)))
    assert wall.length == pytest.approx(7)
    assert wall.solid_intervals() == [(0.0, 1), (2, 3.5), (4.5, 7.0)]
    seg = solid_segments([wall])
    np.testing.assert_allclose(seg, [[[0, 0], [1, 0]], [[2, 0], [3.5, 0]], [[4, 0.5], [4, 3]]])
    boxes = wall_boxes([wall], 2.8)
    lintels = [(b.start, b.end, b.bottom) for b in boxes if b.bottom > 0]
    # the second door turns the corner: its lintel is two slabs
    assert lintels == [
        ((1.0, 0.0), (2.0, 0.0), 2.1),
        ((3.5, 0.0), (4.0, 0.0), 1.0),
        ((4.0, 0.0), (4.0, 0.5), 1.0),
    ]
    np.testing.assert_allclose(boxes[0].footprint(), [[0, -0.05], [1, -0.05], [1, 0.05], [0, 0.05]])


WALL = solid_segments([Wall(np.array([[0, 2], [4, 2]]), 0.12, (Opening(1, 2),))])
CORNER = solid_segments([Wall(np.array([[0, 2], [2, 2], [2, 4]]))])


@pytest.mark.parametrize(
    ("segments", "point", "target", "visible"),
    [
        (WALL, (1.5, 1), (1.5, 3), True),  # through the door
        (WALL, (3, 1), (3, 3), False),
        (WALL, (3, 3), (3, 2.06), True),  # a sign on the wall's face, from its own side
        (WALL, (3, 1), (3, 2.06), False),  # ... and from behind
        (WALL, (3, 1), (3, 2.0), True),  # on the centre line: from either side
        (WALL, (3, 3), (3, 2.0), True),
        (WALL, (0.5, 1), (2.5, 3), True),  # diagonally through the door
        (WALL, (3, 1), (6, 3), True),  # past the wall's end
        (CORNER, (1, 3), (3, 1), False),  # through the corner's vertex: joints do not leak
        (CORNER, (1, 3), (1.5, 3.5), True),
        (np.zeros((0, 2, 2)), (0, 0), (9, 9), True),
    ],
)
def test_line_of_sight(segments, point, target, visible):
    assert line_of_sight(np.array([point]), np.array([target]), segments).tolist() == [[visible]]


def test_line_of_sight_shapes_and_blocks():
    rng = np.random.default_rng(0)
    pts, tgt = rng.uniform(0, 4, (700, 2)), rng.uniform(0, 4, (9, 2))
    many = np.tile(WALL, (200, 1, 1))  # small blocks: the same answer
    seen = line_of_sight(pts, tgt, WALL)
    assert seen.shape == (700, 9)
    np.testing.assert_array_equal(line_of_sight(pts, tgt, many), seen)
    same_side = (pts[:, None, 1] < 2) == (tgt[None, :, 1] < 2)
    assert seen[same_side].all() and not seen.all()


def test_site_line_of_sight_rooms_and_free_floor():
    site = site_from_mapping(_two_rooms())
    assert site.room_of(np.array([[1, 1], [4, 5], [1.5, 3.0], [9, 9]])) == ["south", "north", "south", None]
    seen = site.line_of_sight(np.array([[4, 5], [1.5, 5]]), site.positions())
    assert seen.tolist() == [[False, False, True], [True, False, True]]
    free = site.is_free(np.array([[4, 3.0], [4, 3.07], [1.5, 3.0], [4, 4]]), margin=0.05)
    assert free.tolist() == [False, False, True, True]
    np.testing.assert_allclose(segment_distance(np.array([[4, 4]]), site.occluders).min(), 1.0)


def test_a_concave_floor_hides_around_its_corner():
    site = site_from_mapping(
        {
            "floor": {"polygon": [[0, 0], [4, 0], [4, 2], [2, 2], [2, 4], [0, 4]]},
            "landmarks": [{"class": "a", "x": 3.5, "y": 1, "width": 0.3, "depth": 0.3, "height": 1}],
        }
    )
    assert site.line_of_sight(np.array([[1, 3.5], [1, 1]]), site.positions()).tolist() == [[False], [True]]
    assert len(site.occluders) == len(polygon_edges(site.floor))


# --- the file: round trips and errors ---------------------------------------------------------


def test_ids_walls_rooms_round_trip(tmp_path):
    site = load_site("clinic")
    save_site(site, tmp_path / "c.yaml")
    again = load_site(tmp_path / "c.yaml")
    assert again.ids == site.ids and again.classes == site.classes
    assert again.walls == site.walls and again.rooms == site.rooms
    items = site_to_mapping(site)["landmarks"]
    assert "id" in items[0] and "id" not in items[-1]  # an exit sign has an id, the fridge is its class
    inch = site_from_mapping(
        {
            **_two_rooms(),
            "units": "in",
            "floor": {"width": 320, "depth": 240},
            "walls": [{"points": [[0, 120], [320, 120]], "openings": [{"start": 40, "end": 76}]}],
            "rooms": [],
            "landmarks": [
                {"class": "a", "id": "a-1", "x": 20, "y": 20, "width": 10, "depth": 10, "height": 20}
            ],
        }
    )
    assert inch.walls[0].thickness == pytest.approx(0.12)  # the default is metres, whatever the units
    save_site(inch, tmp_path / "i.yaml")
    back = load_site(tmp_path / "i.yaml")
    assert back.ids == ("a-1",) and back.units == "in"
    np.testing.assert_allclose(back.walls[0].points, inch.walls[0].points)
    assert back.walls[0].openings[0].end == pytest.approx(76 * 0.0254)
    assert back.walls[0].thickness == pytest.approx(0.12)


def _opening(**o):
    return {"walls": [{"points": [[0, 3], [8, 3]], "openings": [o]}]}


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (
            _two_rooms(
                landmarks=[
                    {"class": "bed", "id": "b", "x": 2, "y": 1, "width": 1, "depth": 1, "height": 1},
                    {"class": "cot", "id": "b", "x": 5, "y": 1, "width": 1, "depth": 1, "height": 1},
                ]
            ),
            r"landmarks\[1\]\.id: duplicated landmark id \(also landmarks\[0\]\)\. Got 'b' instead",
        ),
        (
            _two_rooms(
                landmarks=[
                    {"class": "bed", "x": 2, "y": 1, "width": 1, "depth": 1, "height": 1},
                    {"class": "bed", "x": 5, "y": 1, "width": 1, "depth": 1, "height": 1},
                ]
            ),
            r"landmarks\[1\]\.class: duplicated class name \(also landmarks\[0\]\): .*needs an id on each",
        ),
        (
            _with_landmark(x=4, y=3, id="x"),
            r"landmarks\[3\]: walls\[0\] cuts through the landmark: .* 0\.06 off",
        ),
        (
            _with_landmark(x=1.5, y=3, z=1.9, height=0.5),
            r"landmarks\[3\]: walls\[0\] \(its lintel above a door\) cuts through the landmark",
        ),
        (
            _two_rooms(rooms=[{"name": "south", "polygon": [[0, 0], [8, 0], [8, 3], [0, 3]]}]),
            r"^site\.yaml: landmarks\[2\]: landmark lies outside every room: "
            r"its centre \(4, 3\.08\) is in none "
            r"of the 1 rooms\. Got 'sign' instead",
        ),
        (
            _two_rooms(**_opening(start=7.5, end=8.5)),
            r"walls\[0\]\.openings\[0\]: opening lies outside its wall, which is 8 long\. Got \[7\.5, 8\.5\]",
        ),
        (
            _two_rooms(**_opening(start=-1, end=0.5)),
            r"walls\[0\]\.openings\[0\]: opening lies outside its wall",
        ),
        (
            _two_rooms(**_opening(start=2, end=2)),
            r"walls\[0\]\.openings\[0\]\.end: must be greater than start",
        ),
        (
            _two_rooms(**_opening(start=2, end=3, height=0)),
            r"walls\[0\]\.openings\[0\]\.height: must be positive",
        ),
        (
            _two_rooms(**_opening(start=2, end=3, width=1)),
            r"openings\[0\]\.width: unknown opening key 'width'",
        ),
        (
            _two_rooms(
                walls=[
                    {
                        "points": [[0, 3], [8, 3]],
                        "openings": [{"start": 1, "end": 2}, {"start": 1.5, "end": 2.5}],
                    }
                ]
            ),
            r"walls\[0\]\.openings\[1\]: opening overlaps walls\[0\]\.openings\[0\]",
        ),
        (
            _two_rooms(walls=[{"points": [[0, 3], [9, 3]]}]),
            r"walls\[0\]\.points: point \(9, 3\) is off the floor",
        ),
        (
            _two_rooms(walls=[{"points": [[0, 3]]}]),
            r"walls\[0\]\.points: must be at least 2 finite \[x, y\] pairs",
        ),
        (
            _two_rooms(walls=[{"points": [[0, 3], [0, 3], [8, 3]]}]),
            r"walls\[0\]\.points: must not repeat a point",
        ),
        (_two_rooms(walls=[{"thickness": 0.1}]), r"walls\[0\]\.points: is required"),
        (
            _two_rooms(walls=[{"points": [[0, 3], [8, 3]], "thickness": -1}]),
            r"walls\[0\]\.thickness: must be positive\. Got -1",
        ),
        (
            _two_rooms(walls=[{"points": [[0, 3], [8, 3]], "thikness": 1}]),
            r"walls\[0\]\.thikness: unknown wall key 'thikness'\. Did you mean 'thickness'",
        ),
        (
            _two_rooms(walls=[{"points": [[0, 3], [8, 3]], "height": 3}]),
            r"walls\[0\]\.height: must be at most the site's wall height \(2\.8\)",
        ),
        (_two_rooms(walls={"points": []}), r"^site\.yaml: walls: must be a list"),
        (
            _two_rooms(
                rooms=[
                    {"name": "a", "polygon": [[0, 0], [8, 0], [8, 6]]},
                    {"name": "a", "polygon": [[0, 0], [8, 6], [0, 6]]},
                ]
            ),
            r"rooms\[1\]\.name: duplicated room name \(also rooms\[0\]\)\. Got 'a' instead",
        ),
        (
            _two_rooms(rooms=[{"name": "a/b", "polygon": [[0, 0], [8, 0], [8, 6]]}]),
            r"rooms\[0\]\.name: must not hold a path separator",
        ),
        (
            _two_rooms(rooms=[{"name": "a", "polygon": [[0, 0], [1, 1], [2, 2]]}]),
            r"rooms\[0\]\.polygon: must enclose a non-zero area",
        ),
        (
            _two_rooms(rooms=[{"name": "a", "polygon": [[0, 0], [9, 0], [9, 6]]}]),
            r"rooms\[0\]\.polygon: point \(9, 0\) is off the floor",
        ),
        (_two_rooms(rooms=[{"polygon": [[0, 0], [8, 0], [8, 6]]}]), r"rooms\[0\]\.name: is required"),
        (_with_landmark(x=6, y=1.5, id="../x"), r"landmarks\[3\]\.id: must not hold a path separator"),
        (_with_landmark(x=6, y=1.5, id=3), r"landmarks\[3\]\.id: must be a string \(quote it in YAML\)"),
    ],
)
def test_building_errors_name_file_field_value(data, match):
    with pytest.raises(InputError, match=match):
        site_from_mapping(data, file="site.yaml")


@pytest.mark.parametrize(
    "lm",
    [
        {"x": 1.5, "y": 3, "z": 0, "height": 2.0},  # in the doorway, under the lintel
        {"x": 1.5, "y": 3.08, "z": 2.2, "depth": 0.04, "height": 0.3},  # over the door, on the lintel's face
        {"x": 6, "y": 2.94 - 0.15, "z": 0},  # against the south face
        {"x": 6, "y": 3.06 + 0.15, "z": 0},  # against the north face
    ],
)
def test_landmarks_may_touch_walls_and_stand_in_doors(lm):
    assert len(site_from_mapping(_with_landmark(**lm))) == 4


# --- the clinic preset ------------------------------------------------------------------------


def test_clinic_is_a_building_with_look_alikes():
    site = load_site("clinic")
    x0, y0, x1, y1 = site.bounds
    assert x1 - x0 >= 25 and y1 - y0 >= 12
    names = [r.name for r in site.rooms]
    assert "corridor" in names and len(names) - 1 >= 5
    assert len(site) >= 30 and len(site.walls) >= 5
    counts = Counter(lm.class_name for lm in site)
    for cls in ("exit_sign", "bed", "hand_sanitizer", "fire_extinguisher"):
        lms = site.instances(cls)
        assert len(lms) >= 4
        # identical appearance: one size, one mount, no photos of their own
        assert len({(lm.width, lm.depth, lm.height, lm.mount) for lm in lms}) == 1
        assert all(lm.appearance is None for lm in lms)
    assert counts["reception_desk"] == counts["vending_machine"] == 1
    assert None not in site.room_of(site.positions())
    assert all(w.thickness == pytest.approx(0.12) for w in site.walls)
    widths = [o.end - o.start for w in site.walls for o in w.openings]
    assert len(widths) >= 6 and all(0.9 - 1e-9 <= d <= 1.2 + 1e-9 for d in widths)


def _nearest_wall(site: Site, p: np.ndarray) -> tuple[float, float, np.ndarray, Wall | None]:
    """(distance to the nearest centre line or floor edge, its half thickness, the nearest point, wall)."""
    best = (math.inf, 0.0, p, None)
    for wall in site.walls:
        for seg in wall.pieces([(0.0, wall.length)]):  # doors included: a sign may hang on a lintel
            d = float(segment_distance(p[None], seg[None])[0, 0])
            if d < best[0]:
                a, b = seg
                t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0, 1)
                best = (d, wall.thickness / 2, a + t * (b - a), wall)
    edge = float(segment_distance(p[None], polygon_edges(site.floor))[0].min())
    return (edge, 0.0, p, None) if edge < best[0] else best


def test_clinic_wall_landmarks_hang_flush_facing_their_room():
    site = load_site("clinic")
    on_walls = [lm for lm in site if lm.mount == "wall"]
    assert len(on_walls) >= 20
    for lm in on_walls:
        n = _front(lm)
        back = lm.position - n * lm.depth / 2
        dist, half, nearest, _ = _nearest_wall(site, back)
        assert dist == pytest.approx(half, abs=1e-6), lm.id
        assert np.dot(lm.position - nearest, n) > 0 or half == 0, lm.id  # the wall is behind it
        room = site.room_of(lm.position)[0]
        assert site.room_of(lm.position + 0.3 * n) == [room], lm.id  # it faces into its room


def test_clinic_exit_signs_hang_over_doors_and_each_door_has_a_sanitizer():
    site = load_site("clinic")
    doors = 0
    for lm in site.instances("exit_sign"):
        _, _, nearest, wall = _nearest_wall(site, lm.position - _front(lm) * lm.depth / 2)
        if wall is None:  # over the main entrance or the corridor's end, on the outer wall
            continue
        along = float(np.linalg.norm(nearest - wall.points[0]))
        door = [o for o in wall.openings if o.start <= along - lm.width / 2 and along + lm.width / 2 <= o.end]
        assert len(door) == 1 and lm.z >= door[0].height, lm.id
        doors += 1
    assert doors == sum(len(w.openings) for w in site.walls)
    assert len(site.instances("hand_sanitizer")) == doors


def test_clinic_walls_hide_other_rooms():
    site = load_site("clinic")
    ward = np.array([[9.0, 3.0]])  # inside ward-1
    seen = dict(zip(site.ids, site.line_of_sight(ward, site.positions())[0]))
    assert seen["ward-1-bed-1"] and seen["ward-1-bed-2"]
    assert not seen["ward-2-bed-1"] and not seen["fridge"] and not seen["reception_desk"]
    corridor = dict(zip(site.ids, site.line_of_sight(np.array([[9.0, 7.0]]), site.positions())[0]))
    assert corridor["ward-1-bed-2"]  # through the ward's door
    assert not corridor["ward-2-bed-1"] and corridor["extinguisher-3"] and corridor["exit-east"]
