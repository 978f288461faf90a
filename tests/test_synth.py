"""Synthetic datasets: formats that agree, byte-identical reruns, poses.csv, calibration captures, the CLI."""

from __future__ import annotations

import csv
import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from workbench.app.cli import main
from workbench.core.camera import Camera, load_camera, reference_focal_length, save_camera
from workbench.core.config import ConfigError
from workbench.core.errors import InputError
from workbench.core.site import load_site, save_site, site_from_mapping
from workbench.datasets.io import load_dataset
from workbench.datasets.synth import Profile, SynthSettings, get_profile, render_calibration, render_dataset
from workbench.datasets.synth.textures import landmark_textures

W, H = 160, 120


@pytest.fixture(scope="module")
def site():
    """A 200 in x 160 in room (file units inches) with three landmarks, one on a wall."""
    return site_from_mapping(
        {
            "name": "mini",
            "units": "in",
            "floor": {"width": 200, "depth": 160, "wall_height": 100},
            "landmarks": [
                {
                    "class": "sign",
                    "x": 100,
                    "y": 159,
                    "z": 55,
                    "width": 14,
                    "depth": 1,
                    "height": 10,
                    "mount": "wall",
                },
                {"class": "shelf", "x": 20, "y": 80, "width": 30, "depth": 12, "height": 40, "yaw": -90},
                {"class": "fridge", "x": 170, "y": 30, "width": 20, "depth": 20, "height": 34, "yaw": 30},
            ],
        }
    )


@pytest.fixture(scope="module")
def camera():
    return Camera("mini-cam", W, H, 150.0, 150.0, 79.5, 59.5, (-0.03, 0.004, 0.0, 0.0, 0.0), 1.0)


@pytest.fixture(scope="module")
def rendered(site, camera, tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "ds"
    return render_dataset(
        site,
        camera,
        out,
        SynthSettings(n_images=8, seed=7, profile="robot", progress=False),
    )


def _boxes(ds):
    return {
        Path(im.path).stem: sorted((o.class_name, *o.box.to_array().tolist()) for o in im.objects)
        for im in ds
    }


def test_dataset_has_images_labels_and_ground_truth(rendered, site):
    r = rendered
    assert r.n_images == 8 and len(list((r.out / "images").glob("*.jpg"))) == 8
    assert r.n_objects == sum(len(im.objects) for im in r.dataset) > 0
    assert set(r.dataset_paths) == {"voc", "yolo", "coco"}
    assert (r.out / "yolo" / "data.yaml").is_file()
    assert load_site(r.out / "site.yaml").classes == site.classes
    assert load_camera(r.out / "camera.yaml").fx == 150.0
    manifest = json.loads((r.out / "manifest.json").read_text())
    assert manifest["seed"] == 7 and manifest["profile"] == "robot" and manifest["n_images"] == 8
    assert sum(manifest["splits"].values()) == 8 and manifest["splits"]["val"] == 2
    for im in r.dataset:
        for o in im.objects:
            a = o.attributes
            # below min_visible only a big landmark cut by the image border is labelled (truncated)
            big_cut = o.truncated and min(o.box.width, o.box.height) >= 24 and a["occlusion"] <= 0.7
            assert (a["visible_fraction"] >= 0.3 or big_cut) and a["visible_fraction"] <= 1
            assert a["range_face"] <= a["range_center"]
            assert a["real_height"] == pytest.approx(site.landmark(o.class_name).height)
            assert o.truncated == (
                a["amodal_box"][0] < 0
                or a["amodal_box"][2] > W
                or a["amodal_box"][1] < 0
                or a["amodal_box"][3] > H
            )
            assert 0 <= o.box.x1 < o.box.x2 <= W and 0 <= o.box.y1 < o.box.y2 <= H


def test_the_three_formats_agree(rendered):
    r = rendered
    ref = _boxes(r.dataset)
    voc = load_dataset(r.dataset_paths["voc"])
    yolo = load_dataset(r.dataset_paths["yolo"] / "data.yaml")
    coco = load_dataset(r.dataset_paths["coco"])
    assert _boxes(voc) == ref  # integer pixel boxes survive VOC exactly
    for ds in (yolo, coco):
        assert ds.classes == r.dataset.classes
        got = _boxes(ds)
        assert got.keys() == ref.keys()
        for stem, objs in ref.items():
            assert [o[0] for o in got[stem]] == [o[0] for o in objs]
            assert np.allclose([o[1:] for o in got[stem]], [o[1:] for o in objs], atol=1e-6 * W)
    splits = {Path(im.path).stem: im.split for im in r.dataset}
    assert {Path(im.path).stem: im.split for im in yolo} == splits
    # COCO keeps the scalar ground truth
    obj = next(o for im in coco for o in im.objects)
    assert {"visible_fraction", "range_center", "range_face", "bearing", "real_height"} <= set(obj.attributes)


def test_poses_csv_in_site_units_matches_ground_truth(rendered, site):
    rows = list(csv.DictReader((rendered.poses_csv).open()))
    truth = [json.loads(line) for line in (rendered.out / "groundtruth.jsonl").read_text().splitlines()]
    assert (
        [r["image"] for r in rows]
        == [t["image"] for t in truth]
        == [Path(im.path).name for im in rendered.dataset]
    )
    for row, t in zip(rows, truth):
        assert float(row["x"]) * 0.0254 == pytest.approx(t["pose"]["x"], abs=1e-6)
        assert float(row["y"]) * 0.0254 == pytest.approx(t["pose"]["y"], abs=1e-6)
        assert math.radians(float(row["heading_deg"])) == pytest.approx(t["pose"]["theta"], abs=1e-6)
        assert row["split"] in ("train", "val")
        p = np.array([[t["pose"]["x"], t["pose"]["y"]]])
        assert site.is_free(p, 0.25).all()
        for lm in t["landmarks"]:  # range to the centre recomputed from the pose
            L = site.landmark(lm["class"])
            d = np.linalg.norm(L.center - [t["pose"]["x"], t["pose"]["y"], t["camera_height"]])
            assert lm["range_center"] == pytest.approx(d, abs=1e-5)


def test_same_seed_gives_byte_identical_files(site, camera, tmp_path, rendered):
    again = render_dataset(
        site,
        camera,
        tmp_path / "again",
        SynthSettings(n_images=8, seed=7, profile="robot", progress=False),
    )
    files = sorted(p.relative_to(rendered.out) for p in rendered.out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again.out) for p in again.out.rglob("*") if p.is_file())
    for rel in files:  # VOC's <path> names the output folder itself
        a = (rendered.out / rel).read_bytes().replace(str(rendered.out).encode(), b"OUT")
        assert a == (again.out / rel).read_bytes().replace(str(again.out).encode(), b"OUT"), rel
    other = render_dataset(
        site,
        camera,
        tmp_path / "other",
        SynthSettings(n_images=2, seed=8, profile="robot", formats=(), progress=False),
    )
    first = sorted((rendered.out / "images").glob("*.jpg"))[0].read_bytes()
    assert sorted((other.out / "images").glob("*.jpg"))[0].read_bytes() != first


