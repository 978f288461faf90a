"""Tracking accuracy against its goals: 2000-frame clinic paths, from truth boxes and a detector's.

    .venv/bin/python benchmarks/association.py   # once: trains the clinic detector (~20 min)
    .venv/bin/python benchmarks/track_path.py                 # seeds 7, 8, 9: truth boxes and the detector
    .venv/bin/python benchmarks/track_path.py --truth-only    # truth boxes alone (no detector needed)
    .venv/bin/python benchmarks/track_path.py --frames 300 --kidnaps 1 --seeds 3 --truth-only  # a smoke run
    .venv/bin/python benchmarks/track_path.py --truth-only --site runs/bench_plan_site/site-planned.yaml
        # the clinic with the landmarks `lwb plan-site --add` placed (benchmarks/plan_site.py writes it)

Runs what a user runs, through the ``lwb`` commands, per walk seed:

1. ``lwb synth clinic robot-cam --mode path --images N --kidnap K``: a walk room to room at 10 frames
   a second (0.8 m/s) with drifting odometry (the default noise) and K teleports;
2. ``lwb track`` with the walk's truth boxes (``groundtruth.jsonl`` as ``--detections``, score 1) and
   odometry; then with the detector (``--model``, default: the ONNX model benchmarks/association.py
   trained 15 minutes on the clinic), once with ``--odometry`` and once without;
3. ``lwb localize --associate`` on the same frames: the single-frame estimate (the clinic's landmarks
   repeat, so its single-frame solver is data association, not ``ransac``);
4. ``lwb evaluate-poses`` on each, against the walk's truth.

Goals: with truth boxes, ATE RMSE at most 10 cm after the first fix, the first fix within 2 s, recovery
within 3 s of each kidnap and ``lost`` (or right) within 1 s of it, ``tracking`` but over 1 m off at
most 2 % of the frames, NEES inside the
chi-square 95 % band on at least 90 % of the tracking frames; with the detector and odometry, RMSE at
most 25 cm, recovery within 5 s, tracking but off at most 3 %; without odometry, RMSE at most 20 cm.
Prints the CPU's model name and the load average beside the figures; never asserts.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import time
from pathlib import Path

from train_synthetic import REPO, machine_line

LWB = str(Path(sys.executable).with_name("lwb"))
GOALS = {  # per run: (metric of trajectory_metrics.json, bound, at least?)
    "truth boxes": (("ate_rmse_after_fix_m", 0.10, False), ("first_fix_s", 2.0, False),
                    ("recovery_max_s", 3.0, False), ("noticed_max_s", 1.0, False),
                    ("wrong_confident_share", 0.02, False),
                    ("nees_in_band_share", 0.90, True)),
    "with odometry": (("ate_rmse_after_fix_m", 0.25, False), ("recovery_max_s", 5.0, False),
                      ("wrong_confident_share", 0.03, False)),
    "without odometry": (("ate_rmse_after_fix_m", 0.20, False),),
}


def lwb(*args: str) -> float:
    """Run one ``lwb`` command (its output kept to the failures); its wall time."""
    t0 = time.perf_counter()
    done = subprocess.run([LWB, *args], capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"lwb {' '.join(args)} failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return time.perf_counter() - t0


SITE = "clinic"  # the site walked: --site sets it


def metrics(estimate: Path, truth: Path, out: Path) -> dict:
    lwb("evaluate-poses", str(estimate), str(truth), "--site", SITE, "--out", str(out))
    data = json.loads((out / "trajectory_metrics.json").read_text(encoding="utf-8"))
    return {**data["metrics"], "recoveries": data.get("recoveries", [])}


def single_frame(work: Path, model: Path, images: Path, truth: Path) -> str:
    """The single-frame associator's figures on the same frames, as evaluate-poses prints them."""
    poses = work / "single.csv"
    seconds = lwb("localize", "--associate", "--model", str(model), str(images), "--site", SITE,
                  "--camera", "robot-cam", "--out", str(poses), "--overwrite")
    done = subprocess.run([LWB, "evaluate-poses", str(poses), str(truth), "--out", str(work / "single_eval")],
                          capture_output=True, text=True, check=True)
    return f"single-frame associate ({seconds:.0f} s):\n{done.stdout.strip()}"


