"""Occlusion culling in the floor plane: skip the faces that a building's walls hide from the camera.

A wall at least as tall as the room hides, in 3D, every point whose floor-plane sight line from the
camera crosses its centre line (the ray crosses the wall's plane between the camera's height and
the point's, both inside ``0..wall_height``, so it enters the slab through a drawn face first). A
face is culled when *every* point of its floor-plane footprint lies beyond the first such wall
along its own sight line: the footprint's nearest distance to the camera exceeds the farthest
first-hit distance ``D(theta)`` over the wedge of directions it spans. ``D`` is the lower envelope
of the walls' ray distances; between the *critical directions* (towards the walls' end points and
their crossings) one wall is nearest and its distance is quasi-convex in the angle, so the maximum
over a wedge is reached at the wedge's edges or at a critical direction inside it; both are
evaluated exactly (the critical ones on either side). The test is conservative: a culled face would
have lost every depth test, so the image and the ID buffer are those of drawing everything.

Lower walls, lintels and the floor's own edges are not used (nothing lies outside the floor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.core.site import Site
from workbench.core.walls import solid_segments

SAFETY = 1e-3  # metres: a face must lie this much beyond the walls to be culled
_EPS = 1e-7  # radians either side of a critical direction
_INSIDE = 1e-9  # a sight line through a wall piece's very end passes (joints do not block: conservative)


@dataclass(frozen=True, eq=False)
class Occluders:
    """The culling walls of a site: centre-line pieces and the points whose directions are critical."""

    segments: np.ndarray  # (M, 2, 2)
    corners: np.ndarray  # (P, 2): the pieces' end points and their crossings

    @property
    def empty(self) -> bool:
        return not len(self.segments)


def site_occluders(site: Site) -> Occluders:
    """The solid pieces of the walls that reach the ceiling, with their critical points."""
    tall = [w for w in site.walls if w.height is None or w.height >= site.wall_height - 1e-9]
    seg = solid_segments(tall)
    if not len(seg):
        return Occluders(seg, np.zeros((0, 2)))
    a, r = seg[:, None, 0], seg[:, None, 1] - seg[:, None, 0]
    b, s = seg[None, :, 0], seg[None, :, 1] - seg[None, :, 0]
    denom = _cross(r, s)
    with np.errstate(divide="ignore", invalid="ignore"):
        t, u = _cross(b - a, s) / denom, _cross(b - a, r) / denom
        hit = (np.abs(denom) > 1e-12) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
        crossings = (a + t[..., None] * r)[hit]
    return Occluders(seg, np.concatenate([seg.reshape(-1, 2), crossings.reshape(-1, 2)]))


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def first_hit(origin: np.ndarray, angles: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance ``(N,)`` from ``origin`` along each direction to the first piece it crosses (inf: none)."""
    r = np.stack([np.cos(angles), np.sin(angles)], axis=-1)[:, None, :]  # (N, 1, 2)
    a = segments[None, :, 0] - origin
    s = segments[None, :, 1] - segments[None, :, 0]
    denom = _cross(r, s)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _cross(a, s) / denom
        u = _cross(a, r) / denom
    ok = (np.abs(denom) > 1e-15) & (t > 0) & (u > _INSIDE) & (u < 1 - _INSIDE)
    return np.where(ok, t, np.inf).min(axis=1)


def footprint_arrays(polygons: list[np.ndarray]) -> np.ndarray:
    """The faces' floor-plane outlines ``(F, K, 2)``, each padded by repeating its last vertex."""
    k = max(len(p) for p in polygons)
    out = np.empty((len(polygons), k, 2))
    for i, p in enumerate(polygons):
        out[i, : len(p)] = p[:, :2]
        out[i, len(p) :] = p[-1, :2]
    return out


def _nearest(foot: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance ``(F,)`` from ``c`` to each outline's edges (closed)."""
    a, b = foot, np.roll(foot, -1, axis=1)
    ab, ac = b - a, c - a
    t = np.clip((ab * ac).sum(-1) / np.maximum((ab**2).sum(-1), 1e-300), 0.0, 1.0)
    return np.hypot(*(ac - t[..., None] * ab).transpose(2, 0, 1)).min(axis=1)


def hidden(occ: Occluders, foot: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Which outlines ``(F, K, 2)`` the walls hide entirely from the floor point ``c``: ``(F,) bool``."""
    if occ.empty or not len(foot):
        return np.zeros(len(foot), dtype=bool)
    rel = foot - c
    ref = np.arctan2(*rel.mean(axis=1)[:, ::-1].T)  # the direction of each outline's vertex mean
    ang = np.angle(np.exp(1j * (np.arctan2(rel[..., 1], rel[..., 0]) - ref[:, None])))
    lo, hi = ang.min(axis=1), ang.max(axis=1)
    dmin = _nearest(foot, c)
    # an outline around the camera or spanning half the view cannot be hidden this way
    candidate = (hi - lo < np.pi - 1e-6) & (dmin > SAFETY)
    idx = np.flatnonzero(candidate)
    if not idx.size:
        return candidate
    edges = first_hit(c, np.concatenate([ref[idx] + lo[idx], ref[idx] + hi[idx]]), occ.segments)
    far = np.maximum(edges[: idx.size], edges[idx.size :])
    crit = np.arctan2(occ.corners[:, 1] - c[1], occ.corners[:, 0] - c[0])
    d_crit = np.maximum(first_hit(c, crit - _EPS, occ.segments), first_hit(c, crit + _EPS, occ.segments))
    rel_c = np.angle(np.exp(1j * (crit[None, :] - ref[idx, None])))
    inside = (rel_c >= lo[idx, None]) & (rel_c <= hi[idx, None])
    far = np.maximum(far, np.where(inside, d_crit[None, :], 0.0).max(axis=1, initial=0.0))
    out = np.zeros(len(foot), dtype=bool)
    out[idx] = dmin[idx] > far + SAFETY
    return out
