"""lwb localize / trilaterate end to end on synthetic detections, units in and out, errors, no torch."""

from __future__ import annotations

import csv
import json
import math
import re

import numpy as np
import pytest

from workbench.app.cli import main
from workbench.core.camera import Camera, Pose, save_camera
from workbench.core.detection import Detections
from workbench.core.errors import ConfigError, InputError
from workbench.core.site import load_site, save_site, site_from_mapping
from workbench.localize.batch import make_solvers, solver_names
from workbench.localize.io import read_detections_json, read_ranges_csv
from workbench.localize.ranging.boxes import project_box

WIDE = Camera("wide", 640, 480, 260.0, 260.0, 319.5, 239.5, mount_height=1.0)


def _tiny_site():
    return site_from_mapping({"name": "tiny", "units": "m", "floor": {"width": 6, "depth": 5}, "landmarks": [
        {"class": "fridge", "x": 5.5, "y": 4.5, "width": 0.6, "depth": 0.6, "height": 1.8},
        {"class": "shelf", "x": 0.4, "y": 4.6, "width": 0.8, "depth": 0.4, "height": 2.0},
        {"class": "cart", "x": 3.0, "y": 0.4, "width": 0.6, "depth": 0.5, "height": 1.5, "yaw": 20},
        {"class": "sign", "x": 3.0, "y": 4.98, "z": 1.8, "width": 0.4, "depth": 0.04, "height": 0.3,
         "mount": "wall"},
    ]})


