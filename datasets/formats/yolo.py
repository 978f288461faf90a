"""YOLO labels as Ultralytics (and darknet) use them: reading and writing.

A label file holds one row per object, ``class cx cy w h``, normalised by the image size (read from
the image header, after EXIF orientation, as Ultralytics does). Reading also accepts:

* polygon rows ``class x1 y1 x2 y2 ...`` (segmentation exports): they become their bounding box,
  each one counted as ``polygon_converted``;
* pose rows when ``data.yaml`` has ``kpt_shape`` (the first four values are the box);
* an empty label file (an image without objects) and a missing one (Ultralytics treats that image
  as background too; it is reported as ``image_unlabeled``).

Classes come from ``data.yaml`` ``names`` (a list, or a dict ``{0: name, ...}``), else from darknet
``obj.names`` / ``classes.txt`` (Label Studio: ``classes.txt``, checked against ``notes.json``).
Splits come from ``train``/``val``/``test`` (folders, list files or lists of either), resolved as
Ultralytics' ``check_det_dataset`` resolves them (:func:`split_targets`: Roboflow's
``train: ../train/images`` is ``train/images`` beside the YAML); an error names every path tried.
When they all name the same images the dataset is unsplit (``train: images``, ``val: images``,
written for an unsplit set), or that split (``val: images/train``, written for a set without a val
split). darknet's ``obj.data`` and image lists are read by :mod:`.darknet`. An Ultralytics label
cache (``labels/train.cache``, a pickle) is never read: it is ignored beside the labels, and named
in an error where it is all that is left of them.

Writing: the flat ``images/<split>/``, ``labels/<split>/`` tree and a ``data.yaml`` that always has
the ``train`` and ``val`` Ultralytics requires (:func:`yaml_splits`).

YOLO files cannot hold the difficult, truncated and occluded flags nor any attribute: writing YOLO
drops them (VOC -> YOLO -> VOC gives back the boxes and classes, with flags reset to 0).
Coordinates are written with 6 decimals, as Ultralytics writes them.
"""

from __future__ import annotations

import math
import os
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import yaml

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box, xyxy_to_yolo, yolo_to_xyxy
from workbench.core.config import (
    dump_yaml,  # a class named 1e5 must read back as a string
    parse_yaml,  # the one safe YAML reader: no alias bombs, YAML 1.2 floats
)
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_write_text, link_or_copy, safe_join

from ..findings import Findings, class_name_problem
from ..imageinfo import read_image_info
from ..layout import DARKNET_LISTS, Layout, canonical_split, find_class_file, list_images, posix_relative
from ..reporting import Reporter, progress_bar
from .darknet import check_class_count, class_file, image_sources, label_path
from .inputs import read_class_file, read_text_file
from .labelstudio import label_studio_classes

SPLIT_KEYS = ("train", "val", "test")


# ---------------------------------------------------------------------------------------------- config
def read_data_yaml(path: Path) -> dict[str, Any]:
    try:
        cfg = parse_yaml(path.read_text(encoding="utf-8-sig"), file=path)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise InputError(f"cannot read the dataset YAML ({exc})", file=path, show_value=False) from None
    if not isinstance(cfg, dict):
        raise InputError("dataset YAML must be a mapping", file=path, value=type(cfg).__name__)
    return cfg


def _class_name(value: Any, path: Path, field: str) -> str:
    """One ``names`` entry as a class name: a string, or an integer (``names: [0, 1, 2]``, as
    Ultralytics accepts for digit classes); a boolean, null, float or a name with a control
    character is refused (YAML reads an unquoted ``no`` as False: "False" would become a class)."""
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    problem = class_name_problem(value, yaml=True)
    if problem:
        raise InputError(problem, file=path, field=field, value=value)
    return value


