"""The user's photos as textures: a landmark's faces (``appearance:`` in the site file), walls and floors.

A landmark's front photo is resized onto its front face; a face without a photo of its own is
derived from the front photo's colours (the photo's border strip on that side, blurred and
stretched, with grain), so that a user who photographed only the front still gets a box whose
sides look like the object's. Background photos (``lwb synth --backgrounds DIR``) tile walls and
floors, mirrored so that the seams do not show.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import cv2
import numpy as np

from workbench.core.appearance import Appearance
from workbench.core.detection.letterbox import read_rgb
from workbench.core.errors import InputError
from workbench.core.images import check_is_image, check_regular_file

from .texels import LANDMARK_PX_PER_M, add_grain, face_sizes, texture_rng, texture_size

MAX_BACKGROUNDS = 64  # photos read from a backgrounds folder (by name); more only costs memory
MAX_BACKGROUND_SIDE = 1024  # texels: a wall is drawn at ROOM_PX_PER_M, finer detail is never seen


def _fit(img: np.ndarray, w: int, h: int) -> np.ndarray:
    shrink = w * h < img.shape[0] * img.shape[1]
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def _strip_face(
    profile: np.ndarray, w: int, h: int, along_rows: bool, seed: tuple[object, ...]
) -> np.ndarray:
    """A face from a colour profile: ``(h, 3)`` repeated across (``along_rows``) or ``(w, 3)`` down."""
    if along_rows:
        img = np.repeat(_fit(profile[:, None, :], 1, h), w, axis=1)
    else:
        img = np.repeat(_fit(profile[None, :, :], w, 1), h, axis=0)
    return add_grain(img, texture_rng("photo-face", *seed), amount=3.0, mottle=0.1)


def photo_textures(
    appearance: Appearance, width: float, depth: float, height: float
) -> dict[str, np.ndarray]:
    """Six face textures (RGB ``uint8``, keys :data:`texels.FACES`) from a landmark's photos.

    Each photo is resized to its face's texel size (:func:`texels.texture_size` at
    :data:`texels.LANDMARK_PX_PER_M`). Missing sides come from the front photo's border strip on
    that side, blended with its median colour; a missing top from its top strip; a missing back
    is a darker copy of the sides' colours; the bottom is dark.
    """
    sizes = face_sizes(width, depth, height)
    px = {face: texture_size(*m, LANDMARK_PX_PER_M) for face, m in sizes.items()}
    photos = {face: read_rgb(str(path)) for face, path in appearance.photos().items()}
    front = photos["front"]
    out = {face: _fit(img, *px[face]) for face, img in photos.items()}
    median = np.median(front.reshape(-1, 3), axis=0).astype(np.float32)
    small = cv2.GaussianBlur(_fit(front, 64, 64).astype(np.float32), (0, 0), 3)
    k = 6  # columns (of 64) the border strips span
    strips = {
        "left": small[:, :k].mean(1),
        "right": small[:, -k:].mean(1),
        "top": small[:k].mean(0),
    }
    key = (str(appearance.front), width, depth, height)
    for face in ("left", "right", "top"):
        if face not in out:
            profile = (0.65 * strips[face] + 0.35 * median).clip(0, 255).astype(np.uint8)
            out[face] = _strip_face(profile, *px[face], face != "top", (*key, face))
    if "back" not in out:
        sides = (0.5 * (strips["left"] + strips["right"]) * 0.7).clip(0, 255).astype(np.uint8)
        out["back"] = _strip_face(sides, *px["back"], True, (*key, "back"))
    w, h = px["bottom"]
    out["bottom"] = np.broadcast_to((median * 0.35).astype(np.uint8), (h, w, 3)).copy()
    return out


def recolour(textures: dict[str, np.ndarray], seed: int) -> dict[str, np.ndarray]:
    """A look-alike of photo textures: hue turned by 60-300 degrees, saturation and brightness changed."""
    rng = np.random.default_rng(seed)
    turn = int(rng.uniform(30, 150))  # OpenCV hue units: half degrees
    sat, val = rng.uniform(0.8, 1.6), float(rng.choice([rng.uniform(0.55, 0.8), rng.uniform(1.15, 1.35)]))
    out = {}
    for face, img in textures.items():
        hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV).astype(np.float32)
        hsv[..., 0] = (hsv[..., 0] + turn) % 180
        hsv[..., 1] = (hsv[..., 1] * sat + 25).clip(0, 255)  # grey objects get a colour, too
        hsv[..., 2] = (hsv[..., 2] * val).clip(0, 255)
        out[face] = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)
    return out


# --- backgrounds -------------------------------------------------------------------------------


def _image_entries(folder: Path) -> tuple[list[Path], list[str]]:
    """Regular image files in ``folder`` by name (links followed only to real images), and the rest."""
    images, others = [], []
    for entry in sorted(folder.iterdir(), key=lambda p: p.name):
        try:
            mode = os.stat(entry).st_mode  # a broken link raises here
        except OSError:
            others.append(entry.name)
            continue
        if not stat.S_ISREG(mode):
            if not stat.S_ISDIR(mode):
                others.append(entry.name)
            continue
        try:
            check_is_image(check_regular_file(entry))
        except InputError:
            others.append(entry.name)
            continue
        images.append(entry)
    return images, others


def load_backgrounds(folder: str | os.PathLike[str]) -> tuple[np.ndarray, ...]:
    """The background photos in ``folder`` (RGB ``uint8``, sorted by name, at most :data:`MAX_BACKGROUNDS`).

    Every regular image file (by content) is read, symlinks only when they lead to one; files that
    are no images are skipped, unless nothing is left, which raises :class:`InputError` listing
    them. Photos longer than :data:`MAX_BACKGROUND_SIDE` texels are shrunk.
    """
    path = Path(folder)
    if not path.is_dir():
        what = "does not exist" if not path.exists() else "is not a folder"
        raise InputError(f"backgrounds folder {what}", file=path, field="--backgrounds", show_value=False)
    images, others = _image_entries(path)
    if not images:
        listed = ", ".join(others[:5]) + (f" and {len(others) - 5} more" if len(others) > 5 else "")
        found = f"found {listed}, none an image by its content" if others else "it is empty"
        raise InputError(
            f"no image files in the backgrounds folder ({found})",
            file=path,
            field="--backgrounds",
            show_value=False,
        )
    out = []
    for image in images[:MAX_BACKGROUNDS]:
        rgb = read_rgb(str(image))
        scale = MAX_BACKGROUND_SIDE / max(rgb.shape[:2])
        if scale < 1:
            size = (max(1, round(rgb.shape[1] * scale)), max(1, round(rgb.shape[0] * scale)))
            rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
        out.append(np.ascontiguousarray(rgb))
    return tuple(out)


def background_texture(
    photos: tuple[np.ndarray, ...] | list[np.ndarray],
    width_m: float,
    height_m: float,
    px_per_m: float,
    seed: int,
    kind: str,
) -> np.ndarray:
    """A wall or floor texture (``kind`` 'wall' or 'floor') covering ``width_m x height_m`` from a photo.

    The seed picks the photo and the crop. A wall photo spans the wall's height; a floor photo
    spans 3 m. Tiles alternate with their mirror images, so that no seam shows a jump.
    """
    if kind not in ("wall", "floor"):
        raise ValueError(f"kind must be 'wall' or 'floor', not {kind!r}")
    if not photos:
        raise ValueError("no background photos")
    rng = texture_rng("background", kind, seed)
    photo = photos[int(rng.integers(len(photos)))]
    w, h = max(8, round(width_m * px_per_m)), max(8, round(height_m * px_per_m))
    span = h if kind == "wall" else max(8, round(3.0 * px_per_m))
    ph, pw = photo.shape[:2]
    scale = span / (ph if kind == "wall" else max(ph, pw))
    tile = _fit(photo, max(2, round(pw * scale)), max(2, round(ph * scale)))
    tile = np.concatenate([tile, tile[:, ::-1]], axis=1)
    tile = np.concatenate([tile, tile[::-1]], axis=0)
    th, tw = tile.shape[:2]
    x0, y0 = int(rng.integers(tw)), 0 if kind == "wall" else int(rng.integers(th))
    reps = (-(-(h + y0) // th), -(-(w + x0) // tw), 1)
    return np.ascontiguousarray(np.tile(tile, reps)[y0 : y0 + h, x0 : x0 + w])
