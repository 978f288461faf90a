"""Time one particle-filter step (MonteCarloLocalizer.step) on the clinic with the robot camera.

    python benchmarks/mcl_speed.py [--particles 2000] [--boxes 10] [--steps 200]

Truth boxes of a corridor pose (the first ``--boxes`` of what an ideal detector sees), odometry of a
slow straight drive, a fixed particle count (no KLD, no association seeding) started around the pose:
the measurement model's cost, per step, on one core. Also the adaptive run (KLD-sampling) once tracking.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=2000)
    ap.add_argument("--boxes", type=int, default=10)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--pin", action="store_true", help="pin to one core (numpy runs one thread anyway)")
    args = ap.parse_args()
    if args.pin and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

    from workbench.core.camera import Pose, load_camera
    from workbench.core.detection import DetectedBox, Detections
    from workbench.core.site import load_site
    from workbench.localize.ranging.projective import whole_boxes
    from workbench.localize.tracking.particle_filter import MonteCarloLocalizer
    from workbench.localize.tracking.settings import MCLSettings

    site, camera = load_site("clinic"), load_camera("robot-cam")
    pose = Pose(8.0, 7.0, 0.0)
    seen = whole_boxes(site, camera, pose)[: args.boxes]
    dets = Detections.from_boxes(DetectedBox(lm.class_name, b, 1.0, None) for lm, b in seen)
    print(f"load average {os.getloadavg()[0]:.2f}; {len(dets)} boxes, {args.particles} particles, one thread")
    for label, settings in (
        ("fixed count", MCLSettings(n_particles=args.particles, adaptive=False, associate=False)),
        ("adaptive (KLD)", MCLSettings(n_particles=args.particles)),
    ):
        loc = MonteCarloLocalizer(site, camera, settings)
        loc.reset(pose, (0.2, math.radians(5)))
        times, counts = [], []
        for k in range(args.steps):
            t0 = time.perf_counter()
            state = loc.step(k / 30, dets, Pose(0.0, 0.0, 0.0))
            times.append(time.perf_counter() - t0)
            counts.append(state.n_particles)
        ms = np.array(times[10:]) * 1000
        print(f"{label:>15}: median {np.median(ms):.2f} ms, p90 {np.percentile(ms, 90):.2f} ms per step "
              f"(particles median {int(np.median(counts[10:]))}, status {state.status})")


if __name__ == "__main__":
    main()
