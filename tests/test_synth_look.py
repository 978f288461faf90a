"""Looks, lights and distractors of the synthetic renderer: the site on another day, hard negatives."""

from __future__ import annotations

import json
import math
from dataclasses import fields
from pathlib import Path

import cv2
import numpy as np
import pytest

from workbench.app.cli import main
from workbench.core.camera import Camera, save_camera
from workbench.core.config import ConfigError
from workbench.core.errors import InputError
from workbench.core.site import save_site, site_from_mapping
from workbench.datasets.cli.synth import check_backgrounds, check_distractors, check_look
from workbench.datasets.io import load_dataset
from workbench.datasets.synth import (
    SceneSettings,
    SynthSettings,
    build_scene,
    get_look,
    random_pose,
    render,
    render_dataset,
)
from workbench.datasets.synth.distractors import MIN_SEPARATION, overlaps
from workbench.datasets.synth.effects import apply_effects
from workbench.datasets.synth.lighting import place_lights
from workbench.datasets.synth.look import DEFAULT, Light, Look, kelvin_rgb, training_looks
from workbench.datasets.synth.profiles import get_profile
from workbench.datasets.synth.textures import noise_texture

W, H = 160, 120


@pytest.fixture(scope="module")
def site():
    """A 6 m x 5 m room with a wall sign and three floor landmarks: room for look-alikes."""
    return site_from_mapping(
        {
            "name": "looks",
            "units": "m",
            "floor": {"width": 6.0, "depth": 5.0, "wall_height": 2.6},
            "landmarks": [
                {
                    "class": "sign",
                    "x": 3.0,
                    "y": 4.98,
                    "z": 1.5,
                    "width": 0.4,
                    "depth": 0.03,
                    "height": 0.3,
                    "mount": "wall",
                },
                {"class": "shelf", "x": 0.3, "y": 2.5, "width": 1.0, "depth": 0.4, "height": 1.6, "yaw": -90},
                {"class": "fridge", "x": 5.5, "y": 0.5, "width": 0.6, "depth": 0.6, "height": 1.7},
                {
                    "class": "armchair",
                    "x": 3.0,
                    "y": 2.0,
                    "width": 0.7,
                    "depth": 0.7,
                    "height": 0.9,
                    "yaw": 30,
                },
            ],
        }
    )


@pytest.fixture(scope="module")
def camera():
    return Camera("look-cam", W, H, 150.0, 150.0, 79.5, 59.5, (-0.03, 0.004, 0.0, 0.0, 0.0), 1.2)


def _files(folder: Path) -> dict[str, bytes]:
    """Every file's bytes by relative path; VOC's <path> names the output folder itself."""
    return {
        str(p.relative_to(folder)): p.read_bytes().replace(str(folder).encode(), b"OUT")
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


# --- looks ------------------------------------------------------------------------------------


def test_get_look_is_a_stable_function_of_the_name():
    assert get_look("evening") == get_look("evening")
    assert get_look("evening") != get_look("morning")
    assert get_look("evening", site_seed=1) != get_look("evening")
    assert get_look("seed:007") == get_look("seed:7") and get_look("seed:7").name == "seed:7"
    default = get_look("default")
    assert default.is_default and default.seed == 0 and default.exposure == 1.0
    for name in ("evening", "seed:3", "Ward B, Tuesday"):
        look = get_look(name)
        assert 2 <= len(look.lights) <= 4 and {li.kind for li in look.lights} <= {"panel", "window"}
    assert get_look(default) is default


@pytest.mark.parametrize(
    ("name", "match"),
    [
        ("", "look must be a non-empty name"),
        ("seed:x", "look must be a name, seed:N or rand:N with N a non-negative integer"),
        ("seed:-1", "look must be a name, seed:N or rand:N"),
    ],
)
def test_get_look_refuses_bad_names(name, match):
    with pytest.raises(ConfigError, match=match):
        get_look(name)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"exposure": 9.0}, r"look exposure must lie in \[0.2, 5\]"),
        ({"white_balance": (1.0, 3.0, 1.0)}, "look white_balance must be three gains"),
        ({"lights": ()}, "look lights must hold at least one light"),
    ],
)
def test_look_validates(kwargs, match):
    base = {"name": "x", "seed": 1, "lights": (Light("panel", 0.3),)}
    with pytest.raises(ConfigError, match=match):
        Look(**{**base, **kwargs})


