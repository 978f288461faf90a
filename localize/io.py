"""Localization inputs and outputs: detections JSON, VOC (or any dataset) boxes, ranges CSV, poses CSV.

Every file is read and written in the site's units (a room measured in inches gives inches out);
inside, lengths are metres and angles radians. Outputs are written atomically.

Detections JSON (as ``lwb predict`` writes it): a list (or ``{"images": [...]}``) of
``{"path" | "image": str, "width": int, "height": int, "detections": [{"class_name": str,
"class_id": int, "score": float, "box": [x1, y1, x2, y2]}]}`` with boxes in the workbench's
continuous pixel xyxy (:mod:`workbench.core.boxes`).

Ranges CSV (``lwb trilaterate``): columns ``image, landmark, range`` and optionally ``bearing``
(degrees, positive left), ``sigma`` (range sigma, site units), ``sigma_bearing`` (degrees); rows
with a non-empty ``gated`` column (as ``lwb localize --ranges-out`` writes for gated boxes) are
skipped and counted.

Poses CSV: one row per image and solver, see :data:`POSE_COLUMNS` (with GDOP and the 95 % ellipse).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.boxes import Box
from workbench.core.config import suggest
from workbench.core.detection import DetectedBox, Detections
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_open
from workbench.core.json_input import read_json
from workbench.core.site import Site
from workbench.datasets.io import load_dataset

from .csv_rows import read_csv_rows
from .observations import Observation
from .ranging.types import RangedBox
from .solvers.uncertainty import confidence_ellipse

POSE_COLUMNS = (
    "image", "solver", "x", "y", "heading_deg", "status", "message", "n_detections", "n_used", "n_gated",
    "cov_xx", "cov_xy", "cov_yy", "crlb_bound", "gdop", "ellipse95_major", "ellipse95_minor",
    "ellipse95_angle_deg", "flags",
)
RANGE_COLUMNS = (
    "image", "landmark", "score", "h_px", "range", "sigma", "bearing", "range_face", "offset",
    "offset_method", "gated",
)


@dataclass(frozen=True)
class ImageDetections:
    """The detections of one image, with the image's size and the file they came from."""

    image: str
    width: int | None
    height: int | None
    detections: Detections
    source: str | None = None

    @property
    def size(self) -> tuple[int, int] | None:
        return None if self.width is None or self.height is None else (self.width, self.height)


@dataclass(frozen=True)
class PoseRecord:
    """One solver's answer for one image (metres, radians; ``heading`` None where not estimated)."""

    image: str
    solver: str
    x: float
    y: float
    heading: float | None
    status: str
    message: str
    n_detections: int
    n_used: int
    n_gated: int
    covariance: np.ndarray = field(default_factory=lambda: np.full((2, 2), np.nan))
    crlb_bound: float = math.nan
    flags: tuple[str, ...] = ()
    gdop: float = math.nan

    def to_row(self, site: Site) -> dict[str, Any]:
        """The CSV row in the site's units (covariances in units squared).

        ``ellipse95_*``: the 95 % confidence ellipse of the covariance (semi-axes, the major axis's
        direction in degrees counter-clockwise from +x), empty where the covariance is unknown.
        """
        s = site.scale
        c = np.asarray(self.covariance, dtype=float)[:2, :2] / s**2
        _, semi, angle = confidence_ellipse(c, 0.95)
        if not np.isfinite(semi).all():
            angle = math.nan
        return {
            "image": self.image,
            "solver": self.solver,
            "x": _num(self.x / s),
            "y": _num(self.y / s),
            "heading_deg": "" if self.heading is None else _num(math.degrees(self.heading)),
            "status": self.status,
            "message": self.message,
            "n_detections": self.n_detections,
            "n_used": self.n_used,
            "n_gated": self.n_gated,
            "cov_xx": _num(c[0, 0]),
            "cov_xy": _num(c[0, 1]),
            "cov_yy": _num(c[1, 1]),
            "crlb_bound": _num(self.crlb_bound / s),
            "gdop": _num(self.gdop),
            "ellipse95_major": _num(float(semi[0])),
            "ellipse95_minor": _num(float(semi[1])),
            "ellipse95_angle_deg": _num(math.degrees(angle)),
            "flags": ";".join(self.flags),
        }


def _num(v: float | None) -> str:
    """A CSV cell: empty for missing or non-finite, else 10 significant digits."""
    if v is None or not math.isfinite(v):
        return ""
    return f"{v:.10g}"


