"""The settings of :class:`~.particle_filter.MonteCarloLocalizer` and their ranges.

:class:`MCLSettings` refuses, on construction and in :meth:`~MCLSettings.check`, every value out of its
range (a :class:`~workbench.core.errors.ConfigError` naming the field); the tables below give each
setting's bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from workbench.core.config import require


@dataclass(frozen=True)
class MCLSettings:
    """Settings of :class:`~.particle_filter.MonteCarloLocalizer` (metres, radians, seconds).

    Parameters
    ----------
    n_particles : int, default=2000
        Particles of the global initialization (and the fixed count when ``adaptive`` is off).
    min_particles, max_particles : int, default=300, 5000
        KLD-sampling's bounds on the count after resampling.
    kld_epsilon, kld_z : float, default=0.05, 2.33
        KLD-sampling's error bound and the normal quantile of its confidence (2.33: 99 %).
    kld_bin : tuple of float, default=(0.25, 10 degrees)
        KLD-sampling's histogram bin: position (m) and heading (rad).
    box_sigma_px : float, default=4.0
        The box coordinates' noise in pixels (plus ``box_sigma_rel`` of the box's size).
    clutter : float, default=0.01
        The likelihood of a box no instance explains (a false box), relative to a perfect match.
    motion_noise : tuple of float, default=(0.02, 0.01, 0.02, 0.01)
        ``alpha1 .. alpha4`` of Probabilistic Robotics' odometry model (rotation from rotation, rotation
        from translation, translation from translation, translation from rotation): variances per squared
        unit, so 0.01 is a standard deviation of 0.1 rad per metre, five times the drift ``lwb synth``
        writes. At (0.1, 0.05, 0.1, 0.05) each 8 cm step turned the particles by 1.5 degrees of noise,
        more than the boxes' likelihood pulls back, and the cloud spread in heading until it was declared
        lost; odometry noisier than this needs larger values (``lwb track --param
        'motion_noise=[0.1, 0.05, 0.1, 0.05]'``).
    alpha_slow, alpha_fast : float, default=0.001, 0.1
        Augmented MCL's averaging rates of the per-box likelihood; random injection when the fast
        average falls below the slow one.
    lost_spread : float, default=1.0
        Position spread (m) of the dominant mode above which there is no fix (``initializing`` /
        ``lost``).
    seed : int, default=0
        The random generator's seed: the same seed and inputs give the same track.
    box_sigma_rel : float, default=0.05
        The relative part of the box noise: this fraction of the box's width (u) or height (v).
    miss : float, default=0.7
        Likelihood factor per instance expected whole in view that explains no box (the detector's miss
        probability), in frames without boxes too. 0.05, the truth boxes' rate, let the cloud slide onto
        poses that expect nothing after a kidnap in the dark and stay ``tracking`` longer.
    adaptive : bool, default=True
        KLD-sampling; False keeps ``n_particles`` always.
    resample_ess : float, default=0.5
        Resample when the effective sample size falls below this share of the count.
    diffusion : tuple of float, default=(0.05, 2 degrees)
        Noise added every step, per square-root second: position (m) and heading (rad).
    velocity_noise : tuple of float, default=(0.5, 45 degrees)
        The constant-velocity model's noise per second (without odometry): m/s and rad/s.
    velocity_window : float, default=0.5
        Seconds of confident estimates the constant velocity is measured over.
    min_mode_weight : float, default=0.4
        The dominant mode's share of the weight that keeps a fix (``fix_weight`` makes one). A higher share
        declares the filter lost in rooms where the detector sees little, and its lost-frame estimates,
        the mode of a spreading cloud, then make most of the trajectory error (benchmarks/track_path.py;
        figures in benchmarks/RESULTS.md).
    mode_radius : float, default=2.0
        Metres: particles this close to the mode's centre are its members.
    associate : bool, default=True
        Seed particles from the association search while initializing or lost.
    associate_every : int, default=5
        Frames between association searches.
    seed_fraction : float, default=0.3
        Share of the particles that association seeds replace.
    grid_cell : float, default=0.1
        Metres: the cell of the line-of-sight and free-floor grid.
    likelihood_power : float, default=0.3
        The measurement log-likelihood is scaled by this (tempering, in (0, 1]): frames 1/30 s apart are not
        independent evidence, and counting each fully makes the cloud collapse onto one of two twins.
        Steps with odometry take this; steps without take ``likelihood_power_no_odometry``. 0.3 (with
        ``min_mode_weight`` 0.4) makes lost frames rarer, and so the ATE after the first fix smaller, on
        walks through the clinic with odometry (benchmarks/track_path.py; figures in
        benchmarks/RESULTS.md).
    likelihood_power_no_odometry : float, default=1.0
        The tempering of steps without odometry. At 0.3 the constant-velocity cloud drifted off and stayed
        confident: 81 % of the frames wrong but confident on the seed-7 walk, against 4 % at 1.0.
    anneal_ess : float, default=0.2
        While initializing or lost, the measurement is tempered so that the effective sample size stays at
        least this share of the count (0: never tempered).
    min_fix_boxes : int, default=3
        A fix (from initializing or lost) needs a frame whose boxes the mode's pose explains this many of.
    fix_weight : float, default=0.9
        ... and the mode's share of the weight at least this (``min_mode_weight`` keeps a fix).
    max_boxes : int, default=40
        The most boxes of a frame the measurement takes: those of the highest scores (its cost grows with
        the boxes times the particles; 200 boxes of one class took GB a frame). The rest are counted in
        :attr:`~.particle_filter.MonteCarloLocalizer.dropped_boxes_`.
    max_speed : float, default=3.0
        Metres per second no robot or person carrying the camera exceeds. An odometry step longer than
        ``max_speed * dt + 0.2 m`` (or not finite) is a glitch: it is skipped (the step runs without
        odometry, as if none were given), counted in
        :attr:`~.particle_filter.MonteCarloLocalizer.skipped_motion_` and flagged in the step's
        :class:`~.particle_filter.TrackState`.
    lost_after : int, default=30
        A fix is dropped (status ``lost``) after this many frames in a row with two or more boxes of
        which the estimate explains fewer than half: the boxes disagree with it, however confident the
        cloud (a cloud that re-formed 17 m off after an odometry glitch stayed ``tracking``).
    miss_min_px : tuple of float, default=(6.0, 16.0)
        The smallest box (width, height in pixels) the detector finds: instances expected smaller (from
        the range, and for a flat sign the angle it is seen at) are not counted as missed.
    miss_range : float, default=30.0
        Metres beyond which the detector finds no instance: farther ones are not counted as missed.
    fix_spread : float, default=0.3
        Metres: a fix (from initializing or lost) also needs the mode's spread at most this and
        ``lost_spread`` (which keeps it). A cloud half a metre wide over two boxes of a unique landmark
        pair is localized, but not to the ten centimetres a fix claims.
    fix_hold : float, default=1.0
        Seconds: a fix also comes from a mode that stayed a clear majority (``fix_weight``, ``fix_rival``)
        within ``fix_spread`` this long and explained every box of those frames, ``min_fix_boxes`` in
        all, when no single frame showed as many (0: single frames only).
    fix_rival : float, default=10.0
        A fix also comes from a mode holding only ``min_mode_weight`` when no other cluster holds more
        than ``1 / fix_rival`` of its weight: while searching, random injection and the seeds spread part
        of the weight thinly over the floor, which is no rival place, and a mode right to centimetres
        waited seconds at 0.4-0.9 of the weight for the ``fix_weight`` it would never reach (0: the
        ``fix_weight`` rule alone).
    lost_evidence : float, default=3.0
        A fix is dropped (status ``lost``) once the evidence against the estimate reaches this: per frame,
        at the estimate's pose, the instances expected whole in view that explain no box plus the boxes
        it explains no better than clutter, less the boxes it explains, summed over the frames and never
        below zero. A kidnapped camera that sees boxes the estimate cannot explain, or nothing where the
        estimate expects landmarks, is declared lost within a few frames; an occluded landmark or a false
        box now and then is outweighed by the boxes that are explained.
    """

    n_particles: int = 2000
    min_particles: int = 300
    max_particles: int = 5000
    kld_epsilon: float = 0.05
    kld_z: float = 2.33
    kld_bin: tuple[float, float] = (0.25, math.radians(10))
    box_sigma_px: float = 4.0
    clutter: float = 0.01
    motion_noise: tuple[float, float, float, float] = (0.02, 0.01, 0.02, 0.01)
    alpha_slow: float = 0.001
    alpha_fast: float = 0.1
    lost_spread: float = 1.0
    seed: int = 0
    box_sigma_rel: float = 0.05
    miss: float = 0.7
    adaptive: bool = True
    resample_ess: float = 0.5
    diffusion: tuple[float, float] = (0.05, math.radians(2.0))
    velocity_noise: tuple[float, float] = (0.5, math.radians(45.0))
    velocity_window: float = 0.5
    min_mode_weight: float = 0.4
    mode_radius: float = 2.0
    associate: bool = True
    associate_every: int = 5
    seed_fraction: float = 0.3
    grid_cell: float = 0.1
    likelihood_power: float = 0.3
    likelihood_power_no_odometry: float = 1.0
    anneal_ess: float = 0.2
    min_fix_boxes: int = 3
    fix_weight: float = 0.9
    max_boxes: int = 40
    max_speed: float = 3.0
    lost_after: int = 30
    miss_min_px: tuple[float, float] = (6.0, 16.0)
    miss_range: float = 30.0
    lost_evidence: float = 3.0
    fix_spread: float = 0.3
    fix_hold: float = 1.0
    fix_rival: float = 10.0

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """Refuse settings out of range (a :class:`~workbench.core.errors.ConfigError` naming the field).

        Every number must be finite and lie in its range (NaN fails every comparison, so each check is
        written as the condition that must hold). The upper bounds keep the filter's memory and time
        bounded and refuse values that make it silently wrong: ``box_sigma_px=inf`` or
        ``resample_ess=1e-300`` reported ``tracking`` 10-12 m off."""
        for name, lo, hi in _INTEGERS:
            _integer(self, name, lo, hi)
        for name in ("adaptive", "associate"):
            require(isinstance(getattr(self, name), bool), name, "be true or false", getattr(self, name))
        for name, lo, hi, lo_open, hi_open in _NUMBERS:
            _number(name, getattr(self, name), lo, hi, lo_open, hi_open)
        for name, parts in _TUPLES.items():
            _numbers(name, getattr(self, name), parts)
        require(
            self.min_particles <= self.max_particles,
            "min_particles",
            "be at most max_particles",
            self.min_particles,
        )
        require(
            self.alpha_slow < self.alpha_fast,
            "alpha_slow",
            "satisfy 0 < alpha_slow < alpha_fast <= 1",
            (self.alpha_slow, self.alpha_fast),
        )
        require(self.min_mode_weight <= self.fix_weight, "fix_weight", "lie in [min_mode_weight, 1]",
                self.fix_weight)
        require(self.min_fix_boxes <= self.max_boxes, "min_fix_boxes", "be at most max_boxes",
                self.min_fix_boxes)


# (name, lowest, highest) of the integer settings
_INTEGERS = (
    ("n_particles", 10, 100_000),
    ("min_particles", 10, 100_000),
    ("max_particles", 10, 100_000),
    ("seed", 0, 2**32 - 1),
    ("associate_every", 1, 10_000),
    ("min_fix_boxes", 1, 1000),
    ("max_boxes", 1, 1000),
    ("lost_after", 1, 100_000),
)
# (name, low, high, low open, high open) of the real settings
_NUMBERS = (
    ("kld_epsilon", 0.0, 1.0, True, True),
    ("kld_z", 0.0, 10.0, True, False),
    ("box_sigma_px", 0.0, 100.0, True, False),
    ("box_sigma_rel", 0.0, 1.0, False, False),
    ("clutter", 0.0, 1.0, True, True),
    ("miss", 0.0, 1.0, True, False),
    ("alpha_slow", 0.0, 1.0, True, False),
    ("alpha_fast", 0.0, 1.0, True, False),
    ("lost_spread", 0.0, 10.0, True, False),
    ("resample_ess", 0.1, 1.0, False, False),
    ("velocity_window", 0.0, 60.0, True, False),
    ("min_mode_weight", 0.1, 1.0, False, False),
    ("mode_radius", 0.0, 50.0, True, False),
    ("seed_fraction", 0.0, 1.0, False, True),
    ("grid_cell", 0.02, 5.0, False, False),
    ("likelihood_power", 0.01, 1.0, False, False),
    ("likelihood_power_no_odometry", 0.01, 1.0, False, False),
    ("anneal_ess", 0.0, 1.0, False, True),
    ("fix_weight", 0.1, 1.0, False, False),
    ("max_speed", 0.0, 100.0, True, False),
    ("miss_range", 0.0, 1000.0, True, False),
    ("lost_evidence", 0.0, 1000.0, True, False),
    ("fix_spread", 0.0, 10.0, True, False),
    ("fix_hold", 0.0, 600.0, False, False),
    ("fix_rival", 0.0, 1e6, False, False),
)
_TAU = 2 * math.pi
# the tuple settings: (what, low, high, low open) of each part
_TUPLES = {
    "kld_bin": (("position", 0.01, 10.0, False), ("heading", 0.0, _TAU, True)),
    "motion_noise": tuple((f"alpha{k}", 0.0, 10.0, False) for k in range(1, 5)),
    "diffusion": (("position", 0.0, 5.0, False), ("heading", 0.0, math.pi, False)),
    "velocity_noise": (("speed", 0.0, 10.0, False), ("turn rate", 0.0, _TAU, False)),
    "miss_min_px": (("width", 0.0, 10_000.0, True), ("height", 0.0, 10_000.0, True)),
}


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def _is_real(v: object) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool | np.bool_)


def _inside(v: float, lo: float, hi: float, lo_open: bool, hi_open: bool) -> bool:
    try:
        v = float(v)
    except OverflowError:  # an integer of hundreds of digits
        return False
    return (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)  # False for NaN


def _integer(settings: MCLSettings, name: str, lo: int, hi: int) -> None:
    v = getattr(settings, name)
    ok = isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_) and lo <= v <= hi
    require(ok, name, f"be an integer in [{lo}, {hi}]", v)


def _number(name: str, v: object, lo: float, hi: float, lo_open: bool, hi_open: bool) -> None:
    ok = _is_real(v) and _inside(float(v), lo, hi, lo_open, hi_open)  # type: ignore[arg-type]
    require(ok, name, f"be a finite number in {_interval(lo, hi, lo_open, hi_open)}", v)


def _numbers(name: str, v: object, parts: tuple[tuple[str, float, float, bool], ...]) -> None:
    ranges = ", ".join(f"{what} in {_interval(lo, hi, lo_open, False)}" for what, lo, hi, lo_open in parts)
    words = {2: "two", 4: "four"}[len(parts)]
    ok = isinstance(v, tuple | list) and len(v) == len(parts) and all(
        _is_real(x) and _inside(float(x), lo, hi, lo_open, False) for x, (_, lo, hi, lo_open) in zip(v, parts)
    )
    require(ok, name, f"be {words} finite numbers ({ranges})", v)
