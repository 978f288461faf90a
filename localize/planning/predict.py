"""What a single frame from each pose would give the associator: localized, ambiguous or failed, and how well.

For every pose of a batch (:func:`predict_poses`):

1. *Boxes.* The usable boxes (:mod:`.views`); fewer than two cannot fix a pose (status ``failed``, as the
   associator's), nor can two whose bound exceeds ``max_bound``, and two of which one is a large
   floor-standing landmark localize half the time (:func:`loose_pair`).
2. *Bound.* The single-frame Cramer-Rao bound of the position from those boxes' heights and centres
   (:func:`~workbench.localize.solvers.uncertainty.fisher_information` with ``f H = h d`` and the box noise
   model; the heading is estimated jointly), ``sqrt(tr)`` of its position block.
3. *Look-alikes* (:mod:`.lookalikes`): the other poses of the map from which the same classes appear at
   boxes within the noise. The frame is ``ambiguous`` when one explains every box nearly as well as the
   true pose (the associator's likelihood-ratio test), else ``ok`` (localized).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.core.camera import Camera
from workbench.core.site import Site

from ..solvers.uncertainty import ObservationModel, crlb, fisher_information
from .lookalikes import Observed, find_lookalikes
from .settings import PlanSettings
from .views import ViewModel, Views

STATUSES = ("ok", "ambiguous", "failed")
LOOSE_PAIR_SUCCESS = 0.5  # of "ok" frames of two boxes, one a bed or the like (see loose_pair)


@dataclass
class Prediction:
    """Per pose ``(P,)``: boxes usable, the bound (m, NaN where failed), its 2x2 covariance, the number of
    look-alike poses (distinct within ``ambiguity_distance``), the predicted status and the chance it is
    localized (1 for ``ok``, :data:`LOOSE_PAIR_SUCCESS` for an ``ok`` that rests on a loose pair, else 0):
    the shares the plan reports are its means."""

    X: np.ndarray
    n_boxes: np.ndarray
    bound: np.ndarray
    covariance: np.ndarray
    lookalikes: np.ndarray
    status: np.ndarray
    lookalike_at: np.ndarray  # (P, 2): the best look-alike's position, NaN where none
    p_localized: np.ndarray  # (P,): the chance that the associator localizes it (0 unless "ok")

    @property
    def localized(self) -> np.ndarray:
        return self.status == "ok"

    @property
    def ambiguous(self) -> np.ndarray:
        return self.status == "ambiguous"


def predict_poses(
    site: Site,
    camera: Camera,
    X: np.ndarray,
    settings: PlanSettings | None = None,
    *,
    model: ViewModel | None = None,
    sees: np.ndarray | None = None,
) -> Prediction:
    """The predicted outcome of one frame from each pose ``X (P, 3)`` (see the module docstring);
    ``sees (P, L)``: the line of sight when known."""
    s = PlanSettings() if settings is None else settings
    vm = ViewModel(site, camera, s) if model is None else model
    X = np.asarray(X, dtype=float).reshape(-1, 3)
    v = vm.views(X, sees=sees)
    n = v.usable.sum(1)
    P = len(X)
    bound, cov = np.full(P, np.nan), np.full((P, 2, 2), np.nan)
    status = np.full(P, "failed", dtype=object)
    count, at = np.zeros(P, dtype=np.int64), np.full((P, 2), np.nan)
    idx = np.flatnonzero(n >= 2)
    if len(idx):
        obs = observed(vm, v, idx)
        bound[idx], cov[idx] = bounds(vm, obs)
        count[idx], at[idx] = find_lookalikes(vm, obs)
        weak = ~(bound[idx] <= s.max_bound)
        status[idx] = np.where(weak, "failed", np.where(count[idx] > 0, "ambiguous", "ok"))
    p = (status == "ok").astype(float)
    p[idx] *= np.where(loose_pair(vm, v.usable[idx]), LOOSE_PAIR_SUCCESS, 1.0)
    return Prediction(X, n, bound, cov, count, status.astype(str), at, p)


def loose_pair(vm: ViewModel, usable: np.ndarray) -> np.ndarray:
    """``(K,)``: two boxes, one of them a large floor-standing landmark.

    The associator seeds its poses from pairs of boxes ranged to their nearest face; a bed's nearest face
    lies up to its half diagonal from its centre, and with a second box alone that seed was too loose to
    refine: about half such frames failed, in the ward and the planned clinic, rendered and on their own
    projected boxes (benchmarks/RESULTS.md). Their chance is :data:`LOOSE_PAIR_SUCCESS`.
    """
    return (usable.sum(1) == 2) & (usable & vm.loose).any(1)


def observed(vm: ViewModel, v: Views, idx: np.ndarray) -> Observed:
    """The usable boxes of poses ``idx`` padded to ``(K, J)`` (``ids`` -1 where none)."""
    usable = v.usable[idx]
    J = int(usable.sum(1).max())
    order = np.argsort(~usable, axis=1, kind="stable")[:, :J]  # the usable landmarks first
    take = np.take_along_axis
    valid = take(usable, order, 1)
    ids = np.where(valid, v.ids[order], -1)
    boxes = take(v.boxes[idx], order[..., None], 1)
    h, w = boxes[..., 3] - boxes[..., 1], boxes[..., 2] - boxes[..., 0]
    sh, su = vm.sigmas(h, w)
    return Observed(v.X[idx], ids, valid, h, (boxes[..., 0] + boxes[..., 2]) / 2, sh, su)


def bounds(vm: ViewModel, obs: Observed) -> tuple[np.ndarray, np.ndarray]:
    """``sqrt(tr CRLB)`` of the position and its 2x2 block, per pose, heading estimated jointly."""
    K = len(obs.X)
    out, cov = np.full(K, np.nan), np.full((K, 2, 2), np.nan)
    for k in range(K):
        m = obs.valid[k]
        L = vm.positions[obs.ids[k, m]]
        d = np.hypot(*(L - obs.X[k, :2]).T)
        model = ObservationModel(
            fH=obs.h[k, m] * d, sigma_h=obs.sigma_h[k, m], fx=vm.camera.fx, sigma_u=obs.sigma_u[k, m]
        )
        C = crlb(fisher_information(obs.X[k, :2], L, model, heading=float(obs.X[k, 2])))[:2, :2]
        if np.isfinite(C).all():
            out[k], cov[k] = float(np.sqrt(max(np.trace(C), 0.0))), C
    return out, cov
