"""A landmark's `appearance:` photos in the site file: parsing, errors, and the saved copy."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest

from workbench.core.appearance import Appearance, parse_appearance
from workbench.core.errors import InputError
from workbench.core.site import load_site, save_site, site_from_mapping


def _site(appearance):
    return {
        "name": "room",
        "floor": {"width": 4, "depth": 3},
        "landmarks": [
            {
                "class": "fridge",
                "x": 1,
                "y": 1,
                "width": 0.6,
                "depth": 0.6,
                "height": 1.8,
                "appearance": appearance,
            },
            {"class": "shelf", "x": 3, "y": 2, "width": 1.0, "depth": 0.4, "height": 1.8},
        ],
    }


@pytest.fixture
def photos(tmp_path):
    (tmp_path / "photos").mkdir()
    for name in ("front.jpg", "side.png"):
        cv2.imwrite(str(tmp_path / "photos" / name), np.full((40, 30, 3), 128, np.uint8))
    (tmp_path / "photos" / "notes.jpg").write_text("not an image")
    return tmp_path


def test_paths_resolve_from_the_site_files_folder(photos):
    site = site_from_mapping(
        _site({"front": "photos/front.jpg", "left": "photos/side.png"}), file=str(photos / "site.yaml")
    )
    app = site.landmark("fridge").appearance
    assert app == Appearance(front=photos / "photos" / "front.jpg", left=photos / "photos" / "side.png")
    assert app.front.is_absolute() and app.photos().keys() == {"front", "left"}
    assert site.landmark("shelf").appearance is None
    # a string is the front photo alone
    short = site_from_mapping(_site("photos/front.jpg"), file=str(photos / "site.yaml"))
    assert short.landmark("fridge").appearance == Appearance(front=photos / "photos" / "front.jpg")


def test_saved_copy_resolves_from_anywhere(photos, tmp_path_factory):
    site = site_from_mapping(_site({"front": "photos/front.jpg"}), file=str(photos / "site.yaml"))
    out = tmp_path_factory.mktemp("out")
    save_site(site, out / "site.yaml")
    moved = tmp_path_factory.mktemp("moved")
    shutil.copy(out / "site.yaml", moved / "site.yaml")
    again = load_site(moved / "site.yaml")
    assert again.landmarks == site.landmarks  # equal, appearance included, so hashing agrees too
    assert hash(again.landmark("fridge")) == hash(site.landmark("fridge"))


@pytest.mark.parametrize(
    ("appearance", "field", "match"),
    [
        (
            {"front": "photos/missing.jpg"},
            "appearance.front",
            r"photo file does not exist \(.*missing\.jpg\)",
        ),
        ({"front": "photos/notes.jpg"}, "appearance.front", "is not an image by its content"),
        ({"front": "photos"}, "appearance.front", "expected a photo file, found a folder"),
        ({"front": "photos/front.jpg", "left": 7}, "appearance.left", "must be the path of an image file"),
        (
            {"frnt": "photos/front.jpg"},
            "appearance.frnt",
            r"unknown appearance key 'frnt'\. Did you mean 'front'",
        ),
        ({"left": "photos/side.png"}, "appearance.front", "needs a front photo"),
        ([1, 2], "appearance", "must be a mapping of faces"),
    ],
)
def test_bad_appearance_names_file_field_and_value(photos, appearance, field, match):
    with pytest.raises(InputError, match=match) as err:
        site_from_mapping(_site(appearance), file=str(photos / "site.yaml"))
    assert str(err.value).startswith(f"{photos / 'site.yaml'}: landmarks[0].{field}: ")
    assert err.value.field == f"landmarks[0].{field}"


def test_parse_appearance_directly(photos):
    app = parse_appearance(
        {"front": "front.jpg", "top": "side.png"}, base_dir=photos / "photos", file=None, field="x"
    )
    assert app.top == photos / "photos" / "side.png" and app.back is None
    with pytest.raises(InputError, match=r"^x\.front: photo file does not exist"):
        parse_appearance({"front": "nope.png"}, base_dir=photos, file=None, field="x")


def test_unknown_landmark_key_lists_appearance(photos):
    data = _site({"front": "photos/front.jpg"})
    data["landmarks"][0]["apperance"] = data["landmarks"][0].pop("appearance")
    with pytest.raises(InputError, match="Did you mean 'appearance'"):
        site_from_mapping(data, file=str(photos / "site.yaml"))
