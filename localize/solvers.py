"""Trilateration solvers: the two reference works' methods and the estimators the measurements support.

Symbols
-------
``p = (x, y)``   camera position (metres); ``theta`` its heading (radians, counter-clockwise from +x)
``l_i = (X_i, Y_i)``  landmark ``i``'s map position; ``D_i`` its measured range; ``d_i = ||p - l_i||``
``h_i``          box height (px); ``k_i = f_i H_i`` (px m) so that ``h_i = k_i / d_i``; where the
                 observation also carries a (centre-corrected) range, ``k_i = D_i h_i``
``sigma_h``      box-height noise (px); ``sigma_D`` range noise (m)
``b_i``          bearing, ``atan2(Y_i - y, X_i - x) - theta``, positive to the left
``fx``, ``sigma_u``  horizontal focal length and box-centre noise (px); ``u_i = cx - fx tan(b_i)``
``A x = b``      the linearised circle equations (differences of ``||p - l_i||^2 = D_i^2``)

Solvers (``SOLVERS`` maps the CLI names):

==============  ===============  ===============================================================
name            class            what it does
==============  ===============  ===============================================================
linear_ls       LinearLS         reference work 1: least squares on cyclic (or nearest) differences
three_circles   ThreeCircles     reference work 2: exact solution of the three tallest boxes' circles
region          Region           reference work 1: error-bounded region, its densest cluster
pixel_mle       PixelMLE         maximum likelihood on box heights (px), robust loss
range_bearing   RangeBearing     heights and bearings: position and heading
ransac          Ransac           exhaustive minimal subsets gated in pixels, refit on the inliers
==============  ===============  ===============================================================

See :mod:`workbench.localize.solvers_base` for the fitted attributes, the status vocabulary and the
floor policy.

Nonlinear solves: ``backend="least_squares"`` is ``scipy.optimize.least_squares(method="trf",
loss=...)``. The default ``backend="minpack"`` minimises the same cost ``sum f^2 rho((r_i/f)^2)`` with
the robust loss applied as a residual transform ``r~ = sign(r) f sqrt(rho((r/f)^2))`` and MINPACK's
Levenberg-Marquardt (``scipy.optimize.leastsq``, the routine ``least_squares(method="lm")`` wraps):
on these 2- and 3-unknown problems ``least_squares`` spends ~250 us per call in its Python wrapper,
``leastsq`` ~50 us. The tests check that both backends find the same minimiser.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.optimize import least_squares, leastsq

from ..config import suggest
from ..errors import ConfigError
from ..site import Site
from .observations import Observation
from .region import Region
from .solvers_base import (
    LocalizationError,
    Solver,
    SolverFailure,
    choose_mirror,
    geometry_or_fail,
    require_landmarks,
    unused_flag,
    wrap_angle,
)
from .uncertainty import DEFAULT_MAX_CONDITION

__all__ = [
    "SOLVERS",
    "LinearLS",
    "LocalizationError",
    "PixelMLE",
    "RangeBearing",
    "Ransac",
    "Region",
    "Solver",
    "ThreeCircles",
    "circle_candidates",
    "linear_ls_batch",
    "localize",
    "make_solver",
]

_LOSSES = ("linear", "soft_l1", "huber", "cauchy")
_BACKENDS = ("minpack", "least_squares")
_RANK_TOL = 1e-9  # relative singular value below which the linear system counts as rank deficient


# --- the linear circle equations -----------------------------------------------------------


def _linear_system(L: np.ndarray, D: np.ndarray, reference: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A (M, 2)``, ``b (M,)`` and ``G = db/dD (M, N)`` of the differenced circle equations."""
    n = len(L)
    sq = (L**2).sum(1)
    if reference == "cyclic":
        i, j = np.arange(n), np.roll(np.arange(n), -1)
    else:  # nearest: every other landmark against the one with the smallest range
        k = int(np.argmin(D))
        j = np.array([m for m in range(n) if m != k], dtype=int)
        i = np.full(len(j), k)
    A = 2 * (L[j] - L[i])
    b = D[i] ** 2 - D[j] ** 2 + sq[j] - sq[i]
    G = np.zeros((len(i), n))
    rows = np.arange(len(i))
    G[rows, i] += 2 * D[i]
    G[rows, j] -= 2 * D[j]
    return A, b, G


