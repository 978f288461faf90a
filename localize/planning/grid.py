"""The plan of a whole site: :func:`predict_poses` over every free floor cell and heading, summed up per cell.

Cells are the tracking's :class:`~workbench.localize.tracking.measurement.SightGrid` at the plan's grid
size (their line of sight computed once); a cell is planned when its centre is free floor ``margin``
metres from walls and floor-standing landmarks. Per cell: the share of headings localized (the mean chance),
the share ambiguous, the median bound over the localized headings and the most look-alike poses of any
heading. The totals: the predicted single-frame localized share over all planned poses, the predicted
median position error (drawn from each localized pose's Cramer-Rao covariance) and the ambiguous
stretches (connected cells where at least :data:`STRETCH_SHARE` of the headings that see two boxes or more
are ambiguous).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from workbench.core.camera import Camera
from workbench.core.site import Site

from ..tracking.measurement import SightGrid
from .predict import Prediction, predict_poses
from .settings import MAX_POSES, PlanSettings
from .views import ViewModel

STRETCH_SHARE = 0.5  # of a cell's headings with two boxes or more, ambiguous: an ambiguous stretch
ERROR_DRAWS = 16  # draws per localized pose for the predicted median error
ERROR_SEED = 0


@dataclass
class SitePlan:
    """A site's plan: the grid (``origin``, ``cell``, ``shape``), per cell ``(nx, ny)`` maps (NaN where
    not planned), the per-pose prediction and the totals."""

    site: Site
    settings: PlanSettings
    origin: tuple[float, float]
    shape: tuple[int, int]
    planned: np.ndarray  # (nx, ny) bool
    localized: np.ndarray  # share of headings, (nx, ny)
    ambiguous: np.ndarray
    bound: np.ndarray  # median over localized headings, metres
    lookalikes: np.ndarray  # most look-alike poses over the headings
    boxes: np.ndarray  # mean usable boxes over the headings
    fixable: np.ndarray  # share of headings with two usable boxes or more
    prediction: Prediction
    totals: dict = field(default_factory=dict)
    stretches: list = field(default_factory=list)

    def centres(self) -> np.ndarray:
        """``(nx, ny, 2)`` cell centres."""
        c = self.settings.grid
        gx = self.origin[0] + (np.arange(self.shape[0]) + 0.5) * c
        gy = self.origin[1] + (np.arange(self.shape[1]) + 0.5) * c
        return np.stack(np.meshgrid(gx, gy, indexing="ij"), -1)


def plan_poses(site: Site, settings: PlanSettings) -> tuple[SightGrid, np.ndarray, np.ndarray]:
    """The sight grid, the planned cells (flat indices) and the headings."""
    grid = SightGrid.for_site(site, settings.grid)
    nx, ny = grid.shape
    gx, gy = np.meshgrid(
        grid.origin[0] + (np.arange(nx) + 0.5) * grid.cell,
        grid.origin[1] + (np.arange(ny) + 0.5) * grid.cell,
        indexing="ij",
    )
    centres = np.column_stack([gx.ravel(), gy.ravel()])
    planned = grid.free.copy()
    if planned.any():
        planned[planned] = site.is_free(centres[planned], settings.margin)
    cells = np.flatnonzero(planned)
    if len(cells) * settings.headings > MAX_POSES:
        from workbench.core.errors import ConfigError

        raise ConfigError(
            f"grid and headings give {len(cells) * settings.headings:,} poses on this site, at most "
            f"{MAX_POSES:,}: use a coarser grid or fewer headings",
            field="grid",
            value=settings.grid,
            show_field=False,
        )
    theta = 2 * math.pi * np.arange(settings.headings) / settings.headings
    return grid, cells, theta


def plan_site(
    site: Site, camera: Camera, settings: PlanSettings | None = None, *, progress: bool = False
) -> SitePlan:
    """Predict every planned pose and sum it up per cell (see the module docstring)."""
    s = PlanSettings() if settings is None else settings
    grid, cells, theta = plan_poses(site, s)
    nx, ny = grid.shape
    H = len(theta)
    centres = np.column_stack(
        [grid.origin[0] + (cells // ny + 0.5) * grid.cell, grid.origin[1] + (cells % ny + 0.5) * grid.cell]
    )
    X = np.column_stack([np.repeat(centres, H, axis=0), np.tile(theta, len(cells))])
    vm = ViewModel(site, camera, s)
    pred = _predict_chunked(site, camera, X, s, vm, np.repeat(grid.sees[cells], H, axis=0), progress)
    return summarise(site, s, grid.origin, (nx, ny), cells, H, pred)


def _predict_chunked(site, camera, X, s, vm, sees, progress) -> Prediction:
    """:func:`predict_poses` in chunks of cells (a progress bar, bounded memory)."""
    step = 8192
    parts = []
    chunks = range(0, len(X), step)
    if progress:
        from tqdm import tqdm

        chunks = tqdm(chunks, desc="plan", unit="chunk", leave=False)
    for a in chunks:
        parts.append(predict_poses(site, camera, X[a : a + step], s, model=vm, sees=sees[a : a + step]))
    if not parts:
        return predict_poses(site, camera, X, s, model=vm, sees=sees)
    cat = np.concatenate
    return Prediction(
        cat([p.X for p in parts]),
        cat([p.n_boxes for p in parts]),
        cat([p.bound for p in parts]),
        cat([p.covariance for p in parts]),
        cat([p.lookalikes for p in parts]),
        cat([p.status for p in parts]),
        cat([p.lookalike_at for p in parts]),
        cat([p.p_localized for p in parts]),
    )


def summarise(
    site: Site, s: PlanSettings, origin, shape, cells: np.ndarray, H: int, pred: Prediction
) -> SitePlan:
    """Per-cell maps, totals and stretches from the per-pose prediction (poses cell-major)."""
    nx, ny = shape
    n = len(cells)

    def cellmap(values: np.ndarray) -> np.ndarray:
        out = np.full(nx * ny, np.nan)
        out[cells] = values
        return out.reshape(nx, ny)

    loc = pred.p_localized.reshape(n, H)
    amb = pred.ambiguous.reshape(n, H)
    b = np.where(loc > 0, pred.bound.reshape(n, H), np.nan)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(b, axis=1) if n else np.zeros(0)
    planned = np.zeros(nx * ny, dtype=bool)
    planned[cells] = True
    plan = SitePlan(
        site,
        s,
        tuple(origin),
        (nx, ny),
        planned.reshape(nx, ny),
        cellmap(loc.mean(1)),
        cellmap(amb.mean(1)),
        cellmap(med),
        cellmap(pred.lookalikes.reshape(n, H).max(1)),
        cellmap(pred.n_boxes.reshape(n, H).mean(1)),
        cellmap((pred.n_boxes >= 2).reshape(n, H).mean(1)),
        pred,
    )
    plan.totals = totals(pred)
    plan.stretches = stretches(plan)
    return plan


def totals(pred: Prediction) -> dict:
    """The predicted shares over all poses and the predicted median error of the localized ones."""
    P = max(len(pred.status), 1)
    return {
        "poses": len(pred.status),
        "localized": float(pred.p_localized.sum() / P),
        "ambiguous": float(pred.ambiguous.sum() / P),
        "failed": float((pred.status == "failed").sum() / P),
        "median_bound_m": _nanmedian(pred.bound[pred.localized]),
        "median_error_m": predicted_median_error(pred),
    }


def predicted_median_error(pred: Prediction, seed: int = ERROR_SEED) -> float:
    """The median position error over localized poses, ``ERROR_DRAWS`` draws from each one's CRLB."""
    C = pred.covariance[pred.localized]
    if not len(C):
        return math.nan
    rng = np.random.default_rng(seed)
    Lc = np.linalg.cholesky(C + 1e-12 * np.eye(2))
    z = rng.standard_normal((len(C), ERROR_DRAWS, 2))
    e = np.einsum("nij,nkj->nki", Lc, z)
    return float(np.median(np.hypot(e[..., 0], e[..., 1])))


