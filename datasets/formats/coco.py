"""COCO instances JSON: reading and writing, with exact round trips.

* Classes are the categories in id order, unused ones included; the ids (any integers, 0 included)
  and supercategories are kept in ``Dataset.info["coco_categories"]`` and written back when the
  class list is unchanged. New files number categories from 1 (COCO's own convention; frameworks
  such as torchvision reserve 0 for the background).
* ``iscrowd`` is COCO's ignore flag: it becomes ``ObjectAnnotation.difficult`` (the same meaning in
  VOC) and is also kept as ``attributes["iscrowd"]``; writing sets ``iscrowd = difficult``.
* Each box's original ``bbox`` list is kept (``attributes["coco_bbox"]``) and written back while
  the box is unchanged, so COCO -> internal -> COCO gives the same floats (``x + w - x`` is not
  always ``w`` in floating point). ``area`` and ``segmentation`` are kept the same way; a changed
  box gets ``area = w * h`` and no segmentation.
* ``truncated``, ``occluded`` and attributes such as VOC's ``pose`` travel in an annotation's
  ``attributes`` dict, as CVAT writes it (pycocotools ignores unknown keys).
* Image ids: kept when every image has a unique one, else numbered from 0; annotation ids likewise,
  numbered from 1 (pycocotools' COCOeval reads id 0 as "no match").
* Reading refuses what would attach boxes to the wrong image or class (``InputError`` when strict,
  a fatal finding and the entry left out when lenient): two ``images`` entries with one id (both are
  left out, with their annotations), a repeated annotation id (the later one is left out), an
  ``image_id`` or ``category_id`` no entry has, a boolean where a number belongs (JSON ``true`` is
  1 in Python). Category names must be non-empty strings without control characters.

Files: a single JSON, a folder ``annotations/instances_<split>.json``, or Roboflow's export
(``train/``, ``valid/``, ``test/``, each with ``_annotations.coco.json`` beside its images); images
are looked for in ``images/<split>/``, ``<split>/``, ``images/`` and beside the JSON, in that order.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box, coco_to_xyxy, xyxy_to_coco
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_write_json, link_or_copy, safe_join

from ..categories import coco_categories  # a COCO source's, or a VOC/YOLO sidecar's
from ..findings import Findings, class_name_problem
from ..imageinfo import read_image_info
from ..layout import Layout, looks_like_coco, posix_relative, split_folder_files, split_from_name
from ..reporting import Reporter, progress_bar
from .inputs import load_json

_IMAGE_KEYS = ("id", "file_name", "width", "height")
_ANN_KEYS = ("id", "image_id", "category_id", "bbox", "area", "iscrowd", "segmentation", "attributes")
_FLAG_KEYS = ("occluded", "truncated")
_OWN_ATTRIBUTES = frozenset({"coco_id", "coco_bbox", "coco", "iscrowd", "area", "segmentation"})


def _coco_files(layout: Layout) -> list[Path]:
    assert layout.annotations is not None
    if layout.annotations.is_file():
        return [layout.annotations]
    files = sorted(p for p in layout.annotations.glob("*.json") if looks_like_coco(p))
    return files or split_folder_files(layout.annotations)


def _image_dir(json_path: Path, root: Path, images: list[dict[str, Any]]) -> Path:
    stem = json_path.stem.removeprefix("instances_")
    split = split_from_name(json_path)
    candidates = [root / "images" / stem, root / stem, root / "images", json_path.parent, root]
    if split is not None:
        candidates[2:2] = [root / "images" / split, root / split]
    first = next(
        (str(im["file_name"]) for im in images if isinstance(im, dict) and im.get("file_name")), None
    )
    if first is not None:
        for cand in candidates:
            if (cand / first).is_file():
                return cand
    return next((c for c in candidates if c.is_dir() and c != root), json_path.parent)


def _categories(data: dict[str, Any], path: Path, known: dict[int, dict[str, Any]]) -> None:
    cats = data.get("categories", [])
    if not isinstance(cats, list):
        raise InputError(
            "categories must be a list", file=path, field="categories", value=type(cats).__name__
        )
    here: dict[int, int] = {}  # id -> index in this file
    for i, cat in enumerate(cats):
        if not (isinstance(cat, dict) and _is_int(cat.get("id")) and "name" in cat):
            raise InputError(
                "category needs an integer id and a name", file=path, field=f"categories[{i}]", value=cat
            )
        problem = class_name_problem(cat["name"])
        if problem:
            raise InputError(problem, file=path, field=f"categories[{i}].name", value=cat["name"])
        cid = cat["id"]
        if cid in here:
            raise InputError(
                f"categories[{here[cid]}] and categories[{i}] both have id {cid}",
                file=path,
                field=f"categories[{i}].id",
                value=cid,
            )
        here[cid] = i
        entry = {"id": cid, "name": cat["name"], "supercategory": cat.get("supercategory", "")}
        if cid in known and known[cid]["name"] != cat["name"]:
            raise InputError(
                f"category id {cid} is {known[cid]['name']!r} in another file",
                file=path,
                field=f"categories[{i}].name",
                value=cat["name"],
            )
        known[cid] = entry


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)  # JSON true is no id


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _read_image_entry(
    entry: Any, i: int, path: Path, image_dir: Path, root: Path, split: str | None, rep: Reporter
) -> ImageAnnotation | None:
    if not (isinstance(entry, dict) and _is_int(entry.get("id")) and entry.get("file_name")):
        rep.problem(
            "field_invalid",
            "image needs an integer id and a file_name",
            file=path,
            field=f"images[{i}]",
            value=entry,
        )
        return None
    image = image_dir / str(entry["file_name"]).replace("\\", "/")
    width, height = entry.get("width"), entry.get("height")
    if not (_is_int(width) and _is_int(height) and width > 0 and height > 0):
        try:
            info = read_image_info(image)
        except InputError as exc:
            code = "image_missing" if not image.exists() else "image_undecodable"
            rep.problem(
                code,
                f"no usable width/height and the image header cannot be read ({exc.reason})",
                file=path,
                field=f"images[{i}]",
                value=entry["file_name"],
            )
            return None
        rep.problem(
            "size_from_header",
            "image entry has no usable width/height; read from the header",
            file=path,
            field=f"images[{i}]",
            value=f"{width}x{height}",
        )
        width, height = info.width, info.height
    extra = {k: v for k, v in entry.items() if k not in _IMAGE_KEYS}
    attributes: dict[str, Any] = {"coco_id": entry["id"], **({"coco": extra} if extra else {})}
    return ImageAnnotation(
        posix_relative(image, root),
        width,
        height,
        channels=None,
        split=split,
        source=str(path),
        attributes=attributes,
    )


def _read_annotation(ann: Any, i: int, path: Path, names: dict[int, str], rep: Reporter) -> Any:
    """One annotation -> (image id, ObjectAnnotation) or None after reporting."""
    field = f"annotations[{i}]"
    if not isinstance(ann, dict) or "image_id" not in ann:
        rep.problem("field_invalid", "annotation needs an image_id", file=path, field=field, value=ann)
        return None
    if not _is_int(ann["image_id"]):
        rep.problem("field_invalid", "image_id must be an integer", file=path, field=f"{field}.image_id",
                    value=ann["image_id"])
        return None
    bbox = ann.get("bbox")
    if not (isinstance(bbox, list) and len(bbox) == 4 and all(_is_number(v) for v in bbox)):
        rep.problem(
            "field_invalid",
            "bbox must be 4 numbers [x, y, w, h]",
            file=path,
            field=f"{field}.bbox",
            value=bbox,
        )
        return None
    if not all(math.isfinite(v) for v in bbox):
        rep.problem("value_not_finite", "bbox is not finite", file=path, field=f"{field}.bbox", value=bbox)
        return None
    cid = ann.get("category_id")
    if not _is_int(cid) or cid not in names:
        known = ", ".join(str(k) for k in sorted(names)[:10]) + (" ..." if len(names) > 10 else "")
        rep.problem(
            "class_id_out_of_range",
            f"category_id is not a category of this file (its ids: {known or 'none'})",
            file=path,
            field=f"{field}.category_id",
            value=cid,
        )
        return None
    cvat = ann.get("attributes") if isinstance(ann.get("attributes"), dict) else {}
    iscrowd = ann.get("iscrowd", 0)
    attributes: dict[str, Any] = {k: v for k, v in cvat.items() if k not in _FLAG_KEYS}
    attributes.update({"coco_bbox": list(bbox), "iscrowd": iscrowd})
    for key in ("id", "area", "segmentation"):
        if key in ann:
            attributes["coco_id" if key == "id" else key] = ann[key]
    extra = {k: v for k, v in ann.items() if k not in _ANN_KEYS}
    if extra:
        attributes["coco"] = extra
    obj = ObjectAnnotation(
        names[cid],
        Box.from_array(coco_to_xyxy(bbox)),
        difficult=bool(iscrowd),
        truncated=bool(cvat.get("truncated", False)),
        occluded=bool(cvat.get("occluded", False)),
        attributes=attributes,
    )
    return ann["image_id"], obj


def _read_file(
    path: Path,
    root: Path,
    cats: dict[int, dict[str, Any]],
    rep: Reporter,
    meta: dict[str, Any],
    progress: bool = False,
) -> list[ImageAnnotation]:
    data = load_json(path, rep)
    if data is None:
        return []
    if not isinstance(data, dict) or not isinstance(data.get("images"), list):
        rep.problem("file_unparsable", "not a COCO instances file (no 'images' list)", file=path)
        return []
    _categories(data, path, cats)
    for key in ("info", "licenses"):  # written back unchanged
        if key in data and f"coco_{key}" not in meta:
            meta[f"coco_{key}"] = data[key]
    names = {cid: c["name"] for cid, c in cats.items()}
    split = split_from_name(path)
    image_dir = _image_dir(path, root, data["images"])
    anns = _annotation_list(data, path, rep)
    shared = _shared_image_ids(data["images"], anns, path, rep)
    images: dict[Any, ImageAnnotation] = {}
    objects: dict[Any, list[ObjectAnnotation]] = {}
    entries = progress_bar(data["images"], desc=f"reading {path.name}", enabled=progress, unit="img")
    for i, entry in enumerate(entries):
        if isinstance(entry, dict) and _is_int(entry.get("id")) and entry["id"] in shared:
            continue  # reported by _shared_image_ids: which file do its annotations belong to?
        im = _read_image_entry(entry, i, path, image_dir, root, split, rep)
        if im is not None:
            images[entry["id"]] = im
            objects[entry["id"]] = []
    first_ann: dict[Any, int] = {}
    for i, ann in enumerate(anns):
        if _repeated_annotation_id(ann, i, first_ann, path, rep):
            continue
        parsed = _read_annotation(ann, i, path, names, rep)
        if parsed is None:
            continue
        image_id, obj = parsed
        if image_id in shared:
            continue  # counted in the id_duplicate finding of its images
        if image_id not in objects:
            rep.problem(
                "field_invalid",
                "image_id is not an image of this file",
                file=path,
                field=f"annotations[{i}].image_id",
                value=image_id,
            )
            continue
        objects[image_id].append(obj)
    return [im.with_objects(objects[k]) for k, im in images.items()]


def _annotation_list(data: dict[str, Any], path: Path, rep: Reporter) -> list[Any]:
    anns = data.get("annotations")
    if anns is None:
        return []
    if not isinstance(anns, list):
        rep.problem("field_invalid", "annotations must be a list", file=path, field="annotations",
                    value=type(anns).__name__)
        return []
    return anns


def _shared_image_ids(entries: list[Any], anns: list[Any], path: Path, rep: Reporter) -> set[int]:
    """Image ids that two or more ``images`` entries claim: reported, and left out with their annotations.

    Keeping either entry would attach the boxes of one image to the other file, so neither is kept.
    """
    seen: dict[int, int] = {}
    repeats: list[tuple[int, int, int]] = []  # (first index, this index, id)
    for i, entry in enumerate(entries):
        if isinstance(entry, dict) and _is_int(entry.get("id")):
            if entry["id"] in seen:
                repeats.append((seen[entry["id"]], i, entry["id"]))
            else:
                seen[entry["id"]] = i
    if not repeats:
        return set()
    shared = {image_id for _, _, image_id in repeats}
    per_id = Counter(a["image_id"] for a in anns if isinstance(a, dict) and _is_int(a.get("image_id"))
                     and a["image_id"] in shared)
    for first, i, image_id in repeats:
        n = per_id[image_id]
        rep.problem(
            "id_duplicate",
            f"images[{first}] and images[{i}] both have id {image_id}: both images and the {n} "
            f"annotation{'' if n == 1 else 's'} with image_id {image_id} are left out (which file do they "
            "belong to?)",
            file=path,
            field=f"images[{i}].id",
            value=image_id,
        )
    return shared


def _repeated_annotation_id(ann: Any, i: int, first: dict[Any, int], path: Path, rep: Reporter) -> bool:
    """True (after reporting) when annotation ``i`` repeats an earlier annotation's id; it is left out."""
    ann_id = ann.get("id") if isinstance(ann, dict) else None
    if not (_is_int(ann_id) or isinstance(ann_id, str)):
        return False
    if ann_id not in first:
        first[ann_id] = i
        return False
    rep.problem(
        "id_duplicate",
        f"annotations[{first[ann_id]}] and annotations[{i}] both have id {ann_id!r}: annotations[{i}] is "
        "left out",
        file=path,
        field=f"annotations[{i}].id",
        value=ann_id,
    )
    return True


