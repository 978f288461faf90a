"""The particle filter's measurement model: pixel-space box likelihood over look-alike instances.

Vectorised over particles (numpy): every ``(particle, instance)`` pair that survives cheap gates (the
instance's class was detected, it lies in the field of view, in the line of sight past the walls, a
flat sign seen from the front) has the instance's eight corners projected from the particle's pose, and
each detection of that class is compared with the projected box, in pixels. A detection takes its best
instance (data association per particle: look-alikes are resolved by the particles, over time), or the
clutter floor when none explains it, so one false box does not kill a particle; an instance that should
have been seen whole but explains no box costs the miss factor.

Symbols
-------
``x_n = (p_n, theta_n)``  particle ``n``'s pose; ``j`` a detection with box ``z_j = (u1, v1, u2, v2)``
``i``                  an instance; ``z^_ni`` its projected box from ``x_n`` (pinhole: the detections are
                       undistorted once per frame instead of distorting every projected corner)
``sigma_j``            per coordinate: ``box_sigma_px + box_sigma_rel * (box width or height)``
``d2_nji``             ``|(z_j - z^_ni) / sigma_j|^2``; on a side where the box touches the image border
                       only a projection that stops short of it counts (one-sided); one side per axis
                       that stops short of the projection may be hidden by an occluder (:data:`OCCLUDED`)
``rho(d2)``            the heavy-tailed cost ``t log(1 + d2 / t)``, ``t`` = :data:`TAIL`
``c``                  ``clutter``: the likelihood of an unexplained box relative to a perfect match
``log L_n``            ``sum_j max(-min_i rho(d2_nji) / 2, log c) + m_n log(miss)``; ``m_n`` the instances
                       expected whole in view from ``x_n`` (inside the borders with a margin, line of
                       sight clear, nearer than ``max_range``, and tall and wide enough to be detected: a
                       flat sign foreshortened by the angle it is seen at) that explain no box; a frame
                       without boxes costs each particle ``m_n log(miss)`` alone (negative information)

Line of sight and the free floor are looked up in a grid (:class:`SightGrid`, cells of ``cell`` metres,
computed once per site with :meth:`Site.line_of_sight` from each cell's centre).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from workbench.core.camera import Camera
from workbench.core.detection import Detections
from workbench.core.errors import ConfigError
from workbench.core.site import Site

from ..association.refine import FreeFloor
from ..ranging.pinhole import front_normal

BORDER_PX = 2.0  # a box side this close to the image border is cut there (one-sided residual)
NEAREST = 0.3  # metres: nearer than this a landmark fills the view (not gated as seen)
_GRIDS: dict[tuple[int, float], tuple[Site, SightGrid]] = {}  # per site object: computing one costs ~1 s
# Bounds on what one site or one frame may make the filter allocate, whatever the input: the sight grid's
# cells and its cell x landmark flags (bytes; a line-of-sight test each: the clinic's 42,000 cells at 0.1 m
# times 35 landmarks take 0.7 s), and the elements of one block of per-pair work in the likelihood.
MAX_GRID_CELLS = 1_000_000
MAX_SIGHT_FLAGS = 50_000_000
MAX_BLOCK = 2_000_000
FAR_BOX = 1.0  # image sizes: a box side farther than this outside the image is no detection of it
# A person or another landmark in front hides part of a landmark: its box stops short of the projection on
# one side of an axis. That side's residual counts OCCLUDED[0] times (its sigma 1 / OCCLUDED[0] wider), plus
# OCCLUDED[1] (in d2), when that costs less than the full residual: a box cut to 70 % by a passer-by is
# explained at the true pose, while a box shorter by the noise alone still costs in full, so the range
# from the box stays unbiased.
OCCLUDED = (0.3, 4.0)
# The box residual's cost is Student-t like, TAIL * log(1 + d2 / TAIL), not d2: about d2 near the match,
# slower beyond, so the clutter floor c2 is reached at about 6 sigma instead of 3. With a Gaussian cost
# the floor is reached a degree or two off in heading, past which the cloud gets no pull back: it
# spreads in heading while one or two boxes are in view (benchmarks/RESULTS.md, Tracking).
TAIL = 4.0


@dataclass(frozen=True)
class SightGrid:
    """Which landmarks each floor cell sees, and which cells are free floor.

    Parameters
    ----------
    origin : tuple of float
        ``(x0, y0)`` of the grid's corner (the floor's bounds), metres.
    cell : float
        Cell size, metres.
    shape : tuple of int
        ``(nx, ny)`` cells.
    sees : ndarray (nx * ny, L) bool
        Line of sight from each cell's centre to each landmark's centre (site order).
    free : ndarray (nx * ny,) bool
        The cell's centre is free floor (:class:`~workbench.localize.association.refine.FreeFloor`).
    """

    origin: tuple[float, float]
    cell: float
    shape: tuple[int, int]
    sees: np.ndarray
    free: np.ndarray

    @classmethod
    def for_site(cls, site: Site, cell: float = 0.1) -> SightGrid:
        """The site's grid, computed once per site object and cell size."""
        key = (id(site), float(cell))
        hit = _GRIDS.get(key)
        if hit is not None and hit[0] is site:
            return hit[1]
        x0, y0, x1, y1 = site.bounds
        nx, ny = max(1, math.ceil((x1 - x0) / cell)), max(1, math.ceil((y1 - y0) / cell))
        check_grid_size(nx, ny, len(site.landmarks), cell, (x1 - x0, y1 - y0))
        gx, gy = np.meshgrid(
            x0 + (np.arange(nx) + 0.5) * cell, y0 + (np.arange(ny) + 0.5) * cell, indexing="ij"
        )
        centres = np.column_stack([gx.ravel(), gy.ravel()])
        free = FreeFloor.from_site(site)(centres)
        sees = np.zeros((len(centres), len(site.landmarks)), dtype=bool)
        if free.any():
            sees[free] = site.line_of_sight(centres[free], site.positions())
        grid = cls((x0, y0), float(cell), (nx, ny), sees, free)
        if len(_GRIDS) >= 8:
            _GRIDS.pop(next(iter(_GRIDS)))
        _GRIDS[key] = (site, grid)
        return grid

    def index(self, points: np.ndarray) -> np.ndarray:
        """The cell of each point ``(N, 2)``, ``-1`` off the grid."""
        ix = np.floor((points[:, 0] - self.origin[0]) / self.cell).astype(np.int64)
        iy = np.floor((points[:, 1] - self.origin[1]) / self.cell).astype(np.int64)
        inside = (ix >= 0) & (ix < self.shape[0]) & (iy >= 0) & (iy < self.shape[1])
        return np.where(inside, ix * self.shape[1] + iy, -1)

    def is_free(self, points: np.ndarray) -> np.ndarray:
        """``(N,) bool``: the point's cell is free floor."""
        k = self.index(points)
        return (k >= 0) & self.free[np.maximum(k, 0)]


