"""Trajectories: the tracker's CSV, the TUM format, and matching an estimate with its truth by time.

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

A TUM file, estimate or truth, may hold a 3D trajectory (the TUM RGB-D benchmark's ground truth is the
camera's optical frame in the motion-capture frame): it is taken on the floor plane as the map's
``x``-``y`` plane (:data:`TUM_PLANE`), ``tz`` dropped (kept in ``extra["z"]`` to be reported), the heading
the yaw about ``z`` of the pose's ``x`` axis. Seen from above, the ATE in that plane is evo's
``evo_ape`` (translation part) whenever both files have the same ``tz`` (or with its
``--project_to_plane xy``).

Trajectory CSV (:data:`CSV_COLUMNS`, what ``lwb track`` writes), in the site's units like every poses CSV
of the workbench::

    time, x, y, heading_deg, cov_xx, cov_xy, cov_yy, cov_tt, status, n_detections, frame, image, n_particles

seconds; ``x``, ``y`` and the position covariance in site units (squared), ``cov_tt`` the heading
variance in deg^2; ``status`` one of ``initializing``, ``tracking``, ``lost``. Only ``time``, ``x``, ``y``
are required on reading; ``heading`` (radians) stands in for ``heading_deg``.

Timestamped truth (``lwb synth``'s poses.csv, a TUM file) and its kidnaps are read by :mod:`.truth`.

Reading refuses, in one line naming the file, the line (TUM) or row (CSV, the header is row 1) and the
column: a number that is not finite or lies past its bound (:data:`MAX_TIME`, :data:`MAX_COORD`,
:data:`MAX_ANGLE`, :data:`MAX_VARIANCE`); a time that repeats or goes back (each estimate must meet at
most one truth pose, and evo's trajectory check refuses duplicates too); a zero quaternion. An estimate's
``x`` and ``y`` may be empty (or ``nan``) together: a pose without a position, which the metrics count as
not localized.
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.camera import Pose
from workbench.core.errors import InputError
from workbench.core.images import check_regular_file
from workbench.core.io_utils import atomic_write_text

from ..io import read_poses_csv, write_csv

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
TUM_PLANE = "the x-y plane (tz dropped, heading = yaw about z)"
T_MAX_DIFF = 0.01  # seconds: evo's default --t_max_diff for associating two trajectories by time

# Bounds on the numbers of a trajectory or truth file: far beyond any real recording (Unix time in seconds
# is about 2e9, a UTM northing 1e7 m), and small enough that their squares, sums and unit conversions stay
# finite. A number past them is a broken file, refused with its line and column.
MAX_TIME = 1e12  # seconds
MAX_COORD = 1e9  # metres or site units
MAX_ANGLE = 1e6  # degrees or radians
MAX_VARIANCE = 1e18  # site units squared, deg^2
MIN_QUATERNION_NORM = 1e-9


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


TUM_FIELDS = ("timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
TUM_LIMITS = (MAX_TIME, MAX_COORD, MAX_COORD, MAX_COORD, MAX_COORD, MAX_COORD, MAX_COORD, MAX_COORD)


def read_tum(path: str | Path, *, what: str = "trajectory") -> Trajectory:
    """A TUM trajectory file (``what`` names it in messages: trajectory or truth) on :data:`TUM_PLANE`;
    the heading is the yaw of the normalised quaternion, ``extra["z"]`` the dropped ``tz``. Times must
    increase strictly (a duplicated time is refused, as evo's trajectory check does)."""
    file = str(path)
    text = _read_text(path, what)
    rows, lines = [], []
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
        values = [
            _number(p, file, f"line {i}: {name}", limit)
            for p, name, limit in zip(parts, TUM_FIELDS, TUM_LIMITS)
        ]
        q = np.array(values[4:])
        norm = float(np.linalg.norm(q))
        if not norm >= MIN_QUATERNION_NORM:
            raise InputError(
                "must be a rotation: the quaternion qx qy qz qw has norm 0",
                file=file,
                field=f"line {i}: qx qy qz qw",
                value=" ".join(parts[4:]),
            )
        rows.append(values[:4] + list(q / norm))
        lines.append(i)
    if not rows:
        raise InputError(
            "has no poses (TUM format: timestamp tx ty tz qx qy qz qw)", file=file, show_value=False
        )
    a = np.array(rows)
    qx, qy, qz, qw = a[:, 4], a[:, 5], a[:, 6], a[:, 7]
    heading = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2))
    _check_order(a[:, 0], file, lines, "line")
    return Trajectory(a[:, 0], a[:, 1], a[:, 2], heading, None, None, (), file, {"z": a[:, 3]})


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
    """A trajectory CSV (module docstring) in site units (``scale``: metres per unit) as metres.

    ``x`` and ``y`` empty (or ``nan``) together: a pose without a position (the tracker found none); any
    other number must be finite and within its bound (:data:`MAX_COORD` and the like). Times must increase
    strictly."""
    file = str(check_regular_file(path, what="trajectory"))
    rows = _rows(path, ("time", "x", "y"), file)
    t = _column(rows, "time", file, required=True)
    x, y = _column(rows, "x", file) * scale, _column(rows, "y", file) * scale
    half = np.flatnonzero(np.isnan(x) != np.isnan(y))
    if len(half):
        i = int(half[0])
        raise InputError(
            "x and y must be both numbers or both empty (no position)",
            file=file,
            field=f"row {i + 2}: x, y",
            value=f"{rows[i]['x']},{rows[i]['y']}",
        )
    if "heading_deg" in rows[0]:
        heading = np.radians(_column(rows, "heading_deg", file, limit=MAX_ANGLE))
    elif "heading" in rows[0]:
        heading = _column(rows, "heading", file, limit=MAX_ANGLE)
    else:
        heading = np.full(len(rows), np.nan)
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
        c = {k: _column(rows, f"cov_{k}", file, limit=MAX_VARIANCE) for k in ("xx", "xy", "yy", "tt")}
        for k in ("xx", "yy", "tt"):
            bad = np.flatnonzero(c[k] < 0)
            if len(bad):
                i = int(bad[0])
                raise InputError(
                    "must be a variance (>= 0)",
                    file=file,
                    field=f"row {i + 2}: cov_{k}",
                    value=rows[i][f"cov_{k}"],
                )
        cov = np.zeros((len(t), 3, 3))
        cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 0] = c["xx"] * scale**2, c["xy"] * scale**2, c["xy"] * scale**2
        cov[:, 1, 1], cov[:, 2, 2] = c["yy"] * scale**2, np.radians(np.radians(c["tt"]))
    _check_order(t, file, np.arange(len(t)) + 2, "row")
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


