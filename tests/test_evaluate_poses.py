"""Pose evaluation: numbers checked exactly on a tiny table, the MAPE, lwb evaluate-poses outputs, errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from workbench.app.cli import main
from workbench.core.errors import InputError
from workbench.core.site import site_from_mapping
from workbench.localize.evaluate import evaluate_poses, wrap_degrees

TRUTH = "image,x,y,heading_deg\na,0,0,10\nb,10,0,170\nc,0,10,0\nd,5,5,\n"
# errors for s1: a 3-4-5 (5), b 1 (1), c failed, d 2 (2, no truth heading); s2: a 0, b failed but finite
EST = (
    "image,solver,x,y,heading_deg,status\n"
    "a,s1,3,4,20,ok\n"
    "b,s1,10,1,-170,ok\n"
    "c,s1,,,,too_few_landmarks\n"
    "d,s1,5,7,90,ok\n"
    "a,s2,0,0,,ok\n"
    "b,s2,13,4,,degenerate\n"
    "zz,s2,1,1,,ok\n"
)


@pytest.fixture
def tables(tmp_path):
    (tmp_path / "truth.csv").write_text(TRUTH)
    (tmp_path / "est.csv").write_text(EST)
    return tmp_path


def test_metrics_exact_on_a_tiny_table(tables):
    ev = evaluate_poses(tables / "est.csv", tables / "truth.csv")
    s1, s2 = ev.metrics
    assert s1["solver"] == "s1" and s1["n_images"] == 4 and s1["n_estimates"] == 4 and s1["n_ok"] == 3
    assert s1["success_rate"] == pytest.approx(0.75)
    assert s1["mean"] == pytest.approx(8 / 3) and s1["median"] == pytest.approx(2.0)
    assert s1["p90"] == pytest.approx(2 + 0.8 * 3)  # numpy's linear percentile of [1, 2, 5]
    assert s1["max"] == pytest.approx(5.0) and s1["rmse"] == pytest.approx(math.sqrt(30 / 3))
    # headings: a 10 deg, b wraps to 20 deg, d has no truth heading
    assert s1["heading_n"] == 2 and s1["heading_mean_deg"] == pytest.approx(15.0)
    assert s1["heading_max_deg"] == pytest.approx(20.0)
    assert s1["mean_euclidean_all"] == pytest.approx(8 / 3)
    assert s2["n_ok"] == 1 and s2["success_rate"] == pytest.approx(0.25) and s2["mean"] == 0.0
    # the reference works' figure counts every finite estimate, failed status or not
    assert s2["mean_euclidean_all"] == pytest.approx((0 + 5) / 2)
    assert s2["heading_n"] == 0 and math.isnan(s2["heading_mean_deg"])
    assert ev.unmatched == ["zz"]


def test_wrap_degrees():
    assert wrap_degrees(-170 - 170) == pytest.approx(20.0)
    assert wrap_degrees(190) == pytest.approx(-170.0) and wrap_degrees(-180) == pytest.approx(-180.0)


def test_range_mape_from_true_ranges_or_from_the_site(tables):
    (tables / "r.csv").write_text("image,landmark,range,true_range,gated\na,m,110,100,\na,m,90,100,\n"
                                  "a,m,1,100,truncated\n")
    ev = evaluate_poses(tables / "est.csv", tables / "truth.csv", ranges=tables / "r.csv")
    assert ev.range_mape_pct == pytest.approx(10.0) and ev.n_ranges == 2
    site = site_from_mapping({"units": "in", "floor": {"width": 20, "depth": 20}, "landmarks": [
        {"class": "m", "x": 3, "y": 4, "width": 1, "depth": 1, "height": 1}]})
    (tables / "r2.csv").write_text("image,landmark,range\na,m,6\nb,m,8.0623\n")  # true: 5 and sqrt(65)
    ev = evaluate_poses(tables / "est.csv", tables / "truth.csv", ranges=tables / "r2.csv", site=site)
    assert ev.range_mape_pct == pytest.approx((20 + abs(8.0623 - math.sqrt(65)) / math.sqrt(65) * 100) / 2)
    with pytest.raises(InputError, match=r"r2\.csv: true_range: has no true_range column: give the site"):
        evaluate_poses(tables / "est.csv", tables / "truth.csv", ranges=tables / "r2.csv")


def test_lwb_evaluate_poses_writes_json_csv_and_cdf(tables, capsys):
    assert main(["evaluate-poses", str(tables / "est.csv"), str(tables / "truth.csv"),
                 "--out", str(tables / "ev")]) == 0
    out = capsys.readouterr().out
    assert "s1" in out and "success_rate" in out and "1 estimated image(s) have no truth row" in out
    data = json.loads((tables / "ev" / "pose_metrics.json").read_text())
    assert data["metrics"][0]["median"] == pytest.approx(2.0)
    assert data["metrics"][1]["heading_mean_deg"] is None
    assert (tables / "ev" / "pose_error_cdf.png").read_bytes()[:4] == b"\x89PNG"
    lines = (tables / "ev" / "pose_errors.csv").read_text().splitlines()
    assert lines[0] == "image,solver,status,error,heading_error_deg" and len(lines) == 1 + 6
    assert np.isclose(float(lines[1].split(",")[3]), 5.0)


@pytest.mark.parametrize(
    ("est", "truth", "match"),
    [
        ("image,solver,x\na,s,1\n", TRUTH, r"est\.csv: y: missing required column 'y'"),
        (EST, "image,x,y\na,1,oops\n", r"truth\.csv: row 2: y: must be a number\. Got 'oops'"),
        ("image,solver,x,y\na,s,1,one\n", TRUTH, r"est\.csv: row 2: y: must be a number\. Got 'one'"),
    ],
)
def test_evaluate_errors(tmp_path, est, truth, match):
    (tmp_path / "est.csv").write_text(est)
    (tmp_path / "truth.csv").write_text(truth)
    with pytest.raises(InputError, match=match):
        evaluate_poses(tmp_path / "est.csv", tmp_path / "truth.csv")


def test_images_pair_by_path_file_name_or_stem(tmp_path):
    """lwb localize --annotations names images JPEGImages/a.jpg; the renderer's poses.csv names them a.jpg."""
    (tmp_path / "truth.csv").write_text(
        "image,x,y\na.jpg,0,0\nb.png,10,0\nc,0,10\ndup/x.jpg,1,1\nx.jpg,2,2\n")
    (tmp_path / "est.csv").write_text(
        "image,solver,x,y,status\nJPEGImages/a.jpg,s,3,4,ok\nimgs\\b.png,s,10,1,ok\nsub/c.jpg,s,0,12,ok\n"
        "x.jpg,s,2,2,ok\nother/x.jpg,s,0,0,ok\n")
    (tmp_path / "r.csv").write_text("image,landmark,range\nJPEGImages/a.jpg,m,6\n")
    site = site_from_mapping({"units": "m", "floor": {"width": 20, "depth": 20}, "landmarks": [
        {"class": "m", "x": 3, "y": 4, "width": 1, "depth": 1, "height": 1}]})
    ev = evaluate_poses(tmp_path / "est.csv", tmp_path / "truth.csv", ranges=tmp_path / "r.csv", site=site)
    assert [(e["image"], e["error"]) for e in ev.errors] == [
        ("JPEGImages/a.jpg", 5.0), ("imgs\\b.png", 1.0), ("sub/c.jpg", 2.0), ("x.jpg", 0.0)]
    # x.jpg is an exact match; other/x.jpg's file name is ambiguous (dup/x.jpg and x.jpg) and stays unmatched
    assert ev.unmatched == ["other/x.jpg"]
    assert ev.range_mape_pct == pytest.approx(20.0) and ev.n_ranges == 1


