"""A picture of a dataset: a grid of images with their boxes and class names (``lwb preview``).

Each class has one colour of its own (the same in every tile and in the legend), so a mislabelled
box stands out. Tiles are letterboxed to a fixed size and the boxes are drawn after resizing, so line
widths and labels read the same on a 4000 px photo and a 64 px crop. Works on any
:class:`~workbench.core.annotations.Dataset`, augmented (``augment=``) or not.
"""

from __future__ import annotations

import colorsys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.config import require
from workbench.core.errors import ConfigError, InputError
from workbench.core.io_utils import atomic_write_bytes

from .augmentation.augmenter import Augmenter, derive_seed
from .augmentation.dataset import encode_image_rgb, read_image_rgb

# Tableau-like first colours (RGB), easy to tell apart; further classes get golden-ratio hues.
_BASE_COLORS: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
    (227, 119, 194), (188, 189, 34), (23, 190, 207), (255, 187, 120), (152, 223, 138), (255, 152, 150),
)
_CAPTION_H = 20
_FONT_SCALE = 0.42


def class_colors(n: int) -> list[tuple[int, int, int]]:
    """``n`` distinct RGB colours, one per class id (stable: colour ``i`` never depends on ``n``)."""
    colors = list(_BASE_COLORS[:n])
    for i in range(len(colors), n):
        h = (i * 0.618033988749895) % 1.0
        v = 0.95 if i % 2 else 0.75
        r, g, b = colorsys.hsv_to_rgb(h, 0.85, v)
        colors.append((round(r * 255), round(g * 255), round(b * 255)))
    return colors


def _text_color(rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    luminance = 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]
    return (0, 0, 0) if luminance > 140 else (255, 255, 255)


def draw_boxes(
    image: np.ndarray,
    boxes: np.ndarray,
    labels: Sequence[str],
    colors: Sequence[tuple[int, int, int]],
    *,
    thickness: int = 2,
) -> np.ndarray:
    """A copy of the RGB ``image`` with each xyxy box outlined in its colour and labelled.

    Box ``[x1, x2)`` covers pixels ``x1 .. x2 - 1`` (the continuous convention of
    :mod:`workbench.core.boxes`), so the outline is drawn on the box's own outermost pixels.
    """
    import cv2

    out = np.ascontiguousarray(image.copy())
    h, w = out.shape[:2]
    for box, label, color in zip(np.asarray(boxes, dtype=np.float64).reshape(-1, 4), labels, colors):
        x1, y1, x2, y2 = (int(v) for v in np.round(box))
        x2, y2 = max(x1, x2 - 1), max(y1, y2 - 1)
        cv2.rectangle(out, (x1, y1), (x2, y2), tuple(int(c) for c in color), thickness, cv2.LINE_8)
        if not label:
            continue
        (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE, 1)
        ty = y1 - 2 if y1 - th - base - 2 >= 0 else min(y1 + th + 2, h - base)  # above the box, else inside
        tx = min(max(x1, 0), max(w - tw - 2, 0))
        cv2.rectangle(out, (tx, ty - th - 2), (tx + tw + 2, ty + base), tuple(int(c) for c in color), -1)
        cv2.putText(out, label, (tx + 1, ty), cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE, _text_color(color), 1,
                    cv2.LINE_AA)
    return out


def _letterbox(image: np.ndarray, boxes: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """``image`` scaled to fit a ``size`` x ``size`` grey square (centred), and its boxes mapped along."""
    import cv2

    h, w = image.shape[:2]
    scale = size / max(h, w)
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    resized = cv2.resize(image, (nw, nh), interpolation=interp)
    canvas = np.full((size, size, 3), 40, dtype=np.uint8)
    ox, oy = (size - nw) // 2, (size - nh) // 2
    canvas[oy:oy + nh, ox:ox + nw] = resized
    mapped = np.asarray(boxes, dtype=np.float64).reshape(-1, 4) * [nw / w, nh / h, nw / w, nh / h]
    return canvas, mapped + np.array([ox, oy, ox, oy], dtype=np.float64)


def _caption(width: int, text: str) -> np.ndarray:
    """A dark bar with ``text``, shortened from the left (the file name matters most) to fit."""
    import cv2

    bar = np.full((_CAPTION_H, width, 3), 20, dtype=np.uint8)
    text = text.encode("ascii", "replace").decode()  # Hershey fonts are ASCII only
    while len(text) > 3 and cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE, 1)[0][0] > width - 6:
        text = ".." + text[3:]
    cv2.putText(bar, text, (3, _CAPTION_H - 6), cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE, (230, 230, 230), 1,
                cv2.LINE_AA)
    return bar


def _legend(width: int, classes: Sequence[str], colors: Sequence[tuple[int, int, int]]) -> np.ndarray:
    """Rows of colour swatches with class names, wrapped to ``width``."""
    import cv2

    rows: list[list[tuple[str, tuple[int, int, int], int]]] = [[]]
    x = 6
    for name, color in zip(classes, colors):
        tw = cv2.getTextSize(name, cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE, 1)[0][0] + 26
        if x + tw > width and rows[-1]:
            rows.append([])
            x = 6
        rows[-1].append((name, color, x))
        x += tw + 8
    legend = np.full((_CAPTION_H * len(rows) + 6, width, 3), 255, dtype=np.uint8)
    for r, row in enumerate(rows):
        y = 3 + r * _CAPTION_H
        for name, color, x0 in row:
            cv2.rectangle(legend, (x0, y + 3), (x0 + 14, y + 16), tuple(int(c) for c in color), -1)
            cv2.putText(legend, name, (x0 + 19, y + 14), cv2.FONT_HERSHEY_SIMPLEX, _FONT_SCALE, (0, 0, 0), 1,
                        cv2.LINE_AA)
    return legend


