"""A building's interior walls as faces, and the placement test that keeps objects out of them.

An interior wall (:class:`workbench.core.walls.Wall`) is drawn as the slabs
:func:`~workbench.core.walls.wall_boxes` describes: full-height pieces where it is solid and lintels
over its doors. Each slab shows both long sides (cut into :data:`.faces.WALL_CELL_M` cells, as the
outer walls are), its end caps (the door jambs) and, under a lintel, the soffit; a top only where
the wall stops below the ceiling. Every face is textured like the outer walls
(``make(index, length, height, px_per_m, keep_out)``, index ``len(floor) + 2 * wall + side``, so
the outer walls keep their textures), lit by baking the look's irradiance into it, and writes ID 0
(background) with an exact mask, so walls hide what stands behind them pixel for pixel.

Where a wall ends on another wall (or bends), its slab runs on under the other one's face, short of
it by :data:`JOINT_GAP`, so that no notch opens at the corner and no two faces share a plane.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np

from workbench.core.site import Landmark, Site
from workbench.core.walls import TOL, Wall, rectangles_overlap, segment_distance, wall_boxes

from . import texels
from .faces import WALL_CELL_M, Face
from .lighting import SceneLights, bake

JOINT_GAP = 0.002  # metres a joined slab stops short of the face it runs under
HANG_GAP = 0.1  # metres: a landmark this close to a wall face hangs on it (no door painted behind)
_DOWN = np.array([0.0, 0.0, -1.0])


def _top(wall: Wall, site: Site) -> float:
    return wall.height if wall.height is not None else site.wall_height


def _pieces(wall: Wall, a: float, b: float) -> Iterator[tuple[float, float, np.ndarray, np.ndarray]]:
    """``(s0, s1, p0, p1)``: the straight pieces of the stretch ``a..b`` along the polyline."""
    cum, pts = wall.cumulative(), wall.points
    for k in range(len(pts) - 1):
        lo, hi, seg = max(a, cum[k]), min(b, cum[k + 1]), cum[k + 1] - cum[k]
        if hi - lo > TOL and seg > 0:
            d = (pts[k + 1] - pts[k]) / seg
            yield float(lo), float(hi), pts[k] + (lo - cum[k]) * d, pts[k] + (hi - cum[k]) * d


def _wall_lines(site: Site) -> list[np.ndarray]:
    """Each wall's whole centre line (doors included) as segments ``(M, 2, 2)``."""
    return [w.pieces([(0.0, w.length)]) for w in site.walls]


def _joined(site: Site, w: int, point: np.ndarray, lines: list[np.ndarray]) -> bool:
    """Whether a polyline end of wall ``w`` lies on another wall's centre line."""
    others = [seg for k, seg in enumerate(lines) if k != w and len(seg)]
    return bool(others) and float(segment_distance(point, np.concatenate(others)).min()) < 1e-3


def _slabs(site: Site, w: int, lines: list[np.ndarray]) -> list[dict]:
    """Wall ``w``'s slabs with their stretch along the polyline and how far each end runs on."""
    wall, top = site.walls[w], _top(site.walls[w], site)
    run_on = max(wall.thickness / 2 - JOINT_GAP, 0.0)
    ends = {
        0.0: _joined(site, w, wall.points[0], lines),
        wall.length: _joined(site, w, wall.points[-1], lines),
    }
    inner = set(map(float, wall.cumulative()[1:-1]))
    out = []
    for a, b in wall.solid_intervals():
        for s0, s1, p0, p1 in _pieces(wall, a, b):
            # a bend inside a solid stretch or a joint at a polyline end: run on under the other face
            e0 = run_on if (s0 in inner and s0 > a) or (s0 == 0.0 and ends[0.0]) else 0.0
            e1 = run_on if (s1 in inner and s1 < b) or (s1 == wall.length and ends[wall.length]) else 0.0
            out.append({"s": (s0 - e0, s1 + e1), "p": (p0, p1), "ext": (e0, e1), "z": (0.0, top)})
    for o in wall.openings:
        if top - o.height > TOL:
            for s0, s1, p0, p1 in _pieces(wall, o.start, o.end):
                out.append({"s": (s0, s1), "p": (p0, p1), "ext": (0.0, 0.0), "z": (o.height, top)})
    return out


