"""The map labels a walk, the detector fine-tunes on it: the autolabel loop on a look it never saw.

    .venv/bin/python benchmarks/autolabel_loop.py                    # ~35 min on 2 cores
    .venv/bin/python benchmarks/autolabel_loop.py --weights runs/bench_train/run_default/best.pt
    .venv/bin/python benchmarks/autolabel_loop.py --smoke            # ~2 min: tiny sets and budgets

The held-out look stands in for the user's real building. Through the ``lwb`` commands:

1. The first detector: ``--weights`` (a checkpoint), or a render of the ward in ``--look`` (1000 + 200
   images) trained on for ``--minutes`` (15); exported to ONNX.
2. A ``--frames``-frame walk (2000) with odometry and ``--kidnaps`` teleports in ``--held-out-look``
   (``lwb synth ward robot-cam --mode path --look``), and ``--eval-images`` (200) separate poses of
   that look to score on.
3. ``lwb track`` the walk with the first detector (``--truth-track``: with its true boxes, so that
   the autolabels' accuracy is measured alone); ``lwb autolabel`` it (the same detector supports
   the projections). The autolabels are scored against the walk's truth: median IoU with each box's
   own instance, and the share of kept boxes on the wrong instance or on nothing (all kept boxes,
   and those the detector supported).
4. Fine-tuning for ``--finetune-minutes`` (5) from the first detector: on the autolabels, and on the
   TRUE boxes of the same kept frames (the upper bound); the autolabels from ``yolo/`` (flagged boxes
   learned as ordinary ones) or, ``--flagged ignore``, from ``coco/`` (their ``iscrowd`` ignored by
   the loss); with ``--with-synth`` the training look's render is merged in (``lwb convert
   --merge``). All three detectors (none, autolabels, truth) are scored on the held-out evaluation
   poses: the share of the mAP50-95 gap the autolabels close.
5. ``lwb track`` the walk again with the detector fine-tuned on the autolabels; both passes'
   trajectory figures against the truth.

Goals (on the 2-core CPU): autolabel median IoU >= 0.85 and <= 2 % of kept boxes on the wrong instance
or on nothing; fine-tuning on the autolabels closes >= 70 % of the gap; the second pass better than
the first on ATE RMSE, recovery and the confidently wrong share; track + autolabel of the walk within
3 minutes. Prints the CPU's model name and the load average beside the figures; never asserts.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from train_synthetic import REPO, Render, machine_line, print_run, render_look, score, train_run

LWB = str(Path(sys.executable).with_name("lwb"))
SITE, CAMERA = "ward", "robot-cam"
TRACK_KEYS = ("ate_rmse_m", "ate_rmse_after_fix_m", "ate_max_after_fix_m", "recovery_max_s",
              "wrong_confident_share", "tracking_share", "first_fix_s")
BETTER = ("ate_rmse_m", "recovery_max_s", "wrong_confident_share")  # lower is better on each
SMOKE = dict(truth_track=True, frames=60, kidnaps=0, images=40, val_images=10, eval_images=10, minutes=0.3,
             finetune_minutes=0.2,
             set=["imgsz=96", "model=n"])


def lwb(*args: Any) -> float:
    """Run one ``lwb`` command (its output shown only when it fails); its wall time."""
    t0 = time.perf_counter()
    done = subprocess.run([LWB, *map(str, args)], capture_output=True, text=True)
    if done.returncode:
        line = " ".join(map(str, args))
        raise SystemExit(f"lwb {line} failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return time.perf_counter() - t0


def export(best: Path, out: Path) -> Path:
    from workbench.export.run import ExportSettings, run_export

    return Path(run_export(ExportSettings(model=str(best), out=str(out)))["model"])


def first_detector(args: argparse.Namespace, extra: dict[str, Any]) -> tuple[Path, Path | None]:
    """The first detector's checkpoint, and the training look's data.yaml (with ``--weights``, rendered
    for ``--with-synth`` only, else None)."""

    def render() -> Path:
        return render_look(args.work / f"ward_{args.look}", args.look, args.images, args.val_images,
                           args.seed)

    if args.weights:
        return args.weights, render() if args.with_synth else None
    data = render()
    run = train_run(data, args.work / f"run_{args.look}", args.minutes, extra)
    print_run(f"first detector, trained on {args.look!r}", run, args.minutes)
    return Path(run["best"]), data


def render_walk(args: argparse.Namespace) -> Path:
    walk = args.work / "walk"
    seconds = lwb("synth", SITE, CAMERA, walk, "--mode", "path", "--images", args.frames, "--look",
                  args.held_out_look, "--kidnap", args.kidnaps, "--seed", args.seed + 3, "--formats", "yolo",
                  "--val-fraction", 0, "--overwrite", "--no-progress")
    print(f"rendered a {args.frames}-frame walk in {args.held_out_look!r} with {args.kidnaps} kidnaps in "
          f"{seconds:.0f} s")
    return walk


def track(walk: Path, model: Path | None, out: Path) -> tuple[float, dict[str, Any]]:
    """``lwb track`` the walk with ``model`` (None: the walk's true boxes) and its figures."""
    boxes = ["--model", model] if model is not None else ["--detections", walk / "groundtruth.jsonl"]
    seconds = lwb("track", SITE, CAMERA, walk / "images", *boxes, "--odometry", walk / "odometry.csv",
                  "--timestamps", walk / "poses.csv", "--out", out, "--overwrite", "--quiet")
    report = out.with_name(out.name + "_eval")  # beside: the track's folder is an input of evaluate-poses
    lwb("evaluate-poses", out / "trajectory.csv", walk / "poses.csv", "--site", SITE, "--out", report)
    data = json.loads((report / "trajectory_metrics.json").read_text(encoding="utf-8"))
    return seconds, data["metrics"]


def truth_set(walk: Path, auto: Path, out: Path) -> Path:
    """The walk's TRUE boxes on the frames autolabel kept, split as autolabel split them (COCO)."""
    from dataclasses import replace

    from workbench.app.autolabel.evaluate import read_jsonl
    from workbench.datasets.io import load_dataset, save_dataset

    split = {p.name: sp for sp in ("train", "val") for p in (auto / "coco" / "images" / sp).glob("*")}
    kept = {r["source_name"] for r in read_jsonl(auto / "labels.jsonl")}
    ds = load_dataset(walk / "yolo" / "data.yaml")
    images = [replace(im, split=split[Path(im.path).name]) for im in ds.images
              if Path(im.path).name in kept and Path(im.path).name in split]
    save_dataset(ds.with_images(images), out, format="coco", image_mode="hardlink", if_exists="replace")
    return out


def fine_tuning_set(data: Path, synth: Path | None, out: Path) -> tuple[Path, Path]:
    """The fine-tuning data and its validation set, both COCO (``lwb convert``, images hard-linked).

    A YOLO data.yaml (``--flagged learn``) is converted first: YOLO cannot hold the flag, so its
    flagged boxes are ordinary ones; a COCO folder keeps them as ``iscrowd``, which training ignores.
    With ``--with-synth`` the training look's render is merged in (``--merge``); training reads the
    merged train split and validates on ``data``'s val split alone.
    """
    if data.suffix == ".yaml":
        lwb("convert", data, out / "own", "--to", "coco", "--link", "hardlink", "--overwrite", "--quiet")
        data = out / "own"
    val = data / "annotations" / "instances_val.json"
    if synth is None:
        return data, val
    mixed = out / "mixed"
    lwb("convert", data, mixed, "--to", "coco", "--merge", synth, "--link", "hardlink", "--overwrite",
        "--quiet")
    return mixed, val


def autolabel_section(walk: Path, auto: Path, flagged: str) -> int:
    """Print the autolabels' figures against the truth; the number of frames kept."""
    from workbench.app.autolabel.evaluate import compare

    summary = json.loads((auto / "summary.json").read_text(encoding="utf-8"))
    print(f"autolabel: kept {summary['kept']} of {summary['frames']} frames, {summary['boxes']} boxes "
          f"({summary['flagged_boxes']} flagged); left out: {summary['left_out_by_reason']}")
    learn = flagged == "learn"
    for label, only in (("every box written" + (" (what training learns)" if learn else ""), False),
                        ("the unflagged labels" + ("" if learn else " (what training learns)"), True)):
        c = compare(auto / "labels.jsonl", walk / "groundtruth.jsonl", only_supported=only)
        ok = c["median_iou"] >= 0.85 and c["wrong_or_nothing"] <= 0.02
        print(f"  {label}: {c['boxes']} boxes, median IoU {c['median_iou']:.3f}, wrong instance "
              f"{c['wrong_instance']:.2%}, on nothing {c['on_nothing']:.2%}, true boxes missed "
              f"{c['truth_missed']} of {c['truth_annotated']}; goal (IoU >= 0.85, <= 2 %): "
              f"{'met' if ok else 'MISSED'}")
    return summary["kept"]


def finetune_section(args, best: Path, auto: Path, walk: Path, synth: Path | None, held: Render,
                     extra: dict[str, Any]) -> Path:
    """Fine-tune on the autolabels and on the truth; score the three; the autolabel run's best.pt."""
    labels = auto / "coco" if args.flagged == "ignore" else auto / "yolo" / "data.yaml"
    sets = {"autolabels": fine_tuning_set(labels, synth, args.work / "mix_auto"),
            "true boxes": fine_tuning_set(truth_set(walk, auto, args.work / "truth_coco"), synth,
                                          args.work / "mix_truth")}
    runs = {}
    for label, (data, val) in sets.items():
        runs[label] = train_run(data, args.work / f"ft_{label.replace(' ', '_')}", args.finetune_minutes,
                                {**extra, "weights": str(best), "val_data": str(val)})
        print_run(f"fine-tuned on the {label}", runs[label], args.finetune_minutes)
    scores = {"no fine-tuning": score(best, held),
              **{label: score(kept_checkpoint(run, label), held) for label, run in runs.items()}}
    for label, s in scores.items():
        print(f"  {label:16s} held-out mAP50 {s['map50']:.3f} mAP50-95 {s['map50_95']:.3f} "
              f"|dh|% median {s.get('height_err_pct_median', math.nan):.2f}")
    base, auto_m, truth_m = (scores[k]["map50_95"] for k in ("no fine-tuning", "autolabels", "true boxes"))
    closed = (auto_m - base) / (truth_m - base) if truth_m > base else math.nan
    print(f"  gap closed by the autolabels: {closed:.0%} of {truth_m - base:+.3f} mAP50-95; goal >= 70 %: "
          f"{'met' if closed >= 0.7 else 'MISSED'}")
    return kept_checkpoint(runs["autolabels"], "autolabels")


def kept_checkpoint(run: dict[str, Any], label: str) -> Path:
    """The run's best.pt; its last.pt when no epoch was scored (a validation split whose every box is
    flagged, and so ignored, has nothing to score), said so."""
    if Path(run["best"]).is_file():
        return Path(run["best"])
    print(f"  fine-tuned on the {label}: no best.pt (no validation box to score), last.pt used")
    return Path(run["last"])


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", type=Path, help="the first detector's checkpoint (default: train one)")
    ap.add_argument("--look", default="default", help="the look the first detector trains on")
    ap.add_argument("--held-out-look", default="evening-shift", help="the look standing in for the building")
    ap.add_argument("--images", type=int, default=1000)
    ap.add_argument("--val-images", type=int, default=200)
    ap.add_argument("--minutes", type=float, default=15.0, help="training budget of the first detector")
    ap.add_argument("--frames", type=int, default=2000, help="frames of the walk")
    ap.add_argument("--kidnaps", type=int, default=1)
    ap.add_argument("--eval-images", type=int, default=200, help="held-out-look poses scored on")
    ap.add_argument("--finetune-minutes", type=float, default=5.0)
    ap.add_argument("--with-synth", action="store_true", help="fine-tune with the training look beside")
    ap.add_argument("--flagged", choices=("learn", "ignore"), default="learn",
                    help="fine-tune on the YOLO labels, which carry flagged boxes as ordinary ones (the "
                    "README's loop), or on the COCO ones, whose flagged boxes training ignores")
    ap.add_argument("--autolabel", nargs=argparse.REMAINDER, default=[],
                    help="further lwb autolabel flags (last on the line), e.g. --unsupported drop")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a TrainSettings field")
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "bench_autolabel")
    ap.add_argument("--truth-track", action="store_true",
                    help="the first pass tracks the walk's true boxes (the autolabels' accuracy alone)")
    ap.add_argument("--smoke", action="store_true",
                    help="tiny sets and budgets, --truth-track: checks that the loop runs")
    args = ap.parse_args()
    if args.smoke:
        for k, v in SMOKE.items():
            setattr(args, k, [*v, *args.set] if k == "set" else v)
        args.work = args.work.with_name(args.work.name + "_smoke")
    return args


