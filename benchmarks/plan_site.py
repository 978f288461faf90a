"""`lwb plan-site` checked against the world it predicts: predicted and measured single-frame localization.

    .venv/bin/python benchmarks/plan_site.py          # ward, clinic, planned clinic: 600 poses each
    .venv/bin/python benchmarks/plan_site.py --smoke  # 20 poses a site, coarse plans: minutes

Per site (the ward, the clinic and the clinic with ``--add`` planned landmarks):

1. the plan (:func:`workbench.localize.planning.grid.plan_site`, ``--grid`` 0.25 m, ``--headings`` 16): its
   map-wide predicted localized share and its CPU time on one core (goal: the clinic within 60 s);
2. ``lwb synth SITE robot-cam --images N --seed S`` (random poses facing landmarks, the default robot
   profile) and ``lwb localize --annotations voc --associate`` with the plan's box-noise model
   (``--sigma-h-rel 0.03 --sigma-u-rel 0.02``) on the truth boxes: the measured localized share (status
   ``ok``), the median error over those, and the confidently wrong share (``ok``, error above 1 m);
3. the prediction at the very poses rendered (:func:`predict_poses`): its localized share beside the
   measured one (goal: within 5 points on the ward and the clinic), and its median error (drawn from the
   CRLB) beside the measured median error of the same truth boxes with the model's noise added (the same
   associator, in process; exact truth boxes are far better than the model says a detector's are).

``--track`` then runs ``benchmarks/track_path.py --truth-only`` on the planned clinic (three 2000-frame
walks with two kidnaps: first fix and recovery).

Goals on the planned clinic (``--add 6``, placed for 2000 views drawn as ``lwb synth`` draws them, seed
999, none of them rendered; ``--scoring grid``: for the plan's grid instead): the measured localized share
at least 50 %, confidently wrong at most 1 %. Prints the CPU's model name and the load average; never
asserts. The predictor's one tuned constant (``max_bound``) was set on uniform poses of other seeds and on
seed-100/101 renders of 150 poses (see benchmarks/RESULTS.md); rerun with other ``--seed`` values to check.
"""

from __future__ import annotations

import argparse
import csv
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from train_synthetic import REPO, machine_line

LWB = str(Path(sys.executable).with_name("lwb"))
NOISE = ("--sigma-h-rel", "0.03", "--sigma-u-rel", "0.02")
GOAL_GAP = 0.05
GOAL_PLANNED = 0.50
GOAL_WRONG = 0.01
GOAL_SECONDS = 60.0


def run(cmd: list[str], *, show: bool = False) -> None:
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, stdout=None if show else subprocess.DEVNULL)


def plan(site, camera, settings):
    from workbench.localize.planning.grid import plan_site

    t0 = time.process_time()
    p = plan_site(site, camera, settings)
    return p, time.process_time() - t0


def render_and_localize(site_spec: str, out: Path, n: int, seed: int) -> tuple[Path, Path]:
    run(
        [
            LWB,
            "synth",
            site_spec,
            "robot-cam",
            str(out / "render"),
            "--images",
            str(n),
            "--seed",
            str(seed),
            "--formats",
            "voc",
            "--val-fraction",
            "0",
            "--overwrite",
            "--no-progress",
        ]
    )
    poses = out / "localized.csv"
    run(
        [
            LWB,
            "localize",
            "--annotations",
            str(out / "render" / "voc"),
            "--camera",
            "robot-cam",
            "--site",
            site_spec,
            "--associate",
            *NOISE,
            "--out",
            str(poses),
            "--overwrite",
            "--quiet",
        ]
    )
    return out / "render" / "poses.csv", poses


def read_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def measured(truth_csv: Path, poses_csv: Path, site) -> dict:
    from workbench.app.analysis import image_key, read_truth_poses

    truth = read_truth_poses(str(truth_csv), site)
    rows = [r for r in read_rows(poses_csv)]
    err, ok = [], 0
    for r in rows:
        if r["status"] != "ok":
            continue
        ok += 1
        t = truth[image_key(r["image"])]
        err.append(math.hypot(float(r["x"]) * site.scale - t.x, float(r["y"]) * site.scale - t.y))
    n = max(len(truth), 1)
    e = np.array(err)
    return {
        "n": len(truth),
        "localized": ok / n,
        "median_m": float(np.median(e)) if len(e) else math.nan,
        "wrong": float((e > 1.0).sum() / n),
        "truth": truth,
    }


