"""Train the detector on randomized looks of the synthetic ``ward`` and score it on a held-out look.

    .venv/bin/python benchmarks/train_synthetic.py                  # ~24 min on 2 cores, +5 raccoon
    .venv/bin/python benchmarks/train_synthetic.py --images 200 --val-images 40 --minutes 1.5 \\
        --held-out-images 40 --finetune-minutes 0.5 --skip-real      # a smoke run
    .venv/bin/python benchmarks/train_synthetic.py --skip-finetune --set lr=0.004   # other settings
    .venv/bin/python benchmarks/train_synthetic.py --looks 0 --look default          # one look only

1. Renders the ward in ``--looks`` randomized looks (1000 + 200 images; ``lwb synth --looks``: domain
   randomization of everything that is not a landmark), prints the spread of the training
   distribution, and trains on it for ``--minutes``. ``--looks 0`` renders one look, ``--look``.
2. Scores the run's best.pt on the training distribution's val split and on ``--held-out-images``
   poses rendered in ``--held-out-look`` with another seed (a named look: never one of the training
   looks), printing mAP50, mAP50-95, median and p90 |height error| % and false positives per image
   side by side with the gap, against the detector goals: held-out mAP50-95 >= 0.70 and at most
   0.05 below the training distribution's; median |dh| <= 2.0 % (training) and <= 2.5 % (held out);
   then recall and median |dh| by range and by box height, both columns side by side
   (:mod:`workbench.core.detection.breakdown`).
3. Fine-tuning: renders ``--finetune-images`` training images of the held-out look (with a sixth as
   many more to pick best.pt on, never the evaluation poses), fine-tunes the first run's best.pt on
   them for ``--finetune-minutes`` and trains from scratch on them for as long, and scores both on
   the held-out evaluation poses (goal: the fine-tuned median |dh| <= 2.0 % and at most half of
   scratch's).
4. The real raccoon set, when ../shared/realdata holds it, for ``--real-minutes`` (5) on its own
   hold-out (no goal: a real-data sanity line; benchmarks/compare_yolov8n.py compares on the
   ``lwb split`` split).

At the defaults on a 2-core CPU: about a minute of renders, 15 minutes of training, 2 x 3 minutes of
fine-tuning, a minute of scoring, then the 5-minute raccoon run (``--skip-real`` skips it).

Renders are reused when their folder holds the same render (look, seed, sizes). The CPU's model
name, whether it computes bfloat16 natively, and the load average are printed beside the figures:
other processes on the same cores slow a time-limited run down, and the run's own warnings (epochs
fit, load seen) follow its row.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
REALDATA = Path(os.environ.get("LWB_REALDATA", REPO.parent / "shared" / "realdata"))

# (metric, comparison, bound) per evaluation column; the detector goals at a 15-minute budget
GOALS = {
    "training": (("height_err_pct_median", "<=", 2.0),),
    "held-out": (("map50_95", ">=", 0.70), ("height_err_pct_median", "<=", 2.5)),
}
MAX_GAP = 0.05  # held-out mAP50-95 at most this far below the training distribution's
FINETUNE_GOAL_PCT = 2.0  # and at most half of scratch's


@dataclass(frozen=True)
class Render:
    """A YOLO render of the ward in one look: its data.yaml and whether to score its val split only."""

    data_yaml: Path
    val_only: bool


def render_look(out: Path, look: str, n_train: int, n_val: int, seed: int, looks: int = 0) -> Path:
    """Render the ward in ``look``, or in ``looks`` randomized looks (train + val, YOLO), unless ``out``
    already holds that render.

    ``n_train == 0`` renders ``n_val`` images all in the train split (the renderer's val fraction
    lies below 1): an evaluation set, scored whole.
    """
    from workbench.datasets.synth import SynthSettings, render_dataset

    n = n_train + n_val
    key = {"look": look, "seed": seed, "n_train": n_train, "n_val": n_val}
    if looks:
        key["looks"] = looks
    marker = out.with_name(out.name + ".render.json")  # beside: the render's folder is its own
    data_yaml = out / "yolo" / "data.yaml"
    if data_yaml.is_file() and marker.is_file() and json.loads(marker.read_text(encoding="utf-8")) == key:
        return data_yaml
    t0 = time.perf_counter()
    render_dataset(
        "ward",
        "robot-cam",
        out,
        SynthSettings(
            n_images=n,
            seed=seed,
            val_fraction=n_val / n if n_train else 0.0,
            formats=("yolo",),
            overwrite=True,
            look=look,
            looks=looks or None,
        ),
    )
    marker.write_text(json.dumps(key), encoding="utf-8")
    what = f"{looks} randomized looks" if looks else f"look {look!r}"
    print(f"rendered {n} images of {what} (seed {seed}) in {time.perf_counter() - t0:.0f} s")
    return data_yaml


def print_distribution(data_yaml: Path) -> None:
    """The spread of the render's randomized looks (manifest.json's looks_summary), one line a parameter."""
    manifest = data_yaml.parent.parent / "manifest.json"
    if not manifest.is_file():
        return
    summary = json.loads(manifest.read_text(encoding="utf-8")).get("looks_summary")
    if not summary:
        return
    print(f"training distribution: {summary['count']} randomized looks")
    for key, value in summary.items():
        if key != "count":
            print(f"  {key:<17} {value}")


def load_average() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def machine_line() -> str:
    """The CPU's model name, cores, native bfloat16 and the load average, for beside the figures."""
    from workbench.training.runtime import cpu_has_native_bf16

    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        model = next(
            (ln.split(":", 1)[1].strip() for ln in lscpu.splitlines() if ln.startswith("Model name")),
            "unknown CPU",
        )
    except (OSError, subprocess.SubprocessError):
        model = "unknown CPU (no lscpu)"
    bf16 = "native bfloat16" if cpu_has_native_bf16() else "no native bfloat16 (float32 training)"
    return f"machine: {model}, {os.cpu_count()} cores, {bf16}; load average {load_average()}"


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


