"""Safety suite, lwb report: truth poses where no camera stands, truth rows that repeat an image, and
sites the report once broke on (unique landmarks that carry ids, a site in centimetres).

The truth is read before the model, so the truth cases run the command with a model file that is
never opened: the one error line must name the truth file, its row and the value.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from workbench.core.config import dump_yaml, parse_yaml
from workbench.core.errors import InputError

SITE = """name: lab
units: m
floor: {width: 6, depth: 5, wall_height: 2.8}
walls:
  - {points: [[0, 2.5], [6, 2.5]], thickness: 0.2, openings: [{start: 2, end: 3}]}
rooms:
  - {name: south, polygon: [[0, 0], [6, 0], [6, 2.5], [0, 2.5]]}
  - {name: north-west, polygon: [[0, 2.5], [3, 2.5], [3, 5], [0, 5]]}
landmarks:
  - {class: fridge, id: fridge-1, x: 5.5, y: 0.5, width: 0.6, depth: 0.6, height: 1.8}
  - {class: shelf, id: shelf-a, x: 1.0, y: 4.6, width: 0.8, depth: 0.4, height: 1.5, yaw: 180}
"""
HEADER = "image,x,y,heading_deg\n"
GOOD = "a.jpg,1.0,1.0,90\nb.jpg,2.5,2.5,0\nc.jpg,1.5,4.0,-90\n"  # b stands in the doorway

# case -> (rows after the good ones, needles of the error line besides the file name)
TRUTH_CASES = {
    "off-the-floor": ("d.jpg,9.5,1.0,0\n", ["row 5: x, y", "off the floor (x 0..6, y 0..5)", "'9.5', '1.0'"]),
    "below-the-floor": ("d.jpg,1.0,-1e6,0\n", ["row 5: x, y", "off the floor", "'-1e6'"]),
    "huge": ("d.jpg,1e308,1.0,0\n", ["row 5: x, y", "off the floor", "'1e308'"]),
    "outside-every-room": ("d.jpg,4.5,4.0,0\n", ["row 5: x, y", "outside every one of the 2 rooms"]),
    "inside-a-wall": ("d.jpg,1.0,2.55,0\n", ["row 5: x, y", "inside walls[0]", "'2.55'"]),
    "same-image-twice": ("a.jpg,1.2,1.0,90\n", ["row 5: image", "names the same image as row 2", "'a.jpg'"]),
    "same-stem-twice": ("frames/a.png,1.2,1.0,90\n", ["row 5: image", "as row 2", "'frames/a.png'"]),
    "nan-x": ("d.jpg,nan,1.0,0\n", ["row 5: x", "must be a finite number", "'nan'"]),
    "inf-y": ("d.jpg,1.0,inf,0\n", ["row 5: y", "must be a finite number", "'inf'"]),
    "inf-heading": ("d.jpg,1.0,1.0,-inf\n", ["row 5: heading_deg", "must be a finite number"]),
    "no-image": (",1.0,1.0,0\n", ["row 5: image", "must name an image"]),
    "a-word": ("d.jpg,one,1.0,0\n", ["row 5: x", "must be a number", "'one'"]),
}


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("case", sorted(TRUTH_CASES))
def test_report_refuses_a_truth_pose_where_no_camera_stands(case, tmp_path, guarded):
    rows, needles = TRUTH_CASES[case]
    site = _write(tmp_path / "site.yaml", SITE)
    truth = _write(tmp_path / "truth.csv", HEADER + GOOD + rows)
    model = _write(tmp_path / "m.onnx", "not read: the truth comes first\n")
    voc = tmp_path / "voc"
    voc.mkdir()
    out = tmp_path / "w" / "report"
    argv = ["report", out, "--model", model, "--annotations", voc, "--truth", truth, "--site", site,
            "--camera", "robot-cam"]
    r = guarded(argv, inputs=[site, truth, model, voc], outputs=[out])
    r.expect_error(2, str(truth), *needles)
    assert not out.exists()


def test_read_truth_poses_messages_and_the_good_rows():
    from workbench.app.analysis import read_truth_poses
    from workbench.core.site import site_from_mapping

    site = site_from_mapping(parse_yaml(SITE), file="site.yaml")

    def read(tmp: Path, text: str):
        return read_truth_poses(str(_write(tmp / "t.csv", HEADER + text)), site)

    import tempfile

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        poses = read(tmp, GOOD + "d.jpg,1.0,1.0,\n")
        assert sorted(poses) == ["a", "b", "c", "d"] and np.isnan(poses["d"].theta)
        assert poses["a"].theta == pytest.approx(np.pi / 2)
        off = (r"t\.csv: row 3: x, y: the truth pose lies off the floor \(x 0\.\.6, y 0\.\.5\) of site "
               r"'lab', where no camera stands\. Got \('-1', '2'\)")
        with pytest.raises(InputError, match=off):
            read(tmp, "a.jpg,1,1,0\nb.jpg,-1,2,0\n")
        with pytest.raises(InputError, match=r"t\.csv: row 2: x, y: the truth pose lies inside walls\[0\]"):
            read(tmp, "a.jpg,5,2.5,0\n")
        twice = (r"t\.csv: row 3: image: names the same image as row 2 \(each image has one truth pose\)\. "
                 r"Got 'x/a\.jpg' instead\.$")
        with pytest.raises(InputError, match=twice):
            read(tmp, "a.jpg,1,1,0\nx/a.jpg,1,1,0\n")


# ---- sites the report broke on: ids on one-of-a-kind landmarks, centimetres -------------------------


def _ids_site() -> dict:
    data = parse_yaml(SITE)
    del data["walls"], data["rooms"]
    data["landmarks"].append({"class": "poster", "id": "poster-main", "x": 3.0, "y": 4.95, "z": 1.0,
                              "width": 0.6, "depth": 0.05, "height": 0.8, "yaw": 180, "mount": "wall"})
    data["landmarks"][0]["y"] = 4.5
    return data


def _in_cm(data: dict) -> dict:
    """The same site written in centimetres (and without ids, as a hand-written file would be)."""
    out = parse_yaml(dump_yaml(data))
    out["units"] = "cm"
    out["floor"] = {k: v * 100 for k, v in out["floor"].items()}
    for lm in out["landmarks"]:
        lm.pop("id", None)
        for k in ("x", "y", "z", "width", "depth", "height"):
            if k in lm:
                lm[k] = lm[k] * 100
    return out


SITES = {"ids": _ids_site, "cm": lambda: _in_cm(_ids_site())}


@pytest.fixture(scope="module", params=sorted(SITES))
def rendered(request, tmp_path_factory):
    from workbench.datasets.synth import SynthSettings, render_dataset

    root = tmp_path_factory.mktemp(f"report_{request.param}")
    site = _write(root / "site.yaml", dump_yaml(SITES[request.param]()))
    result = render_dataset(
        str(site),
        "robot-cam",
        root / "data",
        SynthSettings(n_images=4, seed=3, val_fraction=0.0, formats=("voc",), progress=False),
    )
    return site, result


@pytest.mark.slow
def test_report_runs_on_sites_with_ids_and_in_centimetres(rendered, tmp_path):
    """Both raised (KeyError "no landmark 'poster'"; a site in cm was reported broken in a plot)."""
    from workbench.app.pipeline import ReportSettings, run_report
    from workbench.core.detection import Detections
    from workbench.core.site import load_site
    from workbench.datasets.io import load_dataset

    site_file, result = rendered
    classes = load_site(site_file).classes
    voc = result.dataset_paths["voc"]
    ds = load_dataset(voc, classes=list(classes))
    rng = np.random.default_rng(0)
    dets = []
    for im in ds.images:  # the truth boxes, jittered a little: a detector's view of the frames
        boxes = np.array([o.box.to_array() for o in im.objects]).reshape(-1, 4)
        boxes = boxes + rng.normal(0, 0.5, boxes.shape)
        ids = np.array([ds.class_id(o.class_name) for o in im.objects], dtype=np.int64)
        dets.append(Detections(boxes, np.full(len(ids), 0.9), ids))
    s = ReportSettings(annotations=voc, truth=result.poses_csv, site=str(site_file), camera="robot-cam",
                       out=tmp_path / "rep", progress=False, sample_maps=2)
    report = run_report(s, detections=dets, model_classes=classes)
    assert report.html.is_file() and (tmp_path / "rep" / "poses_all.csv").is_file()
    assert report.headline["mAP50"] == "1.000"