def _scene(site, camera, n, seed, *, target=None):
    """Poses looking roughly at ``target`` and the projected landmark boxes (the detections JSON)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array(site.bounds[:2]) + 0.6, np.array(site.bounds[2:]) - 0.6
    target = np.array(target if target is not None else (lo + hi) / 2)
    entries, poses = [], {}
    while len(entries) < n:
        p = rng.uniform(lo, hi)
        if not site.is_free(p[None], 0.3)[0]:
            continue
        d = target - p
        pose = Pose(float(p[0]), float(p[1]), math.atan2(d[1], d[0]) + rng.uniform(-0.3, 0.3))
        dets = [{"class_name": lm.class_name, "class_id": i, "score": 0.9, "box": [b.x1, b.y1, b.x2, b.y2]}
                for i, lm in enumerate(site) if (b := project_box(lm, camera, pose)) is not None]
        name = f"img{len(entries):03d}.png"
        entries.append({"path": name, "width": camera.width, "height": camera.height, "detections": dets})
        poses[name] = pose
    return entries, poses


def _files(tmp_path, site, camera, n=12, seed=0):
    entries, poses = _scene(site, camera, n, seed)
    (tmp_path / "d.json").write_text(json.dumps(entries))
    save_site(site, tmp_path / "site.yaml")
    save_camera(camera, tmp_path / "cam.yaml")
    return poses


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_localize_from_detections_end_to_end(tmp_path, capsys):
    site = _tiny_site()
    poses = _files(tmp_path, site, WIDE)
    out = tmp_path / "out" / "poses.csv"
    code = main(["localize", "--detections", str(tmp_path / "d.json"), "--site", str(tmp_path / "site.yaml"),
                 "--camera", str(tmp_path / "cam.yaml"), "--solver", "all", "--out", str(out),
                 "--ranges-out", str(tmp_path / "ranges.csv"), "--border-margin", "0.5"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "pixel_mle" in printed and "wrote" in printed
    rows = _rows(out)
    assert list(rows[0])[:6] == ["image", "solver", "x", "y", "heading_deg", "status"]
    assert len(rows) == len(poses) * 6
    for solver, least in (("pixel_mle", 6), ("range_bearing", 6), ("ransac", 6), ("linear_ls", 2)):
        mine = [r for r in rows if r["solver"] == solver and r["status"] == "ok"]
        assert len(mine) >= least, solver
        err = [math.hypot(float(r["x"]) - poses[r["image"]].x, float(r["y"]) - poses[r["image"]].y)
               for r in mine]
        assert np.median(err) < 0.02 and max(err) < 0.1, (solver, err)
        assert all(float(r["crlb_bound"]) > 0 for r in mine)
    heads = [r for r in rows if r["solver"] == "range_bearing" and r["status"] == "ok"]
    for r in heads:
        diff = (float(r["heading_deg"]) - math.degrees(poses[r["image"]].theta) + 180) % 360 - 180
        assert abs(diff) < 1.0
    # the ranges table feeds lwb trilaterate
    assert main(["trilaterate", "--ranges", str(tmp_path / "ranges.csv"),
                 "--site", str(tmp_path / "site.yaml"), "--solver", "pixel_mle",
                 "--out", str(tmp_path / "tri.csv"), "--quiet"]) == 0
    tri = [r for r in _rows(tmp_path / "tri.csv") if r["status"] == "ok"]
    assert tri and all(math.hypot(float(r["x"]) - poses[r["image"]].x, float(r["y"]) - poses[r["image"]].y)
                       < 0.1 for r in tri)


@pytest.mark.slow
def test_inches_in_inches_out_with_the_lab_room(tmp_path, capsys):
    site = load_site("lab-room")
    entries, poses = _scene(site, WIDE, 10, seed=3)
    (tmp_path / "d.json").write_text(json.dumps(entries))
    save_camera(WIDE, tmp_path / "cam.yaml")
    out = tmp_path / "poses.csv"
    assert main(["localize", "--detections", str(tmp_path / "d.json"), "--site", "lab-room",
                 "--camera", str(tmp_path / "cam.yaml"), "--solver", "pixel_mle", "--out", str(out),
                 "--border-margin", "0.5", "--quiet"]) == 0
    ok = [r for r in _rows(out) if r["status"] == "ok"]
    assert len(ok) >= 5
    for r in ok:
        truth_in = poses[r["image"]].position / 0.0254
        assert math.hypot(float(r["x"]) - truth_in[0], float(r["y"]) - truth_in[1]) < 2.0  # inches
        assert float(r["crlb_bound"]) < 20  # inches, not metres
    truth = tmp_path / "truth.csv"
    truth.write_text("image,x,y,heading_deg\n" + "".join(
        f"{k},{p.x / 0.0254},{p.y / 0.0254},{math.degrees(p.theta)}\n" for k, p in poses.items()))
    assert main(["evaluate-poses", str(out), str(truth)]) == 0
    assert "pixel_mle" in capsys.readouterr().out
    # a ranges CSV in inches is read as inches
    (tmp_path / "r.csv").write_text("image,landmark,range,bearing,sigma\na,sofa,100,10,2\n")
    obs, skipped = read_ranges_csv(tmp_path / "r.csv", site)
    (o,) = obs["a"]
    assert o.range == pytest.approx(2.54) and o.sigma_range == pytest.approx(0.0508)
    assert o.bearing == pytest.approx(math.radians(10)) and skipped == 0


def test_localize_from_annotations_oracle(tmp_path):
    import cv2

    site = _tiny_site()
    entries, poses = _scene(site, WIDE, 4, seed=5)
    (tmp_path / "voc" / "images").mkdir(parents=True)
    (tmp_path / "voc" / "annotations").mkdir()
    for e in entries:
        cv2.imwrite(str(tmp_path / "voc" / "images" / e["path"]), np.zeros((480, 640, 3), np.uint8))
        objs = "".join(f"<object><name>{d['class_name']}</name><bndbox><xmin>{d['box'][0] + 1}</xmin>"
                       f"<ymin>{d['box'][1] + 1}</ymin><xmax>{d['box'][2]}</xmax><ymax>{d['box'][3]}</ymax>"
                       "</bndbox></object>" for d in e["detections"])
        (tmp_path / "voc" / "annotations" / e["path"].replace(".png", ".xml")).write_text(
            f"<annotation><filename>{e['path']}</filename><size><width>640</width><height>480</height>"
            f"<depth>3</depth></size>{objs}</annotation>")
    save_site(site, tmp_path / "site.yaml")
    save_camera(WIDE, tmp_path / "cam.yaml")
    assert main(["localize", "--annotations", str(tmp_path / "voc"), "--site", str(tmp_path / "site.yaml"),
                 "--camera", str(tmp_path / "cam.yaml"), "--solver", "range_bearing",
                 "--out", str(tmp_path / "p.csv"), "--border-margin", "0.5", "--quiet"]) == 0
    ok = [r for r in _rows(tmp_path / "p.csv") if r["status"] == "ok"]
    assert ok
    for r in ok:
        pose = poses[r["image"].split("/")[-1]]
        assert math.hypot(float(r["x"]) - pose.x, float(r["y"]) - pose.y) < 0.05


def test_unknown_solver_names_the_nearest():
    with pytest.raises(ConfigError, match=r"unknown solver 'pixel_mel'\. Did you mean 'pixel_mle'\?"):
        solver_names("pixel_mel")
    assert solver_names("all")[:2] == ["linear_ls", "three_circles"]
    assert solver_names("linear_ls, ransac") == ["linear_ls", "ransac"]
    with pytest.raises(ConfigError, match=r"no solver has a parameter 'los'\. Did you mean 'loss'\?"):
        make_solvers(["pixel_mle"], {"los": "huber"})


def test_cli_error_exit_code_and_message(tmp_path, capsys):
    site = _tiny_site()
    _files(tmp_path, site, WIDE, n=1)
    code = main(["localize", "--detections", str(tmp_path / "d.json"), "--site", str(tmp_path / "site.yaml"),
                 "--camera", str(tmp_path / "cam.yaml"), "--solver", "linear_lss", "--out",
                 str(tmp_path / "p.csv")])
    assert code == 2
    assert "lwb localize: error: solver: unknown solver 'linear_lss'. Did you mean 'linear_ls'" in (
        capsys.readouterr().err)
    assert not (tmp_path / "p.csv").exists()


def test_conf_goes_with_a_model_only(tmp_path, capsys):
    site = _tiny_site()
    _files(tmp_path, site, WIDE, n=1)
    code = main(["localize", "--detections", str(tmp_path / "d.json"), "--site", str(tmp_path / "site.yaml"),
                 "--camera", str(tmp_path / "cam.yaml"), "--conf", "0.3", "--out", str(tmp_path / "p.csv")])
    assert code == 2
    assert "--conf goes with --model" in capsys.readouterr().err
    assert not (tmp_path / "p.csv").exists()


def test_detections_with_a_class_not_in_the_site(tmp_path):
    site = _tiny_site()
    path = tmp_path / "d.json"
    path.write_text(json.dumps([{"path": "a.png", "width": 640, "height": 480, "detections": [
        {"class_name": "fridge", "score": 0.9, "box": [1, 2, 30, 40]},
        {"class_name": "shelff", "score": 0.8, "box": [1, 2, 30, 40]}]}]))
    with pytest.raises(InputError, match=r"d\.json: \[0\]\.detections\[1\]\.class_name: class 'shelff' "
                                         r"is not a landmark of site 'tiny'\. Did you mean 'shelf'\?"):
        read_detections_json(path, site)
    assert len(read_detections_json(path)[0].detections) == 2  # without a site: no check


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"x": 1}, r"must hold a list of images"),
        ([{"width": 640}], r"\[0\]\.image: is required"),
        ([{"path": "a", "detections": [{"class_name": "fridge", "box": [1, 2, 3]}]}],
         r"\[0\]\.detections\[0\]\.box: must be \[x1, y1, x2, y2\], four finite numbers"),
        ([{"path": "a", "detections": [{"class_name": "fridge", "box": [1, 2, 3, 4], "score": "hi"}]}],
         r"\[0\]\.detections\[0\]\.score: must be a finite number\. Got 'hi'"),
    ],
)
def test_detections_json_errors(tmp_path, data, match):
    path = tmp_path / "d.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=match):
        read_detections_json(path, _tiny_site())


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("image,landmark,rnage\na,fridge,3\n", r"r\.csv: range: missing required column 'range'\. "
                                               r"Did you mean 'rnage'"),
        ("image,range\na,3\n", r"r\.csv: landmark: missing required column 'landmark'"),
        ("image,landmark,range\na,fridgee,3\n", r"r\.csv: row 2: landmark: is not a landmark of site 'tiny'"),
        ("image,landmark,range\na,fridge,-3\n", r"r\.csv: row 2: range: must be a positive number"),
        ("image,landmark,range,bearing\na,fridge,3,left\n", r"r\.csv: row 2: bearing: must be a number"),
    ],
)
def test_ranges_csv_errors_name_file_and_column(tmp_path, text, match):
    (tmp_path / "r.csv").write_text(text)
    with pytest.raises(InputError, match=match):
        read_ranges_csv(tmp_path / "r.csv", _tiny_site())


def test_model_path_needs_images(tmp_path):
    site = _tiny_site()
    _files(tmp_path, site, WIDE, n=1)
    with pytest.raises(InputError, match=r"--model needs IMAGES"):
        main_raising(["localize", "--model", str(tmp_path / "m.onnx"), "--site", str(tmp_path / "site.yaml"),
                      "--camera", str(tmp_path / "cam.yaml"), "--out", str(tmp_path / "p.csv")])


def main_raising(argv):
    from workbench.app.cli import build_parser

    args = build_parser().parse_args(argv)
    return args.func(args)


def test_localize_from_a_model_uses_the_onnx_detector(tmp_path, monkeypatch):
    """The --model path with a stand-in for OnnxDetector (Detections named by the model's classes)."""
    import cv2

    import workbench.export

    site = _tiny_site()
    entries, poses = _scene(site, WIDE, 3, seed=0)
    (tmp_path / "imgs").mkdir()
    by_name = {}
    for e in entries:
        cv2.imwrite(str(tmp_path / "imgs" / e["path"]), np.full((480, 640, 3), len(by_name), np.uint8))
        by_name[len(by_name)] = e

    confs = []

    class FakeDetector:
        def __init__(self, path, decoding=None):
            self.classes = site.classes
            confs.append(decoding.conf)
            self.decode, self.conf_source = "nms", f"conf {decoding.conf}"

        def predict(self, image):
            assert image.shape == (480, 640, 3)
            dets = by_name[int(image[0, 0, 0])]["detections"]
            return Detections([d["box"] for d in dets], [d["score"] for d in dets],
                              [d["class_id"] for d in dets]).named(self.classes)

    monkeypatch.setattr(workbench.export, "OnnxDetector", FakeDetector, raising=False)
    save_site(site, tmp_path / "site.yaml")
    save_camera(WIDE, tmp_path / "cam.yaml")
    assert main(["localize", "--model", str(tmp_path / "m.onnx"), str(tmp_path / "imgs"),
                 "--site", str(tmp_path / "site.yaml"), "--camera", str(tmp_path / "cam.yaml"),
                 "--solver", "pixel_mle", "--out", str(tmp_path / "p.csv"), "--border-margin", "0.5",
                 "--quiet"]) == 0
    rows = _rows(tmp_path / "p.csv")
    assert [r["image"] for r in rows] == sorted(poses)
    ok = [r for r in rows if r["status"] == "ok"]
    assert ok and all(math.hypot(float(r["x"]) - poses[r["image"]].x, float(r["y"]) - poses[r["image"]].y)
                      < 0.01 for r in ok)
    assert main(["localize", "--model", str(tmp_path / "m.onnx"), str(tmp_path / "imgs"), "--conf", "0.4",
                 "--site", str(tmp_path / "site.yaml"), "--camera", str(tmp_path / "cam.yaml"),
                 "--out", str(tmp_path / "p2.csv"), "--border-margin", "0.5", "--quiet"]) == 0
    assert confs == [None, 0.4]  # the model's own thresholds, then --conf's


def test_trilaterate_keeps_images_whose_every_range_is_gated(tmp_path):
    """An image with only gated rows (lwb localize --ranges-out) gets a pose row saying so; none vanishes."""
    site = _tiny_site()
    save_site(site, tmp_path / "site.yaml")
    (tmp_path / "r.csv").write_text(
        "image,landmark,range,gated\n"
        "a,fridge,3.0,\na,shelf,3.2,\na,cart,2.9,\n"
        "b,fridge,,truncated: touches the left image border\nb,shelf,,duplicate: detection 0\n")
    out = tmp_path / "p.csv"
    assert main(["trilaterate", "--ranges", str(tmp_path / "r.csv"), "--site", str(tmp_path / "site.yaml"),
                 "--solver", "linear_ls", "--out", str(out), "--quiet"]) == 0
    rows = {r["image"]: r for r in _rows(out)}
    assert rows["a"]["status"] == "ok" and rows["a"]["n_gated"] == "0"
    assert rows["b"]["status"] == "too_few_landmarks" and rows["b"]["n_gated"] == "2"
    assert rows["b"]["message"] == ("LinearLS: 3 landmarks needed, 0 given; 2 box(es) gated "
                                    "(their reasons are in the ranges CSV)")
    obs, skipped = read_ranges_csv(tmp_path / "r.csv", site)
    assert obs["b"] == [] and skipped == 2


def test_auto_offset_is_projective_even_with_a_calibrated_camera(tmp_path):
    """As lwb demo/report range; the calibration section serves --offset geometric and reference."""
    from workbench.core.camera import Calibration

    site = _tiny_site()
    _files(tmp_path, site, WIDE, n=2)
    cal = WIDE.with_calibration(Calibration("reference", {lm.class_name: 260.0 for lm in site}, {}, "test"))
    save_camera(cal, tmp_path / "cal.yaml")
    for offset, method in (("auto", "projective"), ("geometric", "geometric"), ("reference", "reference")):
        ranges = tmp_path / f"r_{offset}.csv"
        assert main(["localize", "--detections", str(tmp_path / "d.json"), "--site",
                     str(tmp_path / "site.yaml"), "--camera", str(tmp_path / "cal.yaml"), "--offset", offset,
                     "--out", str(tmp_path / "p.csv"), "--ranges-out", str(ranges), "--border-margin", "0.5",
                     "--overwrite", "--quiet"]) == 0
        used = {r["offset_method"].split(" ")[0] for r in _rows(ranges) if not r["gated"]}
        assert used == {method}, (offset, used)


def test_poses_csv_has_gdop_and_the_95_percent_ellipse_in_site_units(tmp_path):
    from workbench.localize.solvers.uncertainty import gdop

    marks = [{"class": c, "x": x, "y": y, "width": 10, "depth": 10, "height": 30}
             for c, x, y in (("a", 20, 180), ("b", 220, 180), ("c", 120, 10))]
    site = site_from_mapping({"name": "inch", "units": "in", "floor": {"width": 240, "depth": 200},
                              "landmarks": marks})
    save_site(site, tmp_path / "site.yaml")
    p = np.array([100.0, 80.0])
    rows = "".join(f"q,{lm.class_name},{math.hypot(*(p - lm.position / 0.0254)):.6f},,{s}\n"
                   for lm, s in zip(site, (1.0, 2.0, 4.0)))
    (tmp_path / "r.csv").write_text("image,landmark,range,bearing,sigma\n" + rows)
    assert main(["trilaterate", "--ranges", str(tmp_path / "r.csv"), "--site", str(tmp_path / "site.yaml"),
                 "--solver", "pixel_mle", "--out", str(tmp_path / "p.csv"), "--quiet"]) == 0
    (row,) = _rows(tmp_path / "p.csv")
    xy = float(row["cov_xy"])
    cov = np.array([[float(row["cov_xx"]), xy], [xy, float(row["cov_yy"])]])
    ev, vec = np.linalg.eigh(cov)  # inches squared
    assert float(row["ellipse95_major"]) == pytest.approx(math.sqrt(5.991465 * ev[1]), rel=1e-6)
    assert float(row["ellipse95_minor"]) == pytest.approx(math.sqrt(5.991465 * ev[0]), rel=1e-6)
    axis = math.degrees(math.atan2(vec[1, 1], vec[0, 1]))
    turn = (float(row["ellipse95_angle_deg"]) - axis) % 180  # an axis is a line: 0 and 180 agree
    assert min(turn, 180 - turn) < 1e-6
    assert 1 < float(row["ellipse95_major"]) < 20  # inches: sigmas of 1 to 4 in
    assert float(row["gdop"]) == pytest.approx(gdop(p, site.positions(["a", "b", "c"]) / 0.0254), rel=1e-6)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--param", "loss=hubr", "--solver", "pixel_mle"],
         r"^lwb localize: error: param: PixelMLE: loss must be one of .*Did you mean 'huber'\? Got 'hubr'"),
        (["--min-range", "50", "--max-range", "20"],
         r"^lwb localize: error: max_range: --max-range must exceed --min-range \(50 in\)\. Got 20"),
        (["--min-range", "-5"], r"^lwb localize: error: min_range: --min-range must be >= 0 \(in\)\. Got -5"),
    ],
)
def test_bad_flags_are_one_line_errors_in_site_units(tmp_path, capsys, extra, match):
    site = _tiny_site()
    _files(tmp_path, site, WIDE, n=1)
    code = main(["localize", "--detections", str(tmp_path / "d.json"), "--site", "lab-room",
                 "--camera", str(tmp_path / "cam.yaml"), "--skip-unknown-classes", "--out",
                 str(tmp_path / "p.csv"), *extra])
    assert code == 2
    assert re.search(match, capsys.readouterr().err)


