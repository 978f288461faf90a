"""Header-only image facts: size after EXIF orientation, channels from the mode, clear errors."""

from __future__ import annotations

import pytest
from PIL import Image

from workbench.core.errors import InputError
from workbench.datasets.imageinfo import ImageInfo, read_image_info


@pytest.mark.parametrize(
    ("mode", "fmt", "suffix", "channels"),
    [
        ("RGB", "JPEG", ".jpg", 3),
        ("L", "JPEG", ".jpg", 1),
        ("CMYK", "JPEG", ".jpg", 4),
        ("RGBA", "PNG", ".png", 4),
        ("LA", "PNG", ".png", 2),
        ("P", "PNG", ".png", 1),
        ("I;16", "PNG", ".png", 1),
        ("1", "PNG", ".png", 1),
    ],
)
def test_channels_and_mode_from_header(tmp_path, mode, fmt, suffix, channels):
    path = tmp_path / f"im{suffix}"
    Image.new(mode, (7, 5)).save(path, fmt)
    info = read_image_info(path)
    assert (info.width, info.height, info.channels, info.mode, info.format) == (7, 5, channels, mode, fmt)
    assert info.exif_orientation == 1
    assert (info.raw_width, info.raw_height) == (7, 5)
    assert info.is_rgb is (mode == "RGB")


@pytest.mark.parametrize(
    ("orientation", "swapped"), [(1, False), (3, False), (5, True), (6, True), (8, True)]
)
def test_exif_orientation_swaps_width_and_height(tmp_path, orientation, swapped):
    path = tmp_path / "phone.jpg"
    exif = Image.Exif()
    exif[0x0112] = orientation
    Image.new("RGB", (40, 30)).save(path, "JPEG", exif=exif.tobytes())
    info = read_image_info(path)
    assert info.exif_orientation == orientation
    assert (info.raw_width, info.raw_height) == (40, 30)
    assert (info.width, info.height) == ((30, 40) if swapped else (40, 30))
    assert info.swaps_axes is swapped


def test_png_exif_is_read_without_decoding(tmp_path, monkeypatch):
    path = tmp_path / "o.png"
    exif = Image.Exif()
    exif[0x0112] = 6
    Image.new("RGB", (4, 2)).save(path, "PNG", exif=exif.tobytes())

    def no_load(self, *a, **k):
        raise AssertionError("pixels decoded")

    monkeypatch.setattr(Image.Image, "load", no_load)
    from PIL import ImageFile

    monkeypatch.setattr(ImageFile.ImageFile, "load", no_load)
    info = read_image_info(path)
    assert (info.width, info.height, info.exif_orientation) == (2, 4, 6)


def test_raccoon_grayscale_images_are_recognised(raccoon_subset):
    gray = {p.name for p in (raccoon_subset / "images").iterdir() if read_image_info(p).channels == 1}
    assert gray == {"raccoon-150.jpg", "raccoon-152.jpg", "raccoon-161.jpg"}


def test_default_raw_size_follows_orientation():
    assert ImageInfo(30, 40, 3, "RGB", "JPEG", 6).raw_width == 40
    assert ImageInfo(30, 40, 3, "RGB", "JPEG").raw_width == 30


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"nope\.jpg: image file does not exist"):
        read_image_info(tmp_path / "nope.jpg")


def test_folder_is_not_an_image(tmp_path):
    with pytest.raises(InputError, match="expected an image file, found a folder"):
        read_image_info(tmp_path)


def test_not_an_image(tmp_path):
    path = tmp_path / "notes.jpg"
    path.write_text("hello")
    with pytest.raises(InputError, match=r"notes\.jpg: not an image file Pillow can read"):
        read_image_info(path)
