"""Dataset folder layouts found in the wild, detected from what is on disk or chosen by name.

==================  ======  ==================================================================
layout              format  what it looks like (the tools that write it)
==================  ======  ==================================================================
``voc-devkit``      voc     ``Annotations/*.xml``, ``JPEGImages/``, ``ImageSets/Main/<split>.txt``
                            (Pascal VOC, CVAT "PASCAL VOC 1.1")
``split-dirs``      voc     ``annotations/`` (or ``annots/``) with XML, beside ``images/``
                    yolo    the same with darknet ``.txt`` files (and ``classes.txt``)
``side-by-side``    voc     ``x.xml`` beside ``x.jpg`` in one folder (LabelImg's default)
                    yolo    ``x.txt`` beside ``x.jpg`` with ``classes.txt`` / ``obj.names`` (LabelImg)
``ultralytics``     yolo    ``data.yaml``, ``images/<split>/`` and ``labels/<split>/`` (Ultralytics,
                            CVAT "Ultralytics YOLO"); Roboflow's ``train/images``, ``valid/labels``
                            with ``train: ../train/images``; a pickled ``labels.cache`` is never read
``darknet``         yolo    ``obj.data`` + ``obj.names`` + ``train.txt`` image lists, labels beside
                            the images (CVAT "YOLO 1.1", AlexeyAB darknet)
``label-studio``    yolo    ``classes.txt``, ``notes.json``, ``images/``, ``labels/`` (Label Studio)
``coco``            coco    an instances JSON file, or ``annotations/*.json`` beside images, or
                            Roboflow's ``train/``, ``valid/`` each with ``_annotations.coco.json``
``cvat-xml``        cvat    ``annotations.xml`` + ``images/`` (CVAT "CVAT for images 1.1"; read only)
==================  ======  ==================================================================

Also here: the small helpers every reader shares (image listing, finding a class file, which
split a COCO file's name says). The strict/lenient problem reporter is in :mod:`.reporting`, the
input files' readers in :mod:`.formats.inputs` and the writers' output names in
:mod:`.formats.output_names`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from workbench.core.errors import InputError

FORMATS = ("voc", "yolo", "coco")  # the formats the workbench writes (and reads)
READ_FORMATS = (*FORMATS, "cvat")  # and those it only reads
LAYOUTS: dict[str, tuple[str, ...]] = {  # layout -> formats it can hold (the first: when forced alone)
    "voc-devkit": ("voc",),
    "split-dirs": ("voc", "yolo"),
    "side-by-side": ("voc", "yolo"),
    "ultralytics": ("yolo",),
    "darknet": ("yolo",),
    "label-studio": ("yolo",),
    "coco": ("coco",),
    "cvat-xml": ("cvat",),
}
WRITE_LAYOUTS = ("voc-devkit", "split-dirs", "side-by-side", "ultralytics", "coco")
# Split names as tools spell them -> the names the workbench (and Ultralytics' data.yaml keys) use
SPLIT_ALIASES = {"valid": "val", "validation": "val"}
DEFAULT_LAYOUT = {"voc": "voc-devkit", "yolo": "ultralytics", "coco": "coco"}
IMAGE_SUFFIXES = frozenset(
    {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".gif", ".mpo", ".pgm", ".ppm", ".dng"}
)
ANNOTATION_DIRS = ("Annotations", "annotations", "annots", "Annots", "annotation")
IMAGE_DIRS = ("JPEGImages", "images", "Images", "imgs", "img")
CLASS_FILES = ("classes.txt", "obj.names", "labels.txt", "classes.names")
DARKNET_LISTS = ("train.txt", "valid.txt", "val.txt", "test.txt")

_LOOKED_FOR = (
    "a VOC devkit (Annotations/ + JPEGImages/), an Ultralytics tree (data.yaml, or images/ + labels/), "
    "a darknet obj.data, annotations/ or annots/ + images/, a COCO instances JSON, a CVAT annotations.xml, "
    "or .xml/.txt files beside the images"
)


def canonical_split(name: str | None) -> str | None:
    """``valid`` (Roboflow, darknet) and ``validation`` -> ``val``; other names unchanged."""
    return None if name is None else SPLIT_ALIASES.get(name.lower(), name)


_SPLIT_RE = re.compile(r"(?:^|[_\-.])(train|val|valid|validation|test)(?:\d*)(?:$|[_\-.])")


@dataclass(frozen=True)
class Layout:
    """Where a dataset's parts are. ``root`` is the folder image paths are relative to.

    ``annotations`` is the annotation folder (VOC, darknet txt, Label Studio's ``labels/``), the
    ``data.yaml`` (Ultralytics; None when there is none), darknet's ``obj.data`` (None when only its
    lists are there), CVAT's ``annotations.xml`` or the COCO JSON file or folder; ``images`` the image
    folder (None when the format's files say where the images are).
    """

    name: str
    format: str
    root: Path
    annotations: Path | None
    images: Path | None


def is_image(path: Path) -> bool:
    return path.suffix.lower() in IMAGE_SUFFIXES


def list_images(folder: Path, *, recursive: bool = True) -> list[Path]:
    """Image files under ``folder`` in sorted path order (hidden files skipped)."""
    if not folder.is_dir():
        return []
    it = folder.rglob("*") if recursive else folder.iterdir()
    return sorted(p for p in it if is_image(p) and not p.name.startswith(".") and p.is_file())


def posix_relative(path: Path, root: Path) -> str:
    """``path`` relative to ``root`` in POSIX form (``..`` where it lies outside, never resolved)."""
    import os

    return Path(os.path.relpath(path, root)).as_posix()


def find_class_file(*folders: Path | None) -> Path | None:
    for folder in folders:
        if folder is None:
            continue
        for name in CLASS_FILES:
            if (folder / name).is_file():
                return folder / name
    return None


def _first_dir(base: Path, names: tuple[str, ...]) -> Path | None:
    return next((base / n for n in names if (base / n).is_dir()), None)


def _yaml_in(folder: Path) -> Path | None:
    for name in ("data.yaml", "data.yml", "dataset.yaml", "dataset.yml"):
        if (folder / name).is_file():
            return folder / name
    return None


def _has_suffix(folder: Path, suffix: str, *, recursive: bool = False) -> bool:
    it = folder.rglob(f"*{suffix}") if recursive else folder.glob(f"*{suffix}")
    return any(p.is_file() and p.name not in CLASS_FILES for p in it)


def _head(path: Path, size: int = 1 << 16) -> bytes:
    """The first ``size`` bytes of a regular file (b"" for anything else: a FIFO would block)."""
    try:
        if not path.is_file():
            return b""
        with path.open("rb") as fh:
            return fh.read(size)
    except OSError:
        return b""


def looks_like_coco(path: Path) -> bool:
    if path.name == "notes.json":  # Label Studio's YOLO export: {"categories": [...], "info": {...}}
        return False
    head = _head(path)
    return b'"images"' in head or b'"annotations"' in head or b'"categories"' in head


def looks_like_cvat(path: Path) -> bool:
    """A CVAT XML export: an ``<annotations>`` root holding ``<version>``, ``<meta>`` or ``<image>``."""
    head = _head(path)
    return b"<annotations" in head and any(t in head for t in (b"<version>", b"<meta>", b"<image "))


def darknet_data_file(folder: Path) -> Path | None:
    """darknet's ``obj.data`` (``names = ...``, ``train = ...``) in ``folder``, or another ``*.data``."""
    files = sorted(folder.glob("*.data"), key=lambda p: (p.name != "obj.data", p.name))
    for path in files:
        head = _head(path, 1 << 14).decode("utf-8", "replace")
        keys = {line.split("=", 1)[0].strip().lower() for line in head.splitlines() if "=" in line}
        if "train" in keys or "names" in keys:
            return path
    return None


def _darknet_lists(folder: Path) -> bool:
    """``train.txt`` (and friends) listing images, beside ``obj.names``: darknet without ``obj.data``."""
    if find_class_file(folder) is None:
        return False
    for name in DARKNET_LISTS:
        first = _head(folder / name, 4096).decode("utf-8", "replace").strip().splitlines()[:1]
        if first and is_image(Path(first[0].strip())):
            return True
    return False


def _yolo_candidates(src: Path) -> list[Layout]:
    found: list[Layout] = []
    yaml_file = _yaml_in(src)
    if yaml_file is not None:
        found.append(Layout("ultralytics", "yolo", src, yaml_file, src / "images"))
    data_file = darknet_data_file(src)
    if data_file is not None:
        found.append(Layout("darknet", "yolo", src, data_file, None))
    if (src / "labels").is_dir() and (src / "notes.json").is_file():
        found.append(Layout("label-studio", "yolo", src, src / "labels", src / "images"))
    if yaml_file is None and (src / "images").is_dir() and (src / "labels").is_dir():
        found.append(Layout("ultralytics", "yolo", src, None, src / "images"))
    if data_file is None and _darknet_lists(src):
        found.append(Layout("darknet", "yolo", src, None, None))
    return found


def split_from_name(path: Path) -> str | None:
    """``instances_train2017.json`` -> train; Roboflow's ``valid/_annotations.coco.json`` -> val."""
    for text in (path.stem, path.parent.name):
        match = _SPLIT_RE.search(f"_{text.lower()}_")
        if match:
            return {"valid": "val", "validation": "val"}.get(match.group(1), match.group(1))
    return None


def split_folder_files(folder: Path) -> list[Path]:
    """Roboflow's export: ``train/``, ``valid/``, ``test/`` each holding ``_annotations.coco.json``
    beside its images. The COCO files in the sub-folders of ``folder`` whose name says a split."""
    subs = sorted(d for d in folder.iterdir() if d.is_dir()) if folder.is_dir() else []
    return [p for d in subs if _SPLIT_RE.search(f"_{d.name.lower()}_")
            for p in sorted(d.glob("*.json")) if looks_like_coco(p)]


def _coco_split_folders(src: Path) -> bool:
    return bool(split_folder_files(src))


def _candidates(src: Path) -> list[Layout]:
    """Every layout ``src`` could be, most specific first."""
    found: list[Layout] = []
    for base in (src, *sorted(p for p in src.iterdir() if p.is_dir())):
        if (base / "Annotations").is_dir() and (base / "JPEGImages").is_dir():
            found.append(Layout("voc-devkit", "voc", base, base / "Annotations", base / "JPEGImages"))
    if looks_like_cvat(src / "annotations.xml"):
        images = src / "images" if (src / "images").is_dir() else src
        found.append(Layout("cvat-xml", "cvat", src, src / "annotations.xml", images))
    found += _yolo_candidates(src)
    ann, img = _first_dir(src, ANNOTATION_DIRS), _first_dir(src, IMAGE_DIRS)
    if ann is not None and img is not None:
        if _has_suffix(ann, ".xml", recursive=True):
            found.append(Layout("split-dirs", "voc", src, ann, img))
        if _has_suffix(ann, ".txt", recursive=True):
            found.append(Layout("split-dirs", "yolo", src, ann, img))
    if ann is not None and any(looks_like_coco(p) for p in ann.glob("*.json")):
        found.append(Layout("coco", "coco", src, ann, None))
    if any(looks_like_coco(p) for p in src.glob("*.json") if p.name != "notes.json"):
        # an annotations/ folder (ours, COCO's own) has its images beside it: its parent is the root
        root = src.parent if src.name.lower() == "annotations" else src
        found.append(Layout("coco", "coco", root, src, None))
    elif _coco_split_folders(src):  # Roboflow's COCO export: train/, valid/, test/ each with its JSON
        found.append(Layout("coco", "coco", src, src, None))
    if list_images(src, recursive=False):
        if _has_suffix(src, ".xml"):
            found.append(Layout("side-by-side", "voc", src, src, src))
        if _has_suffix(src, ".txt") and find_class_file(src) is not None:
            found.append(Layout("side-by-side", "yolo", src, src, src))
    return found


def _check_choice(value: str | None, valid: tuple[str, ...] | list[str], what: str) -> None:
    if value is not None and value not in valid:
        raise InputError(f"{what} must be one of {', '.join(valid)}", field=what, value=value)


def describe(found: Layout) -> str:
    """``'ultralytics' (yolo)``: a layout as messages name it."""
    return f"{found.name!r} ({found.format})"


def detect_layout(src: str | Path, *, format: str | None = None, layout: str | None = None) -> Layout:
    """The layout of ``src`` (a folder, a ``data.yaml``, an ``obj.data``, a COCO JSON or a CVAT XML),
    optionally forced by name.

    ``format`` and ``layout`` narrow the choice; when nothing matches, the error lists what was
    looked for, what would be detected without them, and which subfolders hold a dataset when
    ``src`` is the folder above one (Roboflow's ``train/``, ``valid/``).
    """
    _check_choice(format, READ_FORMATS, "format")
    _check_choice(layout, list(LAYOUTS), "layout")
    src = Path(src)
    if not src.exists():
        raise InputError("dataset path does not exist", file=src, show_value=False)
    if src.is_file():
        return _file_layout(src, format, layout)
    found = _candidates(src)
    options = [
        c for c in found if (format is None or c.format == format) and (layout is None or c.name == layout)
    ]
    if options:
        return options[0]
    wanted = " ".join(p for p in (layout and f"layout {layout!r}", format and f"format {format!r}") if p)
    if layout is not None:
        forced = _forced_layout(src, layout, format)
        if forced is not None:
            return forced
    if found:  # something else is here: say what, rather than only what was looked for
        raise InputError(
            f"no {wanted} dataset found; without --layout/--format it is detected as {describe(found[0])}",
            file=src,
            show_value=False,
        )
    raise InputError(
        f"no {wanted + ' ' if wanted else ''}dataset found. Looked for {_LOOKED_FOR}{_inside(src)}",
        file=src,
        show_value=False,
    )


def _inside(src: Path) -> str:
    """``src`` is the folder above a dataset (Roboflow's export root holding train/, valid/): say where."""
    held = []
    for sub in sorted(p for p in src.iterdir() if p.is_dir() and not p.name.startswith(".")):
        try:
            found = _candidates(sub)
        except OSError:
            continue
        if found:
            held.append(f"{sub.name}/ ({found[0].name}, {found[0].format})")
    if not held:
        return ""
    return (f". These subfolders hold a dataset: {', '.join(held[:8])}{' ...' if len(held) > 8 else ''}; "
            "pass one of them (or its data.yaml / JSON file) as SRC")


def _forced_layout(src: Path, layout: str, format: str | None) -> Layout | None:
    """A layout named by the user where auto-detection found nothing (e.g. a folder with no labels yet)."""
    fmt = format or LAYOUTS[layout][0]
    if fmt not in LAYOUTS[layout]:
        raise InputError(
            f"layout {layout!r} holds only {', '.join(LAYOUTS[layout])}", field="format", value=fmt
        )
    if layout == "side-by-side":
        return Layout(layout, fmt, src, src, src)
    if layout in ("ultralytics", "label-studio") and (src / "images").is_dir():
        annotations = _yaml_in(src) if layout == "ultralytics" else src / "labels"
        return Layout(layout, fmt, src, annotations, src / "images")
    return None


def _file_layout(src: Path, format: str | None, layout: str | None) -> Layout:
    suffix = src.suffix.lower()
    if suffix in (".yaml", ".yml") and format in (None, "yolo") and layout in (None, "ultralytics"):
        return Layout("ultralytics", "yolo", src.parent, src, None)
    if suffix == ".data" and format in (None, "yolo") and layout in (None, "darknet"):
        return Layout("darknet", "yolo", src.parent, src, None)
    if suffix == ".json" and format in (None, "coco") and layout in (None, "coco"):
        root = src.parent.parent if src.parent.name.lower() == "annotations" else src.parent
        return Layout("coco", "coco", root, src, None)
    cvat = format in (None, "cvat") and layout in (None, "cvat-xml")
    if suffix == ".xml" and cvat and looks_like_cvat(src):
        images = src.parent / "images" if (src.parent / "images").is_dir() else src.parent
        return Layout("cvat-xml", "cvat", src.parent, src, images)
    raise InputError(
        "expected a dataset folder, a YOLO data.yaml, a darknet obj.data, a COCO .json or a CVAT XML file",
        file=src,
        show_value=False,
    )
