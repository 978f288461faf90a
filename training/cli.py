"""``lwb train``, ``lwb val`` and ``lwb predict`` (registered by :mod:`workbench.app.cli`).

Handlers import torch and the training modules inside the function, so ``lwb --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from workbench.core.cli_help import defaults_help, field_defaults
from workbench.core.config import from_mapping, load_yaml_mapping
from workbench.core.errors import ConfigError, InputError

# CLI flag -> TrainSettings field, for the flags that map one to one.
_TRAIN_FLAGS = (
    "imgsz",
    "strides",
    "epochs",
    "batch",
    "device",
    "out",
    "model",
    "weights",
    "workers",
    "seed",
    "lr",
    "optimizer",
    "augment",
    "decode",
    "target_precision",
    "merge",
    "threads",
    "time_limit",
    "val_data",
    "exist_ok",
    "plots",
)


def _train_defaults() -> dict[str, Any]:
    from .settings import TrainSettings

    # a tuple shown as its flag takes it: --strides 8,16,32
    return {k: ",".join(map(str, v)) if isinstance(v, tuple) else v
            for k, v in field_defaults(TrainSettings).items()}


def _decode_defaults() -> dict[str, Any]:
    from workbench.core.detection.decode import CONF, IOU
    from workbench.core.detection.tiles import TileSettings

    # what load_detector uses when --conf / --iou / --tile-overlap are left out
    return {"conf": f"the model's fitted per-class thresholds, else {CONF}", "iou": IOU,
            "tile_overlap": TileSettings.overlap}


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``train``, ``val`` and ``predict``."""
    _register_train(sub)
    _register_val(sub)
    _register_predict(sub)


def _register_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train the landmark detector from scratch",
        formatter_class=defaults_help(_train_defaults),
        description="Train the small landmark detector on DATA (a YOLO data.yaml, a VOC folder, "
        "a COCO JSON or a synthetic site output). Several processes: "
        "torchrun --nproc_per_node K -m workbench train ...",
    )
    p.add_argument("data", nargs="?", help="dataset to train on (not needed with --resume)")
    p.add_argument("--config", help="YAML file of training settings (flags override it)")
    p.add_argument(
        "--resume",
        metavar="RUN",
        help="continue the interrupted run in this folder (or its last.pt); "
        "its own settings are used, only --device, --workers and --threads may change",
    )
    p.add_argument("--imgsz", type=int, help="square input side, a multiple of 32 (default {default})")
    p.add_argument("--strides", type=_strides,
                   help="output maps' strides, 8,16,32 or 4,8,16,32: a stride-4 map for landmarks a few "
                        "pixels tall (default {default})")
    p.add_argument("--epochs", type=int, help="number of epochs (default {default})")
    p.add_argument("--batch", type=int, help="images per step, over all processes (default {default})")
    p.add_argument("--device", help="auto, cpu, cuda or cuda:N (default {default})")
    p.add_argument("--out", help="run folder (default {default})")
    p.add_argument("--model", help="model size: n, s or m (default {default})")
    p.add_argument(
        "--weights",
        metavar="CKPT",
        help="fine-tune: start from this checkpoint's weights (same --model; classes matched by name, "
        "new ones get fresh class rows)",
    )
    p.add_argument("--workers", type=int, help="data loader worker processes (default {default})")
    p.add_argument(
        "--threads", type=int, help="torch CPU threads per process (default {default}: cores / processes)"
    )
    p.add_argument("--seed", type=int, help="random seed (default {default})")
    p.add_argument("--lr", type=float, help="peak learning rate (default {default})")
    p.add_argument("--optimizer", help="adamw or sgd (default {default})")
    p.add_argument(
        "--augment",
        help="augmentation preset (none, light, medium, heavy, photometric) or pipeline file "
        "(default {default})",
    )
    p.add_argument(
        "--decode",
        help="nms, or unique: at most one detection per class per image (default {default})",
    )
    p.add_argument(
        "--target-precision", dest="target_precision", type=float,
        help="per-class score thresholds are fitted at this precision on the validation split at the "
        "end (default {default}; 0: none)",
    )
    _add_merge_flag(p)
    p.add_argument("--val", dest="val_data", help="separate validation dataset")
    p.add_argument(
        "--time-limit",
        dest="time_limit",
        type=float,
        help="minutes: fit the epochs to this budget (default {default}: no limit)",
    )
    p.add_argument(
        "--exist-ok", dest="exist_ok", action="store_true", default=None, help="overwrite a run in --out"
    )
    p.add_argument("--no-plots", dest="plots", action="store_false", default=None, help="skip the PNG curves")
    p.set_defaults(func=_train)