def _tile(
    dataset: Dataset, ann: ImageAnnotation, *, size: int, augmenter: Any, seed: int,
    colors: Sequence[tuple[int, int, int]],
) -> np.ndarray:
    image = read_image_rgb(dataset.image_path(ann))
    note = ""
    if augmenter is not None:
        inside = _with_boxes_inside(ann)
        if len(inside.objects) < len(ann.objects):
            note = f", {len(ann.objects) - len(inside.objects)} without area not shown"
        image, ann = augmenter.apply_annotation(image, inside, seed=seed)
    boxes = np.array([o.box.to_array() for o in ann.objects], dtype=np.float64).reshape(-1, 4)
    index = {name: i for i, name in enumerate(dataset.classes)}
    ids = [index.get(o.class_name, -1) for o in ann.objects]
    tile, mapped = _letterbox(image, boxes, size)
    grey = (128, 128, 128)  # a class missing from the class list
    tile = draw_boxes(tile, mapped, [o.class_name for o in ann.objects],
                      [colors[i] if i >= 0 else grey for i in ids])
    return np.vstack([tile, _caption(size, f"{len(ann.objects)} obj{note}: {ann.path}")])


def _with_boxes_inside(ann: ImageAnnotation) -> ImageAnnotation:
    """Only the objects an augmenter accepts: boxes with some area inside the image."""
    keep = []
    for obj in ann.objects:
        b = obj.box.clip(ann.width, ann.height)
        if obj.box.is_finite() and b.width > 0 and b.height > 0:
            keep.append(obj)
    return ann.with_objects(keep)


def choose_images(n_images: int, n: int, seed: int) -> list[int]:
    """Indices of the images to show: all of them when ``n`` covers the set, else ``n`` drawn by ``seed``."""
    if n >= n_images:
        return list(range(n_images))
    return sorted(np.random.default_rng(seed).choice(n_images, size=n, replace=False).tolist())


def render_preview(
    dataset: Dataset,
    out: str | Path | None = None,
    *,
    n: int = 16,
    cols: int = 4,
    seed: int = 0,
    augment: Any = None,
    tile: int = 256,
    skipped: list[tuple[str, str]] | None = None,
) -> np.ndarray:
    """Draw ``n`` images of ``dataset`` (chosen by ``seed``) in a grid of ``cols`` columns.

    ``augment`` is None, an :class:`~workbench.datasets.augmentation.augmenter.Augmenter` or anything
    ``Augmenter(...)`` accepts (a preset name, a pipeline file); tile ``k`` is augmented with
    ``derive_seed(seed, k)``. Returns the RGB grid and, when ``out`` is given, writes it there
    atomically (PNG or JPEG by the suffix).

    An image that cannot be read raises :class:`InputError`, unless ``skipped`` is a list: then it
    is left out, ``(image file, reason)`` is appended there, and the next image in an order drawn
    from ``seed`` takes its place (the same images as without it otherwise).
    """
    require(isinstance(n, int) and n >= 1, "n", "be a positive integer", n)
    require(isinstance(cols, int) and cols >= 1, "cols", "be a positive integer", cols)
    require(isinstance(tile, int) and tile >= 32, "tile", "be an integer >= 32", tile)
    if out is not None:
        _check_suffix(Path(out))
    if len(dataset) == 0:
        raise InputError("dataset has no images to preview", file=dataset.root, show_value=False)
    augmenter = augment
    if augment is not None and not isinstance(augment, Augmenter):
        augmenter = Augmenter(augment, classes=dataset.classes)
    colors = class_colors(len(dataset.classes))
    chosen = choose_images(len(dataset), n, seed)
    spare = [int(i) for i in np.random.default_rng(seed).permutation(len(dataset)) if i not in set(chosen)]
    tiles: list[np.ndarray] = []
    queue = list(chosen)
    while queue and len(tiles) < n:
        i = queue.pop(0)
        try:
            tiles.append(_tile(dataset, dataset.images[i], size=tile, augmenter=augmenter,
                               seed=derive_seed(seed, len(tiles)), colors=colors))
        except InputError as exc:
            if skipped is None:
                raise
            skipped.append((str(dataset.image_path(dataset.images[i])), exc.reason))
            if spare:
                queue.append(spare.pop(0))
    if not tiles:
        raise InputError(f"none of the {len(dataset)} images can be read", file=dataset.root,
                         show_value=False)
    cols = min(cols, len(tiles))
    blank = np.full_like(tiles[0], 255)
    tiles += [blank] * (-len(tiles) % cols)
    rows = [np.hstack(tiles[r:r + cols]) for r in range(0, len(tiles), cols)]
    grid = np.vstack(rows)
    if dataset.classes:
        grid = np.vstack([grid, _legend(grid.shape[1], dataset.classes, colors)])
    if out is not None:
        write_picture(out, grid)
    return grid


def write_picture(out: str | Path, image: np.ndarray) -> Path:
    """Write an RGB picture atomically; the suffix (.png, .jpg, .jpeg) picks the encoding."""
    out = _check_suffix(Path(out))
    atomic_write_bytes(out, encode_image_rgb(image, out.suffix.lower()))
    return out


def _check_suffix(out: Path) -> Path:
    if out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise ConfigError("preview file must end in .png, .jpg or .jpeg", field="out", value=str(out))
    return out
