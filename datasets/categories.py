"""COCO category identity through formats that cannot hold it, and classes that no object uses.

VOC and YOLO number classes by their position in ``classes.txt`` / ``data.yaml`` ``names`` (0..n-1)
and have no supercategory, so a COCO set whose category ids are 0..23 (Roboflow) or 1, 3, 7 (a
COCO subset) would come back from VOC or YOLO numbered 1..n with empty supercategories. Writing
VOC or YOLO from such a set therefore adds a sidecar beside ``classes.txt`` / ``data.yaml``:

    coco_categories.yaml     categories: [{id: 0, name: amenity, supercategory: none}, ...]

in class order. The VOC and YOLO readers take it back into ``Dataset.info["coco_categories"]``,
and the COCO writer uses it while the class list is unchanged. A separate file, because the files
other tools read must stay as they expect them: LabelImg (YOLO mode), darknet and CVAT read every
line of ``classes.txt`` as a class name, so a comment there would become a class; Ultralytics
ignores unknown ``data.yaml`` keys, but a VOC set has no ``data.yaml``. No tool reads this file,
and a YAML file cannot be mistaken for a COCO JSON by layout detection. The sidecar is written only
when it says something: categories numbered 1..n with no supercategory, what a new COCO file gets
anyway, need none.

A class no object uses (Roboflow writes its project's name as an unused category 0, the
supercategory of all the others) is reported by ``lwb validate`` as ``class_unused`` (info), and
:func:`drop_empty_classes` (``lwb convert --drop-empty-classes``) removes such classes.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

from workbench.core.annotations import Dataset
from workbench.core.config import dump_yaml, load_yaml
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_write_text

SIDECAR_NAME = "coco_categories.yaml"
_HEADER = (
    "# COCO categories of the dataset this one was converted from, in class order (written by Landmark\n"
    "# Workbench): `lwb convert --to coco` gives back these ids and supercategories. No other tool reads\n"
    "# this file; it is ignored when the class list no longer matches it.\n"
)


def coco_categories(ds: Dataset) -> list[dict[str, Any]] | None:
    """The COCO categories of ``ds`` in class order, when it carries ones that match its class list."""
    stored = ds.info.get("coco_categories")
    if not isinstance(stored, list | tuple):
        return None
    if [c.get("name") if isinstance(c, dict) else None for c in stored] != list(ds.classes):
        return None
    return [dict(c) for c in stored]


def _is_default(categories: list[dict[str, Any]]) -> bool:
    """Numbered 1..n without supercategories: what the COCO writer gives a new file anyway."""
    return all(c.get("id") == i + 1 and not c.get("supercategory") for i, c in enumerate(categories))


def write_sidecar(ds: Dataset, folder: Path) -> Path | None:
    """Write ``folder/coco_categories.yaml`` when ``ds`` has COCO categories a new file would not get."""
    categories = coco_categories(ds)
    if not categories or _is_default(categories):
        return None
    entries = [{"id": c["id"], "name": c["name"], "supercategory": c.get("supercategory", "")}
               for c in categories]
    path = Path(folder) / SIDECAR_NAME
    atomic_write_text(path, _HEADER + dump_yaml({"categories": entries}))
    return path


def read_sidecar(*folders: Path | None) -> list[dict[str, Any]] | None:
    """The categories of the first ``coco_categories.yaml`` in ``folders``; None when there is none.

    A file that is there but not as written is refused (``InputError`` naming the file and entry):
    it is input, and ignoring it would renumber the categories silently.
    """
    found = [Path(f) / SIDECAR_NAME for f in folders if f is not None]
    path = next((p for p in found if p.is_file()), None)
    if path is None:
        return None
    data = load_yaml(path)
    entries = data.get("categories") if isinstance(data, dict) else None
    if not isinstance(entries, list):
        raise InputError("must hold a list 'categories'", file=path, field="categories",
                         value=type(entries).__name__)
    seen: dict[int, int] = {}
    out = []
    for i, entry in enumerate(entries):
        cid = entry.get("id") if isinstance(entry, dict) else None
        if not (isinstance(cid, int) and not isinstance(cid, bool) and isinstance(entry.get("name"), str)):
            raise InputError("category needs an integer id and a name", file=path, field=f"categories[{i}]",
                             value=entry)
        if cid in seen:
            raise InputError(f"categories[{seen[cid]}] and categories[{i}] both have id {cid}", file=path,
                             field=f"categories[{i}].id", value=cid)
        seen[cid] = i
        out.append({"id": cid, "name": entry["name"], "supercategory": entry.get("supercategory", "")})
    return out


def with_sidecar(ds: Dataset, *folders: Path | None) -> Dataset:
    """``ds`` with the categories of a sidecar in ``folders`` (or ``ds.root``) in its info.

    Only a COCO source has categories of its own; a sidecar whose names are not the class list (a
    class renamed or added since) is kept in the info but not used by the COCO writer.
    """
    if ds.format == "coco" or "coco_categories" in ds.info:
        return ds
    categories = read_sidecar(*folders, ds.root)
    if categories is None:
        return ds
    return replace(ds, info={**ds.info, "coco_categories": categories})


def object_counts(ds: Dataset) -> Counter[str]:
    return Counter(o.class_name for im in ds.images for o in im.objects)


def empty_classes(ds: Dataset) -> list[str]:
    """The classes of ``ds`` that no object uses, in class order."""
    used = object_counts(ds)
    return [c for c in ds.classes if not used[c]]


def describe_class(ds: Dataset, name: str) -> str:
    """``'amenity' (COCO id 0, supercategory 'none')``, or ``'amenity' (class 0)`` without COCO ids."""
    categories = coco_categories(ds)
    if categories:
        cat = categories[ds.classes.index(name)]
        sup = f", supercategory {cat['supercategory']!r}" if cat.get("supercategory") else ""
        return f"{name!r} (COCO id {cat['id']}{sup})"
    return f"{name!r} (class {ds.classes.index(name)})"


def drop_empty_classes(ds: Dataset) -> tuple[Dataset, list[str]]:
    """``ds`` without the classes no object uses, and what was removed and renumbered (messages).

    The other classes keep their order, so their YOLO/VOC indices close up; COCO categories keep
    their ids and supercategories (the removed one's id is simply unused).
    """
    empty = set(empty_classes(ds))
    if not empty:
        return ds, []
    kept = [c for c in ds.classes if c not in empty]
    messages = [f"dropped {len(empty)} class{'es' if len(empty) != 1 else ''} with no objects: "
                + ", ".join(describe_class(ds, c) for c in ds.classes if c in empty)]
    moved = [f"{c!r} {ds.classes.index(c)} -> {k}" for k, c in enumerate(kept) if ds.classes.index(c) != k]
    if moved:
        shown = ", ".join(moved[:8]) + (f" and {len(moved) - 8} more" if len(moved) > 8 else "")
        messages.append(f"class indices renumbered: {shown}")
    info = dict(ds.info)
    categories = coco_categories(ds)
    if categories:
        info["coco_categories"] = [c for c in categories if c["name"] not in empty]
    return replace(ds, classes=tuple(kept), info=info), messages
