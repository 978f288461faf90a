"""``--add N``: place N new wall-mounted landmarks from a catalogue where they help one frame localize most.

Candidates lie every :data:`SPACING` metres along both faces of every wall's solid pieces and along the
floor's edges (the outer walls), each catalogue item at its mounting height, facing away from the wall.
A candidate is refused where it would hang in a door opening (it must fit whole on a solid piece), inside
another landmark (footprints and heights overlapping, grown by :data:`CLEARANCE`), inside a wall (at a
corner) or with no free floor in front of it.

The choice is greedy. A new landmark of a class of its own tells the associator which instance it is, so
it localizes every pose that sees it and one other box (a look-alike would have to map it onto itself):
each candidate's gain is the number of not-yet-localized scoring poses that see it usable and see another
box already. The scoring poses are the plan's cells (every second one in x and y, half the headings) or,
better, the poses the robot will take (``--poses``: a route, or where it will look). For the
:data:`TOP_EXACT` candidates of the largest gains, the scoring poses they reach are predicted again exactly
(:func:`predict_poses`, which also judges an instance of an existing class); the best of those is added,
and the next is chosen, at least :data:`APART` metres from those placed. Greedy cannot see that two new
landmarks localize a pose together that neither reaches alone, so a second pass then takes each placed
landmark out in turn and puts the best candidate in its place when that gains more, with the others
placed, than the one taken out (a one-swap refinement, as k-medoids' swap step).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from workbench.core.camera import Camera
from workbench.core.config import load_yaml
from workbench.core.errors import InputError
from workbench.core.landmark import Landmark
from workbench.core.site import Site
from workbench.core.walls import quads_overlap

from ..association.refine import FreeFloor
from .grid import plan_poses
from .predict import predict_poses
from .settings import PlanSettings
from .views import ViewModel

SPACING = 0.5  # metres between candidate positions along a face
CLEARANCE = 0.1  # metres a new landmark keeps from every other one
APART = 1.5  # metres between two placed landmarks
STANDOFF = 0.005  # metres between a wall's face and a landmark's back
MAX_ADD = 50
MAX_ITEMS = 50
MAX_CANDIDATES = 20_000
MAX_POSES_FILE = 200_000
TOP_EXACT = 6  # candidates of the best approximate gains whose gain is predicted exactly, each pick


@dataclass(frozen=True)
class Item:
    """A catalogue entry: a flat wall-mounted landmark (metres). ``class_name`` empty: each placed one is a
    class of its own, ``name_K``; else an instance of that (existing) class."""

    name: str
    width: float
    height: float
    depth: float
    z: float
    class_name: str = ""


#: The built-in catalogue: a framed picture, a coloured room sign and a poster, each its own new class.
BUILT_IN = (
    Item("framed_picture", width=0.60, height=0.45, depth=0.04, z=1.30),
    Item("room_sign", width=0.30, height=0.30, depth=0.02, z=1.50),
    Item("poster", width=0.60, height=0.85, depth=0.01, z=1.00),
)


def load_catalogue(path: str | Path) -> tuple[Item, ...]:
    """Items from a YAML list of ``{name, width, height, depth, z[, class]}`` (metres); one clear error
    naming the file, the entry and the field otherwise."""
    data = load_yaml(path)
    if isinstance(data, Mapping) and "items" in data:
        data = data["items"]
    if not isinstance(data, list) or not data or len(data) > MAX_ITEMS:
        raise InputError(
            f"a catalogue must be a list of 1 to {MAX_ITEMS} items",
            file=str(path),
            field="items",
            value=type(data).__name__ if not isinstance(data, list) else len(data),
        )
    return tuple(_item(entry, k, str(path)) for k, entry in enumerate(data))


def _item(entry: object, k: int, file: str) -> Item:
    where = f"items[{k}]"
    if not isinstance(entry, Mapping):
        raise InputError("a catalogue item must be a mapping", file=file, field=where, value=entry)
    unknown = set(entry) - {"name", "width", "height", "depth", "z", "class"}
    if unknown:
        raise InputError(
            "unknown catalogue key",
            file=file,
            field=f"{where}.{sorted(unknown)[0]}",
            value=sorted(unknown)[0],
        )
    name = entry.get("name")
    if not isinstance(name, str) or not name.strip() or not name.replace("_", "").replace("-", "").isalnum():
        raise InputError(
            "name must be a word (letters, digits, _ or -)", file=file, field=f"{where}.name", value=name
        )
    nums = {}
    for key, least in (("width", 0.0), ("height", 0.0), ("depth", 0.0), ("z", -1.0)):
        v = entry.get(key)
        ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        if not ok or (v <= least if key != "z" else v < 0) or v > 20:
            need = "a number from 0 to 20" if key == "z" else "a positive number up to 20"
            raise InputError(f"{key} must be {need} (metres)", file=file, field=f"{where}.{key}", value=v)
        nums[key] = float(v)
    cls = entry.get("class", "")
    if not isinstance(cls, str):
        raise InputError("class must be a class name", file=file, field=f"{where}.class", value=cls)
    return Item(name.strip(), nums["width"], nums["height"], nums["depth"], nums["z"], cls.strip())


def check_items(items: Sequence[Item], site: Site, camera: Camera, file: str | None) -> None:
    """An item's class must be the site's when it names one, and it must hang below the walls' top."""
    for k, it in enumerate(items):
        if it.class_name and it.class_name not in site.classes:
            raise InputError(
                f"class is not one of the site's classes ({', '.join(site.classes)})",
                file=file,
                field=f"items[{k}].class",
                value=it.class_name,
            )
        if it.z + it.height > site.wall_height:
            raise InputError(
                f"the item's top (z + height) must lie below the site's wall height ({site.wall_height:g} m)",
                file=file,
                field=f"items[{k}].z",
                value=it.z,
            )