# --- detections JSON -------------------------------------------------------------------------


def _field(entry: Mapping[str, Any], key: str, where: str, file: str, kind: type | tuple[type, ...]) -> Any:
    if key not in entry:
        raise InputError("is required", file=file, field=f"{where}.{key}", show_value=False)
    v = entry[key]
    if isinstance(v, bool) or not isinstance(v, kind):
        raise InputError(f"must be of type {getattr(kind, '__name__', 'number')}", file=file,
                         field=f"{where}.{key}", value=v)
    return v


def _detection(d: Any, where: str, file: str, site: Site | None) -> DetectedBox:
    if not isinstance(d, Mapping):
        raise InputError("must be a mapping", file=file, field=where, value=d)
    name = _field(d, "class_name", where, file, str)
    if site is not None and name not in site.classes:
        raise InputError(
            f"class {name!r} is not a landmark of site {site.name!r}.{suggest(name, site.classes)} "
            f"Site classes: {', '.join(site.classes)}",
            file=file, field=f"{where}.class_name", show_value=False,
        )
    box = d.get("box")
    numbers = isinstance(box, list | tuple) and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in box)
    if not numbers or len(box) != 4:
        raise InputError("must be [x1, y1, x2, y2], four finite numbers", file=file, field=f"{where}.box",
                         value=box)
    score = d.get("score", 1.0)
    if isinstance(score, bool) or not isinstance(score, int | float) or not math.isfinite(score):
        raise InputError("must be a finite number", file=file, field=f"{where}.score", value=score)
    cid = d.get("class_id")
    return DetectedBox(name, Box.from_array(box), float(score), cid if isinstance(cid, int) else None)


def read_detections_json(path: str | Path, site: Site | None = None) -> list[ImageDetections]:
    """Frames from a detections JSON (see the module docstring); classes checked against ``site``."""
    file = str(path)
    data = read_json(path)  # InputError for a missing file, bad JSON or nesting too deep
    if isinstance(data, Mapping) and "images" in data:
        data = data["images"]
    if not isinstance(data, list):
        raise InputError("must hold a list of images (or {\"images\": [...]})", file=file,
                         value=type(data).__name__)
    frames = []
    for i, entry in enumerate(data):
        where = f"[{i}]"
        if not isinstance(entry, Mapping):
            raise InputError("must be a mapping", file=file, field=where, value=entry)
        key = "path" if "path" in entry else "image"
        image = _field(entry, key, where, file, str)
        w = _field(entry, "width", where, file, int) if "width" in entry else None
        h = _field(entry, "height", where, file, int) if "height" in entry else None
        dets = entry.get("detections", [])
        if not isinstance(dets, list):
            raise InputError("must be a list", file=file, field=f"{where}.detections", value=dets)
        found = Detections.from_boxes(_detection(d, f"{where}.detections[{j}]", file, site)
                                      for j, d in enumerate(dets))
        frames.append(ImageDetections(image, w, h, found, file))
    return frames


def frames_from_dataset(src: str | Path, site: Site) -> list[ImageDetections]:
    """Ground-truth boxes of a dataset (VOC, YOLO or COCO) as frames: the oracle case."""
    ds = load_dataset(src)
    frames = []
    for im in ds.images:
        for k, obj in enumerate(im.objects):
            if obj.class_name not in site.classes:
                raise InputError(
                    f"class {obj.class_name!r} is not a landmark of site {site.name!r}."
                    f"{suggest(obj.class_name, site.classes)} Site classes: {', '.join(site.classes)}",
                    file=im.source or str(src), field=f"objects[{k}].name", show_value=False,
                )
        frames.append(ImageDetections(im.path, im.width, im.height,
                                      Detections.from_truth(im.objects, ds.classes), im.source))
    return frames


# --- ranges CSV -------------------------------------------------------------------------------


def _float(row: Mapping[str, str], key: str, i: int, file: str, *, positive: bool = False) -> float | None:
    text = row.get(key, "")
    if text == "":
        return None
    try:
        v = float(text)
    except ValueError:
        raise InputError("must be a number", file=file, field=f"row {i}: {key}", value=text) from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise InputError("must be a positive number" if positive else "must be finite", file=file,
                         field=f"row {i}: {key}", value=text)
    return v


