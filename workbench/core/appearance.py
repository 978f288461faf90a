"""A landmark's own look: photos of its faces, given in the site file under ``appearance:``.

A user who measured a room with a tape measure photographs each landmark's front (and, if they
like, its sides, back and top); the renderer maps the photos onto the box, deriving the faces
left out from the front photo's colours (``datasets/synth/photos.py``)::

    landmarks:
      - class: fridge
        ...
        appearance:
          front: photos/fridge-front.jpg     # relative to the site file's folder
          left: photos/fridge-side.jpg       # optional: back, left, right, top
    # appearance: photos/fridge-front.jpg    # a string is the front photo alone

Paths are stored absolute, so a copy of the site file written elsewhere (``lwb synth`` writes one
beside its images) still finds the photos.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from workbench.core.config import check_keys
from workbench.core.errors import InputError
from workbench.core.images import check_image_size, check_is_image, check_regular_file, header_size

APPEARANCE_FACES = ("front", "back", "left", "right", "top")


@dataclass(frozen=True)
class Appearance:
    """Photos of a landmark's faces (absolute paths); the front is required, the others optional.

    Parameters
    ----------
    front
        The photo of the face the landmark turns to the room (see the site module's frames).
    back, left, right, top
        Photos of the other faces; a face without one is derived from the front photo's colours.
        ``left`` is the face on the viewer's left when looking at the front.
    """

    front: Path
    back: Path | None = None
    left: Path | None = None
    right: Path | None = None
    top: Path | None = None

    def photos(self) -> dict[str, Path]:
        """The faces that have a photo, in :data:`APPEARANCE_FACES` order."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


def _photo_path(raw: Any, base_dir: Path, file: str | None, field: str) -> Path:
    if not isinstance(raw, str | os.PathLike) or not str(raw).strip():
        raise InputError("must be the path of an image file", file=file, field=field, value=raw)
    path = Path(os.path.abspath(Path(base_dir) / Path(raw).expanduser()))
    try:
        check_regular_file(path, what="photo")
        check_is_image(path)
        check_image_size(path, *header_size(path))  # a decompression bomb is refused here, named by field
    except InputError as exc:  # re-raised naming the site file and the field, with the path tried
        raise InputError(f"{exc.reason} ({path})", file=file, field=field, value=raw) from None
    return path


def parse_appearance(data: Any, *, base_dir: str | Path, file: str | Path | None, field: str) -> Appearance:
    """An :class:`Appearance` from a site file's ``appearance:`` value.

    ``data`` is a mapping of face names to image paths, or one path (the front photo). Relative
    paths are taken from ``base_dir`` (the site file's folder). Raises :class:`InputError` naming
    ``file``, the field (``landmarks[3].appearance.front``) and the value for an unknown face, a
    missing front, a path that is no regular file or no image by its content.
    """
    file = None if file is None else str(file)
    if isinstance(data, str | os.PathLike):
        data = {"front": data}
    if not isinstance(data, Mapping):
        raise InputError(
            "must be a mapping of faces (front, back, left, right, top) to image paths, or the front "
            "photo's path",
            file=file,
            field=field,
            value=data,
        )
    try:
        check_keys(data, APPEARANCE_FACES, what="appearance", file=file)
    except InputError as exc:  # check_keys names the key alone; the user needs the landmark too
        raise InputError(exc.reason, file=file, field=f"{field}.{exc.field}", show_value=False) from None
    if data.get("front") is None:
        raise InputError(
            "needs a front photo (the other faces are optional)",
            file=file,
            field=f"{field}.front",
            show_value=False,
        )
    photos = {
        face: _photo_path(data[face], Path(base_dir), file, f"{field}.{face}")
        for face in APPEARANCE_FACES
        if data.get(face) is not None
    }
    return Appearance(**photos)


def appearance_to_mapping(appearance: Appearance) -> dict[str, str]:
    """The file form of ``appearance``: absolute paths, so a copy of the site file resolves anywhere."""
    return {face: str(path) for face, path in appearance.photos().items()}
