"""Train Ultralytics YOLOv8n from scratch on the same data and time budget, and score it as ours.

Issue 4's aim beyond its goals is a detector that reaches them faster and with better boxes than the
general-purpose small detectors trained from scratch on the same data and time. YOLOv8n is one of
those; Ultralytics is not one of the workbench's dependencies, so this runs in two steps:

    # 1. in an environment of its own (pip refuses PyPI's torchvision beside this machine's torch
    #    2.13 CPU file; 2.14.1 + torchvision 0.29.1 lie on this disk as well):
    python -m venv /tmp/yolo-venv
    /tmp/yolo-venv/bin/pip install torch==2.14.1 torchvision==0.29.1 ultralytics
    /tmp/yolo-venv/bin/python benchmarks/compare_yolov8n.py train --data /tmp/ward1200/yolo/data.yaml \\
        --minutes 15 --out runs/yolov8n
    # 2. with the workbench's own environment: the same COCOeval and box metrics as train_synthetic.py
    .venv/bin/python benchmarks/compare_yolov8n.py score --data /tmp/ward1200/yolo/data.yaml \\
        --out runs/yolov8n

``train`` copies the YOLO dataset into ``OUT/data`` first (Ultralytics writes label caches beside
the labels, and inputs are never modified), trains ``yolov8n.yaml`` from scratch (no weights, no
download) with Ultralytics' defaults at the same image size and batch as ours, limited by its
``time`` argument, then predicts the validation images at score 0.001 (as our evaluation does) and
writes ``OUT/predictions.json`` in ``lwb predict``'s format and ``OUT/train_info.json``.

Measured here (2 cores, 15 minutes each, the ward render of train_synthetic.py, 1000 + 200 images):

    model     params epochs  mAP50 mAP50-95 |dh|%med |dh|%p90 FP/img  img/s
    ours       1.35M     29  0.985    0.892     1.40     4.96  0.170   32.7
    yolov8n    3.01M      9  0.813    0.546     4.02    16.39  0.295    9.9

YOLOv8n trains in float32 here (Ultralytics uses mixed precision on CUDA only; ours runs bfloat16
where the CPU computes it natively), with Ultralytics 8.4.190 on torch 2.14.1.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def copy_yolo_dataset(data_yaml: Path, out: Path) -> Path:
    """Copy a YOLO dataset (its data.yaml's folder) to ``out``; return the copy's data.yaml."""
    import yaml

    meta = yaml.safe_load(data_yaml.read_text(encoding="utf-8"))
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


def train(args: argparse.Namespace) -> None:
    from ultralytics import YOLO

    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    data = copy_yolo_dataset(args.data.resolve(), out / "data")
    model = YOLO("yolov8n.yaml")  # the architecture only: weights start random
    t0 = time.perf_counter()
    model.train(
        data=str(data),
        imgsz=args.imgsz,
        batch=args.batch,
        epochs=300,  # the time limit decides, as in train_synthetic.py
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
        r = best.predict(str(path), imgsz=args.imgsz, conf=0.001, iou=0.6, max_det=100, device="cpu",
                         verbose=False)[0]
        h, w = r.orig_shape
        entries.append({
            "path": path.name,
            "width": int(w),
            "height": int(h),
            "detections": [
                {"class_name": r.names[int(c)], "class_id": int(c), "score": float(s),
                 "box": [float(v) for v in b]}
                for b, s, c in zip(r.boxes.xyxy.tolist(), r.boxes.conf.tolist(), r.boxes.cls.tolist())
            ],
        })
    (out / "predictions.json").write_text(json.dumps(entries), encoding="utf-8")
    n_train = sum(1 for _ in (Path(data.parent) / "images" / "train").iterdir())
    epochs = int(trainer.epoch) + 1
    info = {"wall_s": wall, "epochs": epochs, "train": n_train, "img_per_s": n_train * epochs / wall,
            "params": sum(p.numel() for p in best.model.parameters()), "imgsz": args.imgsz,
            "batch": args.batch, "load": " ".join(f"{x:.2f}" for x in os.getloadavg())}
    (out / "train_info.json").write_text(json.dumps(info, indent=2), encoding="utf-8")
    print(json.dumps(info))


def score(args: argparse.Namespace) -> None:
    from workbench.core.detection.metrics import evaluate_detections
    from workbench.core.detection.predictions import detections_from_json, read_predictions
    from workbench.datasets.io import load_dataset

    val = load_dataset(args.data).subset("val")
    entries = read_predictions(args.out / "predictions.json")
    by_name = {e["path"]: d for e, d in zip(entries, detections_from_json(entries))}
    missing = [im.path for im in val.images if Path(im.path).name not in by_name]
    if missing:
        raise SystemExit(f"predictions.json lacks {len(missing)} validation images, e.g. {missing[0]}")
    dets = [by_name[Path(im.path).name] for im in val.images]
    s = evaluate_detections(val, dets, conf=0.25)["summary"]
    info = json.loads((args.out / "train_info.json").read_text(encoding="utf-8"))
    print("   model  params epochs  mAP50 mAP50-95 |dh|%med |dh|%p90 FP/img wall s  img/s")
    print(f"yolov8n {info['params'] / 1e6:6.2f}M {info['epochs']:>6} {s['map50']:6.3f} {s['map50_95']:8.3f} "
          f"{s['height_err_pct_median']:8.2f} {s['height_err_pct_p90']:8.2f} {s['fp_per_image']:6.3f} "
          f"{info['wall_s']:6.0f} {info['img_per_s']:6.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="step", required=True)
    t = sub.add_parser("train", help="train and predict with Ultralytics (its own environment)")
    s = sub.add_parser("score", help="score the predictions with the workbench's evaluation")
    for p in (t, s):
        p.add_argument("--data", type=Path, required=True, help="a YOLO data.yaml with train and val")
        p.add_argument("--out", type=Path, default=REPO / "runs" / "bench_yolov8n")
    t.add_argument("--minutes", type=float, default=15.0)
    t.add_argument("--imgsz", type=int, default=320)
    t.add_argument("--batch", type=int, default=8)
    args = ap.parse_args()
    if args.step == "train":
        train(args)
    else:
        score(args)


if __name__ == "__main__":
    main()