def test_no_estimate_pairs_with_the_truth_is_an_error(tmp_path):
    (tmp_path / "truth.csv").write_text("image,x,y\na.jpg,0,0\n")
    (tmp_path / "est.csv").write_text("image,solver,x,y,status\nq.jpg,s,3,4,ok\n")
    with pytest.raises(InputError, match=r"est\.csv: image: none of its 1 rows names an image of the truth .*"
                                         r"estimates name e\.g\. 'q\.jpg', the truth 'a\.jpg'"):
        evaluate_poses(tmp_path / "est.csv", tmp_path / "truth.csv")


# --- trajectories: a pose without a position is counted, never dropped -------------------------------


def _walk(tmp_path, est_rows):
    truth = tmp_path / "poses.csv"
    truth.write_text("image,x,y,heading_deg,frame,time\n"
                     + "".join(f"f{k}.jpg,{8 + 0.1 * k:.2f},7,0,{k},{k / 10:.1f}\n" for k in range(20)))
    est = tmp_path / "trajectory.csv"
    est.write_text("time,x,y,heading_deg,status\n" + "".join(est_rows))
    return est, truth


def test_evaluate_poses_counts_poses_without_a_position(tmp_path, capsys):
    rows = [f"{k / 10:.1f},{8 + 0.1 * k + 0.3:.2f},7,0,tracking\n" for k in range(10)]
    rows += [f"{k / 10:.1f},,,,lost\n" for k in range(10, 20)]
    est, truth = _walk(tmp_path, rows)
    assert main(["evaluate-poses", str(est), str(truth), "--out", str(tmp_path / "ev")]) == 0
    out = capsys.readouterr().out
    assert "20 of 20 poses matched" in out
    assert "10 of the 20 matched poses (50.0%) have no position: not localized; the ATE is over the 10" in out
    data = json.loads((tmp_path / "ev" / "trajectory_metrics.json").read_text())["metrics"]
    assert data["n_no_position"] == 10 and data["n_positioned"] == 10 and data["tracking_share"] == 0.5
    assert data["ate_rmse_m"] == pytest.approx(0.3) and data["lost_share"] == 0.5
    lines = (tmp_path / "ev" / "trajectory_errors.csv").read_text().splitlines()
    assert len(lines) == 1 + 20  # every matched pose has its row, with or without a position


def test_an_estimate_without_any_position_scores_no_fix_and_no_tracking(tmp_path, capsys):
    est, truth = _walk(tmp_path, [f"{k / 10:.1f},,,,tracking\n" for k in range(20)])
    assert main(["evaluate-poses", str(est), str(truth)]) == 0
    out = capsys.readouterr().out
    assert "20 of the 20 matched poses (100.0%) have no position" in out
    assert "20 of them have status tracking: counted as tracking but wrong" in out
    shown = {line[:40].strip(): line[40:].strip() for line in out.splitlines()[3:]}
    assert shown["share tracking"] == "0" and shown["time to first fix"] == "- s"
    assert shown["ATE RMSE"] == "- m" and shown["share tracking but > 1 m off"] == "1"
