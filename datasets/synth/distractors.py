"""Look-alike distractors: objects of a landmark's shape and material family that are not in the map.

A real ward has a second fridge, another cabinet, a second clock: a detector must not call them the
mapped landmark, and a localiser must not range to them. A distractor copies its landmark's size
(and, on a wall, its mounting height), takes a differently coloured variant of its textures, and
stands where nothing else does: on free floor (floor-standing classes, against a wall or free in
the room) or on an outer wall (wall-mounted classes), never in an interior wall or a doorway, always
more than :data:`MIN_SEPARATION` from the landmark it imitates. Distractors are never annotated as
landmarks (they are hard negatives); the ground truth lists them separately.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from workbench.core.site import Landmark, Site

from .building import clear_of_walls

MIN_SEPARATION = 1.5  # metres from the landmark imitated (centre to centre, on the floor plane)
WALL_GAP = 0.01  # metres between a wall and the back of a distractor against it
CLEARANCE = 0.15  # metres kept from every other object
TRIES = 60  # placement attempts per distractor; a crowded room places fewer (the manifest counts them)


@dataclass(frozen=True)
class Distractor:
    """A look-alike of landmark ``source`` (0-based, site order): ``box`` is its geometry and class.

    ``variant`` (>= 1, drawn with the placement) picks its colouring among the landmark's look-alikes.
    """

    box: Landmark
    source: int
    variant: int


def _outline(lm: Landmark) -> np.ndarray:
    """Points on the footprint's boundary and its centre: enough to see two boxes overlap."""
    fp = lm.footprint()
    t = np.linspace(0, 1, 5, endpoint=False)[:, None]
    edges = [fp[k] + t * (fp[(k + 1) % 4] - fp[k]) for k in range(4)]
    return np.vstack([*edges, lm.position[None]])


def overlaps(a: Landmark, b: Landmark, margin: float) -> bool:
    """Whether two upright boxes come closer than ``margin`` (their heights overlap and footprints do)."""
    if a.z >= b.z + b.height + margin or b.z >= a.z + a.height + margin:
        return False
    return bool(a.contains(_outline(b), margin).any() or b.contains(_outline(a), margin).any())


def _on_wall(site: Site, lm: Landmark, rng: np.random.Generator, z: float) -> Landmark | None:
    """``lm``'s shape with its back against a random wall, its front facing the room."""
    floor = site.floor
    k = int(rng.integers(len(floor)))
    a, b = floor[k], floor[(k + 1) % len(floor)]
    length = float(np.hypot(*(b - a)))
    if length < lm.width + 0.2:
        return None
    t = rng.uniform(lm.width / 2 + 0.1, length - lm.width / 2 - 0.1) / length
    d = (b - a) / length
    inward = np.array([-d[1], d[0]])
    p = a + t * (b - a) + inward * (lm.depth / 2 + WALL_GAP)
    # the front normal (sin yaw, -cos yaw) must point into the room
    yaw = math.atan2(-d[1], -d[0])
    return replace(lm, x=float(p[0]), y=float(p[1]), z=z, yaw=yaw, center_offsets=None, appearance=None)


def _in_room(site: Site, lm: Landmark, rng: np.random.Generator) -> Landmark:
    """``lm``'s shape on a random floor point, square to the room give or take a little."""
    x0, y0, x1, y1 = site.bounds
    yaw = float(rng.integers(4)) * math.pi / 2 + float(rng.normal(0, 0.2))
    x, y = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
    return replace(lm, x=x, y=y, z=0.0, yaw=yaw, center_offsets=None, appearance=None)


def _fits(site: Site, box: Landmark, source: Landmark, others: list[Landmark]) -> bool:
    if not site.on_floor(_outline(box)).all():
        return False
    if math.hypot(box.x - source.x, box.y - source.y) <= MIN_SEPARATION:
        return False
    if not clear_of_walls(site, box, CLEARANCE):  # nor in a wall or a doorway of a building
        return False
    return not any(overlaps(box, o, CLEARANCE) for o in others)


def place_distractors(
    site: Site, clutter: tuple[Landmark, ...], rate: float, rng: np.random.Generator
) -> tuple[Distractor, ...]:
    """About ``rate`` distractors per landmark, clear of the landmarks, ``clutter`` and each other.

    Each landmark gets ``floor(rate)`` look-alikes plus one more with probability ``rate % 1``, so
    the expected count is exact; one that finds no free spot in :data:`TRIES` attempts is dropped.
    """
    placed: list[Distractor] = []
    others = [*site.landmarks, *clutter]
    for i, lm in enumerate(site.landmarks):
        wanted = int(rate) + int(rng.random() < rate - int(rate))
        for _ in range(wanted):
            variant = int(rng.integers(1, 1 << 31))  # each look has its own look-alikes
            for _ in range(TRIES):
                if lm.mount == "wall":
                    box = _on_wall(site, lm, rng, lm.z)
                elif rng.random() < 0.6:  # furniture stands mostly against a wall
                    box = _on_wall(site, lm, rng, 0.0)
                else:
                    box = _in_room(site, lm, rng)
                if box is not None and _fits(site, box, lm, others + [d.box for d in placed]):
                    placed.append(Distractor(box, i, variant))
                    break
    return tuple(placed)
