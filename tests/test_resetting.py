"""Sensor resetting from single boxes: the few poses one box of a known landmark allows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.core.camera import Pose, load_camera
from workbench.core.detection import DetectedBox, Detections
from workbench.core.site import load_site
from workbench.localize.ranging.projective import project_box, whole_boxes
from workbench.localize.tracking.measurement import BoxLikelihood
from workbench.localize.tracking.resetting import KEEP, single_box_candidates


@pytest.fixture(scope="module")
def clinic():
    return load_site("clinic")


@pytest.fixture(scope="module")
def camera():
    return load_camera("robot-cam")


def one_box(site, camera, pose: Pose, name: str, cut_left: float = 0.0) -> Detections:
    box = next(b for lm, b in whole_boxes(site, camera, pose) if lm.id == name)
    if cut_left:  # the image border cuts the box: only its part in view is seen
        box = type(box)(cut_left, box.y1, box.x2, box.y2) if box.x1 < cut_left else box
    return Detections.from_boxes([DetectedBox(site.landmark(name).class_name, box, 1.0, None)])


def nearest(candidates: np.ndarray, pose: Pose) -> tuple[float, float]:
    d = np.hypot(candidates[:, 0] - pose.x, candidates[:, 1] - pose.y)
    k = int(np.argmin(d))
    return float(d[k]), abs(math.degrees(math.remainder(candidates[k, 2] - pose.theta, 2 * math.pi)))


def landmark_in_view(site, camera, pose: Pose, unique: bool) -> str | None:
    counts = {c: len(site.instances(c)) for c in site.classes}
    for lm, _ in whole_boxes(site, camera, pose):
        if (counts[lm.class_name] == 1) == unique:
            return lm.id
    return None


def test_one_box_of_a_unique_landmark_gives_a_few_poses_near_the_truth(clinic, camera):
    model = BoxLikelihood(clinic, camera)
    rng = np.random.default_rng(0)
    hits = tried = 0
    while tried < 6:
        x0, y0, x1, y1 = clinic.bounds
        pose = Pose(rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-math.pi, math.pi))
        if not model.grid.is_free(np.array([[pose.x, pose.y]]))[0]:
            continue
        name = landmark_in_view(clinic, camera, pose, unique=True)
        if name is None:
            continue
        tried += 1
        frame = model.frame(one_box(clinic, camera, pose, name))
        poses, score = single_box_candidates(model, frame, camera, np.random.default_rng(1))
        assert 1 <= len(poses) <= KEEP and poses.shape[1] == 3 and np.isfinite(score).all()
        d, dh = nearest(poses, pose)
        hits += d < 0.6 and dh < 15
    assert hits >= 5  # one box: range, bearing and the width's viewing angle, up to a mirror


def test_no_boxes_no_candidates(clinic, camera):
    model = BoxLikelihood(clinic, camera)
    poses, score = single_box_candidates(model, model.frame(None), camera, np.random.default_rng(1))
    assert poses.shape == (0, 3) and score.shape == (0,)


def test_a_box_cut_by_the_image_border_seeds_through_its_edges_in_view(clinic, camera):
    """A unique landmark half out of the image, above or below or to a side: its box, cut there, still
    gives poses near the truth (the ring's range from the edge in view, the likelihood one-sided)."""
    model = BoxLikelihood(clinic, camera)
    rng = np.random.default_rng(3)
    w = camera.image_size[0]
    unique = [lm for lm in clinic.landmarks if len(clinic.instances(lm.class_name)) == 1]
    hits = tried = 0
    while tried < 5:
        lm = unique[int(rng.integers(len(unique)))]
        r, a = rng.uniform(1.5, 4.0), rng.uniform(-math.pi, math.pi)
        x, y = lm.x + r * math.cos(a), lm.y + r * math.sin(a)
        pose = Pose(x, y, a + math.pi + rng.choice([-1, 1]) * rng.uniform(0.45, 0.6))
        free = model.grid.is_free(np.array([[x, y]]))[0]
        seen = free and clinic.line_of_sight(np.array([[x, y]]), np.array([[lm.x, lm.y]]))[0, 0]
        box = project_box(lm, camera, pose) if seen else None
        if box is None or not (box.x1 <= 0.5 or box.x2 >= w - 0.5) or box.height < 20:
            continue
        tried += 1
        frame = model.frame(Detections.from_boxes([DetectedBox(lm.class_name, box, 1.0, None)]))
        assert frame.cut[0].any()
        poses, _ = single_box_candidates(model, frame, camera, np.random.default_rng(1))
        d, dh = nearest(poses, pose)
        hits += d < 0.6 and dh < 20  # a cut box says less: its centre is out of view
    assert hits >= 4