def main() -> None:
    from train_synthetic import parse_overrides

    args = parse_args()
    extra = parse_overrides(args.set)
    print(machine_line())
    best, synth = first_detector(args, extra)
    model = export(best, args.work / "first.onnx")
    walk = render_walk(args)
    held = Render(render_look(args.work / f"eval_{args.held_out_look}", args.held_out_look, 0,
                              args.eval_images, args.seed + 1), val_only=False)
    t_track, first = track(walk, None if args.truth_track else model, args.work / "track_first")
    auto = args.work / "autolabels"
    t_auto = lwb("autolabel", SITE, CAMERA, walk / "images", "--trajectory", args.work / "track_first" /
                 "trajectory.csv", "--model", model, "--out", auto, "--overwrite", "--quiet", *args.autolabel)
    total = t_track + t_auto
    print(f"track {t_track:.0f} s + autolabel {t_auto:.0f} s = {total:.0f} s for {args.frames} frames "
          f"({1000 * total / args.frames:.0f} ms/frame); goal <= 180 s for 2000 frames: "
          f"{'met' if total * 2000 / args.frames <= 180 else 'MISSED'}")
    if not autolabel_section(walk, auto, args.flagged):
        raise SystemExit("autolabel kept no frame: nothing to fine-tune on (frames.csv in "
                         f"{auto} gives each frame's reason)")
    tuned = finetune_section(args, best, auto, walk, synth if args.with_synth else None, held, extra)
    _, second = track(walk, export(tuned, args.work / "tuned.onnx"), args.work / "track_second")
    print(f"{'trajectory':26s}{'first pass':>14s}{'second pass':>14s}")
    for k in TRACK_KEYS:
        print(f"  {k:24s}{_num(first.get(k)):>14.4g}{_num(second.get(k)):>14.4g}")
    # recovery is undefined without a kidnap, or when neither pass recovers: left out of the goal then
    keys = [k for k in BETTER if not (math.isnan(_num(first.get(k))) and math.isnan(_num(second.get(k))))]
    worse = [k for k in keys if not _better(second.get(k), first.get(k))]
    print(f"  goal (second pass better on {', '.join(keys)}): "
          + ("met" if not worse else f"MISSED on {', '.join(worse)}"))
    print(machine_line())


def _num(v: Any) -> float:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


def _better(new: Any, old: Any) -> bool:
    """Lower or equal at zero (a wrong-confident share already 0 cannot fall); NaN: never recovered."""
    new = math.inf if new is None or (isinstance(new, float) and math.isnan(new)) else new
    old = math.inf if old is None or (isinstance(old, float) and math.isnan(old)) else old
    return new < old or new == old == 0


if __name__ == "__main__":
    main()
