"""Surface finishes the landmark materials are made of: wood grain, paint, brushed metal, fabric, plastic.

Each finish is a cheap vectorised pattern ``(h, w, 3) float32`` around a base colour, drawn from
a texture generator (a pure function of a stable seed, as every texture here); :mod:`.materials`
and :mod:`.decor` lay them out into objects and draw the details on top.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .texels import hsv_color, smooth_noise

GAP = np.array([34, 33, 32], np.float32)  # the shadowed space under a table or behind a chair's legs


def col(c: np.ndarray, k: float = 1.0) -> tuple[int, int, int]:
    """An OpenCV colour tuple from an RGB array, scaled by ``k``."""
    v = (np.asarray(c, np.float32) * k).clip(0, 255)
    return (int(v[0]), int(v[1]), int(v[2]))


def luma(c: np.ndarray) -> float:
    return float(0.3 * c[0] + 0.59 * c[1] + 0.11 * c[2])


def flat(h: int, w: int, base: np.ndarray) -> np.ndarray:
    return np.broadcast_to(np.asarray(base, np.float32), (h, w, 3)).copy()


def shaded(base: np.ndarray, factor: np.ndarray) -> np.ndarray:
    """``base`` colour times a per-texel brightness map ``(h, w)``."""
    return factor[..., None].astype(np.float32) * np.asarray(base, np.float32)


def wood(
    h: int, w: int, rng: np.random.Generator, base: np.ndarray, *, vertical: bool = True, plank: float = 0.0
) -> np.ndarray:
    """Wood grain along ``vertical`` (or horizontal) planks ``plank`` texels wide (0: one board), knots."""
    across, along = (w, h) if vertical else (h, w)
    period = rng.uniform(5.0, 11.0)
    warp = smooth_noise(rng, along // 4 + 2, across, max(8.0, across / 3)) * rng.uniform(12, 30)
    warp = cv2.resize(warp, (across, along), interpolation=cv2.INTER_LINEAR)
    c = np.arange(across, dtype=np.float32)[None, :] + warp
    rings = np.sin(c * np.float32(2 * math.pi / period))
    streak = cv2.resize(rng.random((max(2, along // 24), across), dtype=np.float32), (across, along))
    f = 0.9 + 0.07 * rings * rings + 0.1 * (streak - 0.5)
    if plank > 4:
        idx = (np.arange(across) // plank).astype(np.int64)
        jitter = rng.uniform(0.86, 1.1, int(idx.max()) + 1).astype(np.float32)
        f = f * jitter[idx][None, :]
        f[:, (np.arange(across) % int(plank)) < 1] *= 0.55
    if not vertical:
        f = f.T
    f = np.ascontiguousarray(f)
    for _ in range(int(rng.integers(0, 3)) if min(h, w) > 40 else 0):
        cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
        ax = (int(rng.uniform(3, 8)), int(rng.uniform(6, 14)))
        axes = ax if vertical else ax[::-1]
        for k in range(3):
            scale = 1 + 0.8 * k
            size = (int(axes[0] * scale), int(axes[1] * scale))
            cv2.ellipse(f, (cx, cy), size, 0, 0, 360, float(0.7 + 0.08 * k), 1 if k else -1, cv2.LINE_AA)
    return shaded(base, f)


def paint(h: int, w: int, rng: np.random.Generator, base: np.ndarray) -> np.ndarray:
    """Smooth enamel with a faint orange peel and a broad sheen (fridges, cabinets, lockers)."""
    peel = smooth_noise(rng, h, w, 2.5)
    sheen = smooth_noise(rng, h, w, max(h, w) / 1.5)
    return shaded(base, 0.94 + 0.035 * peel + 0.06 * sheen)


def brushed(
    h: int, w: int, rng: np.random.Generator, base: np.ndarray, *, horizontal: bool = True
) -> np.ndarray:
    """Brushed metal: fine streaks along one direction (anisotropic), a soft sheen across."""
    a, b = (h, w) if horizontal else (w, h)
    streak = cv2.resize(
        rng.random((a, max(2, b // 40)), dtype=np.float32), (b, a), interpolation=cv2.INTER_LINEAR
    )
    sheen = 0.9 + 0.12 * np.sin(np.linspace(0, math.pi, a, dtype=np.float32))[:, None]
    f = sheen + 0.16 * (streak - 0.5)
    return shaded(base, f if horizontal else np.ascontiguousarray(f.T))


def fabric(
    h: int, w: int, rng: np.random.Generator, base: np.ndarray, accent: np.ndarray | None = None
) -> np.ndarray:
    """Woven cloth: a two-texel weave, soft folds and, with ``accent``, stripes or checks woven in."""
    yy, xx = np.ogrid[0:h, 0:w]
    weave = 0.95 + 0.06 * (((xx // 2) + (yy // 2)) % 2).astype(np.float32)
    folds = smooth_noise(rng, h, w, max(12.0, min(h, w) / 3))
    img = shaded(base, weave * (0.84 + 0.24 * folds))
    if accent is not None:
        period = max(6, int(rng.uniform(0.04, 0.12) * 400))
        band = int(period * rng.uniform(0.2, 0.5))
        stripes = (xx % period) < band
        mask = (stripes | ((yy % period) < band)) if rng.random() < 0.5 else np.broadcast_to(stripes, (h, w))
        img[mask] = shaded(accent, (weave * (0.84 + 0.24 * folds)))[mask]
    return img


def plastic(h: int, w: int, rng: np.random.Generator, base: np.ndarray) -> np.ndarray:
    """Moulded plastic: flat, a faint texture and a broad highlight."""
    fine = smooth_noise(rng, h, w, 1.5)
    sheen = smooth_noise(rng, h, w, max(h, w) / 1.2)
    return shaded(base, 0.95 + 0.02 * fine + 0.07 * sheen)


def metal_colour(rng: np.random.Generator) -> np.ndarray:
    """Chrome, steel or black: a handle, a leg, a frame."""
    return hsv_color(rng.uniform(190, 230), rng.uniform(0.0, 0.08), float(rng.choice([0.2, 0.65, 0.8])))


def handle(img: np.ndarray, x0: int, y0: int, x1: int, y1: int, colour: np.ndarray) -> None:
    """A bar handle with a highlight and a shadow (drawn in place)."""
    t = max(1, min(x1 - x0, y1 - y0) // 3)
    cv2.rectangle(img, (x0 + 1, y0 + 1), (x1 + 1, y1 + 1), col(colour, 0.35), -1)  # its shadow
    cv2.rectangle(img, (x0, y0), (x1, y1), col(colour), -1)
    if x1 - x0 < y1 - y0:
        cv2.line(img, (x0 + t, y0), (x0 + t, y1), col(colour, 1.3), 1)
    else:
        cv2.line(img, (x0, y0 + t), (x1, y0 + t), col(colour, 1.3), 1)


def seam(img: np.ndarray, p0: tuple[int, int], p1: tuple[int, int], base: np.ndarray) -> None:
    """A panel seam: a dark gap with a lit edge below/right of it."""
    cv2.line(img, p0, p1, col(base, 0.45), 2)
    off = (1, 0) if p0[0] == p1[0] else (0, 1)
    cv2.line(
        img,
        (p0[0] + 2 * off[0], p0[1] + 2 * off[1]),
        (p1[0] + 2 * off[0], p1[1] + 2 * off[1]),
        col(base, 1.1),
        1,
    )


def edge_shade(img: np.ndarray, amount: float = 0.25) -> np.ndarray:
    """Darken towards the left and right edges, as a rounded body (a cylinder, a cushion) is lit."""
    w = img.shape[1]
    xs = (np.arange(w, dtype=np.float32) - (w - 1) / 2) / max(1.0, w / 2)
    return img * (1 - amount + amount * np.sqrt(np.clip(1 - xs**2, 0, 1)))[None, :, None]
