"""What every solver shares: the estimator shape, the status vocabulary, floor checks, mirror resolution.

Symbols
-------
``p = (x, y)``   camera position (metres); ``theta`` heading (radians, counter-clockwise from +x)
``l_i``          landmark ``i``'s map position; ``D_i`` its measured range; ``d_i = ||p - l_i||``
``h_i``          box height (px); ``f_i H_i`` focal length (px) times real height (m)
``b_i``          bearing relative to the heading, positive to the left

A solver follows scikit-learn: ``__init__`` stores parameters only, ``fit(observations, site)``
validates and sets the fitted attributes (trailing underscore). Failure is a status, not an
exception, so that batch use keeps going; ``fit(..., raise_on_failure=True)`` (and
:func:`workbench.localize.solvers.registry.localize`) raises :class:`LocalizationError` with the same message.

Floor policy: an estimate off the floor polygon or inside a floor-standing landmark is *flagged*, not
moved (``flags_`` gets ``"outside_floor"`` or ``"inside_landmark:<name>"``; ``status_`` stays ``ok``),
because moving it would hide a bad measurement. Where the measurements admit two mirror solutions
(two landmarks, or collinear ones), the site decides: the candidate on the free floor wins, then,
with bearings, the one whose bearings fit; if both remain, the status is ``degenerate``.
"""

from __future__ import annotations

import inspect
import math
import typing
from collections.abc import Sequence
from typing import Any

import numpy as np

from workbench.core.config import suggest
from workbench.core.errors import WorkbenchError
from workbench.core.site import Site

from ..observations import Observation, observations_to_arrays
from .uncertainty import DEFAULT_MAX_CONDITION, check_geometry

STATUSES = ("ok", "too_few_landmarks", "degenerate", "no_solution")


class LocalizationError(WorkbenchError, ValueError):
    """A single-call localization failed; ``status`` is one of :data:`STATUSES` (never ``ok``)."""

    def __init__(self, message: str, status: str) -> None:
        super().__init__(message)
        self.status = status


class SolverFailure(Exception):
    """Raised inside ``_fit`` to end it with a status; :meth:`Solver.fit` turns it into attributes."""

    def __init__(self, status: str, message: str) -> None:
        super().__init__(message)
        self.status = status


