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

import itertools
import math
from collections.abc import Iterable, Iterator, Sequence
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
        """The straight centre-line pieces ``(M, 2, 2)`` that cover the given stretches.

        Vectorised: each stretch meets only the polyline steps that ``searchsorted`` finds for it, so a
        wall of 50,000 points with a thousand doors costs one pass, not a loop over every step.
        """
        cum, pts = self.cumulative(), self.points
        ab = np.asarray(list(intervals), dtype=float).reshape(-1, 2)
        if not len(ab) or len(pts) < 2:
            return np.zeros((0, 2, 2))
        first = np.searchsorted(cum[1:], ab[:, 0], side="right")  # the first step ending past a
        stop = np.searchsorted(cum[:-1], ab[:, 1], side="left")  # past the last step starting before b
        count = np.maximum(stop - first, 0)
        which = np.repeat(np.arange(len(ab)), count)
        k = np.repeat(first, count) + np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        lo, hi = np.maximum(ab[which, 0], cum[k]), np.minimum(ab[which, 1], cum[k + 1])
        seg = cum[k + 1] - cum[k]
        keep = (hi - lo > TOL) & (seg > 0)
        k, lo, hi, seg = k[keep], lo[keep], hi[keep], seg[keep]
        d = (pts[k + 1] - pts[k]) / seg[:, None]
        start = pts[k] + (lo - cum[k])[:, None] * d
        end = pts[k] + (hi - cum[k])[:, None] * d
        return np.stack([start, end], axis=1).reshape(-1, 2, 2)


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
    for k, idx in _in_polygons(pts, [r.polygon for r in rooms]):
        for i in idx:
            if out[i] is None:  # the first room wins where rooms overlap
                out[i] = rooms[k].name
    return out


def in_any_polygon(points: np.ndarray, polygons: Sequence[np.ndarray], tol: float = TOL) -> np.ndarray:
    """Which points ``(N, 2)`` lie in at least one of ``polygons`` (boundary within ``tol`` included)."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    inside = np.zeros(len(pts), dtype=bool)
    for _, idx in _in_polygons(pts, polygons, tol):
        inside[idx] = True
    return inside


def _in_polygons(
    points: np.ndarray, polygons: Sequence[np.ndarray], tol: float = TOL
) -> Iterator[tuple[int, np.ndarray]]:
    """``(polygon index, indices of the points inside it)``, polygon by polygon in order.

    Each polygon tests only the points in its bounding box (found on the points sorted by x), so
    many rooms and many points cost about their sum, not their product.
    """
    order = np.argsort(points[:, 0], kind="stable")
    xs = points[order, 0]
    for k, poly in enumerate(polygons):
        poly = np.asarray(poly, dtype=float)
        (x0, y0), (x1, y1) = poly.min(0) - tol, poly.max(0) + tol
        cand = order[np.searchsorted(xs, x0, side="left") : np.searchsorted(xs, x1, side="right")]
        cand = cand[(points[cand, 1] >= y0) & (points[cand, 1] <= y1)]
        yield k, np.sort(cand[points_in_polygon(points[cand], poly, tol)])


# --- polygons ---------------------------------------------------------------------------------


_DENSE_PAIRS = 1 << 16  # points x edges below which the plain broadcast test is the fastest
_PAIR_BLOCK = 1 << 22  # point-edge pairs per block of the sorted test, to bound its memory


def points_in_polygon(points: np.ndarray, polygon: np.ndarray, tol: float = TOL) -> np.ndarray:
    """Vectorised even-odd test; points within ``tol`` of an edge count as inside.

    Small inputs broadcast every point against every edge. Large ones (a wall of 50,000 points on
    a floor, 40,000 footprint corners) pair each edge only with the points whose ``y`` lies in its
    span, found by ``searchsorted`` on the sorted ``y``: the same arithmetic on far fewer pairs.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    polygon = np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(points) * len(polygon) <= _DENSE_PAIRS:
        return _points_in_polygon_dense(points, polygon, tol)
    return _points_in_polygon_sorted(points, polygon, tol)


def _points_in_polygon_dense(points: np.ndarray, polygon: np.ndarray, tol: float) -> np.ndarray:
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


def _pairs_in_spans(ys: np.ndarray, lo: np.ndarray, hi: np.ndarray, right: bool) -> Iterator[tuple]:
    """Blocks of (span index, index into ``ys``) for every sorted ``ys`` value in ``[lo, hi)`` (or
    ``[lo, hi]`` when ``right``), at most about :data:`_PAIR_BLOCK` pairs a block."""
    first = np.searchsorted(ys, lo, side="left")
    count = np.maximum(np.searchsorted(ys, hi, side="right" if right else "left") - first, 0)
    total = np.cumsum(count)
    at = 0
    while at < len(count):
        base = total[at - 1] if at else 0
        stop = max(int(np.searchsorted(total, base + _PAIR_BLOCK, side="right")), at + 1)
        c = count[at:stop]
        span = np.repeat(np.arange(at, stop), c)
        offset = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        yield span, np.repeat(first[at:stop], c) + offset
        at = stop


