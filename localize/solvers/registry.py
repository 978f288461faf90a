"""Trilateration solvers: two reference works' methods and the estimators the measurements support.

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
linear_ls       LinearLS         relative-coordinate paper: least squares on cyclic (or nearest) differences
three_circles   ThreeCircles     Salas Pacheco thesis: exact solution of the three tallest boxes' circles
region          Region           relative-coordinate paper: error-bounded region, its densest cluster
pixel_mle       PixelMLE         maximum likelihood on box heights (px), robust loss
range_bearing   RangeBearing     heights and bearings: position and heading
ransac          Ransac           exhaustive minimal subsets gated in pixels, refit on the inliers
==============  ===============  ===============================================================

See :mod:`workbench.localize.solvers.base` for the fitted attributes, the status vocabulary and the
floor policy; :mod:`~workbench.localize.solvers.linear`, :mod:`~workbench.localize.solvers.pixel`
(which explains the two nonlinear backends), :mod:`~workbench.localize.solvers.ransac` and
:mod:`~workbench.localize.solvers.region` for each method. This module is the public face: import from here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from workbench.core.config import suggest
from workbench.core.errors import ConfigError
from workbench.core.site import Site

from ..observations import Observation
from .base import STATUSES, LocalizationError, Solver
from .linear import LinearLS, ThreeCircles, circle_candidates, linear_ls_batch
from .pixel import PixelMLE, RangeBearing, rigid_alignment, robust
from .ransac import Ransac
from .region import Region

__all__ = [
    "SOLVERS",
    "STATUSES",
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
    "rigid_alignment",
    "robust",
]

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
