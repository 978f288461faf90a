"""The small landmark detector: model, losses, training loop, evaluation, checkpoints.

Importing this package imports nothing heavy. What a detection *is* (the letterbox, the raw output
layout and its decoding, the selection and merging, the ``Detections`` type, the metrics and the
prediction files) is torch-free and lives in :mod:`workbench.core.detection`, shared with the ONNX
runtime and localization; this package holds the torch side and imports its constants from there.

Public API (for ``workbench.export`` and the pipeline)
------------------------------------------------------
Model (:mod:`.model`, torch)
    ``DetectorConfig(num_classes, widths, depths, neck_depth, head_width, reg_max=16,
    strides=(8, 16, 32))`` (frozen; ``.to_dict()`` / ``DetectorConfig.from_dict(d)``, ``.strides`` one
    of ``HEAD_STRIDES``: ``(8, 16, 32)`` or ``(4, 8, 16, 32)``, ``.num_outputs == 4 * reg_max +
    num_classes``); ``config_for(size, num_classes, reg_max, strides)`` with size
    ``"n" | "s" | "m"``; ``build_model(cfg) -> Detector``. ``Detector.forward(x)``: ``x`` float
    ``(B, 3, S, S)`` RGB in ``[0, 1]``, ``S`` a multiple of 32, letterboxed; returns the raw output
    ``(B, N, 4 * reg_max + C)`` in train and eval mode alike. ``Detector.decode(raw, S)`` and
    ``decode_raw_torch(raw, S, reg_max) -> (boxes (B, N, 4) letterbox xyxy, scores (B, N, C))``,
    the torch twin of ``workbench.core.detection.decode.decode_raw``.

Checkpoints (:mod:`.checkpoint`)
    ``load_checkpoint(path, device="cpu", weights="ema") -> (Detector in eval mode, meta)`` with
    ``meta = {"classes": tuple, "imgsz": int, "model_config": DetectorConfig, "epoch", "metrics",
    "settings", "thresholds", "path"}``; ``read_checkpoint(path) -> dict``; ``save_checkpoint(path, state)``.
    Corrupt or foreign files raise ``workbench.core.errors.InputError``.

Prediction and evaluation (:mod:`.predict`, :mod:`.evaluate`)
    ``TorchDetector(model, classes, *, imgsz, device, decoding: DecodeSettings, thresholds=None)`` /
    ``TorchDetector.from_checkpoint(path, device, **kw)``: ``.classes``, ``.conf`` and ``.class_conf``
    (settable; per class, from the checkpoint's fitted ``thresholds`` when no conf is given),
    ``.conf_source``,
    ``.predict(list of RGB uint8 images) -> list[Detections]`` in original pixels, named by
    ``classes``. Any object with that shape works with ``workbench.core.detection.predictions``
    (``predict_dataset``, ``write_predictions``), ``workbench.core.detection.metrics.evaluate_detections``
    and ``lwb val`` / ``lwb predict`` (``.onnx`` paths load ``workbench.export.OnnxDetector``).
    ``evaluate(model, dataset, settings: TrainSettings) -> metrics`` (the training loop's validation),
    ``format_table(metrics)``, ``write_report(metrics, out)``.

Thresholds (:mod:`.thresholds`)
    ``fit_checkpoint(path, dataset, target_precision) -> ClassThresholds``,
    ``store_thresholds(path, record, out=None)``; ``lwb train`` fits ``best.pt``'s at the end.

Training (:mod:`.train`, :mod:`.settings`, :mod:`.data`)
    ``TrainSettings`` (frozen; ``workbench.core.config.from_mapping`` / ``load_settings``);
    ``recorded_settings(checkpoint_meta["settings"]) -> TrainSettings`` (what a checkpoint's run
    used, defaults for what it predates); ``training_datasets(settings, *, classes=None) -> (train,
    val)``, the run's data split as the run split it;
    ``train(settings, *, dataset=None, val_dataset=None, resume=None) -> {"out", "best", "last",
    "best_fitness", "epochs", "history"}`` plus the run's summary (``run.json``: ``epochs_done``,
    ``epochs_planned``, ``threads``, ``load_seen``, ``epoch_seconds``, ``warnings``, ...). The loop's
    parts: :mod:`.runtime` (threads, device, processes, mixed precision), :mod:`.cpuload` (other
    processes' use of the cores, the threads that leave it room), :mod:`.state` (``TrainState``:
    model, EMA, optimizer, scheduler, scaler, and where the run stands), :mod:`.averages` (EMA,
    BatchNorm statistics), :mod:`.schedule` (optimizer, warm-up + cosine, the ``time_limit``
    clock), :mod:`.summary` (``run.json`` and its warnings), :mod:`.history` (``results.csv`` /
    ``results.png``).
"""
