"""A renderable scene: the site's room, landmarks, clutter and distractors as textured faces, built once.

Every surface is a :class:`~.faces.Face` (a textured plane patch, see :mod:`.faces`). A scene is
built for one site, camera and :class:`~.look.Look`; the look picks the room's textures, the
clutter, the people, the distractors and the lights, never the landmarks' own textures, which
depend on the site name and ``site_seed`` only.

IDs: ``0`` background (floor, walls, ceiling, and a building's interior walls with their door
frames, see :mod:`.building`), ``1..N`` the site's landmarks in file order, ``1000 + i`` static
clutter, ``2000 + i`` the people of one view, ``3000 + i`` the look-alike distractors
(:mod:`.distractors`; never annotated, listed apart in the ground truth).

Culling
-------
:meth:`Scene.visible_faces` drops the faces outside the view frustum and, in a building, those its
walls hide entirely (:mod:`.occlusion`); both tests are conservative, so what is drawn is exact.

Light
-----
The look's lights (:mod:`.lighting`) are baked into the room's textures texel by texel; an
object's face keeps its texture and carries a per-face RGB factor (``Face.lut``) applied when it is
drawn, so :attr:`Scene.landmark_faces` hold the same pyramids in every look.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from workbench.core.camera import Camera, check_mount_height
from workbench.core.config import require
from workbench.core.errors import InputError
from workbench.core.site import Landmark, Site
from workbench.core.walls import segment_distance as wall_distance

from ..synth_limits import MAX_CLUTTER, MAX_FLOOR_AREA, MAX_FLOOR_SIDE
from . import texels
from . import textures as tx
from .building import clear_of_walls, interior_wall_faces
from .distractors import Distractor, place_distractors
from .faces import Face, box_faces, ceiling_faces, floor_faces, wall_faces
from .geometry import NEAR, Lens, make_lens, segment_distance
from .lighting import SceneLights, place_lights, tint_lut
from .look import Look, get_look, look_rng
from .occlusion import Occluders, footprint_arrays, hidden, site_occluders
from .photos import background_texture as background
from .photos import load_backgrounds
from .profiles import MAX_DISTRACTORS, Profile, get_profile

__all__ = [
    "CLUTTER_ID",
    "DISTRACTOR_ID",
    "PERSON_ID",
    "Face",
    "Person",
    "Scene",
    "build_scene",
    "person_face",
]

CLUTTER_ID = 1000
PERSON_ID = 2000
DISTRACTOR_ID = 3000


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
    look: Look = field(default_factory=lambda: get_look("default"))
    distractors: tuple[Distractor, ...] = ()
    distractor_faces: dict[int, tuple[Face, ...]] = field(default_factory=dict)  # by index
    person_lut: np.ndarray | None = None  # the colour of the look's light on people
    backgrounds: str | None = None  # the folder of wall and floor photos, None: procedural

    @cached_property
    def camera_profile(self) -> Profile:
        """The profile as the camera behaves in this look (exposure, white balance, noise shifted)."""
        return self.look.camera_profile(self.profile)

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
            "foot": footprint_arrays([f.polygon for f in self.faces]),
        }

    @cached_property
    def frustum(self) -> np.ndarray:
        """The inward unit normals ``(4, 3)`` of the canvas's side planes (camera frame, through C)."""
        return frustum_normals(self.lens)

    @cached_property
    def box_corners(self) -> np.ndarray:
        """The corners ``(B, 8, 3)`` of the landmarks, then of the distractors."""
        boxes = [*self.site.landmarks, *(d.box for d in self.distractors)]
        return np.array([b.corners() for b in boxes]).reshape(-1, 8, 3)

    @cached_property
    def occluders(self) -> Occluders:
        """The walls that hide whole faces (none in a single room)."""
        return site_occluders(self.site)

    @cached_property
    def landmark_sight(self) -> np.ndarray:
        """``(N, N) bool``: which landmarks see which past the walls (floor plane, centre to centre)."""
        pos = self.site.positions()
        return self.site.line_of_sight(pos, pos)

    def visible_faces(self, R: np.ndarray, C: np.ndarray) -> list[Face]:
        """The static faces that face the camera, may intersect the view frustum and no wall hides whole."""
        a = self.face_arrays
        front = ~a["cull"] | (np.einsum("ij,ij->i", a["normal"], C - a["origin"]) > 1e-9)
        pc = (a["centre"] - C) @ R.T
        r = a["radius"]
        ok = front & (pc[:, 2] + r > NEAR)
        for n in self.frustum:
            ok &= pc @ n > -r
        idx = np.flatnonzero(ok)
        if not self.occluders.empty:  # a building: drop what its walls hide entirely
            idx = idx[~hidden(self.occluders, a["foot"][idx], np.asarray(C[:2], dtype=np.float64))]
        return [self.faces[i] for i in idx]

    def is_free(self, points: np.ndarray, margin: float = 0.3, height: float | None = None) -> np.ndarray:
        """Floor points ``(N, 2)`` at least ``margin`` from walls, landmarks and clutter: ``(N,) bool``.

        With ``height`` (metres), landmarks whose vertical extent reaches that height block too,
        wall-mounted ones included (:meth:`Site.is_free` ignores landmarks mounted above 1 m, and
        so does this without ``height``). All boxes are tested at once (a building has many).
        """
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        b = self.floor_blockers
        free = self.site.on_floor(pts)
        if len(b["solid"]):
            free &= ~(wall_distance(pts, b["solid"]) <= b["half"] + margin).any(axis=1)
        free &= segment_distance(pts, self.site.floor) >= margin
        z, clutter = b["z"], b["kind"] == 1
        block = clutter | (z < 1.0)
        if height is not None:
            block |= z <= height + margin
        sel = np.flatnonzero(block)
        if sel.size and free.any():
            px, py = pts[:, 0:1] - b["x"][sel], pts[:, 1:2] - b["y"][sel]
            c, s = b["c"][sel], b["s"][sel]
            # the same arithmetic as Landmark.contains, so that a point on an edge is decided alike
            lx, ly = px * c + py * s, -px * s + py * c
            inside = (np.abs(lx) <= b["hw"][sel] + margin) & (np.abs(ly) <= b["hd"][sel] + margin)
            free &= ~inside.any(axis=1)
        return free

    @cached_property
    def floor_blockers(self) -> dict[str, np.ndarray]:
        """The boxes on the floor (kind 0 landmarks, 1 clutter, 2 distractors) and the walls, as arrays."""
        boxes = [*self.site.landmarks, *self.clutter, *(d.box for d in self.distractors)]
        kinds = [0] * len(self.site.landmarks) + [1] * len(self.clutter) + [2] * len(self.distractors)
        walls = self.site.walls
        pieces = [w.pieces(w.solid_intervals()) for w in walls]
        return {
            "x": np.array([lm.x for lm in boxes], dtype=np.float64),
            "y": np.array([lm.y for lm in boxes], dtype=np.float64),
            "c": np.array([math.cos(lm.yaw) for lm in boxes], dtype=np.float64),
            "s": np.array([math.sin(lm.yaw) for lm in boxes], dtype=np.float64),
            "hw": np.array([lm.width / 2 for lm in boxes], dtype=np.float64),
            "hd": np.array([lm.depth / 2 for lm in boxes], dtype=np.float64),
            "z": np.array([lm.z for lm in boxes], dtype=np.float64),
            "kind": np.array(kinds, dtype=np.int64),
            "solid": np.concatenate([np.zeros((0, 2, 2)), *pieces]),
            "half": np.concatenate(
                [np.zeros(0), *(np.full(len(p), w.thickness / 2) for p, w in zip(pieces, walls))]
            ),
        }

    def with_profile(self, profile: str | Profile) -> Scene:
        return replace(self, profile=get_profile(profile))


