"""Detection metrics, torch-free: COCO mAP through pycocotools, and the box metrics that matter for ranging.

:func:`evaluate_detections` takes a dataset and one :class:`Detections` per image, from any
detector (the torch model, the ONNX one in :mod:`workbench.export`), in original-image pixels:

* ``map50``, ``map50_95``, ``map75`` and per-class AP: pycocotools' ``COCOeval`` (no home-made AP),
  on detections down to the low score they come with (use ``conf=0.001`` for mAP);
* at the operating score ``conf``: precision, recall, false positives per image (a false positive
  is worse than a miss for localization), and for the detections matched one-to-one to a box of
  their class at IoU >= ``match_iou``: IoU, height error (px and %, median and p90; the range error
  is the same %), width error, centre error, and the signed mean height bias;
* a confusion matrix between classes (class-agnostic matching, background row and column).

VOC ``difficult`` boxes (COCO ``iscrowd``) are ignored: neither needed nor penalised. The reports
(terminal table, JSON, CSV, PR curve) are :mod:`workbench.training.evaluate`'s.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Sequence
from typing import Any

import numpy as np

from workbench.core.annotations import Dataset
from workbench.core.boxes import box_iou, xyxy_to_coco
from workbench.core.detection.decode import CONF
from workbench.core.detection.detections import Detections

# --------------------------------------------------------------------------------------------
# COCO mAP
# --------------------------------------------------------------------------------------------


def _coco_eval(dataset: Dataset, detections: Sequence[Detections]) -> Any | None:
    """A run ``COCOeval`` (evaluate, accumulate, summarize, quietly), or None without detections."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    images, anns = [], []
    for i, im in enumerate(dataset.images):
        images.append({"id": i + 1, "width": im.width, "height": im.height, "file_name": im.path})
        for o in im.objects:
            box = xyxy_to_coco(o.box.to_array())
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": i + 1,
                    "category_id": dataset.class_id(o.class_name) + 1,
                    "bbox": box.tolist(),
                    "area": float(max(box[2], 0) * max(box[3], 0)),
                    "iscrowd": int(o.difficult),
                }
            )
    dets = [
        {"image_id": i + 1, "category_id": int(c) + 1, "bbox": xyxy_to_coco(b).tolist(), "score": float(s)}
        for i, d in enumerate(detections)
        for b, s, c in zip(d.boxes, d.scores, d.class_ids)
    ]
    if not anns or not dets:
        return None
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO()
        gt.dataset = {
            "images": images,
            "annotations": anns,
            "categories": [{"id": k + 1, "name": c} for k, c in enumerate(dataset.classes)],
        }
        gt.createIndex()
        ev = COCOeval(gt, gt.loadRes(dets), "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return ev


def _nan_mean(x: np.ndarray) -> float:
    x = x[x > -1]  # COCOeval marks "no ground truth" with -1
    return float(x.mean()) if x.size else float("nan")


def coco_metrics(dataset: Dataset, detections: Sequence[Detections]) -> dict[str, Any]:
    """mAP50-95, mAP50, mAP75, per-class AP and the PR curves at IoU 0.5 (COCO's 101 recall points)."""
    ev = _coco_eval(dataset, detections)
    k = len(dataset.classes)
    if ev is None:
        nan = float("nan") if not dataset.num_objects else 0.0
        return {
            "map50_95": nan,
            "map50": nan,
            "map75": nan,
            "ap50": [nan] * k,
            "ap50_95": [nan] * k,
            "pr_recall": np.linspace(0, 1, 101).tolist(),
            "pr_precision": [[0.0] * 101] * k,
        }
    p = ev.eval["precision"][:, :, :, 0, -1]  # (T=10 IoUs, R=101 recalls, K classes), area all, 100 dets
    return {
        "map50_95": float(ev.stats[0]),
        "map50": float(ev.stats[1]),
        "map75": float(ev.stats[2]),
        "ap50": [_nan_mean(p[0, :, c]) for c in range(k)],
        "ap50_95": [_nan_mean(p[:, :, c]) for c in range(k)],
        "pr_recall": ev.params.recThrs.tolist(),
        "pr_precision": [np.clip(p[0, :, c], 0, None).tolist() for c in range(k)],
    }


# --------------------------------------------------------------------------------------------
# Matching at the operating score
# --------------------------------------------------------------------------------------------


def match_detections(
    gt_boxes: np.ndarray,
    gt_labels: np.ndarray,
    gt_ignore: np.ndarray,
    det: Detections,
    iou_thr: float,
    *,
    class_aware: bool = True,
) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Greedy one-to-one matching by score: ``[(det index, gt index)]`` and a mask of ignored detections.

    A detection takes the unmatched ground-truth box (of its class, if ``class_aware``) that it
    overlaps most, if at least ``iou_thr``; one that only overlaps an ignored (difficult) box is ignored.
    """
    ious = box_iou(det.boxes, gt_boxes) if len(det) and len(gt_boxes) else np.zeros((len(det), len(gt_boxes)))
    if class_aware:
        ious = np.where(det.class_ids[:, None] == gt_labels[None, :], ious, 0.0)
    taken = np.zeros(len(gt_boxes), dtype=bool)
    ignored = np.zeros(len(det), dtype=bool)
    pairs = []
    for d in np.argsort(-det.scores, kind="stable"):
        row = np.where(taken | gt_ignore, -1.0, ious[d])
        g = int(row.argmax()) if len(row) else -1
        if g >= 0 and row[g] >= iou_thr:
            taken[g] = True
            pairs.append((int(d), g))
        elif len(row) and np.any(gt_ignore & (ious[d] >= iou_thr)):
            ignored[d] = True
    return pairs, ignored


def _image_arrays(dataset: Dataset, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    im = dataset.images[i]
    boxes = np.array([o.box.to_array() for o in im.objects], dtype=np.float64).reshape(-1, 4)
    labels = np.array([dataset.class_id(o.class_name) for o in im.objects], dtype=np.int64)
    ignore = np.array([o.difficult for o in im.objects], dtype=bool)
    return boxes, labels, ignore


def _pct(x: np.ndarray, q: float) -> float:
    return float(np.percentile(x, q)) if x.size else float("nan")


def box_error_rows(dataset: Dataset, detections: Sequence[Detections], conf: float, match_iou: float):
    """Per-image counts and one row per matched detection (the raw material of the box metrics)."""
    k = len(dataset.classes)
    tp, fp, n_gt = np.zeros(k, int), np.zeros(k, int), np.zeros(k, int)
    rows = []
    for i, det in enumerate(detections):
        det = det.above(conf)
        boxes, labels, ignore = _image_arrays(dataset, i)
        np.add.at(n_gt, labels[~ignore], 1)
        pairs, ignored = match_detections(boxes, labels, ignore, det, match_iou)
        matched = np.zeros(len(det), dtype=bool)
        for d, g in pairs:
            matched[d] = True
            pb, gb = det.boxes[d], boxes[g]
            ph, gh, pw, gw = pb[3] - pb[1], gb[3] - gb[1], pb[2] - pb[0], gb[2] - gb[0]
            rows.append(
                {
                    "image": dataset.images[i].path,
                    "class_name": dataset.classes[labels[g]],
                    "score": float(det.scores[d]),
                    "iou": float(box_iou(pb, gb)[0, 0]),
                    "gt_box": gb.tolist(),
                    "pred_box": pb.tolist(),
                    "height_err_px": float(ph - gh),
                    "height_err_pct": float((ph - gh) / gh * 100),
                    "width_err_px": float(pw - gw),
                    "width_err_pct": float((pw - gw) / gw * 100),
                    "center_err_px": float(np.hypot(*((pb[:2] + pb[2:]) / 2 - (gb[:2] + gb[2:]) / 2))),
                }
            )
        np.add.at(tp, det.class_ids[matched], 1)
        np.add.at(fp, det.class_ids[~matched & ~ignored], 1)
    return tp, fp, n_gt, rows


def box_summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Medians and p90 of the absolute errors of matched detections (NaN when nothing matched)."""
    col = {
        key: np.array([r[key] for r in rows], dtype=np.float64)
        for key in (
            "iou",
            "height_err_px",
            "height_err_pct",
            "width_err_px",
            "width_err_pct",
            "center_err_px",
        )
    }
    out = {
        "matched": len(rows),
        "iou_mean": float(col["iou"].mean()) if rows else float("nan"),
        "iou_median": _pct(col["iou"], 50),
    }
    for key in ("height_err_px", "height_err_pct", "width_err_px", "width_err_pct", "center_err_px"):
        out[f"{key}_median"] = _pct(np.abs(col[key]), 50)
        out[f"{key}_p90"] = _pct(np.abs(col[key]), 90)
    out["height_bias_pct"] = float(col["height_err_pct"].mean()) if rows else float("nan")
    return out


def confusion_matrix(
    dataset: Dataset, detections: Sequence[Detections], conf: float, match_iou: float
) -> np.ndarray:
    """``(K + 1, K + 1)`` counts: rows true class (last: background), columns predicted (last: missed)."""
    k = len(dataset.classes)
    m = np.zeros((k + 1, k + 1), dtype=np.int64)
    for i, det in enumerate(detections):
        det = det.above(conf)
        boxes, labels, ignore = _image_arrays(dataset, i)
        pairs, ignored = match_detections(boxes, labels, ignore, det, match_iou, class_aware=False)
        for d, g in pairs:
            m[labels[g], det.class_ids[d]] += 1
        matched_d = {d for d, _ in pairs}
        matched_g = {g for _, g in pairs}
        for d in range(len(det)):
            if d not in matched_d and not ignored[d]:
                m[k, det.class_ids[d]] += 1
        for g in range(len(boxes)):
            if g not in matched_g and not ignore[g]:
                m[labels[g], k] += 1
    return m


def evaluate_detections(
    dataset: Dataset, detections: Sequence[Detections], *, conf: float = CONF, match_iou: float = 0.5
) -> dict[str, Any]:
    """Every metric of the module docstring for ``detections`` (one per image of ``dataset``, in order).

    Returns ``{"summary": {flat name: float}, "per_class": [row per class], "confusion": {...},
    "pr_curve": {...}, "conf": conf, "match_iou": match_iou}``; ``box_rows`` lists every matched pair.
    """
    if len(detections) != len(dataset.images):
        raise ValueError(
            f"detections must hold one entry per image ({len(dataset.images)}). "
            f"Got {len(detections)} instead."
        )
    coco = coco_metrics(dataset, detections)
    tp, fp, n_gt, rows = box_error_rows(dataset, detections, conf, match_iou)
    precision = tp.sum() / max(tp.sum() + fp.sum(), 1)
    recall = tp.sum() / max(n_gt.sum(), 1)
    summary = {
        "images": len(dataset.images),
        "instances": int(n_gt.sum()),
        "map50": coco["map50"],
        "map50_95": coco["map50_95"],
        "map75": coco["map75"],
        "precision": float(precision),
        "recall": float(recall),
        "f1": float(2 * precision * recall / max(precision + recall, 1e-12)),
        "tp": int(tp.sum()),
        "fp": int(fp.sum()),
        "fn": int(n_gt.sum() - tp.sum()),
        "fp_per_image": float(fp.sum() / max(len(dataset.images), 1)),
        **box_summary(rows),
    }
    per_class = []
    for c, name in enumerate(dataset.classes):
        crow = [r for r in rows if r["class_name"] == name]
        per_class.append(
            {
                "class_name": name,
                "instances": int(n_gt[c]),
                "ap50": coco["ap50"][c],
                "ap50_95": coco["ap50_95"][c],
                "precision": float(tp[c] / max(tp[c] + fp[c], 1)),
                "recall": float(tp[c] / max(n_gt[c], 1)),
                "fp": int(fp[c]),
                **{k: v for k, v in box_summary(crow).items() if k.startswith(("height", "iou"))},
            }
        )
    cm = confusion_matrix(dataset, detections, conf, match_iou)
    return {
        "summary": summary,
        "per_class": per_class,
        "conf": conf,
        "match_iou": match_iou,
        "confusion": {"labels": [*dataset.classes, "background"], "matrix": cm.tolist()},
        "pr_curve": {
            "recall": coco["pr_recall"],
            "precision": dict(zip(dataset.classes, coco["pr_precision"])),
        },
        "box_rows": rows,
    }
