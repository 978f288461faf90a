"""Train/val/test splits that keep groups together and every class represented.

Images are first joined into *groups* that must never straddle splits: images with the same path,
near-duplicate clusters (:mod:`workbench.datasets.dedup`) and, optionally, images that share a group
key (their folder, or an attribute such as a capture session). Groups are then assigned in three
deterministic steps, all driven by one ``np.random.Generator(seed)``:

1. **coverage seeds**: a depth-first search (most constrained class first; the largest group for
   train and the smallest for val and test, so that with few groups the bulk stays in train) for
   groups that put each class in every split it must appear in: train, then val when ``val > 0``,
   then test when ``test > 0``; a class found in ``k`` groups must appear in the first
   ``min(k, splits)`` of them. The search is exact within a node budget; past it (or for very many
   classes) a greedy pass, rarest class first, takes its place;
2. **greedy fill**, largest group first (random order among equals): each group goes to the split
   where it most reduces the squared gap between the split's image and per-class counts and their
   targets (the idea of scikit-learn's ``StratifiedGroupKFold``, for multi-label images and
   arbitrary fractions, which sklearn's splitters do not offer);
3. **repair** (after the greedy fallback only): a class still missing from a split it must appear
   in gets the smallest group holding it moved there from a split that keeps every class it must hold.

A class whose images all lie in fewer groups than the splits it should reach cannot be in all of
them (``info["split"]["limited_by_grouping"]``), and some needs cannot all be met together (three
images with classes {a, b}, {a, c}, {b, c} cannot give every class both train and val); those are
listed in ``info["split"]["unmet"]``.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.config import (
    dump_yaml,  # quotes a class named 1e5, which the reader takes for a float
)
from workbench.core.errors import ConfigError, InputError
from workbench.core.io_utils import atomic_open, atomic_write_json, atomic_write_text

from .dedup import DEFAULT_MAX_DISTANCE, cluster_hashes, hash_dataset

if TYPE_CHECKING:
    import pandas as pd

SPLITS = ("train", "val", "test")
UNASSIGNED = "unassigned"
ALL_ROW = "(all)"
GroupKey = str | Callable[[ImageAnnotation], Hashable | None] | None


def _check_fractions(val: float, test: float) -> None:
    for name, value in (("val", val), ("test", test)):
        if not (isinstance(value, int | float) and 0.0 <= value < 1.0):
            raise ConfigError(f"{name} must be a fraction in [0, 1)", field=name, value=value)
    if val + test >= 1.0:
        total = val + test
        raise ConfigError("val + test must be below 1 (train needs images)", field="val+test", value=total)


def _key_of(group_key: GroupKey) -> Callable[[ImageAnnotation], Hashable | None] | None:
    """``"folder"``: the image's parent folder; another string: that image attribute; or a callable."""
    if group_key is None or callable(group_key):
        return group_key
    if group_key == "folder":
        return lambda im: PurePosixPath(im.path).parent.as_posix()

    def attribute(im: ImageAnnotation) -> Hashable:
        if group_key not in im.attributes:
            known = sorted(im.attributes)
            raise InputError(
                f"group key {group_key!r} is neither 'folder' nor an attribute of this image "
                f"(its attributes: {known or 'none'})",
                file=im.source or im.path, field=group_key, show_value=False,
            )
        return json.dumps(im.attributes[group_key], sort_keys=True, default=str)

    return attribute


def _groups(ds: Dataset, key: Callable | None, clusters: list[list[str]]) -> list[list[int]]:
    """Image indices joined by path, group key and near-duplicate cluster; in canonical order."""
    from scipy.cluster.hierarchy import DisjointSet

    n = len(ds.images)
    sets = DisjointSet(range(n))
    first: dict[tuple[str, Hashable], int] = {}
    for i, im in enumerate(ds.images):
        labels = [("path", im.path)]
        value = None if key is None else key(im)
        if value is not None:
            labels.append(("key", value))
        for label in labels:
            sets.merge(first.setdefault(label, i), i)
    by_path = {}
    for i, im in enumerate(ds.images):
        by_path.setdefault(im.path, i)
    for cluster in clusters:
        members = [by_path[p] for p in cluster if p in by_path]
        for j in members[1:]:
            sets.merge(members[0], j)
    groups = [sorted(s, key=lambda i: (ds.images[i].path, i)) for s in sets.subsets()]
    return sorted(groups, key=lambda g: (ds.images[g[0]].path, g[0]))


