"""A renderable scene: the site's room and landmarks as textured planar faces, built once per site and camera.

Faces
-----
Every surface is a :class:`Face`: a textured plane patch with a texture frame (``origin`` at the
texture's top-left texel corner, ``u`` along its width, ``v`` down its height, both full-length
world vectors), the polygon that is actually drawn, its mip pyramid and the ID it writes to the ID
buffer. Landmark faces are oriented so that their texture reads upright from outside; the outward
normal is ``-(u x v)``.

IDs: ``0`` background (floor, walls, ceiling), ``1..N`` the site's landmarks in file order,
``1000 + i`` static clutter, ``2000 + i`` the people of one view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from workbench.core.camera import Camera, check_mount_height
from workbench.core.config import require
from workbench.core.site import Landmark, Site

from . import textures as tx
from .geometry import NEAR, Lens, clip_rect, make_lens, segment_distance
from .profiles import Profile, get_profile

CLUTTER_ID = 1000
PERSON_ID = 2000
FLOOR_CELL_M = 1.28  # 128 texels at 100 px/m: a power-of-two cell keeps every mip level aligned
WALL_CELL_M = 1.28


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

    @cached_property
    def normal(self) -> np.ndarray:
        n = -np.cross(self.u, self.v)
        return n / np.linalg.norm(n)


@dataclass(frozen=True)
class Person:
    """A walking person: an upright cut-out ``width x height`` metres standing at ``(x, y)``."""

    x: float
    y: float
    width: float = 0.45
    height: float = 1.75
    texture: int = 0
    vx: float = 0.0  # m/s, for path mode
    vy: float = 0.0


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything that stays fixed from image to image. Build it with :func:`build_scene`."""

    site: Site
    camera: Camera
    profile: Profile
    lens: Lens
    faces: tuple[Face, ...]
    clutter: tuple[Landmark, ...]
    people: tuple[tuple[np.ndarray, ...], ...]  # mip pyramids of the person textures
    site_seed: int = 0
    min_visible: float = 0.3
    min_size: float = 4.0
    landmark_faces: dict[int, tuple[Face, ...]] = field(default_factory=dict)

    @cached_property
    def face_arrays(self) -> dict[str, np.ndarray]:
        """Bounding spheres, normals and origins of the static faces, for culling them all at once."""
        centres = np.array([f.polygon.mean(0) for f in self.faces])
        radii = np.array([np.linalg.norm(f.polygon - c, axis=1).max() for f, c in zip(self.faces, centres)])
        return {
            "centre": centres,
            "radius": radii,
            "normal": np.array([f.normal for f in self.faces]),
            "origin": np.array([f.origin for f in self.faces]),
            "cull": np.array([f.cull for f in self.faces]),
        }

    def visible_faces(self, R: np.ndarray, C: np.ndarray) -> list[Face]:
        """The static faces that face the camera and may intersect the canvas's view frustum."""
        a = self.face_arrays
        front = ~a["cull"] | (np.einsum("ij,ij->i", a["normal"], C - a["origin"]) > 1e-9)
        pc = (a["centre"] - C) @ R.T
        r = a["radius"]
        ok = front & (pc[:, 2] + r > NEAR)
        K = self.lens.K
        w, h = self.lens.size
        for nrm in (
            (K[0, 0], 0.0, K[0, 2]),
            (-K[0, 0], 0.0, w - K[0, 2]),
            (0.0, K[1, 1], K[1, 2]),
            (0.0, -K[1, 1], h - K[1, 2]),
        ):
            n = np.array(nrm) / np.linalg.norm(nrm)
            ok &= pc @ n > -r
        return [self.faces[i] for i in np.flatnonzero(ok)]

    def is_free(self, points: np.ndarray, margin: float = 0.3, height: float | None = None) -> np.ndarray:
        """Floor points ``(N, 2)`` at least ``margin`` from walls, landmarks and clutter: ``(N,) bool``.

        With ``height`` (metres), landmarks whose vertical extent reaches that height block too,
        wall-mounted ones included (:meth:`Site.is_free` ignores landmarks mounted above 1 m).
        """
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        free = self.site.is_free(pts, margin)
        free &= segment_distance(pts, self.site.floor) >= margin
        for lm in self.clutter:
            free &= ~lm.contains(pts, margin)
        if height is not None:
            for lm in self.site.landmarks:
                if lm.z <= height + margin:
                    free &= ~lm.contains(pts, margin)
        return free

    def with_profile(self, profile: str | Profile) -> Scene:
        return replace(self, profile=get_profile(profile))


# --- faces ------------------------------------------------------------------------------