def candidates(site: Site, items: Sequence[Item]) -> list[Landmark]:
    """Every admissible placement of every item (see the module docstring), as landmarks."""
    faces = _faces(site)
    free = FreeFloor.from_site(site)
    out: list[Landmark] = []
    for it in items:
        for a, b, normal, offset in faces:
            length = float(np.hypot(*(b - a)))
            span = length - it.width - 2 * CLEARANCE
            if span < 0:
                continue
            ts = np.arange(it.width / 2 + CLEARANCE, length - it.width / 2 - CLEARANCE + 1e-9, SPACING)
            along = (b - a) / length
            yaw = math.atan2(normal[0], -normal[1])  # front_normal(yaw) = normal
            for t in ts:
                p = a + along * t + normal * (offset + it.depth / 2 + STANDOFF)
                out.append(_landmark(it, p, yaw))
    out = [lm for lm in out if _fits(lm, site, free)]
    return out[:MAX_CANDIDATES]


def _landmark(it: Item, p: np.ndarray, yaw: float) -> Landmark:
    cls = it.class_name or it.name
    return Landmark(
        cls,
        float(p[0]),
        float(p[1]),
        it.z,
        it.width,
        it.depth,
        it.height,
        yaw,
        "wall",
        id=f"{cls}@{p[0]:.2f},{p[1]:.2f}",
    )


def _faces(site: Site) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """``(a, b, outward normal, offset from the line)`` of every face a landmark may hang on: both sides
    of each solid wall piece (openings cut out), and the floor's edges, facing in."""
    out = []
    for w in site.walls:
        for a, b in w.pieces(w.solid_intervals()):
            d = (b - a) / max(float(np.hypot(*(b - a))), 1e-12)
            n = np.array([-d[1], d[0]])
            out += [(a, b, n, w.thickness / 2), (a, b, -n, w.thickness / 2)]
    floor = np.asarray(site.floor, dtype=float)
    for a, b in zip(floor, np.roll(floor, -1, axis=0)):
        d = (b - a) / max(float(np.hypot(*(b - a))), 1e-12)
        out.append((a, b, np.array([-d[1], d[0]]), 0.0))  # counter-clockwise floor: left is inside
    return out


