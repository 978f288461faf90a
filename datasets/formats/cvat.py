"""CVAT's own XML, "CVAT for images 1.1": reading (defusedxml, depth-bounded). Not written.

A CVAT export is ``annotations.xml`` beside ``images/``::

    <annotations>
      <version>1.1</version>
      <meta><task> ... <labels><label><name>car</name> ...</label></labels></task></meta>
      <image id="0" name="a.jpg" width="640" height="480" [subset="Train"]>
        <box label="car" occluded="0" xtl="10.5" ytl="20" xbr="100" ybr="80" z_order="0">
          <attribute name="color">red</attribute>
        </box>
        <polygon label="car" points="10,20;30,40;15,45" occluded="0"/>
      </image>
    </annotations>

* Boxes are CVAT's ``xtl ytl xbr ybr``: pixel-edge coordinates, the workbench's own form.
* ``<polygon>``, ``<polyline>``, ``<points>``, ``<ellipse>``, ``<mask>`` and ``<skeleton>`` become
  their bounds, each one counted as ``polygon_converted`` (a point's bounds have no area, which
  ``lwb validate`` reports); ``<tag>`` (a label of the whole image) and ``<cuboid>`` have no box
  and are counted as left out.
* ``occluded="1"`` is the occluded flag; ``<attribute>`` children are kept in the object's
  attributes (``truncated``/``difficult`` as the flags, as CVAT's VOC export writes them).
* Classes: the labels of ``<meta>`` in their order (unused ones included), then any other label
  in order of appearance. Splits: the ``subset`` attribute (``default`` is none).
* Images are ``images/<name>`` (else beside the XML); a missing width or height is read from
  the image header (``size_from_header``). "CVAT for video" (``<track>``) is refused: export the
  task as "CVAT for images".
"""

from __future__ import annotations

import math
from pathlib import Path, PurePosixPath
from typing import Any
from xml.etree.ElementTree import Element

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.errors import InputError

from ..findings import Findings, class_name_problem
from ..imageinfo import read_image_info
from ..layout import Layout, canonical_split, posix_relative
from ..reporting import Reporter, progress_bar
from .voc import parse_xml_file

MAX_XML_DEPTH = 32  # CVAT writes 5 (annotations/meta/task/labels/label/...); a skeleton's points 4
SHAPES_AS_BOUNDS = ("polygon", "polyline", "points", "ellipse", "mask", "skeleton")
NO_BOX = ("tag", "cuboid")
_FLAG_ATTRIBUTES = ("truncated", "difficult")


def parse_xml(path: Path, rep: Reporter) -> Element | None:
    """The root of ``path``, read as the VOC reader reads its files (defusedxml, bounded depth)."""
    return parse_xml_file(path, rep, root_tag="annotations", what=" (CVAT for images)")


def _number(text: str | None) -> float | None:
    try:
        value = float(text) if text is not None else None
    except ValueError:
        return None
    return value if value is not None and math.isfinite(value) else None


def _points(text: str | None) -> list[tuple[float, float]] | None:
    """``"x1,y1;x2,y2"`` -> [(x1, y1), (x2, y2)]; None when any value is not a finite number."""
    if not text:
        return None
    out = []
    for pair in text.split(";"):
        xy = [_number(v) for v in pair.split(",")]
        if len(xy) != 2 or xy[0] is None or xy[1] is None:
            return None
        out.append((xy[0], xy[1]))
    return out


def _bounds(shape: Element) -> tuple[float, float, float, float] | None:
    """The box of any CVAT shape, or None when its coordinates cannot be read."""
    a = shape.attrib
    if shape.tag == "box":
        values = [_number(a.get(k)) for k in ("xtl", "ytl", "xbr", "ybr")]
        return None if None in values else tuple(values)  # type: ignore[return-value]
    if shape.tag == "ellipse":
        cx, cy, rx, ry = (_number(a.get(k)) for k in ("cx", "cy", "rx", "ry"))
        if None in (cx, cy, rx, ry):
            return None
        return cx - rx, cy - ry, cx + rx, cy + ry  # type: ignore[operator]
    if shape.tag == "mask":
        left, top, w, h = (_number(a.get(k)) for k in ("left", "top", "width", "height"))
        if None in (left, top, w, h):
            return None
        return left, top, left + w, top + h  # type: ignore[operator]
    pts = _points(a.get("points")) if shape.tag != "skeleton" else [
        p for child in shape for p in (_points(child.get("points")) or [])]
    if not pts:
        return None
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    return min(xs), min(ys), max(xs), max(ys)


def _flag(text: str | None) -> bool | None:
    low = (text or "").strip().lower()
    return {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}.get(low)


