"""Faces: the textured plane patches a scene is made of, for objects (boxes) and the room.

A :class:`Face` has a texture frame (``origin`` at the texture's top-left texel corner, ``u`` along
its width, ``v`` down its height, both full-length world vectors), the polygon that is actually
drawn, its mip pyramid and the ID it writes to the ID buffer. Box faces are oriented so that their
texture reads upright from outside; the outward normal is ``-(u x v)``.

Room surfaces (floor, walls, ceiling) have the look's irradiance baked into their textures and
are cut into cells of :data:`FLOOR_CELL_M` so that culling and mip selection stay local; object
faces keep their texture as it is and carry the factor of their light in ``lut``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from workbench.core.site import Landmark, Site

from . import texels
from .geometry import clip_rect, segment_distance
from .lighting import CEILING_LEVEL, FLOOR_TARGET, REF, SceneLights, bake, tint_lut

FLOOR_CELL_M = 1.28  # 128 texels at 100 px/m: a power-of-two cell keeps every mip level aligned
WALL_CELL_M = 1.28
UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True, eq=False)
class Face:
    """One textured plane patch (see the module docstring)."""

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    polygon: np.ndarray  # (K, 3) world points, in the plane
    pyramid: tuple[np.ndarray, ...]
    obj_id: int
    exact: bool = True  # centre-exact mask (objects); False: cv2.fillPoly (room surfaces, may be non-convex)
    cull: bool = True
    name: str = ""
    lut: np.ndarray | None = None  # cv2.LUT table of the face's light (objects); None: lit in the texture

    @cached_property
    def normal(self) -> np.ndarray:
        n = -np.cross(self.u, self.v)
        return n / np.linalg.norm(n)


def box_faces(
    lm: Landmark, tex: dict[str, np.ndarray], obj_id: int, lights: SceneLights, name: str
) -> tuple[Face, ...]:
    """The six faces of an upright box with textures keyed by :data:`texels.FACES`, lit by ``lights``.

    Each face gets one RGB factor (the irradiance at its centre), applied when it is drawn.
    """
    b0, b1, b2, b3, t0, t1, t2, t3 = lm.corners()
    frames = {
        "front": (t0, t1 - t0, b0 - t0, [t0, t1, b1, b0]),
        "back": (t2, t3 - t2, b2 - t2, [t2, t3, b3, b2]),
        "left": (t3, t0 - t3, b3 - t3, [t3, t0, b0, b3]),
        "right": (t1, t2 - t1, b1 - t1, [t1, t2, b2, b1]),
        "top": (t3, t2 - t3, t0 - t3, [t3, t2, t1, t0]),
        "bottom": (b0, b1 - b0, b3 - b0, [b0, b1, b2, b3]),
    }
    faces = []
    for key, (o, u, v, poly) in frames.items():
        poly = np.array(poly)
        lut = tint_lut(lights.face_factor(poly, -np.cross(u, v)))
        faces.append(Face(o, u, v, poly, texels.pyramid(tex[key]), obj_id, True, True, f"{name}:{key}", lut))
    return tuple(faces)


def _cells(
    tex: np.ndarray, site: Site, z: float, cell: float, ppm: float, down: bool, name: str
) -> list[Face]:
    """A floor-plane texture cut into ``cell``-metre faces; ``down``: texel rows run towards -y."""
    x0, y0, x1, y1 = site.bounds
    nx, ny = math.ceil((x1 - x0) / cell), math.ceil((y1 - y0) / cell)
    ct = round(cell * ppm)
    faces = []
    for j in range(ny):
        for i in range(nx):
            cx0 = x0 + i * cell
            cy0 = y1 - (j + 1) * cell if down else y0 + j * cell
            poly = clip_rect(site.floor, cx0, cy0, cx0 + cell, cy0 + cell)
            if len(poly) < 3:
                continue
            sub = tex[j * ct : (j + 1) * ct, i * ct : (i + 1) * ct]
            origin = np.array([cx0, cy0 + cell if down else cy0, z])
            v = np.array([0.0, -cell if down else cell, 0.0])
            polygon = np.column_stack([poly, np.full(len(poly), z)])
            levels = texels.pyramid(sub)
            faces.append(Face(origin, np.array([cell, 0.0, 0.0]), v, polygon, levels, 0, False, True, name))
    return faces


def floor_faces(
    site: Site,
    make: Callable[[float, float, float], np.ndarray],
    lights: SceneLights,
    blockers: list[Landmark],
) -> list[Face]:
    """The floor: ``make(width_m, depth_m, px_per_m)`` gives its texture (row 0 = far y), shadowed and lit."""
    x0, y0, x1, y1 = site.bounds
    ppm, cell = texels.ROOM_PX_PER_M, FLOOR_CELL_M
    nx, ny = math.ceil((x1 - x0) / cell), math.ceil((y1 - y0) / cell)
    tex = contact_shadows(make(nx * cell, ny * cell, ppm), blockers, x0, y1, ppm)
    tex = bake(
        tex, lights, np.array([x0, y1, 0.0]), np.array([nx * cell, 0, 0]), np.array([0, -ny * cell, 0]), UP
    )
    return _cells(tex, site, 0.0, cell, ppm, True, "floor")


def ceiling_faces(
    site: Site, make: Callable[[float, float, float], np.ndarray], lights: SceneLights
) -> list[Face]:
    """The ceiling (row 0 = near y), lit by bounced light: brightest around the panels."""
    x0, y0, x1, y1 = site.bounds
    ppm, cell = texels.ROOM_PX_PER_M / 2, 2 * FLOOR_CELL_M
    nx, ny = math.ceil((x1 - x0) / cell), math.ceil((y1 - y0) / cell)
    z = site.wall_height
    # the light that reaches the floor, sampled REF below the ceiling, stands in for what bounces back
    origin = np.array([x0, y0, z - REF])
    tex = bake(
        make(nx * cell, ny * cell, ppm),
        lights,
        origin,
        np.array([nx * cell, 0, 0]),
        np.array([0, ny * cell, 0]),
        UP,
        CEILING_LEVEL / FLOOR_TARGET,
    )
    return _cells(tex, site, z, cell, ppm, False, "ceiling")


def wall_faces(
    site: Site,
    make: Callable[[int, float, float, float, tuple[tuple[float, float], ...]], np.ndarray],
    lights: SceneLights,
    hanging: list[Landmark],
) -> list[Face]:
    """The outer walls: ``make(index, length_m, height_m, px_per_m, keep_out)`` gives each one's texture.

    ``keep_out``: intervals (metres from the texture's left edge) where the boxes of ``hanging``
    stand against that wall or an interior wall meets it, so that no door is painted there. The
    interior walls are :mod:`.building`'s.
    """
    ppm = texels.ROOM_PX_PER_M
    h = site.wall_height
    faces = []
    floor = site.floor
    for k in range(len(floor)):
        a, b = floor[k], floor[(k + 1) % len(floor)]
        length = float(np.hypot(*(a - b)))
        if length < 1e-6:
            continue
        d = (a - b) / length  # seen from inside, the wall runs from b (left) to a (right)
        normal = np.array([-(b - a)[1], (b - a)[0], 0.0]) / length
        keep_out = []
        for lm in hanging:
            fp = lm.footprint()
            if segment_distance(fp, np.array([a, b])).min() < 0.1:
                along = (fp - b) @ d
                keep_out.append((float(along.min()), float(along.max())))
        for wall in site.walls:  # nor where an interior wall meets it
            for p in (wall.points[0], wall.points[-1]):
                if segment_distance(p[None], np.array([a, b]))[0] < 1e-3:
                    at = float((p - b) @ d)
                    keep_out.append((at - wall.thickness, at + wall.thickness))
        tex = make(k, length, h, ppm, tuple(keep_out))
        top_left = np.array([*b, h])
        tex = bake(tex, lights, top_left, np.array([*(a - b), 0.0]), np.array([0.0, 0.0, -h]), normal)
        for s in range(math.ceil(length / WALL_CELL_M)):
            s0, s1 = s * WALL_CELL_M, min(length, (s + 1) * WALL_CELL_M)
            c0, c1 = round(s0 * ppm), max(round(s0 * ppm) + 2, round(s1 * ppm))
            p0 = np.array([*(b + d * s0), h])
            u = np.array([*(d * (s1 - s0)), 0.0])
            v = np.array([0.0, 0.0, -h])
            poly = np.array([p0, p0 + u, p0 + u + v, p0 + v])
            faces.append(Face(p0, u, v, poly, texels.pyramid(tex[:, c0:c1]), 0, False, True, f"wall{k}"))
    return faces


def contact_shadows(
    tex: np.ndarray, blockers: list[Landmark], x0: float, y1: float, ppm: float
) -> np.ndarray:
    """Soft dark patches on the floor texture under floor-standing objects."""
    mask = np.zeros(tex.shape[:2], np.float32)
    for lm in blockers:
        if lm.z > 0.05:
            continue
        grown = Landmark(lm.class_name, lm.x, lm.y, 0.0, lm.width + 0.08, lm.depth + 0.08, 1.0, lm.yaw)
        fp = grown.footprint()
        pts = np.column_stack([(fp[:, 0] - x0) * ppm, (y1 - fp[:, 1]) * ppm])
        cv2.fillConvexPoly(mask, np.round(pts * 16).astype(np.int32), 1.0, cv2.LINE_AA, shift=4)
    if not mask.any():
        return tex
    mask = cv2.GaussianBlur(mask, (0, 0), 0.07 * ppm)
    return (tex.astype(np.float32) * (1 - 0.45 * mask[..., None])).clip(0, 255).astype(np.uint8)
