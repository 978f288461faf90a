"""Real-time budget of the tracking path: milliseconds per frame of each stage.

Run: ``python benchmarks/track_realtime.py --model demo_out/model.onnx [--frames 300] [--data DIR]``.
``lwb demo`` writes the ONNX model as ``OUT/model.onnx`` (its export step); any model from
``lwb export`` does. The frames are a rendered walk through the clinic preset (``lwb synth --mode
path``, 640 x 480, robot-cam), rendered into a temporary folder unless ``--data`` names an
earlier render (it is reused as it is).

Stages, each timed per frame: decode (``cv2.imread`` of the JPEG), letterbox (BGR to RGB, resize,
pad, scale to float: the detector's preprocessing), ONNX (onnxruntime at the model's size, 320 for
the demo's), box decoding (anchors, NMS, back to image pixels), ranging (:func:`range_boxes` of the
frame's boxes, each box named by its instance, as after association) and the filter step
(:class:`MonteCarloLocalizer` with the truth odometry). The association search (:class:`Associator`)
runs inside the filter step, only while the filter searches (initializing, lost, or injecting); it is
printed apart on the frames that ran it, and the frames/s count it where it ran, as a robot pays it.
The demo's model is trained on the ward, not the clinic, so its detections on these frames mean
nothing: ranging, association and the filter take the ideal detector's boxes (:func:`whole_boxes` of
the true pose, edges jittered by 0.5 px), which also keeps their box count, and so their cost, what a
working detector would give.

Each configuration pins the process to its cores (``sched_setaffinity``), limits onnxruntime,
OpenCV and the BLAS pools (threadpoolctl) to as many threads, and prints per stage the median and
90th percentile, the sum of the medians as frames per second (and the per-frame total's median and
p90), the localization stages on the busy frames alone (``--busy`` boxes or more: many of a walk's
frames see no landmark whole), and for two cores also a two-stage pipeline (decode + detection
on one core, the localization on the other: the slower half sets the rate). Prints, never asserts:
say what else ran (the load is printed).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import subprocess
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

STAGES = ("decode", "letterbox", "onnx", "box decoding", "ranging", "filter step")
DETECTOR_STAGES = STAGES[:4]
GOALS = {1: 30.0, 2: 60.0}  # frames per second: the real-time goals


def cpu_line() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        names = (ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name"))
        model = next(names, "?")
    except (OSError, subprocess.SubprocessError):
        model = "?"
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    return f"CPU: {model}; {os.cpu_count()} logical CPUs; load average {load}"


def render(frames: int, seed: int) -> Path:
    from workbench.datasets.synth import SynthSettings, render_dataset

    out = Path(tempfile.mkdtemp(prefix="lwb-track-bench-")) / "clinic-path"
    print(f"rendering {frames} frames of a clinic path into {out} ...", flush=True)
    render_dataset(
        "clinic",
        "robot-cam",
        out,
        SynthSettings(n_images=frames, seed=seed, mode="path", formats=(), progress=True),
    )
    return out


def load_frames(data: Path, limit: int) -> tuple[list[Path], list, float]:
    """Image paths, true poses (metres, radians) and the frame rate of a rendered path."""
    import json

    from workbench.core.camera import Pose

    rows = list(csv.DictReader((data / "poses.csv").open()))[:limit]
    fps = float(json.loads((data / "manifest.json").read_text()).get("fps", 10.0))
    poses = [Pose(float(r["x"]), float(r["y"]), math.radians(float(r["heading_deg"]))) for r in rows]
    return [data / "images" / r["image"] for r in rows], poses, fps


def truth_boxes(site, camera, poses, rng) -> list[list]:
    from workbench.core.boxes import Box
    from workbench.core.detection import DetectedBox
    from workbench.localize.ranging.projective import whole_boxes

    return [[(lm, DetectedBox(lm.class_name, Box(*(b.to_array() + rng.normal(0, 0.5, 4)))))
             for lm, b in whole_boxes(site, camera, p)] for p in poses]


class Limits:
    """Pin the process to ``n`` cores and the thread pools to ``n`` threads for the ``with`` block."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __enter__(self) -> Limits:
        import cv2
        from threadpoolctl import threadpool_limits

        self.affinity = os.sched_getaffinity(0)
        os.sched_setaffinity(0, set(sorted(self.affinity)[: self.n]))
        self.cv_threads = cv2.getNumThreads()
        cv2.setNumThreads(self.n)
        self.pools = threadpool_limits(self.n)
        return self

    def __exit__(self, *exc: object) -> None:
        import cv2

        self.pools.restore_original_limits()
        cv2.setNumThreads(self.cv_threads)
        os.sched_setaffinity(0, self.affinity)