def _nanmedian(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else math.nan


def stretches(plan: SitePlan) -> list[dict]:
    """Connected cells where :data:`STRETCH_SHARE` of the headings with two boxes are ambiguous, largest
    first: their extent, area, room and mean ambiguous share."""
    with np.errstate(all="ignore"):
        amb = np.nan_to_num(plan.ambiguous / plan.fixable) >= STRETCH_SHARE
    labels, k = ndimage.label(amb)
    if not k:
        return []
    c = plan.settings.grid
    centres = plan.centres()
    out = []
    for lab in range(1, k + 1):
        ix, iy = np.nonzero(labels == lab)
        pts = centres[ix, iy]
        mid = pts.mean(0)
        rooms = plan.site.room_of(mid[None]) if plan.site.rooms else [None]
        out.append(
            {
                "cells": len(ix),
                "area_m2": float(len(ix) * c * c),
                "x0": float(pts[:, 0].min() - c / 2),
                "y0": float(pts[:, 1].min() - c / 2),
                "x1": float(pts[:, 0].max() + c / 2),
                "y1": float(pts[:, 1].max() + c / 2),
                "room": rooms[0] or "",
                "ambiguous": float(np.nanmean(plan.ambiguous[ix, iy])),
            }
        )
    return sorted(out, key=lambda r: -r["cells"])
