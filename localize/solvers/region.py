"""The error-bounded region: every floor cell that every range annulus admits.

The method of the paper "Efficient Relative Coordinate Inference for Dynamic SLAM Exploiting Monocular
Cameras" (eq. 8; the relative-coordinate paper elsewhere in these docs).

Symbols
-------
``l_i = (X_i, Y_i)``  landmark ``i``'s map position; ``D_i`` its measured range (metres)
``err``               the half-width of each annulus (metres), grown by ``step`` until the set is non-empty
``R``                 the region: cell centres ``c`` with
                      ``(D_i - err)^2 < ||c - l_i||^2 < (D_i + err)^2`` for every ``i`` (and on the free
                      floor when a site is given; ``D_i - err`` is clipped at 0)
``s``                 the grid's cell size (``resolution``)

Coarse to fine: a cell of size ``s 2^k`` with half-diagonal ``r`` can hold a point of ``R`` only if
``D_i - err - r < ||c - l_i|| < D_i + err + r`` for every ``i``; only such cells are split in four, down
to ``s``, where the cell centres are tested exactly. The work is proportional to the region's area
over ``s^2`` plus its boundary, not to the floor's area.

The answer is the centroid of the largest 8-connected cluster of cells (what DBSCAN with
``eps = s sqrt(2)`` and ``min_samples=1`` returns, computed with ``scipy.ndimage.label`` on the
region's bitmap, which is far faster for the same labels), unless a second cluster is nearly as
large: two mirror-image regions (two landmarks, or collinear ones) are told apart by the free floor
and the bearings, as the other solvers do, or the answer is ``degenerate``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from workbench.core.site import Site

from ..observations import Observation
from .base import Solver, SolverFailure, break_tie, require_landmarks, unused_flag


@dataclass(frozen=True)
class RegionResult:
    """The region found: cell centres ``(M, 2)``, their cluster labels, the err and grid used."""

    cells: np.ndarray
    labels: np.ndarray  # (M,) 0-based cluster of each cell
    chosen: int  # the label of the cluster the estimate comes from
    resolution: float
    err_used: float

    @property
    def area(self) -> float:
        """Square metres covered by the region's cells."""
        return float(len(self.cells) * self.resolution**2)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the cells' edges."""
        h = self.resolution / 2
        (x0, y0), (x1, y1) = self.cells.min(0) - h, self.cells.max(0) + h
        return float(x0), float(y0), float(x1), float(y1)

    @property
    def n_clusters(self) -> int:
        return int(self.labels.max()) + 1 if len(self.labels) else 0

    @property
    def cluster_cells(self) -> np.ndarray:
        return self.cells[self.labels == self.chosen]


MAX_CELL = 1e4  # metres: a grid step beyond a site's size grids nothing


