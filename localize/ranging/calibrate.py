"""Ranging calibration from captures at known distances: a per-landmark focal length and robust fits.

The focal length ``FL`` is the per-landmark focal calibration of V. M. Salas Pacheco, "Trilateration-Based
Localization in Known Environments with Object Detection", M.S. thesis, University of South Florida, 2021
(the Salas Pacheco thesis elsewhere in these docs).

Symbols
-------
``h``    a capture's box height (px), divided by its off-axis factor ``g`` (:mod:`.pinhole`)
``D_f``  the known distance to the landmark's front face (metres): the given distance, less the
         face-on centre offset when the distances are to the centre (``distance_to="center"``)
``H``    the landmark's real height
``FL``   the Salas Pacheco thesis' focal length, the mean over captures of ``h D_f / H``
``a, b`` the robust fit ``h = a / D_f + b`` per landmark (scikit-learn's ``HuberRegressor`` or
         ``RANSACRegressor``): ``a = f H`` (px m), ``b`` a pixel bias (a detector's box margin, a top face
         seen from above), with the residual spread ``s`` (px, a robust standard deviation)

Ranging then uses ``D_f = FL H / h`` (method ``reference``) or ``D_f = a / (h - b)`` (``huber`` and
``ransac``), see :func:`workbench.localize.ranging.boxes.range_boxes`. The captures face each landmark's
front, as the synthetic calibration mode renders them (and as the reference thesis took them, 40 to
100 inches in steps of 5); the pinhole offsets are used to go from centre to face.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from workbench.core.annotations import Dataset
from workbench.core.camera import Calibration, Camera, reference_focal_length
from workbench.core.config import require_choice, suggest
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_open
from workbench.core.plotting import subplots
from workbench.core.site import Site
from workbench.core.units import unit_scale

from ..csv_rows import read_csv_rows
from .pinhole import face_offset, front_normal, off_axis_factor

METHODS = ("reference", "huber", "ransac")
FIT_COLUMNS = ("landmark", "n", "focal_reference", "focal_reference_std", "slope", "intercept",
               "residual_std", "focal_fit", "n_inliers")


@dataclass(frozen=True)
class Capture:
    """One box of one landmark at a known distance (metres, to its front face)."""

    image: str
    landmark: str
    h_px: float  # box height divided by its off-axis factor
    distance: float


@dataclass(frozen=True)
class LandmarkFit:
    """The calibration of one landmark; see the module docstring for the symbols."""

    landmark: str
    n: int
    focal_reference: float
    focal_reference_std: float
    slope: float
    intercept: float
    residual_std: float
    n_inliers: int
    inliers: tuple[bool, ...]
    real_height: float

    @property
    def focal_fit(self) -> float:
        return self.slope / self.real_height

    def as_row(self) -> dict[str, Any]:
        return {"landmark": self.landmark, "n": self.n, "focal_reference": self.focal_reference,
                "focal_reference_std": self.focal_reference_std, "slope": self.slope,
                "intercept": self.intercept, "residual_std": self.residual_std, "focal_fit": self.focal_fit,
                "n_inliers": self.n_inliers}


def read_distances_csv(path: str | Path, site: Site) -> dict[tuple[str, str], float]:
    """``{(image, landmark): metres}`` from a CSV with ``image, landmark, distance[, unit]``.

    ``unit`` (m, cm, mm, in, ft) defaults to the site's units.
    """
    file = str(path)
    out = {}
    for i, row in enumerate(read_csv_rows(path, ("image", "landmark", "distance")), start=2):
        if row["landmark"] not in site.classes:
            hint = suggest(row["landmark"], site.classes)
            raise InputError(f"is not a landmark of site {site.name!r}.{hint}", file=file,
                             field=f"row {i}: landmark", value=row["landmark"])
        try:
            d = float(row["distance"])
        except ValueError:
            raise InputError("must be a number", file=file, field=f"row {i}: distance",
                             value=row["distance"]) from None
        if not (math.isfinite(d) and d > 0):
            raise InputError("must be a positive number", file=file, field=f"row {i}: distance", value=d)
        scale = unit_scale(row.get("unit") or site.units, file=file, field=f"row {i}: unit")
        out[(row["image"], row["landmark"])] = d * scale
    return out


def _lookup(table: Mapping[tuple[str, str], float], image: str, landmark: str) -> float | None:
    p = PurePosixPath(image)
    for key in (image, p.name, p.stem):
        if (key, landmark) in table:
            return table[(key, landmark)]
    return None


def captures_from_dataset(
    ds: Dataset,
    site: Site,
    camera: Camera,
    *,
    distances: Mapping[tuple[str, str], float] | None = None,
    attribute: str = "distance",
    distance_to: str = "center",
    offset: str = "geometric",
    off_axis: bool = True,
) -> list[Capture]:
    """Every landmark box of ``ds`` with its known distance (the CSV's, else the object's ``attribute``).

    Distances in metres (a dataset attribute is in metres, as the synthetic calibration mode writes it).
    """
    require_choice(distance_to, "distance_to", ("center", "face"))
    site.require_unique_classes("calibration (a box's class names its landmark)",
                                "calibrate on a site with one landmark per class")
    require_choice(offset, "offset", ("geometric", "reference", "none"))
    out = []
    for im in ds.images:
        if (im.width, im.height) != camera.image_size:
            raise InputError(f"image size {im.width}x{im.height} does not match camera {camera.name!r} "
                             f"({camera.width}x{camera.height})", file=im.source or im.path, show_value=False)
        for k, obj in enumerate(im.objects):
            if obj.class_name not in site.classes:
                raise InputError(f"class {obj.class_name!r} is not a landmark of site {site.name!r}."
                                 f"{suggest(obj.class_name, site.classes)}", file=im.source or im.path,
                                 field=f"objects[{k}].name", show_value=False)
            d = _lookup(distances, im.path, obj.class_name) if distances else None
            if d is None and attribute in obj.attributes:
                d = float(obj.attributes[attribute])
            if d is None:
                raise InputError(f"no known distance for {obj.class_name!r}: the object has no {attribute!r} "
                                 "attribute and no --distances row names this image and landmark",
                                 file=im.source or im.path, field=f"objects[{k}]", show_value=False)
            lm = site.landmark(obj.class_name)
            if distance_to == "center":
                d -= {"geometric": face_offset(lm, front_normal(lm)), "reference": lm.reference_offset(),
                      "none": 0.0}[offset]
            g = off_axis_factor(camera, obj.box) if off_axis else 1.0
            if obj.box.height <= 0 or d <= 0 or not g > 0:
                raise InputError("box height and distance to the face must be positive",
                                 file=im.source or im.path, field=f"objects[{k}]", value=(obj.box.height, d))
            out.append(Capture(im.path, obj.class_name, obj.box.height / g, d))
    return out


def fit_landmark(
    h_px: Sequence[float], distances: Sequence[float], real_height: float, *, method: str = "huber",
    residual_threshold: float = 3.0, seed: int = 0, landmark: str = "",
) -> LandmarkFit:
    """The reference focal length and the robust fit ``h = a / D + b`` for one landmark's captures.

    ``residual_threshold`` (px): RANSAC's inlier gate; for Huber, residuals beyond it (or beyond three
    robust sigmas, if wider) are reported as outliers. Fewer than three captures, or one distance only,
    give the slope through the origin (no offset can be told apart).
    """
    require_choice(method, "method", METHODS)
    h, d = np.asarray(h_px, float), np.asarray(distances, float)
    fl = h * d / real_height
    x = (1.0 / d).reshape(-1, 1)
    inl = np.ones(len(h), bool)
    if len(h) >= 3 and np.ptp(x) > 0:
        if method == "ransac":
            from sklearn.linear_model import LinearRegression, RANSACRegressor

            model = RANSACRegressor(LinearRegression(), residual_threshold=residual_threshold,
                                    random_state=seed).fit(x, h)
            slope, intercept = float(model.estimator_.coef_[0]), float(model.estimator_.intercept_)
            inl = model.inlier_mask_.copy()
        else:  # huber also for "reference": its fit is reported beside the mean focal length
            from sklearn.linear_model import HuberRegressor

            model = HuberRegressor(alpha=0.0, epsilon=1.35).fit(x, h)
            slope, intercept = float(model.coef_[0]), float(model.intercept_)
            # Huber down-weights rather than rejects; report as outliers what lies beyond the threshold
            # or three robust sigmas, whichever is wider
            r = h - (slope * x[:, 0] + intercept)
            inl = np.abs(r) <= max(residual_threshold, 3 * 1.4826 * float(np.median(np.abs(r))))
    else:  # two captures or one distance: no offset can be told from the slope
        slope, intercept = float(np.mean(h * d)), 0.0
    resid = h - (slope * x[:, 0] + intercept)
    spread = float(1.4826 * np.median(np.abs(resid[inl] - np.median(resid[inl])))) if inl.any() else math.nan
    return LandmarkFit(landmark, len(h), reference_focal_length(h, d, real_height),
                       float(fl.std(ddof=1)) if len(fl) > 1 else 0.0, slope, intercept, spread,
                       int(inl.sum()), tuple(bool(v) for v in inl), real_height)


def calibrate(
    captures: Sequence[Capture], camera: Camera, site: Site, *, method: str = "reference",
    residual_threshold: float = 3.0, seed: int = 0, source: str = "",
) -> tuple[Camera, list[LandmarkFit]]:
    """The camera with its calibration section filled in, and the fit of every captured landmark."""
    require_choice(method, "method", METHODS)
    site.require_unique_classes("calibration (a capture names its landmark by class)",
                                "calibrate on a site with one landmark per class")
    if not captures:
        raise InputError("no landmark boxes to calibrate from", file=source or None, show_value=False)
    fits = []
    for name in dict.fromkeys(c.landmark for c in captures):
        mine = [c for c in captures if c.landmark == name]
        fits.append(fit_landmark([c.h_px for c in mine], [c.distance for c in mine],
                                 site.landmark(name).height, method=method,
                                 residual_threshold=residual_threshold, seed=seed, landmark=name))
    focal = {f.landmark: f.focal_reference if method == "reference" else f.focal_fit for f in fits}
    table = {f.landmark: {k: float(v) for k, v in f.as_row().items() if k != "landmark"} for f in fits}
    return camera.with_calibration(Calibration(method, focal, table, source)), fits


def plot_fits(fits: Sequence[LandmarkFit], captures: Sequence[Capture], path: str | Path, *,
              units: str = "m", scale: float = 1.0) -> Path:
    """One panel per landmark: ``h`` against ``1 / D``, the robust fit, the reference line, outliers.

    Distances are shown in ``units`` (``scale`` metres each, a site's ``units`` and ``scale``).
    """

    n = max(len(fits), 1)
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig, axes = subplots(rows, cols, figsize=(3.2 * cols, 2.8 * rows), dpi=110, squeeze=False)
    for ax, fit in zip(axes.flat, fits):
        mine = [c for c in captures if c.landmark == fit.landmark]
        x = np.array([scale / c.distance for c in mine])  # 1 / D in 1/units
        h = np.array([c.h_px for c in mine])
        inl = np.array(fit.inliers, bool)
        ax.plot(x[inl], h[inl], "o", ms=3, label="captures")
        if (~inl).any():
            ax.plot(x[~inl], h[~inl], "x", color="tab:red", label="outliers")
        grid = np.linspace(0, x.max() * 1.05, 20)
        ax.plot(grid, fit.slope / scale * grid + fit.intercept, "-", lw=1,
                label=f"fit b={fit.intercept:.2g}px")
        ax.plot(grid, fit.focal_reference * fit.real_height / scale * grid, "--", lw=1,
                label=f"FL={fit.focal_reference:.4g}px")
        ax.set_title(fit.landmark, fontsize=9)
        ax.set_xlabel(f"1 / D (1/{units})", fontsize=8)
        ax.set_ylabel("h (px)", fontsize=8)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(fits):]:
        ax.axis("off")
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png")
    return Path(path)

