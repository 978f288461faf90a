"""Look-alike poses: where else in the map the same classes appear at the same boxes, within the noise.

The associator calls a frame ambiguous when a pose farther than ``ambiguity_distance`` from its best
explains every box almost as well (a box left unexplained costs ``2 t^2``, more than the ambiguity margin
``2 log(ambiguity_ratio)``, so a look-alike must explain them all). Any such pose explains in particular
the frame's two boxes farthest apart, ``a`` and ``b``, by two instances ``a'``, ``b'`` of the same classes
whose distance matches; the rigid motion that takes ``(a, b)`` onto ``(a', b')`` takes the true pose to the
candidate. So, per pose:

1. every instance pair ``(a', b')`` of the classes of ``(a, b)`` whose distance lies within the noise of
   ``|a - b|`` (``gate_sigma`` range and bearing sigmas) gives a candidate; those on the free floor and
   at least ``ambiguity_distance`` away are kept;
2. each candidate's cost is the associator's: per box, the least chi-square ``((h - h^)/sigma_h)^2 +
   ((u - u^)/sigma_u)^2`` over the instances of its class seen from the candidate (within the gate), else
   the clutter cost;
3. candidates within reach are refined (Gauss-Newton on the pixel residuals, a few steps, as the
   associator refines its hypotheses) and costed again;
4. a candidate whose cost lies within ``2 log(ambiguity_ratio)`` of the true pose's (zero: the boxes are
   the true pose's projections) is a look-alike; ``negative_information`` also drops those from which an
   instance no box matches would be seen whole.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..association.refine import FreeFloor
from ..tracking.measurement import SightGrid
from .views import ViewModel

SIGHT_CELL = 0.1  # metres: the line-of-sight grid of candidate poses (the tracking's)
BLOCK = 3_000_000  # (candidate, box, instance) elements costed at once
GN_STEPS = 3
MAX_STEP = np.array([0.5, 0.5, 0.2])  # the most one step moves: metres, metres, radians
FD_STEP = np.array([1e-4, 1e-4, 1e-5])  # finite-difference steps: metres, metres, radians


@dataclass
class Observed:
    """The usable boxes of ``K`` poses, padded to ``J``: landmark ``ids`` (-1 padding), ``valid``, box
    heights ``h``, centres ``u`` and their noise, all ``(K, J)``."""

    X: np.ndarray
    ids: np.ndarray
    valid: np.ndarray
    h: np.ndarray
    u: np.ndarray
    sigma_h: np.ndarray
    sigma_u: np.ndarray


def find_lookalikes(vm: ViewModel, obs: Observed) -> tuple[np.ndarray, np.ndarray]:
    """Per pose: the number of distinct look-alike poses, and the best one's position (NaN: none)."""
    K = len(obs.X)
    count, at = np.zeros(K, dtype=np.int64), np.full((K, 2), np.nan)
    src, Q = candidates(vm, obs)
    if not len(src):
        return count, at
    s = vm.settings
    cost = costs(vm, obs, src, Q)
    reach = cost < s.ambiguity_cost + s.clutter  # one box short of a look-alike: refining may fit it
    if reach.any():
        Qr = refine(vm, obs, src[reach], Q[reach])
        better = costs(vm, obs, src[reach], Qr)
        keep = _admissible(vm, obs, src[reach], Qr) & (better < cost[reach])
        sub = np.flatnonzero(reach)[keep]
        Q[sub], cost[sub] = Qr[keep], better[keep]
    hit = cost < s.ambiguity_cost
    if s.negative_information and hit.any():
        hit[hit] = ~unexplained_seen(vm, obs, src[hit], Q[hit])
    src, Q, cost = src[hit], Q[hit], cost[hit]
    if not len(src):
        return count, at
    cell = np.floor(Q[:, :2] / s.ambiguity_distance).astype(np.int64)
    distinct = np.unique(np.column_stack([src, cell]), axis=0)[:, 0]
    count += np.bincount(distinct, minlength=K)
    order = np.lexsort((cost, src))
    first = order[np.concatenate([[True], src[order][1:] != src[order][:-1]])]
    at[src[first]] = Q[first, :2]
    return count, at


def reference_pairs(vm: ViewModel, obs: Observed) -> tuple[np.ndarray, np.ndarray]:
    """Per pose, the two box slots whose landmarks lie farthest apart."""
    P = vm.positions[np.maximum(obs.ids, 0)]
    D = np.linalg.norm(P[:, :, None] - P[:, None, :], axis=-1)
    D = np.where(obs.valid[:, :, None] & obs.valid[:, None, :], D, -1.0)
    flat = D.reshape(len(D), -1).argmax(1)
    return np.divmod(flat, D.shape[1])