# --- matching --------------------------------------------------------------------------------


def match_times(
    estimate: Trajectory, truth: Trajectory, max_dt: float = T_MAX_DIFF
) -> tuple[np.ndarray, np.ndarray]:
    """``(estimate index, truth index)`` pairs by time, as evo's ``associate_trajectories`` pairs them:
    each pose of the shorter trajectory (the estimate when both are as long) meets the nearest pose in
    time of the other (the earlier on a tie) when they lie at most ``max_dt`` seconds apart (evo's
    ``--t_max_diff``). Pairs are one to one: where two poses would meet the same one (poses closer than
    ``2 * max_dt``, where evo pairs it twice), the nearer in time keeps it (the earlier on a tie).
    Sorted by the estimate's index."""
    if not len(estimate) or not len(truth):
        return np.zeros(0, int), np.zeros(0, int)
    estimate_longer = len(estimate) > len(truth)
    short, long = (truth.t, estimate.t) if estimate_longer else (estimate.t, truth.t)
    k = np.searchsorted(long, short)
    left = np.clip(k - 1, 0, len(long) - 1)
    right = np.clip(k, 0, len(long) - 1)
    pick = np.where(np.abs(long[left] - short) <= np.abs(long[right] - short), left, right)
    gap = np.abs(long[pick] - short)
    si = np.flatnonzero(gap <= max_dt)
    li = pick[si]
    # one to one: by (long index, gap, short index), the first of each long index stays
    order = np.lexsort((si, gap[si], li))
    first = np.ones(len(order), bool)
    first[1:] = li[order][1:] != li[order][:-1]
    si = np.sort(si[order][first])
    li = pick[si]
    ei, ti = (li, si) if estimate_longer else (si, li)
    order = np.argsort(ei, kind="stable")
    return ei[order], ti[order]


