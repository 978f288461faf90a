"""Train ours and Ultralytics YOLOv8n from scratch on the same split and minutes, and score them alike.

Box height is what ranging consumes, so beside mAP50 and mAP50-95 this compares the median box-height
error at a FIXED RECALL: each detector's matched detections (IoU >= 0.5, greedy by score) sorted by
score, the top-scoring ones taken until they cover ``--recall`` of the ground-truth boxes (0.5 by
default). At a score threshold instead, a detector that finds fewer boxes is scored on the easy ones.

The split may be given as list files: what ``lwb split --val 0.2 --seed 0 SRC OUT`` writes
(``OUT/data.yaml`` naming ``train.txt`` / ``val.txt`` of image paths; the labels stay in SRC):

    .venv/bin/lwb split --val 0.2 --seed 0 ../shared/realdata/raccoon /tmp/raccoon_split
    .venv/bin/python benchmarks/compare_yolov8n.py run --data ../shared/realdata/raccoon \\
        --split /tmp/raccoon_split --minutes 5 --out runs/cmp_raccoon

``run`` = ``prepare`` (a YOLO copy of the split in OUT/data, for Ultralytics), ``ours`` (trains the
workbench's detector, predicts the val images into OUT/ours), ``train`` (YOLOv8n into OUT/yolov8n,
when Ultralytics is importable) and ``score``. Ultralytics is not one of the workbench's
dependencies; without it ``run`` says so, scores ours, and YOLOv8n is trained in an environment of
its own, then scored with the workbench's:

    python -m venv /tmp/yolo-venv
    /tmp/yolo-venv/bin/pip install torch==2.14.1 torchvision==0.29.1 ultralytics pyyaml
    /tmp/yolo-venv/bin/python benchmarks/compare_yolov8n.py train --data runs/cmp_raccoon/data/data.yaml \\
        --minutes 5 --out runs/cmp_raccoon
    .venv/bin/python benchmarks/compare_yolov8n.py score --data ../shared/realdata/raccoon \\
        --split /tmp/raccoon_split --out runs/cmp_raccoon

(pip refuses PyPI's torchvision beside this machine's torch 2.13 CPU file; 2.14.1 + torchvision
0.29.1 lie on this disk as well.) ``train`` trains ``yolov8n.yaml`` from scratch (no weights, no
download) with Ultralytics' defaults at the same image size and batch as ours, limited by its
``time`` argument, in float32 (Ultralytics uses mixed precision on CUDA only), then predicts the val
images at score 0.001 (as our evaluation does) into OUT/yolov8n/predictions.json.

``--weights CKPT`` (``run`` and ``ours``) also trains ours from CKPT, a pretraining on randomized
synthetic renders (``benchmarks/train_synthetic.py``'s best.pt), for the same minutes, into
OUT/ours+pretrained: whether the pretraining helps on real photos. The classes are matched by name
(``training/finetune.py``); the real set's are new, so only the backbone, neck and box branches
carry over.

Its figures, and those of an earlier comparison on the ward render, are in benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import statistics
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
SPLITS = ("train", "val", "test")
MODELS = ("ours", "yolov8n")
PRETRAINED = "ours+pretrained"  # ours, started from --weights (a pretraining on randomized renders)


# --------------------------------------------------------------------------------------------
# The split as list files, and the fixed-recall figure (pure, no workbench import)
# --------------------------------------------------------------------------------------------


def read_list_split(split: Path) -> dict[str, list[Path]]:
    """The image paths (resolved) of each split named by list files.

    ``split``: a data.yaml whose ``train``/``val``/``test`` name ``.txt`` lists (as ``lwb split``
    writes), or a folder holding such a data.yaml or the ``train.txt``/``val.txt`` lists themselves.
    A list holds one image path a line; a relative one is relative to the list's folder (as
    Ultralytics reads it); blank lines and ``#`` comments are skipped.
    """
    import yaml

    split = Path(split)
    if split.is_dir() and not (split / "data.yaml").is_file():
        lists = {name: split / f"{name}.txt" for name in SPLITS if (split / f"{name}.txt").is_file()}
    else:
        data_yaml = split / "data.yaml" if split.is_dir() else split
        meta = yaml.safe_load(data_yaml.read_text(encoding="utf-8")) or {}
        root = Path(meta.get("path") or data_yaml.parent)
        root = root if root.is_absolute() else data_yaml.parent / root
        lists = {}
        for name in SPLITS:
            entry = meta.get(name)
            if entry is None:
                continue
            if not str(entry).endswith(".txt"):
                raise SystemExit(
                    f"{data_yaml}: {name}: must name a .txt list of images. Got {entry!r} instead."
                )
            lists[name] = root / str(entry)
    if "train" not in lists or "val" not in lists:
        raise SystemExit(
            f"{split}: needs train and val lists (train.txt, val.txt). Got {sorted(lists)} instead."
        )
    return {name: _read_list(path) for name, path in lists.items()}


def _read_list(path: Path) -> list[Path]:
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            p = Path(line)
            out.append((p if p.is_absolute() else path.parent / p).resolve())
    return out


def assign_splits(image_paths: Sequence[Path], lists: Mapping[str, Sequence[Path]]) -> list[str | None]:
    """Each image's split by its resolved path (by file name where the lists were written elsewhere and
    the name is unique); None for an image no list names. Refuses a listed image that is not there."""
    by_path = {Path(p).resolve(): i for i, p in enumerate(image_paths)}
    names: dict[str, list[int]] = {}
    for i, p in enumerate(image_paths):
        names.setdefault(Path(p).name, []).append(i)
    out: list[str | None] = [None] * len(image_paths)
    for split, paths in lists.items():
        missing = []
        for p in paths:
            i = by_path.get(p)
            if i is None and len(names.get(p.name, ())) == 1:
                i = names[p.name][0]
            if i is None:
                missing.append(str(p))
            else:
                out[i] = split
        if missing:
            raise SystemExit(
                f"{len(missing)} images of the {split} list are not in the dataset, e.g. {missing[:2]}"
            )
    return out


def height_error_at_recall(
    scores: Sequence[float], height_err_pct: Sequence[float], n_gt: int, recall: float
) -> dict[str, Any]:
    """The |height error| of the top-scoring matched detections that cover ``recall`` of ``n_gt`` boxes.

    ``scores`` and ``height_err_pct`` are one per matched detection (at every score). Returns
    ``boxes`` (taken), ``score`` (the lowest taken), ``height_err_pct_median``/``_p90`` (NaN where the
    detector never reaches ``recall``), ``reached`` and ``max_recall`` (all its matches).
    """
    if not 0 < recall <= 1:
        raise ValueError(f"recall must lie in (0, 1]. Got {recall!r} instead.")
    if len(scores) != len(height_err_pct):
        raise ValueError("scores and height_err_pct must be as long as each other")
    nan = float("nan")
    max_recall = len(scores) / n_gt if n_gt else nan
    need = math.ceil(recall * n_gt - 1e-9)
    if n_gt == 0 or len(scores) < need:
        return {
            "boxes": 0,
            "score": nan,
            "height_err_pct_median": nan,
            "height_err_pct_p90": nan,
            "reached": False,
            "max_recall": max_recall,
        }
    order = sorted(range(len(scores)), key=lambda i: -scores[i])[:need]
    err = sorted(abs(height_err_pct[i]) for i in order)
    p90 = err[min(len(err) - 1, math.ceil(0.9 * len(err)) - 1)]
    return {
        "boxes": need,
        "score": float(scores[order[-1]]),
        "height_err_pct_median": statistics.median(err),
        "height_err_pct_p90": float(p90),
        "reached": True,
        "max_recall": max_recall,
    }


# --------------------------------------------------------------------------------------------
# The workbench side: the split dataset, our run, scoring
# --------------------------------------------------------------------------------------------


def split_dataset(data: Path, split: Path | None) -> Any:
    """The labelled dataset at ``data`` with the splits of ``split``'s lists (its own without them);
    images no list names are left out."""
    from workbench.datasets.io import load_dataset

    ds = load_dataset(data)
    if split is None:
        return ds
    labels = assign_splits([ds.image_path(im) for im in ds.images], read_list_split(split))
    from dataclasses import replace

    kept = [replace(im, split=s) for im, s in zip(ds.images, labels) if s is not None]
    if len(kept) < len(ds.images):
        print(f"{len(ds.images) - len(kept)} images of {data} are in no list: left out")
    return ds.with_images(kept)


def prepare(args: argparse.Namespace) -> Path:
    """A YOLO copy of the split in OUT/data (images/<split>/, labels/<split>/), for Ultralytics."""
    from workbench.datasets.io import save_dataset

    ds = split_dataset(args.data, args.split)
    out = args.out / "data"
    save_dataset(ds, out, format="yolo", image_mode="copy", if_exists="replace")
    counts = {s: len(ds.subset(s)) for s in ds.splits}
    print(f"prepared {out} for Ultralytics: {counts}")
    return out / "data.yaml"


def entries_of(ds: Any, detections: Sequence[Any]) -> list[dict[str, Any]]:
    """``lwb predict``-style predictions.json entries (file names as paths)."""
    return [
        {
            "path": Path(im.path).name,
            "width": im.width,
            "height": im.height,
            "detections": [
                {
                    "class_name": ds.classes[int(c)],
                    "class_id": int(c),
                    "score": float(s),
                    "box": [float(v) for v in b],
                }
                for b, s, c in zip(det.boxes, det.scores, det.class_ids)
            ],
        }
        for im, det in zip(ds.images, detections)
    ]


def ours(args: argparse.Namespace) -> None:
    """Train the workbench's detector on the train split for ``--minutes``; predict the val split."""
    from workbench.core.detection.decode import DecodeSettings
    from workbench.training.predict import TorchDetector
    from workbench.training.settings import TrainSettings
    from workbench.training.train import train

    ds = split_dataset(args.data, args.split)
    out = args.out / (PRETRAINED if args.weights else "ours")
    settings = TrainSettings(
        weights=str(args.weights) if args.weights else None,
        data=str(args.data),
        out=str(out / "run"),
        exist_ok=True,
        imgsz=args.imgsz,
        batch=args.batch,
        epochs=300,
        time_limit=args.minutes,
    )
    train_ds, val = ds.subset("train"), ds.subset("val")
    t0 = time.perf_counter()
    result = train(settings, dataset=train_ds, val_dataset=val)
    wall = time.perf_counter() - t0
    detector = TorchDetector.from_checkpoint(result["best"], decoding=DecodeSettings(conf=0.001))
    dets = detector.predict_dataset(val, batch=16)
    out.mkdir(parents=True, exist_ok=True)
    (out / "predictions.json").write_text(json.dumps(entries_of(val, dets)), encoding="utf-8")
    epochs = int(result.get("epochs_done", len(result["history"])))
    info = {
        "wall_s": wall,
        "epochs": epochs,
        "train": len(train_ds),
        "img_per_s": len(train_ds) * epochs / wall,
        "params": sum(p.numel() for p in detector.model.parameters()),
        "imgsz": args.imgsz,
        "batch": args.batch,
        "load": load_average(),
        "warnings": list(result.get("warnings") or []),
        "weights": str(args.weights) if args.weights else None,
    }
    (out / "train_info.json").write_text(json.dumps(info, indent=2), encoding="utf-8")
    print(json.dumps(info))


