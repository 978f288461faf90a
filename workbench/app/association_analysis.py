"""Measure data association against truth poses, on a site whose landmark classes repeat.

The report's pose runs on such a site come from :class:`~workbench.localize.association.associator.Associator`
(solver ``associate``) instead of the solvers that take a box's class for its landmark. Beside the pose
error it measures what association adds:

``true instance``     the instance a box shows: from the true pose every instance of the box's class is
                      projected (:func:`~.ranging.projective.project_box`, cut to the image) and
                      the boxes are matched one-to-one to those projections by IoU (at least
                      :data:`MATCH_IOU`); a box that matches none (a false detection, a landmark hidden
                      mostly by a person) has no true instance
``association right`` per frame: it has boxes with a true instance, every one of them is assigned to
                      it, and no box without one is assigned to any instance
``wrong but confident``  status ``ok`` and a position error above :data:`WRONG_CONFIDENT_M` metres
``instances seen``    the distinct true instances among the frame's truth boxes

Everything here runs without torch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment
from tqdm import tqdm

from workbench.app.analysis import PoseRuns, add_pose_errors, frames, image_key, record_row
from workbench.core.annotations import Dataset
from workbench.core.boxes import box_iou
from workbench.core.camera import Camera, Pose
from workbench.core.detection import DetectedBox, Detections
from workbench.core.site import Site
from workbench.localize.association.associator import Associator
from workbench.localize.cli.associate import extra_fields, pose_record
from workbench.localize.ranging.boxes import RangingSettings
from workbench.localize.ranging.projective import project_box

MATCH_IOU = 0.3  # a box and an instance's projected box: below this the box shows no instance
WRONG_CONFIDENT_M = 1.0  # status ok, error above this: wrong but confident
SEEN_BINS = (1, 2, 3, 4, 5)  # instances seen per frame, the last bin open ("5+")
RANGE_TABLE = (
    "image",
    "key",
    "source",
    "landmark",
    "class_name",
    "h_px",
    "range",
    "sigma",
    "bearing",
    "gated",
    "true_range",
    "range_err",
    "range_err_pct",
)


def true_instances(site: Site, camera: Camera, pose: Pose, boxes: Sequence[DetectedBox]) -> list[str | None]:
    """The instance id each box shows from the true ``pose`` (module docstring), or None."""
    out: list[str | None] = [None] * len(boxes)
    for cls in dict.fromkeys(b.class_name for b in boxes):
        mine = [j for j, b in enumerate(boxes) if b.class_name == cls]
        lms = site.instances(cls)
        projected = [project_box(lm, camera, pose) for lm in lms]
        shown = [k for k, p in enumerate(projected) if p is not None]
        if not shown:
            continue
        iou = box_iou(
            np.array([boxes[j].box.to_array() for j in mine]),
            np.array([projected[k].to_array() for k in shown]),
        )
        for r, c in zip(*linear_sum_assignment(-iou)):
            if iou[r, c] >= MATCH_IOU:
                out[mine[r]] = lms[shown[c]].id
    return out


@dataclass(frozen=True)
class Association:
    """One frame's association, kept for the figures: the estimate's alternatives and assignment, the
    boxes and their true instances."""

    image: str
    source: str
    boxes: tuple[DetectedBox, ...]
    assignment: tuple[str | None, ...]
    truth: tuple[str | None, ...]
    alternatives: tuple[tuple[tuple[float, float, float], tuple[str | None, ...], float], ...]
    status: str


def frame_row(est: Associator, assoc: Association, n_seen: int) -> dict[str, Any]:
    """The association columns of one frame's pose record."""
    pairs = list(zip(assoc.assignment, assoc.truth))
    n_true = sum(t is not None for _, t in pairs)
    n_correct = sum(t is not None and a == t for a, t in pairs)
    false_assigned = sum(t is None and a is not None for a, t in pairs)
    return {
        "n_seen": n_seen,
        "n_true_boxes": n_true,
        "n_correct": n_correct,
        "n_false_assigned": false_assigned,
        # a frame whose boxes show no instance (none detected) has nothing associated, rightly or not
        "association_right": n_true > 0 and n_correct == n_true and false_assigned == 0,
        **extra_fields(est, est.site),
    }


def associate_dataset(
    dataset: Dataset,
    detections: Sequence[Detections] | None,
    truth: dict[str, Pose],
    site: Site,
    camera: Camera,
    *,
    source: str,
    ranging: RangingSettings | None = None,
    progress: bool = False,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[Association], dict[str, int]]:
    """Associate every image (its truth boxes where ``detections`` is None): the pose rows, the ranges
    rows, the frames' associations, and the instances each image's truth boxes show (by image key)."""
    est = Associator(site, camera, ranging=ranging)
    rows, ranges, kept, seen = [], [], [], {}
    truth_boxes = frames(dataset)
    for frame, gt in tqdm(
        list(zip(frames(dataset, detections), truth_boxes)),
        desc=f"associate ({source})",
        unit="img",
        disable=not progress,
    ):
        key = image_key(frame.image)
        pose = truth.get(key)
        boxes = tuple(frame.detections)
        est.fit(boxes, image_size=frame.size)
        true_ids = true_instances(site, camera, pose, boxes) if pose else [None] * len(boxes)
        shown = true_instances(site, camera, pose, list(gt.detections)) if pose else []
        seen[key] = len({i for i in shown if i is not None})
        assoc = Association(
            frame.image,
            source,
            boxes,
            tuple(est.assignment_),
            tuple(true_ids),
            tuple((a, tuple(ids), llr) for a, ids, llr in est.alternatives_),
            est.status_,
        )
        kept.append(assoc)
        record = pose_record(frame.image, est)
        rows.append({**record_row(record, source), **frame_row(est, assoc, seen[key])})
        ranges += _range_rows(frame.image, source, est, pose, site)
    return rows, ranges, kept, seen


