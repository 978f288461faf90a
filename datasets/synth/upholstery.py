"""Fabric objects: beds (frame, mattress, blanket, pillow), sofas and armchairs, chairs on legs."""

from __future__ import annotations

import cv2
import numpy as np

from . import surfaces as sf
from .material_look import Look
from .texels import hsv_color

_LINEN = np.array([236, 234, 226], np.float32)


def upholstered(look: Look, face: str, w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    """A face of a fabric object (``look.kind``: bed, sofa, chair or anything else upholstered)."""
    accent = look.accent if rng.random() < 0.4 else None
    img = sf.fabric(h, w, rng, look.base, accent)
    ppm = w / (look.size[1] if face in ("left", "right") else look.size[0])
    if look.kind == "bed":
        return _bed(img, look, face, w, h, rng, ppm)
    if look.kind == "sofa":
        return _sofa(img, look, face, w, h, rng, ppm)
    if look.kind == "chair":
        return _chair(img, look, face, w, h, rng, ppm)
    if face != "top":  # piping along the edges and a seam, as a cushion or an ottoman has
        cv2.rectangle(img, (1, 1), (w - 2, h - 2), sf.col(look.base, 0.6), max(1, w // 60))
        cv2.line(img, (0, h // 3), (w, h // 3), sf.col(look.base, 0.7), 1)
    return img


def _bed(
    img: np.ndarray, look: Look, face: str, w: int, h: int, rng: np.random.Generator, ppm: float
) -> np.ndarray:
    if face == "top":
        sheet = sf.fabric(h, w, rng, _LINEN)
        pillow = int(min(w * 0.22, 0.5 * ppm))
        img[:, :pillow] = sheet[:, :pillow]  # the head end, uncovered
        fold = pillow + max(4, int(0.15 * ppm))
        img[:, pillow:fold] = sheet[:, pillow:fold] * 0.96
        cv2.line(img, (fold, 0), (fold, h), sf.col(look.base, 0.7), 2)
        m = max(3, h // 10)
        cv2.rectangle(img, (m, m), (pillow - m, h - m), sf.col(_LINEN, 1.04), -1, cv2.LINE_AA)
        cv2.rectangle(img, (m, m), (pillow - m, h - m), sf.col(_LINEN, 0.8), 1, cv2.LINE_AA)
        return img
    frame = look.trim if rng.random() < 0.6 else hsv_color(rng.uniform(20, 40), 0.5, rng.uniform(0.3, 0.6))
    wheel = max(4, int(0.1 * ppm))
    rail = int(h * 0.55)
    img[rail:] = sf.GAP
    cv2.rectangle(img, (0, rail), (w, rail + max(3, int(0.05 * ppm))), sf.col(frame), -1)
    for x in (wheel, w - wheel):
        cv2.line(img, (x, rail), (x, h - wheel), sf.col(frame), max(2, wheel // 3))
        cv2.circle(img, (x, h - wheel // 2), wheel // 2, sf.col(sf.GAP, 0.4), -1, cv2.LINE_AA)
    if face == "left":  # the headboard
        cv2.rectangle(img, (0, 0), (w, rail), sf.col(frame, 0.9), -1)
        cv2.rectangle(img, (2, 2), (w - 3, rail - 2), sf.col(frame, 1.2), 1)
        return img
    drape = int(rail * rng.uniform(0.55, 0.8))  # the blanket's hem, waved by its folds
    xs = np.arange(w)
    hem = drape + (np.sin(xs / max(4.0, w / rng.uniform(4, 9)) + rng.uniform(0, 6)) * rail * 0.05).astype(int)
    mattress = sf.fabric(rail, w, rng, _LINEN * 0.95)
    rows = np.arange(rail)[:, None]
    img[:rail] = np.where((rows > hem[None, :])[..., None], mattress, img[:rail])
    return img


def _sofa(
    img: np.ndarray, look: Look, face: str, w: int, h: int, rng: np.random.Generator, ppm: float
) -> np.ndarray:
    arm = max(3, int(0.15 * ppm))
    cushions = max(1, min(4, round((look.size[0] - 0.3) / 0.55)))
    if face == "top":
        back = int(h * 0.28)
        img[:back] *= 0.85
        cv2.line(img, (0, back), (w, back), sf.col(look.base, 0.6), 2)
        for x in (arm, w - arm):
            cv2.line(img, (x, back), (x, h), sf.col(look.base, 0.6), 2)
        for k in range(1, cushions):
            x = arm + k * (w - 2 * arm) // cushions
            cv2.line(img, (x, back), (x, h), sf.col(look.base, 0.65), 1)
        return img
    legs = max(3, int(0.1 * ppm))
    img[h - legs :] = sf.GAP
    wood = hsv_color(rng.uniform(20, 40), 0.5, rng.uniform(0.2, 0.5))
    for x in (legs, w - 2 * legs):
        cv2.rectangle(img, (x, h - legs), (x + legs // 2, h), sf.col(wood), -1)
    if face != "front":
        return img
    seat = int(h * 0.55)
    img[:seat, arm : w - arm] *= 0.82  # the backrest, set back and in the seat's shadow
    for x in (arm, w - arm):
        cv2.line(img, (x, int(h * 0.3)), (x, h - legs), sf.col(look.base, 0.55), 2)
    cv2.line(img, (arm, seat), (w - arm, seat), sf.col(look.base, 0.55), 2)
    for k in range(1, cushions):
        x = arm + k * (w - 2 * arm) // cushions
        cv2.line(img, (x, 0), (x, h - legs), sf.col(look.base, 0.65), 1)
    return img


def _chair(
    img: np.ndarray, look: Look, face: str, w: int, h: int, rng: np.random.Generator, ppm: float
) -> np.ndarray:
    if face == "top":
        cv2.rectangle(img, (0, 0), (w, max(3, h // 6)), sf.col(look.base, 0.7), -1)  # the backrest's top
        return img
    out = sf.flat(h, w, sf.GAP)
    seat = int(h * 0.52)
    band = max(4, int(0.07 * ppm))
    if face in ("front", "back"):
        m = int(w * 0.12)
        out[: seat - band, m : w - m] = img[: seat - band, m : w - m] * (0.85 if face == "front" else 1.0)
    else:  # the backrest seen edge-on, at the back
        out[: seat - band, : max(3, w // 8)] = img[: seat - band, : max(3, w // 8)]
    out[seat - band : seat + band] = img[seat - band : seat + band]
    post = max(2, int(0.025 * ppm))
    metal = look.trim
    cv2.rectangle(out, (w // 2 - post, seat + band), (w // 2 + post, h - 2 * post), sf.col(metal), -1)
    cv2.line(out, (post, h - post), (w - post, h - post), sf.col(metal), max(2, post))
    for x in (post, w // 2, w - post):
        cv2.circle(out, (x, h - post), post, sf.col(sf.GAP, 0.4), -1, cv2.LINE_AA)
    return out