def check_grid_size(nx: int, ny: int, n_landmarks: int, cell: float, extent: tuple[float, float]) -> None:
    """Refuse a sight grid of more than :data:`MAX_GRID_CELLS` cells or :data:`MAX_SIGHT_FLAGS` flags
    (a :class:`~workbench.core.errors.ConfigError` naming ``grid_cell``), before anything is allocated."""
    flags = nx * ny * max(n_landmarks, 1)
    if nx * ny > MAX_GRID_CELLS or flags > MAX_SIGHT_FLAGS:
        least = cell * math.sqrt(max(nx * ny / MAX_GRID_CELLS, flags / MAX_SIGHT_FLAGS))
        raise ConfigError(
            f"grid_cell must be at least {least:.3g} m on this site ({extent[0]:.6g} x {extent[1]:.6g} m, "
            f"{n_landmarks} landmarks): its sight grid would hold {nx * ny:,} cells, at most "
            f"{MAX_GRID_CELLS:,} (and {MAX_SIGHT_FLAGS:,} cell-landmark pairs)",
            field="grid_cell",
            value=cell,
            show_field=False,
        )


@dataclass(frozen=True)
class FrameMeasurement:
    """One frame's usable detections, prepared for the likelihood (undistorted, pinhole pixels).

    ``boxes (J, 4)`` xyxy, ``sigma (J, 4)`` px, ``cut (J, 4)`` the sides at the image border, ``cls (J,)``
    the class index (into ``site.classes``), ``order`` the detections' positions in the input.
    ``rejected``: boxes of known classes left out as no detection (not finite, empty or inverted, or
    farther than :data:`FAR_BOX` image sizes outside the image); ``capped``: those left out beyond
    ``max_boxes`` (the lowest scores).
    """

    boxes: np.ndarray
    sigma: np.ndarray
    cut: np.ndarray
    cls: np.ndarray
    order: np.ndarray
    rejected: int = 0
    capped: int = 0

    def __len__(self) -> int:
        return len(self.cls)


