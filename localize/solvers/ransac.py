"""RANSAC over exhaustive minimal subsets, gated in noise sigmas, with local optimisation.

Symbols
-------
``m``          minimal subset size: 2 landmarks with bearings (position and heading), else 3
``e_ij``       hypothesis ``i``'s gate residual for observation ``j``: the largest of its height
               residual and bearing residual, each divided by its noise sigma (the observation's
               ``sigma_h``, its centre-pixel noise; ``sigma_range`` for a range without a box)
``t``          the gate, ``threshold`` (sigmas); MSAC score ``sum_j min(e_ij, t)^2``
"""

from __future__ import annotations

import itertools

import numpy as np

from workbench.core.site import Site

from ..observations import Observation
from .base import Solver, SolverFailure, require_landmarks
from .linear import circle_candidates, linear_ls_batch
from .pixel import PixelMLE, RangeBearing, _Model


class Ransac(Solver):
    """Exhaustive minimal subsets, inliers gated in sigmas, the inner solver refit on the inliers.

    Hypotheses: every pair of landmarks with bearings (rigid alignment: position and heading) when
    the inner solver is a :class:`RangeBearing`, else every triple (the radical centre of the three
    circles, or both mirror points for a collinear triple, then a few Gauss-Newton steps on the
    triple's pixel residuals). An observation is an inlier when its height residual and its bearing
    residual are within ``threshold`` sigmas of their noise (so with ``sigma_h = 1`` px, pixels; with
    a detector's noise model, a large box may miss by more pixels than a small one). Hypotheses are
    ranked by MSAC score (sum of ``min(e^2, t^2)``); the best ``n_local`` distinct ones are locally
    optimised (the inner solver refit on the inliers, which are gated again with the refit estimate,
    until the set no longer changes) and the best final score wins. ``solver=None`` picks
    ``RangeBearing()`` when every observation has a bearing, else ``PixelMLE()``.
    ``min_inliers=None`` means the minimal subset's size.

    Attributes: those of the inner solver (``position_``, ``heading_``, ``covariance_``...),
    ``inliers_`` (bool, per observation), ``residuals_`` (each observation's gate residual, sigmas),
    ``solver_`` (the fitted inner solver), ``n_hypotheses_``.
    """

    def __init__(self, solver: Solver | None = None, threshold: float = 3.0,
                 min_inliers: int | None = None, max_rounds: int = 5, n_local: int = 3) -> None:
        self.solver = solver
        self.threshold = threshold
        self.min_inliers = min_inliers
        self.max_rounds = max_rounds
        self.n_local = n_local

    def _validate_params(self) -> None:
        if not self.threshold > 0:
            raise ValueError(f"threshold must be positive. Got {self.threshold!r} instead.")
        for name, low in (("max_rounds", 1), ("n_local", 1), ("min_inliers", 1)):
            value = getattr(self, name)
            if value is not None and value < low:
                raise ValueError(f"{name} must be at least {low}. Got {value!r} instead.")
        if self.solver is not None and not isinstance(self.solver, PixelMLE | RangeBearing):
            raise ValueError(f"solver must be a PixelMLE or a RangeBearing. Got {self.solver!r} instead.")

    def _inner(self, a: dict[str, np.ndarray]) -> Solver:
        if self.solver is not None:
            return type(self.solver)(**self.solver.get_params())
        return RangeBearing() if np.isfinite(a["bearing"]).all() else PixelMLE()

    def _fit(self, obs: list[Observation], a: dict[str, np.ndarray], site: Site | None) -> None:
        proto = self._inner(a)
        with_b = isinstance(proto, RangeBearing)
        self.estimates_heading = with_b
        model = _Model(a, getattr(proto, "sigma_u", 1.0), getattr(proto, "sigma_bearing", 0.005))
        usable = model.has_range & (model.has_b if with_b else True)
        m = 2 if with_b else 3
        require_landmarks(usable, a, m, "a range (or box height)" + (" and a bearing" if with_b else ""))
        idx = np.flatnonzero(usable)
        S, P, TH = _pair_hypotheses(model, idx) if with_b else _triple_hypotheses(model, idx, site)
        self.n_hypotheses_ = len(S)
        if not len(S):
            raise SolverFailure("degenerate", f"no usable minimal subset among {len(idx)} landmarks")
        t = self.threshold
        errs = model.gate_batch(P, TH)
        member = np.zeros_like(errs, dtype=bool)
        np.put_along_axis(member, S, True, axis=1)
        start = (errs <= t) | member
        order = np.argsort(_msac(errs, t), kind="stable")
        need = m if self.min_inliers is None else self.min_inliers
        best, failure, tried = None, None, []
        for h in order:
            if len(tried) == self.n_local:
                break
            if any((start[h] == seen).all() for seen in tried):
                continue
            tried.append(start[h])
            result = self._local(proto, obs, model, start[h], site, need)
            if isinstance(result, SolverFailure):
                failure = failure or result
            elif best is None or result[0] < best[0]:
                best = result
        if best is None:
            raise failure or SolverFailure("no_solution", "no hypothesis survived")
        self._adopt(*best[1:], m)

    def _local(self, proto: Solver, obs: list[Observation], model: _Model, inl: np.ndarray,
               site: Site | None, need: int) -> tuple | SolverFailure:
        """Refit on the inliers and gate again until the set is stable: ``(score, inner, inl, e)``."""
        t = self.threshold
        for _ in range(self.max_rounds):
            if inl.sum() < need:
                return SolverFailure("no_solution", f"the best hypothesis has {int(inl.sum())} inliers, "
                                                    f"{need} needed (threshold {t:g} sigma)")
            inner = type(proto)(**proto.get_params())
            inner.fit([o for o, keep in zip(obs, inl) if keep], site)
            if inner.status_ != "ok":
                return SolverFailure(inner.status_, inner.message_)
            e = model.gate(inner.position_, inner.heading_)
            new = e <= t
            if (new == inl).all():
                break
            inl = new
        return float(_msac(e[None], t)[0]), inner, inl, e

    def _adopt(self, inner: Solver, inl: np.ndarray, e: np.ndarray, m: int) -> None:
        self.solver_ = inner
        self.position_, self.heading_ = inner.position_, inner.heading_
        self.covariance_ = inner.covariance_
        self.residuals_ = e
        self.inliers_ = inl
        self.flags_ = [f for f in inner.flags_ if not f.startswith("outside") and not f.startswith("inside")]
        out = np.flatnonzero(~inl)
        if len(out):
            self.flags_.append(f"rejected:{len(out)} outlier(s) (indices {out.tolist()})")
        if inl.sum() <= m:
            self.flags_.append("no_redundancy: the inliers fit exactly, outliers cannot be detected")


