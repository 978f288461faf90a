"""The particle filter's sampling steps: motion models, resampling, KLD counts, the free floor, the mode.

Everything is vectorised over particles ``X (N, 3)`` = ``(x, y, theta)`` and draws from the
``np.random.Generator`` it is given. Symbols of :class:`~.particle_filter.MonteCarloLocalizer`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .measurement import SightGrid

MAX_STEP = 1e6  # metres: the longest relative motion sample_odometry takes (its squares stay finite)
MAX_BINS_PER_AXIS = 1_000_000  # dominant_mode coarsens its cell beyond this many cells along an axis
MODE_CELL = 0.5  # metres: the histogram cell the filter's dominant mode is searched on


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles to ``[-pi, pi)``."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def sample_odometry(
    X: np.ndarray,
    odometry: tuple[float, float, float],
    alphas: tuple[float, float, float, float],
    rng: np.random.Generator,
) -> np.ndarray:
    """Probabilistic Robotics' ``sample_motion_model_odometry`` (table 5.6) for a relative motion
    ``(dx forward, dy left, dtheta)`` in the robot frame: rotate ``rot1``, translate ``trans``, rotate
    ``rot2``, each with noise of standard deviation ``sqrt(a1 rot^2 + a2 trans^2)`` (rotations) and
    ``sqrt(a3 trans^2 + a4 (rot1^2 + rot2^2))`` (translation). Backward motion is a negative ``trans``.

    A motion that is not finite or longer than :data:`MAX_STEP` metres is refused (``ValueError``): its
    squares overflow, and no particle could follow it (the localizer skips such steps before this)."""
    dx, dy, dth = (float(v) for v in odometry)
    if not all(math.isfinite(v) for v in (dx, dy, dth)) or math.hypot(dx, dy) > MAX_STEP:
        raise ValueError(
            f"odometry must be three finite numbers moving at most {MAX_STEP:g} m. Got {odometry!r} instead."
        )
    trans = math.hypot(dx, dy)
    rot1 = math.atan2(dy, dx) if trans > 1e-9 else 0.0
    if dx < 0 and trans > 1e-9:  # driving backwards: turn less, translate negatively
        rot1 = float(wrap(np.array(rot1 - math.pi)))
        trans = -trans
    rot2 = float(wrap(np.array(dth - rot1)))
    a1, a2, a3, a4 = alphas
    n = len(X)
    r1 = rot1 + rng.normal(0.0, math.sqrt(a1 * rot1**2 + a2 * trans**2), n)
    tr = trans + rng.normal(0.0, math.sqrt(a3 * trans**2 + a4 * (rot1**2 + rot2**2)), n)
    r2 = rot2 + rng.normal(0.0, math.sqrt(a1 * rot2**2 + a2 * trans**2), n)
    out = X.copy()
    heading = X[:, 2] + r1
    out[:, 0] += tr * np.cos(heading)
    out[:, 1] += tr * np.sin(heading)
    out[:, 2] = wrap(heading + r2)
    return out


def move_body(X: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """Particles moved by ``motion (N, 3)`` or ``(3,)``: ``(dx forward, dy left, dtheta)`` in each one's
    frame."""
    m = np.broadcast_to(motion, X.shape)
    c, s = np.cos(X[:, 2]), np.sin(X[:, 2])
    out = X.copy()
    out[:, 0] += c * m[:, 0] - s * m[:, 1]
    out[:, 1] += s * m[:, 0] + c * m[:, 1]
    out[:, 2] = wrap(X[:, 2] + m[:, 2])
    return out


def low_variance(weights: np.ndarray, m: int, rng: np.random.Generator) -> np.ndarray:
    """Probabilistic Robotics' low-variance (systematic) resampler: ``m`` indices, one random offset."""
    c = np.cumsum(weights)
    c /= c[-1]
    idx = np.searchsorted(c, (rng.random() + np.arange(m)) / m, side="right")
    return np.minimum(idx, len(weights) - 1)


def kld_bound(k: np.ndarray, epsilon: float, z: float) -> np.ndarray:
    """Fox's KLD-sampling bound: particles needed for ``k`` occupied bins (Wilson-Hilferty chi-square)."""
    k1 = np.maximum(np.asarray(k, dtype=float) - 1, 1)
    a = 2.0 / (9.0 * k1)
    return k1 / (2 * epsilon) * (1 - a + np.sqrt(a) * z) ** 3


def kld_count(X: np.ndarray, bins: tuple[float, float], epsilon: float, z: float, lo: int, hi: int) -> int:
    """How many of the drawn particles ``X`` (in random order) KLD-sampling keeps: the first ``n`` with
    ``n >= bound(k(n))``, ``k(n)`` the bins the first ``n`` occupy, within ``[lo, hi]``."""
    # the occupied bins only (a dense histogram would be sized by the cloud's spread), keyed by whole rows
    # of (float) bin numbers, so that no two bins share a key however far apart they lie
    cells = np.column_stack(
        [np.floor(X[:, 0] / bins[0]), np.floor(X[:, 1] / bins[0]), np.floor((X[:, 2] + math.pi) / bins[1])]
    )
    _, first = np.unique(cells, axis=0, return_index=True)
    k = np.zeros(len(X), dtype=np.int64)
    k[first] = 1
    k = np.cumsum(k)
    n = np.arange(1, len(X) + 1)
    enough = np.flatnonzero((n >= kld_bound(k, epsilon, z)) & (n >= lo))
    return int(min(hi, len(X), n[enough[0]] if len(enough) else len(X)))