def score_model(val: Any, folder: Path, recall: float) -> dict[str, Any]:
    """mAP, the box metrics at score 0.25 and the height error at ``recall`` of one model's predictions."""
    from workbench.core.detection.metrics import box_error_rows, evaluate_detections
    from workbench.core.detection.predictions import detections_from_json, read_predictions

    entries = read_predictions(folder / "predictions.json")
    by_name = {e["path"]: d for e, d in zip(entries, detections_from_json(entries))}
    missing = [im.path for im in val.images if Path(im.path).name not in by_name]
    if missing:
        raise SystemExit(f"{folder}/predictions.json lacks {len(missing)} val images, e.g. {missing[0]}")
    dets = [by_name[Path(im.path).name] for im in val.images]
    s = evaluate_detections(val, dets, conf=0.25)["summary"]
    _, _, n_gt, rows = box_error_rows(val, dets, conf=0.0, match_iou=0.5)
    at = height_error_at_recall(
        [r["score"] for r in rows], [r["height_err_pct"] for r in rows], int(n_gt.sum()), recall
    )
    info = json.loads((folder / "train_info.json").read_text(encoding="utf-8"))
    return {**s, "at_recall": at, "info": info}


def score(args: argparse.Namespace) -> None:
    val = split_dataset(args.data, args.split).subset("val")
    r = args.recall
    print(
        f"{len(val)} val images; |dh| at recall {r:g}: the top-scoring matched boxes covering {r:.0%} "
        "of the truth boxes"
    )
    print(
        f"{'model':>8} {'params':>7} {'epochs':>6} {'mAP50':>6} {'mAP50-95':>8} {'|dh|%med':>8} "
        f"{'matched':>7} "
        f"{'|dh|%med@R':>10} {'p90@R':>6} {'score@R':>7} {'wall s':>6}"
    )
    for name in (*MODELS, PRETRAINED):
        folder = args.out / name
        if name == PRETRAINED and not folder.is_dir():
            continue
        if not (folder / "predictions.json").is_file():
            print(
                f"{name:>8} no predictions in {folder}"
                + (f": {YOLO_HOWTO.replace('OUT', str(args.out))}" if name == "yolov8n" else "")
            )
            continue
        m = score_model(val, folder, r)
        at, info = m["at_recall"], m["info"]
        note = "" if at["reached"] else f"  (reaches recall {at['max_recall']:.2f} only)"
        print(
            f"{name:>8} {info['params'] / 1e6:6.2f}M {info['epochs']:>6} {m['map50']:6.3f} "
            f"{m['map50_95']:8.3f} "
            f"{m['height_err_pct_median']:8.2f} {m['matched']:>7} {at['height_err_pct_median']:10.2f} "
            f"{at['height_err_pct_p90']:6.2f} {at['score']:7.3f} {info['wall_s']:6.0f}{note}"
        )
        for w in info.get("warnings", []):
            print(f"         WARNING: {w}")
    print(f"load average now {load_average()}")