@dataclass(frozen=True)
class LikelihoodSettings:
    """The noise and clutter model of :class:`BoxLikelihood`.

    Parameters
    ----------
    box_sigma_px : float, default=4.0
        The box coordinates' noise in pixels, > 0.
    box_sigma_rel : float, default=0.05
        Plus this fraction of the box's width (u) or height (v), >= 0.
    clutter : float, default=0.01
        ``c`` in (0, 1).
    miss : float, default=0.7
        The factor per expected-but-unexplained instance, in (0, 1].
    min_height_px, min_width_px : float, default=16.0, 6.0
        Instances expected shorter or narrower than this in the image (estimated from the range, and for
        a flat sign from the angle it is seen at) are not counted as missed: the detector's smallest box.
    max_range : float, default=30.0
        Metres: instances farther than this are not counted as missed (beyond the detector's reach).
    cell : float, default=0.1
        The sight grid's cell size (metres), > 0.
    max_boxes : int or None, default=None
        The most boxes of a frame that count (the highest scores); None: all.
    """

    box_sigma_px: float = 4.0
    box_sigma_rel: float = 0.05
    clutter: float = 0.01
    miss: float = 0.7
    min_height_px: float = 16.0
    min_width_px: float = 6.0
    max_range: float = 30.0
    cell: float = 0.1
    max_boxes: int | None = None

    def __post_init__(self) -> None:
        from workbench.core.config import require

        require(self.box_sigma_px > 0, "box_sigma_px", "be positive", self.box_sigma_px)
        require(self.box_sigma_rel >= 0, "box_sigma_rel", "be non-negative", self.box_sigma_rel)
        require(0 < self.clutter < 1, "clutter", "be in (0, 1)", self.clutter)
        require(0 < self.miss <= 1, "miss", "be in (0, 1]", self.miss)
        require(self.min_height_px >= 0, "min_height_px", "be non-negative", self.min_height_px)
        require(self.min_width_px > 0, "min_width_px", "be positive", self.min_width_px)
        require(self.max_range > 0, "max_range", "be positive", self.max_range)
        require(self.cell > 0, "cell", "be positive", self.cell)
        require(self.max_boxes is None or self.max_boxes >= 1, "max_boxes", "be at least 1 or None",
                self.max_boxes)


