"""Box-aware augmentation: albumentations pipelines that keep every box valid, presets, and datasets.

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
import importlib.util
import json
import random
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.config import load_yaml_mapping, suggest
from workbench.core.errors import ConfigError, InputError

PRESETS: tuple[str, ...] = ("none", "light", "medium", "heavy", "photometric")

# Transforms that mirror the image left-right (alone or in some of their outcomes); they are switched
# off for an image that holds a class whose meaning depends on side (a left-arrow sign).
MIRROR_TRANSFORMS: frozenset[str] = frozenset({"HorizontalFlip", "Transpose", "D4", "SquareSymmetry"})
# Geometric transforms that never change a box's height in pixels.
_HEIGHT_PRESERVING: frozenset[str] = frozenset({"HorizontalFlip", "VerticalFlip", "NoOp"})
_BORDER_EPS = 1e-6
_ARRAY_LIMIT = 64  # arrays in recorded params larger than this are summarised by shape and dtype

TransformSpec = Any  # a preset name, an albumentations BaseCompose, or a path to a YAML/JSON/Python file


# --- presets -----------------------------------------------------------------------------------

def _photometric(strength: str) -> list[Any]:
    """Colour, blur, noise and compression: never moves a pixel, so boxes are unchanged."""
    import albumentations as A

    s = {"light": 0.5, "medium": 1.0, "heavy": 1.6}[strength]
    return [
        # brightness spans what another day's light does to a landmark's face (up to 1.5x in the synth
        # looks even after auto-exposure); the illuminant's colour temperature changes with it
        A.ColorJitter(brightness=0.2 + 0.2 * s, contrast=0.2 * s, saturation=0.25 * s, hue=0.015 * s, p=0.8),
        A.PlanckianJitter(mode="blackbody", p=0.3),
        A.RandomGamma(gamma_limit=(round(100 - 20 * s), round(100 + 20 * s)), p=0.3),
        A.OneOf(
            [
                A.GaussianBlur(blur_limit=(3, 5), p=1.0),
                A.MotionBlur(blur_limit=(3, 3 + 2 * round(2 * s)), p=1.0),
            ],
            p=0.25 * s,
        ),
        A.GaussNoise(std_range=(0.01, 0.03 + 0.03 * s), p=0.3),
        A.ImageCompression(quality_range=(round(max(20, 90 - 40 * s)), 95), p=0.4),
    ]


def preset_transforms(name: str, *, fill: int = 114) -> list[Any]:
    """The list of albumentations transforms of preset ``name`` (see :data:`PRESETS`).

    ``fill`` is the grey level of border pixels that affine transforms uncover (114, as Ultralytics).
    Mirror transforms come first so that a no-flip image changes nothing else in the draw.
    """
    import albumentations as A
    import cv2

    if name not in PRESETS:
        raise ConfigError(
            f"preset must be one of {', '.join(repr(p) for p in PRESETS)}.{suggest(str(name), PRESETS)}",
            field="preset",
            value=name,
        )
    if name == "none":
        return []
    if name == "photometric":
        return _photometric("medium")
    # keep_ratio: one scale for x and y (as Ultralytics). Independent factors (albumentations' default)
    # stretched landmarks by up to 1.5 / 0.5 = 3x, and a landmark's shape is known from the site.
    border = {"border_mode": cv2.BORDER_CONSTANT, "fill": fill, "keep_ratio": True}
    if name == "light":
        return [
            A.HorizontalFlip(p=0.5),
            A.Affine(scale=(0.9, 1.1), translate_percent=(-0.05, 0.05), p=0.5, **border),
            *_photometric("light"),
        ]
    if name == "medium":
        return [
            A.HorizontalFlip(p=0.5),
            A.Affine(scale=(0.75, 1.25), translate_percent=(-0.1, 0.1), rotate=(-5, 5),
                     rotate_method="ellipse", p=0.7, **border),
            A.BBoxSafeRandomCrop(erosion_rate=0.0, p=0.2),
            *_photometric("medium"),
        ]
    return [  # heavy
        A.HorizontalFlip(p=0.5),
        A.Affine(scale=(0.5, 1.5), translate_percent=(-0.15, 0.15), rotate=(-10, 10), shear=(-4, 4),
                 rotate_method="ellipse", p=0.8, **border),
        A.BBoxSafeRandomCrop(erosion_rate=0.0, p=0.3),
        *_photometric("heavy"),
        A.CoarseDropout(num_holes_range=(1, 4), hole_height_range=(0.05, 0.15),
                        hole_width_range=(0.05, 0.15), fill=fill, p=0.3),
    ]


# --- user pipelines ----------------------------------------------------------------------------

def _compose_from_dict(data: dict[str, Any], path: Path) -> Any:
    import albumentations as A

    if "transform" not in data:
        raise InputError(
            "expected an albumentations pipeline as written by A.save(pipeline, path, data_format='yaml'): "
            "a mapping with the key 'transform'",
            file=path, field="transform", value=sorted(data),
        )
    try:
        return A.from_dict(data)
    except KeyError as exc:
        raise InputError("unknown albumentations transform", file=path, field="__class_fullname__",
                         value=exc.args[0] if exc.args else None) from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"invalid albumentations pipeline ({exc})", file=path, show_value=False) from None


def _compose_from_python(path: Path) -> Any:
    """Run the user's Python file (trusted code, as a config.py is) and call its ``build()``."""
    name = f"_lwb_user_pipeline_{hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:12]}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise InputError("cannot import the pipeline file", file=path, show_value=False)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # so that pickling objects defined in the file works in this process
    spec.loader.exec_module(module)
    build = getattr(module, "build", None)
    if not callable(build):
        raise InputError("a pipeline file must define build() returning an albumentations Compose",
                         file=path, field="build", value=build)
    return build()


