"""Image checks of validation: a file missing, undecodable, of the wrong size or colour mode."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.errors import InputError
from workbench.core.images import check_image_size, check_regular_file, image_format
from workbench.core.io_utils import escapes_lexically, safe_join

from ..findings import _finding
from ..imageinfo import ImageInfo, read_image_info

__all__ = ["check_image", "decode_problem"]

_MODE_NAMES = {
    "1": "bilevel (1-bit)", "L": "grayscale", "LA": "grayscale with alpha", "P": "palette",
    "PA": "palette with alpha", "RGBA": "RGB with alpha", "CMYK": "CMYK", "YCbCr": "YCbCr",
    "I": "32-bit integer grayscale", "I;16": "16-bit grayscale", "I;16B": "16-bit grayscale",
    "I;16L": "16-bit grayscale", "F": "32-bit float grayscale", "RGB;16": "16-bit RGB",
    "RGBA;16": "16-bit RGB with alpha",
}


def check_image(ds: Dataset, im: ImageAnnotation, *, decode: bool = False,
                follow_symlinks: bool = True) -> list[dict[str, Any]]:
    """Findings about one image file: missing, undecodable, size disagreeing, not RGB.

    An image reached through a symbolic link that leads outside the dataset folder (the workbench's
    own ``--link symlink`` output, an ``images/`` folder on shared storage) is followed and noted
    (``image_symlink``), and must be an image by its content; with ``follow_symlinks=False`` it is
    refused, as a path written with ``..`` always is.
    """
    ann_file = im.source or im.path
    leaves = escapes_lexically(im.path)
    linked = False
    if not leaves:
        try:
            safe_join(ds.root, im.path, source=ann_file)
        except InputError:
            linked, leaves = True, not follow_symlinks
    if leaves:
        how = " through a symbolic link (--no-follow-symlinks)" if linked else ""
        return [_finding("field_invalid", ann_file, field=_entry_field(im, "path"), value=im.path,
                         message=f"image path leads outside the dataset folder{how}; it is not read, and a "
                                 "fix leaves the image out")]
    path = ds.image_path(im)  # unresolved, as the user wrote it (symlinked images stay readable)
    image_file = str(path)
    if linked and path.is_file():
        target = os.path.realpath(path)
        if image_format(path) is None:
            return [_finding("image_undecodable", image_file, field="path", value=target,
                             message="a symbolic link to a file that is not an image by its content; it is "
                                     "never copied or linked into an output")]
    notes = [_finding("image_symlink", image_file, field="link", value=os.path.realpath(path),
                      message="image is a symbolic link to a file outside the dataset folder (followed)")
             ] if linked and path.is_file() else []
    return notes + _check_image_file(ds, im, path, ann_file, decode)


def _check_image_file(ds: Dataset, im: ImageAnnotation, path: Path, ann_file: str,
                      decode: bool) -> list[dict[str, Any]]:
    image_file = str(path)
    if path.exists() and not path.is_file():  # a FIFO would block the read forever
        try:
            check_regular_file(path)
        except InputError as exc:
            return [_finding("image_undecodable", image_file, field="path", value=im.path,
                             message=exc.reason)]
    if not path.is_file():
        return [_finding("image_missing", ann_file, field=_entry_field(im, "path"), value=im.path,
                         message=f"the annotated image {im.path} does not exist under {ds.root}")]
    try:
        info = read_image_info(path)
    except Exception as exc:  # InputError from the header reader, or anything Pillow throws
        reason = getattr(exc, "reason", None) or str(exc)
        return [_finding("image_undecodable", image_file, field="header", value=im.path, message=reason)]
    try:
        check_image_size(path, info.raw_width, info.raw_height)
    except InputError as exc:
        return [_finding("image_undecodable", image_file, field="size", value=f"{info.width}x{info.height}",
                         message=exc.reason)]
    found = []
    # Without --decode, a JPEG with no end marker in its last 4 KB (a cut download or copy) is decoded
    # to be sure: data appended after the image (motion photos) decodes fine and is no finding.
    if decode or (info.format == "JPEG" and not _jpeg_has_end_marker(path)):
        problem = decode_problem(path, info)
        if problem:
            found.append(_finding("image_undecodable", image_file, field="pixels", value=im.path,
                                  message=problem))
    mismatch = _size_mismatch(im, info)
    if mismatch:
        if _coco_entry(im):  # one JSON holds every image: name the image, and its entry in the JSON
            found.append(_finding("size_mismatch", image_file, field=_entry_field(im, "size"),
                                  value=f"{im.width}x{im.height}", message=f"{mismatch} (COCO entry "
                                  f"{_entry_field(im, 'size')} in {ann_file})"))
        else:
            found.append(_finding("size_mismatch", ann_file, field="size", value=f"{im.width}x{im.height}",
                                  message=mismatch))
    if info.invalid_orientation is not None:
        found.append(_finding("exif_orientation_invalid", image_file, field="exif_orientation",
                              value=info.invalid_orientation,
                              message=f"EXIF orientation {info.invalid_orientation!r} is not one of 1..8: "
                                      "read as 1 (not rotated), as Pillow, OpenCV and Ultralytics read it; "
                                      "check that the image is shown the right way up"))
    mode = _colour_mode(path, info)
    if mode != "RGB":
        name = _MODE_NAMES.get(mode, mode)
        found.append(_finding("color_mode", image_file, field="mode", value=mode,
                              message=f"image is {name} ({mode}), not 8-bit RGB"))
    return found


def _coco_entry(im: ImageAnnotation) -> bool:
    """Whether ``im`` was read from a COCO JSON (which holds many images), not a file of its own."""
    return im.attributes.get("coco_id") is not None and (im.source or "").lower().endswith(".json")


def _entry_field(im: ImageAnnotation, field: str) -> str:
    """``field``, or for an image of a COCO JSON where in the JSON it is (``images[id=7].file_name``),
    so that the findings of two images of one file differ and each can be found there."""
    if not _coco_entry(im):
        return field
    key = {"path": "file_name", "size": "width/height"}.get(field, field)
    return f"images[id={im.attributes['coco_id']}].{key}"


def _size_mismatch(im: ImageAnnotation, info: ImageInfo) -> str:
    if (im.width, im.height) == (info.width, info.height):
        return ""
    text = f"annotation says {im.width}x{im.height}, the image is {info.width}x{info.height}"
    if info.exif_orientation != 1:
        raw = f"{info.raw_width}x{info.raw_height}"
        text += f" as shown (EXIF orientation {info.exif_orientation}; stored {raw})"
        if (im.width, im.height) == (info.raw_width, info.raw_height) and info.swaps_axes:
            text += "; the annotation matches the stored, unrotated size"
    return text


def _colour_mode(path: Path, info: ImageInfo) -> str:
    """Pillow's mode, except that a 16-bit-per-channel PNG (which Pillow opens as RGB) says so."""
    if info.format == "PNG" and info.mode in ("RGB", "RGBA"):
        with open(path, "rb") as fh:
            head = fh.read(26)
        # PNG signature (8) + IHDR length/type (8) + width/height (8), then the bit depth byte
        if len(head) == 26 and head[:8] == b"\x89PNG\r\n\x1a\n" and head[24] == 16:
            return f"{info.mode};16"
    return info.mode


def decode_problem(path: str | os.PathLike[str], info: ImageInfo | None = None) -> str:
    """Decode the whole image; return why it failed ('' when it decodes cleanly)."""
    from PIL import Image, ImageFile

    # If some library set ImageFile.LOAD_TRUNCATED_IMAGES, load() no longer fails on a cut JPEG;
    # the end-marker check below still catches it. Otherwise a clean load() is the proof: a file
    # with data after its end marker (a phone's motion photo) is not truncated.
    try:
        with Image.open(path) as img:
            fmt = img.format
            img.load()
    except Exception as exc:
        return f"cannot decode the pixels ({exc})"
    jpeg = (fmt or (info.format if info else None)) == "JPEG"
    if jpeg and ImageFile.LOAD_TRUNCATED_IMAGES and not _jpeg_has_end_marker(path):
        return "JPEG has no end-of-image marker: the file is truncated"
    return ""


def _jpeg_has_end_marker(path: str | os.PathLike[str]) -> bool:
    # Cameras pad some files after the EOI marker (FFD9), so look in the last 4 KB, not the last 2 bytes
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        size = fh.tell()
        fh.seek(max(0, size - 4096))
        return b"\xff\xd9" in fh.read()


# --- box checks --------------------------------------------------------------------------------