def show(label: str, m: dict, seconds: float) -> None:
    keys = [k for k in ("ate_rmse_m", "ate_median_m", "ate_max_m", "ate_rmse_after_fix_m",
                        "ate_median_after_fix_m", "ate_max_after_fix_m", "heading_rmse_deg", "rpe_per_m",
                        "first_fix_s", "recovery_max_s", "noticed_max_s", "tracking_share", "lost_share",
                        "wrong_confident_share", "nees_in_band_share") if k in m]
    print(f"{label} ({seconds:.0f} s for the whole lwb track run):")
    for k in keys:
        print(f"  {k:28s} {m[k]:.4g}" if isinstance(m[k], float) else f"  {k:28s} {m[k]}")
    for rec in m.get("recoveries", []) or []:
        took, noticed = rec.get("recovery_s"), rec.get("noticed_s")
        print(f"  kidnap at {rec.get('kidnap_s')} s: "
              + ("never recovered" if took is None else f"recovered in {took:.2f} s")
              + ("" if noticed is None else f", tracking > 1 m off for {noticed:.2f} s"))
    for key, bound, at_least in GOALS.get(label.split(", seed")[0], ()):
        v = m.get(key, math.nan)
        real = isinstance(v, (int, float)) and not isinstance(v, bool)
        ok = real and (v >= bound if at_least else v <= bound)
        print(f"  goal {key} {'>=' if at_least else '<='} {bound:g}: "
              f"{v if not isinstance(v, float) else round(v, 4)} {'met' if ok else 'MISSED'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--kidnaps", type=int, default=2)
    ap.add_argument("--seeds", default="7,8,9", help="walk seeds, comma-separated (default 7,8,9)")
    ap.add_argument("--truth-only", action="store_true", help="track the truth boxes alone (no detector)")
    ap.add_argument("--model", type=Path, default=REPO / "runs" / "bench_association" / "model.onnx")
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "bench_track")
    ap.add_argument("--site", default="clinic",
                    help="the site walked: a built-in name or a site YAML (plan-site's site-planned.yaml)")
    args = ap.parse_args()
    global SITE
    SITE = args.site
    if not args.truth_only and not args.model.is_file():
        raise SystemExit(f"no model at {args.model}: run benchmarks/association.py first, give --model, "
                         "or --truth-only")
    print(machine_line())
    for seed in (int(v) for v in args.seeds.split(",")):
        walk_run(args, seed, args.work / f"seed{seed}")
    print(machine_line())


def visibility(walk: Path) -> str:
    """When the walk first shows a landmark, and three, from the start and after each kidnap (truth boxes):
    no filter fixes before the evidence exists."""
    with (walk / "poses.csv").open(encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    t = [float(r["time"]) for r in rows]
    kidnapped = [r["kidnapped"] == "1" for r in rows]
    seen = [sum(1 for lm in json.loads(ln)["landmarks"] if lm.get("box"))
            for ln in (walk / "groundtruth.jsonl").read_text(encoding="utf-8").splitlines()]
    starts = [0] + [i for i, k in enumerate(kidnapped) if k]

    def first(i0: int, n: int) -> str:
        hit = next((i for i in range(i0, len(seen)) if seen[i] >= n), None)
        return "never" if hit is None else f"{t[hit] - t[i0]:.1f} s"

    return "; ".join(f"{'from the start' if i == 0 else f'after the kidnap at {t[i]:.1f} s'}: a box at "
                     f"{first(i, 1)}, three at {first(i, 3)}" for i in starts)


def walk_run(args: argparse.Namespace, seed: int, work: Path) -> None:
    """One walk: rendered, tracked from its truth boxes, then (unless ``--truth-only``) from the detector."""
    walk = work / "walk"
    seconds = lwb("synth", SITE, "robot-cam", str(walk), "--mode", "path", "--images", str(args.frames),
                  "--kidnap", str(args.kidnaps), "--seed", str(seed), "--formats", "none", "--overwrite",
                  "--no-progress")
    print(f"\nseed {seed}: rendered a {args.frames}-frame walk with {args.kidnaps} kidnaps in "
          f"{seconds:.0f} s")
    print(f"landmarks in view (truth), {visibility(walk)}")
    images, truth = walk / "images", walk / "poses.csv"
    odometry = ["--odometry", str(walk / "odometry.csv")]
    out = work / "truth_boxes"
    boxes = str(walk / "groundtruth.jsonl")
    seconds = lwb("track", SITE, "robot-cam", str(images), "--detections", boxes,
                  "--timestamps", str(truth), "--out", str(out), "--overwrite", "--quiet", *odometry)
    m = metrics(out / "trajectory.csv", truth, work / "truth_boxes_eval")
    show(f"truth boxes, seed {seed}", m, seconds)
    if args.truth_only:
        return
    for label, extra in (("with odometry", odometry), ("without odometry", [])):
        out = work / label.replace(" ", "_")
        seconds = lwb("track", SITE, "robot-cam", str(images), "--model", str(args.model), "--timestamps",
                      str(truth), "--out", str(out), "--overwrite", "--quiet", *extra)
        m = metrics(out / "trajectory.csv", truth, work / f"{out.name}_eval")
        show(f"{label}, seed {seed}", m, seconds)
    print(single_frame(work, args.model, images, truth))


if __name__ == "__main__":
    main()
