"""Geometry for the renderer: the lens (an undistorted canvas and its distortion maps), clipping and polygons.

The renderer draws every surface on an *undistorted canvas*: a pinhole image with the camera's own
``fx, fy`` that covers at least the field of view of the real, distorted image (a few pixels more
with barrel distortion, a little less with pincushion). One remap, computed once per camera, turns
the canvas into the distorted image, and the same map (nearest-neighbour) turns the canvas's ID
buffer into the distorted ID buffer the boxes are read from, so pixels and boxes share one geometry.

Canvas coordinates follow OpenCV (pixel centres on integers); continuous workbench coordinates are
OpenCV's + 0.5 (see :mod:`workbench.core.camera`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from workbench.core.camera import Camera

NEAR = 0.02  # metres: the near clipping plane


@dataclass(frozen=True)
class Lens:
    """A camera's undistorted canvas and its maps to the distorted image (see the module docstring)."""

    camera: Camera
    K: np.ndarray  # (3, 3) canvas intrinsics (OpenCV pixel convention)
    size: tuple[int, int]  # canvas width, height
    map_linear: tuple[np.ndarray, np.ndarray] | None  # fixed-point maps for the colour image
    map_nearest: tuple[np.ndarray, np.ndarray] | None  # rounded maps for the ID buffer
    clip_extent: float  # |x|, |y| bound in normalised coordinates where the distortion model is monotonic

    @property
    def distorted(self) -> bool:
        return self.map_linear is not None


def _fold_radius(camera: Camera) -> float:
    """The undistorted radius beyond which the radial polynomial stops growing (folds back)."""
    k1, k2, _, _, k3 = camera.distortion
    r = np.linspace(0.0, 5.0, 5001)
    rd = r * (1 + k1 * r**2 + k2 * r**4 + k3 * r**6)
    bad = np.nonzero(np.diff(rd) <= 0)[0]
    return float(r[bad[0]]) if bad.size else 5.0


def make_lens(camera: Camera) -> Lens:
    """The canvas and remap maps of ``camera`` (computed once; a scene keeps its lens)."""
    w, h = camera.width, camera.height
    if not camera.has_distortion:
        return Lens(camera, camera.K.copy(), (w, h), None, None, 10.0)
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    norm = cv2.undistortPoints(pts, camera.K, camera.dist_coeffs, criteria=criteria).reshape(h, w, 2)
    cu = camera.fx * norm[..., 0] + camera.cx
    cv = camera.fy * norm[..., 1] + camera.cy
    ox = math.ceil(max(0.0, -cu.min())) + 2
    oy = math.ceil(max(0.0, -cv.min())) + 2
    cw = math.ceil(cu.max()) + ox + 3
    ch = math.ceil(cv.max()) + oy + 3
    K = camera.K.copy()
    K[0, 2] += ox
    K[1, 2] += oy
    mx, my = (cu + ox).astype(np.float32), (cv + oy).astype(np.float32)
    linear = cv2.convertMaps(mx, my, cv2.CV_16SC2)
    nearest = cv2.convertMaps(mx, my, cv2.CV_16SC2, nninterpolation=True)
    extent = min(0.9 * _fold_radius(camera) / math.sqrt(2), 3.0)
    return Lens(camera, K, (cw, ch), linear, nearest, extent)


# --- polygons ----------------------------------------------------------------------------


def clip_near(points_cam: np.ndarray, near: float = NEAR) -> np.ndarray:
    """Clip a planar polygon ``(N, 3)`` in the camera frame to ``Z >= near`` (Sutherland-Hodgman)."""
    z = points_cam[:, 2]
    if (z >= near).all():
        return points_cam
    out = []
    n = len(points_cam)
    for i in range(n):
        a, b = points_cam[i], points_cam[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 3)


