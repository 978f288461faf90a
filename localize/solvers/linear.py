"""The linear trilateration methods of two reference works, and the circle geometry they share.

``linear_ls`` is the linear least squares of the paper "Efficient Relative Coordinate Inference for
Dynamic SLAM Exploiting Monocular Cameras" (eq. 4-7; here the relative-coordinate paper);
``three_circles`` is the three-circle trilateration of V. M. Salas Pacheco, "Trilateration-Based
Localization in Known Environments with Object Detection", M.S. thesis, University of South Florida,
2021 (here the Salas Pacheco thesis).

Symbols
-------
``l_i = (X_i, Y_i)``  landmark ``i``'s map position; ``D_i`` its measured range; ``d_i = ||p - l_i||``
``p = (x, y)``        camera position (metres)
``A x = b``           the linearised circle equations: differences of ``||p - l_i||^2 = D_i^2``
``G = db/dD``         how the right-hand side moves with the ranges (for the covariance)
``sigma_D``           range noise (m): given, else ``D^2 sigma_h / (f H)`` from the box height noise
"""

from __future__ import annotations

import math

import numpy as np

from workbench.core.site import Site

from ..observations import Observation
from .base import Solver, SolverFailure, require_landmarks, unused_flag

_RANK_TOL = 1e-9  # relative singular value below which the linear system counts as rank deficient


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
    """The relative-coordinate paper (eq. 4-7): ``x = argmin ||A x - b||`` on differenced circle equations.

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
    """The Salas Pacheco thesis: the three detections with the largest box height, their circles solved
    exactly.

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

