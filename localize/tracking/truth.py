"""Timestamped truth: the poses a trajectory is evaluated against, read with their kidnaps.

Truth with time: a TUM file (``.tum``, ``.txt``; metres, as :mod:`.trajectory` describes it), or the
poses.csv of ``lwb synth --mode path`` (``image, x, y, heading_deg, ..., frame``) with a ``time`` column,
or ``frame`` and the frame rate (``fps`` of the ``manifest.json`` beside it, or given). Kidnaps
(teleports) are read from a ``kidnapped`` (or ``kidnap``) column, 1 on the first frame after one, or
the manifest's ``kidnaps`` (``[{"frame": k, "time": s}, ...]`` or seconds), else found as jumps of more
than :data:`JUMP` metres between frames of the truth.

Reading refuses, in one line naming the file, the row and the column, what the trajectory readers of
:mod:`.trajectory` refuse, and besides: a frame past :data:`MAX_FRAME`; a frame rate outside
:data:`FPS_RANGE`; a kidnap not after the truth's first pose or past its last.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.errors import InputError
from workbench.core.images import check_regular_file
from workbench.core.json_input import loads_json

from .trajectory import (
    MAX_ANGLE,
    TUM_SUFFIXES,
    Trajectory,
    _check_order,
    _column,
    _has_columns,
    _rows,
    read_tum,
)

JUMP = 1.0  # metres in one frame: a truth step this long is a teleport (no robot drives 30 m/s)
MAX_FRAME = 1e12  # frame numbers of a truth given by frames (the other bounds: see .trajectory)
FPS_RANGE = (1e-3, 1e4)  # frames per second of a truth given by frame numbers
FLAG_TRUE, FLAG_FALSE = ("1", "true", "yes"), ("", "0", "false", "no")


def is_timestamped_truth(path: str | Path) -> bool:
    """Whether the truth is a TUM file or a CSV with ``time`` or ``frame`` (a path sequence) besides ``x``,
    ``y``."""
    if Path(path).suffix.lower() in TUM_SUFFIXES:
        return True
    return _has_columns(path, ("x", "y"), ()) and (
        _has_columns(path, ("time",), ()) or _has_columns(path, ("frame",), ())
    )


def read_truth_trajectory(
    path: str | Path, *, scale: float = 1.0, fps: float | None = None, kidnaps: Sequence[float] | None = None
) -> Trajectory:
    """Timestamped truth (the module docstring) in site units as metres; ``kidnaps`` (seconds) overrides what
    the file and its manifest say. Every pose needs a finite position; no two may share a time; each
    kidnap lies after the first pose and no later than the last. A TUM file (``.tum``, ``.txt``) is read
    by :func:`read_tum` (metres: ``scale`` and ``fps`` do not apply); its kidnaps are ``kidnaps``, else
    the manifest's beside it, else the jumps."""
    if Path(path).suffix.lower() in TUM_SUFFIXES:
        return _tum_truth(path, kidnaps)
    file = str(check_regular_file(path, what="truth"))
    rows = _rows(path, ("x", "y"), file)
    manifest = _manifest(Path(path))
    if "time" in rows[0]:
        t = _column(rows, "time", file, required=True)
    elif "frame" in rows[0]:
        t = _column(rows, "frame", file, required=True, limit=MAX_FRAME) / _frame_rate(fps, manifest, file)
    else:
        raise InputError(
            "needs a time or a frame column to be matched with a trajectory",
            file=file,
            field="time",
            show_value=False,
        )
    x = _column(rows, "x", file, required=True) * scale
    y = _column(rows, "y", file, required=True) * scale
    heading = (
        np.radians(_column(rows, "heading_deg", file, limit=MAX_ANGLE))
        if "heading_deg" in rows[0]
        else np.full(len(t), np.nan)
    )
    order = np.argsort(t, kind="stable")
    t, x, y, heading = t[order], x[order], y[order], heading[order]
    _check_order(t, file, order + 2, "row")
    if kidnaps is None:
        found = _kidnaps(rows, order, t, x, y, manifest, file)
    else:
        found = [(_as_float(k), file, "--kidnaps", k) for k in kidnaps]  # the CLI's option gives them
    _check_kidnaps(found, t)
    return Trajectory(t, x, y, heading, None, None, tuple(sorted(k for k, *_ in found)), file)