def train_run(data: Path, out: Path, minutes: float, extra: dict[str, Any]) -> dict[str, Any]:
    """Train for ``minutes``; the run's result plus its wall time, load and images/s."""
    from workbench.core.config import from_mapping
    from workbench.training.settings import TrainSettings
    from workbench.training.train import train

    fields = {"data": str(data), "out": str(out), "exist_ok": True, "time_limit": minutes, "epochs": 300}
    settings = from_mapping(TrainSettings, {**fields, **extra})  # the time limit decides the epochs
    load_before = load_average()
    t0 = time.perf_counter()
    result = train(settings)
    history = result.get("history") or []
    train_seconds = sum(r.get("seconds", 0.0) for r in history)
    return {
        **result,
        "wall_s": time.perf_counter() - t0,
        "load": f"{load_before} -> {load_average()}",
        "epochs_done": result.get("epochs_done", len(history) or result["epochs"]),
        "warnings": list(result.get("warnings") or []),  # train()'s own: epochs fit, load seen
        "train_seconds": train_seconds,
    }


def score(best: Path, render: Render) -> dict[str, Any]:
    """mAP and box metrics of ``best`` on the render (its val split, or all of it)."""
    from workbench.datasets.io import load_dataset
    from workbench.training.breakdown import evaluate_with_breakdown
    from workbench.training.checkpoint import load_checkpoint
    from workbench.training.settings import TrainSettings

    model, meta = load_checkpoint(best)
    ds = load_dataset(render.data_yaml, classes=list(meta["classes"]))
    ds = ds.subset("val") if render.val_only else ds
    decode = meta.get("settings", {}).get("decode", "nms")
    m, b = evaluate_with_breakdown(model, ds, TrainSettings(imgsz=meta["imgsz"], decode=decode))
    return {**m["summary"], "images": len(ds), "breakdown": b}  # b: recall by range and box height


ROWS = [
    ("images", "images", "{:>10}"),
    ("map50", "mAP50", "{:>10.3f}"),
    ("map50_95", "mAP50-95", "{:>10.3f}"),
    ("height_err_pct_median", "|dh|% median", "{:>10.2f}"),
    ("height_err_pct_p90", "|dh|% p90", "{:>10.2f}"),
    ("fp_per_image", "FP/img", "{:>10.3f}"),
]


def goal_marks(name: str, s: dict[str, Any]) -> str:
    """``met``/``MISSED`` per goal of the column ``name`` (empty for a column without goals)."""
    marks = []
    for key, op, bound in GOALS.get(name, ()):
        v = s.get(key, float("nan"))
        ok = v >= bound if op == ">=" else v <= bound
        marks.append(f"{key} {op} {bound:g}: {'met' if ok else 'MISSED'}")
    return "; ".join(marks)