def read_coco(
    layout: Layout,
    *,
    classes: list[str] | None = None,
    findings: Findings | None = None,
    progress: bool = False,
) -> Dataset:
    """Read one COCO instances file, or every one in a folder (split from each file's name)."""
    rep = Reporter(findings)
    cats: dict[int, dict[str, Any]] = {}
    files = _coco_files(layout)
    meta: dict[str, Any] = {}
    images = [im for path in files for im in _read_file(path, layout.root, cats, rep, meta, progress)]
    ordered = [cats[k] for k in sorted(cats)]
    class_list = classes if classes is not None else [c["name"] for c in ordered]
    if len(set(class_list)) != len(class_list):
        raise InputError(
            "category names must be unique",
            file=files[0] if files else layout.root,
            field="categories",
            value=class_list,
        )
    if classes is not None and rep.findings is None:
        for im in images:
            for index, obj in enumerate(im.objects):
                if obj.class_name not in classes:
                    rep.problem(
                        "class_unknown",
                        "class name is not in the class list",
                        file=im.source,
                        field="name",
                        value=obj.class_name,
                        object_index=index,
                    )
    info: dict[str, Any] = {
        "layout": "coco",
        "source": str(layout.annotations),
        "notes": dict(rep.notes),
        "coco_categories": ordered,
        **meta,
    }
    return Dataset(layout.root, images, class_list, format="coco", info=info)


