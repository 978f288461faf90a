"""Localization from landmark boxes: ranging, calibration, trilateration solvers, uncertainty (no torch).

The subpackages: :mod:`.ranging` (a box -> its range and bearing, the per-landmark focal calibration),
:mod:`.solvers` (trilateration, the error-bounded region, uncertainty), :mod:`.association` (which
instance of a repeated class a box sees), :mod:`.tracking` (the particle filter and ``lwb track``'s loop,
trajectories), :mod:`.camera_calibration` and :mod:`.cli`; beside them what they share: the observations,
the I/O, batch localization and pose evaluation.

The names below are importable from ``workbench.localize`` itself. Each is imported on first use, so that
``import workbench.localize.cli`` (``lwb --help``) stays argparse-only.
"""

from __future__ import annotations

import importlib
from typing import Any

# name -> the module (under workbench.localize) that defines it; an entry whose module ends in the name
# itself gives the module (``from workbench.localize import particle_filter``)
_EXPORTS = {
    "Observation": "observations",
    "ImageDetections": "io",
    "RangingSettings": "ranging.types",
    "RangedBox": "ranging.types",
    "range_boxes": "ranging.boxes",
    "observations_from_boxes": "ranging.boxes",
    "LocalizationError": "solvers.base",
    "localize": "solvers.registry",
    "make_solver": "solvers.registry",
    "Associator": "association.associator",
    "MonteCarloLocalizer": "tracking.particle_filter",
    "MCLSettings": "tracking.settings",
    "TrackState": "tracking.particle_filter",
    "Trajectory": "tracking.trajectory",
    "evaluate_trajectory": "tracking.trajectory_metrics",
    "CameraCalibration": "camera_calibration.calibration",
    "particle_filter": "tracking.particle_filter",
    "projective_batch": "ranging.projective_batch",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    where = _EXPORTS.get(name)
    if where is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = importlib.import_module(f"{__name__}.{where}")
    value = module if where.rsplit(".", 1)[-1] == name else getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