def _tum_truth(path: str | Path, kidnaps: Sequence[float] | None) -> Trajectory:
    """A TUM truth file with its kidnaps (:func:`read_truth_trajectory`)."""
    tum = read_tum(path, what="truth")
    file = tum.source
    if kidnaps is None:
        order = np.arange(len(tum))
        found = _kidnaps([{}], order, tum.t, tum.x, tum.y, _manifest(Path(path)), file)
    else:
        found = [(_as_float(k), file, "--kidnaps", k) for k in kidnaps]
    _check_kidnaps(found, tum.t)
    return Trajectory(
        tum.t, tum.x, tum.y, tum.heading, None, None, tuple(sorted(k for k, *_ in found)), file, tum.extra
    )


def _check_kidnaps(found: Sequence[tuple[float, str, str, Any]], t: np.ndarray) -> None:
    """Each kidnap finite, after the truth's first pose and no later than its last."""
    for k, where, name, value in found:
        if not (math.isfinite(k) and t[0] < k <= t[-1]):
            raise InputError(
                f"must be a time after the truth's first pose and no later than its last "
                f"({t[0]:.6g} < time <= {t[-1]:.6g} s)",
                file=where,
                field=name,
                value=value,
            )


def _frame_rate(fps: float | None, manifest: Mapping[str, Any], file: str) -> float:
    """The frame rate of a truth with frames: ``fps`` (given) or the manifest's, within :data:`FPS_RANGE`."""
    rate = fps if fps is not None else manifest.get("fps")
    if rate is None:
        raise InputError(
            "has frames but no time: give the frame rate (--fps) or keep the manifest.json "
            "with its fps beside it",
            file=file,
            field="frame",
            show_value=False,
        )
    lo, hi = FPS_RANGE
    if not isinstance(rate, int | float) or isinstance(rate, bool) or not lo <= rate <= hi:
        raise InputError(
            f"must be a frame rate from {lo:g} to {hi:g} frames per second",
            file=file if fps is not None else str(Path(file).parent / "manifest.json"),
            field="fps",
            value=rate,
        )
    return float(rate)


def _kidnaps(
    rows: list[dict[str, str]],
    order: np.ndarray,
    t: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    manifest: Mapping[str, Any],
    file: str,
) -> list[tuple[float, str, str, Any]]:
    """``(time, file, field, value)`` of each kidnap: the column's flags, the manifest's list, or the
    truth's jumps."""
    for col in ("kidnapped", "kidnap"):
        if col in rows[0]:
            out = []
            for j, k in enumerate(order):
                flag = rows[k][col].lower()
                if flag not in FLAG_TRUE + FLAG_FALSE:
                    raise InputError(
                        "must be 1 or 0 (true or false)",
                        file=file,
                        field=f"row {k + 2}: {col}",
                        value=rows[k][col],
                    )
                if flag in FLAG_TRUE:
                    out.append((float(t[j]), file, f"row {k + 2}: {col}", rows[k][col]))
            return out
    if "kidnaps" in manifest:
        value = manifest["kidnaps"]
        times = (
            [v.get("time") if isinstance(v, dict) else v for v in value] if isinstance(value, list) else None
        )
        where = str(Path(file).parent / "manifest.json")
        if times is None or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in times):
            raise InputError(
                "must be a list of times in seconds or of {frame, time}",
                file=where,
                field="kidnaps",
                value=value,
            )
        return [(_as_float(v), where, f"kidnaps[{i}]", v) for i, v in enumerate(times)]
    step = np.hypot(np.diff(x), np.diff(y))
    return [(float(v), file, "kidnap", float(v)) for v in t[1:][step > JUMP]]



def _as_float(v: Any) -> float:
    """``float(v)``; a number too large for a float (a JSON integer of 400 digits) is infinite."""
    try:
        return float(v)
    except OverflowError:
        return math.inf


def _manifest(path: Path) -> dict[str, Any]:
    m = path.parent / "manifest.json"
    try:
        data = loads_json(check_regular_file(m, what="manifest").read_text(encoding="utf-8"), file=m)
    except (InputError, OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}
