"""What a rendered dataset records per image: poses.csv rows, groundtruth.jsonl records, the manifest.

:class:`Writer` collects them while :mod:`.write` renders, then writes every output at the end.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.camera import save_camera
from workbench.core.io_utils import atomic_write_bytes, atomic_write_json, atomic_write_text
from workbench.core.site import Site, save_site
from workbench.datasets.io import save_dataset

from .effects import encode_jpeg, jpeg_quality
from .raster import View
from .scene import Scene


def pose_row(name: str, view: View, site: Site, split: str, extra: dict[str, Any]) -> dict[str, Any]:
    u = site.scale
    p = view.pose
    return {
        "image": name,
        "x": f"{p.x / u:.6f}",
        "y": f"{p.y / u:.6f}",
        "heading_deg": f"{math.degrees(p.theta):.6f}",
        "split": split,
        "camera_height": f"{view.camera_height / u:.6f}",
        **extra,
    }


def truth_record(name: str, view: View, split: str, quality: int, look: str) -> dict[str, Any]:
    p = view.pose
    return {
        "image": name,
        "split": split,
        "look": look,
        "pose": {"x": p.x, "y": p.y, "theta": p.theta},
        "camera_height": view.camera_height,
        "jpeg_quality": quality,
        "effects": view.effects,
        "people": [
            [round(q.x, 4), round(q.y, 4), round(q.width, 3), round(q.height, 3)] for q in view.people
        ],
        "landmarks": [
            {
                "class": t.class_name,
                "id": t.id,
                "annotated": t.annotated,
                "box": None if t.box is None else [t.box.x1, t.box.y1, t.box.x2, t.box.y2],
                "visible_px": t.visible_px,
                "truncated": t.truncated,
                **t.attributes(),
            }
            for t in view.truths
        ],
        "distractors": [
            {
                "class": t.class_name,
                "index": t.index,
                "box": [t.box.x1, t.box.y1, t.box.x2, t.box.y2],
                "visible_px": t.visible_px,
                "visible_fraction": round(t.visible_fraction, 5),
                "occlusion": round(t.occlusion, 5),
                "truncated": t.truncated,
                "range_center": round(t.range_center, 6),
            }
            for t in view.distractors
        ],
    }


def write_csv(path: Path, rows: list[dict[str, Any]], columns: Sequence[str]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({c: r.get(c, "") for c in columns})
    atomic_write_text(path, buf.getvalue())


class Writer:
    """Collects images, annotations and tables while rendering, then writes the outputs."""

    def __init__(self, scene: Scene, out: Path) -> None:
        self.scene, self.out = scene, out
        self.images: list[ImageAnnotation] = []
        self.poses: list[dict[str, Any]] = []
        self.truth_lines: list[str] = []
        self.n_objects = 0
        self.n_distractor_boxes = 0
        self.looks: dict[str, Scene] = {scene.look.name: scene}

    def use(self, scene: Scene) -> None:
        """Go on with the images of another look (a randomized render); same site and camera."""
        self.scene = scene
        self.looks[scene.look.name] = scene

    def add(
        self,
        name: str,
        view: View,
        rng: np.random.Generator,
        split: str,
        objects: list,
        pose_extra: dict[str, Any] | None = None,
    ) -> None:
        q = jpeg_quality(rng, self.scene.camera_profile)
        atomic_write_bytes(self.out / "images" / name, encode_jpeg(view.image, q))
        cam = self.scene.camera
        attrs = {"jpeg_quality": q, "database": "Landmark Workbench synthetic"}
        self.images.append(
            ImageAnnotation(
                f"images/{name}", cam.width, cam.height, tuple(objects), 3, split, attributes=attrs
            )
        )
        self.poses.append(pose_row(name, view, self.scene.site, split, pose_extra or {}))
        record = truth_record(name, view, split, q, self.scene.look.name)
        self.truth_lines.append(json.dumps(record, allow_nan=False))
        self.n_objects += len(objects)
        self.n_distractor_boxes += len(view.distractors)

    def finish(
        self, formats: tuple[str, ...], image_mode: str, manifest: dict[str, Any], pose_columns: Sequence[str]
    ) -> tuple[Dataset, dict[str, Path]]:
        site, cam = self.scene.site, self.scene.camera
        ds = Dataset(
            self.out,
            tuple(self.images),
            site.classes,
            "synthetic",
            info={"generator": "lwb synth", **{k: v for k, v in manifest.items() if k != "skipped"}},
        )
        paths = {}
        if formats:
            for f in formats:
                paths[f] = save_dataset(ds, self.out / f, format=f, image_mode=image_mode)
        write_csv(self.out / "poses.csv", self.poses, pose_columns)
        atomic_write_text(self.out / "groundtruth.jsonl", "\n".join(self.truth_lines) + "\n")
        save_site(site, self.out / "site.yaml")
        save_camera(cam, self.out / "camera.yaml")
        splits: dict[str, int] = {}
        for im in self.images:
            splits[im.split or ""] = splits.get(im.split or "", 0) + 1
        scenes = list(self.looks.values())
        placed = [d for sc in scenes for d in sc.distractors]
        manifest = {
            **manifest,
            **_looks_manifest(scenes),
            "backgrounds": self.scene.backgrounds,
            "distractors": {
                "placed": len(placed),
                "per_class": dict(Counter(d.box.class_name for d in placed)),
                "boxes": self.n_distractor_boxes,
            },
            "n_images": len(self.images),
            "n_objects": self.n_objects,
            "splits": splits,
            "formats": {f: str(p.relative_to(self.out)) for f, p in paths.items()},
            "classes": list(site.classes),
            "image_size": [cam.width, cam.height],
        }
        atomic_write_json(self.out / "manifest.json", manifest)
        return ds, paths


def _looks_manifest(scenes: list[Scene]) -> dict[str, Any]:
    """One look's name and parameters; for a randomized render, every look's and their ranges."""
    if len(scenes) == 1:
        return {"look": scenes[0].look.name, "look_parameters": scenes[0].look.describe()}
    params = [sc.look.describe() for sc in scenes]
    return {"look": "randomized", "looks": params, "looks_summary": looks_summary(params)}


def looks_summary(params: list[dict[str, Any]]) -> dict[str, Any]:
    """The spread of randomized looks: min and max of every number, counts of every choice, lights."""
    out: dict[str, Any] = {"count": len(params)}
    for key, value in params[0].items():
        if key == "name":
            continue
        if key == "lights":
            kelvins = [li["kelvin"] for p in params for li in p["lights"]]
            counts = [len(p["lights"]) for p in params]
            out["lights"] = [min(counts), max(counts)]
            out["light_kelvin"] = [min(kelvins), max(kelvins)]
        elif isinstance(value, str):
            out[key] = dict(Counter(p[key] for p in params))
        elif isinstance(value, list):
            flat = [x for p in params for x in p[key]]
            out[key] = [min(flat), max(flat)]
        else:
            out[key] = [min(p[key] for p in params), max(p[key] for p in params)]
    return out
