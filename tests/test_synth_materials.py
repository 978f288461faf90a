"""Landmark materials (no printed class names), photo textures, background photos and people."""

from __future__ import annotations

import os
from dataclasses import replace

import cv2
import numpy as np
import pytest

from workbench.core.appearance import Appearance
from workbench.core.errors import ConfigError, InputError
from workbench.core.site import load_site
from workbench.datasets.synth import texels
from workbench.datasets.synth import textures as tx
from workbench.datasets.synth.materials import MATERIALS, make_look, material_for
from workbench.datasets.synth.photos import background_texture, load_backgrounds, photo_textures

PRESET_LANDMARKS = [lm for name in ("ward", "lab-room") for lm in load_site(name)]


def _mean_rgb(img: np.ndarray) -> np.ndarray:
    return img.reshape(-1, 3).astype(np.float64).mean(0)


@pytest.mark.parametrize(
    ("name", "material"),
    [
        ("fridge", "painted_metal"),
        ("mini_fridge", "painted_metal"),
        ("cabinet", "painted_metal"),  # not a bin, though it contains one
        ("locker", "painted_metal"),
        ("fire_extinguisher", "painted_metal"),
        ("shelf", "wood"),
        ("coffee_table", "wood"),
        ("bedside_table", "wood"),  # not a bed
        ("wardrobe", "wood"),
        ("bed", "fabric"),
        ("desk_chair", "fabric"),  # a chair before a desk
        ("armchair", "fabric"),
        ("sofa", "fabric"),
        ("monitor_cart", "screen"),
        ("tv", "screen"),
        ("poster", "picture"),
        ("whiteboard", "picture"),
        ("exit_sign", "sign"),
        ("clock", "clock"),
        ("hand_sanitizer", "plastic"),
        ("wheelie_bin", "plastic"),
        ("Soap-Dispenser", "plastic"),
    ],
)
def test_material_for_picks_by_keyword(name, material):
    assert material_for(name) == material


def test_material_for_unknown_names_is_a_stable_generic_pick():
    picks = {material_for(f"thing{i}") for i in range(40)}
    assert picks <= {"wood", "painted_metal", "brushed_metal", "fabric", "plastic"}
    assert len(picks) > 2
    assert material_for("thing7") == material_for("thing7")


def test_no_face_prints_a_class_name(monkeypatch):
    drawn: list[tuple[str, str]] = []
    current = [""]
    real = cv2.putText

    def spy(img, text, *args, **kwargs):
        drawn.append((current[0], text))
        return real(img, text, *args, **kwargs)

    monkeypatch.setattr(cv2, "putText", spy)
    for lm in PRESET_LANDMARKS:
        for variant in (0, 1):
            current[0] = lm.class_name
            tx.landmark_textures(lm.class_name, lm.width, lm.depth, lm.height, 3, variant=variant)
    assert {name for name, _ in drawn} == {"exit_sign"}  # the one landmark whose real face has text
    assert {text for _, text in drawn} == {"EXIT"}


@pytest.mark.parametrize("lm", PRESET_LANDMARKS, ids=lambda lm: lm.class_name)
def test_faces_have_the_texel_size_of_their_face(lm):
    tex = tx.landmark_textures(lm.class_name, lm.width, lm.depth, lm.height, 0)
    sizes = {
        "front": (lm.width, lm.height),
        "back": (lm.width, lm.height),
        "left": (lm.depth, lm.height),
        "right": (lm.depth, lm.height),
        "top": (lm.width, lm.depth),
        "bottom": (lm.width, lm.depth),
    }
    assert tuple(tex) == texels.FACES
    for face, img in tex.items():
        w, h = texels.texture_size(*sizes[face], texels.LANDMARK_PX_PER_M)
        assert img.shape == (h, w, 3) and img.dtype == np.uint8, face


def test_textures_are_pure_functions_of_class_site_seed_and_variant():
    a = tx.landmark_textures("fridge", 0.6, 0.6, 1.8, 5, variant=2)
    b = tx.landmark_textures("fridge", 0.6, 0.6, 1.8, 5, variant=2)
    assert all(np.array_equal(a[f], b[f]) for f in texels.FACES)
    assert not np.array_equal(
        a["front"], tx.landmark_textures("fridge", 0.6, 0.6, 1.8, 6, variant=2)["front"]
    )