def _keep_out(
    site: Site, w: int, side: int, hanging: list[Landmark], lines: list[np.ndarray]
) -> tuple[tuple[float, float], ...]:
    """Stretches of one side's texture (metres from its left edge) with no painted door or picture.

    The doors themselves, the landmarks hanging on that side, and where another wall meets it.
    """
    wall = site.walls[w]
    length, half = wall.length, wall.thickness / 2
    pad = half  # the texture starts half a thickness before the polyline (see _slabs' run-on)

    def to_tex(a: float, b: float) -> tuple[float, float]:
        return (a + pad, b + pad) if side == 0 else (length - b + pad, length - a + pad)

    out = [to_tex(o.start, o.end) for o in wall.openings]
    segs = wall.pieces([(0.0, length)])
    cum = wall.cumulative()
    for lm in hanging:
        fp = lm.footprint()
        if segment_distance(fp, segs).min() >= half + HANG_GAP or _side_of(wall, lm.position) != side:
            continue
        s = _along(wall, fp, cum)
        out.append(to_tex(float(s.min()), float(s.max())))
    for k, other in enumerate(site.walls):
        ends = ((other.points[0], other.points[1]), (other.points[-1], other.points[-2])) if k != w else ()
        for p, towards in ends:  # another wall ending on this one, on this side
            if segment_distance(p, segs).min() < half + 1e-3 and _side_of(wall, towards) == side:
                s = float(_along(wall, p[None], cum)[0])
                out.append(to_tex(s - other.thickness, s + other.thickness))
    return tuple(out)


def _along(wall: Wall, points: np.ndarray, cum: np.ndarray) -> np.ndarray:
    """Each point's distance along the polyline at its nearest piece."""
    pts = wall.points
    a, b = pts[:-1], pts[1:]
    ab = b - a
    t = np.clip(((points[:, None, :] - a) * ab).sum(-1) / np.maximum((ab**2).sum(-1), 1e-300), 0, 1)
    near = np.hypot(*(points[:, None, :] - (a + t[..., None] * ab)).transpose(2, 0, 1)).argmin(axis=1)
    rows = np.arange(len(points))
    return cum[near] + t[rows, near] * np.hypot(*ab[near].T)


def _side_of(wall: Wall, point: np.ndarray) -> int:
    """0: right of the polyline (as it runs), 1: left (at its nearest piece)."""
    segs = wall.pieces([(0.0, wall.length)])
    k = int(segment_distance(point, segs).argmin())
    a, b = segs[k]
    cross = (b - a)[0] * (point[1] - a[1]) - (b - a)[1] * (point[0] - a[0])
    return 1 if cross > 0 else 0


def _face(
    tex: np.ndarray, origin: np.ndarray, u: np.ndarray, v: np.ndarray, lights: SceneLights, name: str
) -> Face:
    normal = -np.cross(u, v)
    normal = normal / np.linalg.norm(normal)
    lit = bake(tex, lights, origin, u, v, normal)
    poly = np.array([origin, origin + u, origin + u + v, origin + v])
    return Face(origin, u, v, poly, texels.pyramid(lit), 0, True, True, name)


def _side_faces(
    tex: np.ndarray, slab: dict, side: int, half: float, length: float, lights: SceneLights, name: str
) -> list[Face]:
    """One long side of a slab, baked, cut into cells along the wall."""
    ppm = texels.ROOM_PX_PER_M
    (s0, s1), (p0, p1), (e0, e1), (z0, z1) = slab["s"], slab["p"], slab["ext"], slab["z"]
    d = (p1 - p0) / max(float(np.hypot(*(p1 - p0))), 1e-300)
    n = np.array([d[1], -d[0]]) if side == 0 else np.array([-d[1], d[0]])
    a, b = p0 - e0 * d + n * half, p1 + e1 * d + n * half  # the face's ends, on the floor
    if side == 1:
        a, b = b, a  # seen from the left, the texture runs against the polyline
    t0 = (s0 + half) if side == 0 else (length - s1 + half)  # texture metres at the face's left edge
    rows = slice(round((_height(tex) - z1) * ppm), max(round((_height(tex) - z0) * ppm), 1))
    faces = []
    span = s1 - s0
    for k in range(max(1, math.ceil(span / WALL_CELL_M - 1e-9))):
        c0m, c1m = k * WALL_CELL_M, min(span, (k + 1) * WALL_CELL_M)
        c0 = round((t0 + c0m) * ppm)
        c1 = max(c0 + 2, round((t0 + c1m) * ppm))
        o = np.array([*(a + (b - a) * (c0m / span)), z1])
        u = np.array([*((b - a) * ((c1m - c0m) / span)), 0.0])
        faces.append(_face(tex[rows, c0:c1], o, u, np.array([0.0, 0.0, z0 - z1]), lights, f"{name}:{k}"))
    return faces


def _height(tex: np.ndarray) -> float:
    return tex.shape[0] / texels.ROOM_PX_PER_M


