"""Trajectories: the tracker's CSV, the TUM format, timestamped truth, and matching them by time.

Frames
------
Everything is in the site's map frame (``x``, ``y`` on the floor, ``z`` up; see
:mod:`workbench.core.site`). A pose is the robot body's: origin on the camera's vertical axis,
``x`` forward along the heading, ``y`` left, ``z`` up (not the camera's optical frame, whose ``z`` points
forward); ``heading`` is counter-clockwise from the map's ``+x``.

TUM trajectory format (what evo and the TUM RGB-D tools read), one pose a line, ``#`` comments::

    timestamp tx ty tz qx qy qz qw

seconds and metres (whatever the site's unit: the format is SI), ``tz`` the camera's mount height,
the quaternion the rotation about the vertical axis by the heading: ``(0, 0, sin(h / 2), cos(h / 2))``.
Reading takes the yaw of any quaternion.

Trajectory CSV (:data:`CSV_COLUMNS`, what ``lwb track`` writes), in the site's units like every poses CSV
of the workbench::

    time, x, y, heading_deg, cov_xx, cov_xy, cov_yy, cov_tt, status, n_detections, frame, image, n_particles

seconds; ``x``, ``y`` and the position covariance in site units (squared), ``cov_tt`` the heading
variance in deg^2; ``status`` one of ``initializing``, ``tracking``, ``lost``. Only ``time``, ``x``, ``y``
are required on reading; ``heading`` (radians) stands in for ``heading_deg``.

Truth with time: the poses.csv of ``lwb synth --mode path`` (``image, x, y, heading_deg, ..., frame``)
with a ``time`` column, or ``frame`` and the frame rate (``fps`` of the ``manifest.json`` beside it, or
given). Kidnaps (teleports) are read from a ``kidnapped`` (or ``kidnap``) column, 1 on the first frame after
one, or the manifest's ``kidnaps`` (``[{"frame": k, "time": s}, ...]`` or seconds), else found as jumps of
more than :data:`JUMP` metres between frames of the truth.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.camera import Pose
from workbench.core.errors import InputError
from workbench.core.images import check_regular_file
from workbench.core.io_utils import atomic_write_text

from .io import read_poses_csv, write_csv

CSV_COLUMNS = (
    "time",
    "x",
    "y",
    "heading_deg",
    "cov_xx",
    "cov_xy",
    "cov_yy",
    "cov_tt",
    "status",
    "n_detections",
    "frame",
    "image",
    "n_particles",
)
STATUSES = ("initializing", "tracking", "lost")
TUM_SUFFIXES = (".tum", ".txt")
JUMP = 1.0  # metres in one frame: a truth step this long is a teleport (no robot drives 30 m/s)


@dataclass(frozen=True)
class Trajectory:
    """Timestamped poses in metres and radians, in time order.

    Parameters
    ----------
    t, x, y, heading : ndarray (N,)
        Seconds; metres; radians (NaN where unknown).
    status : tuple of str or None
        Per pose (:data:`STATUSES`), None when the source has none (a TUM file: every pose counts as a fix).
    covariance : ndarray (N, 3, 3) or None
        Over ``(x, y, heading)``, metres and radians.
    kidnaps : tuple of float
        Times (s) of teleports (truth only).
    source : str
        The file, for messages.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    status: tuple[str, ...] | None = None
    covariance: np.ndarray | None = None
    kidnaps: tuple[float, ...] = ()
    source: str = ""
    extra: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def xy(self) -> np.ndarray:
        return np.column_stack([self.x, self.y])

    def statuses(self) -> tuple[str, ...]:
        """Per pose, ``tracking`` where the source has no status."""
        return self.status if self.status is not None else ("tracking",) * len(self)


def from_states(states: Iterable[Any]) -> Trajectory:
    """A trajectory from :class:`~.particle_filter.TrackState` s (anything with ``t, x, y, heading,
    covariance, status``)."""
    s = list(states)
    cov = np.array([np.asarray(k.covariance, float) for k in s]).reshape(-1, 3, 3)
    return Trajectory(
        np.array([k.t for k in s], float),
        np.array([k.x for k in s], float),
        np.array([k.y for k in s], float),
        np.array([k.heading for k in s], float),
        tuple(k.status for k in s),
        cov,
        extra={
            n: np.array([getattr(k, n, np.nan) for k in s], float) for n in ("n_particles", "n_detections")
        },
        source="",
    )


