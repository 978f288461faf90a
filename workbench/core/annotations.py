"""The one annotation model every stage shares: objects, image annotations and datasets.

Boxes are always :class:`workbench.core.boxes.Box` (absolute pixel xyxy, continuous 0-based); readers and
writers in :mod:`workbench.datasets` convert at the boundary. Class order is explicit: a dataset's
``classes`` tuple is the order of class ids, and nothing reorders it silently.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath
from types import MappingProxyType
from typing import Any

from workbench.core.boxes import Box


def _freeze(mapping: Mapping[str, Any] | None) -> Mapping[str, Any]:
    return MappingProxyType(dict(mapping or {}))


@dataclass(frozen=True)
class ObjectAnnotation:
    """One labelled object in one image.

    ``difficult`` is VOC's flag (and COCO's ``iscrowd``: an object to ignore in evaluation),
    ``truncated`` means the object continues past the image border, ``occluded`` that something
    hides part of it. ``attributes`` holds anything else a format carries (VOC ``pose``, COCO ids,
    synthetic ground truth such as range) as JSON-compatible values.
    """

    class_name: str
    box: Box
    difficult: bool = False
    truncated: bool = False
    occluded: bool = False
    attributes: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.class_name, str) or not self.class_name:
            raise ValueError(f"class_name must be a non-empty string. Got {self.class_name!r} instead.")
        object.__setattr__(self, "attributes", _freeze(self.attributes))

    def with_box(self, box: Box) -> ObjectAnnotation:
        return replace(self, box=box)


@dataclass(frozen=True)
class ImageAnnotation:
    """The annotation of one image.

    ``path`` is the image path relative to the dataset root, in POSIX form; ``source`` is the
    annotation file it was read from (for messages), ``split`` the split it belongs to, if any.
    ``channels`` is None when unknown (not yet read from the image).
    """

    path: str
    width: int
    height: int
    objects: tuple[ObjectAnnotation, ...] = ()
    channels: int | None = 3
    split: str | None = None
    source: str | None = None
    attributes: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", PurePosixPath(self.path).as_posix())
        object.__setattr__(self, "objects", tuple(self.objects))
        object.__setattr__(self, "attributes", _freeze(self.attributes))

    @property
    def stem(self) -> str:
        return PurePosixPath(self.path).stem

    def with_objects(self, objects: Iterable[ObjectAnnotation]) -> ImageAnnotation:
        return replace(self, objects=tuple(objects))


@dataclass(frozen=True)
class Dataset:
    """A set of annotated images under ``root`` with classes in a fixed, explicit order."""

    root: Path
    images: tuple[ImageAnnotation, ...]
    classes: tuple[str, ...]
    format: str = "internal"
    info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))
        object.__setattr__(self, "images", tuple(self.images))
        object.__setattr__(self, "classes", tuple(self.classes))
        object.__setattr__(self, "info", _freeze(self.info))
        if len(set(self.classes)) != len(self.classes):
            dupes = sorted({c for c in self.classes if self.classes.count(c) > 1})
            raise ValueError(f"classes must be unique. Got duplicates {dupes} instead.")

    def __len__(self) -> int:
        return len(self.images)

    def __iter__(self) -> Iterator[ImageAnnotation]:
        return iter(self.images)

    @property
    def num_objects(self) -> int:
        return sum(len(im.objects) for im in self.images)

    @property
    def splits(self) -> tuple[str, ...]:
        """Split names in order of first appearance (empty if no image has a split)."""
        return tuple(dict.fromkeys(im.split for im in self.images if im.split is not None))

    def class_id(self, name: str) -> int:
        try:
            return self.classes.index(name)
        except ValueError:
            raise KeyError(f"class {name!r} is not in the class list {list(self.classes)}") from None

    def image_path(self, image: ImageAnnotation) -> Path:
        return self.root / image.path

    def subset(self, split: str) -> Dataset:
        return replace(self, images=tuple(im for im in self.images if im.split == split))

    def with_images(self, images: Iterable[ImageAnnotation]) -> Dataset:
        return replace(self, images=tuple(images))