@pytest.mark.slow
def test_localize_never_imports_torch(tmp_path, without_torch):
    """Where torch cannot be imported: every localize module, a solve from a detections JSON, and
    --model with a real exported ONNX file (an untrained detector: the path matters, not the boxes)."""
    import cv2
    import torch

    from workbench.export.onnx_export import OnnxSettings, export_onnx
    from workbench.training.model import build_model, config_for

    site = _tiny_site()
    poses = _files(tmp_path, site, WIDE, n=2)
    torch.manual_seed(0)
    export_onnx(build_model(config_for("n", len(site.classes))).eval(), tmp_path / "m.onnx",
                OnnxSettings(imgsz=64), classes=site.classes)
    (tmp_path / "imgs").mkdir()
    for i in range(2):
        cv2.imwrite(str(tmp_path / "imgs" / f"f{i}.png"), np.full((480, 640, 3), 60 * i, np.uint8))
    d, m, imgs, s, c = (str(tmp_path / n) for n in ("d.json", "m.onnx", "imgs", "site.yaml", "cam.yaml"))
    p1, p2 = str(tmp_path / "p1.csv"), str(tmp_path / "p2.csv")
    without_torch(f"""
        import workbench.localize.ranging.boxes, workbench.localize.ranging.calibrate
        import workbench.localize.evaluate
        import workbench.localize.io, workbench.localize.batch, workbench.localize.cli
        from workbench.app.cli import main
        common = ["--site", {s!r}, "--camera", {c!r}, "--solver", "all", "--quiet"]
        assert main(["localize", "--detections", {d!r}, *common, "--out", {p1!r}]) == 0
        model = ["--model", {m!r}, {imgs!r}, "--min-score", "0"]
        assert main(["localize", *model, *common, "--out", {p2!r}]) == 0
    """)
    solved = [r for r in _rows(tmp_path / "p1.csv") if r["status"] == "ok"]
    assert {r["image"] for r in solved} == set(poses)
    rows = _rows(tmp_path / "p2.csv")
    assert sorted({r["image"] for r in rows}) == ["f0.png", "f1.png"] and len(rows) == 2 * 6