def _points_in_polygon_sorted(points: np.ndarray, polygon: np.ndarray, tol: float) -> np.ndarray:
    order = np.argsort(points[:, 1], kind="stable")
    px, py = points[order, 0], points[order, 1]
    a, b = polygon, np.roll(polygon, -1, axis=0)
    ax, ay, bx, by = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
    crossings = np.zeros(len(points), dtype=np.int64)
    # (ay > y) != (by > y) holds exactly for min(ay, by) <= y < max(ay, by)
    for e, i in _pairs_in_spans(py, np.minimum(ay, by), np.maximum(ay, by), right=False):
        x_at = ax[e] + (py[i] - ay[e]) * (bx[e] - ax[e]) / (by[e] - ay[e])
        crossings += np.bincount(i[px[i] < x_at], minlength=len(points))
    near = np.zeros(len(points), dtype=bool)
    ab = b - a
    length2 = np.maximum((ab**2).sum(1), 1e-300)
    # an edge lies within tol of a point only if the point's y is within tol of the edge's span
    for e, i in _pairs_in_spans(py, np.minimum(ay, by) - tol, np.maximum(ay, by) + tol, right=True):
        dx, dy = px[i] - ax[e], py[i] - ay[e]
        t = np.clip((dx * ab[e, 0] + dy * ab[e, 1]) / length2[e], 0, 1)
        hit = np.hypot(px[i] - (ax[e] + t * ab[e, 0]), py[i] - (ay[e] + t * ab[e, 1])) <= tol
        near[i[hit]] = True
    inside = np.empty(len(points), dtype=bool)
    inside[order] = (crossings % 2 == 1) | near
    return inside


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


# --- many shapes at once ------------------------------------------------------------------------
# The site checks compare every landmark with every other, with every wall slab and with every floor
# edge. Pairing all of them is quadratic in the landmarks, so disc_pairs finds the
# pairs whose bounding discs meet with a k-d tree, and the exact tests below run on those pairs only.


def disc_pairs(
    ca: np.ndarray,
    ra: np.ndarray,
    cb: np.ndarray | None = None,
    rb: np.ndarray | None = None,
    *,
    tol: float = TOL,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Blocks of index pairs ``(i, j)`` whose discs meet: ``|ca[i] - cb[j]| <= ra[i] + rb[j] + tol``.

    Each block is sorted by ``(i, j)`` and holds about :data:`_PAIR_BLOCK` pairs at most, so a caller
    that stops at its first finding never builds them all. Without ``cb``, the pairs within ``ca``,
    each once, ``i`` the larger disc (the later index between equal ones). A pair is found from its
    larger disc, whose radius ``2 r + tol`` reaches the other's centre: a k-d tree query per disc,
    near-linear in the number of discs for shapes that do not pile up.
    """
    from scipy.spatial import cKDTree

    ca, ra = np.asarray(ca, dtype=float), np.asarray(ra, dtype=float)
    within = cb is None
    if within:
        cb, rb = ca, ra
    cb, rb = np.asarray(cb, dtype=float), np.asarray(rb, dtype=float)
    if len(ca) * len(cb) <= _DENSE_PAIRS:  # a small site: every pair, without building a tree
        d = np.linalg.norm(ca[:, None, :] - cb[None, :, :], axis=-1)
        meet = d <= ra[:, None] + rb[None, :] + tol
        if within:
            bigger = (ra[:, None] > rb[None, :]) | (
                (ra[:, None] == rb[None, :]) & (np.arange(len(ca))[:, None] > np.arange(len(cb))[None, :])
            )
            meet &= bigger
        i, j = np.nonzero(meet)
        if len(i):
            yield i, j
        return
    passes = [(ca, ra, cb, rb, False)] if within else [(ca, ra, cb, rb, False), (cb, rb, ca, ra, True)]
    for cq, rq, ct, rt, swapped in passes:
        if not len(cq) or not len(ct):
            continue
        tree = cKDTree(ct)
        radius = 2 * rq + tol
        counts = np.asarray(tree.query_ball_point(cq, radius, return_length=True), dtype=np.int64)
        total = np.cumsum(counts)
        at = 0
        while at < len(cq):
            base = total[at - 1] if at else 0
            stop = max(int(np.searchsorted(total, base + _PAIR_BLOCK, side="right")), at + 1)
            hits = tree.query_ball_point(cq[at:stop], radius[at:stop], return_sorted=False)
            q = np.repeat(np.arange(at, stop), counts[at:stop])
            t = np.fromiter(itertools.chain.from_iterable(hits), dtype=np.intp, count=len(q))
            at = stop
            # the larger disc finds the pair; the second pass (from b) takes the pairs whose b is larger
            keep = rt[t] < rq[q] if swapped else rt[t] <= rq[q]
            if within:
                keep &= (rt[t] < rq[q]) | (t < q)
            q, t = q[keep], t[keep]
            meet = np.sqrt(((cq[q] - ct[t]) ** 2).sum(axis=1)) <= rq[q] + rt[t] + tol  # 2D or 3D
            i, j = (t[meet], q[meet]) if swapped else (q[meet], t[meet])
            if len(i):
                order = np.lexsort((j, i))
                yield i[order], j[order]


def quads_overlap(a: np.ndarray, b: np.ndarray, tol: float = TOL) -> np.ndarray:
    """:func:`rectangles_overlap` for ``K`` pairs of convex quadrilaterals ``(K, 4, 2)``: ``(K,) bool``."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    overlap = np.ones(len(a), dtype=bool)
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=1) - poly
        normals = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)  # (K, 4 axes, 2), not normalised
        pa = np.einsum("kvd,kad->kav", a, normals)  # (K, axes, vertices)
        pb = np.einsum("kvd,kad->kav", b, normals)
        apart = (pa.max(-1) <= pb.min(-1) + tol) | (pb.max(-1) <= pa.min(-1) + tol)
        overlap &= ~apart.any(axis=-1)
    return overlap


