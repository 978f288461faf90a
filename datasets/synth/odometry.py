"""Path mode's sequence truth: the odometry a robot would report, with drift, and kidnapping events.

``odometry.csv`` (one row per frame, site units; row ``i`` is the motion from frame ``i - 1`` to
``i``, row 0 none)::

    frame, time, dx, dy, dtheta_deg, odom_x, odom_y, odom_heading_deg

``dx`` forward, ``dy`` left, in the robot frame of frame ``i - 1``; ``odom_*`` the same motions
integrated from ``(0, 0, 0)`` at frame 0 (the odometry frame, which drifts from the map). The
noise is the odometry motion model of Thrun, Burgard and Fox (*Probabilistic Robotics*, table
5.6) in standard-deviation form: each step splits into a turn, a straight move and a turn, each
perturbed by a normal error whose std grows with the step's rotation and translation.

A kidnap at frame ``k`` teleports the robot to a random free pose far from where it was; the
odometry of that step reports the motion of the step before (what the wheels did), not the jump.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from workbench.core.camera import Pose
from workbench.core.config import require
from workbench.core.errors import InputError

from ..synth_limits import MIN_KIDNAP_GAP
from .poses import _random_free, path_poses
from .scene import Scene

ODOMETRY_COLUMNS = ("frame", "time", "dx", "dy", "dtheta_deg", "odom_x", "odom_y", "odom_heading_deg")
KIDNAP_DISTANCE = 4.0  # metres: a teleport lands at least this far away where the floor allows


@dataclass(frozen=True)
class OdometryNoise:
    """Drift of the written odometry: std of each error per unit of motion (alpha1..alpha4).

    Parameters
    ----------
    rot_rot : float
        Rotation error per radian turned (alpha1), rad/rad.
    rot_trans : float
        Rotation error per metre travelled (alpha2), rad/m.
    trans_trans : float
        Translation error per metre travelled (alpha3), m/m.
    trans_rot : float
        Translation error per radian turned (alpha4), m/rad.
    """

    rot_rot: float = 0.02
    rot_trans: float = 0.02
    trans_trans: float = 0.02
    trans_rot: float = 0.005

    def __post_init__(self) -> None:
        for name in ("rot_rot", "rot_trans", "trans_trans", "trans_rot"):
            v = getattr(self, name)
            require(math.isfinite(v) and 0 <= v <= 1, f"odometry_noise.{name}", "lie in [0, 1]", v)

    @classmethod
    def parse(cls, text: str) -> OdometryNoise:
        """``A`` (all four alike, 0 for exact odometry) or ``A1,A2,A3,A4``."""
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            values = []
        if len(values) not in (1, 4) or not all(math.isfinite(v) and 0 <= v <= 1 for v in values):
            raise InputError(
                "must be one number or four comma-separated numbers in [0, 1] (alpha1..alpha4: rotation per "
                "radian, rotation per metre, translation per metre, translation per radian)",
                field="--odometry-noise", value=text,
            )
        return cls(*(values * 4 if len(values) == 1 else values))


def relative_motion(poses: Sequence[Pose]) -> np.ndarray:
    """``(N, 3)`` motions ``dx, dy, dtheta`` from each pose to the next, in the first's frame (row 0: 0)."""
    p = np.array([[q.x, q.y, q.theta] for q in poses], dtype=float).reshape(-1, 3)
    out = np.zeros_like(p)
    d = np.diff(p[:, :2], axis=0)
    c, s = np.cos(p[:-1, 2]), np.sin(p[:-1, 2])
    out[1:, 0], out[1:, 1] = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    out[1:, 2] = np.angle(np.exp(1j * np.diff(p[:, 2])))
    return out


def noisy(motion: np.ndarray, noise: OdometryNoise, rng: np.random.Generator) -> np.ndarray:
    """``motion`` ``(N, 3)`` with the motion model's errors drawn from ``rng`` (all rows at once)."""
    trans = np.hypot(motion[:, 0], motion[:, 1])
    rot1 = np.where(trans > 1e-9, np.arctan2(motion[:, 1], motion[:, 0]), 0.0)
    rot2 = np.angle(np.exp(1j * (motion[:, 2] - rot1)))
    a1, a2, a3, a4 = noise.rot_rot, noise.rot_trans, noise.trans_trans, noise.trans_rot
    e = rng.standard_normal((len(motion), 3))
    r1 = rot1 + e[:, 0] * np.hypot(a1 * rot1, a2 * trans)
    t = trans + e[:, 1] * np.hypot(a3 * trans, a4 * (np.abs(rot1) + np.abs(rot2)))
    r2 = rot2 + e[:, 2] * np.hypot(a1 * rot2, a2 * trans)
    return np.column_stack([t * np.cos(r1), t * np.sin(r1), np.angle(np.exp(1j * (r1 + r2)))])