# --- TUM -------------------------------------------------------------------------------------


def write_tum(
    path: str | Path,
    trajectory: Trajectory | Sequence[float],
    poses: Sequence[Pose] | None = None,
    z: float = 0.0,
) -> Path:
    """The TUM file (metres) of a :class:`Trajectory`, or of ``times`` and their ``poses`` (metres,
    radians); ``z`` the mount height. Poses without a finite position and heading are left out."""
    if isinstance(trajectory, Trajectory):
        rows = zip(trajectory.t, trajectory.x, trajectory.y, trajectory.heading)
    else:
        times = list(trajectory)
        if poses is None or len(poses) != len(times):
            raise ValueError("write_tum needs one pose per time")
        rows = zip(times, (p.x for p in poses), (p.y for p in poses), (p.theta for p in poses))
    lines = ["# timestamp tx ty tz qx qy qz qw  (map frame, metres; body x forward, z up)"]
    for t, x, y, h in rows:
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(h)):
            continue
        lines.append(f"{t:.6f} {x:.6f} {y:.6f} {z:.6f} 0 0 {math.sin(h / 2):.9f} {math.cos(h / 2):.9f}")
    atomic_write_text(path, "\n".join(lines) + "\n")
    return Path(path)


def read_tum(path: str | Path) -> Trajectory:
    """A TUM trajectory file; the heading is the quaternion's yaw. Time order is checked."""
    file = str(path)
    text = _read_text(path, "trajectory")
    rows = []
    for i, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise InputError(
                "must have 8 numbers: timestamp tx ty tz qx qy qz qw",
                file=file,
                field=f"line {i}",
                value=line,
            )
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise InputError(
                "must be numbers: timestamp tx ty tz qx qy qz qw", file=file, field=f"line {i}", value=line
            ) from None
        if not all(math.isfinite(v) for v in values):
            raise InputError("must be finite numbers", file=file, field=f"line {i}", value=line)
        rows.append(values)
    if not rows:
        raise InputError(
            "has no poses (TUM format: timestamp tx ty tz qx qy qz qw)", file=file, show_value=False
        )
    a = np.array(rows)
    qx, qy, qz, qw = a[:, 4], a[:, 5], a[:, 6], a[:, 7]
    if np.any(np.hypot(np.hypot(qx, qy), np.hypot(qz, qw)) < 1e-9):
        raise InputError("has a zero quaternion", file=file, field="qx qy qz qw", show_value=False)
    heading = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2))
    _check_order(a[:, 0], file)
    return Trajectory(a[:, 0], a[:, 1], a[:, 2], heading, None, None, (), file)


# --- the trajectory CSV ----------------------------------------------------------------------


def write_trajectory_csv(path: str | Path, trajectory: Trajectory, *, scale: float = 1.0) -> Path:
    """:data:`CSV_COLUMNS` in site units (``scale``: metres per site unit)."""
    cov = trajectory.covariance
    status = trajectory.statuses()
    extra = trajectory.extra
    rows = []
    for k in range(len(trajectory)):
        row: dict[str, Any] = {
            "time": f"{trajectory.t[k]:.6f}",
            "x": _num(trajectory.x[k] / scale),
            "y": _num(trajectory.y[k] / scale),
            "heading_deg": _num(math.degrees(trajectory.heading[k])),
            "status": status[k],
        }
        if cov is not None:
            c = cov[k]
            row.update(
                cov_xx=_num(c[0, 0] / scale**2),
                cov_xy=_num(c[0, 1] / scale**2),
                cov_yy=_num(c[1, 1] / scale**2),
                cov_tt=_num(math.degrees(math.degrees(c[2, 2]))),
            )
        for name in ("n_particles", "n_detections", "frame"):
            if name in extra and math.isfinite(extra[name][k]):
                row[name] = int(extra[name][k])
        rows.append(row)
    return write_csv(path, rows, CSV_COLUMNS)


