"""The projective model: the landmark's 3D box projected through the full camera and fitted to a box.

:class:`ProjectiveFit` finds the centre range (and the centre's bearing) at which the projected box
matches the measured one; :func:`projective_range` is its one-call form, :func:`project_box` the
forward projection (for tests and simulations). Symbols as in :mod:`.pinhole`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose
from workbench.core.site import Landmark, Site

from .pinhole import face_offset, front_normal

MAX_ROUNDS = 12  # bearing/range rounds of one fit (a whole box settles in two, a cut one in a few)
_CORNER_PAIRS = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)])


@dataclass(frozen=True)
class ProjectiveSettings:
    """What :class:`ProjectiveFit` fits, and over which ranges (see :func:`projective_range`).

    Parameters
    ----------
    dimension : {"height", "width"}, default="height"
        The box side fitted.
    max_range : float, default=100.0
        The farthest centre range tried (metres), > 0.
    clip : tuple of float or None, default=None
        ``(0, width)`` for heights, ``(0, height)`` for widths: the projection across the ranged
        dimension is clipped to the image, as the border clipped a cut box; None: not clipped.
    """

    dimension: str = "height"
    max_range: float = 100.0
    clip: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        from workbench.core.config import require, require_choice

        require_choice(self.dimension, "dimension", ("height", "width"))
        require(self.max_range > 0, "max_range", "be positive", self.max_range)
        require(self.clip is None or len(self.clip) == 2, "clip", "be a pair (low, high) or None", self.clip)


class ProjectiveFit:
    """Fit the projected 3D landmark to the measured box (see :func:`projective_range`).

    Symbols
    -------
    ``l``        the landmark's centre on the map; ``c_k`` its eight corners
    ``u``        unit map direction from the landmark to the camera (``toward_camera``, normalised)
    ``rho``      the centre range: the camera stands at ``C = (l + rho u, mount height)``
    ``b``        the bearing of the landmark's centre; ``b_box`` the box's (its centre's, or the edge
                 in view's when one side is cut)
    ``R``        world-to-camera rotation for a camera at ``C`` that sees the centre at bearing ``b``;
                 corner ``k`` is at ``R (c_k - C) = base_k - rho shift`` in the camera frame
    ``s(rho)``   what is fitted: the projected size across the ranged dimension (px), or, for a height
                 cut at one of top and bottom, the row of the edge in view
    ``m(rho)``   the miss whose root is the range: ``1 / s - 1 / h`` (a size; nearly linear in ``rho``)
                 or ``s - v_box`` (an edge's row)
    ``lo``       the nearest range tried: the footprint's nearest edge plus 5 cm

    Parameters are those of :func:`projective_range`. :meth:`fit` sets ``range_`` (``rho``), ``bearing_``
    (``b``) and ``slope_`` (``ds / drho``, px per metre), all NaN when no range fits.
    """

    def __init__(
        self,
        landmark: Landmark,
        camera: Camera,
        box: Box,
        bearing: float,
        toward_camera: Sequence[float],
        *,
        settings: ProjectiveSettings | None = None,
        cut: Sequence[str] = (),
    ) -> None:
        s = ProjectiveSettings() if settings is None else settings
        self.landmark = landmark
        self.camera = camera
        self.box = box
        self.bearing = bearing
        self.toward_camera = toward_camera
        self.dimension = s.dimension
        self.max_range = s.max_range
        self.clip = s.clip
        self.cut = cut

    # --- setup -------------------------------------------------------------------------------

    def _prepare(self) -> None:
        box, cut = self.box, self.cut
        u = np.asarray(self.toward_camera, dtype=float).reshape(2)
        self.u_ = u / np.hypot(*u)
        self.axis_ = 1 if self.dimension == "height" else 0
        self.measured_ = box.height if self.dimension == "height" else box.width
        self.corners_ = self.landmark.corners()
        self.box_bearing_, self.bearing_ = self.bearing, self.bearing
        # which horizontal point of the box the bearing is fitted to: 0 left edge, 1 right edge, None centre
        one_side = len(set(cut) & {"left", "right"}) == 1
        self.anchor_ = int("left" in cut) if self.dimension == "height" and one_side else None
        if self.anchor_ is not None:
            edge_px = [[box.x2 if self.anchor_ else box.x1, box.center[1]]]
            self.box_bearing_ = float(self.camera.bearing(np.array(edge_px))[0])
        self.edge_ = fitted_edge(cut, self.dimension)
        self.target_ = self.measured_ if self.edge_ is None else (box.y1, box.y2)[self.edge_]
        self.lo_ = face_offset(self.landmark, self.u_) + 0.05
        self._frame()

    def _frame(self) -> None:
        """``base`` and ``shift`` for the current centre bearing ``b``."""
        u, lm = self.u_, self.landmark
        R, _ = self.camera.world_to_camera(Pose(0.0, 0.0, math.atan2(-u[1], -u[0]) - self.bearing_))
        self.base_ = (self.corners_ - np.array([lm.x, lm.y, self.camera.mount_height])) @ R.T
        self.shift_ = R @ np.array([u[0], u[1], 0.0])

    # --- the projection of the visible part ----------------------------------------------------

    def _project(self, rho: float) -> np.ndarray | None:
        pts = self.base_ - rho * self.shift_
        return None if np.any(pts[:, 2] <= 1e-6) else self.camera.project(pts)

    def _extent(self, uv: np.ndarray) -> np.ndarray | None:
        """``[[u1, v1], [u2, v2]]`` of the projection, clipped as the box was (None: none of it in view)."""
        if self.clip is None:
            return np.array([uv.min(0), uv.max(0)])
        if self.edge_ is not None:  # cut at the top or bottom (heights): the part in view, as the box is
            return visible_extent(uv, self.camera)
        return clipped_extent(uv, self.axis_, *self.clip)

    def _extent_at(self, rho: float) -> np.ndarray | None:
        uv = self._project(rho)
        return None if uv is None else self._extent(uv)

    def _size_at(self, rho: float) -> float:
        uv = self._project(rho)
        if uv is None:
            return math.inf
        ext = self._extent(uv)
        return 1e-9 if ext is None else float(ext[1, self.axis_] - ext[0, self.axis_])  # 1e-9: none in view

    def _edge_at(self, rho: float) -> float:
        ext = self._extent_at(rho)
        return math.nan if ext is None else float(ext[self.edge_, self.axis_])

    def _fitted(self, rho: float) -> float:
        return self._size_at(rho) if self.edge_ is None else self._edge_at(rho)

    def _miss(self, rho: float) -> float:
        if self.edge_ is None:
            return 1.0 / self._size_at(rho) - 1.0 / self.measured_
        return self._edge_at(rho) - self.target_

    # --- the bracket search --------------------------------------------------------------------

    def _bracket(self, rho: float) -> tuple[float, float] | None:
        """A range interval over which the miss changes sign (checked by the caller)."""
        if self.edge_ is None:
            return (self.lo_, self.max_range)
        # after the first round the root moves little: look next to it before scanning in from afar
        near = (max(self.lo_, rho / 1.1), min(self.max_range, rho * 1.1)) if math.isfinite(rho) else None
        bracket = near if near and self._miss(near[0]) * self._miss(near[1]) < 0 else None
        return bracket or self._far_bracket()

    def _far_bracket(self, steps: int = 48) -> tuple[float, float] | None:
        """The farthest range interval in ``[lo, max_range]`` over which the miss changes sign, or None.

        An edge's row moves away from the horizon as the landmark comes nearer, until corners pass behind
        a pitched camera or far off-axis, where the distortion polynomial folds the projection back: the
        fit is the first crossing met coming in from far away, not one in that garbage. Far away, a
        landmark cut at the side may be out of view altogether (no row): the scan starts where it is seen.
        """
        prev: tuple[float, float] | None = None  # (range, miss) of the last point in view
        for r in np.geomspace(self.max_range, self.lo_, steps):
            m = self._miss(r)
            if not math.isfinite(m):
                if prev is None:
                    continue  # not in view yet
                return None  # in view, then not: no crossing before the projection breaks down
            if prev is not None and m * prev[1] < 0:
                return float(r), prev[0]
            prev = (float(r), m)
        return None

    # --- the edge fit and the secant steps on the bearing --------------------------------------

    def _bearing_miss(self, rho: float) -> float | None:
        """How far the fitted point's bearing at ``rho`` is from the box's (None: out of view)."""
        ext = self._extent_at(rho)
        if ext is None:
            return None
        point = ext.mean(0, keepdims=True)
        if self.anchor_ is not None:
            point[0, 0] = ext[self.anchor_, 0]
        return self.box_bearing_ - float(self.camera.bearing(point)[0])

    def _step_bearing(self, miss: float, last: tuple[float, float] | None) -> tuple[float, float]:
        """Move ``b`` by a secant step on the miss; returns ``(b, miss)`` before the step."""
        slope = 1.0 if last is None or last[1] == miss else (last[1] - miss) / (self.bearing_ - last[0])
        before = (self.bearing_, miss)
        self.bearing_ += miss / slope if 0.02 < slope < 20 else miss
        self._frame()
        return before

    def _slope(self, rho: float) -> float:
        step = 1e-4 * rho
        a, b = max(rho - step, self.lo_), rho + step
        return (self._fitted(b) - self._fitted(a)) / (b - a)

    def fit(self) -> ProjectiveFit:
        from scipy.optimize import brentq

        self._prepare()
        self.range_ = self.slope_ = math.nan
        rho = math.nan
        # The centre's bearing and the range, in turn: the range solved at each bearing, the bearing moved so
        # that the fitted point lands on the box's. One for one for a whole box (two rounds settle to < 1e-6);
        # a cut box's point moves less, and secant steps on the miss keep that to a few rounds too.
        last: tuple[float, float] | None = None
        for _ in range(MAX_ROUNDS):
            bracket = self._bracket(rho)
            ends = np.array([self._miss(r) for r in bracket]) if bracket else np.full(2, np.nan)
            if not (np.isfinite(ends).all() and ends[0] * ends[1] < 0):
                return self._no_fit()
            rho = float(brentq(self._miss, *bracket, xtol=1e-7))
            # Brent's method also settles on the jump where corners pass behind the camera (size: inf)
            miss = self._bearing_miss(rho)
            if miss is None:
                return self._no_fit()
            if abs(miss) < 1e-8:
                break
            last = self._step_bearing(miss, last)
        self.range_, self.slope_ = rho, self._slope(rho)
        return self

    def _no_fit(self) -> ProjectiveFit:
        self.range_ = self.bearing_ = self.slope_ = math.nan
        return self


def projective_range(
    landmark: Landmark,
    camera: Camera,
    box: Box,
    bearing: float,
    toward_camera: Sequence[float],
    *,
    settings: ProjectiveSettings | None = None,
    cut: Sequence[str] = (),
) -> tuple[float, float, float]:
    """Fit the projected 3D landmark to the measured box: ``(rho, bearing, d size / d rho)``.

    ``rho`` is the centre range at which the landmark's projected box has the measured height (or
    width), ``bearing`` the bearing of its centre at which the projected box centre has the measured
    one (``bearing`` in is the box centre's), and the slope is in pixels per metre; all NaN if no range
    fits. The camera stands at ``l + rho u`` (``u`` along ``toward_camera``), its eight corners are
    projected with the full camera model (pitch, distortion), so top faces seen from above and signs
    above the camera's height are ranged right, not only faces that span it. ``settings``
    (:class:`ProjectiveSettings`) name the side fitted, the farthest range and ``clip`` (``(0, width)``
    for heights, ``(0, height)`` for widths), which clips the projection across the ranged dimension to
    the image, as the border clipped a cut box: its height is then read where the image ends. ``cut`` names
    the borders the box touches (``"left"``, ``"right"``): the bearing is then fitted to the edge in view,
    which moves with the landmark one for one (the visible centre moves half as much). A box cut (or
    hidden) at the bottom has lost its height but not its top edge: with ``"bottom"`` in ``cut`` the
    range is the one at which the projected top edge lands on the box's (``"top"``: the bottom edge),
    which the camera's mount height and pitch fix; the slope is then that edge's, in pixels per metre.
    """
    fit = ProjectiveFit(landmark, camera, box, bearing, toward_camera, settings=settings, cut=cut).fit()
    return fit.range_, fit.bearing_, fit.slope_


def fitted_edge(cut: Sequence[str], dimension: str) -> int | None:
    """For heights cut at exactly one of top and bottom, the edge in view (0 top, 1 bottom), else None."""
    vertical = set(cut) & {"top", "bottom"}
    if dimension != "height" or len(vertical) != 1:
        return None
    return 0 if "bottom" in vertical else 1


def project_box(landmark: Landmark, camera: Camera, pose: Pose, *, clip: bool = True) -> Box | None:
    """The box of a landmark seen from ``pose``: its eight corners projected, the hull cut to the image.

    ``clip=False`` gives the amodal box (the projection's bounding box, borders ignored); with ``clip``
    the box of the part inside the image, as a renderer or an annotator draws it (a face cut by the
    side border is shorter there than at its nearest edge). None when a corner lies behind the camera or
    nothing of the landmark is in view. For tests and simulations (real boxes come from a detector);
    occlusion is not modelled.
    """
    pts = camera.to_camera_frame(landmark.corners(), pose)
    if np.any(pts[:, 2] <= 1e-6):
        return None
    uv = camera.project(pts)
    if not clip:
        return Box(float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max()))
    ext = visible_extent(uv, camera)
    if ext is None:
        return None
    inside = Box(float(ext[0, 0]), float(ext[0, 1]), float(ext[1, 0]), float(ext[1, 1]))
    return inside if inside.width > 0 and inside.height > 0 else None


def visible_extent(uv: np.ndarray, camera: Camera) -> np.ndarray | None:
    """``[[u1, v1], [u2, v2]]`` of the projected hull cut to the image (None if none of it is in view).

    The u-extent of hull & image is that of hull & (rows slab), cut to the columns; likewise for v.
    """
    across = clipped_extent(uv, 0, 0.0, float(camera.height))
    down = clipped_extent(uv, 1, 0.0, float(camera.width))
    if across is None or down is None:
        return None
    return np.array([[min(max(across[0, 0], 0.0), camera.width), min(max(down[0, 1], 0.0), camera.height)],
                     [min(max(across[1, 0], 0.0), camera.width), min(max(down[1, 1], 0.0), camera.height)]])


def clipped_extent(uv: np.ndarray, axis: int, lo: float, hi: float) -> np.ndarray | None:
    """The bounding box of the convex hull of ``uv`` cut to ``lo <= uv[:, 1 - axis] <= hi`` (None if empty).

    Along ``axis`` the extremes of the cut hull lie at corners inside the slab or where a hull edge
    crosses its sides; every segment between two corners lies in the hull and the hull's edges are among
    them, so the corners inside plus all segment crossings give the extremes exactly.
    """
    other = 1 - axis
    inside = uv[(uv[:, other] >= lo) & (uv[:, other] <= hi), axis]
    a, b = uv[_CORNER_PAIRS[:, 0]], uv[_CORNER_PAIRS[:, 1]]
    found = [inside]
    for c in (lo, hi):
        da, db = a[:, other] - c, b[:, other] - c
        m = da * db < 0
        t = da[m] / (da[m] - db[m])
        found.append(a[m, axis] + t * (b[m, axis] - a[m, axis]))
    vals = np.concatenate(found)
    if vals.size == 0:
        return None
    ext = np.empty((2, 2))
    ext[:, axis] = vals.min(), vals.max()
    ext[:, other] = max(uv[:, other].min(), lo), min(uv[:, other].max(), hi)
    return ext


def whole_boxes(
    site: Site, camera: Camera, pose: Pose, *, margin: float = 2.0, min_height: float = 8.0
) -> list[tuple[Landmark, Box]]:
    """The landmarks seen whole from ``pose`` and their projected boxes, in site order.

    Seen: in line of sight past the walls, a wall-mounted sign from its front, the box at least
    ``min_height`` pixels tall and ``margin`` pixels inside the image (none cut by the border). What
    an ideal detector reports: the truth frames of association tests and benchmarks.
    """
    p = np.array([pose.x, pose.y])
    seen = site.line_of_sight(p[None], site.positions())[0]
    w, h = camera.image_size
    out = []
    for lm, visible in zip(site.landmarks, seen):
        if not visible or (lm.mount == "wall" and front_normal(lm) @ (p - lm.position) <= 0):
            continue
        box = project_box(lm, camera, pose)
        if box is None or box.height < min_height:
            continue
        if box.x1 < margin or box.y1 < margin or box.x2 > w - margin or box.y2 > h - margin:
            continue
        out.append((lm, box))
    return out
