"""How well a set of detections can place the camera: Fisher information, Cramer-Rao bound, GDOP, ellipses.

Symbols
-------
``p = (x, y)``       camera position (metres); ``theta`` its heading (radians)
``l_i``              landmark ``i``'s map position; ``d_i = ||p - l_i||`` the true range
``u_i``              unit vector from landmark ``i`` to the camera, ``(p - l_i) / d_i``
``f_i H_i``          focal length (px) times real height (m): the box height is ``h_i = f_i H_i / d_i``
``sigma_h``          box-height noise (px); ``sigma_D`` range noise (m) for ranges from another sensor
``b_i``              bearing, ``atan2(l_i,y - y, l_i,x - x) - theta``, positive to the left
``fx``, ``sigma_u``  horizontal focal length and box-centre noise (px): ``u_i = cx - fx tan(b_i)``
``sigma_b``          bearing noise (radians), used where no ``fx`` is known
``J``                Fisher information: the sum over measurements of ``g g^T / sigma^2`` with ``g``
                     the gradient of the predicted measurement w.r.t. the unknowns

For box heights ``g = -(f H / d^2) u``, so ``J = sum_i (f_i H_i)^2 / (sigma_h^2 d_i^4) u_i u_i^T``: a near
landmark counts with the fourth power of its closeness. A bearing adds
``g = (dy / d^2, -dx / d^2, -1)`` (``dx, dy`` from camera to landmark; the last entry is ``d b / d theta``),
weighted by ``(fx / cos^2 b)^2 / sigma_u^2`` in pixels or ``1 / sigma_b^2`` in radians.
``J^-1`` is the Cramer-Rao lower bound (CRLB) on the covariance of any unbiased estimator;
``sqrt(tr J^-1)`` over its position block bounds the RMS position error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from workbench.core.config import require

#: Above this condition number of the position information the geometry counts as degenerate
#: (collinear with the camera, or so narrow that one error axis is 1000x the other).
DEFAULT_MAX_CONDITION = 1e6


def _per_row(value: float | np.ndarray | None, n: int) -> np.ndarray:
    if value is None:
        return np.full(n, np.nan)
    return np.broadcast_to(np.asarray(value, dtype=float), (n,)).astype(float)


@dataclass(frozen=True, eq=False)
class ObservationModel:
    """What each landmark's observation tells about the pose, for :func:`fisher_information`.

    Every field is a scalar (all landmarks) or one value per landmark.

    Parameters
    ----------
    fH : array or None, default=None
        ``f_i H_i`` (focal length times the landmark's height, pixels times site units): the
        landmark contributes its box height where it is finite, else its range.
    sigma_h : float or array, default=1.0
        Box height noise in pixels.
    sigma_range : float or array or None, default=None
        Range noise in site units, where ``fH`` is not finite.
    bearing_rows : array of bool or None, default=None
        The landmarks that add a bearing when a heading is given (None: all).
    fx : float or array or None, default=None
        Focal length in pixels: a bearing is measured in pixels where it is finite.
    sigma_u : float or array, default=1.0
        Box centre noise in pixels (bearings in pixels).
    sigma_bearing : float or array or None, default=None
        Bearing noise in radians, where ``fx`` is not finite.
    """

    fH: np.ndarray | None = None
    sigma_h: float | np.ndarray = 1.0
    sigma_range: float | np.ndarray | None = None
    bearing_rows: np.ndarray | None = None
    fx: float | np.ndarray | None = None
    sigma_u: float | np.ndarray = 1.0
    sigma_bearing: float | np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("sigma_h", "sigma_range", "sigma_u", "sigma_bearing"):
            value = getattr(self, name)
            if value is not None and np.ndim(value) == 0:
                require(not float(value) < 0, name, "be non-negative", value)


def fisher_information(
    position: np.ndarray,
    landmarks: np.ndarray,
    model: ObservationModel,
    *,
    heading: float | None = None,
) -> np.ndarray:
    """The Fisher information ``J`` at ``position`` ``(2,)`` from landmarks ``(N, 2)``.

    Each landmark contributes its box height where ``model.fH`` (``f_i H_i``) is finite, else its
    range where ``model.sigma_range`` is finite. With ``heading`` given, ``J`` is ``(3, 3)`` over
    ``(x, y, theta)`` and every landmark in ``model.bearing_rows`` (bool mask, all by default) adds a
    bearing: in pixels where ``model.fx`` is finite, else in radians with ``model.sigma_bearing``.
    """
    m = model
    fH, sigma_h, sigma_range, bearing_rows = m.fH, m.sigma_h, m.sigma_range, m.bearing_rows
    fx, sigma_u, sigma_bearing = m.fx, m.sigma_u, m.sigma_bearing
    p = np.asarray(position, dtype=float)[:2]
    lm = np.asarray(landmarks, dtype=float).reshape(-1, 2)
    n = len(lm)
    delta = p - lm  # camera - landmark
    d2 = np.maximum((delta**2).sum(1), 1e-300)
    d = np.sqrt(d2)
    u = delta / d[:, None]
    fh, sh, sr = _per_row(fH, n), _per_row(sigma_h, n), _per_row(sigma_range, n)
    w_range = np.where(np.isfinite(fh), fh**2 / (sh**2 * d2**2), 1.0 / sr**2)
    w_range = np.where(np.isfinite(w_range), w_range, 0.0)
    J_pos = (u * w_range[:, None]).T @ u
    if heading is None:
        return J_pos
    rows = np.ones(n, bool) if bearing_rows is None else np.asarray(bearing_rows, bool)
    b = np.arctan2(-delta[:, 1], -delta[:, 0]) - heading
    fxv, su, sb = _per_row(fx, n), _per_row(sigma_u, n), _per_row(sigma_bearing, n)
    w_b = np.where(np.isfinite(fxv), (fxv / np.cos(b) ** 2) ** 2 / su**2, 1.0 / sb**2)
    w_b = np.where(rows & np.isfinite(w_b), w_b, 0.0)
    g = np.column_stack([-delta[:, 1] / d2, delta[:, 0] / d2, -np.ones(n)])
    J = (g * w_b[:, None]).T @ g
    J[:2, :2] += J_pos
    return J


def crlb(J: np.ndarray) -> np.ndarray:
    """The Cramer-Rao bound ``J^-1``; all-infinite where ``J`` is singular."""
    J = np.asarray(J, dtype=float)
    try:
        cov = np.linalg.inv(J)
    except np.linalg.LinAlgError:
        return np.full_like(J, np.inf)
    if not np.isfinite(cov).all() or np.any(np.diag(cov) < 0):
        return np.full_like(J, np.inf)
    return cov


def position_error_bound(J: np.ndarray) -> float:
    """``sqrt(tr J^-1)`` over the position block (metres): the least achievable RMS position error."""
    cov = crlb(J)
    return float(math.sqrt(cov[0, 0] + cov[1, 1])) if np.isfinite(cov).all() else math.inf


def position_information(J: np.ndarray) -> np.ndarray:
    """The ``(2, 2)`` position information with the heading marginalised out (the Schur complement)."""
    J = np.asarray(J, dtype=float)
    if J.shape == (2, 2):
        return J
    if J[2, 2] <= 0:
        return J[:2, :2] * np.nan
    return J[:2, :2] - np.outer(J[:2, 2], J[2, :2]) / J[2, 2]


def condition_number(J: np.ndarray) -> float:
    """Condition number of the position information: the ratio of the error ellipse's axes, squared."""
    Jp = position_information(J)
    if not np.isfinite(Jp).all():
        return math.inf
    a, b, c = float(Jp[0, 0]), 0.5 * float(Jp[0, 1] + Jp[1, 0]), float(Jp[1, 1])
    half_tr, root = 0.5 * (a + c), math.hypot(0.5 * (a - c), b)  # closed-form 2x2 eigenvalues
    lo, hi = half_tr - root, half_tr + root
    return math.inf if lo <= hi * 1e-300 or lo <= 0 else hi / lo


def check_geometry(J: np.ndarray, max_condition: float = DEFAULT_MAX_CONDITION) -> str | None:
    """None when the geometry is usable, else why it is degenerate (for a solver's ``message_``)."""
    c = condition_number(J)
    if c > max_condition:
        shown = "infinite" if math.isinf(c) else f"{c:.3g}"
        return (
            f"degenerate geometry: the position information has condition number {shown} "
            f"(limit {max_condition:g}); the landmarks are collinear with the camera or too narrow a spread"
        )
    return None


def gdop(position: np.ndarray, landmarks: np.ndarray) -> float:
    """Geometric dilution of precision of range measurements: ``sqrt(tr (G^T G)^-1)``, ``G`` rows ``u_i``."""
    delta = np.asarray(position, dtype=float)[:2] - np.asarray(landmarks, dtype=float).reshape(-1, 2)
    G = delta / np.maximum(np.linalg.norm(delta, axis=1, keepdims=True), 1e-300)
    cov = crlb(G.T @ G)
    return float(math.sqrt(np.trace(cov))) if np.isfinite(cov).all() else math.inf


def confidence_ellipse(
    cov: np.ndarray, p: float = 0.95, center: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, float]:
    """The ellipse holding a 2D Gaussian's mass ``p``: ``(center, semi_axes (major, minor), angle)``.

    ``cov`` may be ``(3, 3)`` with heading; its position block is used. ``angle`` is the major axis's
    direction (radians, counter-clockwise from +x). The scale is the chi-square quantile with 2 degrees
    of freedom (``5.991`` for 95 %), not the 1D ``1.96^2``.
    """
    if not 0 < p < 1:
        raise ValueError(f"p must lie strictly between 0 and 1. Got {p!r} instead.")
    c = np.asarray(cov, dtype=float)[:2, :2]
    centre = np.zeros(2) if center is None else np.asarray(center, dtype=float)[:2]
    if not np.isfinite(c).all():
        return centre, np.full(2, np.inf), 0.0
    ev, vec = np.linalg.eigh(0.5 * (c + c.T))
    k = chi2.ppf(p, df=2)
    semi = np.sqrt(np.maximum(ev[::-1], 0.0) * k)
    major = vec[:, 1]
    angle = math.atan2(major[1], major[0])
    # an axis is a line: report the direction in (-pi/2, pi/2]
    if angle <= -math.pi / 2:
        angle += math.pi
    elif angle > math.pi / 2:
        angle -= math.pi
    return centre, semi, angle
