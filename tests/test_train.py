"""Training: settings, schedule, one tiny run end to end, non-finite loss, resume equals an uninterrupted run.

Also the home of ``make_rect_dataset``: small synthetic images (coloured rectangles of fixed classes
on noise) that the other training tests import.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import re
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.config import from_mapping
from workbench.core.errors import ConfigError, InputError

pytestmark = pytest.mark.slow  # every test here trains, exports or runs processes

RECT_CLASSES = ("red", "green", "blue")
RECT_COLOURS = {"red": (220, 40, 40), "green": (40, 200, 60), "blue": (40, 60, 220)}


def make_rect_dataset(
    root: Path,
    n: int = 8,
    *,
    width: int = 96,
    height: int = 72,
    seed: int = 0,
    unique: bool = True,
    split: str | None = None,
) -> Dataset:
    """``n`` PNG images under ``root``: 1-3 rectangles (each class at most once if ``unique``) on noise."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    images = []
    for i in range(n):
        img = rng.integers(90, 150, size=(height, width, 3), dtype=np.uint8)
        k = int(rng.integers(1, 4))
        names = rng.choice(RECT_CLASSES, size=k, replace=not unique)
        objects = []
        for name in names:
            w, h = int(rng.integers(width // 6, width // 2)), int(rng.integers(height // 6, height // 2))
            x, y = int(rng.integers(0, width - w)), int(rng.integers(0, height - h))
            img[y : y + h, x : x + w] = RECT_COLOURS[str(name)]
            objects.append(ObjectAnnotation(str(name), Box(x, y, x + w, y + h)))
        path = f"img_{seed}_{i:03d}.png"
        cv2.imwrite(str(root / path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        images.append(ImageAnnotation(path, width, height, tuple(objects), split=split))
    return Dataset(root, tuple(images), RECT_CLASSES)


def tiny_settings(out: Path, **kw):
    from workbench.training.settings import TrainSettings

    base = dict(
        out=str(out),
        model="n",
        imgsz=64,
        epochs=2,
        batch=4,
        augment="none",
        threads=1,
        workers=0,
        warmup_min_iters=2,
        plots=False,
        device="cpu",
        seed=3,
    )
    return TrainSettings(**{**base, **kw})


@pytest.fixture(scope="module")
def rects(tmp_path_factory) -> tuple[Dataset, Dataset]:
    root = tmp_path_factory.mktemp("rects")
    return make_rect_dataset(root, 8, seed=1), make_rect_dataset(root, 4, seed=2)


# --- settings --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mapping", "message"),
    [
        ({"imgsz": 300}, r"imgsz must be a multiple of 32. Got 300 instead."),
        ({"epochs": 0}, r"epochs must be at least 1. Got 0 instead."),
        ({"optimizer": "adam"}, r"optimizer must be one of 'adamw', 'sgd'. Did you mean 'adamw'"),
        ({"decode": "uniqe"}, r"decode must be one of 'nms', 'unique'. Did you mean 'unique'"),
        ({"model": "xl"}, r"model must be one of 'n', 's', 'm'"),
        ({"device": "tpu"}, r"device must be 'auto', 'cpu', 'cuda' or 'cuda:N'. Got 'tpu' instead."),
        ({"lr": -1.0}, r"lr must be positive. Got -1.0 instead."),
        ({"final_fraction": 1.0}, r"final_fraction must be in \[0, 1\). Got 1.0 instead."),
        ({"imgszz": 320}, r"unknown TrainSettings key 'imgszz'. Did you mean 'imgsz'\?"),
        ({"batch": "16"}, r"batch must be of type int"),
    ],
)
def test_settings_refuse_bad_values(mapping, message):
    from workbench.training.settings import TrainSettings

    with pytest.raises(ConfigError, match=message):
        from_mapping(TrainSettings, mapping)


def test_settings_load_from_yaml(tmp_path):
    from workbench.core.config import load_settings
    from workbench.training.settings import TrainSettings

    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("imgsz: 160\nepochs: 3\nno_flip_classes: [red]\n", encoding="utf-8")
    s = load_settings(TrainSettings, cfg, epochs=5)
    assert (s.imgsz, s.epochs, s.no_flip_classes) == (160, 5, ("red",))
    cfg.write_text("imgsz: 100\n", encoding="utf-8")
    with pytest.raises(
        ConfigError, match=r"cfg.yaml: imgsz must be a multiple of 32. Got 100 instead."
    ):
        load_settings(TrainSettings, cfg)


# --- schedule --------------------------------------------------------------------------------


def test_runtime_sets_threads_and_flushes_denormals_whatever_the_caller_did(monkeypatch):
    import cv2

    from workbench.training.runtime import auto_threads, setup_runtime
    from workbench.training.settings import TrainSettings

    monkeypatch.delenv("WORLD_SIZE", raising=False)
    monkeypatch.delenv("LOCAL_WORLD_SIZE", raising=False)
    before, cv2_before = torch.get_num_threads(), cv2.getNumThreads()
    try:
        torch.set_num_threads(1)
        cv2.setNumThreads(1)  # as the synthetic renderer does
        supported = torch.set_flush_denormal(False)  # False on CPUs without flush-to-zero
        rt = setup_runtime(TrainSettings(device="cpu"))
        assert rt.load is not None  # threads 0: chosen from what other processes leave free
        assert torch.get_num_threads() == auto_threads(rt.load)
        assert (float(torch.tensor([1e-39]) * 1.0) == 0.0) == supported  # denormals flushed to zero
        setup_runtime(TrainSettings(device="cpu", threads=1))
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
        cv2.setNumThreads(cv2_before)


def test_warmup_then_cosine():
    from workbench.training.schedule import WarmupCosine

    f = WarmupCosine(warmup_iters=10, total_iters=110, final=0.05)
    assert f(0) == pytest.approx(0.1) and f(9) == pytest.approx(1.0)
    assert f(10) == pytest.approx(1.0)
    assert f(60) == pytest.approx(0.05 + 0.95 * 0.5)
    assert f(110) == pytest.approx(0.05) and f(500) == pytest.approx(0.05)
    values = [f(i) for i in range(10, 111)]
    assert all(a >= b for a, b in itertools.pairwise(values))


def test_ema_follows_the_weights():
    from workbench.training.averages import ModelEMA

    model = torch.nn.Linear(2, 1)
    ema = ModelEMA(model, decay=0.9, tau=1.0)
    with torch.no_grad():
        model.weight.fill_(1.0)
    for _ in range(200):
        ema.update(model)
    assert torch.allclose(ema.module.weight, torch.ones(1, 2), atol=1e-6)
    assert not ema.module.weight.requires_grad


def test_batchnorm_statistics_keep_nothing_of_their_start():
    from workbench.training.averages import BatchNormRamp

    torch.manual_seed(0)
    bn = torch.nn.BatchNorm2d(3, momentum=0.03)
    model = torch.nn.Sequential(bn)
    ramp = BatchNormRamp(model)
    batches = [torch.randn(8, 3, 4, 4) * 0.05 + 2.0 for _ in range(5)]
    for step, x in enumerate(batches):
        ramp.step(step)
        model(x)
        seen = torch.stack([b.mean((0, 2, 3)) for b in batches[: step + 1]])
        # a cumulative average of the batches so far: the initial mean 0 / variance 1 are gone
        assert torch.allclose(bn.running_mean, seen.mean(0), atol=1e-5)
        assert bn.running_var.max() < 0.01
    ramp.step(1000)
    assert bn.momentum == 0.03  # then the module's own momentum
    frozen = torch.nn.Sequential(torch.nn.BatchNorm2d(2, momentum=None))
    BatchNormRamp(frozen).step(0)
    assert frozen[0].momentum is None  # PyTorch's cumulative average is left alone


def test_precise_bn_recomputes_statistics_from_the_last_batches():
    from workbench.training.averages import PreciseBN

    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 1), torch.nn.BatchNorm2d(4, momentum=0.03)).eval()
    precise = PreciseBN(images=8)
    batches = [torch.randint(0, 256, (4, 3, 5, 5), dtype=torch.uint8) for _ in range(4)]
    for b in batches:
        precise.add(b)
    assert len(precise.batches) == 2  # the fewest last batches that hold 8 images
    precise.apply(model, lambda x: x.float() / 255)
    bn = model[1]
    with torch.no_grad():
        feats = model[0](torch.cat(batches[2:]).float() / 255)
    assert torch.allclose(bn.running_mean, feats.mean((0, 2, 3)), atol=1e-5)
    assert torch.allclose(bn.running_var, feats.var((0, 2, 3)), rtol=0.05)  # per-batch unbiased estimates
    assert bn.momentum == 0.03 and not model.training and precise.batches == []


# --- runs ------------------------------------------------------------------------------------


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=True)["model"]