def _register_val(sub: argparse._SubParsersAction) -> None:
    v = sub.add_parser(
        "val",
        help="evaluate a detector on a dataset (COCO mAP and box metrics)",
        formatter_class=defaults_help(_decode_defaults),
    )
    v.add_argument("model", help="checkpoint (.pt) or ONNX model")
    v.add_argument("data", help="dataset to evaluate on")
    v.add_argument("--split", help="split to evaluate (default: 'val' if the data has it, else every image)")
    v.add_argument("--out", help="report folder (default: beside the model, <model dir>/val); a rerun "
                                 "replaces its own earlier report, nothing else")
    _add_decode_flags(v)
    v.add_argument("--fit-thresholds", dest="fit_thresholds", action="store_true",
                   help="fit per-class score thresholds at --target-precision on this split and write the "
                        "model with them into the report folder (the model given is left as it was)")
    v.add_argument("--target-precision", dest="target_precision", type=float,
                   help="precision each class's threshold is fitted to reach (default: the model's "
                        "recorded target, else 0.95)")
    v.add_argument("--batch", type=int, default=16)
    v.add_argument("--no-plots", dest="plots", action="store_false")
    v.add_argument("--truth", help="the render's groundtruth.jsonl, for recall by range (default: the one "
                                   "beside DATA, if any; a real set has none)")
    v.set_defaults(func=_val)


def _register_predict(sub: argparse._SubParsersAction) -> None:
    q = sub.add_parser(
        "predict",
        help="detect landmarks in images; write VOC XML, YOLO txt, JSON and drawings",
        formatter_class=defaults_help(_decode_defaults),
    )
    q.add_argument("model", help="checkpoint (.pt) or ONNX model")
    q.add_argument("images", help="an image, a folder (searched recursively) or a glob pattern")
    q.add_argument("--out", required=True,
                   help="output folder (a rerun replaces its own earlier output, nothing else)")
    _add_decode_flags(q)
    q.add_argument("--batch", type=int, default=8)
    q.add_argument("--no-draw", dest="draw", action="store_false", help="skip the images with boxes drawn")
    q.set_defaults(func=_predict)


def _add_decode_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--conf", type=float, help="one score threshold for every class (default: {default})")
    p.add_argument("--iou", type=float, help="NMS IoU threshold (default {default})")
    p.add_argument(
        "--decode",
        choices=("nms", "unique"),
        help="per-class NMS, or at most one detection per class per image (unique landmarks) "
        "(default: the mode the model was trained and recorded with)",
    )
    _add_merge_flag(p)
    p.add_argument("--imgsz", type=int, help="input side (default: the model's)")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda or cuda:N")
    p.add_argument("--tiles", type=int, metavar="SIZE",
                   help="tiled inference: also detect in overlapping SIZE x SIZE windows of each image and "
                        "merge (small, distant landmarks at the model's own resolution; each window is one "
                        "more run) (default: the whole image only)")
    p.add_argument("--tile-overlap", type=float, dest="tile_overlap",
                   help="least share of a window's side its neighbours share (default {default})")


def _add_merge_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--no-merge",
        dest="merge",
        action="store_false",
        default=None,
        help="keep each selected box as its anchor predicted it (default: the score-weighted mean of "
        "the boxes it overlaps, steadier edges)",
    )


def _strides(text: str) -> tuple[int, ...]:
    """``--strides``: comma-separated integers (the settings say which sets a model may have)."""
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"strides must be integers separated by commas. Got {text!r} "
                                         "instead.") from None