def load_pipeline(path: str | Path) -> Any:
    """An albumentations pipeline from a ``.yaml``/``.yml``/``.json`` file (``A.save``) or a ``.py`` file.

    A Python file must define ``build() -> A.Compose`` (a list of transforms is accepted too).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("pipeline file not found", file=path, show_value=False)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return _compose_from_dict(load_yaml_mapping(path), path)
    if suffix == ".json":
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise InputError(f"not valid JSON ({exc})", file=path, show_value=False) from None
        if not isinstance(data, dict):
            raise InputError("must hold a mapping at top level", file=path, value=type(data).__name__)
        return _compose_from_dict(data, path)
    if suffix == ".py":
        return _compose_from_python(path)
    raise InputError("pipeline file must end in .yaml, .yml, .json or .py", file=path, field="suffix",
                     value=path.suffix)


def _resolve(transform: TransformSpec, *, fill: int = 114) -> tuple[dict[str, Any], list[Any], float]:
    """(source description, transforms, probability of the whole pipeline) for any accepted spec."""
    import albumentations as A
    from albumentations.core.composition import BaseCompose
    from albumentations.core.transforms_interface import BasicTransform

    if isinstance(transform, str) and transform in PRESETS:
        return {"kind": "preset", "name": transform}, preset_transforms(transform, fill=fill), 1.0
    if isinstance(transform, str | Path):
        text = str(transform)
        if isinstance(transform, str) and not Path(text).suffix:  # a mistyped preset name, not a file
            preset_transforms(text)  # raises with the nearest preset names
        built, source = load_pipeline(text), {"kind": "file", "name": text}
    elif isinstance(transform, BaseCompose | BasicTransform | list | tuple):
        built, source = transform, {"kind": "compose", "name": type(transform).__name__}
    else:
        raise ConfigError(
            f"transform must be a preset ({', '.join(PRESETS)}), an albumentations Compose or a "
            "pipeline file",
            field="transform", value=transform,
        )
    if isinstance(built, list | tuple):
        built = A.Compose(list(built))
    if isinstance(built, BasicTransform):
        built = A.Compose([built])
    if not isinstance(built, BaseCompose):
        raise InputError("pipeline must be an albumentations Compose", file=source["name"],
                         field="build", value=type(built).__name__)
    # A copy: the caller's pipeline keeps its own box settings and random state.
    return source, list(copy.deepcopy(built).transforms), float(built.p)


def _is_compose(node: Any) -> bool:
    from albumentations.core.composition import BaseCompose

    return isinstance(node, BaseCompose)


def _nodes(compose: Any) -> list[Any]:
    """Every compose and transform of a pipeline, in pre-order (the order seeds are dealt in)."""
    out = [compose]
    if _is_compose(compose):  # (ColorJitter also has a ``transforms`` attribute: a list of functions)
        for t in compose.transforms:
            out.extend(_nodes(t))
    return out


def derive_seed(seed: int, *keys: int) -> int:
    """A 63-bit seed for item ``keys`` of a run seeded with ``seed`` (independent of processing order)."""
    return int(np.random.SeedSequence([seed, *keys]).generate_state(1, dtype=np.uint64)[0] >> 1)


def _jsonable(value: Any) -> Any:
    """Recorded transform parameters as plain JSON (large arrays summarised, non-finite as strings)."""
    from workbench.core.io_utils import json_safe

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
        n = 0 if np.asarray(boxes).size == 0 else len(np.asarray(boxes))
        if len(ids) != n:
            raise InputError(f"class_ids must have one id per box ({n} boxes)", field="class_ids",
                             value=len(ids))
        no_flip = any(int(c) in self._no_flip_ids for c in ids)
        out, new_boxes, kept, _ = self.run(image, boxes, seed=seed, no_flip=no_flip)
        return out, new_boxes, ids[kept]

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


# --- images ------------------------------------------------------------------------------------

def read_image_rgb(path: str | Path) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB: the detector's own reader, so that an augmented copy
    is made from exactly the pixels training and prediction see."""
    from workbench.core.detection.letterbox import read_rgb

    return read_rgb(str(path))


