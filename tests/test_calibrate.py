"""Calibration: the reference focal length, robust fits that ignore an outlier, and lwb calibrate."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.app.cli import main
from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.camera import Camera, load_camera
from workbench.core.detection import DetectedBox
from workbench.core.errors import InputError
from workbench.core.site import site_from_mapping
from workbench.localize.ranging.boxes import RangingSettings, range_boxes
from workbench.localize.ranging.calibrate import (
    calibrate,
    captures_from_dataset,
    fit_landmark,
    read_distances_csv,
)

F_TRUE = 540.0
DISTANCES = np.arange(40, 101, 5) * 0.0254  # the reference thesis: 40 to 100 inches in steps of 5


def _camera() -> Camera:
    return Camera("c", 640, 480, 500.0, 500.0, 319.5, 239.5, mount_height=1.0)


def _site():
    return site_from_mapping({"name": "t", "floor": {"width": 6, "depth": 6}, "landmarks": [
        {"class": "sign", "x": 3, "y": 5.9, "width": 0.4, "depth": 0.1, "height": 0.3},
        {"class": "shelf", "x": 1, "y": 1, "width": 0.5, "depth": 0.4, "height": 0.8}]})


def _box(h: float) -> Box:
    return Box(320 - 20, 240 - h / 2, 320 + 20, 240 + h / 2)


def test_fit_recovers_a_known_focal_length():
    h = F_TRUE * 0.3 / DISTANCES
    fit = fit_landmark(h, DISTANCES, 0.3, method="huber")
    assert fit.focal_reference == pytest.approx(F_TRUE)
    assert fit.focal_reference_std == pytest.approx(0, abs=1e-9)
    assert fit.slope == pytest.approx(F_TRUE * 0.3, rel=1e-6) and fit.intercept == pytest.approx(0, abs=1e-4)
    assert fit.focal_fit == pytest.approx(F_TRUE, rel=1e-6) and fit.residual_std == pytest.approx(0, abs=1e-4)


@pytest.mark.parametrize("method", ["huber", "ransac"])
def test_robust_fit_ignores_one_planted_outlier(method):
    rng = np.random.default_rng(0)
    h = F_TRUE * 0.3 / DISTANCES + 4.0 + rng.normal(0, 0.3, len(DISTANCES))  # a 4 px box margin
    h[5] += 40.0  # one capture with a wrong box
    fit = fit_landmark(h, DISTANCES, 0.3, method=method, residual_threshold=2.0)
    assert fit.slope == pytest.approx(F_TRUE * 0.3, rel=0.02)
    assert fit.intercept == pytest.approx(4.0, abs=0.8)
    assert not fit.inliers[5] and sum(fit.inliers) >= len(h) - 2
    assert fit.residual_std < 1.0
    # the reference works' plain mean is pulled by the outlier and the margin
    assert abs(fit.focal_reference - F_TRUE) > 10


def _dataset(tmp_path, *, with_outlier: bool = False) -> Dataset:
    site, images = _site(), []
    for i, d in enumerate(DISTANCES):
        face = d - 0.05  # distances are to the centre; the sign's front face is depth / 2 nearer
        h = F_TRUE * 0.3 / face + (40 if with_outlier and i == 3 else 0)
        obj = ObjectAnnotation("sign", _box(h), attributes={"distance": float(d)})
        images.append(ImageAnnotation(f"cap{i:02d}.jpg", 640, 480, (obj,)))
    assert site.landmark("sign").depth == pytest.approx(0.1)
    return Dataset(tmp_path, images, ("sign",))


@pytest.mark.parametrize("method", ["reference", "huber", "ransac"])
def test_calibrate_then_range_gives_the_known_distances_back(tmp_path, method):
    site, cam = _site(), _camera()
    caps = captures_from_dataset(_dataset(tmp_path), site, cam)
    calibrated, fits = calibrate(caps, cam, site, method=method)
    assert calibrated.calibration.method == method
    assert calibrated.focal_for("sign") == pytest.approx(F_TRUE, rel=1e-4)
    assert calibrated.focal_for("shelf") == cam.fy  # not captured: the intrinsic one
    assert fits[0].n == len(DISTANCES)
    s = RangingSettings(offset="geometric")
    d = DISTANCES[4]
    (r,) = range_boxes([DetectedBox("sign", _box(F_TRUE * 0.3 / (d - 0.05)))], calibrated, site, s,
                       pose_hint=(3.0, 5.9 - 2.0))
    assert r.range == pytest.approx(d, rel=1e-4)


def test_distances_csv_with_units_and_errors(tmp_path):
    site = _site()
    path = tmp_path / "d.csv"
    path.write_text("image,landmark,distance,unit\ncap00.jpg,sign,40,in\ncap01,sign,1.5,\n")
    table = read_distances_csv(path, site)
    assert table[("cap00.jpg", "sign")] == pytest.approx(40 * 0.0254) and table[("cap01", "sign")] == 1.5
    path.write_text("image,landmark,distance\ncap00.jpg,sgin,40\n")
    with pytest.raises(InputError, match=r"d\.csv: row 2: landmark: is not a landmark of site 't'\. "
                                         r"Did you mean 'sign'\?"):
        read_distances_csv(path, site)
    path.write_text("image,landmark\ncap00.jpg,sign\n")
    with pytest.raises(InputError, match=r"d\.csv: distance: missing required column 'distance'"):
        read_distances_csv(path, site)


def test_capture_without_distance_is_an_error(tmp_path):
    ds = Dataset(tmp_path, [ImageAnnotation("a.jpg", 640, 480, (ObjectAnnotation("sign", _box(50)),))],
                 ("sign",))
    with pytest.raises(InputError, match=r"no known distance for 'sign': the object has no 'distance' "
                                         r"attribute and no --distances row"):
        captures_from_dataset(ds, _site(), _camera())


def _write_voc(root, images, distance_tag: bool = True):
    import cv2

    (root / "images").mkdir(parents=True)
    (root / "annotations").mkdir()
    for im in images:
        cv2.imwrite(str(root / "images" / im.path), np.zeros((480, 640, 3), np.uint8))
        objs = "".join(
            f"<object><name>{o.class_name}</name>"
            + (f"<distance>{o.attributes['distance']}</distance>" if distance_tag else "")
            + f"<bndbox><xmin>{o.box.x1 + 1:.3f}</xmin><ymin>{o.box.y1 + 1:.3f}</ymin>"
            f"<xmax>{o.box.x2:.3f}</xmax><ymax>{o.box.y2:.3f}</ymax></bndbox></object>" for o in im.objects)
        (root / "annotations" / (im.stem + ".xml")).write_text(
            f"<annotation><filename>{im.path}</filename><size><width>640</width><height>480</height>"
            f"<depth>3</depth></size>{objs}</annotation>")


def test_lwb_calibrate_writes_the_camera_plot_and_table(tmp_path, capsys):
    import yaml

    ds = _dataset(tmp_path / "src", with_outlier=True)
    caps = tmp_path / "caps"
    _write_voc(caps, ds.images, distance_tag=False)
    rows = "".join(f"{im.path},sign,{o.attributes['distance'] / 0.0254:.6f},in\n"
                   for im in ds.images for o in im.objects)
    (tmp_path / "dist.csv").write_text("image,landmark,distance,unit\n" + rows)
    site_file, cam_file = tmp_path / "site.yaml", tmp_path / "cam.yaml"
    from workbench.core.camera import save_camera
    from workbench.core.site import save_site

    save_site(_site(), site_file)
    save_camera(_camera(), cam_file)
    out = tmp_path / "cal" / "cam_calibrated.yaml"
    code = main(["calibrate-ranging", str(caps), "--site", str(site_file), "--camera", str(cam_file),
                 "--out", str(out), "--method", "huber", "--distances", str(tmp_path / "dist.csv")])
    assert code == 0
    printed = capsys.readouterr().out
    assert "sign" in printed and "focal_reference" in printed
    data = yaml.safe_load(out.read_text())
    assert data["calibration"]["method"] == "huber"
    assert data["calibration"]["focal_px"]["sign"] == pytest.approx(F_TRUE, rel=0.01)
    assert data["calibration"]["fits"]["sign"]["n_inliers"] == len(DISTANCES) - 1
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert load_camera(out).calibration.fits["sign"]["slope"] == pytest.approx(F_TRUE * 0.3, rel=0.01)


def test_lwb_calibrate_finds_the_rendered_calibration_csv(tmp_path, capsys):
    """lwb synth --mode calibration writes OUT/calibration.csv beside OUT/voc (VOC carries no distances)."""
    from workbench.core.camera import save_camera
    from workbench.core.site import save_site

    ds = _dataset(tmp_path / "src")
    root = tmp_path / "render"
    _write_voc(root / "voc", ds.images, distance_tag=False)
    rows = "".join(f"{im.path},sign,{o.attributes['distance'] / 0.0254:.6f},in\n"
                   for im in ds.images for o in im.objects)
    (root / "calibration.csv").write_text("image,landmark,distance,unit\n" + rows)
    save_site(_site(), tmp_path / "site.yaml")
    save_camera(_camera(), tmp_path / "cam.yaml")
    out = tmp_path / "cal.yaml"
    assert main(["calibrate", str(root / "voc"), "--site", str(tmp_path / "site.yaml"), "--camera",
                 str(tmp_path / "cam.yaml"), "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert f"distances from {root / 'calibration.csv'}" in printed.out
    # the old name still works, and says the new one on stderr, in one line
    assert printed.err == "lwb calibrate is now lwb calibrate-ranging (the old name still works)\n"
    assert load_camera(out).calibration.focal_px["sign"] == pytest.approx(F_TRUE, rel=0.01)