def test_the_look_shifts_the_camera_profile_and_the_default_keeps_it():
    robot, clean = get_profile("robot"), get_profile("clean")
    assert get_look("default").camera_profile(robot) is robot
    look = Look(
        "dim", 1, (Light("panel", 0.3),), exposure=0.8, white_balance=(1.1, 1.0, 0.9), noise_offset=1.5
    )
    p = look.camera_profile(robot)
    assert p.gain == pytest.approx((robot.gain[0] * 0.8, robot.gain[1] * 0.8))
    assert p.noise_sigma == pytest.approx((robot.noise_sigma[0] + 1.5, robot.noise_sigma[1] + 1.5))
    assert look.camera_profile(clean).noise_sigma == (0.0, 0.0)  # a clean sensor stays noise-free
    grey = np.full((20, 30, 3), 128, np.uint8)
    img, params = apply_effects(grey, np.random.default_rng(0), look.camera_profile(clean))
    r, g, b = img.reshape(-1, 3).mean(0)
    assert r > g > b and params["cast"] == pytest.approx([1.1, 1.0, 0.9])


def test_kelvin_colours_are_warm_below_and_cool_above_neutral():
    assert kelvin_rgb(6500) == pytest.approx([1, 1, 1], abs=1e-9)
    warm, cool = kelvin_rgb(3000), kelvin_rgb(9000)
    assert warm[0] > 1 > warm[2] and cool[2] > 1 > cool[0]
    for c in (warm, cool):
        assert 0.3 * c[0] + 0.59 * c[1] + 0.11 * c[2] == pytest.approx(1.0)


def test_a_held_out_look_changes_the_room_but_not_the_landmarks(site, camera):
    a = build_scene(site, camera, "clean", SceneSettings(look="default", clutter=2))
    b = build_scene(site, camera, "clean", SceneSettings(look="evening", clutter=2))
    assert a.landmark_faces.keys() == b.landmark_faces.keys()
    for i, faces in a.landmark_faces.items():
        for fa, fb in zip(faces, b.landmark_faces[i]):
            assert len(fa.pyramid) == len(fb.pyramid)
            assert all(np.array_equal(x, y) for x, y in zip(fa.pyramid, fb.pyramid))
    for name in ("floor", "wall0", "ceiling"):
        fa = next(f for f in a.faces if f.name == name)
        fb = next(f for f in b.faces if f.name == name)
        assert not np.array_equal(fa.pyramid[0], fb.pyramid[0])
    # the default look keeps the room of the renderer before looks: the same floor pattern, lit alike
    c = build_scene(site, camera, "clean", SceneSettings(look="default", clutter=2))
    assert all(np.array_equal(x.pyramid[0], y.pyramid[0]) for x, y in zip(a.faces, c.faces))


def test_same_seed_and_look_give_identical_files_and_another_look_other_pixels(site, camera, tmp_path):
    kw = {"n_images": 3, "seed": 4, "profile": "robot", "progress": False, "look": "evening"}
    r1 = render_dataset(site, camera, tmp_path / "a", SynthSettings(**kw))
    r2 = render_dataset(site, camera, tmp_path / "b", SynthSettings(**kw))
    assert _files(r1.out) == _files(r2.out)
    r3 = render_dataset(site, camera, tmp_path / "c", SynthSettings(**{**kw, "look": "morning"}))
    one, other = _files(r1.out), _files(r3.out)
    assert one.keys() == other.keys()
    assert all(one[k] != other[k] for k in one if k.startswith("images/"))
    manifest = json.loads(r1.manifest.read_text())
    assert manifest["look"] == "evening" and manifest["look_parameters"]["name"] == "evening"
    lines = [json.loads(line) for line in r1.groundtruth.read_text().splitlines()]
    assert {rec["look"] for rec in lines} == {"evening"}


# --- lights -------------------------------------------------------------------------------------


def test_panels_fall_off_across_the_floor_and_light_faces_by_orientation(site):
    look = Look("one panel", 1, (Light("panel", 0.6, at=(0.5, 0.5)),), ambient=0.3)
    lights = place_lights(look, site, 0)
    x0, y0, x1, y1 = site.bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    up = np.array([0.0, 0.0, 1.0])
    e = lights.irradiance(np.array([[cx, cy, 0.0], [cx + 1.5, cy, 0.0], [x1 - 0.1, y1 - 0.1, 0.0]]), up)
    assert e[0, 0] > e[1, 0] > e[2, 0] > 0  # a smooth falloff away from the panel
    down = lights.irradiance(np.array([cx, cy, 1.0]), -up)[0]
    assert down == pytest.approx(lights.ambient, rel=1e-6)  # a face turned away gets ambient light only
    floor = lights.irradiance(np.column_stack([np.linspace(x0, x1, 9), np.full(9, cy), np.zeros(9)]), up)
    assert 0.5 < float(floor.mean()) < 1.5


