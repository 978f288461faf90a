"""A look's lights in the world: irradiance on any plane, baked into room textures, a tint per object face.

Model
-----
The irradiance (RGB, 1 = the texture as painted) at a point ``p`` with outward normal ``n`` is
``ambient + sum(panels) + sum(windows)``:

* a ceiling panel at ``L`` lights downward like a small soft area light:
  ``power * colour * max(0, n.l) * max(0, l_z) * (REF^2 + SOFT^2) / (r^2 + SOFT^2)``, ``l`` the unit
  vector from ``p`` to ``L`` and ``r`` its length, so brightness falls off smoothly across a large
  floor or wall (it is 1 x power straight below a panel ``REF`` metres up);
* a window is a directional light: ``power * colour * max(0, n.d)``.

All terms are scaled together so that the floor's mean luminance is :data:`FLOOR_TARGET` in every
look: a look's brightness is its camera exposure, not its lights' sum. Walls, floor and ceiling
get the per-texel irradiance baked into their textures when the scene is built (rendering is no
slower); an object face gets one RGB factor, applied at draw time through a lookup table, so
the landmarks' own textures stay the same in every look.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from workbench.core.site import Site

from . import texels
from .look import Look, kelvin_rgb

REF = 2.0  # metres below a panel where it gives its full power
SOFT = 0.7  # metres: the panel's size, which keeps the falloff finite under it
FLOOR_TARGET = 0.94  # the floor's mean brightness before looks existed (ambient 0.68 + a light from above)
CEILING_LEVEL = 0.85  # the ceiling's brightness relative to the floor's (it is lit by bounced light only)
BAKE_STEP = 8  # texels between irradiance samples; the field is smooth, bilinear in between


@dataclass(frozen=True, eq=False)
class SceneLights:
    """The look's lights placed in one site (see the module docstring); build with :func:`place_lights`."""

    ambient: np.ndarray  # (3,)
    panels: np.ndarray  # (P, 3) positions
    panel_rgb: np.ndarray  # (P, 3) power x colour
    windows: np.ndarray  # (D, 3) unit vectors towards the light
    window_rgb: np.ndarray  # (D, 3)

    def irradiance(self, points: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """RGB irradiance ``(N, 3) float32`` at ``points`` ``(N, 3)`` on a plane with outward ``normal``."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        n = np.asarray(normal, dtype=np.float64)
        n = n / max(np.linalg.norm(n), 1e-12)
        e = np.broadcast_to(self.ambient, (len(pts), 3)).copy()
        for pos, rgb in zip(self.panels, self.panel_rgb):
            d = pos - pts
            r2 = np.einsum("ij,ij->i", d, d)
            inv = 1 / np.sqrt(np.maximum(r2, 1e-12))
            g = (
                np.maximum(d @ n * inv, 0)
                * np.maximum(d[:, 2] * inv, 0)
                * (REF**2 + SOFT**2)
                / (r2 + SOFT**2)
            )
            e += g[:, None] * rgb
        for direction, rgb in zip(self.windows, self.window_rgb):
            e += max(0.0, float(n @ direction)) * rgb
        return e.astype(np.float32)

    def face_factor(self, polygon: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """One RGB factor ``(3,)`` for a small face: the irradiance at its centre."""
        return self.irradiance(np.asarray(polygon).mean(0), normal)[0]


def site_light_direction(site: Site, site_seed: int) -> np.ndarray:
    """The site's own light direction, the renderer's only light before looks existed."""
    lrng = texels.texture_rng("light", site.name, site_seed)
    light = np.array([lrng.uniform(-0.6, 0.6), lrng.uniform(-0.6, 0.6), 1.0])
    return light / np.linalg.norm(light)


def place_lights(look: Look, site: Site, site_seed: int) -> SceneLights:
    """The look's lights in ``site``, scaled so that the floor's mean luminance is FLOOR_TARGET."""
    x0, y0, x1, y1 = site.bounds
    z = site.wall_height - 0.02
    panels, panel_rgb, windows, window_rgb = [], [], [], []
    for li in look.lights:
        rgb = li.power * kelvin_rgb(li.kelvin)
        if li.kind == "panel":
            panels.append([x0 + li.at[0] * (x1 - x0), y0 + li.at[1] * (y1 - y0), z])
            panel_rgb.append(rgb)
        else:
            d = site_light_direction(site, site_seed) if li.direction is None else np.asarray(li.direction)
            windows.append(d / np.linalg.norm(d))
            window_rgb.append(rgb)
    raw = SceneLights(
        look.ambient * kelvin_rgb(look.ambient_kelvin),
        np.reshape(panels, (-1, 3)),
        np.reshape(panel_rgb, (-1, 3)),
        np.reshape(windows, (-1, 3)),
        np.reshape(window_rgb, (-1, 3)),
    )
    gx, gy = np.meshgrid(np.linspace(x0, x1, 24), np.linspace(y0, y1, 24))
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    pts = pts[site.on_floor(pts)]
    e = raw.irradiance(np.column_stack([pts, np.zeros(len(pts))]), np.array([0.0, 0.0, 1.0]))
    k = FLOOR_TARGET / max(float((e @ np.array([0.3, 0.59, 0.11])).mean()), 1e-6)
    return SceneLights(raw.ambient * k, raw.panels, raw.panel_rgb * k, raw.windows, raw.window_rgb * k)


def bake(
    tex: np.ndarray,
    lights: SceneLights,
    origin: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    normal: np.ndarray,
    level: float = 1.0,
) -> np.ndarray:
    """``tex`` (spanning ``origin + s u + t v``, s, t in [0, 1]) lit texel by texel, times ``level``."""
    h, w = tex.shape[:2]
    gw, gh = max(2, w // BAKE_STEP + 1), max(2, h // BAKE_STEP + 1)
    s = (np.arange(gw) + 0.5) / gw
    t = (np.arange(gh) + 0.5) / gh
    pts = origin + s[None, :, None] * u + t[:, None, None] * v
    e = lights.irradiance(pts.reshape(-1, 3), normal).reshape(gh, gw, 3) * np.float32(level)
    e = cv2.resize(e, (w, h), interpolation=cv2.INTER_LINEAR)
    return (tex[..., :3].astype(np.float32) * e + np.float32(0.5)).clip(0, 255).astype(np.uint8)


def tint_lut(rgb: np.ndarray, alpha: bool = False) -> np.ndarray | None:
    """A ``cv2.LUT`` table multiplying RGB by ``rgb`` (alpha kept), or None when it changes nothing."""
    rgb = np.asarray(rgb, dtype=np.float64)
    if np.all(np.abs(rgb - 1) < 1 / 512):
        return None
    gains = np.append(rgb, 1.0) if alpha else rgb
    table = np.clip(np.arange(256, dtype=np.float64)[:, None] * gains[None, :] + 0.5, 0, 255)
    return np.ascontiguousarray(table.astype(np.uint8).reshape(256, 1, len(gains)))
