"""What :func:`~.validate.validate` checks and how: its settings."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from workbench.core.config import require, suggest
from workbench.core.errors import ConfigError

__all__ = ["ValidateSettings"]


@dataclass(frozen=True)
class ValidateSettings:
    """How strict :func:`validate` is.

    Parameters
    ----------
    unique_classes : bool or tuple of str, default=False
        True when every class is a unique site landmark (at most one per image), or the names of the
        unique ones; a repeat is a fatal ``unique_class_repeated`` finding. False, since an ordinary
        dataset may show several objects of a class in one image.
    decode_images : bool, default=False
        Decode every image in full, on ``workers`` threads: slow, but it also finds corrupt data in
        complete files and truncated PNGs. False reads headers only, and the last 4 KB of each JPEG
        (see the module docstring). benchmarks/import_speed.py (``--decode``) times both against
        its goal.
    duplicate_iou : float, default=0.95
        Two boxes of one class with at least this IoU are duplicates (``box_duplicate``; ``--fix``
        drops the later one). 0.95 takes (nearly) identical boxes only, not two objects that overlap.
    min_box_size : float, default=2.0
        Boxes narrower or lower than this (px) are tiny (``box_tiny``; ``--fix`` drops them).
    workers : int, default=0
        Threads for full decoding (``decode_images``); 0 = one per CPU, at most 8.
    follow_symlinks : bool, default=True
        An image that is a link leading outside the dataset is read when it is an image by its content
        (``image_symlink``, info); False refuses it (``field_invalid``), as before links were followed.
    """

    unique_classes: bool | tuple[str, ...] = False
    decode_images: bool = False
    duplicate_iou: float = 0.95
    min_box_size: float = 2.0
    workers: int = 0
    follow_symlinks: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.unique_classes, bool):
            object.__setattr__(self, "unique_classes", tuple(self.unique_classes))
        require(0.0 < self.duplicate_iou <= 1.0, "duplicate_iou", "be in (0, 1]", self.duplicate_iou)
        require(self.min_box_size >= 0.0, "min_box_size", "be >= 0", self.min_box_size)
        require(self.workers >= 0, "workers", "be >= 0", self.workers)

    def unique_set(self, classes: Sequence[str]) -> frozenset[str]:
        if self.unique_classes is True:
            return frozenset(classes)
        if self.unique_classes is False:
            return frozenset()
        for name in self.unique_classes:
            if name not in classes:
                raise ConfigError(
                    f"unique_classes names a class that is not in the class list.{suggest(name, classes)}",
                    field="unique_classes",
                    value=name,
                )
        return frozenset(self.unique_classes)