class _Assignment:
    """Image and per-class image counts of each split as groups are placed (the state of all steps)."""

    def __init__(self, presence: np.ndarray, sizes: np.ndarray, fractions: np.ndarray) -> None:
        self.presence, self.sizes = presence, sizes  # (G, C) images holding each class, (G,) images
        self.split = np.full(len(sizes), -1)
        self.images = np.zeros(len(fractions))
        self.counts = np.zeros((len(fractions), presence.shape[1]))
        self.target_images = fractions * sizes.sum()
        self.target_counts = fractions[:, None] * presence.sum(0)[None, :]

    def place(self, g: int, s: int) -> None:
        if self.split[g] >= 0:
            self.images[self.split[g]] -= self.sizes[g]
            self.counts[self.split[g]] -= self.presence[g]
        self.split[g] = s
        self.images[s] += self.sizes[g]
        self.counts[s] += self.presence[g]

    def cost(self, g: int, s: int) -> float:
        """Increase of the squared gap to the targets if group ``g`` joins split ``s``."""
        di = self.images[s] - self.target_images[s]
        dc = self.counts[s] - self.target_counts[s]
        p = self.presence[g]
        return float((di + self.sizes[g]) ** 2 - di**2 + ((dc + p) ** 2 - dc**2).sum())


def _required(presence: np.ndarray, n_splits: int) -> np.ndarray:
    """(S, C) bool: split s must hold class c (c lies in more than s groups)."""
    groups_per_class = (presence > 0).sum(0)
    return np.arange(n_splits)[:, None] < groups_per_class[None, :]


def _safe_to_move(a: _Assignment, g: int, required: np.ndarray) -> bool:
    d = a.split[g]
    lost = (a.counts[d] - a.presence[g] <= 0) & (a.presence[g] > 0)
    return not (lost & required[d]).any()


_MAX_NEEDS = 600  # (split, class) needs the exact search takes on; more use the greedy seeds


class _OutOfBudget(Exception):
    pass


def _cover(has: np.ndarray, order: np.ndarray, required: np.ndarray, budget: int) -> dict[int, int] | None:
    """Seed groups (group -> split) meeting every coverage need, by depth-first search; None if none.

    Exact (it finds a cover whenever one exists) within ``budget`` search nodes; the class with the
    least slack (free groups holding it minus splits still needing it) is branched on first, and its
    candidate groups are tried in ``order`` (smallest first), reversed for train (split 0): train is
    the big split, and a small group seeding it would leave a big one for val. Raises _OutOfBudget
    past the budget.
    """
    need = required.copy()  # (S, C) split s still lacks class c
    free = has.sum(0)  # (C,) unplaced groups holding c
    placed: dict[int, int] = {}
    position = np.argsort(order)
    nodes = 0

    def solve() -> bool:
        nonlocal nodes
        nodes += 1
        if nodes > budget:
            raise _OutOfBudget
        lacking = need.sum(0)
        if not lacking.any():
            return True
        if (lacking > free).any():  # each group can fill one split only
            return False
        open_classes = np.nonzero(lacking)[0]
        c = open_classes[np.argmin(free[open_classes] - lacking[open_classes])]
        s = int(np.nonzero(need[:, c])[0][0])
        candidates = [g for g in np.nonzero(has[:, c])[0] if g not in placed]
        for g in sorted(candidates, key=lambda g: -position[g] if s == 0 else position[g]):
            placed[g], filled = s, need[s] & has[g]
            need[s] &= ~has[g]
            free[:] -= has[g]
            if solve():
                return True
            need[s] |= filled
            free[:] += has[g]
            del placed[g]
        return False

    return placed if solve() else None


def _seed_greedily(a: _Assignment, required: np.ndarray, classes: list[int], order: np.ndarray) -> None:
    """The fallback when the search runs out of budget: rarest class first, smallest free group
    (largest for train, as in :func:`_cover`)."""
    position = np.argsort(order)
    for c in classes:
        for s in np.nonzero(required[:, c])[0]:
            free = [g for g in np.nonzero(a.presence[:, c])[0] if a.split[g] < 0]
            if a.counts[s, c] == 0 and free:
                a.place(min(free, key=lambda g: -position[g] if s == 0 else position[g]), s)