def integrate(motion: np.ndarray) -> np.ndarray:
    """Poses ``(N, 3)`` reached by chaining ``motion`` from ``(0, 0, 0)`` (row 0 is the start)."""
    out = np.zeros((len(motion), 3))
    for i in range(1, len(motion)):  # a chain: each step needs the heading before it
        x, y, th = out[i - 1]
        dx, dy, dth = motion[i]
        c, s = math.cos(th), math.sin(th)
        out[i] = x + dx * c - dy * s, y + dx * s + dy * c, th + dth
    out[:, 2] = np.angle(np.exp(1j * out[:, 2]))
    return out


def kidnap_frames(n: int, fps: float, rng: np.random.Generator, *, count: int = 0,
                  times: Sequence[float] = ()) -> list[int]:
    """The frames at which the robot is teleported: at ``times`` (seconds), or ``count`` spread over the walk.

    Random ones fall one in each of ``count + 1`` equal parts' boundaries, jittered by a fifth of
    a part, so that the tracker has time to recover between two.
    """
    require(isinstance(count, int) and count >= 0, "kidnap", "be a non-negative integer", count)
    if times:
        require(not count, "kidnap", "be given as a count or as times, not both", (count, list(times)))
        # a time far past the walk (1e308 s) is refused before it is rounded to a frame (an overflow)
        near = all(math.isfinite(float(t) * fps) and abs(float(t) * fps) <= n for t in times)
        frames = sorted({round(float(t) * fps) for t in times}) if near else [-1]
        require(near and frames[0] >= 1 and frames[-1] <= n - 1,
                "kidnap_at", f"lie inside the walk, after the first frame (1/fps .. {(n - 1) / fps:g} s)",
                list(times))
        return frames
    require(count <= max(0, (n - 1) // MIN_KIDNAP_GAP), "kidnap",
            f"leave at least {MIN_KIDNAP_GAP} frames between kidnaps ({n} frames)", count)
    part = n / (count + 1)
    frames = [round((k + 1) * part + rng.uniform(-0.2, 0.2) * part) for k in range(count)]
    return sorted({min(max(f, 1), n - 1) for f in frames})


def kidnap_destination(scene: Scene, rng: np.random.Generator, here: np.ndarray, margin: float) -> np.ndarray:
    """A free floor point, the farthest of a few random ones unless one lies :data:`KIDNAP_DISTANCE` away."""
    height = scene.camera.mount_height
    pts = np.array([_random_free(scene, rng, margin, height) for _ in range(8)])
    d = np.hypot(*(pts - here).T)
    far = np.flatnonzero(d >= KIDNAP_DISTANCE)
    return pts[far[0]] if far.size else pts[int(np.argmax(d))]


def path_with_kidnaps(
    scene: Scene, rng: np.random.Generator, n: int, step: float, kidnaps: Sequence[int], margin: float = 0.35
) -> list[Pose]:
    """``n`` path poses (:func:`.poses.path_poses`) that restart far away at each frame of ``kidnaps``."""
    bounds = [0, *kidnaps, n]
    poses: list[Pose] = []
    for a, b in itertools.pairwise(bounds):
        start = None if not poses else kidnap_destination(scene, rng, poses[-1].position, margin)
        poses += path_poses(scene, rng, b - a, step=step, margin=margin, start=start)
    return poses


def odometry_rows(
    poses: Sequence[Pose], fps: float, kidnaps: Sequence[int], noise: OdometryNoise,
    rng: np.random.Generator, scale: float,
) -> list[dict[str, str]]:
    """The rows of ``odometry.csv`` (see the module docstring), lengths divided by the site's ``scale``."""
    motion = relative_motion(poses)
    for k in kidnaps:  # the wheels saw the step before, not the teleport
        motion[k] = motion[k - 1] if k >= 2 else 0.0
    odo = noisy(motion, noise, rng)
    odo[0] = 0.0
    pose = integrate(odo)
    return [
        {
            "frame": str(i),
            "time": f"{i / fps:.6f}",
            "dx": f"{odo[i, 0] / scale:.9g}",
            "dy": f"{odo[i, 1] / scale:.9g}",
            "dtheta_deg": f"{math.degrees(odo[i, 2]):.9g}",
            "odom_x": f"{pose[i, 0] / scale:.9g}",
            "odom_y": f"{pose[i, 1] / scale:.9g}",
            "odom_heading_deg": f"{math.degrees(pose[i, 2]):.9g}",
        }
        for i in range(len(poses))
    ]
