"""Many images at once: frames -> ranged boxes -> every chosen solver -> pose records (no torch).

Batch use never stops at one bad image: a solver's failure is a status in its record, and a gated
box is a row with its reason in the ranges table. The Cramer-Rao bound of each estimate is
evaluated at the estimate from the observations it used (:mod:`workbench.localize.solvers.uncertainty`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from workbench.core.camera import Camera
from workbench.core.config import suggest
from workbench.core.errors import ConfigError
from workbench.core.site import Site

from .io import ImageDetections, PoseRecord, ranged_rows
from .observations import Observation, observations_to_arrays
from .ranging.boxes import RangingSettings, range_boxes, to_observation
from .solvers.registry import SOLVERS, make_solver
from .solvers.uncertainty import ObservationModel, fisher_information, gdop, position_error_bound


def solver_names(spec: str | Sequence[str]) -> list[str]:
    """``"all"``, one name or a comma list -> solver names, refusing unknown ones with the nearest."""
    names = [s.strip() for s in (spec.split(",") if isinstance(spec, str) else spec) if s.strip()]
    if names == ["all"]:
        return list(SOLVERS)
    for n in names:
        if n not in SOLVERS:
            raise ConfigError(f"unknown solver {n!r}.{suggest(n, [*SOLVERS, 'all'])} "
                              f"Valid: {', '.join(SOLVERS)}, all", field="solver", show_value=False)
    if not names:
        raise ConfigError("no solver given", field="solver", show_value=False)
    return names


def _used_mask(solver: Any, n: int) -> np.ndarray:
    for attr in ("inliers_", "used_"):
        mask = getattr(solver, attr, None)
        if mask is not None and len(mask) == n:
            return np.asarray(mask, bool)
    return np.ones(n, bool)


def crlb_bound(observations: Sequence[Observation], position: np.ndarray, heading: float | None) -> float:
    """``sqrt(tr J^-1)`` (metres) at ``position`` from ``observations`` (heights, ranges, bearings)."""
    if not observations or not np.isfinite(position).all():
        return math.nan
    a = observations_to_arrays(observations)
    with_b = np.isfinite(a["bearing"]) & np.isfinite(a["sigma_bearing"])
    model = ObservationModel(
        fH=a["fH"], sigma_h=a["sigma_h"], sigma_range=a["sigma_range"], bearing_rows=with_b,
        sigma_bearing=np.where(with_b, a["sigma_bearing"], np.nan),
    )
    J = fisher_information(
        position, a["landmarks"], model, heading=heading if heading is not None and with_b.any() else None
    )
    return position_error_bound(J)


def _gdop(observations: Sequence[Observation], position: np.ndarray) -> float:
    if len(observations) < 2 or not np.isfinite(position).all():
        return math.nan
    return gdop(position, np.array([o.position for o in observations]))


def solve(
    image: str,
    observations: Sequence[Observation],
    solvers: Mapping[str, Any],
    site: Site,
    *,
    n_detections: int | None = None,
    n_gated: int = 0,
) -> list[PoseRecord]:
    """Every solver on one image's observations; failures become statuses, never exceptions."""
    obs = list(observations)
    records = []
    for name, solver in solvers.items():
        solver.fit(obs, site)
        used = _used_mask(solver, len(obs))
        ok = solver.status_ == "ok"
        message = solver.message_
        if solver.status_ == "too_few_landmarks" and n_gated:
            message += f"; {n_gated} box(es) gated (their reasons are in the ranges CSV)"
        pos = np.asarray(solver.position_, dtype=float)
        cov = np.asarray(solver.covariance_, dtype=float)
        records.append(PoseRecord(
            image=image, solver=name, x=float(pos[0]), y=float(pos[1]),
            heading=solver.heading_ if ok else None, status=solver.status_, message=message,
            n_detections=len(obs) + n_gated if n_detections is None else n_detections,
            n_used=int(used.sum()) if ok else 0, n_gated=n_gated,
            covariance=cov[:2, :2] if cov.shape[0] >= 2 else np.full((2, 2), np.nan),
            crlb_bound=crlb_bound([o for o, u in zip(obs, used) if u], pos, solver.heading_)
            if ok else math.nan,
            flags=tuple(getattr(solver, "flags_", ())),
            gdop=_gdop([o for o, u in zip(obs, used) if u], pos) if ok else math.nan,
        ))
    return records


def make_solvers(names: Iterable[str], params: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Fresh solvers by name; ``params`` go to every solver that has such a parameter."""
    params = dict(params or {})
    unknown = [k for k in params if not any(k in SOLVERS[n]._param_names() for n in SOLVERS)]
    if unknown:
        every = sorted({p for n in SOLVERS for p in SOLVERS[n]._param_names()})
        raise ConfigError(f"no solver has a parameter {unknown[0]!r}.{suggest(unknown[0], every)} "
                          f"Parameters: {', '.join(every)}", field=unknown[0], show_value=False)
    solvers = {n: make_solver(n, **{k: v for k, v in params.items() if k in SOLVERS[n]._param_names()})
               for n in names}
    for solver in solvers.values():  # a bad value is a one-line error now, not a traceback at the first fit
        try:
            solver._validate_params()
        except ValueError as exc:
            raise ConfigError(f"{type(solver).__name__}: {exc}", field="param", show_value=False) from None
    return solvers


def localize_frames(
    frames: Iterable[ImageDetections],
    camera: Camera,
    site: Site,
    solvers: Mapping[str, Any],
    settings: RangingSettings | None = None,
    *,
    progress: bool = False,
) -> tuple[list[PoseRecord], list[dict[str, Any]]]:
    """Range and solve every frame: ``(pose records, ranges table rows in site units)``."""
    from tqdm import tqdm

    settings = settings or RangingSettings()
    records: list[PoseRecord] = []
    table: list[dict[str, Any]] = []
    frames = list(frames)
    for frame in tqdm(frames, desc="localize", unit="img", disable=not progress):
        ranged = range_boxes(frame.detections, camera, site, settings, image_size=frame.size,
                             source=frame.source)
        table.extend(ranged_rows(frame.image, ranged, site))
        obs = [to_observation(r, site, camera) for r in ranged if r.ok]
        records.extend(solve(frame.image, obs, solvers, site, n_detections=len(ranged),
                             n_gated=len(ranged) - len(obs)))
    return records, table