def _assign(
    presence: np.ndarray, sizes: np.ndarray, fractions: np.ndarray, rng: np.random.Generator,
    *, budget: int = 5000,
) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Split index of each group, and the (class, split) needs left unmet."""
    a = _Assignment(presence, sizes, fractions)
    n_splits = len(fractions)
    required = _required(presence, n_splits)
    rank = rng.permutation(len(sizes))  # random order among otherwise equal groups
    order = np.lexsort((rank, sizes))  # smallest group first
    rarity = (presence > 0).sum(0)
    classes = sorted(range(presence.shape[1]), key=lambda c: (rarity[c], c))
    try:  # 1. coverage seeds (the search recurses once per need: keep clear of Python's stack limit)
        seeds = _cover(presence > 0, order, required, budget) if required.sum() <= _MAX_NEEDS else None
    except _OutOfBudget:
        seeds = None
    if seeds is not None:
        for g, s in sorted(seeds.items()):
            a.place(g, s)
    else:
        _seed_greedily(a, required, classes, order)
    for g in sorted(np.nonzero(a.split < 0)[0], key=lambda g: (-sizes[g], rank[g])):  # 2. greedy
        a.place(g, min(range(n_splits), key=lambda s: (a.cost(g, s), s)))
    unmet = []
    for c in classes:  # 3. repair (needed only when no cover was found)
        for s in np.nonzero(required[:, c])[0]:
            if a.counts[s, c] > 0:
                continue
            movable = [g for g in np.nonzero(presence[:, c])[0] if _safe_to_move(a, g, required)]
            if movable:
                a.place(min(movable, key=lambda g: (sizes[g], rank[g])), s)
            else:
                unmet.append((c, s))
    return a.split, unmet


def _class_list(ds: Dataset) -> list[str]:
    used = dict.fromkeys(o.class_name for im in ds.images for o in im.objects)
    return [*ds.classes, *(c for c in used if c not in ds.classes)]


@dataclass(frozen=True)
class SplitSettings:
    """How :func:`split_dataset` splits (``lwb split``'s flags).

    Parameters
    ----------
    val : float, default=0.1
        Fraction of the images in the val split, in [0, 1).
    test : float, default=0.0
        Fraction in the test split (0: no test split); ``val + test`` is below 1.
    seed : int, default=0
        The same seed gives the same split, whatever the order of the images.
    group_key : str or callable or None, default=None
        Images of one group share a split: ``"folder"`` (the image's parent folder), the name of an
        image attribute (e.g. a capture session), or a callable ``ImageAnnotation -> key``; None: no
        groups.
    dedup : bool, default=True
        Keep near-duplicate images (pHash) together; reads every image.
    max_distance : int, default=DEFAULT_MAX_DISTANCE
        Near duplicates: pHashes within this many bits.
    """

    val: float = 0.1
    test: float = 0.0
    seed: int = 0
    group_key: GroupKey = None
    dedup: bool = True
    max_distance: int = DEFAULT_MAX_DISTANCE

    def __post_init__(self) -> None:
        _check_fractions(self.val, self.test)


def split_dataset(
    ds: Dataset,
    settings: SplitSettings | None = None,
    *,
    hashes: Mapping[str, int] | None = None,
    progress: bool = False,
) -> Dataset:
    """A copy of ``ds`` with every image's ``split`` set to ``"train"``, ``"val"`` or ``"test"``.

    ``settings`` (default ``SplitSettings()``): ``val`` and ``test`` are fractions of the images
    (``test=0`` makes no test split). Every class with at least 2 images lands in train and val (and
    with 3 in test when ``test > 0``) unless the grouping (``group_key``) makes it impossible, which
    ``info["split"]`` then reports. ``dedup`` keeps near-duplicate images (pHash within
    ``max_distance`` bits; ``hashes`` reuses ones already computed) together, which reads every
    image: a missing one raises :class:`InputError`. The result does not depend on the order of
    ``ds.images``; the same seed gives the same split. ``ds`` itself is not modified.
    """
    s = settings or SplitSettings()
    val, test, seed, group_key, dedup, max_distance = (
        s.val, s.test, s.seed, s.group_key, s.dedup, s.max_distance
    )
    # only the splits asked for take part: with val=0 and test>0, a class of 2 groups goes to train+test
    active = [(name, f) for name, f in zip(SPLITS, (1.0 - val - test, val, test)) if name == "train" or f > 0]
    split_names = [name for name, _ in active]
    if hashes is None and dedup and ds.images:
        hashes, _ = hash_dataset(ds, progress=progress)
    clusters = cluster_hashes(hashes, max_distance=max_distance) if dedup and hashes else []
    groups = _groups(ds, _key_of(group_key), clusters)
    classes = _class_list(ds)
    index = {c: k for k, c in enumerate(classes)}
    presence = np.zeros((len(groups), len(classes)), dtype=np.int64)
    for g, members in enumerate(groups):
        for i in members:
            for c in {o.class_name for o in ds.images[i].objects}:
                presence[g, index[c]] += 1
    sizes = np.array([len(m) for m in groups], dtype=np.int64)
    fractions = np.array([f for _, f in active])
    split_of, unmet = _assign(presence, sizes, fractions, np.random.default_rng(seed))
    names = [split_names[split_of[g]] for g, members in enumerate(groups) for _ in members]
    order = [i for members in groups for i in members]
    by_image = dict(zip(order, names))
    images = [replace(im, split=by_image[i]) for i, im in enumerate(ds.images)]
    info = _split_info(ds, classes, presence, split_names, unmet, clusters, len(groups))
    achieved = Counter(names)
    info["fractions"] = {name: round(achieved[name] / max(len(names), 1), 4) for name in split_names}
    info.update(seed=seed, val=val, test=test, dedup=dedup, max_distance=max_distance,
                group_key=group_key if isinstance(group_key, str) or group_key is None else repr(group_key))
    return replace(ds, images=tuple(images), info={**ds.info, "split": info})


def _split_info(ds, classes, presence, split_names, unmet, clusters, n_groups) -> dict[str, Any]:
    """What the split could not guarantee, for the report: classes limited by grouping, unmet needs."""
    image_counts = np.zeros(len(classes), dtype=np.int64)
    index = {c: k for k, c in enumerate(classes)}
    for im in ds.images:
        for c in {o.class_name for o in im.objects}:
            image_counts[index[c]] += 1
    groups_per_class = (presence > 0).sum(0)
    n_splits = len(split_names)
    limited = [
        {"class": classes[c], "images": int(image_counts[c]), "groups": int(groups_per_class[c]),
         "missing_from": split_names[groups_per_class[c]:min(image_counts[c], n_splits)]}
        for c in range(len(classes))
        if min(groups_per_class[c], n_splits) < min(image_counts[c], n_splits)
    ]
    return {
        "splits": list(split_names),
        "groups": n_groups,
        "near_duplicate_clusters": clusters,
        "limited_by_grouping": limited,
        "unmet": [{"class": classes[c], "split": split_names[s]} for c, s in unmet],
    }


def ordered_splits(ds: Dataset) -> list[str]:
    """train, val, test (those present), then any other split name in order of appearance."""
    present = [UNASSIGNED if im.split is None else im.split for im in ds.images]
    present = list(dict.fromkeys(present))
    return [s for s in SPLITS if s in present] + [s for s in present if s not in SPLITS]


def split_summary(ds: Dataset) -> pd.DataFrame:
    """Images and instances per class and split: one row per class (class order) after a first row
    ``(all)`` counting every image and instance; columns ``images_<split>``, ``instances_<split>``."""
    import pandas as pd

    splits = ordered_splits(ds)
    images: Counter[tuple[str, str]] = Counter()
    instances: Counter[tuple[str, str]] = Counter()
    for im in ds.images:
        s = UNASSIGNED if im.split is None else im.split
        images[ALL_ROW, s] += 1
        instances[ALL_ROW, s] += len(im.objects)
        for c in {o.class_name for o in im.objects}:
            images[c, s] += 1
        for o in im.objects:
            instances[o.class_name, s] += 1
    cols = [f"{k}_{s}" for k in ("images", "instances") for s in splits]
    tables = (("images", images), ("instances", instances))
    rows = [
        {"class": c, **{f"{k}_{s}": counts[c, s] for k, counts in tables for s in splits}}
        for c in [ALL_ROW, *_class_list(ds)]
    ]
    return pd.DataFrame(rows, columns=["class", *cols])


def _voc_ids(ds: Dataset) -> list[str]:
    """VOC image ids (file stems); the path without suffix where stems collide, so no id is ambiguous."""
    stems = [im.stem for im in ds.images]
    if len(set(stems)) == len(set(im.path for im in ds.images)):
        return stems
    return [PurePosixPath(im.path).with_suffix("").as_posix() for im in ds.images]


def write_split(ds: Dataset, out: str | Path) -> dict[str, Path]:
    """Write the split of ``ds`` into ``out`` without copying an image; the files written by role.

    - ``train.txt``, ``val.txt`` (and ``test.txt`` when the split has one): absolute image paths,
      and ``data.yaml`` naming them with ``train``, ``val``, ``test``, ``names`` as Ultralytics
      reads them (no ``path``: the lists are found from the YAML's own folder);
    - ``ImageSets/Main/{train,val,test,trainval}.txt``: VOC image ids;
    - ``split_summary.csv`` (:func:`split_summary`), ``assignments.csv`` (image, split) and, for a
      split made by :func:`split_dataset`, ``split.json`` (its settings, groups, duplicate clusters
      and coverage warnings).

    ``out`` must lie outside the dataset root: the source is never modified. A ``test.txt`` list
    left there by an earlier split with a test set is removed when this split has none.
    """
    import pandas as pd

    out = Path(out).absolute()
    out_r, root_r = out.resolve(), ds.root.resolve()
    if out_r == root_r or root_r in out_r.parents:
        raise InputError("the output folder must lie outside the source dataset", field="OUT", value=str(out))
    if any(im.split is None for im in ds.images):
        raise InputError("every image needs a split before writing one", field="split", value=None)
    asked = ds.info.get("split", {}).get("splits", [])  # a test split asked for is listed even if empty
    lists = list(dict.fromkeys(["train", "val", *ordered_splits(ds), *asked]))
    written = _write_lists(ds, out, lists)
    written["data.yaml"] = _write_data_yaml(ds, out, lists)
    assignments = pd.DataFrame({"image": [im.path for im in ds.images], "split": [im.split for im in ds]})
    for name, table in (("split_summary", split_summary(ds)), ("assignments", assignments)):
        with atomic_open(out / f"{name}.csv") as fh:
            table.to_csv(fh, index=False, lineterminator="\n")
        written[name] = out / f"{name}.csv"
    if "split" in ds.info:
        atomic_write_json(out / "split.json", dict(ds.info["split"]))
        written["split.json"] = out / "split.json"
    return written


def _write_lists(ds: Dataset, out: Path, lists: list[str]) -> dict[str, Path]:
    """``<split>.txt`` of absolute image paths and ``ImageSets/Main/<split>.txt`` of VOC ids."""
    root = ds.root.absolute()
    ids = _voc_ids(ds)
    written: dict[str, Path] = {}
    for s in [*lists, "trainval"]:
        wanted = ("train", "val") if s == "trainval" else (s,)
        members = [i for i, im in enumerate(ds.images) if im.split in wanted]
        if s != "trainval":
            paths = "".join(f"{(root / ds.images[i].path).absolute()}\n" for i in members)
            atomic_write_text(out / f"{s}.txt", paths)
            written[s] = out / f"{s}.txt"
        voc = out / "ImageSets" / "Main" / f"{s}.txt"
        atomic_write_text(voc, "".join(f"{ids[i]}\n" for i in members))
        written[f"voc_{s}"] = voc
    for s in SPLITS:  # a test list of an earlier run with --test would still name its images
        if s not in lists:
            for stale in (out / f"{s}.txt", out / "ImageSets" / "Main" / f"{s}.txt"):
                stale.unlink(missing_ok=True)
    return written


def _write_data_yaml(ds: Dataset, out: Path, lists: list[str]) -> Path:
    data: dict[str, Any] = {}  # no `path`: Ultralytics resolves the lists from the YAML's own folder
    data.update({s: f"{s}.txt" for s in lists})
    data["names"] = dict(enumerate(_class_list(ds)))
    atomic_write_text(out / "data.yaml", dump_yaml(data))
    return out / "data.yaml"
