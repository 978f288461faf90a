"""Landmarks projected into the image from many poses at once: boxes, corner pixels, the part in view.

Vectorised over ``K`` landmarks, each from its own pose (numpy, no torch); the association search's hot
loop. Corners come coordinate-major, ``(3, 8, K)`` (:attr:`~.hypotheses.Rows.corners`).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from workbench.core.camera import Camera

CHUNK = 512  # landmarks projected at once (see project_planes)
NEAR_Z = 1e-6  # metres: a corner nearer the camera's plane than this is behind it
#: The corner pairs whose segments cross a border line inside a landmark's projected hull (its edges
#: among them)
_PAIRS = np.array([(a, b) for a in range(8) for b in range(a + 1, 8)]).T


def project_planes(
    camera: Camera, planes: np.ndarray, P: np.ndarray, TH: np.ndarray
) -> tuple[np.ndarray, ...]:
    """:func:`~.hypotheses.project_rows` of corners given coordinate-major, ``(3, 8, K)``: the
    search's hot loop, written out on contiguous ``(8, K)`` arrays, where numpy's reductions over a short
    last axis and ``x**3`` would cost more than the rest (the tests hold it to ``project_box``), and in
    chunks of :data:`CHUNK` landmarks, whose temporaries stay in the cache and on the heap (a few
    thousand at once made the allocator hand pages back and fault them in again, twice the time)."""
    if len(TH) <= CHUNK:
        return _project_chunk(camera, planes, P, TH)
    parts = [
        _project_chunk(camera, planes[:, :, k : k + CHUNK], P[k : k + CHUNK], TH[k : k + CHUNK])
        for k in range(0, len(TH), CHUNK)
    ]
    return tuple(np.concatenate([p[k] for p in parts]) for k in range(3))


def _project_chunk(
    camera: Camera, planes: np.ndarray, P: np.ndarray, TH: np.ndarray
) -> tuple[np.ndarray, ...]:
    """One chunk of :func:`project_planes`."""
    u, v, behind = corner_pixels(camera, planes, P, TH)
    h = v.max(0) - v.min(0)
    lo, hi = u.min(0), u.max(0)
    return tuple(np.where(behind, np.nan, a) for a in (h, (hi + lo) / 2, hi - lo))


def corner_pixels(
    camera: Camera, planes: np.ndarray, P: np.ndarray, TH: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pixels ``u, v (8, K)`` of corners given coordinate-major ``(3, 8, K)``, each landmark from its
    own pose, and whether any corner is behind the camera ``(K,)``."""
    x, y, z = camera_points(camera, planes, P, TH)
    behind = (z <= NEAR_Z).any(0)
    depth = np.where(z > NEAR_Z, z, 1.0)
    u, v = pixels(camera, x / depth, y / depth)
    return u, v, behind