def _range_rows(image: str, source: str, est: Associator, pose: Pose | None, site: Site) -> list[dict]:
    """The final fit's ranges (to the centres of the instances assigned, site units) beside the true
    ones, and the gated boxes with why."""
    s, key = site.scale, image_key(image)
    rows = []
    for o in est.observations_:
        lm = site.landmark(o.landmark)
        true = math.hypot(lm.x - pose.x, lm.y - pose.y) if pose else math.nan
        rng = math.nan if o.range is None else o.range
        rows.append(
            {
                "image": image,
                "key": key,
                "source": source,
                "landmark": o.landmark,
                "class_name": lm.class_name,
                "h_px": o.h_px,
                "range": rng / s,
                "sigma": math.nan if o.sigma_range is None else o.sigma_range / s,
                "bearing": math.nan if o.bearing is None else math.degrees(o.bearing),
                "gated": "",
                "true_range": true / s,
                "range_err": (rng - true) / s,
                "range_err_pct": (rng / true - 1) * 100,
            }
        )
    for r in est.ranged_:
        if not r.ok:
            rows.append(
                {
                    "image": image,
                    "key": key,
                    "source": source,
                    "landmark": "",
                    "class_name": r.class_name,
                    "h_px": r.size_px,
                    "gated": r.gate,
                }
            )
    return rows


def run_association(
    dataset: Dataset,
    detections: Sequence[Detections],
    truth: dict[str, Pose],
    site: Site,
    camera: Camera,
    *,
    detector_ranging: RangingSettings | None = None,
    sources: Sequence[str] = ("gt_boxes", "detector"),
    progress: bool = False,
) -> tuple[PoseRuns, dict[str, int]]:
    """The report's pose runs on a site whose classes repeat: the associator from the truth boxes and
    from the detector's (the ``true`` source, exact ranges named by class, has no meaning there), and the
    instances each image shows (by image key)."""
    rows, ranges, kept, seen = [], [], [], {}
    for source in ("gt_boxes", "detector"):
        if source not in sources:
            continue
        dets, use = (None, None) if source == "gt_boxes" else (detections, detector_ranging)
        r, g, k, seen = associate_dataset(
            dataset, dets, truth, site, camera, source=source, ranging=use, progress=progress
        )
        rows, ranges, kept = rows + r, ranges + g, kept + k
    records = add_pose_errors(pd.DataFrame(rows), truth)
    return PoseRuns(records, pd.DataFrame(ranges, columns=RANGE_TABLE), tuple(kept)), seen


def association_summary(records: pd.DataFrame) -> pd.DataFrame:
    """Per source: association accuracy over boxes and frames, ambiguous, failed and wrong-but-confident
    shares, and the localized frames' position error (metres)."""
    out = []
    for source, g in records.groupby("source", sort=False):
        three = g[g["n_seen"] >= 3]
        ok = g[g["status"] == "ok"]
        e = ok["error"].dropna().to_numpy()
        out.append(
            {
                "source": source,
                "frames": len(g),
                "box_accuracy": _share(g["n_correct"].sum(), g["n_true_boxes"].sum()),
                "frames_right": _share(g["association_right"].sum(), len(g)),
                "frames_3plus": len(three),
                "frames_3plus_right": _share(three["association_right"].sum(), len(three)),
                "ambiguous": _share((g["status"] == "ambiguous").sum(), len(g)),
                "failed": _share((g["status"] == "failed").sum(), len(g)),
                "wrong_but_confident": _share(wrong_but_confident(g).sum(), len(g)),
                "localized": len(ok),
                "median": float(np.median(e)) if e.size else math.nan,
                "p90": float(np.percentile(e, 90)) if e.size else math.nan,
            }
        )
    return pd.DataFrame(out)


def wrong_but_confident(records: pd.DataFrame) -> pd.Series:
    return (records["status"] == "ok") & (records["error"] > WRONG_CONFIDENT_M)


def error_by_instances(records: pd.DataFrame) -> pd.DataFrame:
    """Per source and number of distinct instances seen (the last bin open): frames, localized share,
    median and p90 position error (metres), ambiguous and wrong-but-confident shares."""
    top = SEEN_BINS[-1]
    seen = records["n_seen"].clip(upper=top)
    out = []
    for (source, n), g in records.groupby([records["source"], seen], sort=False):
        ok = g[g["status"] == "ok"]
        e = ok["error"].dropna().to_numpy()
        out.append(
            {
                "source": source,
                "instances_seen": f"{n}+" if n == top else str(n),
                "frames": len(g),
                "localized": _share(len(ok), len(g)),
                "median": float(np.median(e)) if e.size else math.nan,
                "p90": float(np.percentile(e, 90)) if e.size else math.nan,
                "ambiguous": _share((g["status"] == "ambiguous").sum(), len(g)),
                "wrong_but_confident": _share(wrong_but_confident(g).sum(), len(g)),
                "association_right": _share(g["association_right"].sum(), len(g)),
            }
        )
    return pd.DataFrame(out).sort_values(["source", "instances_seen"], kind="stable").reset_index(drop=True)


def _share(k: float, n: float) -> float:
    return float(k) / n if n else math.nan