def candidates(vm: ViewModel, obs: Observed) -> tuple[np.ndarray, np.ndarray]:
    """``(src (N,), Q (N, 3))``: the poses that map the reference pair onto another of the same classes."""
    s, K = vm.settings, len(obs.X)
    ja, jb = reference_pairs(vm, obs)
    r = np.arange(K)
    a, b = obs.ids[r, ja], obs.ids[r, jb]
    pa, pb = vm.positions[a], vm.positions[b]
    dab = np.linalg.norm(pb - pa, axis=1)
    # the distance's noise: each box's range (h's relative noise) and bearing (u's), in metres
    tol = s.gate_sigma * np.hypot(*(_spread(vm, obs, r, j) for j in (ja, jb)))
    Dm = np.linalg.norm(vm.positions[:, None] - vm.positions[None], axis=-1)
    src, pairs = [], []
    keys = a * len(Dm) + b
    for key in np.unique(keys):
        k = np.flatnonzero(keys == key)
        ka, kb = divmod(int(key), len(Dm))
        ca, cb = vm.cls == vm.cls[ka], vm.cls == vm.cls[kb]
        A, B = np.nonzero(ca[:, None] & cb[None, :] & (np.abs(Dm - dab[k[0]]) <= tol[k].max()))
        other = (A != B) & ~((ka == A) & (kb == B))
        A, B = A[other], B[other]
        if not len(A):
            continue
        close = np.abs(Dm[A, B][None] - dab[k, None]) <= tol[k, None]
        ks, c = np.nonzero(close)
        src.append(k[ks])
        pairs.append(np.column_stack([A[c], B[c]]))
    if not src:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    src, pairs = np.concatenate(src), np.concatenate(pairs)
    Q = _moved(obs.X[src], pa[src], pb[src], vm.positions[pairs[:, 0]], vm.positions[pairs[:, 1]])
    keep = _admissible(vm, obs, src, Q)
    return src[keep], Q[keep]


def _spread(vm: ViewModel, obs: Observed, r: np.ndarray, j: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(vm.positions[obs.ids[r, j]] - obs.X[:, :2], axis=1)
    return d * np.hypot(obs.sigma_h[r, j] / obs.h[r, j], obs.sigma_u[r, j] / vm.camera.fx)


def _moved(X: np.ndarray, pa, pb, qa, qb) -> np.ndarray:
    """The poses ``X`` moved by the rigid motion taking segment ``pa pb`` onto ``qa qb`` (midpoints
    matched, directions aligned)."""
    phi = np.arctan2(*(qb - qa).T[::-1]) - np.arctan2(*(pb - pa).T[::-1])
    c, s = np.cos(phi), np.sin(phi)
    rel = X[:, :2] - (pa + pb) / 2
    xy = np.column_stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]]) + (qa + qb) / 2
    return np.column_stack([xy, np.arctan2(np.sin(X[:, 2] + phi), np.cos(X[:, 2] + phi))])


def _admissible(vm: ViewModel, obs: Observed, src: np.ndarray, Q: np.ndarray) -> np.ndarray:
    far = np.linalg.norm(Q[:, :2] - obs.X[src, :2], axis=1) >= vm.settings.ambiguity_distance
    free = np.zeros(len(Q), dtype=bool)
    if far.any():
        free[far] = _free_floor(vm)(Q[far, :2])
    return far & free


def _free_floor(vm: ViewModel) -> FreeFloor:
    if getattr(vm, "_free", None) is None:
        vm._free = FreeFloor.from_site(vm.site)
    return vm._free


def _sight(vm: ViewModel, points: np.ndarray) -> np.ndarray:
    """``(N, L)`` line of sight from candidate positions, looked up in the tracking's grid."""
    if getattr(vm, "_grid", None) is None:
        vm._grid = SightGrid.for_site(vm.site, SIGHT_CELL)
    cell = vm._grid.index(points)
    return vm._grid.sees[np.maximum(cell, 0)] & (cell >= 0)[:, None]