def test_tiny_run_writes_everything(rects, tmp_path):
    from workbench.training.checkpoint import load_checkpoint
    from workbench.training.train import train

    train_ds, val_ds = rects
    result = train(tiny_settings(tmp_path / "run", plots=True), dataset=train_ds, val_dataset=val_ds)
    out = Path(result["out"])
    for name in ("last.pt", "best.pt", "results.csv", "results.png", "settings.yaml"):
        assert (out / name).is_file(), name
    with open(out / "results.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["epoch"] for r in rows] == ["1", "2"]
    for col in ("train/box", "train/cls", "train/dfl", "lr", "val/map50", "val/map50_95", "seconds"):
        assert col in rows[0]
        assert math.isfinite(float(rows[0][col]))
    state = torch.load(out / "last.pt", map_location="cpu", weights_only=True)
    assert state["epoch"] == 1 and state["classes"] == list(RECT_CLASSES)
    for key in ("optimizer", "scheduler", "ema", "rng", "settings", "model_config"):
        assert key in state
    model, meta = load_checkpoint(out / "best.pt")
    assert meta["classes"] == RECT_CLASSES and meta["imgsz"] == 64 and not model.training


def test_refuses_to_overwrite_a_run(rects, tmp_path):
    from workbench.training.train import train

    train_ds, val_ds = rects
    train(tiny_settings(tmp_path / "run", epochs=1), dataset=train_ds, val_dataset=val_ds)
    with pytest.raises(ConfigError, match=r"already holds a run \(last.pt\); continue it with --resume"):
        train(tiny_settings(tmp_path / "run", epochs=1), dataset=train_ds, val_dataset=val_ds)


def test_resume_gives_the_same_weights_as_an_uninterrupted_run(rects, tmp_path):
    from workbench.training import train as train_mod

    train_ds, val_ds = rects
    kw = dict(epochs=2, augment="light", lr=0.01)
    straight = train_mod.train(tiny_settings(tmp_path / "a", **kw), dataset=train_ds, val_dataset=val_ds)

    def stop_after_first(epoch, row):
        if epoch == 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_mod.train(
            tiny_settings(tmp_path / "b", **kw),
            dataset=train_ds,
            val_dataset=val_ds,
            epoch_callback=stop_after_first,
        )
    assert torch.load(tmp_path / "b" / "last.pt", weights_only=True)["epoch"] == 0
    after_one = _weights(tmp_path / "b" / "last.pt")
    resumed = train_mod.train(
        tiny_settings(tmp_path / "ignored"), dataset=train_ds, val_dataset=val_ds, resume=tmp_path / "b"
    )
    assert resumed["out"] == str(tmp_path / "b") and not (tmp_path / "ignored").exists()
    a, b = _weights(Path(straight["last"])), _weights(Path(resumed["last"]))
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert not all(torch.equal(a[k], after_one[k]) for k in a)  # the second epoch did train
    ea = torch.load(straight["last"], weights_only=True)["ema"]
    eb = torch.load(resumed["last"], weights_only=True)["ema"]
    assert all(torch.equal(ea[k], eb[k]) for k in ea)
    with open(tmp_path / "b" / "results.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["epoch"] for r in rows] == ["1", "2"]


def test_resume_of_a_finished_run_is_refused(rects, tmp_path):
    from workbench.training.train import TrainingError, train

    train_ds, val_ds = rects
    train(tiny_settings(tmp_path / "r", epochs=1), dataset=train_ds, val_dataset=val_ds)
    with pytest.raises(TrainingError, match=r"already finished \(1 epochs\); nothing to resume"):
        train(tiny_settings(tmp_path / "r"), dataset=train_ds, val_dataset=val_ds, resume=tmp_path / "r")


def test_non_finite_loss_stops_the_run(rects, tmp_path, monkeypatch):
    from workbench.training import train as train_mod
    from workbench.training.loss import DetectionLoss

    train_ds, val_ds = rects
    real = DetectionLoss.__call__

    def nan_loss(self, raw, targets, size):
        loss, parts = real(self, raw, targets, size)
        return loss * float("nan"), parts

    monkeypatch.setattr(DetectionLoss, "__call__", nan_loss)
    with pytest.raises(train_mod.TrainingError, match=r"loss is not finite \(nan\) at epoch 1, iteration 1"):
        train_mod.train(tiny_settings(tmp_path / "nan"), dataset=train_ds, val_dataset=val_ds)


def test_split_without_val_is_a_seeded_holdout(rects):
    from workbench.training.data import split_train_val

    ds = rects[0]
    a_train, a_val = split_train_val(ds, train="train", val="val", fraction=0.25, seed=0)
    _, b_val = split_train_val(ds, train="train", val="val", fraction=0.25, seed=0)
    assert len(a_val) == 2 and len(a_train) == 6
    assert [im.path for im in a_val] == [im.path for im in b_val]
    assert not {im.path for im in a_val} & {im.path for im in a_train}
    one = ds.with_images(ds.images[:1])
    with pytest.raises(InputError, match=r"needs at least 2 images"):
        split_train_val(one, train="train", val="val", fraction=0.2, seed=0)


@pytest.mark.parametrize("augment", ["none", "light", "heavy"])
def test_difficult_boxes_travel_as_ignore_flags_through_augmentation(rects, augment):
    from workbench.datasets.augmentation.augmenter import Augmenter
    from workbench.training.data import DetectionDataset, collate

    ds = rects[0]
    flagged = ds.classes[0]  # every box of one class marked difficult: the flag must follow its box
    images = [im.with_objects(replace(o, difficult=o.class_name == flagged) for o in im.objects)
              for im in ds.images]
    ds = ds.with_images(images)
    aug = None if augment == "none" else Augmenter(augment, classes=ds.classes)
    data = DetectionDataset(ds, 64, augmenter=aug, seed=3)
    for epoch in range(3):
        data.set_epoch(epoch)
        for i in range(len(data)):
            _, boxes, labels, ignore = data[i]
            assert len(boxes) == len(labels) == len(ignore)
            assert torch.equal(ignore, labels == ds.class_id(flagged))
    _, targets = collate([data[0], data[1]])
    assert targets["ignore"].shape == targets["mask"].shape
    assert not (targets["ignore"] & ~targets["mask"]).any()


def test_loader_sample_is_letterboxed_and_deterministic(rects):
    from workbench.datasets.augmentation.augmenter import Augmenter
    from workbench.training.data import DetectionDataset, collate

    ds = rects[0]
    aug = Augmenter("light", classes=ds.classes)
    data = DetectionDataset(ds, 64, augmenter=aug, seed=5)
    img, boxes, _, _ = data[0]
    assert img.shape == (3, 64, 64) and img.dtype == torch.uint8
    again = data[0]
    assert torch.equal(img, again[0]) and torch.equal(boxes, again[1])
    data.set_epoch(1)
    assert not torch.equal(img, data[0][0])  # another epoch draws another augmentation
    images, targets = collate([data[0], data[1]])
    assert images.shape == (2, 3, 64, 64) and targets["boxes"].shape[0] == 2
    assert targets["mask"].sum() == len(data[0][2]) + len(data[1][2])
    # without augmentation the boxes are exactly the letterboxed annotation
    plain = DetectionDataset(ds, 64)
    _, b, _, _ = plain[0]
    im = ds.images[0]
    s = 64 / 96
    expected = np.array([o.box.to_array() for o in im.objects]) * s + [0, 8, 0, 8]
    assert np.allclose(b.numpy(), expected, atol=1e-4)


def test_time_limit_is_refitted_from_the_recent_epochs():
    import time

    from workbench.training.schedule import RunClock

    clock = RunClock()
    clock.start = time.perf_counter() - 30.0  # 3 epochs in 30 s; no validation yet: 10 % of 9 s assumed
    for _ in range(3):
        clock.trained(9.0)
    assert clock.epochs_that_fit(1.0, 3, 50) == 5  # 30.9 s spent, 10.3 s per epoch
    assert clock.epochs_that_fit(1.0, 3, 4) == 4  # never more than the epochs asked for
    clock.start -= 60.0  # over budget: this epoch is the last
    assert clock.epochs_that_fit(1.0, 3, 50) == 3
    # 9.9 s an epoch (loading the data took the rest of the 41.9 s spent; it is not an epoch's):
    # two more would end at 61.7 s, past the limit
    clock.start = time.perf_counter() - 41.0
    assert clock.epochs_that_fit(1.0, 3, 50) == 4
    # 50.5 s spent: one more would end at 60.4 s, within the tenth of an epoch kept in hand
    clock.start = time.perf_counter() - 49.6
    assert clock.epochs_that_fit(1.0, 3, 50) == 3


def test_refitted_schedule_ends_its_cosine_at_the_new_length():
    from workbench.training.schedule import build_scheduler
    from workbench.training.settings import TrainSettings

    opt = torch.optim.SGD(torch.nn.Linear(2, 1).parameters(), lr=0.1)
    sched = build_scheduler(opt, TrainSettings(warmup_epochs=2, warmup_min_iters=0), 10, epochs=50)
    f = sched.lr_lambdas[0]
    assert (f.warmup_iters, f.total_iters) == (20, 500)
    f.refit(50)
    assert (f.warmup_iters, f.total_iters) == (20, 50) and f(50) == pytest.approx(f.final)
    f.refit(30)  # the warm-up stays within the first half of a shortened run
    assert (f.warmup_iters, f.total_iters) == (15, 30)
    restored = build_scheduler(opt, TrainSettings(), 10, epochs=50)
    restored.load_state_dict(sched.state_dict())  # a resumed run continues on the refitted curve
    assert restored.lr_lambdas[0].total_iters == 30


@pytest.mark.parametrize(
    ("amp", "device", "native_bf16", "expected"),
    [
        (True, "cuda", False, torch.float16),
        (True, "cpu", True, torch.bfloat16),
        (True, "cpu", False, None),  # emulated bfloat16 is slower than float32
        (False, "cpu", True, None),
        (False, "cuda", True, None),
    ],
)
def test_autocast_dtype(monkeypatch, amp, device, native_bf16, expected):
    from workbench.training import runtime
    from workbench.training.settings import TrainSettings

    monkeypatch.setattr(runtime, "cpu_has_native_bf16", lambda: native_bf16)
    assert runtime.autocast_dtype(TrainSettings(amp=amp), torch.device(device)) is expected


@pytest.mark.parametrize(
    ("total", "fraction", "final"),
    [(20, 0.15, [17, 18, 19]), (2, 0.15, [1]), (10, 0.0, []), (1, 0.5, [0]), (27, 0.15, [23, 24, 25, 26])],
)
def test_final_phase_is_the_last_fraction_of_the_epochs(total, fraction, final):
    from workbench.training.schedule import in_final_phase
    from workbench.training.settings import TrainSettings

    s = TrainSettings(final_fraction=fraction)
    assert [e for e in range(total) if in_final_phase(e, total, s)] == final


def test_last_epochs_train_with_the_final_augmentation(rects, tmp_path, monkeypatch):
    from workbench.training import train as train_mod

    seen = []
    inner = train_mod.train_one_epoch

    def spy(*args, **kw):
        loader = args[1]
        aug = loader.dataset.augmenter
        seen.append(None if aug is None else aug.preserves_box_heights)
        return inner(*args, **kw)

    monkeypatch.setattr(train_mod, "train_one_epoch", spy)
    train_ds, val_ds = rects
    kw = dict(epochs=3, augment="light", final_fraction=0.34)
    train_mod.train(tiny_settings(tmp_path / "f", **kw), dataset=train_ds, val_dataset=val_ds)
    assert seen == [False, False, True]  # light rescales; photometric keeps heights
    seen.clear()
    kw = dict(epochs=2, augment="none", final_fraction=0.5)  # nothing to settle: no augmentation is added
    train_mod.train(tiny_settings(tmp_path / "g", **kw), dataset=train_ds, val_dataset=val_ds)
    assert seen == [None, None]


def test_results_png_is_drawn_every_few_epochs_and_at_the_end(rects, tmp_path, monkeypatch):
    from workbench.training import history
    from workbench.training import train as train_mod

    monkeypatch.setattr(history, "PLOT_EVERY", 2)
    train_ds, val_ds = rects
    seen = []

    def look(epoch, row):
        seen.append((tmp_path / "p" / "results.png").is_file())

    train_mod.train(
        tiny_settings(tmp_path / "p", epochs=3, plots=True),
        dataset=train_ds,
        val_dataset=val_ds,
        epoch_callback=look,
    )
    assert seen == [False, True, True]
    with open(tmp_path / "p" / "results.csv", encoding="utf-8") as fh:
        assert [r["epoch"] for r in csv.DictReader(fh)] == ["1", "2", "3"]  # the CSV has every epoch


def test_time_limit_fits_the_epochs_to_the_budget(rects, tmp_path):
    from workbench.training.train import train

    train_ds, val_ds = rects
    result = train(
        tiny_settings(tmp_path / "t", epochs=5, time_limit=1e-6), dataset=train_ds, val_dataset=val_ds
    )
    assert result["epochs"] == 1 and len(result["history"]) == 1
    # too few epochs: said in what train() returns and in run.json, with the pace and the load
    summary = json.loads((tmp_path / "t" / "run.json").read_text(encoding="utf-8"))
    assert summary["epochs_done"] == result["epochs_done"] == 1 and summary["epochs_planned"] == 5
    assert result["warnings"] == summary["warnings"] and len(summary["epoch_seconds"]) == 1
    assert summary["warnings"][0].startswith("only 1 epoch fit in the 1e-06-minute budget (fewer than 5")
    assert summary["threads"] == 1 and summary["load_seen"]["start"] is None  # threads were set
    state = torch.load(tmp_path / "t" / "last.pt", weights_only=True)
    assert state["total_epochs"] == 1
    assert state["scheduler"]["lr_lambdas"][0]["total_iters"] == 2  # 8 images, batch 4: the cosine ends here


def test_train_command_refuses_unknown_config_keys(tmp_path, capsys):
    from workbench.app.cli import main

    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("epoch: 3\n", encoding="utf-8")
    assert main(["train", str(tmp_path), "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "unknown TrainSettings key 'epoch'. Did you mean 'epochs'" in err and "cfg.yaml" in err
    assert main(["train"]) == 2
    assert "DATA is required (or --resume RUN)" in capsys.readouterr().err


def help_defaults(command: str, capsys, monkeypatch) -> dict[str, str]:
    """``{flag: X}`` for every ``(default X)`` in ``lwb COMMAND --help`` (a wide terminal: a flag a line)."""
    from workbench.app.cli import main

    monkeypatch.setenv("COLUMNS", "1000")
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    helps: dict[str, str] = {}
    flag = None
    for line in capsys.readouterr().out.splitlines():
        start = re.match(r"  --([\w-]+)(?: [A-Z_]+)?(.*)$", line)
        if start:  # a flag, its help beside it or (a long flag) on the lines below
            flag, line = start.group(1), start.group(2)
        elif not line.startswith("    "):
            flag = None
        if flag:
            helps[flag] = f"{helps.get(flag, '')} {line.strip()}"
    defaults = {k: re.search(r"\(default ([^:;)]+)", v) for k, v in helps.items()}
    return {k: m.group(1) for k, m in defaults.items() if m}


def test_train_help_shows_the_defaults_of_the_settings(capsys, monkeypatch):
    from dataclasses import fields

    from workbench.training.cli import _TRAIN_FLAGS
    from workbench.training.settings import TrainSettings

    shown = help_defaults("train", capsys, monkeypatch)
    defaults = {f.name: f.default for f in fields(TrainSettings)}
    # every flag that sets a value (not a switch, not an optional path) says its default
    valued = {k for k in _TRAIN_FLAGS if not isinstance(defaults[k], bool) and defaults[k] is not None}
    assert {flag.replace("-", "_") for flag in shown} == valued and len(valued) >= 14
    for flag, text in shown.items():
        value = defaults[flag.replace("-", "_")]
        assert text == (",".join(map(str, value)) if isinstance(value, tuple) else str(value)), flag
    assert shown["batch"] == str(TrainSettings().batch) and shown["strides"] == "8,16,32"


@pytest.mark.parametrize("command", ["val", "predict"])
def test_val_and_predict_help_show_the_detection_defaults(command, capsys, monkeypatch):
    from workbench.core.detection.decode import CONF, IOU
    from workbench.core.detection.tiles import TileSettings

    assert help_defaults(command, capsys, monkeypatch) == {"iou": str(IOU),
                                                           "tile-overlap": str(TileSettings.overlap)}
    from workbench.app.cli import main

    monkeypatch.setenv("COLUMNS", "1000")
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out  # conf: the model's own thresholds first, the shared default else
    assert f"(default: the model's fitted per-class thresholds, else {CONF})" in text
    assert "(default: the mode the model was trained and recorded with)" in text
