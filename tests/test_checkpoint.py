"""Checkpoints: atomic, weights_only-loadable, clear errors for corrupt and foreign files."""

from __future__ import annotations

import pytest
import torch

from workbench.core.errors import InputError
from workbench.training.checkpoint import load_checkpoint, read_checkpoint, save_checkpoint
from workbench.training.model import build_model, config_for


def _state(num_classes: int = 2) -> dict:
    cfg = config_for("n", num_classes)
    torch.manual_seed(0)
    model = build_model(cfg)
    return {
        "model_config": cfg.to_dict(),
        "classes": [f"c{i}" for i in range(num_classes)],
        "imgsz": 64,
        "model": model.state_dict(),
        "ema": model.state_dict(),
        "epoch": 3,
        "metrics": {"val/map50": 0.5},
        "settings": {"imgsz": 64},
    }


def test_round_trip_with_weights_only(tmp_path):
    path = tmp_path / "m.pt"
    state = _state()
    save_checkpoint(path, state)
    raw = torch.load(path, weights_only=True)
    assert raw["format"] == "landmark-workbench-detector" and raw["version"] == 1
    model, meta = load_checkpoint(path)
    assert meta["classes"] == ("c0", "c1") and meta["imgsz"] == 64 and meta["epoch"] == 3
    assert meta["model_config"].num_classes == 2 and not model.training
    x = torch.rand(1, 3, 64, 64)
    ref = build_model(config_for("n", 2))
    ref.load_state_dict(state["model"])
    with torch.no_grad():
        assert torch.equal(model(x), ref.eval()(x))
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]  # no temporary file left behind


def test_an_interrupted_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "last.pt"
    save_checkpoint(path, _state())
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(torch, "save", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        save_checkpoint(path, _state())
    assert path.read_bytes() == before and len(list(tmp_path.iterdir())) == 1


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", r"not a readable checkpoint"),
        (b"garbage bytes, not a zip", r"not a readable checkpoint"),
    ],
)
def test_corrupt_files(tmp_path, content, message):
    path = tmp_path / "bad.pt"
    path.write_bytes(content)
    with pytest.raises(InputError, match=message):
        load_checkpoint(path)


def test_truncated_file(tmp_path):
    path = tmp_path / "t.pt"
    save_checkpoint(path, _state())
    path.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(InputError, match=r"t.pt: not a readable checkpoint"):
        load_checkpoint(path)


def test_foreign_files(tmp_path):
    plain = tmp_path / "state_dict.pt"
    torch.save(build_model(config_for("n", 2)).state_dict(), plain)
    with pytest.raises(InputError, match=r"not a Landmark Workbench detector checkpoint"):
        read_checkpoint(plain)
    pickled = tmp_path / "pickled.pt"
    torch.save({"model": torch.nn.Linear(2, 2)}, pickled)  # a whole module: refused by weights_only
    with pytest.raises(InputError, match=r"not a readable checkpoint"):
        read_checkpoint(pickled)
    with pytest.raises(InputError, match=r"checkpoint file not found"):
        read_checkpoint(tmp_path / "missing.pt")


def test_mismatched_contents(tmp_path):
    path = tmp_path / "mismatch.pt"
    state = _state()
    state["model_config"] = config_for("n", 5).to_dict()  # weights are for 2 classes
    save_checkpoint(path, state)
    with pytest.raises(InputError, match=r"does not match its model config"):
        load_checkpoint(path)
    state = _state()
    state["classes"] = ["only-one"]
    save_checkpoint(path, state)
    with pytest.raises(InputError, match=r"names 1 classes but its model has 2"):
        load_checkpoint(path)
    state = _state()
    del state["imgsz"]
    save_checkpoint(path, state)
    with pytest.raises(InputError, match=r"lacks the entries \['imgsz'\]"):
        load_checkpoint(path)