def test_path_mode_is_a_continuous_walk_with_a_contiguous_val_split(site, camera, tmp_path):
    r = render_dataset(
        site,
        camera,
        tmp_path / "path",
        SynthSettings(
            n_images=10,
            seed=1,
            mode="path",
            profile="robot",
            formats=("yolo",),
            fps=10,
            speed=0.5,
            progress=False,
        ),
    )
    rows = list(csv.DictReader(r.poses_csv.open()))
    xy = np.array([[float(q["x"]), float(q["y"])] for q in rows]) * 0.0254
    assert np.all(np.hypot(*np.diff(xy, axis=0).T) <= 0.05 + 1e-6)
    assert [q["split"] for q in rows] == ["train"] * 8 + ["val"] * 2
    assert [int(q["frame"]) for q in rows] == list(range(10))
    people = [json.loads(line)["people"] for line in (r.out / "groundtruth.jsonl").read_text().splitlines()]
    for a, b in itertools.pairwise(people):  # people walk at most 1.3 m/s
        assert len(a) == len(b)
        for p, q in zip(a, b):
            assert math.hypot(p[0] - q[0], p[1] - q[1]) <= 1.3 * 0.1 + 1e-3


def test_calibration_heights_follow_the_pinhole_model(site, tmp_path):
    cam = Camera("pin", W, H, 150.0, 150.0, 79.5, 59.5, (0.0,) * 5, 1.0)
    r = render_calibration(
        site,
        cam,
        tmp_path / "cal",
        SynthSettings(distances_in=[50, 70, 90], progress=False),
    )
    assert r.n_images > 0 and r.n_images == r.n_objects
    by_class: dict[str, list] = {}
    for im in r.dataset:
        (o,) = im.objects  # only the target is annotated in a calibration capture
        a = o.attributes
        assert a["distance"] * 39.37007874 == pytest.approx(round(a["distance"] * 39.37007874), abs=1e-6)
        height = site.landmark(o.class_name).height
        assert o.box.height == pytest.approx(cam.fy * height / a["distance_face"], abs=1.0)
        assert not o.truncated and a["calibration_face"] in ("front", "back", "left", "right")
        by_class.setdefault(o.class_name, []).append((o.box.height, a["distance_face"], height))
    for caps in by_class.values():
        h, d, real = zip(*caps)
        assert reference_focal_length(h, d, real[0]) == pytest.approx(cam.fy, rel=0.03)
    rows = list(csv.DictReader(r.calibration_csv.open()))
    assert len(rows) == r.n_images and {q["unit"] for q in rows} == {"in"}
    coco = load_dataset(r.dataset_paths["coco"])
    assert all("distance" in o.attributes for im in coco for o in im.objects)
    manifest = json.loads(r.manifest.read_text())
    assert len(manifest["skipped"]) + r.n_images == 3 * 3