def clip_rect(poly: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """Clip a 2D polygon ``(N, 2)`` to an axis-aligned rectangle (correct area for any simple polygon)."""
    out = np.asarray(poly, dtype=np.float64)
    for axis, bound, keep_above in ((0, x0, True), (0, x1, False), (1, y0, True), (1, y1, False)):
        if len(out) == 0:
            break
        c = out[:, axis] - bound if keep_above else bound - out[:, axis]
        keep = c >= 0
        if keep.all():
            continue
        nxt, cn = np.roll(out, -1, axis=0), np.roll(c, -1)
        cross = keep != (cn >= 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(cross, c / (c - cn), 0.0)
        inter = out + t[:, None] * (nxt - out)
        # Sutherland-Hodgman, vectorised: each vertex, if kept, then the edge's crossing, if any
        out = np.stack([out, inter], axis=1).reshape(-1, 2)[np.stack([keep, cross], axis=1).reshape(-1)]
    return out


def polygon_area(poly: np.ndarray) -> float:
    """Unsigned shoelace area of a 2D polygon ``(N, 2)``."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) / 2)


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain: the hull ``(M, 2)`` counter-clockwise (in x-right, y-up terms)."""
    pts = np.unique(np.round(np.asarray(points, dtype=np.float64), 12), axis=0)
    if len(pts) < 3:
        return pts

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[np.ndarray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[np.ndarray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def densify(poly: np.ndarray, step: float) -> np.ndarray:
    """Insert points along each edge of a closed polygon so no edge is longer than ``step``."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        k = max(1, math.ceil(np.hypot(*(b - a)) / step))
        t = np.arange(k)[:, None] / k
        out.append(a + t * (b - a))
    return np.vstack(out)


def convex_mask(poly: np.ndarray, x0: int, y0: int, w: int, h: int) -> np.ndarray:
    """Exact centre-sampled mask ``(h, w) uint8`` (0/1) of a convex polygon in canvas (OpenCV) coordinates.

    A pixel belongs to the polygon when its centre does (edges included), unlike
    ``cv2.fillConvexPoly``, which also takes pixels up to half a pixel outside; box heights must not
    carry that bias into ranging. Each row's span comes from the edges' half-planes.
    """
    x, y = poly[:, 0], poly[:, 1]
    sign = 1.0 if (np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) >= 0 else -1.0
    ex = (np.roll(x, -1) - x) * sign
    ey = (np.roll(y, -1) - y) * sign
    v = np.arange(y0, y0 + h, dtype=np.float64)[:, None]
    # inside: ex * (v - y) - ey * (u - x) >= 0 for every edge, i.e. ey * u <= ex * (v - y) + ey * x
    rhs = ex[None, :] * (v - y[None, :]) + (ey * x)[None, :] + 1e-7 * (np.abs(ex) + np.abs(ey))[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = rhs / ey[None, :]
    lo = np.max(np.where(ey[None, :] < 0, bound, -np.inf), axis=1)
    hi = np.min(np.where(ey[None, :] > 0, bound, np.inf), axis=1)
    flat_ok = np.all(np.where(ey[None, :] == 0, rhs >= 0, True), axis=1)
    hi = np.where(flat_ok, hi, -np.inf)
    lo_i = np.clip(np.ceil(lo - x0), 0, w).astype(np.int64)  # first column whose centre is >= lo
    hi_i = np.clip(np.floor(hi - x0) + 1, 0, w).astype(np.int64)  # one past the last column <= hi
    cols = np.arange(w)[None, :]
    return ((cols >= lo_i[:, None]) & (cols < hi_i[:, None])).view(np.uint8)


def segment_distance(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distance from each point ``(N, 2)`` to the nearest edge of a closed polygon ``(V, 2)``."""
    p = np.atleast_2d(points)[:, None, :]
    a = polygon[None, :, :]
    ab = np.roll(polygon, -1, axis=0)[None, :, :] - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab**2).sum(-1), 1e-300), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1).min(axis=1)


def wrap_angle(a: float) -> float:
    """An angle in radians, wrapped to ``(-pi, pi]``."""
    return math.atan2(math.sin(a), math.cos(a))
