"""Reading and writing a site file's sections (floor, landmarks, walls, rooms), and the checks between them.

Every value is converted to metres here; every refusal is an :class:`InputError` naming the file, the
field and the value, in the file's own units. :func:`workbench.core.site.site_from_mapping` puts the
pieces together.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench.core.appearance import appearance_to_mapping, parse_appearance
from workbench.core.config import check_keys, suggest
from workbench.core.errors import InputError, value_excerpt
from workbench.core.io_utils import check_path_component
from workbench.core.walls import (
    DEFAULT_DOOR_HEIGHT,
    DEFAULT_THICKNESS,
    TOL,
    Opening,
    Room,
    Wall,
    WallBox,
    edges_cross,
    points_in_polygon,
    rectangles_overlap,
    segment_distance,
    signed_area,
)

if TYPE_CHECKING:
    from workbench.core.site import Landmark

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


def number(
    data: Mapping[str, Any],
    key: str,
    where: str,
    file: str | None,
    *,
    default: float | None = None,
    positive: bool = False,
    scale: float = 1.0,
) -> float:
    """``data[key]`` as a finite float times ``scale``; ``default`` (already in file units) when absent."""
    if key not in data:
        if default is None:
            raise InputError("is required", file=file, field=f"{where}.{key}", show_value=False)
        return default * scale
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError("must be a finite number", file=file, field=f"{where}.{key}", value=value)
    if positive and value <= 0:
        raise InputError("must be positive", file=file, field=f"{where}.{key}", value=value)
    return float(value) * scale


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
    try:
        pts = np.array(raw, dtype=float) * scale
    except (TypeError, ValueError):
        raise InputError("must be a list of [x, y] pairs", file=file, field=field, value=raw) from None
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < at_least or not np.isfinite(pts).all():
        raise InputError(
            f"must be at least {at_least} finite [x, y] pairs", file=file, field=field, value=raw
        )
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
    yaw = math.radians(number(data, "yaw", where, file, default=0.0))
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
    out: list[Opening] = []
    for j, item in enumerate(_list(raw, f"{where}.openings", file)):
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
        for k, o in enumerate(out):
            if start < o.end - TOL and o.start < end - TOL:
                raise InputError(
                    f"opening overlaps {where}.openings[{k}]",
                    file=file,
                    field=at,
                    value=[start / scale, end / scale],
                )
        out.append(Opening(max(start, 0.0), min(end, length), height))
    return tuple(out)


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
    """The ``walls:`` list (absent: none)."""
    items = _list(raw, "walls", file)
    return tuple(_wall(item, i, scale, wall_height, floor, file) for i, item in enumerate(items))


def parse_rooms(raw: Any, scale: float, floor: np.ndarray, file: str | None) -> tuple[Room, ...]:
    """The ``rooms:`` list (absent: none); names unique, polygons on the floor."""
    rooms: list[Room] = []
    for i, item in enumerate(_list(raw, "rooms", file)):
        where = f"rooms[{i}]"
        item = _mapping(item, where, file, ROOM_KEYS, "room")
        if "name" not in item:
            raise InputError("is required", file=file, field=f"{where}.name", show_value=False)
        name = check_path_component(item["name"], file=file, field=f"{where}.name")
        for j, other in enumerate(rooms):
            if other.name == name:
                raise InputError(
                    f"duplicated room name (also rooms[{j}])", file=file, field=f"{where}.name", value=name
                )
        if "polygon" not in item:
            raise InputError("is required", file=file, field=f"{where}.polygon", show_value=False)
        poly = _area_polygon(item["polygon"], scale, f"{where}.polygon", file)
        _check_on(poly, floor, scale, f"{where}.polygon", file)
        rooms.append(Room(name, poly))
    return tuple(rooms)


# --- checks between landmarks, the floor, walls and rooms -------------------------------------


def check_id(lm: Landmark, i: int, seen: dict[str, int], raw: Mapping[str, Any], file: str | None) -> None:
    """``landmarks[i]``'s id not among the earlier ones (``seen``: id -> index, updated here).

    A class used twice without ids gets the old message, told how to tell its landmarks apart.
    """
    if lm.id in seen:
        j = seen[lm.id]
        if "id" in raw:
            raise InputError(
                f"duplicated landmark id (also landmarks[{j}])",
                file=file,
                field=f"landmarks[{i}].id",
                value=lm.id,
            )
        raise InputError(
            f"duplicated class name (also landmarks[{j}]): a class with several landmarks needs an "
            f"id on each (id: {lm.class_name}-2)",
            file=file,
            field=f"landmarks[{i}].class",
            value=lm.class_name,
        )
    seen[lm.id] = i


def check_on_floor(lm: Landmark, i: int, floor: np.ndarray, scale: float, file: str | None) -> None:
    """The whole footprint on the floor: every corner inside, and no wall (of a concave floor) cutting it."""
    fp = lm.footprint()
    outside = ~points_in_polygon(fp, floor)
    if outside.any():
        x, y = fp[np.argmax(outside)] / scale
        xmin, ymin = floor.min(0) / scale
        xmax, ymax = floor.max(0) / scale
        raise InputError(
            f"landmark lies outside the floor: its footprint corner ({x:.4g}, {y:.4g}) is off the floor "
            f"(x {xmin:.4g}..{xmax:.4g}, y {ymin:.4g}..{ymax:.4g})",
            file=file,
            field=f"landmarks[{i}]",
            value=lm.id,
        )
    poking = lm.contains(floor, margin=-TOL)
    if poking.any() or edges_cross(fp, floor):
        what = "a wall"
        if poking.any():
            x, y = floor[np.argmax(poking)] / scale
            what = f"the floor's corner ({x:.4g}, {y:.4g})"
        raise InputError(
            f"landmark lies outside the floor: {what} cuts through its footprint",
            file=file,
            field=f"landmarks[{i}]",
            value=lm.id,
        )


def _z_overlap(a0: float, a1: float, b0: float, b1: float) -> bool:
    return min(a1, b1) - max(a0, b0) > TOL


def check_overlaps(landmarks: Sequence[Landmark], file: str | None) -> None:
    for i, a in enumerate(landmarks):
        for j in range(i):
            b = landmarks[j]
            if _z_overlap(a.z, a.z + a.height, b.z, b.z + b.height) and rectangles_overlap(
                a.footprint(), b.footprint()
            ):
                raise InputError(
                    f"landmark overlaps landmarks[{j}] ({b.id!r})",
                    file=file,
                    field=f"landmarks[{i}]",
                    value=a.id,
                )


def check_walls(
    landmarks: Sequence[Landmark], boxes: Sequence[WallBox], scale: float, file: str | None
) -> None:
    """No wall slab (a solid piece, or a lintel above a door) cuts a landmark; touching a face is fine."""
    if not boxes or not landmarks:
        return
    segs = np.array([[b.start, b.end] for b in boxes], dtype=float)
    reach = np.array([math.hypot(lm.width, lm.depth) / 2 for lm in landmarks])[:, None]
    near = (
        segment_distance(np.array([lm.position for lm in landmarks]), segs)
        < reach + np.array([b.thickness / 2 for b in boxes]) + TOL
    )
    for i, k in zip(*np.nonzero(near)):
        lm, box = landmarks[i], boxes[k]
        if _z_overlap(lm.z, lm.z + lm.height, box.bottom, box.top) and rectangles_overlap(
            box.footprint(), lm.footprint()
        ):
            what = " (its lintel above a door)" if box.bottom > 0 else ""
            raise InputError(
                f"walls[{box.wall}]{what} cuts through the landmark: a landmark on a wall sits against its "
                f"face, {box.thickness / 2 / scale:g} off the centre line",
                file=file,
                field=f"landmarks[{i}]",
                value=lm.id,
            )


def check_rooms(landmarks: Sequence[Landmark], rooms: Sequence[Room], scale: float, file: str | None) -> None:
    """Each landmark's centre in some room, when the site names rooms."""
    if not rooms:
        return
    centres = np.array([lm.position for lm in landmarks])
    inside = np.zeros(len(landmarks), dtype=bool)
    for room in rooms:
        inside |= room.contains(centres)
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


def check_height(lm: Landmark, i: int, wall_height: float, scale: float, file: str | None) -> None:
    if lm.z + lm.height > wall_height + TOL:
        raise InputError(
            f"landmark top ({(lm.z + lm.height) / scale:g}) is above the wall height",
            file=file,
            field=f"landmarks[{i}].height",
            value=lm.height / scale,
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
