"""Image facts from the file header only: size, channels, colour mode, format, EXIF orientation.

Nothing here decodes pixels (``PIL.Image.open`` reads the header lazily and ``.load()`` is never
called), so reading 10,000 headers takes a second or two, not minutes. Whether the pixel data is
complete (a truncated JPEG) is a question for validation, which decodes on purpose.

EXIF orientations 5-8 rotate the image by 90 degrees: a phone photo stored 4000x3000 with
orientation 6 is *shown* (and annotated, by LabelImg and most tools) as 3000x4000. ``width`` and
``height`` are the displayed size; ``raw_width`` and ``raw_height`` the stored one. An orientation
tag outside 1..8 (0, 65537) is read as 1, as Pillow, OpenCV and Ultralytics read it, and kept in
``invalid_orientation`` (``lwb validate`` warns: ``exif_orientation_invalid``).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from typing import Any

from PIL import Image, UnidentifiedImageError

from workbench.core.errors import InputError
from workbench.core.images import check_image_size, check_regular_file, header_size

_EXIF_ORIENTATION = 0x0112
_SWAPPING_ORIENTATIONS = frozenset({5, 6, 7, 8})


@dataclass(frozen=True)
class ImageInfo:
    """What the header of one image says. ``width``/``height`` are after EXIF orientation."""

    width: int
    height: int
    channels: int
    mode: str
    format: str | None
    exif_orientation: int = 1
    raw_width: int = 0
    raw_height: int = 0
    invalid_orientation: Any = None  # the EXIF orientation tag when it is not 1..8 (read as 1)

    def __post_init__(self) -> None:
        # raw size defaults to the displayed one (orientation 1), so ImageInfo(w, h, c, m, f) is valid
        if not self.raw_width:
            object.__setattr__(self, "raw_width", self.height if self.swaps_axes else self.width)
        if not self.raw_height:
            object.__setattr__(self, "raw_height", self.width if self.swaps_axes else self.height)

    @property
    def swaps_axes(self) -> bool:
        """True when EXIF orientation rotates by 90 degrees (the stored width is the shown height)."""
        return self.exif_orientation in _SWAPPING_ORIENTATIONS

    @property
    def is_rgb(self) -> bool:
        return self.mode == "RGB"


def _orientation(im: Image.Image) -> tuple[int, Any]:
    """(orientation, the tag's value when it is not one of 1..8, else None).

    An invalid value (0, 65537, text) is read as 1, not rotated, as Pillow's ``exif_transpose``,
    OpenCV and Ultralytics read it; it is kept so that validation can say so.
    """
    # Image.Image.getexif, not the subclass's: PngImageFile.getexif decodes the whole image to find
    # an EXIF chunk placed after the pixel data. The base method reads what the header gave.
    try:
        raw = Image.Image.getexif(im).get(_EXIF_ORIENTATION, 1)
    except Exception:  # a broken EXIF block is no reason to refuse the image; orientation unknown = 1
        return 1, None
    try:
        value = int(raw)
    except (TypeError, ValueError):
        return 1, raw if isinstance(raw, int | float | str) else repr(raw)[:40]
    return (value, None) if 1 <= value <= 8 else (1, value)


def read_image_info(path: str | os.PathLike[str]) -> ImageInfo:
    """Read an image's header (never its pixels) and return its :class:`ImageInfo`.

    Raises :class:`InputError` naming the file when it is missing or is not an image Pillow knows.
    """
    path = check_regular_file(path)  # a FIFO named x.jpg would block the read forever
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                raw_w, raw_h = im.size
                mode = im.mode
                fmt = im.format
                orientation, invalid = _orientation(im)
                channels = len(im.getbands())
    except FileNotFoundError:
        raise InputError("image file does not exist", file=path, show_value=False) from None
    except IsADirectoryError:
        raise InputError("expected an image file, found a folder", file=path, show_value=False) from None
    except UnidentifiedImageError:
        raise InputError("not an image file Pillow can read", file=path, show_value=False) from None
    except Image.DecompressionBombError:
        # Pillow will not even open it: the size alone says why, and no pixel is ever decoded
        check_image_size(path, *header_size(path))
        raise
    except (OSError, SyntaxError, ValueError) as exc:
        raise InputError(f"cannot read the image header ({exc})", file=path, show_value=False) from None
    swap = orientation in _SWAPPING_ORIENTATIONS
    return ImageInfo(
        width=raw_h if swap else raw_w,
        height=raw_w if swap else raw_h,
        channels=channels,
        mode=mode,
        format=fmt,
        exif_orientation=orientation,
        raw_width=raw_w,
        raw_height=raw_h,
        invalid_orientation=invalid,
    )