def _solve_linear(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool]:
    x, _, _, sv = np.linalg.lstsq(A, b, rcond=None)
    full = len(sv) == 2 and sv[1] > _RANK_TOL * sv[0]
    return x, bool(full)


def linear_ls_batch(landmarks: np.ndarray, ranges: np.ndarray, reference: str = "cyclic") -> np.ndarray:
    """:class:`LinearLS` for a batch: landmarks ``(B, N, 2)``, ranges ``(B, N)`` -> positions ``(B, 2)``.

    Solved by batched QR (least squares without forming ``(A^T A)^-1``); a rank-deficient pose
    (collinear landmarks) gives NaN.
    """
    L = np.asarray(landmarks, dtype=float)
    D = np.asarray(ranges, dtype=float)
    if L.ndim != 3 or L.shape[2] != 2 or D.shape != L.shape[:2]:
        raise ValueError(f"landmarks must be (B, N, 2) and ranges (B, N). Got {L.shape} and {D.shape}.")
    if L.shape[1] < 3:
        raise ValueError(f"3 landmarks needed, {L.shape[1]} given.")
    sq = (L**2).sum(2)
    if reference == "cyclic":
        Lj, Dj, sqj = np.roll(L, -1, 1), np.roll(D, -1, 1), np.roll(sq, -1, 1)
        A = 2 * (Lj - L)
        b = D**2 - Dj**2 + sqj - sq
    elif reference == "nearest":
        k = np.argmin(D, axis=1)
        bi = np.arange(len(D))
        A = 2 * (L - L[bi, k][:, None])
        b = D[bi, k][:, None] ** 2 - D**2 + sq - sq[bi, k][:, None]  # the reference's own row is 0 = 0
    else:
        raise ValueError(f"reference must be 'cyclic' or 'nearest'. Got {reference!r} instead.")
    Q, R = np.linalg.qr(A)
    y = np.einsum("bnk,bn->bk", Q, b)
    r00, r01, r11 = R[:, 0, 0], R[:, 0, 1], R[:, 1, 1]
    ok = np.abs(r11) > _RANK_TOL * np.maximum(np.abs(r00), np.abs(r01))
    with np.errstate(divide="ignore", invalid="ignore"):
        y1 = np.where(ok, y[:, 1] / r11, np.nan)
        y0 = (y[:, 0] - r01 * y1) / r00
    return np.column_stack([y0, y1])


def circle_candidates(L: np.ndarray, D: np.ndarray) -> tuple[list[np.ndarray], bool]:
    """Starting positions from ranges: the nearest-reference linear solution, or a mirror pair.

    With two landmarks, or collinear ones, the circles meet in two points mirrored across the
    landmarks' line; both are returned, with ``False`` (ambiguous). ``True`` means one solution.
    """
    A, b, _ = _linear_system(L, D, "nearest")
    x, full = _solve_linear(A, b)
    if full:
        return [x], True
    centre = L.mean(0)
    _, _, vt = np.linalg.svd(L - centre)
    e, nrm = vt[0], np.array([-vt[0][1], vt[0][0]])
    t = (L - centre) @ e
    k = int(np.argmin(D))
    o = np.arange(len(L)) != k
    # (s - t_i)^2 + w^2 = D_i^2, differenced against the nearest: linear in s
    a1 = 2 * (t[o] - t[k])
    b1 = D[k] ** 2 - D[o] ** 2 + t[o] ** 2 - t[k] ** 2
    s = float(a1 @ b1 / (a1 @ a1))
    w = math.sqrt(max(float(np.mean(D**2 - (s - t) ** 2)), 0.0))
    base = centre + s * e
    return [base + w * nrm, base - w * nrm], False


