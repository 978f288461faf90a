"""Pose hypotheses for data association: candidate rows, minimal pairs, and the gates that prune them.

Everything here is vectorised over hypotheses (numpy, no torch); :class:`~.associator.Associator`
composes it. Symbols are those of the :class:`~.associator.Associator` docstring: ``j`` a detection,
``i`` an instance, a *row* ``(j, i)`` one detection read as one candidate instance, ``H`` hypotheses
``(p, theta)``.

Why the rows are scored by projecting the instance: the pixel model of
:class:`~.solvers.pixel.PixelMLE`, ``h = k / d`` with ``k = D h``, needs the range ``D`` to the centre,
and the projective ranging that gives it needs the viewing direction, unknown until the pose is. A bed
below the camera shows its top face, and the pinhole range of its box is 20 to 40 % short. So a row is
scored by the same residuals, box height and box centre in pixels, with the instance's eight corners
projected through the camera from each hypothesised pose (:func:`project_rows`): the pixel model's
likelihood without its ``1 / d`` linearisation, for every viewing direction at once.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.core.camera import Camera
from workbench.core.site import Landmark, Site

from ..observations import Observation
from ..ranging.pinhole import front_normal
from ..ranging.types import RangedBox, RangingSettings, box_noise
from ..solvers.base import wrap_angle
from .cut import SIDES, compare
from .projection import project_planes

MAX_BIAS = 0.7  # the largest relative pinhole range bias counted
NEAR = 1.0  # metres: the nearest range the bias bound believes (nearer, a landmark fills the image)
REALIGN_ROUNDS = 2  # range / pose rounds of a minimal pair (the projected heights settle in two)
RING_STEPS = 180  # headings tried around a whole box's instance (2 degrees apart)
RING_REACH = 15.0  # metres: the farthest a cut box's instance is taken to be from the camera
RING_MINIMA = 3  # headings kept per pair of rows around the ring
RING_SLACK = 0.2  # radians: beyond its bearing's gate, how far the ring looks for a cut box's instance
#: The noise a minimal pair's pose adds, ``(relative height, radians)``: a few centimetres at a few metres
SEARCH_SLACK = (0.05, 0.02)
SIGHT_POINTS = 5  # a landmark's centre and its footprint's corners, for the line of sight


def offset_spread(lm: Landmark) -> tuple[float, float]:
    """``(mid, half)`` of the centre offset ``q`` over every viewing direction.

    ``q = max_k (c_k - l) . u`` ranges from ``min(w, d) / 2`` (face-on to the long side) to
    ``hypot(w, d) / 2`` (along a diagonal).
    """
    lo, hi = min(lm.width, lm.depth) / 2, math.hypot(lm.width, lm.depth) / 2
    return (lo + hi) / 2, (hi - lo) / 2


def pinhole_bias(lm: Landmark, mount_height: float, range_face: float) -> float:
    """How much longer than the pinhole range ``range_face`` the true one may be, relative (0 for a face
    that spans the camera's height): a box of a landmark below (above) the camera spans its top (bottom)
    face too, by ``gap / H * e / (rho + e)`` at most (``e`` the footprint's diagonal, ``rho`` the range to
    its nearest edge, longer than the pinhole range, which the bound uses)."""
    top, bottom = lm.z + lm.height, lm.z
    gap = max(0.0, mount_height - top, bottom - mount_height)
    e = math.hypot(lm.width, lm.depth)
    return min(MAX_BIAS, gap / lm.height * e / (max(range_face, NEAR) + e))


@dataclass(frozen=True)
class Rows:
    """Every ``(detection, candidate instance)`` pair of one frame, grouped by detection.

    Per row: ``det`` the detection index (into the frame's detections), ``inst`` the instance index
    (into ``site.landmarks``), ``L`` its floor position, ``corners`` its eight corners coordinate-major,
    ``(3, 8, R)`` (:func:`project_planes` takes them so; row ``r`` is ``corners[:, :, r].T``),
    ``normal`` its front normal and ``flat`` whether it is wall-mounted (unseen from behind), ``sight``
    the :data:`SIGHT_POINTS` floor points the line of sight is tested to, ``(R, SIGHT_POINTS, 2)``; the
    measured box height ``h``, centre column ``u`` and width ``w`` with their noise ``sigma_h``,
    ``sigma_u`` (px); the pinhole range ``D`` (to the centre, bias halved) and its loose sigma
    ``sigma_D`` (m), the bearing ``b`` and ``sigma_b`` (radians) and the angular half size ``half`` (m,
    the footprint's half diagonal), which only the minimal pairs and the cheap gates use. ``starts`` is
    the first row of each usable detection, ``dets`` those detections.

    A box cut by the image border (:mod:`.cut`) enters by its part in view: ``cut (R, 4)`` flags the
    borders it is cut at (left, top, right, bottom), ``box (R, 4)`` is the measured box (xyxy, px),
    ``image_size`` and ``margin`` the frame's size and the ranging's ``border_margin``. Its ``D`` and ``b``
    are loose: a cut box seeds and gates, and :func:`~.cut.compare` scores it.
    """

    det: np.ndarray
    inst: np.ndarray
    L: np.ndarray
    corners: np.ndarray
    normal: np.ndarray
    flat: np.ndarray
    sight: np.ndarray
    h: np.ndarray
    u: np.ndarray
    w: np.ndarray
    sigma_h: np.ndarray
    sigma_u: np.ndarray
    D: np.ndarray
    sigma_D: np.ndarray
    b: np.ndarray
    sigma_b: np.ndarray
    half: np.ndarray
    starts: np.ndarray
    dets: np.ndarray
    cut: np.ndarray
    box: np.ndarray
    image_size: tuple[int, int]
    margin: float

    def __len__(self) -> int:
        return len(self.det)

    def detection_of(self, r: np.ndarray) -> np.ndarray:
        """The usable detection (index into ``starts``) of each row ``r``."""
        return np.searchsorted(self.starts, r, side="right") - 1

    def uses_cut(self, chosen: np.ndarray) -> bool:
        """Whether an assignment (a row per usable detection, -1 for clutter) holds a cut box."""
        return bool(self.cut[chosen[chosen >= 0]].any())


def build_rows(
    ranged: Sequence[RangedBox],
    site: Site,
    camera: Camera,
    instances: Mapping[str, np.ndarray],
    settings: RangingSettings,
    corners: np.ndarray | None = None,
    sight: np.ndarray | None = None,
    image_size: tuple[int, int] | None = None,
) -> Rows:
    """Rows from boxes ranged to their nearest face (``offset="none"``); ``instances`` maps a class to
    its landmarks' indices in ``site.landmarks``; ``corners`` their :meth:`Landmark.corners` ``(N, 8, 3)``
    and ``sight`` their :func:`sight_points` ``(N, SIGHT_POINTS, 2)``, if already known; ``image_size``
    the frame's (the camera's by default). Gated boxes and unknown classes give no rows."""
    keep = [r for r in ranged if r.ok and len(instances.get(r.class_name, ())) > 0]
    counts = np.array([len(instances[r.class_name]) for r in keep], dtype=int)
    per_det = np.zeros((len(keep), 9))
    for n, r in enumerate(keep):
        lm = site.landmarks[instances[r.class_name][0]]  # the class's size: every instance has it
        mid, half = offset_spread(lm)
        bias = pinhole_bias(lm, camera.mount_height, r.range)
        D = r.range * (1 + bias / 2) + mid
        sigma_D = math.sqrt(r.sigma_range**2 + half**2 + (r.range * bias / 2) ** 2)
        sigma_h, sigma_u = box_noise(r.box, settings)
        box = r.box
        per_det[n] = (box.height, box.center[0], sigma_h, sigma_u, D, sigma_D, r.bearing, r.sigma_bearing,
                      box.width)
    rep = np.repeat(per_det, counts, axis=0)
    inst = np.concatenate([instances[r.class_name] for r in keep]).astype(int) if keep else np.zeros(0, int)
    lms = [site.landmarks[i] for i in inst]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int) if keep else np.zeros(0, int)
    return Rows(
        det=np.repeat(np.array([r.index for r in keep], dtype=int), counts),
        inst=inst,
        L=np.array([lm.position for lm in lms], dtype=float).reshape(-1, 2),
        corners=np.ascontiguousarray(
            (
                np.array([lm.corners() for lm in lms], dtype=float).reshape(-1, 8, 3)
                if corners is None
                else corners[inst]
            ).transpose(2, 1, 0)
        ),
        normal=np.array([front_normal(lm) for lm in lms], dtype=float).reshape(-1, 2),
        flat=np.array([lm.mount == "wall" for lm in lms], dtype=bool),
        sight=(sight_points(lms) if sight is None else sight[inst]).reshape(-1, SIGHT_POINTS, 2),
        h=rep[:, 0],
        u=rep[:, 1],
        w=rep[:, 8],
        sigma_h=rep[:, 2],
        sigma_u=rep[:, 3],
        D=rep[:, 4],
        sigma_D=rep[:, 5],
        b=rep[:, 6],
        sigma_b=rep[:, 7],
        half=np.array([math.hypot(lm.width, lm.depth) / 2 for lm in lms], dtype=float),
        starts=starts,
        dets=np.array([r.index for r in keep], dtype=int),
        cut=np.repeat(np.array([[side in r.cut for side in SIDES] for r in keep], bool).reshape(-1, 4),
                      counts, axis=0),
        box=np.repeat(np.array([r.box.to_array() for r in keep], float).reshape(-1, 4), counts, axis=0),
        image_size=image_size or camera.image_size,
        margin=settings.border_margin,
    )


def project_rows(
    camera: Camera, corners: np.ndarray, P: np.ndarray, TH: np.ndarray
) -> tuple[np.ndarray, ...]:
    """The amodal box of each of ``K`` landmarks from its own pose: corners ``(K, 8, 3)``, poses
    ``P (K, 2)``, ``TH (K,)`` -> box height, centre column and width ``(K,)`` (px), NaN where a corner is
    behind the camera. :meth:`Camera.world_to_camera` and :meth:`Camera.project` (distortion included),
    batched."""
    return project_planes(camera, np.ascontiguousarray(np.asarray(corners).transpose(2, 1, 0)), P, TH)


def pair_hypotheses(rows: Rows, camera: Camera, gate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses from every pair of rows of two detections and two instances: ``(S (H, 2), P (H, 2), TH (H,))``.

    A pair survives when the distance between its two camera-frame points ``q = D (cos b, sin b)`` matches
    that between its instances within ``gate`` sigmas: most instance pairs fail it before any pose is
    computed. The pose is the 2D rigid alignment of ``q`` to the map, then each range is corrected by the
    ratio of the projected to the measured box height and the pair aligned again (:data:`REALIGN_ROUNDS`).
    """
    det, inst, D, b, L = rows.det, rows.inst, rows.D, rows.b, rows.L
    ra, rb = np.nonzero((det[:, None] < det[None, :]) & (inst[:, None] != inst[None, :]))
    q = np.column_stack([D * np.cos(b), D * np.sin(b)])
    dq = np.hypot(*(q[ra] - q[rb]).T)
    dl = np.hypot(*(L[ra] - L[rb]).T)
    lateral = (D * rows.sigma_b) ** 2
    sd = np.sqrt(rows.sigma_D[ra] ** 2 + rows.sigma_D[rb] ** 2 + lateral[ra] + lateral[rb])
    ok = (np.abs(dq - dl) <= gate * sd) & (dl > 1e-9)
    S = np.column_stack([ra[ok], rb[ok]])
    ranges, bearings, flat = D[S], b[S], S.ravel()
    for n in range(REALIGN_ROUNDS + 1):
        P, TH = _align(ranges, bearings, L[S])
        if n == REALIGN_ROUNDS or not len(S):
            break
        P2, TH2 = np.repeat(P, 2, 0), np.repeat(TH, 2)
        h, measured, predicted, _ = compare(rows, flat, P2, TH2, camera)
        delta = L[flat] - P2
        d = np.hypot(*delta.T)
        centre = wrap_angle(np.arctan2(delta[:, 1], delta[:, 0]) - TH2)
        with np.errstate(invalid="ignore", divide="ignore"):
            ranges = (d * h / rows.h[flat]).reshape(-1, 2)  # h ~ 1 / d near the pose
            # the box centre is not the centre's projection (a bed seen at an angle): move the bearing
            # by the measured box centre's offset from the predicted one, u = cx - fx tan b
            bearings = (centre + (predicted - measured) * np.cos(centre) ** 2 / camera.fx).reshape(-1, 2)
    good = np.isfinite(P).all(1) & np.isfinite(TH)
    return S[good], P[good], TH[good]


def ring_hypotheses(
    rows: Rows, camera: Camera, gate: float, free: Any = None, steps: int = RING_STEPS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses from pairs of a whole box and a cut one: ``(S (H, 2), P (H, 2), TH (H,))`` as
    :func:`pair_hypotheses` gives them.

    A cut box's own range and bearing are loose (:mod:`.cut`), and a minimal pair built on them lands
    metres off. The whole box alone puts the camera on a ring around its instance, one pose per heading
    (its range and bearing); ``steps`` headings are tried and the one whose projection of the cut box's
    instance explains it best (:func:`~.cut.compare`, within ``gate``) is kept, per pair of rows;
    ``free``, a floor test (:class:`~.refine.FreeFloor`), keeps the ring's poses off walls and beds."""
    cut = rows.cut.any(1)
    ra, rc = np.nonzero(~cut[:, None] & cut[None, :] & (rows.det[:, None] != rows.det[None, :])
                        & (rows.inst[:, None] != rows.inst[None, :]))
    # the whole box's range says how far its instance may be from the cut one's: within the ranges
    # at which the cut box could be seen at all (its own range is too loose to say more)
    dl = np.hypot(*(rows.L[ra] - rows.L[rc]).T)
    ok = dl <= rows.D[ra] + gate * rows.sigma_D[ra] + RING_REACH
    ra, rc = ra[ok], rc[ok]
    if not len(ra):
        return np.zeros((0, 2), int), np.zeros((0, 2)), np.zeros(0)
    th = np.linspace(-math.pi, math.pi, steps, endpoint=False)
    A, C, T = np.repeat(ra, steps), np.repeat(rc, steps), np.tile(th, len(ra))
    ang = T + rows.b[A]
    P = rows.L[A] - rows.D[A, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    # only where the cut box's instance lies about where its loose bearing says: a cheap gate first
    delta = rows.L[C] - P
    d = np.maximum(np.hypot(delta[:, 0], delta[:, 1]), 0.3)
    off = np.abs(wrap_angle(np.arctan2(delta[:, 1], delta[:, 0]) - T - rows.b[C]))
    near = off <= gate * rows.sigma_b[C] + np.arctan(rows.half[C] / d) + RING_SLACK
    if free is not None and near.any():
        near[near] = free(P[near])
    near = np.flatnonzero(near)
    cost = np.full(len(T), np.inf)
    if len(near):
        # as loose as a minimal pair's pose: the whole box's range is its pinhole one
        rh, ru, rs = whitened(rows, C[near], P[near], T[near], camera, SEARCH_SLACK)
        with np.errstate(invalid="ignore"):
            chi = rh**2 + ru**2 + rs**2
        cost[near] = np.where(np.isfinite(chi), chi, np.inf)
    cost = cost.reshape(len(ra), steps)
    # every local minimum along the ring within the gates (a cut bed's part in view fits more than one
    # heading), the best RING_MINIMA of each pair
    low = (cost <= np.roll(cost, 1, 1)) & (cost < np.roll(cost, -1, 1)) & (cost <= 2 * gate**2)
    rank = np.argsort(np.where(low, cost, np.inf), axis=1, kind="stable")[:, :RING_MINIMA]
    pair = np.repeat(np.arange(len(ra)), rank.shape[1])
    k = rank.ravel()
    good = low[pair, k]
    pair, k = pair[good], k[good]
    pick = pair * steps + k
    return np.column_stack([ra[pair], rc[pair]]), P[pick], T[pick]


def _align(ranges: np.ndarray, bearings: np.ndarray, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid 2D alignment of camera-frame pairs ``D (cos b, sin b)`` ``(H, 2)`` to map pairs ``M (H, 2, 2)``:
    for two points the rotation turns one difference onto the other and the midpoints meet."""
    qx, qy = ranges * np.cos(bearings), ranges * np.sin(bearings)
    dqx, dqy = qx[:, 0] - qx[:, 1], qy[:, 0] - qy[:, 1]
    dmx, dmy = M[:, 0, 0] - M[:, 1, 0], M[:, 0, 1] - M[:, 1, 1]
    th = np.arctan2(dqx * dmy - dqy * dmx, dqx * dmx + dqy * dmy)
    c, s = np.cos(th), np.sin(th)
    qmx, qmy = (qx[:, 0] + qx[:, 1]) / 2, (qy[:, 0] + qy[:, 1]) / 2
    mx, my = (M[:, 0, 0] + M[:, 1, 0]) / 2, (M[:, 0, 1] + M[:, 1, 1]) / 2
    return np.column_stack([mx - (c * qmx - s * qmy), my - (s * qmx + c * qmy)]), th


def candidates(rows: Rows, P: np.ndarray, TH: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """The ``(hypothesis, row)`` index pairs worth projecting: the cheap gates on the pinhole range and the
    bearing (loose: the bearing slack is the instance's angular half size), and flat instances facing.

    The range gate runs on every pair, the others on the pairs it passes only (most fail it)."""
    dx, dy = rows.L[:, 0] - P[:, :1], rows.L[:, 1] - P[:, 1:]  # camera -> instance, (H, R)
    d = np.hypot(dx, dy)
    hi, ri = np.nonzero(np.abs(d - rows.D) <= gate * rows.sigma_D)
    dx, dy, d = dx[hi, ri], dy[hi, ri], d[hi, ri]
    bhat = wrap_angle(np.arctan2(dy, dx) - TH[hi])
    slack = np.arctan(rows.half[ri] / np.maximum(d, 0.3))
    ok = np.abs(wrap_angle(bhat - rows.b[ri])) <= gate * (rows.sigma_b[ri] + SEARCH_SLACK[1]) + slack
    normal = rows.normal[ri]
    ok &= ~rows.flat[ri] | (-dx * normal[:, 0] - dy * normal[:, 1] > 0)
    return hi[ok], ri[ok]


def whitened(
    rows: Rows, ri: np.ndarray, P: np.ndarray, TH: np.ndarray, camera: Camera,
    slack: tuple[float, float] = (0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows ``ri`` against their instances from poses ``P, TH`` (:func:`~.cut.compare`), in sigmas:
    ``(r_h, r_u, r_short)``; ``slack`` widens the noise as :func:`row_costs` says."""
    h, measured, predicted, short = compare(rows, ri, P, TH, camera)
    sh = np.hypot(rows.sigma_h[ri], slack[0] * rows.h[ri])
    su = np.hypot(rows.sigma_u[ri], slack[1] * camera.fx)
    return (rows.h[ri] - h) / sh, (measured - predicted) / su, short / su


def row_costs(
    rows: Rows,
    camera: Camera,
    P: np.ndarray,
    TH: np.ndarray,
    gate: float,
    site: Site | None = None,
    slack: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """``(H, R)``: each row's chi-square ``r_h^2 + r_u^2`` (a cut row's: its edge's and its shortfall's,
    :func:`~.cut.compare`) where every residual is within ``gate`` (and, with ``site``, the instance is in the
    line of sight), else inf.

    ``slack = (relative height, radians)`` widens the noise, ``hypot(sigma_h, slack[0] h)`` and
    ``hypot(sigma_u, slack[1] fx)``, for poses that are only as good as a minimal pair (:data:`SEARCH_SLACK`).
    """
    cost = np.full((len(P), len(rows)), np.inf)
    hi, ri = candidates(rows, P, TH, gate)
    if site is not None and len(hi):
        seen = line_of_sight(site, P, rows)
        keep = seen[hi, ri]
        hi, ri = hi[keep], ri[keep]
    if not len(hi):
        return cost
    rh, ru, rs = whitened(rows, ri, P[hi], TH[hi], camera, slack)
    with np.errstate(invalid="ignore"):
        ok = (np.abs(rh) <= gate) & (np.abs(ru) <= gate) & (rs <= gate)
    cost[hi[ok], ri[ok]] = rh[ok] ** 2 + ru[ok] ** 2 + rs[ok] ** 2
    return cost


def line_of_sight(site: Site, P: np.ndarray, rows: Rows) -> np.ndarray:
    """``(H, R)``: whether each row's instance is in sight from each pose (walls, the floor's edges): its
    centre or a corner of its footprint (pulled a tenth toward the centre, off the wall it may stand
    against). The centre alone hid a bed seen through a door from a pose a few decimetres off, and the
    search's poses are only as good as a minimal pair."""
    if not len(P) or not len(rows):
        return np.ones((len(P), len(rows)), dtype=bool)
    used, first, col = np.unique(rows.inst, return_index=True, return_inverse=True)
    targets = rows.sight[first].reshape(-1, 2)
    seen = np.asarray(site.line_of_sight(P, targets), dtype=bool).reshape(len(P), len(used), SIGHT_POINTS)
    return seen.any(axis=2)[:, col.reshape(-1)]


def sight_points(landmarks: Sequence[Landmark]) -> np.ndarray:
    """``(N, SIGHT_POINTS, 2)``: each landmark's centre and its footprint's corners pulled a tenth toward
    the centre (off the wall it may stand against)."""
    out = np.zeros((len(landmarks), SIGHT_POINTS, 2))
    for k, lm in enumerate(landmarks):
        centre = np.asarray(lm.position, dtype=float)
        out[k] = np.vstack([centre, centre + 0.9 * (lm.footprint() - centre)])
    return out


def detection_costs(cost: np.ndarray, starts: np.ndarray, clutter: float) -> np.ndarray:
    """Each detection's cost per hypothesis ``(H, U)``: its best row's, or ``clutter`` if that is more."""
    if not cost.shape[1]:
        return np.zeros((len(cost), 0))
    return np.minimum(np.minimum.reduceat(cost, starts, axis=1), clutter)


def assign_one(cost: np.ndarray, rows: Rows, clutter: float) -> np.ndarray:
    """One hypothesis's rows ``(U,)`` (-1: clutter), one-to-one: greedily, cheapest row first."""
    chosen = np.full(len(rows.starts), -1)
    group = rows.detection_of(np.arange(len(rows)))
    taken: set[int] = set()
    for r in np.argsort(cost, kind="stable"):
        if not cost[r] < clutter:
            break
        u, i = int(group[r]), int(rows.inst[r])
        if chosen[u] < 0 and i not in taken:
            chosen[u] = r
            taken.add(i)
    return chosen


def linearised(
    rows: Rows, sel: np.ndarray, x: np.ndarray, camera: Camera, site: Site
) -> dict[str, np.ndarray] | None:
    """Observation arrays (:func:`~.observations.observations_to_arrays`' layout) of rows ``sel`` for the
    pixel model, linearised at pose ``x``: ``k = h^ d`` and each bearing moved by its box centre's offset
    from the centre's projection, so that at ``x`` the model's residuals are the projected ones.
    None where fewer than two rows project."""
    P, TH = np.tile(x[:2], (len(sel), 1)), np.full(len(sel), x[2])
    a = linearised_rows(rows, sel, P, TH, camera, site)
    return a if len(a["rows"]) >= 2 else None


def linearised_rows(
    rows: Rows, sel: np.ndarray, P: np.ndarray, TH: np.ndarray, camera: Camera, site: Site
) -> dict[str, np.ndarray]:
    """:func:`linearised` with each row ``sel[n]`` at its own pose ``P[n], TH[n]`` (many hypotheses at
    once); rows that do not project are left out: ``"rows"`` are the kept ones, ``"kept"`` the mask over
    ``sel``."""
    ph, measured, predicted, _ = compare(rows, sel, P, TH, camera)
    kept = np.isfinite(ph) & np.isfinite(predicted)
    sel, P, TH, ph = sel[kept], P[kept], TH[kept], ph[kept]
    measured, predicted = measured[kept], predicted[kept]
    n, fx = len(sel), camera.fx
    delta = rows.L[sel] - P
    d = np.hypot(delta[:, 0], delta[:, 1])
    centre = wrap_angle(np.arctan2(delta[:, 1], delta[:, 0]) - TH)
    b = np.arctan(np.tan(centre) - (measured - predicted) / fx)  # u = cx - fx tan b
    nan = np.full(n, np.nan)
    return {
        "names": np.array([site.landmarks[i].id for i in rows.inst[sel]], dtype=object),
        "landmarks": rows.L[sel],
        "range": nan,
        "sigma_range": nan,
        "h_px": rows.h[sel],
        "real_height": nan,
        "focal_px": nan,
        "sigma_h": rows.sigma_h[sel],
        "bearing": b,
        "sigma_bearing": rows.sigma_u[sel] * np.cos(b) ** 2 / fx,
        "u_px": nan,
        "fx": np.full(n, fx),
        "score": np.ones(n),
        "fH": ph * d,
        "D": d,
        "rows": sel,
        "kept": kept,
    }


def row_observation(a: dict[str, np.ndarray], k: int, lm: Landmark) -> Observation:
    """Row ``k`` of linearised arrays as an :class:`Observation` (``focal_px H = k``, the pixel model's)."""
    return Observation(
        landmark=lm.id,
        position=(lm.x, lm.y),
        h_px=float(a["h_px"][k]),
        real_height=lm.height,
        focal_px=float(a["fH"][k]) / lm.height,
        sigma_h=float(a["sigma_h"][k]),
        bearing=float(a["bearing"][k]),
        sigma_bearing=float(a["sigma_bearing"][k]),
        fx=float(a["fx"][k]),
    )


def spread(P: np.ndarray, order: np.ndarray, radius: float, n: int, scan: int = 512) -> np.ndarray:
    """Up to ``n`` poses in ``order`` (best first), each farther than ``radius`` from those kept before it.

    Greedy, a pose at a time: keep the best left, drop every pose within ``radius`` of it (those are the
    ones the kept pose would shadow later), repeat; so the loop runs at most ``n`` times, not once per
    pose scanned (the true pose's many minimal pairs crowd the head of ``order``)."""
    left = np.asarray(order[:scan], dtype=int)
    kept: list[int] = []
    while len(left) and len(kept) < n:
        k = int(left[0])
        kept.append(k)
        left = left[1:]
        d = P[left] - P[k]
        left = left[np.hypot(d[:, 0], d[:, 1]) >= radius]
    return np.array(kept, dtype=int)


def prior_cost(
    prior: Sequence[float | None] | None, P: np.ndarray, TH: np.ndarray, gate: float
) -> np.ndarray:
    """The prior's chi-square per pose ``(H,)``; inf beyond ``gate`` sigmas in position or heading."""
    if prior is None:
        return np.zeros(len(P))
    x0, y0, th0, sxy, sth = prior
    zx = np.hypot(P[:, 0] - x0, P[:, 1] - y0) / sxy
    cost = zx**2
    if th0 is not None:
        zt = np.abs(wrap_angle(TH - th0)) / sth
        cost = cost + zt**2
        zx = np.maximum(zx, zt)
    return np.where(zx <= gate, cost, np.inf)


def with_prior(
    prior: Sequence[float | None] | None, r: np.ndarray, J: np.ndarray, x: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Residuals ``r`` and Jacobian ``J`` over ``(x, y, theta)`` with the prior's rows appended."""
    if prior is None:
        return r, J
    x0, y0, th0, sxy, sth = prior
    pr = [(x[0] - x0) / sxy, (x[1] - y0) / sxy]
    pj = [[1 / sxy, 0.0, 0.0], [0.0, 1 / sxy, 0.0]]
    if th0 is not None:
        pr.append(float(wrap_angle(x[2] - th0)) / sth)
        pj.append([0.0, 0.0, 1 / sth])
    return np.concatenate([r, pr]), np.vstack([J, pj])
