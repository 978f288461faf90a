"""Screens, pictures, exit signs and clocks: the landmarks whose front is an image of its own.

None carries words but the exit sign, whose real counterpart says "EXIT": a monitor shows a dim
interface of panels and traces, a picture a painted landscape, an abstract or a photo-like scene,
a clock ticks and hands.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np

from . import surfaces as sf
from .material_look import Look
from .texels import hsv_color, smooth_noise

_GLASS = np.array([14, 16, 20], np.float32)


def _housing(look: Look, face: str, w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    """The sides, top and back of a flat object: its frame or housing."""
    img = sf.plastic(h, w, rng, look.base)
    return img * 0.8 if face == "back" else img


# --- screens ------------------------------------------------------------------------------


def _ui(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """A dim interface on dark glass: a header, panels with waveform traces and level bars."""
    glow = hsv_color(rng.uniform(180, 230), rng.uniform(0.3, 0.7), 0.22).astype(np.float32)
    yy = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    img = _GLASS + glow * (0.4 + 0.6 * (1 - yy)) * 0.6 + np.zeros((1, w, 1), np.float32)
    cv2.rectangle(img, (0, 0), (w, max(2, h // 12)), sf.col(glow, 1.6), -1)
    rows = int(rng.integers(2, 5))
    for r in range(rows):
        y0, y1 = h // 12 + 2 + r * (h - h // 12) // rows, h // 12 + (r + 1) * (h - h // 12) // rows - 2
        trace = hsv_color(rng.choice([120, 60, 185, 300, 0]), 0.8, rng.uniform(0.6, 0.9))
        split = int(w * rng.uniform(0.6, 0.78))
        cv2.rectangle(img, (2, y0), (split - 2, y1), sf.col(glow, 1.2), 1)
        xs = np.arange(4, split - 4, 2)
        if len(xs) > 1:
            beat = rng.uniform(12, 30)
            phase = (xs % beat) / beat
            ys = np.where(np.abs(phase - 0.5) < 0.05, -1.0, 0.0) + 0.15 * np.sin(xs / rng.uniform(3, 9))
            pts = np.column_stack([xs, (y0 + y1) / 2 + ys * (y1 - y0) * 0.35]).astype(np.int32)
            cv2.polylines(img, [pts], False, sf.col(trace), 1, cv2.LINE_AA)
        level = int((w - split - 8) * rng.uniform(0.3, 1.0))  # a level bar, not a number
        cv2.rectangle(
            img, (split + 4, (y0 + y1) // 2 - 2), (split + 4 + level, (y0 + y1) // 2 + 2), sf.col(trace), -1
        )
    return cv2.GaussianBlur(img, (3, 3), 0)


def _screen(look: Look, face: str, w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    bezel = hsv_color(0, 0, rng.uniform(0.04, 0.2)).astype(np.float32)
    shell = sf.plastic(h, w, rng, bezel)
    ppm = w / (look.size[1] if face in ("left", "right") else look.size[0])
    top = int(h * (0.42 if look.tall else 1.0))  # a monitor on a cart: the screen's share of the height
    if look.tall:
        out = sf.flat(h, w, sf.GAP)
        out[:top] = shell[:top]
        pole = max(1, min(int(0.04 * ppm), w // 4))
        p0, p1 = w // 2 - pole, w // 2 + pole
        out[top:, p0:p1] = sf.brushed(h, p1 - p0, rng, look.trim, horizontal=False)[top:]
        tray = int(h * 0.62)
        cv2.rectangle(
            out, (int(w * 0.2), tray), (int(w * 0.8), tray + max(3, h // 40)), sf.col(look.trim, 0.8), -1
        )
        base = max(4, int(0.06 * ppm))
        cv2.rectangle(out, (0, h - 2 * base), (w, h - base), sf.col(look.trim, 0.7), -1)
        for x in (base, w // 2, w - base):
            cv2.circle(out, (x, h - base // 2), base // 2, sf.col(sf.GAP, 0.4), -1, cv2.LINE_AA)
    else:
        out = shell
    m = max(3, int(0.02 * ppm))
    if face == "front" and min(top, w) > 4 * m:
        out[m : top - m, m : w - m] = _ui(top - 2 * m, w - 2 * m, rng)
        cv2.circle(out, (w - 2 * m, top - m // 2), max(1, m // 4), (60, 200, 90), -1)  # power light
    elif face == "back":
        for y in range(top // 5, top * 3 // 5, max(3, top // 25)):
            cv2.line(out, (int(w * 0.3), y), (int(w * 0.7), y), sf.col(bezel, 0.4), 1)
    return out


# --- pictures -----------------------------------------------------------------------------


def _landscape(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    sky0 = hsv_color(rng.uniform(190, 225), rng.uniform(0.3, 0.7), rng.uniform(0.7, 0.95)).astype(np.float32)
    sky1 = hsv_color(rng.uniform(20, 50), rng.uniform(0.1, 0.4), 0.95).astype(np.float32)
    t = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    img = (sky0 * (1 - t) + sky1 * t) * np.ones((1, w, 1), np.float32)
    if rng.random() < 0.6:
        cv2.circle(
            img,
            (int(w * rng.uniform(0.1, 0.9)), int(h * rng.uniform(0.1, 0.35))),
            max(2, h // 12),
            (250, 235, 190),
            -1,
            cv2.LINE_AA,
        )
    xs = np.arange(w)
    for k, level in enumerate(sorted(rng.uniform(0.4, 0.85, 3))):  # ridges, nearer ones darker
        ridge = smooth_noise(rng, 1, w, max(4.0, w / rng.uniform(2, 6)))[0]
        ys = (h * (level + 0.12 * (ridge - 0.5))).astype(np.int32)
        land = hsv_color(
            rng.uniform(70, 140) if rng.random() < 0.7 else rng.uniform(20, 45),
            rng.uniform(0.3, 0.7),
            0.75 - 0.17 * k,
        )
        pts = np.vstack([np.column_stack([xs, ys]), [[w - 1, h], [0, h]]]).astype(np.int32)
        cv2.fillPoly(img, [pts], sf.col(land), cv2.LINE_AA)
    return img


def _abstract(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    img = sf.flat(h, w, hsv_color(rng.uniform(0, 360), rng.uniform(0.0, 0.3), rng.uniform(0.7, 0.97)))
    for _ in range(int(rng.integers(4, 10))):
        c = sf.col(hsv_color(rng.uniform(0, 360), rng.uniform(0.4, 0.95), rng.uniform(0.3, 0.95)))
        centre = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        if rng.random() < 0.5:
            axes = (int(rng.uniform(0.05, 0.35) * w), int(rng.uniform(0.05, 0.35) * h))
            cv2.ellipse(img, centre, axes, float(rng.uniform(0, 180)), 0, 360, c, -1, cv2.LINE_AA)
        else:
            end = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            cv2.line(img, centre, end, c, max(1, int(rng.uniform(0.01, 0.06) * min(w, h))), cv2.LINE_AA)
    return img


def _photo(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    """Soft fields of a few natural colours, detail and an out-of-focus subject: a photograph's statistics."""
    hue = rng.uniform(0, 360)
    colours = [
        hsv_color(hue + rng.uniform(-40, 40), rng.uniform(0.1, 0.6), rng.uniform(0.2, 0.95)).astype(float)
        for _ in range(3)
    ]
    a, b = smooth_noise(rng, h, w, max(h, w) / 2), smooth_noise(rng, h, w, max(h, w) / 5)
    img = colours[0] * (1 - a)[..., None] + colours[1] * a[..., None]
    img = img * (1 - 0.5 * b)[..., None] + colours[2] * (0.5 * b)[..., None]
    img *= (0.85 + 0.3 * smooth_noise(rng, h, w, max(h, w) / 25))[..., None]
    subject = hsv_color(rng.uniform(0, 360), rng.uniform(0.3, 0.8), rng.uniform(0.2, 0.8))
    axes = (int(w * rng.uniform(0.1, 0.25)), int(h * rng.uniform(0.15, 0.35)))
    centre = (int(w * rng.uniform(0.3, 0.7)), int(h * rng.uniform(0.4, 0.7)))
    cv2.ellipse(img, centre, axes, 0, 0, 360, sf.col(subject), -1, cv2.LINE_AA)
    return cv2.GaussianBlur(img, (0, 0), max(0.8, min(h, w) / 120))