def test_landmark_textures_depend_on_class_and_site_seed_only():
    a = landmark_textures("fridge", 0.6, 0.6, 1.8, 0)
    assert all(np.array_equal(a[k], v) for k, v in landmark_textures("fridge", 0.6, 0.6, 1.8, 0).items())
    assert not np.array_equal(a["front"], landmark_textures("fridge", 0.6, 0.6, 1.8, 1)["front"])
    assert not np.array_equal(a["front"], landmark_textures("cabinet", 0.6, 0.6, 1.8, 0)["front"])
    assert not np.array_equal(a["front"], a["back"])


def test_profiles_validate_and_suggest():
    assert get_profile("cheap").jpeg_quality[1] < get_profile("robot").jpeg_quality[0]
    with pytest.raises(ConfigError, match="Did you mean 'robot'"):
        get_profile("robt")
    with pytest.raises(ConfigError, match="gain must be a"):
        Profile("x", gain=(1.2, 0.8))


def test_render_dataset_refuses_bad_arguments(site, camera, tmp_path):
    with pytest.raises(ConfigError, match="n_images must be a positive integer"):
        render_dataset(site, camera, tmp_path / "a", SynthSettings(n_images=0, seed=0))
    with pytest.raises(ConfigError, match="mode must be one of"):
        render_dataset(site, camera, tmp_path / "a", SynthSettings(n_images=1, seed=0, mode="walk"))
    with pytest.raises(ConfigError, match="formats must be one of"):
        render_dataset(site, camera, tmp_path / "a", SynthSettings(n_images=1, seed=0, formats=("pascal",)))
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x.txt").write_text("x")
    with pytest.raises(InputError, match="output folder is not empty"):
        render_dataset(site, camera, tmp_path / "full", SynthSettings(n_images=1, seed=0))
    (tmp_path / "full" / "poses.csv").write_text("an earlier render's")
    with pytest.raises(ConfigError, match=r"min_visible must lie in \[0, 1\]\. Got 2 instead"):
        render_dataset(
            site,
            camera,
            tmp_path / "full",
            SynthSettings(n_images=1, seed=0, min_visible=2, overwrite=True),
        )
    assert (tmp_path / "full" / "poses.csv").exists()  # a refused run never clears OUT, even with overwrite


def test_cli_synth(site, camera, tmp_path, capsys):
    save_site(site, tmp_path / "site.yaml")
    save_camera(camera, tmp_path / "cam.yaml")
    out = tmp_path / "out"
    args = [
        "synth",
        str(tmp_path / "site.yaml"),
        str(tmp_path / "cam.yaml"),
        str(out),
        "--images",
        "3",
        "--seed",
        "2",
        "--profile",
        "cheap",
        "--formats",
        "yolo,coco",
        "--no-progress",
    ]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "rendered 3 images" in text and "yolo:" in text and "voc:" not in text
    assert yaml.safe_load((out / "yolo" / "data.yaml").read_text())["names"]
    assert not (out / "voc").exists()
    assert main(args) == 2
    assert "output folder is not empty" in capsys.readouterr().err
    assert main(["synth", "ward", "robot-cam", str(tmp_path / "x")]) == 2
    assert "--images: is required" in capsys.readouterr().err
    assert main(["synth", "ward", "robot-cam", str(tmp_path / "y"), "--images", "1", "--formats", "pdf"]) == 2
    assert "unknown format" in capsys.readouterr().err
    cal = tmp_path / "cal"
    assert (
        main(
            [
                "synth",
                str(tmp_path / "site.yaml"),
                str(tmp_path / "cam.yaml"),
                str(cal),
                "--mode",
                "calibration",
                "--distances",
                "60:80:10",
                "--formats",
                "none",
                "--no-progress",
            ]
        )
        == 0
    )
    assert "calibration distances" in capsys.readouterr().out
    assert json.loads((cal / "manifest.json").read_text())["distances_in"] == [60.0, 70.0, 80.0]


@pytest.mark.slow
def test_overwrite_leaves_no_stale_images(tmp_path):
    from workbench.datasets.io import load_dataset
    from workbench.datasets.synth import SynthSettings, render_dataset

    out = tmp_path / "ward"
    render_dataset(
        "ward",
        "robot-cam",
        out,
        SynthSettings(n_images=4, seed=1, formats=("voc",), progress=False),
    )
    (out / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match=r"--overwrite replaces only files the workbench wrote.*notes\.txt"):
        render_dataset(
            "ward",
            "robot-cam",
            out,
            SynthSettings(n_images=2, seed=2, formats=("voc",), progress=False, overwrite=True),
        )
    assert (out / "notes.txt").read_text() == "mine" and len(list((out / "images").iterdir())) == 4
    (out / "notes.txt").unlink()
    render_dataset(
        "ward",
        "robot-cam",
        out,
        SynthSettings(n_images=2, seed=2, formats=("voc",), progress=False, overwrite=True),
    )
    assert len(list((out / "images").iterdir())) == 2
    assert len(load_dataset(out / "voc")) == 2
