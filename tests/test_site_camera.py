"""Site and camera files: presets, unit conversion, round trips, and one test per error message."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from workbench.core.camera import (
    Camera,
    Pose,
    camera_from_mapping,
    load_camera,
    reference_focal_length,
    save_camera,
)
from workbench.core.errors import InputError
from workbench.core.site import load_site, save_site, site_from_mapping


def _site(**over):
    data = {
        "name": "t",
        "units": "m",
        "floor": {"width": 8, "depth": 6},
        "landmarks": [
            {"class": "a", "x": 1, "y": 1, "width": 0.5, "depth": 0.5, "height": 1},
            {"class": "b", "x": 6, "y": 4, "width": 0.5, "depth": 0.5, "height": 1},
        ],
    }
    data.update(over)
    return data


def test_presets_load():
    ward = load_site("ward")
    assert len(ward) == 10 and ward.bounds == (0, 0, 8, 6)
    heights = sorted(lm.height for lm in ward)
    assert heights[0] == pytest.approx(0.3) and heights[-1] == pytest.approx(2.0)
    assert sum(lm.mount == "wall" for lm in ward) >= 2
    lab = load_site("lab-room")
    assert lab.units == "in" and len(lab) == 7
    assert lab.bounds[2:] == pytest.approx((161 * 0.0254, 169 * 0.0254))
    assert load_camera("robot-cam").image_size == (640, 480)
    assert load_camera("phone-cam").image_size == (1280, 720)


def test_units_convert_and_round_trip(tmp_path):
    data = _site(
        units="in",
        floor={"width": 100, "depth": 100},
        landmarks=[{"class": "a", "x": 50, "y": 50, "width": 10, "depth": 10, "height": 20}],
    )
    site = site_from_mapping(data)
    assert site.landmark("a").height == pytest.approx(20 * 0.0254)
    assert site.to_file_units(site.landmark("a").x) == pytest.approx(50)
    save_site(site, tmp_path / "s.yaml")
    again = load_site(tmp_path / "s.yaml")
    assert again.units == "in" and again.landmark("a").x == pytest.approx(site.landmark("a").x)
    np.testing.assert_allclose(again.floor, site.floor)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"units": "furlong"}, r"units: unknown unit.*Got 'furlong'"),
        (
            {"landmarks": [{"class": "a", "x": 9, "y": 1, "width": 0.5, "depth": 0.5, "height": 1}]},
            r"landmarks\[0\]: landmark lies outside the floor",
        ),
        (
            {"landmarks": [{"class": "a", "x": 1, "y": 1, "width": -0.5, "depth": 0.5, "height": 1}]},
            r"landmarks\[0\]\.width: must be positive\. Got -0\.5",
        ),
        (
            {
                "landmarks": [
                    {"class": "a", "x": 1, "y": 1, "width": 1, "depth": 1, "height": 1},
                    {"class": "a", "x": 5, "y": 1, "width": 1, "depth": 1, "height": 1},
                ]
            },
            r"landmarks\[1\]\.class: duplicated class name",
        ),
        (
            {
                "landmarks": [
                    {"class": "a", "x": 1, "y": 1, "width": 1, "depth": 1, "height": 1},
                    {"class": "b", "x": 1.5, "y": 1.2, "width": 1, "depth": 1, "height": 1},
                ]
            },
            r"landmarks\[1\]: landmark overlaps landmarks\[0\]",
        ),
        (
            {"landmarks": [{"class": "a", "x": 1, "y": 1, "widht": 1, "depth": 1, "height": 1}]},
            r"unknown landmark key 'widht'\. Did you mean 'width'",
        ),
        ({"floor": {"polygon": [[0, 0], [1, 1]]}}, r"floor\.polygon: must be at least 3"),
        ({"landmarks": []}, r"landmarks: must be a non-empty list"),
        (
            {"landmarks": [{"class": "a", "x": 9, "y": 1, "width": 0.5, "depth": 0.5, "height": 1}]},
            r"^site\.yaml: landmarks\[0\]: .*footprint corner \(8\.75, 0\.75\) is off the floor "
            r"\(x 0\.\.8, y 0\.\.6\)\. Got 'a' instead",
        ),
        (
            {
                "landmarks": [
                    {"class": "a", "x": 1, "y": 1, "width": 1, "depth": 1, "height": 1},
                    {"class": "b", "x": 3, "y": 1, "width": 1, "depth": 1, "height": 1, "hieght": 2},
                ]
            },
            r"^site\.yaml: landmarks\[1\]\.hieght: unknown landmark key 'hieght'\. Did you mean 'height'",
        ),
        (
            {
                "landmarks": [
                    {"class": "a", "x": 1, "y": 1, "width": 1, "depth": 1, "height": 1,
                     "center_offsets": {"vertex": -0.1, "vertical_edge": 0.2, "horizontal_edge": 0.1}},
                ]
            },
            r"landmarks\[0\]\.center_offsets\.vertex: must be positive\. Got -0\.1",
        ),
        (  # an L-shaped floor: every corner of the long thin box is on the floor, its middle is not
            {
                "floor": {"polygon": [[0, 0], [4, 0], [4, 2], [2, 2], [2, 4], [0, 4]]},
                "landmarks": [{"class": "a", "x": 2.2, "y": 2.2, "width": 3, "depth": 0.2, "height": 1,
                               "yaw": -45}],
            },
            r"landmarks\[0\]: landmark lies outside the floor: a wall cuts through its footprint",
        ),
        (
            {"units": "in",
             "landmarks": [{"class": "a", "x": 1, "y": 1, "width": 1, "depth": 1, "height": -2}]},
            r"^site\.yaml: landmarks\[0\]\.height: must be positive\. Got -2 instead",
        ),
    ],
)
def test_site_errors_name_file_field_value(change, match):
    with pytest.raises(InputError, match=match):
        site_from_mapping(_site(**change), file="site.yaml")


def test_stacked_landmarks_do_not_overlap():
    # a sign above a cabinet shares the footprint but not the height range
    site = site_from_mapping(
        _site(
            landmarks=[
                {"class": "cab", "x": 1, "y": 1, "width": 1, "depth": 0.5, "height": 1},
                {"class": "sign", "x": 1, "y": 1, "z": 1.5, "width": 0.3, "depth": 0.05, "height": 0.3},
            ]
        )
    )
    assert site.is_free(np.array([[1.0, 1.0]])).tolist() == [False]
    assert site.is_free(np.array([[4.0, 3.0]])).tolist() == [True]


def test_polygon_floor_contains():
    site = site_from_mapping(
        _site(
            floor={"polygon": [[0, 0], [8, 0], [8, 6], [4, 6], [4, 3], [0, 3]]},
            landmarks=[{"class": "a", "x": 1, "y": 1, "width": 0.5, "depth": 0.5, "height": 1}],
        )
    )
    inside = site.on_floor(np.array([[1, 1], [6, 5], [2, 5], [8, 6]]))
    assert inside.tolist() == [True, True, False, True]


def test_check_classes_lists_differences():
    site = site_from_mapping(_site())
    site.check_classes(["b", "a"])
    with pytest.raises(InputError, match=r"not in the site: \['c'\].*does not know: \['b'\]"):
        site.check_classes(["a", "c"])


def test_projection_height_matches_pinhole():
    cam = Camera("c", 640, 480, 500.0, 500.0, 319.5, 239.5, mount_height=1.0)
    pose = Pose(0.0, 0.0, 0.0)  # looking along +x
    for d, h_real in [(2.0, 0.5), (5.0, 1.8), (9.0, 0.3)]:
        top, bottom = np.array([[d, 0, 1.0 + h_real / 2]]), np.array([[d, 0, 1.0 - h_real / 2]])
        uv = cam.project(cam.to_camera_frame(np.vstack([top, bottom]), pose))
        assert uv[1, 1] - uv[0, 1] == pytest.approx(500 * h_real / d, abs=1e-9)
        assert uv[0, 0] == pytest.approx(320.0)  # the continuous image centre
    assert cam.bearing(np.array([[320.0 - 500.0, 240.0]]))[0] == pytest.approx(math.pi / 4)


def test_bearing_inverts_projection_with_distortion_and_pitch():
    cam = camera_from_mapping(
        {
            "image_size": [640, 480],
            "fx": 500,
            "fy": 500,
            "cx": 319.5,
            "cy": 239.5,
            "distortion": [-0.05, 0.01, 0.001, -0.001, 0.0],
            "pitch": 5,
        }
    )
    pose = Pose(1.0, 2.0, 0.7)
    pts = np.array([[5.0, 4.0, 1.0], [4.0, 5.0, 2.0], [6.0, 2.5, 0.3]])
    uv = cam.project(cam.to_camera_frame(pts, pose))
    expected = np.arctan2(pts[:, 1] - 2.0, pts[:, 0] - 1.0) - 0.7
    np.testing.assert_allclose(cam.bearing(uv), expected, atol=1e-6)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"fx": -1}, r"fx: must be a positive number\. Got -1"),
        ({"image_size": [640]}, r"image_size: must be \[width, height\]"),
        ({"units": "parsec"}, r"units: unknown unit"),
        ({"distortion": [1, 2]}, r"distortion: must be 4 or 5"),
        ({"pitch": 95}, r"pitch: must lie strictly between"),
        ({"focal": 3}, r"unknown camera key 'focal'"),
        ({"cx": 5000}, r"^cam\.yaml: cx: the principal point must lie inside the image \(-0\.5 \.\. 639\.5"),
        ({"cy": -3}, r"cy: the principal point must lie inside the image \(-0\.5 \.\. 479\.5\)\. Got -3"),
        ({"calibration": {"fits": [1, 2]}}, r"calibration\.fits: must map landmark classes to"),
        ({"calibration": {"focal_px": {"shelf": -3}}}, r"calibration\.focal_px\.shelf: must be a positive"),
        ({"mount_height": -1}, r"mount_height: must be a number >= 0\. Got -1"),
    ],
)
def test_camera_errors(change, match):
    data = {"image_size": [640, 480], "fx": 500, "fy": 500}
    data.update(change)
    with pytest.raises(InputError, match=match):
        camera_from_mapping(data, file="cam.yaml")


def test_camera_round_trip_and_calibration(tmp_path):
    cam = load_camera("robot-cam")
    path = tmp_path / "cam.yaml"
    save_camera(cam, path)
    again = load_camera(path)
    assert again.K.tolist() == cam.K.tolist() and again.distortion == cam.distortion
    raw = yaml.safe_load(path.read_text())
    raw["calibration"] = {"method": "reference", "focal_px": {"shelf": 530.0}}
    path.write_text(yaml.safe_dump(raw))
    calibrated = load_camera(path)
    assert calibrated.focal_for("shelf") == 530.0 and calibrated.focal_for("bed") == cam.fy


def test_reference_focal_length_averages_captures():
    # h = FL * H / D with FL = 520 -> each capture gives 520 back
    d = np.arange(40, 101, 5) * 0.0254
    h = 520 * 0.5 / d
    assert reference_focal_length(h, d, 0.5) == pytest.approx(520)
    with pytest.raises(ValueError, match="real_height must be positive"):
        reference_focal_length(h, d, 0)


@pytest.mark.parametrize("preset", ["ward", "lab-room"])
def test_preset_landmarks_face_into_the_room(preset):
    site = load_site(preset)
    x0, y0, x1, y1 = site.bounds
    for lm in site:
        front = np.array([math.sin(lm.yaw), -math.cos(lm.yaw)])  # local -y turned by yaw
        ahead = lm.position + front * (max(lm.width, lm.depth) / 2 + 0.3)
        assert x0 < ahead[0] < x1 and y0 < ahead[1] < y1, lm.class_name


def test_a_folder_named_like_a_preset_does_not_hide_it(tmp_path, monkeypatch):
    (tmp_path / "ward").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_site("ward").name == "ward"
    with pytest.raises(InputError, match=r"nope\.yaml: file not found"):
        load_site("nope.yaml")
    with pytest.raises(InputError, match=r"no site preset or file of that name\. Did you mean 'ward'"):
        load_site("wardd")
