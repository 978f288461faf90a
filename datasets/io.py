"""Load, save and merge datasets in any supported format and layout.

>>> ds = load_dataset("tests/data/raccoon")                  # layout and format detected
>>> out = save_dataset(ds, "/tmp/raccoon_yolo", format="yolo")  # Ultralytics tree + data.yaml

``load_dataset`` reads strictly by default (the first problem raises :class:`InputError` naming the
file, the field and the value); given a :class:`~workbench.datasets.findings.Findings` collector it
reads leniently, records every problem and returns what it could read. What happens to a problem
when reading leniently:

* an object whose box or class id cannot be read (``field_invalid``, ``value_not_finite``,
  ``class_id_out_of_range``) is recorded and left out; the other objects of its image are kept;
* an annotation file that cannot be parsed (``file_unparsable``) is recorded and left out;
* an object whose class is not in an explicit class list is kept (``lwb validate`` reports it as
  ``class_unknown``);
* informational conversions (``size_from_header``, ``polygon_converted``) and unlabelled images or
  orphan label files are recorded, never raised, in both modes.

Every count (fatal or not) is also in ``Dataset.info["notes"]``, which ``lwb convert`` prints.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from dataclasses import replace
from pathlib import Path

from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.config import dump_yaml
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_write_text
from workbench.core.output_folders import appending_folder, check_output_folder, output_folder

from .categories import (
    with_sidecar,  # a VOC/YOLO set converted from COCO: its category ids
    write_sidecar,
)
from .findings import Findings
from .formats.coco import read_coco, write_coco
from .formats.cvat import read_cvat
from .formats.output_names import OutputPlan, output_plan
from .formats.voc import read_voc, write_voc
from .formats.yolo import read_yolo, write_yolo
from .layout import (
    DEFAULT_LAYOUT,
    FORMATS,
    LAYOUTS,
    WRITE_LAYOUTS,
    Layout,
    canonical_split,
    describe,
    detect_layout,
)
from .split import SplitSettings, split_dataset

IMAGE_MODES = ("copy", "hardlink", "symlink")


def load_dataset(
    src: str | os.PathLike[str],
    *,
    format: str | None = None,
    layout: str | None = None,
    classes: Sequence[str] | None = None,
    findings: Findings | None = None,
    progress: bool = False,
) -> Dataset:
    """Read the dataset at ``src``: a folder in any supported layout, a YOLO ``data.yaml`` or a COCO JSON.

    ``format`` (voc, yolo, coco, cvat) and ``layout`` (see :mod:`.layout`'s table) are detected when
    not given; a forced one that finds no image raises :class:`InputError` naming what detection
    would pick (unless detection picks the same: then the dataset is empty). ``classes`` fixes the
    class order (VOC has no class list of its own; YOLO and COCO files name theirs, and an explicit
    list replaces it). ``findings``:
    see the module docstring. ``progress`` shows a tqdm bar while the files are read (the CLIs'
    default; off here so that tests and library callers print nothing).
    """
    found = detect_layout(src, format=format, layout=layout)
    class_list = None if classes is None else list(classes)
    if class_list is not None and len(set(class_list)) != len(class_list):
        raise InputError("classes must be unique", field="classes", value=class_list)
    ds = read_layout(found, classes=class_list, findings=findings, progress=progress)
    if not ds.images and (format is not None or layout is not None):
        _refuse_forced_empty(Path(src), found)

    ann = found.annotations
    return with_sidecar(ds, ann.parent if ann is not None and ann.is_file() else None, found.root)


def _refuse_forced_empty(src: Path, found: Layout) -> None:
    """A forced layout or format that finds no image is a mistake, not an empty dataset, unless
    detection picks the same layout (then the dataset is empty: one the workbench wrote may be)."""
    try:
        auto: Layout | None = detect_layout(src)
    except InputError:
        auto = None
    if auto is not None and (auto.name, auto.format, auto.root) == (found.name, found.format, found.root):
        return
    detected = (f"without --layout/--format it is detected as {describe(auto)}" if auto is not None
                else "nor does detection without --layout/--format find a dataset here")
    raise InputError(f"no images found reading it as layout {describe(found)}; {detected}", file=src,
                     show_value=False)


def read_layout(
    found: Layout, *, classes: list[str] | None, findings: Findings | None, progress: bool = False
) -> Dataset:
    """Read a dataset whose layout is already known (see :func:`~workbench.datasets.layout.detect_layout`)."""
    if found.format == "voc":
        return read_voc(found, classes=classes, findings=findings, progress=progress)
    if found.format == "yolo":
        return read_yolo(found, classes=classes, findings=findings, progress=progress)
    if found.format == "cvat":
        return read_cvat(found, classes=classes, findings=findings, progress=progress)

    return read_coco(found, classes=classes, findings=findings, progress=progress)


def _check_output(ds: Dataset, out: Path) -> None:
    """Refuse an output folder that is, or holds, the source: writing there would modify the input."""
    out_r, root_r = out.resolve(), ds.root.resolve()
    if out_r == root_r or out_r in root_r.parents:
        raise InputError(
            "output folder must not be the dataset's folder or contain it (inputs are never modified)",
            file=out,
            field="out",
            value=str(ds.root),
        )
    if out.exists() and not out.is_dir():
        raise InputError("output must be a folder", file=out, show_value=False)


IF_EXISTS = ("fail", "replace", "append")


def check_out_folder(out: str | os.PathLike[str], if_exists: str, command: str) -> None:
    """Refuse ``out`` for ``if_exists`` before long work; check the value of ``if_exists``.

    ``"fail"`` refuses a non-empty ``out``; ``"replace"`` refuses one holding any file the workbench
    did not write, or one another command wrote (see
    :func:`workbench.core.output_folders.check_output_folder`); ``"append"`` takes any.
    Commands call this before long work, so that a refusal comes before the work, not after it.
    """
    if if_exists not in IF_EXISTS:
        raise InputError(
            f"if_exists must be one of {', '.join(IF_EXISTS)}", field="if_exists", value=if_exists
        )
    if if_exists != "append":
        check_output_folder(out, overwrite=if_exists == "replace", command=command)


@contextlib.contextmanager
def dataset_folder(out: str | os.PathLike[str], if_exists: str, command: str) -> Iterator[Path]:
    """The folder to write a dataset into: for ``"fail"`` and ``"replace"`` a build folder beside
    ``out`` that replaces it at the end (:func:`workbench.core.output_folders.output_folder`); for
    ``"append"`` ``out`` itself (the caller owns it, as ``lwb synth`` owns its sub-folders)."""
    check_out_folder(out, if_exists, command)
    if if_exists == "append":
        with appending_folder(out, command=command) as folder:
            yield folder
        return
    with output_folder(out, overwrite=if_exists == "replace", command=command) as build:
        yield build


def save_dataset(
    ds: Dataset,
    out: str | os.PathLike[str],
    *,
    format: str,
    image_mode: str = "copy",
    layout: str | None = None,
    if_exists: str = "append",
    progress: bool = False,
) -> Path:
    """Write ``ds`` under the folder ``out`` as ``format`` and return ``out``.

    Images are copied, hard-linked or symlinked (``image_mode``) from ``ds.root``; the source is never
    written to. Every file is written atomically, and every output path goes through
    :func:`~workbench.core.io_utils.safe_join`: an annotation naming ``../../x.jpg`` raises
    :class:`InputError` instead of writing outside ``out``.

    ``layout``: for voc ``voc-devkit`` (default), ``split-dirs`` or ``side-by-side``; for yolo
    ``ultralytics``; for coco ``coco``. What each format keeps is described in its module
    (:mod:`.voc`, :mod:`.yolo`, :mod:`.coco`); YOLO files cannot hold the difficult, truncated and
    occluded flags.

    The output is flat whatever the source's folders (:func:`~.formats.output_names.output_plan`):
    each image keeps its file name in ``images/<split>/`` (VOC: ``JPEGImages/``), split names as
    Ultralytics spells them (``valid`` -> ``val``); images whose names would clash there are renamed,
    and listed in ``renamed_images.yaml`` beside the dataset.

    ``if_exists`` says what happens when ``out`` is not empty (as in pandas' ``to_sql``):

    * ``"fail"`` raises :class:`InputError` before writing (what the CLIs do without ``--overwrite``);
    * ``"replace"`` replaces an earlier output of the workbench in ``out``: every file in it must be
      listed in the manifest (``.lwb-manifest.json``) the workbench wrote there, else it is refused
      before writing, naming a few of the others;
    * ``"append"`` (the default, for callers that prepare ``out`` themselves) writes into ``out`` and
      leaves every other file there, stale ones of an earlier run included.

    With ``"fail"`` and ``"replace"`` the dataset is built in a hidden folder beside ``out`` and
    renamed into place at the end, under a lock: an interrupted run leaves ``out`` as it was, and
    a second run into the same ``out`` meanwhile is refused.

    ``progress`` shows a tqdm bar while the images are written.
    """
    if format not in FORMATS:
        raise InputError(f"format must be one of {', '.join(FORMATS)}", field="format", value=format)
    if image_mode not in IMAGE_MODES:
        raise InputError(
            f"image_mode must be one of {', '.join(IMAGE_MODES)}", field="image_mode", value=image_mode
        )
    layout = layout or DEFAULT_LAYOUT[format]
    if format not in LAYOUTS.get(layout, ()) or layout not in WRITE_LAYOUTS:
        valid = [name for name in WRITE_LAYOUTS if format in LAYOUTS[name]]
        raise InputError(
            f"layout for {format} must be one of {', '.join(valid)}", field="layout", value=layout
        )
    out = Path(out)
    _check_output(ds, out)
    check_out_folder(out, if_exists, f"convert --to {format}")
    ds = canonical_splits(ds)
    plan = output_plan_for(ds, format)
    write = {"voc": write_voc, "yolo": write_yolo}.get(format, write_coco)
    with dataset_folder(out, if_exists, command=f"convert --to {format}") as build:
        write(ds, build, plan.names, image_mode=image_mode, layout=layout, progress=progress)
        if plan.renamed:
            write_renamed(plan, build)
        if format != "coco":  # COCO category ids and supercategories, which VOC and YOLO cannot hold

            write_sidecar(ds, build)
    return out


RENAMED_NAME = "renamed_images.yaml"  # beside the dataset, when save_dataset renamed images


def write_renamed(plan: OutputPlan, folder: Path) -> Path:
    """``renamed_images.yaml``: which images got another file name in the flat output, and why."""
    header = ("# Written by Landmark Workbench. The output folders are flat (images/<split>/<file>):\n"
              "# these images' file names clashed with another's in the same folder, so each took the\n"
              "# folders it came from (then _2, _3...) as part of its name. image: its path in the source;\n"
              "# name: its file name here.\n")
    path = folder / RENAMED_NAME
    atomic_write_text(path, header + dump_yaml({"renamed": plan.renamed}))
    return path


def canonical_splits(ds: Dataset) -> Dataset:
    """``ds`` with the split names writers use: Roboflow's ``valid`` (and ``validation``) become ``val``."""
    if all(canonical_split(im.split) == im.split for im in ds.images):
        return ds
    return ds.with_images(replace(im, split=canonical_split(im.split)) for im in ds.images)


def output_plan_for(ds: Dataset, format: str) -> OutputPlan:
    """The file names :func:`save_dataset` gives the images of ``ds`` in ``format``, and the renamed
    ones: unique per split for YOLO and COCO (``images/<split>/``), over the whole set for VOC (one
    ``JPEGImages/``)."""
    return output_plan(canonical_splits(ds).images, per_split=format != "voc")


def add_val_split(ds: Dataset, *, val: float = 0.1, seed: int = 0, progress: bool = False) -> Dataset:
    """``ds`` with a val split made from its train images (all images when it has no split), as
    ``lwb split`` makes one (:func:`~workbench.datasets.split.split_dataset`: near-duplicates kept
    together, every class in both where it can be, seeded); a test split is kept as it is. ``ds``
    itself when it has a val split already."""
    ds = canonical_splits(ds)
    if "val" in ds.splits:
        return ds

    pool = [k for k, im in enumerate(ds.images) if im.split in (None, "train")]
    if len(pool) < 2:
        raise InputError("at least 2 train images are needed to make a val split", field="--val-from",
                         value=len(pool))
    done = split_dataset(
        ds.with_images(ds.images[k] for k in pool),
        SplitSettings(val=val, test=0.0, seed=seed),
        progress=progress,
    )
    images = list(ds.images)
    for k, im in zip(pool, done.images):
        images[k] = im
    return replace(ds, images=tuple(images), info={**ds.info, "split": done.info["split"]})


def merge_datasets(*datasets: Dataset) -> tuple[Dataset, list[str]]:
    """Combine datasets into one, mapping classes by name; also return what was remapped.

    The merged class order is the first dataset's, then each new name in order of first appearance.
    Every class whose id changes and every class a dataset adds is named in the messages: nothing
    is reordered silently. Image paths are rebased onto the datasets' common folder; the same image
    in two datasets raises :class:`InputError`.
    """
    if not datasets:
        raise InputError("merge_datasets needs at least one dataset", field="datasets", value=0)
    classes: list[str] = []
    messages: list[str] = []
    for k, ds in enumerate(datasets, 1):
        new = [c for c in ds.classes if c not in classes]
        if k > 1 and new:
            messages.append(f"dataset {k} ({ds.root}) adds classes {new}")
        classes += new
        moved = [
            f"{c!r} {i} -> {classes.index(c)}" for i, c in enumerate(ds.classes) if classes.index(c) != i
        ]
        if moved:
            messages.append(f"dataset {k} ({ds.root}): class ids remapped by name: {', '.join(moved)}")
    root = Path(os.path.commonpath([str(ds.root.resolve()) for ds in datasets]))
    images: list[ImageAnnotation] = []
    seen: dict[str, int] = {}
    for k, ds in enumerate(datasets, 1):
        for im in ds.images:
            rel = Path(os.path.relpath(ds.root.resolve() / im.path, root)).as_posix()
            if rel in seen:
                raise InputError(
                    f"the same image is in datasets {seen[rel]} and {k}",
                    file=im.source,
                    field="path",
                    value=rel,
                )
            seen[rel] = k
            images.append(replace(im, path=rel))
    formats = {ds.format for ds in datasets}
    info = {"merged_from": [str(ds.root) for ds in datasets], "remapped": list(messages)}
    merged = Dataset(
        root, images, classes, format=formats.pop() if len(formats) == 1 else "internal", info=info
    )
    return merged, messages
