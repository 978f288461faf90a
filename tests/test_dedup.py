"""Perceptual hash and near-duplicate clusters."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from workbench.core.annotations import Dataset, ImageAnnotation
from workbench.core.errors import InputError
from workbench.datasets.dedup import (
    DEFAULT_MAX_DISTANCE,
    cluster_hashes,
    find_near_duplicates,
    hamming_matrix,
    hash_dataset,
    hash_file,
    phash,
)


def _scene(seed: int, size: tuple[int, int] = (240, 320)) -> np.ndarray:
    """A textured colour image: smooth random blobs, different for every seed."""
    rng = np.random.default_rng(seed)
    low = rng.integers(0, 256, size=(6, 8, 3), dtype=np.uint8)
    img = cv2.resize(low, (size[1], size[0]), interpolation=cv2.INTER_CUBIC)
    return cv2.GaussianBlur(img, (0, 0), 3)


def _write(path: Path, img: np.ndarray, quality: int = 95) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(path.suffix, img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    path.write_bytes(buf.tobytes())


def _dataset(root: Path, paths: list[str]) -> Dataset:
    return Dataset(root, [ImageAnnotation(p, 1, 1) for p in paths], ())


@pytest.fixture()
def dup_folder(tmp_path: Path) -> Path:
    base = _scene(1)
    _write(tmp_path / "a.jpg", base)
    _write(tmp_path / "b_small.jpg", cv2.resize(base, (160, 120), interpolation=cv2.INTER_AREA), quality=90)
    _write(tmp_path / "c_recompressed.jpg", base, quality=40)
    brighter = np.clip(base.astype(np.int16) + 15, 0, 255).astype(np.uint8)
    _write(tmp_path / "d_bright.png", brighter)
    _write(tmp_path / "e_other.jpg", _scene(2))
    _write(tmp_path / "f_other.jpg", _scene(3))
    return tmp_path


def test_resized_recompressed_brightened_copies_cluster_and_other_images_do_not(dup_folder: Path) -> None:
    paths = ["f_other.jpg", "d_bright.png", "a.jpg", "e_other.jpg", "c_recompressed.jpg", "b_small.jpg"]
    clusters = find_near_duplicates(_dataset(dup_folder, paths))
    assert clusters == [["a.jpg", "b_small.jpg", "c_recompressed.jpg", "d_bright.png"]]


def test_copies_are_close_and_different_scenes_far(dup_folder: Path) -> None:
    h = {p.name: hash_file(p) for p in sorted(dup_folder.iterdir())}
    d = hamming_matrix([h["a.jpg"]], [h["b_small.jpg"], h["c_recompressed.jpg"], h["d_bright.png"]])
    assert d.max() <= 6
    far = hamming_matrix([h["a.jpg"], h["e_other.jpg"]], [h["e_other.jpg"], h["f_other.jpg"]])
    assert far[0, 0] > DEFAULT_MAX_DISTANCE and far[1, 1] > DEFAULT_MAX_DISTANCE


def test_phash_gray_and_colour_agree_and_is_64_bit() -> None:
    img = _scene(5)
    h = phash(img)
    assert 0 <= h < 2**64
    assert h == phash(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    assert h == phash(cv2.cvtColor(img, cv2.COLOR_BGR2BGRA))


def test_phash_refuses_empty_image() -> None:
    with pytest.raises(ValueError, match=r"non-empty H x W .* Got shape \(0, 0\) instead"):
        phash(np.zeros((0, 0), dtype=np.uint8))


@pytest.mark.parametrize(
    ("hashes", "max_distance", "expected"),
    [
        ({}, 10, []),
        ({"a": 0}, 10, []),
        ({"a": 0, "b": 0b111}, 2, []),
        ({"a": 0, "b": 0b111}, 3, [["a", "b"]]),
        # transitive: a~b (3 bits) and b~c (3 bits) although a and c differ by 6
        ({"c": 0b111111, "a": 0, "b": 0b111}, 3, [["a", "b", "c"]]),
        ({"z": 2**64 - 1, "y": 2**64 - 1, "b": 1, "a": 0}, 0, [["y", "z"]]),
        ({"z": 2**64 - 1, "y": 2**64 - 1, "b": 1, "a": 0}, 1, [["a", "b"], ["y", "z"]]),
    ],
)
def test_cluster_hashes_table(hashes: dict[str, int], max_distance: int, expected: list[list[str]]) -> None:
    assert cluster_hashes(hashes, max_distance=max_distance) == expected


def test_cluster_hashes_rejects_bad_distance() -> None:
    with pytest.raises(ValueError, match=r"max_distance must be in \[0, 64\]. Got 65 instead"):
        cluster_hashes({"a": 0, "b": 1}, max_distance=65)


def test_cluster_hashes_many_blocks_matches_brute_force() -> None:
    rng = np.random.default_rng(0)
    centres = rng.integers(0, 2**63, size=40, dtype=np.uint64)
    hashes = {}
    for i in range(1200):  # more than one block of rows
        flips = rng.choice(64, size=rng.integers(0, 3), replace=False)
        h = int(centres[i % 40]) ^ sum(1 << int(b) for b in flips)
        hashes[f"img{i:04d}"] = h
    clusters = cluster_hashes(hashes, max_distance=4)
    members = {p: k for k, c in enumerate(clusters) for p in c}
    for i in range(0, 1200, 97):
        for j in range(i + 1, 1200, 89):
            if (i - j) % 40 == 0:
                assert members[f"img{i:04d}"] == members[f"img{j:04d}"]
    assert len(clusters) == 40


def test_hash_dataset_strict_and_lenient(dup_folder: Path) -> None:
    (dup_folder / "broken.jpg").write_bytes(b"not an image")
    ds = _dataset(dup_folder, ["a.jpg", "broken.jpg", "missing.jpg"])
    with pytest.raises(InputError, match=r"broken.jpg: not an image file Pillow can read"):
        hash_dataset(ds)
    with pytest.raises(InputError, match=r"missing.jpg: image file does not exist"):
        find_near_duplicates(_dataset(dup_folder, ["missing.jpg"]))
    hashes, unreadable = hash_dataset(ds, skip_unreadable=True)
    assert list(hashes) == ["a.jpg"] and unreadable == ["broken.jpg", "missing.jpg"]


def test_empty_dataset_has_no_clusters(tmp_path: Path) -> None:
    assert find_near_duplicates(_dataset(tmp_path, [])) == []


@pytest.mark.realdata
def test_raccoon_byte_identical_images_cluster(realdata: Path) -> None:
    images = realdata / "raccoon" / "images"
    paths = sorted(p.name for p in images.glob("*.jpg"))
    clusters = find_near_duplicates(_dataset(images, paths))
    by_md5: dict[str, list[str]] = {}
    for p in paths:
        by_md5.setdefault(hashlib.md5((images / p).read_bytes()).hexdigest(), []).append(p)
    identical = sorted((sorted(g) for g in by_md5.values() if len(g) > 1), key=lambda g: g[0])
    assert identical, "the raccoon set is known to hold byte-identical copies"
    member = {p: k for k, c in enumerate(clusters) for p in c}
    for group in identical:
        assert len({member.get(p) for p in group}) == 1 and group[0] in member
