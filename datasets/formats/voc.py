"""Pascal VOC XML as LabelImg writes it: reading (defusedxml) and writing.

Coordinates: VOC stores 1-based inclusive pixel indices; they become the continuous 0-based form
with :func:`workbench.core.boxes.voc_to_xyxy` (``xmin - 1, ymin - 1, xmax, ymax``) and go back exactly
with :func:`workbench.core.boxes.xyxy_to_voc`. Decimal coordinates (VOC2012 has some) pass through the
same map. On writing, a box whose four coordinates are within ``2e-6 * image side`` px of integers
is written as those integers: that is the precision a YOLO file with 6 decimals carries, so VOC ->
YOLO -> VOC gives back LabelImg's integers; any other box is written with 6 decimals on all four
(``576.765452``, ``580.009500``), never half and half.

The image is located by ``<filename>`` relative to the image folder; ``<path>`` (an absolute path on
the annotator's machine) is kept in ``attributes["voc_path"]`` for reference and never opened. A
missing or zero ``<size>`` is read from the image header (finding ``size_from_header``).

The class order (and classes no object uses) is written to ``classes.txt`` beside the dataset, and
read back from there; without such a file the order is that of first appearance.

Kept in attributes: the root's XML attributes (LabelImg's ``verified="yes"`` as
``attributes["verified"]``), ``segmented``, ``database``; per object ``pose`` and any other child
element (as text, or a dict for nested ones). Written back: ``verified``, ``segmented``,
``database``, ``pose``, and the flags ``truncated``, ``difficult`` and (when set) ``occluded``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path, PurePosixPath
from typing import Any
from xml.etree.ElementTree import Element, ParseError
from xml.sax.saxutils import escape, quoteattr

import defusedxml.ElementTree as DET
from defusedxml import DefusedXmlException

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box, voc_to_xyxy, xyxy_to_voc
from workbench.core.errors import InputError
from workbench.core.images import check_regular_file
from workbench.core.io_utils import atomic_write_text, link_or_copy, published_path, safe_join

from ..findings import Findings, class_name_problem
from ..imageinfo import ImageInfo, read_image_info
from ..layout import IMAGE_SUFFIXES, Layout, find_class_file, list_images, posix_relative
from ..reporting import Reporter, progress_bar
from .inputs import read_class_file

_STANDARD_OBJECT_TAGS = frozenset({"name", "pose", "truncated", "difficult", "occluded", "bndbox"})
_FLAGS = ("truncated", "difficult", "occluded")
_BOX_TAGS = ("xmin", "ymin", "xmax", "ymax")
MAX_XML_DEPTH = 32  # elements nested in one another; LabelImg writes 4 (annotation/object/bndbox/xmin)


# ---------------------------------------------------------------------------------------------- reading
def _text(elem: Element | None, tag: str) -> str | None:
    if elem is None:
        return None
    child = elem.find(tag)
    if child is None or child.text is None:
        return None
    return child.text.strip() or None


def _to_json(elem: Element) -> Any:
    """An element as JSON-compatible data: its text, or a dict of its children (lists for repeats)."""
    if len(elem) == 0:
        return (elem.text or "").strip()
    out: dict[str, Any] = {}
    for child in elem:
        value = _to_json(child)
        if child.tag in out:
            prev = out[child.tag]
            out[child.tag] = [*prev, value] if isinstance(prev, list) else [prev, value]
        else:
            out[child.tag] = value
    return out


def _parse_int(text: str | None) -> int | None:
    """``"3"``, ``"3.0"`` -> 3; None, garbage or a non-integral number -> None."""
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return int(value) if math.isfinite(value) and value == int(value) else None


def _parse_flag(text: str | None, rep: Reporter, file: Path, index: int, tag: str) -> bool:
    if text is None:
        return False
    low = text.lower()
    if low in ("true", "yes"):
        return True
    if low in ("false", "no"):
        return False
    value = _parse_int(text)
    if value in (0, 1):
        return bool(value)
    rep.problem(
        "field_invalid", f"{tag} must be 0 or 1", file=file, field=tag, value=text, object_index=index
    )
    return False


def _parse_box(obj: Element, rep: Reporter, file: Path, index: int) -> Box | None:
    bndbox = obj.find("bndbox")
    if bndbox is None:
        rep.problem("field_invalid", "object has no <bndbox>", file=file, field="bndbox", object_index=index)
        return None
    values = []
    for tag in _BOX_TAGS:
        text = _text(bndbox, tag)
        try:
            value = float(text) if text is not None else None
        except ValueError:
            value = None
        if value is None:
            rep.problem(
                "field_invalid",
                f"bndbox/{tag} must be a number",
                file=file,
                field=tag,
                value=text,
                object_index=index,
            )
            return None
        if not math.isfinite(value):
            rep.problem(
                "value_not_finite",
                f"bndbox/{tag} is not finite",
                file=file,
                field=tag,
                value=text,
                object_index=index,
            )
            return None
        values.append(value)
    return Box.from_array(voc_to_xyxy(values))


def _parse_object(obj: Element, rep: Reporter, file: Path, index: int) -> ObjectAnnotation | None:
    """One ``<object>``; None (after reporting) when it has no usable name or box."""
    name = _text(obj, "name")
    if name is None:
        rep.problem("field_invalid", "object has no <name>", file=file, field="name", object_index=index)
        return None
    problem = class_name_problem(name)
    if problem:
        rep.problem("field_invalid", problem, file=file, field="name", value=name, object_index=index)
        return None
    box = _parse_box(obj, rep, file, index)
    if box is None:
        return None
    flags = {tag: _parse_flag(_text(obj, tag), rep, file, index, tag) for tag in _FLAGS}
    attributes: dict[str, Any] = {}
    for child in obj:
        if child.tag == "pose" or child.tag not in _STANDARD_OBJECT_TAGS:
            attributes[child.tag] = _to_json(child)
    return ObjectAnnotation(name, box, attributes=attributes, **flags)


class _TooDeep(Exception):
    pass


def _parse_shallow(path: Path) -> Element:
    """Parse ``path`` (defusedxml), refusing more than ``MAX_XML_DEPTH`` nested elements as it reads.

    Deep nesting is no problem for expat, but it is for everything that walks the tree afterwards
    (a RecursionError in :func:`_to_json`); a LabelImg file is 4 levels deep.
    """
    depth, root = 0, None
    with open(path, "rb") as fh:
        for event, elem in DET.iterparse(fh, events=("start", "end")):
            if event == "end":
                depth -= 1
                continue
            depth += 1
            root = elem if root is None else root
            if depth > MAX_XML_DEPTH:
                raise _TooDeep
    if root is None:  # expat raises on an empty document; this is only a guard
        raise ParseError("no element found")
    return root


def parse_voc_file(path: Path, rep: Reporter) -> Element | None:
    """The root element of a VOC file; entity declarations (billion laughs) are refused."""
    return parse_xml_file(path, rep, root_tag="annotation")


def parse_xml_file(path: Path, rep: Reporter, *, root_tag: str, what: str = "") -> Element | None:
    """The root element of an annotation XML file whose root must be ``<root_tag>``, or None with
    the problem reported: a FIFO, entity or DTD declarations (billion laughs), nesting deeper than
    ``MAX_XML_DEPTH``, malformed XML. ``what`` names the format in the root-element message."""
    try:
        check_regular_file(path, what="annotation")  # a FIFO named x.xml would block the read forever
        root = _parse_shallow(path)
    except InputError as exc:
        rep.problem("file_unparsable", exc.reason, file=path)
        return None
    except DefusedXmlException as exc:
        rep.problem(
            "file_unparsable",
            f"XML refused for safety: {type(exc).__name__} (entity or DTD declarations are not allowed)",
            file=path,
        )
        return None
    except (_TooDeep, RecursionError):
        rep.problem("file_unparsable", "not valid XML: nesting is too deep (more than "
                    f"{MAX_XML_DEPTH} levels of elements)", file=path)
        return None
    except (ParseError, OSError, UnicodeDecodeError, LookupError, ValueError) as exc:
        # LookupError: an unknown encoding in the XML declaration
        rep.problem("file_unparsable", f"not well-formed XML ({exc})", file=path)
        return None
    if root.tag != root_tag:
        rep.problem("file_unparsable", f"root element must be <{root_tag}>{what}", file=path, value=root.tag)
        return None
    return root


def _find_image(xml: Path, root: Element, image_dir: Path, rep: Reporter) -> Path | None:
    filename = _text(root, "filename")
    if filename is not None:
        filename = filename.replace("\\", "/")
        if filename.startswith("/") or re.match(r"^[A-Za-z]:/", filename):
            filename = PurePosixPath(filename).name  # a path of the annotator's machine: keep the name only
        image = image_dir / filename
        if image.suffix or image.is_file():
            return image
        stem = filename  # "<filename>x</filename>" without extension: as VOC2007's own tools accept
    else:
        stem = xml.stem  # no <filename>: the only clue is the annotation's own name
    for suffix in sorted(IMAGE_SUFFIXES):
        for cand in (image_dir / f"{stem}{suffix}", image_dir / f"{stem}{suffix.upper()}"):
            if cand.is_file():
                return cand
    if filename is not None:
        return image_dir / filename
    rep.problem(
        "field_invalid", "no <filename> and no image named like the annotation", file=xml, field="filename"
    )
    return None


def _image_size(xml: Path, root: Element, image: Path, rep: Reporter) -> tuple[int, int, int | None] | None:
    size = root.find("size")
    width, height = _parse_int(_text(size, "width")), _parse_int(_text(size, "height"))
    depth = _parse_int(_text(size, "depth"))
    if width and height and width > 0 and height > 0:
        channels = depth if depth and depth > 0 else _header(image, rep, xml, quiet=True)
        return width, height, channels if isinstance(channels, int) else None
    info = _header(image, rep, xml, quiet=False)
    if not isinstance(info, ImageInfo):
        return None
    got = None if size is None else f"{_text(size, 'width')}x{_text(size, 'height')}"
    rep.problem(
        "size_from_header",
        "annotation has no usable <size>; read from the image header",
        file=xml,
        field="size",
        value=got,
    )
    return info.width, info.height, info.channels  # the header was read: it, not <depth>, is the truth


def _header(image: Path, rep: Reporter, xml: Path, *, quiet: bool) -> ImageInfo | int | None:
    """The image's header; with ``quiet`` only its channels, and no report when it cannot be read."""
    try:
        info = read_image_info(image)
    except InputError as exc:
        if quiet:
            return None
        code = "image_missing" if not image.exists() else "image_undecodable"
        rep.problem(
            code,
            f"no <size> in the annotation and the image header cannot be read ({exc.reason})",
            file=xml,
            field="filename",
            value=image.name,
        )
        return None
    return info.channels if quiet else info