# ---------------------------------------------------------------------------------------------- writing
def _category_list(ds: Dataset) -> list[dict[str, Any]]:
    stored = coco_categories(ds)
    if stored is not None:
        return stored
    return [{"id": i + 1, "name": name, "supercategory": ""} for i, name in enumerate(ds.classes)]


def _unique_ids(values: list[Any], start: int) -> list[int]:
    ok = all(isinstance(v, int) and not isinstance(v, bool) and v >= start for v in values)
    return list(values) if ok and len(set(values)) == len(values) else list(range(start, start + len(values)))


# A box that ends past the image edge by at most this much was put there by rounding (YOLO's 6
# decimals: up to ~0.001 px at 1000 px), not by the annotator: as lwb validate's tolerance.
_EDGE_ROUNDING_PX = 0.01


def _shortest_decimal(value: float, tol: float) -> float:
    """The value with the fewest decimals (0..6) within ``tol`` of ``value``."""
    for decimals in range(7):
        rounded = round(value, decimals)
        if abs(rounded - value) <= tol:
            return rounded + 0.0  # no -0.0
    return value


def new_bbox(box: Box, size: tuple[int, int] | None = None, *, snap: bool = False) -> list[float]:
    """``[x, y, w, h]`` for a box with no stored bbox.

    With the image ``size``, an edge past the image by no more than rounding (0.01 px) is put on
    the edge, so YOLO -> COCO never writes a box 0.0004 px outside its image. ``snap`` (boxes read
    from YOLO, whose 6 decimals put an edge up to ``0.75e-6 * side`` px off) writes each value as the
    shortest decimal within ``1e-6 * side`` of it: COCO -> YOLO -> COCO gives back ``[40.5, 10.25, 15.75,
    30.5]``, not ``[40.499968, 10.249992, 15.750016, 30.500016]``; other boxes lose only float noise
    (within 1e-9 px).
    """
    x1, y1, x2, y2 = (float(v) for v in box.to_array())
    if size is None or not (size[0] > 0 and size[1] > 0):
        return [float(v) for v in xyxy_to_coco(np.array([x1, y1, x2, y2]))]
    width, height = size
    x1, y1 = (0.0 if -_EDGE_ROUNDING_PX <= v < 0 else v for v in (x1, y1))
    x2 = float(width) if width < x2 <= width + _EDGE_ROUNDING_PX else x2
    y2 = float(height) if height < y2 <= height + _EDGE_ROUNDING_PX else y2
    x, y, w, h = (float(v) for v in xyxy_to_coco(np.array([x1, y1, x2, y2])))
    # Without snap, only the float noise of x2 - x1 goes (VOC's 37.833 - 12.5 is 25.333000000000002).
    tol = 1e-6 * max(width, height) if snap else 1e-9
    x, y, w, h = (_shortest_decimal(v, tol) for v in (x, y, w, h))
    # snapping moves an edge by at most 2 * tol: keep a box that ended on the edge on it
    w = width - x if width < x + w <= width + _EDGE_ROUNDING_PX else w
    h = height - y if height < y + h <= height + _EDGE_ROUNDING_PX else h
    return [x, y, w, h]


