"""lwb autolabel: confident frames, the map's projections against the renderer's truth, detector support."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from workbench.app.autolabel.evaluate import compare
from workbench.app.autolabel.label import label_frame, match
from workbench.app.autolabel.poses import HEADING_SIGMA, NO_POSE, NOT_TRACKING, SIGMA, WalkPoses
from workbench.app.autolabel.settings import AutolabelSettings
from workbench.core.detection import Detections
from workbench.core.errors import ConfigError
from workbench.core.site import load_site

CAMERA = """name: small
units: m
image_size: [160, 120]
fx: 130.0
fy: 130.0
cx: 79.5
cy: 59.5
distortion: [-0.02, 0.005, 0.0, 0.0, 0.0]
mount_height: 1.2
pitch: 0.0
"""
COLUMNS = ["time", "x", "y", "heading_deg", "cov_xx", "cov_xy", "cov_yy", "cov_tt", "status", "frame",
           "image"]


def lwb(*argv) -> int:
    from workbench.app.cli import main

    return main([str(a) for a in argv])


def truth_trajectory(walk: Path, out: Path, *, sigma: float = 0.05, status=None, offset=(0.0, 0.0)) -> Path:
    """trajectory.csv from a rendered walk's own poses (the perfect tracker), one sigma for all."""
    rows = list(csv.DictReader((walk / "poses.csv").read_text().splitlines()))
    with open(out, "w", newline="") as fh:
        w = csv.DictWriter(fh, COLUMNS)
        w.writeheader()
        for k, r in enumerate(rows):
            w.writerow({"time": r["time"], "x": float(r["x"]) + offset[0], "y": float(r["y"]) + offset[1],
                        "heading_deg": r["heading_deg"], "cov_xx": sigma**2, "cov_xy": 0, "cov_yy": sigma**2,
                        "cov_tt": 1.0, "status": (status or {}).get(k, "tracking"), "frame": r["frame"],
                        "image": r["image"]})
    return out


@pytest.fixture(scope="module")
def walk(tmp_path_factory) -> dict[str, Path]:
    """A 12-frame clean walk through the clinic (walls between its rooms), no people nor clutter."""
    root = tmp_path_factory.mktemp("walk")
    cam = root / "small.yaml"
    cam.write_text(CAMERA)
    w = root / "W"
    assert lwb("synth", "clinic", cam, w, "--mode", "path", "--images", 12, "--profile", "clean",
               "--clutter", 0, "--distractors", 0, "--seed", 3, "--no-progress", "--formats", "yolo") == 0
    return {"W": w, "camera": cam, "images": w / "images", "truth": w / "groundtruth.jsonl"}


# ---- settings -----------------------------------------------------------------------------------


@pytest.mark.parametrize("field, value, match_", [
    ("max_sigma", 0.0, "max_sigma must be a number > 0"),
    ("max_sigma", math.nan, "max_sigma must"),
    ("max_heading_sigma", -1.0, "max_heading_sigma must"),
    ("min_visible", 1.5, r"min_visible must lie in \[0, 1\]"),
    ("iou", 0.0, r"iou must lie in \(0, 1\]"),
    ("unsupported", "keep", "unsupported must be one of"),
    ("edges", "median", "edges must be one of"),
    ("val_fraction", 1.0, "val_fraction must"),
    ("min_gap", 0, "min_gap must be an integer"),
    ("appearance_quantile", 0.9, r"appearance_quantile must lie in \[0, 0.5\]"),
    ("appearance_quantile", math.nan, "appearance_quantile must"),
    ("shift_gate", -1.0, r"shift_gate must lie in \[0, 100\]"),
    ("shift_gate", math.inf, "shift_gate must"),
])
def test_settings_refuse_values_out_of_range(field, value, match_):
    with pytest.raises(ConfigError, match=match_):
        AutolabelSettings(**{field: value})


# ---- which frames ------------------------------------------------------------------------------