def names_from_yaml(names: Any, path: Path, nc: Any = None) -> list[str]:
    """``names`` as a list or as a dict ``{0: a, 1: b}`` (keys must be 0..n-1) -> ordered names."""
    if isinstance(names, dict):
        try:
            if any(isinstance(k, bool) for k in names):
                raise TypeError("a boolean key")
            keyed = {int(k): v for k, v in names.items()}
        except (TypeError, ValueError):
            raise InputError("names keys must be class ids", file=path, field="names", value=names) from None
        if sorted(keyed) != list(range(len(keyed))):
            raise InputError("names ids must be 0..n-1", file=path, field="names", value=sorted(keyed))
        result = [_class_name(keyed[i], path, f"names[{i}]") for i in range(len(keyed))]
    elif isinstance(names, list | tuple):
        result = [_class_name(n, path, f"names[{i}]") for i, n in enumerate(names)]
    else:
        raise InputError("names must be a list or a mapping", file=path, field="names", value=names)
    if nc is not None and nc != len(result):
        raise InputError(f"nc says {nc} classes but names has {len(result)}", file=path, field="nc", value=nc)
    if len(set(result)) != len(result):
        raise InputError("class names must be unique", file=path, field="names", value=result)
    return result


def _dataset_root(cfg: dict[str, Any], yaml_path: Path) -> Path:
    """``path`` from the YAML, relative to the YAML's folder; an absolute path from another machine
    (``/content/datasets/x``) that does not exist here falls back to the YAML's folder."""
    value = cfg.get("path")
    if not value:
        return yaml_path.parent
    root = Path(str(value)).expanduser()
    if not root.is_absolute():
        root = yaml_path.parent / root
    return root if root.is_dir() else yaml_path.parent


def split_targets(entry: Any, root: Path) -> list[tuple[Any, list[Path]]]:
    """Each folder or list file one ``train``/``val``/``test`` entry names, as Ultralytics resolves it.

    ``check_det_dataset``: a string is ``root / entry``, and when that does not exist and the entry
    starts with ``../`` (Roboflow's ``train: ../train/images``, written for a folder above the
    YAML), ``root / entry[3:]``; the items of a list are ``root / item``, with no second try.
    Returns ``[(item, [paths tried, the one to use last])]``.
    """
    if isinstance(entry, list | tuple):
        return [(item, [_under(root, item)]) for item in entry]
    tried = [_under(root, entry)]
    if not tried[0].exists() and str(entry).startswith("../"):
        tried.append(_under(root, str(entry)[3:]))
    return [(entry, tried)]


def _under(root: Path, item: Any) -> Path:
    target = Path(str(item)).expanduser()
    return target if target.is_absolute() else Path(os.path.normpath(root / target))


def _split_images(entry: Any, root: Path, yaml_path: Path, split: str, rep: Reporter) -> list[Path]:
    """Images named by one ``train``/``val``/``test`` entry: folder(s), list file(s), or a list of them."""
    images: list[Path] = []
    for item, tried in split_targets(entry, root):
        target = tried[-1]
        if target.is_dir():
            images += list_images(target)
        elif target.is_file() and target.suffix.lower() == ".txt":
            images += _list_file(target, root, rep)
        else:
            what = "is neither an image folder nor a .txt image list" if target.exists() else "does not exist"
            rep.problem(
                "field_invalid",
                f"split path {what} (tried {', then '.join(str(t) for t in tried)})",
                file=yaml_path,
                field=split,
                value=str(item),
            )
    return images


def _list_file(target: Path, root: Path, rep: Reporter) -> list[Path]:
    try:
        text = read_text_file(target, "image list")
    except InputError as exc:
        rep.problem("file_unparsable", exc.reason, file=target)
        return []
    images = []
    for line in text.splitlines():
        line = line.strip()
        if line:
            p = Path(line)
            images.append(p if p.is_absolute() else (target.parent if line.startswith("./") else root) / p)
    return images


def label_path_ultralytics(image: Path) -> Path:
    """Ultralytics' rule: the last ``images`` folder of the path becomes ``labels``, the suffix ``.txt``."""
    parts = list(image.parts)
    for i in range(len(parts) - 2, -1, -1):
        if parts[i] == "images":
            parts[i] = "labels"
            break
    return Path(*parts).with_suffix(".txt")


