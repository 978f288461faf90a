"""lwb localize --associate and --prior: look-alike landmarks on the command line, and what it writes."""

from __future__ import annotations

import csv
import json
import math
import re

import numpy as np
import pytest

from workbench.app.cli import main
from workbench.core.camera import Pose, load_camera
from workbench.core.errors import ConfigError
from workbench.core.site import load_site, save_site, site_from_mapping
from workbench.localize.cli.associate import COLUMNS, PRIOR_SIGMA_HEADING_DEG, parse_prior
from workbench.localize.io import POSE_COLUMNS, RANGE_COLUMNS
from workbench.localize.ranging.projective import whole_boxes

CAMERA = "robot-cam"
# in the corridor at ward-1's door, looking south through it: its sanitizer and beds, which ward-2's
# door shows too from 6 m east (the twin wards)
TWIN = (9.0, 7.8, -math.pi / 2)
# the corridor's west end looking east: eight signs and sanitizers, the periodic doors' hard case
CORRIDOR = (2.5, 7.0, 0.0)
# reception: the desk and the clock, one of a kind each
RECEPTION = (2.0, 4.0, 1.2)


def _boxes(site, camera, pose):
    """The whole boxes of the landmarks seen from ``pose`` (past the walls, signs from the front)."""
    out = []
    for lm, b in whole_boxes(site, camera, Pose(*pose)):
        out.append(
            (
                {
                    "class_name": lm.class_name,
                    "class_id": site.classes.index(lm.class_name),
                    "score": 0.9,
                    "box": [b.x1, b.y1, b.x2, b.y2],
                },
                lm.id,
            )
        )
    return out


def _detections(tmp_path, site, poses):
    """A detections JSON of ``poses`` (name: pose) and the true ids per image."""
    camera = load_camera(CAMERA)
    entries, truth = [], {}
    for name, pose in poses.items():
        found = _boxes(site, camera, pose)
        entries.append(
            {
                "path": name,
                "width": camera.width,
                "height": camera.height,
                "detections": [d for d, _ in found],
            }
        )
        truth[name] = [i for _, i in found]
    path = tmp_path / "d.json"
    path.write_text(json.dumps(entries))
    return path, truth


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _assignment(cell):
    return [pair.partition("=")[2] or None for pair in cell.split(";")] if cell else []


def _localize(tmp_path, d, *extra, site="clinic"):
    out = tmp_path / "poses.csv"
    code = main(
        [
            "localize",
            "--detections",
            str(d),
            "--site",
            site,
            "--camera",
            CAMERA,
            "--out",
            str(out),
            "--overwrite",  # a test calls it again into the same file
            "--quiet",
            *extra,
        ]
    )
    return code, out


def _wards(ids):
    """The rooms whose instances an assignment names (``ward-2`` for ``sanitizer-ward-2``)."""
    return {w for i in ids if i for w in ("ward-1", "ward-2", "ward-3", "ward-4") if w in i}