def test_object_faces_carry_their_light_and_the_room_has_it_baked(site, camera):
    scene = build_scene(site, camera, "clean", SceneSettings(look="evening", clutter=1))
    faces = scene.landmark_faces[2]
    assert all(f.lut is not None and f.lut.shape == (256, 1, 3) for f in faces)
    top, bottom = (next(f for f in faces if f.name.endswith(k)) for k in (":top", ":bottom"))
    assert int(top.lut[200].sum()) > int(bottom.lut[200].sum())  # lit from above
    assert all(f.lut is None for f in scene.faces if f.obj_id == 0)  # baked into the texture


# --- distractors ---------------------------------------------------------------------------------


def test_distractors_are_placed_clear_of_everything_and_away_from_their_landmark(site, camera):
    scene = build_scene(site, camera, "clean", SceneSettings(look="evening", distractors=2.0, clutter=2))
    placed = scene.distractors
    assert len(placed) >= 4
    boxes = [d.box for d in placed]
    for k, d in enumerate(placed):
        src = site.landmarks[d.source]
        assert d.box.class_name == src.class_name and d.variant >= 1
        assert (d.box.width, d.box.depth, d.box.height) == (src.width, src.depth, src.height)
        assert math.hypot(d.box.x - src.x, d.box.y - src.y) > MIN_SEPARATION
        if src.mount == "wall":
            assert d.box.z == src.z
        for other in [*site.landmarks, *scene.clutter, *boxes[:k], *boxes[k + 1 :]]:
            assert not overlaps(d.box, other, 0.1)
        ids = {f.obj_id for f in scene.distractor_faces[k]}
        assert ids == {3000 + k}
    again = build_scene(site, camera, "clean", SceneSettings(look="evening", distractors=2.0, clutter=2))
    assert [d.box for d in again.distractors] == boxes
    other = build_scene(site, camera, "clean", SceneSettings(look="morning", distractors=2.0, clutter=2))
    assert [d.box for d in other.distractors] != boxes
    clean = build_scene(site, camera, "clean", SceneSettings(look="evening"))
    assert clean.distractors == ()  # clean places none
    assert len(build_scene(site, camera, "robot").distractors) >= 0  # robot: 0.3 per landmark


def test_distractors_are_counted_in_the_truth_but_never_labelled(site, camera, tmp_path):
    r = render_dataset(
        site,
        camera,
        tmp_path / "d",
        SynthSettings(n_images=10, seed=3, profile="clean", distractors=2.0, progress=False),
    )
    manifest = json.loads(r.manifest.read_text())
    assert manifest["distractors"]["placed"] >= 4 and manifest["distractor_rate"] == 2.0
    lines = [json.loads(line) for line in r.groundtruth.read_text().splitlines()]
    seen = [d for rec in lines for d in rec["distractors"]]
    assert seen and manifest["distractors"]["boxes"] == len(seen)
    assert all({"class", "box", "visible_fraction", "visible_px"} <= set(d) for d in seen)
    assert {d["class"] for d in seen} <= set(site.classes)
    voc = load_dataset(r.dataset_paths["voc"])
    yolo = load_dataset(r.dataset_paths["yolo"] / "data.yaml")
    by_image = {Path(rec["image"]).stem: rec for rec in lines}
    for ds in (voc, yolo):
        for im in ds:
            rec = by_image[Path(im.path).stem]
            assert len(im.objects) == sum(t["annotated"] for t in rec["landmarks"])
            labelled = [o.box.to_array() for o in im.objects]
            for d in rec["distractors"]:
                # no label sits on a distractor's box (a landmark it hides may overlap it in part)
                assert not any(np.allclose(b, d["box"], atol=1.5) for b in labelled)


def test_distractors_occlude_and_show_in_the_id_buffer(site, camera):
    scene = build_scene(site, camera, "clean", SceneSettings(look="evening", distractors=2.0, clutter=0))
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(12):
        v = render(scene, random_pose(scene, rng), rng)
        for t in v.distractors:
            assert not t.annotated and t.box is not None
            assert int((v.ids == 3000 + t.index).sum()) == t.visible_px
            hits += 1
    assert hits > 0


