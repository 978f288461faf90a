"""What one detection tells the solvers: which landmark, where it is, and what was measured.

Symbols
-------
``l_i = (X_i, Y_i)``  map position of landmark ``i`` (metres, its centre on the floor plane)
``D_i``               range from the camera to the landmark centre (metres)
``h_i``               box height in pixels; ``H_i`` the landmark's real height (metres)
``f_i``               focal length in pixels used to range landmark ``i`` (fy, or a calibrated one)
``b_i``               bearing (radians) relative to the camera heading, positive to the left
``u_i``               box centre x (continuous pixels); ``fx`` the horizontal focal length
``sigma_*``           one-sigma noise of each measurement (``sigma_h`` in pixels)

The pinhole model links them: ``D_i = f_i H_i / h_i``, ``u_i = cx - fx tan(b_i)``. An observation may
carry a range, a box height (with ``real_height`` and ``focal_px``), a bearing, or several of them;
each solver says which it needs. Everything is in metres and radians; converting from a site's file
units is the caller's business.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from workbench.core.config import require


def _check_positive(name: str, value: float | None, landmark: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} of {landmark!r} must be a positive finite number. Got {value!r} instead.")


@dataclass(frozen=True)
class Observation:
    """One landmark detection (see the module docstring for the symbols)."""

    landmark: str
    position: tuple[float, float]  # map metres
    range: float | None = None  # metres, to the landmark centre
    sigma_range: float | None = None
    h_px: float | None = None  # box height
    real_height: float | None = None  # metres
    focal_px: float | None = None
    sigma_h: float = 1.0  # px
    bearing: float | None = None  # radians, positive left, relative to the heading
    sigma_bearing: float | None = None  # radians
    u_px: float | None = None  # box centre x, continuous pixels
    fx: float | None = None
    score: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.landmark, str) or not self.landmark:
            raise ValueError(f"landmark must be a non-empty string. Got {self.landmark!r} instead.")
        pos = tuple(float(v) for v in np.asarray(self.position, dtype=float).reshape(-1))
        if len(pos) != 2 or not all(math.isfinite(v) for v in pos):
            raise ValueError(
                f"position of {self.landmark!r} must be two finite numbers. Got {self.position!r} instead."
            )
        object.__setattr__(self, "position", pos)
        for name in ("range", "sigma_range", "h_px", "real_height", "focal_px", "sigma_h",
                     "sigma_bearing", "fx"):
            _check_positive(name, getattr(self, name), self.landmark)
        for name in ("bearing", "u_px", "score"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(v):
                raise ValueError(f"{name} of {self.landmark!r} must be finite. Got {v!r} instead.")

    @property
    def has_height(self) -> bool:
        """Whether the pixel height model applies: ``h_px``, ``real_height`` and ``focal_px`` are known."""
        return self.h_px is not None and self.real_height is not None and self.focal_px is not None

    @property
    def effective_range(self) -> float | None:
        """``range`` if given, else ``f H / h`` from the box height, else None."""
        if self.range is not None:
            return self.range
        if self.has_height:
            return self.focal_px * self.real_height / self.h_px  # type: ignore[operator]
        return None


_FIELDS = ("range", "sigma_range", "h_px", "real_height", "focal_px", "sigma_h", "bearing",
           "sigma_bearing", "u_px", "fx", "score")


def observations_to_arrays(observations: Sequence[Observation]) -> dict[str, np.ndarray]:
    """Column arrays for the vectorised solvers; a missing value is NaN.

    Keys: ``names`` (N,) object, ``landmarks`` (N, 2), one (N,) float array per numeric field of
    :class:`Observation`, ``fH`` (N,) = ``focal_px * real_height`` and ``D`` (N,), the effective
    range (``range`` if given, else ``f H / h``).
    """
    obs = list(observations)
    n = len(obs)
    out: dict[str, np.ndarray] = {
        "names": np.array([o.landmark for o in obs], dtype=object),
        "landmarks": np.array([o.position for o in obs], dtype=float).reshape(n, 2),
    }
    for name in _FIELDS:
        out[name] = np.array([np.nan if getattr(o, name) is None else getattr(o, name) for o in obs],
                             dtype=float).reshape(n)
    out["fH"] = out["focal_px"] * out["real_height"]
    with np.errstate(divide="ignore", invalid="ignore"):
        out["D"] = np.where(np.isnan(out["range"]), out["fH"] / out["h_px"], out["range"])
    return out


@dataclass(frozen=True)
class SimulatedCamera:
    """The camera and box noise of :func:`simulate_observations`.

    Parameters
    ----------
    focal_px : float
        Vertical focal length in pixels (``h_i = focal_px H_i / d_i``), positive.
    fx : float or None, default=None
        Horizontal focal length in pixels, for the bearings; None: ``focal_px``.
    sigma_h : float, default=1.0
        Box height noise in pixels, non-negative.
    sigma_u : float, default=1.0
        Box centre noise in pixels, non-negative.
    bearings : bool, default=True
        Also observe each landmark's bearing.
    """

    focal_px: float
    fx: float | None = None
    sigma_h: float = 1.0
    sigma_u: float = 1.0
    bearings: bool = True

    def __post_init__(self) -> None:
        require(self.focal_px > 0, "focal_px", "be positive", self.focal_px)
        if self.fx is not None:
            require(self.fx > 0, "fx", "be positive", self.fx)
        require(self.sigma_h >= 0, "sigma_h", "be non-negative", self.sigma_h)
        require(self.sigma_u >= 0, "sigma_u", "be non-negative", self.sigma_u)


def simulate_observations(
    landmarks: np.ndarray,
    heights: np.ndarray,
    pose: tuple[float, float, float],
    camera: SimulatedCamera,
    *,
    rng: np.random.Generator | None = None,
    names: Sequence[str] | None = None,
) -> list[Observation]:
    """Observations of landmarks ``(N, 2)`` with real heights ``(N,)`` from ``pose = (x, y, theta)``.

    The pinhole model gives ``h_i = focal_px H_i / d_i`` plus ``N(0, sigma_h^2)`` noise and, with
    ``bearings``, the box centre ``u_i = cx - fx tan(b_i)`` plus ``N(0, sigma_u^2)``, turned back into a
    bearing (``cx`` cancels); the focal lengths, noise and ``bearings`` are ``camera``'s. Noise-free
    without ``rng``. A landmark behind the camera (``|b_i| >= pi/2``) cannot be imaged: ValueError.
    For tests and benchmarks.
    """
    focal_px, fx, sigma_h, sigma_u, bearings = (
        camera.focal_px, camera.fx, camera.sigma_h, camera.sigma_u, camera.bearings
    )
    L = np.asarray(landmarks, dtype=float).reshape(-1, 2)
    H = np.broadcast_to(np.asarray(heights, dtype=float), (len(L),))
    x, y, theta = pose
    delta = L - (x, y)
    d = np.hypot(delta[:, 0], delta[:, 1])
    h = focal_px * H / d
    fxv = focal_px if fx is None else fx
    b = np.angle(np.exp(1j * (np.arctan2(delta[:, 1], delta[:, 0]) - theta)))
    if bearings and np.any(np.abs(b) >= np.pi / 2):
        raise ValueError(f"landmarks {np.flatnonzero(np.abs(b) >= np.pi / 2).tolist()} are behind the camera")
    tan_b = np.tan(b)
    if rng is not None:
        h = h + rng.normal(0.0, sigma_h, len(L))
        tan_b = tan_b + rng.normal(0.0, sigma_u, len(L)) / fxv
    names = [f"landmark_{i}" for i in range(len(L))] if names is None else list(names)
    out = []
    for i in range(len(L)):
        extra = {"bearing": float(np.arctan(tan_b[i])), "fx": fxv} if bearings else {}
        out.append(Observation(names[i], (float(L[i, 0]), float(L[i, 1])), h_px=float(max(h[i], 1e-3)),
                               real_height=float(H[i]), focal_px=focal_px, sigma_h=sigma_h, **extra))
    return out