def read_ranges_csv(path: str | Path, site: Site) -> tuple[dict[str, list[Observation]], int]:
    """``({image: observations}, n_skipped)`` from a ranges CSV (module docstring), in file order.

    Ranges and sigmas are in the site's units, bearings in degrees; rows are numbered from 2 (the
    header is row 1), as a spreadsheet shows them. An image whose every row is gated is kept, with
    no observations, so that it gets a pose row (``too_few_landmarks``) rather than vanishing.
    """
    out, gated = read_ranges_gated(path, site)
    return out, sum(gated.values())


def read_ranges_gated(path: str | Path, site: Site) -> tuple[dict[str, list[Observation]], dict[str, int]]:
    """:func:`read_ranges_csv` with the skipped (gated) rows counted per image."""
    file = str(path)
    site.require_unique_classes("a ranges table (its rows name landmarks by class)",
                                "trilaterate on a site with one landmark per class")
    rows = read_csv_rows(path, ("image", "landmark", "range"))
    s = site.scale
    out: dict[str, list[Observation]] = {}
    gated: dict[str, int] = {}
    for i, row in enumerate(rows, start=2):
        out.setdefault(row["image"], [])
        if row.get("gated"):
            gated[row["image"]] = gated.get(row["image"], 0) + 1
            continue
        name = row["landmark"]
        if name not in site.classes:
            raise InputError(f"is not a landmark of site {site.name!r}.{suggest(name, site.classes)}",
                             file=file, field=f"row {i}: landmark", value=name)
        rng = _float(row, "range", i, file, positive=True)
        if rng is None:
            raise InputError("is required", file=file, field=f"row {i}: range", show_value=False)
        sigma = _float(row, "sigma", i, file, positive=True)
        bearing = _float(row, "bearing", i, file)
        sb = _float(row, "sigma_bearing", i, file, positive=True)
        lm = site.landmark(name)
        out[row["image"]].append(Observation(
            landmark=name, position=(lm.x, lm.y), range=rng * s,
            sigma_range=None if sigma is None else sigma * s,
            bearing=None if bearing is None else math.radians(bearing),
            sigma_bearing=None if sb is None else math.radians(sb),
            score=_float(row, "score", i, file) or 1.0,
        ))
    return out, gated


def ranged_rows(image: str, ranged: Iterable[RangedBox], site: Site) -> list[dict[str, Any]]:
    """Rows of the ranges CSV for one image's ranged boxes (site units; gated ones say why)."""
    s = site.scale
    return [{
        "image": image,
        "landmark": r.class_name,
        "score": _num(r.score),
        "h_px": _num(r.size_px),
        "range": _num(r.range / s),
        "sigma": _num(r.sigma_range / s),
        "bearing": _num(math.degrees(r.bearing)),
        "range_face": _num(r.range_face / s),
        "offset": _num(r.offset / s),
        "offset_method": r.offset_method,
        "gated": r.gate or "",
    } for r in ranged]


# --- writers ----------------------------------------------------------------------------------


def write_csv(path: str | Path, rows: Iterable[Mapping[str, Any]], columns: Sequence[str]) -> Path:
    """Write ``rows`` with exactly ``columns`` (atomically)."""
    path = Path(path)
    with atomic_open(path, "w") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({c: row.get(c, "") for c in columns})
    return path


def write_poses_csv(path: str | Path, records: Iterable[PoseRecord], site: Site) -> Path:
    """poses.csv in the site's units (see :data:`POSE_COLUMNS`)."""
    return write_csv(path, (r.to_row(site) for r in records), POSE_COLUMNS)


def read_poses_csv(
    path: str | Path, *, required: Sequence[str] = ("image", "x", "y")
) -> list[dict[str, str]]:
    """Rows of a poses CSV (estimates or truth) as strings, checking the required columns."""
    return read_csv_rows(path, required)


def format_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str], *, digits: int = 4) -> str:
    """A plain-text table for the terminal (floats to ``digits`` significant digits, NaN as '-')."""

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return "-" if not math.isfinite(v) else f"{v:.{digits}g}"
        return "-" if v is None or v == "" else str(v)

    body = [[cell(r.get(c)) for c in columns] for r in rows]
    widths = [max(len(c), *(len(b[i]) for b in body)) if body else len(c) for i, c in enumerate(columns)]
    line = "  ".join(c.ljust(w) for c, w in zip(columns, widths))
    sep = "  ".join("-" * w for w in widths)
    return "\n".join([line, sep, *("  ".join(v.rjust(w) for v, w in zip(b, widths)) for b in body)])