def _fits(lm: Landmark, site: Site, free: FreeFloor) -> bool:
    fp = lm.footprint()
    normal = np.array([math.sin(lm.yaw), -math.cos(lm.yaw)])
    ahead = lm.position + normal * np.array([[0.3], [0.6]])
    if not free(ahead).all() or not site.on_floor(fp).all() or (site.in_wall(fp) >= 0).any():
        return False
    # inside another landmark: footprints and heights both overlap (a picture may hang above a bed)
    others = [
        o for o in site.landmarks if o.z < lm.z + lm.height + CLEARANCE and lm.z < o.z + o.height + CLEARANCE
    ]
    if not others:
        return True
    grown = np.array([_grown(o) for o in others])
    return not quads_overlap(np.broadcast_to(_grown(lm), grown.shape), grown).any()


def _grown(lm: Landmark) -> np.ndarray:
    return replace(lm, width=lm.width + 2 * CLEARANCE, depth=lm.depth + 2 * CLEARANCE).footprint()


def scoring_poses(site: Site, settings: PlanSettings) -> tuple[np.ndarray, np.ndarray]:
    """Every second planned cell in x and y, every second heading: ``X (P, 3)`` and the line of sight."""
    grid, cells, theta = plan_poses(site, settings)
    ny = grid.shape[1]
    ix, iy = cells // ny, cells % ny
    cells = cells[(ix % 2 == 0) & (iy % 2 == 0)]
    theta = theta[::2] if len(theta) > 1 else theta
    centres = np.column_stack(
        [grid.origin[0] + (cells // ny + 0.5) * grid.cell, grid.origin[1] + (cells % ny + 0.5) * grid.cell]
    )
    X = np.column_stack([np.repeat(centres, len(theta), axis=0), np.tile(theta, len(cells))])
    return X, np.repeat(grid.sees[cells], len(theta), axis=0)


def add_landmarks(
    site: Site,
    camera: Camera,
    n: int,
    items: Sequence[Item] = BUILT_IN,
    settings: PlanSettings | None = None,
    poses: np.ndarray | None = None,
    *,
    refine: bool = True,
    progress: bool = False,
) -> tuple[Site, list[dict]]:
    """The site with ``n`` landmarks added greedily, then (``refine``) each placed one moved once where the
    others now make it worth most (see the module docstring), and per landmark its item, place and gain.
    ``poses (P, 3)``: score on these instead of the plan's grid (where the robot will be and look: a
    route, a render's poses). ``progress`` shows a tqdm bar over the picks and the moves."""
    s = PlanSettings() if settings is None else settings
    cands = candidates(site, items)
    if poses is None:
        X, sees = scoring_poses(site, s)
    else:
        X = np.asarray(poses, dtype=float).reshape(-1, 3)
        sees = site.line_of_sight(X[:, :2], site.positions()) if len(X) else None
    if not cands or not len(X) or n < 1:
        return site, []
    vm = ViewModel(site, camera, s)
    g = _Greedy(site, camera, s, X, cands, candidate_views(vm, ViewModel(site, camera, s, landmarks=cands),
                                                           X, sees))
    g.loc = predict_poses(site, camera, X, s, sees=sees, model=vm).p_localized.copy()
    # boxes a new landmark can pair with: a large floor-standing look-alike alone seeds no pose
    g.nbox = firm_boxes(vm, X, sees)
    from tqdm import tqdm

    with tqdm(total=2 * n if refine else n, desc="place", unit="step", disable=not progress) as bar:
        for _ in range(n):
            if not g.place():
                break
            bar.update()
        bar.total = len(g.placed) * (2 if refine else 1)
        for j in range(len(g.placed) if refine else 0):
            g.swap(j)
            bar.update()
    return g.renumbered(site)


class _Greedy:
    """The placement's state: the site so far, each scoring pose's localized probability (``loc``) and
    firm box count (``nbox``), and the placed landmarks with the candidates they came from."""

    def __init__(self, site: Site, camera: Camera, s: PlanSettings, X: np.ndarray, cands: list[Landmark],
                 V: np.ndarray) -> None:
        self.site, self.camera, self.s, self.X, self.cands, self.V = site, camera, s, X, cands, V
        self.pos = np.array([c.position for c in cands])
        self.loc = np.zeros(len(X))
        self.nbox = np.zeros(len(X), dtype=int)
        self.placed: list[tuple[Landmark, int]] = []
        self.picks: list[dict] = []
        self.counts: dict[str, int] = {}

    def _alive(self, skip: int | None = None) -> np.ndarray:
        alive = np.ones(len(self.cands), dtype=bool)
        for k, (_, c) in enumerate(self.placed):
            if k != skip:
                alive &= np.hypot(*(self.pos - self.pos[c]).T) >= APART
        return alive

    def _best(self, alive: np.ndarray) -> tuple | None:
        """The best trial among the :data:`TOP_EXACT` candidates of the largest approximate gains."""
        approx = ((1.0 - self.loc) * (self.nbox >= 1)) @ self.V
        approx[~alive] = -1
        top = [int(c) for c in np.argsort(-approx, kind="stable")[:TOP_EXACT] if approx[c] > 0]
        trials = [
            (_trial(self.site, self.camera, self.s, self.X, self.V[:, c], self.loc,
                    _named(self.cands[c], dict(self.counts), self.site)), c)
            for c in top
        ]
        return max(trials, key=lambda t: t[0][0]) if trials else None

    def _commit(self, trial: tuple, c: int) -> Landmark:
        _, new_site, reach, again, sees_new = trial
        lm = _named(self.cands[c], self.counts, self.site)
        self.site = new_site
        self.loc[reach] = again.p_localized
        self.nbox[reach] = firm_boxes(ViewModel(self.site, self.camera, self.s), self.X[reach], sees_new)
        return lm

    def place(self) -> bool:
        """Add the best candidate; False when none gains."""
        best = self._best(self._alive())
        if best is None or best[0][0] <= 0:
            return False
        trial, c = best
        lm = self._commit(trial, c)
        self.placed.append((lm, c))
        self.picks.append(_pick(lm, trial[0], float(self.loc.mean())))
        return True

    def swap(self, j: int) -> None:
        """Take placed landmark ``j`` out and put the best candidate in its place, when that gains more
        than ``j`` did with the others placed (greedy placed it before them)."""
        lm, c_old = self.placed[j]
        without = replace(self.site, landmarks=tuple(o for o in self.site.landmarks if o.id != lm.id))
        reach = self.V[:, c_old] | (self.loc > 0)  # an instance of an existing class may make look-alikes
        sees = without.line_of_sight(self.X[reach, :2], without.positions()) if reach.any() else None
        before = (self.site, self.loc.copy(), self.nbox.copy())
        again = predict_poses(without, self.camera, self.X[reach], self.s, sees=sees)
        worth = float(self.loc[reach].sum() - again.p_localized.sum())
        self.site = without
        self.loc[reach] = again.p_localized
        self.nbox[reach] = firm_boxes(ViewModel(without, self.camera, self.s), self.X[reach], sees)
        best = self._best(self._alive(skip=j))
        if best is None or best[0][0] <= worth + 1e-6:
            self.site, self.loc, self.nbox = before  # it stays where it was
            return
        trial, c = best
        new = self._commit(trial, c)
        self.placed[j] = (new, c)
        moved = f"{lm.x:.2f}, {lm.y:.2f}"
        self.picks[j] = {**_pick(new, trial[0], float(self.loc.mean())), "moved_from": moved}

    def renumbered(self, original: Site) -> tuple[Site, list[dict]]:
        """The site and picks with the placed landmarks named ``name_1``, ``name_2``... in placing
        order again (a moved one took a new number)."""
        counts: dict[str, int] = {}
        names = {lm.id: _named(self.cands[c], counts, original) for lm, c in self.placed}
        site = replace(self.site, landmarks=tuple(names.get(o.id, o) for o in self.site.landmarks))
        picks = [{**p, "id": names[p["id"]].id, "class": names[p["id"]].class_name} for p in self.picks]
        return site, picks


def _pick(lm: Landmark, gain: float, localized: float) -> dict:
    return {
        "id": lm.id,
        "class": lm.class_name,
        "x": lm.x,
        "y": lm.y,
        "z": lm.z,
        "yaw_deg": math.degrees(lm.yaw) % 360,
        "width": lm.width,
        "height": lm.height,
        "gain_poses": round(float(gain), 1),
        "scoring_localized": localized,
    }


def _trial(
    site: Site,
    camera: Camera,
    s: PlanSettings,
    X: np.ndarray,
    seen: np.ndarray,
    loc: np.ndarray,
    lm: Landmark,
) -> tuple:
    """``lm`` added: the scoring poses localized more (exactly), the site, the poses re-predicted, their
    prediction and line of sight."""
    site = replace(site, landmarks=(*site.landmarks, lm))
    reach = seen | (loc > 0)
    sees = site.line_of_sight(X[reach, :2], site.positions()) if reach.any() else None
    again = predict_poses(site, camera, X[reach], s, sees=sees)
    return float(again.p_localized.sum() - loc[reach].sum()), site, reach, again, sees


def candidate_views(vm: ViewModel, cm: ViewModel, X: np.ndarray, sees: np.ndarray | None) -> np.ndarray:
    """``(P, C)``: each candidate usable from each pose (as the associator takes its box), not mostly behind
    the site's landmarks."""
    from .views import HIDDEN_SHARE, covered

    site = vm.views(X, sees=sees, occlusion=False)
    out = np.zeros((len(X), len(cm.positions)), dtype=bool)
    step = 256
    for a in range(0, len(cm.positions), step):
        c = cm.views(X, ids=np.arange(a, min(a + step, len(cm.positions))), occlusion=False)
        out[:, a : a + step] = c.usable & (
            covered(c.boxes, c.d2, site.boxes, site.seen, site.d2) <= HIDDEN_SHARE
        )
    return out


def firm_boxes(vm: ViewModel, X: np.ndarray, sees: np.ndarray | None) -> np.ndarray:
    """Usable boxes per pose, a large floor-standing look-alike counted only beside another box."""
    usable = vm.views(X, sees=sees).usable
    firm = (usable & ~vm.loose).sum(1)
    return np.where(firm >= 1, usable.sum(1), 0)


def read_poses(path: str | Path, site: Site) -> np.ndarray:
    """``(P, 3)`` poses in metres and radians from a CSV with ``x, y, heading_deg`` (site units; the
    poses.csv of ``lwb synth`` or of a logged route), each on the site's floor."""
    from ..io import read_poses_csv

    rows = read_poses_csv(path, required=("x", "y", "heading_deg"))
    if not rows or len(rows) > MAX_POSES_FILE:
        raise InputError(
            f"must hold 1 to {MAX_POSES_FILE:,} poses", file=str(path), field="rows", value=len(rows)
        )
    out = np.empty((len(rows), 3))
    for i, row in enumerate(rows):
        for k, key in enumerate(("x", "y", "heading_deg")):
            text = row.get(key, "")
            try:
                v = float(text)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise InputError(
                    "must be a finite number", file=str(path), field=f"row {i + 2}: {key}", value=text
                )
            out[i, k] = v * site.scale if k < 2 else math.radians(v)
    off = np.flatnonzero(~site.on_floor(out[:, :2]))
    if len(off):
        i = int(off[0])
        raise InputError(
            "lies off the site's floor",
            file=str(path),
            field=f"row {i + 2}: x, y",
            value=f"{rows[i]['x']}, {rows[i]['y']}",
        )
    return out


def _named(lm: Landmark, counts: dict[str, int], site: Site) -> Landmark:
    """A new class ``name_K`` for a catalogue item of its own, or a new id of an existing class."""
    base = lm.class_name
    counts[base] = counts.get(base, 0) + 1
    k = counts[base]
    if base in site.classes and not base.startswith(tuple(f"{b}_" for b in ())):
        existing = set(site.ids)
        while f"{base}-planned-{k}" in existing:
            k += 1
        return replace(lm, id=f"{base}-planned-{k}")
    while f"{base}_{k}" in site.classes:
        k += 1
    return replace(lm, class_name=f"{base}_{k}", id=f"{base}_{k}")
