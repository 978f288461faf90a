"""Maximum likelihood in pixel space: box heights, and bearings for the heading.

Symbols
-------
``p = (x, y)``, ``theta``  camera position (metres) and heading (radians)
``l_i``, ``d_i``      landmark ``i``'s map position and ``||p - l_i||``
``h_i``, ``k_i``      box height (px) and ``k_i = f_i H_i`` (px m), so that ``h_i = k_i / d_i``; where the
                      observation also carries a (centre-corrected) range ``D_i``, ``k_i = D_i h_i``
``sigma_h``           box-height noise (px); ``sigma_D`` range noise for ranges without a box (m)
``b_i``               bearing ``atan2(Y_i - y, X_i - x) - theta``, positive to the left
``fx``, ``sigma_u``   horizontal focal length and box-centre noise (px): ``u_i = cx - fx tan(b_i)``
``r_i``               normalised residual: ``(h_i - k_i / d_i) / sigma_h``, ``(D_i - d_i) / sigma_D``,
                      ``fx (tan b^_i - tan b_i) / sigma_u`` or ``(b_i - b^_i) / sigma_b``
``rho``, ``f``        robust loss and its scale (in sigmas): the cost is ``sum f^2 rho((r_i / f)^2)``

Nonlinear solves: ``backend="least_squares"`` is ``scipy.optimize.least_squares(method="trf",
loss=...)``. The default ``backend="minpack"`` minimises the same cost with the loss applied as a
residual transform ``r~ = sign(r) f sqrt(rho((r/f)^2))`` and MINPACK's Levenberg-Marquardt
(``scipy.optimize.leastsq``, the routine ``least_squares(method="lm")`` wraps): on these 2- and
3-unknown problems ``least_squares`` spends ~250 us per call in its Python wrapper, ``leastsq``
~50 us. The tests check that both backends find the same minimiser.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.optimize import least_squares, leastsq

from workbench.core.config import suggest
from workbench.core.site import Site

from ..observations import Observation
from .base import (
    Solver,
    SolverFailure,
    choose_mirror,
    geometry_or_fail,
    require_landmarks,
    unused_flag,
    wrap_angle,
)
from .linear import circle_candidates
from .uncertainty import DEFAULT_MAX_CONDITION

LOSSES = ("linear", "soft_l1", "huber", "cauchy")
_BACKENDS = ("minpack", "least_squares")


def robust(r: np.ndarray, loss: str, f: float) -> tuple[np.ndarray, np.ndarray]:
    """``(r~, dr~/dr)`` with ``r~^2 = f^2 rho((r/f)^2)``, ``rho`` scipy's loss (see the module docstring)."""
    if loss == "linear":
        return r, np.ones_like(r)
    z = (r / f) ** 2
    if loss == "soft_l1":
        s = np.sqrt(1 + z)
        c = np.sqrt(2 / (s + 1))  # rho = 2 (s - 1) = 2 z / (s + 1), without cancellation
        return r * c, 1 / (s * c)
    if loss == "huber":
        big = z > 1
        q = np.sqrt(np.where(big, 2 * np.sqrt(z) - 1, 1.0))
        return np.where(big, np.sign(r) * f * q, r), np.where(big, 1 / q, 1.0)
    # cauchy: rho = log(1 + z)
    ratio = np.where(z > 1e-12, np.sqrt(np.log1p(z) / np.maximum(z, 1e-300)), 1.0)
    return r * ratio, 1 / ((1 + z) * ratio)