def _msac(errs: np.ndarray, t: float) -> np.ndarray:
    return (np.minimum(np.nan_to_num(errs, nan=np.inf), t) ** 2).sum(1)


def _pair_hypotheses(model: _Model, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rigid alignment of every pair with bearings: subsets ``(H, 2)``, ``p (H, 2)``, ``theta (H,)``."""
    S = np.array(list(itertools.combinations(idx, 2)), dtype=int).reshape(-1, 2)
    L = model.L[S]
    D, b = model.D[S], model.b[S]
    q = np.stack([D * np.cos(b), D * np.sin(b)], axis=2)
    qc, lc = q - q.mean(1, keepdims=True), L - L.mean(1, keepdims=True)
    th = np.arctan2((qc[..., 0] * lc[..., 1] - qc[..., 1] * lc[..., 0]).sum(1), (qc * lc).sum((1, 2)))
    c, s = np.cos(th), np.sin(th)
    qm = q.mean(1)
    P = L.mean(1) - np.column_stack([c * qm[:, 0] - s * qm[:, 1], s * qm[:, 0] + c * qm[:, 1]])
    keep = np.linalg.norm(L[:, 0] - L[:, 1], axis=1) > 1e-9
    return S[keep], P[keep], th[keep]


def _triple_hypotheses(model: _Model, idx: np.ndarray, site: Site | None
                       ) -> tuple[np.ndarray, np.ndarray, None]:
    """Every triple's position(s), refined on the triple's own residuals: ``(H, 3)``, ``(H, 2)``."""
    S = np.array(list(itertools.combinations(idx, 3)), dtype=int).reshape(-1, 3)
    P = linear_ls_batch(model.L[S], model.D[S], "nearest") if len(S) else np.zeros((0, 2))
    bad = ~np.isfinite(P).all(1)
    subsets, starts = list(S[~bad]), list(P[~bad])
    for sub in S[bad]:  # collinear triples: both mirror points, unless the site rules one out
        cands, _ = circle_candidates(model.L[sub], model.D[sub])
        for c in cands:
            if site is None or site.is_free(c[None])[0]:
                subsets.append(sub)
                starts.append(c)
    if not subsets:
        return np.zeros((0, 3), int), np.zeros((0, 2)), None
    S, P = np.array(subsets), np.array(starts)
    return S, _gauss_newton_rows(model, S, P), None


def _gauss_newton_rows(model: _Model, S: np.ndarray, P: np.ndarray, iters: int = 4) -> np.ndarray:
    """A few batched Gauss-Newton steps of each position on its own rows' height/range residuals."""
    L, k, m, s, ih = model.L[S], model.k[S], model.m[S], model.s[S], model.is_h[S]
    k = np.where(ih, k, 0.0)
    for _ in range(iters):
        delta = P[:, None, :] - L
        d2 = (delta**2).sum(2)
        d = np.sqrt(d2)
        r = (m - np.where(ih, k / d, d)) / s
        J = (np.where(ih, k / (d2 * d), -1 / d) / s)[..., None] * delta
        A = np.einsum("hni,hnj->hij", J, J) + 1e-12 * np.eye(2)
        g = np.einsum("hni,hn->hi", J, r)
        with np.errstate(invalid="ignore"):
            P = P - np.linalg.solve(A, g[..., None])[..., 0]
    return P

