"""The time budget, the threads a run takes beside other processes, and a run's account of itself."""

from __future__ import annotations

import re

import pytest

from workbench.training.cpuload import CpuCounters, CpuLoad, free_threads, others_between
from workbench.training.settings import TrainSettings
from workbench.training.summary import RunRecord, run_warnings


class FakeTime:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


STEPS = 24  # iterations an epoch: the demo's ward, 200 training images in batches of 8


def steady(seconds):
    return lambda e: [seconds / STEPS] * STEPS


def simulate(monkeypatch, epoch_steps, *, minutes=10.0, load=30.0, val=2.0, most=200):
    """Run the loop's clock calls against a fake clock; ``epoch_steps(e)``: the iterations' seconds
    of epoch ``e``. Returns (epochs run, seconds at the end)."""
    from workbench.training import schedule

    fake = FakeTime()
    monkeypatch.setattr(schedule.time, "perf_counter", fake)
    clock = schedule.RunClock()
    fake.now += load  # reading the data
    done, total = 0, most
    while done < total:
        t0 = fake.now
        steps = epoch_steps(done)
        fake.now += sum(steps) + 0.3  # and precise BN statistics
        clock.trained(fake.now - t0, steps)
        total = clock.epochs_that_fit(minutes, done + 1, most)
        fake.now += val
        clock.validated(val)
        fake.now += 0.5  # checkpoints
        clock.epoch_ended(fake.now - t0)
        done += 1
    return done, fake.now


def slow_start(e):
    """Epoch 1 beside another process's burst for its first two thirds: 10x slower steps."""
    return [5.0] * 16 + [0.5] * 8 if e == 0 else [0.5] * STEPS


@pytest.mark.parametrize(
    "name, epoch_steps, at_least",
    [
        ("steady", steady(20.0), 23),
        ("first epoch 5x slower", lambda e: steady(100.0 if e == 0 else 20.0)(e), 19),
        ("first two 5x slower", lambda e: steady(100.0 if e < 2 else 20.0)(e), 15),
        ("busy then free", lambda e: steady(60.0 if e < 4 else 20.0)(e), 10),
        ("a burst took most of epoch 1: 94 s of 130", slow_start, 18),
    ],
)
def test_one_slow_epoch_does_not_decide_the_length(monkeypatch, name, epoch_steps, at_least):
    done, end = simulate(monkeypatch, epoch_steps)
    assert done >= at_least, name
    assert end <= 600.0 + 1e-6, name  # and the limit holds


def test_a_run_slow_throughout_stops_within_its_limit(monkeypatch):
    done, end = simulate(monkeypatch, steady(200.0))
    assert done == 2 and end <= 600.0  # the third would end at 700 s


def test_a_run_that_slows_down_still_ends_within_about_its_limit(monkeypatch):
    done, end = simulate(monkeypatch, lambda e: steady(20.0 if e < 10 else 30.0)(e))
    assert done >= 15 and end <= 600.0 + 30.0  # at most one epoch late: the speed changed after the plan


@pytest.mark.parametrize(
    "cpus, busy, threads",
    [(2, 0.0, 2), (2, 0.4, 2), (2, 0.5, 1), (2, 1.0, 1), (2, 3.5, 1), (8, 2.6, 5), (1, 0.0, 1)],
)
def test_threads_leave_the_cores_others_use(cpus, busy, threads):
    assert free_threads(cpus, busy) == threads


@pytest.mark.parametrize(
    "busy, own, wall, others",
    [
        (2.0, 2.0, 1.0, 0.0),  # all the busy time was ours
        (2.0, 1.0, 1.0, 1.0),  # one core's worth was someone else's
        (1.0, 0.8, 0.5, 0.4),
        (1.0, 1.2, 1.0, 0.0),  # counters round differently: never below 0
        (1.0, 0.0, 0.0, 0.0),  # no time passed
    ],
)
def test_others_load_is_the_busy_time_that_was_not_ours(busy, own, wall, others):
    a, b = CpuCounters(10.0, 5.0, 100.0), CpuCounters(10.0 + busy, 5.0 + own, 100.0 + wall)
    assert others_between(a, b) == pytest.approx(others)


