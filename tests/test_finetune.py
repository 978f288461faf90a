"""Fine-tuning (``lwb train --weights CKPT``): layers carry over, class rows follow the class names."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch
from test_train import RECT_CLASSES, make_rect_dataset, tiny_settings

from workbench.core.errors import InputError
from workbench.training.checkpoint import read_checkpoint
from workbench.training.finetune import load_pretrained
from workbench.training.model import build_model, config_for


@pytest.fixture(scope="module")
def pretrained(tmp_path_factory):
    """A tiny run on red/green/blue: its best.pt and its EMA weights."""
    from workbench.training.train import train

    root = tmp_path_factory.mktemp("pre")
    ds, val = make_rect_dataset(root / "d", 8, seed=1), make_rect_dataset(root / "v", 4, seed=2)
    result = train(tiny_settings(root / "run", epochs=1), dataset=ds, val_dataset=val)
    return result["best"], read_checkpoint(result["best"])["ema"]


@pytest.mark.parametrize(
    ("classes", "rows"),
    [
        (RECT_CLASSES, [0, 1, 2]),  # the same classes
        (("blue", "red", "green"), [2, 0, 1]),  # reordered: rows follow the names
        (("green", "violet"), [1, -1]),  # one new class keeps its fresh row, two are dropped
        (("violet",), [-1]),  # nothing shared
    ],
)
def test_class_rows_follow_the_names_and_every_other_layer_carries_over(pretrained, classes, rows):
    path, source = pretrained
    torch.manual_seed(0)
    model = build_model(config_for("n", len(classes)))
    fresh = {k: v.clone() for k, v in model.state_dict().items()}
    notes = load_pretrained(model, path, classes)
    loaded = model.state_dict()
    class_rows = {k for k in loaded if k.startswith("head.cls.") and loaded[k].shape[:1] == (len(classes),)
                  and k.split(".")[3] == "2"}
    assert class_rows  # three maps: a weight and a bias each
    for name, tensor in loaded.items():
        if name not in class_rows:
            assert torch.equal(tensor, source[name]), name
            continue
        for i, j in enumerate(rows):
            assert torch.equal(tensor[i], source[name][j] if j >= 0 else fresh[name][i]), (name, i)
    assert notes[0].endswith(f"{sum(j >= 0 for j in rows)} of {len(classes)} classes matched by name")
    assert ("new classes (fresh class rows): violet" in "\n".join(notes)) == ("violet" in classes)


def test_a_checkpoint_of_another_size_is_refused(pretrained):
    path, _ = pretrained
    model = build_model(config_for("s", 3))
    message = r"best\.pt: model_config\.widths: the checkpoint's model differs from this run's .*--model size"
    with pytest.raises(InputError, match=message):
        load_pretrained(model, path, RECT_CLASSES)
    four = build_model(config_for("n", 3, strides=(4, 8, 16, 32)))
    message = (r"best\.pt: model_config\.strides: the checkpoint's model differs from this run's "
               r"\(\[4, 8, 16, 32\]\): ")
    with pytest.raises(InputError, match=message + r"pass the --strides it was trained with"):
        load_pretrained(four, path, RECT_CLASSES)


@pytest.mark.slow
def test_train_with_weights_starts_from_them_and_trains(pretrained, tmp_path, capsys):
    from workbench.training.train import train

    path, _ = pretrained
    ds = make_rect_dataset(tmp_path / "d", 6, seed=5)
    val = make_rect_dataset(tmp_path / "v", 3, seed=6)
    result = train(tiny_settings(tmp_path / "ft", epochs=1, weights=str(path)), dataset=ds, val_dataset=val)
    assert "fine-tuning from" in capsys.readouterr().out and Path(result["best"]).is_file()
    with pytest.raises(InputError, match=r"nope\.pt: weights: checkpoint file not found"):
        train(replace(tiny_settings(tmp_path / "ft2"), weights=str(tmp_path / "nope.pt")), dataset=ds,
              val_dataset=val)