# --- helpers ---------------------------------------------------------------------------------


def _num(v: float) -> str:
    return f"{v:.9g}" if math.isfinite(v) else ""


def _read_text(path: str | Path, what: str) -> str:
    p = check_regular_file(path, what=what)
    try:
        return p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError("is not UTF-8 text", file=str(path), show_value=False) from None



def _number(text: str, file: str, field: str, limit: float) -> float:
    """``text`` as a finite number within ``+-limit``, else an InputError naming ``field``."""
    try:
        v = float(text)
    except ValueError:
        raise InputError("must be a number", file=file, field=field, value=text) from None
    if not (math.isfinite(v) and abs(v) <= limit):
        raise InputError(f"must be a finite number within +-{limit:g}", file=file, field=field, value=text)
    return v


def _column(
    rows: list[dict[str, str]], key: str, file: str, *, required: bool = False, limit: float | None = None
) -> np.ndarray:
    """``key`` of every row as numbers within ``+-limit`` (:data:`MAX_TIME` for ``time``, else
    :data:`MAX_COORD`); an optional field may be empty or ``nan`` (unknown: NaN), never infinite."""
    if limit is None:
        limit = MAX_TIME if key == "time" else MAX_COORD
    out = np.empty(len(rows))
    for i, row in enumerate(rows):
        text = row.get(key, "")
        if not required and (text == "" or text.lower() == "nan"):
            out[i] = np.nan
            continue
        if text == "":
            raise InputError("must be a number", file=file, field=f"row {i + 2}: {key}", value=text)
        out[i] = _number(text, file, f"row {i + 2}: {key}", limit)
    return out


def _check_order(t: np.ndarray, file: str, lines: Sequence[int] | np.ndarray, unit: str) -> None:
    """Times strictly increasing; ``lines`` the line (``unit``: ``line`` or ``row``) of each time."""
    step = np.diff(t)
    back = np.flatnonzero(step <= 0)
    if len(back):
        i = int(back[0]) + 1
        a, b = int(lines[i - 1]), int(lines[i])
        same = step[i - 1] == 0
        raise InputError(
            f"timestamps must increase: {unit} {b} "
            + (f"repeats the time of {unit} {a}" if same else f"is earlier than {unit} {a}"),
            file=file,
            field=f"{unit} {b}: time",
            value=float(t[i]),
        )


def _rows(path: str | Path, required: Sequence[str], file: str) -> list[dict[str, str]]:
    """The rows of a CSV (:func:`~.io.read_poses_csv`); a repeated column, a field past the csv module's
    size limit, text that is not UTF-8 or no rows at all is refused."""
    try:
        rows = read_poses_csv(path, required=required)
    except csv.Error as exc:
        raise InputError(f"is not a readable CSV ({exc})", file=file, show_value=False) from None
    except UnicodeDecodeError:
        raise InputError("is not UTF-8 text", file=file, show_value=False) from None
    with open(path, newline="", encoding="utf-8-sig") as fh:
        header = next(csv.reader([fh.readline(1 << 20)]), [])
    names = [c.strip() for c in header]
    repeated = sorted(c for c, n in Counter(names).items() if n > 1)
    if repeated:
        raise InputError("has a repeated column", file=file, field=repeated[0], value=",".join(names))
    if not rows:
        raise InputError("has no rows", file=file, show_value=False)
    return rows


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

