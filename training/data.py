"""Training data: a torch ``Dataset`` over a workbench :class:`~workbench.core.annotations.Dataset`.

:func:`training_datasets` turns settings into the run's training and validation sets (the training
loop and ``lwb export``'s calibration both read a run's data through it); :class:`TrainData` holds
what the loop reads each epoch.

Per sample: read the image (RGB), resize it to fit the square (the letterbox scale), augment it
with the shared :class:`~workbench.datasets.augmentation.augmenter.Augmenter`, seeded by
``(run seed, epoch, sample index)`` so a resumed run draws exactly what an uninterrupted one would,
then pad it to the square.
Targets come padded to the largest box count of the batch, with a mask. A box marked ``difficult``
(VOC's flag, COCO's ``iscrowd``; ``lwb autolabel`` marks so a projection no detection supports)
travels with an ``ignore`` flag: the loss neither learns it nor punishes a detection of it, as
mmdetection treats its ``gt_bboxes_ignore`` and as the evaluation already ignores such boxes.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.detection.letterbox import pad_to_square, read_rgb, resize_to_fit
from workbench.core.errors import ConfigError, InputError
from workbench.datasets.augmentation.augmenter import Augmenter, derive_seed
from workbench.datasets.io import load_dataset
from workbench.datasets.validation.image_checks import decode_problem

from .schedule import in_final_phase
from .settings import TrainSettings

if TYPE_CHECKING:
    from .runtime import Runtime


def sample_seed(seed: int, epoch: int, index: int) -> int:
    """The augmentation seed of sample ``index`` in ``epoch`` of a run seeded with ``seed``."""
    return derive_seed(seed, epoch, index)


def image_targets(
    dataset: Dataset, image: ImageAnnotation
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Boxes ``(N, 4)`` clipped to the image, class ids ``(N,)`` and ignore flags ``(N,)`` (the
    ``difficult`` ones); also how many boxes had no area left."""
    boxes = np.array([o.box.to_array() for o in image.objects], dtype=np.float64).reshape(-1, 4)
    labels = np.array([dataset.class_id(o.class_name) for o in image.objects], dtype=np.int64)
    ignore = np.array([o.difficult for o in image.objects], dtype=bool)
    boxes = np.clip(boxes, 0.0, [image.width, image.height, image.width, image.height])
    keep = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
    return boxes[keep], labels[keep], ignore[keep], int((~keep).sum())


class DetectionDataset(TorchDataset):
    """Letterboxed, augmented samples: ``(image uint8 (3, S, S), boxes float32 (n, 4), labels (n,),
    ignore bool (n,))``."""

    def __init__(self, dataset: Dataset, size: int, *, augmenter: Any = None, seed: int = 0) -> None:
        self.dataset, self.size, self.augmenter, self.seed = dataset, size, augmenter, seed
        self.epoch = 0
        dropped = sum(image_targets(dataset, im)[3] for im in dataset.images)
        if dropped:
            warnings.warn(
                f"{dropped} box(es) with no area inside their image are left out of training "
                "(`lwb validate` lists them)",
                stacklevel=2,
            )

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.dataset.images)

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        im = self.dataset.images[index]
        image = read_rgb(str(self.dataset.image_path(im)), source=im.source or im.path)
        if (image.shape[1], image.shape[0]) != (im.width, im.height):
            raise InputError(
                f"image is {image.shape[1]}x{image.shape[0]} but its annotation says {im.width}x{im.height}",
                file=im.source or im.path,
                field="size",
                value=[im.width, im.height],
            )
        boxes, labels, ignore, _ = image_targets(self.dataset, im)
        image, info = resize_to_fit(image, self.size)
        boxes = boxes * [info.scale_x, info.scale_y, info.scale_x, info.scale_y]
        if self.augmenter is not None:
            seed = sample_seed(self.seed, self.epoch, index)
            image, boxes, kept = self.augmenter.apply_kept(image, boxes, labels, seed=seed)
            labels, ignore = labels[kept], ignore[kept]
            if max(image.shape[:2]) > self.size:  # a pipeline that changed the size: fit it again
                image, info2 = resize_to_fit(image, self.size)
                boxes = boxes * [info2.scale_x, info2.scale_y, info2.scale_x, info2.scale_y]
        image, pad_x, pad_y = pad_to_square(image, self.size)
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4) + np.array([pad_x, pad_y] * 2)
        return (
            torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))),
            torch.from_numpy(boxes.astype(np.float32)),
            torch.from_numpy(np.asarray(labels, dtype=np.int64).reshape(-1)),
            torch.from_numpy(np.asarray(ignore, dtype=bool).reshape(-1)),
        )