def frustum_normals(lens: Lens, slack: float = 0.0) -> np.ndarray:
    """The inward unit normals ``(4, 3)`` of the canvas's side planes, moved out by ``slack`` pixels.

    Each plane passes through the camera centre (camera frame) and one edge of the canvas.
    """
    K, (w, h) = lens.K, lens.size
    planes = (
        (K[0, 0], 0.0, K[0, 2] + slack),
        (-K[0, 0], 0.0, w - K[0, 2] + slack),
        (0.0, K[1, 1], K[1, 2] + slack),
        (0.0, -K[1, 1], h - K[1, 2] + slack),
    )
    return np.array([np.array(p) / np.linalg.norm(p) for p in planes])


def check_floor_size(site: Site) -> None:
    """The floor fits the renderer: at most MAX_FLOOR_SIDE metres a side and MAX_FLOOR_AREA square
    metres (its texture, and path mode's route grid, grow with the area)."""
    x0, y0, x1, y1 = site.bounds
    w, d = x1 - x0, y1 - y0
    if not (w <= MAX_FLOOR_SIDE and d <= MAX_FLOOR_SIDE and w * d <= MAX_FLOOR_AREA):
        raise InputError(
            f"the renderer draws floors up to {MAX_FLOOR_SIDE:g} m a side and {MAX_FLOOR_AREA:g} m2 "
            "(the floor is one texture); split the site or render part of it",
            file=site.source, field="floor", value=f"{w:g} x {d:g} m",
        )


