"""Train the detector with default settings on the synthetic ``ward`` site and print its figures.

    .venv/bin/python benchmarks/train_synthetic.py                 # render ward (1000 + 200 images), train
    .venv/bin/python benchmarks/train_synthetic.py --data DIR --val-data DIR2   # an existing render
    .venv/bin/python benchmarks/train_synthetic.py --minutes 5 --skip-real

Prints mAP50, mAP50-95, median and p90 |height error| %, false positives per image, training
wall time and images/s, against issue 4's goals on the 2-core development machine (mAP50 >= 0.95,
mAP50-95 >= 0.80, median height error <= 1.5 %, at most 15 minutes of training); then the same
figures for the real raccoon set when ../shared/realdata holds it (no goal: a real-data sanity line).
Training is time-limited (``time_limit``): after the first epoch the number of epochs is fitted to
the budget and the cosine schedule is stretched to end there.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PRESETS = REPO / "workbench" / "presets"
REALDATA = Path(os.environ.get("LWB_REALDATA", REPO.parent / "shared" / "realdata"))
GOALS = {"map50": 0.95, "map50_95": 0.80, "height_err_pct_median": 1.5}


def render_ward(out: Path, images: int, seed: int) -> Path:
    """Render the ward preset with ``lwb synth`` (unless already there) and return what load_dataset reads."""
    from workbench.cli import main

    if not out.exists():
        args = [
            "synth",
            str(PRESETS / "site-ward.yaml"),
            str(PRESETS / "camera-robot-cam.yaml"),
            "--images",
            str(images),
            "--seed",
            str(seed),
            str(out),
        ]
        if main(args) != 0:
            sys.exit(f"lwb {' '.join(args)} failed")
    yamls = sorted(out.rglob("data.yaml"))
    return yamls[0] if yamls else out


def run(name: str, data: Path, val_data: Path | None, out: Path, minutes: float, extra: dict) -> dict:
    from workbench.datasets.io import load_dataset
    from workbench.training.checkpoint import load_checkpoint
    from workbench.training.evaluate import evaluate
    from workbench.training.settings import TrainSettings
    from workbench.training.train import train

    settings = TrainSettings(
        data=str(data),
        val_data=None if val_data is None else str(val_data),
        out=str(out),
        exist_ok=True,
        time_limit=minutes,
        **extra,
    )
    t0 = time.perf_counter()
    result = train(settings)
    wall = time.perf_counter() - t0
    train_seconds = sum(r["seconds"] for r in result["history"])
    model, meta = load_checkpoint(result["best"])
    ds = load_dataset(data)
    val = load_dataset(val_data, classes=ds.classes) if val_data else None
    if val is None:
        from workbench.training.data import split_train_val

        _, val = split_train_val(
            ds,
            train=settings.train_split,
            val=settings.val_split,
            fraction=settings.val_fraction,
            seed=settings.seed,
        )
    n_train = (
        len(ds.subset(settings.train_split)) if settings.train_split in ds.splits else len(ds) - len(val)
    )
    s = evaluate(model, val, imgsz=meta["imgsz"], conf=settings.conf, decode=settings.decode)["summary"]
    return {
        "name": name,
        "epochs": result["epochs"],
        "wall_s": wall,
        "train_s": train_seconds,
        "img_per_s": n_train * result["epochs"] / max(train_seconds, 1e-9),
        **s,
    }


def print_table(rows: list[dict]) -> None:
    cols = [
        ("name", "data", "{:<8}"),
        ("epochs", "epochs", "{:>6}"),
        ("map50", "mAP50", "{:>6.3f}"),
        ("map50_95", "mAP50-95", "{:>8.3f}"),
        ("height_err_pct_median", "|dh|%med", "{:>8.2f}"),
        ("height_err_pct_p90", "|dh|%p90", "{:>8.2f}"),
        ("fp_per_image", "FP/img", "{:>6.3f}"),
        ("train_s", "train s", "{:>7.0f}"),
        ("img_per_s", "img/s", "{:>6.1f}"),
    ]
    print(" ".join(f"{h:>{len(f.format(rows[0][k]))}}" for k, h, f in cols) if rows else "no runs")
    for r in rows:
        print(" ".join(f.format(r[k]) for k, _, f in cols))
    ward = rows[0] if rows and rows[0]["name"] == "ward" else None
    if ward:
        ok = [
            ward["map50"] >= GOALS["map50"],
            ward["map50_95"] >= GOALS["map50_95"],
            ward["height_err_pct_median"] <= GOALS["height_err_pct_median"],
            ward["train_s"] <= 15 * 60,
        ]
        print(
            f"goals (mAP50 >= 0.95, mAP50-95 >= 0.80, |dh| median <= 1.5 %, <= 15 min): "
            f"{' '.join('met' if g else 'MISSED' for g in ok)}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, help="an existing ward render (default: render one)")
    ap.add_argument("--val-data", type=Path, help="its validation render")
    ap.add_argument("--images", type=int, default=1000)
    ap.add_argument("--val-images", type=int, default=200)
    ap.add_argument("--minutes", type=float, default=15.0, help="training time budget per run")
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "bench_train")
    ap.add_argument("--skip-real", action="store_true")
    args = ap.parse_args()
    rows = []
    if args.data:
        data, val = args.data, args.val_data
    else:
        data = render_ward(args.work / "ward_train", args.images, seed=1)
        val = render_ward(args.work / "ward_val", args.val_images, seed=2)
    name = "ward" if not args.data else args.data.stem
    rows.append(run(name, data, val, args.work / "run_ward", args.minutes, {}))
    raccoon = REALDATA / "raccoon"
    if not args.skip_real and raccoon.is_dir():
        rows.append(run("raccoon", raccoon, None, args.work / "run_raccoon", args.minutes, {}))
    print_table(rows)


if __name__ == "__main__":
    main()
