"""Data association: which instance of a repeated landmark class each box sees, and the pose that follows.

A building has many identical exit signs, beds and sanitizers; the detector names the class, not the
instance. :class:`Associator` searches for the assignment of one frame's boxes to the site's instances
together with the pose, scores each hypothesis with the pixel-space likelihood of
:class:`~.solvers.pixel.PixelMLE` (box heights and box centres, in pixels) plus a clutter term, and
reports the best pose, its ranked alternatives and whether the frame is ambiguous.

The search, in three stages (the symbols are the class docstring's):

1. *Rows.* Each box is ranged once to its nearest face (:func:`~.boxes.range_boxes`, ``offset="none"``)
   and read as every instance of its class: a row ``(j, i)``. The centre offset and the pinhole's bias
   (a box below the camera spans the top face too) depend on the viewing direction, unknown yet: the rows
   count them as loose range noise, used only to seed and pre-gate (:mod:`.hypotheses`).
2. *Minimal sets.* Every pair of rows of two detections and two instances fixes a pose (2D rigid
   alignment of the camera-frame points ``D_j (cos b_j, sin b_j)`` to the instances, its ranges and
   bearings then corrected by projecting the instances from it); the pairs whose inter-instance distance
   does not match the boxes' are dropped before any pose is computed. Poses off the free floor (walls and
   floor-standing landmarks included) or outside the prior's gate are dropped. Each remaining pose assigns
   every detection to its cheapest admissible row or to clutter: a row is admissible when the instance,
   its eight corners projected from the pose, gives a box whose height and centre are within ``t`` sigmas
   of the measured one, a flat (wall-mounted) instance faces the camera and, for the best few poses, the
   instance is in the line of sight past the walls.
3. *Refinement.* The best few distinct poses are assigned one-to-one and refined, all at once (damped
   Gauss-Newton, soft-L1 as :class:`~.solvers.pixel.RangeBearing`, batched by :mod:`.refine`)
   on the pixel model of :class:`~.solvers.pixel.RangeBearing` (heights ``h = k / d``, centres
   ``u = cx - fx tan b``),
   linearised at the pose so that there its residuals are the projected ones (``k = h^ d``); reassigned,
   relinearised and refined again until both settle, then deduplicated within ``ambiguity_distance`` and
   ranked by cost. The best one is polished (Gauss-Newton to convergence); on a site whose classes
   are unique, its boxes are instead ranged as :func:`~.boxes.observations_from_boxes` ranges them
   and its pose refit on them by ``least_squares``, so that such sites get the answer of the plain
   solvers without association.

The status is ``"ambiguous"`` when a hypothesis farther than ``ambiguity_distance`` from the best explains
the boxes almost as well (a likelihood ratio below ``ambiguity_ratio``), ``"failed"`` when no pose can be
fixed (fewer than two usable boxes, no hypothesis left), else ``"ok"``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from workbench.core.camera import Camera, Pose
from workbench.core.config import require
from workbench.core.detection import DetectedBox
from workbench.core.site import Site

from ..observations import Observation, observations_to_arrays
from ..ranging.boxes import range_boxes, to_observation
from ..ranging.types import RangedBox, RangingSettings
from ..solvers.base import wrap_angle
from ..solvers.pixel import PixelModel, robust
from .cut import cut_row, name_cut_boxes
from .exact import refine_exact
from .hypotheses import (
    SEARCH_SLACK,
    Rows,
    assign_one,
    build_rows,
    detection_costs,
    linearised,
    pair_hypotheses,
    prior_cost,
    ring_hypotheses,
    row_costs,
    row_observation,
    sight_points,
    spread,
    with_prior,
)
from .refine import FreeFloor, gauss_newton_batch, linearised_batch
from .settings import AssociationSettings

STATUSES = ("ok", "ambiguous", "failed")
SEARCH_SPREAD = 0.5  # of ambiguity_distance: how far apart the poses sent to the line-of-sight test are
MAX_ROUNDS = 4  # assign / refine rounds per hypothesis (two usually settle it)
SETTLED = 1e-3  # metres and radians: a refit that moves less has converged (the last one polishes)
RESEARCH_RANGE, RESEARCH_BEARING = 0.05, 0.01  # relative, radians: the ranges and bearings a fit gives
POLISH_STEPS = 30  # Gauss-Newton steps at most for the best pose (five or six usually converge)


class _Failed(Exception):
    """Ends a fit with status ``failed``; :meth:`Associator.fit` turns it into attributes."""


@dataclass
class _Hypothesis:
    x: np.ndarray  # (x, y, theta)
    chosen: np.ndarray  # (U,) row per usable detection, -1 for clutter
    cost: float
    J: np.ndarray | None = None  # the final fit's loss-weighted Jacobian


class Associator:
    """Assign one frame's boxes to site instances and fit the pose (see the module docstring).

    Symbols
    -------
    ``j``, ``i``           a detection of the frame; an instance of the site (a landmark with an ``id``)
    ``p = (x, y)``, ``theta``  camera position (metres) and heading (radians, counter-clockwise from +x)
    ``h_j``, ``b_j``       box height (px) and bearing (radians, positive left) of detection ``j``
    ``u_j``                its box centre column (px); ``sigma_h``, ``sigma_u`` their noise (px, the ranging
                           settings' noise model)
    ``D_j``                its pinhole range to the centre (m): loose, to seed the minimal pairs only
    ``l_i``, ``d_i``       instance ``i``'s floor position and ``||p - l_i||``
    ``h^_i``, ``u^_i``     the height and centre column of instance ``i``'s box from ``(p, theta)``: its eight
                           corners projected through the camera
    ``r_ji``               the pixel residuals of detection ``j`` read as instance ``i``: height
                           ``(h_j - h^_i) / sigma_h`` and centre ``(u_j - u^_i) / sigma_u``, the residuals of
                           :class:`~workbench.localize.solvers.pixel.RangeBearing` (``h^ = k / d`` there)
    ``t``                  ``gate_sigma``: a row is admissible when both residuals are within ``t``
    ``c = 2 t^2``          the cost of a detection explained by no instance (clutter)
    ``a(j)``               the assignment: an instance, or clutter; one-to-one
    ``C``                  a hypothesis' cost ``sum_j min(|r_j,a(j)|^2, c)`` plus the prior's
                           ``|p - p0|^2 / sigma_xy^2 + (theta - theta0)^2 / sigma_theta^2``; its
                           log-likelihood is ``-C / 2`` up to a constant shared by all hypotheses
    ``Lambda_k``           hypothesis ``k``'s log-likelihood ratio to the best, ``-(C_k - C_best) / 2 <= 0``

    Parameters
    ----------
    site : Site
        The building: instances (any number per class), floor, walls.
    camera : Camera
        The camera that took the frame (intrinsics, mount height, pitch).
    settings : AssociationSettings or None, default=None
        The gate, the ambiguity test, the hypotheses kept and the robust loss; None: the defaults.
    prior : tuple or None, default=None
        ``(x, y, heading, sigma_xy, sigma_heading)`` in metres and radians (``heading`` None: position
        only): a Gaussian term in ``C``, and hypotheses beyond ``t`` sigmas of it are dropped.
    ranging : RangingSettings or None, default=None
        How boxes are ranged: the noise model (``sigma_h``, ``sigma_u`` and their relative parts), the gates,
        and on a site of unique classes the final fit's centre offset; None is the default settings.
        Duplicate boxes of a class are kept and unknown classes gated, whatever it says.

    Attributes
    ----------
    position_ : ndarray (2,); heading_ : float or None; covariance_ : ndarray (3, 3) over (x, y, theta)
    assignment_ : list, per detection, the instance id it sees, or None (clutter, gated, unknown class)
    alternatives_ : list of ``((x, y, theta), assignment, Lambda)``, best first (``Lambda = 0``)
    status_ : one of :data:`STATUSES`; message_ : str; flags_ : list of str
    observations_ : the observations of the final fit (``landmark`` = instance id)
    ranged_ : every box ranged to its nearest face as the class's template (``offset="none"``), gated ones too
    n_hypotheses_ : poses that survived the floor, wall and prior pruning
    """

    def __init__(
        self,
        site: Site,
        camera: Camera,
        *,
        settings: AssociationSettings | None = None,
        prior: Sequence[float | None] | None = None,
        ranging: RangingSettings | None = None,
    ) -> None:
        self.site = site
        self.camera = camera
        self.settings = settings
        self.prior = prior
        self.ranging = ranging
        a = AssociationSettings() if settings is None else settings
        self.gate_sigma, self.ambiguity_ratio, self.ambiguity_distance = (
            a.gate_sigma, a.ambiguity_ratio, a.ambiguity_distance
        )
        self.max_hypotheses, self.loss, self.f_scale = a.max_hypotheses, a.loss, a.f_scale

    def get_params(self, deep: bool = False) -> dict[str, Any]:
        names = ("site", "camera", "settings", "prior", "ranging")
        return {n: getattr(self, n) for n in names}

    def __repr__(self) -> str:
        shown = {k: v for k, v in self.get_params().items() if k not in ("site", "camera")}
        args = ", ".join(f"{k}={v!r}" for k, v in shown.items())
        return f"Associator(site={self.site.name!r}, camera={self.camera.name!r}, {args})"

    # --- fitting -------------------------------------------------------------------------------

    def fit(
        self, detections: Iterable[DetectedBox], *, image_size: tuple[int, int] | None = None
    ) -> Associator:
        """Associate one frame's detections (a :class:`~workbench.core.detection.Detections` or any
        :class:`DetectedBox` rows) and fit the pose; failure is a status, not an exception."""
        self._validate_params()
        dets = list(detections)
        self.position_, self.heading_ = np.full(2, np.nan), None
        self.covariance_ = np.full((3, 3), np.nan)
        self.assignment_: list[str | None] = [None] * len(dets)
        self.alternatives_: list[tuple[tuple[float, float, float], list[str | None], float]] = []
        self.observations_: list[Observation] = []
        self.ranged_: list[RangedBox] = []
        self.flags_: list[str] = []
        self.n_hypotheses_ = 0
        self.status_, self.message_ = "ok", ""
        try:
            self._fit(dets, image_size)
        except _Failed as failure:
            self.status_, self.message_ = "failed", f"Associator: {failure}"
            self.position_, self.heading_ = np.full(2, np.nan), None
        return self

    @property
    def pose_(self) -> tuple[float, float, float | None]:
        return float(self.position_[0]), float(self.position_[1]), self.heading_

    def _validate_params(self) -> None:
        if self.prior is not None:
            p = tuple(self.prior)
            require(len(p) == 5, "prior", "be (x, y, heading, sigma_xy, sigma_heading)", self.prior)
            require(p[3] is not None and p[3] > 0, "prior", "have a positive sigma_xy", self.prior)
            require(
                p[2] is None or (p[4] is not None and p[4] > 0),
                "prior",
                "have a positive sigma_heading where it has a heading",
                self.prior,
            )
        self._prepare()

    def _prepare(self) -> None:
        """What depends on the site only, once per site: instances per class, the ranging site."""
        if getattr(self, "_prepared_for", None) is self.site:
            return
        site = self.site
        self._instances = {
            c: np.array([k for k, lm in enumerate(site.landmarks) if lm.class_name == c], int)
            for c in site.classes
        }
        # ranging needs one landmark per class name: every instance of a class has its size
        templates = tuple(replace(site.instances(c)[0], id=c) for c in site.classes)
        # the plain ranging and solvers, unchanged, where every class is one instance named after it
        self._plain = site.unique_classes and all(lm.id == lm.class_name for lm in site.landmarks)
        self._template = (
            site if self._plain else Site(site.name, site.floor, templates, site.units, site.wall_height)
        )
        self._corners = np.array([lm.corners() for lm in site.landmarks], dtype=float).reshape(-1, 8, 3)
        self._sight = sight_points(site.landmarks)
        self._free = FreeFloor.from_site(site)
        self._prepared_for = site

    def _settings(self, offset: str | None) -> RangingSettings:
        s = replace(self.ranging or RangingSettings(), duplicates="keep", unknown_classes="gate")
        return s if offset is None else replace(s, offset=offset)

    def _fit(self, dets: list[DetectedBox], image_size: tuple[int, int] | None) -> None:
        ranged = range_boxes(dets, self.camera, self._template, self._settings("none"), image_size=image_size)
        self.ranged_ = ranged
        size = tuple(image_size or self.camera.image_size)
        rows = build_rows(
            [cut_row(r, self.camera, self._template, self._settings("none"), size) for r in ranged],
            self.site, self.camera, self._instances, self._settings("none"),
            self._corners, self._sight, size,
        )
        if len(rows.starts) < 2:
            raise _Failed(
                f"{len(rows.starts)} usable detection(s) of {len(dets)}: two boxes with a range "
                "and a bearing are needed to fix a pose"
            )
        refined, unsettled = self._refine_all(rows, self._search(rows))
        ranked = self._rank(refined)
        if not ranked:
            raise _Failed(f"no pose hypothesis survives the gates ({self.n_hypotheses_} tried)")
        if rows.uses_cut(ranked[0].chosen):
            ranked, unsettled = self._look_again(rows, ranked, unsettled)
        best = ranked[0]
        self.alternatives_ = [
            (self._pose(h.x), self._ids(rows, h.chosen, len(dets)), -(h.cost - best.cost) / 2) for h in ranked
        ]
        self._final(dets, rows, best, image_size)
        self._assign_cut(dets)
        whole = bool((~rows.cut[best.chosen[best.chosen >= 0]].any(1)).any())
        self._set_status(whole, self._unsettled_rivals(unsettled, best.cost))

    # --- search --------------------------------------------------------------------------------

    def _costs(
        self, rows: Rows, P: np.ndarray, TH: np.ndarray, walls: bool, loose: bool = False
    ) -> np.ndarray:
        """``(H, R)``: each row's chi-square where it is admissible, else inf (walls: line of sight too;
        loose: with the noise a minimal pair's pose adds)."""
        slack = SEARCH_SLACK if loose else (0.0, 0.0)
        return row_costs(rows, self.camera, P, TH, self.gate_sigma, self.site if walls else None, slack)

    def _search(self, rows: Rows) -> list[_Hypothesis]:
        """Minimal pairs -> pruned poses -> the best few distinct ones, walls included."""
        S, P, TH = pair_hypotheses(rows, self.camera, self.gate_sigma)
        if rows.cut.any():
            S2, P2, TH2 = ring_hypotheses(rows, self.camera, self.gate_sigma, self._free)
            S, P, TH = np.concatenate([S, S2]), np.concatenate([P, P2]), np.concatenate([TH, TH2])
        prior = prior_cost(self.prior, P, TH, self.gate_sigma)
        keep = np.isfinite(prior)
        if len(P):  # on the floor, off the walls, outside floor-standing landmarks
            keep &= self._free(P)
        S, P, TH, prior = S[keep], P[keep], TH[keep], prior[keep]
        self.n_hypotheses_ = len(P)
        if not len(P):
            return []
        clutter = self._clutter()
        total = detection_costs(self._costs(rows, P, TH, False, True), rows.starts, clutter).sum(1) + prior
        order = np.argsort(total, kind="stable")
        picked = spread(P, order, SEARCH_SPREAD * self.ambiguity_distance, 4 * self.max_hypotheses)
        S, P, TH, prior = S[picked], P[picked], TH[picked], prior[picked]
        cost_rows = self._costs(rows, P, TH, True, True)
        total = detection_costs(cost_rows, rows.starts, clutter).sum(1) + prior
        order = np.argsort(total, kind="stable")
        # worth refining: distinct, and within two clutter terms of the best (one box fewer explained)
        order = order[total[order] <= total[order[0]] + 2 * clutter]
        picked = spread(P, order, self.ambiguity_distance, self.max_hypotheses)
        return [
            _Hypothesis(np.array([P[k, 0], P[k, 1], TH[k]]), self._seed_rows(rows, cost_rows[k], S[k]),
                        float(total[k]))
            for k in picked
        ]

    def _look_again(
        self, rows: Rows, ranked: list[_Hypothesis], unsettled: list[_Hypothesis]
    ) -> tuple[list[_Hypothesis], list[_Hypothesis]]:
        """The search again, its boxes' ranges and bearings read from the best pose's fit, for an answer
        that rests on a cut box: such a box's own range and bearing are loose, and its minimal pairs
        can miss poses (a twin room's) that the fitted ones find. Both searches' hypotheses, ranked, and
        both searches' unsettled ones (:meth:`_refine_all`)."""
        best, n = ranked[0], self.n_hypotheses_
        sharp = {k: np.array(getattr(rows, k), dtype=float) for k in ("D", "sigma_D", "b", "sigma_b")}
        group = rows.detection_of(np.arange(len(rows)))
        for u, r in enumerate(best.chosen):
            if r < 0:
                continue
            delta = rows.L[r] - best.x[:2]
            d = float(np.hypot(*delta))
            mine = group == u
            sharp["D"][mine], sharp["sigma_D"][mine] = d, RESEARCH_RANGE * d
            sharp["b"][mine] = wrap_angle(math.atan2(delta[1], delta[0]) - best.x[2])
            sharp["sigma_b"][mine] = RESEARCH_BEARING
        more, still = self._refine_all(rows, self._search(replace(rows, **sharp)))
        self.n_hypotheses_ += n
        return self._rank(ranked + more), unsettled + still

    def _seed_rows(self, rows: Rows, cost: np.ndarray, pair: np.ndarray) -> np.ndarray:
        """A hypothesis' first assignment: its cheapest rows, or, where fewer than two of them pass the
        gates, the two rows of the minimal pair that made it. A pair with a loose range (a bed seen from
        its side spans its top too) gives a pose the gates refuse before a refinement could fix it."""
        chosen = assign_one(cost, rows, self._clutter())
        if (chosen >= 0).sum() >= 2:
            return chosen
        chosen = np.full(len(rows.starts), -1)
        chosen[rows.detection_of(pair)] = pair
        return chosen

    def _clutter(self) -> float:
        return 2 * self.gate_sigma**2

    # --- refinement ----------------------------------------------------------------------------

    def _refine_all(
        self, rows: Rows, hyps: list[_Hypothesis]
    ) -> tuple[list[_Hypothesis], list[_Hypothesis]]:
        """Least squares on each hypothesis' assigned rows, reassigned until stable (:meth:`_fit_round`):
        ``(refined, unsettled)``; those whose pose falls apart are dropped, and the ones with a cut box
        among them are the unsettled (their search poses)."""
        clutter, H = self._clutter(), len(hyps)
        X = np.array([h.x for h in hyps], dtype=float).reshape(-1, 3)
        chosen = [h.chosen for h in hyps]
        live, todo = np.ones(H, bool), np.ones(H, bool)
        cost_rows = np.full((H, len(rows)), np.inf)
        Js: list[np.ndarray | None] = [None] * H
        for _ in range(MAX_ROUNDS):
            idx = np.flatnonzero(live & todo)
            if not len(idx):
                break
            idx, FX, FJ = self._fit_round(rows, idx, [chosen[k][chosen[k] >= 0] for k in idx], X, live)
            if not len(idx):
                break
            costs = self._costs(rows, FX[:, :2], FX[:, 2], True)
            for n, k in enumerate(idx):
                new = assign_one(costs[n], rows, clutter)
                todo[k] = not (np.array_equal(new, chosen[k]) and np.abs(FX[n] - X[k]).max() < SETTLED)
                X[k], chosen[k], cost_rows[k], Js[k] = FX[n], new, costs[n], FJ[n]
        live &= np.array([(c >= 0).sum() >= 2 for c in chosen], dtype=bool)
        if live.any():
            live[live] = self._free(X[live, :2])
        prior = prior_cost(self.prior, X[:, :2], X[:, 2], self.gate_sigma)
        out = []
        for k in np.flatnonzero(live & np.isfinite(prior)):
            c = chosen[k]
            cost = float(cost_rows[k][c[c >= 0]].sum()) + clutter * int((c < 0).sum()) + float(prior[k])
            x = np.array([X[k, 0], X[k, 1], float(wrap_angle(X[k, 2]))])
            out.append(_Hypothesis(x, c, cost, Js[k]))
        # a search pose with a cut box whose fit fell apart stays a rival at its search cost: the fit on
        # the projection can stall on a kink, and the look-alike it left would go unseen
        return out, [h for k, h in enumerate(hyps) if not live[k] and rows.uses_cut(h.chosen)]

    def _fit_round(
        self, rows: Rows, idx: np.ndarray, sels: list[np.ndarray], X: np.ndarray, live: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """One refinement of hypotheses ``idx`` on their rows ``sels``: ``(idx kept, poses, Jacobians)``.
        Those with a cut box are fitted on the projection (:func:`~.exact.refine_exact`), the others in one
        batch (:func:`~.refine.gauss_newton_batch`); one whose rows project fewer than two boxes fell apart
        (``live`` is cleared)."""
        exact = np.array([rows.uses_cut(s) for s in sels], dtype=bool)
        plain = idx[~exact]
        kept, FX, FJ = [], [], []
        if len(plain):
            a, owner, ok = linearised_batch(rows, [s for s, e in zip(sels, exact) if not e], X[plain],
                                            self.camera, self.site)
            live[plain[~ok]] = False
            if ok.any():
                owner = np.cumsum(ok)[owner] - 1  # renumbered over the ok hypotheses
                fit = gauss_newton_batch(a, owner, X[plain[ok]], prior=self.prior, loss=self.loss,
                                         f_scale=self.f_scale)
                kept += list(plain[ok])
                FX += list(fit.X)
                FJ += fit.J
        for k, s in zip(idx[exact], [s for s, e in zip(sels, exact) if e]):
            if len(s) < 2:
                live[k] = False
                continue
            x, J = refine_exact(rows, s, X[k], self.camera, prior=self.prior, loss=self.loss,
                                f_scale=self.f_scale, gate=self.gate_sigma)
            kept.append(k)
            FX.append(x)
            FJ.append(J)
        return np.array(kept, dtype=int), np.array(FX, dtype=float).reshape(-1, 3), FJ

    def _rank(self, hyps: list[_Hypothesis]) -> list[_Hypothesis]:
        """Best first; a hypothesis within ``ambiguity_distance`` of a better one is that one."""
        out: list[_Hypothesis] = []
        for h in sorted(hyps, key=lambda h: h.cost):
            if all(math.hypot(*(h.x[:2] - k.x[:2])) >= self.ambiguity_distance for k in out):
                out.append(h)
        return out[: self.max_hypotheses]

    def _polish(self, a: dict[str, np.ndarray], x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x, J~)``: :meth:`_least_squares`' fit by damped Gauss-Newton run to convergence (``1e-7``
        a step), a fraction of a millisecond where scipy's wrapper costs one and a half."""
        fit = gauss_newton_batch(
            a,
            np.zeros(len(a["rows"]), int),
            np.asarray(x0, float)[None],
            prior=self.prior,
            loss=self.loss,
            f_scale=self.f_scale,
            steps=POLISH_STEPS,
        )
        return fit.X[0], fit.J[0]

    def _least_squares(
        self, a: dict[str, np.ndarray], x0: np.ndarray, tol: float = 1e-10
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(x, J~)``: the robust pixel fit of ``(x, y, theta)`` on observation arrays ``a``, prior too
        (``tol``: scipy's ``xtol``, ``ftol``, ``gtol``; the search's rounds need less than the final fit)."""
        model = PixelModel(a, 1.0, 0.005)
        cache: dict[str, np.ndarray] = {}

        def rows(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            if "x" in cache and np.array_equal(cache["x"], x):
                return cache["r"], cache["J"]
            rt, Jt = self._stacked(model, x)
            cache.update(x=x.copy(), r=rt, J=Jt)
            return rt, Jt

        fit = least_squares(
            lambda x: rows(x)[0],
            np.asarray(x0, float),
            jac=lambda x: rows(x)[1],
            method="trf",
            xtol=tol,
            ftol=tol,
            gtol=tol,
            max_nfev=100,
        )
        return fit.x, rows(fit.x)[1]

    def _stacked(self, model: PixelModel, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The loss-weighted residuals and Jacobian of heights, bearings and the prior at ``x``."""
        r1, J1 = model.range_rows(x[:2])
        r2, J2 = model.bearing_rows(x[:2], x[2])
        J = np.zeros((len(r1) + len(r2), 3))
        J[: len(r1), :2] = J1
        J[len(r1) :] = J2
        rt, g = robust(np.concatenate([r1, r2]), self.loss, self.f_scale)
        return with_prior(self.prior, rt, g[:, None] * J, x)

    # --- the final fit -------------------------------------------------------------------------

    def _final(
        self, dets: list[DetectedBox], rows: Rows, best: _Hypothesis, image_size: tuple[int, int] | None
    ) -> None:
        """The best hypothesis' pose, covariance and observations. On a site of unique classes its boxes are
        ranged again as plain ranging does (:func:`~.boxes.observations_from_boxes`) and the pose refit
        on them."""
        chosen = {int(rows.dets[u]): int(rows.inst[r]) for u, r in enumerate(best.chosen) if r >= 0}
        x, J = best.x, best.J
        a = linearised(rows, best.chosen[best.chosen >= 0], x, self.camera, self.site)
        # polished on the final linearisation, unless already fitted on the projection (a cut box)
        if a is not None and not self._plain and not rows.uses_cut(best.chosen):
            x, J = self._polish(a, x)
            a = linearised(rows, best.chosen[best.chosen >= 0], x, self.camera, self.site) or a
        obs = (
            []
            if a is None
            else [
                (int(rows.det[r]), row_observation(a, k, self.site.landmarks[int(rows.inst[r])]))
                for k, r in enumerate(a["rows"])
            ]
        )
        if self._plain:
            pairs = [
                (r.index, to_observation(r, self.site, self.camera))
                for r in range_boxes(
                    dets, self.camera, self.site, self._settings(None), image_size=image_size
                )
                if r.ok and r.index in chosen
            ]
            if len(pairs) >= 2:
                x, J, obs = self._refit(pairs, x)
            else:
                self.flags_.append("ranging left fewer than two boxes: pose from the association search")
        self.position_, self.heading_ = np.array(x[:2], float), float(wrap_angle(x[2]))
        try:
            self.covariance_ = np.linalg.inv(J.T @ J)
        except np.linalg.LinAlgError:
            self.flags_.append("degenerate geometry: covariance unknown")
        kept = {j for j, _ in obs}
        self.observations_ = [o for _, o in obs]
        self.assignment_ = [
            self.site.landmarks[chosen[j]].id if j in kept else None for j in range(len(dets))
        ]
        self.alternatives_[0] = (
            self._pose(np.array([*self.position_, self.heading_])),
            list(self.assignment_),
            0.0,
        )
        lost = len(chosen) - len(kept)
        if lost:
            self.flags_.append(f"final fit dropped {lost} assigned detection(s) as outliers")

    def _assign_cut(self, dets: list[DetectedBox]) -> None:
        """Name the instances of the boxes the fit could not use (cut by the image border above or below,
        or at both sides), from the fitted pose (:func:`~.cut.name_cut_boxes`). The pose keeps its fit:
        such a box's height says nothing of its range."""
        cut = [
            r.index for r in self.ranged_
            if not r.ok and (r.gate or "").startswith("truncated") and self.assignment_[r.index] is None
        ]
        if not cut:
            return
        named = name_cut_boxes(self.site, self.camera, Pose(*self.pose_), dets, cut, set(self.assignment_))
        for j, lm_id in named.items():
            self.assignment_[j] = lm_id
        if named:
            self.flags_.append(f"{len(named)} cut box(es) assigned from the fitted pose (not used in its "
                               "fit)")
            self.alternatives_[0] = (self.alternatives_[0][0], list(self.assignment_), 0.0)

    def _refit(
        self, pairs: list[tuple[int, Observation]], x0: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, list[tuple[int, Observation]]]:
        """Fit, then drop the observations beyond the gate at the fit and fit again (once)."""
        x, Jt = self._least_squares(observations_to_arrays([o for _, o in pairs]), x0)
        e = PixelModel(observations_to_arrays([o for _, o in pairs]), 1.0, 0.005).gate(x[:2], x[2])
        inl = e <= self.gate_sigma
        if not inl.all() and inl.sum() >= 2:
            pairs = [p for p, keep in zip(pairs, inl) if keep]
            x, Jt = self._least_squares(observations_to_arrays([o for _, o in pairs]), x)
        return x, Jt, pairs

    def _set_status(self, whole: bool, rivals: list) -> None:
        """``ok`` unless a rival explains the boxes nearly as well (an alternative, else one of
        ``rivals``), or the pose rests on boxes cut by the border alone (``whole`` False): their loose
        seeds may miss the true pose's look-alikes, so the search cannot vouch that none is left."""
        threshold = -math.log(self.ambiguity_ratio)
        close = [alt for alt in self.alternatives_[1:] if alt[2] > threshold]
        n = sum(a is not None for a in self.assignment_)
        if not close:
            close = [alt for alt in rivals if alt[2] > threshold]
        if not whole and not close:
            self.status_ = "ambiguous"
            self.message_ = (
                "Associator: ambiguous: the pose rests on boxes cut by the image border alone, whose "
                "look-alike poses the search cannot rule out"
            )
        elif close:
            (x, y, _), _, llr = close[0]
            self.status_ = "ambiguous"
            self.message_ = (
                f"Associator: ambiguous: {len(close)} other pose(s) explain the boxes within a "
                f"likelihood ratio of {self.ambiguity_ratio:g}, the likeliest at ({x:.2f}, {y:.2f}), "
                f"ratio {math.exp(-llr):.3g}"
            )
        else:
            self.message_ = f"Associator: ok: {n} of {len(self.assignment_)} detections assigned"

    def _unsettled_rivals(
        self, unsettled: list[_Hypothesis], best: float
    ) -> list[tuple[tuple[float, float, float], list, float]]:
        """Search poses whose fit fell apart (``unsettled``) farther than ``ambiguity_distance`` from the
        answer, as alternatives at their search cost against the answer's ``best`` (likeliest first)."""
        return [
            (self._pose(h.x), [], -(h.cost - best) / 2)
            for h in sorted(unsettled, key=lambda h: h.cost)
            if math.dist(h.x[:2], self.position_) >= self.ambiguity_distance
        ]

    # --- helpers -------------------------------------------------------------------------------

    @staticmethod
    def _pose(x: np.ndarray) -> tuple[float, float, float]:
        return float(x[0]), float(x[1]), float(wrap_angle(float(x[2])))

    def _ids(self, rows: Rows, chosen: np.ndarray, n: int) -> list[str | None]:
        out: list[str | None] = [None] * n
        for u, r in enumerate(chosen):
            if r >= 0:
                out[int(rows.dets[u])] = self.site.landmarks[int(rows.inst[r])].id
        return out
