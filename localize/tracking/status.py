"""The status rules of :class:`~.particle_filter.MonteCarloLocalizer`: when a search ends in a fix, when
a fix is kept, when it is dropped (``lost``), and when a lost cloud needs no seeds.

:class:`StatusRules` is a mixin: it reads the localizer's settings, likelihood model, particles and
weights, and keeps the state of these rules between steps (``_steady``: since when a search's mode has
been fix-like, and the boxes it explained; ``_unexplained``: frames in a row whose boxes the estimate
explains fewer than half of; ``_against``: the accumulated evidence against the estimate). Symbols of
:class:`~.particle_filter.MonteCarloLocalizer`.
"""

from __future__ import annotations

import numpy as np

from .measurement import BoxLikelihood, FrameMeasurement
from .sampling import MODE_CELL, Mode, dominant_mode
from .settings import MCLSettings

EVIDENCE_PARTICLES = 64  # the heaviest particles whose evidence decides whether a fix is kept
EXPLAINED_SHARE = 0.25  # of the weight on poses that explain a frame: a lost cloud needs no seeds


class StatusRules:
    """Fix, keep, lose: the rules (see the module docstring), mixed into the localizer."""

    settings: MCLSettings
    model_: BoxLikelihood
    particles_: np.ndarray
    weights_: np.ndarray
    status_: str
    _instances_per_class: np.ndarray
    _steady: tuple[float, int] | None
    _unexplained: int
    _against: float

    def _cloud_explains(self, frame: FrameMeasurement, explained: np.ndarray | None = None) -> bool:
        """True when a lost fix's cloud, moved by the motion model, still explains the frame: particles
        holding :data:`EXPLAINED_SHARE` of the weight explain all its boxes (all but one in four of
        four or more; ``explained``: each particle's count, when known). Seeds from the boxes would then
        only add the look-alike poses that explain them as well (the corridor's other doors), and the
        estimate could jump onto one of them while the cloud, wider after a stretch without landmarks, is
        right."""
        if self.status_ != "lost":
            return False
        n = len(frame)
        if explained is None:
            explained = self.model_.explained(self.particles_, frame)
        return float(self.weights_ @ (explained >= n - n // 4)) >= EXPLAINED_SHARE

    def _heaviest(self) -> tuple[np.ndarray, np.ndarray]:
        """The :data:`EVIDENCE_PARTICLES` heaviest particles (evenly spaced ones when the weights are
        equal) and their normalized weights."""
        n = len(self.particles_)
        if np.ptp(self.weights_) == 0:
            pick = np.unique(np.linspace(0, n - 1, min(n, EVIDENCE_PARTICLES)).astype(np.int64))
        else:
            pick = np.argsort(-self.weights_, kind="stable")[:EVIDENCE_PARTICLES]
        return pick, self.weights_[pick] / self.weights_[pick].sum()

    def _fix_found(self, t: float, mode: Mode, frame: FrameMeasurement, measured: bool) -> bool:
        """Whether a search ends in a fix. The mode must be a clear majority (:meth:`_clear`: two
        look-alike places drift from 50/50 to 60/40 by resampling alone) within ``fix_spread``, and
        explain boxes, not only be a cloud that collapsed on a few of them: the frame's
        ``min_fix_boxes`` (see :meth:`_fix_boxes`), or as many over the last ``fix_hold`` seconds in which
        the mode stayed so and explained every box it was shown: along a corridor most frames show one
        or two boxes, and a camera found again would otherwise wait for a frame of three."""
        s = self.settings
        if not (self._clear(mode) and mode.spread <= s.fix_spread):
            self._steady = None
            return False
        explained = int(self.model_.explained(mode.pose[None], frame)[0]) if len(frame) else 0
        if explained >= self._fix_boxes(frame):
            return True
        # single frames only, or a box the mode cannot explain: the wait starts again
        if s.fix_hold <= 0 or (measured and explained < len(frame)):
            self._steady = None
            return False
        since, boxes = self._steady if self._steady is not None else (t, 0)
        self._steady = (since, boxes + explained)
        return t - since >= s.fix_hold and boxes + explained >= s.min_fix_boxes

    def _clear(self, mode: Mode) -> bool:
        """Whether ``mode`` is a clear majority: ``fix_weight`` of the weight, or ``min_mode_weight``
        with no other cluster (the heaviest beyond ``mode_radius``) above ``1 / fix_rival`` of it."""
        s = self.settings
        if mode.weight >= s.fix_weight:
            return True
        if s.fix_rival <= 0 or mode.weight < s.min_mode_weight:
            return False
        X, w = self.particles_, self.weights_
        out = (X[:, 0] - mode.pose[0]) ** 2 + (X[:, 1] - mode.pose[1]) ** 2 > s.mode_radius**2
        if not out.any():
            return True
        rival = dominant_mode(X[out], w[out], MODE_CELL, s.mode_radius)
        return rival.weight * float(w[out].sum()) * s.fix_rival <= mode.weight

    def _fix_boxes(self, frame: FrameMeasurement) -> int:
        """The boxes a fix must explain: ``min_fix_boxes``, or at most two when every box of the frame is
        of a class with one instance on the site. Three guard against twin rooms of look-alikes; two boxes
        that name their landmarks leave no twin (on a site of unique classes most frames show one or two
        landmarks, and three kept the filter searching)."""
        if len(frame) and bool((self._instances_per_class[frame.cls] == 1).all()):
            return min(2, self.settings.min_fix_boxes)
        return self.settings.min_fix_boxes

    def _evidence_against(self, frame: FrameMeasurement) -> float:
        """The frame's evidence against the cloud (see ``lost_evidence``): over its heaviest
        :data:`EVIDENCE_PARTICLES` particles after the update (evenly spaced ones when the weights are
        equal), the weighted mean of the instances expected but missed plus the unexplained boxes less
        the explained ones. The heaviest particles, not the mode's pose alone: a degree off in heading,
        that explains no far box. (Taken before the update, over the diffused prior, it declared good
        fixes lost.)"""
        pick, w = self._heaviest()
        explained, _, missed = self.model_.evidence(self.particles_[pick], frame)
        return float(w @ (missed + len(frame) - 2 * explained))

    def _boxes_agree(self, pose: np.ndarray, frame: FrameMeasurement, measured: bool = True) -> bool:
        """False once ``lost_after`` frames in a row with two or more boxes had fewer than half of them
        explained by the estimate, or once the evidence against it reaches ``lost_evidence``: a cloud that
        is confident but wrong must not stay ``tracking``."""
        if len(frame) >= 2:
            explains = 2 * int(self.model_.explained(pose[None], frame)[0]) >= len(frame)
            self._unexplained = 0 if explains else self._unexplained + 1
        if measured:  # no frame is no evidence
            self._against = max(0.0, self._against + self._evidence_against(frame))
        if self._unexplained >= self.settings.lost_after or self._against >= self.settings.lost_evidence:
            self._unexplained, self._against = 0, 0.0
            return False
        return True