def noisy_median(voc: Path, truth: dict, site, camera, seed: int) -> tuple[float, float]:
    """The associator on the truth boxes with the model's noise added: localized share and median error."""
    from workbench.app.analysis import image_key
    from workbench.core.boxes import Box
    from workbench.core.detection import DetectedBox
    from workbench.datasets.io import load_dataset
    from workbench.localize.association.associator import Associator
    from workbench.localize.ranging.types import RangingSettings

    rng = np.random.default_rng(seed)
    ds = load_dataset(voc, classes=list(site.classes))
    assoc = Associator(site, camera, ranging=RangingSettings(sigma_h_rel=0.03, sigma_u_rel=0.02))
    err, ok = [], 0
    for img in ds.images:
        dets = []
        for a in img.objects:
            b = a.box
            h = b.height + rng.normal(0, math.hypot(1.0, 0.03 * b.height))
            u = (b.x1 + b.x2) / 2 + rng.normal(0, math.hypot(1.0, 0.02 * b.width))
            v = (b.y1 + b.y2) / 2
            dets.append(
                DetectedBox(a.class_name, Box(u - b.width / 2, v - h / 2, u + b.width / 2, v + h / 2))
            )
        assoc.fit(dets, image_size=camera.image_size)
        if assoc.status_ == "ok":
            ok += 1
            t = truth[image_key(img.path)]
            err.append(math.hypot(assoc.position_[0] - t.x, assoc.position_[1] - t.y))
    return ok / max(len(ds.images), 1), float(np.median(err)) if err else math.nan


def check_site(name: str, site_spec: str, args, settings, seed: int) -> dict:
    from workbench.core.camera import load_camera
    from workbench.core.site import load_site
    from workbench.localize.planning import predict_poses
    from workbench.localize.planning.grid import predicted_median_error

    site, camera = load_site(site_spec), load_camera("robot-cam")
    p, cpu = plan(site, camera, settings)
    print(
        f"{name}: plan of {p.totals['poses']:,} poses in {cpu:.1f} s CPU; map-wide predicted localized "
        f"{p.totals['localized']:.1%}, ambiguous {p.totals['ambiguous']:.1%}"
    )
    out = args.work / name.replace(" ", "_")
    truth_csv, poses_csv = render_and_localize(site_spec, out, args.poses, seed)
    m = measured(truth_csv, poses_csv, site)
    X = np.array([[t.x, t.y, t.theta] for t in m["truth"].values()])
    pred = predict_poses(site, camera, X, settings)
    share = float(pred.p_localized.mean())
    noisy_share, noisy_med = noisy_median(out / "render" / "voc", m["truth"], site, camera, seed)
    row = {
        "site": name,
        "poses": m["n"],
        "plan_cpu_s": cpu,
        "map_predicted": p.totals["localized"],
        "predicted": share,
        "measured": m["localized"],
        "gap": share - m["localized"],
        "wrong": m["wrong"],
        "median_truth_m": m["median_m"],
        "predicted_median_m": predicted_median_error(pred),
        "noisy_measured": noisy_share,
        "median_noisy_m": noisy_med,
    }
    print(
        f"  {m['n']} rendered poses (seed {seed}): predicted {share:.1%}, measured {m['localized']:.1%} "
        f"(gap {100 * row['gap']:+.1f} points); confidently wrong {m['wrong']:.1%}; median error "
        f"{100 * m['median_m']:.1f} cm (exact truth boxes), {100 * noisy_med:.1f} cm with the model's noise "
        f"(localized {noisy_share:.1%}) against {100 * row['predicted_median_m']:.1f} cm predicted",
        flush=True,
    )
    return row


