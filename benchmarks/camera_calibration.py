"""lwb calibrate-camera against the truth: intrinsics, distortion, mount, and ranging.

A true camera (robot-cam's 640x480 intrinsics and distortion, mounted ``--mount`` m high at pitch
``--pitch`` degrees) photographs a 9x6 chessboard (``--square``) from 20 random views and lying on
the floor once (:mod:`workbench.datasets.synth.board`). The views go through the command's own
steps (detect, calibrateCamera, solvePnP on the floor photo) and the printed figures are:

* fx, fy, cx, cy: relative error (goal <= 0.5 %);
* distortion: the largest difference over the image (a 4 px grid of rays) between the true and the
  estimated distortion's shift of a ray (each with its own K; goal <= 0.3 px); and, for
  information, the same less a 5 % border of the image (``dist_in_px``; the board's corners never
  reach the image's extreme corners, where the distortion is extrapolated) and the largest
  difference of the whole projection (K and distortion together, ``proj_px``);
* mount height (goal <= 1 cm) and pitch (goal <= 0.2 deg) from one floor photo;
* ranging: the ward rendered through the true camera (``lwb synth ward``), its truth boxes ranged
  with the true and with the calibrated camera file (``localize.ranging.range_boxes``, projective
  offset); median |range error| of each (goal: calibrated as good as true, within 0.2 percentage points).

Run: ``OMP_NUM_THREADS=1 python benchmarks/camera_calibration.py [--seeds 3] [--ward-images 16]``
(about a minute on one core).
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import tempfile
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from workbench.core.board import Board
from workbench.core.camera import Camera, load_camera
from workbench.datasets.synth.board import BoardRenderer, floor_views, random_views
from workbench.localize.camera_calibration.calibration import (
    BoardDetector,
    CameraCalibration,
    distortion_difference,
    mount_from_floor,
)


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
    except OSError:
        return "unknown (no lscpu)"
    return next(
        (line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name")),
        "unknown",
    )


def calibrate_once(truth: Camera, board: Board, seed: int, n_views: int) -> dict:
    rng = np.random.default_rng(seed)
    renderer = BoardRenderer(truth, board, supersample=4)
    detector = BoardDetector(board)
    poses, floor = random_views(renderer, n_views, rng), floor_views(renderer, 1, rng)
    found = [detector.detect(renderer.render(R, t, rng), f"view-{i:03d}") for i, (R, t) in enumerate(poses)]
    views = [f for f in found if f is not None]
    start = time.perf_counter()
    cal = CameraCalibration().fit(views, truth.image_size)
    fit_s = time.perf_counter() - start
    floor_view = detector.detect(renderer.render(*floor[0], rng), "floor-000")
    mount = mount_from_floor(floor_view, cal.camera_matrix_, cal.dist_coeffs_)
    est = cal.intrinsics()
    K, d = cal.camera_matrix_, cal.dist_coeffs_
    calibrated = replace(
        truth,
        name="calibrated",
        fx=est["fx"],
        fy=est["fy"],
        cx=est["cx"],
        cy=est["cy"],
        distortion=tuple(d.tolist()),
        mount_height=mount.height,
        pitch=mount.pitch,
    )
    whole = _projection_difference(truth, calibrated)
    dist = distortion_difference(truth.K, truth.dist_coeffs, K, d, truth.image_size, 4)
    m, n = dist.shape[0] // 20, dist.shape[1] // 20
    return {
        "seed": seed,
        "views": len(views),
        "rms": cal.rms_,
        "fit_s": fit_s,
        "coverage": cal.coverage_,
        **{
            f"{k}_pct": 100 * (est[k] - getattr(truth, k)) / getattr(truth, k)
            for k in ("fx", "fy", "cx", "cy")
        },
        "dist_px": float(dist.max()),
        "dist_in_px": float(dist[m:-m, n:-n].max()),  # the image less a 5 % border
        "k3": "0" if cal.k3_fixed_ else "fit",
        "proj_px": whole,
        "height_cm": 100 * (mount.height - truth.mount_height),
        "pitch_deg": math.degrees(mount.pitch - truth.pitch),
        "roll_deg": math.degrees(mount.roll),
        "camera": calibrated,
    }


def _projection_difference(a: Camera, b: Camera, step: int = 4) -> float:
    """Largest pixel distance between where two cameras project the rays of ``a``'s pixel grid."""
    u, v = np.meshgrid(np.arange(0.5, a.width, step), np.arange(0.5, a.height, step))
    rays = a.pixel_rays(np.column_stack([u.ravel(), v.ravel()]))
    return float(np.linalg.norm(b.project(rays) - a.project(rays), axis=1).max())


