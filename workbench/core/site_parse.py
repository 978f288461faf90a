"""Reading and writing a site file's sections (floor, landmarks, walls, rooms), and the checks between them.

Every value is converted to metres here; every refusal is an :class:`InputError` naming the file, the
field and the value, in the file's own units. :func:`workbench.core.site.site_from_mapping` puts the
pieces together.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.appearance import appearance_to_mapping, parse_appearance
from workbench.core.config import check_keys, suggest
from workbench.core.errors import InputError, value_excerpt
from workbench.core.io_utils import check_path_component
from workbench.core.landmark import Landmark
from workbench.core.walls import (
    DEFAULT_DOOR_HEIGHT,
    DEFAULT_THICKNESS,
    TOL,
    Opening,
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
    signed_area,
    wall_boxes,
)

LANDMARK_KEYS = (
    "class",
    "id",
    "x",
    "y",
    "z",
    "width",
    "depth",
    "height",
    "yaw",
    "mount",
    "center_offsets",
    "description",
    "appearance",
)
SITE_KEYS = ("name", "units", "floor", "landmarks", "walls", "rooms", "description")
FLOOR_KEYS = ("width", "depth", "polygon", "wall_height", "origin")
OFFSET_KEYS = ("vertex", "vertical_edge", "horizontal_edge")
WALL_KEYS = ("points", "thickness", "openings", "height")
OPENING_KEYS = ("start", "end", "height")
ROOM_KEYS = ("name", "polygon")
MIN_LANDMARK_SIZE = TOL  # metres: below the map's own tolerance the floor and overlap checks mean nothing
MAX_LENGTH = 1e7  # metres, a quarter of the Earth's girth: room for UTM-like coordinates, not for 1e308
TOO_FAR = "must lie within 10,000 km (1e7 m) of zero: a site is one building (are the site's units right?)"
MAX_ITEMS = 100_000  # landmarks, rooms, wall points, polygon vertices or openings in one site


def number(
    data: Mapping[str, Any],
    key: str,
    where: str,
    file: str | None,
    *,
    default: float | None = None,
    positive: bool = False,
    scale: float = 1.0,
    length: bool = True,
) -> float:
    """``data[key]`` as a finite float times ``scale``; ``default`` (already in file units) when absent.

    A ``length`` (every number of a site but a yaw) lies within :data:`MAX_LENGTH` metres of zero.
    """
    if key not in data:
        if default is None:
            raise InputError("is required", file=file, field=f"{where}.{key}", show_value=False)
        return default * scale
    value = data[key]
    finite = isinstance(value, int | float) and not isinstance(value, bool)
    try:
        finite = finite and math.isfinite(value)
    except OverflowError:  # an integer of hundreds of digits
        finite = False
    if not finite:
        raise InputError("must be a finite number", file=file, field=f"{where}.{key}", value=value)
    if positive and value <= 0:
        raise InputError("must be positive", file=file, field=f"{where}.{key}", value=value)
    metres = float(value) * scale
    if length and abs(metres) > MAX_LENGTH:
        raise InputError(TOO_FAR, file=file, field=f"{where}.{key}", value=value)
    return metres


def check_count(items: Sequence[Any], what: str, field: str, file: str | None) -> None:
    """At most :data:`MAX_ITEMS` ``what`` (landmarks, wall points, ...): each check below is about
    linear in them, and a site past that is a generated file gone wrong, not a building."""
    if len(items) > MAX_ITEMS:
        raise InputError(
            f"holds {len(items):,} {what}; a site may hold at most {MAX_ITEMS:,}",
            file=file,
            field=field,
            show_value=False,
        )


def _mapping(data: Any, where: str, file: str | None, keys: Sequence[str], what: str) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise InputError("must be a mapping", file=file, field=where, value=data)
    for key in data:
        if key not in keys:  # check_keys would name the key without the item it is in
            raise InputError(
                f"unknown {what} key {value_excerpt(key)}.{suggest(str(key), keys)} "
                f"Valid keys: {', '.join(sorted(keys))}",
                file=file,
                field=f"{where}.{key}",
                show_value=False,
            )
    return data


def _list(data: Any, field: str, file: str | None) -> list[Any]:
    if data is None:
        return []
    if not isinstance(data, list):
        raise InputError("must be a list", file=file, field=field, value=data)
    return data


def _pairs(raw: Any, scale: float, field: str, file: str | None, at_least: int) -> np.ndarray:
    """``[[x, y], ...]`` as a ``(K, 2)`` array in metres, at least ``at_least`` finite pairs."""
    if isinstance(raw, list):
        check_count(raw, "points", field, file)
    try:
        pts = np.array(raw, dtype=float) * scale
    except (TypeError, ValueError, OverflowError):
        raise InputError("must be a list of [x, y] pairs", file=file, field=field, value=raw) from None
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < at_least or not np.isfinite(pts).all():
        raise InputError(
            f"must be at least {at_least} finite [x, y] pairs", file=file, field=field, value=raw
        )
    if (np.abs(pts) > MAX_LENGTH).any():
        raise InputError(TOO_FAR, file=file, field=field, value=raw)
    return pts


def _area_polygon(raw: Any, scale: float, field: str, file: str | None) -> np.ndarray:
    """A polygon of non-zero area, turned counter-clockwise."""
    poly = _pairs(raw, scale, field, file, 3)
    area = signed_area(poly)
    if abs(2 * area) < TOL:  # twice the area: the tolerance the floor check always had
        raise InputError("must enclose a non-zero area", file=file, field=field, value=raw)
    return poly if area > 0 else poly[::-1].copy()


def _check_on(points: np.ndarray, floor: np.ndarray, scale: float, field: str, file: str | None) -> None:
    off = ~points_in_polygon(points, floor)
    if off.any():
        x, y = points[np.argmax(off)] / scale
        raise InputError(
            f"point ({x:.4g}, {y:.4g}) is off the floor", file=file, field=field, show_value=False
        )


def parse_floor(data: Any, scale: float, file: str | None) -> tuple[np.ndarray, float]:
    """The floor polygon (counter-clockwise, metres) and the wall height."""
    if not isinstance(data, Mapping):
        raise InputError(
            "must be a mapping with width/depth or polygon", file=file, field="floor", value=data
        )
    check_keys(data, FLOOR_KEYS, what="floor", file=file)
    wall_height = number(data, "wall_height", "floor", file, default=2.8 / scale, positive=True, scale=scale)
    if "polygon" in data:
        return _area_polygon(data["polygon"], scale, "floor.polygon", file), wall_height
    w = number(data, "width", "floor", file, positive=True, scale=scale)
    d = number(data, "depth", "floor", file, positive=True, scale=scale)
    return np.array([[0.0, 0.0], [w, 0.0], [w, d], [0.0, d]]), wall_height


# --- landmarks --------------------------------------------------------------------------------


def _offsets(raw: Any, where: str, scale: float, file: str | None) -> tuple[float, float, float]:
    if not isinstance(raw, Mapping):
        raise InputError("must be a mapping", file=file, field=f"{where}.center_offsets", value=raw)
    check_keys(raw, OFFSET_KEYS, what="center_offsets", file=file)
    return tuple(  # type: ignore[return-value]
        number(raw, k, f"{where}.center_offsets", file, positive=True, scale=scale) for k in OFFSET_KEYS
    )


def _size(data: Mapping[str, Any], where: str, scale: float, file: str | None) -> dict[str, float]:
    size = {k: number(data, k, where, file, positive=True, scale=scale) for k in ("width", "depth", "height")}
    for k, v in size.items():
        if v < MIN_LANDMARK_SIZE:
            raise InputError(
                f"must be at least {MIN_LANDMARK_SIZE * 1e6:g} micrometre, the map's tolerance "
                "(are the site's units right?)",
                file=file,
                field=f"{where}.{k}",
                value=data[k],
            )
    return size


def landmark_fields(data: Any, i: int, scale: float, file: str | None) -> dict[str, Any]:
    """The keyword arguments of :class:`~workbench.core.site.Landmark` for ``landmarks[i]``, in metres."""
    where = f"landmarks[{i}]"
    data = _mapping(data, where, file, LANDMARK_KEYS, "landmark")
    name = data.get("class")
    if name is None or (isinstance(name, str) and not name.strip()):
        raise InputError("must be a non-empty string", file=file, field=f"{where}.class", value=name)
    # not a string (`class: yes` is True, quote it), a separator, a control character: class names
    # become file names (`lwb synth --mode calibration`) and lines of classes.txt; ids and room
    # names are checked alike, so that any of them may become one later
    check_path_component(name, file=file, field=f"{where}.class")
    if "id" in data:
        check_path_component(data["id"], file=file, field=f"{where}.id")
    mount = data.get("mount", "floor")
    if mount not in ("floor", "wall"):
        raise InputError("must be 'floor' or 'wall'", file=file, field=f"{where}.mount", value=mount)
    offsets = None
    if data.get("center_offsets") is not None:
        offsets = _offsets(data["center_offsets"], where, scale, file)
    xy = {k: number(data, k, where, file, scale=scale) for k in ("x", "y")}
    size = _size(data, where, scale, file)
    z = number(data, "z", where, file, default=0.0, scale=scale)
    if z < 0:
        raise InputError("must be at least 0 (the floor)", file=file, field=f"{where}.z", value=data["z"])
    yaw = math.radians(number(data, "yaw", where, file, default=0.0, length=False))
    appearance = None
    if data.get("appearance") is not None:
        base = Path(file).parent if file else Path.cwd()
        appearance = parse_appearance(
            data["appearance"], base_dir=base, file=file, field=f"{where}.appearance"
        )
    return dict(
        class_name=name,
        **xy,
        z=z,
        **size,
        yaw=yaw,
        mount=mount,
        center_offsets=offsets,
        description=str(data.get("description", "")),
        appearance=appearance,
        id=data.get("id", ""),
    )


# --- walls and rooms --------------------------------------------------------------------------


def _openings(raw: Any, where: str, length: float, scale: float, file: str | None) -> tuple[Opening, ...]:
    items = _list(raw, f"{where}.openings", file)
    check_count(items, "openings", f"{where}.openings", file)
    out: list[Opening] = []
    for j, item in enumerate(items):
        at = f"{where}.openings[{j}]"
        item = _mapping(item, at, file, OPENING_KEYS, "opening")
        start = number(item, "start", at, file, scale=scale)
        end = number(item, "end", at, file, scale=scale)
        height = number(
            item, "height", at, file, default=DEFAULT_DOOR_HEIGHT / scale, positive=True, scale=scale
        )
        if start < -TOL or end > length + TOL:
            raise InputError(
                f"opening lies outside its wall, which is {length / scale:.4g} long",
                file=file,
                field=at,
                value=[start / scale, end / scale],
            )
        if end - start <= TOL:
            raise InputError("must be greater than start", file=file, field=f"{at}.end", value=end / scale)
        out.append(Opening(max(start, 0.0), min(end, length), height))
    _check_openings_apart(out, where, scale, file)
    return tuple(out)


def _check_openings_apart(openings: Sequence[Opening], where: str, scale: float, file: str | None) -> None:
    """No two openings overlap by more than TOL: sorted by start, each must begin after the furthest
    end before it (a sweep, not a comparison of every pair)."""
    if len(openings) < 2:
        return
    ab = np.array([(o.start, o.end) for o in openings], dtype=float)
    order = np.argsort(ab[:, 0], kind="stable")
    ends = ab[order, 1]
    furthest = np.maximum.accumulate(ends)[:-1]  # the furthest end among the openings sorted before
    clash = ab[order[1:], 0] < furthest - TOL
    if clash.any():
        k = int(np.argmax(clash)) + 1
        b = int(order[k])
        a = int(order[int(np.argmax(ends[:k]))])
        a, b = min(a, b), max(a, b)
        raise InputError(
            f"opening overlaps {where}.openings[{a}]",
            file=file,
            field=f"{where}.openings[{b}]",
            value=[openings[b].start / scale, openings[b].end / scale],
        )


def _wall(data: Any, i: int, scale: float, wall_height: float, floor: np.ndarray, file: str | None) -> Wall:
    where = f"walls[{i}]"
    data = _mapping(data, where, file, WALL_KEYS, "wall")
    if "points" not in data:
        raise InputError("is required", file=file, field=f"{where}.points", show_value=False)
    pts = _pairs(data["points"], scale, f"{where}.points", file, 2)
    if (np.hypot(*np.diff(pts, axis=0).T) <= TOL).any():
        raise InputError(
            "must not repeat a point (a wall piece of zero length)",
            file=file,
            field=f"{where}.points",
            value=data["points"],
        )
    _check_on(pts, floor, scale, f"{where}.points", file)
    thickness = number(
        data, "thickness", where, file, default=DEFAULT_THICKNESS / scale, positive=True, scale=scale
    )
    height = None
    if data.get("height") is not None:
        height = number(data, "height", where, file, positive=True, scale=scale)
        if height > wall_height + TOL:
            raise InputError(
                f"must be at most the site's wall height ({wall_height / scale:g})",
                file=file,
                field=f"{where}.height",
                value=data["height"],
            )
    length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
    return Wall(pts, thickness, _openings(data.get("openings"), where, length, scale, file), height)


def parse_walls(
    raw: Any, scale: float, wall_height: float, floor: np.ndarray, file: str | None
) -> tuple[Wall, ...]:
    """The ``walls:`` list (absent: none); at most :data:`MAX_ITEMS` points in all."""
    items = _list(raw, "walls", file)
    check_count(items, "walls", "walls", file)
    points = sum(
        len(w["points"]) for w in items if isinstance(w, Mapping) and isinstance(w.get("points"), list)
    )
    if points > MAX_ITEMS:
        raise InputError(
            f"hold {points:,} points in all; a site may hold at most {MAX_ITEMS:,}",
            file=file,
            field="walls",
            show_value=False,
        )
    return tuple(_wall(item, i, scale, wall_height, floor, file) for i, item in enumerate(items))


def parse_rooms(raw: Any, scale: float, floor: np.ndarray, file: str | None) -> tuple[Room, ...]:
    """The ``rooms:`` list (absent: none); names unique, polygons on the floor."""
    items = _list(raw, "rooms", file)
    check_count(items, "rooms", "rooms", file)
    rooms: list[Room] = []
    named: dict[str, int] = {}
    vertices = 0
    for i, item in enumerate(items):
        where = f"rooms[{i}]"
        item = _mapping(item, where, file, ROOM_KEYS, "room")
        if "name" not in item:
            raise InputError("is required", file=file, field=f"{where}.name", show_value=False)
        name = check_path_component(item["name"], file=file, field=f"{where}.name")
        if name in named:
            raise InputError(
                f"duplicated room name (also rooms[{named[name]}])",
                file=file,
                field=f"{where}.name",
                value=name,
            )
        named[name] = i
        if "polygon" not in item:
            raise InputError("is required", file=file, field=f"{where}.polygon", show_value=False)
        poly = _area_polygon(item["polygon"], scale, f"{where}.polygon", file)
        vertices += len(poly)
        if vertices > MAX_ITEMS:
            raise InputError(
                f"the rooms' polygons hold more than {MAX_ITEMS:,} vertices in all",
                file=file,
                field=f"{where}.polygon",
                show_value=False,
            )
        _check_on(poly, floor, scale, f"{where}.polygon", file)
        rooms.append(Room(name, poly))
    return tuple(rooms)


# --- checks between landmarks, the floor, walls and rooms -------------------------------------
# Every check runs on all landmarks at once (numpy), and the ones between pairs of shapes only on
# the pairs whose bounding discs meet (walls.disc_pairs), so the load grows about linearly with
# the landmarks, not with their pairs.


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


# --- writing -------------------------------------------------------------------------------


def landmark_mapping(lm: Landmark, u: Callable[[float], float]) -> dict[str, Any]:
    """One landmark as a file mapping (``u``: metres to file units); its ``id`` only if not its class."""
    item: dict[str, Any] = {"class": lm.class_name}
    if lm.id != lm.class_name:
        item["id"] = lm.id
    item.update(
        x=u(lm.x),
        y=u(lm.y),
        z=u(lm.z),
        width=u(lm.width),
        depth=u(lm.depth),
        height=u(lm.height),
        yaw=round(math.degrees(lm.yaw), 9),
        mount=lm.mount,
    )
    if lm.center_offsets is not None:
        item["center_offsets"] = {k: u(getattr(lm.center_offsets, k)) for k in OFFSET_KEYS}
    if lm.description:
        item["description"] = lm.description
    if lm.appearance is not None:
        item["appearance"] = appearance_to_mapping(lm.appearance)
    return item


def wall_mapping(wall: Wall, u: Callable[[float], float]) -> dict[str, Any]:
    """One wall as a file mapping; ``u`` converts metres to the file's units."""
    item: dict[str, Any] = {"points": [[u(x), u(y)] for x, y in wall.points], "thickness": u(wall.thickness)}
    if wall.openings:
        item["openings"] = [
            {"start": u(o.start), "end": u(o.end), "height": u(o.height)} for o in wall.openings
        ]
    if wall.height is not None:
        item["height"] = u(wall.height)
    return item
