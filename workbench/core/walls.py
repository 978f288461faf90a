"""Walls, doors and rooms of a site, and the floor-plane geometry that asks what they hide.

A wall is a polyline on the floor (its centre line) with a thickness; an :class:`Opening` is a door:
a stretch ``start..end`` metres along the polyline, open from the floor up to ``height``, solid above
(the lintel). A :class:`Room` is a named floor polygon; the corridor is a room too.

Occlusion is decided in the floor plane: a wall hides what lies behind its centre line, whatever the
heights (a camera at 1-1.5 m does not see over a room's wall, and a door's lintel does not hide the
floor-level view through it). A landmark mounted flush on a wall sits half the thickness off the
centre line, so it is seen from its own side and hidden from the other.

Everything here is numpy and vectorised; lengths are in metres.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

TOL = 1e-6  # metres: touching (a sign flush against a wall, a corner on a room's edge) is not crossing
DEFAULT_THICKNESS = 0.12  # metres: an interior partition
DEFAULT_DOOR_HEIGHT = 2.1  # metres
_CHUNK = 2_000_000  # sight-line x segment pairs per block, to bound line_of_sight's memory


def _frozen_points(points: object) -> np.ndarray:
    pts = np.array(points, dtype=float).reshape(-1, 2)
    pts.setflags(write=False)
    return pts


@dataclass(frozen=True)
class Opening:
    """A gap in a wall: a door, or a pass-through.

    Parameters
    ----------
    start, end
        Distances (metres) along the wall's polyline from its first point, ``start < end``.
    height
        The top of the gap above the floor (metres); the wall is solid above it.
    """

    start: float
    end: float
    height: float = DEFAULT_DOOR_HEIGHT


@dataclass(frozen=True, eq=False)
class Wall:
    """A wall: a centre-line polyline with a thickness and openings.

    Parameters
    ----------
    points
        ``(K, 2)`` centre-line vertices (metres), ``K >= 2``.
    thickness
        Metres; the faces lie ``thickness / 2`` either side of the centre line.
    openings
        Doors, as distances along the polyline.
    height
        The wall's top (metres); ``None``: the site's wall height.
    """

    points: np.ndarray
    thickness: float = DEFAULT_THICKNESS
    openings: tuple[Opening, ...] = ()
    height: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "points", _frozen_points(self.points))
        object.__setattr__(self, "openings", tuple(self.openings))

    def _key(self) -> tuple:
        return (self.points.shape, self.points.tobytes(), self.thickness, self.openings, self.height)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Wall) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def cumulative(self) -> np.ndarray:
        """The distance along the polyline at each vertex, ``(K,)``, from 0 to :attr:`length`."""
        steps = np.hypot(*np.diff(self.points, axis=0).T)
        return np.concatenate([[0.0], np.cumsum(steps)])

    @property
    def length(self) -> float:
        return float(self.cumulative()[-1])

    def solid_intervals(self) -> list[tuple[float, float]]:
        """The stretches ``(a, b)`` along the polyline that no opening cuts, in order."""
        out, at = [], 0.0
        for o in sorted(self.openings, key=lambda o: o.start):
            if o.start - at > TOL:
                out.append((at, o.start))
            at = max(at, o.end)
        if self.length - at > TOL:
            out.append((at, self.length))
        return out

    def pieces(self, intervals: Iterable[tuple[float, float]]) -> np.ndarray:
        """The straight centre-line pieces ``(M, 2, 2)`` that cover the given stretches."""
        cum, pts = self.cumulative(), self.points
        out = []
        for a, b in intervals:
            for k in range(len(pts) - 1):
                lo, hi, seg = max(a, cum[k]), min(b, cum[k + 1]), cum[k + 1] - cum[k]
                if hi - lo > TOL and seg > 0:
                    d = (pts[k + 1] - pts[k]) / seg
                    out.append((pts[k] + (lo - cum[k]) * d, pts[k] + (hi - cum[k]) * d))
        return np.array(out, dtype=float).reshape(-1, 2, 2)


@dataclass(frozen=True, eq=False)
class Room:
    """A named floor area (the corridor is a room too).

    Parameters
    ----------
    name
        Unique in the site.
    polygon
        ``(V, 2)`` vertices (metres), counter-clockwise.
    """

    name: str
    polygon: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "polygon", _frozen_points(self.polygon))

    def _key(self) -> tuple:
        return (self.name, self.polygon.shape, self.polygon.tobytes())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Room) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Which points ``(N, 2)`` lie inside (boundary included): ``(N,) bool``."""
        return points_in_polygon(np.atleast_2d(np.asarray(points, dtype=float)), self.polygon)


@dataclass(frozen=True)
class WallBox:
    """One upright slab of a wall (what a renderer draws and what a landmark must not cut).

    Parameters
    ----------
    start, end
        The slab's centre-line ends (metres).
    thickness
        Metres, across the centre line.
    bottom, top
        Its height range (metres): ``0..top`` for solid wall, ``door height..top`` for a lintel.
    wall
        The index of its wall in the site's ``walls``.
    """

    start: tuple[float, float]
    end: tuple[float, float]
    thickness: float
    bottom: float
    top: float
    wall: int

    def footprint(self) -> np.ndarray:
        """The four floor-plane corners, ``(4, 2)``, counter-clockwise."""
        a, b = np.array(self.start), np.array(self.end)
        d = (b - a) / max(float(np.hypot(*(b - a))), 1e-300)
        n = np.array([-d[1], d[0]]) * self.thickness / 2
        return np.array([a - n, b - n, b + n, a + n])