# ---------------------------------------------------------------------------------------------- reading
def _parse_row(line: str, file: Path, index: int, n_classes: int, kpt: bool, rep: Reporter) -> Any:
    """One row -> (class id, ``cx cy w h`` array) or None after reporting."""
    tokens = line.split()
    try:
        cls_f = float(tokens[0])
        values = np.array([float(t) for t in tokens[1:]], dtype=np.float64)
    except ValueError:
        rep.problem(
            "field_invalid",
            "row must hold numbers",
            file=file,
            field=f"line {index + 1}",
            value=line,
            object_index=index,
        )
        return None
    if not math.isfinite(cls_f) or cls_f != int(cls_f):
        rep.problem(
            "field_invalid",
            "class id must be an integer",
            file=file,
            field="class",
            value=tokens[0],
            object_index=index,
        )
        return None
    if not np.isfinite(values).all():
        rep.problem(
            "value_not_finite",
            "coordinate is not finite",
            file=file,
            field=f"line {index + 1}",
            value=line,
            object_index=index,
        )
        return None
    cls = int(cls_f)
    if not 0 <= cls < n_classes:
        rep.problem(
            "class_id_out_of_range",
            f"class id must be in 0..{n_classes - 1}",
            file=file,
            field="class",
            value=cls,
            object_index=index,
        )
        return None
    if kpt and len(values) >= 4:
        return cls, values[:4]
    if len(values) == 4:
        return cls, values
    if len(values) >= 6 and len(values) % 2 == 0:
        xs, ys = values[0::2], values[1::2]
        rep.problem(
            "polygon_converted",
            f"polygon of {len(xs)} points converted to its bounding box",
            file=file,
            field=f"line {index + 1}",
            object_index=index,
        )
        x1, x2, y1, y2 = xs.min(), xs.max(), ys.min(), ys.max()
        return cls, np.array([(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1])
    rep.problem(
        "field_invalid",
        "row must be 'class cx cy w h' or a polygon 'class x1 y1 x2 y2 x3 y3 ...'",
        file=file,
        field=f"line {index + 1}",
        value=line,
        object_index=index,
    )
    return None


def read_label_file(
    path: Path, width: int, height: int, classes: list[str], rep: Reporter, *, kpt: bool = False
) -> list[ObjectAnnotation]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        rep.problem("file_unparsable", f"cannot read the label file ({exc})", file=path)
        return []
    rows = [line for line in text.splitlines() if line.strip()]
    objects = []
    for index, line in enumerate(rows):
        parsed = _parse_row(line, path, index, len(classes), kpt, rep)
        if parsed is not None:
            cls, cxcywh = parsed
            objects.append(
                ObjectAnnotation(classes[cls], Box.from_array(yolo_to_xyxy(cxcywh, width, height)))
            )
    return objects


def _read_image(
    image: Path, label: Path, root: Path, split: str | None, classes: list[str], rep: Reporter, kpt: bool
) -> ImageAnnotation | None:
    try:
        info = read_image_info(image)
    except InputError as exc:
        code = "image_missing" if not image.exists() else "image_undecodable"
        rep.problem(
            code, exc.reason, file=label if label.is_file() else image, field="image", value=str(image)
        )
        return None
    if label.is_file():
        objects = read_label_file(label, info.width, info.height, classes, rep, kpt=kpt)
        source = str(label)
    else:
        rep.problem(
            "image_unlabeled", "image has no label file (read as an image without objects)", file=image
        )
        objects, source = [], None
    return ImageAnnotation(
        path=posix_relative(image, root),
        width=info.width,
        height=info.height,
        objects=objects,
        channels=info.channels,
        split=split,
        source=source,
    )


def _image_sources(
    layout: Layout, rep: Reporter
) -> tuple[Path, dict[str, Any], list[tuple[str | None, Path]]]:
    """(root, yaml config or obj.data entries, [(split, image)]) for any YOLO layout."""
    if layout.name == "ultralytics" and layout.annotations is not None:
        return _yaml_sources(layout.annotations, rep)
    if layout.name == "darknet":
        data, sources = image_sources(layout, rep)
        return layout.root, data, sources
    root = layout.root
    assert layout.images is not None
    if not layout.images.is_dir():
        raise InputError(
            "no images/ folder: a Label Studio YOLO export holds images only when exported with them; put "
            "the images in images/" if layout.name == "label-studio" else "image folder does not exist",
            file=layout.images, show_value=False)
    if layout.name in ("ultralytics", "label-studio"):
        subdirs = sorted(d for d in layout.images.iterdir() if d.is_dir())
        if subdirs and not list_images(layout.images, recursive=False):
            return root, {}, [(canonical_split(d.name), p) for d in subdirs for p in list_images(d)]
    return root, {}, [(None, p) for p in list_images(layout.images, recursive=layout.name != "side-by-side")]


def _yaml_sources(
    yaml_path: Path, rep: Reporter
) -> tuple[Path, dict[str, Any], list[tuple[str | None, Path]]]:
    cfg = read_data_yaml(yaml_path)
    if "val" not in cfg and "validation" in cfg:  # Ultralytics renames it too
        cfg["val"] = cfg.pop("validation")
    root = _dataset_root(cfg, yaml_path)
    per_split = {s: _split_images(cfg[s], root, yaml_path, s, rep) for s in SPLIT_KEYS if cfg.get(s)}
    folders = [tried[-1].absolute() for s in per_split for _, tried in split_targets(cfg[s], root)
               if tried[-1].is_dir()]
    here = root.absolute()  # a relative YAML path beside absolute entries: compare them as absolute
    outside = [f for f in folders if f != here and here not in f.parents]
    if outside:  # `train: ../other/images` that exists: image paths stay relative, without `..`
        root = Path(os.path.commonpath([here, *outside]))
    lists = [sorted(v) for v in per_split.values()]
    if len(lists) > 1 and all(v == lists[0] for v in lists):
        # `train: images, val: images` is an unsplit set; `train: images/train, val: images/train` (ours,
        # for a source without a val split) is the train split lent to val
        first = next(iter(per_split))
        named = canonical_split(Path(str(cfg[first])).name) if isinstance(cfg[first], str) else None
        return root, cfg, [(named if named in SPLIT_KEYS else None, p) for p in lists[0]]
    return root, cfg, [(s, p) for s, paths in per_split.items() for p in paths]


def _label_for(layout: Layout, image: Path) -> Path:
    if layout.name in ("ultralytics", "label-studio"):
        return label_path_ultralytics(image)
    if layout.name == "darknet":
        return label_path(image)
    if layout.name == "side-by-side":
        return image.with_suffix(".txt")
    assert layout.images is not None and layout.annotations is not None
    return (layout.annotations / image.relative_to(layout.images)).with_suffix(".txt")


def _classes(layout: Layout, cfg: dict[str, Any], root: Path, given: list[str] | None) -> list[str]:
    if given is not None:
        return given
    if layout.name == "ultralytics" and "names" in cfg:
        assert layout.annotations is not None
        return names_from_yaml(cfg["names"], layout.annotations, cfg.get("nc"))
    if layout.name == "darknet":
        named = class_file(layout, cfg)
        names = read_class_file(named) if named is not None else _class_file_names(layout, root)
        check_class_count(layout, cfg, names)
        return names
    if layout.name == "label-studio":
        return label_studio_classes(root)
    return _class_file_names(layout, root)


def _class_file_names(layout: Layout, root: Path) -> list[str]:
    labels_dir = root / "labels" if layout.name == "ultralytics" else layout.annotations
    class_file = find_class_file(root, labels_dir, layout.images)
    if class_file is None:
        raise InputError(
            "no class names found: looked for data.yaml 'names', obj.names and classes.txt"
            " (or pass the class list explicitly)",
            file=root,
            show_value=False,
        )
    return read_class_file(class_file)


def read_yolo(
    layout: Layout,
    *,
    classes: list[str] | None = None,
    findings: Findings | None = None,
    progress: bool = False,
) -> Dataset:
    """Read a YOLO dataset in the ``ultralytics``, ``darknet``, ``label-studio``, ``split-dirs`` or
    ``side-by-side`` layout."""
    rep = Reporter(findings)
    root, cfg, sources = _image_sources(layout, rep)
    class_list = _classes(layout, cfg, root, classes)
    kpt = layout.name == "ultralytics" and "kpt_shape" in cfg
    images: list[ImageAnnotation] = []
    seen: set[Path] = set()
    listed: list[tuple[str | None, Path, Path]] = []
    for split, image in sources:
        key = image.resolve()
        if key in seen:
            rep.notes["split_overlap"] += 1
            continue
        seen.add(key)
        listed.append((split, image, _label_for(layout, image)))
    _check_label_caches([label for _, _, label in listed], rep)
    for split, image, label in progress_bar(listed, desc="reading YOLO", enabled=progress):
        im = _read_image(image, label, root, split, class_list, rep, kpt)
        if im is not None:
            images.append(im)
    _report_orphans(layout, root, {label.resolve() for _, _, label in listed}, rep)
    info = {"layout": layout.name, "source": str(layout.annotations or root), "notes": dict(rep.notes)}
    return Dataset(root, images, class_list, format="yolo", info=info)


def _check_label_caches(labels: list[Path], rep: Reporter) -> None:
    """Ultralytics' ``labels.cache`` (``<label folder>.cache``) is a pickle: it is never read, since
    unpickling a file can run any code. Beside the .txt labels it is ignored (counted); where it is all
    that is left of the labels, that is said, naming it."""
    by_folder: dict[Path, list[Path]] = {}
    for label in labels:
        by_folder.setdefault(label.parent, []).append(label)
    for folder, files in by_folder.items():
        cache = folder.with_suffix(".cache")  # Ultralytics: Path(label_files[0]).parent.with_suffix(".cache")
        if not cache.is_file():
            continue
        if any(f.is_file() for f in files):
            rep.notes["label_cache_ignored"] += 1
            continue
        rep.problem(
            "file_unparsable",
            f"the only labels of these {len(files)} images are in Ultralytics' label cache, a pickle, which "
            "is never read (unpickling a file can run any code); put the .txt label files it was made from "
            f"in {folder}",
            file=cache,
        )


def _report_orphans(layout: Layout, root: Path, used: set[Path], rep: Reporter) -> None:
    if layout.name == "side-by-side":
        files = sorted(root.glob("*.txt"))
    else:
        folders = {label.parent for label in used}
        if layout.name in ("ultralytics", "label-studio"):
            folders.add((root / "labels").resolve())
        elif layout.name != "darknet" and layout.annotations is not None:
            folders.add(layout.annotations.resolve())
        files = sorted({p for f in folders if f.is_dir() for p in f.rglob("*.txt")})
    skip = {"classes.txt", "obj.names", "labels.txt", *DARKNET_LISTS}
    for path in files:
        if path.name not in skip and path.resolve() not in used:
            rep.problem("label_orphan", "label file has no image (left out)", file=path)


# ---------------------------------------------------------------------------------------------- writing
def yolo_rows(im: ImageAnnotation, classes: tuple[str, ...]) -> str:
    """The label file text of one image: ``class cx cy w h`` with 6 decimals (empty for no objects)."""
    if not im.objects:
        return ""
    if im.width <= 0 or im.height <= 0:
        raise InputError(
            "YOLO needs the image size to normalise boxes",
            file=im.source,
            field="size",
            value=f"{im.width}x{im.height}",
        )
    boxes = xyxy_to_yolo(np.stack([o.box.to_array() for o in im.objects]), im.width, im.height)
    lines = []
    for obj, (cx, cy, w, h) in zip(im.objects, boxes):
        if obj.class_name not in classes:
            raise InputError(
                "class name is not in the class list", file=im.source, field="name", value=obj.class_name
            )
        lines.append(f"{classes.index(obj.class_name)} {cx:.6f} {cy:.6f} {w:.6f} {h:.6f}")
    return "\n".join(lines) + "\n"


def yaml_splits(splits: list[str] | tuple[str, ...]) -> tuple[dict[str, str], list[str]]:
    """The ``train``/``val``/``test`` entries of a data.yaml we write, and what each borrowed one means.

    Ultralytics (``check_det_dataset``) refuses a data.yaml without ``train:`` or ``val:``. A source
    with no validation split gets ``val`` = its train images (else its test images), one with no
    train split ``train`` = its val images; each such borrowing is returned as a sentence, for the
    YAML's header and the command's summary. An unsplit source names ``images`` twice.
    """
    if not splits:
        return {"train": "images", "val": "images"}, []
    have = {s: f"images/{s}" for s in SPLIT_KEYS if s in splits}
    notes = []
    if "val" not in have:
        lender = "train" if "train" in have else "test"
        notes.append(f"the source has no validation split: val names the {lender} images (metrics on them "
                     "say how well the model fits what it trained on; `lwb convert --val-from split` makes a "
                     "val split)")
        have["val"] = have[lender]
    if "train" not in have:
        notes.append("the source has no train split: train names the val images")
        have["train"] = have["val"]
    return {s: have[s] for s in SPLIT_KEYS if s in have}, notes


def _data_yaml(out: Path, classes: tuple[str, ...], splits: list[str]) -> str:
    # No `path:` key: the dataset is built beside OUT and renamed in, and may be moved later; without
    # one, Ultralytics (check_det_dataset) and our reader resolve splits from the YAML's own folder.
    cfg, notes = yaml_splits(splits)
    if splits:
        header = "".join(f"# Note: {n}.\n" for n in notes)
    else:
        header = "# Not split yet: train and val name the same images (run `lwb split` to make a val set).\n"
    cfg = {**cfg, "names": dict(enumerate(classes))}

    return header + dump_yaml(cfg)


_YOLO_OUT = {  # layout -> (image folder, label folder) inside OUT; split folders go below them
    "ultralytics": ("images", "labels"),
    "split-dirs": ("images", "annotations"),
    "side-by-side": ("", ""),
}


def _check_splits(ds: Dataset, layout: str) -> list[str]:
    splits = list(ds.splits)
    if splits and layout != "ultralytics":
        raise InputError("only the ultralytics layout can hold splits", field="layout", value=layout)
    unknown = [s for s in splits if s not in SPLIT_KEYS]
    if unknown:
        raise InputError(f"YOLO splits must be among {', '.join(SPLIT_KEYS)}", field="split", value=unknown)
    unassigned = [im.path for im in ds.images if im.split is None]
    if splits and unassigned:
        raise InputError(
            f"{len(unassigned)} images have no split while others do (first: {unassigned[0]!r});"
            " assign every image a split or none",
            field="split",
            show_value=False,
        )
    return splits


def write_yolo(
    ds: Dataset, out: Path, names: list[str], *, image_mode: str, layout: str, progress: bool = False
) -> Path:
    """Write ``ds`` as YOLO labels.

    ``ultralytics``: ``images/<split>/``, ``labels/<split>/`` and ``data.yaml``; ``split-dirs``:
    ``images/`` + ``annotations/`` + ``classes.txt``; ``side-by-side``: ``x.txt`` beside ``x.jpg`` +
    ``classes.txt`` (these two cannot hold splits).
    """
    if layout not in _YOLO_OUT:
        raise InputError(
            f"YOLO output layout must be one of {', '.join(_YOLO_OUT)}", field="layout", value=layout
        )
    splits = _check_splits(ds, layout)
    img_sub, lbl_sub = _YOLO_OUT[layout]
    for folder in (out / img_sub, out / lbl_sub):  # an empty dataset still reads back
        folder.mkdir(parents=True, exist_ok=True)
    for im, name in progress_bar(list(zip(ds.images, names)), desc="writing YOLO", enabled=progress):
        sub = im.split or ""
        source = im.source or im.path
        image_out = safe_join(out / img_sub / sub, name, source=source)
        label_out = safe_join(
            out / lbl_sub / sub, str(PurePosixPath(name).with_suffix(".txt")), source=source
        )
        src = ds.image_path(im)
        if not src.is_file():
            raise InputError("image file does not exist", file=src, field="path", value=im.path)
        text = yolo_rows(im, ds.classes)
        link_or_copy(src, image_out, image_mode)
        atomic_write_text(label_out, text)
    if layout == "ultralytics":
        atomic_write_text(out / "data.yaml", _data_yaml(out, ds.classes, splits))
    else:
        atomic_write_text(out / "classes.txt", "".join(f"{c}\n" for c in ds.classes))
    return out
