"""Small, distant landmarks: the detector's candidates side by side, at the same training budget.

    .venv/bin/python benchmarks/small_landmarks.py --model demo_out/model.onnx \\
        --eval demo_out/eval/voc --eval demo_out/eval_held_out/voc \\
        --train-imgsz 416 --data demo_out/checks/split/data.yaml --config demo_out/train/settings.yaml

(after ``lwb demo``: its model, its two evaluation sets, its training split and settings). Candidates:

- each ``--model`` as it is: the whole frame letterboxed to the model's input (320 for the demo's);
- each ``--model`` with tiled inference at each ``--tiles`` side (default 320 and 384): the frame's
  overlapping windows and the whole frame, merged (``lwb val --tiles``);
- with ``--train-imgsz S``: a model trained at input ``S`` on ``--data`` with ``--config``'s settings
  (its ``time_limit``: the demo model's budget), exported to ONNX (``lwb train``, ``lwb export``);
- with ``--train-stride4``: the same at ``--config``'s input with a fourth output map at stride 4
  (``lwb train --strides 4,8,16,32``: 80 x 80 more anchor points at 320).

Every candidate is scored as ``lwb val`` scores (``--conf`` for the tables, the whole score range for
mAP) on each ``--eval`` set: mAP50-95, recall and median |height error| by range (0-3, 3-6, 6-10, over
10 m, from the render's groundtruth.jsonl) and by box height in pixels, and false boxes per image;
beside them the detector's milliseconds per frame on one core (onnxruntime with one thread, pinned,
median over ``--time-frames`` frames of the first set: a tiled frame runs ``1 + windows`` models).
Prints the CPU model and the load average; never asserts.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
LWB = str(Path(sys.executable).with_name("lwb"))
RANGE_BINS = ("0-3 m", "3-6 m", "6-10 m", ">= 10 m")
HEIGHT_BINS = ("< 16 px", "16-32 px", "32-64 px", "64-128 px")


def machine_line() -> str:
    out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    model = next((ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name")), "?")
    return f"CPU: {model}; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}"


def run(argv: list[str]) -> None:
    print("$", " ".join(argv), flush=True)
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)


def train_candidate(args: argparse.Namespace, name: str, flags: list[str]) -> Path:
    """A model trained with ``--config`` and ``flags`` in ``work/name``, exported beside its run."""
    run_dir = args.work / name
    onnx = run_dir / "model.onnx"
    if not onnx.is_file():
        run([LWB, "train", str(args.data), "--config", str(args.config), *flags, "--out", str(run_dir),
             "--exist-ok"])
        run([LWB, "export", str(run_dir / "best.pt"), "--out", str(onnx), "--overwrite"])
    return onnx


def score(model: Path, data: Path, out: Path, conf: float, tiles: int | None) -> dict[str, Any]:
    """``lwb val``'s metrics.json for one candidate on one set."""
    argv = [LWB, "val", str(model), str(data), "--out", str(out), "--no-plots", "--conf", str(conf),
            "--device", "cpu"]
    run(argv + ([] if tiles is None else ["--tiles", str(tiles)]))
    return json.loads((out / "metrics.json").read_text())


def ms_per_frame(model: Path, data: Path, tiles: int | None, frames: int) -> tuple[float, int]:
    """Median milliseconds of one frame's detection on one core, and the model runs it takes."""
    import numpy as np

    from workbench.core.detection.letterbox import read_rgb
    from workbench.core.detection.tiles import TiledDetector, TileSettings
    from workbench.export.runtime import OnnxDetector

    cores = os.sched_getaffinity(0)
    detector: Any = OnnxDetector(model, threads=1)
    detector = detector if tiles is None else TiledDetector(detector, TileSettings(size=tiles))
    images = sorted(p for p in (data / "JPEGImages").glob("*") if p.is_file())[: frames + 3]
    arrays = [read_rgb(str(p)) for p in images]
    ms = []
    os.sched_setaffinity(0, {min(cores)})
    try:
        for i, im in enumerate(arrays):
            t = time.perf_counter()
            detector.predict([im])
            if i >= 3:  # warm-up
                ms.append(1000 * (time.perf_counter() - t))
    finally:
        os.sched_setaffinity(0, cores)  # the lwb val runs after this one get every core again
    h, w = arrays[0].shape[:2]
    runs = 1 if tiles is None else detector.runs_per_frame(w, h)
    return float(np.median(ms)), runs