def test_frames_are_left_out_by_status_and_sigmas(tmp_path):
    site = load_site("ward")
    path = tmp_path / "t.csv"
    rows = [
        (0.0, 1, 1, 0, 0.01, 0, 0.01, 1, "tracking"),
        (0.1, 1, 1, 0, 0.01, 0, 0.01, 1, "lost"),
        (0.2, 1, 1, 0, 0.25, 0, 0.01, 1, "tracking"),  # sigma 0.5 m
        (0.3, 1, 1, 0, 0.01, 0, 0.01, 400, "tracking"),  # 20 degrees
        (0.4, "", "", 0, 0.01, 0, 0.01, 1, "tracking"),
    ]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*COLUMNS[:9], "frame"])
        for k, r in enumerate(rows):
            w.writerow([*r, k * 2])  # frames 0, 2, 4, ...
    poses, s = WalkPoses(path, site), AutolabelSettings()
    got = [poses.frame_pose(i, 0.0, "", s).reason for i in range(0, 10)]
    assert got == [None, NO_POSE, f"{NOT_TRACKING} (lost)", NO_POSE, SIGMA, NO_POSE, HEADING_SIGMA, NO_POSE,
                   "the trajectory has no position or heading", NO_POSE]
    assert poses.frame_pose(4, 0.0, "", s).sigma == pytest.approx(0.5)


def test_a_tum_trajectory_meets_frames_by_time(tmp_path):
    path = tmp_path / "t.tum"
    path.write_text("0.0 1 1 1.2 0 0 0 1\n0.1 2 1 1.2 0 0 0 1\n")
    poses, s = WalkPoses(path, load_site("ward")), AutolabelSettings()
    assert poses.frame_pose(7, 0.1, "x", s).pose.x == pytest.approx(2.0)
    assert poses.frame_pose(8, 0.2, "x", s).reason == NO_POSE
    assert not poses.has_covariance


# ---- detector support ---------------------------------------------------------------------------


class _Truth:
    def __init__(self, cls, box, id_):
        from workbench.core.boxes import Box

        self.class_name, self.box, self.id = cls, Box(*box), id_
        self.visible_fraction, self.truncated = 1.0, False


def _proj(cls, box, id_="a", shift_px=math.nan):
    from workbench.app.autolabel.project import Projection

    return Projection(_Truth(cls, box, id_), 0.8, shift_px)


def test_match_pairs_only_the_same_class_above_the_iou():
    projections = [_proj("sign", (0, 0, 10, 10)), _proj("bed", (20, 0, 30, 10))]
    dets = Detections([[1, 0, 11, 10], [20, 0, 30, 10], [40, 0, 50, 10]], [0.9, 0.9, 0.9], [0, 0, 1],
                      ("sign", "sign", "bed"))
    assert match(projections, dets, dets.class_names, 0.5) == {0: 0}  # the bed detection lies elsewhere


@pytest.mark.parametrize("policy, n_labels, flagged", [("flag", 2, 1), ("drop", 1, 0), ("drop-frame", 1, 0)])
def test_an_unsupported_projection_is_flagged_or_dropped(policy, n_labels, flagged):
    projections = [_proj("sign", (0, 0, 10, 10)), _proj("bed", (20, 0, 30, 10), "b")]
    dets = Detections([[1, 0, 11, 10]], [0.6], [0], ("sign",))
    got = label_frame(projections, dets, AutolabelSettings(unsupported=policy, edges="detector"))
    assert (len(got.labels), got.unsupported, got.unexplained) == (n_labels, 1, 0)
    assert sum(lb.supported is False for lb in got.labels) == flagged
    supported = got.labels[0]
    assert supported.box.to_array().tolist() == [1, 0, 11, 10]  # the detector's edges
    assert supported.confidence == pytest.approx(1 - 0.2 * 0.4)
    if flagged:
        obj = got.labels[1].to_object()
        assert obj.difficult and obj.attributes["supported"] is False


@pytest.mark.parametrize("edges, box", [("projection", [0, 0, 10, 10]), ("detector", [2, 0, 12, 11]),
                                        ("mean", [1, 0, 11, 10.5])])
def test_edges_take_the_projection_the_detection_or_their_mean(edges, box):
    dets = Detections([[2, 0, 12, 11]], [0.6], [0], ("sign",))
    got = label_frame([_proj("sign", (0, 0, 10, 10))], dets, AutolabelSettings(edges=edges))
    lb = got.labels[0]
    assert lb.box.to_array().tolist() == box and lb.supported and lb.supported_by == "detector"
    assert lb.box_source == edges and lb.projected.to_array().tolist() == [0, 0, 10, 10]