class BoxLikelihood:
    """``log L_n`` for every particle (see the module docstring for the symbols).

    Parameters
    ----------
    site, camera : Site, Camera
        The map and the camera (its distortion is undone on the detections).
    settings : LikelihoodSettings or None, default=None
        The noise and clutter model (None: the defaults).
    """

    def __init__(self, site: Site, camera: Camera, settings: LikelihoodSettings | None = None) -> None:
        s = LikelihoodSettings() if settings is None else settings
        self.site, self.camera = site, camera
        self.max_boxes = s.max_boxes
        self.box_sigma_px, self.box_sigma_rel = s.box_sigma_px, s.box_sigma_rel
        self.clutter, self.miss, self.min_height_px = s.clutter, s.miss, s.min_height_px
        self.grid = SightGrid.for_site(site, s.cell)
        lms = site.landmarks
        self.class_index = {c: k for k, c in enumerate(site.classes)}
        self.inst_cls = np.array([self.class_index[lm.class_name] for lm in lms], dtype=np.int64)
        self.L = site.positions()
        foot = np.array([lm.footprint() for lm in lms], dtype=float).reshape(-1, 4, 2)
        # float32 for the per-pair arrays: a tenth of a millimetre and 1e-4 px, at half the memory traffic
        self.foot_x = np.ascontiguousarray(foot[:, :, 0].T, dtype=np.float32)
        self.foot_y = np.ascontiguousarray(foot[:, :, 1].T, dtype=np.float32)
        self.dz = np.array([[lm.z, lm.z + lm.height] for lm in lms], dtype=float) - camera.mount_height
        self.half = np.array([math.hypot(lm.width, lm.depth) / 2 for lm in lms], dtype=float)
        self.height = np.array([lm.height for lm in lms], dtype=float)
        self.centre_dz = self.dz.mean(axis=1)
        self.dz32 = np.ascontiguousarray(self.dz.T, dtype=np.float32)
        self.L32 = np.ascontiguousarray(self.L.T, dtype=np.float32)
        self.flat = np.array([lm.mount == "wall" for lm in lms], dtype=bool)
        self.normal = np.array([front_normal(lm) for lm in lms], dtype=float).reshape(-1, 2)
        w, h = camera.image_size
        half_fov = math.atan2(w / 2, camera.fx) + math.radians(3.0)  # distortion widens it a little
        self.fov_cos, self.fov_sin = math.cos(half_fov), math.sin(half_fov)
        whole = half_fov - math.radians(9.0)  # expected whole in view: well inside the borders
        self.whole_cos, self.whole_sin = math.cos(whole), math.sin(whole)
        self.max_expect2 = (camera.fy * self.height / s.min_height_px) ** 2  # nearer: tall enough to detect
        # ... and wide enough: a free-standing instance's narrower side, a flat sign's face foreshortened
        reach = camera.fx / s.min_width_px  # metres of width per metre of range at the smallest box
        lateral_px = np.array([min(lm.width, lm.depth) for lm in lms], dtype=float) * reach
        self.max_expect2 = np.minimum(self.max_expect2, np.where(self.flat, np.inf, lateral_px**2))
        self.max_expect2 = np.minimum(self.max_expect2, s.max_range**2)
        self.face_w32 = (np.array([lm.width for lm in lms], dtype=float) * reach).astype(np.float32)
        self.face_d32 = (np.array([lm.depth for lm in lms], dtype=float) * reach).astype(np.float32)
        self.vtan2 = math.tan(math.atan2(h / 2, camera.fy) - math.radians(4.0)) ** 2
        self.centre_dz2 = self.centre_dz**2
        self.normal32 = np.ascontiguousarray(self.normal.T, dtype=np.float32)
        self.half32, self.expect2_32 = self.half.astype(np.float32), self.max_expect2.astype(np.float32)
        self.centre_dz2_32 = self.centre_dz2.astype(np.float32)

    # --- the frame -------------------------------------------------------------------------------

    def frame(self, detections: Detections | None) -> FrameMeasurement:
        """The detections of known classes as a :class:`FrameMeasurement` (none: an empty one)."""
        empty = np.zeros((0, 4))
        if detections is None or not len(detections):
            return FrameMeasurement(empty, empty, empty.astype(bool), np.zeros(0, np.int64),
                                    np.zeros(0, np.int64))
        names = detections.class_names
        if names is None:  # ids index the site's classes, as a detector trained on it predicts them
            names = detections.named(self.site.classes).class_names or ()
        order = np.array([k for k, n in enumerate(names) if n in self.class_index], dtype=np.int64)
        order, rejected, capped = self._usable(detections, order)
        cls = np.array([self.class_index[names[k]] for k in order], dtype=np.int64)
        raw = detections.boxes[order].reshape(-1, 4)
        w, h = self.camera.image_size
        cut = np.column_stack(
            [
                raw[:, 0] <= BORDER_PX,
                raw[:, 1] <= BORDER_PX,
                raw[:, 2] >= w - BORDER_PX,
                raw[:, 3] >= h - BORDER_PX,
            ]
        )
        boxes = self._undistort(raw)
        size = np.column_stack([boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]])
        sigma = self.box_sigma_px + self.box_sigma_rel * np.abs(size[:, [0, 1, 0, 1]])
        return FrameMeasurement(boxes, sigma, cut, cls, order, rejected, capped)

    def _usable(self, detections: Detections, order: np.ndarray) -> tuple[np.ndarray, int, int]:
        """``order`` without the boxes that are no detection, then at most ``max_boxes`` of the highest
        scores (in input order); how many were rejected and how many capped. One box at 1e300 made the
        likelihood NaN, and every later pose with it; 200 boxes of one class took GB a frame."""
        w, h = self.camera.image_size
        b = detections.boxes[order].reshape(-1, 4)
        with np.errstate(invalid="ignore", over="ignore"):
            sane = np.isfinite(b).all(1) & (b[:, 2] > b[:, 0]) & (b[:, 3] > b[:, 1])
            sane &= (b[:, 0] < (1 + FAR_BOX) * w) & (b[:, 2] > -FAR_BOX * w)
            sane &= (b[:, 1] < (1 + FAR_BOX) * h) & (b[:, 3] > -FAR_BOX * h)
        kept = order[sane]
        rejected = len(order) - len(kept)
        if self.max_boxes is None or len(kept) <= self.max_boxes:
            return kept, rejected, 0
        score = np.nan_to_num(detections.scores[kept], nan=-np.inf)
        top = np.sort(np.argsort(-score, kind="stable")[: self.max_boxes])
        return kept[top], rejected, len(kept) - self.max_boxes

    def _undistort(self, boxes: np.ndarray) -> np.ndarray:
        """Boxes in pinhole pixels: the extremes of the undistorted corners and side midpoints."""
        cam = self.camera
        if not cam.has_distortion or not len(boxes):
            return boxes.copy()
        x1, y1, x2, y2 = boxes.T
        xm, ym = (x1 + x2) / 2, (y1 + y2) / 2
        pts = np.stack(
            [
                np.column_stack(p)
                for p in ((x1, y1), (x2, y1), (x2, y2), (x1, y2), (xm, y1), (x2, ym), (xm, y2), (x1, ym))
            ],
            axis=1,
        )
        rays = cam.pixel_rays(pts.reshape(-1, 2))
        uv = np.column_stack(
            [cam.fx * rays[:, 0] / rays[:, 2] + cam.cx + 0.5, cam.fy * rays[:, 1] / rays[:, 2] + cam.cy + 0.5]
        ).reshape(-1, 8, 2)
        left, right = uv[:, [0, 3, 7], 0].min(1), uv[:, [1, 2, 5], 0].max(1)
        top, bottom = uv[:, [0, 1, 4], 1].min(1), uv[:, [2, 3, 6], 1].max(1)
        return np.column_stack([left, top, right, bottom])

    # --- the likelihood --------------------------------------------------------------------------

    def _chunks(self, n: int) -> list[slice]:
        """Particle ranges whose ``(n, L)`` gates hold at most :data:`MAX_BLOCK` elements."""
        step = max(1, MAX_BLOCK // max(len(self.site.landmarks), 1))
        return [slice(a, min(a + step, n)) for a in range(0, max(n, 1), step)]

    def log_likelihood(self, X: np.ndarray, frame: FrameMeasurement) -> np.ndarray:
        """``log L_n`` ``(N,)`` for particles ``X (N, 3)``. A frame without boxes still carries the miss
        term: seeing nothing where a particle expects landmarks is evidence against it (zeros only when
        ``miss`` is 1). Every particle's value is its own, so the particles are taken in chunks of
        bounded memory."""
        if not len(frame) and self.miss >= 1.0:
            return np.zeros(len(X))
        parts = self._chunks(len(X))
        if len(parts) > 1:
            return np.concatenate([self._log_likelihood(X[p], frame) for p in parts])
        return self._log_likelihood(X, frame)

    def _gates(self, X32: np.ndarray) -> tuple[np.ndarray, ...]:
        """The ``(N, L)`` gates of poses ``X32 (N, 3)`` (float32): in the field of view (the disk of the
        footprint's half diagonal reaches inside the wedge, line of sight clear, a flat sign seen from the
        front), and expected whole in view and large enough to be detected; with ``cos, sin`` of the
        headings."""
        cell = self.grid.index(X32[:, :2])
        sees = self.grid.sees[np.maximum(cell, 0)] & (cell >= 0)[:, None]  # (N, L)
        ct, st = np.cos(X32[:, 2]), np.sin(X32[:, 2])
        dx, dy = self.L32[0] - X32[:, :1], self.L32[1] - X32[:, 1:2]
        along, lateral = ct[:, None] * dx + st[:, None] * dy, np.abs(st[:, None] * dx - ct[:, None] * dy)
        d2 = dx * dx + dy * dy
        front = -(dx * self.normal32[0] + dy * self.normal32[1])  # d cos(incidence) for a flat sign
        facing = ~self.flat | (front > 0)
        in_view = sees & facing & (d2 > NEAREST**2)
        in_view &= lateral * self.fov_cos - along * self.fov_sin <= self.half32
        expect = in_view & (lateral * self.whole_cos - along * self.whole_sin <= -self.half32)
        expect &= (d2 <= self.expect2_32) & (self.centre_dz2_32 <= self.vtan2 * d2)
        # a flat sign's box is width cos + depth sin of the incidence wide (times fx / d)
        side = np.sqrt(np.maximum(d2 - front * front, 0.0))
        expect &= ~self.flat | (self.face_w32 * front + self.face_d32 * side >= d2)
        return in_view, expect, ct, st

    def _log_likelihood(self, X: np.ndarray, frame: FrameMeasurement) -> np.ndarray:
        loglik, _, _ = self._terms(X, frame, self.miss < 1.0)
        return loglik

    def _terms(
        self, X: np.ndarray, frame: FrameMeasurement, with_miss: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``log L_n``, the boxes each pose explains better than clutter, and ``m_n`` (zeros unless
        ``with_miss``), each ``(N,)``."""
        N = len(X)
        X32 = X.astype(np.float32)  # the (N, L) gates in float32: half the memory traffic
        in_view, expect, ct, st = self._gates(X32)
        detected = np.zeros(len(self.site.classes), dtype=bool)
        detected[frame.cls] = True
        pn, pi = np.nonzero(in_view & detected[self.inst_cls])  # row-major: pn ascending
        best, explained = self._best_costs(X, ct, st, frame, pn, pi)
        loglik = -0.5 * best.sum(0)
        boxes = (best < -2.0 * math.log(self.clutter)).sum(0)
        missed = np.zeros(N, dtype=np.int64)
        if with_miss:
            hit = explained & expect[pn, pi]
            missed = expect.sum(1) - np.bincount(pn[hit], minlength=N)
            loglik += math.log(self.miss) * missed
        return loglik, boxes, missed

    def scores(self, X: np.ndarray, frame: FrameMeasurement) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`log_likelihood` and :meth:`explained` of the same poses in one pass (a frame with boxes)."""
        out = [self._terms(X[p], frame, self.miss < 1.0)[:2] for p in self._chunks(len(X))]
        return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])

    def explained(self, X: np.ndarray, frame: FrameMeasurement) -> np.ndarray:
        """``(N,)``: how many of the frame's boxes each pose ``X (N, 3)`` explains better than clutter."""
        if not len(frame):
            return np.zeros(len(X), dtype=np.int64)
        parts = self._chunks(len(X))
        if len(parts) > 1:
            return np.concatenate([self.explained(X[p], frame) for p in parts])
        return self._terms(X, frame, False)[1]

    def evidence(self, X: np.ndarray, frame: FrameMeasurement) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What each pose ``X (N, 3)`` makes of the frame, ``(N,)`` each: the boxes it explains better
        than clutter, the instances it expects whole in view, and how many of those explain no box."""
        X = np.asarray(X, dtype=float).reshape(-1, 3)
        parts = self._chunks(len(X))
        if len(parts) > 1:
            out = [self.evidence(X[p], frame) for p in parts]
            return tuple(np.concatenate([o[k] for o in out]) for k in range(3))  # type: ignore[return-value]
        _, boxes, missed = self._terms(X, frame, True)
        expected = self._gates(X.astype(np.float32))[1].sum(1)
        return boxes, expected, missed

    def _best_costs(
        self, X: np.ndarray, ct: np.ndarray, st: np.ndarray, frame: FrameMeasurement, pn: np.ndarray,
        pi: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``min(min_i rho(d2_nji), c2)`` ``(J, N)`` (``c2 = -2 log c``), and which pairs explain some box.

        Per detected class: its detections ``(Jc,)`` against its pairs ``(Kc,)`` in dense blocks of whole
        particle runs (at most about :data:`MAX_BLOCK` elements each), the minimum over each particle's
        run of pairs by ``minimum.reduceat`` (the pairs come sorted by particle)."""
        N, J = len(X), len(frame)
        c2 = -2.0 * math.log(self.clutter)
        best = np.full((J, N), c2)  # detection-major: the sums over detections run element-wise
        explained = np.zeros(len(pn), dtype=bool)
        if not len(pn):
            return best, explained
        box, ok = self.project(X, pn, pi, ct[pn], st[pn])
        pair_cls = np.where(ok, self.inst_cls[pi], -1)
        for c in np.unique(frame.cls):
            ks = np.flatnonzero(pair_cls == c)
            if not len(ks):
                continue
            js = np.flatnonzero(frame.cls == c)
            p = pn[ks]
            starts = np.flatnonzero(np.concatenate([[True], p[1:] != p[:-1]]))
            # blocks of whole particle runs with at most about MAX_BLOCK (detection, pair) elements each
            step = max(1, MAX_BLOCK // len(js))
            at = np.minimum(np.searchsorted(starts, np.arange(0, len(ks), step)), len(starts) - 1)
            cuts = np.unique(starts[at])
            for a, b in zip(cuts, [*cuts[1:], len(ks)]):
                run = starts[(starts >= a) & (starts < b)] - a
                d2 = self._block(box, ks[a:b], js, frame)
                explained[ks[a:b]] = (d2 < c2).any(0)
                best[js[:, None], p[a:b][run]] = np.minimum(np.minimum.reduceat(d2, run, axis=1), c2)
        return best, explained

    @staticmethod
    def _block(box: np.ndarray, ks: np.ndarray, js: np.ndarray, frame: FrameMeasurement) -> np.ndarray:
        """``rho(d2) (Jc, Kc)`` float32 of detections ``js`` against the projected boxes of pairs ``ks``."""
        boxes, inv_sigma = frame.boxes[js].astype(np.float32), (1.0 / frame.sigma[js]).astype(np.float32)
        part = np.take(box, ks, axis=1)  # (4, Kc), C-ordered
        d2 = np.zeros((len(js), len(ks)), dtype=np.float32)
        inward: list[np.ndarray] = []
        for q in range(4):  # u1, v1, u2, v2: a (Jc, Kc) block each
            r = (part[q] - boxes[:, q][:, None]) * inv_sigma[:, q][:, None]
            cut = frame.cut[js, q]
            if cut.any():  # cut at the border: only a projection that stops inside the image misses
                r = np.where(cut[:, None], np.maximum(r if q < 2 else -r, 0.0), r)
            d2 += r * r
            inward.append(np.minimum(r, 0.0) if q < 2 else np.maximum(r, 0.0))  # the box stops short
        for a, b in ((0, 2), (1, 3)):  # one side per axis may be hidden by an occluder (see OCCLUDED)
            hidden = np.maximum(inward[a] * inward[a], inward[b] * inward[b])
            d2 -= np.maximum((1.0 - OCCLUDED[0] ** 2) * hidden - OCCLUDED[1], 0.0)
        return (TAIL * np.log1p(d2 / TAIL)).astype(np.float32)  # heavy-tailed: see TAIL

    def project(
        self,
        X: np.ndarray,
        pn: np.ndarray,
        inst: np.ndarray,
        ct: np.ndarray | None = None,
        st: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The pinhole boxes ``(4, K)`` (rows ``u1, v1, u2, v2``) of instances ``inst (K,)`` from the poses
        ``X[pn]``, and whether each projects (no corner behind the camera). Coordinate-major ``(4, K)``
        arrays (``np.take`` keeps them C-ordered, fancy indexing would not): numpy reduces over a short
        leading axis element-wise, over a short last one slowly. ``ct, st``: the poses' cos and sin."""
        cam = self.camera
        if ct is None or st is None:
            ct, st = np.cos(X[pn, 2]), np.sin(X[pn, 2])
        ct, st = ct.astype(np.float32, copy=False), st.astype(np.float32, copy=False)
        fx_ = np.take(self.foot_x, inst, axis=1) - X[pn, 0].astype(np.float32)
        fy_ = np.take(self.foot_y, inst, axis=1) - X[pn, 1].astype(np.float32)
        along, lateral = ct * fx_ + st * fy_, st * fx_ - ct * fy_  # (4, K)
        lo, hi = self.dz32[0, inst], self.dz32[1, inst]
        if cam.pitch == 0.0:  # a level camera: the rows' extremes come from the nearest and farthest corner
            ok = along.min(0) > 1e-3
            inv = 1.0 / np.maximum(along, 1e-3)
            u = lateral * inv
            u1, u2 = u.min(0), u.max(0)
            near, far = inv.max(0), inv.min(0)
            v1 = -hi * np.where(hi > 0, near, far)  # the top edge: -dz / depth, smallest
            v2 = -lo * np.where(lo < 0, near, far)
        else:
            cp, sp = math.cos(cam.pitch), math.sin(cam.pitch)
            zs = [cp * along + sp * dz for dz in (lo, hi)]
            ok = (zs[0] > 1e-3).all(0) & (zs[1] > 1e-3).all(0)
            invs = [1.0 / np.where(z > 1e-3, z, 1.0) for z in zs]
            us = [lateral * inv for inv in invs]
            vs = [(sp * along - cp * dz) * inv for dz, inv in zip((lo, hi), invs)]
            u1, u2 = np.minimum(us[0].min(0), us[1].min(0)), np.maximum(us[0].max(0), us[1].max(0))
            v1, v2 = np.minimum(vs[0].min(0), vs[1].min(0)), np.maximum(vs[0].max(0), vs[1].max(0))
        box = np.stack(
            [cam.fx * u1 + cam.cx, cam.fy * v1 + cam.cy, cam.fx * u2 + cam.cx, cam.fy * v2 + cam.cy]
        )
        return box + 0.5, ok


def instance_boxes(model: BoxLikelihood, X: np.ndarray, ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`BoxLikelihood.project` of the instances ``ids`` from one pose ``X (3,)`` (tests, figures)."""
    inst = np.asarray(ids, dtype=np.int64)
    box, ok = model.project(np.asarray(X, float).reshape(1, 3), np.zeros(len(inst), np.int64), inst)
    return box.T, ok
