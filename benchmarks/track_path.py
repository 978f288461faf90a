"""Tracking accuracy against its goals: a 2000-frame path through the clinic, from a detector's boxes.

    .venv/bin/python benchmarks/association.py   # once: trains the clinic detector (~20 min)
    .venv/bin/python benchmarks/track_path.py                 # ~6 min on 2 cores
    .venv/bin/python benchmarks/track_path.py --frames 300 --kidnaps 1   # a smoke run

Runs what a user runs, through the ``lwb`` commands:

1. ``lwb synth clinic robot-cam --mode path --images N --kidnap K``: a walk room to room at 10 frames
   a second (0.8 m/s) with drifting odometry (the default noise) and K teleports;
2. ``lwb track`` with the detector (``--model``, default: the ONNX model benchmarks/association.py
   trained 15 minutes on the clinic), once with ``--odometry`` and once without;
3. ``lwb localize --associate`` on the same frames: the single-frame estimate (the clinic's landmarks
   repeat, so its single-frame solver is data association, not ``ransac``);
4. ``lwb evaluate-poses`` on each, against the walk's truth.

Goals: with odometry, ATE RMSE at most 10 cm and maximum error at most 50 cm after the first fix, the
first fix within 2 s, recovery within 3 s of each kidnap; without odometry, RMSE at most 20 cm. Prints
the CPU's model name and the load average beside the figures; never asserts.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

from train_synthetic import REPO, machine_line

LWB = str(Path(sys.executable).with_name("lwb"))
GOALS = {  # per run: (metric of trajectory_metrics.json, bound)
    "with odometry": (("ate_rmse_after_fix_m", 0.10), ("ate_max_after_fix_m", 0.50), ("first_fix_s", 2.0),
                      ("recovery_max_s", 3.0)),
    "without odometry": (("ate_rmse_after_fix_m", 0.20),),
}


def lwb(*args: str) -> float:
    """Run one ``lwb`` command (its output kept to the failures); its wall time."""
    t0 = time.perf_counter()
    done = subprocess.run([LWB, *args], capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"lwb {' '.join(args)} failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return time.perf_counter() - t0


def metrics(estimate: Path, truth: Path, out: Path) -> dict:
    lwb("evaluate-poses", str(estimate), str(truth), "--site", "clinic", "--out", str(out))
    data = json.loads((out / "trajectory_metrics.json").read_text(encoding="utf-8"))
    return {**data["metrics"], "recoveries": data.get("recoveries", [])}


def single_frame(work: Path, model: Path, images: Path, truth: Path) -> str:
    """The single-frame associator's figures on the same frames, as evaluate-poses prints them."""
    poses = work / "single.csv"
    seconds = lwb("localize", "--associate", "--model", str(model), str(images), "--site", "clinic",
                  "--camera", "robot-cam", "--out", str(poses), "--overwrite")
    done = subprocess.run([LWB, "evaluate-poses", str(poses), str(truth), "--out", str(work / "single_eval")],
                          capture_output=True, text=True, check=True)
    return f"single-frame associate ({seconds:.0f} s):\n{done.stdout.strip()}"


def show(label: str, m: dict, seconds: float) -> None:
    keys = [k for k in ("ate_rmse_m", "ate_median_m", "ate_max_m", "ate_rmse_after_fix_m",
                        "ate_median_after_fix_m", "ate_max_after_fix_m", "heading_rmse_deg", "rpe_per_m",
                        "first_fix_s", "recovery_max_s", "tracking_share", "lost_share",
                        "wrong_confident_share") if k in m]
    print(f"{label} ({seconds:.0f} s for the whole lwb track run):")
    for k in keys:
        print(f"  {k:28s} {m[k]:.4g}" if isinstance(m[k], float) else f"  {k:28s} {m[k]}")
    for rec in m.get("recoveries", []) or []:
        took = rec.get("recovery_s")
        print(f"  kidnap at {rec.get('kidnap_s')} s: "
              + ("never recovered" if took is None else f"recovered in {took:.2f} s"))
    for key, bound in GOALS.get(label, ()):
        v = m.get(key, math.nan)
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and v <= bound
        print(f"  goal {key} <= {bound:g}: {v if not isinstance(v, float) else round(v, 4)} "
              f"{'met' if ok else 'MISSED'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--kidnaps", type=int, default=2)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--model", type=Path, default=REPO / "runs" / "bench_association" / "model.onnx")
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "bench_track")
    args = ap.parse_args()
    if not args.model.is_file():
        raise SystemExit(f"no model at {args.model}: run benchmarks/association.py first, or give --model")
    print(machine_line())
    work, walk = args.work, args.work / "walk"
    seconds = lwb("synth", "clinic", "robot-cam", str(walk), "--mode", "path", "--images", str(args.frames),
                  "--kidnap", str(args.kidnaps), "--seed", str(args.seed), "--formats", "none", "--overwrite",
                  "--no-progress")
    print(f"rendered a {args.frames}-frame walk with {args.kidnaps} kidnaps in {seconds:.0f} s")
    images, truth = walk / "images", walk / "poses.csv"
    runs = (("with odometry", ["--odometry", str(walk / "odometry.csv")]), ("without odometry", []))
    for label, extra in runs:
        out = work / label.replace(" ", "_")
        seconds = lwb("track", "clinic", "robot-cam", str(images), "--model", str(args.model), "--timestamps",
                      str(truth), "--out", str(out), "--overwrite", "--quiet", *extra)
        show(label, metrics(out / "trajectory.csv", truth, work / f"{out.name}_eval"), seconds)
    print(single_frame(work, args.model, images, truth))
    print(machine_line())


if __name__ == "__main__":
    main()