def time_frames(n_threads: int, model: Path, images, poses, boxes, fps: float, site, camera) -> dict:
    """Per stage, the milliseconds of every frame."""
    import cv2

    from workbench.core.detection import DetectedBox, Detections
    from workbench.export import OnnxDetector
    from workbench.localize.association.associator import Associator
    from workbench.localize.ranging.boxes import range_boxes
    from workbench.localize.tracking.particle_filter import MonteCarloLocalizer

    detector = OnnxDetector(model, threads=n_threads, providers=["CPUExecutionProvider"])
    # ranging names a box's landmark by its class: one class per instance, as after association
    by_id = replace(site, landmarks=tuple(replace(lm, class_name=lm.id) for lm in site.landmarks))
    mcl = MonteCarloLocalizer(site, camera)
    searched: list[float] = []  # ms of the association search, on the frames the filter ran it
    fit = Associator.fit

    def timed_fit(self, *a, **k):
        t0 = time.perf_counter()
        try:
            return fit(self, *a, **k)
        finally:
            searched.append((time.perf_counter() - t0) * 1e3)

    Associator.fit = timed_fit  # the filter's own searches, timed where they run
    ms = {s: [] for s in STAGES}
    prev = None
    for i, (path, pose, seen) in enumerate(zip(images, poses, boxes)):
        t = [time.perf_counter()]
        bgr = cv2.imread(str(path))
        t.append(time.perf_counter())
        x, infos = detector.preprocess([cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)])
        t.append(time.perf_counter())
        out = detector.run(x)
        t.append(time.perf_counter())
        detector._decode(out, infos)  # the stage alone, as predict() runs it
        t.append(time.perf_counter())
        range_boxes([DetectedBox(lm.id, d.box) for lm, d in seen], camera, by_id)
        t.append(time.perf_counter())
        dets = Detections.from_boxes(d for _, d in seen)
        mcl.step(i / fps, dets, _motion(prev, pose))
        t.append(time.perf_counter())
        prev = pose
        for s, a, b in zip(STAGES, t[:-1], t[1:]):
            ms[s].append((b - a) * 1e3)
    Associator.fit = fit
    ms["association searches"] = searched
    return ms


def _motion(prev, pose):
    from workbench.core.camera import Pose

    if prev is None:
        return None
    c, s = math.cos(prev.theta), math.sin(prev.theta)
    dx, dy = pose.x - prev.x, pose.y - prev.y
    return Pose(c * dx + s * dy, -s * dx + c * dy, math.atan2(math.sin(pose.theta - prev.theta),
                                                             math.cos(pose.theta - prev.theta)))


def report(n: int, ms: dict, warmup: int, n_boxes: list[int], busy: int) -> None:
    searches = ms.pop("association searches")
    med = {s: float(np.median(v[warmup:])) for s, v in ms.items()}
    p90 = {s: float(np.percentile(v[warmup:], 90)) for s, v in ms.items()}
    total = sum(med.values())
    per_frame = np.sum([v[warmup:] for v in ms.values()], axis=0)
    many = np.flatnonzero(np.asarray(n_boxes[warmup:]) >= busy)
    plural = "s" if n > 1 else ""
    print(f"\n{n} core{plural} ({n} thread{plural} each for onnxruntime, OpenCV, BLAS), "
          f"{len(next(iter(ms.values()))) - warmup} frames after {warmup} warm-up:")
    for s in STAGES:
        print(f"  {s:13s} median {med[s]:7.2f} ms   p90 {p90[s]:7.2f} ms")
    if searches:
        print(f"  association: {len(searches)} searches in {len(per_frame) + warmup} frames (inside the "
              f"filter step), median {np.median(searches):.2f} ms, p90 {np.percentile(searches, 90):.2f} ms")
    goal = GOALS.get(n, 0)
    print(f"  {'all':13s} median {total:7.2f} ms   -> {1e3 / total:6.1f} frames/s (goal {goal:g}); "
          f"per frame: median {np.median(per_frame):.2f} ms, p90 {np.percentile(per_frame, 90):.2f} ms")
    if many.size:
        busy_ms = {s: float(np.median(np.asarray(ms[s][warmup:])[many])) for s in STAGES[4:]}
        print(f"  frames with {busy} boxes or more ({many.size}): "
              + ", ".join(f"{s} {v:.2f} ms" for s, v in busy_ms.items()))
    if n >= 2:
        det = sum(med[s] for s in DETECTOR_STAGES)
        loc = total - det
        print(f"  two-stage pipeline (detection {det:.1f} ms | localization {loc:.1f} ms): "
              f"{1e3 / max(det, loc):6.1f} frames/s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, type=Path,
                    help="ONNX detector (lwb demo writes OUT/model.onnx; lwb export writes any)")
    ap.add_argument("--frames", type=int, default=300, help="frames of the clinic path (default 300)")
    ap.add_argument("--data", type=Path,
                    help="an earlier lwb synth --mode path render of the clinic to reuse")
    ap.add_argument("--cores", default="1,2", help="core counts to time, comma-separated (default 1,2)")
    ap.add_argument("--warmup", type=int, default=10, help="first frames not counted (default 10)")
    ap.add_argument("--busy", type=int, default=5,
                    help="also print the localization stages on frames with this many boxes or more (5)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if not args.model.is_file():
        ap.error(f"--model {args.model}: not found (lwb demo writes OUT/model.onnx)")
    from workbench.core.camera import load_camera
    from workbench.core.site import load_site

    print(cpu_line())
    site, camera = load_site("clinic"), load_camera("robot-cam")
    data = args.data or render(args.frames, args.seed)
    images, poses, fps = load_frames(data, args.frames)
    boxes = truth_boxes(site, camera, poses, np.random.default_rng(args.seed))
    print(f"{len(images)} frames of {data}, {np.mean([len(b) for b in boxes]):.1f} boxes a frame on average "
          f"(max {max(len(b) for b in boxes)}); model {args.model}")
    for n in (int(c) for c in args.cores.split(",")):
        if n > len(os.sched_getaffinity(0)):
            print(f"\n{n} cores: skipped, this process may use {len(os.sched_getaffinity(0))}")
            continue
        with Limits(n):
            ms = time_frames(n, args.model, images, poses, boxes, fps, site, camera)
        report(n, ms, min(args.warmup, len(images) - 1), [len(b) for b in boxes], args.busy)
    print(f"\n{cpu_line()} (after)")


if __name__ == "__main__":
    main()