@pytest.mark.parametrize(
    "det_box, cls, shift_px, gate, supported",
    [
        ([30, 0, 40, 10], "sign", 12.0, 3.0, True),  # 30 px off, 2.5 of the pose's pixel sigmas
        ([30, 0, 40, 10], "sign", 8.0, 3.0, False),  # 3.75 sigmas: beyond the gate
        ([30, 0, 40, 10], "sign", 12.0, 0.0, False),  # the gate off
        ([30, 0, 40, 10], "sign", math.nan, 3.0, False),  # no covariance: no gate
        ([30, 0, 40, 10], "bed", 12.0, 3.0, False),  # another class
        ([30, -3, 40, 13], "sign", 12.0, 3.0, False),  # 1.6 times the height
    ],
)
def test_a_projection_the_pose_moved_is_paired_within_its_pixel_sigmas(det_box, cls, shift_px, gate,
                                                                       supported):
    """A small landmark's projection off by the heading's error overlaps its detection by nothing; within
    ``shift_gate`` of the pose's pixel sigmas, same class and about the same height, the detection
    supports it and the label takes the detection's box (not a mean with a box known to be off)."""
    dets = Detections([det_box], [0.7], [0], (cls,))
    projection = _proj("sign", (0, 0, 10, 10), shift_px=shift_px)
    got = label_frame([projection], dets, AutolabelSettings(shift_gate=gate))
    lb = got.labels[0]
    assert bool(lb.supported) is supported and got.unsupported == (0 if supported else 1)
    assert got.unexplained == (0 if supported else 1)
    if supported:
        assert lb.box.to_array().tolist() == det_box and lb.box_source == "detector"
        assert lb.supported_by == "detector" and lb.projected.to_array().tolist() == [0, 0, 10, 10]


def test_paired_within_the_sigmas_one_to_one_nearest_first_after_the_iou_pairs():
    """Two shifted projections of one class and one free detection: the nearer takes it; a detection an
    IoU pair already holds is not offered again."""
    from workbench.app.autolabel.label import gated_match

    projections = [_proj("sign", (0, 0, 10, 10), "a", 20.0), _proj("sign", (100, 0, 110, 10), "b", 20.0),
                   _proj("sign", (200, 0, 210, 10), "c", 20.0)]
    dets = Detections([[125, 0, 135, 10], [201, 0, 211, 10]], [0.9, 0.9], [0, 0], ("sign", "sign"))
    assert gated_match(projections, dets, dets.class_names, [0, 1], [0], 3.0) == {1: 0}
    got = label_frame(projections, dets, AutolabelSettings())
    assert [lb.supported for lb in got.labels] == [False, True, True]
    assert got.labels[2].box_source == "mean" and got.labels[1].box_source == "detector"


# ---- a second look by appearance ------------------------------------------------------------------


def _walk_of_crops(n_frames, rng):
    """Frame results: instance "a" supported in ``n_frames`` frames (one texture, a little noise), then
    flagged once where it shows (the texture) and once where something hides it (another texture)."""
    from workbench.app.autolabel.appearance import crop_vector
    from workbench.app.autolabel.run import FrameResult
    from workbench.core.boxes import Box

    texture, other = rng.uniform(0, 255, (24, 24)), rng.uniform(0, 255, (24, 24))
    dets = Detections([[0, 0, 24, 24]], [0.9], [0], ("sign",))
    results = []
    for k in range(n_frames + 2):
        flag = k >= n_frames
        pixels = (other if k == n_frames + 1 else texture) + rng.normal(0, 8 if not flag else 4, (24, 24))
        grey = np.clip(pixels, 0, 255).astype(np.uint8)
        got = label_frame([_proj("sign", (0, 0, 24, 24))], Detections(class_names=()) if flag else dets,
                          AutolabelSettings())
        r = FrameResult(k, k / 10, f"f{k}", None, None, got.labels, got.unsupported)
        r.crops = [crop_vector(grey, Box(0, 0, 24, 24))]
        results.append(r)
    return results