def _train(args: argparse.Namespace) -> int:
    from .settings import TrainSettings
    from .train import train

    flags = {k: getattr(args, k) for k in _TRAIN_FLAGS if getattr(args, k, None) is not None}
    if args.resume:
        result = train(TrainSettings(), resume=args.resume, resume_overrides=flags)
    else:
        if not args.data:
            raise ConfigError(
                "DATA is required (or --resume RUN)", field="data", value=None, show_value=False
            )
        mapping: dict[str, Any] = load_yaml_mapping(args.config) if args.config else {}
        mapping.update(flags)
        mapping["data"] = args.data
        result = train(from_mapping(TrainSettings, mapping, file=args.config))
    print(f"best mAP50-95 {result['best_fitness']:.4f}; weights in {result['out']} (best.pt, last.pt)")
    return 0


def load_detector(path: str | Path, args: argparse.Namespace) -> Any:
    """A checkpoint's :class:`TorchDetector` or an ONNX model's ``OnnxDetector``, chosen by content.

    :func:`workbench.export.loader.load_detector` chooses (torch is imported only for a checkpoint;
    ``--device auto`` means CUDA when present, for onnxruntime too).
    """
    from workbench.export.loader import load_detector as choose_detector

    tiles = tile_settings(args)  # before loading the model: a bad flag costs nothing
    given = {k: getattr(args, k) for k in ("conf", "iou") if getattr(args, k) is not None}
    detector = choose_detector(
        path,
        **given,  # the others: the loader's defaults, which the help shows
        decode=args.decode,
        merge=args.merge,
        imgsz=args.imgsz or None,
        device=args.device,
    )
    if tiles is None:
        return detector
    from workbench.core.detection.tiles import TiledDetector

    return TiledDetector(detector, tiles)


def tile_settings(args: argparse.Namespace) -> Any:
    """``--tiles`` and ``--tile-overlap`` as :class:`~workbench.core.detection.tiles.TileSettings`;
    None without ``--tiles``."""
    from workbench.core.detection.tiles import TileSettings

    if args.tiles is None:
        if args.tile_overlap is not None:
            raise ConfigError("--tile-overlap goes with --tiles", field="--tile-overlap",
                              value=args.tile_overlap, show_value=False, show_field=False)
        return None
    overlap = TileSettings.overlap if args.tile_overlap is None else args.tile_overlap
    try:
        return TileSettings(size=args.tiles, overlap=overlap)
    except ValueError as e:  # "size must be ...": name the flag instead
        flag, value = ("--tiles", args.tiles) if str(e).startswith("size") else ("--tile-overlap", overlap)
        raise ConfigError(f"{flag} {str(e).split(' ', 1)[1]}", field=flag, value=value,
                          show_field=False) from None


def dataset_for_model(data: str, classes: tuple[str, ...], split: str | None) -> Any:
    """Load ``data`` and put it in the model's class order (every class must be one the model knows)."""
    from dataclasses import replace

    from workbench.datasets.io import load_dataset

    ds = load_dataset(data)
    unknown = [
        c for c in ds.classes if c not in classes and any(o.class_name == c for im in ds for o in im.objects)
    ]
    if unknown:
        raise InputError(
            f"the data has classes the model does not know: {unknown}; model classes: {list(classes)}",
            file=data,
            field="classes",
            show_value=False,
        )
    ds = replace(ds, classes=tuple(classes))
    if split:
        if split not in ds.splits:
            raise InputError(
                f"the data has no split {split!r} (splits: {list(ds.splits)})",
                file=data,
                field="split",
                show_value=False,
            )
        return ds.subset(split)
    return ds.subset("val") if "val" in ds.splits else ds


