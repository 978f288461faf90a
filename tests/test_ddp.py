"""Distributed training: ``torchrun --nproc_per_node 2 -m workbench train`` on the CPU (gloo)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch
from test_train import make_rect_dataset

from workbench.training.checkpoint import load_checkpoint

pytestmark = pytest.mark.slow  # every test here trains, exports or runs processes


@pytest.mark.slow
def test_two_cpu_processes_train_and_write_one_checkpoint(tmp_path):
    from workbench.datasets.io import save_dataset

    train_ds = make_rect_dataset(tmp_path / "imgs", 8, seed=7, split="train")
    val_ds = make_rect_dataset(tmp_path / "imgs", 2, seed=8, split="val")
    data = save_dataset(
        train_ds.with_images(train_ds.images + val_ds.images), tmp_path / "yolo", format="yolo"
    )
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        "-m",
        "workbench",
        "train",
        str(data / "data.yaml"),
        "--model",
        "n",
        "--imgsz",
        "64",
        "--epochs",
        "2",
        "--batch",
        "4",
        "--device",
        "cpu",
        "--threads",
        "1",
        "--augment",
        "none",
        "--no-plots",
        "--out",
        str(out),
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "world size 2" in proc.stdout
    assert proc.stdout.count("training 3 classes") == 1  # rank 0 alone reports
    assert sorted(p.name for p in out.iterdir()) == [
        "best.pt",
        "last.pt",
        "results.csv",
        "run.json",
        "settings.yaml",
    ]
    _, meta = load_checkpoint(out / "last.pt")
    assert meta["epoch"] == 1 and meta["classes"] == ("red", "green", "blue")
    state = torch.load(out / "last.pt", weights_only=True)
    # 8 training images shared by 2 processes, batch 4 = 2 per process: 2 steps per epoch, 4 in all
    # (a single process would take 2 steps of 4 images per epoch too, but see the world size above)
    assert state["ema_updates"] == 4
    assert not any(k.startswith("module.") for k in state["model"])  # saved unwrapped
