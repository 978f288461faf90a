"""lwb train --weights fine-tunes on an autolabelled walk, alone or with the synthetic set beside it."""

from __future__ import annotations

import pytest
from test_autolabel import lwb, truth_trajectory, walk  # noqa: F401  (the module's walk fixture)

from workbench.core.site import load_site

TINY = ["--model", "n", "--imgsz", 64, "--epochs", 1, "--batch", 4, "--no-plots", "--seed", 0,
        "--augment", "none", "--device", "cpu"]


@pytest.mark.slow
def test_train_weights_fine_tunes_on_the_autolabels_and_on_both_sets(walk, tmp_path, capsys):  # noqa: F811
    first = tmp_path / "first"
    assert lwb("train", walk["W"] / "yolo" / "data.yaml", "--out", first, *TINY) == 0
    auto = tmp_path / "auto"
    traj = truth_trajectory(walk["W"], tmp_path / "t.csv")
    assert lwb("autolabel", "clinic", walk["camera"], walk["images"], "--trajectory", traj, "--out", auto,
               "--quiet") == 0
    capsys.readouterr()
    assert lwb("train", auto / "yolo" / "data.yaml", "--weights", first / "best.pt", "--out", tmp_path / "ft",
               *TINY) == 0
    assert "fine-tuning from" in capsys.readouterr().out and (tmp_path / "ft" / "last.pt").is_file()
    mix = tmp_path / "mix" / "data.yaml"  # a folder of its own: a dataset's folder is an input
    mix.parent.mkdir()
    mix.write_text(f"path: {tmp_path}\ntrain: [auto/yolo/images/train, {walk['W'] / 'yolo/images/train'}]\n"
                   f"val: auto/yolo/images/val\nnames: {list(load_site('clinic').classes)}\n")
    assert lwb("train", mix, "--weights", first / "best.pt", "--out", tmp_path / "ft2", *TINY) == 0
    assert "fine-tuning from" in capsys.readouterr().out and (tmp_path / "ft2" / "last.pt").is_file()