def _val(args: argparse.Namespace) -> int:
    from workbench.core.detection.breakdown import detection_breakdown, format_breakdown
    from workbench.core.detection.metrics import evaluate_detections
    from workbench.core.detection.predictions import predict_dataset
    from workbench.core.io_utils import published_path
    from workbench.core.output_folders import check_output_folder, output_folder
    from workbench.datasets.synth.truth_ranges import label_ranges

    from .evaluate import format_table, write_report

    out = Path(args.out) if args.out else Path(args.model).resolve().parent / "val"
    _check_fit_flags(args)
    check_output_folder(out, overwrite=True, command="val")  # before the detection, not after it
    detector = load_detector(args.model, args)
    ds = dataset_for_model(args.data, tuple(detector.classes), args.split)
    ranges = label_ranges(ds, args.truth, near=[args.data])  # before the detection: a bad file costs nothing
    conf, conf_source = detector.operating_conf, detector.conf_source
    detector.conf, detector.class_conf = 0.001, None  # mAP needs the whole score range; P/R and box metrics
    detections = predict_dataset(detector, ds, batch=args.batch, progress=True)  # use the operating conf
    fitted = _fit(args, detector, ds, detections) if args.fit_thresholds else None
    if fitted is not None:
        conf, conf_source = fitted.conf_for(detector.classes), f"{fitted.describe()}, fitted now"
    metrics = evaluate_detections(ds, detections, conf=conf)
    metrics["model"], metrics["data"] = str(args.model), str(args.data)
    metrics["decode"], metrics["thresholds"] = detector.decode, conf_source
    tiles = tile_settings(args)
    metrics["tiles"] = None if tiles is None else {"size": tiles.size, "overlap": tiles.overlap}
    if not isinstance(conf, float):  # per class: by name in the report
        metrics["conf"] = dict(zip(detector.classes, map(float, conf)))
    metrics["breakdown"] = detection_breakdown(
        ds, detections, thresholds=conf, ranges=ranges.ranges, range_note=ranges.note
    )
    with output_folder(out, overwrite=True, command="val") as build:  # a rerun replaces its own report
        paths = write_report(metrics, build, plots=args.plots)
        if fitted is not None:
            paths["model"] = _store_fitted(args.model, fitted, build)
    print(format_table(metrics))
    tiled = ("" if tiles is None
             else f"; tiled: {tiles.size} px windows, overlap {tiles.overlap:g}, and the whole image")
    print(f"decode {detector.decode}; thresholds: {conf_source}{tiled}")
    print(format_breakdown(metrics["breakdown"]))
    print(f"report: {', '.join(str(published_path(p)) for p in paths.values())}")
    return 0


def _check_fit_flags(args: argparse.Namespace) -> None:
    if args.target_precision is not None and not 0 < args.target_precision <= 1:
        raise ConfigError("--target-precision must be in (0, 1]", field="--target-precision",
                          value=args.target_precision, show_field=False)
    if args.target_precision is not None and not args.fit_thresholds:
        raise ConfigError("--target-precision goes with --fit-thresholds", field="--target-precision",
                          value=args.target_precision, show_value=False, show_field=False)
    if args.fit_thresholds and args.conf is not None:
        raise ConfigError("--conf and --fit-thresholds exclude each other: the fit chooses the thresholds",
                          field="--conf", value=args.conf, show_value=False, show_field=False)


def _fit(args: argparse.Namespace, detector: Any, ds: Any, detections: list) -> Any:
    from workbench.core.detection.thresholds import TARGET_PRECISION, fit_thresholds

    recorded = detector.thresholds.target_precision if detector.thresholds is not None else TARGET_PRECISION
    target = args.target_precision or recorded
    if not ds.num_objects:
        raise InputError("--fit-thresholds needs boxes; the split evaluated has none", file=args.data,
                         field="split", show_value=False)
    return fit_thresholds(ds, detections, target, source=f"{Path(args.data).name}, {detector.decode}")


def _store_fitted(model: str, fitted: Any, build: Path) -> Path:
    """The model with the fitted thresholds, written into the report folder under the model's name."""
    from workbench.export.loader import store_thresholds

    return store_thresholds(model, fitted, build / Path(model).name)


def _predict(args: argparse.Namespace) -> int:
    from workbench.core.detection.predictions import write_predictions
    from workbench.core.output_folders import check_output_folder, output_folder

    check_output_folder(args.out, overwrite=True, command="predict")  # before loading the model
    detector = load_detector(args.model, args)
    with output_folder(args.out, overwrite=True, command="predict") as build:  # a rerun replaces its own
        result = write_predictions(detector, args.images, build, batch=args.batch, draw=args.draw)
    print(
        f"{result['detections']} detections in {result['images']} images; written to {args.out} "
        "(predictions.json, voc/, yolo/, images/)"
    )
    print(f"decode {detector.decode}; thresholds: {detector.conf_source}")
    return 0