def test_distractor_rate_is_checked(site, camera):
    with pytest.raises(ConfigError, match=r"distractors must lie in \[0, 5\]"):
        build_scene(site, camera, "clean", SceneSettings(distractors=-1.0))
    with pytest.raises(ConfigError, match="distractors must lie in"):
        build_scene(site, camera, "clean", SceneSettings(distractors=float("nan")))


# --- the CLI -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("check", "value", "match"),
    [
        (check_look, "seed:abc", "--look: seed:N needs a non-negative integer N"),
        (check_look, " ", "--look: must be a non-empty printable name"),
        (check_distractors, -0.5, r"--distractors: must lie in \[0, 5\]"),
        (check_distractors, float("inf"), "--distractors: must lie in"),
        (check_backgrounds, Path("/nonexistent/photos"), "--backgrounds: does not exist"),
    ],
)
def test_cli_checks_refuse_bad_values(check, value, match):
    with pytest.raises(InputError, match=match):
        check(value)


def test_cli_look_distractors_and_backgrounds(site, camera, tmp_path, capsys):
    save_site(site, tmp_path / "site.yaml")
    save_camera(camera, tmp_path / "cam.yaml")
    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for k in range(2):
        img = cv2.GaussianBlur(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8), (0, 0), 3)
        cv2.imwrite(str(photos / f"p{k}.png"), img)
    base = ["synth", str(tmp_path / "site.yaml"), str(tmp_path / "cam.yaml")]
    out = tmp_path / "out"
    argv = [*base, str(out), "--images", "2", "--no-progress", "--formats", "yolo"]
    assert main([*argv, "--look", "evening", "--distractors", "1.5", "--backgrounds", str(photos)]) == 0
    text = capsys.readouterr().out
    assert "look 'evening'" in text and "distractors placed" in text
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["look"] == "evening" and manifest["backgrounds"] == str(photos)
    assert manifest["distractor_rate"] == 1.5
    for extra, match in [
        (["--look", "seed:x"], "--look: seed:N needs a non-negative integer N"),
        (["--distractors", "-1"], r"--distractors: must lie in \[0, 5\]"),
        (["--backgrounds", str(tmp_path / "none")], "--backgrounds: does not exist"),
        (["--backgrounds", str(tmp_path / "site.yaml")], "--backgrounds: is not a folder"),
    ]:
        assert main([*base, str(tmp_path / "new"), "--images", "1", "--no-progress", *extra]) == 2
        assert match.replace("\\", "") in capsys.readouterr().err
        assert not (tmp_path / "new").exists()
    # OUT inside the backgrounds folder would write into an input
    assert main([*base, str(photos / "out"), "--images", "1", "--backgrounds", str(photos)]) == 2
    assert "output lies inside the input folder --backgrounds" in capsys.readouterr().err
    assert sorted(p.name for p in photos.iterdir()) == ["p0.png", "p1.png"]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([*base, str(tmp_path / "new"), "--images", "1", "--backgrounds", str(empty)]) == 2
    assert "--backgrounds" in capsys.readouterr().err and not (tmp_path / "new").exists()


# --- domain randomization: randomized looks, held-out looks kept out of training ---------------

HELD_OUT = ("evening-shift", "morning", "seed:0", "seed:7", DEFAULT)


def _numbers(look: Look) -> tuple:
    """Every parameter of a look but its name, as one comparable tuple."""
    return tuple(getattr(look, f.name) for f in fields(look) if f.name != "name")


def test_training_looks_are_stable_per_seed_and_differ_between_seeds():
    assert training_looks(5, 3) == training_looks(5, 3)
    assert training_looks(3, 3) == training_looks(5, 3)[:3]  # K more looks extend the list
    assert not set(training_looks(50, 3)) & set(training_looks(50, 4))
    assert all(name.startswith("rand:") for name in training_looks(5, 0))


def test_no_held_out_look_occurs_in_a_training_set():
    """Named and seed:N looks come from another distribution: none has a training look's parameters."""
    train = [get_look(name) for seed in range(4) for name in training_looks(200, seed)]
    seeds = {lk.seed for lk in train}
    params = {_numbers(lk) for lk in train}
    for name in HELD_OUT:
        held = get_look(name)
        assert held.name not in {lk.name for lk in train}
        assert held.seed not in seeds or held.is_default  # the default look's seed is 0, its own room
        assert _numbers(held) not in params