def read_voc_file(path: Path, *, image_dir: Path, root: Path, rep: Reporter) -> ImageAnnotation | None:
    """One LabelImg file -> :class:`ImageAnnotation` (path relative to ``root``); None if unusable."""
    xml = parse_voc_file(path, rep)
    if xml is None:
        return None
    image = _find_image(path, xml, image_dir, rep)
    if image is None:
        return None
    size = _image_size(path, xml, image, rep)
    if size is None:
        return None
    objects = []
    for index, obj in enumerate(xml.findall("object")):
        parsed = _parse_object(obj, rep, path, index)
        if parsed is not None:
            objects.append(parsed)
    attributes: dict[str, Any] = dict(xml.attrib)
    for key, tag in (("voc_folder", "folder"), ("voc_path", "path")):
        if (value := _text(xml, tag)) is not None:
            attributes[key] = value
    if (segmented := _parse_int(_text(xml, "segmented"))) is not None:
        attributes["segmented"] = segmented
    if (database := _text(xml.find("source"), "database")) is not None:
        attributes["database"] = database
    width, height, channels = size
    return ImageAnnotation(
        path=posix_relative(image, root),
        width=width,
        height=height,
        objects=objects,
        channels=channels,
        source=str(path),
        attributes=attributes,
    )


def read_splits(root: Path, ids: set[str], rep: Reporter) -> dict[str, str]:
    """``ImageSets/Main/<split>.txt`` -> {image id: split}. ``trainval`` fills only what train/val did not.

    Per-class lists (``cat_train.txt``, lines ``id 1``) are skipped: they repeat the split lists.
    """
    folder = root / "ImageSets" / "Main"
    if not folder.is_dir():
        return {}
    lists = sorted(p for p in folder.glob("*.txt") if "_" not in p.stem)
    lists.sort(key=lambda p: p.stem == "trainval")
    assigned: dict[str, str] = {}
    for path in lists:
        try:
            text = path.read_text(encoding="utf-8-sig")
        except (OSError, UnicodeDecodeError) as exc:
            rep.problem("file_unparsable", f"cannot read the split list ({exc})", file=path)
            continue
        for line in text.splitlines():
            tokens = line.split()
            if not tokens:
                continue
            image_id = tokens[0]
            if image_id not in ids:
                rep.notes["split_id_without_annotation"] += 1
            elif image_id not in assigned:
                assigned[image_id] = path.stem
            elif assigned[image_id] != path.stem and path.stem != "trainval":
                rep.notes["split_overlap"] += 1
    return assigned


