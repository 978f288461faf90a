"""Reading and writing a site file's sections (floor, landmarks, walls, rooms).

Every value is converted to metres here; every refusal is an :class:`InputError` naming the file, the
field and the value, in the file's own units. :mod:`workbench.core.site_checks` checks the pieces
against each other, and :func:`workbench.core.site.site_from_mapping` puts them together.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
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
    points_in_polygon,
    signed_area,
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