def synth_views(site, camera, n: int, seed: int) -> np.ndarray:
    """``n`` poses drawn as ``lwb synth``'s random mode draws them (facing landmarks), without rendering."""
    from workbench.datasets.synth.poses import random_pose
    from workbench.datasets.synth.scene import build_scene

    scene = build_scene(site, camera)
    rng = np.random.default_rng(seed)
    return np.array([[p.x, p.y, p.theta] for p in (random_pose(scene, rng) for _ in range(n))])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=600, help="rendered poses per site")
    ap.add_argument("--seed", type=int, default=1000, help="render seed (site k: seed + k)")
    ap.add_argument("--add", type=int, default=6, help="landmarks planned into the clinic")
    ap.add_argument("--grid", type=float, default=0.25)
    ap.add_argument("--headings", type=int, default=16)
    ap.add_argument("--sites", nargs="*", default=["ward", "clinic"])
    ap.add_argument(
        "--scoring",
        choices=("views", "grid"),
        default="views",
        help="place for 2000 views drawn as lwb synth draws them (seed 999), or the plan's grid",
    )
    ap.add_argument("--track", action="store_true",
                    help="then track truth-box walks through the planned clinic (benchmarks/track_path.py "
                    "--truth-only: first fix, recovery after each kidnap)")
    ap.add_argument("--no-refine", action="store_true",
                    help="greedy placement alone, without the pass that moves each placed landmark once")
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "bench_plan_site")
    ap.add_argument("--smoke", action="store_true", help="20 poses, a 0.5 m grid and 8 headings")
    args = ap.parse_args()
    if args.smoke:
        args.poses, args.grid, args.headings = 20, 0.5, 8
    from workbench.core.camera import load_camera
    from workbench.core.site import load_site, save_site
    from workbench.localize.planning import PlanSettings
    from workbench.localize.planning.placement import add_landmarks

    print(machine_line())
    settings = PlanSettings(grid=args.grid, headings=args.headings)
    rows = [check_site(s, s, args, settings, args.seed + k) for k, s in enumerate(args.sites)]
    if args.add:
        t0 = time.process_time()
        clinic, camera = load_site("clinic"), load_camera("robot-cam")
        views = synth_views(clinic, camera, 2000, 999) if args.scoring == "views" else None
        planned, picks = add_landmarks(clinic, camera, args.add, settings=settings, poses=views,
                                       refine=not args.no_refine)
        print(
            f"placed {len(picks)} landmarks in {time.process_time() - t0:.1f} s CPU: "
            + ", ".join(f"{p['id']} ({p['x']:.2f}, {p['y']:.2f})" for p in picks)
        )
        path = args.work / "site-planned.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        save_site(planned, path)
        rows.append(check_site("planned clinic", str(path), args, settings, args.seed + len(args.sites)))
    report(rows)
    if args.add and args.track:
        frames = ["--frames", "200", "--kidnaps", "1", "--seeds", "7"] if args.smoke else []
        run([sys.executable, str(Path(__file__).with_name("track_path.py")), "--truth-only", "--site",
             str(args.work / "site-planned.yaml"), "--work", str(args.work / "track"), *frames], show=True)
    print(machine_line())


def report(rows: list[dict]) -> None:
    print(
        "\nsite            poses  plan s  map pred  predicted  measured   gap  wrong  "
        "median truth/noisy/pred (cm)"
    )
    for r in rows:
        print(
            f"{r['site']:<15} {r['poses']:>5} {r['plan_cpu_s']:>7.1f} {r['map_predicted']:>9.1%} "
            f"{r['predicted']:>10.1%} {r['measured']:>9.1%} {100 * r['gap']:>+5.1f} {r['wrong']:>6.1%}  "
            f"{100 * r['median_truth_m']:.1f} / {100 * r['median_noisy_m']:.1f} / "
            f"{100 * r['predicted_median_m']:.1f}"
        )
    print("\nGoals")
    for r in rows:
        if r["site"] in ("ward", "clinic"):
            met = abs(r["gap"]) <= GOAL_GAP
            print(
                f"  [{'PASS' if met else 'FAIL'}] {r['site']}: predicted within 5 points of measured: "
                f"{100 * r['gap']:+.1f}"
            )
        if r["site"] == "clinic":
            met = r["plan_cpu_s"] <= GOAL_SECONDS
            print(f"  [{'PASS' if met else 'FAIL'}] clinic plan within 60 s CPU: {r['plan_cpu_s']:.1f} s")
        if r["site"] == "planned clinic":
            print(
                f"  [{'PASS' if r['measured'] >= GOAL_PLANNED else 'FAIL'}] planned clinic localized "
                ">= 50 %: "
                f"{r['measured']:.1%}"
            )
            print(
                f"  [{'PASS' if r['wrong'] <= GOAL_WRONG else 'FAIL'}] planned clinic confidently "
                "wrong <= 1 %: "
                f"{r['wrong']:.1%}"
            )


if __name__ == "__main__":
    main()