def _place_clutter(site: Site, n: int, seed: int) -> tuple[Landmark, ...]:
    """Static non-landmark boxes against the walls, clear of landmarks and of each other."""
    rng = texels.texture_rng("clutter-place", seed)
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
        if not clear_of_walls(site, box, 0.15):  # a partition may run between its corners
            continue
        if any(o.contains(fp, 0.1).any() or box.contains(o.footprint(), 0.1).any() for o in placed):
            continue
        if any(
            lm.contains(fp, 0.15).any() or box.contains(lm.footprint(), 0.15).any() for lm in site.landmarks
        ):
            continue
        placed.append(box)
    return tuple(placed)


# --- textures: the one place the materials and photos modules are wired in ---------------


def _face_textures(lm: Landmark, site_seed: int, variant: int = 0) -> dict[str, np.ndarray]:
    """The six face textures of ``lm`` (``variant`` > 0: a differently coloured look-alike).

    They depend on the landmark and ``site_seed`` only, never on the look.
    """
    return tx.landmark_face_textures(lm, site_seed, variant)


def load_background_photos(folder: str | Path) -> tuple[np.ndarray, ...]:
    """The wall and floor photos of ``folder`` (``lwb synth --backgrounds``), refused when none is there."""
    return load_backgrounds(Path(folder))


def _room_makers(
    seed: int, photos: tuple[np.ndarray, ...] | None, surfaces: str = "procedural"
) -> tuple[Callable, Callable, Callable]:
    """Texture makers for the floor, the walls and the ceiling: procedural, noise, or from ``photos``."""
    if photos is None and surfaces == "noise":
        return (
            lambda w, d, ppm: tx.noise_texture(w, d, seed, "floor", ppm),
            lambda k, length, h, ppm, keep: tx.noise_texture(length, h, seed, f"wall-{k}", ppm),
            lambda w, d, ppm: tx.noise_texture(w, d, seed, "ceiling", ppm),
        )
    if photos is None:
        return (
            lambda w, d, ppm: tx.floor_texture(w, d, seed, ppm),
            lambda k, length, h, ppm, keep: tx.wall_texture(length, h, seed, k, ppm, keep),
            lambda w, d, ppm: tx.ceiling_texture(w, d, seed, ppm),
        )

    return (
        lambda w, d, ppm: background(photos, w, d, ppm, texels.stable_seed(seed, "floor"), "floor"),
        lambda k, length, h, ppm, keep: background(
            photos, length, h, ppm, texels.stable_seed(seed, "wall", k), "wall"
        ),
        lambda w, d, ppm: tx.ceiling_texture(w, d, seed, ppm),
    )


def _person_lut(site: Site, lights: SceneLights) -> np.ndarray | None:
    """The colour of the light on a person in the middle of the room (brightness is in their texture)."""
    x0, y0, x1, y1 = site.bounds
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 1.0])
    e = np.mean(
        [lights.irradiance(centre, (math.cos(a), math.sin(a), 0.0))[0] for a in np.arange(8) * math.pi / 4], 0
    )
    return tint_lut(e / (0.3 * e[0] + 0.59 * e[1] + 0.11 * e[2]), alpha=True)


def room_seed(site: Site, site_seed: int, look: Look) -> int:
    """The seed of the room's textures, clutter and people: the default look keeps the pre-look room."""
    if look.is_default:
        return texels.stable_seed(site.name, site_seed)
    return texels.stable_seed(site.name, site_seed, "look", look.seed)


def _object_faces(
    site: Site,
    items: tuple[Landmark, ...],
    placed: tuple[Distractor, ...],
    lights: SceneLights,
    site_seed: int,
    seed: int,
) -> tuple[list[Face], dict[int, tuple[Face, ...]], dict[int, tuple[Face, ...]]]:
    """The faces of the landmarks, the clutter and the distractors; the first and last also by ID."""
    faces: list[Face] = []
    landmark_faces: dict[int, tuple[Face, ...]] = {}
    made: dict[tuple, dict[str, np.ndarray]] = {}  # the instances of a class share their textures
    for i, lm in enumerate(site.landmarks):
        key = (lm.class_name, lm.width, lm.depth, lm.height, id(lm.appearance))
        if key not in made:
            made[key] = _face_textures(lm, site_seed)
        landmark_faces[i + 1] = box_faces(lm, made[key], i + 1, lights, lm.class_name)
        faces.extend(landmark_faces[i + 1])
    for j, box in enumerate(items):
        tex = tx.clutter_textures(j, box.width, box.depth, box.height, seed)
        faces.extend(box_faces(box, tex, CLUTTER_ID + j, lights, box.class_name))
    distractor_faces: dict[int, tuple[Face, ...]] = {}
    for j, d in enumerate(placed):
        tex = _face_textures(site.landmarks[d.source], site_seed, d.variant)
        distractor_faces[j] = box_faces(d.box, tex, DISTRACTOR_ID + j, lights, f"distractor{j}")
        faces.extend(distractor_faces[j])
    return faces, landmark_faces, distractor_faces


