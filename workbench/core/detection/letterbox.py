"""The letterbox: fit an image into a square, keep its aspect, pad the rest, and map boxes both ways.

numpy and OpenCV only (no torch): training, the torch detector and the onnxruntime detector on a
robot use the very same code, and an exported model's metadata records :data:`PAD_VALUE`.

The map is an exact affine one per axis. The image of ``w x h`` pixels is resized to
``new_w x new_h = round(w * s) x round(h * s)`` with ``s = min(S / w, S / h)`` and placed at the
integer offset ``(pad_x, pad_y)`` inside the ``S x S`` canvas. Because ``round`` changes the scale
a little, each axis keeps its own *actual* scale ``sx = new_w / w``, ``sy = new_h / h``, which is
the scale OpenCV's resize uses (it maps pixel centres ``(i + 0.5) / sx - 0.5``, i.e. continuous
coordinates ``x' = x * sx``). A box maps with ``x' = x * sx + pad_x`` and back with
``x = (x' - pad_x) / sx``: no drift, only float rounding (far below 1e-4 px).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from workbench.core.detection.detections import Detections
from workbench.core.errors import InputError
from workbench.core.images import read_bgr

PAD_VALUE = 114  # the grey of the padding (Ultralytics' value, so their models' inputs look alike)


@dataclass(frozen=True)
class LetterboxInfo:
    """How one image was letterboxed: enough to map boxes back to the original pixels."""

    orig_width: int
    orig_height: int
    size: int  # the square side S
    scale_x: float
    scale_y: float
    pad_x: int
    pad_y: int

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def letterbox_info(width: int, height: int, size: int) -> LetterboxInfo:
    """The letterbox geometry of a ``width x height`` image in an ``size x size`` square."""
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive. Got {width}x{height} instead.")
    s = min(size / width, size / height)
    new_w = min(size, max(1, round(width * s)))
    new_h = min(size, max(1, round(height * s)))
    return LetterboxInfo(
        orig_width=int(width),
        orig_height=int(height),
        size=int(size),
        scale_x=new_w / width,
        scale_y=new_h / height,
        pad_x=(size - new_w) // 2,
        pad_y=(size - new_h) // 2,
    )


def resize_to_fit(image: NDArray[np.uint8], size: int) -> tuple[NDArray[np.uint8], LetterboxInfo]:
    """Resize (no padding yet) so the image fits the square; returns the image and the geometry."""
    h, w = image.shape[:2]
    info = letterbox_info(w, h, size)
    new_w, new_h = round(w * info.scale_x), round(h * info.scale_y)
    if (new_w, new_h) != (w, h):
        interp = cv2.INTER_AREA if new_w < w else cv2.INTER_LINEAR
        image = cv2.resize(image, (new_w, new_h), interpolation=interp)
    return image, info


def pad_to_square(
    image: NDArray[np.uint8], size: int, pad_value: int = PAD_VALUE
) -> tuple[NDArray, int, int]:
    """Centre ``image`` (at most ``size`` a side) in a ``size x size`` canvas: (canvas, pad_x, pad_y)."""
    h, w = image.shape[:2]
    if h > size or w > size:
        raise ValueError(f"image must fit in {size}x{size}. Got {w}x{h} instead.")
    pad_x, pad_y = (size - w) // 2, (size - h) // 2
    canvas = np.full((size, size, *image.shape[2:]), pad_value, dtype=image.dtype)
    canvas[pad_y : pad_y + h, pad_x : pad_x + w] = image
    return canvas, pad_x, pad_y


def letterbox(
    image: NDArray[np.uint8], size: int, pad_value: int = PAD_VALUE
) -> tuple[NDArray[np.uint8], LetterboxInfo]:
    """Letterbox an ``H x W (x C)`` image into ``size x size``; returns the canvas and its geometry."""
    resized, info = resize_to_fit(image, size)
    canvas, _, _ = pad_to_square(resized, size, pad_value)
    return canvas, info


def boxes_to_letterbox(boxes: ArrayLike, info: LetterboxInfo) -> NDArray[np.float64]:
    """Original-image xyxy boxes ``(N, 4)`` -> letterbox-pixel xyxy boxes."""
    b = np.array(boxes, dtype=np.float64).reshape(-1, 4)
    b[:, [0, 2]] = b[:, [0, 2]] * info.scale_x + info.pad_x
    b[:, [1, 3]] = b[:, [1, 3]] * info.scale_y + info.pad_y
    return b


def boxes_from_letterbox(boxes: ArrayLike, info: LetterboxInfo, *, clip: bool = True) -> NDArray[np.float64]:
    """Letterbox-pixel xyxy boxes ``(N, 4)`` -> original-image xyxy (the exact inverse of the above).

    ``clip`` limits the result to the original image (a prediction may reach into the padding).
    """
    b = np.array(boxes, dtype=np.float64).reshape(-1, 4)
    b[:, [0, 2]] = (b[:, [0, 2]] - info.pad_x) / info.scale_x
    b[:, [1, 3]] = (b[:, [1, 3]] - info.pad_y) / info.scale_y
    if clip:
        b[:, [0, 2]] = b[:, [0, 2]].clip(0.0, info.orig_width)
        b[:, [1, 3]] = b[:, [1, 3]].clip(0.0, info.orig_height)
    return b


def detections_from_letterbox(det: Detections, info: LetterboxInfo) -> Detections:
    """The same detections with their boxes mapped back to the original image (and clipped to it)."""
    return replace(det, boxes=boxes_from_letterbox(det.boxes, info))


def to_rgb_uint8(image: NDArray, *, source: str | None = None, order: str = "bgr") -> NDArray[np.uint8]:
    """An ``H x W x 3`` RGB uint8 array from any image mode; converts or refuses with a message.

    Grayscale (``H x W`` or ``H x W x 1``) is repeated to three channels, an alpha channel is dropped,
    16-bit is scaled to 8-bit (``/ 257``); empty, float and other channel counts raise
    :class:`~workbench.core.errors.InputError` naming ``source``. ``order`` is the channel order of
    ``image``: ``"bgr"`` as ``cv2.imread`` gives it, ``"rgb"`` as a caller's array usually is.
    """
    where = source or "image"
    a = np.asarray(image) if image is not None else np.zeros((0,), np.uint8)
    if a.size == 0 or a.ndim not in (2, 3):
        raise InputError(f"expected an image of shape H x W or H x W x C, not empty (shape {a.shape}); "
                         "the image is empty or could not be decoded", file=where, show_value=False)
    if a.dtype == np.uint16:
        a = (a.astype(np.float32) / 257.0).round().astype(np.uint8)
    elif a.dtype != np.uint8:
        raise InputError(f"unsupported pixel type {a.dtype}: pass uint8 or uint16 pixels (scale floats to "
                         "0..255 and cast to uint8)", file=where, show_value=False)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.shape[2] not in (1, 3, 4):
        raise InputError(f"expected 1, 3 or 4 channels, got {a.shape[2]}", file=where, show_value=False)
    if a.shape[2] == 1:
        return np.ascontiguousarray(np.repeat(a, 3, axis=2))
    a = a[:, :, :3]
    return np.ascontiguousarray(a[:, :, ::-1] if order == "bgr" else a)


def read_rgb(path: str, *, source: str | None = None) -> NDArray[np.uint8]:
    """Read an image file as RGB uint8, whatever its mode; raise ``InputError`` if it cannot be read."""
    # IMREAD_COLOR applies the EXIF orientation (as annotation tools display the image) and turns
    # grayscale, 16-bit and alpha images into 8-bit BGR.

    try:  # regular files only, the size checked from the header before decoding
        image = read_bgr(path)
    except InputError as exc:
        raise InputError(exc.reason, file=source or path, show_value=False) from None
    try:
        return to_rgb_uint8(image, source=str(path))
    except InputError as exc:
        raise InputError(exc.reason, file=source or path, show_value=False) from None