def test_associate_writes_pose_status_assignment_and_alternatives(tmp_path):
    site = load_site("clinic")
    poses = {"twin.png": TWIN, "corridor.png": CORRIDOR, "reception.png": RECEPTION}
    d, truth = _detections(tmp_path, site, poses)
    assert len(truth["corridor.png"]) >= 8 and _wards(truth["twin.png"]) == {"ward-1"}
    code, out = _localize(
        tmp_path,
        d,
        "--associate",
        "--json",
        str(tmp_path / "a.json"),
        "--ranges-out",
        str(tmp_path / "r.csv"),
    )
    assert code == 0
    rows = {r["image"]: r for r in _rows(out)}
    assert list(next(iter(rows.values()))) == list(COLUMNS)
    assert list(COLUMNS[: len(POSE_COLUMNS)]) == list(POSE_COLUMNS)  # today's columns first, unchanged
    for name in ("corridor.png", "reception.png"):
        row = rows[name]
        assert (row["solver"], row["status"]) == ("associate", "ok"), row["message"]
        assert _assignment(row["assignment"]) == truth[name]
        assert math.hypot(float(row["x"]) - poses[name][0], float(row["y"]) - poses[name][1]) < 0.05
        assert float(row["alternatives"].split(";")[0].split()[3]) == 1.0
    # the twin wards: both explanations kept, ranked, with their likelihood ratio
    twin = rows["twin.png"]
    assert twin["status"] == "ambiguous", twin["message"]
    assert 1.0 <= float(twin["likelihood_ratio"]) < 100.0
    alts = [tuple(map(float, a.split())) for a in twin["alternatives"].split(";")]
    assert sorted(round(a[0]) for a in alts[:2]) == [9, 15]
    data = json.loads((tmp_path / "a.json").read_text())
    assert data["units"] == "m" and [e["image"] for e in data["images"]] == list(poses)
    entry = data["images"][1]
    assert [a["landmark"] for a in entry["assignment"]] == truth["corridor.png"]
    assert [a["class_name"] for a in entry["assignment"]] == [
        site.landmark(i).class_name for i in truth["corridor.png"]
    ]
    assert entry["alternatives"][0]["likelihood_ratio"] == 1.0
    assert all(a["log_likelihood_ratio"] <= 0 for a in entry["alternatives"])
    twins = data["images"][0]["alternatives"][:2]
    assert sorted(tuple(_wards(a["assignment"])) for a in twins) == [("ward-1",), ("ward-2",)]
    ranges = _rows(tmp_path / "r.csv")
    assert list(ranges[0]) == [*RANGE_COLUMNS, "instance"]
    assert [r["instance"] for r in ranges if r["image"] == "corridor.png"] == truth["corridor.png"]


def test_a_prior_resolves_the_twin_wards(tmp_path):
    site = load_site("clinic")
    d, truth = _detections(tmp_path, site, {"twin.png": TWIN})
    for prior in ("9.3,7.6,-90,0.8", "9.3,7.6,-,0.8"):  # the heading unknown: the position alone picks it
        code, out = _localize(tmp_path, d, "--associate", "--prior", prior)
        assert code == 0
        (row,) = _rows(out)
        assert row["status"] == "ok", (prior, row["message"])
        assert _assignment(row["assignment"]) == truth["twin.png"]
        assert math.hypot(float(row["x"]) - TWIN[0], float(row["y"]) - TWIN[1]) < 0.05


def test_a_repeated_class_site_needs_associate(tmp_path, capsys):
    d, _ = _detections(tmp_path, load_site("clinic"), {"corridor.png": CORRIDOR})
    code, out = _localize(tmp_path, d)
    assert code == 2 and not out.exists()
    pattern = r"has \d+ landmarks of class '\w+'; lwb localize without --associate .* use --associate$"
    assert re.search(pattern, capsys.readouterr().err.strip())


def test_unique_class_sites_give_todays_answer(tmp_path):
    """On a site whose classes are unique, --associate finds the pose today's ransac solver finds."""
    site = load_site("ward")
    camera = load_camera(CAMERA)
    x0, y0, x1, y1 = site.bounds
    rng = np.random.default_rng(3)
    poses = {}
    while len(poses) < 4:
        p = rng.uniform([x0 + 0.8, y0 + 0.8], [x1 - 0.8, y1 - 0.8])
        pose = (float(p[0]), float(p[1]), float(rng.uniform(-math.pi, math.pi)))
        if site.is_free(p[None], 0.3)[0] and len(_boxes(site, camera, pose)) >= 3:
            poses[f"img{len(poses)}.png"] = pose
    d, truth = _detections(tmp_path, site, poses)
    code, plain = _localize(tmp_path, d, site="ward")
    assert code == 0
    today = {r["image"]: r for r in _rows(plain)}
    code, out = _localize(tmp_path, d, "--associate", site="ward")
    assert code == 0
    for row in _rows(out):
        old = today[row["image"]]
        assert row["status"] == old["status"] == "ok", row["message"]
        assert _assignment(row["assignment"]) == truth[row["image"]]
        assert float(row["x"]) == pytest.approx(float(old["x"]), abs=1e-3)
        assert float(row["y"]) == pytest.approx(float(old["y"]), abs=1e-3)