def costs(vm: ViewModel, obs: Observed, src: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The associator's cost of each candidate ``Q`` for the boxes of its pose ``src`` (see step 2)."""
    out = np.empty(len(Q))
    J, L = obs.ids.shape[1], len(vm.positions)
    step = max(1, BLOCK // max(J * L, 1))
    for a in range(0, len(Q), step):
        sl = slice(a, a + step)
        out[sl] = _costs(vm, obs, src[sl], Q[sl])
    return out


def _costs(vm: ViewModel, obs: Observed, src: np.ndarray, Q: np.ndarray) -> np.ndarray:
    s = vm.settings
    v = vm.views(Q, sees=_sight(vm, Q[:, :2]))
    cls = vm.cls[np.maximum(obs.ids[src], 0)]  # (N, J)
    same = (cls[:, :, None] == vm.cls[None, None, :]) & v.seen[:, None, :]
    rh = (obs.h[src][:, :, None] - v.h[:, None, :]) / obs.sigma_h[src][:, :, None]
    ru = (obs.u[src][:, :, None] - v.u[:, None, :]) / obs.sigma_u[src][:, :, None]
    ok = same & (np.abs(rh) <= s.gate_sigma) & (np.abs(ru) <= s.gate_sigma)
    chi2 = np.where(ok, rh * rh + ru * ru, np.inf).min(-1)
    per_box = np.where(obs.valid[src], np.minimum(chi2, s.clutter), 0.0)
    return per_box.sum(1)


def _assigned(vm: ViewModel, obs: Observed, src: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``(N, J)``: the instance each box takes at ``Q`` (least chi-square of its class seen), -1 none."""
    v = vm.views(Q, sees=_sight(vm, Q[:, :2]))
    cls = vm.cls[np.maximum(obs.ids[src], 0)]
    same = (cls[:, :, None] == vm.cls[None, None, :]) & v.seen[:, None, :] & obs.valid[src][:, :, None]
    rh = (obs.h[src][:, :, None] - v.h[:, None, :]) / obs.sigma_h[src][:, :, None]
    ru = (obs.u[src][:, :, None] - v.u[:, None, :]) / obs.sigma_u[src][:, :, None]
    chi2 = np.where(same, rh * rh + ru * ru, np.inf)
    best = chi2.argmin(-1)
    return np.where(np.isfinite(chi2.min(-1)), best, -1)


def _residuals(vm: ViewModel, obs: Observed, src: np.ndarray, Q: np.ndarray, inst: np.ndarray) -> np.ndarray:
    boxes, _ = vm.project(Q, np.maximum(inst, 0))
    h, u = boxes[..., 3] - boxes[..., 1], (boxes[..., 0] + boxes[..., 2]) / 2
    r = np.stack([(obs.h[src] - h) / obs.sigma_h[src], (obs.u[src] - u) / obs.sigma_u[src]], -1)
    return np.where((inst >= 0)[..., None], r, 0.0).reshape(len(Q), -1)


def refine(vm: ViewModel, obs: Observed, src: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """A few damped Gauss-Newton steps of each candidate on its boxes' pixel residuals (assignment held
    at the candidate's start), finite-difference Jacobian."""
    inst = _assigned(vm, obs, src, Q)
    Q = Q.copy()
    for _ in range(GN_STEPS):
        r = _residuals(vm, obs, src, Q, inst)
        Jc = np.stack(
            [
                (_residuals(vm, obs, src, Q + np.eye(3)[k] * FD_STEP[k], inst) - r) / FD_STEP[k]
                for k in range(3)
            ],
            -1,
        )  # (N, 2J, 3)
        Jc, r = np.nan_to_num(Jc, posinf=0.0, neginf=0.0), np.nan_to_num(r, posinf=0.0, neginf=0.0)
        A = np.einsum("nik,nil->nkl", Jc, Jc)
        A += (1e-3 * np.trace(A, axis1=1, axis2=2)[:, None, None] + 1e-9) * np.eye(3)  # damped
        g = np.einsum("nik,ni->nk", Jc, r)
        step = np.linalg.solve(A, g[..., None])[..., 0]
        Q -= np.clip(step, -MAX_STEP, MAX_STEP)
    Q[:, 2] = np.arctan2(np.sin(Q[:, 2]), np.cos(Q[:, 2]))
    return Q


def unexplained_seen(vm: ViewModel, obs: Observed, src: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``(N,)``: from ``Q`` an instance would be seen whole that no box of the frame is assigned to."""
    v = vm.views(Q, sees=_sight(vm, Q[:, :2]))
    inst = _assigned(vm, obs, src, Q)
    taken = np.zeros_like(v.usable)
    rows = np.repeat(np.arange(len(Q)), inst.shape[1])
    ok = inst.ravel() >= 0
    taken[rows[ok], inst.ravel()[ok]] = True
    return (v.usable & ~taken).any(1)