def test_a_flagged_box_that_looks_like_its_instance_is_kept_and_one_hidden_stays_flagged():
    from workbench.app.autolabel.appearance import rescue

    results = _walk_of_crops(30, np.random.default_rng(0))
    done = rescue(results, 0.05)
    assert done["references"] == 30 and done["threshold"] is not None and done["rescued"] == 1
    seen, hidden = results[-2].labels[0], results[-1].labels[0]
    assert seen.supported and seen.supported_by == "appearance" and seen.appearance >= done["threshold"]
    assert not seen.to_object().difficult and seen.to_object().attributes["supported_by"] == "appearance"
    assert seen.confidence == pytest.approx(0.8) and results[-2].unsupported == 0
    assert hidden.supported is False and hidden.to_object().difficult and results[-1].unsupported == 1


@pytest.mark.parametrize("n_frames, quantile", [(10, 0.05), (30, 0.0)])
def test_too_few_references_or_quantile_zero_rescue_nothing(n_frames, quantile):
    from workbench.app.autolabel.appearance import rescue

    results = _walk_of_crops(n_frames, np.random.default_rng(1))
    done = rescue(results, quantile)
    assert done["threshold"] is None and done["rescued"] == 0
    assert [r.labels[0].supported for r in results[-2:]] == [False, False]


def test_a_crop_too_small_or_flat_is_not_compared():
    from workbench.app.autolabel.appearance import SIZE, crop_vector
    from workbench.core.boxes import Box

    grey = np.random.default_rng(2).integers(0, 255, (40, 40)).astype(np.uint8)
    v = crop_vector(grey, Box(2.4, 3.0, 30.6, 20.0))
    assert v.shape == (SIZE * SIZE,) and np.linalg.norm(v) == pytest.approx(1.0, abs=1e-5)
    assert abs(float(v.mean())) < 1e-6
    assert crop_vector(grey, Box(38, 0, 45, 20)) is None  # 2 px inside the image
    assert crop_vector(np.full((40, 40), 7, np.uint8), Box(0, 0, 20, 20)) is None


# ---- end to end against the renderer's truth -------------------------------------------------------


def test_truth_poses_give_the_renderers_boxes_through_the_walls(walk, tmp_path):
    traj = truth_trajectory(walk["W"], tmp_path / "trajectory.csv")
    out = tmp_path / "DS"
    assert lwb("autolabel", "clinic", walk["camera"], walk["images"], "--trajectory", traj, "--out", out,
               "--min-visible", 0.3, "--min-size", 4, "--quiet") == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["kept"] == 12 and summary["boxes"] > 0
    got = compare(out / "labels.jsonl", walk["truth"])
    # the same renderer, the same pose, nothing the map does not know: the very boxes, every one
    assert got["median_iou"] == pytest.approx(1.0)
    assert got["wrong_or_nothing"] == 0 and got["truth_missed"] == 0
    for sub in ("voc", "yolo", "coco", "preview.png", "frames.csv", "images"):
        assert (out / sub).exists()
    coco = json.loads(next((out / "coco" / "annotations").glob("*.json")).read_text())
    assert all(0 < a["score"] <= 1 for a in coco["annotations"])


def test_a_pose_off_by_a_metre_is_counted_wrong(walk, tmp_path):
    traj = truth_trajectory(walk["W"], tmp_path / "t.csv", offset=(1.0, 0.0))
    out = tmp_path / "DS"
    assert lwb("autolabel", "clinic", walk["camera"], walk["images"], "--trajectory", traj, "--out", out,
               "--quiet") == 0
    assert compare(out / "labels.jsonl", walk["truth"])["median_iou"] < 0.9


def test_left_out_frames_are_listed_with_their_reason(walk, tmp_path, capsys):
    traj = truth_trajectory(walk["W"], tmp_path / "t.csv", status={0: "initializing", 1: "lost"})
    out = tmp_path / "DS"
    assert lwb("autolabel", "clinic", walk["camera"], walk["images"], "--trajectory", traj, "--out", out,
               "--min-gap", 2) == 0
    printed = capsys.readouterr().out
    rows = list(csv.DictReader((out / "frames.csv").read_text().splitlines()))
    assert len(rows) == 12
    assert [r["reason"] for r in rows[:4]] == ["not tracking (initializing)", "not tracking (lost)", "",
                                               "within --min-gap of a kept frame"]
    assert "left out 2: not tracking" not in printed and "left out 1: not tracking (lost)" in printed
    ds_splits = json.loads((out / "summary.json").read_text())
    assert ds_splits["kept"] == 5  # frames 2, 4, 6, 8, 10


