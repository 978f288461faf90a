"""Box-aware augmentation: an albumentations pipeline that keeps every box valid.

:class:`Augmenter` wraps one albumentations pipeline with the workbench's box handling, so that the
offline command (``lwb augment``), the preview (``lwb preview``) and the training loader all take the
same object.

Box convention
--------------
albumentations' ``pascal_voc`` format is absolute ``x_min, y_min, x_max, y_max`` in the same
continuous, 0-based convention as :mod:`workbench.core.boxes` (it normalises by dividing by the image
width and height, and a flip maps ``x`` to ``width - x``), so boxes pass in and out without
conversion. ``tests/test_augment.py`` checks this against the pixels for flips, scaling, translation
and 90-degree rotation.

Seeding
-------
``Compose(seed=...)`` gives every transform a generator seeded with the *same* seed, so two flips
with ``p=0.5`` always fire together. :meth:`Augmenter.apply` instead gives each node of the pipeline
(in pre-order) its own stream spawned from ``np.random.SeedSequence(seed)``: the same seed gives
byte-identical output, transforms are independent, and switching off a flip for a no-flip image
leaves the parameters of every other transform unchanged.

Ranging and box heights
-----------------------
Distance comes from box height in pixels (``D = H_real * f_px / h_px``). ``light``, ``medium`` and
``heavy`` rescale (affine scale jitter, rotation, crops) and therefore change box heights; use
``photometric`` (or ``none``) for data that calibrates ranging. :attr:`Augmenter.preserves_box_heights`
and :meth:`Augmenter.describe` say which kind a pipeline is.
"""

from __future__ import annotations

import copy
import hashlib
import json
import random
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

from workbench.core.annotations import ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.config import suggest
from workbench.core.errors import ConfigError, InputError
from workbench.core.io_utils import json_safe

from .pipelines import TransformSpec, _is_compose, _nodes, _resolve

# Transforms that mirror the image left-right (alone or in some of their outcomes); they are switched
# off for an image that holds a class whose meaning depends on side (a left-arrow sign).
MIRROR_TRANSFORMS: frozenset[str] = frozenset({"HorizontalFlip", "Transpose", "D4", "SquareSymmetry"})
# Geometric transforms that never change a box's height in pixels.
_HEIGHT_PRESERVING: frozenset[str] = frozenset({"HorizontalFlip", "VerticalFlip", "NoOp"})
_BORDER_EPS = 1e-6
_ARRAY_LIMIT = 64  # arrays in recorded params larger than this are summarised by shape and dtype


def derive_seed(seed: int, *keys: int) -> int:
    """A 63-bit seed for item ``keys`` of a run seeded with ``seed`` (independent of processing order)."""
    return int(np.random.SeedSequence([seed, *keys]).generate_state(1, dtype=np.uint64)[0] >> 1)


def _jsonable(value: Any) -> Any:
    """Recorded transform parameters as plain JSON (large arrays summarised, non-finite as strings)."""
    return json_safe(value, nonfinite="text", max_array=_ARRAY_LIMIT,
                     other=lambda v: getattr(v, "value", None) if hasattr(v, "value") else repr(v))


def _border_sides(boxes: np.ndarray, width: float, height: float) -> np.ndarray:
    """How many sides of each box lie on the image border."""
    b = boxes.reshape(-1, 4)
    return (
        (b[:, 0] <= _BORDER_EPS).astype(int) + (b[:, 1] <= _BORDER_EPS)
        + (b[:, 2] >= width - _BORDER_EPS) + (b[:, 3] >= height - _BORDER_EPS)
    )