def coco_annotation(
    obj: ObjectAnnotation, ann_id: int, image_id: int, category_id: int, *,
    size: tuple[int, int] | None = None, snap: bool = False,
) -> dict[str, Any]:
    """One annotation dict; the stored bbox/area/segmentation are reused while the box is unchanged.

    A changed or new box gets :func:`new_bbox` (``size`` and ``snap`` are passed on) and
    ``area = w * h``.
    """
    attrs = obj.attributes
    stored = attrs.get("coco_bbox")
    same = stored is not None and Box.from_array(coco_to_xyxy(list(stored))) == obj.box
    bbox = list(stored) if same else new_bbox(obj.box, size, snap=snap)
    ann: dict[str, Any] = {
        "id": ann_id,
        "image_id": image_id,
        "category_id": category_id,
        "bbox": bbox,
        "area": attrs["area"] if same and "area" in attrs else float(bbox[2] * bbox[3]),
        "iscrowd": int(obj.difficult),
        "segmentation": attrs["segmentation"] if same and "segmentation" in attrs else [],
    }
    cvat = {k: v for k, v in attrs.items() if k not in _OWN_ATTRIBUTES and _is_scalar(v)}
    cvat.update({flag: True for flag in _FLAG_KEYS if getattr(obj, flag)})
    if cvat:
        ann["attributes"] = cvat
    extra = attrs.get("coco")
    if isinstance(extra, dict):
        ann.update({k: v for k, v in extra.items() if k not in ann})
    return ann