YOLO_HOWTO = (
    "Ultralytics is not importable here; train YOLOv8n in an environment of its own "
    "(python -m venv /tmp/yolo-venv; /tmp/yolo-venv/bin/pip install ultralytics pyyaml; "
    "/tmp/yolo-venv/bin/python benchmarks/compare_yolov8n.py train --data OUT/data/data.yaml --out OUT), "
    "then run score again"
)


def load_average() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


# --------------------------------------------------------------------------------------------
# The Ultralytics side (its own environment: imports only ultralytics and yaml)
# --------------------------------------------------------------------------------------------


def copy_yolo_dataset(data_yaml: Path, out: Path) -> Path:
    """Copy a YOLO dataset (its data.yaml's folder) to ``out``; return the copy's data.yaml."""
    import yaml

    meta = yaml.safe_load(data_yaml.read_text(encoding="utf-8"))
    if any(str(meta.get(k, "")).endswith(".txt") for k in SPLITS):
        raise SystemExit(
            f"{data_yaml} names list files; run `prepare` (or `run`) first and train on OUT/data/data.yaml"
        )
    root = Path(meta.get("path") or data_yaml.parent)
    root = root if root.is_absolute() else data_yaml.parent / root
    if out.exists():
        shutil.rmtree(out)
    shutil.copytree(root, out, ignore=shutil.ignore_patterns("*.cache"))
    meta["path"] = str(out)
    copy = out / "data.yaml"
    copy.write_text(yaml.safe_dump(meta, sort_keys=False), encoding="utf-8")
    return copy