@pytest.mark.slow
def test_truncated_flag_fits_or_gates_boxes_cut_at_the_side(tmp_path):
    site, narrow = _tiny_site(), Camera("narrow", 640, 480, 420.0, 420.0, 319.5, 239.5, mount_height=1.0)
    _files(tmp_path, site, narrow, n=30, seed=3)
    common = ["--detections", str(tmp_path / "d.json"), "--site", str(tmp_path / "site.yaml"),
              "--camera", str(tmp_path / "cam.yaml")]
    gated = {}
    for mode in ("fit", "gate"):
        ranges = tmp_path / f"ranges-{mode}.csv"
        args = ["--solver", "range_bearing", "--out", str(tmp_path / f"p-{mode}.csv"), "--ranges-out",
                str(ranges), "--truncated", mode, "--border-margin", "0.5", "--quiet"]
        assert main(["localize", *common, *args]) == 0
        gated[mode] = sum("truncated" in (r.get("gate") or r.get("gated") or "") for r in _rows(ranges))
    assert gated["gate"] > gated["fit"], gated
    with pytest.raises(SystemExit):
        main(["localize", *common, "--truncated", "clip", "--out", str(tmp_path / "x.csv")])
    with pytest.raises(SystemExit):
        main(["localize", *common, "--hidden", "gate", "--out", str(tmp_path / "x.csv")])