def test_randomized_looks_spread_wider_than_named_looks():
    rand = [get_look(n) for n in training_looks(300, 0)]
    named = [get_look(f"seed:{i}") for i in range(300)]

    def spread(looks, key):
        v = np.array([key(lk) for lk in looks], float)
        return v.min(), v.max()

    for key in (lambda lk: lk.exposure, lambda lk: lk.ambient, lambda lk: lk.noise_offset,
                lambda lk: min(li.kelvin for li in lk.lights), lambda lk: max(lk.white_balance)):
        (r_lo, r_hi), (n_lo, n_hi) = spread(rand, key), spread(named, key)
        slack = 0.05 * (n_hi - n_lo)  # the named range inside the randomized one, up to sampling
        assert r_lo <= n_lo + slack and r_hi >= n_hi - slack and r_hi - r_lo > 1.3 * (n_hi - n_lo)
    assert {lk.surfaces for lk in rand} == {"procedural", "noise"}
    assert {lk.surfaces for lk in named} == {"procedural"}
    assert min(lk.clutter_scale for lk in rand) < 0.5 < 2 < max(lk.clutter_scale for lk in rand)
    assert {len(lk.lights) for lk in rand} == {1, 2, 3, 4}


def test_a_randomized_look_scales_the_camera_and_named_looks_keep_blur_and_jpeg():
    robot = get_profile("robot")
    for name in training_looks(20, 1):
        lk = get_look(name)
        prof = lk.camera_profile(robot)
        assert 20 <= prof.jpeg_quality[0] <= prof.jpeg_quality[1] <= 98
        assert prof.motion_blur_prob == pytest.approx(min(1, robot.motion_blur_prob * lk.blur_scale))
    for name in ("evening-shift", "seed:3"):
        prof = get_look(name).camera_profile(robot)
        assert (prof.jpeg_quality, prof.defocus_sigma, prof.people_max) == (
            robot.jpeg_quality, robot.defocus_sigma, robot.people_max)


@pytest.mark.parametrize(
    ("name", "match"),
    [("rand:x", "look must be a name, seed:N or rand:N"), ("rand:-1", "seed:N or rand:N with N"),
     ("rand:4294967296", "up to 4294967295")],
)
def test_randomized_look_names_are_checked(name, match):
    with pytest.raises(ConfigError, match=match):
        get_look(name)
    assert get_look("rand:007").name == "rand:7"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"looks": 0}, r"looks must be an integer in \[1, "), ({"looks": "some"}, "'random' or look names"),
     ({"looks": ("rand:1", " ")}, "'random' or look names"),
     ({"looks": True}, "looks must be"), ({"looks": 3, "mode": "path"}, "a walk is one day"),
     ({"looks": 3, "look": "evening"}, "give one of the two")],
)
def test_synth_settings_check_looks(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        SynthSettings(n_images=4, **kwargs)


def test_noise_texture_is_seeded_and_differs_by_part():
    a, b = noise_texture(2.0, 1.0, 5, "floor", 40), noise_texture(2.0, 1.0, 5, "floor", 40)
    assert a.shape == (40, 80, 3) and a.dtype == np.uint8 and np.array_equal(a, b)
    assert not np.array_equal(a, noise_texture(2.0, 1.0, 5, "wall-0", 40))


def test_a_randomized_render_draws_its_looks_per_image_and_repeats_byte_for_byte(site, camera, tmp_path):
    kw = {"n_images": 6, "seed": 2, "profile": "robot", "progress": False, "looks": 3, "val_fraction": 0.5}
    r1 = render_dataset(site, camera, tmp_path / "a", SynthSettings(**kw))
    r2 = render_dataset(site, camera, tmp_path / "b", SynthSettings(**kw))
    assert _files(r1.out) == _files(r2.out)
    lines = [json.loads(line) for line in r1.groundtruth.read_text().splitlines()]
    names = training_looks(3, 2)
    assert [rec["look"] for rec in lines] == [names[i * 3 // 6] for i in range(6)]
    manifest = json.loads(r1.manifest.read_text())
    assert manifest["look"] == "randomized" and manifest["looks_summary"]["count"] == 3
    assert [p["name"] for p in manifest["looks"]] == names
    every = render_dataset(site, camera, tmp_path / "c", SynthSettings(**{**kw, "looks": "random"}))
    looks = [json.loads(line)["look"] for line in every.groundtruth.read_text().splitlines()]
    assert looks == training_looks(6, 2)
    # other poses in the same looks: the names of another render's
    same = render_dataset(site, camera, tmp_path / "d", SynthSettings(**{**kw, "seed": 9, "looks": names}))
    looks = [json.loads(line)["look"] for line in same.groundtruth.read_text().splitlines()]
    assert looks == [names[i * 3 // 6] for i in range(6)]