def wall_boxes(walls: Sequence[Wall], wall_height: float) -> list[WallBox]:
    """Every wall as slabs: full-height pieces where it is solid, lintels above its openings."""
    out = []
    for w, wall in enumerate(walls):
        top = wall.height if wall.height is not None else wall_height
        for a, b in wall.pieces(wall.solid_intervals()):
            out.append(WallBox(tuple(map(float, a)), tuple(map(float, b)), wall.thickness, 0.0, top, w))
        for o in wall.openings:
            if top - o.height > TOL:
                for a, b in wall.pieces([(o.start, o.end)]):
                    out.append(
                        WallBox(tuple(map(float, a)), tuple(map(float, b)), wall.thickness, o.height, top, w)
                    )
    return out


def solid_segments(walls: Iterable[Wall]) -> np.ndarray:
    """The walls' centre lines with their openings cut out, ``(M, 2, 2)``: what hides in the floor plane."""
    parts = [wall.pieces(wall.solid_intervals()) for wall in walls]
    return np.concatenate([np.zeros((0, 2, 2)), *parts])


def polygon_edges(polygon: np.ndarray) -> np.ndarray:
    """A closed polygon's edges as segments, ``(V, 2, 2)``."""
    return np.stack([polygon, np.roll(polygon, -1, axis=0)], axis=1)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _blocked(points: np.ndarray, targets: np.ndarray, segments: np.ndarray, tol: float) -> np.ndarray:
    p = points[:, None, None, :]
    r = targets[None, :, None, :] - p  # sight lines, (N, M, 1, 2)
    a, s = segments[None, None, :, 0, :], segments[None, None, :, 1, :] - segments[None, None, :, 0, :]
    denom = _cross(r, s)
    length = np.hypot(r[..., 0], r[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _cross(a - p, s) / denom  # along the sight line
        u = _cross(a - p, r) / denom  # along the wall piece; its ends included, so joints do not leak
        hit = (np.abs(denom) > 1e-15) & (t * length > tol) & ((1 - t) * length > tol)
        hit &= (u >= -1e-9) & (u <= 1 + 1e-9)
    return hit.any(axis=2)


def line_of_sight(
    points: np.ndarray, targets: np.ndarray, segments: np.ndarray, *, tol: float = TOL
) -> np.ndarray:
    """``(N, M) bool``: True where the floor-plane segment ``points[i] -> targets[j]`` crosses no segment.

    A crossing within ``tol`` metres of either end does not count: a target on a wall's surface is
    visible from its own side, and so is one exactly on a centre line (from both).
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    tgt = np.atleast_2d(np.asarray(targets, dtype=float))
    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    visible = np.ones((len(pts), len(tgt)), dtype=bool)
    if not len(seg) or not len(tgt):
        return visible
    step = max(1, _CHUNK // (len(tgt) * len(seg)))
    for i in range(0, len(pts), step):
        visible[i : i + step] = ~_blocked(pts[i : i + step], tgt, seg, tol)
    return visible


def segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distances ``(N, M)`` from each point to each segment (metres)."""
    p = np.atleast_2d(np.asarray(points, dtype=float))[:, None, :]
    a, b = segments[None, :, 0, :], segments[None, :, 1, :]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab**2).sum(-1), 1e-300), 0.0, 1.0)
    return np.hypot(*(p - (a + t[..., None] * ab)).transpose(2, 0, 1))


def room_of(points: np.ndarray, rooms: Sequence[Room]) -> list[str | None]:
    """The name of the first room holding each point ``(N, 2)``, or None outside every room."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    out: list[str | None] = [None] * len(pts)
    for room in reversed(rooms):  # the first room wins where rooms overlap
        for i in np.flatnonzero(room.contains(pts)):
            out[i] = room.name
    return out


# --- polygons ---------------------------------------------------------------------------------


def points_in_polygon(points: np.ndarray, polygon: np.ndarray, tol: float = TOL) -> np.ndarray:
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


def signed_area(polygon: np.ndarray) -> float:
    """The polygon's area, positive when its vertices run counter-clockwise."""
    x, y = polygon[:, 0], polygon[:, 1]
    return float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) / 2)


def rectangles_overlap(a: np.ndarray, b: np.ndarray, tol: float = TOL) -> bool:
    """Separating-axis test for two convex quadrilaterals ``(4, 2)``; touching is not overlapping."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for nx, ny in np.column_stack([-edges[:, 1], edges[:, 0]]):
            pa, pb = a @ (nx, ny), b @ (nx, ny)
            if pa.max() <= pb.min() + tol or pb.max() <= pa.min() + tol:
                return False
    return True


def edges_cross(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether an edge of closed polygon ``a`` properly crosses an edge of closed polygon ``b``."""
    p, r = a[:, None, :], (np.roll(a, -1, axis=0) - a)[:, None, :]
    q, t = b[None, :, :], (np.roll(b, -1, axis=0) - b)[None, :, :]
    denom = _cross(r, t)
    with np.errstate(divide="ignore", invalid="ignore"):
        ua, ub = _cross(q - p, t) / denom, _cross(q - p, r) / denom
    eps = 1e-9  # touching (a sign flush against a wall) is not crossing
    return bool(np.any((np.abs(denom) > 1e-15) & (ua > eps) & (ua < 1 - eps) & (ub > eps) & (ub < 1 - eps)))
