"""The site map: the floor and its landmarks, each a class of its own with a known position and size.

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

Site file (YAML)::

    name: ward
    units: m
    floor:                       # a rectangle from (0, 0) ...
      width: 8.0
      depth: 6.0
      wall_height: 2.8           # optional, for rendering
    # floor: {polygon: [[0, 0], [8, 0], [8, 6], [0, 6]]}   ... or a polygon
    landmarks:
      - class: exit_sign
        x: 4.0
        y: 5.97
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

import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.appearance import Appearance, appearance_to_mapping, parse_appearance
from workbench.core.config import check_keys, dump_yaml, load_yaml_mapping, suggest
from workbench.core.errors import InputError, value_excerpt
from workbench.core.io_utils import atomic_write_text, check_path_component
from workbench.core.units import unit_scale

_LANDMARK_KEYS = (
    "class",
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
_SITE_KEYS = ("name", "units", "floor", "landmarks", "description")
_FLOOR_KEYS = ("width", "depth", "polygon", "wall_height", "origin")
_OFFSET_KEYS = ("vertex", "vertical_edge", "horizontal_edge")
_TOL = 1e-6  # metres: a wall-mounted landmark may touch the wall
MIN_LANDMARK_SIZE = _TOL  # metres: below the map's own tolerance the floor and overlap checks mean nothing


@dataclass(frozen=True)
class CenterOffsets:
    """Measured distances (metres) from a landmark's centre to a vertex, a vertical and a horizontal edge."""

    vertex: float
    vertical_edge: float
    horizontal_edge: float

    @property
    def mean(self) -> float:
        return (self.vertex + self.vertical_edge + self.horizontal_edge) / 3