def quads_cross_segments(quads: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """:func:`edges_cross` for ``K`` pairs of a closed quadrilateral ``(K, 4, 2)`` and one segment
    ``(K, 2, 2)``: whether an edge of the quadrilateral properly crosses the segment, ``(K,) bool``."""
    p = np.asarray(quads, dtype=float)
    r = np.roll(p, -1, axis=1) - p
    q = np.asarray(segments, dtype=float)[:, None, 0, :]
    t = np.asarray(segments, dtype=float)[:, None, 1, :] - q
    denom = _cross(r, t)
    with np.errstate(divide="ignore", invalid="ignore"):
        ua, ub = _cross(q - p, t) / denom, _cross(q - p, r) / denom
    eps = 1e-9  # touching (a sign flush against a wall) is not crossing, as in edges_cross
    hit = (np.abs(denom) > 1e-15) & (ua > eps) & (ua < 1 - eps) & (ub > eps) & (ub < 1 - eps)
    return hit.any(axis=1)


def segment_discs(
    segments: np.ndarray, half_width: np.ndarray | float = 0.0, *, piece: float = math.inf
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bounding discs of segments ``(M, 2, 2)`` widened by ``half_width`` either side, each segment cut
    into pieces of at most ``piece`` metres (a long wall's one disc would meet every landmark of the
    floor): ``(centres (P, 2), radii (P,), the segment of each piece (P,))``."""
    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    half = np.broadcast_to(np.asarray(half_width, dtype=float), (len(seg),))
    length = np.hypot(*(seg[:, 1] - seg[:, 0]).T)
    count = np.ones(len(seg), dtype=np.int64)
    if math.isfinite(piece) and piece > 0:
        count = np.maximum(np.ceil(length / piece), 1).astype(np.int64)
    owner = np.repeat(np.arange(len(seg)), count)
    k = np.arange(len(owner)) - np.repeat(np.cumsum(count) - count, count)
    f = (k + 0.5) / count[owner]  # the middle of each piece, as a fraction along its segment
    centres = seg[owner, 0] + f[:, None] * (seg[owner, 1] - seg[owner, 0])
    return centres, np.hypot(length[owner] / count[owner] / 2, half[owner]), owner


def piece_length(reach: np.ndarray, segments: np.ndarray, budget: int = 200_000) -> float:
    """How finely :func:`segment_discs` cuts ``segments`` against discs of radii ``reach``: about
    twice the median disc, into no more than four pieces a disc or segment (and ``budget``) in all."""
    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    total = float(np.hypot(*(seg[:, 1] - seg[:, 0]).T).sum())
    typical = 2 * float(np.median(reach)) if len(reach) else math.inf
    pieces = min(budget, 4 * (len(reach) + len(seg)))
    return max(typical, total / max(pieces, 1), TOL)


def pair_segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """:func:`segment_distance` for ``K`` pairs of a point ``(K, 2)`` and a segment ``(K, 2, 2)``."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    a, b = segments[:, 0], segments[:, 1]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab**2).sum(-1), 1e-300), 0.0, 1.0)
    return np.hypot(*(p - (a + t[:, None] * ab)).T)


def segment_pairs(
    centres: np.ndarray, radii: np.ndarray, segments: np.ndarray, half_width: np.ndarray | float = 0.0
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Blocks of ``(disc, segment)`` index pairs whose shapes may meet (:func:`disc_pairs` against the
    segments cut in pieces), each block sorted and without repeats."""
    pc, pr, owner = segment_discs(segments, half_width, piece=piece_length(radii, segments))
    for i, p in disc_pairs(centres, radii, pc, pr):
        key = np.unique(i.astype(np.int64) * len(segments) + owner[p])
        yield key // len(segments), key % len(segments)