@dataclass(frozen=True)
class SceneSettings:
    """What :func:`build_scene` builds besides the site, the camera and the profile.

    Parameters
    ----------
    site_seed : int, default=0
        The landmarks' appearance (and, with the look, the rest); independent of the seed of any
        dataset rendered from the scene, so train and test sets show the same site.
    clutter : int, default=3
        Static non-landmark boxes along the walls, 0 to ``MAX_CLUTTER``.
    min_visible : float, default=0.3
        Landmarks with a smaller visible fraction are not annotated, in [0, 1].
    min_size : float, default=4.0
        Landmarks with a smaller box side (pixels) are not annotated, >= 0.
    look : str or Look, default="default"
        A name (see :mod:`.look`): the room's textures, clutter, people, lights, distractor placement
        and the camera's exposure, white balance and noise.
    distractors : float or None, default=None
        Expected look-alikes per landmark, 0 to ``MAX_DISTRACTORS``; None: the profile's.
    backgrounds : str or Path or None, default=None
        A folder of photos for the walls and floor instead of procedural ones.
    """

    site_seed: int = 0
    clutter: int = 3
    min_visible: float = 0.3
    min_size: float = 4.0
    look: str | Look = "default"
    distractors: float | None = None
    backgrounds: str | Path | None = None

    def __post_init__(self) -> None:
        # ConfigError (a ValueError): `lwb synth --min-visible 2` gets a one-line error, not a traceback
        require(0 <= self.min_visible <= 1, "min_visible", "lie in [0, 1]", self.min_visible)
        require(isinstance(self.clutter, int) and 0 <= self.clutter <= MAX_CLUTTER, "clutter",
                f"be an integer in [0, {MAX_CLUTTER}]", self.clutter)
        require(self.min_size >= 0, "min_size", "be >= 0", self.min_size)


def build_scene(
    site: Site,
    camera: Camera,
    profile: str | Profile = "robot",
    settings: SceneSettings | None = None,
) -> Scene:
    """Textures, faces and the lens for ``site`` seen by ``camera`` (a fraction of a second).

    ``settings`` (:class:`SceneSettings`; None: the defaults) pick the appearance, the clutter, the
    look and the distractors, and decide which landmarks are annotated.
    """
    s = SceneSettings() if settings is None else settings
    site_seed, clutter, min_visible, min_size = s.site_seed, s.clutter, s.min_visible, s.min_size
    look, distractors, backgrounds = s.look, s.distractors, s.backgrounds
    prof = get_profile(profile)
    rate = prof.distractors if distractors is None else distractors
    look = get_look(look, site_seed)
    if distractors is None:  # a randomized look scales the profile's rate; an explicit rate stays
        rate = min(MAX_DISTRACTORS, rate * look.distractor_scale)
    require(
        math.isfinite(rate) and 0 <= rate <= MAX_DISTRACTORS,
        "distractors",
        f"lie in [0, {MAX_DISTRACTORS:g}]",
        rate,
    )
    check_mount_height(camera, site, rendering=True)  # above the ceiling every view is its back
    check_floor_size(site)
    photos = None if backgrounds is None else load_background_photos(backgrounds)
    seed = room_seed(site, site_seed, look)
    lights = place_lights(look, site, site_seed)
    items = _place_clutter(site, min(MAX_CLUTTER, round(clutter * look.clutter_scale)), seed)
    placed = place_distractors(site, items, rate, look_rng(look, "distractors", site.name, site_seed))
    faces, landmark_faces, distractor_faces = _object_faces(site, items, placed, lights, site_seed, seed)
    floor_tex, wall_tex, ceiling_tex = _room_makers(seed, photos, look.surfaces)
    boxes = [*site.landmarks, *items, *(d.box for d in placed)]
    faces += floor_faces(site, floor_tex, lights, boxes)
    hanging = [*site.landmarks, *(d.box for d in placed)]
    faces += wall_faces(site, wall_tex, lights, hanging)
    faces += interior_wall_faces(site, wall_tex, lights, hanging)
    faces += ceiling_faces(site, ceiling_tex, lights)
    return Scene(
        site,
        camera,
        prof,
        make_lens(camera),
        tuple(faces),
        items,
        tuple(texels.pyramid(t) for t in tx.person_bank(seed)),
        site_seed,
        float(min_visible),
        float(min_size),
        landmark_faces,
        look=look,
        distractors=placed,
        distractor_faces=distractor_faces,
        person_lut=_person_lut(site, lights),
        backgrounds=None if backgrounds is None else str(backgrounds),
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
    return Face(o, u, v, poly, pyr, PERSON_ID + index, True, False, f"person{index}", scene.person_lut)
