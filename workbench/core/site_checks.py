"""The checks between a site's landmarks, its floor, walls and rooms, all landmarks at once.

Every check runs on all landmarks at once (numpy), and the ones between pairs of shapes only on the
pairs whose bounding discs meet (:func:`workbench.core.walls.disc_pairs`), so the load grows about
linearly with the landmarks, not with their pairs. :mod:`workbench.core.site_parse` parses the
pieces; :func:`workbench.core.site.site_from_mapping` runs :func:`check_landmarks` on them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.core.errors import InputError
from workbench.core.landmark import Landmark
from workbench.core.walls import (
    TOL,
    Room,
    Wall,
    WallBox,
    disc_pairs,
    in_any_polygon,
    points_in_polygon,
    polygon_edges,
    quads_cross_segments,
    quads_overlap,
    segment_pairs,
    wall_boxes,
)


@dataclass(frozen=True)
class _Shapes:
    """The landmarks as arrays: centres ``(N, 2)``, bottoms, tops, footprints ``(N, 4, 2)``, the
    footprint's half sizes and yaw's cosine and sine."""

    centres: np.ndarray
    bottom: np.ndarray
    top: np.ndarray
    footprints: np.ndarray
    half: np.ndarray  # (N, 2): half width, half depth
    cos_sin: np.ndarray  # (N, 2)

    @classmethod
    def of(cls, landmarks: Sequence[Landmark]) -> _Shapes:
        a = np.array([(lm.x, lm.y, lm.z, lm.width, lm.depth, lm.height, lm.yaw) for lm in landmarks], float)
        a = a.reshape(-1, 7)
        hw, hd, c, s = a[:, 3] / 2, a[:, 4] / 2, np.cos(a[:, 6]), np.sin(a[:, 6])
        lx = np.stack([-hw, hw, hw, -hw], axis=1)
        ly = np.stack([-hd, -hd, hd, hd], axis=1)
        # Landmark.footprint's local @ [[c, s], [-s, c]] + position, for every landmark
        fp = np.stack([lx * c[:, None] + ly * -s[:, None], lx * s[:, None] + ly * c[:, None]], axis=-1)
        fp += a[:, None, 0:2]
        return cls(a[:, 0:2], a[:, 2], a[:, 2] + a[:, 5], fp, np.stack([hw, hd], 1), np.stack([c, s], 1))

    @property
    def reach(self) -> np.ndarray:
        """The radius of each footprint's bounding disc."""
        return np.hypot(self.half[:, 0], self.half[:, 1])

    def contains(self, i: np.ndarray, points: np.ndarray, margin: float) -> np.ndarray:
        """Landmark.contains for pairs: whether ``points[k]`` lies in footprint ``i[k]`` grown by margin."""
        p = points - self.centres[i]
        c, s = self.cos_sin[i, 0], self.cos_sin[i, 1]
        local_x, local_y = p[:, 0] * c + p[:, 1] * s, -p[:, 0] * s + p[:, 1] * c
        return (np.abs(local_x) <= self.half[i, 0] + margin) & (np.abs(local_y) <= self.half[i, 1] + margin)