def _range_sigmas(a: dict[str, np.ndarray], D: np.ndarray) -> np.ndarray:
    """Per-row range sigma: given, else from the pixel noise ``D^2 sigma_h / (f H)``, else NaN."""
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(np.isfinite(a["range"]) & np.isfinite(a["h_px"]), a["range"] * a["h_px"], a["fH"])
        from_px = D**2 * a["sigma_h"] / k
    return np.where(np.isfinite(a["sigma_range"]), a["sigma_range"], from_px)


def _propagate(Ainv: np.ndarray, G: np.ndarray, sigma: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """First-order covariance ``A^+ G diag(sigma^2) G^T A^+T``; unknown sigmas from the residual spread."""
    if not np.isfinite(sigma).all():
        dof = max(len(residual) - 2, 1)
        fallback = math.sqrt(float(residual @ residual) / dof)
        sigma = np.where(np.isfinite(sigma), sigma, fallback)
    M = Ainv @ G
    return (M * sigma**2) @ M.T


def _range_residuals(p: np.ndarray, L: np.ndarray, D: np.ndarray) -> np.ndarray:
    return D - np.linalg.norm(p - L, axis=1)


class LinearLS(Solver):
    """Reference work 1: ``x = argmin ||A x - b||`` on differenced circle equations.

    ``reference="cyclic"``: row ``i`` pairs ``l_i`` with ``l_{i+1}`` (the last with the first),
    ``A_i = 2 (X_{i+1} - X_i, Y_{i+1} - Y_i)``,
    ``b_i = D_i^2 - D_{i+1}^2 + X_{i+1}^2 - X_i^2 + Y_{i+1}^2 - Y_i^2``;
    with noisy ranges its answer depends on the order of the landmarks. ``"nearest"``: every landmark
    against the one with the smallest range (order-invariant). Uses ``range``, else ``f H / h``.

    Attributes: ``position_``, ``covariance_`` (first-order propagation of the range noise through
    ``A^+``), ``residuals_`` (``D_i - d_i``, metres), ``used_``, ``status_``, ``message_``, ``flags_``.
    """

    def __init__(self, reference: str = "cyclic") -> None:
        self.reference = reference

    def _validate_params(self) -> None:
        if self.reference not in ("cyclic", "nearest"):
            raise ValueError(f"reference must be 'cyclic' or 'nearest'. Got {self.reference!r} instead.")

    def _fit(self, obs: list[Observation], a: dict[str, np.ndarray], site: Site | None) -> None:
        usable = np.isfinite(a["D"])
        require_landmarks(usable, a, 3, "a range or a box height")
        self.used_ = usable
        self.flags_ += unused_flag(usable, "a range or a box height")
        L, D = a["landmarks"][usable], a["D"][usable]
        A, b, G = _linear_system(L, D, self.reference)
        x, full = _solve_linear(A, b)
        if not full:
            raise SolverFailure("degenerate", "the landmarks are collinear: the linear system has rank 1")
        self.position_ = x
        self.residuals_ = _range_residuals(x, L, D)
        sub = {k: v[usable] for k, v in a.items()}
        self.covariance_ = _propagate(np.linalg.pinv(A), G, _range_sigmas(sub, D), self.residuals_)


class ThreeCircles(Solver):
    """Reference work 2: the three detections with the largest box height, their circles solved exactly.

    Differencing the three circle equations against the first gives a 2x2 linear system whose
    solution is the radical centre: exact when the ranges are consistent, the same whichever circle
    is the reference. Without box heights the three smallest ranges are used. Collinear centres are
    ``degenerate``. Attributes as :class:`LinearLS`; ``used_`` marks the three.
    """

    def __init__(self, min_sin_angle: float = 1e-6) -> None:
        self.min_sin_angle = min_sin_angle

    def _fit(self, obs: list[Observation], a: dict[str, np.ndarray], site: Site | None) -> None:
        usable = np.isfinite(a["D"])
        require_landmarks(usable, a, 3, "a range or a box height")
        idx = np.flatnonzero(usable)
        h = a["h_px"][idx]
        key = -h if np.isfinite(h).all() else a["D"][idx]
        chosen = idx[np.argsort(key, kind="stable")[:3]]
        self.used_ = np.zeros(len(obs), bool)
        self.used_[chosen] = True
        L, D = a["landmarks"][chosen], a["D"][chosen]
        A, b, G = _linear_system(L, D, "nearest")
        sin = abs(np.linalg.det(A)) / max(np.linalg.norm(A[0]) * np.linalg.norm(A[1]), 1e-300)
        if sin < self.min_sin_angle:
            raise SolverFailure("degenerate", "the three landmarks are collinear (or coincide)")
        x = np.linalg.solve(A, b)
        self.position_ = x
        self.residuals_ = _range_residuals(x, L, D)
        sub = {k: v[chosen] for k, v in a.items()}
        self.covariance_ = _propagate(np.linalg.inv(A), G, _range_sigmas(sub, D), self.residuals_)


# --- the pixel measurement model ------------------------------------------------------------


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


class _Model:
    """Rows of a fit: box heights (pixel residuals) or ranges, and bearings (see the module docstring)."""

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
        self.sb = np.where(np.isfinite(self.fx), sigma_u, np.where(np.isfinite(a["sigma_bearing"]),
                                                                   a["sigma_bearing"], sigma_bearing))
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

    def gate(self, p: np.ndarray, theta: float | None) -> np.ndarray:
        """Per observation, the largest absolute residual in pixels (sigma units for range-only rows)."""
        return self.gate_batch(np.asarray(p)[None], None if theta is None else np.array([theta]))[0]

    def gate_batch(self, P: np.ndarray, TH: np.ndarray | None) -> np.ndarray:
        """:meth:`gate` for hypotheses ``P (H, 2)``, headings ``TH (H,)`` or None: ``(H, N)``."""
        e = np.zeros((len(P), len(self.L)))
        delta = P[:, None, :] - self._Lr
        d = np.sqrt((delta**2).sum(2))
        g = np.where(self._hr, self._kr / d, d)
        scale = np.where(self._hr, 1.0, 1 / self._sr)  # px for box heights, sigmas for ranges
        e[:, self.has_range] = np.abs(self._mr - g) * scale
        if TH is not None and self.has_b.any():
            delta = P[:, None, :] - self._Lb
            bhat = wrap_angle(np.arctan2(-delta[..., 1], -delta[..., 0]) - TH[:, None])
            eb = np.where(self._pxb, np.abs(self._fxb * (np.tan(bhat) - self._tanb)),
                          np.abs(wrap_angle(self._bb - bhat)) / self._sbb)
            e[:, self.has_b] = np.maximum(e[:, self.has_b], eb)
        return e


def _check_loss(loss: str, f_scale: float, backend: str) -> None:
    if loss not in _LOSSES:
        raise ValueError(f"loss must be one of {_LOSSES}.{suggest(loss, _LOSSES)} Got {loss!r} instead.")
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
    mirror points, resolved by the site (see :mod:`workbench.localize.solvers_base`).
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
        model = _Model(a, 1.0, 1.0)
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
            self.covariance_ *= cost / max(int(sel.sum()) - 2, 1)
            self.flags_.append("sigma_range unknown: covariance scaled by the residual variance")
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
    ``u = cx - fx tan b``), else in radians ``(b_i - b^_i) / sigma_b`` (the observation's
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

    def _stack(self, model: _Model, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r1, J1 = model.range_rows(x[:2])
        r2, J2 = model.bearing_rows(x[:2], x[2])
        J = np.zeros((len(r1) + len(r2), 3))
        J[: len(r1), :2] = J1
        J[len(r1):] = J2
        return np.concatenate([r1, r2]), J

    def _fit(self, obs: list[Observation], a: dict[str, np.ndarray], site: Site | None) -> None:
        model = _Model(a, self.sigma_u, self.sigma_bearing)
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


# --- RANSAC ---------------------------------------------------------------------------------


class Ransac(Solver):
    """Exhaustive minimal subsets, inliers gated in pixels, the inner solver refit on the inliers.

    Hypotheses: every pair of landmarks with bearings (rigid alignment: position and heading) when
    the inner solver is a :class:`RangeBearing`, else every triple (the radical centre of the three
    circles, or both mirror points for a collinear triple, then a few Gauss-Newton steps on the
    triple's pixel residuals). An observation is an inlier when its height residual and its bearing
    residual are within ``threshold_px`` (sigma units for a range with no box). Hypotheses are
    ranked by MSAC score (sum of ``min(e^2, t^2)``); the best ``n_local`` distinct ones are locally
    optimised (the inner solver refit on the inliers, which are gated again with the refit estimate,
    until the set no longer changes) and the best final score wins. ``solver=None`` picks
    ``RangeBearing()`` when every observation has a bearing, else ``PixelMLE()``.
    ``min_inliers=None`` means the minimal subset's size.

    Attributes: those of the inner solver (``position_``, ``heading_``, ``covariance_``...),
    ``inliers_`` (bool, per observation), ``residuals_`` (each observation's gate residual, px),
    ``solver_`` (the fitted inner solver), ``n_hypotheses_``.
    """

    def __init__(self, solver: Solver | None = None, threshold_px: float = 3.0,
                 min_inliers: int | None = None, max_rounds: int = 5, n_local: int = 3) -> None:
        self.solver = solver
        self.threshold_px = threshold_px
        self.min_inliers = min_inliers
        self.max_rounds = max_rounds
        self.n_local = n_local

    def _validate_params(self) -> None:
        if not self.threshold_px > 0:
            raise ValueError(f"threshold_px must be positive. Got {self.threshold_px!r} instead.")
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
        t = self.threshold_px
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
        t = self.threshold_px
        for _ in range(self.max_rounds):
            if inl.sum() < need:
                return SolverFailure("no_solution", f"the best hypothesis has {int(inl.sum())} inliers, "
                                                    f"{need} needed (threshold {t:g} px)")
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


# --- registry and the single-call API --------------------------------------------------------

SOLVERS: dict[str, type[Solver]] = {
    "linear_ls": LinearLS,
    "three_circles": ThreeCircles,
    "region": Region,
    "pixel_mle": PixelMLE,
    "range_bearing": RangeBearing,
    "ransac": Ransac,
}


def make_solver(name: str, **params: Any) -> Solver:
    """A solver by its CLI name; unknown names and parameters are refused with the nearest valid ones."""
    if name not in SOLVERS:
        raise ConfigError(f"unknown solver {name!r}.{suggest(name, SOLVERS)} Valid: {', '.join(SOLVERS)}",
                          field="solver", show_value=False)
    cls = SOLVERS[name]
    valid = cls._param_names()
    for k in params:
        if k not in valid:
            raise ConfigError(f"solver {name!r} has no parameter {k!r}.{suggest(k, valid)} "
                              f"Valid: {', '.join(valid) or '(none)'}", field=k, show_value=False)
    if name == "ransac" and isinstance(params.get("solver"), str):
        params["solver"] = make_solver(params["solver"])
    return cls(**params)


def localize(observations: Sequence[Observation], solver: str | Solver = "pixel_mle",
             site: Site | None = None, **params: Any) -> Solver:
    """Fit one pose and return the fitted solver; raises :class:`LocalizationError` on any failure."""
    est = make_solver(solver, **params) if isinstance(solver, str) else solver.set_params(**params)
    return est.fit(observations, site, raise_on_failure=True)