@pytest.mark.parametrize(
    ("text", "scale", "expected"),
    [
        ("1,2,90,0.5", 1.0, (1.0, 2.0, math.pi / 2, 0.5, math.radians(PRIOR_SIGMA_HEADING_DEG))),
        (" 1 , 2 , - , 0.5 ", 1.0, (1.0, 2.0, None, 0.5, None)),
        ("100,200,-45,10,5", 0.0254, (2.54, 5.08, -math.pi / 4, 0.254, math.radians(5))),
    ],
)
def test_parse_prior(text, scale, expected):
    got = parse_prior(text, scale)
    assert got[2] is None if expected[2] is None else got[2] == pytest.approx(expected[2])
    np.testing.assert_allclose([v for v in got if v is not None], [v for v in expected if v is not None])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("1,2", r"^--prior must be x,y,heading,sigma.*: 4 or 5 comma-separated values, not 2\. Got .1,2."),
        ("1,y,0,1", r"^--prior must be .*: its y 'y' is not a finite number\. Got '1,y,0,1' instead"),
        ("1,2,nan,1", r"its heading 'nan' is not a finite number\. Got '1,2,nan,1' instead"),
        ("1,2,0,0", r"^--prior must be .*: its sigma must be positive\. Got '1,2,0,0' instead"),
        ("1,2,0,1,-3", r"its sigma_heading must be positive\. Got '1,2,0,1,-3' instead"),
    ],
)
def test_bad_priors_are_one_line_errors(text, match):
    with pytest.raises(ConfigError, match=match):
        parse_prior(text)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--prior", "1,2"], r"^lwb localize: error: --prior must be .* Got '1,2' instead\.$"),
        (["--prior", "1,2,0,1"], r"^lwb localize: error: prior: --prior goes with --associate$"),
        (["--associate", "--solver", "ransac"], r"error: solver: --associate fits the pose itself"),
        (
            ["--associate", "--param", "gate_sigm=4"],
            r"error: param: --associate has no parameter 'gate_sigm'\. Did you mean 'gate_sigma'\?",
        ),
        (["--associate", "--param", "gate_sigma=-1"], r"error: param: --associate: .*gate_sigma"),
    ],
)
def test_bad_association_flags_are_one_line_errors(tmp_path, capsys, extra, match):
    d, _ = _detections(tmp_path, load_site("clinic"), {"corridor.png": CORRIDOR})
    if extra[0] == "--prior" and extra[1] == "1,2":
        extra = ["--associate", *extra]
    code, out = _localize(tmp_path, d, *extra)
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    assert len(err.splitlines()) == 1 and re.search(match, err), err


def _in_inches(data):
    """The clinic preset's mapping with every length in inches."""
    inch = 0.0254
    scale = lambda v: [scale(x) for x in v] if isinstance(v, list) else v / inch  # noqa: E731
    out = {**data, "name": "clinic-in", "units": "in"}
    out["floor"] = {k: scale(v) for k, v in data["floor"].items()}
    out["walls"] = [
        {
            **w,
            "points": scale(w["points"]),
            "thickness": scale(w.get("thickness", 0.12)),
            "openings": [{k: scale(v) for k, v in o.items()} for o in w.get("openings", [])],
        }
        for w in data["walls"]
    ]
    out["rooms"] = [{**r, "polygon": scale(r["polygon"])} for r in data["rooms"]]
    lengths = ("x", "y", "z", "width", "depth", "height")
    out["landmarks"] = [
        {k: scale(v) if k in lengths else v for k, v in lm.items()} for lm in data["landmarks"]
    ]
    return out


def test_an_inches_site_takes_its_prior_and_writes_in_inches(tmp_path):
    from importlib.resources import files

    from workbench.core.config import load_yaml_mapping

    inch = 0.0254
    preset = files("workbench.core.presets") / "site-clinic.yaml"
    site = site_from_mapping(_in_inches(load_yaml_mapping(str(preset))))
    save_site(site, tmp_path / "site.yaml")
    d, truth = _detections(tmp_path, site, {"twin.png": TWIN})
    prior = f"{9.3 / inch},{7.6 / inch},-90,{0.8 / inch}"
    code, out = _localize(tmp_path, d, "--associate", "--prior", prior, site=str(tmp_path / "site.yaml"))
    assert code == 0
    (row,) = _rows(out)
    assert row["status"] == "ok", row["message"]
    assert _assignment(row["assignment"]) == truth["twin.png"]
    assert float(row["x"]) == pytest.approx(TWIN[0] / inch, abs=2.0)
    assert float(row["alternatives"].split()[0]) == pytest.approx(float(row["x"]), rel=1e-5)
