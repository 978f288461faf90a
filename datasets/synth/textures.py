"""Procedural textures: landmark faces, floor, walls, ceiling, people and clutter.

Landmark faces come from materials (:mod:`.materials`, :mod:`.upholstery`, :mod:`.decor` over the
finishes of :mod:`.surfaces`) or from the user's photos (:mod:`.photos`); people from
:mod:`.people`. Those modules build on the texel helpers of :mod:`.texels`, a leaf module.

Every texture is a pure function of a *stable seed* (:func:`stable_seed`, a SHA-256 of its parts),
never of an image's generator: a landmark looks the same in every image and in every dataset
rendered from the same site, whatever the dataset's seed, just as a real site's shelf does.
Textures are RGB (RGBA for people) ``uint8``; :func:`pyramid` builds the mip levels the renderer
picks from by distance.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .materials import material_textures
from .people import draw_person
from .photos import photo_textures, recolour
from .texels import (
    FACES,
    ROOM_PX_PER_M,
    add_grain,
    face_sizes,
    hsv_color,
    smooth_noise,
    stable_seed,
    texture_rng,
    texture_size,
)

if TYPE_CHECKING:
    from workbench.core.site import Landmark

def _palette(rng: np.random.Generator) -> dict[str, np.ndarray]:
    hue = rng.uniform(0, 360)
    base = hsv_color(hue, rng.uniform(0.35, 0.9), rng.uniform(0.45, 0.95))
    accent = hsv_color(hue + rng.choice([60, 120, 180, 240]), rng.uniform(0.5, 1.0), rng.uniform(0.5, 1.0))
    third = hsv_color(rng.uniform(0, 360), rng.uniform(0.1, 0.8), rng.uniform(0.3, 0.95))
    luma = 0.3 * base[0] + 0.59 * base[1] + 0.11 * base[2]
    ink = np.array([20, 20, 24], np.uint8) if luma > 120 else np.array([240, 240, 235], np.uint8)
    return {"base": base, "accent": accent, "third": third, "ink": ink}


def _fill(h: int, w: int, color: np.ndarray) -> np.ndarray:
    return np.broadcast_to(color.astype(np.uint8), (h, w, 3)).copy()


# --- patterns for landmark faces --------------------------------------------------------


def _pattern(kind: str, h: int, w: int, rng: np.random.Generator, pal: dict[str, np.ndarray]) -> np.ndarray:
    img = _fill(h, w, pal["base"])
    yy, xx = np.mgrid[0:h, 0:w]
    period = max(4.0, rng.uniform(0.08, 0.3) * max(h, w))
    duty = rng.uniform(0.3, 0.6)
    if kind in ("hstripes", "vstripes", "dstripes"):
        coord = {"hstripes": yy, "vstripes": xx, "dstripes": xx + yy}[kind]
        img[(coord % period) < duty * period] = pal["accent"]
    elif kind == "checker":
        cell = max(3.0, period / 2)
        img[((xx // cell + yy // cell) % 2).astype(bool)] = pal["accent"]
    elif kind == "dots":
        step = max(6, int(period))
        r = max(1, int(step * rng.uniform(0.2, 0.4)))
        for cy in range(step // 2, h, step):
            for cx in range(step // 2, w, step):
                cv2.circle(img, (cx, cy), r, pal["accent"].tolist(), -1, cv2.LINE_AA)
    elif kind == "grid":
        t = max(1, int(period * 0.12))
        img[(xx % int(period)) < t] = pal["ink"]
        img[(yy % int(period)) < t] = pal["ink"]
    elif kind == "frames":
        k = int(rng.integers(2, 5))
        for i in range(k):
            m = int((i + 1) * min(h, w) / (2 * k + 1))
            col = pal["accent"] if i % 2 == 0 else pal["third"]
            cv2.rectangle(img, (m, m), (w - 1 - m, h - 1 - m), col.tolist(), max(1, m // 3))
    elif kind == "blocks":
        for _ in range(int(rng.integers(3, 8))):
            x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
            x1, y1 = (
                x0 + int(rng.integers(w // 8 + 1, w // 2 + 2)),
                y0 + int(rng.integers(h // 8 + 1, h // 2 + 2)),
            )
            col = pal[str(rng.choice(["accent", "third", "ink"]))]
            cv2.rectangle(img, (x0, y0), (x1, y1), col.tolist(), -1)
    elif kind == "blotches":
        n = smooth_noise(rng, h, w, period)
        img[n > 0.55] = pal["accent"]
        img[n < 0.25] = pal["third"]
    return img


_PATTERNS = ("hstripes", "vstripes", "dstripes", "checker", "dots", "grid", "frames", "blocks", "blotches")


def landmark_textures(
    class_name: str,
    width: float,
    depth: float,
    height: float,
    site_seed: int = 0,
    *,
    material: str | None = None,
    variant: int = 0,
) -> dict[str, np.ndarray]:
    """The six face textures of a landmark (keys :data:`FACES`), from its class name and the site seed.

    No face carries the class's name: the look is a procedural material
    (:func:`.materials.material_for` picks it by the name, ``material`` overrides it) laid out as the
    object is. ``variant > 0`` is a look-alike distractor: the same layout and family in other
    colours, stable per ``(site_seed, class_name, variant)``.
    """
    return material_textures(class_name, width, depth, height, site_seed, material=material, variant=variant)


def landmark_face_textures(lm: Landmark, site_seed: int, variant: int = 0) -> dict[str, np.ndarray]:
    """A site landmark's six face textures: from its photos when it has ``appearance``, else procedural.

    ``variant > 0`` is a look-alike of it (see :func:`landmark_textures`; of the photos, a recoloured copy).
    """
    if lm.appearance is not None:
        tex = photo_textures(lm.appearance, lm.width, lm.depth, lm.height)
        return recolour(tex, stable_seed("look-alike", site_seed, lm.class_name, variant)) if variant else tex
    return landmark_textures(lm.class_name, lm.width, lm.depth, lm.height, site_seed, variant=variant)


# --- the room ----------------------------------------------------------------------------


def floor_texture(width_m: float, depth_m: float, seed: int, px_per_m: float = ROOM_PX_PER_M) -> np.ndarray:
    """A floor of tiles, planks or speckled vinyl covering ``width_m x depth_m`` (texel row 0 = far y)."""
    rng = texture_rng("floor", seed)
    w, h = max(8, round(width_m * px_per_m)), max(8, round(depth_m * px_per_m))
    kind = str(rng.choice(["tiles", "planks", "vinyl"]))
    base = hsv_color(
        rng.uniform(20, 60) if kind == "planks" else rng.uniform(0, 360),
        rng.uniform(0.05, 0.35),
        rng.uniform(0.45, 0.8),
    ).astype(np.float32)
    img = np.broadcast_to(base, (h, w, 3)).copy()
    yy, xx = np.mgrid[0:h, 0:w]
    if kind == "tiles":
        t = max(6, int(rng.uniform(0.3, 0.6) * px_per_m))
        jitter = rng.uniform(0.88, 1.12, (h // t + 1, w // t + 1)).astype(np.float32)
        img *= jitter[yy // t, xx // t][..., None]
        grout = ((xx % t) < 2) | ((yy % t) < 2)
        img[grout] *= 0.6
    elif kind == "planks":
        pw = max(6, int(rng.uniform(0.12, 0.2) * px_per_m))
        pl = max(pw * 3, int(rng.uniform(0.9, 1.8) * px_per_m))
        row = xx // pw
        offset = (row * 0.37 * pl).astype(np.int64) % pl
        plank = (yy + offset) // pl
        jitter = rng.uniform(0.8, 1.15, (int(row.max()) + 1, int(plank.max()) + 1)).astype(np.float32)
        grain = 1 + 0.12 * (cv2.resize(rng.random((max(2, h // 40), w), dtype=np.float32), (w, h)) - 0.5)
        img *= (jitter[row, plank] * grain)[..., None]
        img[((xx % pw) < 1) | (((yy + offset) % pl) < 1)] *= 0.55
    else:
        speck = rng.random((h, w)) < 0.02
        img[speck] *= rng.uniform(0.5, 1.4)
    img *= (0.9 + 0.2 * smooth_noise(rng, h, w, px_per_m * 1.5))[..., None]
    return add_grain(img.clip(0, 255), rng, amount=5.0, mottle=0.05)


def wall_texture(
    length_m: float,
    height_m: float,
    seed: int,
    wall_index: int,
    px_per_m: float = ROOM_PX_PER_M,
    keep_out: tuple[tuple[float, float], ...] = (),
) -> np.ndarray:
    """Painted wall with skirting, an optional handrail, doors and framed pictures (not landmarks).

    ``keep_out``: intervals (metres from the texture's left edge) where wall-mounted landmarks hang;
    no door or picture is painted behind them.
    """
    site_rng = texture_rng("walls", seed)
    paint = hsv_color(site_rng.uniform(0, 360), site_rng.uniform(0.03, 0.25), site_rng.uniform(0.75, 0.95))
    rail = site_rng.random() < 0.5
    rng = texture_rng("wall", seed, wall_index)
    w, h = max(8, round(length_m * px_per_m)), max(8, round(height_m * px_per_m))
    img = _fill(h, w, paint)

    def y_of(z: float) -> int:  # texel row of a height above the floor
        return round(h - z * px_per_m)

    skirting = (paint * 0.55).astype(np.uint8).tolist()
    cv2.rectangle(img, (0, y_of(0.1)), (w, h), skirting, -1)
    if rail:
        cv2.rectangle(img, (0, y_of(0.95)), (w, y_of(0.88)), (paint * 0.7).astype(np.uint8).tolist(), -1)
    x = rng.uniform(0.2, 1.5)
    while x < length_m - 1.0:
        kind = rng.random()
        if any(a - 1.0 < x < b + 0.2 for a, b in keep_out):
            x += 0.3
            continue
        if kind < 0.3 and x + 1.0 < length_m:  # a door
            door = hsv_color(rng.uniform(15, 45), rng.uniform(0.2, 0.6), rng.uniform(0.3, 0.7))
            x0, x1 = int(x * px_per_m), int((x + 0.9) * px_per_m)
            cv2.rectangle(img, (x0 - 4, y_of(2.1)), (x1 + 4, h), (paint * 0.8).astype(np.uint8).tolist(), -1)
            cv2.rectangle(img, (x0, y_of(2.05)), (x1, h), door.tolist(), -1)
            cv2.circle(img, (x1 - 8, y_of(1.0)), 3, (200, 200, 190), -1, cv2.LINE_AA)
            x += 1.2
        elif kind < 0.6:  # a framed picture or a notice board
            pw, ph = rng.uniform(0.3, 0.9), rng.uniform(0.25, 0.7)
            z0 = rng.uniform(1.1, 1.6)
            x0, x1 = int(x * px_per_m), int((x + pw) * px_per_m)
            y0, y1 = y_of(z0 + ph), y_of(z0)
            if x1 - x0 > 8 and y1 - y0 > 8:
                inner = _pattern(str(rng.choice(_PATTERNS)), y1 - y0, x1 - x0, rng, _palette(rng))
                img[y0:y1, x0:x1] = inner
                cv2.rectangle(img, (x0, y0), (x1, y1), (40, 35, 30), 3)
            x += pw + rng.uniform(0.3, 1.0)
        elif kind < 0.75:  # a socket
            x0 = int(x * px_per_m)
            cv2.rectangle(img, (x0, y_of(0.4)), (x0 + 8, y_of(0.32)), (235, 235, 230), -1)
            x += rng.uniform(0.5, 1.2)
        else:
            x += rng.uniform(0.5, 1.5)
    return add_grain(img, rng, amount=3.0, mottle=0.08)


def noise_texture(
    width_m: float, height_m: float, seed: int, part: str, px_per_m: float = ROOM_PX_PER_M
) -> np.ndarray:
    """A surface of coloured noise (a randomized look's floor, wall or ceiling, ``part``).

    Two to four colours blended by noise at random feature sizes (from a few centimetres to
    metres), sometimes with random stripes: nothing a landmark looks like, and no two alike.
    """
    rng = texture_rng("noise-surface", seed, part)
    w, h = max(8, round(width_m * px_per_m)), max(8, round(height_m * px_per_m))
    n = int(rng.integers(2, 5))
    colours = np.stack(
        [hsv_color(rng.uniform(0, 360), rng.uniform(0.0, 0.7), rng.uniform(0.25, 0.95)) for _ in range(n)]
    ).astype(np.float32)
    img = np.broadcast_to(colours[0], (h, w, 3)).astype(np.float32)
    for c in colours[1:]:
        cell = float(np.exp(rng.uniform(np.log(0.03), np.log(1.5)))) * px_per_m
        mask = smooth_noise(rng, h, w, max(1.5, cell))
        sharp = rng.uniform(1, 8)  # soft blends to hard-edged blotches
        mask = 1 / (1 + np.exp(-sharp * (mask - rng.uniform(0.35, 0.65)) * 4))
        img = img * (1 - mask[..., None]) + c * mask[..., None]
    if rng.random() < 0.3:
        period = max(3, int(rng.uniform(0.05, 0.5) * px_per_m))
        axis = np.arange(w if rng.random() < 0.5 else h) % period < period // 2
        stripes = (axis[None, :] if axis.size == w else axis[:, None]).astype(np.float32)
        img *= (1 - rng.uniform(0.1, 0.35) * stripes)[..., None]
    return add_grain(img.clip(0, 255), rng, amount=float(rng.uniform(1, 8)), mottle=0.08)


def ceiling_texture(
    width_m: float, depth_m: float, seed: int, px_per_m: float = ROOM_PX_PER_M / 2
) -> np.ndarray:
    """Suspended-ceiling tiles with light panels."""
    rng = texture_rng("ceiling", seed)
    w, h = max(8, round(width_m * px_per_m)), max(8, round(depth_m * px_per_m))
    img = _fill(h, w, np.array([228, 228, 222], np.uint8))
    t = max(4, int(0.6 * px_per_m))
    img[:, (np.arange(w) % t) < 1] = (180, 180, 175)
    img[(np.arange(h) % t) < 1, :] = (180, 180, 175)
    for ty in range(t, h - t, 3 * t):
        for tx in range(t, w - t, 3 * t):
            if rng.random() < 0.8:
                cv2.rectangle(img, (tx + 1, ty + 1), (tx + t - 1, ty + 2 * t - 1), (255, 255, 250), -1)
    return add_grain(img, rng, amount=2.0, mottle=0.04)


# --- people and clutter -------------------------------------------------------------------



def person_texture(rng: np.random.Generator) -> np.ndarray:
    """An RGBA cut-out of a standing person (:data:`PERSON_TEXELS`, alpha 0 around the silhouette).

    Clothing varies as a ward's or an office's people do (see :mod:`.people`).
    """
    return draw_person(rng)


def person_bank(seed: int, n: int = 32) -> tuple[np.ndarray, ...]:
    """``n`` people textures for a site, drawn once (a person per image picks one)."""
    return tuple(person_texture(texture_rng("person", seed, i)) for i in range(n))


def clutter_textures(
    index: int, width: float, depth: float, height: float, seed: int
) -> dict[str, np.ndarray]:
    """Textures for a piece of static clutter (a cardboard box, a bin, a crate): plain and dull."""
    rng = texture_rng("clutter", seed, index)
    kind = str(rng.choice(["cardboard", "bin", "crate"]))
    base = {
        "cardboard": hsv_color(rng.uniform(25, 40), rng.uniform(0.35, 0.55), rng.uniform(0.55, 0.8)),
        "bin": hsv_color(rng.uniform(0, 360), rng.uniform(0.1, 0.6), rng.uniform(0.3, 0.7)),
        "crate": hsv_color(rng.uniform(0, 360), rng.uniform(0.2, 0.5), rng.uniform(0.25, 0.6)),
    }[kind]
    sizes = face_sizes(width, depth, height)
    out = {}
    for face in FACES:
        w, h = texture_size(*sizes[face], ROOM_PX_PER_M * 2)
        img = _fill(h, w, base)
        if kind == "cardboard" and face in ("top", "front", "back"):
            cv2.rectangle(
                img,
                (w // 2 - max(1, w // 12), 0),
                (w // 2 + max(1, w // 12), h),
                (base * 0.85).astype(np.uint8).tolist(),
                -1,
            )
        elif kind == "crate":
            for y in range(0, h, max(4, h // 4)):
                cv2.line(img, (0, y), (w, y), (base * 0.6).astype(np.uint8).tolist(), max(1, h // 30))
        out[face] = add_grain(img, rng, amount=5.0, mottle=0.12)
    return out


def shade_factor(normal: np.ndarray, light: np.ndarray, ambient: float = 0.68) -> float:
    """Lambertian brightness of a face with outward ``normal`` under a directional ``light``."""
    n = np.asarray(normal, float) / max(np.linalg.norm(normal), 1e-12)
    return float(ambient + (1 - ambient) * max(0.0, float(n @ light)))


def apply_shade(img: np.ndarray, factor: float) -> np.ndarray:
    if math.isclose(factor, 1.0):
        return img
    rgb = (img[..., :3].astype(np.float32) * factor).clip(0, 255).astype(np.uint8)
    return rgb if img.shape[2] == 3 else np.dstack([rgb, img[..., 3]])