def box_faces(
    lm: Landmark, tex: dict[str, np.ndarray], obj_id: int, light: np.ndarray, name: str
) -> tuple[Face, ...]:
    """The six faces of an upright box with textures keyed by :data:`textures.FACES`."""
    c = lm.corners()
    b0, b1, b2, b3, t0, t1, t2, t3 = c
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
        normal = -np.cross(u, v)
        img = tx.apply_shade(tex[key], tx.shade_factor(normal, light))
        faces.append(Face(o, u, v, np.array(poly), tx.pyramid(img), obj_id, True, True, f"{name}:{key}"))
    return tuple(faces)


def _floor_faces(site: Site, seed: int, light: np.ndarray, blockers: list[Landmark]) -> list[Face]:
    x0, y0, x1, y1 = site.bounds
    ppm = tx.ROOM_PX_PER_M
    cell = FLOOR_CELL_M
    nx, ny = math.ceil((x1 - x0) / cell), math.ceil((y1 - y0) / cell)
    tex = tx.floor_texture(nx * cell, ny * cell, seed, ppm)
    tex = _contact_shadows(tex, blockers, x0, y1, ppm)
    tex = tx.apply_shade(tex, tx.shade_factor(np.array([0.0, 0.0, 1.0]), light))
    ct = round(cell * ppm)
    faces = []
    for j in range(ny):
        for i in range(nx):
            cx0, cy1 = x0 + i * cell, y1 - j * cell
            poly = clip_rect(site.floor, cx0, cy1 - cell, cx0 + cell, cy1)
            if len(poly) < 3:
                continue
            sub = tex[j * ct : (j + 1) * ct, i * ct : (i + 1) * ct]
            faces.append(
                Face(
                    np.array([cx0, cy1, 0.0]),
                    np.array([cell, 0.0, 0.0]),
                    np.array([0.0, -cell, 0.0]),
                    np.column_stack([poly, np.zeros(len(poly))]),
                    tx.pyramid(sub),
                    0,
                    False,
                    True,
                    "floor",
                )
            )
    return faces


def _ceiling_faces(site: Site, seed: int, light: np.ndarray) -> list[Face]:
    x0, y0, x1, y1 = site.bounds
    ppm = tx.ROOM_PX_PER_M / 2
    cell = 2 * FLOOR_CELL_M
    nx, ny = math.ceil((x1 - x0) / cell), math.ceil((y1 - y0) / cell)
    tex = tx.ceiling_texture(nx * cell, ny * cell, seed, ppm)
    tex = tx.apply_shade(tex, 0.85)
    ct = round(cell * ppm)
    z = site.wall_height
    faces = []
    for j in range(ny):
        for i in range(nx):
            cx0, cy0 = x0 + i * cell, y0 + j * cell
            poly = clip_rect(site.floor, cx0, cy0, cx0 + cell, cy0 + cell)
            if len(poly) < 3:
                continue
            sub = tex[j * ct : (j + 1) * ct, i * ct : (i + 1) * ct]
            faces.append(
                Face(
                    np.array([cx0, cy0, z]),
                    np.array([cell, 0.0, 0.0]),
                    np.array([0.0, cell, 0.0]),
                    np.column_stack([poly, np.full(len(poly), z)]),
                    tx.pyramid(sub),
                    0,
                    False,
                    True,
                    "ceiling",
                )
            )
    return faces


def _wall_faces(site: Site, seed: int, light: np.ndarray) -> list[Face]:
    ppm = tx.ROOM_PX_PER_M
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
        for lm in site.landmarks:  # where wall-mounted landmarks hang on this wall
            fp = lm.footprint()
            if segment_distance(fp, np.array([a, b])).min() < 0.1:
                along = (fp - b) @ d
                keep_out.append((float(along.min()), float(along.max())))
        tex = tx.wall_texture(length, h, seed, k, ppm, tuple(keep_out))
        tex = tx.apply_shade(tex, tx.shade_factor(normal, light))
        n_seg = math.ceil(length / WALL_CELL_M)
        for s in range(n_seg):
            s0, s1 = s * WALL_CELL_M, min(length, (s + 1) * WALL_CELL_M)
            c0, c1 = round(s0 * ppm), max(round(s0 * ppm) + 2, round(s1 * ppm))
            p0 = np.array([*(b + d * s0), h])
            u = np.array([*(d * (s1 - s0)), 0.0])
            v = np.array([0.0, 0.0, -h])
            poly = np.array([p0, p0 + u, p0 + u + v, p0 + v])
            faces.append(Face(p0, u, v, poly, tx.pyramid(tex[:, c0:c1]), 0, False, True, f"wall{k}"))
    return faces


def _contact_shadows(
    tex: np.ndarray, blockers: list[Landmark], x0: float, y1: float, ppm: float
) -> np.ndarray:
    """Soft dark patches on the floor texture under floor-standing objects."""
    import cv2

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


