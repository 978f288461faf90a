"""Ranging speed: ``range_boxes`` in ms per frame, on one core, with the settings the demo ranges with.

Run: ``taskset -c 0 python benchmarks/ranging_speed.py [--frames 60] [--repeat 5] [--profile]`` (it sets
the OpenMP, MKL and OpenBLAS threads to 1).
Goal: at most 2 ms per frame for ten boxes with the projective model (the default).

Frames: the projected boxes (every landmark in line of sight, clipped by the image border, edges jittered
by 1.5 px, as a detector's) seen from random free poses facing a landmark, seeded:

- ``ward``: the ward preset through robot-cam, as many boxes as are seen (about three);
- ``ten boxes``: the clinic preset with each instance its own class (ranging needs unique classes;
  the clinic repeats them), frames that see ten or more, cut to their ten tallest boxes.

Settings: ``demo`` is what ``lwb demo`` / ``lwb report`` range detector boxes with
(``workbench.app.pipeline.detector_ranging``: projective, 8 px border margin, unknown classes gated, here
with 2 % / 3 % proportional noise); ``default`` is ``RangingSettings()`` (``lwb localize``'s);
``offset none`` the pinhole range alone, for scale. Prints the median and p90 of each frame's fastest of
``--repeat`` runs, with the CPU model and the load average; never asserts (the load decides the figures).
"""

from __future__ import annotations

import argparse
import cProfile
import math
import os
import pstats
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose, load_camera
from workbench.core.detection import DetectedBox
from workbench.core.site import Site, load_site
from workbench.localize.ranging.boxes import RangingSettings, range_boxes
from workbench.localize.ranging.pinhole import front_normal
from workbench.localize.ranging.projective import project_box

GOAL_MS = 2.0
N_BOXES = 10
SETTINGS = {
    "demo": RangingSettings(unknown_classes="gate", border_margin=8.0, sigma_h_rel=0.02, sigma_u_rel=0.03),
    "default": RangingSettings(),
    "offset none": RangingSettings(offset="none"),
}


def unique_site(site: Site) -> Site:
    """The site with each landmark its own class (its id), so that a box's class names its landmark."""
    landmarks = tuple(replace(lm, class_name=lm.id) for lm in site.landmarks)
    return Site(site.name + "-unique", site.floor, landmarks, units=site.units, wall_height=site.wall_height,
                walls=site.walls, rooms=site.rooms)


def seen_boxes(site: Site, camera: Camera, pose: Pose, rng: np.random.Generator) -> list[DetectedBox]:
    """Every landmark in line of sight (signs from the front), projected, clipped and jittered."""
    p = pose.position
    seen = site.line_of_sight(p[None], site.positions())[0]
    out = []
    for lm, visible in zip(site.landmarks, seen):
        if not visible or (lm.mount == "wall" and front_normal(lm) @ (p - lm.position) <= 0):
            continue
        box = project_box(lm, camera, pose)
        if box is None or box.height < 6:
            continue
        e = rng.normal(0.0, 1.5, 4)
        box = Box(max(box.x1 + e[0], 0.0), max(box.y1 + e[1], 0.0), min(box.x2 + e[2], camera.width),
                  min(box.y2 + e[3], camera.height))
        out.append(DetectedBox(lm.class_name, box, float(rng.uniform(0.4, 1.0))))
    return out


def frames(site: Site, camera: Camera, n: int, seed: int, min_boxes: int = 1) -> list[list[DetectedBox]]:
    """``n`` frames of at least ``min_boxes`` boxes (the tallest :data:`N_BOXES` where more are seen)."""
    rng = np.random.default_rng(seed)
    lo, hi = site.floor.min(0), site.floor.max(0)
    out: list[list[DetectedBox]] = []
    while len(out) < n:
        p = rng.uniform(lo, hi)
        if not site.is_free(p[None], 0.3)[0]:
            continue
        target = site.landmarks[rng.integers(len(site.landmarks))].position - p
        pose = Pose(float(p[0]), float(p[1]), math.atan2(target[1], target[0]) + rng.normal(0.0, 0.4))
        dets = seen_boxes(site, camera, pose, rng)
        if len(dets) >= min_boxes:
            out.append(sorted(dets, key=lambda d: -d.box.height)[:N_BOXES] if min_boxes > 1 else dets)
    return out


def time_frames(fs, camera: Camera, site: Site, settings: RangingSettings, repeat: int) -> np.ndarray:
    """Each frame's fastest of ``repeat`` runs, ms: ``(n, 2)``, wall-clock and this process's CPU time
    (which a busy machine's other processes inflate less)."""
    out = []
    for dets in fs:
        best = [math.inf, math.inf]
        for _ in range(repeat):
            t, c = time.perf_counter(), time.process_time()
            range_boxes(dets, camera, site, settings)
            best = [min(best[0], time.perf_counter() - t), min(best[1], time.process_time() - c)]
        out.append(best)
    return np.array(out) * 1e3


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            return next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        return "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per case (default: 60)")
    ap.add_argument("--repeat", type=int, default=5, help="runs per frame, the fastest counted (default: 5)")
    ap.add_argument("--profile", action="store_true", help="profile the ten-box frames (demo settings)")
    args = ap.parse_args()
    robot = load_camera("robot-cam")
    ward, clinic = load_site("ward"), unique_site(load_site("clinic"))
    cases = {"ward": (ward, frames(ward, robot, args.frames, 1)),
             "ten boxes": (clinic, frames(clinic, robot, args.frames, 2, min_boxes=N_BOXES))}
    print(f"CPU: {cpu_model()}; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; "
          f"threads OMP={os.environ['OMP_NUM_THREADS']}; robot-cam; fastest of {args.repeat} runs per frame")
    for case, (site, fs) in cases.items():
        n = np.array([len(f) for f in fs])
        for name, s in SETTINGS.items():
            range_boxes(fs[0], robot, site, s)  # imports and caches out of the timing
            ms = time_frames(fs, robot, site, s, args.repeat)
            goal = f"  (goal <= {GOAL_MS:g} ms)" if case == "ten boxes" and name != "offset none" else ""
            print(f"{case:10s} {name:12s} {len(fs)} frames, {n.mean():4.1f} boxes/frame: wall median "
                  f"{np.median(ms[:, 0]):6.2f} ms, p90 {np.percentile(ms[:, 0], 90):6.2f} ms; CPU median "
                  f"{np.median(ms[:, 1]):6.2f} ms, p90 {np.percentile(ms[:, 1], 90):6.2f} ms{goal}")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.profile:
        site, fs = cases["ten boxes"]
        prof = cProfile.Profile()
        prof.enable()
        time_frames(fs, robot, site, SETTINGS["demo"], args.repeat)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(20)


if __name__ == "__main__":
    main()