class Region(Solver):
    """Error-bounded region search (see the module docstring for the symbols and the method).

    Parameters: ``err`` (initial annulus half-width, m), ``step`` (its growth, m), ``max_err`` (give up
    beyond: ``no_solution``), ``resolution`` (cell size, m), ``coarse`` (the largest cell size to start
    from, m), ``max_cells`` (refining stops at a coarser level rather than hold more cells; flagged),
    ``tie_ratio`` (a second cluster with at least this share of the largest's cells is a mirror rival:
    the free floor, then the bearings choose, else the status is ``degenerate``).

    Attributes: ``position_`` (centroid of the chosen cluster), ``covariance_`` (that cluster's
    spread plus the cell's own ``s^2 / 12``), ``residuals_`` (``D_i - d_i``, metres), ``region_``
    (:class:`RegionResult`), ``err_``, ``status_``, ``message_``, ``flags_``. With a site, only cells on
    the free floor count, so the estimate is always on it.
    """

    min_landmarks = 2

    def __init__(self, err: float = 0.05, step: float = 0.05, max_err: float = 3.0,
                 resolution: float = 0.01, coarse: float = 0.32, max_cells: int = 1_000_000,
                 tie_ratio: float = 0.5) -> None:
        self.err = err
        self.step = step
        self.max_err = max_err
        self.resolution = resolution
        self.coarse = coarse
        self.max_cells = max_cells
        self.tie_ratio = tie_ratio

    def _validate_params(self) -> None:
        for name in ("step", "resolution", "coarse"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"{name} must be positive. Got {value!r} instead.")
            if value > MAX_CELL:
                raise ValueError(f"{name} must be at most {MAX_CELL:g} m. Got {value!r} instead.")
        if not 0 < self.tie_ratio <= 1:
            raise ValueError(f"tie_ratio must be in (0, 1]. Got {self.tie_ratio!r} instead.")
        if self.max_cells < 1:
            raise ValueError(f"max_cells must be at least 1. Got {self.max_cells!r} instead.")
        if not 0 <= self.err <= self.max_err:
            raise ValueError(f"err must lie in [0, max_err={self.max_err!r}]. Got {self.err!r} instead.")

    def _fit(self, obs: list[Observation], a: dict[str, np.ndarray], site: Site | None) -> None:
        usable = np.isfinite(a["D"])
        require_landmarks(usable, a, self.min_landmarks, "a range or a box height")
        self.used_ = usable
        self.flags_ += unused_flag(usable, "a range or a box height")
        L, D = a["landmarks"][usable], a["D"][usable]
        err = float(self.err)
        while err <= self.max_err + 1e-12:
            cells, size = self._search(L, D, err, site)
            if len(cells):
                break
            err += self.step
        else:
            raise SolverFailure("no_solution", f"no floor point lies within err={self.max_err:g} m of "
                                               f"all {len(L)} range circles")
        if size > self.resolution * 1.0001:
            self.flags_.append(f"coarsened: the region held more than {self.max_cells} cells at "
                               f"{self.resolution:g} m, so it stops at {size:g} m cells")
        labels = _clusters(cells, size)
        counts = np.bincount(labels)
        try:
            chosen = self._choose(cells, labels, counts, L, a, site)
        except SolverFailure:
            self.region_ = RegionResult(cells, labels, -1, size, err)  # both lobes stay inspectable
            raise
        if len(counts) > 1:
            self.flags_.append(f"clusters:{len(counts)} (the largest, {counts[chosen]} of {len(cells)} "
                               "cells, gives the estimate)")
        self.region_ = RegionResult(cells, labels, chosen, size, err)
        self.err_ = err
        mine = cells[labels == chosen]
        self.position_ = mine.mean(0)
        spread = np.cov(mine.T) if len(mine) > 1 else np.zeros((2, 2))
        self.covariance_ = spread + np.eye(2) * size**2 / 12
        self.residuals_ = D - np.linalg.norm(self.position_ - L, axis=1)

    def _choose(self, cells: np.ndarray, labels: np.ndarray, counts: np.ndarray, L: np.ndarray,
                a: dict[str, np.ndarray], site: Site | None) -> int:
        """The largest cluster; but where the landmarks are (nearly) collinear, so that the region has a
        mirror image, and another cluster holds at least ``tie_ratio`` of its cells, the mirror rules of
        :mod:`~workbench.localize.solvers.base` (free floor, bearings) decide, or ``degenerate``.
        """
        order = np.argsort(-counts, kind="stable")
        rivals = [int(k) for k in order if counts[k] >= self.tie_ratio * counts[order[0]]]
        if len(rivals) == 1 or not _collinear(L):
            return int(order[0])
        centroids = [cells[labels == k].mean(0) for k in rivals]
        idx, why = break_tie(centroids, a, site)
        if idx < 0:
            sizes = ", ".join(str(counts[k]) for k in rivals)
            raise SolverFailure("degenerate", f"{why} (clusters of {sizes} cells)")
        return rivals[idx]

    def _search(
        self, L: np.ndarray, D: np.ndarray, err: float, site: Site | None
    ) -> tuple[np.ndarray, float]:
        """The region's cell centres at ``err`` and the cell size reached."""
        lo, hi = np.maximum(D - err, 0.0), D + err
        x0, y0 = np.max(L - hi[:, None], axis=0)
        x1, y1 = np.min(L + hi[:, None], axis=0)
        if site is not None:
            bx0, by0, bx1, by1 = site.bounds
            x0, y0, x1, y1 = max(x0, bx0), max(y0, by0), min(x1, bx1), min(y1, by1)
        if x1 <= x0 or y1 <= y0:
            return np.zeros((0, 2)), self.resolution
        origin = np.array([x0, y0])
        levels = max(0, math.ceil(math.log2(max(self.coarse / self.resolution, 1.0))))
        size = self.resolution * 2**levels
        nx, ny = math.ceil((x1 - x0) / size), math.ceil((y1 - y0) / size)
        ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        idx = np.column_stack([ix.ravel(), iy.ravel()])
        for level in range(levels, -1, -1):
            size = self.resolution * 2**level
            centres = origin + (idx + 0.5) * size
            idx = idx[_admits(centres, L, lo, hi, size * math.sqrt(0.5) if level else 0.0)]
            if level == 0 or len(idx) == 0:
                break
            if 4 * len(idx) > self.max_cells:
                break
            idx = (2 * idx[:, None, :] + np.array([[0, 0], [0, 1], [1, 0], [1, 1]])).reshape(-1, 2)
        cells = origin + (idx + 0.5) * size
        if site is not None and len(cells):
            cells = cells[site.is_free(cells)]
        return cells, size


def _collinear(L: np.ndarray, ratio: float = 0.15) -> bool:
    """Whether the landmarks lie nearly on one line (two always do): the ranges then admit a mirror."""
    if len(L) < 3:
        return True
    sv = np.linalg.svd(L - L.mean(0), compute_uv=False)
    return bool(sv[1] < ratio * sv[0])


def _admits(c: np.ndarray, L: np.ndarray, lo: np.ndarray, hi: np.ndarray, r: float) -> np.ndarray:
    """Which cells (centres ``c``, half-diagonal ``r``) may hold a point inside every annulus."""
    keep = np.ones(len(c), bool)
    for (lx, ly), a, b in zip(L, lo, hi):
        d2 = (c[:, 0] - lx) ** 2 + (c[:, 1] - ly) ** 2
        if r == 0.0:  # finest level: the strict test on the centre itself
            keep &= (d2 > a * a) & (d2 < b * b)
        else:
            d = np.sqrt(d2)
            keep &= (d + r > a) & (d - r < b)
    return keep


def _clusters(cells: np.ndarray, size: float) -> np.ndarray:
    """8-connected cluster labels (0-based) of grid cells."""
    ij = np.rint((cells - cells.min(0)) / size).astype(int)
    grid = np.zeros(ij.max(0) + 1, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    lab, _ = ndimage.label(grid, structure=np.ones((3, 3), bool))
    return lab[ij[:, 0], ij[:, 1]] - 1