def encode_image_rgb(image: np.ndarray, suffix: str, *, jpeg_quality: int = 95) -> bytes:
    """Encode an RGB image for a file ending in ``suffix`` (.jpg/.jpeg/.png/.bmp/.webp/.tif)."""
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if suffix.lower() in (".jpg", ".jpeg") else []
    ok, buf = cv2.imencode(suffix, cv2.cvtColor(image, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise InputError("cannot encode an image of this type", field="suffix", value=suffix)
    return buf.tobytes()


def _output_name(path: str, copy_index: int) -> str:
    p = PurePosixPath(path)
    suffix = p.suffix if p.suffix.lower() in (".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff") \
        else ".png"
    return (p.parent / f"{p.stem}_aug{copy_index}{suffix}").as_posix()


# --- datasets ----------------------------------------------------------------------------------

def _checked_out(source_root: Path, out: Path) -> Path:
    src, dst = source_root.resolve(), out.resolve()
    if dst == src or src in dst.parents:
        raise InputError("the output folder must lie outside the source dataset (the source is never "
                         "modified)", field="out", value=str(out))
    if dst.exists() and not dst.is_dir():
        raise InputError("the output path exists and is not a folder", field="out", value=str(out))
    return dst


def _drop_arealess(ann: ImageAnnotation) -> tuple[ImageAnnotation, list[dict[str, Any]]]:
    """Objects with no area inside their image cannot be augmented: set aside, listed for the manifest."""
    keep, skipped = [], []
    for i, obj in enumerate(ann.objects):
        b = obj.box.clip(ann.width, ann.height)
        if obj.box.is_finite() and b.width > 0 and b.height > 0:
            keep.append(obj)
        else:
            skipped.append({"image": ann.path, "object_index": i, "class": obj.class_name,
                            "box": [obj.box.x1, obj.box.y1, obj.box.x2, obj.box.y2],
                            "reason": "no area inside the image"})
    return ann.with_objects(keep), skipped


def _augment_one(
    augmenter: Augmenter, pixels: np.ndarray, ann: ImageAnnotation, staging: Path, *, seed: int,
    copy_index: int,
) -> tuple[ImageAnnotation, dict[str, Any]]:
    """One augmented copy written under ``staging``: its annotation and its manifest entry."""
    from workbench.core.io_utils import atomic_write_bytes, safe_join

    name = _output_name(ann.path, copy_index)
    new_pixels, new_ann, record = augmenter.apply_annotation_record(pixels, ann, seed=seed)
    atomic_write_bytes(safe_join(staging, name), encode_image_rgb(new_pixels, PurePosixPath(name).suffix))
    out_ann = ImageAnnotation(path=name, width=new_ann.width, height=new_ann.height, objects=new_ann.objects,
                              channels=3, split=ann.split, attributes=ann.attributes)
    entry = {"image": name, "source": ann.path, "copy": copy_index, **record,
             "objects_out": len(new_ann.objects)}
    return out_ann, entry


@dataclass(frozen=True)
class AugmentSettings:
    """How :func:`augment_dataset` writes its copies (``lwb augment``'s flags; the transforms are the
    :class:`Augmenter`'s).

    Parameters
    ----------
    copies : int
        Augmented variants written per image, at least 1.
    seed : int, default=0
        Copy ``k`` of image ``i`` is seeded with :func:`derive_seed` ``(seed, i, k)``.
    format : str or None, default=None
        Output format; None: the dataset's own when it is VOC, YOLO or COCO, else VOC.
    keep_original : bool, default=False
        Also write the original images.
    progress : bool, default=True
        Show a progress bar.
    if_exists : str, default="append"
        What to do with a non-empty output folder (``fail``, ``replace``, ``append``), as in
        :func:`~workbench.datasets.io.save_dataset`.
    """

    copies: int
    seed: int = 0
    format: str | None = None
    keep_original: bool = False
    progress: bool = True
    if_exists: str = "append"

    def __post_init__(self) -> None:
        copies = self.copies
        if isinstance(copies, bool) or not isinstance(copies, int) or copies < 1:
            raise ConfigError("copies must be a positive integer", field="copies", value=copies)


def augment_dataset(
    dataset: Dataset, out: str | Path, augmenter: Augmenter, settings: AugmentSettings
) -> dict[str, Any]:
    """Write ``settings.copies`` augmented variants of every image of ``dataset`` to ``out``.

    Copy ``k`` of image ``i`` is seeded with :func:`derive_seed` ``(seed, i, k)``, so a run is
    reproducible and independent of order. The dataset is written by
    :func:`workbench.datasets.io.save_dataset`; ``out/augment_manifest.json`` records, for each output
    image, its source, seed and the transforms applied with their parameters. Returns the manifest.
    ``settings.if_exists`` is checked before any image is augmented.
    """
    from .io import check_out_folder, dataset_folder

    s = settings
    fmt = s.format or (dataset.format if dataset.format in ("voc", "yolo", "coco") else "voc")
    out = _checked_out(dataset.root, Path(out))
    check_out_folder(out, s.if_exists, "augment")
    with dataset_folder(out, s.if_exists, command="augment") as build:  # renamed in at the end
        manifest = _augment_into(dataset, build, out, augmenter, s, fmt)
    return manifest


def _augment_into(
    dataset: Dataset, build: Path, out: Path, augmenter: Augmenter, settings: AugmentSettings, fmt: str
) -> dict[str, Any]:
    """The body of :func:`augment_dataset`: augment into ``build``, which becomes ``out``."""
    copies, seed, keep_original, progress = (
        settings.copies, settings.seed, settings.keep_original, settings.progress
    )
    import shutil
    import tempfile

    from tqdm import tqdm

    from workbench import __version__
    from workbench.core.io_utils import atomic_write_json, link_or_copy, safe_join

    from .io import output_plan_for, save_dataset

    staging = Path(tempfile.mkdtemp(prefix=".lwb-augment-", dir=build.parent))
    images: list[ImageAnnotation] = []
    entries: list[dict[str, Any]] = []
    skipped: list[dict[str, Any]] = []
    unreadable: list[dict[str, Any]] = []
    try:
        bar = tqdm(total=len(dataset) * copies, desc="augment", unit="img", disable=not progress)
        for i, ann in enumerate(dataset.images):
            ann, dropped = _drop_arealess(ann)
            skipped.extend(dropped)
            source_file = dataset.image_path(ann)
            try:  # the checks read headers and JPEG end markers; corrupt data inside shows only here
                pixels = read_image_rgb(source_file)
            except InputError as exc:
                unreadable.append({"image": ann.path, "file": str(source_file), "reason": exc.reason})
                bar.update(copies)
                continue
            if keep_original:
                link_or_copy(source_file, safe_join(staging, ann.path), mode="hardlink")
                images.append(ann)
            for k in range(copies):
                new_ann, entry = _augment_one(augmenter, pixels, ann, staging, seed=derive_seed(seed, i, k),
                                              copy_index=k)
                images.append(new_ann)
                entries.append(entry)
                bar.update(1)
        bar.close()
        names = [im.path for im in images]
        if len(set(names)) != len(names):
            dupes = sorted({n for n in names if names.count(n) > 1})
            raise InputError("two output images would share one name", field="path", value=dupes[:5])
        staged = Dataset(root=staging, images=images, classes=dataset.classes, format=fmt, info=dataset.info)
        # Hard links from the staging folder (beside out: same file system) avoid a second copy.
        save_dataset(staged, build, format=fmt, image_mode="hardlink", if_exists="append", progress=progress)
        final = dict(zip(names, output_plan_for(staged, fmt).names))  # the names save_dataset gave them
        for entry in entries:
            entry["output_name"] = final[entry["image"]]
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    manifest = {
        "tool": "lwb augment", "workbench_version": __version__, "source_dataset": str(dataset.root),
        "source_format": dataset.format, "format": fmt, "output": str(out), "copies": copies,
        "seed": seed, "seed_rule": "derive_seed(seed, image_index, copy) = SeedSequence([seed, i, k])",
        "keep_original": keep_original, "pipeline": augmenter.describe(), "skipped_objects": skipped,
        "skipped_images": unreadable, "images": entries,
    }
    atomic_write_json(build / "augment_manifest.json", manifest)
    return manifest
