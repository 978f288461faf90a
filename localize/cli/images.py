"""The image files that ``lwb localize`` and ``lwb calibrate-camera`` read: a leaf both import."""

from __future__ import annotations

from pathlib import Path

from workbench.core.errors import InputError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


def image_files(paths: list[Path]) -> list[tuple[Path, str]]:
    """``(path, name)`` of every image in ``paths`` (files, and folders searched through): a name is the
    path relative to its folder, or a file's own name."""
    out = []
    for p in paths:
        if p.is_dir():
            out.extend((f, f.relative_to(p).as_posix()) for f in sorted(p.rglob("*"))
                       if f.suffix.lower() in IMAGE_SUFFIXES)
        elif p.is_file():
            out.append((p, p.name))
        elif p.exists():  # a FIFO or a device: say so, never open it
            from workbench.core.images import check_regular_file  # numpy: not on `lwb --help`'s path

            check_regular_file(p)
        else:
            raise InputError("file not found", file=p, show_value=False)
    if not out:
        raise InputError(f"no images ({', '.join(IMAGE_SUFFIXES)}) found", file=", ".join(map(str, paths)),
                         show_value=False)
    return out
