"""The one detections type: what every detector returns and every consumer takes.

A detector's output is naturally columnar (NMS, merging, mAP and the writers work on arrays), while
ranging takes one box at a time with its class name. :class:`Detections` is the arrays; iterating it
gives one :class:`DetectedBox` per row, so ``range_boxes(detector.predict(image), ...)`` needs no
adapter, and per-box input (a detections JSON, ground-truth objects, a test's hand-made boxes) is
gathered back into arrays by :meth:`Detections.from_boxes`.

Class names travel with the boxes when the producer knows them (the detectors name their
detections with the model's classes); ``class_ids`` then index that class list, ``-1`` where a
producer gave a name only.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from workbench.core.annotations import ObjectAnnotation
from workbench.core.boxes import Box

NO_CLASS_ID = -1  # a detection known by its class name only (a detections JSON without class_id)


@dataclass(frozen=True)
class DetectedBox:
    """One row of :class:`Detections`: one box of one class in one image (what ranging takes)."""

    class_name: str
    box: Box
    score: float = 1.0
    class_id: int | None = None


@dataclass(frozen=True)
class Detections:
    """The detections of one image: ``boxes`` ``(N, 4)`` xyxy, ``scores`` ``(N,)``, ``class_ids`` ``(N,)``.

    Boxes are in the pixels of whatever image they refer to (letterbox or original), sorted by score
    when a detector made them. ``class_names`` (``N`` names, or None when only the ids are known)
    names each box; iterating yields :class:`DetectedBox` rows and needs them.
    """

    boxes: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4)))
    scores: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0,)))
    class_ids: NDArray[np.int64] = field(default_factory=lambda: np.zeros((0,), dtype=np.int64))
    class_names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "boxes", np.asarray(self.boxes, dtype=np.float64).reshape(-1, 4))
        object.__setattr__(self, "scores", np.asarray(self.scores, dtype=np.float64).reshape(-1))
        object.__setattr__(self, "class_ids", np.asarray(self.class_ids, dtype=np.int64).reshape(-1))
        if not len(self.boxes) == len(self.scores) == len(self.class_ids):
            raise ValueError(
                "boxes, scores and class_ids must have the same length. Got "
                f"{len(self.boxes)}, {len(self.scores)} and {len(self.class_ids)} instead."
            )
        if self.class_names is not None:
            # str(): numpy strings would print as np.str_('...') in the messages that name a class
            object.__setattr__(self, "class_names", tuple(str(n) for n in self.class_names))
            if len(self.class_names) != len(self.scores):
                raise ValueError(
                    f"class_names must name each of the {len(self.scores)} boxes. "
                    f"Got {len(self.class_names)} names instead."
                )

    def __len__(self) -> int:
        return len(self.scores)

    def __iter__(self) -> Iterator[DetectedBox]:
        names = self.class_names
        if names is None and len(self):
            raise ValueError("these detections carry class ids only; name them first with .named(classes)")
        for i, name in enumerate(names or ()):
            cid = int(self.class_ids[i])
            box, score = Box.from_array(self.boxes[i]), float(self.scores[i])
            yield DetectedBox(name, box, score, None if cid == NO_CLASS_ID else cid)

    @classmethod
    def from_boxes(cls, items: Iterable[DetectedBox]) -> Detections:
        """Per-box rows (anything with ``class_name``, ``box``, ``score`` and ``class_id``) as arrays."""
        items = list(items)
        return cls(
            [d.box.to_array() for d in items],
            [d.score for d in items],
            [NO_CLASS_ID if d.class_id is None else d.class_id for d in items],
            tuple(d.class_name for d in items),
        )

    @classmethod
    def from_truth(
        cls, objects: Iterable[ObjectAnnotation], classes: Sequence[str] | None = None
    ) -> Detections:
        """Ground-truth objects (``class_name``, ``box``) as detections of score 1: the oracle case.

        ``classes`` gives the ids (their position in it); without it the ids are unknown.
        """
        lookup = {c: i for i, c in enumerate(classes or ())}
        return cls.from_boxes(
            DetectedBox(o.class_name, o.box, 1.0, lookup.get(o.class_name)) for o in objects
        )

    def take(self, index: ArrayLike) -> Detections:
        """The detections at ``index`` (integer positions or a boolean mask), names kept."""
        idx = np.asarray(index)
        if idx.dtype == bool:
            idx = np.nonzero(idx)[0]
        idx = idx.astype(np.int64).reshape(-1)
        names = None if self.class_names is None else tuple(self.class_names[i] for i in idx)
        return Detections(self.boxes[idx], self.scores[idx], self.class_ids[idx], names)

    def above(self, conf: float | ArrayLike) -> Detections:
        """The detections scoring at least ``conf``: one score, or one per class ``(C,)`` by class id."""
        conf = np.asarray(conf, dtype=np.float64)
        return self.take(self.scores >= (conf[self.class_ids] if conf.ndim else conf))

    def named(self, classes: Sequence[str]) -> Detections:
        """The same detections with each box named by ``classes[class_id]`` (the ids index ``classes``)."""
        bad = self.class_ids[(self.class_ids < 0) | (self.class_ids >= len(classes))]
        if bad.size:  # a negative id would silently take a name from the end of the list
            raise ValueError(
                f"class_ids must index the {len(classes)} classes. Got {sorted(set(bad.tolist()))} instead."
            )
        return replace(self, class_names=tuple(classes[int(c)] for c in self.class_ids))
