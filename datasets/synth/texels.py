"""Texel helpers that every texture module builds on: stable seeds, texture sizes, colours, noise.

A leaf module: :mod:`.textures`, :mod:`.materials`, :mod:`.decor`, :mod:`.upholstery`, :mod:`.people`,
:mod:`.photos` and :mod:`.surfaces` import it, and it imports none of them.
"""

from __future__ import annotations

import hashlib
import math

import cv2
import numpy as np

FACES = ("front", "back", "left", "right", "top", "bottom")
LANDMARK_PX_PER_M = 400.0
ROOM_PX_PER_M = 100.0
MAX_TEXTURE_SIDE = 1024


def stable_seed(*parts: object) -> int:
    """A 64-bit seed from the string forms of ``parts`` (the same on every machine and Python run)."""
    digest = hashlib.sha256("\x1f".join(str(p) for p in parts).encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "little")


def texture_rng(*parts: object) -> np.random.Generator:
    return np.random.default_rng(stable_seed(*parts))


def pyramid(image: np.ndarray, min_side: int = 4) -> tuple[np.ndarray, ...]:
    """Mip levels: the image, then ``cv2.pyrDown`` halvings while both sides stay >= ``min_side``."""
    levels = [np.ascontiguousarray(image)]
    while min(levels[-1].shape[:2]) >= 2 * min_side:
        levels.append(cv2.pyrDown(levels[-1]))
    return tuple(levels)


def face_sizes(width: float, depth: float, height: float) -> dict[str, tuple[float, float]]:
    """Each face's ``(across, up)`` size in metres, keyed by :data:`FACES`."""
    return {
        "front": (width, height),
        "back": (width, height),
        "left": (depth, height),
        "right": (depth, height),
        "top": (width, depth),
        "bottom": (width, depth),
    }


def texture_size(width_m: float, height_m: float, px_per_m: float) -> tuple[int, int]:
    """Texture ``(width, height)`` in texels for a face, clamped to [8, MAX_TEXTURE_SIDE]."""

    def side(m: float) -> int:
        return int(np.clip(round(m * px_per_m), 8, MAX_TEXTURE_SIDE))

    return side(width_m), side(height_m)


# --- colour helpers ------------------------------------------------------------------------


def hsv_color(h: float, s: float, v: float) -> np.ndarray:
    """RGB ``uint8 (3,)`` from hue in degrees and saturation/value in [0, 1]."""
    px = np.array([[[(h % 360) / 2, s * 255, v * 255]]], dtype=np.float32).round().astype(np.uint8)
    return cv2.cvtColor(px, cv2.COLOR_HSV2RGB)[0, 0]


def smooth_noise(rng: np.random.Generator, h: int, w: int, cell: float) -> np.ndarray:
    """Low-frequency noise in [0, 1], ``(h, w) float32``, with features about ``cell`` texels wide."""
    gh, gw = max(2, int(h / cell) + 2), max(2, int(w / cell) + 2)
    grid = rng.random((gh, gw), dtype=np.float32)
    return cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC).clip(0, 1)


def add_grain(
    img: np.ndarray, rng: np.random.Generator, amount: float = 6.0, mottle: float = 0.08
) -> np.ndarray:
    """Fine grain and mottling, so flat colours do not look computer-drawn."""
    h, w = img.shape[:2]
    m = 1.0 + mottle * (smooth_noise(rng, h, w, max(h, w) / 4) - 0.5) * 2
    # uniform grain with the requested standard deviation (a uniform on [-a, a] has sd a / sqrt(3))
    g = (rng.random((h, w), dtype=np.float32) - np.float32(0.5)) * np.float32(2 * math.sqrt(3) * amount)
    out = img[..., :3].astype(np.float32) * m[..., None].astype(np.float32) + g[..., None]
    return out.clip(0, 255).astype(np.uint8)


PERSON_TEXELS = (64, 192)  # width, height