def undecodable_images(dataset: Dataset, *, workers: int = 0) -> list[tuple[ImageAnnotation, str]]:
    """``(image, why)`` for every image of ``dataset`` that is missing or does not decode fully.

    Each file is decoded whole (``workbench.datasets.validation.image_checks.decode_problem``: a JPEG
    cut short with a readable header is caught here, where OpenCV would only print libjpeg's nameless
    warning and return a half-grey image), in a thread pool: decoders release the GIL.
    """
    from concurrent.futures import ThreadPoolExecutor

    def problem(im: ImageAnnotation) -> str:
        path = dataset.image_path(im)
        if not path.is_file():
            return "the image file does not exist"
        return decode_problem(path)

    images = dataset.images
    with ThreadPoolExecutor(max_workers=workers or min(8, os.cpu_count() or 1)) as pool:
        found = list(pool.map(problem, images))
    return [(im, why) for im, why in zip(images, found) if why]


def leave_out_undecodable(
    train: Dataset, val: Dataset, *, report: bool = True
) -> tuple[Dataset, Dataset]:
    """Check every training and validation image before training (as Ultralytics does): name each
    one that cannot be decoded fully on stderr, leave it out, and say how many; refuse when a set
    would be left empty. The split is made before, so it is the same with or without them."""
    kept = []
    for name, ds in (("training", train), ("validation", val)):
        bad = undecodable_images(ds)
        if report:
            for im, why in bad:
                print(f"warning: image_undecodable {ds.image_path(im)}: {why}; left out of {name}",
                      file=sys.stderr)
        if bad and len(bad) == len(ds.images):
            raise InputError(
                f"none of the {len(ds.images)} {name} images can be decoded fully "
                "(`lwb validate --decode` lists them)",
                file=ds.root, field="images", show_value=False,
            )
        if bad and report:
            print(f"warning: {len(bad)} of {len(ds.images)} {name} images cannot be decoded fully and "
                  "are left out (`lwb validate --decode` lists every finding)", file=sys.stderr)
        drop = {id(im) for im, _ in bad}
        kept.append(ds.with_images(im for im in ds.images if id(im) not in drop) if bad else ds)
    return kept[0], kept[1]


def collate(batch: list[tuple[torch.Tensor, ...]]) -> tuple[torch.Tensor, dict]:
    """Stack images ``(B, 3, S, S)`` uint8; pad targets to ``(B, M, 4)``, ``(B, M)``, mask ``(B, M)``
    and ignore ``(B, M)``."""
    images = torch.stack([b[0] for b in batch])
    m = max((len(b[2]) for b in batch), default=0)
    boxes = torch.zeros(len(batch), m, 4)
    labels = torch.zeros(len(batch), m, dtype=torch.long)
    mask = torch.zeros(len(batch), m, dtype=torch.bool)
    ignore = torch.zeros(len(batch), m, dtype=torch.bool)
    for i, (_, bx, lb, ig) in enumerate(batch):
        boxes[i, : len(lb)], labels[i, : len(lb)], mask[i, : len(lb)], ignore[i, : len(lb)] = bx, lb, True, ig
    return images, {"boxes": boxes, "labels": labels, "mask": mask, "ignore": ignore}


def make_augmenter(name: str, classes: tuple[str, ...], no_flip_classes: tuple[str, ...]) -> Any:
    """The shared augmentation pipeline (``None`` for ``"none"``)."""
    if name == "none":
        return None

    return Augmenter(name, classes=classes, no_flip_classes=no_flip_classes)