@dataclass(frozen=True)
class Landmark:
    """One fixed landmark (metres, radians inside; see the module docstring)."""

    class_name: str
    x: float
    y: float
    z: float
    width: float
    depth: float
    height: float
    yaw: float = 0.0
    mount: str = "floor"
    center_offsets: CenterOffsets | None = None
    description: str = ""
    appearance: Appearance | None = None  # photos of its faces; None: the renderer's own materials

    @property
    def position(self) -> np.ndarray:
        """The centre on the floor plane, ``(2,)``: what trilateration uses."""
        return np.array([self.x, self.y])

    @property
    def center(self) -> np.ndarray:
        """The 3D centre of the box, ``(3,)``."""
        return np.array([self.x, self.y, self.z + self.height / 2])

    def footprint(self) -> np.ndarray:
        """The four floor-plane corners, ``(4, 2)``, counter-clockwise."""
        hw, hd = self.width / 2, self.depth / 2
        local = np.array([[-hw, -hd], [hw, -hd], [hw, hd], [-hw, hd]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return local @ np.array([[c, s], [-s, c]]) + self.position

    def corners(self) -> np.ndarray:
        """The eight 3D corners, ``(8, 3)``: the bottom four, then the top four, each as in footprint()."""
        fp = self.footprint()
        bottom = np.column_stack([fp, np.full(4, self.z)])
        top = np.column_stack([fp, np.full(4, self.z + self.height)])
        return np.vstack([bottom, top])

    def reference_offset(self) -> float:
        """The reference works' centre correction q, added to a range measured to the visible face.

        q is the mean of the centre-to-vertex, centre-to-vertical-edge and centre-to-horizontal-edge
        distances: the measured ones when the site file has them, otherwise computed from the size
        (vertex: half the footprint diagonal; vertical edge: half the footprint diagonal projected on
        the larger side, i.e. ``max(w, d) / 2``; horizontal edge: ``min(w, d) / 2``).
        """
        if self.center_offsets is not None:
            return self.center_offsets.mean
        w, d = self.width, self.depth
        return (math.hypot(w / 2, d / 2) + max(w, d) / 2 + min(w, d) / 2) / 3

    def contains(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Which floor points ``(N, 2)`` lie inside the footprint grown by ``margin``: ``(N,) bool``."""
        p = np.atleast_2d(points) - self.position
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        local_x = p[:, 0] * c + p[:, 1] * s
        local_y = -p[:, 0] * s + p[:, 1] * c
        return (np.abs(local_x) <= self.width / 2 + margin) & (np.abs(local_y) <= self.depth / 2 + margin)


@dataclass(frozen=True)
class Site:
    """A floor polygon (metres) and landmarks with unique class names, in file order."""

    name: str
    floor: np.ndarray  # (V, 2) polygon vertices, counter-clockwise
    landmarks: tuple[Landmark, ...]
    units: str = "m"
    wall_height: float = 2.8
    source: str | None = None
    description: str = ""
    _by_name: Mapping[str, Landmark] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "landmarks", tuple(self.landmarks))
        object.__setattr__(self, "_by_name", {lm.class_name: lm for lm in self.landmarks})

    def __iter__(self) -> Iterator[Landmark]:
        return iter(self.landmarks)

    def __len__(self) -> int:
        return len(self.landmarks)

    @property
    def classes(self) -> tuple[str, ...]:
        return tuple(lm.class_name for lm in self.landmarks)

    @property
    def scale(self) -> float:
        """Metres per file unit."""
        return unit_scale(self.units)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the floor."""
        (x0, y0), (x1, y1) = self.floor.min(0), self.floor.max(0)
        return float(x0), float(y0), float(x1), float(y1)

    def landmark(self, name: str) -> Landmark:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(
                f"no landmark {name!r} in site {self.name!r}.{suggest(name, self._by_name)}"
            ) from None

    def positions(self, names: Iterable[str] | None = None) -> np.ndarray:
        """Landmark floor positions ``(N, 2)`` in the given order (all, in file order, by default)."""
        chosen = self.landmarks if names is None else [self.landmark(n) for n in names]
        return np.array([lm.position for lm in chosen]).reshape(-1, 2)

    def on_floor(self, points: np.ndarray) -> np.ndarray:
        """Which points ``(N, 2)`` lie inside the floor polygon (boundary included): ``(N,) bool``."""
        return points_in_polygon(np.atleast_2d(points), self.floor)

    def is_free(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """On the floor and outside every floor-standing landmark grown by ``margin``: ``(N,) bool``."""
        pts = np.atleast_2d(points)
        free = self.on_floor(pts)
        for lm in self.landmarks:
            if lm.z < 1.0:  # wall signs high up do not block the floor under them
                free &= ~lm.contains(pts, margin)
        return free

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


def points_in_polygon(points: np.ndarray, polygon: np.ndarray, tol: float = _TOL) -> np.ndarray:
    """Vectorised even-odd test; points within ``tol`` of an edge count as inside."""
    x, y = points[:, 0:1], points[:, 1:2]
    a, b = polygon, np.roll(polygon, -1, axis=0)
    ax, ay, bx, by = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
    crosses = (ay > y) != (by > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = ax + (y - ay) * (bx - ax) / (by - ay)
    inside = (crosses & (x < x_at)).sum(axis=1) % 2 == 1
    # distance to each edge, for the boundary
    ab = b - a
    t = np.clip(((x - ax) * ab[:, 0] + (y - ay) * ab[:, 1]) / np.maximum((ab**2).sum(1), 1e-300), 0, 1)
    dist = np.hypot(x - (ax + t * ab[:, 0]), y - (ay + t * ab[:, 1])).min(axis=1)
    return inside | (dist <= tol)


def _rectangles_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex quadrilaterals ``(4, 2)``; touching is not overlapping."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for nx, ny in np.column_stack([-edges[:, 1], edges[:, 0]]):
            pa, pb = a @ (nx, ny), b @ (nx, ny)
            if pa.max() <= pb.min() + _TOL or pb.max() <= pa.min() + _TOL:
                return False
    return True


# --- loading ---------------------------------------------------------------------------------


def _number(
    data: Mapping[str, Any],
    key: str,
    where: str,
    file: str | None,
    *,
    default: float | None = None,
    positive: bool = False,
    scale: float = 1.0,
) -> float:
    if key not in data:
        if default is None:
            raise InputError("is required", file=file, field=f"{where}.{key}", show_value=False)
        return default
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError("must be a finite number", file=file, field=f"{where}.{key}", value=value)
    if positive and value <= 0:
        raise InputError("must be positive", file=file, field=f"{where}.{key}", value=value)
    return float(value) * scale


def _parse_floor(data: Any, scale: float, file: str | None) -> tuple[np.ndarray, float]:
    if not isinstance(data, Mapping):
        raise InputError(
            "must be a mapping with width/depth or polygon", file=file, field="floor", value=data
        )
    check_keys(data, _FLOOR_KEYS, what="floor", file=file)
    wall_height = _number(data, "wall_height", "floor", file, default=2.8 / scale, positive=True, scale=scale)
    if "polygon" in data:
        try:
            poly = np.array(data["polygon"], dtype=float) * scale
        except (TypeError, ValueError):
            raise InputError(
                "must be a list of [x, y] pairs", file=file, field="floor.polygon", value=data["polygon"]
            ) from None
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.isfinite(poly).all():
            raise InputError(
                "must be at least 3 finite [x, y] pairs",
                file=file,
                field="floor.polygon",
                value=data["polygon"],
            )
        area2 = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
        if abs(area2) < _TOL:
            raise InputError(
                "must enclose a non-zero area", file=file, field="floor.polygon", value=data["polygon"]
            )
        return (poly if area2 > 0 else poly[::-1]), wall_height
    w = _number(data, "width", "floor", file, positive=True, scale=scale)
    d = _number(data, "depth", "floor", file, positive=True, scale=scale)
    return np.array([[0.0, 0.0], [w, 0.0], [w, d], [0.0, d]]), wall_height


def _parse_landmark(data: Any, i: int, scale: float, file: str | None) -> Landmark:
    where = f"landmarks[{i}]"
    if not isinstance(data, Mapping):
        raise InputError("must be a mapping", file=file, field=where, value=data)
    for key in data:
        if key not in _LANDMARK_KEYS:  # check_keys would name the key without the landmark it is in
            raise InputError(
                f"unknown landmark key {value_excerpt(key)}.{suggest(str(key), _LANDMARK_KEYS)} "
                f"Valid keys: {', '.join(sorted(_LANDMARK_KEYS))}",
                file=file,
                field=f"{where}.{key}",
                show_value=False,
            )
    name = data.get("class")
    if name is None or (isinstance(name, str) and not name.strip()):
        raise InputError("must be a non-empty string", file=file, field=f"{where}.class", value=name)
    # not a string (`class: yes` is True, quote it), a separator, a control character: class names
    # become file names (`lwb synth --mode calibration`) and lines of classes.txt
    check_path_component(name, file=file, field=f"{where}.class")
    mount = data.get("mount", "floor")
    if mount not in ("floor", "wall"):
        raise InputError("must be 'floor' or 'wall'", file=file, field=f"{where}.mount", value=mount)
    offsets = None
    if data.get("center_offsets") is not None:
        raw = data["center_offsets"]
        if not isinstance(raw, Mapping):
            raise InputError("must be a mapping", file=file, field=f"{where}.center_offsets", value=raw)
        check_keys(raw, _OFFSET_KEYS, what="center_offsets", file=file)
        offsets = CenterOffsets(
            *(
                _number(raw, k, f"{where}.center_offsets", file, positive=True, scale=scale)
                for k in _OFFSET_KEYS
            )
        )
    num = {k: _number(data, k, where, file, scale=scale) for k in ("x", "y")}
    size = {
        k: _number(data, k, where, file, positive=True, scale=scale) for k in ("width", "depth", "height")
    }
    for k, v in size.items():
        if v < MIN_LANDMARK_SIZE:
            raise InputError(
                f"must be at least {MIN_LANDMARK_SIZE * 1e6:g} micrometre, the map's tolerance "
                "(are the site's units right?)",
                file=file,
                field=f"{where}.{k}",
                value=data[k],
            )
    z = _number(data, "z", where, file, default=0.0, scale=scale)
    if z < 0:
        raise InputError("must be at least 0 (the floor)", file=file, field=f"{where}.z", value=data["z"])
    yaw = math.radians(_number(data, "yaw", where, file, default=0.0))
    appearance = None
    if data.get("appearance") is not None:
        base = Path(file).parent if file else Path.cwd()
        appearance = parse_appearance(
            data["appearance"], base_dir=base, file=file, field=f"{where}.appearance"
        )
    return Landmark(
        name,
        num["x"],
        num["y"],
        z,
        size["width"],
        size["depth"],
        size["height"],
        yaw,
        mount,
        offsets,
        str(data.get("description", "")),
        appearance,
    )


def _edges_cross(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether an edge of closed polygon ``a`` properly crosses an edge of closed polygon ``b``."""
    p, r = a[:, None, :], (np.roll(a, -1, axis=0) - a)[:, None, :]
    q, t = b[None, :, :], (np.roll(b, -1, axis=0) - b)[None, :, :]

    def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    denom = cross(r, t)
    with np.errstate(divide="ignore", invalid="ignore"):
        ua, ub = cross(q - p, t) / denom, cross(q - p, r) / denom
    eps = 1e-9  # touching (a sign flush against a wall) is not crossing
    return bool(np.any((np.abs(denom) > 1e-15) & (ua > eps) & (ua < 1 - eps) & (ub > eps) & (ub < 1 - eps)))


def _check_on_floor(lm: Landmark, i: int, floor: np.ndarray, scale: float, file: str | None) -> None:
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
            value=lm.class_name,
        )
    poking = lm.contains(floor, margin=-_TOL)
    if poking.any() or _edges_cross(fp, floor):
        what = "a wall"
        if poking.any():
            x, y = floor[np.argmax(poking)] / scale
            what = f"the floor's corner ({x:.4g}, {y:.4g})"
        raise InputError(
            f"landmark lies outside the floor: {what} cuts through its footprint",
            file=file,
            field=f"landmarks[{i}]",
            value=lm.class_name,
        )


def site_from_mapping(data: Mapping[str, Any], *, file: str | None = None) -> Site:
    check_keys(data, _SITE_KEYS, what="site", file=file)
    if data.get("name") not in (None, ""):  # first of all: `lwb synth` names its images after the site
        check_path_component(data["name"], file=file, field="name")
    units = data.get("units", "m")
    scale = unit_scale(units, file=file)
    floor, wall_height = _parse_floor(data.get("floor"), scale, file)
    raw = data.get("landmarks")
    if not isinstance(raw, list) or not raw:
        raise InputError("must be a non-empty list", file=file, field="landmarks", value=raw)
    landmarks = [_parse_landmark(item, i, scale, file) for i, item in enumerate(raw)]
    seen: dict[str, int] = {}
    for i, lm in enumerate(landmarks):
        if lm.class_name in seen:
            raise InputError(
                f"duplicated class name (also landmarks[{seen[lm.class_name]}])",
                file=file,
                field=f"landmarks[{i}].class",
                value=lm.class_name,
            )
        seen[lm.class_name] = i
        _check_on_floor(lm, i, floor, scale, file)
        if lm.z + lm.height > wall_height + _TOL:
            raise InputError(
                f"landmark top ({(lm.z + lm.height) / scale:g}) is above the wall height",
                file=file,
                field=f"landmarks[{i}].height",
                value=lm.height / scale,
            )
    for i, a in enumerate(landmarks):
        for j in range(i):
            b = landmarks[j]
            z_overlap = min(a.z + a.height, b.z + b.height) - max(a.z, b.z) > _TOL
            if z_overlap and _rectangles_overlap(a.footprint(), b.footprint()):
                raise InputError(
                    f"landmark overlaps landmarks[{j}] ({b.class_name!r})",
                    file=file,
                    field=f"landmarks[{i}]",
                    value=a.class_name,
                )
    name = str(data.get("name") or (Path(file).stem if file else "site"))
    return Site(name, floor, tuple(landmarks), units, wall_height, file, str(data.get("description", "")))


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
    """Load a site file, or a packaged preset by name (``ward``, ``lab-room``)."""
    path = resolve_file(spec, "site")
    return site_from_mapping(load_yaml_mapping(path), file=str(path))


def site_to_mapping(site: Site) -> dict[str, Any]:
    """The site as a file mapping in its own units (the inverse of :func:`site_from_mapping`)."""
    s = site.scale

    def u(v: float) -> float:
        return round(float(v) / s, 9)

    landmarks = []
    for lm in site.landmarks:
        item: dict[str, Any] = {
            "class": lm.class_name,
            "x": u(lm.x),
            "y": u(lm.y),
            "z": u(lm.z),
            "width": u(lm.width),
            "depth": u(lm.depth),
            "height": u(lm.height),
            "yaw": round(math.degrees(lm.yaw), 9),
            "mount": lm.mount,
        }
        if lm.center_offsets is not None:
            item["center_offsets"] = {k: u(getattr(lm.center_offsets, k)) for k in _OFFSET_KEYS}
        if lm.description:
            item["description"] = lm.description
        if lm.appearance is not None:
            item["appearance"] = appearance_to_mapping(lm.appearance)
        landmarks.append(item)
    floor = {"polygon": [[u(x), u(y)] for x, y in site.floor], "wall_height": u(site.wall_height)}
    return {"name": site.name, "units": site.units, "floor": floor, "landmarks": landmarks}


def save_site(site: Site, path: str | Path) -> None:
    atomic_write_text(path, dump_yaml(site_to_mapping(site)))
