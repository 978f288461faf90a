"""lwb preview: a grid of images with boxes and class names, one colour per class."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from workbench.core.annotations import Box, Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.config import ConfigError
from workbench.core.errors import InputError
from workbench.datasets.augmentation.augmenter import Augmenter
from workbench.datasets.preview import choose_images, class_colors, draw_boxes, render_preview

TILE = 64
CAPTION = 20


@pytest.fixture
def tiny(tmp_path) -> Dataset:
    """Three grey images (one grayscale on disk), boxes of two classes, one image without boxes."""
    root = tmp_path / "ds"
    (root / "images").mkdir(parents=True)
    sizes = [(80, 60), (40, 100), (64, 64)]
    images = []
    for i, (w, h) in enumerate(sizes):
        pixels = np.full((h, w) if i == 1 else (h, w, 3), 90, np.uint8)
        cv2.imwrite(str(root / "images" / f"im{i}.png"), pixels)
        objects = [] if i == 2 else [
            ObjectAnnotation("sign", Box(5, 5, 30, 25)), ObjectAnnotation("shelf", Box(10, 30, 35, 55)),
        ]
        images.append(ImageAnnotation(path=f"images/im{i}.png", width=w, height=h, objects=objects))
    return Dataset(root=root, images=images, classes=("sign", "shelf"))


def _has_color(image: np.ndarray, rgb: tuple[int, int, int], tol: int = 20) -> bool:
    return bool((np.abs(image.astype(int) - rgb).max(axis=-1) <= tol).any())


def test_class_colors_are_distinct_and_stable():
    colors = class_colors(40)
    assert len(set(colors)) == 40
    assert class_colors(3) == colors[:3]
    assert all(0 <= c <= 255 for rgb in colors for c in rgb)


def test_draw_boxes_outlines_the_box_pixels():
    img = np.zeros((40, 60, 3), np.uint8)
    out = draw_boxes(img, np.array([[10.0, 10.0, 30.0, 20.0]]), [""], [(255, 0, 0)], thickness=1)
    assert img.max() == 0  # the input is not drawn on
    assert tuple(out[15, 10]) == (255, 0, 0) and tuple(out[15, 29]) == (255, 0, 0)  # x1 and x2 - 1
    assert tuple(out[15, 31]) == (0, 0, 0) and tuple(out[15, 20]) == (0, 0, 0)


def test_draw_boxes_labels_with_the_class_colour():
    out = draw_boxes(np.zeros((60, 80, 3), np.uint8), np.array([[10.0, 30.0, 70.0, 55.0]]), ["sofa"],
                     [(0, 200, 0)])
    label_band = out[14:30, 10:40]
    assert _has_color(label_band, (0, 200, 0), tol=0) and _has_color(label_band, (255, 255, 255), tol=60)


def test_grid_layout_colours_and_determinism(tiny, tmp_path):
    out = tmp_path / "grid.png"
    grid = render_preview(tiny, out, n=16, cols=2, tile=TILE, seed=3)
    rows = 2  # 3 images in 2 columns
    assert grid.shape[1] == 2 * TILE and grid.shape[0] > rows * (TILE + CAPTION)  # + legend
    sign, shelf = class_colors(2)
    assert _has_color(grid, sign) and _has_color(grid, shelf)
    written = cv2.cvtColor(cv2.imread(str(out)), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(written, grid)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "grid.png"]  # no temporary file left
    assert render_preview(tiny, None, cols=2, tile=TILE, seed=3).tobytes() == grid.tobytes()


def test_columns_capped_by_the_number_of_images(tiny):
    grid = render_preview(tiny, n=2, cols=4, tile=TILE)
    assert grid.shape[1] == 2 * TILE


def test_augmented_preview_differs_and_is_seeded(tiny):
    plain = render_preview(tiny, tile=TILE, seed=0)
    heavy = render_preview(tiny, tile=TILE, seed=0, augment="heavy")
    again = render_preview(tiny, tile=TILE, seed=0, augment=Augmenter("heavy", classes=tiny.classes))
    assert heavy.shape == plain.shape and heavy.tobytes() != plain.tobytes()
    assert again.tobytes() == heavy.tobytes()


def test_choose_images():
    assert choose_images(5, 16, seed=0) == [0, 1, 2, 3, 4]
    picks = choose_images(100, 10, seed=1)
    assert len(set(picks)) == 10 and picks == sorted(picks) and picks == choose_images(100, 10, seed=1)
    assert picks != choose_images(100, 10, seed=2)


def test_class_outside_the_list_is_drawn_grey(tiny):
    im = tiny.images[0].with_objects([ObjectAnnotation("ghost", Box(5, 5, 60, 50))])
    grid = render_preview(tiny.with_images([im]), tile=TILE)
    assert _has_color(grid[:TILE], (128, 128, 128), tol=0)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"n": 0}, ConfigError, r"n must be a positive integer\. Got 0 instead"),
        ({"cols": 0}, ConfigError, r"cols must be a positive integer\. Got 0 instead"),
        ({"tile": 8}, ConfigError, r"tile must be an integer >= 32\. Got 8 instead"),
        ({"augment": "lite"}, ConfigError, r"Did you mean 'light'\?"),
    ],
)
def test_bad_settings(tiny, kwargs, error, match):
    with pytest.raises(error, match=match):
        render_preview(tiny, **kwargs)


def test_bad_inputs(tiny, tmp_path):
    with pytest.raises(InputError, match="dataset has no images to preview"):
        render_preview(tiny.with_images([]))
    with pytest.raises(ConfigError, match=r"preview file must end in \.png, \.jpg or \.jpeg"):
        render_preview(tiny, tmp_path / "grid.gif", tile=TILE)
    (tiny.root / "images" / "im1.png").unlink()
    with pytest.raises(InputError, match=r"im1\.png: image file does not exist"):
        render_preview(tiny, tile=TILE)


def test_cli_preview_on_real_data(raccoon_subset, bccd_subset, tmp_path, capsys):
    from workbench.app.cli import main

    out = tmp_path / "raccoon.png"
    assert main(["preview", str(raccoon_subset), str(out), "--n", "6", "--cols", "3", "--tile", "96"]) == 0
    assert cv2.imread(str(out)).shape[1] == 3 * 96
    assert "6 of 10 images" in capsys.readouterr().out
    out = tmp_path / "bccd.jpg"
    assert main(["preview", str(bccd_subset), str(out), "--augment", "medium", "--tile", "64",
                 "--no-flip", "WBC"]) == 0
    assert cv2.imread(str(out)).shape[1] == 4 * 64