def read_voc(
    layout: Layout,
    *,
    classes: list[str] | None = None,
    findings: Findings | None = None,
    progress: bool = False,
) -> Dataset:
    """Read a VOC dataset in any of the layouts ``voc-devkit``, ``split-dirs``, ``side-by-side``.

    Classes: ``classes`` if given, else a class file (``classes.txt``, ``labels.txt``...) beside the
    dataset, else the order of first appearance over the files in sorted order.
    """
    rep = Reporter(findings)
    assert layout.annotations is not None and layout.images is not None
    ann_dir, image_dir = layout.annotations, layout.images
    recursive = layout.name != "side-by-side"
    files = sorted(ann_dir.rglob("*.xml") if recursive else ann_dir.glob("*.xml"))
    images: list[ImageAnnotation] = []
    ids: list[str] = []
    for path in progress_bar(files, desc="reading VOC", enabled=progress):
        sub = path.parent.relative_to(ann_dir)
        im = read_voc_file(
            path, image_dir=image_dir / sub if recursive else image_dir, root=layout.root, rep=rep
        )
        if im is not None:
            images.append(im)
            ids.append(PurePosixPath(posix_relative(path, ann_dir)).with_suffix("").as_posix())
    splits = read_splits(layout.root, set(ids), rep)
    if splits:
        images = [replace(im, split=splits.get(i)) for im, i in zip(images, ids)]
    _note_unannotated(layout, images, files, rep)
    class_list = _resolve_classes(images, classes, layout, rep)
    info = {"layout": layout.name, "source": str(layout.root), "notes": dict(rep.notes)}
    return Dataset(layout.root, images, class_list, format="voc", info=info)