def val_images(data_yaml: Path) -> list[Path]:
    import yaml

    meta = yaml.safe_load(data_yaml.read_text(encoding="utf-8"))
    folder = Path(meta["path"]) / meta["val"]
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))


def train_yolo(args: argparse.Namespace) -> None:
    try:
        from ultralytics import YOLO
    except ImportError:
        raise SystemExit(YOLO_HOWTO) from None

    out = (args.out / "yolov8n").resolve()
    out.mkdir(parents=True, exist_ok=True)
    data = copy_yolo_dataset(args.data.resolve(), out / "data")
    model = YOLO("yolov8n.yaml")  # the architecture only: weights start random
    t0 = time.perf_counter()
    model.train(
        data=str(data),
        imgsz=args.imgsz,
        batch=args.batch,
        epochs=300,
        time=args.minutes / 60,
        device="cpu",
        workers=0,
        pretrained=False,
        amp=False,
        plots=False,
        seed=0,
        project=str(out),
        name="train",
        exist_ok=True,
        verbose=False,
    )
    wall = time.perf_counter() - t0
    trainer = model.trainer
    best = YOLO(str(trainer.best))
    entries = []
    for path in val_images(data):
        r = best.predict(
            str(path), imgsz=args.imgsz, conf=0.001, iou=0.6, max_det=100, device="cpu", verbose=False
        )[0]
        h, w = r.orig_shape
        entries.append(
            {
                "path": path.name,
                "width": int(w),
                "height": int(h),
                "detections": [
                    {
                        "class_name": r.names[int(c)],
                        "class_id": int(c),
                        "score": float(s),
                        "box": [float(v) for v in b],
                    }
                    for b, s, c in zip(r.boxes.xyxy.tolist(), r.boxes.conf.tolist(), r.boxes.cls.tolist())
                ],
            }
        )
    (out / "predictions.json").write_text(json.dumps(entries), encoding="utf-8")
    n_train = sum(1 for _ in (Path(data.parent) / "images" / "train").iterdir())
    epochs = int(trainer.epoch) + 1
    info = {
        "wall_s": wall,
        "epochs": epochs,
        "train": n_train,
        "img_per_s": n_train * epochs / wall,
        "params": sum(p.numel() for p in best.model.parameters()),
        "imgsz": args.imgsz,
        "batch": args.batch,
        "load": load_average(),
    }
    (out / "train_info.json").write_text(json.dumps(info, indent=2), encoding="utf-8")
    print(json.dumps(info))


