"""Opening image files safely: regular files only, real images only, sizes checked before decoding.

Every command that reads pixels or copies an image goes through here, so that a FIFO named
``x.jpg`` never hangs a command, a 50000 x 50000 PNG is refused from its header before a byte of
it is decoded, and ``/etc/passwd`` behind a symlink named ``x.jpg`` is never copied into an output.
torch-free: the ONNX runtime and ``localize`` use it too.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np

from workbench.core.errors import InputError

# Declared sizes above this are refused before decoding (a 100 MP RGB image decodes to 300 MB).
# LWB_MAX_IMAGE_PIXELS overrides it for the rare user with gigapixel scans.
MAX_IMAGE_PIXELS = 100_000_000

# The first bytes of every format the workbench reads (DNG and MPO are TIFF and JPEG inside).
_MAGIC = (
    (b"\xff\xd8\xff", "JPEG"),
    (b"\x89PNG\r\n\x1a\n", "PNG"),
    (b"BM", "BMP"),
    (b"II*\x00", "TIFF"),
    (b"MM\x00*", "TIFF"),
    (b"GIF87a", "GIF"),
    (b"GIF89a", "GIF"),
    (b"P2", "PGM"), (b"P5", "PGM"), (b"P3", "PPM"), (b"P6", "PPM"),
)


def max_image_pixels() -> int:
    value = os.environ.get("LWB_MAX_IMAGE_PIXELS", "")
    return int(value) if value.isdigit() and int(value) > 0 else MAX_IMAGE_PIXELS


def check_regular_file(path: str | os.PathLike[str], *, what: str = "image") -> Path:
    """``path`` if it is a regular file (links followed); a FIFO, device or folder is refused.

    Opening a FIFO blocks until someone writes to it: a command would hang forever.
    """
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise InputError(f"{what} file does not exist", file=path, show_value=False) from None
    except OSError as exc:
        raise InputError(f"{what} file cannot be read ({exc.strerror})", file=path,
                         show_value=False) from None
    if stat.S_ISDIR(mode):
        article = "an" if what[:1] in "aeiou" else "a"
        raise InputError(f"expected {article} {what} file, found a folder", file=path, show_value=False)
    if not stat.S_ISREG(mode):
        raise InputError(f"{what} is not a regular file (a FIFO, device or socket); only regular files "
                         "are read", file=path, show_value=False)
    return path


def image_format(path: str | os.PathLike[str]) -> str | None:
    """The image format by the file's first bytes (not its name), or None when it is no image."""
    with open(check_regular_file(path), "rb") as fh:
        head = fh.read(16)
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return "WEBP"
    return next((name for magic, name in _MAGIC if head.startswith(magic)), None)


def check_is_image(path: str | os.PathLike[str]) -> str:
    """The format of ``path``; refuse a file that is not an image by its content (whatever its name)."""
    fmt = image_format(path)
    if fmt is None:
        raise InputError("is not an image by its content (no image file signature); it is never copied or "
                         "linked into an output", file=path, show_value=False)
    return fmt


def check_image_size(path: str | os.PathLike[str], width: int, height: int) -> None:
    limit = max_image_pixels()
    if width * height > limit:
        raise InputError(
            f"image is {width} x {height} = {width * height / 1e6:.0f} megapixels, above the limit of "
            f"{limit / 1e6:g} (set LWB_MAX_IMAGE_PIXELS to raise it); it is not decoded",
            file=path, show_value=False)


def header_size(path: str | os.PathLike[str]) -> tuple[int, int]:
    """(width, height) from the header alone (Pillow reads it lazily), after the regular-file check."""
    import warnings

    from PIL import Image, UnidentifiedImageError

    path = check_regular_file(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                return im.size
    except Image.DecompressionBombError:
        return _bomb_size(path)
    except UnidentifiedImageError:
        raise InputError("not an image file Pillow can read", file=path, show_value=False) from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise InputError(f"cannot read the image header ({exc})", file=path, show_value=False) from None


def _bomb_size(path: Path) -> tuple[int, int]:
    """Pillow refuses to open images above twice its own limit; read the size past that refusal."""
    from PIL import Image

    saved = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None  # only to read the header: no pixel is decoded here
    try:
        with Image.open(path) as im:
            return im.size
    finally:
        Image.MAX_IMAGE_PIXELS = saved


def read_bgr(path: str | os.PathLike[str], *, flags: int | None = None) -> np.ndarray:
    """Decode an image file with OpenCV (BGR, EXIF orientation applied), after the safety checks.

    Raises :class:`InputError` naming the file for a non-regular file, a size above the limit, or
    data OpenCV cannot decode.
    """
    import cv2

    path = check_regular_file(path)
    check_image_size(path, *header_size(path))
    data = np.fromfile(path, dtype=np.uint8)  # np.fromfile + imdecode: non-ASCII paths work too
    try:
        image = cv2.imdecode(data, cv2.IMREAD_COLOR if flags is None else flags) if data.size else None
    except cv2.error as exc:
        raise InputError(f"image cannot be decoded ({str(exc).strip().splitlines()[-1][:120]})", file=path,
                         show_value=False) from None
    if image is None:
        raise InputError("image cannot be decoded", file=path, show_value=False)
    return image
