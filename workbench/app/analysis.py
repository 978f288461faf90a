"""Measure the chain box -> range -> pose on one set of images, against ground truth.

Three sources of observations are compared on the same images, so that the error budget shows which
stage costs the most:

``true``      exact ranges and bearings from the true pose and the site map (geometry only: what
              the solvers make of perfect measurements);
``gt_boxes``  ranges from the ground-truth boxes (the ranging model's error);
``detector``  ranges from the detector's boxes (the detector's error on top).

Everything here runs without torch: numpy, pandas, OpenCV and the localize stage.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import PurePosixPath
from typing import Any

import numpy as np
import pandas as pd

from workbench.core.annotations import Dataset
from workbench.core.camera import Camera, Pose
from workbench.core.detection import Detections
from workbench.core.errors import InputError
from workbench.core.site import Site
from workbench.core.walls import in_any_polygon
from workbench.localize.batch import localize_frames, make_solvers, solve
from workbench.localize.io import ImageDetections, read_poses_csv
from workbench.localize.observations import SimulatedCamera, simulate_observations
from workbench.localize.ranging.boxes import RangingSettings

SOURCES = ("true", "gt_boxes", "detector")
_NO_ASSOCIATION = "this analysis takes a box's class for its landmark (no data association yet)"


def image_key(path: str) -> str:
    """The name that pairs an image with its truth row: the file stem (folders and suffixes differ)."""
    return PurePosixPath(str(path).replace("\\", "/")).stem


def read_truth_poses(path: str, site: Site) -> dict[str, Pose]:
    """Truth poses (CSV ``image, x, y[, heading_deg]`` in the site's units) -> metres/radians by image key.

    Each row names another image (two rows of one image would score its estimates twice), and each
    pose stands where a camera can: on the floor, in a room when the site names rooms, outside the
    walls. Rows are numbered from 2 (the header is row 1), as a spreadsheet shows them.
    """
    rows = read_poses_csv(path, required=("image", "x", "y"))
    out: dict[str, Pose] = {}
    row_of: dict[str, int] = {}
    for i, row in enumerate(rows, start=2):
        image = row["image"]
        if not image:
            raise InputError("must name an image", file=path, field=f"row {i}: image", value=image)
        key = image_key(image)
        if key in row_of:
            raise InputError(
                f"names the same image as row {row_of[key]} (each image has one truth pose)",
                file=path,
                field=f"row {i}: image",
                value=image,
            )
        x, y = (_truth_number(row, k, i, path) for k in ("x", "y"))
        heading = _truth_number(row, "heading_deg", i, path, required=False)
        row_of[key] = i
        out[key] = Pose(
            x * site.scale, y * site.scale, math.radians(heading) if math.isfinite(heading) else math.nan
        )
    _check_truth_on_floor(out, row_of, rows, path, site)
    return out


def _truth_number(row: dict[str, str], key: str, i: int, file: str, *, required: bool = True) -> float:
    """A truth cell as a float: finite; an empty (or ``nan``) heading means none."""
    text = row.get(key, "")
    try:
        value = float(text) if text else math.nan
    except ValueError:
        raise InputError("must be a number", file=file, field=f"row {i}: {key}", value=text) from None
    if math.isinf(value) or (required and not math.isfinite(value)):
        raise InputError("must be a finite number", file=file, field=f"row {i}: {key}", value=text)
    return value


def _check_truth_on_floor(
    poses: dict[str, Pose], row_of: dict[str, int], rows: Sequence[dict[str, str]], file: str, site: Site
) -> None:
    """Refuse the first truth pose off the floor, outside every room or inside a wall."""
    if not poses:
        return
    keys = list(poses)
    pts = np.array([(poses[k].x, poses[k].y) for k in keys])
    x0, y0, x1, y1 = (v / site.scale for v in site.bounds)
    with np.errstate(over="ignore", invalid="ignore"):  # a pose at 1e308 is simply off the floor
        walls = site.in_wall(pts)
        checks = [
            (~site.on_floor(pts), lambda k: f"off the floor (x {x0:.4g}..{x1:.4g}, y {y0:.4g}..{y1:.4g})"),
            (walls >= 0, lambda k: f"inside walls[{walls[k]}]"),
        ]
        if site.rooms:
            outside = ~in_any_polygon(pts, [r.polygon for r in site.rooms])
            checks.insert(1, (outside, lambda k: f"outside every one of the {len(site.rooms)} rooms"))
    for bad, where in checks:
        if bad.any():
            k = int(np.argmax(bad))
            row = rows[row_of[keys[k]] - 2]
            raise InputError(
                f"the truth pose lies {where(k)} of site {site.name!r}, where no camera stands",
                file=file,
                field=f"row {row_of[keys[k]]}: x, y",
                value=(row["x"], row["y"]),
            )


def remap_detections(
    detections: Sequence[Detections], from_classes: Sequence[str], to_classes: Sequence[str]
) -> list[Detections]:
    """Detections whose class ids index ``from_classes`` -> ids indexing ``to_classes`` (by name)."""
    lookup = np.array(
        [list(to_classes).index(c) if c in to_classes else -1 for c in from_classes], dtype=np.int64
    )
    out = []
    for det in detections:
        ids = lookup[det.class_ids] if len(det) else det.class_ids
        keep = ids >= 0
        out.append(replace(det.take(keep), class_ids=ids[keep]))
    return out


def frames(dataset: Dataset, detections: Sequence[Detections] | None = None) -> list:
    """One :class:`~workbench.localize.io.ImageDetections` per image: the detections (ids index
    ``dataset.classes``) or the truth boxes."""

    out = []
    for i, im in enumerate(dataset.images):
        if detections is None:
            dets = Detections.from_truth(im.objects, dataset.classes)
        else:
            dets = detections[i].named(dataset.classes)
        out.append(ImageDetections(im.path, im.width, im.height, dets, im.source))
    return out


def true_observations(pose: Pose, site: Site, camera: Camera, names: Sequence[str]) -> list:
    """Noise-free observations of ``names`` from ``pose``: exact ranges and bearings (geometry only)."""

    site.require_unique_classes("true observations named by class", _NO_ASSOCIATION)
    names = [n for n in dict.fromkeys(names) if n in site.classes]
    if not names:
        return []
    lms = [site.landmark(n) for n in names]
    b = np.array([math.atan2(lm.y - pose.y, lm.x - pose.x) - pose.theta for lm in lms])
    front = np.abs(np.angle(np.exp(1j * b))) < math.pi / 2 - 1e-6
    if not front.any():
        return []
    chosen = [lm for lm, ok in zip(lms, front) if ok]
    return simulate_observations(
        np.array([lm.position for lm in chosen]),
        np.array([lm.height for lm in chosen]),
        (pose.x, pose.y, pose.theta),
        SimulatedCamera(focal_px=camera.fy, fx=camera.fx),
        names=[lm.class_name for lm in chosen],
    )


@dataclass(frozen=True)
class PoseInputs:
    """What the report's pose runs read: the annotated images, one detection set per image (in its
    order), the truth poses by image key, the site and the camera."""

    dataset: Dataset
    detections: Sequence[Any]
    truth: dict[str, Pose]
    site: Site
    camera: Camera


@dataclass(frozen=True)
class PoseRuns:
    """Per-image pose records of every solver from each source, and the ranges tables."""

    records: (
        pd.DataFrame
    )  # image, key, source, solver, x, y, heading, status, message, n_used, crlb_bound, ...
    ranges: pd.DataFrame  # image, key, source, landmark, h_px, range, sigma, bearing, gated, true_range, ...
    # on a site whose classes repeat: each frame's association_analysis.Association, for the figures
    associations: tuple = ()


def _record_rows(records: Sequence[Any], source: str) -> list[dict[str, Any]]:
    return [record_row(r, source) for r in records]


def record_row(r: Any, source: str) -> dict[str, Any]:
    """One pose record (``localize.io.PoseRecord``) as a row of the pose table."""
    return {
        "image": r.image,
        "key": image_key(r.image),
        "source": source,
        "solver": r.solver,
        "x": r.x,
        "y": r.y,
        "heading": math.nan if r.heading is None else r.heading,
        "status": r.status,
        "message": r.message,
        "n_detections": r.n_detections,
        "n_used": r.n_used,
        "n_gated": r.n_gated,
        "crlb_bound": r.crlb_bound,
        "cov_xx": float(r.covariance[0, 0]),
        "cov_xy": float(r.covariance[0, 1]),
        "cov_yy": float(r.covariance[1, 1]),
        "flags": ";".join(r.flags),
    }


def run_solvers(
    inputs: PoseInputs,
    solver_names: Sequence[str],
    *,
    ranging: Any = None,
    detector_ranging: Any = None,
    progress: bool = False,
    sources: Sequence[str] = SOURCES,
) -> PoseRuns:
    """Localize every image of ``inputs`` with every solver from the three sources (module
    docstring), or from ``sources`` only.

    ``ranging`` ranges the truth boxes, ``detector_ranging`` (default: the same) the detector's, whose
    noise model (``sigma_h_rel``...) differs.
    """
    dataset, detections, truth = inputs.dataset, inputs.detections, inputs.truth
    site, camera = inputs.site, inputs.camera

    settings = ranging or RangingSettings(unknown_classes="gate")
    rows: list[dict[str, Any]] = []
    ranges: list[dict[str, Any]] = []
    for source, dets in (("gt_boxes", None), ("detector", detections)):
        if source not in sources:
            continue
        solvers = make_solvers(solver_names)
        use = settings if source == "gt_boxes" or detector_ranging is None else detector_ranging
        recs, table = localize_frames(frames(dataset, dets), camera, site, solvers, use, progress=progress)
        rows += _record_rows(recs, source)
        ranges += [{**r, "source": source} for r in table]
    solvers = make_solvers(solver_names)
    for im in dataset.images if "true" in sources else ():
        pose = truth.get(image_key(im.path))
        if pose is None:
            continue
        obs = true_observations(pose, site, camera, [o.class_name for o in im.objects])
        rows += _record_rows(solve(im.path, obs, solvers, site), "true")
    return PoseRuns(
        add_pose_errors(pd.DataFrame(rows), truth), add_true_ranges(pd.DataFrame(ranges), truth, site)
    )


def fit_box_noise(rows: Sequence[dict[str, Any]], floor_px: float = 1.0) -> dict[str, float]:
    """A detector's box noise as fractions of the box size, from matched detections (``box_error_rows``).

    Sigmas of the height error over the true height and of the horizontal centre error over the true
    width, each read off the 90th percentile of its absolute value (``p90 / 1.645``: the sigma of a
    Gaussian for Gaussian errors); ``floor_px`` is the fixed part they add to (as ``hypot``). With no
    matched boxes the noise is the fixed part alone.

    Why not ``1.4826 x`` the median absolute error: a detector's errors have heavier tails than a
    Gaussian, and the solvers gate at 3 sigma. Fitted to the median, the model describes the core
    alone: far more boxes than a Gaussian's 0.3 % lie beyond its 3 sigma (on a mixture of 2 % and 8 %
    errors, tests/test_pipeline_report.py shows it), and ransac refuses pairs of landmarks that agree
    as well as such boxes do (the demo's figures: benchmarks/demo_pipeline.py). The 90th percentile
    still ignores the gross errors (misplaced boxes) that the gate is for.
    """
    gt = np.array([r["gt_box"] for r in rows], dtype=float).reshape(-1, 4)
    pred = np.array([r["pred_box"] for r in rows], dtype=float).reshape(-1, 4)
    h, w = gt[:, 3] - gt[:, 1], gt[:, 2] - gt[:, 0]
    ok = (h > 0) & (w > 0)
    if not ok.any():
        return {"sigma_h": floor_px, "sigma_h_rel": 0.0, "sigma_u": floor_px, "sigma_u_rel": 0.0}
    dh = (pred[:, 3] - pred[:, 1]) - h
    du = (pred[:, 0] + pred[:, 2] - gt[:, 0] - gt[:, 2]) / 2
    z90 = 1.6449  # the 90th percentile of |N(0, 1)|
    return {
        "sigma_h": floor_px,
        "sigma_h_rel": float(np.percentile(np.abs(dh[ok]) / h[ok], 90) / z90),
        "sigma_u": floor_px,
        "sigma_u_rel": float(np.percentile(np.abs(du[ok]) / w[ok], 90) / z90),
    }


def add_pose_errors(records: pd.DataFrame, truth: dict[str, Pose]) -> pd.DataFrame:
    """Position error (metres) and wrapped heading error (degrees) of every record with a truth pose."""
    if records.empty:
        return records.assign(error=[], heading_error_deg=[], true_x=[], true_y=[])
    t = [truth.get(k) for k in records["key"]]
    tx = np.array([p.x if p else np.nan for p in t])
    ty = np.array([p.y if p else np.nan for p in t])
    th = np.array([p.theta if p else np.nan for p in t])
    ok = (records["status"] == "ok").to_numpy()
    err = np.where(ok, np.hypot(records["x"].to_numpy() - tx, records["y"].to_numpy() - ty), np.nan)
    dh = np.degrees(np.angle(np.exp(1j * (records["heading"].to_numpy(dtype=float) - th))))
    return records.assign(true_x=tx, true_y=ty, error=err, heading_error_deg=np.where(ok, np.abs(dh), np.nan))


def add_true_ranges(ranges: pd.DataFrame, truth: dict[str, Pose], site: Site) -> pd.DataFrame:
    """The ranges table (site units, as localize writes it) with true horizontal ranges and % errors."""
    if ranges.empty:
        return ranges
    site.require_unique_classes(
        "true ranges of a ranges table (rows name landmarks by class)", _NO_ASSOCIATION
    )
    keys = ranges["image"].map(image_key)
    true = []
    for key, name in zip(keys, ranges["landmark"]):
        pose = truth.get(key)
        lm = site.landmark(name) if name in site.classes else None
        true.append(math.hypot(lm.x - pose.x, lm.y - pose.y) / site.scale if pose and lm else math.nan)
    out = ranges.assign(key=keys, true_range=true)
    for col in ("score", "h_px", "range", "sigma", "bearing", "range_face", "offset"):
        if col in out:
            out[col] = pd.to_numeric(out[col], errors="coerce")
    out["range_err"] = out["range"] - out["true_range"]
    out["range_err_pct"] = out["range_err"] / out["true_range"] * 100
    return out


def pose_summary(records: pd.DataFrame, visible: dict[str, int], *, min_landmarks: int = 2) -> pd.DataFrame:
    """Per source and solver: success rate over images that see >= ``min_landmarks``, error statistics.

    ``visible`` counts each image's whole (uncut) landmarks; ``localized_all`` counts the successes
    over every image, those that see fewer whole landmarks included (cut boxes and the projective model
    localize some of them), out of ``all_images``.
    """
    rows = []
    eligible = {k for k, n in visible.items() if n >= min_landmarks}
    for (source, solver), everything in records.groupby(["source", "solver"], sort=False):
        g = everything[everything["key"].isin(eligible)]
        ok = g[g["status"] == "ok"]
        e, h = ok["error"].dropna().to_numpy(), ok["heading_error_deg"].dropna().to_numpy()
        crlb = ok["crlb_bound"].to_numpy(dtype=float)
        rows.append(
            {
                "source": source,
                "solver": solver,
                "images": len(g),
                "localized": len(ok),
                "success_rate": len(ok) / len(g) if len(g) else math.nan,
                "all_images": len(everything),
                "localized_all": int((everything["status"] == "ok").sum()),
                "mean": _stat(e, np.mean),
                "median": _stat(e, np.median),
                "p90": _stat(e, lambda v: np.percentile(v, 90)),
                "max": _stat(e, np.max),
                "heading_median_deg": _stat(h, np.median),
                "heading_p90_deg": _stat(h, lambda v: np.percentile(v, 90)),
                "crlb_median": _stat(crlb[np.isfinite(crlb)], np.median),
            }
        )
    return pd.DataFrame(rows)


def _stat(values: np.ndarray, fn: Any) -> float:
    return float(fn(values)) if len(values) else math.nan


def error_budget(summary: pd.DataFrame) -> pd.DataFrame:
    """One row per solver: median (and p90) position error with true ranges, truth boxes, detector boxes."""
    wide = []
    for solver, g in summary.groupby("solver", sort=False):
        row: dict[str, Any] = {"solver": solver}
        for source in SOURCES:
            s = g[g["source"] == source]
            row[f"{source}_median"] = float(s["median"].iloc[0]) if len(s) else math.nan
            row[f"{source}_p90"] = float(s["p90"].iloc[0]) if len(s) else math.nan
        wide.append(row)
    return pd.DataFrame(wide)


def box_range_table(metrics: dict[str, Any], ranges: pd.DataFrame, dataset: Dataset) -> pd.DataFrame:
    """Per matched detection: the box errors beside the range errors from that box and from the truth box."""
    flags = {(im.path, o.class_name): o for im in dataset.images for o in im.objects}
    if "source" not in ranges.columns:  # no box was ranged (a detector that found nothing)
        ranges = pd.DataFrame(columns=["source", "image", "landmark"])
    det = ranges[ranges["source"] == "detector"].set_index(["image", "landmark"])
    gt = ranges[ranges["source"] == "gt_boxes"].set_index(["image", "landmark"])
    rows = []
    for r in metrics.get("box_rows", []):
        key = (r["image"], r["class_name"])
        obj = flags.get(key)
        row = {
            k: r[k]
            for k in (
                "image",
                "class_name",
                "score",
                "iou",
                "height_err_px",
                "height_err_pct",
                "width_err_pct",
                "center_err_px",
            )
        }
        row["gt_height_px"] = r["gt_box"][3] - r["gt_box"][1]
        row["truncated"] = bool(obj.truncated) if obj else False
        row["visible_fraction"] = float(obj.attributes.get("visible_fraction", math.nan)) if obj else math.nan
        for name, table in (("det", det), ("gt", gt)):
            hit = table.loc[key] if key in table.index else None
            if isinstance(hit, pd.DataFrame):
                hit = hit.iloc[0]
            ok = hit is not None and not hit["gated"]
            row[f"range_{name}"] = float(hit["range"]) if ok else math.nan
            row[f"range_err_{name}_pct"] = float(hit["range_err_pct"]) if ok else math.nan
            row["true_range"] = (
                float(hit["true_range"]) if hit is not None else row.get("true_range", math.nan)
            )
        rows.append(row)
    return pd.DataFrame(rows)


def ranging_comparison(dataset: Dataset, truth: dict[str, Pose], site: Site, camera: Camera) -> pd.DataFrame:
    """Per landmark: range MAPE (%) from truth boxes with the intrinsic focal length (projective and
    reference pinhole models), and with the Salas Pacheco thesis' per-landmark calibration if the camera
    file has one."""

    base = RangingSettings(unknown_classes="gate")
    variants = {
        "projective (intrinsic f)": base,
        "pinhole + reference q (intrinsic f)": replace(base, offset="reference", use_calibration=False),
    }
    if camera.calibration is not None and camera.calibration.focal_px:
        variants["pinhole + reference q (calibrated FL)"] = replace(
            base, offset="reference", use_calibration=True
        )
    out = []
    for label, settings in variants.items():
        _, table = localize_frames(frames(dataset), camera, site, {}, settings)
        t = add_true_ranges(pd.DataFrame(table), truth, site)
        if t.empty:
            continue
        t = t[~t["gated"].astype(bool) & np.isfinite(t["range_err_pct"])]
        for name, g in t.groupby("landmark"):
            out.append(
                {
                    "landmark": name,
                    "model": label,
                    "n": len(g),
                    "mape_pct": float(g["range_err_pct"].abs().mean()),
                    "bias_pct": float(g["range_err_pct"].mean()),
                }
            )
        out.append(
            {
                "landmark": "(all)",
                "model": label,
                "n": len(t),
                "mape_pct": float(t["range_err_pct"].abs().mean()) if len(t) else math.nan,
                "bias_pct": float(t["range_err_pct"].mean()) if len(t) else math.nan,
            }
        )
    return pd.DataFrame(out)