def _cap_faces(tex: np.ndarray, slab: dict, half: float, lights: SceneLights, name: str) -> list[Face]:
    """The slab's two end caps (door jambs, wall ends) and, under a lintel, its soffit."""
    ppm = texels.ROOM_PX_PER_M
    (s0, s1), (p0, p1), (e0, e1), (z0, z1) = slab["s"], slab["p"], slab["ext"], slab["z"]
    d = (p1 - p0) / max(float(np.hypot(*(p1 - p0))), 1e-300)
    right = np.array([d[1], -d[0]])
    a, b = p0 - e0 * d, p1 + e1 * d
    h = _height(tex)
    rows = slice(round((h - z1) * ppm), max(round((h - z0) * ppm), 1))
    width = max(2, round(2 * half * ppm))
    v = np.array([0.0, 0.0, z0 - z1])
    faces = []
    for end, at, u_dir, col in ((0, a, right, s0 + half), (1, b, -right, s1 + half)):
        c0 = min(max(round(col * ppm) - width // 2, 0), tex.shape[1] - width)
        o = np.array([*(at - u_dir * half), z1])
        faces.append(
            _face(
                tex[rows, c0 : c0 + width],
                o,
                np.array([*(u_dir * 2 * half), 0.0]),
                v,
                lights,
                f"{name}:end{end}",
            )
        )
    c0, c1 = round((s0 + half) * ppm), max(round((s0 + half) * ppm) + 2, round((s1 + half) * ppm))
    strip = tex[: max(2, round(2 * half * ppm)), c0:c1]  # paint from under the ceiling: no pictures there
    if z0 > TOL:  # a lintel's underside, seen from below: u along the wall, v from right to left
        o = np.array([*(a + right * half), z0])
        faces.append(
            _face(
                strip,
                o,
                np.array([*(b - a), 0.0]),
                np.array([*(-right * 2 * half), 0.0]),
                lights,
                f"{name}:soffit",
            )
        )
    return faces


def _top_face(tex: np.ndarray, slab: dict, half: float, lights: SceneLights, name: str) -> Face:
    """The top of a wall lower than the ceiling."""
    ppm = texels.ROOM_PX_PER_M
    (s0, s1), (p0, p1), (e0, e1), (_, z1) = slab["s"], slab["p"], slab["ext"], slab["z"]
    d = (p1 - p0) / max(float(np.hypot(*(p1 - p0))), 1e-300)
    right = np.array([d[1], -d[0]])
    a, b = p0 - e0 * d, p1 + e1 * d
    c0, c1 = round((s0 + half) * ppm), max(round((s0 + half) * ppm) + 2, round((s1 + half) * ppm))
    strip = tex[: max(2, round(2 * half * ppm)), c0:c1]
    o = np.array([*(a - right * half), z1])
    return _face(
        strip, o, np.array([*(b - a), 0.0]), np.array([*(right * 2 * half), 0.0]), lights, f"{name}:top"
    )


def interior_wall_faces(
    site: Site,
    make: Callable[[int, float, float, float, tuple[tuple[float, float], ...]], np.ndarray],
    lights: SceneLights,
    hanging: list[Landmark],
) -> list[Face]:
    """Every interior wall's faces (see the module docstring); none for a site without walls."""
    ppm = texels.ROOM_PX_PER_M
    lines = _wall_lines(site)
    faces: list[Face] = []
    for w, wall in enumerate(site.walls):
        half, length, top = wall.thickness / 2, wall.length, _top(wall, site)
        tex = [
            make(
                len(site.floor) + 2 * w + side,
                length + 2 * half,
                top,
                ppm,
                _keep_out(site, w, side, hanging, lines),
            )
            for side in (0, 1)
        ]
        for k, slab in enumerate(_slabs(site, w, lines)):
            name = f"iwall{w}.{k}"
            for side in (0, 1):
                faces += _side_faces(tex[side], slab, side, half, length, lights, f"{name}:{'rl'[side]}")
            faces += _cap_faces(tex[0], slab, half, lights, name)
            if top < site.wall_height - TOL and slab["z"][0] <= TOL:
                faces.append(_top_face(tex[0], slab, half, lights, name))
    return faces


def clear_of_walls(site: Site, box: Landmark, clearance: float) -> bool:
    """Whether an upright box, grown by ``clearance``, stays off every wall slab and doorway."""
    if not site.walls:
        return True
    reach = math.hypot(box.width, box.depth) / 2 + clearance
    grown = Landmark(
        box.class_name, box.x, box.y, 0.0, box.width + 2 * clearance, box.depth + 2 * clearance, 1.0, box.yaw
    )
    fp = grown.footprint()
    for slab in wall_boxes(site.walls, site.wall_height):
        seg = np.array([[slab.start, slab.end]])
        if float(segment_distance(box.position, seg)[0, 0]) > reach + slab.thickness / 2:
            continue
        if rectangles_overlap(fp, slab.footprint()):
            return False
    return True