def _finite(value: float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer of hundreds of digits
        return False


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angles to ``(-pi, pi]``."""
    return -((-np.asarray(a) + np.pi) % (2 * np.pi) - np.pi) if isinstance(a, np.ndarray) else (
        -((-a + math.pi) % (2 * math.pi) - math.pi)
    )


class Solver:
    """Base class. Subclasses set ``min_landmarks``, ``estimates_heading`` and implement ``_fit``."""

    min_landmarks = 3
    estimates_heading = False

    # --- scikit-learn style parameters ---------------------------------------------------

    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [n for n, p in sig.parameters.items() if n != "self" and p.kind == p.POSITIONAL_OR_KEYWORD]

    def get_params(self, deep: bool = False) -> dict[str, Any]:
        return {n: getattr(self, n) for n in self._param_names()}

    def set_params(self, **params: Any) -> Solver:
        valid = self._param_names()
        for k, v in params.items():
            if k not in valid:
                raise ValueError(f"{type(self).__name__} has no parameter {k!r}.{suggest(k, valid)}")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    # --- fitting -------------------------------------------------------------------------

    def fit(
        self, observations: Sequence[Observation], site: Site | None = None, *, raise_on_failure: bool = False
    ) -> Solver:
        """Estimate the pose from ``observations``; see the class docstring for the attributes set."""
        obs = list(observations)
        for i, o in enumerate(obs):
            if not isinstance(o, Observation):
                raise TypeError(f"observations[{i}] must be an Observation. Got {type(o).__name__} instead.")
        self._validate_params()
        self.position_ = np.full(2, np.nan)
        self.heading_: float | None = None
        n_state = 3 if self.estimates_heading else 2
        self.covariance_ = np.full((n_state, n_state), np.nan)
        self.residuals_ = np.full(0, np.nan)
        self.flags_: list[str] = []
        self.n_observations_ = len(obs)
        self.status_, self.message_ = "ok", ""
        try:
            self._fit(obs, observations_to_arrays(obs), site)
        except SolverFailure as failure:
            self.status_, self.message_ = failure.status, f"{type(self).__name__}: {failure}"
            self.position_ = np.full(2, np.nan)
            if self.estimates_heading:
                self.heading_ = None
        else:
            if site is not None:
                self.flags_.extend(floor_flags(self.position_, site))
            if not self.message_:
                self.message_ = f"{type(self).__name__}: ok"
        if raise_on_failure and self.status_ != "ok":
            raise LocalizationError(self.message_, self.status_)
        return self

    def __init_subclass__(cls, **kwargs: Any) -> None:
        # every solver's _validate_params first checks each parameter's type against its __init__
        # annotation: its own range checks compare numbers, and `--param f_scale=nan` (YAML reads
        # the string 'nan') or `--param loss=1` made them raise TypeError instead of a message
        super().__init_subclass__(**kwargs)
        own = cls.__dict__.get("_validate_params")
        if own is not None and not getattr(own, "_checks_types", False):

            def checked(self: Solver, _own: Any = own) -> None:
                self._check_param_types()
                _own(self)

            checked._checks_types = True  # type: ignore[attr-defined]
            cls._validate_params = checked  # type: ignore[method-assign]

    def _check_param_types(self) -> None:
        """Each parameter of the kind its ``__init__`` annotation names: a finite number (not a bool)
        for ``float``, an integer for ``int``, a string for ``str``; None where the annotation allows."""
        hints = typing.get_type_hints(type(self).__init__)
        for name in self._param_names():
            hint, value = hints.get(name), getattr(self, name)
            kinds = typing.get_args(hint) or (hint,)
            if value is None and type(None) in kinds:
                continue
            if float in kinds:
                ok = isinstance(value, int | float) and not isinstance(value, bool) and _finite(value)
                what = "a finite number"
            elif int in kinds:
                ok, what = isinstance(value, int) and not isinstance(value, bool), "an integer"
            elif str in kinds:
                ok, what = isinstance(value, str), "a string"
            else:
                continue
            if not ok:
                raise ValueError(f"{name} must be {what}. Got {value!r} instead.")

    def _validate_params(self) -> None:
        """Check parameters at fit time, as scikit-learn does; subclasses extend."""
        self._check_param_types()

    def _fit(self, obs: list[Observation], arrays: dict[str, np.ndarray], site: Site | None) -> None:
        raise NotImplementedError

    @property
    def ok_(self) -> bool:
        return getattr(self, "status_", None) == "ok"

    @property
    def pose_(self) -> tuple[float, float, float | None]:
        """``(x, y, heading)``; heading None where not estimated."""
        return float(self.position_[0]), float(self.position_[1]), self.heading_


# --- shared checks -------------------------------------------------------------------------


def require_landmarks(usable: np.ndarray, arrays: dict[str, np.ndarray], needed: int, what: str) -> None:
    """Refuse with ``too_few_landmarks`` when fewer than ``needed`` distinct landmarks are usable."""
    positions = arrays["landmarks"][usable]
    n_distinct = len({(round(float(x), 9), round(float(y), 9)) for x, y in positions})
    if n_distinct < needed:
        unused = int((~usable).sum())
        extra = f" ({unused} observation{'s' * (unused != 1)} without {what})" if unused else ""
        raise SolverFailure("too_few_landmarks", f"{needed} landmarks needed, {n_distinct} given{extra}")


def unused_flag(usable: np.ndarray, what: str) -> list[str]:
    """A flag naming the observations a solver could not use, so nothing is dropped silently."""
    idx = np.flatnonzero(~usable)
    return [f"unused:{len(idx)} observation(s) without {what} (indices {idx.tolist()})"] if len(idx) else []


def geometry_or_fail(J: np.ndarray, max_condition: float = DEFAULT_MAX_CONDITION) -> None:
    why = check_geometry(J, max_condition)
    if why is not None:
        raise SolverFailure("degenerate", why)


def floor_flags(position: np.ndarray, site: Site) -> list[str]:
    """``outside_floor`` / ``inside_landmark:<name>`` for an estimate (see the module docstring)."""
    x, y = (float(v) for v in np.asarray(position, dtype=float).reshape(2))
    if not (math.isfinite(x) and math.isfinite(y)):
        return []
    p = np.array([[x, y]])
    # a pure-Python even-odd test first: the site's vectorised one costs ~100 us for one point
    if not _inside_polygon(x, y, site.floor) and not site.on_floor(p)[0]:
        return ["outside_floor"]
    flags = []
    for lm in site.landmarks:
        reach = 0.5 * math.hypot(lm.width, lm.depth)
        if lm.z < 1.0 and math.hypot(x - lm.x, y - lm.y) <= reach and lm.contains(p)[0]:
            flags.append(f"inside_landmark:{lm.class_name}")
    return flags


def _inside_polygon(x: float, y: float, polygon: np.ndarray) -> bool:
    inside = False
    pts = polygon.tolist()
    x0, y0 = pts[-1]
    for x1, y1 in pts:
        if (y1 > y) != (y0 > y) and x < x1 + (y - y1) * (x0 - x1) / (y0 - y1):
            inside = not inside
        x0, y0 = x1, y1
    return inside


def best_heading(position: np.ndarray, landmarks: np.ndarray, bearings: np.ndarray) -> tuple[float, float]:
    """The heading that best fits ``bearings`` from ``position``, and the RMS bearing misfit (radians)."""
    az = np.arctan2(landmarks[:, 1] - position[1], landmarks[:, 0] - position[0])
    diff = az - bearings
    theta = math.atan2(np.sin(diff).mean(), np.cos(diff).mean())
    return theta, float(np.sqrt(np.mean(wrap_angle(diff - theta) ** 2)))


def choose_mirror(
    candidates: Sequence[np.ndarray],
    costs: Sequence[float],
    arrays: dict[str, np.ndarray],
    site: Site | None,
    *,
    cost_gap: float = 4.0,
) -> tuple[int, str | None]:
    """Pick among mirror-image solutions: clearly lower cost, then free floor, then bearings.

    ``costs`` are sums of squared normalised residuals; a gap above ``cost_gap`` (chi-square units)
    decides alone. Returns the index and None, or ``(-1, why)`` when the ambiguity stays.
    """
    keep: list[int] = []  # starts that converged to one point are one solution
    for i in np.argsort(costs):
        if all(np.hypot(*(np.asarray(candidates[i]) - candidates[j])) > 1e-4 for j in keep):
            keep.append(int(i))
    if len(keep) == 1 or costs[keep[1]] - costs[keep[0]] > cost_gap:
        return keep[0], None
    candidates = [candidates[i] for i in keep]
    idx, why = break_tie(candidates, arrays, site)
    return (keep[idx] if idx >= 0 else -1), why


def break_tie(
    candidates: Sequence[np.ndarray], arrays: dict[str, np.ndarray], site: Site | None
) -> tuple[int, str | None]:
    """The free floor first, then the bearings; ``(-1, why)`` when both candidates remain."""
    alive = list(range(len(candidates)))
    if site is not None:
        free = [i for i in alive if site.is_free(np.asarray(candidates[i]).reshape(1, 2))[0]]
        if len(free) == 1:
            return free[0], None
        alive = free or alive
    bearings, lm = arrays["bearing"], arrays["landmarks"]
    has_b = np.isfinite(bearings)
    if has_b.sum() >= 2:
        misfit = [best_heading(candidates[i], lm[has_b], bearings[has_b])[1] for i in alive]
        if np.ptp(misfit) > 0.05:  # radians: the mirror reverses the bearings' order
            return alive[int(np.argmin(misfit))], None
    where = "on the free floor" if site is not None else "(no site given to decide)"
    pts = ", ".join(f"({c[0]:.3f}, {c[1]:.3f})" for c in (candidates[i] for i in alive))
    return -1, f"mirror ambiguity: {len(alive)} solutions fit the ranges equally well {where}: {pts}"