def _note_unannotated(
    layout: Layout, images: list[ImageAnnotation], files: list[Path], rep: Reporter
) -> None:
    """Images with no annotation file are not part of a VOC dataset; say how many there are.

    An image is annotated when a read annotation names it or an annotation file has its name (one
    that could not be read is reported as such, not as a missing annotation).
    """
    assert layout.images is not None and layout.annotations is not None
    known = {(layout.root / im.path).resolve() for im in images}
    stems = {p.relative_to(layout.annotations).with_suffix("") for p in files}
    for path in list_images(layout.images, recursive=layout.name != "side-by-side"):
        if path.relative_to(layout.images).with_suffix("") in stems:
            continue
        if path.resolve() not in known:
            rep.problem("image_unlabeled", "image has no annotation file (left out)", file=path)


def _resolve_classes(
    images: list[ImageAnnotation], classes: list[str] | None, layout: Layout, rep: Reporter
) -> tuple[str, ...]:
    if classes is None:
        class_file = find_class_file(layout.root, layout.annotations)
        if class_file is not None:
            classes = read_class_file(class_file)
    if classes is None:
        return tuple(dict.fromkeys(o.class_name for im in images for o in im.objects))
    known = set(classes)
    if rep.findings is None:  # lenient reading keeps them: validation reports class_unknown
        for im in images:
            for index, obj in enumerate(im.objects):
                if obj.class_name not in known:
                    rep.problem(
                        "class_unknown",
                        "class name is not in the class list",
                        file=im.source,
                        field="name",
                        value=obj.class_name,
                        object_index=index,
                    )
    return tuple(classes)


# ---------------------------------------------------------------------------------------------- writing
VOC_DECIMALS = 6  # of a box that is not integral: as many as YOLO's normalised coordinates carry


def integral_tolerance(width: int, height: int) -> float:
    """How far (px) from an integer a coordinate may be and still be that integer: what a YOLO file's
    6 decimals carry (at most ``0.75e-6 * side`` off), with a margin; 0.0013 px at 640 px."""
    return 2e-6 * max(width, height, 1)


def format_voc_box(values: Sequence[float], width: int, height: int) -> list[str]:
    """``xmin ymin xmax ymax`` as written: integers when every one is an integer to within
    :func:`integral_tolerance` (LabelImg's boxes back from YOLO), else each with ``VOC_DECIMALS``.

    One box is never written half as integers and half as decimals, and a coordinate 0.0095 px off
    an integer is not rounded to it on a 640 px image.
    """
    tol = integral_tolerance(width, height)
    if all(abs(v - round(v)) <= tol for v in values):
        return [str(int(round(v))) for v in values]  # noqa: RUF046 (numpy floats round to floats)
    return [f"{round(v, VOC_DECIMALS) + 0.0:.{VOC_DECIMALS}f}" for v in values]


def format_voc_coordinate(value: float, width: int, height: int) -> str:
    """One coordinate as :func:`format_voc_box` writes it (an integer, or ``VOC_DECIMALS`` decimals)."""
    return format_voc_box([value], width, height)[0]


