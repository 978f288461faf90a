"""People in varied clothing: the RGBA cut-outs :func:`.textures.person_texture` returns.

A detector trained among people in one shirt colour learns that every other colour is background;
real sites hold patterned shirts, dresses and skirts, coats and scrubs, bags and hats. Every draw
comes from the generator passed in (seeded by the site, as all textures are).
"""

from __future__ import annotations

import cv2
import numpy as np

from .texels import PERSON_TEXELS, add_grain, hsv_color

_OUTFITS = ("shirt", "dress", "skirt", "coat", "scrubs")
_OUTFIT_P = (0.36, 0.14, 0.12, 0.2, 0.18)


def _cloth(rng: np.random.Generator, base: np.ndarray) -> np.ndarray:
    """A garment's fabric over the whole texture (stripes, checks, dots, a print), or its plain colour."""
    w, h = PERSON_TEXELS
    kind = str(rng.choice(["plain", "plain", "hstripes", "vstripes", "checks", "dots", "print"]))
    other = hsv_color(rng.uniform(0, 360), rng.uniform(0.0, 0.9), rng.uniform(0.15, 0.98))
    if kind == "plain":
        return base
    img = np.broadcast_to(base.astype(np.uint8), (h, w, 3)).copy()
    yy, xx = np.ogrid[0:h, 0:w]
    period = int(rng.integers(3, 9))
    if kind == "hstripes":
        img[np.broadcast_to((yy % period) < max(1, period // 2), (h, w))] = other
    elif kind == "vstripes":
        img[np.broadcast_to((xx % period) < max(1, period // 3), (h, w))] = other
    elif kind == "checks":
        cell = period + 2
        img[((xx // cell + yy // cell) % 2).astype(bool)] = (0.5 * base + 0.5 * other).astype(np.uint8)
        img[(xx % cell == 0) | (yy % cell == 0)] = other
    elif kind == "dots":
        img[((xx % (period + 3)) < 2) & ((yy % (period + 3)) < 2)] = other
    elif kind == "print":
        for _ in range(int(rng.integers(10, 30))):
            c = hsv_color(rng.uniform(0, 360), rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.0))
            cv2.circle(
                img, (int(rng.integers(w)), int(rng.integers(h))), int(rng.integers(1, 4)), c.tolist(), -1
            )
    return img


def _rgba(c: np.ndarray) -> tuple[int, int, int, int]:
    return int(c[0]), int(c[1]), int(c[2]), 255


def _paint(img: np.ndarray, polys: list[np.ndarray], fill: np.ndarray) -> None:
    """Fill polygons, opaque, with a colour ``(3,)`` or a fabric image ``(h, w, 3)``."""
    if fill.ndim == 1:
        for p in polys:
            cv2.fillConvexPoly(img, np.asarray(p, np.int32), _rgba(fill))
        return
    mask = np.zeros(img.shape[:2], np.uint8)
    for p in polys:
        cv2.fillConvexPoly(mask, np.asarray(p, np.int32), 255)
    np.copyto(img[..., :3], fill, where=mask[..., None] > 0)
    np.copyto(img[..., 3], np.uint8(255), where=mask > 0)


def _colours(rng: np.random.Generator, outfit: str) -> dict[str, np.ndarray]:
    u = rng.uniform
    top = hsv_color(u(0, 360), u(0.0, 0.9), u(0.2, 0.98))
    bottom_kind = rng.random()
    if bottom_kind < 0.35:
        bottom = hsv_color(u(205, 230), u(0.3, 0.7), u(0.25, 0.65))  # jeans
    elif bottom_kind < 0.6:
        bottom = hsv_color(u(0, 360), u(0.0, 0.15), u(0.08, 0.45))  # black, grey, navy
    else:
        bottom = hsv_color(u(0, 360), u(0.1, 0.8), u(0.2, 0.9))  # khaki, red, green ...
    if outfit == "scrubs":
        top = bottom = hsv_color(float(rng.choice([120, 165, 200, 215, 275])), u(0.3, 0.7), u(0.35, 0.8))
    coat = (
        np.array([236, 238, 240], np.uint8)
        if rng.random() < 0.5
        else hsv_color(u(0, 360), u(0.05, 0.6), u(0.15, 0.75))
    )
    skin = hsv_color(u(12, 32), u(0.2, 0.65), u(0.25, 0.95))
    hair = hsv_color(u(10, 45), u(0.0, 0.8), float(rng.choice([u(0.04, 0.2), u(0.2, 0.6), u(0.6, 0.95)])))
    shoes = hsv_color(u(0, 360), u(0.0, 0.6), u(0.05, 0.9))
    return {"top": top, "bottom": bottom, "coat": coat, "skin": skin, "hair": hair, "shoes": shoes}


def _hair(img: np.ndarray, rng: np.random.Generator, cx: int, hair: np.ndarray, skin: np.ndarray) -> None:
    style = str(rng.choice(["short", "short", "long", "bun", "bald", "cap", "scarf"]))
    c = _rgba(hair)
    if style == "long":
        cv2.ellipse(img, (cx, 24), (12, 22), 0, 0, 360, c, -1, cv2.LINE_AA)  # behind the face
    cv2.rectangle(img, (cx - 4, 26), (cx + 4, 35), _rgba(skin), -1)
    cv2.ellipse(img, (cx, 17), (9, 12), 0, 0, 360, _rgba(skin), -1, cv2.LINE_AA)
    if style in ("short", "long", "bun"):
        cv2.ellipse(img, (cx, 14), (10, 10), 0, 180, 360, c, -1, cv2.LINE_AA)
    if style == "bun":
        cv2.circle(img, (cx, 3), 5, c, -1, cv2.LINE_AA)
    elif style == "bald":
        cv2.ellipse(img, (cx, 16), (10, 6), 0, 160, 380, c, 2, cv2.LINE_AA)
    elif style in ("cap", "scarf"):
        hat = hsv_color(rng.uniform(0, 360), rng.uniform(0.2, 0.9), rng.uniform(0.2, 0.9))
        hc = _rgba(hat)
        if style == "cap":
            cv2.ellipse(img, (cx, 12), (10, 9), 0, 180, 360, hc, -1, cv2.LINE_AA)
            cv2.rectangle(img, (cx - 11, 11), (cx + 11, 14), hc, -1)
        else:  # a headscarf framing the face
            cv2.ellipse(img, (cx, 18), (12, 15), 0, 0, 360, hc, -1, cv2.LINE_AA)
            cv2.ellipse(img, (cx, 19), (7, 9), 0, 0, 360, _rgba(skin), -1, cv2.LINE_AA)


def draw_person(rng: np.random.Generator) -> np.ndarray:
    """One person, RGBA ``(h, w, 4) uint8`` of :data:`.texels.PERSON_TEXELS`, shaded like a cylinder."""
    w, h = PERSON_TEXELS
    img = np.zeros((h, w, 4), np.uint8)
    outfit = str(rng.choice(_OUTFITS, p=_OUTFIT_P))
    col = _colours(rng, outfit)
    cx, hw = w // 2, int(rng.integers(15, 21))  # half the shoulder width
    top, bottom = (
        _cloth(rng, col["top"]),
        _cloth(rng, col["bottom"]) if rng.random() < 0.25 else col["bottom"],
    )
    legs = [
        [[cx - hw + 4, 100], [cx - 1, 100], [cx - 2, 182], [cx - 14, 182]],
        [[cx + 1, 100], [cx + hw - 4, 100], [cx + 14, 182], [cx + 2, 182]],
    ]
    bare_legs = outfit in ("dress", "skirt") and rng.random() < 0.6
    _paint(img, legs, col["skin"] if bare_legs else (col["bottom"] if outfit == "scrubs" else bottom))
    _paint(
        img,
        [
            [[cx - 16, 182], [cx - 1, 182], [cx - 1, 190], [cx - 17, 190]],
            [[cx + 1, 182], [cx + 16, 182], [cx + 17, 190], [cx + 1, 190]],
        ],
        col["shoes"],
    )
    long_sleeves = rng.random() < 0.6 or outfit == "coat"
    for side in (-1, 1):
        x0 = cx + side * hw
        _paint(img, [[[x0, 36], [x0 + side * 7, 40], [x0 + side * 6, 99], [x0, 99]]], col["skin"])
        sleeve_end = 96 if long_sleeves else 62
        sleeve = col["coat"] if outfit == "coat" else top
        _paint(img, [[[x0, 36], [x0 + side * 7, 40], [x0 + side * 6, sleeve_end], [x0, sleeve_end]]], sleeve)
    torso = [[cx - hw, 34], [cx + hw, 34], [cx + hw - 2, 104], [cx - hw + 2, 104]]
    _paint(img, [torso], top)
    if outfit == "dress":
        _paint(img, [[[cx - hw + 2, 96], [cx + hw - 2, 96], [cx + hw + 4, 150], [cx - hw - 4, 150]]], top)
    elif outfit == "skirt":
        hem = int(rng.integers(130, 160))
        skirt = [[cx - hw + 2, 98], [cx + hw - 2, 98], [cx + hw + 3, hem], [cx - hw - 3, hem]]
        _paint(img, [skirt], _cloth(rng, col["bottom"]))
    elif outfit == "coat":  # an open coat over the top, to the knees
        length = int(rng.integers(125, 160))
        _paint(
            img,
            [
                [[cx - hw - 1, 34], [cx - 5, 34], [cx - 5, length], [cx - hw - 3, length]],
                [[cx + 5, 34], [cx + hw + 1, 34], [cx + hw + 3, length], [cx + 5, length]],
            ],
            col["coat"],
        )
    _bag(img, rng, cx, hw)
    _hair(img, rng, cx, col["hair"], col["skin"])
    xs = (np.arange(w) - (w - 1) / 2) / (w / 2)
    shade = (0.62 + 0.38 * np.sqrt(np.clip(1 - xs**2, 0, 1))).astype(np.float32)
    rgb = (img[..., :3].astype(np.float32) * shade[None, :, None]).clip(0, 255).astype(np.uint8)
    rgb = add_grain(rgb, rng, amount=4.0, mottle=0.1)
    return np.dstack([rgb, img[..., 3]])


def _bag(img: np.ndarray, rng: np.random.Generator, cx: int, hw: int) -> None:
    kind = rng.random()
    if kind > 0.4:
        return
    bag = hsv_color(rng.uniform(0, 360), rng.uniform(0.0, 0.8), rng.uniform(0.1, 0.8))
    c = _rgba(bag)
    if kind < 0.2:  # a shoulder bag at the hip, its strap across the chest
        side = 1 if rng.random() < 0.5 else -1
        x = cx + side * (hw + 2)
        cv2.line(img, (cx - side * hw // 2, 36), (x, 96), c, 2, cv2.LINE_AA)
        cv2.rectangle(img, (min(x, x + side * 12), 94), (max(x, x + side * 12), 116), c, -1)
    else:  # backpack straps
        for side in (-1, 1):
            cv2.line(img, (cx + side * (hw // 2), 34), (cx + side * (hw // 2 + 1), 80), c, 3, cv2.LINE_AA)
