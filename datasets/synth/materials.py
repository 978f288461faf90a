"""Procedural materials for landmark faces: what a class is made of, and how its faces look.

A landmark shows no printed name (a detector must not learn to read): its look comes from a
material family chosen from its class name (:func:`material_for`: a fridge is painted metal, a
shelf wood, a bed fabric, an exit sign a sign, the one face that carries text because the real
one does), laid out as the object is (a fridge's doors and handles, a shelf's boards and books),
in colours and details drawn from ``stable_seed(site_seed, class_name, ...)``: the same class looks
the same in every image of a site, and two classes of one shape (a cabinet and a fridge) differ as
real ones do. ``variant > 0`` draws a look-alike of the same layout and family in other colours, a
distractor that is not in the map. Screens, pictures, signs and clocks are drawn in :mod:`.decor`.
"""

from __future__ import annotations

import re

import cv2
import numpy as np

from workbench.core.config import require_choice

from . import decor
from . import surfaces as sf
from .material_look import Look
from .texels import (
    LANDMARK_PX_PER_M,
    add_grain,
    face_sizes,
    hsv_color,
    stable_seed,
    texture_rng,
    texture_size,
)
from .upholstery import upholstered

MATERIALS = (
    "wood",
    "painted_metal",
    "brushed_metal",
    "fabric",
    "plastic",
    "screen",
    "picture",
    "sign",
    "clock",
)
MIN_DETAIL_TEXELS = 24  # a face narrower than this gets its material's surface, without the layout
_GENERIC = ("wood", "painted_metal", "brushed_metal", "fabric", "plastic")

# (keywords, material, layout kind): the first rule with a keyword in the class name wins, so the
# more specific rules come first (a desk_chair is a chair, a monitor_cart a screen on a cart)
_RULES: tuple[tuple[tuple[str, ...], str, str], ...] = (
    (("exit",), "sign", "exit"),
    (("clock",), "clock", "clock"),
    (("extinguisher",), "painted_metal", "extinguisher"),
    (("monitor", "tv", "television", "screen", "display"), "screen", "screen"),
    (("whiteboard",), "picture", "whiteboard"),
    (("poster", "picture", "painting", "photo", "artwork", "frame", "print"), "picture", "picture"),
    (("sanitizer", "sanitiser", "dispenser", "soap"), "plastic", "dispenser"),
    (("bin", "trash", "waste", "recycling"), "plastic", "bin"),
    (("bed", "cot", "mattress"), "fabric", "bed"),
    (("sofa", "couch", "armchair", "loveseat"), "fabric", "sofa"),
    (("chair", "stool", "seat"), "fabric", "chair"),
    (("fridge", "refrigerator", "freezer"), "painted_metal", "fridge"),
    (("locker",), "painted_metal", "locker"),
    (("cabinet", "cupboard"), "painted_metal", "cabinet"),
    (("shelf", "shelves", "bookcase", "bookshelf"), "wood", "shelf"),
    (("desk", "table", "counter"), "wood", "table"),
    (("wardrobe", "door", "dresser", "drawers", "nightstand"), "wood", "wardrobe"),
    (("cart", "trolley", "rack"), "brushed_metal", "cart"),
)


def _tokens(name: str) -> list[str]:
    return [t for t in re.split(r"[^a-z0-9]+", name.lower()) if t]


def _rule(class_name: str) -> tuple[str, str] | None:
    tokens, low = _tokens(class_name), class_name.lower()
    for keywords, material, kind in _RULES:
        # short keywords match whole words only: a cabinet is no bin, a bedside table no bed
        if any(k in tokens or (len(k) >= 4 and k in low) for k in keywords):
            return material, kind
    return None


def material_for(class_name: str) -> str:
    """The material family of a class by keywords in its name; otherwise a stable pick by its name."""
    rule = _rule(class_name)
    if rule is not None:
        return rule[0]
    return _GENERIC[stable_seed("material", class_name) % len(_GENERIC)]


