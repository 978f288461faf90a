"""The detection contract, torch-free: what a detector's output means, from image to written boxes.

Training, the torch detector, the ONNX export, the onnxruntime detector on a robot and localization
all use these modules, so each fact of the contract (a stride, the pad value, the merging weight) is
written once and no stage has to import another to read it:

:mod:`.detections` (numpy)
    :class:`Detections`, the one detections type (arrays ``boxes (N, 4)``, ``scores (N,)``,
    ``class_ids (N,)`` and optional per-box ``class_names``), iterable as :class:`DetectedBox` rows.
:mod:`.letterbox` (numpy + OpenCV)
    ``letterbox(image, S) -> (canvas, LetterboxInfo)`` and the exact box maps both ways
    (``boxes_to_letterbox``, ``boxes_from_letterbox``, ``detections_from_letterbox``);
    ``PAD_VALUE``; ``read_rgb(path)`` and ``to_rgb_uint8(array)`` for any image mode.
:mod:`.decode` (numpy)
    The raw output layout (``STRIDES``, ``REG_MAX``), ``make_anchors``, ``decode_raw`` (DFL to boxes,
    sigmoid scores), ``nms``, ``batched_nms``, ``merge_boxes`` (``MERGE_POWER``) and
    ``select_detections(boxes, scores, *, conf, iou, mode="nms" | "unique", max_det, merge)`` with
    the defaults ``CONF``, ``IOU``, ``MAX_DET``.
:mod:`.metrics` (numpy + pycocotools)
    ``evaluate_detections(dataset, detections, *, conf, match_iou)``: COCO mAP, matching, box-height
    errors, confusion matrix.
:mod:`.breakdown` (numpy)
    ``detection_breakdown(dataset, detections, *, thresholds, ranges)``: recall and median box-height
    error by range and by box height, false boxes per image; its tables and figure.
:mod:`.thresholds` (numpy)
    ``fit_thresholds(dataset, detections, target_precision) -> ClassThresholds``: per-class score
    thresholds at a target precision and the false boxes per image and misses they leave;
    ``operating_conf`` (what a detector applies) and ``clutter_from_model`` (the particle filter's
    clutter term from a model's record).
:mod:`.predictions`
    ``predict_dataset(detector, dataset)``, ``write_predictions(detector, images, out)`` (VOC XML,
    YOLO txt, ``predictions.json``, drawings), ``read_predictions``, ``detections_from_json``.

Only the type is imported here: ``workbench.localize`` needs it and nothing that loads OpenCV.
"""

from workbench.core.detection.detections import DetectedBox, Detections

__all__ = ["DetectedBox", "Detections"]
