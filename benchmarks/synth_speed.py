"""Synthetic renderer speed: images per second on one core, per camera and profile.

Run: ``OMP_NUM_THREADS=1 python benchmarks/synth_speed.py [--images 60]``. Goal: at least 20 images/s
at 640x480 (robot-cam) on one core, JPEG encoding included. ``dataset`` also writes the files
(images, VOC, YOLO, COCO, poses, ground truth) into a temporary folder.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2
import numpy as np

from workbench.core.camera import load_camera
from workbench.core.site import load_site
from workbench.datasets.synth import (
    SceneSettings,
    SynthSettings,
    build_scene,
    random_pose,
    render,
    render_dataset,
)
from workbench.datasets.synth.effects import encode_jpeg, jpeg_quality

GOAL = 20.0  # images per second at 640x480: the renderer's goal


def views_per_second(scene, n: int, encode: bool) -> float:
    warm = np.random.default_rng([1, 0])
    render(scene, random_pose(scene, warm), warm)  # first-call costs (allocation, caches) are not speed
    start = time.perf_counter()
    for i in range(n):
        rng = np.random.default_rng([0, i])
        view = render(scene, random_pose(scene, rng), rng)
        if encode:
            encode_jpeg(view.image, jpeg_quality(rng, scene.profile))
    return n / (time.perf_counter() - start)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=60)
    ap.add_argument("--look", default="default", help="the look rendered (lwb synth --look)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    rows = []
    for site_name, cam_name in (("ward", "robot-cam"), ("lab-room", "phone-cam")):
        site, cam = load_site(site_name), load_camera(cam_name)
        for profile in ("clean", "robot", "cheap"):
            t0 = time.perf_counter()
            scene = build_scene(site, cam, profile, SceneSettings(look=args.look))
            build = time.perf_counter() - t0
            render_rate = views_per_second(scene, args.images, encode=False)
            jpeg_rate = views_per_second(scene, args.images, encode=True)
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                render_dataset(
                    site,
                    cam,
                    tmp,
                    SynthSettings(
                        n_images=args.images,
                        seed=0,
                        profile=profile,
                        progress=False,
                        overwrite=True,
                    ),
                    scene=scene,
                )
                dataset_rate = args.images / (time.perf_counter() - t0)
            rows.append(
                (
                    f"{site_name}/{cam_name}",
                    f"{cam.width}x{cam.height}",
                    profile,
                    build,
                    render_rate,
                    jpeg_rate,
                    dataset_rate,
                )
            )
    head = ("site/camera", "size", "profile", "build s", "render img/s", "+jpeg img/s", "dataset img/s")
    print("  ".join(f"{h:>14}" for h in head))
    for r in rows:
        print("  ".join([f"{r[0]:>14}", f"{r[1]:>14}", f"{r[2]:>14}", *(f"{v:>14.2f}" for v in r[3:])]))
    vga = [r for r in rows if r[1] == "640x480"]
    worst = min(vga, key=lambda r: r[6])
    verdict = "met" if worst[6] >= GOAL else "NOT met"
    print(f"goal: >= {GOAL:g} images/s at 640x480 on one core, files written: {verdict} "
          f"(slowest: {worst[2]} profile, {worst[6]:.1f} images/s)")


if __name__ == "__main__":
    main()
