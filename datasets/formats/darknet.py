"""darknet's dataset files: ``obj.data``, ``obj.names`` and ``train.txt`` image lists.

CVAT's "YOLO 1.1" export and AlexeyAB's darknet use them::

    obj.data          classes = 2 / names = data/obj.names / train = data/train.txt / valid = ...
    obj.names         one class name a line
    train.txt         data/obj_train_data/a.jpg, one image a line
    obj_train_data/   a.jpg beside a.txt (``class cx cy w h``, as Ultralytics)

darknet runs from its own folder with the dataset in ``data/``, so the paths in these files start
with ``data/``. A relative path is looked for beside the file that names it, then one folder up
(the file lies in ``data/``), then without its leading ``data/`` (the archive was unpacked
anywhere else): the first that exists. An absolute path of another machine is looked for here by
its trailing part. The label of an image is darknet's: the image path with its last ``images/``
or ``JPEGImages/`` folder replaced by ``labels/``, or, without such a folder, the ``.txt`` beside
the image. Splits: ``train``, ``valid`` (-> ``val``) and ``test``; without ``obj.data``, the
lists ``train.txt``, ``valid.txt``, ``val.txt`` and ``test.txt`` beside ``obj.names``.
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath

from workbench.core.errors import InputError

from ..layout import DARKNET_LISTS, Layout, canonical_split, is_image
from ..reporting import Reporter
from .inputs import read_text_file

SPLIT_KEYS = {"train": "train", "valid": "val", "val": "val", "test": "test"}


def read_data_file(path: Path) -> dict[str, str]:
    """``key = value`` lines (``#`` starts a comment), keys lower-cased."""
    entries: dict[str, str] = {}
    for number, raw in enumerate(read_text_file(path, "darknet data file").splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if "=" not in line:
            raise InputError("darknet data lines are 'key = value'", file=path, field=f"line {number}",
                             value=raw.strip())
        key, value = (part.strip() for part in line.split("=", 1))
        entries[key.lower()] = value
    return entries


def resolve(text: str, base: Path) -> Path:
    """A path from a darknet file in folder ``base``: the first candidate that exists (see the module).

    An absolute path that does not exist here (``/home/me/darknet/data/obj/a.jpg``, written on the
    annotator's machine) is looked for under ``base`` by its trailing part (``obj/a.jpg``, then
    ``a.jpg``), as the other readers keep only the name of such a path.
    """
    path = Path(text.strip().replace("\\", "/"))
    if path.is_absolute():
        if path.exists():
            return path
        tails = [base / Path(*path.parts[i:]) for i in range(1, len(path.parts))]
        return next((c for c in tails if c.exists()), path)
    candidates = [base / path, base.parent / path]
    if len(path.parts) > 1 and path.parts[0] == "data":
        candidates.append(base / Path(*path.parts[1:]))
    return next((c for c in candidates if c.exists()), candidates[0])


def label_path(image: Path) -> Path:
    """darknet's ``replace_image_to_label``: ``images/`` or ``JPEGImages/`` -> ``labels/``, else beside."""
    parts = list(image.parts)
    for i in range(len(parts) - 2, -1, -1):
        if parts[i] in ("images", "JPEGImages"):
            parts[i] = "labels"
            return Path(*parts).with_suffix(".txt")
    return image.with_suffix(".txt")


def _list_images(path: Path, base: Path, rep: Reporter) -> list[Path]:
    try:
        text = read_text_file(path, "image list")
    except InputError as exc:
        rep.problem("file_unparsable", exc.reason, file=path)
        return []
    images = []
    for number, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        if not is_image(Path(line)):
            rep.problem("field_invalid", "image list lines must name image files", file=path,
                        field=f"line {number}", value=line)
            continue
        images.append(resolve(line, base))
    return images


def image_sources(layout: Layout, rep: Reporter) -> tuple[dict[str, str], list[tuple[str | None, Path]]]:
    """(``obj.data`` entries, [(split, image)]) of a darknet tree."""
    root = layout.root
    if layout.annotations is not None:
        data = read_data_file(layout.annotations)
        lists = [(SPLIT_KEYS[k], k, v) for k, v in data.items() if k in SPLIT_KEYS and v]
        base = layout.annotations.parent
        where = layout.annotations
    else:
        data = {}
        lists = [(canonical_split(PurePosixPath(n).stem), n, n) for n in DARKNET_LISTS
                 if (root / n).is_file()]
        base, where = root, root
    if not lists:
        raise InputError("no image list: darknet names its images in train.txt (obj.data's 'train = ...')",
                         file=where, field="train", show_value=False)
    sources: list[tuple[str | None, Path]] = []
    for split, key, value in lists:
        path = resolve(value, base)
        if not path.is_file():
            rep.problem("field_invalid", f"image list does not exist: tried {path}", file=where, field=key,
                        value=value)
            continue
        sources += [(split, image) for image in _list_images(path, path.parent, rep)]
    return data, sources


def class_file(layout: Layout, data: dict[str, str]) -> Path | None:
    """The class list ``obj.data`` names (``names = data/obj.names``), if it names one."""
    if "names" not in data or layout.annotations is None:
        return None
    path = resolve(data["names"], layout.annotations.parent)
    if not path.is_file():
        raise InputError(f"class list does not exist: tried {path}", file=layout.annotations, field="names",
                         value=data["names"])
    return path


def check_class_count(layout: Layout, data: dict[str, str], names: list[str]) -> None:
    """``classes = N`` in ``obj.data`` must be the number of names."""
    value = data.get("classes")
    if value is None:
        return
    if not value.isdigit() or int(value) != len(names):
        raise InputError(f"obj.data says classes = {value} but the class list has {len(names)} names",
                         file=layout.annotations, field="classes", value=value)
