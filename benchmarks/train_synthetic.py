"""Train the detector with default settings on the synthetic ``ward`` site and print its figures.

    .venv/bin/python benchmarks/train_synthetic.py                  # render ward (1000 + 200 images), train
    .venv/bin/python benchmarks/train_synthetic.py --data /tmp/ward1200/yolo/data.yaml   # an existing render
    .venv/bin/python benchmarks/train_synthetic.py --images 200 --val-images 40 --minutes 1.5 --skip-real
    .venv/bin/python benchmarks/train_synthetic.py --set lr=0.004 --set batch=16     # other settings

Prints mAP50, mAP50-95, median and p90 |height error| %, false positives per image, training
wall time and images/s, against issue 4's goals on the 2-core development machine (mAP50 >= 0.95,
mAP50-95 >= 0.80, median height error <= 1.5 %, at most 15 minutes of training); then the same
figures for the real raccoon set when ../shared/realdata holds it (no goal: a real-data sanity line).
Training is time-limited (``time_limit``): after the first epoch the number of epochs is fitted to
the budget and the cosine schedule is stretched to end there. The machine's load average is
printed beside the figures: other processes on the same cores slow a time-limited run down.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
REALDATA = Path(os.environ.get("LWB_REALDATA", REPO.parent / "shared" / "realdata"))
GOALS = {"map50": 0.95, "map50_95": 0.80, "height_err_pct_median": 1.5}


def render_ward(out: Path, n_train: int, n_val: int, seed: int) -> Path:
    """Render the ward (train + val splits, YOLO) with the synth API unless ``out`` already holds it."""
    from workbench.datasets.synth import render_dataset

    data_yaml = out / "yolo" / "data.yaml"
    manifest = out / "manifest.json"
    if data_yaml.is_file() and manifest.is_file():
        meta = json.loads(manifest.read_text(encoding="utf-8"))
        if meta.get("n_images") == n_train + n_val and meta.get("seed") == seed:
            return data_yaml
    render_dataset(
        "ward",
        "robot-cam",
        out,
        n_images=n_train + n_val,
        seed=seed,
        val_fraction=n_val / (n_train + n_val),
        formats=("yolo",),
        overwrite=True,
    )
    return data_yaml


def dataset_name(path: Path) -> str:
    """The folder that names a dataset: ``/tmp/ward1200/yolo/data.yaml`` -> ``ward1200``."""
    parts = [p for p in path.resolve().parts if p not in ("data.yaml", "yolo", "voc", "coco", "labels")]
    return parts[-1] if parts else str(path)


def load_average() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def parse_overrides(pairs: list[str]) -> dict[str, Any]:
    """``key=value`` pairs; values parsed as YAML scalars (``lr=0.004``, ``augment=none``)."""
    import yaml

    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"--set expects key=value. Got {pair!r} instead.")
        out[key] = yaml.safe_load(value)
    return out


def run(name: str, data: Path, val_data: Path | None, out: Path, minutes: float, extra: dict) -> dict:
    from workbench.core.config import from_mapping
    from workbench.training.checkpoint import load_checkpoint
    from workbench.training.data import training_datasets
    from workbench.training.evaluate import evaluate
    from workbench.training.settings import TrainSettings
    from workbench.training.train import train

    settings = from_mapping(
        TrainSettings,
        {
            "data": str(data),
            "val_data": None if val_data is None else str(val_data),
            "out": str(out),
            "exist_ok": True,
            "time_limit": minutes,
            "epochs": 300,  # the time limit decides
            **extra,
        },
    )
    load_before = load_average()
    t0 = time.perf_counter()
    result = train(settings)
    wall = time.perf_counter() - t0
    model, meta = load_checkpoint(result["best"])
    train_ds, val = training_datasets(settings)  # the run's own split
    s = evaluate(model, val, imgsz=meta["imgsz"], conf=settings.conf, decode=settings.decode)["summary"]
    train_seconds = sum(r["seconds"] for r in result["history"])
    return {
        "name": name,
        "train": len(train_ds),
        "val": len(val),
        "epochs": result["epochs"],
        "wall_s": wall,
        "img_per_s": len(train_ds) * result["epochs"] / max(train_seconds, 1e-9),
        "load": f"{load_before} -> {load_average()}",
        **s,
    }


COLUMNS = [
    ("name", "data", "{:<8}"),
    ("train", "train", "{:>5}"),
    ("val", "val", "{:>4}"),
    ("epochs", "epochs", "{:>6}"),
    ("map50", "mAP50", "{:>6.3f}"),
    ("map50_95", "mAP50-95", "{:>8.3f}"),
    ("height_err_pct_median", "|dh|%med", "{:>8.2f}"),
    ("height_err_pct_p90", "|dh|%p90", "{:>8.2f}"),
    ("fp_per_image", "FP/img", "{:>6.3f}"),
    ("wall_s", "wall s", "{:>6.0f}"),
    ("img_per_s", "img/s", "{:>6.1f}"),
]


def print_table(rows: list[dict], minutes: float) -> None:
    if not rows:
        print("no runs")
        return
    header = " ".join(f"{h:>{len(f.format(rows[0][k]))}}" for k, h, f in COLUMNS)
    print(f"{header}  load average before -> after")
    for r in rows:
        print(" ".join(f.format(r[k]) for k, _, f in COLUMNS) + f"  {r['load']}")
    ward = rows[0] if rows[0]["name"].startswith("ward") else None
    if ward:
        ok = [
            ward["map50"] >= GOALS["map50"],
            ward["map50_95"] >= GOALS["map50_95"],
            ward["height_err_pct_median"] <= GOALS["height_err_pct_median"],
            ward["wall_s"] <= 15 * 60,
        ]
        print(
            f"goals (mAP50 >= 0.95, mAP50-95 >= 0.80, |dh| median <= 1.5 %, <= 15 min; "
            f"budget {minutes:g} min): {' '.join('met' if g else 'MISSED' for g in ok)}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, help="an existing dataset (default: render the ward)")
    ap.add_argument("--val-data", type=Path, help="its validation set (default: its val split)")
    ap.add_argument("--images", type=int, default=1000, help="ward training images to render")
    ap.add_argument("--val-images", type=int, default=200, help="ward validation images to render")
    ap.add_argument("--seed", type=int, default=0, help="seed of the ward render")
    ap.add_argument("--minutes", type=float, default=15.0, help="training time budget per run")
    ap.add_argument("--real-minutes", type=float, help="budget of the raccoon run (default: --minutes)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a TrainSettings field")
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "bench_train")
    ap.add_argument("--skip-real", action="store_true")
    args = ap.parse_args()
    extra = parse_overrides(args.set)
    if args.data:
        data, val, name = args.data, args.val_data, dataset_name(args.data)
    else:
        data, val = render_ward(args.work / "ward", args.images, args.val_images, args.seed), None
        name = "ward"
    rows = [run(name, data, val, args.work / "run_ward", args.minutes, extra)]
    raccoon = REALDATA / "raccoon"
    if not args.skip_real and raccoon.is_dir():
        minutes = args.minutes if args.real_minutes is None else args.real_minutes
        rows.append(run("raccoon", raccoon, None, args.work / "run_raccoon", minutes, extra))
    print_table(rows, args.minutes)


if __name__ == "__main__":
    main()
