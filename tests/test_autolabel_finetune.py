"""lwb train --weights fine-tunes on an autolabelled walk, alone or with the synthetic set beside it."""

from __future__ import annotations

import json
from collections import Counter

import pytest
from test_autolabel import lwb, truth_trajectory, walk  # noqa: F401  (the module's walk fixture)

from workbench.datasets.io import load_dataset

TINY = ["--model", "n", "--imgsz", 64, "--epochs", 1, "--batch", 4, "--no-plots", "--seed", 0,
        "--augment", "none", "--device", "cpu"]


@pytest.mark.slow
def test_train_weights_fine_tunes_on_the_autolabels_and_on_both_sets(walk, tmp_path, capsys):  # noqa: F811
    first = tmp_path / "first"
    assert lwb("train", walk["W"] / "yolo" / "data.yaml", "--out", first, *TINY) == 0
    auto = tmp_path / "auto"
    traj = truth_trajectory(walk["W"], tmp_path / "t.csv")
    lines = [json.loads(x) for x in walk["truth"].read_text().splitlines()]
    shown = Counter(lm["class"] for t in lines for lm in t["landmarks"] if lm["annotated"])
    blind = shown.most_common(1)[0][0]
    dets = tmp_path / "dets.jsonl"  # the truth less one class: its projections are flagged
    kept = [{**t, "landmarks": [lm for lm in t["landmarks"] if lm["class"] != blind]} for t in lines]
    dets.write_text("".join(json.dumps(t) + "\n" for t in kept))
    assert lwb("autolabel", "clinic", walk["camera"], walk["images"], "--trajectory", traj, "--out", auto,
               "--detections", dets, "--quiet") == 0
    capsys.readouterr()
    assert lwb("train", auto / "coco", "--weights", first / "best.pt", "--out", tmp_path / "ft", *TINY) == 0
    assert "fine-tuning from" in capsys.readouterr().out and (tmp_path / "ft" / "last.pt").is_file()
    mix = tmp_path / "mix"  # the README's path: one COCO set of both, validated on the autolabels' split
    assert lwb("convert", auto / "coco", mix, "--to", "coco", "--merge", walk["W"] / "yolo" / "data.yaml",
               "--link", "hardlink", "--quiet") == 0
    merged, own = load_dataset(mix), load_dataset(auto / "coco")
    assert len(merged) == len(own) + len(load_dataset(walk["W"] / "yolo" / "data.yaml"))
    flagged = sum(o.difficult for im in own for o in im.objects)
    assert flagged and sum(o.difficult for im in merged for o in im.objects) == flagged  # iscrowd kept
    assert lwb("train", mix, "--val", auto / "coco" / "annotations" / "instances_val.json", "--weights",
               first / "best.pt", "--out", tmp_path / "ft2", *TINY) == 0
    assert "fine-tuning from" in capsys.readouterr().out and (tmp_path / "ft2" / "last.pt").is_file()
