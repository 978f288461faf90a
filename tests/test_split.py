"""split_dataset: a partition, deterministic, groups and duplicates kept together, classes covered."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.core.annotations import Dataset, ImageAnnotation, ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.errors import ConfigError, InputError
from workbench.datasets.split import SplitSettings, split_dataset, split_summary, write_split


def _hadamard(k: int) -> int:
    """64-bit Walsh-Hadamard code word k: distinct words differ in exactly 32 bits."""
    return sum(1 << i for i in range(64) if bin(i & k).count("1") % 2)


def _image(path: str, classes: list[str], **attributes: object) -> ImageAnnotation:
    objects = [ObjectAnnotation(c, Box(1.0, 2.0, 11.0 + k, 22.0)) for k, c in enumerate(classes)]
    return ImageAnnotation(path, 64, 48, objects, attributes=attributes)


@st.composite
def split_cases(draw: st.DrawFn) -> tuple[Dataset, dict[str, int], dict[str, object]]:
    n = draw(st.integers(0, 10))
    n_classes = draw(st.integers(1, 4))
    classes = [f"c{k}" for k in range(n_classes)]
    images, hashes = [], {}
    for i in range(n):
        labels = draw(st.lists(st.sampled_from(classes), max_size=3))
        folder = draw(st.sampled_from(["a", "b", "c", "d/e"]))
        path = f"{folder}/img{i}.jpg"
        images.append(_image(path, labels, session=draw(st.integers(0, 3))))
        dup = draw(st.one_of(st.none(), st.integers(0, 2)))  # images sharing a code are duplicates
        hashes[path] = _hadamard(1 + (dup if dup is not None else 3 + i))
    kwargs = {
        "val": draw(st.sampled_from([0.1, 0.25, 0.0])),
        "test": draw(st.sampled_from([0.0, 0.0, 0.2])),
        "seed": draw(st.integers(0, 2**32 - 1)),
        "group_key": draw(st.sampled_from([None, "folder", "session"])),
    }
    return Dataset("/data", images, classes), hashes, kwargs


def _groups(ds: Dataset, hashes: dict[str, int], group_key: str | None) -> list[set[int]]:
    """The groups that must stay together, computed here independently of the module."""
    parent = list(range(len(ds.images)))

    def find(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    def key(im: ImageAnnotation) -> object:
        return {None: None, "folder": im.path.rsplit("/", 1)[0]}.get(group_key, im.attributes.get("session"))

    for i, a in enumerate(ds.images):
        for j, b in enumerate(ds.images[:i]):
            same_key = group_key is not None and key(a) == key(b)
            if same_key or hashes[a.path] == hashes[b.path]:
                parent[find(i)] = find(j)
    groups: dict[int, set[int]] = {}
    for i in range(len(ds.images)):
        groups.setdefault(find(i), set()).add(i)
    return list(groups.values())


def _feasible(has: np.ndarray, required: np.ndarray) -> bool:
    """Brute force: does any assignment of groups to splits meet every (split, class) need?"""
    n_splits, n_groups = required.shape[0], has.shape[0]
    combos = np.indices((n_splits,) * n_groups).reshape(n_groups, -1).T  # (K, G)
    ok = np.ones(len(combos), dtype=bool)
    for s in range(n_splits):
        present = ((combos == s).astype(int) @ has.astype(int)) > 0  # (K, C)
        ok &= (present | ~required[s]).all(1)
    return bool(ok.any())


@settings(max_examples=200, deadline=None, derandomize=True)
@given(split_cases())
def test_split_properties(case: tuple[Dataset, dict[str, int], dict[str, object]]) -> None:
    ds, hashes, kwargs = case
    out = split_dataset(ds, SplitSettings(**kwargs), hashes=hashes)
    active = ["train"] + [s for s in ("val", "test") if kwargs[s] > 0]
    # a partition of the same images, in the same order, objects untouched, the input untouched
    assert [im.path for im in out.images] == [im.path for im in ds.images]
    assert [im.objects for im in out.images] == [im.objects for im in ds.images]
    assert all(im.split in active for im in out.images)
    assert all(im.split is None for im in ds.images)
    # same seed, same split, whatever the input order
    again = split_dataset(ds.with_images(ds.images[::-1]), SplitSettings(**kwargs), hashes=hashes)
    assert {im.path: im.split for im in again.images} == {im.path: im.split for im in out.images}
    # groups (key and duplicates) never straddle splits
    groups = _groups(ds, hashes, kwargs["group_key"])
    for g in groups:
        assert len({out.images[i].split for i in g}) == 1
    # coverage: a class found in k groups is in the first min(k, splits) splits, unless no split can
    has = np.array([[any(o.class_name == c for i in g for o in ds.images[i].objects) for c in ds.classes]
                    for g in groups], dtype=bool).reshape(len(groups), len(ds.classes))
    required = np.arange(len(active))[:, None] < has.sum(0)[None, :]
    present = np.array([[any(o.class_name == c for im in out.images if im.split == s for o in im.objects)
                         for c in ds.classes] for s in active])
    met = bool((present | ~required).all())
    unmet = out.info["split"]["unmet"]
    assert met == (not unmet)
    if not met:
        assert not _feasible(has, required)


def test_every_class_with_two_images_reaches_val_and_three_reaches_test() -> None:
    images = [_image(f"img{i:03d}.jpg", ["common"]) for i in range(200)]
    images += [_image("r1.jpg", ["rare2"]), _image("r2.jpg", ["rare2", "common"])]
    images += [_image(f"t{i}.jpg", ["rare3"]) for i in range(3)] + [_image("solo.jpg", ["solo"])]
    ds = Dataset("/data", images, ["common", "rare2", "rare3", "solo", "unused"])
    out = split_dataset(ds, SplitSettings(val=0.1, test=0.1, seed=3, dedup=False))
    summary = split_summary(out).set_index("class")
    assert summary.loc["rare2", ["images_train", "images_val", "images_test"]].tolist() == [1, 1, 0]
    assert summary.loc["rare3", ["images_train", "images_val", "images_test"]].tolist() == [1, 1, 1]
    assert summary.loc["solo", ["images_train", "images_val", "images_test"]].tolist() == [1, 0, 0]
    assert summary.loc["unused"].sum() == 0
    counts = summary.loc["(all)", ["images_train", "images_val", "images_test"]].tolist()
    assert sum(counts) == 206 and abs(counts[1] - 21) <= 2 and abs(counts[2] - 21) <= 2
    assert out.info["split"]["unmet"] == [] and out.info["split"]["limited_by_grouping"] == []


def test_fractions_are_met_on_a_large_ungrouped_set() -> None:
    rng = np.random.default_rng(0)
    names = [f"c{k}" for k in range(5)]
    images = [_image(f"img{i:04d}.jpg", list(rng.choice(names, size=rng.integers(0, 3))))
              for i in range(1000)]
    out = split_dataset(
        Dataset("/data", images, names),
        SplitSettings(val=0.15, test=0.05, seed=1, dedup=False),
    )
    counts = {s: sum(im.split == s for im in out.images) for s in ("train", "val", "test")}
    assert counts == {"train": 800, "val": 150, "test": 50}
    per_class = split_summary(out).set_index("class")
    for c in names:  # stratified: every class near its share in every split
        total = per_class.loc[c, ["images_train", "images_val", "images_test"]].sum()
        assert abs(per_class.loc[c, "images_val"] - 0.15 * total) <= 0.03 * total


def test_seed_changes_the_split_and_default_is_90_10() -> None:
    images = [_image(f"img{i:03d}.jpg", ["a"]) for i in range(100)]
    ds = Dataset("/data", images, ["a"])
    a, b = (split_dataset(ds, SplitSettings(seed=s, dedup=False)) for s in (0, 1))
    assert sum(im.split == "val" for im in a.images) == 10
    assert {im.split for im in a.images} == {"train", "val"}
    assert [im.split for im in a.images] != [im.split for im in b.images]
    assert a.info["split"]["seed"] == 0 and a.info["split"]["val"] == 0.1


def test_group_limits_coverage_and_says_so() -> None:
    images = [_image("s1/a.jpg", ["x"]), _image("s1/b.jpg", ["x"])] + [
        _image(f"s{i}/c.jpg", ["y"]) for i in range(2, 12)
    ]
    out = split_dataset(Dataset("/data", images, ["x", "y"]), SplitSettings(group_key="folder", dedup=False))
    assert out.images[0].split == out.images[1].split == "train"
    assert out.info["split"]["limited_by_grouping"] == [
        {"class": "x", "images": 2, "groups": 1, "missing_from": ["val"]}
    ]


def test_two_groups_keep_the_bulk_in_train_and_the_fractions_say_so() -> None:
    # one class in a big and a small group: coverage needs both splits; the big one belongs in train
    images = [_image(f"big/{i}.jpg", ["x"]) for i in range(9)] + [_image("small/0.jpg", ["x"])]
    out = split_dataset(
        Dataset("/data", images, ["x"]),
        SplitSettings(val=0.3, group_key="folder", dedup=False),
    )
    assert [im.split for im in out.images] == ["train"] * 9 + ["val"]
    assert out.info["split"]["fractions"] == {"train": 0.9, "val": 0.1}


def test_callable_group_key_and_none_means_ungrouped() -> None:
    images = [_image(f"img{i}.jpg", ["a"]) for i in range(10)]
    out = split_dataset(
        Dataset("/data", images, ["a"]),
        SplitSettings(val=0.5, group_key=lambda im: "g" if im.stem < "img5" else None, dedup=False),
    )
    assert len({im.split for im in out.images[:5]}) == 1
    assert out.info["split"]["groups"] == 6


def test_unmet_coverage_is_reported() -> None:
    # three images, three classes, each class in two images: no 2-colouring gives every class both splits
    images = [_image("1.jpg", ["a", "b"]), _image("2.jpg", ["a", "c"]), _image("3.jpg", ["b", "c"])]
    out = split_dataset(Dataset("/data", images, ["a", "b", "c"]), SplitSettings(val=0.3, dedup=False))
    assert len(out.info["split"]["unmet"]) == 1


def test_empty_dataset_splits_to_empty() -> None:
    out = split_dataset(Dataset("/data", [], ["a"]), SplitSettings(val=0.2, test=0.1))
    assert out.images == () and out.info["split"]["groups"] == 0
    assert split_summary(out).to_dict("records") == [{"class": "(all)"}, {"class": "a"}]


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"val": 1.0}, ConfigError, r"val: val must be a fraction in \[0, 1\). Got 1.0 instead"),
        ({"val": -0.1}, ConfigError, r"val must be a fraction in \[0, 1\). Got -0.1 instead"),
        ({"test": "0.1"}, ConfigError, r"test must be a fraction in \[0, 1\). Got '0.1' instead"),
        ({"val": 0.6, "test": 0.4}, ConfigError, r"val \+ test must be below 1 \(train needs images\)"),
        ({"group_key": "session"}, InputError, r"img0.jpg: session: group key 'session' is neither 'folder'"),
    ],
)
def test_bad_arguments(kwargs: dict[str, object], error: type[Exception], match: str) -> None:
    ds = Dataset("/data", [_image("img0.jpg", ["a"])], ["a"])
    with pytest.raises(error, match=match):
        split_dataset(ds, SplitSettings(dedup=False, **kwargs))


def test_dedup_reads_images_and_refuses_missing_ones(tmp_path: Path) -> None:
    ds = Dataset(tmp_path, [_image("missing.jpg", ["a"])], ["a"])
    with pytest.raises(InputError, match=r"missing.jpg: image file does not exist"):
        split_dataset(ds)


def test_write_split_lists_yaml_and_voc_sets(tmp_path: Path) -> None:
    src = tmp_path / "src"
    images = [_image(f"images/img{i}.jpg", ["a" if i % 2 else "b"]) for i in range(10)]
    ds = split_dataset(
        Dataset(src, images, ["b", "a"]),
        SplitSettings(val=0.2, test=0.2, seed=0, dedup=False),
    )
    out = tmp_path / "out"
    written = write_split(ds, out)
    data = yaml.safe_load((out / "data.yaml").read_text())
    assert data == {"train": "train.txt", "val": "val.txt", "test": "test.txt",
                    "names": {0: "b", 1: "a"}}
    for s in ("train", "val", "test"):
        listed = (out / f"{s}.txt").read_text().splitlines()
        expected = [str(src.absolute() / im.path) for im in ds.images if im.split == s]
        assert listed == expected and listed
        ids = (out / "ImageSets" / "Main" / f"{s}.txt").read_text().splitlines()
        assert ids == [im.stem for im in ds.images if im.split == s]
    trainval = (out / "ImageSets" / "Main" / "trainval.txt").read_text().splitlines()
    assert sorted(trainval) == sorted(im.stem for im in ds.images if im.split != "test")
    with open(written["split_summary"], newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["class"] for r in rows] == ["(all)", "b", "a"]
    assert int(rows[0]["images_train"]) + int(rows[0]["images_val"]) + int(rows[0]["images_test"]) == 10
    assert json.loads((out / "split.json").read_text())["splits"] == ["train", "val", "test"]
    assert not src.exists()  # nothing written into the source


def test_write_split_without_test_and_with_colliding_stems(tmp_path: Path) -> None:
    images = [_image("x/img.jpg", ["a"]), _image("y/img.jpg", ["a"])]
    ds = split_dataset(Dataset(tmp_path / "src", images, ["a"]), SplitSettings(val=0.5, dedup=False))
    write_split(ds, tmp_path / "out")
    data = yaml.safe_load((tmp_path / "out" / "data.yaml").read_text())
    assert "test" not in data and not (tmp_path / "out" / "test.txt").exists()
    with_test = split_dataset(
        Dataset(tmp_path / "src", images * 2, ["a"]),
        SplitSettings(val=0.3, test=0.3, dedup=False),
    )
    write_split(with_test, tmp_path / "again")
    assert (tmp_path / "again" / "test.txt").exists()
    write_split(ds, tmp_path / "again")  # the earlier test lists must not outlive their split
    assert not (tmp_path / "again" / "test.txt").exists()
    assert not (tmp_path / "again" / "ImageSets" / "Main" / "test.txt").exists()
    ids = sorted((tmp_path / "out" / "ImageSets" / "Main" / "trainval.txt").read_text().splitlines())
    assert ids == ["x/img", "y/img"]


def test_write_split_refuses_output_inside_source_and_unsplit_images(tmp_path: Path) -> None:
    ds = split_dataset(Dataset(tmp_path, [_image("a.jpg", ["a"])], ["a"]), SplitSettings(dedup=False))
    with pytest.raises(InputError, match=r"OUT: the output folder must lie outside the source dataset"):
        write_split(ds, tmp_path / "splits")
    unsplit = Dataset(tmp_path / "src", [_image("a.jpg", ["a"])], ["a"])
    with pytest.raises(InputError, match=r"split: every image needs a split before writing one"):
        write_split(unsplit, tmp_path / "out")


@pytest.mark.slow
@pytest.mark.realdata
def test_raccoon_duplicates_stay_together_and_bccd_classes_reach_every_split(realdata: Path) -> None:
    from workbench.datasets.io import load_dataset

    raccoon = load_dataset(realdata / "raccoon")
    out = split_dataset(raccoon, SplitSettings(val=0.2, seed=0))
    clusters = out.info["split"]["near_duplicate_clusters"]
    assert len(clusters) == 6  # byte-identical copies in the published set
    split_of = {im.path: im.split for im in out.images}
    assert all(len({split_of[p] for p in c}) == 1 for c in clusters)
    assert sum(s == "val" for s in split_of.values()) == 40
    bccd = split_dataset(load_dataset(realdata / "bccd" / "BCCD"), SplitSettings(val=0.1, test=0.1, seed=0))
    summary = split_summary(bccd).set_index("class")
    counts = summary.loc[["WBC", "RBC", "Platelets"], ["images_train", "images_val", "images_test"]]
    assert (counts > 0).all().all()


def test_greedy_fallback_reports_what_it_cannot_meet() -> None:
    from workbench.datasets.split import _assign

    # groups g0 = {c1, c2}, g1 = {c0, c1}, g2 = {c0}: c2 puts g0 in train, so c1 reaches val only through
    # g1; the greedy seeds give train the largest group holding c0 (g1) and leave c1 out of val
    presence = np.array([[0, 1, 2], [2, 2, 0], [2, 0, 0]])
    sizes, fractions = np.array([2, 3, 2]), np.array([0.9, 0.1])
    exact, unmet = _assign(presence, sizes, fractions, np.random.default_rng(0))
    assert unmet == [] and exact.tolist() == [0, 1, 0]
    greedy, unmet = _assign(presence, sizes, fractions, np.random.default_rng(0), budget=0)
    has = presence > 0
    missing = {(c, s) for s in (0, 1) for c in range(presence.shape[1])
               if has[:, c].sum() > s and not has[greedy == s, c].any()}
    assert {(int(c), int(s)) for c, s in unmet} == missing and missing