def _palette(material: str, kind: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``(base, accent)`` colours typical of the family (fridges are mostly white, grey or steel ...)."""
    u = rng.uniform
    if kind == "extinguisher":
        return hsv_color(u(-6, 6), u(0.8, 0.95), u(0.55, 0.85)), hsv_color(0, 0, u(0.05, 0.2))
    if material == "wood":
        if rng.random() < 0.2:  # painted wood
            base = hsv_color(u(0, 360), u(0.0, 0.35), u(0.55, 0.92))
        else:
            base = hsv_color(u(16, 42), u(0.3, 0.7), u(0.3, 0.82))
        return base, hsv_color(u(0, 360), u(0.3, 0.8), u(0.3, 0.85))
    if material == "painted_metal":
        family = rng.random()
        if family < 0.4:
            base = hsv_color(u(0, 360), u(0.0, 0.07), u(0.82, 0.97))  # white and cream
        elif family < 0.65:
            base = hsv_color(u(180, 230), u(0.0, 0.1), u(0.35, 0.75))  # grey and steel
        elif family < 0.8:
            base = hsv_color(u(0, 360), u(0.0, 0.1), u(0.1, 0.25))  # black
        else:
            base = hsv_color(u(0, 360), u(0.2, 0.6), u(0.5, 0.9))  # coloured enamel
        return base, hsv_color(u(0, 360), u(0.0, 0.4), u(0.3, 0.9))
    if material == "brushed_metal":
        return hsv_color(u(180, 240), u(0.0, 0.08), u(0.55, 0.85)), hsv_color(
            u(0, 360), u(0.2, 0.7), u(0.3, 0.7)
        )
    if material == "plastic":
        light = rng.random() < 0.65
        base = (
            hsv_color(u(0, 360), u(0.0, 0.08), u(0.8, 0.96))
            if light
            else hsv_color(u(0, 360), u(0.3, 0.8), u(0.4, 0.85))
        )
        return base, hsv_color(u(0, 360), u(0.4, 0.9), u(0.4, 0.9))
    # fabric and the decor families: anything
    return hsv_color(u(0, 360), u(0.15, 0.75), u(0.25, 0.85)), hsv_color(u(0, 360), u(0.1, 0.7), u(0.4, 0.95))


def make_look(
    class_name: str,
    size: tuple[float, float, float],
    site_seed: int,
    *,
    material: str | None = None,
    variant: int = 0,
) -> Look:
    """The :class:`Look` of a class at a site; ``variant > 0``: a look-alike in other colours."""
    if material is not None:
        require_choice(material, "material", MATERIALS)
    rule = _rule(class_name)
    mat = material or material_for(class_name)
    kind = rule[1] if rule is not None else "generic"

    def draw(v: int) -> tuple[np.random.Generator, np.ndarray, np.ndarray]:
        rng = texture_rng("look", site_seed, class_name, mat, v)
        return (rng, *_palette(mat, kind, rng))

    rng, base, accent = draw(variant)
    if variant:
        first = draw(0)[1].astype(np.float32)
        for _ in range(8):  # a look-alike that looks like its original is no distractor
            if np.abs(base.astype(np.float32) - first).sum() >= 90:
                break
            base, accent = _palette(mat, kind, rng)
    trim = sf.metal_colour(rng)
    tall = "cart" in _tokens(class_name) or "stand" in _tokens(class_name) or size[2] > 1.6 * size[0]
    return Look(mat, kind, base, accent, trim, size, tall)


def material_textures(
    class_name: str,
    width: float,
    depth: float,
    height: float,
    site_seed: int = 0,
    *,
    material: str | None = None,
    variant: int = 0,
) -> dict[str, np.ndarray]:
    """The six face textures (RGB ``uint8``, keys :data:`texels.FACES`) of a class's material."""
    look = make_look(class_name, (width, depth, height), site_seed, material=material, variant=variant)
    painter = _PAINTERS.get(look.material) or decor.PAINTERS[look.material]
    out = {}
    for face, (fw, fh) in face_sizes(width, depth, height).items():
        w, h = texture_size(fw, fh, LANDMARK_PX_PER_M)
        rng = texture_rng("material-face", site_seed, class_name, look.material, variant, face)
        if face == "bottom":
            img = sf.flat(h, w, look.base * 0.35)
        elif min(w, h) < MIN_DETAIL_TEXELS:  # too small for a layout to show (or to fit)
            img = _PLAIN.get(look.material, sf.plastic)(h, w, rng, look.base)
        else:
            img = painter(look, face, w, h, rng)
        out[face] = add_grain(img.clip(0, 255), rng, amount=3.0, mottle=0.05)
    return out


# --- painted metal ------------------------------------------------------------------------


def _painted_metal(look: Look, face: str, w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    if look.kind == "extinguisher":
        return _extinguisher(look, face, w, h, rng)
    img = sf.paint(h, w, rng, look.base)
    if face == "back":
        img *= 0.85
        if look.kind == "fridge":  # the condenser coil
            for y in range(int(h * 0.15), int(h * 0.85), max(3, h // 40)):
                cv2.line(img, (int(w * 0.15), y), (int(w * 0.85), y), sf.col(sf.GAP), 1)
        return img
    if face != "front":
        return img
    ppm = w / look.size[0]
    plinth = max(2, int(0.06 * ppm))
    cv2.rectangle(img, (0, h - plinth), (w, h), sf.col(look.base, 0.4), -1)
    if look.kind == "fridge":
        _fridge_front(img, look, w, h - plinth, rng)
    elif look.kind == "locker":
        _locker_front(img, look, w, h - plinth, rng)
    else:
        _cabinet_front(img, look, w, h - plinth, rng, ppm)
    return img


def _fridge_front(img: np.ndarray, look: Look, w: int, h: int, rng: np.random.Generator) -> None:
    split = float(rng.choice([0.0, 0.3, 0.62]))  # one door, freezer on top, freezer below
    side = int(rng.integers(2))  # the hinge side
    hx = int(w * (0.08 if side else 0.88))
    hw = max(2, w // 30)
    doors = [(0, h)] if split == 0 else [(0, int(h * split)), (int(h * split), h)]
    for y0, y1 in doors:
        if y0:
            sf.seam(img, (0, y0), (w, y0), look.base)
        length = (y1 - y0) * float(rng.uniform(0.3, 0.6))
        top = y0 + (y1 - y0) * (0.1 if y0 == 0 and split else 0.5) - (0 if y0 == 0 and split else length / 2)
        top = max(y0 + 4, min(top, y1 - length - 4))
        sf.handle(img, hx, int(top), hx + hw, int(top + length), look.trim)
    cv2.rectangle(img, (int(w * 0.1), h - max(3, h // 40)), (int(w * 0.9), h), sf.col(sf.GAP), -1)


def _locker_front(img: np.ndarray, look: Look, w: int, h: int, rng: np.random.Generator) -> None:
    n = max(1, min(4, round(look.size[0] / 0.3)))
    cw = w / n
    for i in range(n):
        x0, x1 = int(i * cw), int((i + 1) * cw)
        if i:
            sf.seam(img, (x0, 0), (x0, h), look.base)
        for k in range(6):  # the vent louvres
            y = int(h * 0.06) + k * max(3, h // 60)
            cv2.line(
                img,
                (x0 + int(cw * 0.25), y),
                (x1 - int(cw * 0.25), y),
                sf.col(look.base, 0.45),
                max(1, h // 200),
            )
        cv2.rectangle(
            img,
            (x0 + int(cw * 0.35), int(h * 0.2)),
            (x1 - int(cw * 0.35), int(h * 0.24)),
            sf.col(look.accent, 1.1),
            -1,
        )
        sf.handle(img, x1 - int(cw * 0.2), int(h * 0.45), x1 - int(cw * 0.14), int(h * 0.55), look.trim)


def _cabinet_front(img: np.ndarray, look: Look, w: int, h: int, rng: np.random.Generator, ppm: float) -> None:
    layout = str(rng.choice(["drawers", "doors", "mixed"]))
    t = max(2, int(0.012 * ppm))
    rows = int(rng.integers(3, 6)) if layout == "drawers" else 1
    y = 0
    if layout == "mixed":
        y = int(h * rng.uniform(0.2, 0.3))
        sf.seam(img, (0, y), (w, y), look.base)
        sf.handle(img, int(w * 0.4), y // 2 - t, int(w * 0.6), y // 2 + t, look.trim)
    if layout == "drawers":
        step = h / rows
        for r in range(rows):
            y0 = int(r * step)
            if r:
                sf.seam(img, (0, y0), (w, y0), look.base)
            yc = int(y0 + step * 0.3)
            sf.handle(img, int(w * 0.38), yc - t, int(w * 0.62), yc + t, look.trim)
        return
    sf.seam(img, (w // 2, y), (w // 2, h), look.base)
    yc = y + int((h - y) * 0.3)
    for x in (w // 2 - 4 * t, w // 2 + 3 * t):
        sf.handle(img, x, yc - 4 * t, x + t, yc + 4 * t, look.trim)


def _extinguisher(look: Look, face: str, w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    img = sf.edge_shade(sf.paint(h, w, rng, look.base), 0.45)
    if face == "top":
        cv2.circle(img, (w // 2, h // 2), max(2, min(w, h) // 4), sf.col(look.accent), -1, cv2.LINE_AA)
        return img
    head = int(h * 0.16)
    cv2.rectangle(img, (0, 0), (w, head), sf.col(sf.GAP), -1)
    cv2.rectangle(img, (int(w * 0.35), 0), (int(w * 0.65), head), sf.col(look.accent, 1.4), -1)
    cv2.rectangle(img, (int(w * 0.2), head // 3), (int(w * 0.8), head // 2), sf.col(look.trim), -1)
    if face == "front":
        band = hsv_color(rng.uniform(30, 60), rng.uniform(0.05, 0.3), rng.uniform(0.8, 0.95))
        y0, y1 = int(h * rng.uniform(0.35, 0.45)), int(h * rng.uniform(0.62, 0.72))
        cv2.rectangle(img, (int(w * 0.18), y0), (int(w * 0.82), y1), sf.col(band), -1)
        for k in range(3):  # pictogram boxes on the label, no words
            cx = int(w * (0.3 + 0.2 * k))
            cv2.rectangle(
                img,
                (cx - w // 14, y0 + (y1 - y0) // 4),
                (cx + w // 14, y0 + (y1 - y0) // 2),
                sf.col(look.base, 0.8),
                -1,
            )
        hose = np.array(
            [[int(w * 0.62), head], [int(w * 0.85), int(h * 0.3)], [int(w * 0.88), int(h * 0.75)]], np.int32
        )
        cv2.polylines(img, [hose], False, sf.col(sf.GAP), max(2, w // 18), cv2.LINE_AA)
    return img


# --- wood -----------------------------------------------------------------------------------


def _wood(look: Look, face: str, w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    upright = face != "top"
    img = sf.wood(
        h,
        w,
        rng,
        look.base,
        vertical=upright or look.kind == "shelf",
        plank=0 if upright else w / max(1, round(look.size[0] / 0.15)),
    )
    ppm = w / (look.size[1] if face in ("left", "right") else look.size[0])
    if look.kind == "table" and upright:
        _table_face(img, look, face, w, h, rng, ppm)
    elif look.kind == "shelf" and face == "front":
        _shelf_front(img, look, w, h, rng, ppm)
    elif look.kind == "wardrobe" and face == "front":
        _wardrobe_front(img, look, w, h, rng, ppm)
    elif face == "back":
        img *= 0.8
    elif face == "front" and look.kind == "generic":
        img = sf.wood(h, w, rng, look.base, plank=0.12 * ppm)
    return img


def _table_face(
    img: np.ndarray, look: Look, face: str, w: int, h: int, rng: np.random.Generator, ppm: float
) -> None:
    slab = max(3, int(rng.uniform(0.03, 0.05) * ppm))
    apron = slab + max(3, int(rng.uniform(0.05, 0.1) * ppm))
    leg = max(3, int(rng.uniform(0.04, 0.07) * ppm))
    if apron >= h - 2 or 2 * leg >= w - 2:
        return
    under = img[apron:h, leg : w - leg]
    under[:] = sf.GAP * (0.85 + 0.3 * np.linspace(1, 0, under.shape[0], dtype=np.float32))[:, None, None]
    cv2.line(img, (0, slab), (w, slab), sf.col(look.base, 0.55), 1)
    if face == "front" and look.size[0] > 0.9 and rng.random() < 0.6:  # a desk's drawer pedestal
        x0 = int(w * (0.62 if rng.random() < 0.5 else 0.0)) + leg
        x1 = x0 + int(w * 0.38) - 2 * leg
        img[apron:h, x0:x1] = sf.wood(h - apron, x1 - x0, rng, look.base)
        for k in range(3):
            y = apron + k * (h - apron) // 3
            sf.seam(img, (x0, y), (x1, y), look.base)
            sf.handle(img, (x0 + x1) // 2 - leg, y + 6, (x0 + x1) // 2 + leg, y + 8, look.trim)


def _shelf_front(img: np.ndarray, look: Look, w: int, h: int, rng: np.random.Generator, ppm: float) -> None:
    t = max(3, int(0.025 * ppm))
    n = max(2, min(6, round(look.size[2] / 0.38)))
    inner = (h - 2 * t) / n
    for r in range(n):
        y0, y1 = int(t + r * inner), int(t + (r + 1) * inner - t)
        if y1 - y0 < 4 or w - 2 * t < 4:
            continue
        img[y0:y1, t : w - t] = (
            sf.flat(y1 - y0, w - 2 * t, look.base * 0.4)
            * np.linspace(0.7, 1.0, y1 - y0, dtype=np.float32)[:, None, None]
        )
        x = t + int(rng.integers(0, 10))
        while x < w - t - 6:  # books, binders and boxes: coloured spines, no titles
            if rng.random() < 0.2:
                x += int(rng.uniform(0.03, 0.12) * ppm)
                continue
            bw = max(3, int(rng.uniform(0.015, 0.05) * ppm))
            bh = int((y1 - y0) * rng.uniform(0.55, 0.95))
            spine = hsv_color(rng.uniform(0, 360), rng.uniform(0.1, 0.8), rng.uniform(0.2, 0.9))
            x1 = min(x + bw, w - t)
            cv2.rectangle(img, (x, y1 - bh), (x1, y1), sf.col(spine), -1)
            if bw > 5 and rng.random() < 0.5:
                cv2.line(img, (x, y1 - int(bh * 0.8)), (x1, y1 - int(bh * 0.8)), sf.col(spine, 0.6), 1)
            x = x1 + int(rng.integers(0, 3))


def _wardrobe_front(
    img: np.ndarray, look: Look, w: int, h: int, rng: np.random.Generator, ppm: float
) -> None:
    doors = 1 if look.size[0] < 0.7 else 2
    low = look.size[2] < look.size[0]  # a dresser or a nightstand: drawers
    m = max(3, int(0.05 * ppm))
    if low:
        rows = max(2, min(5, round(look.size[2] / 0.2)))
        for r in range(rows):
            y0, y1 = r * h // rows, (r + 1) * h // rows
            cv2.rectangle(img, (m // 2, y0 + 2), (w - m // 2, y1 - 2), sf.col(look.base, 0.6), 1)
            cv2.circle(img, (w // 2, (y0 + y1) // 2), max(2, m // 3), sf.col(look.trim), -1, cv2.LINE_AA)
        return
    for d in range(doors):
        x0, x1 = d * w // doors, (d + 1) * w // doors
        if d:
            sf.seam(img, (x0, 0), (x0, h), look.base)
        for y0, y1 in ((m, int(h * 0.45)), (int(h * 0.5), h - m)):  # raised panels
            cv2.rectangle(img, (x0 + m, y0), (x1 - m, y1), sf.col(look.base, 0.65), 2)
            cv2.rectangle(img, (x0 + m + 2, y0 + 2), (x1 - m - 2, y1 - 2), sf.col(look.base, 1.12), 1)
        kx = x1 - m // 2 - 2 if d == 0 else x0 + m // 2 + 2
        cv2.circle(img, (kx, h // 2), max(2, m // 3), sf.col(look.trim), -1, cv2.LINE_AA)


# --- brushed metal, plastic -----------------------------------------------------------


def _brushed_metal(look: Look, face: str, w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    img = sf.brushed(h, w, rng, look.base, horizontal=face == "top" or rng.random() < 0.5)
    if face == "top" or look.kind != "cart":
        return img
    ppm = w / (look.size[1] if face in ("left", "right") else look.size[0])
    post = max(3, int(0.03 * ppm))
    shelves = int(rng.integers(2, 4))
    wheel = max(4, int(0.08 * ppm))
    body = h - wheel
    for k in range(shelves - 1):  # open bays between the shelves
        y0 = int(body * k / (shelves - 1)) + post
        y1 = int(body * (k + 1) / (shelves - 1)) - post
        img[y0:y1, post : w - post] = sf.GAP
    img[body:, :] = sf.GAP
    for x in (post, w - post):
        cv2.circle(img, (x, h - wheel // 2), wheel // 2, sf.col(sf.GAP, 0.5), -1, cv2.LINE_AA)
    return img


def _plastic(look: Look, face: str, w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    img = sf.plastic(h, w, rng, look.base)
    if face != "front":
        return img * (0.9 if face == "back" else 1.0)
    if look.kind == "dispenser":
        cv2.rectangle(img, (1, 1), (w - 2, h - 2), sf.col(look.base, 0.8), max(1, w // 30))
        liquid = hsv_color(rng.uniform(90, 330), rng.uniform(0.1, 0.4), rng.uniform(0.7, 0.95))
        wx = int(w * rng.uniform(0.3, 0.45))
        cv2.rectangle(img, (wx, int(h * 0.18)), (w - wx, int(h * 0.45)), sf.col(liquid), -1)
        top = int(h * rng.uniform(0.5, 0.6))
        cv2.rectangle(
            img, (int(w * 0.15), top), (int(w * 0.85), top + int(h * 0.16)), sf.col(look.accent), -1
        )
        cv2.rectangle(
            img, (int(w * 0.15), top), (int(w * 0.85), top + int(h * 0.16)), sf.col(look.accent, 0.6), 1
        )
        cv2.rectangle(
            img, (int(w * 0.44), int(h * 0.8)), (int(w * 0.56), int(h * 0.86)), sf.col(sf.GAP), -1
        )  # nozzle
    elif look.kind == "bin":
        lid = max(3, h // 9)
        img[:lid] = sf.plastic(lid, w, rng, look.accent)
        for x in range(w // 8, w, max(4, w // 8)):
            cv2.line(img, (x, lid + 4), (x, h - 6), sf.col(look.base, 0.88), max(1, w // 60))
        cv2.rectangle(img, (int(w * 0.4), h - max(3, h // 14)), (int(w * 0.6), h), sf.col(sf.GAP), -1)
    else:
        m = max(3, min(w, h) // 8)
        cv2.rectangle(img, (m, m), (w - m, h - m), sf.col(look.base, 0.85), max(1, m // 4))
        for x, y in ((m // 2, m // 2), (w - m // 2, m // 2), (m // 2, h - m // 2), (w - m // 2, h - m // 2)):
            cv2.circle(img, (x, y), max(1, m // 5), sf.col(look.trim), -1, cv2.LINE_AA)
    return img


_PLAIN = {"wood": sf.wood, "painted_metal": sf.paint, "brushed_metal": sf.brushed, "fabric": sf.fabric}
_PAINTERS = {
    "wood": _wood,
    "painted_metal": _painted_metal,
    "brushed_metal": _brushed_metal,
    "fabric": upholstered,
    "plastic": _plastic,
}
assert set(_PAINTERS) | set(decor.PAINTERS) == set(MATERIALS)
