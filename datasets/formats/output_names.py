"""The output file names every writer uses: flat ``images/<split>/<file>`` names, collisions renamed and
recorded."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import PurePosixPath
from typing import Any

from workbench.core.errors import InputError
from workbench.core.io_utils import escapes_lexically

from ..layout import IMAGE_DIRS, SPLIT_ALIASES


@dataclass(frozen=True)
class OutputPlan:
    """Each image's file name inside a writer's (flat) image folder, and the images renamed for it.

    ``renamed`` holds one ``{"image", "split", "name"}`` entry per image whose name is not its
    source file name, in the images' order.
    """

    names: list[str]
    renamed: list[dict[str, Any]]

    def summary(self, limit: int = 3) -> str:
        shown = ", ".join(f"{r['image']} -> {r['name']}" for r in self.renamed[:limit])
        more = f", ... ({len(self.renamed) - limit} more)" if len(self.renamed) > limit else ""
        return f"{shown}{more}"


def _stem(name: str) -> str:
    return name.rsplit(".", 1)[0] if "." in name else name


def _key(name: str) -> str:
    """What two output names must not share: the stem (x.jpg, x.png -> x.txt), case folded (macOS and
    Windows file systems are case-insensitive)."""
    return _stem(name).casefold()


def output_plan(images: Any, *, per_split: bool = True) -> OutputPlan:
    """Flat output names: ``images/<split>/<file>``, as Ultralytics, COCO and VOC tools expect.

    Every image keeps its own file name, without the folders above it (Roboflow's
    ``valid/images/x.jpg`` becomes ``x.jpg`` in ``images/val/``: Ultralytics finds a label by
    replacing the last ``/images/`` of the path with ``/labels/``, so a nested ``images/`` breaks it).
    Names must be unique by stem (``x.jpg`` and ``x.png`` would share ``x.txt``/``x.xml``) within a
    split (``per_split``, YOLO and COCO) or within the whole set (VOC: one ``JPEGImages/``). Where
    they clash, each clashing image takes the folders it came from as a prefix (``cam1/001.jpg`` ->
    ``cam1_001.jpg``; the image-folder names and, per split, the split's own folder left out), and
    a name still taken gets ``_2``, ``_3``... in the order of the source paths: deterministic, and
    listed in ``renamed``. A source path that leaves the dataset (``../x.jpg``) is refused, as
    validation refuses it.
    """
    images = list(images)
    for im in images:
        if escapes_lexically(im.path):
            raise InputError("path would escape the output folder", file=im.source or im.path, field="path",
                             value=im.path)
    names = [PurePosixPath(im.path).name for im in images]
    groups: dict[tuple[Any, str], list[int]] = {}
    for k, (im, name) in enumerate(zip(images, names)):
        groups.setdefault((im.split if per_split else None, _key(name)), []).append(k)
    taken = {(scope, stem) for (scope, stem), ks in groups.items() if len(ks) == 1}
    clashing = sorted((k for ks in groups.values() if len(ks) > 1 for k in ks), key=lambda k: images[k].path)
    for k in clashing:
        im, scope = images[k], images[k].split if per_split else None
        skip = {d.lower() for d in IMAGE_DIRS}
        if per_split and im.split is not None:
            skip |= {im.split.lower(), *(a for a, c in SPLIT_ALIASES.items() if c == im.split)}
        folders = [part for part in PurePosixPath(im.path).parts[:-1] if part.lower() not in skip]
        candidate = "_".join([*folders, names[k]])
        stem, suffix = _stem(candidate), candidate[len(_stem(candidate)):]
        n = 1
        while (scope, _key(f"{stem}_{n}{suffix}" if n > 1 else candidate)) in taken:
            n += 1
        final = f"{stem}_{n}{suffix}" if n > 1 else candidate
        taken.add((scope, _key(final)))
        names[k] = final
    renamed = [{"image": im.path, "split": im.split, "name": name}
               for im, name in zip(images, names) if name != PurePosixPath(im.path).name]
    return OutputPlan(names, renamed)


def output_names(images: Any, *, per_split: bool = True) -> list[str]:
    """Each image's file name inside a writer's image folder (see :func:`output_plan`)."""
    return output_plan(images, per_split=per_split).names