def ranging_errors(truth: Camera, cameras: dict[str, Camera], n_images: int, seed: int) -> dict[str, float]:
    """Median |range error| (%) of the ward's truth boxes, rendered through ``truth``, per camera file."""
    import csv

    from workbench.core.site import load_site
    from workbench.datasets.synth import SynthSettings, render_dataset
    from workbench.localize.io import frames_from_dataset
    from workbench.localize.ranging.boxes import RangingSettings, range_boxes

    site = load_site("ward")
    with tempfile.TemporaryDirectory() as tmp:
        render_dataset(
            site,
            truth,
            f"{tmp}/ward",
            SynthSettings(n_images=n_images, seed=seed, formats=("voc",), progress=False),
        )
        with open(f"{tmp}/ward/poses.csv", newline="") as fh:
            poses = {row["image"]: row for row in csv.DictReader(fh)}
        frames = frames_from_dataset(f"{tmp}/ward/voc", site)
    settings = RangingSettings(offset="projective")
    errors: dict[str, list[float]] = {name: [] for name in cameras}
    for frame in frames:
        pose = poses[next(k for k in poses if os.path.basename(k) == os.path.basename(frame.image))]
        x, y = float(pose["x"]) * site.scale, float(pose["y"]) * site.scale
        for name, cam in cameras.items():
            for r in range_boxes(frame.detections, cam, site, settings, image_size=frame.size):
                if r.ok:
                    lm = site.landmark(r.class_name)
                    true = math.hypot(lm.x - x, lm.y - y)
                    errors[name].append(100 * abs(r.range - true) / true)
    return {name: float(np.median(e)) if e else math.nan for name, e in errors.items()} | {
        "boxes": len(errors[next(iter(errors))])
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=3, help="calibrations from independent photo sets (3)")
    ap.add_argument("--views", type=int, default=20)
    ap.add_argument("--mount", type=float, default=1.2, help="true mount height, m (robot-cam's 1.2)")
    ap.add_argument("--pitch", type=float, default=-15.0, help="true pitch, degrees (-15: looking down)")
    ap.add_argument("--square", type=float, default=0.04, help="board square, m (0.04: a 9x6 board on A3)")
    ap.add_argument("--ward-images", type=int, default=16)
    args = ap.parse_args()
    print(
        f"CPU: {cpu_model()}; load: {os.getloadavg()[0]:.2f}; OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}"
    )
    robot = load_camera("robot-cam")
    truth = replace(robot, name="truth", mount_height=args.mount, pitch=math.radians(args.pitch))
    board = Board("chessboard", 9, 6, args.square)
    print(
        f"truth: robot-cam 640x480, distortion {list(robot.distortion)}, mount {args.mount} m, pitch "
        f"{args.pitch} deg; board 9x6 inner, {args.square * 1000:g} mm squares; {args.views} views + 1 "
        "floor photo"
    )
    cols = (
        "seed",
        "views",
        "rms",
        "coverage",
        "fx_pct",
        "fy_pct",
        "cx_pct",
        "cy_pct",
        "dist_px",
        "proj_px",
        "height_cm",
        "pitch_deg",
        "roll_deg",
        "dist_in_px",
        "k3",
        "fit_s",
    )
    print("  ".join(f"{c:>9}" for c in cols))
    results = []
    start = time.perf_counter()
    for seed in range(args.seeds):
        r = calibrate_once(truth, board, seed, args.views)
        results.append(r)
        print("  ".join(f"{r[c]:>9.4g}" if isinstance(r[c], float) else f"{r[c]:>9}" for c in cols))
    calib_s = time.perf_counter() - start
    worst = {c: max(abs(r[c]) for r in results) for c in cols[4:13]}
    goals = [
        ("fx, fy, cx, cy (%)", max(worst[c] for c in ("fx_pct", "fy_pct", "cx_pct", "cy_pct")), 0.5),
        ("distortion effect (px)", worst["dist_px"], 0.3),
        ("mount height (cm)", worst["height_cm"], 1.0),
        ("pitch (deg)", worst["pitch_deg"], 0.2),
    ]
    print(f"\nworst over {args.seeds} seed(s) (rendering, detection and fitting took {calib_s:.1f} s):")
    for name, value, goal in goals:
        print(f"  {name:<24} {value:8.4f}   goal <= {goal:g}   {'ok' if value <= goal else 'MISSED'}")
    start = time.perf_counter()
    med = ranging_errors(
        truth,
        {"true camera file": truth, "calibrated (seed 0)": results[0]["camera"]},
        args.ward_images,
        seed=7,
    )
    print(
        f"\nranging, ward through the true camera, {args.ward_images} images, {med.pop('boxes')} truth boxes "
        f"per file ({time.perf_counter() - start:.1f} s):"
    )
    for name, value in med.items():
        print(f"  median |range error| with the {name:<22} {value:.3f} %")
    gap = med["calibrated (seed 0)"] - med["true camera file"]
    print(
        f"  calibrated minus true: {gap:+.3f} percentage points   goal <= 0.2   "
        f"{'ok' if gap <= 0.2 else 'MISSED'}"
    )


if __name__ == "__main__":
    main()
