"""The small landmark detector: model, losses, training loop, evaluation, checkpoints.

Importing this package imports nothing heavy; :mod:`.letterbox` and :mod:`.postprocess` use only
numpy and OpenCV (never torch), so the onnxruntime detector can share them.

Public API (for ``workbench.export`` and the pipeline)
------------------------------------------------------
Model (:mod:`.model`, torch)
    ``DetectorConfig(num_classes, widths, depths, neck_depth, head_width, reg_max=16)`` (frozen;
    ``.to_dict()`` / ``DetectorConfig.from_dict(d)``, ``.strides == (8, 16, 32)``,
    ``.num_outputs == 4 * reg_max + num_classes``); ``config_for(size, num_classes)`` with size
    ``"n" | "s" | "m"``; ``build_model(cfg) -> Detector``. ``Detector.forward(x)``: ``x`` float
    ``(B, 3, S, S)`` RGB in ``[0, 1]``, ``S`` a multiple of 32, letterboxed; returns the raw output
    ``(B, N, 4 * reg_max + C)`` in train and eval mode alike. ``Detector.decode(raw, S)`` and
    ``decode_raw_torch(raw, S, reg_max) -> (boxes (B, N, 4) letterbox xyxy, scores (B, N, C))``.

Raw output layout and decoding (:mod:`.postprocess`, numpy)
    Documented in that module: rows = anchor points of strides 8, 16, 32 in that order, row-major;
    columns = 4 x ``reg_max`` edge-distance logits (left, top, right, bottom; softmax, expectation
    times stride) then ``C`` class logits (sigmoid). ``make_anchors(S)``, ``decode_raw(raw, S,
    reg_max) -> (boxes, scores)``, ``nms``, ``batched_nms``, ``select_detections(boxes, scores, *,
    conf, iou, mode="nms" | "unique", max_det, merge=True) -> Detections``, ``merge_boxes``
    (each kept box -> the score-weighted mean of its class's boxes overlapping it by more than
    ``iou``). ``Detections(boxes (N, 4), scores (N,), class_ids (N,))``.

Letterbox (:mod:`.letterbox`, numpy + OpenCV)
    ``letterbox(image, S) -> (canvas, LetterboxInfo)``; ``LetterboxInfo(orig_width, orig_height,
    size, scale_x, scale_y, pad_x, pad_y)``; ``boxes_to_letterbox(boxes, info)``,
    ``boxes_from_letterbox(boxes, info, clip=True)`` (exact inverse); pad value 114, RGB,
    ``cv2.INTER_AREA`` when shrinking, ``cv2.INTER_LINEAR`` when enlarging; ``read_rgb(path)``,
    ``to_rgb_uint8(array)`` for grayscale / BGRA / 16-bit input.

Checkpoints (:mod:`.checkpoint`)
    ``load_checkpoint(path, device="cpu", weights="ema") -> (Detector in eval mode, meta)`` with
    ``meta = {"classes": tuple, "imgsz": int, "model_config": DetectorConfig, "epoch", "metrics",
    "settings", "path"}``; ``read_checkpoint(path) -> dict``; ``save_checkpoint(path, state)``.
    Corrupt or foreign files raise ``workbench.errors.InputError``.

Prediction and evaluation (:mod:`.predict`, :mod:`.evaluate`)
    ``TorchDetector(model, classes, *, imgsz, device, conf, iou, decode, max_det)`` /
    ``TorchDetector.from_checkpoint(path, device, **kw)``: ``.classes``, ``.conf`` (settable),
    ``.predict(list of RGB uint8 images) -> list[Detections]`` in original pixels. Any object with
    that shape works with ``predict_dataset(detector, dataset)``, ``write_predictions(detector,
    images, out)`` and ``lwb val`` / ``lwb predict`` (``.onnx`` paths load
    ``workbench.export.OnnxDetector(path, conf=, iou=, decode=[, imgsz=])``).
    ``evaluate_detections(dataset, detections, *, conf=0.25, match_iou=0.5) -> metrics`` (COCOeval
    mAP + box metrics), ``format_table(metrics)``, ``write_report(metrics, out)``.

Training (:mod:`.train`, :mod:`.settings`)
    ``TrainSettings`` (frozen; ``workbench.config.from_mapping`` / ``load_settings``);
    ``train(settings, *, dataset=None, val_dataset=None, resume=None) -> {"out", "best", "last",
    "best_fitness", "epochs", "history"}``.
"""
