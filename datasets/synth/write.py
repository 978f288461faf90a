"""Render whole datasets: random views, a path, or calibration captures, written with the dataset writers.

Output folder::

    OUT/
      images/<site>-s<seed>-000000.jpg    the rendered images (the formats below link to them)
      voc/ yolo/ coco/                    the dataset in each requested format (save_dataset)
      groundtruth.jsonl                   one line per image: pose, look, effects, every landmark in
                                          view (its class and instance id; hidden ones, behind a
                                          wall too, with no box), every look-alike distractor seen
                                          (never annotated)
      poses.csv                           image, x, y, heading_deg (site units), split, camera_height, ...
                                          (path mode: frame, time in seconds, kidnapped 0/1)
      odometry.csv                        path mode: the drifting odometry per frame (see .odometry)
      calibration.csv                     calibration mode: image, landmark, distance, unit, ...
      site.yaml  camera.yaml              copies of the inputs (save_site / save_camera)
      manifest.json                       seed, mode, profile, look, counts (distractors too), skipped

VOC, YOLO and COCO label objects by class (what a detector predicts; look-alike instances share
it). Object attributes (metres and radians; COCO keeps the scalar ones, VOC and YOLO none; the
groundtruth.jsonl keeps all): see :meth:`LandmarkTruth.attributes`, plus ``distance``,
``distance_face`` and ``calibration_face`` in calibration captures.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from workbench.core.annotations import Dataset
from workbench.core.camera import Camera, load_camera
from workbench.core.config import require
from workbench.core.io_utils import check_path_component
from workbench.core.output_folders import output_folder
from workbench.core.site import Site, load_site

from ..synth_limits import MAX_IMAGES
from .look import Look, get_look, training_looks
from .odometry import ODOMETRY_COLUMNS, OdometryNoise, kidnap_frames, odometry_rows, path_with_kidnaps
from .poses import Crowd, calibration_captures, random_pose
from .profiles import get_profile
from .raster import render
from .records import Writer, write_csv
from .scene import Scene, SceneSettings, build_scene
from .settings import SynthSettings

INCH = 0.0254
_PATH_STREAM, _SPLIT_STREAM, _CROWD_STREAM = 1 << 40, (1 << 40) + 1, (1 << 40) + 2
_ODOMETRY_STREAM, _KIDNAP_STREAM = (1 << 40) + 3, (1 << 40) + 4


@dataclass(frozen=True)
class SynthResult:
    """What :func:`render_dataset` and :func:`render_calibration` wrote."""

    out: Path
    dataset_paths: dict[str, Path]  # format -> folder
    poses_csv: Path
    n_images: int
    n_objects: int
    groundtruth: Path | None = None
    manifest: Path | None = None
    calibration_csv: Path | None = None
    dataset: Dataset | None = field(default=None, repr=False)  # the annotations, rooted at ``out``
    skipped: tuple[str, ...] = ()


class _Threads:
    """OpenCV on one thread while rendering (its parallel loops are not bit-reproducible otherwise)."""

    def __enter__(self) -> None:
        import cv2

        self.prev = cv2.getNumThreads()
        cv2.setNumThreads(1)

    def __exit__(self, *exc: object) -> None:
        import cv2

        cv2.setNumThreads(self.prev)


def _as_site(site: Site | str | Path) -> Site:
    site = site if isinstance(site, Site) else load_site(site)
    # the site's and the landmarks' names become image file names: checked before anything is written
    # (load_site checks them too; a Site built in Python has not been)
    check_path_component(site.name, file=site.source, field="name")
    for i, lm in enumerate(site.landmarks):
        check_path_component(lm.class_name, file=site.source, field=f"landmarks[{i}].class")
    return site


def _as_camera(camera: Camera | str | Path) -> Camera:
    return camera if isinstance(camera, Camera) else load_camera(camera)


@contextlib.contextmanager
def _building(out: str | Path, overwrite: bool) -> Iterator[tuple[Path, Path]]:
    """``(build, out)``: render into ``build``, beside ``out``, which replaces ``out`` at the end.

    ``overwrite`` replaces only an earlier output of the workbench (every file listed in its
    manifest); a folder holding anything else is refused before a single image is rendered.
    """
    final = Path(os.path.abspath(out))
    with output_folder(final, overwrite=overwrite, command="synth") as build:
        (build / "images").mkdir()
        yield build, final


def _rebased(ds: Dataset, paths: dict[str, Path], build: Path, out: Path) -> tuple[Dataset, dict[str, Path]]:
    """What was written under ``build`` as it lies now under ``out``."""
    return replace(ds, root=out), {f: out / p.relative_to(build) for f, p in paths.items()}


def _rate(scene: Scene, distractors: float | None) -> float:
    """The distractor rate asked for (the profile's when none was given)."""
    return float(scene.profile.distractors if distractors is None else distractors)


def _splits(n: int, val_fraction: float, mode: str, seed: int) -> list[str]:
    n_val = round(n * val_fraction)
    if n > 1 and val_fraction > 0:
        n_val = min(max(n_val, 1), n - 1)
    split = ["train"] * n
    if mode == "path":  # contiguous: neighbouring frames of one walk must not straddle train and val
        for i in range(n - n_val, n):
            split[i] = "val"
    else:
        for i in np.random.default_rng([seed, _SPLIT_STREAM]).permutation(n)[:n_val]:
            split[int(i)] = "val"
    return split


def render_dataset(
    site: Site | str | Path,
    camera: Camera | str | Path,
    out: str | Path,
    settings: SynthSettings,
    *,
    scene: Scene | None = None,
) -> SynthResult:
    """Render ``settings.n_images`` views of ``site`` through ``camera`` and write them as datasets.

    The modes, the look and every other setting: :class:`.settings.SynthSettings` (its ``profile``
    None is ``"robot"`` here, in every mode); mode ``"calibration"`` is :func:`render_calibration`.
    A given ``scene`` is rendered as it is (its look, distractors and backgrounds; only the profile
    is replaced). Path mode also writes ``odometry.csv`` with ``odometry_noise`` (None:
    :class:`.odometry.OdometryNoise`'s defaults, 2 %) and teleports the robot ``kidnap`` times
    (spread over the walk) or at the ``kidnap_at`` seconds; the kidnaps' frames and times are in
    the manifest and in poses.csv's ``kidnapped`` column.
    """
    s = settings
    site, camera = _as_site(site), _as_camera(camera)
    profile = "robot" if s.profile is None else s.profile
    if s.mode == "calibration":
        return render_calibration(site, camera, out, replace(s, profile=profile), scene=scene)
    require(s.n_images is not None, "n_images", f"be a positive integer, at most {MAX_IMAGES}", s.n_images)
    n_images, seed, mode, val_fraction, formats = s.n_images, s.seed, s.mode, s.val_fraction, s.formats
    fps, speed, look, distractors = s.fps, s.speed, s.look, s.distractors
    prof = get_profile(profile)
    noise = s.odometry_noise or OdometryNoise()
    kidnaps = kidnap_frames(n_images, fps, np.random.default_rng([seed, _KIDNAP_STREAM]), count=s.kidnap,
                            times=s.kidnap_at) if mode == "path" else []
    from tqdm import tqdm

    require(scene is None or s.looks is None, "looks", "be None when a scene is given (it has its look)",
            s.looks)
    look_names = _image_looks(s, n_images)

    def scene_in(name: str | Look) -> Scene:
        return build_scene(site, camera, prof, SceneSettings(
            site_seed=s.site_seed, clutter=s.clutter, min_visible=s.min_visible, look=name,
            distractors=distractors, backgrounds=s.backgrounds))

    with _Threads():
        scene = scene or scene_in(look_names[0] if look_names else look)
        if scene.profile != prof:
            scene = scene.with_profile(prof)
        with _building(out, s.overwrite) as (build, out):  # after every check: an error leaves OUT as it was
            split = _splits(n_images, val_fraction, mode, seed)
            if mode == "path":
                path_rng = np.random.default_rng([seed, _PATH_STREAM])
                poses = path_with_kidnaps(scene, path_rng, n_images, speed / fps, kidnaps)
                crowd = Crowd(scene, np.random.default_rng([seed, _CROWD_STREAM]), prof.people_max)
            writer = Writer(scene, build)
            for i in tqdm(range(n_images), desc=f"synth {site.name}", unit="img", disable=not s.progress):
                if look_names and look_names[i] != scene.look.name:
                    scene = scene_in(look_names[i])
                    writer.use(scene)
                rng = np.random.default_rng([seed, i])
                if mode == "path":
                    pose = poses[i]
                    view = render(scene, pose, rng, people=crowd.step(1 / fps, pose.position))
                else:
                    view = render(scene, random_pose(scene, rng), rng)
                name = f"{site.name}-s{seed}-{i:06d}.jpg"
                writer.add(
                    name,
                    view,
                    rng,
                    split[i],
                    [t.to_object() for t in view.annotated],
                    _path_extra(i, fps, kidnaps) if mode == "path" else {},
                )
            manifest = {
                "seed": seed,
                "site_seed": s.site_seed,
                "mode": mode,
                "profile": prof.name,
                "site": site.name,
                "camera": camera.name,
                "val_fraction": val_fraction,
                "min_visible": scene.min_visible,
                "clutter": len(scene.clutter),
                "distractor_rate": _rate(scene, distractors),
                **(_path_manifest(fps, speed, noise, kidnaps) if mode == "path" else {}),
            }
            cols = (
                "image",
                "x",
                "y",
                "heading_deg",
                "split",
                "camera_height",
                *(("frame", "time", "kidnapped") if mode == "path" else ()),
            )
            ds, paths = writer.finish(formats, s.image_mode, manifest, cols)
            if mode == "path":
                odo_rng = np.random.default_rng([seed, _ODOMETRY_STREAM])
                rows = odometry_rows(poses, fps, kidnaps, noise, odo_rng, site.scale)
                write_csv(build / "odometry.csv", rows, ODOMETRY_COLUMNS)
        ds, paths = _rebased(ds, paths, build, out)
    return SynthResult(
        out,
        paths,
        out / "poses.csv",
        n_images,
        writer.n_objects,
        out / "groundtruth.jsonl",
        out / "manifest.json",
        None,
        ds,
    )


def _image_looks(s: SynthSettings, n_images: int) -> list[str]:
    """Each image's randomized look (``s.looks``), in blocks: image ``i`` of ``n`` in look ``i * K // n``.

    Blocks keep one scene built at a time; the split is drawn per image, so every look is in both.
    Empty without ``s.looks``.
    """
    if s.looks is None:
        return []
    if isinstance(s.looks, tuple):
        names = [get_look(n).name for n in s.looks]  # checked (and made canonical) before any work
    else:
        names = training_looks(n_images if s.looks == "random" else min(int(s.looks), n_images), s.seed)
    k = min(len(names), n_images)
    return [names[i * k // n_images] for i in range(n_images)]


def _path_extra(i: int, fps: float, kidnaps: list[int]) -> dict:
    return {"frame": i, "time": f"{i / fps:.6f}", "kidnapped": int(i in kidnaps)}


def _path_manifest(fps: float, speed: float, noise: OdometryNoise, kidnaps: list[int]) -> dict:
    return {
        "fps": fps,
        "speed_m_s": speed,
        "odometry_noise": asdict(noise),
        "kidnaps": [{"frame": k, "time": round(k / fps, 6)} for k in kidnaps],
    }


def render_calibration(
    site: Site | str | Path,
    camera: Camera | str | Path,
    out: str | Path,
    settings: SynthSettings | None = None,
    *,
    scene: Scene | None = None,
) -> SynthResult:
    """Calibration captures: each landmark faced squarely from each distance (inches, as in the thesis).

    ``distance`` (object attribute, metres, and calibration.csv in inches) is the horizontal
    distance from the camera to the landmark's *centre*, what ``lwb calibrate-ranging`` expects by default
    (``--distance-to center``); ``distance_face`` is to the face seen. The face is the front, else
    the back, else a side, whichever has most distances on free floor. ``height='center'`` puts the
    camera at the landmark's centre height with no pitch (so ``h = fy * H / distance_face``);
    ``'mount'`` at the camera file's height and pitch. Only the target is annotated (every object of
    a calibration set must carry its distance); captures where it is cut by the border, hidden or
    out of the floor are skipped and listed in the manifest. People are never rendered;
    ``look``, ``distractors`` and ``backgrounds`` are as in :func:`render_dataset` (the clean profile
    places no distractors unless asked). ``settings`` (default ``SynthSettings()``): the distances
    (``distances_in``), ``height``, ``seed`` and the look; its ``profile`` None is ``"clean"`` here;
    ``n_images``, ``mode``, ``val_fraction``, ``min_visible`` and the path settings are not used.
    """
    s = settings or SynthSettings()
    site, camera = _as_site(site), _as_camera(camera)
    # images and calibration.csv rows are named by class: look-alike instances would share names
    site.require_unique_classes(
        "the calibration mode", "render calibration captures on a site with one landmark per class"
    )
    dist_in = list(s.distances_in)
    seed, height, formats, progress = s.seed, s.height, s.formats, s.progress
    profile = "clean" if s.profile is None else s.profile
    prof = get_profile(profile).without_people()
    from tqdm import tqdm

    with _Threads():
        scene = scene or build_scene(
            site,
            camera,
            prof,
            SceneSettings(
                site_seed=s.site_seed,
                clutter=s.clutter,
                look=s.look,
                distractors=s.distractors,
                backgrounds=s.backgrounds,
            ),
        )
        scene = scene.with_profile(prof)
        with _building(out, s.overwrite) as (build, out):  # after every check: an error leaves OUT as it was
            captures, skipped = calibration_captures(scene, [d * INCH for d in dist_in], height=height)
            writer = Writer(scene, build)
            rows = []
            for k, cap in enumerate(
                tqdm(captures, desc=f"calibrate {site.name}", unit="img", disable=not progress)
            ):
                rng = np.random.default_rng([seed, k])
                view = render(scene, cap.pose, rng, people=(), camera=cap.camera)
                truth = next((t for t in view.truths if t.index == cap.index), None)
                d_in = cap.distance / INCH
                label = f"{cap.class_name} at {d_in:g} in"
                if truth is None or not truth.annotated or truth.truncated or truth.occluded:
                    why = (
                        "not in view"
                        if truth is None
                        else "truncated by the image border"
                        if truth.truncated
                        else "hidden by another object"
                        if truth.occluded
                        else "too small or hidden"
                    )
                    skipped.append(f"{label}: {why}")
                    continue
                obj = truth.to_object(
                    {
                        "distance": round(cap.distance, 9),
                        "distance_face": round(cap.distance_face, 9),
                        "calibration_face": cap.face,
                    }
                )
                name = f"{site.name}-calib-{cap.class_name}-{f'{d_in:g}'.replace('.', 'p')}in.jpg"
                writer.add(name, view, rng, "train", [obj], {"landmark": cap.class_name})
                rows.append(
                    {
                        "image": name,
                        "landmark": cap.class_name,
                        "distance": f"{d_in:g}",
                        "unit": "in",
                        "distance_face_m": f"{cap.distance_face:.6f}",
                        "face": cap.face,
                        "box_height": f"{truth.box.height:g}",
                        "pinhole_height": f"{cap.camera.fy * truth.real_height / cap.distance_face:.4f}",
                    }
                )
            manifest = {
                "seed": seed,
                "site_seed": s.site_seed,
                "mode": "calibration",
                "profile": prof.name,
                "site": site.name,
                "camera": camera.name,
                "height": height,
                "distances_in": dist_in,
                "distractor_rate": _rate(scene, s.distractors),
                "skipped": skipped,
            }
            ds, paths = writer.finish(
                formats,
                s.image_mode,
                manifest,
                ("image", "x", "y", "heading_deg", "split", "camera_height", "landmark"),
            )
            write_csv(
                build / "calibration.csv",
                rows,
                (
                    "image",
                    "landmark",
                    "distance",
                    "unit",
                    "distance_face_m",
                    "face",
                    "box_height",
                    "pinhole_height",
                ),
            )
        ds, paths = _rebased(ds, paths, build, out)
    return SynthResult(
        out,
        paths,
        out / "poses.csv",
        len(ds),
        writer.n_objects,
        out / "groundtruth.jsonl",
        out / "manifest.json",
        out / "calibration.csv",
        ds,
        tuple(skipped),
    )