def read_trajectory_csv(path: str | Path, *, scale: float = 1.0) -> Trajectory:
    """A trajectory CSV (module docstring) in site units (``scale``: metres per unit) as metres."""
    file = str(check_regular_file(path, what="trajectory"))
    rows = read_poses_csv(path, required=("time", "x", "y"))
    if not rows:
        raise InputError("has no rows", file=file, show_value=False)
    t = _column(rows, "time", file, required=True)
    x, y = _column(rows, "x", file) * scale, _column(rows, "y", file) * scale
    if "heading_deg" in rows[0]:
        heading = np.radians(_column(rows, "heading_deg", file))
    else:
        heading = _column(rows, "heading", file) if "heading" in rows[0] else np.full(len(rows), np.nan)
    status = None
    if "status" in rows[0]:
        status = tuple(r["status"] or "tracking" for r in rows)
        for i, s in enumerate(status, start=2):
            if s not in STATUSES:
                raise InputError(
                    f"must be one of {', '.join(STATUSES)}", file=file, field=f"row {i}: status", value=s
                )
    cov = None
    if all(f"cov_{k}" in rows[0] for k in ("xx", "xy", "yy")):
        c = {k: _column(rows, f"cov_{k}", file) for k in ("xx", "xy", "yy")}
        tt = (
            np.radians(np.radians(_column(rows, "cov_tt", file)))
            if "cov_tt" in rows[0]
            else np.full(len(t), np.nan)
        )
        cov = np.zeros((len(t), 3, 3))
        cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 0] = c["xx"] * scale**2, c["xy"] * scale**2, c["xy"] * scale**2
        cov[:, 1, 1], cov[:, 2, 2] = c["yy"] * scale**2, tt
    _check_order(t, file)
    return Trajectory(t, x, y, heading, status, cov, (), file)


def read_trajectory(path: str | Path, *, scale: float = 1.0) -> Trajectory:
    """A TUM file (``.tum``, ``.txt``; metres) or a trajectory CSV (site units, ``scale``)."""
    if Path(path).suffix.lower() in TUM_SUFFIXES:
        return read_tum(path)
    return read_trajectory_csv(path, scale=scale)


def is_trajectory_file(path: str | Path) -> bool:
    """Whether ``path`` holds a trajectory (TUM, or a CSV with ``time`` and no ``solver`` column: the
    per-image poses of ``lwb localize`` have a solver and no time)."""
    if Path(path).suffix.lower() in TUM_SUFFIXES:
        return True
    return _has_columns(path, ("time",), ("solver",))


def is_timestamped_truth(path: str | Path) -> bool:
    """Whether a truth CSV has ``time`` or ``frame`` (a path sequence) besides ``x``, ``y``."""
    return _has_columns(path, ("x", "y"), ()) and (
        _has_columns(path, ("time",), ()) or _has_columns(path, ("frame",), ())
    )


# --- truth -----------------------------------------------------------------------------------


def read_truth_trajectory(
    path: str | Path, *, scale: float = 1.0, fps: float | None = None, kidnaps: Sequence[float] | None = None
) -> Trajectory:
    """Timestamped truth (module docstring) in site units as metres; ``kidnaps`` (seconds) overrides what
    the file and its manifest say."""
    file = str(check_regular_file(path, what="truth"))
    rows = read_poses_csv(path, required=("x", "y"))
    if not rows:
        raise InputError("has no rows", file=file, show_value=False)
    manifest = _manifest(Path(path))
    if "time" in rows[0]:
        t = _column(rows, "time", file, required=True)
    elif "frame" in rows[0]:
        rate = fps if fps is not None else manifest.get("fps")
        if not isinstance(rate, int | float) or isinstance(rate, bool) or not rate > 0:
            raise InputError(
                "has frames but no time: give the frame rate (--fps) or keep the manifest.json "
                "with its fps beside it",
                file=file,
                field="frame",
                show_value=False,
            )
        t = _column(rows, "frame", file, required=True) / float(rate)
    else:
        raise InputError(
            "needs a time or a frame column to be matched with a trajectory",
            file=file,
            field="time",
            show_value=False,
        )
    x, y = _column(rows, "x", file, required=True) * scale, _column(rows, "y", file, required=True) * scale
    heading = (
        np.radians(_column(rows, "heading_deg", file))
        if "heading_deg" in rows[0]
        else np.full(len(t), np.nan)
    )
    order = np.argsort(t, kind="stable")
    t, x, y, heading = t[order], x[order], y[order], heading[order]
    if kidnaps is None:
        kidnaps = _kidnaps(rows, order, t, x, y, manifest, file)
    return Trajectory(t, x, y, heading, None, None, tuple(float(k) for k in kidnaps), file)