@pytest.mark.parametrize("pair", [("fridge", "cabinet"), ("locker", "cabinet"), ("shelf", "wardrobe")])
def test_classes_of_one_shape_differ(pair):
    a, b = (tx.landmark_textures(n, 0.6, 0.6, 1.8, 0)["front"].astype(np.float64) for n in pair)
    assert np.abs(a - b).mean() > 10


@pytest.mark.parametrize("name", ["fridge", "cabinet", "bed", "armchair", "hand_sanitizer", "poster"])
def test_look_alike_variants_share_the_family_in_other_colours(name):
    size = (0.8, 0.6, 1.2)
    first = tx.landmark_textures(name, *size, 0)
    looks = [make_look(name, size, 0, variant=v) for v in (0, 1, 2)]
    assert len({look.material for look in looks}) == 1 and len({look.kind for look in looks}) == 1
    for v in (1, 2):
        other = tx.landmark_textures(name, *size, 0, variant=v)
        assert np.abs(_mean_rgb(first["front"]) - _mean_rgb(other["front"])).sum() > 25, v
    assert not np.array_equal(
        tx.landmark_textures(name, *size, 0, variant=1)["front"],
        tx.landmark_textures(name, *size, 0, variant=2)["front"],
    )


def test_exit_sign_variants_still_say_exit(monkeypatch):
    texts = []
    real = cv2.putText
    monkeypatch.setattr(
        cv2, "putText", lambda img, text, *a, **k: texts.append(text) or real(img, text, *a, **k)
    )
    for seed in range(4):
        tx.landmark_textures("exit_sign", 0.4, 0.04, 0.3, seed, variant=seed % 2)
    assert texts == ["EXIT"] * 4


def test_material_override_and_its_check():
    wood = tx.landmark_textures("fridge", 0.6, 0.6, 1.8, 0, material="wood")
    assert not np.array_equal(wood["front"], tx.landmark_textures("fridge", 0.6, 0.6, 1.8, 0)["front"])
    assert set(MATERIALS) >= {"wood", "sign", "clock"}
    with pytest.raises(ConfigError, match="material"):
        tx.landmark_textures("fridge", 0.6, 0.6, 1.8, 0, material="glass")


def test_people_wear_varied_clothes():
    bank = tx.person_bank(0, 24)
    assert len(bank) == 24 and all(p.shape == (192, 64, 4) and p.dtype == np.uint8 for p in bank)
    assert all(np.array_equal(a, b) for a, b in zip(bank, tx.person_bank(0, 24)))
    for p in bank:
        assert set(np.unique(p[..., 3])) <= {0, 255} or p[..., 3].min() == 0  # a cut-out
        assert p[0, 0, 3] == 0 and p[100, 32, 3] == 255
    torsos = np.array([_mean_rgb(p[50:90, 24:40, :3]) for p in bank])
    legs = np.array([_mean_rgb(p[150:175, 20:30, :3]) for p in bank])
    assert torsos.std(0).mean() > 25 and legs.std(0).mean() > 20
    # patterned clothing: some torsos are far from flat
    assert max(p[50:90, 24:40, :3].astype(float).std() for p in bank) > 25


# --- photos ------------------------------------------------------------------------------------