def camera_points(
    camera: Camera, planes: np.ndarray, P: np.ndarray, TH: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points given coordinate-major ``(3, N, K)`` in the camera frame of each pose: right, down and
    forward (metres), each ``(N, K)``; :meth:`Camera.world_to_camera`'s axes, pitch included."""
    ct, st = np.cos(TH), np.sin(TH)
    cp, sp = math.cos(camera.pitch), math.sin(camera.pitch)
    # rows of world_to_camera: right (st, -ct, 0), down = forward x right (sp ct, sp st, -cp), forward
    dx, dy, dz = planes[0] - P[:, 0], planes[1] - P[:, 1], planes[2] - camera.mount_height
    along = ct * dx + st * dy
    return st * dx - ct * dy, sp * along - cp * dz, cp * along + sp * dz


def pixels(camera: Camera, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised image coordinates -> pixels ``u, v``: :meth:`Camera.project`'s model, term for term."""
    if camera.has_distortion:
        k1, k2, p1, p2, k3 = camera.distortion
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * (r2 * r2) + k3 * (r2 * r2 * r2)
        x, y = (
            x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y,
        )
    return camera.fx * x + camera.cx + 0.5, camera.fy * y + camera.cy + 0.5


def visible_centre(u: np.ndarray, w: np.ndarray, u_hat: np.ndarray, w_hat: np.ndarray) -> np.ndarray:
    """The centre column a box of width ``w`` should have where the instance projects to ``u_hat`` wide
    ``w_hat``: the projection's own centre, or, for a box narrower than the projection (the rest hidden
    by a person, another landmark, a door jamb), the nearest centre that keeps the box inside it. A
    hidden part moves the box's centre by up to half of it; read as the bearing's error it pulled the
    pose and pushed the other boxes out of their gates. A box as wide as its projection gets the
    projection's centre, as before."""
    room = np.maximum(w_hat - w, 0.0) / 2
    return np.clip(u, u_hat - room, u_hat + room)


def visible_boxes(
    camera: Camera, planes: np.ndarray, P: np.ndarray, TH: np.ndarray, image_size: tuple[int, int]
) -> np.ndarray:
    """``(K, 4)`` xyxy: the box of each landmark's part in view, NaN where nothing is in view.

    The landmark (a box, convex) is cut by the plane just in front of the camera (:data:`NEAR_Z`): its
    corners in front and the crossings of the segments between every two corners with that plane (a
    bed beside the camera has corners behind it). Their projections span a convex polygon, cut to the
    image ``[0, W] x [0, H]``; its extremes are projected points inside the image or crossings of the
    segments between every two of them with the image's border lines (the polygon's edges are among
    those segments, and an image corner inside it is reached along both border lines). A camera with
    distortion gets no crossings with the near plane (its model does not hold there): a landmark with a
    corner behind it is not in view."""
    x, y, z = camera_points(camera, planes, P, TH)
    out = np.full((len(TH), 4), np.nan)
    front = (z > NEAR_Z).all(0)
    if front.any():  # the usual case: every corner in front, eight points
        u, v = pixels(camera, x[:, front] / z[:, front], y[:, front] / z[:, front])
        out[front] = _clipped_extent(u, v, image_size)
    straddle = ~front & (z > NEAR_Z).any(0) & (not camera.has_distortion)
    if straddle.any():
        out[straddle] = _near_clipped(camera, x[:, straddle], y[:, straddle], z[:, straddle], image_size)
    return out


def _near_clipped(
    camera: Camera, x: np.ndarray, y: np.ndarray, z: np.ndarray, image_size: tuple[int, int]
) -> np.ndarray:
    """:func:`visible_boxes` of landmarks with corners on both sides of the near plane."""
    a, b = _PAIRS
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (NEAR_Z - z[a]) / (z[b] - z[a])
        crosses = (t > 0) & (t < 1)
        X = np.concatenate([x, np.where(crosses, x[a] + t * (x[b] - x[a]), np.nan)])
        Y = np.concatenate([y, np.where(crosses, y[a] + t * (y[b] - y[a]), np.nan)])
        Z = np.concatenate([np.where(z >= NEAR_Z, z, np.nan), np.where(crosses, NEAR_Z, np.nan)])
        u, v = pixels(camera, X / Z, Y / Z)
    return _clipped_extent(u, v, image_size)


def _clipped_extent(u: np.ndarray, v: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """``(K, 4)``: the box of the convex hull of pixels ``u, v (N, K)`` (NaN: no point) cut to the image."""
    W, H = image_size
    n = len(u)
    a, b = np.triu_indices(n, 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        inside = (u >= 0) & (u <= W) & (v >= 0) & (v <= H)
        us, vs = [np.where(inside, u, np.nan)], [np.where(inside, v, np.nan)]
        ua, ub, va, vb = u[a], u[b], v[a], v[b]
        for line, horizontal in ((0.0, False), (float(W), False), (0.0, True), (float(H), True)):
            p, q, op, oq, hi = (va, vb, ua, ub, W) if horizontal else (ua, ub, va, vb, H)
            t = (line - p) / (q - p)
            other = op + t * (oq - op)
            ok = (t >= 0) & (t <= 1) & (other >= 0) & (other <= hi)
            at, along = np.where(ok, line, np.nan), np.where(ok, other, np.nan)
            us.append(along if horizontal else at)
            vs.append(at if horizontal else along)
    U, V = np.concatenate(us), np.concatenate(vs)
    with warnings.catch_warnings():  # an all-NaN column (nothing in view) is NaN, not a warning
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.column_stack([np.nanmin(U, 0), np.nanmin(V, 0), np.nanmax(U, 0), np.nanmax(V, 0)])
