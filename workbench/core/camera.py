"""The camera: intrinsics, distortion, how it is mounted, and the Salas Pacheco thesis' focal calibration.

Pixel convention
----------------
``fx, fy, cx, cy`` and the distortion ``k1, k2, p1, p2, k3`` in a camera file are exactly what
OpenCV's ``calibrateCamera`` returns, so a user can paste them in. OpenCV puts pixel centres on
integer coordinates; the workbench's boxes are continuous (pixel ``i`` covers ``[i, i + 1)``, see
:mod:`workbench.core.boxes`). :meth:`Camera.project` therefore returns ``u_cv + 0.5, v_cv + 0.5``, and
:meth:`Camera.pixel_rays` takes continuous coordinates.

Frames
------
A :class:`Pose` is the camera's floor position ``(x, y)`` in the site's map frame and its heading
``theta`` (radians, counter-clockwise from the map's +x axis). The camera stands ``mount_height``
above the floor, tilted up by ``pitch`` (radians; negative looks down). Camera axes are OpenCV's:
``X`` right, ``Y`` down, ``Z`` forward. Bearings are horizontal angles relative to the heading,
positive to the left (counter-clockwise), like ``theta``.

Camera file (YAML)::

    name: robot-cam
    units: m                     # of mount_height
    image_size: [640, 480]       # width, height
    fx: 525.0
    fy: 525.0
    cx: 319.5
    cy: 239.5
    distortion: [k1, k2, p1, p2, k3]   # optional
    mount_height: 1.2
    pitch: 0.0                   # degrees, optional
    calibration:                 # optional: per-landmark focal lengths, FL = h_px * D / H_real
      method: reference
      focal_px: {exit_sign: 531.2, shelf: 522.8}
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.config import check_keys, dump_yaml, load_yaml_mapping
from workbench.core.errors import InputError
from workbench.core.images import MAX_IMAGE_PIXELS as IMAGE_PIXEL_LIMIT
from workbench.core.io_utils import atomic_write_text
from workbench.core.site import Site, resolve_file
from workbench.core.units import unit_scale

_CAMERA_KEYS = (
    "name",
    "units",
    "image_size",
    "fx",
    "fy",
    "cx",
    "cy",
    "distortion",
    "mount_height",
    "pitch",
    "calibration",
    "description",
)
_CALIB_KEYS = ("method", "focal_px", "fits", "source")
# The largest image a camera file may declare: `lwb synth` allocates about 8 bytes a pixel, and a
# 100000 x 100000 camera asked for 74.5 GiB. 100 megapixels is more than any camera the workbench targets.
MAX_IMAGE_PIXELS = IMAGE_PIXEL_LIMIT  # one limit for declared and decoded image sizes


@dataclass(frozen=True)
class Pose:
    """Camera pose on the floor: position in metres, heading in radians (see the module docstring)."""

    x: float
    y: float
    theta: float = 0.0

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y])


@dataclass(frozen=True)
class Calibration:
    """Per-landmark ranging calibration: focal lengths in pixels, and optional robust fits."""

    method: str = "reference"
    focal_px: Mapping[str, float] = field(default_factory=dict)
    fits: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    source: str = ""


@dataclass(frozen=True)
class Camera:
    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    mount_height: float = 1.2  # metres
    pitch: float = 0.0  # radians, positive looks up
    units: str = "m"
    calibration: Calibration | None = None
    source: str | None = None

    @property
    def K(self) -> np.ndarray:
        """The OpenCV intrinsic matrix ``(3, 3)``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        return np.array(self.distortion, dtype=np.float64)

    @property
    def has_distortion(self) -> bool:
        return any(abs(c) > 0 for c in self.distortion)

    @property
    def image_size(self) -> tuple[int, int]:
        return (self.width, self.height)

    def focal_for(self, class_name: str | None = None, axis: str = "y") -> float:
        """The focal length to range a landmark with: its calibrated one if any, else fy (or fx)."""
        if (
            class_name is not None
            and self.calibration is not None
            and class_name in self.calibration.focal_px
        ):
            return float(self.calibration.focal_px[class_name])
        return self.fy if axis == "y" else self.fx

    def with_calibration(self, calibration: Calibration) -> Camera:
        return replace(self, calibration=calibration)

    # --- geometry ------------------------------------------------------------------------

    def world_to_camera(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Rotation ``R (3, 3)`` and centre ``C (3,)`` with ``p_cam = R @ (p_world - C)``."""
        ct, st = math.cos(pose.theta), math.sin(pose.theta)
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        forward = np.array([ct * cp, st * cp, sp])
        right = np.array([st, -ct, 0.0])
        down = np.cross(forward, right)
        return np.vstack([right, down, forward]), np.array([pose.x, pose.y, self.mount_height])

    def to_camera_frame(self, points_world: np.ndarray, pose: Pose) -> np.ndarray:
        """World points ``(N, 3)`` -> camera-frame points ``(N, 3)``."""
        R, C = self.world_to_camera(pose)
        return (np.atleast_2d(points_world) - C) @ R.T

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Camera-frame points ``(N, 3)`` with ``Z > 0`` -> continuous pixel coordinates ``(N, 2)``."""
        p = np.atleast_2d(np.asarray(points_cam, dtype=np.float64))
        x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
        if self.has_distortion:
            k1, k2, p1, p2, k3 = self.distortion
            r2 = x * x + y * y
            radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
            x, y = (
                x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y,
            )
        return np.column_stack([self.fx * x + self.cx + 0.5, self.fy * y + self.cy + 0.5])

    def pixel_rays(self, uv: np.ndarray) -> np.ndarray:
        """Continuous pixels ``(N, 2)`` -> unit rays in the camera frame ``(N, 3)``, undistorted."""
        uv = np.atleast_2d(np.asarray(uv, dtype=np.float64)) - 0.5
        if self.has_distortion:
            import cv2  # only needed with distortion; kept out of import time

            norm = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.dist_coeffs).reshape(-1, 2)
        else:
            norm = np.column_stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy])
        rays = np.column_stack([norm, np.ones(len(norm))])
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def bearing(self, uv: np.ndarray) -> np.ndarray:
        """Horizontal bearing (radians, positive left) of continuous pixels ``(N, 2)``, pitch included."""
        rays = self.pixel_rays(uv)
        R, _ = self.world_to_camera(Pose(0.0, 0.0, 0.0))
        body = rays @ R  # camera frame -> heading-aligned map frame (x forward, y left)
        return np.arctan2(body[:, 1], body[:, 0])