def split_train_val(
    dataset: Dataset, *, train: str, val: str, fraction: float, seed: int
) -> tuple[Dataset, Dataset]:
    """The dataset's own ``train``/``val`` splits when it has them, else a seeded random hold-out."""
    splits = dataset.splits
    if train in splits and val in splits:
        return dataset.subset(train), dataset.subset(val)
    if train in splits and val not in splits:
        raise InputError(
            f"dataset has a {train!r} split but no {val!r} split (splits: {list(splits)}); "
            "name the validation split with val_split or pass --val DATA",
            field="val_split",
            value=val,
            show_value=False,
        )
    n = len(dataset.images)
    if n < 2:
        raise InputError("dataset needs at least 2 images to hold some out for validation", value=n)
    order = np.random.default_rng(seed).permutation(n)
    n_val = min(n - 1, max(1, round(n * fraction)))
    val_idx = set(order[:n_val].tolist())
    images = dataset.images
    return (
        dataset.with_images(im for i, im in enumerate(images) if i not in val_idx),
        dataset.with_images(im for i, im in enumerate(images) if i in val_idx),
    )


def training_datasets(
    s: TrainSettings,
    dataset: Dataset | None = None,
    val_dataset: Dataset | None = None,
    *,
    classes: Sequence[str] | None = None,
) -> tuple[Dataset, Dataset]:
    """The (train, val) sets of a run with settings ``s``.

    ``dataset`` / ``val_dataset`` stand for ``s.data`` / ``s.val_data`` when given; otherwise those
    are loaded (in the order of ``classes`` when given: a checkpoint's). Without a validation set:
    the data's ``val_split``, or a hold-out of ``val_fraction`` seeded by ``seed``.
    """
    if dataset is None:
        if not s.data:
            raise ConfigError(
                "data must name a dataset (a folder, a data.yaml or a COCO JSON)",
                field="data",
                value=s.data,
                show_value=False,
            )

        dataset = load_dataset(s.data, classes=classes)
        if s.val_data:
            val_dataset = load_dataset(s.val_data, classes=dataset.classes)
    if val_dataset is None:
        return split_train_val(
            dataset, train=s.train_split, val=s.val_split, fraction=s.val_fraction, seed=s.seed
        )
    if tuple(val_dataset.classes) != tuple(dataset.classes):
        raise InputError(
            "validation classes differ from training classes",
            field="val_data",
            value=list(val_dataset.classes),
        )
    train_ds = dataset.subset(s.train_split) if s.train_split in dataset.splits else dataset
    return train_ds, val_dataset


@dataclass
class TrainData:
    """What the loop reads: the loader over ``train`` (this process's share), and the ``val`` set.

    The augmentation switches to ``final_augmenter`` for the last ``final_fraction`` of the epochs.
    """

    train: Dataset
    val: Dataset
    samples: DetectionDataset
    sampler: torch.utils.data.DistributedSampler
    loader: torch.utils.data.DataLoader
    augmenter: Any
    final_augmenter: Any

    @classmethod
    def create(cls, train: Dataset, val: Dataset, s: TrainSettings, rt: Runtime) -> TrainData:
        classes = tuple(train.classes)
        augmenter = make_augmenter(s.augment, classes, s.no_flip_classes)
        # only a pipeline that rescales has box edges to settle at the images' own scale
        settle = s.final_fraction > 0 and augmenter is not None and not augmenter.preserves_box_heights
        final = make_augmenter(s.final_augment, classes, s.no_flip_classes) if settle else augmenter
        samples = DetectionDataset(train, s.imgsz, augmenter=augmenter, seed=s.seed)
        # shuffled by (seed, epoch), not by the global RNG, so a resumed run draws the same order
        sampler = torch.utils.data.DistributedSampler(
            samples, num_replicas=rt.world_size, rank=rt.rank, shuffle=True, seed=s.seed, drop_last=False
        )
        loader = torch.utils.data.DataLoader(
            samples,
            batch_size=max(1, s.batch // rt.world_size),  # `batch` counts all processes
            sampler=sampler,
            num_workers=s.workers,
            collate_fn=collate,
            pin_memory=rt.device.type == "cuda",
        )
        return cls(train, val, samples, sampler, loader, augmenter, final)

    def set_epoch(self, epoch: int, total_epochs: int, s: TrainSettings) -> None:
        """Seed the order and the augmentation of ``epoch``, and pick its augmentation pipeline."""
        self.sampler.set_epoch(epoch)
        self.samples.set_epoch(epoch)
        final = in_final_phase(epoch, total_epochs, s)
        self.samples.augmenter = self.final_augmenter if final else self.augmenter
