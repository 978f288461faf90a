"""``lwb augment``'s work: K augmented copies of each image of a dataset, written with a manifest."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from workbench import __version__
from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.detection.letterbox import read_rgb
from workbench.core.errors import ConfigError, InputError
from workbench.core.io_utils import atomic_write_bytes, atomic_write_json, link_or_copy, safe_join

from ..io import check_out_folder, dataset_folder, output_plan_for, save_dataset
from .augmenter import Augmenter, derive_seed

# --- images ------------------------------------------------------------------------------------

def read_image_rgb(path: str | Path) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB: the detector's own reader, so that an augmented copy
    is made from exactly the pixels training and prediction see."""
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