def _whiteboard(h: int, w: int, rng: np.random.Generator) -> np.ndarray:
    img = sf.plastic(h, w, rng, np.array([240, 242, 240], np.float32))
    for _ in range(int(rng.integers(3, 9))):  # faded marker strokes and boxes, no writing
        ink = sf.col(
            hsv_color(float(rng.choice([0, 120, 230, 0])), rng.uniform(0.0, 0.7), rng.uniform(0.2, 0.6))
        )
        n = int(rng.integers(3, 8))
        pts = np.column_stack([rng.uniform(0.05, 0.95, n) * w, rng.uniform(0.05, 0.9, n) * h]).astype(
            np.int32
        )
        cv2.polylines(img, [pts], rng.random() < 0.3, ink, max(1, min(w, h) // 150), cv2.LINE_AA)
    return img * 0.7 + 0.3 * np.array([240, 242, 240], np.float32)


def _picture(look: Look, face: str, w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    frame = look.base if look.kind != "whiteboard" else np.array([190, 192, 196], np.float32)
    if face != "front":
        return (
            sf.wood(h, w, rng, frame, vertical=face != "top")
            if rng.random() < 0.5
            else sf.paint(h, w, rng, frame)
        )
    ft = max(2, int(min(w, h) * rng.uniform(0.03, 0.08)))
    poster = look.kind == "picture" and rng.random() < 0.35  # an unframed poster with a white margin
    img = sf.flat(h, w, np.array([244, 243, 238]) if poster else frame)
    if not poster:
        img = sf.wood(h, w, rng, frame) if rng.random() < 0.5 else sf.paint(h, w, rng, frame)
        cv2.rectangle(img, (ft, ft), (w - ft, h - ft), sf.col(frame, 1.35), 1)
    inner = ft
    if not poster and look.kind != "whiteboard" and rng.random() < 0.5:  # a mat between frame and print
        img[ft : h - ft, ft : w - ft] = np.array([238, 236, 228], np.float32)
        inner = ft + max(2, int(min(w, h) * 0.06))
    ih, iw = h - 2 * inner, w - 2 * inner
    if ih > 4 and iw > 4:
        art = (
            _whiteboard
            if look.kind == "whiteboard"
            else (_landscape, _abstract, _photo)[int(rng.integers(3))]
        )
        img[inner : h - inner, inner : w - inner] = art(ih, iw, rng)
    if look.kind == "whiteboard":
        cv2.rectangle(img, (0, h - 2 * ft), (w, h), sf.col(frame, 0.85), -1)  # the pen tray
    return img


# --- signs and clocks --------------------------------------------------------------------


def _running_man(
    img: np.ndarray, cx: int, cy: int, s: float, colour: tuple[int, int, int], facing: int
) -> None:
    """The ISO 7010 escape pictogram's figure, in strokes: head, leaning torso, running limbs."""
    t = max(1, int(s * 0.16))

    def p(x: float, y: float) -> tuple[int, int]:
        return int(cx + facing * x * s), int(cy + y * s)

    cv2.circle(img, p(0.18, -0.78), max(1, int(s * 0.14)), colour, -1, cv2.LINE_AA)
    for a, b in (
        ((0.1, -0.55), (-0.08, 0.05)),
        ((0.05, -0.45), (0.42, -0.3)),
        ((0.42, -0.3), (0.55, -0.5)),
        ((0.05, -0.45), (-0.3, -0.25)),
        ((-0.08, 0.05), (0.3, 0.3)),
        ((0.3, 0.3), (0.25, 0.7)),
        ((-0.08, 0.05), (-0.3, 0.4)),
        ((-0.3, 0.4), (-0.6, 0.45)),
    ):
        cv2.line(img, p(*a), p(*b), colour, t, cv2.LINE_AA)


def _sign(look: Look, face: str, w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    housing = np.array([232, 232, 228], np.float32) * rng.uniform(0.85, 1.0)
    img = sf.plastic(h, w, rng, housing)
    if face != "front":
        return img * (0.8 if face == "back" else 1.0)
    m = max(2, int(min(w, h) * 0.06))
    iso = rng.random() < 0.75  # green ISO panel with the figure; else the US style, red letters on white
    panel = (
        hsv_color(rng.uniform(128, 150), rng.uniform(0.75, 0.95), rng.uniform(0.5, 0.75)) if iso else housing
    )
    ink = (245, 248, 240) if iso else sf.col(hsv_color(rng.uniform(-5, 5), 0.9, 0.8))
    cv2.rectangle(img, (m, m), (w - m, h - m), sf.col(panel), -1)
    facing = 1 if rng.random() < 0.5 else -1
    text_x0, fig = m * 2, 0
    if iso:
        fig = min(h - 2 * m, (w - 2 * m) // 3)
        fx = m + fig // 2 + m if facing > 0 else w - m - fig // 2 - m
        _running_man(img, fx, h // 2, fig * 0.42, ink, facing)
        text_x0 = m + fig + m if facing > 0 else m * 2
    span = (w - 2 * m - (fig + m if fig else 0)) * 0.85
    font = cv2.FONT_HERSHEY_DUPLEX
    (tw, th), _ = cv2.getTextSize("EXIT", font, 1.0, 2)
    scale = max(0.2, min(span / tw, (h - 2 * m) * 0.5 / th))
    thick = max(1, round(scale * 2))
    (tw, th), _ = cv2.getTextSize("EXIT", font, scale, thick)
    tx = int(text_x0 + (span / 0.85 - tw) / 2)
    img = img.clip(0, 255).astype(np.uint8)  # putText draws on 8-bit images only
    cv2.putText(img, "EXIT", (tx, (h + th) // 2), font, scale, ink, thick, cv2.LINE_AA)
    return img


def _clock(look: Look, face: str, w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    if face != "front":
        return _housing(look, face, w, h, rng)
    img = sf.flat(h, w, hsv_color(rng.uniform(0, 360), rng.uniform(0.0, 0.12), rng.uniform(0.78, 0.92)))
    c, r = (w // 2, h // 2), min(w, h) // 2 - 1
    cv2.circle(img, c, r, sf.col(look.base), -1, cv2.LINE_AA)  # the rim
    dial = max(2, r - max(2, r // 9))
    cv2.circle(img, c, dial, sf.col(np.array([245, 244, 236]) * rng.uniform(0.9, 1.0)), -1, cv2.LINE_AA)
    for k in range(60):
        a = k * math.pi / 30
        inner = dial * (0.8 if k % 5 == 0 else 0.9)
        p0 = (int(c[0] + inner * math.sin(a)), int(c[1] - inner * math.cos(a)))
        p1 = (int(c[0] + dial * 0.96 * math.sin(a)), int(c[1] - dial * 0.96 * math.cos(a)))
        cv2.line(img, p0, p1, (25, 25, 25), max(1, dial // (20 if k % 5 == 0 else 60)), cv2.LINE_AA)
    hour, minute = rng.uniform(0, 12), rng.uniform(0, 60)
    for angle, length, thick, colour in (
        (hour / 12 * 2 * math.pi, 0.5, dial // 10, (20, 20, 20)),
        (minute / 60 * 2 * math.pi, 0.78, dial // 16, (20, 20, 20)),
        (rng.uniform(0, 2 * math.pi), 0.85, dial // 40, (200, 30, 30)),
    ):
        tip = (int(c[0] + dial * length * math.sin(angle)), int(c[1] - dial * length * math.cos(angle)))
        cv2.line(img, c, tip, colour, max(1, thick), cv2.LINE_AA)
    cv2.circle(img, c, max(1, dial // 18), (20, 20, 20), -1, cv2.LINE_AA)
    return img


PAINTERS: dict[str, Callable[..., np.ndarray]] = {
    "screen": _screen,
    "picture": _picture,
    "sign": _sign,
    "clock": _clock,
}
