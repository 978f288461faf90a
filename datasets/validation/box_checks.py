"""Box checks of validation: coordinates, size, position in the image, duplicates, unique classes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.boxes import Box, box_iou, xyxy_to_coco, xyxy_to_voc
from workbench.core.config import suggest

from ..findings import _finding
from .settings import ValidateSettings

__all__ = [
    "box_problem", "check_objects", "duplicate_pairs", "far_outside", "object_findings", "outside_by",
    "source_box",
]

_EPS = 1e-6  # coordinates are floats; a box ending at width + 1e-9 is not outside the image
# YOLO's 6 decimals put a box that ends at the border up to ~1e-6 * size past it (0.0003 px at 640 px):
# that is the format's rounding, not an annotator's slip, and must not drown the real findings.
_OUTSIDE_TOLERANCE_PX = 0.01


def source_box(fmt: str, box: Box) -> tuple[float, float, float, float]:
    """The box as the source format writes it (VOC: 1-based xmin, ymin, xmax, ymax; COCO: x, y, w, h)."""
    if fmt == "voc":
        return tuple(float(v) for v in xyxy_to_voc(box.to_array()))  # type: ignore[return-value]
    if fmt == "coco":
        return tuple(float(v) for v in xyxy_to_coco(box.to_array()))  # type: ignore[return-value]
    return (box.x1, box.y1, box.x2, box.y2)


def _names(fmt: str) -> tuple[str, str, str, str]:
    return {"voc": ("xmin", "ymin", "xmax", "ymax"), "coco": ("x", "y", "width", "height")}.get(
        fmt, ("x1", "y1", "x2", "y2"))


def box_problem(fmt: str, box: Box) -> tuple[str, str, Any, str] | None:
    """(code, field, value, message) for a box that is non-finite, inverted or of zero area, else None.

    Judged in the source's own coordinates (see the module docstring), so that LabelImg's
    ``xmin == xmax`` is zero width, as the user sees it in the file.
    """
    names = _names(fmt)
    values = source_box(fmt, box)
    for name, v in zip(names, values):
        if not math.isfinite(v):
            return ("value_not_finite", name, v, f"{name} is {v}")
    if fmt == "coco":  # x, y, w, h: the extent is written, not the far corner
        return _coco_problem(values, names)
    x1, y1, x2, y2 = values
    for lo, hi, i in ((x1, x2, 0), (y1, y2, 1)):
        if hi < lo - _EPS:
            return ("box_inverted", names[i + 2], _fmt_box(values),
                    f"{names[i + 2]} {hi:g} < {names[i]} {lo:g}")
    if x2 - x1 <= _EPS or y2 - y1 <= _EPS:
        what = [f"{names[i + 2]} == {names[i]} ({hi:g})" for lo, hi, i in ((x1, x2, 0), (y1, y2, 1))
                if hi - lo <= _EPS]
        return ("box_zero_area", "box", _fmt_box(values), " and ".join(what) + ": the box has no area")
    return None


def _coco_problem(values: Sequence[float], names: Sequence[str]) -> tuple[str, str, Any, str] | None:
    for name, v in zip(names[2:], values[2:]):
        if v < -_EPS:
            return ("box_inverted", name, _fmt_box(values), f"{name} {v:g} < 0")
    zero = [name for name, v in zip(names[2:], values[2:]) if v <= _EPS]
    if zero:
        return ("box_zero_area", "bbox", _fmt_box(values), " and ".join(f"{n} == 0" for n in zero)
                + ": the box has no area")
    return None


def _fmt_box(values: Sequence[float]) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"


def outside_by(box: Box, width: float, height: float) -> dict[str, float]:
    """How far (px) each side of ``box`` lies outside a ``width`` x ``height`` image; empty if inside
    (or past it by no more than 0.01 px, the rounding of normalised coordinates)."""
    over = {"left": -box.x1, "top": -box.y1, "right": box.x2 - width, "bottom": box.y2 - height}
    return {side: px for side, px in over.items() if px > _OUTSIDE_TOLERANCE_PX}


def duplicate_pairs(objects: Sequence[Any], iou: float, indices: Sequence[int] | None = None
                    ) -> list[tuple[int, int, float]]:
    """``(first, later, iou)`` for each pair of same-class boxes with IoU >= ``iou`` (or identical).

    ``objects`` are :class:`ObjectAnnotation`; ``indices`` (default ``range``) names them.
    Each later box is reported once, against the first box it duplicates.
    """
    indices = list(range(len(objects))) if indices is None else list(indices)
    by_class: dict[str, list[int]] = {}
    for pos, obj in enumerate(objects):
        by_class.setdefault(obj.class_name, []).append(pos)
    pairs = []
    for members in by_class.values():
        if len(members) < 2:
            continue
        arr = np.array([objects[p].box.to_array() for p in members])
        m = box_iou(arr, arr)
        identical = (arr[:, None, :] == arr[None, :, :]).all(-1)
        hit = (m >= iou - 1e-12) | identical
        for j in range(1, len(members)):
            firsts = np.flatnonzero(hit[:j, j])
            if firsts.size:
                i = int(firsts[0])
                pairs.append((indices[members[i]], indices[members[j]], float(m[i, j])))
    return sorted(pairs, key=lambda p: p[1])


def far_outside(box: Box, width: float, height: float, fmt: str = "internal"
                ) -> tuple[str, str, Any, str] | None:
    """(code, field, value, message) for a box with nothing inside a ``width`` x ``height`` image, or
    reaching past it by more than the image's own size (``xmax = 1e308``), else None. The value is
    the box as ``fmt`` writes it (:func:`source_box`).

    Clipping such a box would invent one the annotator never drew, and YOLO coordinates past 1 make
    Ultralytics refuse the whole label file; so it is dropped, not clipped, by a fix.
    """
    if not (width > 0 and height > 0):
        return None
    value = _fmt_box(source_box(fmt, box))
    if box.x2 <= _EPS or box.y2 <= _EPS or box.x1 >= width - _EPS or box.y1 >= height - _EPS:
        return ("box_far_outside", "box", value, f"the box lies wholly outside the {width}x{height} image")
    over = {"left": -box.x1, "top": -box.y1, "right": box.x2 - width, "bottom": box.y2 - height}
    limit = {"left": width, "right": width, "top": height, "bottom": height}
    far = [f"{side} {px:g} px" for side, px in over.items() if px > limit[side]]
    if far:
        return ("box_far_outside", "box", value, f"the box reaches past the {width}x{height} image by "
                f"{', '.join(far)}: more than the image's own size")
    return None


def check_objects(
    ds: Dataset, im: ImageAnnotation, settings: ValidateSettings, unique: frozenset[str] = frozenset(),
    indices: Sequence[int] | None = None,
) -> list[dict[str, Any]]:
    """Findings about the boxes of one image (class, coordinates, duplicates, unique landmarks).

    ``indices``: the file index of each object (default: its position), used in every finding.
    """
    return [kwargs for _, kwargs in object_findings(ds, im, settings, unique, indices)]


def object_findings(
    ds: Dataset, im: ImageAnnotation, settings: ValidateSettings, unique: frozenset[str] = frozenset(),
    indices: Sequence[int] | None = None,
) -> list[tuple[int, dict[str, Any]]]:
    """:func:`check_objects`, each finding with the position of its object in ``im.objects``."""
    ix = list(range(len(im.objects))) if indices is None else list(indices)
    fmt = im.attributes.get("format", ds.format)
    file = im.source or im.path
    found: list[dict[str, Any]] = []
    healthy: list[int] = []
    known = set(ds.classes)
    for idx, obj in enumerate(im.objects):
        if obj.class_name not in known:
            found.append(_finding("class_unknown", file, object_index=idx, field="name", value=obj.class_name,
                                  message=f"class {obj.class_name!r} is not in the class list"
                                          f"{suggest(obj.class_name, ds.classes)}"))
        problem = box_problem(fmt, obj.box) or far_outside(obj.box, im.width, im.height, fmt)
        if problem:
            code, fld, value, message = problem
            found.append(_finding(code, file, object_index=idx, field=fld, value=value, message=message))
            continue
        found.extend(_geometry_findings(obj.box, im, idx, file, settings.min_box_size))
        healthy.append(idx)
    objs = [im.objects[i] for i in healthy]
    for first, later, iou in duplicate_pairs(objs, settings.duplicate_iou, healthy):
        found.append(_finding("box_duplicate", file, object_index=later, field="box", value=round(iou, 4),
                              message=f"duplicates object {ix[first]} ({im.objects[later].class_name}, "
                                      f"IoU {iou:.3f})"))
    found.extend(_unique_findings(im, unique, file, ix))
    located = []
    for f in found:  # positions -> the indices the user finds in the file
        pos = f["object_index"]
        f["message"] += _which(im.objects[pos])
        f["object_index"] = ix[pos]
        located.append((pos, f))
    return located


def _which(obj: Any) -> str:
    """Where to find the object in a file that holds many images (COCO: its annotation id)."""
    ann_id = obj.attributes.get("coco_id")
    return "" if ann_id is None else f" (COCO annotation id {ann_id})"


def _geometry_findings(box: Box, im: ImageAnnotation, idx: int, file: str, min_size: float
                       ) -> list[dict[str, Any]]:
    found = []
    if im.width > 0 and im.height > 0:
        over = outside_by(box, im.width, im.height)
        if over:
            sides = ", ".join(f"{side} {px:g} px" for side, px in over.items())
            found.append(_finding("box_outside_image", file, object_index=idx, field="box",
                                  value=round(max(over.values()), 6),
                                  message=f"box {_fmt_box((box.x1, box.y1, box.x2, box.y2))} is outside "
                                          f"the {im.width}x{im.height} image by {sides}"))
    small = min(box.width, box.height)
    if small < min_size - _EPS:
        side = "width" if box.width <= box.height else "height"
        found.append(_finding("box_tiny", file, object_index=idx, field=side, value=round(small, 6),
                              message=f"box is {box.width:g} x {box.height:g} px (under {min_size:g} px)"))
    return found


def _unique_findings(im: ImageAnnotation, unique: frozenset[str], file: str, ix: Sequence[int]
                     ) -> list[dict[str, Any]]:
    if not unique:
        return []
    seen: dict[str, list[int]] = {}
    for idx, obj in enumerate(im.objects):
        if obj.class_name in unique:
            seen.setdefault(obj.class_name, []).append(idx)
    found = []
    for name, idxs in seen.items():
        for idx in idxs[1:]:
            found.append(_finding("unique_class_repeated", file, object_index=idx, field="name", value=name,
                                  message=f"unique landmark {name!r} appears {len(idxs)} times in this image "
                                          f"(objects {', '.join(str(ix[i]) for i in idxs)})"))
    return found