class PixelModel:
    """Rows of a fit: box heights (pixel residuals) or ranges, and bearings (see the module docstring).

    Built from :func:`~.observations.observations_to_arrays`' layout, with ``sigma_u`` (px) and
    ``sigma_bearing`` (radians) for observations without their own bearing noise. :meth:`range_rows` and
    :meth:`bearing_rows` evaluate one pose; :meth:`stacked_rows` many at once, for the search's
    hypotheses (:mod:`workbench.localize.association.associator`).
    """

    def __init__(self, a: dict[str, np.ndarray], sigma_u: float, sigma_bearing: float) -> None:
        h, rng, fH = a["h_px"], a["range"], a["fH"]
        self.is_h = np.isfinite(h) & (np.isfinite(fH) | np.isfinite(rng))
        has_r = ~self.is_h & np.isfinite(rng)
        self.has_range = self.is_h | has_r
        sr = a["sigma_range"]
        self.unit_weight = bool((has_r & ~np.isfinite(sr)).any())
        with np.errstate(invalid="ignore"):
            self.k = np.where(np.isfinite(rng) & self.is_h, rng * h, fH)
        self.m = np.where(self.is_h, h, rng)
        self.s = np.where(self.is_h, a["sigma_h"], np.where(np.isfinite(sr), sr, 1.0))
        b = a["bearing"]
        self.has_b = np.isfinite(b)
        self.b = b
        self.fx = a["fx"]
        self.b_px = self.has_b & np.isfinite(self.fx)
        has_sb = np.isfinite(a["sigma_bearing"])
        with np.errstate(invalid="ignore"):
            # an observation's own bearing noise, in centre pixels where it has fx (ranging sets it
            # from the box); the solver's sigma_u or sigma_bearing where it has none
            sb_px = np.where(has_sb, a["sigma_bearing"] * self.fx / np.cos(b) ** 2, sigma_u)
        self.sb = np.where(np.isfinite(self.fx), sb_px, np.where(has_sb, a["sigma_bearing"], sigma_bearing))
        self.L = a["landmarks"]
        self.D = a["D"]
        self._freeze()

    def _freeze(self) -> None:
        """Row subsets, once: the residual functions run ~10 times per fit and must stay lean."""
        sel = self.has_range
        self._Lr, self._kr, self._mr, self._sr = self.L[sel], self.k[sel], self.m[sel], self.s[sel]
        self._hr = self.is_h[sel]
        self._kr = np.where(self._hr, self._kr, 0.0)
        self._all_h = bool(self._hr.all())
        sel = self.has_b
        self._Lb, self._bb, self._sbb = self.L[sel], self.b[sel], self.sb[sel]
        self._pxb = self.b_px[sel]
        self._fxb = np.where(self._pxb, self.fx[sel], 1.0)
        self._tanb = np.tan(self._bb)
        # every row a box height and a pixel bearing (the association search's rows): one pass serves both
        self._pixel_pairs = bool(
            self.has_range.all() and self.has_b.all() and self._all_h and self._pxb.all()
        )

    def range_rows(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised residuals ``(M,)`` of the range/height rows and their Jacobian ``(M, 2)``."""
        delta = p - self._Lr
        d2 = delta[:, 0] ** 2 + delta[:, 1] ** 2
        d = np.sqrt(d2)
        if self._all_h:  # the usual case, without the selects
            g = self._kr / d
            return (self._mr - g) / self._sr, (g / (d2 * self._sr))[:, None] * delta
        hr = self._hr
        r = (self._mr - np.where(hr, self._kr / d, d)) / self._sr
        dr = np.where(hr, self._kr / (d2 * d), -1 / d) / self._sr
        return r, dr[:, None] * delta

    def bearing_rows(self, p: np.ndarray, theta: float) -> tuple[np.ndarray, np.ndarray]:
        """Normalised bearing residuals ``(K,)`` (pixels where fx is known) and their Jacobian ``(K, 3)``."""
        delta = p - self._Lb
        d2 = delta[:, 0] ** 2 + delta[:, 1] ** 2
        bhat = wrap_angle(np.arctan2(-delta[:, 1], -delta[:, 0]) - theta)
        grad = np.column_stack([-delta[:, 1] / d2, delta[:, 0] / d2, -np.ones(len(d2))])
        px, fx = self._pxb, self._fxb
        # u_meas - u_pred = fx (tan bhat - tan b); in radians: b - bhat
        r = np.where(px, fx * (np.tan(bhat) - self._tanb), wrap_angle(self._bb - bhat)) / self._sbb
        dr = np.where(px, fx / np.cos(bhat) ** 2, -1.0) / self._sbb
        return r, dr[:, None] * grad

    def stacked_rows(self, P: np.ndarray, TH: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Range rows then bearing rows (:class:`RangeBearing`'s layout) at each pose ``P (H, 2)``,
        ``TH (H,)``: normalised residuals ``(H, M + K)`` and their Jacobian ``(H, M + K, 3)``, row ``h``
        equal to :meth:`range_rows` and :meth:`bearing_rows` at pose ``h``."""
        P, TH = np.asarray(P, dtype=float).reshape(-1, 2), np.asarray(TH, dtype=float).reshape(-1)
        if self._pixel_pairs:
            return self._pixel_pair_rows(P, TH)
        delta = P[:, None, :] - self._Lr  # (H, M, 2)
        d2 = delta[..., 0] ** 2 + delta[..., 1] ** 2
        d = np.sqrt(d2)
        if self._all_h:
            g = self._kr / d
            r1, dr1 = (self._mr - g) / self._sr, g / (d2 * self._sr)
        else:
            hr = self._hr
            r1 = (self._mr - np.where(hr, self._kr / d, d)) / self._sr
            dr1 = np.where(hr, self._kr / (d2 * d), -1 / d) / self._sr
        db = P[:, None, :] - self._Lb  # (H, K, 2)
        d2b = db[..., 0] ** 2 + db[..., 1] ** 2
        bhat = wrap_angle(np.arctan2(-db[..., 1], -db[..., 0]) - TH[:, None])
        px, fx = self._pxb, self._fxb
        r2 = np.where(px, fx * (np.tan(bhat) - self._tanb), wrap_angle(self._bb - bhat)) / self._sbb
        dr2 = np.where(px, fx / np.cos(bhat) ** 2, -1.0) / self._sbb
        M = r1.shape[1]
        J = np.zeros((len(P), M + r2.shape[1], 3))
        J[:, :M, :2] = dr1[..., None] * delta
        J[:, M:, 0] = dr2 * (-db[..., 1] / d2b)
        J[:, M:, 1] = dr2 * (db[..., 0] / d2b)
        J[:, M:, 2] = -dr2
        return np.concatenate([r1, r2], axis=1), J

    def _pixel_pair_rows(self, P: np.ndarray, TH: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`stacked_rows` where every row has a box height and a pixel bearing: the same arithmetic
        on ``(H, N)`` arrays, the offsets to the landmarks computed once for both kinds of row."""
        dx, dy = P[:, :1] - self._Lr[:, 0], P[:, 1:] - self._Lr[:, 1]
        d2 = dx**2 + dy**2
        g = self._kr / np.sqrt(d2)
        dr1 = g / (d2 * self._sr)
        bhat = np.arctan2(-dy, -dx) - TH[:, None]  # unwrapped: tan and cos have the period
        fx = self._fxb
        r2 = fx * (np.tan(bhat) - self._tanb) / self._sbb
        dr2 = fx / np.cos(bhat) ** 2 / self._sbb
        N = dx.shape[1]
        J = np.zeros((len(P), 2 * N, 3))
        J[:, :N, 0], J[:, :N, 1] = dr1 * dx, dr1 * dy
        J[:, N:, 0], J[:, N:, 1], J[:, N:, 2] = dr2 * (-dy / d2), dr2 * (dx / d2), -dr2
        return np.concatenate([(self._mr - g) / self._sr, r2], axis=1), J

    def gate(self, p: np.ndarray, theta: float | None) -> np.ndarray:
        """Per observation, the largest absolute normalised residual (height or range, bearing), in sigmas."""
        return self.gate_batch(np.asarray(p)[None], None if theta is None else np.array([theta]))[0]

    def gate_batch(self, P: np.ndarray, TH: np.ndarray | None) -> np.ndarray:
        """:meth:`gate` for hypotheses ``P (H, 2)``, headings ``TH (H,)`` or None: ``(H, N)``."""
        e = np.zeros((len(P), len(self.L)))
        delta = P[:, None, :] - self._Lr
        d = np.sqrt((delta**2).sum(2))
        g = np.where(self._hr, self._kr / d, d)
        e[:, self.has_range] = np.abs(self._mr - g) / self._sr
        if TH is not None and self.has_b.any():
            delta = P[:, None, :] - self._Lb
            bhat = wrap_angle(np.arctan2(-delta[..., 1], -delta[..., 0]) - TH[:, None])
            eb = np.where(self._pxb, np.abs(self._fxb * (np.tan(bhat) - self._tanb)),
                          np.abs(wrap_angle(self._bb - bhat))) / self._sbb
            e[:, self.has_b] = np.maximum(e[:, self.has_b], eb)
        return e


_Model = PixelModel  # the name the solvers in this package import


def _check_loss(loss: str, f_scale: float, backend: str) -> None:
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {LOSSES}.{suggest(loss, LOSSES)} Got {loss!r} instead.")
    if not f_scale > 0:
        raise ValueError(f"f_scale must be positive. Got {f_scale!r} instead.")
    if backend not in _BACKENDS:
        raise ValueError(f"backend must be one of {_BACKENDS}. Got {backend!r} instead.")


RowsFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def _robust_fit(rows: RowsFn, x0: np.ndarray, loss: str, f: float, backend: str
                ) -> tuple[np.ndarray, np.ndarray, float]:
    """Minimise ``sum f^2 rho((r_i/f)^2)`` over ``x``; ``rows(x) -> (r, dr/dx)``, normalised residuals.

    Returns ``x``, the loss-weighted Jacobian ``dr~/dx`` at ``x`` (its ``J^T J`` is the information
    the inliers carry) and the cost ``sum r~^2``.
    """
    if backend == "least_squares":
        fit = least_squares(lambda x: rows(x)[0], x0, jac=lambda x: rows(x)[1], loss=loss, f_scale=f,
                            method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12)
        x = fit.x
        if fit.status <= 0:
            raise SolverFailure("no_solution", f"the least-squares solve did not converge: {fit.message}")
    else:
        cache: dict[str, np.ndarray] = {}

        def fun(x: np.ndarray) -> np.ndarray:
            r, J = rows(x)
            rt, g = robust(r, loss, f)
            cache["x"], cache["J"] = x.copy(), g[:, None] * J
            return rt

        def jac(x: np.ndarray) -> np.ndarray:
            if "x" in cache and np.array_equal(cache["x"], x):
                return cache["J"]
            r, J = rows(x)
            return robust(r, loss, f)[1][:, None] * J

        x, _, _, msg, ier = leastsq(fun, x0, Dfun=jac, xtol=1e-10, ftol=1e-10, full_output=True)
        if ier not in (1, 2, 3, 4):
            raise SolverFailure("no_solution", f"the least-squares solve did not converge: {msg}")
    r, J = rows(x)
    rt, g = robust(r, loss, f)
    return x, g[:, None] * J, float(rt @ rt)


class PixelMLE(Solver):
    """Maximum likelihood in pixel space: ``min_p sum_i rho(r_i^2)``, ``r_i = (h_i - k_i / d_i) / sigma_h``.

    Every detection counts, weighted by the model itself (``dh/dd = -k / d^2``: near landmarks count
    more). Observations with a range but no box height join with ``(D_i - d_i) / sigma_D``. Started
    from the nearest-reference linear solution; with two landmarks or collinear ones from both
    mirror points, resolved by the site (see :mod:`workbench.localize.solvers.base`).
    ``f_scale`` is in sigmas (the residuals are normalised). ``covariance_ = (J^T J)^-1`` of the
    normalised, loss-weighted residuals (the CRLB at the estimate); scaled by ``chi^2 / dof`` only where
    a range comes without its sigma. ``residuals_``: measured minus predicted (px for box heights,
    metres for ranges). ``candidates_``: the starting points.
    """

    min_landmarks = 2

    def __init__(self, loss: str = "soft_l1", f_scale: float = 3.0,
                 max_condition: float = DEFAULT_MAX_CONDITION, backend: str = "minpack") -> None:
        self.loss = loss
        self.f_scale = f_scale
        self.max_condition = max_condition
        self.backend = backend

    def _validate_params(self) -> None:
        _check_loss(self.loss, self.f_scale, self.backend)

    def _fit(self, obs: list[Observation], a: dict[str, np.ndarray], site: Site | None) -> None:
        model = PixelModel(a, 1.0, 1.0)
        require_landmarks(model.has_range, a, self.min_landmarks, "a box height or a range")
        self.used_ = model.has_range
        self.flags_ += unused_flag(model.has_range, "a box height or a range")
        sel = model.has_range
        starts, unique = circle_candidates(a["landmarks"][sel], a["D"][sel])
        if unique and _narrow(a["landmarks"][sel]):
            starts.append(_mirror(starts[0], a["landmarks"][sel]))
        self.candidates_ = np.array(starts)
        fits = [_robust_fit(model.range_rows, x0, self.loss, self.f_scale, self.backend) for x0 in starts]
        best, why = choose_mirror([f[0] for f in fits], [f[2] for f in fits], a, site)
        if best < 0:
            raise SolverFailure("degenerate", why)
        x, Jt, cost = fits[best]
        JtJ = Jt.T @ Jt
        geometry_or_fail(JtJ, self.max_condition)
        self.position_ = x
        self.covariance_ = np.linalg.inv(JtJ)
        r, _ = model.range_rows(x)
        self.residuals_ = r * model.s[sel]
        if model.unit_weight:
            dof = int(sel.sum()) - 2
            if dof > 0:
                self.covariance_ *= cost / dof
                self.flags_.append("sigma_range unknown: covariance scaled by the residual variance")
            else:  # two ranges fit exactly: a residual variance of 0 / 0 would claim a perfect fix
                self.covariance_ = np.full((2, 2), np.nan)
                self.flags_.append("sigma_range unknown and no redundancy: covariance unknown")
        self.cost_ = cost


def _narrow(L: np.ndarray, ratio: float = 0.15) -> bool:
    """Whether the landmarks lie nearly on one line, so that a mirror minimum is worth trying."""
    if len(L) < 3:
        return True
    c = L - L.mean(0)
    a, b, d = float(c[:, 0] @ c[:, 0]), float(c[:, 0] @ c[:, 1]), float(c[:, 1] @ c[:, 1])
    half_tr, root = 0.5 * (a + d), math.hypot(0.5 * (a - d), b)  # the scatter's eigenvalues = sv^2
    return bool(max(half_tr - root, 0.0) < ratio**2 * (half_tr + root))


def _mirror(p: np.ndarray, L: np.ndarray) -> np.ndarray:
    """``p`` reflected across the landmarks' principal line."""
    c = L.mean(0)
    e = np.linalg.svd(L - c)[2][0]
    v = p - c
    return c + 2 * (v @ e) * e - v


def rigid_alignment(q: np.ndarray, L: np.ndarray) -> tuple[np.ndarray, float]:
    """Kabsch/Umeyama in 2D without scale: ``p, theta`` minimising ``sum ||p + R(theta) q_i - l_i||^2``."""
    qc, lc = q - q.mean(0), L - L.mean(0)
    theta = math.atan2(float((qc[:, 0] * lc[:, 1] - qc[:, 1] * lc[:, 0]).sum()),
                       float((qc * lc).sum()))
    c, s = math.cos(theta), math.sin(theta)
    R = np.array([[c, -s], [s, c]])
    return L.mean(0) - R @ q.mean(0), theta


class RangeBearing(Solver):
    """Position and heading from box heights (or ranges) and bearings.

    Closed-form start: the camera-frame points ``q_i = D_i (cos b_i, sin b_i)`` aligned rigidly to the
    map points (:func:`rigid_alignment`). Refined by least squares over ``(x, y, theta)`` on the
    height residuals of :class:`PixelMLE` and the bearing residuals, in pixels
    ``(fx (tan b^_i - tan b_i)) / sigma_u`` where the observation has ``fx`` (the box centre
    ``u = cx - fx tan b``; ``sigma_u`` from the observation's ``sigma_bearing`` when it has one, else
    this solver's), else in radians ``(b_i - b^_i) / sigma_b`` (the observation's
    ``sigma_bearing``, else this solver's). ``heading_`` in ``(-pi, pi]``; ``covariance_`` is ``(3, 3)``
    over ``(x, y, theta)``. ``residuals_``: the height/range residuals (px or m), then the bearing ones
    (px or radians).
    """

    min_landmarks = 2
    estimates_heading = True

    def __init__(self, loss: str = "soft_l1", f_scale: float = 3.0, sigma_u: float = 1.0,
                 sigma_bearing: float = 0.005, max_condition: float = DEFAULT_MAX_CONDITION,
                 backend: str = "minpack") -> None:
        self.loss = loss
        self.f_scale = f_scale
        self.sigma_u = sigma_u
        self.sigma_bearing = sigma_bearing
        self.max_condition = max_condition
        self.backend = backend

    def _validate_params(self) -> None:
        _check_loss(self.loss, self.f_scale, self.backend)
        for name in ("sigma_u", "sigma_bearing"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive. Got {getattr(self, name)!r} instead.")

    def _stack(self, model: PixelModel, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r1, J1 = model.range_rows(x[:2])
        r2, J2 = model.bearing_rows(x[:2], x[2])
        J = np.zeros((len(r1) + len(r2), 3))
        J[: len(r1), :2] = J1
        J[len(r1):] = J2
        return np.concatenate([r1, r2]), J

    def _fit(self, obs: list[Observation], a: dict[str, np.ndarray], site: Site | None) -> None:
        model = PixelModel(a, self.sigma_u, self.sigma_bearing)
        both = model.has_range & model.has_b
        require_landmarks(both, a, 2, "both a range (or box height) and a bearing")
        used = model.has_range | model.has_b
        self.used_ = used
        self.flags_ += unused_flag(used, "a range, a box height or a bearing")
        D, b = a["D"][both], a["bearing"][both]
        q = np.column_stack([D * np.cos(b), D * np.sin(b)])
        p0, theta0 = rigid_alignment(q, a["landmarks"][both])
        self.candidates_ = np.array([[*p0, theta0]])
        x, Jt, cost = _robust_fit(lambda x: self._stack(model, x), np.array([*p0, theta0]), self.loss,
                                  self.f_scale, self.backend)
        JtJ = Jt.T @ Jt
        geometry_or_fail(JtJ, self.max_condition)
        self.position_ = x[:2]
        self.heading_ = float(wrap_angle(x[2]))
        self.covariance_ = np.linalg.inv(JtJ)
        r, _ = self._stack(model, x)
        scale = np.concatenate([model.s[model.has_range], model.sb[model.has_b]])
        self.residuals_ = r * scale  # measured minus predicted: px (or m), then px (or radians)
        if model.unit_weight:
            self.covariance_ *= cost / max(len(r) - 3, 1)
            self.flags_.append("sigma_range unknown: covariance scaled by the residual variance")
        self.cost_ = cost

