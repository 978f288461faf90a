"""Data association speed: association plus pose, ms per frame with eight detections, on one core.

Run: ``OMP_NUM_THREADS=1 taskset -c 0 python benchmarks/association_speed.py [--repeat 20] [--profile]``.
Goal: at most 20 ms per frame with eight detections. The frames are the clinic preset's truth
boxes (whole boxes, edges jittered by 0.5 px) from a few poses in its corridor and reception, cut
to eight, with boxes of repeated classes that no landmark explains added where fewer are seen. Prints,
never asserts: the machine's load decides the figures, so say what else was running beside them.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import os
import pstats
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose, load_camera
from workbench.core.detection import DetectedBox
from workbench.core.site import Site, load_site
from workbench.localize.association.associator import Associator
from workbench.localize.ranging.projective import whole_boxes

GOAL_MS = 20.0
N_BOXES = 8
POSES = {  # name: (x, y, heading) in metres and radians
    "corridor east": (7.0, 7.0, 0.0),
    "corridor west": (22.0, 7.2, math.pi),
    "corridor oblique": (12.0, 6.6, 0.35),
    "corridor, from reception": (2.5, 7.0, 0.0),
    "corridor middle": (16.0, 7.0, math.pi),
    "ward-1 door (twins)": (9.0, 7.8, -math.pi / 2),
    "reception": (2.0, 4.0, 1.2),
}
CLUTTER = [("bed", 30.0, 25.0), ("exit_sign", 500.0, 12.0), ("fire_extinguisher", 200.0, 30.0)]


def frame(
    site: Site, camera: Camera, pose: tuple[float, float, float], rng: np.random.Generator
) -> tuple[list[DetectedBox], list[str | None]]:
    """Up to :data:`N_BOXES` whole boxes seen from ``pose`` (jittered), padded with clutter; their ids."""
    dets, ids = [], []
    for lm, box in whole_boxes(site, camera, Pose(*pose)):
        dets.append(DetectedBox(lm.class_name, Box(*(box.to_array() + rng.normal(0.0, 0.5, 4)))))
        ids.append(lm.id)
    for c, x, hgt in CLUTTER[: max(0, N_BOXES - len(dets))]:
        dets.append(DetectedBox(c, Box(x, 250.0, x + 40.0, 250.0 + hgt)))
        ids.append(None)
    return dets[:N_BOXES], ids[:N_BOXES]


def time_frame(est: Associator, dets: list[DetectedBox], repeat: int) -> tuple[float, float]:
    """``(mean, fastest)`` ms of ``repeat`` fits, after one that is not counted (the site's arrays)."""
    est.fit(dets)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        est.fit(dets)
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.mean(times)), min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20, help="fits per frame timed")
    ap.add_argument("--profile", action="store_true", help="also print cProfile's top functions")
    args = ap.parse_args()
    site, camera = load_site("clinic"), load_camera("robot-cam")
    est = Associator(site, camera)
    rng = np.random.default_rng(0)
    frames = {name: frame(site, camera, pose, rng) for name, pose in POSES.items()}
    print(
        f"association + pose, clinic preset, robot-cam, {N_BOXES} boxes a frame, {args.repeat} fits each, "
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, CPUs allowed {len(os.sched_getaffinity(0))}"
    )
    times = []
    for name, (dets, ids) in frames.items():
        ms, fastest = time_frame(est, dets, args.repeat)
        times.append(ms)
        right = sum(a == t for a, t in zip(est.assignment_, ids))
        err = float(np.hypot(*(est.position_ - np.array(POSES[name][:2]))))
        seen = sum(i is not None for i in ids)
        print(
            f"  {name:26s} {ms:5.1f} ms/frame (fastest {fastest:4.1f})  {seen} seen,"
            f" {right}/{len(ids)} "
            f"assigned right, {est.n_hypotheses_:5d} hypotheses, status {est.status_:9s} error {err:.3f} m"
        )
    print(
        f"median {np.median(times):.1f} ms/frame, max {max(times):.1f} (means of {args.repeat} fits; "
        f"goal <= {GOAL_MS:g})"
    )
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        for dets, _ in frames.values():
            for _ in range(args.repeat):
                est.fit(dets)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(25)


if __name__ == "__main__":
    main()
