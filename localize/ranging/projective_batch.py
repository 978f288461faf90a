"""The projective fit of every box of a frame at once: :class:`ProjectiveBatch`.

:class:`~workbench.localize.ranging.projective.ProjectiveFit` solves one box with Brent's method on the range
and secant steps on the bearing, some 40 projections of eight corners each, one at a time. Here all the
boxes are projected together (arrays ``(M, 8)``): a scan of the range grid the scalar fit scans, then
Newton's method on the range and the bearing together, warm-started from the last frame or view, then
the same scan at the solution to check that it is the root the scalar fit picks. A box whose check
fails (several crossings, no convergence) is handed to :class:`ProjectiveFit`, so every box gets the
scalar fit's answer. Symbols as in :class:`ProjectiveFit`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose
from workbench.core.site import Landmark

from .projective import ProjectiveFit, ProjectiveSettings, fitted_edge

GRID = 48  # range grid of the scan, as ProjectiveFit._far_bracket's
CHECK = 12  # the coarser grid on which a size's solution is checked to be the only crossing
NEWTON_STEPS = 12
# Newton's method stops after a step below NEWTON_TOL of the range: convergence is quadratic, so the point
# it reached is off by about the step's square. The check takes one more step, below FINAL_TOL (the fit
# then agrees with the scalar fit's to far below its 1e-6).
NEWTON_TOL = 1e-3
FINAL_TOL = 1e-5
_PAIRS = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)])
_STEPS: dict[int, np.ndarray] = {}


@functools.lru_cache(maxsize=4096)
def _geometry(lm: Landmark, mount_height: float) -> tuple[np.ndarray, np.ndarray]:
    """A landmark's eight corners about the camera's height above its centre ``(8, 3)``, and its footprint
    about its centre ``(4, 2)``: what every frame that fits it needs (read-only)."""
    corners, feet = lm.corners() - np.array([lm.x, lm.y, mount_height]), lm.footprint() - lm.position
    corners.setflags(write=False)
    feet.setflags(write=False)
    return corners, feet


def _clipped(uv: np.ndarray, axis: int, lo: float, hi: float) -> np.ndarray:
    """:func:`~workbench.localize.ranging.projective.clipped_extent` of ``M`` point sets ``(M, 8, 2)``:
    ``(M, 2, 2)``, NaN rows where none of the hull lies in the slab."""
    other = 1 - axis
    o, a = uv[..., other], uv[..., axis]
    o_min, o_max = o.min(1), o.max(1)
    ext = np.empty((len(uv), 2, 2))
    ext[:, 0, axis], ext[:, 1, axis] = a.min(1), a.max(1)  # all in the slab: the corners' extremes
    ext[:, 0, other], ext[:, 1, other] = np.maximum(o_min, lo), np.minimum(o_max, hi)
    part = np.flatnonzero((o_min < lo) | (o_max > hi))
    if part.size == 0:
        return ext
    o, a = o[part], a[part]
    inside = (o >= lo) & (o <= hi)
    lo_v, hi_v = np.where(inside, a, np.inf).min(1), np.where(inside, a, -np.inf).max(1)
    oa, ob, aa, ab = o[:, _PAIRS[:, 0]], o[:, _PAIRS[:, 1]], a[:, _PAIRS[:, 0]], a[:, _PAIRS[:, 1]]
    with np.errstate(divide="ignore", invalid="ignore"):
        for c in (lo, hi):  # where the hull's edges (among the corner pairs) cross the slab's sides
            da, db = oa - c, ob - c
            m = da * db < 0
            val = aa + da / (da - db) * (ab - aa)
            lo_v = np.minimum(lo_v, np.where(m, val, np.inf).min(1))
            hi_v = np.maximum(hi_v, np.where(m, val, -np.inf).max(1))
    ext[part, 0, axis], ext[part, 1, axis] = lo_v, hi_v
    ext[part[~np.isfinite(lo_v)]] = np.nan
    return ext


def far_crossing(grid: np.ndarray, miss: np.ndarray) -> np.ndarray:
    """Per row, the index ``k`` of the first crossing met coming in from far (``grid[:, k - 1]`` to
    ``grid[:, k]``), as :meth:`ProjectiveFit._far_bracket` picks it; -1 where there is none."""
    finite = np.isfinite(miss)
    seen = np.cumsum(finite, axis=1) > 0
    # a point out of view after one in view ends the scan (the projection broke down)
    broken = np.cumsum(seen & ~finite, axis=1) > 0
    cross = np.zeros_like(finite)
    cross[:, 1:] = (miss[:, 1:] * miss[:, :-1] < 0) & ~broken[:, 1:]
    k = np.argmax(cross, axis=1)
    return np.where(cross[np.arange(len(k)), k], k, -1)


class ProjectiveBatch:
    """Fit ``N`` landmarks' projected 3D boxes to their measured boxes together (one frame's).

    Symbols as in :class:`~workbench.localize.ranging.projective.ProjectiveFit`; ``N`` boxes, ``M`` the
    (box, range, bearing) triples projected at once.

    Parameters
    ----------
    camera : Camera
        The camera all boxes were seen by.
    dimension : str, default="height"
        The box side fitted, as :func:`~workbench.localize.ranging.projective.projective_range`'s.
    max_range : float, default=100.0
        The farthest range tried.

    The projection is clipped to the image as :mod:`.boxes` clips it (``(0, width)`` for heights,
    ``(0, height)`` for widths). :meth:`fit` sets ``range_``, ``bearing_`` and ``slope_`` ``(N,)``
    (NaN where no range fits) and ``scalar_`` ``(N,)``, True where the box was handed to
    :class:`ProjectiveFit`.
    """

    def __init__(self, camera: Camera, *, dimension: str = "height", max_range: float = 100.0) -> None:
        self.camera = camera
        self.dimension = dimension
        self.max_range = max_range

    # --- setup -------------------------------------------------------------------------------

    def _prepare(self, landmarks, boxes, bearings, toward_camera, cuts) -> None:
        if not hasattr(self, "boxes_key_"):  # what does not change between the passes of one frame
            self.R_ = self.camera.world_to_camera(Pose(0.0, 0.0, 0.0))[0]  # at heading 0, for _bearing
            self.boxes_key_: tuple = ()
        u = np.asarray(toward_camera, dtype=float).reshape(-1, 2)
        self.u_ = u / np.hypot(u[:, 0], u[:, 1])[:, None]
        self.phi_ = np.arctan2(-self.u_[:, 1], -self.u_[:, 0])
        self.uc_ = self.u_[:, 0] + 1j * self.u_[:, 1]
        # a frame's passes fit the same boxes from another view: only the view's parts change
        key = (tuple(lm.id for lm in landmarks), tuple(boxes), tuple(map(float, bearings)),
               tuple(tuple(c) for c in cuts))
        if key != self.boxes_key_:
            self._prepare_boxes(landmarks, boxes, bearings, cuts)
            self.boxes_key_ = key
        self.lo_ = np.einsum("nkj,nj->nk", self.feet_, self.u_).max(1) + 0.05  # face_offset, plus 5 cm

    def _prepare_boxes(self, landmarks, boxes, bearings, cuts) -> None:
        cam = self.camera
        geometry = [_geometry(lm, cam.mount_height) for lm in landmarks]
        self.axis_ = 1 if self.dimension == "height" else 0
        self.clip_ = (0.0, float(cam.width)) if self.axis_ == 1 else (0.0, float(cam.height))
        corners = np.stack([g[0] for g in geometry])
        self.q_, self.z_ = corners[..., 0] + 1j * corners[..., 1], corners[..., 2]
        self.feet_ = np.stack([g[1] for g in geometry])
        xyxy = np.array([[b.x1, b.y1, b.x2, b.y2] for b in boxes], dtype=float).reshape(-1, 4)
        self.measured_ = xyxy[:, 3] - xyxy[:, 1] if self.axis_ == 1 else xyxy[:, 2] - xyxy[:, 0]
        edges = [fitted_edge(c, self.dimension) for c in cuts]
        self.edge_ = np.array([-1 if e is None else e for e in edges])
        self.target_ = np.where(self.edge_ == 0, xyxy[:, 1], np.where(self.edge_ == 1, xyxy[:, 3], np.nan))
        self.anchor_ = np.array([self._anchor(c) for c in cuts], dtype=int)
        self.box_bearing_ = np.asarray(bearings, dtype=float).copy()
        side = self.anchor_ >= 0
        if side.any():
            edge_u = np.where(self.anchor_[side] == 1, xyxy[side, 2], xyxy[side, 0])
            cv = (xyxy[side, 1] + xyxy[side, 3]) / 2
            self.box_bearing_[side] = self._bearing(np.column_stack([edge_u, cv]))

    def _bearing(self, uv: np.ndarray) -> np.ndarray:
        """:meth:`Camera.bearing`, its rotation computed once (it is a tenth of a projection's time)."""
        cam = self.camera
        uv = uv - 0.5
        if cam.has_distortion:
            import cv2

            norm = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, cam.dist_coeffs).reshape(-1, 2)
        else:
            norm = np.column_stack([(uv[:, 0] - cam.cx) / cam.fx, (uv[:, 1] - cam.cy) / cam.fy])
        rays = np.column_stack([norm, np.ones(len(norm))])
        body = (rays / np.linalg.norm(rays, axis=1, keepdims=True)) @ self.R_
        return np.arctan2(body[:, 1], body[:, 0])

    def _anchor(self, cut: Sequence[str]) -> int:
        one_side = len(set(cut) & {"left", "right"}) == 1
        return int("left" in cut) if self.dimension == "height" and one_side else -1

    # --- the projection of many (box, range, bearing) triples -----------------------------------

    def _extent(self, idx: np.ndarray, rho: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(ext (M, 2, 2), behind (M,))``: the clipped extent (NaN: none in view) of each triple."""
        cam = self.camera
        # the rotation about the vertical as a complex product: (x + i y) e^{-i theta} = h - i X
        turn = np.exp(-1j * (self.phi_[idx] - b))[:, None]
        rot = (self.q_[idx] - rho[:, None] * self.uc_[idx][:, None]) * turn
        h, X, wz = rot.real, -rot.imag, self.z_[idx]
        cp, sp = math.cos(cam.pitch), math.sin(cam.pitch)
        Y, Z = sp * h - cp * wz, cp * h + sp * wz
        near = Z <= 1e-6
        behind = near.any(1)
        Z[near] = 1.0
        x, y = X / Z, Y / Z
        if cam.has_distortion:
            k1, k2, p1, p2, k3 = cam.distortion
            r2 = x * x + y * y
            radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            if p1 or p2:
                x, y = (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                        y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)
            else:
                x, y = x * radial, y * radial
        uv = np.stack([cam.fx * x + (cam.cx + 0.5), cam.fy * y + (cam.cy + 0.5)], axis=-1)
        edge = np.flatnonzero(self.edge_[idx] >= 0)
        ext = _clipped(uv, self.axis_, *self.clip_)
        if edge.size:  # cut at the top or bottom (heights): the part in view, as the box is
            ext[edge] = self._visible(uv[edge], ext[edge])
        ext[behind] = np.nan
        return ext, behind

    def _visible(self, uv: np.ndarray, down: np.ndarray) -> np.ndarray:
        """:func:`~.ranging.projective.visible_extent` of ``(M, 8, 2)`` point sets, given their
        extent clipped to the image's columns (``down``)."""
        w, h = float(self.camera.width), float(self.camera.height)
        across = _clipped(uv, 0, 0.0, h)
        ext = np.empty((len(uv), 2, 2))
        ext[:, :, 0] = np.minimum(np.maximum(across[:, :, 0], 0.0), w)
        ext[:, :, 1] = np.minimum(np.maximum(down[:, :, 1], 0.0), h)
        ext[np.isnan(across[:, 0, 0]) | np.isnan(down[:, 0, 0])] = np.nan
        return ext

    def _fitted(self, idx, ext, behind) -> np.ndarray:
        """``s``: the size (inf behind the camera, 1e-9 out of view) or the edge's row (NaN)."""
        ax = self.axis_
        size = np.where(behind, np.inf, np.where(np.isnan(ext[:, 0, 0]), 1e-9, ext[:, 1, ax] - ext[:, 0, ax]))
        e = self.edge_[idx]
        row = np.where(e == 0, ext[:, 0, ax], ext[:, 1, ax])
        return np.where(e < 0, size, row)

    def _miss(self, idx, fitted) -> np.ndarray:
        with np.errstate(divide="ignore"):
            size_miss = 1.0 / fitted - 1.0 / self.measured_[idx]
        return np.where(self.edge_[idx] < 0, size_miss, fitted - self.target_[idx])

    def _bearing_miss(self, idx, ext) -> np.ndarray:
        """How far each fitted point's bearing is from its box's (NaN: out of view)."""
        if len(idx) == 0:
            return np.empty(0)
        a = self.anchor_[idx]
        u = np.where(a < 0, (ext[:, 0, 0] + ext[:, 1, 0]) / 2, np.where(a == 1, ext[:, 1, 0], ext[:, 0, 0]))
        v = (ext[:, 0, 1] + ext[:, 1, 1]) / 2
        out = np.full(len(idx), np.nan)
        ok = np.isfinite(u)
        if ok.any():
            out[ok] = self.box_bearing_[idx[ok]] - self._bearing(np.column_stack([u[ok], v[ok]]))
        return out

    def _evaluate(self, idx, rho, b, bearing_rows: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(fitted, miss, bearing miss)`` of each (box, range, bearing) triple; the bearing miss of the
        first ``bearing_rows`` only (the scans need none)."""
        ext, behind = self._extent(idx, rho, b)
        fitted = self._fitted(idx, ext, behind)
        return fitted, self._miss(idx, fitted), self._bearing_miss(idx[:bearing_rows], ext[:bearing_rows])

    # --- the scans ----------------------------------------------------------------------------

    def _scan(self, rows: np.ndarray, b: np.ndarray, width: int) -> tuple[tuple, np.ndarray]:
        """The triples that scan ``rows`` at bearings ``b`` over ``width`` ranges from ``max_range`` in
        to ``lo`` (with ``GRID``, ProjectiveFit's), and that grid ``(n, width)``."""
        # np.geomspace's points (to rounding), without its per-call overhead
        t = _STEPS.setdefault(width, np.linspace(0.0, 1.0, width))
        top = math.log(self.max_range)
        grid = np.exp(top + (np.log(self.lo_[rows]) - top)[:, None] * t)
        grid[:, 0], grid[:, -1] = self.max_range, self.lo_[rows]
        return (np.repeat(rows, width), grid.ravel(), np.repeat(b, width)), grid

    def _crossing(self, idx: np.ndarray, grid: np.ndarray, miss: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(cell, found)`` from a scan's misses ``(n, width)``: the grid interval ``cell - 1 .. cell``
        of the crossing ProjectiveFit solves in (-1 where it is not alone), and whether ProjectiveFit
        finds a bracket at all (where not, no range fits)."""
        size = self.edge_[idx] < 0
        cell = far_crossing(grid, miss)
        # a size is bracketed by [lo, max_range] and solved by Brent's method: one crossing, or ask it
        ends = np.isfinite(miss[:, [0, -1]]).all(1) & (miss[:, 0] * miss[:, -1] < 0)
        one = ends & ((miss[:, 1:] * miss[:, :-1] < 0).sum(1) == 1)
        found = np.where(size, ends, cell > 0)
        return np.where(np.where(size, one, found), cell, -1), found

    @staticmethod
    def _cell_middle(grid: np.ndarray, cell: np.ndarray) -> np.ndarray:
        """The geometric middle of each row's grid interval ``cell - 1 .. cell`` (Newton's first range)."""
        rows, k = np.arange(len(cell)), np.clip(cell, 1, grid.shape[1] - 1)
        return np.sqrt(grid[rows, k] * grid[rows, k - 1])

    # --- Newton's method on (rho, b) -------------------------------------------------------------

    @staticmethod
    def _jacobian_rows(i, r, bb) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The triples whose misses give Newton's step at ``(r, bb)``: the point, a range step, a
        bearing step; and the range steps ``hr``."""
        hr = 1e-6 * r
        return np.tile(i, 3), np.concatenate([r, r + hr, r]), np.concatenate([bb, bb, bb + 1e-6]), hr

    @staticmethod
    def _step(m, bm, n: int, r, hr) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Newton's step ``(dr, db, J_rho)`` from the misses of :meth:`_jacobian_rows`' ``3 n`` triples."""
        F0, F1 = m[:n], bm[:n]
        j00, j01 = (m[n:2 * n] - F0) / hr, (m[2 * n:3 * n] - F0) / 1e-6
        j10, j11 = (bm[n:2 * n] - F1) / hr, (bm[2 * n:3 * n] - F1) / 1e-6
        det = j00 * j11 - j01 * j10
        with np.errstate(all="ignore"):
            dr = np.clip(-(j11 * F0 - j01 * F1) / det, -0.5 * r, r)
            db = np.clip(-(j00 * F1 - j10 * F0) / det, -0.2, 0.2)
        return dr, db, j00

    def _newton(self, idx, rho, b, extra=None) -> tuple[np.ndarray, ...]:
        """Solve ``m(rho, b) = 0`` and ``bearing miss = 0`` for each box: ``(rho, b, converged, J_rho,
        fitted)`` with ``J_rho = dm / drho`` and ``fitted`` the size or edge at the last point projected.
        Converged: the last step was below :data:`NEWTON_TOL` of the range (the point it reached is
        accurate to about the step's square; :meth:`_verify` takes one more). ``extra`` ``(idx, rho, b)``
        rows ride along the first projection; their misses are ``self.extra_``."""
        lo = self.lo_[idx]
        done, failed = np.zeros(len(idx), bool), np.zeros(len(idx), bool)
        dm, at = np.full(len(idx), np.nan), np.full(len(idx), np.nan)
        for step in range(NEWTON_STEPS):
            act = np.flatnonzero(~done & ~failed)
            if act.size == 0:
                break
            r, bb, n = rho[act], b[act], len(act)
            *rows, hr = self._jacobian_rows(idx[act], r, bb)
            if step == 0 and extra is not None:
                rows = [np.concatenate([x, e]) for x, e in zip(rows, extra)]
            fitted, m, bm = self._evaluate(*rows, bearing_rows=3 * n)
            if step == 0 and extra is not None:
                self.extra_ = m[3 * n:]
            dr, db, j00 = self._step(m, bm, n, r, hr)
            new_r = r + dr
            bad = ~(np.isfinite(new_r) & np.isfinite(db) & (new_r >= lo[act]) & (new_r <= self.max_range))
            failed[act[bad]] = True
            ok = act[~bad]
            rho[ok], b[ok], dm[ok], at[ok] = new_r[~bad], bb[~bad] + db[~bad], j00[~bad], fitted[:n][~bad]
            done[ok] = (np.abs(dr[~bad]) <= NEWTON_TOL * new_r[~bad]) & (np.abs(db[~bad]) <= NEWTON_TOL / 10)
        return rho, b, done & ~failed, dm, at

    # --- the fit ---------------------------------------------------------------------------------

    def fit(
        self,
        landmarks: Sequence[Landmark],
        boxes: Sequence[Box],
        bearings: Sequence[float],
        toward_camera: np.ndarray,
        cuts: Sequence[Sequence[str]],
        *,
        start: tuple[np.ndarray, np.ndarray] | None = None,
        verify: bool = True,
    ) -> ProjectiveBatch:
        """Fit every box. ``bearings`` are the boxes' (their centres'); ``start`` ``(rho, b)`` guesses
        Newton's first point (NaN: none; the scan at the box's bearing gives one). Landmarks are known
        by their ids between calls (one frame's viewpoint passes).

        ``verify=False`` leaves Newton's roots unchecked (an intermediate viewpoint pass, whose fits only
        move the viewpoint): a box that did not converge is still solved from its scan or by
        :class:`ProjectiveFit`. :meth:`check` checks them later, when the pass turns out to be the last."""
        n = len(landmarks)
        self.range_, self.bearing_, self.slope_ = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
        self.scalar_ = np.zeros(n, bool)
        if n == 0:
            self.state_ = None
            return self
        self._prepare(landmarks, boxes, bearings, toward_camera, cuts)
        idx = np.arange(n)
        b0 = np.asarray(bearings, dtype=float)  # the centre's bearing starts at the box's, as ProjectiveFit's
        rho, b = (np.full(n, np.nan), b0.copy()) if start is None else (np.array(s, float) for s in start)
        cold = ~(np.isfinite(rho) & np.isfinite(b))
        b[cold] = b0[cold]
        # ProjectiveFit's first round, at the box's bearing: whether it finds a bracket (a size: the ends
        # of [lo, max_range]), and where (an edge: the scan; a cold start needs it too)
        whole = np.flatnonzero((self.edge_ >= 0) | cold)
        ends = np.flatnonzero((self.edge_ < 0) & ~cold)
        (tw, gw), (te, ge) = self._scan(whole, b0[whole], GRID), self._scan(ends, b0[ends], 2)
        check = tuple(np.concatenate([x, y]) for x, y in zip(tw, te))
        cell0, found = np.full(n, -1), np.zeros(n, bool)

        def read(miss: np.ndarray) -> None:
            k = len(whole) * GRID
            cell0[whole], found[whole] = self._crossing(whole, gw, miss[:k].reshape(-1, GRID))
            found[ends] = self._crossing(ends, ge, miss[k:].reshape(-1, 2))[1]

        if cold.any():
            read(self._evaluate(*check)[1])
            rho[whole] = np.where(cold[whole], self._cell_middle(gw, cell0[whole]), rho[whole])
            rho, b, conv, dm, at = self._newton(idx, rho, b)
        else:  # the checks ride along Newton's first projection
            rho, b, conv, dm, at = self._newton(idx, rho, b, extra=check)
            read(self.extra_)
        solvable = found & ((cell0 > 0) | ~((self.edge_ >= 0) | cold))
        self.state_ = (tuple(landmarks), tuple(boxes), np.asarray(toward_camera), tuple(cuts), b0, cold,
                       found, solvable, rho, b, conv, dm, at)
        return self._finish(verify)

    def check(self) -> ProjectiveBatch:
        """Check the last :meth:`fit`'s roots to be the scalar fit's, as ``fit(verify=True)`` does."""
        return self if self.state_ is None else self._finish(True)

    def _finish(self, verify: bool) -> ProjectiveBatch:
        """Take the converged roots (checked, with ``verify``), solve the rest again from their scans,
        and what still fails with :class:`ProjectiveFit`."""
        landmarks, boxes, toward_camera, cuts, b0, cold, found, solvable, *solved = self.state_
        rho, b, conv, dm, at = (x.copy() for x in solved)
        self.slope_[:] = np.nan
        self.scalar_[:] = False
        good = self._accept(np.flatnonzero(solvable & conv), rho, b, dm, at, verify)
        # a warm start the view moved too far from gets a second go from the scan's crossing, so that
        # the answer does not depend on where Newton's method started
        again = np.flatnonzero(solvable & ~cold & ~good)
        if again.size:
            t, g = self._scan(again, b0[again], GRID)
            cell, _ = self._crossing(again, g, self._evaluate(*t)[1].reshape(-1, GRID))
            again, g = again[cell > 0], g[cell > 0]
            r2, b2, c2, d2, a2 = self._newton(again, self._cell_middle(g, cell[cell > 0]), b0[again].copy())
            rho[again], b[again], dm[again], at[again] = r2, b2, d2, a2
            good |= self._accept(again[c2], rho, b, dm, at, verify)
        self.range_[:], self.bearing_[:] = np.nan, np.nan
        self.range_[good], self.bearing_[good] = rho[good], b[good]
        # boxes ProjectiveFit finds no bracket for stay NaN; the others it solves alone
        settings = ProjectiveSettings(dimension=self.dimension, max_range=self.max_range, clip=self.clip_)
        for i in np.flatnonzero(found & ~good):
            fit = ProjectiveFit(landmarks[i], self.camera, boxes[i], float(b0[i]), toward_camera[i],
                                settings=settings, cut=cuts[i]).fit()
            self.range_[i], self.bearing_[i], self.slope_[i] = fit.range_, fit.bearing_, fit.slope_
            self.scalar_[i] = True
        return self

    def _accept(self, sol: np.ndarray, rho, b, dm, at, verify: bool) -> np.ndarray:
        """``(N,)`` True for the solved boxes taken: checked by :meth:`_verify`, or unchecked, their slopes
        from Newton's last derivative (a size's miss is ``1/s - 1/h``, so ``ds/drho = -s^2 dm/drho``)."""
        good = np.zeros(len(rho), bool)
        if verify:
            good[self._verify(sol, rho, b, dm)] = True
            return good
        size = self.edge_[sol] < 0
        self.slope_[sol] = np.where(size, -dm[sol] * at[sol] ** 2, dm[sol])
        good[sol] = True
        return good

    def _verify(self, sol: np.ndarray, rho, b, dm) -> np.ndarray:
        """The solved boxes whose solution stands, after one more Newton step, which must be below
        :data:`FINAL_TOL` of the range (the misses vanish there), and where the scan at its bearing
        brackets it as ProjectiveFit would (an edge: the far crossing on its grid; a size: the only
        crossing on a coarser one). Moves ``rho``, ``b`` by that step and sets the slopes."""
        if sol.size == 0:
            return sol
        r, bb, n = rho[sol], b[sol], len(sol)
        step = 1e-4 * r
        lo_s, hi_s = np.maximum(r - step, self.lo_[sol]), r + step
        edge = self.edge_[sol] >= 0
        (te, ge), (ts, gs) = self._scan(sol[edge], bb[edge], GRID), self._scan(sol[~edge], bb[~edge], CHECK)
        *jac, hr = self._jacobian_rows(sol, r, bb)
        fitted, miss, bm = self._evaluate(
            np.concatenate([jac[0], sol, sol, te[0], ts[0]]),
            np.concatenate([jac[1], lo_s, hi_s, te[1], ts[1]]),
            np.concatenate([jac[2], bb, bb, te[2], ts[2]]), bearing_rows=3 * n)
        k = 5 * n + edge.sum() * GRID
        cell = np.full(n, -1)
        cell[edge] = self._crossing(sol[edge], ge, miss[5 * n:k].reshape(-1, GRID))[0]
        cell[~edge] = self._crossing(sol[~edge], gs, miss[k:].reshape(-1, CHECK))[0]
        g = np.full((n, GRID), np.nan)
        g[edge], g[~edge, :CHECK] = ge, gs
        rows, c = np.arange(n), np.maximum(cell, 1)
        dr, db, _ = self._step(miss, bm, n, r, hr)
        with np.errstate(invalid="ignore"):
            fits = (np.abs(dr) <= FINAL_TOL * r) & (np.abs(db) <= FINAL_TOL / 10)
        inside = (cell > 0) & (g[rows, c] <= r) & (r <= g[rows, c - 1]) & fits
        rho[sol[inside]] += dr[inside]
        b[sol[inside]] += db[inside]
        self.slope_[sol] = (fitted[4 * n:5 * n] - fitted[3 * n:4 * n]) / (hi_s - lo_s)
        return sol[inside]