# --- calibration helpers -----------------------------------------------------------------


def reference_focal_length(h_px: Sequence[float], distances: Sequence[float], real_height: float) -> float:
    """The Salas Pacheco thesis' focal length in pixels: mean of ``FL = h_px * D / H_real`` over captures."""
    h, d = np.asarray(h_px, dtype=float), np.asarray(distances, dtype=float)
    if h.shape != d.shape or h.size == 0:
        raise ValueError(
            f"h_px and distances must be non-empty and of one length. Got {h.size} and {d.size}."
        )
    if real_height <= 0:
        raise ValueError(f"real_height must be positive. Got {real_height} instead.")
    return float(np.mean(h * d / real_height))


# --- loading -----------------------------------------------------------------------------


def _positive(data: Mapping[str, Any], key: str, file: str | None) -> float:
    v = data.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
        raise InputError("must be a positive number", file=file, field=key, value=v)
    return float(v)


def _finite(data: Mapping[str, Any], key: str, file: str | None, default: float) -> float:
    v = data.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise InputError("must be a finite number", file=file, field=key, value=v)
    return float(v)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _parse_calibration(raw: Any, file: str | None) -> Calibration | None:
    if raw is None:
        return None
    if not isinstance(raw, Mapping):
        raise InputError("must be a mapping", file=file, field="calibration", value=raw)
    check_keys(raw, _CALIB_KEYS, what="calibration", file=file)
    focal = raw.get("focal_px") or {}
    if not isinstance(focal, Mapping):
        raise InputError(
            "must map landmark classes to pixels", file=file, field="calibration.focal_px", value=focal
        )
    for k, v in focal.items():
        if not isinstance(v, int | float) or isinstance(v, bool) or v <= 0:
            raise InputError(
                "must be a positive number", file=file, field=f"calibration.focal_px.{k}", value=v
            )
    fits = raw.get("fits") or {}
    if not isinstance(fits, Mapping) or not all(
        isinstance(v, Mapping) and all(_is_number(x) for x in v.values()) for v in fits.values()
    ):
        raise InputError(
            "must map landmark classes to {parameter: number} mappings",
            file=file,
            field="calibration.fits",
            value=fits,
        )
    return Calibration(
        str(raw.get("method", "reference")),
        {str(k): float(v) for k, v in focal.items()},
        {str(k): dict(v) for k, v in fits.items()},
        str(raw.get("source", "")),
    )