def test_measured_load_and_auto_threads_are_sane():
    from workbench.training.cpuload import measure_load
    from workbench.training.runtime import auto_threads, usable_cpus

    load = measure_load(0.05)
    assert load.busy_cores >= 0 and load.method in ("proc_stat", "loadavg")
    assert 1 <= auto_threads(load) <= usable_cpus()
    assert auto_threads(CpuLoad(100.0, 100.0, "loadavg")) == 1
    assert auto_threads(None, local_world=2) == max(1, usable_cpus() // 2)


def _record(seconds, busy, load_start=None, threads=2):
    rec = RunRecord(2, load_start)
    for s, b in zip(seconds, busy):
        rec.add(s, threads, b)
    return rec


@pytest.mark.parametrize(
    "settings, rec, done, expected",
    [
        (
            dict(time_limit=10.0, epochs=200),
            _record([100.0] * 6, [1.3] * 6, CpuLoad(1.2, 3.1, "proc_stat"), threads=1),
            6,
            [
                r"^only 6 epochs fit in the 10-minute budget \(fewer than 15; 100 s an epoch; the machine "
                r"was busy: other processes used 1\.3 of 2 cores, load 3\.1\); accuracy will be below",
                r"^other processes kept 1\.2 of 2 cores busy at the start \(load 3\.1\): training used 1",
            ],
        ),
        (
            dict(time_limit=10.0, epochs=200),
            _record([60.0] * 9, [0.0] * 9, CpuLoad(0.0, 0.2, "proc_stat")),
            9,
            [r"^only 9 epochs fit .*60 s an epoch on 2 cores, load 0\.2: this CPU is slow for it\)"],
        ),
        (dict(time_limit=10.0, epochs=200), _record([30.0] * 20, [0.0] * 20), 20, []),
        (dict(epochs=5), _record([30.0] * 5, [0.0] * 5), 5, []),  # asked for 5: no warning
        (dict(epochs=200, warn_below_epochs=0, time_limit=1.0), _record([30.0], [0.0]), 1, []),
    ],
)
def test_a_short_run_says_so_and_why(settings, rec, done, expected):
    warnings = run_warnings(TrainSettings(**settings), rec, done, None)
    assert len(warnings) == len(expected)
    for w, pattern in zip(warnings, expected):
        assert re.search(pattern, w), w


def test_warn_below_epochs_is_checked():
    from workbench.core.errors import ConfigError

    with pytest.raises(ConfigError, match="warn_below_epochs must be non-negative"):
        TrainSettings(warn_below_epochs=-1)


@pytest.mark.parametrize(
    "busy, last, adapts, expected",
    [
        (1.0, False, True, "free"),  # another process took a core: fewer threads next epoch
        (0.0, False, True, "free"),
        (1.0, True, True, "same"),  # after the last epoch there is nothing to adapt for
        (1.0, False, False, "same"),  # threads set by the user (or several processes)
        (None, False, True, "same"),  # nothing measured
    ],
)
def test_threads_follow_the_load_seen_during_an_epoch(busy, last, adapts, expected):
    from types import SimpleNamespace

    import torch

    from workbench.training.runtime import usable_cpus
    from workbench.training.schedule import RunClock
    from workbench.training.train import _epoch_ended

    run = SimpleNamespace(
        clock=RunClock(),
        watch=SimpleNamespace(lap=lambda: busy),
        record=RunRecord(usable_cpus(), None),
        adapts_threads=adapts,
        rt=SimpleNamespace(is_main=False),
    )
    before = torch.get_num_threads()
    try:
        _epoch_ended(run, 12.0, before, last=last)
        want = free_threads(usable_cpus(), busy) if expected == "free" else before
        assert torch.get_num_threads() == want
        assert run.record.epoch_seconds == [12.0] and run.clock.epoch_times == [12.0]
        assert run.record.epoch_busy == ([] if busy is None else [busy])
    finally:
        torch.set_num_threads(before)