def _kidnaps(
    rows: list[dict[str, str]],
    order: np.ndarray,
    t: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    manifest: Mapping[str, Any],
    file: str,
) -> list[float]:
    for col in ("kidnapped", "kidnap"):
        if col in rows[0]:
            flags = np.array([rows[k][col].lower() in ("1", "true", "yes") for k in order], dtype=bool)
            return [float(v) for v in t[flags]]
    if "kidnaps" in manifest:
        value = manifest["kidnaps"]
        times = (
            [v.get("time") if isinstance(v, dict) else v for v in value] if isinstance(value, list) else None
        )
        if times is None or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in times):
            raise InputError(
                "must be a list of times in seconds or of {frame, time}",
                file=file,
                field="manifest.json kidnaps",
                value=value,
            )
        return [float(v) for v in times]
    step = np.hypot(np.diff(x), np.diff(y))
    return [float(v) for v in t[1:][step > JUMP]]


# --- matching --------------------------------------------------------------------------------


def match_times(
    estimate: Trajectory, truth: Trajectory, max_dt: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``(estimate index, truth index)`` pairs: each estimate's nearest truth time within ``max_dt``
    (default half the truth's median frame period, or 1 ms for a single truth pose)."""
    if not len(estimate) or not len(truth):
        return np.zeros(0, int), np.zeros(0, int)
    if max_dt is None:
        gaps = np.diff(truth.t)
        gaps = gaps[gaps > 0]
        max_dt = 0.5 * float(np.median(gaps)) if len(gaps) else 1e-3
    k = np.clip(np.searchsorted(truth.t, estimate.t), 1, max(len(truth) - 1, 1))
    left = np.maximum(k - 1, 0)
    right = np.minimum(k, len(truth) - 1)
    pick = np.where(np.abs(truth.t[left] - estimate.t) <= np.abs(truth.t[right] - estimate.t), left, right)
    ok = np.abs(truth.t[pick] - estimate.t) <= max_dt + 1e-9
    return np.flatnonzero(ok), pick[ok]


# --- helpers ---------------------------------------------------------------------------------


def _num(v: float) -> str:
    return f"{v:.9g}" if math.isfinite(v) else ""


def _read_text(path: str | Path, what: str) -> str:
    p = check_regular_file(path, what=what)
    try:
        return p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError("is not UTF-8 text", file=str(path), show_value=False) from None


def _column(rows: list[dict[str, str]], key: str, file: str, *, required: bool = False) -> np.ndarray:
    out = np.empty(len(rows))
    for i, row in enumerate(rows):
        text = row.get(key, "")
        if text == "":
            if required:
                raise InputError("must be a number", file=file, field=f"row {i + 2}: {key}", value=text)
            out[i] = np.nan
            continue
        try:
            out[i] = float(text)
        except ValueError:
            raise InputError("must be a number", file=file, field=f"row {i + 2}: {key}", value=text) from None
        if not math.isfinite(out[i]) and required:
            raise InputError("must be finite", file=file, field=f"row {i + 2}: {key}", value=text)
    return out


def _check_order(t: np.ndarray, file: str) -> None:
    back = np.flatnonzero(np.diff(t) < 0)
    if len(back):
        i = int(back[0]) + 1
        raise InputError(
            f"timestamps must not decrease (pose {i + 1} is earlier than pose {i})",
            file=file,
            field="time",
            value=float(t[i]),
        )


def _has_columns(path: str | Path, need: Sequence[str], refuse: Sequence[str]) -> bool:
    """Whether the CSV's header has ``need`` and none of ``refuse``; a missing file has neither (its reader
    says so), a FIFO or a folder is refused here (opening a FIFO would block)."""
    if not Path(path).exists():
        return False
    try:
        with open(check_regular_file(path, what="CSV"), encoding="utf-8-sig") as fh:
            header = fh.readline(65536)
    except (UnicodeDecodeError, OSError):
        return False
    cols = {c.strip() for c in header.strip().split(",")}
    return all(c in cols for c in need) and not any(c in cols for c in refuse)


def _manifest(path: Path) -> dict[str, Any]:
    m = path.parent / "manifest.json"
    try:
        data = json.loads(check_regular_file(m, what="manifest").read_text(encoding="utf-8"))
    except (InputError, OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}