def cells(m: dict[str, Any]) -> list[str]:
    b = m["breakdown"]
    by_range = {r["bin"]: r for r in b["by_range"] or []}
    by_height = {r["bin"]: r for r in b["by_height"]}

    def recall(rows: dict, key: str) -> str:
        r = rows.get(key)
        return "-" if r is None or not r["instances"] else f"{r['recall']:.2f} ({r['instances']})"

    s = m["summary"]
    return ([f"{s['map50_95']:.3f}"] + [recall(by_range, k) for k in RANGE_BINS]
            + [recall(by_height, k) for k in HEIGHT_BINS]
            + [f"{s['height_err_pct_median']:.2f}", f"{s['fp_per_image']:.2f}"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", action="append", type=Path, default=[], help="an ONNX model (repeatable)")
    ap.add_argument("--eval", action="append", type=Path, default=[], required=True,
                    help="a rendered evaluation set's VOC folder, groundtruth.jsonl beside it (repeatable)")
    ap.add_argument("--tiles", default="320,384", help="tile sides for tiled inference ('' for none)")
    ap.add_argument("--train-imgsz", type=int, help="also train a model at this input size")
    ap.add_argument("--train-stride4", action="store_true",
                    help="also train a model with a stride-4 output map (--strides 4,8,16,32)")
    ap.add_argument("--data", type=Path, help="the training data of --train-imgsz / --train-stride4")
    ap.add_argument("--config", type=Path, help="their training settings (the budget)")
    ap.add_argument("--conf", type=float, default=0.25, help="score threshold of the tables")
    ap.add_argument("--time-frames", type=int, default=40)
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "bench_small")
    args = ap.parse_args()
    if (args.train_imgsz or args.train_stride4) and not (args.data and args.config):
        ap.error("--train-imgsz and --train-stride4 need --data and --config")
    print(machine_line())
    models = list(args.model)
    if args.train_imgsz:
        models.append(train_candidate(args, f"train{args.train_imgsz}", ["--imgsz", str(args.train_imgsz)]))
    if args.train_stride4:
        models.append(train_candidate(args, "train_stride4", ["--strides", "4,8,16,32"]))
    sides = [int(t) for t in args.tiles.split(",") if t]
    candidates = [(m, None) for m in models] + [(m, t) for m in args.model for t in sides]
    timing = {(m, t): ms_per_frame(m, args.eval[0], t, args.time_frames) for m, t in candidates}
    rows = {}
    for data in args.eval:
        for model, tiles in candidates:
            tag = f"{model.parent.name}_{model.stem}_{tiles or 'whole'}_{data.parent.name}"
            rows[data, model, tiles] = cells(score(model, data, args.work / "val" / tag, args.conf, tiles))
    head = (["candidate", "runs", "ms/frame", "mAP50-95"] + [f"recall {k}" for k in RANGE_BINS]
            + [f"recall {k}" for k in HEIGHT_BINS] + ["median dh %", "FP/img"])
    for data in args.eval:
        print(f"\n{data} (score {args.conf}; recall (labels in the bin); ms/frame on one core)")
        print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        for model, tiles in candidates:
            name = f"{model.parent.name}/{model.name}" + ("" if tiles is None else f", tiles {tiles}")
            ms, runs = timing[model, tiles]
            print("| " + " | ".join([name, str(runs), f"{ms:.1f}", *rows[data, model, tiles]]) + " |")
    print(f"\n{machine_line()} (after)")


if __name__ == "__main__":
    main()
