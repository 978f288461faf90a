"""Truth frames with boxes cut by the image border: what the association and the planning tests feed.

The part of a landmark in view is computed independently of the code under test: the convex hull of its
projected corners (scipy) clipped to the image by Sutherland-Hodgman.
"""

from __future__ import annotations

import numpy as np

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose
from workbench.core.site import Site
from workbench.localize.association.projection import corner_pixels
from workbench.localize.ranging.pinhole import front_normal
from workbench.localize.ranging.projective import whole_boxes


def clip(poly: np.ndarray, axis: int, bound: float, keep_above: bool) -> np.ndarray:
    """Polygon ``(N, 2)`` cut by the line ``coordinate[axis] = bound``, keeping the side above it
    (``keep_above``) or below (Sutherland-Hodgman)."""
    inside = (poly[:, axis] >= bound) if keep_above else (poly[:, axis] <= bound)
    out = []
    for k in range(len(poly)):
        a, b, ia, ib = poly[k - 1], poly[k], inside[k - 1], inside[k]
        if ia != ib:
            t = (bound - a[axis]) / (b[axis] - a[axis])
            out.append(a + t * (b - a))
        if ib:
            out.append(b)
    return np.array(out).reshape(-1, 2)


def part_in_view(u: np.ndarray, v: np.ndarray, width: float, height: float) -> np.ndarray:
    """The hull of pixels ``(u, v)`` clipped to ``[0, width] x [0, height]``: ``(N, 2)`` vertices."""
    from scipy.spatial import ConvexHull

    pts = np.column_stack([u, v])
    poly = pts[ConvexHull(pts).vertices]
    for axis, bound, above in ((0, 0.0, True), (0, width, False), (1, 0.0, True), (1, height, False)):
        if len(poly):
            poly = clip(poly, axis, bound, above)
    return poly


def frames_with_cuts(
    site: Site, camera: Camera, pose: Pose, *, sides_only: bool = False
) -> tuple[list, list]:
    """The frame's whole boxes and its cut ones, each with its landmark: a cut box is the box of the
    landmark's part in view, cut at one or two borders (not at both sides, nor above and below; with
    ``sides_only``, at the left or the right alone)."""
    width, height = camera.image_size
    whole = whole_boxes(site, camera, pose)
    cut = []
    p = np.array([pose.x, pose.y])
    seen = site.line_of_sight(p[None], site.positions())[0]
    for lm, visible in zip(site.landmarks, seen):
        if not visible or any(lm is w for w, _ in whole):
            continue
        if lm.mount == "wall" and front_normal(lm) @ (p - lm.position) <= 0:  # seen from behind
            continue
        planes = np.ascontiguousarray(np.asarray(lm.corners(), float)[None].transpose(2, 1, 0))
        u, v, behind = corner_pixels(camera, planes, p[None], np.array([pose.theta]))
        if behind[0]:
            continue
        u, v = u[:, 0], v[:, 0]
        left, right, top, bottom = u.min() < 0, u.max() > width, v.min() < 0, v.max() > height
        if (left and right) or (top and bottom) or not (left or right or top or bottom):
            continue
        if sides_only and (top or bottom):
            continue
        hull = part_in_view(u, v, width, height)
        if len(hull) < 3 or np.ptp(hull[:, 0]) < 20 or np.ptp(hull[:, 1]) < 8:
            continue
        lo, hi = hull.min(0), hull.max(0)
        cut.append((lm, Box(lo[0], lo[1], hi[0], hi[1])))
    return whole, cut