def _object(shape: Element, where: str, path: Path, rep: Reporter) -> ObjectAnnotation | None:
    """One shape; ``where`` (``image[3].box[0]``) names it in findings. The XML holds every image, so
    findings carry no object index of their own (as for a COCO JSON)."""
    label = shape.get("label")
    problem = "shape has no label" if label is None else class_name_problem(label)
    if problem:
        rep.problem("field_invalid", problem, file=path, field=f"{where}.label", value=label)
        return None
    bounds = _bounds(shape)
    if bounds is None:
        fields = "points" if shape.tag not in ("box", "ellipse", "mask") else "coordinates"
        rep.problem("field_invalid", f"<{shape.tag}> {fields} must be finite numbers", file=path,
                    field=where, value=dict(shape.attrib))
        return None
    if shape.tag != "box":
        rep.problem("polygon_converted", f"<{shape.tag}> converted to its bounding box", file=path,
                    field=where)
    attributes: dict[str, Any] = {}
    flags = {"occluded": bool(_flag(shape.get("occluded")))}
    for child in shape.findall("attribute"):
        name, value = child.get("name"), (child.text or "").strip()
        if not name:
            continue
        if name in _FLAG_ATTRIBUTES and _flag(value) is not None:
            flags[name] = bool(_flag(value))
        else:
            attributes[name] = value
    if shape.tag != "box":
        attributes["cvat_shape"] = shape.tag
    return ObjectAnnotation(label, Box(*bounds), attributes=attributes, **flags)  # type: ignore[arg-type]


def _size(image: Element, file: Path, index: int, rep: Reporter, path: Path) -> tuple[int, int] | None:
    w, h = _number(image.get("width")), _number(image.get("height"))
    if w and h and w > 0 and h > 0 and w == int(w) and h == int(h):
        return int(w), int(h)
    try:
        info = read_image_info(file)
    except InputError as exc:
        code = "image_missing" if not file.exists() else "image_undecodable"
        rep.problem(code, f"no usable width/height and the image header cannot be read ({exc.reason})",
                    file=path, field=f"image[{index}]", value=image.get("name"))
        return None
    rep.problem("size_from_header", "image has no usable width/height; read from the header", file=path,
                field=f"image[{index}]", value=f"{image.get('width')}x{image.get('height')}")
    return info.width, info.height


def _image(image: Element, index: int, layout: Layout, rep: Reporter, path: Path) -> ImageAnnotation | None:
    name = (image.get("name") or "").replace("\\", "/")
    if not name:
        rep.problem("field_invalid", "image has no name", file=path, field=f"image[{index}].name")
        return None
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        name = PurePosixPath(name).name  # a path on the annotator's machine: keep the name only
    assert layout.images is not None
    file = layout.images / name
    size = _size(image, file, index, rep, path)
    if size is None:
        return None
    objects = []
    for k, shape in enumerate(s for s in image if s.tag in ("box", *SHAPES_AS_BOUNDS)):
        obj = _object(shape, f"image[{index}].{shape.tag}[{k}]", path, rep)
        if obj is not None:
            objects.append(obj)
    rep.notes["cvat_shape_without_box"] += sum(1 for s in image if s.tag in NO_BOX)
    subset = image.get("subset")
    split = None if subset is None or subset.lower() == "default" else canonical_split(subset.lower())
    attributes = {"cvat_id": image.get("id")} if image.get("id") is not None else {}
    return ImageAnnotation(posix_relative(file, layout.root), size[0], size[1], objects, channels=None,
                           split=split, source=str(path), attributes=attributes)


def _meta_labels(root: Element, path: Path) -> list[str]:
    names = []
    for label in root.iterfind("meta/*/labels/label"):
        name = label.findtext("name")
        if name is None:
            continue
        problem = class_name_problem(name)
        if problem:
            raise InputError(problem, file=path, field="meta.labels.label.name", value=name)
        if name not in names:
            names.append(name)
    return names


def read_cvat(
    layout: Layout,
    *,
    classes: list[str] | None = None,
    findings: Findings | None = None,
    progress: bool = False,
) -> Dataset:
    """Read a "CVAT for images 1.1" XML export (``layout.annotations``) into a :class:`Dataset`."""
    rep = Reporter(findings)
    assert layout.annotations is not None
    path = layout.annotations
    root = parse_xml(path, rep)
    images: list[ImageAnnotation] = []
    meta: list[str] = []
    if root is not None:
        if root.find("track") is not None and root.find("image") is None:
            raise InputError("this is a 'CVAT for video' export (<track> elements); export the task as "
                             "'CVAT for images 1.1'", file=path, field="track", show_value=False)
        meta = _meta_labels(root, path)
        entries = progress_bar(root.findall("image"), desc="reading CVAT", enabled=progress, unit="img")
        for index, entry in enumerate(entries):
            im = _image(entry, index, layout, rep, path)
            if im is not None:
                images.append(im)
    used = dict.fromkeys(o.class_name for im in images for o in im.objects)
    class_list = list(classes) if classes is not None else [*meta, *(c for c in used if c not in meta)]
    if classes is not None and rep.findings is None:  # lenient reading keeps them: validate reports them
        known = set(classes)
        for im in images:
            for index, obj in enumerate(im.objects):
                if obj.class_name not in known:
                    rep.problem("class_unknown", "class name is not in the class list", file=path,
                                field=f"{im.path}: object {index}: label", value=obj.class_name)
    notes = {k: v for k, v in rep.notes.items() if v}
    info = {"layout": layout.name, "source": str(path), "notes": notes}
    return Dataset(layout.root, images, class_list, format="cvat", info=info)