def run_all(args: argparse.Namespace) -> None:
    data_yaml = prepare(args)
    ours(argparse.Namespace(**{**vars(args), "weights": None}))
    if args.weights:
        ours(args)
    try:
        import ultralytics  # noqa: F401
    except ImportError:
        print(YOLO_HOWTO.replace("OUT", str(args.out)), file=sys.stderr)
    else:
        train_yolo(argparse.Namespace(**{**vars(args), "data": data_yaml}))
    score(args)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="step", required=True)
    steps = {
        name: sub.add_parser(name, help=text)
        for name, text in (
            ("run", "prepare, ours, train (when Ultralytics is importable) and score"),
            ("prepare", "a YOLO copy of the split in OUT/data, for Ultralytics"),
            ("ours", "train the workbench's detector; predictions in OUT/ours"),
            ("train", "train YOLOv8n with Ultralytics (its own environment); predictions in OUT/yolov8n"),
            ("score", "score OUT/ours and OUT/yolov8n with the workbench's evaluation"),
        )
    }
    for name, p in steps.items():
        help_data = "the YOLO data.yaml `prepare` wrote" if name == "train" else "the labelled dataset"
        p.add_argument("--data", type=Path, required=True, help=help_data)
        p.add_argument("--out", type=Path, default=REPO / "runs" / "bench_yolov8n")
        if name != "train":
            p.add_argument(
                "--split", type=Path, help="list files of the split (lwb split's OUT or data.yaml)"
            )
        if name in ("run", "ours"):
            p.add_argument("--weights", type=Path, help="ours also from this checkpoint: a pretraining "
                           f"on randomized synthetic renders, predicted into OUT/{PRETRAINED}")
        if name in ("run", "ours", "train"):
            p.add_argument("--minutes", type=float, default=5.0)
            p.add_argument("--imgsz", type=int, default=320)
            p.add_argument("--batch", type=int, default=8)
        if name in ("run", "score"):
            p.add_argument("--recall", type=float, default=0.5, help="recall of the |dh| comparison")
    args = ap.parse_args()
    {"run": run_all, "prepare": prepare, "ours": ours, "train": train_yolo, "score": score}[args.step](args)


if __name__ == "__main__":
    main()