def camera_from_mapping(data: Mapping[str, Any], *, file: str | None = None) -> Camera:
    check_keys(data, _CAMERA_KEYS, what="camera", file=file)
    size = data.get("image_size")
    if (
        not isinstance(size, list | tuple)
        or len(size) != 2
        or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in size)
    ):
        raise InputError(
            "must be [width, height] in positive integers", file=file, field="image_size", value=size
        )
    if size[0] * size[1] > MAX_IMAGE_PIXELS:
        raise InputError(
            f"must be at most {MAX_IMAGE_PIXELS / 1e6:g} megapixels; "
            f"this is {size[0]} x {size[1]} = {size[0] * size[1]:,} pixels",
            file=file,
            field="image_size",
            value=size,
        )
    scale = unit_scale(data.get("units", "m"), file=file)
    dist = data.get("distortion") or [0.0] * 5
    if (
        not isinstance(dist, list | tuple)
        or not 4 <= len(dist) <= 5
        or not all(isinstance(c, int | float) and math.isfinite(c) for c in dist)
    ):
        raise InputError(
            "must be 4 or 5 finite numbers [k1, k2, p1, p2, k3]", file=file, field="distortion", value=dist
        )
    pitch = _finite(data, "pitch", file, 0.0)
    if abs(pitch) >= 90:
        raise InputError(
            "must lie strictly between -90 and 90 degrees", file=file, field="pitch", value=pitch
        )
    cx, cy = _finite(data, "cx", file, (size[0] - 1) / 2), _finite(data, "cy", file, (size[1] - 1) / 2)
    for key, c, n in (("cx", cx, size[0]), ("cy", cy, size[1])):
        if not -0.5 <= c <= n - 0.5:  # OpenCV pixel centres: the image spans -0.5 .. n - 0.5
            raise InputError(
                f"the principal point must lie inside the image (-0.5 .. {n - 0.5:g})",
                file=file,
                field=key,
                value=c,
            )
    mount = data.get("mount_height", 1.2 / scale)
    if isinstance(mount, bool) or not isinstance(mount, int | float) or not math.isfinite(mount) or mount < 0:
        raise InputError("must be a number >= 0", file=file, field="mount_height", value=mount)
    name = str(data.get("name") or (Path(file).stem if file else "camera"))
    return Camera(
        name,
        int(size[0]),
        int(size[1]),
        _positive(data, "fx", file),
        _positive(data, "fy", file),
        cx,
        cy,
        tuple(float(c) for c in [*dist, 0.0][:5]),
        float(mount) * scale,
        math.radians(pitch),
        str(data.get("units", "m")),
        _parse_calibration(data.get("calibration"), file),
        file,
    )


def check_mount_height(camera: Camera, site: Site, *, rendering: bool = False) -> None:
    """Refuse a camera mounted above the site's ceiling (rendering: also on the floor or the ceiling).

    From above the ceiling every rendered view is the ceiling's back, and ranged boxes put the
    camera tens of metres up: usually a camera file in other units than it says.
    """
    h, top = camera.mount_height, site.wall_height
    if (0 < h < top) if rendering else (0 <= h <= top):
        return
    scale = unit_scale(camera.units)
    raise InputError(
        f"the camera must be mounted between the floor and the ceiling of site {site.name!r} "
        f"(wall height {top / scale:g} {camera.units}; a higher room declares floor.wall_height)",
        file=camera.source,
        field="mount_height",
        value=round(h / scale, 9),
    )


def load_camera(spec: str | Path) -> Camera:
    """Load a camera file, or a packaged preset by name (``robot-cam``, ``phone-cam``)."""
    path = resolve_file(spec, "camera")
    return camera_from_mapping(load_yaml_mapping(path), file=str(path))


def camera_to_mapping(camera: Camera) -> dict[str, Any]:
    out: dict[str, Any] = {
        "name": camera.name,
        "units": camera.units,
        "image_size": [camera.width, camera.height],
        "fx": camera.fx,
        "fy": camera.fy,
        "cx": camera.cx,
        "cy": camera.cy,
        "distortion": list(camera.distortion),
        "mount_height": round(camera.mount_height / unit_scale(camera.units), 9),
        "pitch": round(math.degrees(camera.pitch), 9),
    }
    if camera.calibration is not None:
        c = camera.calibration
        out["calibration"] = {
            "method": c.method,
            "focal_px": dict(c.focal_px),
            "fits": {k: dict(v) for k, v in c.fits.items()},
            "source": c.source,
        }
    return out


def save_camera(camera: Camera, path: str | Path) -> None:
    atomic_write_text(path, dump_yaml(camera_to_mapping(camera)))