def _photo(path, rgb, size=(120, 90)):
    img = np.zeros((size[1], size[0], 3), np.uint8)
    img[:] = rgb[::-1]  # written as BGR
    img[:, : size[0] // 2] = (np.array(rgb[::-1]) * 0.5).astype(np.uint8)  # a darker left half
    cv2.imwrite(str(path), img)
    return path


def test_photo_textures_fill_every_face(tmp_path):
    front = _photo(tmp_path / "front.png", (200, 40, 40))
    right = _photo(tmp_path / "right.jpg", (30, 180, 60))
    app = Appearance(front=front, right=right)
    tex = photo_textures(app, 0.6, 0.5, 1.2)
    assert tuple(sorted(tex)) == tuple(sorted(texels.FACES))
    sizes = {
        "front": (0.6, 1.2),
        "back": (0.6, 1.2),
        "left": (0.5, 1.2),
        "right": (0.5, 1.2),
        "top": (0.6, 0.5),
        "bottom": (0.6, 0.5),
    }
    for face, img in tex.items():
        w, h = texels.texture_size(*sizes[face], texels.LANDMARK_PX_PER_M)
        assert img.shape == (h, w, 3) and img.dtype == np.uint8, face
    assert np.allclose(tex["front"][5, -5], (200, 40, 40), atol=3)  # read as RGB
    assert np.allclose(tex["right"][5, -5], (30, 180, 60), atol=3)  # its own photo
    left = _mean_rgb(tex["left"])  # from the front's darker left border
    assert left[0] > left[1] + 40 and left[0] < 160
    assert _mean_rgb(tex["back"]).sum() < _mean_rgb(tex["top"]).sum()  # the back is darker


def test_landmark_face_textures_dispatch(tmp_path):
    lm = load_site("ward").landmark("fridge")
    assert all(
        np.array_equal(a, b)
        for a, b in zip(
            tx.landmark_face_textures(lm, 2).values(),
            tx.landmark_textures("fridge", 0.6, 0.6, 1.8, 2).values(),
        )
    )
    with_photo = replace(lm, appearance=Appearance(front=_photo(tmp_path / "f.png", (40, 60, 200))))
    own = tx.landmark_face_textures(with_photo, 2)
    assert np.allclose(own["front"][5, -5], (40, 60, 200), atol=3)
    alike = tx.landmark_face_textures(with_photo, 2, variant=1)
    assert np.abs(_mean_rgb(alike["front"]) - _mean_rgb(own["front"])).sum() > 40
    assert all(alike[f].shape == own[f].shape for f in texels.FACES)
    assert np.array_equal(alike["front"], tx.landmark_face_textures(with_photo, 2, variant=1)["front"])


@pytest.mark.parametrize(
    ("files", "match"),
    [
        ({}, r"no image files in the backgrounds folder \(it is empty\)"),
        ({"notes.txt": b"hello", "fake.jpg": b"not a jpeg"}, r"found fake\.jpg, notes\.txt, none an image"),
    ],
)
def test_load_backgrounds_refuses_a_folder_without_images(tmp_path, files, match):
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    with pytest.raises(InputError, match=match):
        load_backgrounds(tmp_path)


def test_load_backgrounds_refuses_a_missing_folder(tmp_path):
    with pytest.raises(InputError, match="backgrounds folder does not exist"):
        load_backgrounds(tmp_path / "nope")
    (tmp_path / "file.png").write_bytes(b"x")
    with pytest.raises(InputError, match="is not a folder"):
        load_backgrounds(tmp_path / "file.png")


def test_load_backgrounds_reads_images_by_name_and_follows_links_to_images_only(tmp_path):
    _photo(tmp_path / "b.png", (10, 200, 10))
    big = np.zeros((1500, 3000, 3), np.uint8)
    cv2.imwrite(str(tmp_path / "a.jpg"), big)
    (tmp_path / "readme.txt").write_text("not a photo")
    (tmp_path / "sub").mkdir()
    os.symlink(tmp_path / "readme.txt", tmp_path / "c.png")  # a link named like an image, to a text
    os.symlink(tmp_path / "b.png", tmp_path / "d.png")
    photos = load_backgrounds(tmp_path)
    assert len(photos) == 3  # a.jpg, b.png and d.png (the link to b.png)
    assert photos[0].shape == (512, 1024, 3)  # shrunk to 1024 on its long side
    assert np.allclose(photos[1][0, -1], (10, 200, 10), atol=2) and np.array_equal(photos[1], photos[2])


@pytest.mark.parametrize("kind", ["wall", "floor"])
def test_background_texture_covers_the_size_seamlessly(tmp_path, kind):
    def ramp(h, w):  # dark to bright, left to right and top to bottom: a plain tiling would jump at a seam
        x, y = np.meshgrid(np.linspace(0, 255, w), np.linspace(0, 255, h))
        return np.dstack([x, y, (x + y) / 2]).astype(np.uint8)

    photos = (ramp(60, 80), ramp(90, 40))
    tex = background_texture(photos, 7.3, 2.8, 100.0, 4, kind)
    assert tex.shape == (280, 730, 3) and tex.dtype == np.uint8
    assert np.array_equal(tex, background_texture(photos, 7.3, 2.8, 100.0, 4, kind))
    for axis in (0, 1):  # mirrored tiles: no seam jumps from bright back to dark
        assert np.abs(np.diff(tex.astype(int), axis=axis)).max() < 30
    with pytest.raises(ValueError, match="kind"):
        background_texture(photos, 1, 1, 100.0, 0, "ceiling")