def with_gap(columns: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """``columns`` plus a ``gap`` column: the held-out look minus the training distribution."""
    train, held = columns["training"], columns["held-out"]
    gap = {key: held[key] - train[key] for key, _, _ in ROWS[1:] if key in train and key in held}
    return {**columns, "gap": gap}


def gap_mark(columns: dict[str, dict[str, Any]]) -> str:
    gap = columns["held-out"]["map50_95"] - columns["training"]["map50_95"]
    return f"  gap goal (held-out mAP50-95 at most {MAX_GAP:g} below training): {gap:+.3f}: " + (
        "met" if gap >= -MAX_GAP else "MISSED")


def print_columns(title: str, columns: dict[str, dict[str, Any]]) -> None:
    """One metric a line, one column per evaluation set, then each column's goals."""
    print(f"\n{title}")
    print(f"{'':<14}" + "".join(f"{name:>16}" for name in columns))
    for key, label, fmt in ROWS:
        cells = "".join(f"{fmt.format(c.get(key, float('nan'))):>16}" for c in columns.values())
        print(f"{label:<14}{cells}")
    for name, c in columns.items():
        if goal_marks(name, c):
            print(f"  {name} goals: {goal_marks(name, c)}")


def print_run(label: str, run: dict[str, Any], minutes: float) -> None:
    n = run.get("epochs_done", run["epochs"])
    rate = f", {run['train_seconds'] / n:.0f} s/epoch" if n and run.get("train_seconds") else ""
    print(f"{label}: {n} epochs in {run['wall_s']:.0f} s (budget {minutes:g} min{rate}); load {run['load']}")
    for w in run["warnings"]:
        print(f"  WARNING: {w}")


def finetune_section(args: argparse.Namespace, best: Path, held_out: Render, extra: dict[str, Any]) -> None:
    """Fine-tune ``best`` and train from scratch on the held-out look's images; score both."""
    n = args.finetune_images
    tune = render_look(
        args.work / f"tune_{args.held_out_look}", args.held_out_look, n, max(n // 6, 2), args.seed + 2
    )
    runs = {
        "fine-tuned": train_run(
            tune, args.work / "run_finetune", args.finetune_minutes, {**extra, "weights": str(best)}
        ),
        "from scratch": train_run(tune, args.work / "run_scratch", args.finetune_minutes, extra),
    }
    for label, run in runs.items():
        print_run(label, run, args.finetune_minutes)
    cols = {label: score(Path(run["best"]), held_out) for label, run in runs.items()}
    print_columns(
        f"fine-tuning on {n} images of {args.held_out_look!r}, {args.finetune_minutes:g} min each; "
        "scored on the held-out evaluation poses",
        cols,
    )
    tuned, scratch = (cols[k]["height_err_pct_median"] for k in ("fine-tuned", "from scratch"))
    ok = tuned <= FINETUNE_GOAL_PCT and tuned <= scratch / 2
    print(
        f"  goal (fine-tuned |dh| median <= {FINETUNE_GOAL_PCT:g} % and <= half of scratch's "
        f"{scratch:.2f} %): {'met' if ok else 'MISSED'}"
    )


def real_section(args: argparse.Namespace, extra: dict[str, Any]) -> None:
    raccoon = REALDATA / "raccoon"
    if args.skip_real or not raccoon.is_dir():
        return
    minutes = args.real_minutes
    run = train_run(raccoon, args.work / "run_raccoon", minutes, extra)
    print_run("raccoon", run, minutes)
    s = run["history"][-1] if run["history"] else {}
    print(
        f"raccoon (its own hold-out, no goal): mAP50 {s.get('val/map50', float('nan')):.3f} "
        f"mAP50-95 {s.get('val/map50_95', float('nan')):.3f} "
        f"|dh|% median {s.get('val/height_err_pct_median', float('nan')):.2f}"
    )


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--looks", type=int, default=64, help="randomized training looks; 0: one look, --look")
    ap.add_argument("--look", default="default", help="the look trained on with --looks 0 (default: default)")
    ap.add_argument(
        "--data", type=Path, help="an existing YOLO data.yaml (train + val) instead of --look's render"
    )
    ap.add_argument("--held-out-look", default="evening-shift", help="the look scored as held out")
    ap.add_argument("--images", type=int, default=1000, help="training images of --look")
    ap.add_argument("--val-images", type=int, default=200, help="its validation images")
    ap.add_argument("--held-out-images", type=int, default=200, help="evaluation poses of --held-out-look")
    ap.add_argument("--seed", type=int, default=0, help="seed of the training render (others: +1, +2)")
    ap.add_argument("--minutes", type=float, default=15.0, help="training budget of the first run")
    ap.add_argument("--finetune-images", type=int, default=100, help="held-out-look images to fine-tune on")
    ap.add_argument("--finetune-minutes", type=float, default=3.0, help="budget of each fine-tuning run")
    ap.add_argument("--real-minutes", type=float, default=5.0, help="budget of the raccoon run")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a TrainSettings field")
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "bench_train")
    ap.add_argument("--skip-finetune", action="store_true")
    ap.add_argument("--skip-real", action="store_true")
    return ap.parse_args()


def main() -> None:
    from workbench.core.detection.breakdown import format_breakdowns

    args = parse_args()
    extra = parse_overrides(args.set)
    print(machine_line())
    trained_on = f"{args.looks} randomized looks" if args.looks else repr(args.look)
    name = f"looks{args.looks}" if args.looks else args.look
    data = args.data or render_look(
        args.work / f"ward_{name}", args.look, args.images, args.val_images, args.seed, args.looks
    )
    print_distribution(data)
    held_out = Render(
        render_look(
            args.work / f"eval_{args.held_out_look}",
            args.held_out_look,
            0,
            args.held_out_images,
            args.seed + 1,
        ),
        val_only=False,
    )
    run = train_run(data, args.work / f"run_{name}", args.minutes, extra)
    print_run(f"trained on {trained_on}", run, args.minutes)
    best = Path(run["best"])
    cols = {"training": score(best, Render(data, val_only=True)), "held-out": score(best, held_out)}
    print_columns(
        f"trained {args.minutes:g} min on {trained_on}; held-out look {args.held_out_look!r}", with_gap(cols)
    )
    print(gap_mark(cols))
    breakdowns = {k: c["breakdown"] for k, c in cols.items()}
    print(f"\nrecall by range and box height\n{format_breakdowns(breakdowns)}")
    if not args.skip_finetune:
        finetune_section(args, best, held_out, extra)
    real_section(args, extra)
    print(machine_line())


if __name__ == "__main__":
    main()
