"""The refinement of a hypothesis whose boxes include cut ones: least squares on the projection itself.

The batched refinement (:mod:`.refine`) fits the pixel model ``h = k / d``, ``u = cx - fx tan b``,
linearised at the pose. The part of a landmark in view past the image border changes with the heading
as the whole box does not (the border slides along a bed), and from a minimal pair's pose that model
led such fits astray. Here the residuals are those the gates score (:func:`~.hypotheses.whitened`:
heights, columns and the shortfalls at the borders, the instances' corners projected from the pose),
minimised by ``scipy.optimize.least_squares`` with the same robust loss and finite-difference
Jacobians (a few boxes and three unknowns; only hypotheses with a cut box take this path).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import least_squares

from workbench.core.camera import Camera

from .hypotheses import Rows, whitened, with_prior

UNSEEN = 1e3  # the residual of a row whose instance shows nothing in view from the pose
STEP = (1e-4, 1e-4, 1e-5)  # finite-difference steps (metres, metres, radians)
MAX_EVALS = 200
TOL = 1e-8
RESTARTS = (0.05, -0.05, 0.15, -0.15)  # radians: headings a stuck fit starts again from


def residuals(
    rows: Rows, sel: np.ndarray, X: np.ndarray, camera: Camera, prior: Sequence[float | None] | None
) -> np.ndarray:
    """Whitened residuals of rows ``sel`` at poses ``X (M, 3)``, ``(M, n)``: heights, columns, shortfalls,
    then the prior's; all poses in one projection (a finite-difference Jacobian's too)."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    n = len(sel)
    P, TH = np.repeat(X[:, :2], n, axis=0), np.repeat(X[:, 2], n)
    parts = whitened(rows, np.tile(sel, len(X)), P, TH, camera)
    r = np.concatenate([p.reshape(-1, n) for p in parts], axis=1)
    r = np.nan_to_num(r, nan=UNSEEN, posinf=UNSEEN, neginf=-UNSEEN)
    return np.array([with_prior(prior, rk, np.zeros((len(rk), 3)), x)[0] for rk, x in zip(r, X)])


def refine_exact(
    rows: Rows,
    sel: np.ndarray,
    x0: np.ndarray,
    camera: Camera,
    *,
    prior: Sequence[float | None] | None,
    loss: str,
    f_scale: float,
    gate: float = 3.0,
) -> tuple[np.ndarray, np.ndarray]:
    """``(x, J)``: the pose minimising :func:`residuals` from ``x0``, and the loss-weighted Jacobian
    there (``J^T J`` the Gauss-Newton Hessian, as :class:`~.refine.BatchFit`'s).

    The part in view is piecewise smooth in the pose (the border slides over corners and edges), and a
    fit can settle on a kink with residuals beyond ``gate``; it then starts again from poses turned by
    :data:`RESTARTS` radians, and the cheapest fit is kept."""
    best = _fit(rows, sel, np.asarray(x0, dtype=float), camera, prior, loss, f_scale)
    for turn in RESTARTS:
        if np.abs(best.fun).max() <= gate:
            break
        start = np.asarray(x0, dtype=float) + np.array([0.0, 0.0, turn])
        fit = _fit(rows, sel, start, camera, prior, loss, f_scale)
        if fit.cost < best.cost:
            best = fit
    return best.x, np.asarray(best.jac, dtype=float)


def _fit(rows: Rows, sel: np.ndarray, x0: np.ndarray, camera: Camera, prior, loss: str, f_scale: float):
    step = np.asarray(STEP)

    def jac(x: np.ndarray) -> np.ndarray:  # forward differences, the four poses in one projection
        R = residuals(rows, sel, np.vstack([x, x + np.diag(step)]), camera, prior)
        return ((R[1:] - R[0]) / step[:, None]).T

    return least_squares(
        lambda x: residuals(rows, sel, x[None], camera, prior)[0],
        np.asarray(x0, dtype=float),
        jac=jac,
        loss=loss,
        f_scale=f_scale,
        method="trf",
        x_scale="jac",  # metres and radians differ in scale; unscaled, trf stopped short on ftol
        ftol=TOL,
        xtol=TOL,
        gtol=TOL,
        max_nfev=MAX_EVALS,
    )
