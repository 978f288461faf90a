"""The site map: the floor, its walls and rooms, and its landmarks, each with a class and an id.

Frames and units
----------------
The map frame is right-handed: ``x`` and ``y`` span the floor, ``z`` points up, the floor is
``z = 0``. Inside the workbench every length is in metres; a site file declares its unit (``m``,
``cm``, ``mm``, ``in`` or ``ft``), values convert on load, and :meth:`Site.to_file_units` converts
results back, so that a user who measured the room in inches gets inches out.

A landmark is an upright box: centre ``(x, y)`` on the floor, base height ``z`` (above the floor:
wall-mounted signs have ``z > 0``), size ``width`` (along its local x axis), ``depth`` (local y) and
``height`` (up), turned by ``yaw`` degrees counter-clockwise about ``z``. Its *front* is the face
whose outward normal is the local ``-y`` axis: with ``yaw: 0`` it faces ``-y``, with ``yaw: 90`` it
faces ``+x``, with ``yaw: 180`` ``+y`` and with ``yaw: 270`` ``-x``. Against a wall, turn it to face
the room (the renderer and the calibration captures look at the front).

Classes and instances
---------------------
A landmark's ``class`` is what a detector predicts; its ``id`` names the instance and is unique in
the site. The id defaults to the class, so a site whose classes are all different needs no ids (and
means what it meant before ids existed); a building with six identical beds gives each its own id.
:attr:`Site.classes` lists each class once (the detector's classes), :attr:`Site.ids` every
instance; solvers that take a detection's class for its landmark call
:meth:`Site.require_unique_classes` first.

Walls and rooms
---------------
``walls`` are centre-line polylines with a thickness and door openings (see
:mod:`workbench.core.walls`); they hide what lies behind them (:meth:`Site.line_of_sight`). The
floor polygon's edges are the outer walls. ``rooms`` name parts of the floor; when a site has
rooms, every landmark's centre lies in one. A landmark on a wall sits against its face, half the
thickness off the centre line, and faces into its room.

Limits
------
A site holds at most 100,000 landmarks, rooms, wall points, polygon vertices or openings
(``site_parse.MAX_ITEMS``), and every length lies within 10,000 km of zero (``MAX_LENGTH``): past
that a file is generated gone wrong, not a building. The checks between landmarks, walls, rooms and
the floor run on all of them at once and on the pairs of shapes that come near each other only, so
loading grows about linearly with the site.

Site file (YAML)::

    name: ward
    units: m
    floor:                       # a rectangle from (0, 0) ...
      width: 8.0
      depth: 6.0
      wall_height: 2.8           # optional, for rendering
    # floor: {polygon: [[0, 0], [8, 0], [8, 6], [0, 6]]}   ... or a polygon
    walls:                       # optional: interior walls
      - points: [[0, 3], [8, 3]]               # centre line
        thickness: 0.12                        # optional (0.12 m)
        openings: [{start: 1.0, end: 1.9}]     # doors, metres along the line; height: 2.1 m
    rooms:                       # optional
      - {name: south, polygon: [[0, 0], [8, 0], [8, 3], [0, 3]]}
      - {name: north, polygon: [[0, 3], [8, 3], [8, 6], [0, 6]]}
    landmarks:
      - class: exit_sign
        id: exit-north           # optional: the class name
        x: 4.0
        y: 5.98
        z: 2.0
        width: 0.4
        depth: 0.04
        height: 0.3
        yaw: 0
        mount: wall              # optional: floor (default) or wall
        center_offsets:          # optional, measured; see Landmark.reference_offset
          vertex: 0.26
          vertical_edge: 0.2
          horizontal_edge: 0.15
        appearance:              # optional: photos of its faces (see workbench.core.appearance)
          front: photos/exit-sign.jpg
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.config import check_keys, dump_yaml, load_yaml_mapping, suggest
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_write_text, check_path_component
from workbench.core.landmark import CenterOffsets, Landmark
from workbench.core.site_checks import check_landmarks
from workbench.core.site_parse import (
    MIN_LANDMARK_SIZE,
    SITE_KEYS,
    check_count,
    landmark_fields,
    landmark_mapping,
    parse_floor,
    parse_rooms,
    parse_walls,
    wall_mapping,
)
from workbench.core.units import unit_scale
from workbench.core.walls import (
    TOL,
    Opening,
    Room,
    Wall,
    line_of_sight,
    pair_segment_distance,
    points_in_polygon,
    polygon_edges,
    room_of,
    segment_distance,
    segment_pairs,
)

__all__ = [
    "MIN_LANDMARK_SIZE",
    "CenterOffsets",
    "Landmark",
    "Opening",
    "Room",
    "Site",
    "Wall",
    "load_site",
    "points_in_polygon",
    "preset_path",
    "resolve_file",
    "save_site",
    "site_from_mapping",
    "site_to_mapping",
]


@dataclass(frozen=True)
class Site:
    """A floor polygon (metres), its walls and rooms, and landmarks with unique ids, in file order.

    Parameters
    ----------
    name
        The site's name (it becomes part of file names).
    floor
        ``(V, 2)`` polygon vertices, counter-clockwise; its edges are the outer walls.
    landmarks
        Every landmark, ids unique.
    units
        The file's unit; values here are in metres.
    wall_height
        Metres, for rendering; a wall without its own height is this tall.
    source
        The file it came from, for messages.
    description
        Free text.
    walls
        Interior walls (centre lines, thickness, doors).
    rooms
        Named parts of the floor.
    """

    name: str
    floor: np.ndarray  # (V, 2) polygon vertices, counter-clockwise
    landmarks: tuple[Landmark, ...]
    units: str = "m"
    wall_height: float = 2.8
    source: str | None = None
    description: str = ""
    walls: tuple[Wall, ...] = ()
    rooms: tuple[Room, ...] = ()
    _by_id: Mapping[str, Landmark] = field(init=False, repr=False, compare=False)
    _by_class: Mapping[str, tuple[Landmark, ...]] = field(init=False, repr=False, compare=False)
    _solid: np.ndarray = field(init=False, repr=False, compare=False)  # (M, 2, 2) wall pieces
    _half: np.ndarray = field(init=False, repr=False, compare=False)  # (M,) their half thickness
    _occluders: np.ndarray = field(init=False, repr=False, compare=False)  # walls and the floor's edges

    def __post_init__(self) -> None:
        for name in ("landmarks", "walls", "rooms"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        by_id: dict[str, Landmark] = {}
        by_class: dict[str, list[Landmark]] = {}
        for lm in self.landmarks:
            if lm.id in by_id:
                raise InputError(
                    f"landmark id used twice in site {self.name!r}: give each landmark of a repeated class "
                    "its own id",
                    file=self.source,
                    field="landmarks",
                    value=lm.id,
                )
            by_id[lm.id] = lm
            by_class.setdefault(lm.class_name, []).append(lm)
        object.__setattr__(self, "_by_id", by_id)
        object.__setattr__(self, "_by_class", {c: tuple(v) for c, v in by_class.items()})
        pieces = [w.pieces(w.solid_intervals()) for w in self.walls]
        object.__setattr__(self, "_solid", np.concatenate([np.zeros((0, 2, 2)), *pieces]))
        half = [np.full(len(p), w.thickness / 2) for p, w in zip(pieces, self.walls)]
        object.__setattr__(self, "_half", np.concatenate([np.zeros(0), *half]))
        occluders = np.concatenate([self._solid, polygon_edges(np.asarray(self.floor, dtype=float))])
        occluders.setflags(write=False)  # handed out by the occluders property
        object.__setattr__(self, "_occluders", occluders)

    def __iter__(self) -> Iterator[Landmark]:
        return iter(self.landmarks)

    def __len__(self) -> int:
        return len(self.landmarks)

    @property
    def classes(self) -> tuple[str, ...]:
        """Each class once, in order of first appearance: what a detector of this site predicts."""
        return tuple(self._by_class)

    @property
    def ids(self) -> tuple[str, ...]:
        """Every landmark's id, in file order."""
        return tuple(lm.id for lm in self.landmarks)

    @property
    def unique_classes(self) -> bool:
        """Whether every class is one landmark (so a detection's class names its landmark)."""
        return len(self._by_class) == len(self.landmarks)

    @property
    def scale(self) -> float:
        """Metres per file unit."""
        return unit_scale(self.units)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the floor."""
        (x0, y0), (x1, y1) = self.floor.min(0), self.floor.max(0)
        return float(x0), float(y0), float(x1), float(y1)

    def landmark(self, id: str) -> Landmark:
        """The landmark of this id, or the one landmark of a class that has one (what a detection names).

        On a site without ids the class name is the id. A site file cannot give a landmark an id that
        is another class, so a class of one landmark names that landmark whatever its id.
        """
        try:
            return self._by_id[id]
        except KeyError:
            many = self._by_class.get(id, ())
            if len(many) == 1:
                return many[0]
            hint = (
                f" It is the class of {len(many)} landmarks: name one by its id ({many[0].id!r}, ...)."
                if many
                else suggest(id, self._by_id)
            )
            raise KeyError(f"no landmark {id!r} in site {self.name!r}.{hint}") from None

    def instances(self, class_name: str) -> tuple[Landmark, ...]:
        """The landmarks of a class, in file order (none for a class the site lacks)."""
        return self._by_class.get(class_name, ())

    def positions(self, ids: Iterable[str] | None = None) -> np.ndarray:
        """Landmark floor positions ``(N, 2)`` in the given order of ids (all, in file order, by default)."""
        chosen = self.landmarks if ids is None else [self.landmark(n) for n in ids]
        return np.array([lm.position for lm in chosen]).reshape(-1, 2)

    def require_unique_classes(self, what: str, hint: str = "use --associate") -> None:
        """Refuse a site with a class of several landmarks, for ``what`` maps a class to one landmark."""
        for name, lms in self._by_class.items():
            if len(lms) > 1:
                raise InputError(
                    f"site {self.name!r} has {len(lms)} landmarks of class {name!r}; {what} needs unique "
                    f"classes: {hint}",
                    file=self.source,
                    show_value=False,
                )

    def on_floor(self, points: np.ndarray) -> np.ndarray:
        """Which points ``(N, 2)`` lie inside the floor polygon (boundary included): ``(N,) bool``."""
        return points_in_polygon(np.atleast_2d(points), self.floor)

    def is_free(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """On the floor, off the walls and outside every floor-standing landmark, all grown by ``margin``."""
        pts = np.atleast_2d(points)
        free = self.on_floor(pts)
        for lm in self.landmarks:
            if lm.z < 1.0:  # wall signs high up do not block the floor under them
                free &= ~lm.contains(pts, margin)
        if len(self._solid):
            free &= ~(segment_distance(pts, self._solid) <= self._half + margin).any(axis=1)
        return free

    def in_wall(self, points: np.ndarray) -> np.ndarray:
        """For each point ``(N, 2)``, the index in :attr:`walls` of the first wall whose solid body holds
        it, -1 for none: a point on a face (within TOL) or in a doorway is in no wall."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        found = np.full(len(pts), -1)
        if not len(self._solid) or not len(pts):
            return found
        owner = np.concatenate(
            [np.full(len(w.pieces(w.solid_intervals())), k) for k, w in enumerate(self.walls)]
        )
        first = np.full(len(pts), len(self.walls))
        for i, k in segment_pairs(pts, np.zeros(len(pts)), self._solid, self._half):
            hit = pair_segment_distance(pts[i], self._solid[k]) < self._half[k] - TOL
            np.minimum.at(first, i[hit], owner[k[hit]])  # the first wall, where walls meet
        found[first < len(self.walls)] = first[first < len(self.walls)]
        return found

    @property
    def occluders(self) -> np.ndarray:
        """The segments ``(M, 2, 2)`` that hide in the floor plane: solid wall pieces, the floor's edges."""
        return self._occluders

    def line_of_sight(self, points: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """``(N, M) bool``: whether each floor point sees each target past the walls (see walls.py)."""
        return line_of_sight(points, targets, self.occluders)

    def room_of(self, points: np.ndarray) -> list[str | None]:
        """The room holding each point ``(N, 2)`` (the first, where rooms overlap), None outside all."""
        return room_of(points, self.rooms)

    def to_file_units(self, metres: np.ndarray | float) -> np.ndarray | float:
        return np.asarray(metres) / self.scale if isinstance(metres, np.ndarray) else metres / self.scale

    def check_classes(self, class_names: Iterable[str], *, what: str = "model") -> None:
        """Refuse a class list that does not match the site's landmarks, listing the differences."""
        names = list(class_names)
        missing = [c for c in self.classes if c not in names]
        extra = [c for c in names if c not in self.classes]
        if missing or extra:
            parts = []
            if extra:
                parts.append(f"{what} classes not in the site: {extra}")
            if missing:
                parts.append(f"site landmarks the {what} does not know: {missing}")
            raise InputError(
                f"the {what}'s classes do not match site {self.name!r}: " + "; ".join(parts),
                file=self.source,
                show_value=False,
            )


# --- loading ---------------------------------------------------------------------------------


def _landmark(data: Any, i: int, scale: float, file: str | None) -> Landmark:
    fields = landmark_fields(data, i, scale, file)
    if fields["center_offsets"] is not None:
        fields["center_offsets"] = CenterOffsets(*fields["center_offsets"])
    return Landmark(**fields)


def site_from_mapping(data: Mapping[str, Any], *, file: str | None = None) -> Site:
    check_keys(data, SITE_KEYS, what="site", file=file)
    if data.get("name") not in (None, ""):  # first of all: `lwb synth` names its images after the site
        check_path_component(data["name"], file=file, field="name")
    units = data.get("units", "m")
    scale = unit_scale(units, file=file)
    floor, wall_height = parse_floor(data.get("floor"), scale, file)
    walls = parse_walls(data.get("walls"), scale, wall_height, floor, file)
    rooms = parse_rooms(data.get("rooms"), scale, floor, file)
    raw = data.get("landmarks")
    if not isinstance(raw, list) or not raw:
        raise InputError("must be a non-empty list", file=file, field="landmarks", value=raw)
    check_count(raw, "landmarks", "landmarks", file)
    landmarks = [_landmark(item, i, scale, file) for i, item in enumerate(raw)]
    check_landmarks(landmarks, raw, floor, wall_height, walls, rooms, scale, file)
    name = str(data.get("name") or (Path(file).stem if file else "site"))
    description = str(data.get("description", ""))
    return Site(name, floor, tuple(landmarks), units, wall_height, file, description, walls, rooms)


def preset_path(name: str, kind: str) -> Path:
    """The packaged preset file ``<name>.yaml`` of ``kind`` ('site' or 'camera')."""
    root = resources.files("workbench.core.presets")
    candidate = root / f"{kind}-{name}.yaml"
    if not candidate.is_file():
        names = sorted(
            p.name[len(kind) + 1 : -5]
            for p in root.iterdir()
            if p.name.startswith(f"{kind}-") and p.name.endswith(".yaml")
        )
        raise InputError(
            f"no {kind} preset or file of that name.{suggest(name, names)} Presets: {names}",
            field=kind,
            value=name,
        )
    return Path(str(candidate))


def resolve_file(spec: str | Path, kind: str) -> Path:
    """An existing file, or the name of a packaged preset (a folder of that name does not hide it)."""
    path = Path(spec)
    if path.is_file():
        return path
    if path.suffix in (".yaml", ".yml") or len(path.parts) > 1:
        raise InputError("file not found", file=path, show_value=False)
    return preset_path(str(spec), kind)


def load_site(spec: str | Path) -> Site:
    """Load a site file, or a packaged preset by name (``ward``, ``lab-room``, ``clinic``)."""
    path = resolve_file(spec, "site")
    return site_from_mapping(load_yaml_mapping(path), file=str(path))


def site_to_mapping(site: Site) -> dict[str, Any]:
    """The site as a file mapping in its own units (the inverse of :func:`site_from_mapping`)."""
    s = site.scale

    def u(v: float) -> float:
        return round(float(v) / s, 9)

    floor = {"polygon": [[u(x), u(y)] for x, y in site.floor], "wall_height": u(site.wall_height)}
    out: dict[str, Any] = {
        "name": site.name,
        "units": site.units,
        "floor": floor,
        "landmarks": [landmark_mapping(lm, u) for lm in site.landmarks],
    }
    if site.walls:
        out["walls"] = [wall_mapping(w, u) for w in site.walls]
    if site.rooms:
        out["rooms"] = [{"name": r.name, "polygon": [[u(x), u(y)] for x, y in r.polygon]} for r in site.rooms]
    return out


def save_site(site: Site, path: str | Path) -> None:
    atomic_write_text(path, dump_yaml(site_to_mapping(site)))
