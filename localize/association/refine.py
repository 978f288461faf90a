"""The association search's refinement, batched over its hypotheses (numpy), and a fast free-floor test.

:class:`~.associator.Associator` refines its best few hypotheses by damped Gauss-Newton on the pixel
model of :class:`~.solvers.pixel.RangeBearing`; one hypothesis at a time, the numpy calls' overhead,
not the arithmetic, is the cost (a handful of rows each). Here every hypothesis' rows are stacked into
one :class:`~workbench.localize.solvers.pixel.PixelModel`, evaluated at every hypothesis' pose at once
(:meth:`~.solvers.pixel.PixelModel.stacked_rows`) and masked to its owner, so that one step costs what
one hypothesis' step did. Each hypothesis keeps its own damping, acceptance and stop, so the poses are
those of the one-at-a-time steps (:func:`gauss_newton_batch`).

:class:`FreeFloor` is :meth:`Site.is_free` (no margin) with the site's footprints and wall pieces held
as arrays: one vectorised test instead of one per landmark.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from workbench.core.camera import Camera
from workbench.core.site import Site
from workbench.core.walls import points_in_polygon

from ..solvers.base import wrap_angle
from ..solvers.pixel import PixelModel, robust
from .hypotheses import Rows, linearised_rows

FLOOR_STANDING = 1.0  # metres: a landmark whose bottom is lower blocks the floor (Site.is_free's rule)


@dataclass(frozen=True)
class FreeFloor:
    """Which floor points are free: on the floor, off the walls, outside floor-standing landmarks.

    Parameters
    ----------
    floor : ndarray (V, 2)
        The floor polygon.
    centres, cos, sin, half_width, half_depth : ndarray (F, 2), (F,) ...
        The floor-standing landmarks' footprints: centre, yaw's cosine and sine, half sizes.
    segments, half_thickness : ndarray (M, 2, 2), (M,)
        The walls' solid pieces (openings cut out) and their half thickness.
    """

    floor: np.ndarray
    centres: np.ndarray
    cos: np.ndarray
    sin: np.ndarray
    half_width: np.ndarray
    half_depth: np.ndarray
    segments: np.ndarray
    half_thickness: np.ndarray

    @classmethod
    def from_site(cls, site: Site) -> FreeFloor:
        low = [lm for lm in site.landmarks if lm.z < FLOOR_STANDING]
        pieces = [w.pieces(w.solid_intervals()) for w in site.walls]
        half = [np.full(len(p), w.thickness / 2) for p, w in zip(pieces, site.walls)]
        return cls(
            floor=np.asarray(site.floor, dtype=float),
            centres=np.array([lm.position for lm in low], dtype=float).reshape(-1, 2),
            cos=np.array([math.cos(lm.yaw) for lm in low], dtype=float),
            sin=np.array([math.sin(lm.yaw) for lm in low], dtype=float),
            half_width=np.array([lm.width / 2 for lm in low], dtype=float),
            half_depth=np.array([lm.depth / 2 for lm in low], dtype=float),
            segments=np.concatenate([np.zeros((0, 2, 2)), *pieces]),
            half_thickness=np.concatenate([np.zeros(0), *half]),
        )

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """``(N,) bool`` for points ``(N, 2)``, as :meth:`Site.is_free` (margin 0) answers; each test runs
        on the points the cheaper ones before it left free."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        free = points_in_polygon(pts, self.floor)
        if len(self.centres) and free.any():
            idx = np.flatnonzero(free)
            dx = pts[idx, None, 0] - self.centres[:, 0]
            dy = pts[idx, None, 1] - self.centres[:, 1]
            inside = (np.abs(dx * self.cos + dy * self.sin) <= self.half_width) & (
                np.abs(-dx * self.sin + dy * self.cos) <= self.half_depth
            )
            free[idx[inside.any(axis=1)]] = False
        if len(self.segments) and free.any():
            idx = np.flatnonzero(free)
            free[idx[self._on_a_wall(pts[idx])]] = False
        return free

    def _on_a_wall(self, pts: np.ndarray) -> np.ndarray:
        """Within a wall piece's half thickness of its centre line (:func:`segment_distance`, squared)."""
        a, ab = self.segments[:, 0], self.segments[:, 1] - self.segments[:, 0]
        px, py = pts[:, :1] - a[:, 0], pts[:, 1:] - a[:, 1]
        t = np.clip((px * ab[:, 0] + py * ab[:, 1]) / np.maximum((ab**2).sum(1), 1e-300), 0.0, 1.0)
        ex, ey = px - t * ab[:, 0], py - t * ab[:, 1]
        return (ex * ex + ey * ey <= self.half_thickness**2).any(axis=1)