def voc_xml(im: ImageAnnotation, *, folder: str, filename: str, path: str) -> str:
    """The LabelImg XML text of one image (tab-indented, element order as LabelImg writes it)."""
    verified = im.attributes.get("verified")
    head = f"<annotation verified={quoteattr(str(verified))}>" if verified is not None else "<annotation>"
    database = str(im.attributes.get("database", "Unknown"))
    depth = im.channels if im.channels else 3
    lines = [
        head,
        f"\t<folder>{escape(folder)}</folder>",
        f"\t<filename>{escape(filename)}</filename>",
        f"\t<path>{escape(path)}</path>",
        "\t<source>",
        f"\t\t<database>{escape(database)}</database>",
        "\t</source>",
        "\t<size>",
        f"\t\t<width>{im.width}</width>",
        f"\t\t<height>{im.height}</height>",
        f"\t\t<depth>{depth}</depth>",
        "\t</size>",
        f"\t<segmented>{int(im.attributes.get('segmented', 0))}</segmented>",
    ]
    for obj in im.objects:
        xmin, ymin, xmax, ymax = format_voc_box(xyxy_to_voc(obj.box.to_array()), im.width, im.height)
        lines += [
            "\t<object>",
            f"\t\t<name>{escape(obj.class_name)}</name>",
            f"\t\t<pose>{escape(str(obj.attributes.get('pose', 'Unspecified')))}</pose>",
            f"\t\t<truncated>{int(obj.truncated)}</truncated>",
            f"\t\t<difficult>{int(obj.difficult)}</difficult>",
            *(["\t\t<occluded>1</occluded>"] if obj.occluded else []),
            "\t\t<bndbox>",
            f"\t\t\t<xmin>{xmin}</xmin>",
            f"\t\t\t<ymin>{ymin}</ymin>",
            f"\t\t\t<xmax>{xmax}</xmax>",
            f"\t\t\t<ymax>{ymax}</ymax>",
            "\t\t</bndbox>",
            "\t</object>",
        ]
    lines.append("</annotation>")
    return "\n".join(lines) + "\n"


_VOC_OUT = {  # layout -> (annotation folder, image folder) inside OUT
    "voc-devkit": ("Annotations", "JPEGImages"),
    "split-dirs": ("annotations", "images"),
    "side-by-side": ("", ""),
}


def write_voc(
    ds: Dataset, out: Path, names: list[str], *, image_mode: str, layout: str, progress: bool = False
) -> Path:
    """Write ``ds`` as LabelImg XML under ``out`` (``names``: each image's name in the image folder)."""
    if layout not in _VOC_OUT:
        raise InputError(
            f"VOC output layout must be one of {', '.join(_VOC_OUT)}", field="layout", value=layout
        )
    ann_sub, img_sub = _VOC_OUT[layout]
    ann_root, img_root = out / ann_sub, out / img_sub
    for folder in (ann_root, img_root):  # an empty dataset still reads back
        folder.mkdir(parents=True, exist_ok=True)
    split_ids: dict[str, list[str]] = {}
    for im, name in progress_bar(list(zip(ds.images, names)), desc="writing VOC", enabled=progress):
        image_out = safe_join(img_root, name, source=im.source or im.path)
        xml_out = safe_join(
            ann_root, str(PurePosixPath(name).with_suffix(".xml")), source=im.source or im.path
        )
        src = ds.image_path(im)
        if not src.is_file():
            raise InputError("image file does not exist", file=src, field="path", value=im.path)
        if im.channels is None:  # COCO and others do not record it; <depth> should be true
            im = replace(im, channels=read_image_info(src).channels)
        link_or_copy(src, image_out, image_mode)
        text = voc_xml(
            im, folder=image_out.parent.name, filename=PurePosixPath(name).name,
            path=str(published_path(image_out))
        )
        atomic_write_text(xml_out, text)
        if im.split is not None:
            split_ids.setdefault(im.split, []).append(PurePosixPath(name).with_suffix("").as_posix())
    _write_splits(out, split_ids)
    # VOC files have no class list: classes.txt (LabelImg's own name for it) keeps the order and
    # the classes no object uses, and the reader takes it back.
    atomic_write_text(out / "classes.txt", "".join(f"{c}\n" for c in ds.classes))
    return out


def _write_splits(out: Path, split_ids: dict[str, list[str]]) -> None:
    if not split_ids:
        return
    main = out / "ImageSets" / "Main"
    if "train" in split_ids and "val" in split_ids and "trainval" not in split_ids:
        split_ids = {**split_ids, "trainval": split_ids["train"] + split_ids["val"]}
    for split, ids in split_ids.items():
        atomic_write_text(main / f"{split}.txt", "".join(f"{i}\n" for i in ids))
