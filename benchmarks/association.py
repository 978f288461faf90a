"""Data association on the clinic preset against its goals: from truth boxes, and from a trained detector.

    .venv/bin/python benchmarks/association.py                       # ~20 min on 2 cores
    .venv/bin/python benchmarks/association.py --model runs/bench_association/run/best.pt   # no training
    .venv/bin/python benchmarks/association.py --images 200 --val-images 40 --minutes 1.5 \\
        --eval-images 60 --truth-images 100                           # a smoke run

1. Renders the clinic: ``--images`` + ``--val-images`` training images (YOLO), ``--eval-images``
   evaluation poses and ``--truth-images`` more poses for the truth-box part (VOC), each with its own seed.
2. Truth boxes: every evaluation frame's annotated boxes go to the :class:`Associator` (1 px noise, as
   the report's truth boxes). Goal: the association is right on at least 98 % of the frames that see
   three or more instances. "Right" is strict (every box with a true instance assigned to it, none to a
   wrong one; :mod:`workbench.app.association_analysis`); the lines below it say what the misses were:
   frames the associator called ambiguous (twin rooms look the same) and frames with no wrong assignment.
3. The detector: trained for ``--minutes`` (15, the ward benchmark's budget) on the training render, its
   box noise fitted on the validation split (as the demo does), run on the evaluation poses, and its
   boxes associated. Goals: median position error at most 15 cm over the localized frames (status ok),
   wrong but confident (status ok, error above 1 m) at most 1 % of all frames, ambiguous at most 15 %;
   the detector's recall by range and box height, with its goals: recall at least 0.85 for landmarks
   within 8 m, at most 0.1 false boxes per image.

Prints the CPU's model name and the load average beside the figures; never asserts.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd
from train_synthetic import REPO, Render, machine_line, print_columns, print_run, score, train_run, with_gap

GOAL_TRUTH_RIGHT = 0.98
GOAL_MEDIAN_M = 0.15
GOAL_WRONG_CONFIDENT = 0.01
GOAL_AMBIGUOUS = 0.15
GOAL_MAP = 0.70  # the detector's mAP50-95 on the evaluation poses
GOAL_RECALL_8M = 0.85  # the detector's recall for landmarks within 8 m
GOAL_FP = 0.1  # its false boxes per image


def render(
    out: Path, n: int, seed: int, val_fraction: float, formats: tuple[str, ...], **look: object
) -> object:
    """A clinic render; ``look`` is ``look=NAME`` or ``looks=K`` or ``looks=(names)``, as SynthSettings."""
    from workbench.datasets.synth import SynthSettings, render_dataset

    t0 = time.perf_counter()
    done = render_dataset(
        "clinic",
        "robot-cam",
        out,
        SynthSettings(
            n_images=n,
            seed=seed,
            val_fraction=val_fraction,
            formats=formats,
            overwrite=True,
            progress=False,
            **look,
        ),
    )
    what = f" in {look}" if look else ""
    if "looks" in look:
        what = f" in {len(look['looks'])} randomized looks"
    print(f"rendered {n} clinic images (seed {seed}){what} in {time.perf_counter() - t0:.0f} s")
    return done


def associate(rendered: object, detections: list | None, ranging: object, source: str) -> pd.DataFrame:
    from workbench.app import analysis
    from workbench.app.association_analysis import associate_dataset
    from workbench.core.camera import load_camera
    from workbench.core.site import load_site
    from workbench.datasets.io import load_dataset

    site, camera = load_site("clinic"), load_camera("robot-cam")
    ds = load_dataset(rendered.dataset_paths["voc"], classes=list(site.classes))
    truth = analysis.read_truth_poses(str(rendered.poses_csv), site)
    t0 = time.perf_counter()
    rows, _, _, _ = associate_dataset(ds, detections, truth, site, camera, source=source, ranging=ranging)
    ms = (time.perf_counter() - t0) / max(len(ds), 1) * 1e3
    print(f"associated {len(ds)} frames ({source}) at {ms:.1f} ms a frame (with the truth matching)")
    return analysis.add_pose_errors(pd.DataFrame(rows), truth)


def print_tables(records: pd.DataFrame) -> None:
    from workbench.app.association_analysis import association_summary, error_by_instances

    with pd.option_context("display.width", 160, "display.max_columns", 20, "display.precision", 3):
        print(association_summary(records).to_string(index=False))
        print(error_by_instances(records).to_string(index=False))


def truth_section(rendered: object) -> None:
    records = associate(rendered, None, None, "gt_boxes")
    print_tables(records)
    three = records[records["n_seen"] >= 3]
    right = float(three["association_right"].mean())
    ambiguous = three["status"] == "ambiguous"
    no_wrong = (three["n_correct"] == three["n_used"]) & (three["status"] != "failed")
    print(
        f"truth boxes, {len(three)} frames that see >= 3 instances: association right on {right:.1%} "
        f"(goal >= {GOAL_TRUTH_RIGHT:.0%}: {'met' if right >= GOAL_TRUTH_RIGHT else 'MISSED'}); "
        f"of the rest, {int((~three['association_right'] & ambiguous).sum())} were called ambiguous, "
        f"{int((three['status'] == 'failed').sum())} failed; no box assigned to a wrong instance "
        f"(status not failed) on {no_wrong.mean():.1%}"
    )


def detector_section(
    args: argparse.Namespace, data_yaml: Path, rendered: object, held_out: object | None = None
) -> None:
    from workbench.app.demo import fit_detector_noise
    from workbench.app.pipeline import noise_ranging
    from workbench.core.detection.breakdown import format_breakdown
    from workbench.core.detection.predictions import predict_dataset
    from workbench.datasets.io import load_dataset
    from workbench.datasets.synth.truth_ranges import breakdown_with_ranges
    from workbench.export.loader import load_detector
    from workbench.export.run import ExportSettings, run_export

    best = args.model
    if best is None:
        run = train_run(data_yaml, args.work / "run", args.minutes, {"seed": args.seed})
        print_run("trained on the clinic", run, args.minutes)
        best = Path(run["best"])
    if best.suffix == ".pt":  # mAP, height error and false boxes on the evaluation poses
        cols = {"training": score(best, Render(Path(rendered.dataset_paths["voc"]), val_only=False))}
        if held_out is not None:
            cols["held-out"] = score(best, Render(Path(held_out.dataset_paths["voc"]), val_only=False))
            cols = with_gap(cols)
        print_columns(f"the detector on the evaluation poses; held-out look {args.held_out_look!r}", cols)
        m = cols["training"]["map50_95"]
        print(f"  clinic mAP50-95 {m:.3f} (goal >= {GOAL_MAP:g}: {'met' if m >= GOAL_MAP else 'MISSED'})")
    if best.suffix != ".onnx":  # the demo's path: onnxruntime, no torch
        best = Path(run_export(ExportSettings(model=str(best), out=str(args.work / "model.onnx")))["model"])
    detector = load_detector(best)
    noise = fit_detector_noise(detector, data_yaml)
    ds = load_dataset(rendered.dataset_paths["voc"], classes=list(detector.classes))
    detections = [d.named(detector.classes) for d in predict_dataset(detector, ds, progress=False)]
    thresholds = detector.operating_conf  # the model's recorded per-class thresholds, where it has them
    print(f"detector: decode {detector.decode}; thresholds: {detector.conf_source}")
    b = breakdown_with_ranges(ds, detections, thresholds=thresholds)  # ranges: the render's groundtruth.jsonl
    print(f"recall by range and box height\n{format_breakdown(b)}")
    ranging = noise_ranging(noise)
    records = associate(rendered, detections, ranging, "detector")
    print_tables(records)
    ok = records[records["status"] == "ok"]
    median = float(ok["error"].median())
    wrong = float(((records["status"] == "ok") & (records["error"] > 1.0)).mean())
    ambiguous = float((records["status"] == "ambiguous").mean())
    near, fp = b["recall_within"].get(8.0, float("nan")), b["fp_per_image"]
    marks = [
        ("median position error (localized)", f"{median * 100:.1f} cm", median <= GOAL_MEDIAN_M, "<= 15 cm"),
        ("wrong but confident", f"{wrong:.1%}", wrong <= GOAL_WRONG_CONFIDENT, "<= 1 %"),
        ("ambiguous", f"{ambiguous:.1%}", ambiguous <= GOAL_AMBIGUOUS, "<= 15 %"),
        ("detector recall within 8 m", f"{near:.3f}", near >= GOAL_RECALL_8M, f">= {GOAL_RECALL_8M:g}"),
        ("false boxes per image", f"{fp:.3f}", fp <= GOAL_FP, f"<= {GOAL_FP:g}"),
    ]
    print(f"detector boxes, {len(records)} frames, {len(ok)} localized ({len(ok) / len(records):.1%}):")
    for label, value, met, goal in marks:
        print(f"  {label}: {value} (goal {goal}: {'met' if met else 'MISSED'})")


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=1000, help="training images")
    ap.add_argument("--val-images", type=int, default=200, help="their validation images")
    ap.add_argument("--eval-images", type=int, default=200, help="evaluation poses (detector part)")
    ap.add_argument("--truth-images", type=int, default=600, help="poses of the truth-box part")
    ap.add_argument("--minutes", type=float, default=15.0, help="training budget")
    ap.add_argument("--seed", type=int, default=0, help="seed of the training render (others: +1000, +2000)")
    ap.add_argument("--model", type=Path, help="a trained checkpoint or ONNX model: no training")
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "bench_association")
    ap.add_argument("--skip-detector", action="store_true", help="the truth-box part only")
    ap.add_argument("--looks", type=int, default=16,
                    help="randomized training looks (a clinic scene build is ~3 s each); 0: the default look")
    ap.add_argument("--held-out-look", default="evening-shift", help="also score the detector in this look")
    return ap.parse_args()


def main() -> None:
    args = parse_args()
    print(machine_line())
    truth = render(args.work / "truth", args.truth_images, args.seed + 2000, 0.0, ("voc",))
    truth_section(truth)
    if not args.skip_detector:
        n = args.images + args.val_images
        from workbench.datasets.synth.look import training_looks

        looks = {"looks": tuple(training_looks(args.looks, args.seed))} if args.looks else {}
        data = render(args.work / "data", n, args.seed, args.val_images / n, ("yolo",), **looks)
        evaluation = render(args.work / "eval", args.eval_images, args.seed + 1000, 0.0, ("voc",), **looks)
        held_out = render(args.work / "eval_held_out", args.eval_images, args.seed + 3000, 0.0, ("voc",),
                          look=args.held_out_look)
        detector_section(args, Path(data.dataset_paths["yolo"]) / "data.yaml", evaluation, held_out)
    print(machine_line())


if __name__ == "__main__":
    main()