def _is_scalar(value: Any) -> bool:
    return isinstance(value, str | int | float | bool) or value is None


def coco_document(
    ds: Dataset, images: list[ImageAnnotation], names: list[str], image_ids: list[int], ann_ids: Iterator[int]
) -> dict[str, Any]:
    """The instances JSON of ``images`` (one split) with ``file_name`` = each image's output name."""
    cats = _category_list(ds)
    cat_id = {c["name"]: c["id"] for c in cats}
    from_yolo = ds.format == "yolo"  # boxes rounded to 6 normalised decimals: see new_bbox
    out_images, out_anns = [], []
    for im, name, image_id in zip(images, names, image_ids):
        extra = im.attributes.get("coco")
        entry = {"id": image_id, "file_name": name, "width": im.width, "height": im.height}
        out_images.append({**entry, **(extra if isinstance(extra, dict) else {})})
        for obj in im.objects:
            if obj.class_name not in cat_id:
                raise InputError(
                    "class name is not in the class list", file=im.source, field="name", value=obj.class_name
                )
            out_anns.append(coco_annotation(obj, next(ann_ids), image_id, cat_id[obj.class_name],
                                            size=(im.width, im.height), snap=from_yolo))
    info = ds.info.get("coco_info") or {"description": "written by Landmark Workbench"}
    return {
        "info": dict(info),
        "licenses": list(ds.info.get("coco_licenses") or []),
        "images": out_images,
        "annotations": out_anns,
        "categories": cats,
    }


def write_coco(
    ds: Dataset, out: Path, names: list[str], *, image_mode: str, layout: str, progress: bool = False
) -> Path:
    """Write ``annotations/instances[_<split>].json`` and ``images/[<split>/]`` under ``out``."""
    image_ids = _unique_ids([im.attributes.get("coco_id") for im in ds.images], 0)
    all_objs = [o for im in ds.images for o in im.objects]
    ann_ids = iter(_unique_ids([o.attributes.get("coco_id") for o in all_objs], 1))
    groups: dict[str | None, list[int]] = {}
    for k, im in enumerate(ds.images):
        groups.setdefault(im.split, []).append(k)
    if not groups:
        groups[None] = []
    (out / "images").mkdir(parents=True, exist_ok=True)
    for split, idx in groups.items():
        sub = split or ""
        desc = f"writing COCO {split}" if split else "writing COCO"
        for k in progress_bar(idx, desc=desc, enabled=progress, unit="img"):
            im = ds.images[k]
            target = safe_join(out / "images" / sub, names[k], source=im.source or im.path)
            src = ds.image_path(im)
            if not src.is_file():
                raise InputError("image file does not exist", file=src, field="path", value=im.path)
            link_or_copy(src, target, image_mode)
        doc = coco_document(
            ds, [ds.images[k] for k in idx], [names[k] for k in idx], [image_ids[k] for k in idx], ann_ids
        )
        json_name = f"instances_{split}.json" if split else "instances.json"
        atomic_write_json(out / "annotations" / json_name, doc)
    return out
