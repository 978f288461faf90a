"""What the camera sees from many poses at once: every landmark's box, and whether a box is usable.

Vectorised over poses (numpy): each landmark's eight corners are moved into the camera frame of each
pose (:meth:`Camera.world_to_camera`'s axes: right, down, forward, pitch included), projected through
the camera's intrinsics and distortion (:meth:`Camera.project`'s model), and the box is their hull. A box
is *usable*, as the associator ranges it, when the landmark lies in the line of sight past the walls
(from the position to the landmark's centre, :meth:`Site.line_of_sight`, through the tracking's
:class:`~workbench.localize.tracking.measurement.SightGrid` on the plan's grid), a wall-mounted one is seen
from the front, every corner is in front of the camera, the box lies inside the image above and below
and is cut by the image border at neither or at one or two borders, but not at both sides nor above and
below (the associator fits a cut box by its part in view), and neither side of the part in view is
shorter than ``min_box_px``.

Symbols: ``X (P, 3)`` poses ``(x, y, theta)``; ``L`` landmarks; boxes ``(P, L, 4)`` as ``u1, v1, u2, v2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from workbench.core.camera import Camera
from workbench.core.site import Site

from ..ranging.pinhole import front_normal
from .settings import PlanSettings

LOOSE_HALF_DIAGONAL = 0.5  # metres: a floor-standing landmark this large ranges loosely (a bed)
HIDDEN_SHARE = 0.3  # of a box under nearer landmarks' boxes (boxes for silhouettes: an upper bound)
NEAREST = 0.3  # metres: nearer than this a landmark fills the view (the tracking's rule)
#: px: a cut box's part in view narrower or shorter than this is not labelled (``lwb synth`` labels a
#: truncated landmark from 24 px, KITTI-style) nor reliably detected
CUT_MIN_PX = 24.0
CHUNK = 400_000  # pose-landmark pairs projected at once (8 corners each: ~100 MB of float64 work)


@dataclass
class Views:
    """The boxes of landmarks ``ids`` from poses ``X``: ``boxes (P, M, 4)``, ``usable (P, M)``, and the
    box heights, centres and widths (px) with their noise ``sigma_h``, ``sigma_u``."""

    X: np.ndarray
    ids: np.ndarray
    boxes: np.ndarray
    usable: np.ndarray
    seen: np.ndarray  # projects in front of the camera, in the line of sight, from the front (maybe cut)
    d2: np.ndarray  # squared floor distances (m^2)

    @property
    def h(self) -> np.ndarray:
        return self.boxes[..., 3] - self.boxes[..., 1]

    @property
    def w(self) -> np.ndarray:
        return self.boxes[..., 2] - self.boxes[..., 0]

    @property
    def u(self) -> np.ndarray:
        return (self.boxes[..., 0] + self.boxes[..., 2]) / 2


class ViewModel:
    """Projects a site's landmarks from batches of poses (see the module docstring)."""

    def __init__(self, site: Site, camera: Camera, settings: PlanSettings, landmarks=None) -> None:
        """``landmarks``: others than the site's (candidates to place), seen past the site's walls."""
        self.site, self.camera, self.settings = site, camera, settings
        lms = site.landmarks if landmarks is None else tuple(landmarks)
        self.corners = np.array([lm.corners() for lm in lms], dtype=float).reshape(-1, 8, 3)
        self.positions = np.array([lm.position for lm in lms], dtype=float).reshape(-1, 2)
        self.flat = np.array([lm.mount == "wall" for lm in lms], dtype=bool)
        self.normal = np.array([front_normal(lm) for lm in lms], dtype=float).reshape(-1, 2)
        self.class_index = {c: k for k, c in enumerate(dict.fromkeys(lm.class_name for lm in lms))}
        self.cls = np.array([self.class_index[lm.class_name] for lm in lms], dtype=np.int64)
        half = np.array([math.hypot(lm.width, lm.depth) / 2 for lm in lms], dtype=float)
        # a box too loose to seed the associator's minimal pairs (see predict.loose_pair)
        self.loose = ~self.flat & (half >= LOOSE_HALF_DIAGONAL)

    def sigmas(self, h: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One-sigma noise of box heights and centres (px): :func:`~..ranging.types.box_noise`'s model."""
        s = self.settings
        return np.hypot(s.sigma_h, s.sigma_h_rel * h), np.hypot(s.sigma_u, s.sigma_u_rel * w)

    def sight(self, points: np.ndarray, ids: np.ndarray | None = None) -> np.ndarray:
        """``(P, M) bool``: line of sight from each position to each landmark's centre past the walls."""
        pos = self.positions if ids is None else self.positions[ids]
        if not len(points) or not len(pos):
            return np.zeros((len(points), len(pos)), dtype=bool)
        return self.site.line_of_sight(points, pos)

    def project(self, X: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Boxes ``(P, M, 4)`` of landmarks ``ids (M,)`` (or ``(P, M)``, one list per pose) from poses
        ``X (P, 3)``, and whether every corner lies in front of the camera ``(P, M)``."""
        X = np.asarray(X, dtype=float).reshape(-1, 3)
        ids = np.broadcast_to(np.asarray(ids, dtype=np.int64), (len(X), np.shape(ids)[-1]))
        P, M = ids.shape
        boxes, front = np.zeros((P, M, 4)), np.zeros((P, M), dtype=bool)
        step = max(1, CHUNK // max(M, 1))
        for a in range(0, P, step):
            b = min(a + step, P)
            boxes[a:b], front[a:b] = self._project(X[a:b], ids[a:b])
        return boxes, front

    def _project(self, X: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cam = self.camera
        ct, st = np.cos(X[:, 2])[:, None, None], np.sin(X[:, 2])[:, None, None]
        cp, sp = math.cos(cam.pitch), math.sin(cam.pitch)
        c = self.corners[ids]  # (P, M, 8, 3)
        dx, dy = c[..., 0] - X[:, 0, None, None], c[..., 1] - X[:, 1, None, None]
        dz = c[..., 2] - cam.mount_height
        right = st * dx - ct * dy
        along = ct * dx + st * dy
        forward = cp * along + sp * dz
        down = sp * along - cp * dz  # forward x right: the image's down axis
        ok = (forward > 1e-6).all(-1)
        z = np.where(forward > 1e-6, forward, 1.0)
        x, y = right / z, down / z
        if cam.has_distortion:
            k1, k2, p1, p2, k3 = cam.distortion
            r2 = x * x + y * y
            radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
            x, y = (
                x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y,
            )
        u, v = cam.fx * x + cam.cx + 0.5, cam.fy * y + cam.cy + 0.5
        return np.stack([u.min(-1), v.min(-1), u.max(-1), v.max(-1)], axis=-1), ok

    def views(
        self,
        X: np.ndarray,
        ids: np.ndarray | None = None,
        sees: np.ndarray | None = None,
        occlusion: bool = True,
    ) -> Views:
        """Every landmark of ``ids`` (all by default) from each pose of ``X``; ``sees (P, M)``: the line of
        sight when known (a grid's), else computed; ``occlusion``: a box more than :data:`HIDDEN_SHARE`
        under the boxes of nearer ones is not usable (the annotator's or detector's box is its visible
        part, not the landmark's)."""
        X = np.asarray(X, dtype=float).reshape(-1, 3)
        ids = np.arange(len(self.positions)) if ids is None else np.asarray(ids, dtype=np.int64)
        if sees is None:
            sees = self.sight(X[:, :2], ids)
        boxes, front = self.project(X, ids)
        rel = X[:, None, :2] - self.positions[ids]  # landmark -> camera
        facing = ~self.flat[ids] | ((rel * self.normal[ids]).sum(-1) > 0)
        near = (rel**2).sum(-1) > NEAREST**2
        seen = sees & front & facing & near
        usable = seen & self.whole(boxes)
        d2 = (rel**2).sum(-1)
        if occlusion:  # under the boxes of nearer landmarks of the same set
            usable &= covered(boxes, d2, boxes, seen, d2) <= HIDDEN_SHARE
        return Views(X, ids, boxes, usable, seen, d2)

    def whole(self, boxes: np.ndarray) -> np.ndarray:
        """Boxes the associator uses: cut by the image border (within ``border_margin``) at neither or
        at one or two borders, but not at both sides nor above and below (it fits a cut box by its part
        in view), and at least ``min_box_px`` on each side of the part in view (a cut one,
        :data:`CUT_MIN_PX`)."""
        W, H = self.camera.image_size
        m, s = self.settings.border_margin, self.settings.min_box_px
        b = boxes
        left, right, top, bottom = b[..., 0] <= m, b[..., 2] >= W - m, b[..., 1] <= m, b[..., 3] >= H - m
        fits = ~(left & right) & ~(top & bottom)
        wide = np.minimum(b[..., 2], W) - np.maximum(b[..., 0], 0.0)
        tall = np.minimum(b[..., 3], H) - np.maximum(b[..., 1], 0.0)
        least = np.where(left | right | top | bottom, max(s, CUT_MIN_PX), s)
        return fits & (wide >= least) & (tall >= least)


def covered(
    boxes: np.ndarray, d2: np.ndarray, others: np.ndarray, seen: np.ndarray, od2: np.ndarray
) -> np.ndarray:
    """``(P, A)``: the share of each box ``(P, A, 4)`` (at squared distances ``d2``) under the boxes of the
    nearer seen ``others (P, B, 4)``, summed (overlaps between those counted twice: an upper bound)."""
    out = np.zeros(boxes.shape[:2])
    step = max(1, CHUNK // max(boxes.shape[1] * others.shape[1], 1))
    for a in range(0, len(boxes), step):
        b, o = (
            boxes[a : a + step, :, None, :],
            np.where(seen[a : a + step, None, :, None], others[a : a + step, None], 0.0),
        )
        w = np.clip(np.minimum(b[..., 2], o[..., 2]) - np.maximum(b[..., 0], o[..., 0]), 0.0, None)
        h = np.clip(np.minimum(b[..., 3], o[..., 3]) - np.maximum(b[..., 1], o[..., 1]), 0.0, None)
        nearer = od2[a : a + step, None, :] < d2[a : a + step, :, None] - 1e-9
        area = np.maximum((b[..., 0, 2] - b[..., 0, 0]) * (b[..., 0, 3] - b[..., 0, 1]), 1e-9)
        out[a : a + step] = np.where(nearer, w * h, 0.0).sum(-1) / area
    return out
