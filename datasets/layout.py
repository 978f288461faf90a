"""Dataset folder layouts found in the wild, detected from what is on disk or chosen by name.

==================  ======  ==================================================================
layout              format  what it looks like
==================  ======  ==================================================================
``voc-devkit``      voc     ``Annotations/*.xml``, ``JPEGImages/``, ``ImageSets/Main/<split>.txt``
``split-dirs``      voc     ``annotations/`` (or ``annots/``) with XML, beside ``images/``
                    yolo    the same with darknet ``.txt`` files (and ``classes.txt``)
``side-by-side``    voc     ``x.xml`` beside ``x.jpg`` in one folder (LabelImg's default)
                    yolo    ``x.txt`` beside ``x.jpg`` with ``classes.txt`` / ``obj.names``
``ultralytics``     yolo    ``data.yaml``, ``images/<split>/`` and ``labels/<split>/``
``coco``            coco    an instances JSON file, or ``annotations/*.json`` beside images
==================  ======  ==================================================================

Also here: the small helpers every reader shares (image listing, class files, the strict/lenient
problem reporter).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.errors import InputError

from .findings import CODES, Findings, Severity, class_name_problem, report_or_raise

FORMATS = ("voc", "yolo", "coco")
LAYOUTS: dict[str, tuple[str, ...]] = {  # layout -> formats it can hold
    "voc-devkit": ("voc",),
    "split-dirs": ("voc", "yolo"),
    "side-by-side": ("voc", "yolo"),
    "ultralytics": ("yolo",),
    "coco": ("coco",),
}
DEFAULT_LAYOUT = {"voc": "voc-devkit", "yolo": "ultralytics", "coco": "coco"}
IMAGE_SUFFIXES = frozenset(
    {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".gif", ".mpo", ".pgm", ".ppm", ".dng"}
)
ANNOTATION_DIRS = ("Annotations", "annotations", "annots", "Annots", "annotation")
IMAGE_DIRS = ("JPEGImages", "images", "Images", "imgs", "img")
CLASS_FILES = ("classes.txt", "obj.names", "labels.txt", "classes.names")

_LOOKED_FOR = (
    "a VOC devkit (Annotations/ + JPEGImages/), an Ultralytics tree (data.yaml, or images/ + labels/), "
    "annotations/ or annots/ + images/, a COCO instances JSON, or .xml/.txt files beside the images"
)


@dataclass(frozen=True)
class Layout:
    """Where a dataset's parts are. ``root`` is the folder image paths are relative to.

    ``annotations`` is the annotation folder (VOC, darknet txt), the ``data.yaml`` (Ultralytics; None
    when there is none) or the COCO JSON file or folder; ``images`` the image folder (None when the
    format's files say where the images are).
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


def read_class_file(path: Path) -> list[str]:
    """One class name a line (darknet ``obj.names``, ``classes.txt``); blank lines ignored."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the class list ({exc})", file=path, show_value=False) from None
    names = [line.strip() for line in text.splitlines() if line.strip()]
    for i, name in enumerate(names):
        problem = class_name_problem(name)
        if problem:
            raise InputError(problem, file=path, field=f"names[{i}]", value=name)
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise InputError("class names must be unique", file=path, field="names", value=dupes)
    return names


def find_class_file(*folders: Path | None) -> Path | None:
    for folder in folders:
        if folder is None:
            continue
        for name in CLASS_FILES:
            if (folder / name).is_file():
                return folder / name
    return None


class Reporter:
    """Strict or lenient problem handling shared by the readers.

    Fatal codes raise :class:`InputError` when reading strictly (``findings is None``) and are recorded
    otherwise. Non-fatal codes (a size read from the header, a polygon turned into its box) never
    raise; they are recorded when collecting and always counted in ``notes``, so that ``lwb convert``
    can say what it converted.
    """

    def __init__(self, findings: Findings | None) -> None:
        self.findings = findings
        self.notes: Counter[str] = Counter()

    def problem(
        self,
        code: str,
        message: str,
        *,
        file: Path | str | None,
        field: str | None = None,
        value: Any = None,
        object_index: int | None = None,
    ) -> None:
        file_s = None if file is None else str(file)
        self.notes[code] += 1
        if CODES[code][0] is Severity.FATAL:
            report_or_raise(
                self.findings, code, message, file=file_s, field=field, value=value, object_index=object_index
            )
        elif self.findings is not None:
            self.findings.add(
                code, file=file_s, object_index=object_index, field=field, value=value, message=message
            )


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


def looks_like_coco(path: Path) -> bool:
    try:
        with path.open("rb") as fh:
            head = fh.read(1 << 16)
    except OSError:
        return False
    return b'"images"' in head or b'"annotations"' in head or b'"categories"' in head


def _candidates(src: Path) -> list[Layout]:
    """Every layout ``src`` could be, most specific first."""
    found: list[Layout] = []
    for base in (src, *sorted(p for p in src.iterdir() if p.is_dir())):
        if (base / "Annotations").is_dir() and (base / "JPEGImages").is_dir():
            found.append(Layout("voc-devkit", "voc", base, base / "Annotations", base / "JPEGImages"))
    yaml_file = _yaml_in(src)
    if yaml_file is not None or ((src / "images").is_dir() and (src / "labels").is_dir()):
        found.append(Layout("ultralytics", "yolo", src, yaml_file, src / "images"))
    ann, img = _first_dir(src, ANNOTATION_DIRS), _first_dir(src, IMAGE_DIRS)
    if ann is not None and img is not None:
        if _has_suffix(ann, ".xml", recursive=True):
            found.append(Layout("split-dirs", "voc", src, ann, img))
        if _has_suffix(ann, ".txt", recursive=True):
            found.append(Layout("split-dirs", "yolo", src, ann, img))
    if ann is not None and any(looks_like_coco(p) for p in ann.glob("*.json")):
        found.append(Layout("coco", "coco", src, ann, None))
    if any(looks_like_coco(p) for p in src.glob("*.json")):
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


def detect_layout(src: str | Path, *, format: str | None = None, layout: str | None = None) -> Layout:
    """The layout of ``src`` (a folder, a ``data.yaml`` or a COCO JSON), optionally forced by name.

    ``format`` and ``layout`` narrow the choice; when nothing matches, the error lists what was
    looked for.
    """
    _check_choice(format, FORMATS, "format")
    _check_choice(layout, list(LAYOUTS), "layout")
    src = Path(src)
    if not src.exists():
        raise InputError("dataset path does not exist", file=src, show_value=False)
    if src.is_file():
        return _file_layout(src, format, layout)
    options = [
        c
        for c in _candidates(src)
        if (format is None or c.format == format) and (layout is None or c.name == layout)
    ]
    if options:
        return options[0]
    wanted = " ".join(p for p in (layout and f"layout {layout!r}", format and f"format {format!r}") if p)
    if layout is not None:
        forced = _forced_layout(src, layout, format)
        if forced is not None:
            return forced
    raise InputError(
        f"no {wanted + ' ' if wanted else ''}dataset found. Looked for {_LOOKED_FOR}",
        file=src,
        show_value=False,
    )


def _forced_layout(src: Path, layout: str, format: str | None) -> Layout | None:
    """A layout named by the user where auto-detection found nothing (e.g. a folder with no labels yet)."""
    fmt = format or LAYOUTS[layout][0]
    if fmt not in LAYOUTS[layout]:
        raise InputError(
            f"layout {layout!r} holds only {', '.join(LAYOUTS[layout])}", field="format", value=fmt
        )
    if layout == "side-by-side":
        return Layout(layout, fmt, src, src, src)
    if layout == "ultralytics" and (src / "images").is_dir():
        return Layout(layout, fmt, src, _yaml_in(src), src / "images")
    return None


def _file_layout(src: Path, format: str | None, layout: str | None) -> Layout:
    suffix = src.suffix.lower()
    if suffix in (".yaml", ".yml") and format in (None, "yolo") and layout in (None, "ultralytics"):
        return Layout("ultralytics", "yolo", src.parent, src, None)
    if suffix == ".json" and format in (None, "coco") and layout in (None, "coco"):
        root = src.parent.parent if src.parent.name.lower() == "annotations" else src.parent
        return Layout("coco", "coco", root, src, None)
    raise InputError(
        "expected a dataset folder, a YOLO data.yaml or a COCO .json file", file=src, show_value=False
    )


def progress_bar(items: Any, *, desc: str, enabled: bool, unit: str = "file") -> Any:
    """``items``, with a tqdm bar when ``enabled`` and stderr is a terminal (never in logs, as in
    ``lwb validate``). The CLIs turn it on; the library's default is off."""
    if not enabled:
        return items
    from tqdm import tqdm

    return tqdm(items, desc=desc, unit=unit, leave=False, dynamic_ncols=True, disable=None)


def load_json(path: Path, reporter: Reporter) -> Any:
    """The parsed file, or None after a ``file_unparsable`` finding (bad JSON, nesting too deep...)."""
    from workbench.json_input import read_json

    try:
        return read_json(path)
    except InputError as exc:
        reporter.problem("file_unparsable", exc.reason, file=path)
        return None


def output_names(images: Any) -> list[str]:
    """Each image's file name inside a writer's image folder, unique, in the images' order.

    A leading image-folder name (``images/``, ``JPEGImages/``) and then a leading split folder
    (``train/`` for an image of split ``train``) are dropped, so ``images/train/x.jpg`` becomes
    ``x.jpg``; where that makes two names clash, the split folder is kept. What remains is still
    untrusted (``../x.jpg``): writers pass it through :func:`workbench.io_utils.safe_join`.
    """
    from pathlib import PurePosixPath

    short, long = [], []
    for im in images:
        parts = PurePosixPath(im.path).parts
        if len(parts) > 1 and parts[0] in IMAGE_DIRS:
            parts = parts[1:]
        long.append("/".join(parts))
        if len(parts) > 1 and im.split is not None and parts[0] == im.split:
            parts = parts[1:]
        short.append("/".join(parts))
    stems = Counter(str(PurePosixPath(n).with_suffix("")) for n in short)
    names = [s if stems[str(PurePosixPath(s).with_suffix(""))] == 1 else lg for s, lg in zip(short, long)]
    seen: dict[str, str] = {}
    for im, name in zip(images, names):
        stem = str(PurePosixPath(name).with_suffix(""))
        if stem in seen:
            raise InputError(
                f"two images would get the same annotation file name (also {seen[stem]!r})",
                file=im.source,
                field="path",
                value=im.path,
            )
        seen[stem] = im.path
    return names