class Augmenter:
    """One box-aware albumentations pipeline, seeded per call, safe for DataLoader workers.

    Parameters
    ----------
    transform : a preset name (:data:`PRESETS`), an albumentations ``Compose`` (or a list of
        transforms), or the path of a ``.yaml``/``.json`` pipeline written by ``A.save`` or of a ``.py``
        file defining ``build() -> A.Compose``. Box settings of a given pipeline are replaced by ours.
    classes : class names in id order (needed to match ``no_flip_classes`` to class ids).
    no_flip_classes : classes whose meaning depends on side; an image holding any of them is never
        mirrored (:data:`MIRROR_TRANSFORMS` are switched off for it, everything else is unchanged).
    min_visibility : a box keeps at least this fraction of its area, or it is removed.
    min_area : a box keeps at least this many square pixels, or it is removed.
    fill : border grey level for the presets' affine transforms.
    """

    def __init__(
        self,
        transform: TransformSpec = "light",
        *,
        classes: Sequence[str] = (),
        no_flip_classes: Sequence[str] = (),
        min_visibility: float = 0.3,
        min_area: float = 0.0,
        fill: int = 114,
    ) -> None:
        import albumentations as A

        if not (isinstance(min_visibility, int | float) and 0.0 <= min_visibility <= 1.0):
            raise ConfigError("min_visibility must be in [0, 1]", field="min_visibility",
                              value=min_visibility)
        if not (isinstance(min_area, int | float) and min_area >= 0):
            raise ConfigError("min_area must be >= 0", field="min_area", value=min_area)
        self.classes = tuple(str(c) for c in classes)
        self.no_flip_classes = tuple(str(c) for c in no_flip_classes)
        if self.no_flip_classes and not self.classes:
            raise ConfigError("no_flip_classes needs classes (the class names in id order)",
                              field="classes", value=())
        for name in self.no_flip_classes:
            if name not in self.classes:
                raise ConfigError(f"no-flip class is not in the class list.{suggest(name, self.classes)}",
                                  field="no_flip_classes", value=name)
        self.min_visibility = float(min_visibility)
        self.min_area = float(min_area)
        self.fill = int(fill)
        self._no_flip_ids = frozenset(self.classes.index(c) for c in self.no_flip_classes)
        self._source, transforms, p = _resolve(transform, fill=self.fill)
        leaves = [t for node in transforms for t in _nodes(node) if not _is_compose(t)]
        self.geometric = any(not isinstance(t, A.ImageOnlyTransform) for t in leaves)
        self.preserves_box_heights = all(
            isinstance(t, A.ImageOnlyTransform) or type(t).__name__ in _HEIGHT_PRESERVING for t in leaves
        )
        # Photometric pipelines never see the boxes: they come back exactly as given.
        bbox_params = A.BboxParams(format="pascal_voc", label_fields=["object_index"],
                                   min_visibility=self.min_visibility, min_area=self.min_area, clip=True)
        self._compose = A.Compose(transforms, bbox_params=bbox_params if self.geometric else None, p=p,
                                  save_applied_params=True)
        self._compose_no_flip = copy.deepcopy(self._compose)
        self._lock = threading.Lock()  # a call re-seeds the pipeline's generators: one call at a time
        self.mirror_transforms = tuple(
            type(t).__name__ for t in _nodes(self._compose_no_flip) if type(t).__name__ in MIRROR_TRANSFORMS
        )
        for node in _nodes(self._compose_no_flip):
            if type(node).__name__ in MIRROR_TRANSFORMS:
                node.p = 0.0  # never drawn: other transforms' streams are unaffected (seeded per node)

    # -- core ------------------------------------------------------------------------------------

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["_lock"]  # locks do not pickle; each worker process gets its own
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return (f"Augmenter({self._source['name']!r}, transforms={len(self._compose.transforms)}, "
                f"min_visibility={self.min_visibility}, no_flip_classes={list(self.no_flip_classes)})")

    def _validate(self, image: np.ndarray, boxes: Any) -> np.ndarray:
        if not (isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim == 3
                and image.shape[2] == 3):
            shape = getattr(image, "shape", None)
            raise InputError("image must be an (H, W, 3) uint8 RGB array", field="image",
                             value=f"{type(image).__name__} {getattr(image, 'dtype', '')} {shape}")
        height, width = image.shape[:2]
        b = np.asarray(boxes, dtype=np.float64)
        if b.size == 0:
            return np.zeros((0, 4), dtype=np.float64)
        if b.ndim != 2 or b.shape[1] != 4:
            raise InputError("boxes must have shape (N, 4)", field="boxes", value=b.shape)
        for i, row in enumerate(b):
            if not np.isfinite(row).all():
                raise InputError("box coordinates must be finite", field=f"boxes[{i}]", value=row.tolist())
        clipped = np.clip(b, 0.0, [width, height, width, height])
        for i, row in enumerate(clipped):
            if row[2] <= row[0] or row[3] <= row[1]:
                raise InputError(f"box has no area inside the {width}x{height} image", field=f"boxes[{i}]",
                                 value=b[i].tolist())
        return clipped

    def _seed(self, compose: Any, seed: int) -> None:
        nodes = _nodes(compose)
        for node, ss in zip(nodes, np.random.SeedSequence(seed).spawn(len(nodes))):
            node.random_generator = np.random.default_rng(ss)
            node.py_random = random.Random(int(ss.generate_state(1, dtype=np.uint64)[0]))

    def run(
        self, image: np.ndarray, boxes: Any, *, seed: int, no_flip: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """The core of :meth:`apply`: ``(image, boxes, survivor indices into boxes, applied transforms)``.

        ``no_flip`` switches the mirror transforms off for this call. The record lists each applied
        transform as ``{"name", "params"}`` (albumentations' ``applied_transforms``, made JSON-able).
        """
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ConfigError("seed must be a non-negative integer", field="seed", value=seed)
        clipped = self._validate(image, boxes)
        compose = self._compose_no_flip if no_flip else self._compose
        index = np.arange(len(clipped))
        with self._lock:
            self._seed(compose, int(seed))
            if self.geometric:
                res = compose(image=image, bboxes=clipped, object_index=index)
            else:
                res = compose(image=image)
        out = res["image"]
        out = np.array(out, dtype=np.uint8) if out is image or not out.flags.c_contiguous else out
        record = [{"name": n, "params": _jsonable(p)} for n, p in res.get("applied_transforms", [])]
        height, width = out.shape[:2]
        if not self.geometric:
            # Pixels did not move: return the input boxes exactly (no float32 round trip).
            return out, clipped.copy(), index, record
        kept = np.asarray(res["object_index"], dtype=np.int64).reshape(-1)
        new = np.asarray(res["bboxes"], dtype=np.float64).reshape(-1, 4)
        order = np.argsort(kept, kind="stable")  # survivors in input order
        # albumentations holds boxes as float32 fractions of the image size: round that noise away (1e-4 px)
        kept, new = kept[order], np.clip(np.round(new[order], 4), 0.0, [width, height, width, height])
        valid = (new[:, 2] > new[:, 0]) & (new[:, 3] > new[:, 1])
        return out, new[valid], kept[valid], record

    def apply(
        self, image: np.ndarray, boxes: Any, class_ids: Any, *, seed: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Augment one image and its absolute xyxy boxes; returns ``(image, boxes, class_ids)``.

        The same ``seed`` gives byte-identical output. Surviving boxes keep their input order, lie inside
        the output image and have positive width and height; the others are removed with their ids.
        Boxes partly outside the input image are clipped first; a box with no area inside it raises.
        Crops (``medium``, ``heavy``) may return a smaller image than they were given. Visibility is
        albumentations': each transform removes the boxes that keep less than ``min_visibility`` of
        the area they had before it.
        """
        ids = np.asarray(class_ids, dtype=np.int64).reshape(-1)
        out, new_boxes, kept = self.apply_kept(image, boxes, ids, seed=seed)
        return out, new_boxes, ids[kept]

    def apply_kept(
        self, image: np.ndarray, boxes: Any, class_ids: Any, *, seed: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`apply` returning the surviving boxes' indices into ``boxes`` instead of their ids,
        for callers that carry more per box (the training set's ignore flags)."""
        ids = np.asarray(class_ids, dtype=np.int64).reshape(-1)
        n = 0 if np.asarray(boxes).size == 0 else len(np.asarray(boxes))
        if len(ids) != n:
            raise InputError(f"class_ids must have one id per box ({n} boxes)", field="class_ids",
                             value=len(ids))
        no_flip = any(int(c) in self._no_flip_ids for c in ids)
        out, new_boxes, kept, _ = self.run(image, boxes, seed=seed, no_flip=no_flip)
        return out, new_boxes, kept

    def apply_annotation(
        self, image: np.ndarray, image_annotation: ImageAnnotation, *, seed: int
    ) -> tuple[np.ndarray, ImageAnnotation]:
        """:meth:`apply` on an :class:`ImageAnnotation`; surviving objects keep their flags and attributes.

        An object becomes ``truncated`` when more of its sides lie on the image border after the
        transform than before (the box was clipped by a crop, a shift or a zoom).
        """
        out, ann, _ = self.apply_annotation_record(image, image_annotation, seed=seed)
        return out, ann

    def apply_annotation_record(
        self, image: np.ndarray, image_annotation: ImageAnnotation, *, seed: int
    ) -> tuple[np.ndarray, ImageAnnotation, dict[str, Any]]:
        """:meth:`apply_annotation` plus a JSON-able record of what was applied (for manifests)."""
        ann = image_annotation
        if image.ndim >= 2 and (image.shape[1], image.shape[0]) != (ann.width, ann.height):
            raise InputError(f"image is {image.shape[1]}x{image.shape[0]} but its annotation says "
                             f"{ann.width}x{ann.height}", file=ann.source or ann.path, field="size",
                             value=[ann.width, ann.height])
        objects = ann.objects
        boxes = np.array([o.box.to_array() for o in objects], dtype=np.float64).reshape(-1, 4)
        no_flip = any(o.class_name in self.no_flip_classes for o in objects)
        out, new_boxes, kept, applied = self.run(image, boxes, seed=seed, no_flip=no_flip)
        height, width = out.shape[:2]
        if len(boxes):
            before = _border_sides(np.clip(boxes, 0.0, [ann.width, ann.height] * 2), ann.width, ann.height)
        else:
            before = np.zeros(0, dtype=int)
        after = _border_sides(new_boxes, width, height)
        survivors = [
            ObjectAnnotation(
                class_name=objects[i].class_name, box=Box.from_array(b), difficult=objects[i].difficult,
                truncated=objects[i].truncated or bool(a > before[i]), occluded=objects[i].occluded,
                attributes=objects[i].attributes,
            )
            for i, b, a in zip(kept.tolist(), new_boxes, after)
        ]
        new_ann = ImageAnnotation(path=ann.path, width=width, height=height, objects=survivors, channels=3,
                                  split=ann.split, source=ann.source, attributes=ann.attributes)
        record = {"seed": int(seed), "no_flip": no_flip, "objects_in": len(objects),
                  "kept": kept.tolist(), "applied": applied}
        return out, new_ann, record

    def describe(self) -> dict[str, Any]:
        """A JSON-able description of the pipeline (for manifests and checkpoints)."""
        import albumentations as A

        try:
            pipeline = _jsonable(A.to_dict(self._compose))
        except (NotImplementedError, TypeError, ValueError):  # e.g. a Lambda: fall back to the names
            pipeline = {"transforms": [repr(t) for t in self._compose.transforms]}
        text = json.dumps(pipeline, sort_keys=True)
        return {
            "source": dict(self._source),
            "albumentations_version": A.__version__,
            "min_visibility": self.min_visibility,
            "min_area": self.min_area,
            "classes": list(self.classes),
            "no_flip_classes": list(self.no_flip_classes),
            "mirror_transforms": list(self.mirror_transforms),
            "geometric": self.geometric,
            "preserves_box_heights": self.preserves_box_heights,
            "seeding": "per-node numpy SeedSequence(seed).spawn, pre-order",
            "fingerprint": hashlib.sha256(text.encode()).hexdigest()[:16],
            "pipeline": pipeline,
        }