def _z_overlap(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    return np.minimum(a1, b1) - np.maximum(a0, b0) > TOL


def _first(mask: np.ndarray) -> int | None:
    return int(np.argmax(mask)) if mask.any() else None


def _id_problem(
    landmarks: Sequence[Landmark], raws: Sequence[Any], file: str | None
) -> tuple[int, InputError] | None:
    """The first landmark whose id is taken (by an earlier landmark) or names another class.

    A class used twice without ids gets the old message, told how to tell its landmarks apart. An id
    that is another landmark's class would make that class's detections find this landmark.
    """
    classes: dict[str, int] = {}
    for i, lm in enumerate(landmarks):
        classes.setdefault(lm.class_name, i)
    seen: dict[str, int] = {}
    for i, lm in enumerate(landmarks):
        raw = raws[i]
        if lm.id in seen:
            j = seen[lm.id]
            if "id" in raw:
                return i, InputError(
                    f"duplicated landmark id (also landmarks[{j}])",
                    file=file,
                    field=f"landmarks[{i}].id",
                    value=lm.id,
                )
            return i, InputError(
                f"duplicated class name (also landmarks[{j}]): a class with several landmarks needs an "
                f"id on each (id: {lm.class_name}-2)",
                file=file,
                field=f"landmarks[{i}].class",
                value=lm.class_name,
            )
        if lm.id != lm.class_name and lm.id in classes:
            j = classes[lm.id]
            return i, InputError(
                f"id is the class of landmarks[{j}] ({landmarks[j].id!r}): that class's detections would "
                "name this landmark; an id is its own class or a name no class has",
                file=file,
                field=f"landmarks[{i}].id",
                value=lm.id,
            )
        seen[lm.id] = i
    return None


def _floor_problem(
    landmarks: Sequence[Landmark], shapes: _Shapes, floor: np.ndarray, scale: float, file: str | None
) -> tuple[int, InputError] | None:
    """The first landmark whose footprint leaves the floor: a corner outside, or a floor corner or
    edge (a wall of a concave floor) cutting it."""
    n = len(landmarks)
    outside = ~points_in_polygon(shapes.footprints.reshape(-1, 2), floor).reshape(n, 4)
    first_out = _first(outside.any(axis=1))
    edges = polygon_edges(floor)
    cut: int | None = None  # the first landmark a floor corner or edge cuts
    for i, e in segment_pairs(shapes.centres, shapes.reach, edges):
        bad = shapes.contains(i, floor[e], -TOL) | quads_cross_segments(shapes.footprints[i], edges[e])
        if bad.any():
            cut = int(i[bad].min()) if cut is None else min(cut, int(i[bad].min()))
    if first_out is not None and (cut is None or first_out <= cut):
        i = first_out
        x, y = shapes.footprints[i, int(np.argmax(outside[i]))] / scale
        xmin, ymin = floor.min(0) / scale
        xmax, ymax = floor.max(0) / scale
        return i, InputError(
            f"landmark lies outside the floor: its footprint corner ({x:.4g}, {y:.4g}) is off the floor "
            f"(x {xmin:.4g}..{xmax:.4g}, y {ymin:.4g}..{ymax:.4g})",
            file=file,
            field=f"landmarks[{i}]",
            value=landmarks[i].id,
        )
    if cut is None:
        return None
    pokes = shapes.contains(np.full(len(floor), cut), floor, -TOL)
    what = "a wall"
    if pokes.any():
        x, y = floor[int(np.argmax(pokes))] / scale
        what = f"the floor's corner ({x:.4g}, {y:.4g})"
    return cut, InputError(
        f"landmark lies outside the floor: {what} cuts through its footprint",
        file=file,
        field=f"landmarks[{cut}]",
        value=landmarks[cut].id,
    )


def _height_problem(
    landmarks: Sequence[Landmark], shapes: _Shapes, wall_height: float, scale: float, file: str | None
) -> tuple[int, InputError] | None:
    i = _first(shapes.top > wall_height + TOL)
    if i is None:
        return None
    lm = landmarks[i]
    return i, InputError(
        f"landmark top ({(lm.z + lm.height) / scale:g}) is above the wall height",
        file=file,
        field=f"landmarks[{i}].height",
        value=lm.height / scale,
    )


def check_landmarks(
    landmarks: Sequence[Landmark],
    raws: Sequence[Any],
    floor: np.ndarray,
    wall_height: float,
    walls: Sequence[Wall],
    rooms: Sequence[Room],
    scale: float,
    file: str | None,
) -> None:
    """Every check between the landmarks and the rest of the site, all landmarks at once.

    The first landmark with a problem is named; for one landmark, a taken id comes before the floor,
    the floor before the height; then overlaps, walls and rooms, in that order.
    """
    shapes = _Shapes.of(landmarks)
    found = [
        p
        for p in (
            _id_problem(landmarks, raws, file),
            _floor_problem(landmarks, shapes, floor, scale, file),
            _height_problem(landmarks, shapes, wall_height, scale, file),
        )
        if p is not None
    ]
    if found:
        raise min(found, key=lambda p: p[0])[1]  # min() keeps the first of equal indices
    check_overlaps(landmarks, file, shapes=shapes)
    check_walls(landmarks, wall_boxes(walls, wall_height), scale, file, shapes=shapes)
    check_rooms(landmarks, rooms, scale, file)


def check_overlaps(landmarks: Sequence[Landmark], file: str | None, *, shapes: _Shapes | None = None) -> None:
    """No two landmarks share volume (touching is fine); the pair named is the first in file order of
    the first block of candidate pairs that has one."""
    shapes = shapes or _Shapes.of(landmarks)
    # spheres around each landmark's box in a space scaled by the median half size along each axis:
    # landmarks stacked up a wall or laid side by side pair only with their neighbours, however
    # thin (scaling keeps boxes that overlap overlapping, and a box's sphere holds its box)
    centres = np.column_stack([shapes.centres, (shapes.bottom + shapes.top) / 2])
    fp = shapes.footprints
    half = np.column_stack([(fp.max(1) - fp.min(1)) / 2, (shapes.top - shapes.bottom) / 2])
    unit = np.maximum(np.median(half, axis=0), TOL)
    radii = np.sqrt(((half / unit) ** 2).sum(axis=1))
    for i, j in disc_pairs(centres / unit, radii, tol=0.0):
        a, b = np.maximum(i, j), np.minimum(i, j)
        bad = _z_overlap(shapes.bottom[a], shapes.top[a], shapes.bottom[b], shapes.top[b])
        bad[bad] = quads_overlap(shapes.footprints[a[bad]], shapes.footprints[b[bad]])  # only where z meets
        if bad.any():
            k = np.lexsort((b[bad], a[bad]))[0]
            ia, ib = int(a[bad][k]), int(b[bad][k])
            raise InputError(
                f"landmark overlaps landmarks[{ib}] ({landmarks[ib].id!r})",
                file=file,
                field=f"landmarks[{ia}]",
                value=landmarks[ia].id,
            )


def check_walls(
    landmarks: Sequence[Landmark],
    boxes: Sequence[WallBox],
    scale: float,
    file: str | None,
    *,
    shapes: _Shapes | None = None,
) -> None:
    """No wall slab (a solid piece, or a lintel above a door) cuts a landmark; touching a face is fine."""
    if not boxes or not landmarks:
        return
    shapes = shapes or _Shapes.of(landmarks)
    segs = np.array([[b.start, b.end] for b in boxes], dtype=float)
    half = np.array([b.thickness / 2 for b in boxes])
    bottom, top = np.array([b.bottom for b in boxes]), np.array([b.top for b in boxes])
    for i, k in segment_pairs(shapes.centres, shapes.reach, segs, half):
        bad = _z_overlap(shapes.bottom[i], shapes.top[i], bottom[k], top[k])
        bad[bad] = quads_overlap(_slab_footprints(segs[k[bad]], half[k[bad]]), shapes.footprints[i[bad]])
        if bad.any():
            n = int(np.argmax(bad))  # the pairs come sorted by (landmark, slab)
            lm, box = landmarks[int(i[n])], boxes[int(k[n])]
            what = " (its lintel above a door)" if box.bottom > 0 else ""
            raise InputError(
                f"walls[{box.wall}]{what} cuts through the landmark: a landmark on a wall sits against its "
                f"face, {box.thickness / 2 / scale:g} off the centre line",
                file=file,
                field=f"landmarks[{int(i[n])}]",
                value=lm.id,
            )


def _slab_footprints(segs: np.ndarray, half: np.ndarray) -> np.ndarray:
    """WallBox.footprint for many slabs: ``(K, 4, 2)``."""
    a, b = segs[:, 0], segs[:, 1]
    d = (b - a) / np.maximum(np.hypot(*(b - a).T), 1e-300)[:, None]
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) * half[:, None]
    return np.stack([a - n, b - n, b + n, a + n], axis=1)


def check_rooms(landmarks: Sequence[Landmark], rooms: Sequence[Room], scale: float, file: str | None) -> None:
    """Each landmark's centre in some room, when the site names rooms."""
    if not rooms:
        return
    centres = np.array([(lm.x, lm.y) for lm in landmarks], dtype=float).reshape(-1, 2)
    inside = in_any_polygon(centres, [r.polygon for r in rooms])
    if not inside.all():
        i = int(np.argmin(inside))
        x, y = centres[i] / scale
        raise InputError(
            f"landmark lies outside every room: its centre ({x:.4g}, {y:.4g}) is in none of the "
            f"{len(rooms)} rooms",
            file=file,
            field=f"landmarks[{i}]",
            value=landmarks[i].id,
        )
