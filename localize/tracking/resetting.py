"""Sensor resetting from single boxes (Lenser and Veloso, 2000): candidate poses that one box allows.

A box of a known 3D landmark gives its range (the box height against the instance's real height), its
bearing (the box centre) and, for a footprint that is not square, the angle it is seen at (the box
width). Per instance of the box's class, poses on rings around it at the range (several radii: the
nearest face is not the centre, and a box cut by the image border above or below gives only an upper
bound on the range), each facing the instance off by the bearing, are scored by the filter's own box
likelihood on the whole frame (:class:`~.measurement.BoxLikelihood`: the box's width and its edges in
view, the other boxes, the landmarks expected but missed, the line of sight) and on the free floor; the
best few are the candidates. So one box seeds a few poses instead of a ring, and a box cut by the border
seeds too, through its edges in view.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.core.camera import Camera

from .measurement import NEAREST, BoxLikelihood, FrameMeasurement

RING_STEPS = 90  # candidate directions around each instance (4 degrees; refined locally)
RADII = (0.75, 0.85, 0.95, 1.05, 1.2)  # ranges tried, relative to the box's (faces, tops seen from above)
CUT_RADII = (0.3, 0.5, 0.7, 0.85, 1.0)  # ... when the box is cut above and below (the range at most that)
CUT_SHIFTS = 4  # bearings tried for a box cut at a side (its centre is out of view)
MAX_SINGLE_BOXES = 2  # the tallest boxes of a frame that seed
COARSE = 32  # best ring poses refined locally
LOCAL = 32  # local samples around each (0.15 m and 2 degrees)
KEEP = 8  # candidates kept per frame, at least DISTINCT metres apart
DISTINCT = 0.5


def single_box_candidates(
    model: BoxLikelihood, frame: FrameMeasurement, camera: Camera, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The best :data:`KEEP` distinct poses ``(K, 3)`` that the frame's tallest boxes allow, one at a
    time, and their log-likelihoods ``(K,)`` on the whole frame (poses off the free floor are left out).
    Empty without boxes or candidates."""
    if not len(frame):
        return np.zeros((0, 3)), np.zeros(0)
    heights = frame.boxes[:, 3] - frame.boxes[:, 1]
    X = np.vstack([_rings(model, frame, j, camera) for j in np.argsort(-heights)[:MAX_SINGLE_BOXES]])
    X, score = _scored(model, frame, X)
    if not len(X):
        return X, score
    top = X[np.argsort(-score, kind="stable")[:COARSE]]
    local = np.repeat(top, LOCAL, axis=0)
    local[:, :2] += rng.normal(0.0, 0.15, (len(local), 2))
    local[:, 2] += rng.normal(0.0, math.radians(2.0), len(local))
    X, score = _scored(model, frame, np.vstack([top, local]))
    return _distinct(X, score)


def _scored(model: BoxLikelihood, frame: FrameMeasurement, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    X = X[np.isfinite(X).all(axis=1)]  # a degenerate box (its edge at the horizon) gives no range
    X = X[model.grid.is_free(X[:, :2])]
    X[:, 2] = (X[:, 2] + math.pi) % (2 * math.pi) - math.pi
    score = model.log_likelihood(X, frame) if len(X) else np.zeros(0)
    keep = np.isfinite(score)
    return X[keep], score[keep]


def _distinct(X: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The best poses, greedily, each at least :data:`DISTINCT` metres from those taken before it."""
    taken: list[int] = []
    for k in np.argsort(-score, kind="stable"):
        if all(math.hypot(X[k, 0] - X[t, 0], X[k, 1] - X[t, 1]) >= DISTINCT for t in taken):
            taken.append(int(k))
            if len(taken) == KEEP:
                break
    return X[taken], score[taken]


def _rings(model: BoxLikelihood, frame: FrameMeasurement, j: int, camera: Camera) -> np.ndarray:
    """Poses ``(M, 3)`` around every instance of box ``j``'s class at the ranges the box gives: its depth
    from its height (or, cut above or below, from its edge in view), over the cosine of its bearing."""
    u1, v1, u2, v2 = frame.boxes[j]
    inst = np.flatnonzero(model.inst_cls == frame.cls[j])
    top, bottom = model.dz[inst, 1], model.dz[inst, 0]  # (I,) metres above the camera
    cut_top, cut_bottom = bool(frame.cut[j, 1]), bool(frame.cut[j, 3])
    with np.errstate(divide="ignore", invalid="ignore"):
        if not (cut_top or cut_bottom):
            depth = camera.fy * (top - bottom) / max(v2 - v1, 1.0)
        elif not cut_top:  # v1 = cy - fy * top / depth
            depth = camera.fy * top / (camera.cy - v1)
        elif not cut_bottom:
            depth = camera.fy * bottom / (camera.cy - v2)
        else:
            depth = camera.fy * (top - bottom) / max(v2 - v1, 1.0)  # at most this
    bad = ~np.isfinite(depth) | (depth <= 0)
    depth = np.where(bad, camera.fy * (top - bottom) / max(v2 - v1, 1.0), depth)
    radii = np.array(CUT_RADII if (cut_top and cut_bottom) or bad.any() else RADII)
    bearing = math.atan2(camera.cx - (u1 + u2) / 2, camera.fx)  # left of the optical axis
    # cut at a side, the landmark's centre lies beyond the centre of its part in view, by up to the
    # part's angular width
    half = math.atan2(u2 - u1, camera.fx)
    side = -1.0 if frame.cut[j, 2] else 1.0  # cut on the right: the centre is further right (smaller b)
    shifts = np.linspace(0.0, half, CUT_SHIFTS) * side if frame.cut[j, 0] != frame.cut[j, 2] else np.zeros(1)
    phi = np.linspace(-math.pi, math.pi, RING_STEPS, endpoint=False)
    r = np.maximum((depth / math.cos(bearing))[:, None] * radii[None], NEAREST)  # (I, R)
    # the camera at L + r (cos phi, sin phi) looks back at L (phi + pi), the box off by the bearing
    px = model.L[inst, 0][:, None, None, None] + r[:, :, None, None] * np.cos(phi)[None, None, :, None]
    py = model.L[inst, 1][:, None, None, None] + r[:, :, None, None] * np.sin(phi)[None, None, :, None]
    heading = (phi[:, None] + math.pi - (bearing + shifts)[None])[None, None]
    px, py, heading = np.broadcast_arrays(px, py, heading)  # (I, R, steps, shifts)
    return np.column_stack([px.ravel(), py.ravel(), heading.ravel()])