def test_truth_boxes_as_detections_support_every_projection(walk, tmp_path):
    traj = truth_trajectory(walk["W"], tmp_path / "t.csv")
    out = tmp_path / "DS"
    assert lwb("autolabel", "clinic", walk["camera"], walk["images"], "--trajectory", traj, "--out", out,
               "--detections", walk["truth"], "--min-visible", 0.3, "--min-size", 4, "--quiet") == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["boxes"] > 0 and summary["flagged_boxes"] == 0
    assert summary["boxes_by_source"] == {"mean": summary["boxes"]}
    assert summary["supported_by"] == {"detector": summary["boxes"]}
    assert summary["inputs"]["labelled_frames_without_detections"] == 0


def test_a_fake_detector_supports_and_flags(walk, tmp_path):
    """autolabel_frames with a detector that sees every truth box but one class."""
    from workbench.app.autolabel.poses import WalkPoses
    from workbench.app.autolabel.project import MapProjector
    from workbench.app.autolabel.run import autolabel_frames
    from workbench.core.camera import load_camera
    from workbench.localize.tracking.inputs import FrameSource

    site, cam = load_site("clinic"), load_camera(walk["camera"])
    truth = {json.loads(x)["image"]: json.loads(x) for x in walk["truth"].read_text().splitlines()}
    blind = sorted({lm["class"] for t in truth.values() for lm in t["landmarks"] if lm["annotated"]})[0]

    class Fake:
        def __init__(self):
            self.names = iter(sorted(truth))

        def predict(self, images):  # a list of one RGB image, as both runtimes take it
            assert len(images) == 1 and images[0].ndim == 3
            lms = [lm for lm in truth[next(self.names)]["landmarks"]
                   if lm["annotated"] and lm["class"] != blind]
            boxes = np.array([np.add(lm["box"], [1, 0, 1, 0]) for lm in lms]).reshape(-1, 4)
            return [Detections(boxes, np.full(len(lms), 0.9), np.zeros(len(lms), int),
                               tuple(lm["class"] for lm in lms))]

    s = AutolabelSettings(min_visible=0.3, min_size=4)
    traj = truth_trajectory(walk["W"], tmp_path / "t.csv")
    build = tmp_path / "b"
    results = autolabel_frames(FrameSource(str(walk["images"]), cam), WalkPoses(traj, site),
                               MapProjector(site, cam, s), Fake(), s, build, None)
    labels = [lb for r in results for lb in r.labels]
    assert labels and all(lb.supported == (lb.class_name != blind) for lb in labels)
    assert all(lb.box_source == "mean" and lb.supported_by == "detector" for lb in labels if lb.supported)
    assert (build / "images").is_dir()


# ---- fine-tuning on them -------------------------------------------------------------------------


def test_a_data_yaml_lists_the_autolabels_beside_the_synthetic_set(walk, tmp_path):
    from workbench.datasets.io import load_dataset

    traj = truth_trajectory(walk["W"], tmp_path / "t.csv")
    auto = tmp_path / "auto"
    assert lwb("autolabel", "clinic", walk["camera"], walk["images"], "--trajectory", traj, "--out", auto,
               "--quiet") == 0
    synth = walk["W"] / "yolo" / "images" / "train"  # the rendered set beside the autolabelled one
    mix = tmp_path / "mix.yaml"
    mix.write_text(f"path: {tmp_path}\ntrain: [auto/yolo/images/train, {synth}]\n"
                   f"val: auto/yolo/images/val\nnames: {list(load_site('clinic').classes)}\n")
    ds = load_dataset(mix)
    n_auto = len(list((auto / "yolo" / "images").rglob("*.jpg")))
    n_synth = len(list(synth.glob("*.jpg")))
    assert len(ds) == n_auto + n_synth