def sample_free(grid: SightGrid, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` poses uniform over the free floor (cells of the sight grid), headings uniform."""
    cells = np.flatnonzero(grid.free)
    if not len(cells) or n <= 0:
        return np.zeros((max(n, 0), 3))
    pick = cells[rng.integers(0, len(cells), n)]
    ix, iy = np.divmod(pick, grid.shape[1])
    x = grid.origin[0] + (ix + rng.random(n)) * grid.cell
    y = grid.origin[1] + (iy + rng.random(n)) * grid.cell
    return np.column_stack([x, y, rng.uniform(-math.pi, math.pi, n)])


def sample_gaussian(
    centre: np.ndarray, sigma_xy: float, sigma_theta: float, n: int, rng: np.random.Generator
) -> np.ndarray:
    """``n`` poses around ``centre (3,)``."""
    out = np.column_stack(
        [
            rng.normal(centre[0], sigma_xy, n),
            rng.normal(centre[1], sigma_xy, n),
            wrap(rng.normal(centre[2], sigma_theta, n)),
        ]
    )
    return out


@dataclass(frozen=True)
class Mode:
    """The dominant mode of a weighted particle set: weighted mean ``pose (3,)``, ``covariance (3, 3)``
    over ``(x, y, theta)``, its share of the weight and ``spread`` (metres: the square root of the
    position covariance's largest eigenvalue)."""

    pose: np.ndarray
    covariance: np.ndarray
    weight: float
    spread: float


def dominant_mode(X: np.ndarray, w: np.ndarray, cell: float, radius: float) -> Mode:
    """The heaviest cluster: bin positions in ``cell``-metre cells, take the heaviest 3 x 3 block's
    weighted mean, then the particles within ``radius`` of it (and within 60 degrees of their circular
    mean heading), twice; its weighted mean (circular for the heading) and covariance."""
    x0, y0 = X[:, 0].min(), X[:, 1].min()
    # a cloud spread over more than a million cells (kilometres) is binned coarser: its keys stay int64
    extent = max(float(X[:, 0].max() - x0), float(X[:, 1].max() - y0))
    cell = max(cell, extent / MAX_BINS_PER_AXIS)
    ix = np.floor((X[:, 0] - x0) / cell).astype(np.int64)
    iy = np.floor((X[:, 1] - y0) / cell).astype(np.int64)
    bx, by = _heaviest_block(ix, iy, w)
    near = (np.abs(ix + 1 - bx) <= 1) & (np.abs(iy + 1 - by) <= 1)
    return mode_at(X, w, _mean(X[near], w[near]), radius, near)


def mode_at(X: np.ndarray, w: np.ndarray, centre: np.ndarray, radius: float,
            fallback: np.ndarray | None = None) -> Mode:
    """The cluster around ``centre (3,)``: the particles within ``radius`` of it (and within 60 degrees of
    their circular mean heading), twice; its weighted mean and covariance. With no particle there, the
    ``fallback`` members (a boolean mask; None: the nearest particle)."""
    if fallback is None:
        fallback = np.zeros(len(X), dtype=bool)
        fallback[int(np.argmin((X[:, 0] - centre[0]) ** 2 + (X[:, 1] - centre[1]) ** 2))] = True
    member = fallback
    for _ in range(2):
        dist2 = (X[:, 0] - centre[0]) ** 2 + (X[:, 1] - centre[1]) ** 2
        member = (dist2 <= radius**2) & (np.abs(wrap(X[:, 2] - centre[2])) <= math.radians(60))
        if not member.any():
            member = fallback
        centre = _mean(X[member], w[member])
    wm = w[member]
    total = float(wm.sum())
    d = X[member] - centre
    d[:, 2] = wrap(d[:, 2])
    cov = (d * (wm / max(total, 1e-300))[:, None]).T @ d
    spread = float(np.sqrt(max(np.linalg.eigvalsh(cov[:2, :2]).max(), 0.0)))
    return Mode(centre, cov, total / max(float(w.sum()), 1e-300), spread)


def _heaviest_block(ix: np.ndarray, iy: np.ndarray, w: np.ndarray) -> tuple[int, int]:
    """The centre cell ``(bx, by)`` (in cells shifted by one) of the heaviest 3 x 3 block of cells.

    Over the occupied cells and their neighbours only, never a dense histogram (sized by the cloud's
    spread, it took GB to TiB once particles scattered); the sums are added in the order a dense one's
    would be, and ties go to the first block in row-major order, so the mode is the same."""
    ny = int(iy.max()) + 3
    cells, inverse = np.unique((ix + 1) * ny + iy + 1, return_inverse=True)
    hist = np.bincount(inverse.reshape(-1), weights=w, minlength=len(cells))
    offsets = [(dx, dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
    centres = np.unique((cells[:, None] + np.array([dx * ny + dy for dx, dy in offsets])[None]).ravel())

    def weight(keys: np.ndarray) -> np.ndarray:
        at = np.minimum(np.searchsorted(cells, keys), len(cells) - 1)
        return np.where(cells[at] == keys, hist[at], 0.0)

    # rows[x, y] = h[x-1, y] + h[x, y] + h[x+1, y]; block[x, y] = rows[x, y-1] + rows[x, y] + rows[x, y+1]
    rows = [weight(centres - ny + dy) + weight(centres + dy) + weight(centres + ny + dy) for dy in (-1, 0, 1)]
    block = rows[0] + rows[1] + rows[2]
    best = int(centres[int(np.argmax(block))])
    return best // ny, best % ny


def _mean(X: np.ndarray, w: np.ndarray) -> np.ndarray:
    s = max(float(w.sum()), 1e-300)
    heading = math.atan2(float((w * np.sin(X[:, 2])).sum()), float((w * np.cos(X[:, 2])).sum()))
    return np.array([float(w @ X[:, 0]) / s, float(w @ X[:, 1]) / s, heading])
