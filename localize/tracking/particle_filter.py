"""Monte Carlo localization of a moving camera from box detections, as AMCL does with a laser.

:class:`MonteCarloLocalizer` keeps particles ``(x, y, theta)`` over the site's free floor. Each
:meth:`~MonteCarloLocalizer.step`:

1. *Motion.* Odometry (relative motion in the robot frame) moves each particle by Probabilistic Robotics'
   odometry model; without it, a constant-velocity model from the recent estimates, with larger noise. A
   small diffusion keeps the cloud alive when the robot stands still.
2. *Seeding* (only while initializing or lost, or when augmented MCL asks for injection, every
   ``associate_every`` frames with boxes). The frame's :class:`~.associator.Associator` hypotheses (the
   best pose and its ranked alternatives, from two boxes or more) and, while searching, the few poses
   that single boxes allow (sensor resetting, :mod:`.resetting`; boxes cut by the image border too)
   replace a share of the lightest particles with samples around them: the first fix comes from one
   frame instead of a random cloud over 400 m^2.
3. *Measurement.* The pixel-space box likelihood with per-particle association over look-alike instances
   (:class:`~.measurement.BoxLikelihood`); particles off the free floor are down-weighted. Frames
   without detections carry the motion model.
4. *Estimate.* The dominant mode (:func:`~.sampling.dominant_mode`), or the cluster at the previous
   estimate while it holds half the dominant one's weight: its weighted mean and covariance. Status
   ``initializing`` until the first fix, then ``tracking`` or ``lost``. A fix needs the mode to hold
   ``fix_weight`` of the weight (or ``min_mode_weight`` and ``fix_rival`` times any other cluster's) with
   a spread of at most ``fix_spread``, and its pose to explain
   ``min_fix_boxes`` of the frame's boxes, or as many over ``fix_hold`` seconds of such a mode (a cloud
   can collapse on the few particles that happen to explain one or two boxes); a fix is kept while the
   mode holds ``min_mode_weight`` and the boxes agree with it. While searching, each measurement is
   tempered so that the effective sample size stays at ``anneal_ess`` of the count; a lost cloud that
   still explains the frame is not seeded.
5. *Resampling*, only when the effective sample size ``1 / sum w^2`` falls below ``resample_ess`` of the
   particle count: low variance, the count by KLD-sampling (or fixed), and augmented MCL's random
   injection over the free floor with probability ``max(0, 1 - w_fast / w_slow)``, so a kidnapped robot
   is found again.

Bounded whatever the input: an odometry step beyond ``max_speed`` (or not finite) is skipped, a time gap
beyond :data:`MAX_GAP` without odometry restarts the search, boxes that are no detection are left out and
at most ``max_boxes`` count, a frame without a finite likelihood carries no information, and every
setting has a range; the counts are the localizer's ``dropped_boxes_``, ``skipped_motion_`` & co.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from workbench.core.camera import Camera, Pose
from workbench.core.config import require
from workbench.core.detection import Detections
from workbench.core.site import Site

from ..association.associator import Associator
from .measurement import BoxLikelihood, FrameMeasurement, LikelihoodSettings
from .resetting import single_box_candidates
from .sampling import (
    MODE_CELL,
    Mode,
    dominant_mode,
    kld_count,
    low_variance,
    mode_at,
    move_body,
    sample_free,
    sample_gaussian,
    sample_odometry,
    wrap,
)
from .settings import _TAU, MCLSettings, _inside, _is_real
from .status import StatusRules

STATUSES = ("initializing", "tracking", "lost")
OFF_FLOOR = math.log(1e-3)  # log-weight factor of a particle in a wall or outside the floor, per step
MOTION_MARGIN = 0.2  # metres an odometry step may exceed max_speed * dt by (a jittery clock, a bump)
# Seconds: across a longer gap without odometry the camera may be anywhere, so the search starts again over
# the free floor instead of diffusing the cloud over the gap (an hour's gap spread it over kilometres);
# with odometry the gap is predicted across once, its diffusion that of MAX_GAP.
MAX_GAP = 10.0
MODE_HYSTERESIS = 2.0  # another cluster must outweigh the one at the previous estimate this many times
_DEFAULTS = MCLSettings()  # frozen: one shared default (ruff's B008 sees a call in a default otherwise)


@dataclass(frozen=True)
class TrackState:
    """One step's estimate: time (s), pose (metres, radians), ``covariance (3, 3)`` over
    ``(x, y, heading)``, ``status`` (one of :data:`STATUSES`), the particle count and how many of the
    frame's detections were used (of a class the site knows). ``dropped_boxes``: the frame's boxes of known
    classes left out (beyond ``max_boxes``, or no detection: not finite, empty, far outside the image);
    ``motion_skipped``: the step's odometry was a glitch (``max_speed``) and was not applied;
    ``restarted``: a time gap longer than :data:`MAX_GAP` without odometry started the search again."""

    t: float
    x: float
    y: float
    heading: float
    covariance: np.ndarray = field(repr=False)
    status: str
    n_particles: int
    n_detections: int
    dropped_boxes: int = 0
    motion_skipped: bool = False
    restarted: bool = False

    @property
    def pose(self) -> Pose:
        return Pose(self.x, self.y, self.heading)


class MonteCarloLocalizer(StatusRules):
    """Track a camera through a site with a particle filter (see the module docstring; the status rules
    in :mod:`.status`).

    Symbols
    -------
    ``X (N, 3)``     the particles ``(x, y, theta)``; ``w (N,)`` their normalized weights
    ``L_n``          particle ``n``'s measurement likelihood (:class:`~.measurement.BoxLikelihood`)
    ``ESS``          ``1 / sum w^2``, the effective sample size
    ``l``            the frame's per-box likelihood ``(sum_n w_n L_n)^(1 / J)`` over its ``J`` boxes
    ``w_slow``, ``w_fast``  its slow and fast averages; injection probability ``max(0, 1 - w_fast / w_slow)``

    Parameters
    ----------
    site : Site
        The map: floor, walls, instances.
    camera : Camera
        The camera the detections come from.
    settings : MCLSettings
        See :class:`MCLSettings`.

    Attributes
    ----------
    position_ : ndarray (2,); heading_ : float; covariance_ : ndarray (3, 3); status_ : str
    particles_ : ndarray (N, 3); weights_ : ndarray (N,), summing to one
    state_ : TrackState, the last step's; w_slow_, w_fast_ : float or None

    Counters since :meth:`reset` (cumulative ints; ``lwb track`` reports them):

    dropped_boxes_ : int
        Boxes of known classes the measurement left out: beyond ``max_boxes`` (the lowest scores), and the
        ``rejected_boxes_``.
    rejected_boxes_ : int
        Of those, the boxes that are no detection: not finite, empty or inverted, or farther than an image
        size outside the image (one box at 1e300 made every later pose NaN).
    skipped_motion_ : int
        Odometry steps not applied: not finite, or longer than ``max_speed * dt + 0.2 m`` (a glitch).
    restarts_ : int
        Searches started again over the free floor after a time gap longer than :data:`MAX_GAP` without
        odometry.
    uninformative_frames_ : int
        Frames whose likelihood was not finite for any particle, taken as no information.
    """

    def __init__(self, site: Site, camera: Camera, settings: MCLSettings = _DEFAULTS) -> None:
        self.site = site
        self.camera = camera
        self.settings = settings
        settings.check()
        s = settings
        likelihood = LikelihoodSettings(
            box_sigma_px=s.box_sigma_px,
            box_sigma_rel=s.box_sigma_rel,
            clutter=s.clutter,
            miss=s.miss,
            min_width_px=s.miss_min_px[0],
            min_height_px=s.miss_min_px[1],
            max_range=s.miss_range,
            cell=s.grid_cell,
            max_boxes=s.max_boxes,
        )
        self.model_ = BoxLikelihood(site, camera, likelihood)
        self._instances_per_class = np.bincount(self.model_.inst_cls, minlength=len(site.classes))
        self.reset()

    # --- initialization ----------------------------------------------------------------------

    def reset(self, prior: Pose | None = None, sigma: tuple[float, float] | None = None) -> None:
        """Start again: particles uniform over the free floor (``prior`` None), or Gaussian around
        ``prior`` with ``sigma = (metres, radians)`` (default 0.5 m, 30 degrees)."""
        s = self.settings
        self.rng_ = np.random.default_rng(s.seed)
        n = s.n_particles
        if prior is None:
            self.particles_ = sample_free(self.model_.grid, n, self.rng_)
        else:
            sxy, sth = self._check_prior(prior, sigma or (0.5, math.radians(30)))
            self.particles_ = sample_gaussian(
                np.array([prior.x, prior.y, prior.theta]), sxy, sth, n, self.rng_
            )
        self.dropped_boxes_ = self.rejected_boxes_ = self.skipped_motion_ = 0
        self.restarts_ = self.uninformative_frames_ = 0
        self._start(n)

    def _check_prior(self, prior: Pose, sigma: tuple[float, float]) -> tuple[float, float]:
        """``sigma`` as two floats, once the prior lies within the site's bounds and the sigmas are in range
        (a sigma of 1e15 m, or a prior 1e5 m away, scattered the particles over kilometres)."""
        x0, y0, x1, y1 = self.site.bounds
        finite = all(_is_real(v) and math.isfinite(v) for v in (prior.x, prior.y, prior.theta))
        require(finite and x0 <= prior.x <= x1 and y0 <= prior.y <= y1, "prior",
                f"lie within the site's bounds ([{x0:g}, {x1:g}] x [{y0:g}, {y1:g}] m)", (prior.x, prior.y))
        diagonal = math.hypot(x1 - x0, y1 - y0)
        ok = isinstance(sigma, tuple | list) and len(sigma) == 2 and all(_is_real(v) for v in sigma)
        ok = ok and _inside(sigma[0], 0.0, diagonal, True, False)
        ok = ok and _inside(sigma[1], 0.0, _TAU, True, False)
        require(ok, "sigma", f"be two positive numbers: metres up to the site's diagonal ({diagonal:.4g}) "
                f"and radians up to 2 pi", sigma)
        return float(sigma[0]), float(sigma[1])

    def _start(self, n: int) -> None:
        """Uniform weights over the ``n`` particles, no estimate yet (status ``initializing``)."""
        self._logw = np.full(n, -math.log(n))
        self.weights_ = np.full(n, 1.0 / n)
        self.w_slow_: float | None = None
        self.w_fast_: float | None = None
        self.status_ = "initializing"
        self.position_, self.heading_ = np.full(2, np.nan), math.nan
        self.covariance_ = np.full((3, 3), np.nan)
        self.state_: TrackState | None = None
        self._t: float | None = None
        self._history: deque[tuple[float, np.ndarray]] = deque()
        self._since_association = self.settings.associate_every  # search on the first usable frame
        self._fixed = False
        self._unexplained = 0  # frames in a row whose boxes the estimate explains fewer than half of
        self._against = 0.0  # the evidence against the estimate (see MCLSettings.lost_evidence)
        self._steady: tuple[float, int] | None = None  # since when a search's mode is fix-like, its boxes

    # --- one step ------------------------------------------------------------------------------

    def step(self, t: float, detections: Detections | None, odometry: Pose | None = None) -> TrackState:
        """Advance to time ``t`` (seconds) with the frame's detections (None: no frame) and the relative
        motion since the previous step (``odometry``: ``x`` forward, ``y`` left, ``theta`` turned; None:
        constant velocity)."""
        require(
            _is_real(t) and math.isfinite(t) and (self._t is None or t >= self._t),
            "t",
            "be finite and not before the previous step's",
            t,
        )
        dt = 0.0 if self._t is None else float(t) - self._t
        if detections is not None and detections.class_names is None and len(detections):
            # a detector trained on the site: its class ids index the site's classes
            detections = detections.named(self.site.classes)
        s = self.settings
        skipped = odometry is not None and not self._plausible(odometry, dt)
        if skipped:
            self.skipped_motion_ += 1
            odometry = None  # the step runs as one without odometry
        restarted = odometry is None and not dt <= MAX_GAP
        if restarted:
            self._restart()
        else:
            self._predict(min(dt, MAX_GAP), odometry)
        frame = self.model_.frame(detections)
        self.rejected_boxes_ += frame.rejected
        self.dropped_boxes_ += frame.rejected + frame.capped
        self._since_association += 1
        raw = self._seed_unless_explained(detections, frame) if len(frame) and self._wants_seeds() else None
        # odometry constrains the particles between frames, and frames are not independent evidence; with
        # constant velocity only, the measurement must hold the cloud on its own
        power = s.likelihood_power if odometry is not None else s.likelihood_power_no_odometry
        # no frame (None) is no measurement; a frame without boxes is one: nothing where landmarks were
        # expected (the miss term)
        if raw is None:
            raw = (self.model_.log_likelihood(self.particles_, frame) if detections is not None
                   else np.zeros(len(self.particles_)))
        loglik = power * raw
        if not np.isfinite(loglik).all():  # no particle's value can be trusted: no information
            self.uninformative_frames_ += 1
            loglik = np.zeros(len(self.particles_))
        free = self.model_.grid.is_free(self.particles_[:, :2])
        loglik = loglik + np.where(free, 0.0, OFF_FLOOR)
        if len(frame):
            self._update_averages(loglik, len(frame))
        loglik = loglik * self._tempering(loglik)
        self._logw = self._logw + loglik
        self._normalize()
        self._estimate(t, frame, detections is not None, power)
        dropped = frame.rejected + frame.capped
        self.state_ = replace(self.state_, dropped_boxes=dropped, motion_skipped=skipped, restarted=restarted)
        if 1.0 / float(np.sum(self.weights_**2)) < self.settings.resample_ess * len(self.particles_):
            self._resample()
        self._t = float(t)
        return self.state_

    def _plausible(self, odometry: Pose, dt: float) -> bool:
        """The odometry is finite and no longer than ``max_speed * dt`` plus :data:`MOTION_MARGIN`: one
        glitch of 1000 m otherwise moved every particle off the map, and a cloud re-formed 17 m off was
        reported ``tracking`` for 164 frames."""
        values = (odometry.x, odometry.y, odometry.theta)
        if not all(_is_real(v) and math.isfinite(v) for v in values):
            return False
        return math.hypot(odometry.x, odometry.y) <= self.settings.max_speed * dt + MOTION_MARGIN

    def _restart(self) -> None:
        """After a long time gap: the particles uniform over the free floor again, the search restarted
        (status ``lost`` once there was a fix), the averages and the velocity forgotten."""
        s = self.settings
        self.restarts_ += 1
        self.particles_ = sample_free(self.model_.grid, s.n_particles, self.rng_)
        fixed = self._fixed
        self._start(s.n_particles)
        self._fixed = fixed

    def _predict(self, dt: float, odometry: Pose | None) -> None:
        """Move the particles by the odometry (or ``dt`` seconds of constant velocity) and diffuse them over
        ``dt`` seconds (at most :data:`MAX_GAP`)."""
        s, X, rng = self.settings, self.particles_, self.rng_
        if odometry is not None:
            X = sample_odometry(X, (odometry.x, odometry.y, odometry.theta), s.motion_noise, rng)
        elif dt > 0:
            v = self._velocity()
            motion = np.tile(v * dt, (len(X), 1))
            motion[:, :2] += rng.normal(0.0, s.velocity_noise[0] * dt, (len(X), 2))
            motion[:, 2] += rng.normal(0.0, s.velocity_noise[1] * dt, len(X))
            X = move_body(X, motion)
        if dt > 0:
            root = math.sqrt(dt)
            X = X.copy() if X is self.particles_ else X
            X[:, :2] += rng.normal(0.0, s.diffusion[0] * root, (len(X), 2))
            X[:, 2] = wrap(X[:, 2] + rng.normal(0.0, s.diffusion[1] * root, len(X)))
        self.particles_ = X

    def _velocity(self) -> np.ndarray:
        """``(forward, left, turn)`` per second from the confident estimates of the last window."""
        h = self._history
        if len(h) < 2 or h[-1][0] - h[0][0] < self.settings.velocity_window / 2:
            return np.zeros(3)
        (t0, a), (t1, b) = h[0], h[-1]
        c, s_ = math.cos(a[2]), math.sin(a[2])
        dx, dy = b[0] - a[0], b[1] - a[1]
        rel = np.array([c * dx + s_ * dy, -s_ * dx + c * dy, float(wrap(np.array(b[2] - a[2])))])
        return rel / (t1 - t0)

    # --- seeding from the association search ---------------------------------------------------

    def _inject_probability(self) -> float:
        if self.w_slow_ is None or self.w_fast_ is None or self.w_slow_ <= 0:
            return 0.0
        return max(0.0, 1.0 - self.w_fast_ / self.w_slow_)

    def _wants_seeds(self) -> bool:
        s = self.settings
        if not s.associate or s.seed_fraction <= 0 or self._since_association < s.associate_every:
            return False
        return self.status_ != "tracking" or self._inject_probability() > 0.1

    def _seed_unless_explained(self, detections: Detections, frame: FrameMeasurement) -> np.ndarray | None:
        """:meth:`_seed`, unless the cloud is a lost fix's that still explains the frame; then the cloud's
        log-likelihood of the frame, computed for that check (the particles stay as they are)."""
        if self.status_ == "lost":
            loglik, explained = self.model_.scores(self.particles_, frame)
            if self._cloud_explains(frame, explained):
                return loglik
        self._seed(detections, frame)
        return None

    def _seed(self, detections: Detections, frame: FrameMeasurement) -> None:
        """Replace the lightest particles by samples around the association search's hypotheses (two
        boxes or more) and, while searching, the poses single boxes allow (:mod:`.resetting`), half and
        half when both have some."""
        self._since_association = 0
        sources = []
        if len(frame) >= 2:
            fit = Associator(self.site, self.camera).fit(
                detections.take(frame.order), image_size=self.camera.image_size
            )
            if fit.status_ != "failed" and fit.alternatives_:
                sources.append((np.array([a[0] for a in fit.alternatives_], dtype=float),
                                np.array([a[2] for a in fit.alternatives_], dtype=float)))
        if self.status_ != "tracking":
            poses, score = single_box_candidates(self.model_, frame, self.camera, self.rng_)
            if len(poses):
                sources.append((poses, self.settings.likelihood_power * score))
        if not sources:
            return
        n = round(self.settings.seed_fraction * len(self.particles_))
        poses = np.vstack([p for p, _ in sources])
        share = np.concatenate([np.exp(v - v.max()) / np.exp(v - v.max()).sum() for _, v in sources])
        counts = self.rng_.multinomial(n, share / share.sum())
        seeds = np.vstack(
            [sample_gaussian(p, 0.15, math.radians(4.0), k, self.rng_) for p, k in zip(poses, counts)]
        )
        lightest = np.argsort(self._logw, kind="stable")[: len(seeds)]
        self.particles_ = self.particles_.copy()
        self.particles_[lightest] = seeds
        # a seed competes as an average particle: the measurement update that follows decides
        self._logw[lightest] = (
            float(np.log(np.mean(np.exp(self._logw - self._logw.max())))) + self._logw.max()
        )
        self._normalize()

    # --- weights, estimate, resampling ----------------------------------------------------------

    def _update_averages(self, loglik: np.ndarray, n_boxes: int) -> None:
        a = loglik + np.log(np.maximum(self.weights_, 1e-300))
        top = float(a.max())
        l_frame = math.exp((top + math.log(float(np.exp(a - top).sum()))) / n_boxes)
        s = self.settings
        if self.w_slow_ is None or self.w_fast_ is None:
            self.w_slow_ = self.w_fast_ = l_frame
            return
        self.w_slow_ += s.alpha_slow * (l_frame - self.w_slow_)
        self.w_fast_ += s.alpha_fast * (l_frame - self.w_fast_)

    def _tempering(self, loglik: np.ndarray) -> float:
        """``beta``: 1 while tracking; else the largest in (0, 1] that keeps the effective sample size at
        ``anneal_ess`` of the count, so that one frame's few boxes do not put all the weight on the handful
        of particles of a random global cloud that happen to explain them (the cloud would collapse on one
        of many places that look alike, and call it a fix); the evidence then accumulates over frames."""
        s = self.settings
        if self.status_ == "tracking" or s.anneal_ess <= 0:
            return 1.0
        target = s.anneal_ess * len(loglik)

        def ess(beta: float) -> float:
            a = self._logw + beta * loglik
            w = np.exp(a - a.max())
            return float(w.sum() ** 2 / (w * w).sum())

        if ess(1.0) >= target:
            return 1.0
        lo, hi = 0.0, 1.0
        for _ in range(12):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if ess(mid) >= target else (lo, mid)
        return lo

    def _normalize(self) -> None:
        top = float(self._logw.max())
        if not math.isfinite(top):  # never NaN weights: with no usable value, every particle is as likely
            self._logw = np.zeros(len(self._logw))
            top = 0.0
        w = np.exp(self._logw - top)
        total = float(w.sum())
        self.weights_ = w / total
        self._logw = np.log(np.maximum(self.weights_, 1e-300))

    def _estimate(self, t: float, frame: FrameMeasurement, measured: bool = True, power: float = 1.0) -> None:
        s, n_boxes = self.settings, len(frame)
        mode = self._mode()
        confident = mode.weight >= s.min_mode_weight and mode.spread <= s.lost_spread
        if self.status_ != "tracking":
            confident = confident and self._fix_found(t, mode, frame, measured)
        if confident and self.status_ == "tracking":
            confident = self._boxes_agree(mode.pose, frame, measured)
        self._fixed |= confident
        self._steady = None if confident else self._steady
        self._unexplained = self._unexplained if confident else 0
        self._against = self._against if confident else 0.0
        self.status_ = "tracking" if confident else ("lost" if self._fixed else "initializing")
        self.position_, self.heading_ = mode.pose[:2].copy(), float(mode.pose[2])
        # the tempered likelihood (``power``) widens the cloud by ``1 / power`` in variance over frames the
        # measurement dominates: the reported covariance takes that back. The step's diffusion is not added:
        # the cloud already carries it, and the sum was wider than the error (benchmarks/RESULTS.md, NEES)
        self.covariance_ = mode.covariance * power
        if confident:
            self._history.append((t, mode.pose.copy()))
            while self._history and t - self._history[0][0] > s.velocity_window:
                self._history.popleft()
        else:
            self._history.clear()
        self.state_ = TrackState(
            t,
            float(mode.pose[0]),
            float(mode.pose[1]),
            float(mode.pose[2]),
            self.covariance_,
            self.status_,
            len(self.particles_),
            n_boxes,
        )

    def _mode(self) -> Mode:
        """The dominant mode, unless the cluster around the previous estimate holds at least
        1 / :data:`MODE_HYSTERESIS` of its weight: a cloud spread over a corridor of look-alikes has
        clusters of nearly equal weight, and taking the heaviest one each frame would jump the estimate
        metres back and forth."""
        s = self.settings
        mode = dominant_mode(self.particles_, self.weights_, MODE_CELL, s.mode_radius)
        if not np.isfinite(self.position_).all():
            return mode
        previous = np.array([*self.position_, self.heading_])
        if math.dist(mode.pose[:2], previous[:2]) <= s.mode_radius:
            return mode
        here = mode_at(self.particles_, self.weights_, previous, s.mode_radius)
        return here if here.weight * MODE_HYSTERESIS >= mode.weight else mode

    def _resample(self) -> None:
        s, rng = self.settings, self.rng_
        if s.adaptive:
            drawn = self.particles_[low_variance(self.weights_, s.max_particles, rng)]
            drawn = drawn[rng.permutation(len(drawn))]  # KLD-sampling counts bins in random draw order
            # while searching, never fewer than the initial count: few particles drift onto one of two twins
            lo = s.min_particles if self.status_ == "tracking" else max(s.min_particles, s.n_particles)
            n = kld_count(drawn, s.kld_bin, s.kld_epsilon, s.kld_z, min(lo, s.max_particles), s.max_particles)
            X = drawn[:n]
        else:
            X = self.particles_[low_variance(self.weights_, s.n_particles, rng)]
        p = self._inject_probability()
        k = int(rng.binomial(len(X), p)) if p > 0 else 0
        if k:
            X = X.copy()
            X[rng.choice(len(X), k, replace=False)] = sample_free(self.model_.grid, k, rng)
        self.particles_ = X
        self._logw = np.full(len(X), -math.log(len(X)))
        self.weights_ = np.full(len(X), 1.0 / len(X))