def _place_clutter(site: Site, n: int, seed: int) -> tuple[Landmark, ...]:
    """Static non-landmark boxes against the walls, clear of landmarks and of each other."""
    rng = tx.texture_rng("clutter-place", seed)
    placed: list[Landmark] = []
    floor = site.floor
    for _ in range(n * 40):
        if len(placed) >= n:
            break
        k = int(rng.integers(len(floor)))
        a, b = floor[k], floor[(k + 1) % len(floor)]
        length = float(np.hypot(*(b - a)))
        w, d, h = rng.uniform(0.3, 0.7), rng.uniform(0.3, 0.55), rng.uniform(0.3, 0.9)
        if length < w + 0.4:
            continue
        t = rng.uniform(w / 2 + 0.1, length - w / 2 - 0.1) / length
        inward = np.array([-(b - a)[1], (b - a)[0]]) / length
        p = a + t * (b - a) + inward * (d / 2 + 0.03)
        yaw = math.atan2((b - a)[1], (b - a)[0])
        box = Landmark(f"clutter_{len(placed)}", float(p[0]), float(p[1]), 0.0, w, d, h, yaw)
        fp = box.footprint()
        if not site.on_floor(fp).all() or not site.is_free(fp, 0.15).all():
            continue
        if any(o.contains(fp, 0.1).any() or box.contains(o.footprint(), 0.1).any() for o in placed):
            continue
        if any(
            lm.contains(fp, 0.15).any() or box.contains(lm.footprint(), 0.15).any() for lm in site.landmarks
        ):
            continue
        placed.append(box)
    return tuple(placed)


def build_scene(
    site: Site,
    camera: Camera,
    profile: str | Profile = "robot",
    *,
    site_seed: int = 0,
    clutter: int = 3,
    min_visible: float = 0.3,
    min_size: float = 4.0,
) -> Scene:
    """Textures, faces and the lens for ``site`` seen by ``camera`` (a fraction of a second).

    ``site_seed`` picks the site's look (textures, clutter, light direction); it is independent of
    the seed of any dataset rendered from the scene, so train and test sets show the same site.
    ``min_visible`` and ``min_size`` (pixels) decide which landmarks are annotated.
    """
    # ConfigError (a ValueError): `lwb synth --min-visible 2` gets a one-line error, not a traceback
    require(0 <= min_visible <= 1, "min_visible", "lie in [0, 1]", min_visible)
    require(clutter >= 0, "clutter", "be >= 0", clutter)
    require(min_size >= 0, "min_size", "be >= 0", min_size)
    check_mount_height(camera, site, rendering=True)  # above the ceiling every view is its back
    lrng = tx.texture_rng("light", site.name, site_seed)
    light = np.array([lrng.uniform(-0.6, 0.6), lrng.uniform(-0.6, 0.6), 1.0])
    light /= np.linalg.norm(light)
    seed = tx.stable_seed(site.name, site_seed)
    items = _place_clutter(site, clutter, seed)
    faces: list[Face] = []
    landmark_faces: dict[int, tuple[Face, ...]] = {}
    for i, lm in enumerate(site.landmarks):
        tex = tx.landmark_textures(lm.class_name, lm.width, lm.depth, lm.height, site_seed)
        landmark_faces[i + 1] = box_faces(lm, tex, i + 1, light, lm.class_name)
        faces.extend(landmark_faces[i + 1])
    for j, box in enumerate(items):
        tex = tx.clutter_textures(j, box.width, box.depth, box.height, seed)
        faces.extend(box_faces(box, tex, CLUTTER_ID + j, light, box.class_name))
    faces += _floor_faces(site, seed, light, [*site.landmarks, *items])
    faces += _wall_faces(site, seed, light)
    faces += _ceiling_faces(site, seed, light)
    people = tuple(tx.pyramid(t) for t in tx.person_bank(seed))
    return Scene(
        site,
        camera,
        get_profile(profile),
        make_lens(camera),
        tuple(faces),
        items,
        people,
        site_seed,
        float(min_visible),
        float(min_size),
        landmark_faces,
    )


def person_face(person: Person, camera_xy: np.ndarray, scene: Scene, index: int) -> Face:
    """A camera-facing cut-out through the person's vertical axis (a cylinder's silhouette)."""
    d = np.array([person.x, person.y]) - camera_xy
    n = float(np.hypot(*d))
    d = d / n if n > 1e-9 else np.array([1.0, 0.0])
    right = np.array([d[1], -d[0], 0.0])
    top = np.array([person.x, person.y, person.height])
    o = top - right * person.width / 2
    u, v = right * person.width, np.array([0.0, 0.0, -person.height])
    poly = np.array([o, o + u, o + u + v, o + v])
    pyr = scene.people[person.texture % len(scene.people)]
    return Face(o, u, v, poly, pyr, PERSON_ID + index, True, False, f"person{index}")
