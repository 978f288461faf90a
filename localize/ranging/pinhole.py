"""The pinhole closed forms of ranging: a box's size in pixels -> the range to the landmark's face.

Symbols
-------
``h``      box height in pixels (``w`` its width, with ``dimension="width"``)
``H``      the landmark's real height in metres (``W`` the visible width)
``f``      focal length in pixels: the camera's ``fy`` (``fx`` for widths), or the landmark's calibrated one
``g``      off-axis factor: 1 on the optical axis; ``1 / cos(b)`` at bearing ``b`` for a level camera
``D_f``    horizontal range to the landmark's nearest visible face, ``D_f = g f H / h`` (pinhole model)
``q``      centre offset: how far the landmark's centre lies behind that face along the ray
``D``      range to the centre, ``D = D_f + q``: what the solvers use
``sigma_D``  one-sigma range error from pixel noise ``sigma_h``: ``sigma_D = D_f^2 sigma_h / (g f H)``
``sigma_h``  a box's height noise in pixels, ``hypot(sigma_h, sigma_h_rel h)`` (settings): a fixed
           part plus one proportional to the box, as a detector's errors are (``sigma_u`` likewise for
           the box centre, with the box width)

Why the off-axis factor: a vertical edge at horizontal range ``rho`` spans ``tan(e_top) - tan(e_bottom)
= H / rho`` in ray elevation, whatever the pitch; :func:`off_axis_factor` measures that span through the
box's top and bottom centre pixels (undistorted, pitch-aware), so ``D_f = H / (tan e_top - tan e_bottom)``
exactly. Ignoring it, a level camera over-ranges a landmark at the edge of a 63 degree field of view by
14 % (``1 / cos 31.5``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose
from workbench.core.site import Landmark


def range_from_size(size_px: Any, real_size: Any, focal_px: Any) -> Any:
    """Pinhole range ``D = H f / h`` (scalars or arrays); sizes must be positive."""
    h = np.asarray(size_px, dtype=float)
    if not np.all(np.isfinite(h) & (h > 0)):
        raise ValueError(f"size_px must be positive and finite. Got {size_px!r} instead.")
    d = np.asarray(real_size, dtype=float) * np.asarray(focal_px, dtype=float) / h
    return float(d) if d.ndim == 0 else d


def range_sigma(range_face: Any, focal_px: Any, real_size: Any, sigma_px: float = 1.0) -> Any:
    """One-sigma range error from pixel noise: ``sigma_D = D^2 sigma_h / (f H)`` (first order)."""
    d = np.asarray(range_face, dtype=float) ** 2 * sigma_px / (np.asarray(focal_px) * np.asarray(real_size))
    return float(d) if d.ndim == 0 else d


def face_offset(landmark: Landmark, toward_camera: Sequence[float]) -> float:
    """Depth of the footprint's nearest vertical edge in front of the centre, seen from ``toward_camera``.

    ``toward_camera`` is a map-frame direction from the landmark to the camera (any length); the result
    is ``max_k (c_k - l) . u`` over the four footprint corners: ``depth / 2`` face-on, half the diagonal
    of a square seen along it.
    """
    u = np.asarray(toward_camera, dtype=float).reshape(2)
    norm = float(np.hypot(*u))
    if not norm > 0:
        raise ValueError(f"toward_camera must be a non-zero vector. Got {toward_camera!r} instead.")
    return float(np.max((landmark.footprint() - landmark.position) @ (u / norm)))


def front_normal(landmark: Landmark) -> np.ndarray:
    """The outward normal of the landmark's front face (its local ``-y`` axis) in the map frame."""
    return np.array([math.sin(landmark.yaw), -math.cos(landmark.yaw)])


def _elevation_tan(camera: Camera, uv: np.ndarray) -> np.ndarray:
    """``tan`` of each pixel ray's elevation above the horizontal, pitch and distortion included."""
    R, _ = camera.world_to_camera(Pose(0.0, 0.0, 0.0))
    body = camera.pixel_rays(uv) @ R  # x forward, y left, z up
    return body[:, 2] / np.hypot(body[:, 0], body[:, 1])


def off_axis_factor(camera: Camera, box: Box, dimension: str = "height") -> float:
    """The factor ``g`` that makes ``D_f = g f H / h`` exact for this box (see the module docstring).

    Heights: ``g = h / (fy (tan e_top - tan e_bottom))`` through the box's top and bottom centre pixels.
    Widths: ``g = w / (2 fx tan(db / 2))`` with ``db`` the bearing span of the left and right centre pixels.
    """
    return float(off_axis_factors(camera, np.array([[box.x1, box.y1, box.x2, box.y2]]), dimension)[0])


def off_axis_factors(camera: Camera, xyxy: np.ndarray, dimension: str = "height") -> np.ndarray:
    """:func:`off_axis_factor` of ``N`` boxes ``(N, 4)`` (x1, y1, x2, y2) at once: ``(N,)``, NaN where
    the box's rays span no angle."""
    xyxy = np.asarray(xyxy, dtype=float).reshape(-1, 4)
    x1, y1, x2, y2 = xyxy.T
    cu, cv = (x1 + x2) / 2, (y1 + y2) / 2
    if dimension == "height":
        # A tilted camera sees vertical edges converge on the vanishing point straight above or below
        # the principal point: read the top and bottom where that line through the box centre meets them.
        u_top, u_bottom = cu.copy(), cu.copy()
        if abs(math.sin(camera.pitch)) > 1e-12:
            u0, v_vp = camera.cx + 0.5, camera.cy + 0.5 - camera.fy / math.tan(camera.pitch)
            off = np.abs(cv - v_vp) > 1e-9
            with np.errstate(divide="ignore", invalid="ignore"):
                u_top = np.where(off, u0 + (cu - u0) * (y1 - v_vp) / (cv - v_vp), cu)
                u_bottom = np.where(off, u0 + (cu - u0) * (y2 - v_vp) / (cv - v_vp), cu)
        t = _elevation_tan(camera, np.column_stack([u_top, y1, u_bottom, y2]).reshape(-1, 2)).reshape(-1, 2)
        span = t[:, 0] - t[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(span > 0, (y2 - y1) / (camera.fy * span), np.nan)
    b = camera.bearing(np.column_stack([x1, cv, x2, cv]).reshape(-1, 2)).reshape(-1, 2)
    span = b[:, 0] - b[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(span > 0, (x2 - x1) / (2 * camera.fx * np.tan(span / 2)), np.nan)