def linearised_batch(
    rows: Rows, sels: Sequence[np.ndarray], X: np.ndarray, camera: Camera, site: Site
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Every hypothesis' rows ``sels[k]`` linearised at its pose ``X[k]`` (:func:`~.hypotheses.linearised`),
    stacked: ``(arrays, owner (N,), ok (H,))``; a hypothesis with fewer than two projecting rows is not ok
    and has no rows."""
    owner = np.repeat(np.arange(len(sels)), [len(s) for s in sels])
    sel = np.concatenate([np.zeros(0, int), *sels]).astype(int)
    a = linearised_rows(rows, sel, X[owner, :2], X[owner, 2], camera, site)
    owner = owner[a.pop("kept")]
    ok = np.bincount(owner, minlength=len(sels)) >= 2
    keep = ok[owner]
    if not keep.all():
        a = {k: v[keep] for k, v in a.items()}
        owner = owner[keep]
    return a, owner, ok


def with_prior_batch(
    prior: Sequence[float | None] | None, r: np.ndarray, J: np.ndarray, X: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~.hypotheses.with_prior` for hypotheses ``X (H, 3)``: ``r (H, N)``, ``J (H, N, 3)``."""
    if prior is None:
        return r, J
    x0, y0, th0, sxy, sth = prior
    pr = [(X[:, 0] - x0) / sxy, (X[:, 1] - y0) / sxy]
    pj = [[1 / sxy, 0.0, 0.0], [0.0, 1 / sxy, 0.0]]
    if th0 is not None:
        pr.append(wrap_angle(X[:, 2] - th0) / sth)
        pj.append([0.0, 0.0, 1 / sth])
    rows = np.broadcast_to(np.array(pj), (len(X), len(pj), 3))
    return np.concatenate([r, np.stack(pr, axis=1)], axis=1), np.concatenate([J, rows], axis=1)


@dataclass(frozen=True)
class BatchFit:
    """The robust pixel fit of every hypothesis: poses ``X (H, 3)``; ``J[k]``, hypothesis ``k``'s
    loss-weighted Jacobian (its own rows, then the prior's)."""

    X: np.ndarray
    J: list[np.ndarray]


def gauss_newton_batch(
    a: dict[str, np.ndarray],
    owner: np.ndarray,
    X0: np.ndarray,
    *,
    prior: Sequence[float | None] | None,
    loss: str,
    f_scale: float,
    steps: int = 8,
) -> BatchFit:
    """Damped Gauss-Newton on each hypothesis' rows (``owner``), all hypotheses in one numpy pass a step.

    Per hypothesis as :meth:`~.associator.Associator` did one at a time: Levenberg damping ``lam``
    (``1e-6``, times 0.1 on a step that lowers the cost, else times 10) and a stop once a step moves less
    than ``1e-7``; a hypothesis that stopped keeps its pose while the others go on.
    """
    model = PixelModel(a, 1.0, 0.005)
    H = len(X0)
    mine = owner[None, :] == np.arange(H)[:, None]
    mask = np.concatenate([mine[:, model.has_range], mine[:, model.has_b]], axis=1).astype(float)

    def stacked(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r, J = model.stacked_rows(X[:, :2], X[:, 2])
        rt, g = robust(r * mask, loss, f_scale)
        return with_prior_batch(prior, rt, (g * mask)[..., None] * J, X)

    X = np.asarray(X0, dtype=float).copy()
    lam, active = np.full(H, 1e-6), np.ones(H, dtype=bool)
    r, J = stacked(X)
    eye = np.eye(3)
    for _ in range(steps):
        Jt = J.transpose(0, 2, 1)
        A = Jt @ J
        damped = A + lam[:, None, None] * eye * (np.diagonal(A, axis1=1, axis2=2)[:, None, :] + 1e-12)
        if not active.all():  # a finished hypothesis takes no step (and cannot make the solve fail)
            damped[~active] = eye
        rhs = -(Jt @ r[..., None])
        try:
            dx = np.linalg.solve(damped, rhs)[..., 0]
        except np.linalg.LinAlgError:
            dx = (np.linalg.pinv(damped) @ rhs)[..., 0]
        if not active.all():
            dx[~active] = 0.0
        r2, J2 = stacked(X + dx)
        better = active & ((r2 * r2).sum(1) <= (r * r).sum(1))
        if better.all():  # the usual step: every hypothesis' cost went down
            X, r, J = X + dx, r2, J2
        else:
            X[better] += dx[better]
            r[better], J[better] = r2[better], J2[better]
        lam = np.where(better, lam * 0.1, np.where(active, lam * 10, lam))
        active &= ~(better & (np.abs(dx).max(1) < 1e-7))
        if not active.any():
            break
    own = np.concatenate([mask.astype(bool), np.ones((H, J.shape[1] - mask.shape[1]), bool)], axis=1)
    return BatchFit(X, [J[k][own[k]] for k in range(H)])
