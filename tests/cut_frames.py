"""Truth frames with boxes cut by the image border: what the association and the planning tests feed."""

from __future__ import annotations

import numpy as np

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose
from workbench.core.site import Site
from workbench.localize.association.hypotheses import corner_pixels
from workbench.localize.ranging.pinhole import front_normal
from workbench.localize.ranging.projective import project_box, whole_boxes


def clipped_hull(u: np.ndarray, v: np.ndarray, border: float, keep_right: bool) -> np.ndarray:
    """The convex hull of pixels ``(u, v)`` cut by the vertical line ``u = border`` (Sutherland-Hodgman),
    keeping the side right of it (``keep_right``) or left: ``(N, 2)`` vertices."""
    from scipy.spatial import ConvexHull

    pts = np.column_stack([u, v])
    poly = pts[ConvexHull(pts).vertices]
    inside = (poly[:, 0] >= border) if keep_right else (poly[:, 0] <= border)
    out = []
    for k in range(len(poly)):
        a, b, ia, ib = poly[k - 1], poly[k], inside[k - 1], inside[k]
        if ia != ib:
            t = (border - a[0]) / (b[0] - a[0])
            out.append(a + t * (b - a))
        if ib:
            out.append(b)
    return np.array(out).reshape(-1, 2)


def frames_with_cuts(site: Site, camera: Camera, pose: Pose) -> tuple[list, list]:
    """The frame's whole boxes and the boxes cut at the left or right border only (their visible part:
    the projected hull clipped to the image), each with its landmark."""
    width, height = camera.image_size
    whole = whole_boxes(site, camera, pose)
    cut = []
    p = np.array([pose.x, pose.y])
    seen = site.line_of_sight(p[None], site.positions())[0]
    for lm, visible in zip(site.landmarks, seen):
        box = project_box(lm, camera, pose)
        if not visible or box is None or any(lm is w for w, _ in whole):
            continue
        if lm.mount == "wall" and front_normal(lm) @ (p - lm.position) <= 0:  # seen from behind
            continue
        planes = np.ascontiguousarray(np.asarray(lm.corners(), float)[None].transpose(2, 1, 0))
        u, v, behind = corner_pixels(camera, planes, p[None], np.array([pose.theta]))
        left, right = u[:, 0].min() < 0, u[:, 0].max() > width  # project_box clips to the image
        if behind[0] or box.y1 < 2 or box.y2 > height - 2 or left == right:
            continue
        hull = clipped_hull(u[:, 0], v[:, 0], 0.0 if left else float(width), keep_right=left)
        if len(hull) < 3 or np.ptp(hull[:, 0]) < 20 or np.ptp(hull[:, 1]) < 8:
            continue
        lo, hi = hull.min(0), hull.max(0)
        cut.append((lm, Box(max(lo[0], 0.0), lo[1], min(hi[0], float(width)), hi[1])))
    return whole, cut
