"""Near-duplicate images: a 64-bit perceptual hash per image and clusters by Hamming distance.

The hash is the DCT pHash (Zauner 2010; the ``imagehash`` package's ``phash``): the image in
grayscale, resized to 32 x 32, its 2-D DCT, the 8 x 8 lowest frequencies compared with their median.
Resizing, JPEG recompression and a small change of brightness or contrast move only a few of the 64
bits (brightness lives in the DC term, which the median leaves out); a different scene moves about
half of them. Two images are near-duplicates when their hashes differ in at most
``max_distance`` bits, and clusters are the connected components of that relation (what a
union-find over all close pairs gives), so A~B and B~C put A, B and C in one cluster.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from workbench.core.annotations import Dataset
from workbench.core.errors import InputError
from workbench.core.images import read_bgr

#: Bits (of 64) two hashes may differ by and still be near-duplicates. Re-encodes and resizes of one
#: photo differ by 0-6 bits; unrelated photos by ~32 (binomial, sd 4), so 10 leaves a wide margin.
DEFAULT_MAX_DISTANCE = 10
HASH_BITS = 64
_BLOCK = 512  # rows of the pairwise distance matrix computed at once (512 x 10k uint64 = 40 MB)


def phash(image: NDArray[np.generic]) -> int:
    """The 64-bit DCT perceptual hash of an image array (H x W gray, or H x W x C BGR/BGRA)."""
    import cv2

    img = np.asarray(image)
    if img.ndim == 3:
        if img.shape[2] == 1:
            img = img[:, :, 0]
        else:
            img = cv2.cvtColor(img[:, :, :3], cv2.COLOR_BGR2GRAY)
    if img.ndim != 2 or img.size == 0:
        shape = np.asarray(image).shape
        raise ValueError(f"image must be a non-empty H x W or H x W x C array. Got shape {shape} instead.")
    small = cv2.resize(img.astype(np.float32), (32, 32), interpolation=cv2.INTER_AREA)
    low = cv2.dct(small)[:8, :8].ravel()
    # the median leaves out the DC term: it only says how bright the image is
    bits = low > np.median(low[1:])
    return int(np.packbits(bits).view(">u8")[0])


def hash_file(path: str | Path) -> int:
    """The pHash of an image file; an unreadable file raises :class:`InputError` naming it."""
    import cv2

    return phash(read_bgr(path, flags=cv2.IMREAD_GRAYSCALE))


def hash_dataset(
    ds: Dataset, *, skip_unreadable: bool = False, progress: bool = False,
    errors: dict[str, str] | None = None,
) -> tuple[dict[str, int], list[str]]:
    """Hashes of every image of ``ds`` by image path, and the paths that could not be read.

    Strict by default: the first missing or undecodable image raises :class:`InputError`. With
    ``skip_unreadable`` such images are left out of the hashes and listed instead (so that a caller
    can report them: nothing is dropped silently); ``errors``, when given, gets why for each.
    """
    from tqdm import tqdm

    hashes: dict[str, int] = {}
    unreadable: list[str] = []
    paths = list(dict.fromkeys(im.path for im in ds.images))
    for rel in tqdm(paths, desc="hashing images", unit="img", disable=not progress, leave=False):
        try:
            hashes[rel] = hash_file(ds.root / rel)
        except InputError as exc:
            if not skip_unreadable:
                raise
            unreadable.append(rel)
            if errors is not None:
                errors[rel] = exc.reason
    return hashes, unreadable


def _popcount(x: NDArray[np.uint64]) -> NDArray[np.uint8]:
    if hasattr(np, "bitwise_count"):  # numpy >= 2.0
        return np.bitwise_count(x)
    table = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)
    return table[x[..., None].view(np.uint8)].sum(-1, dtype=np.uint8)


def hamming_matrix(a: Iterable[int], b: Iterable[int] | None = None) -> NDArray[np.uint8]:
    """Pairwise Hamming distances between two lists of 64-bit hashes: ``(N,) x (M,) -> (N, M)``."""
    ha = np.fromiter((int(h) for h in a), dtype=np.uint64)
    hb = ha if b is None else np.fromiter((int(h) for h in b), dtype=np.uint64)
    return _popcount(ha[:, None] ^ hb[None, :])


def cluster_hashes(hashes: Mapping[str, int], *, max_distance: int = DEFAULT_MAX_DISTANCE) -> list[list[str]]:
    """Clusters (two or more keys) of hashes within ``max_distance`` bits, transitively.

    Deterministic: each cluster is sorted, clusters are sorted by their first key. Distances are
    computed in blocks of rows with a vectorised popcount, so 10,000 hashes take well under a second.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if not 0 <= max_distance <= HASH_BITS:
        raise ValueError(f"max_distance must be in [0, {HASH_BITS}]. Got {max_distance} instead.")
    keys = sorted(hashes)
    n = len(keys)
    if n < 2:
        return []
    h = np.fromiter((int(hashes[k]) for k in keys), dtype=np.uint64, count=n)
    rows, cols = [], []
    for start in range(0, n, _BLOCK):
        block = _popcount(h[start : start + _BLOCK, None] ^ h[None, :])
        i, j = np.nonzero(block <= max_distance)
        keep = i + start < j  # each pair once, no self pairs
        rows.append(i[keep] + start)
        cols.append(j[keep])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(r.size, dtype=np.int8), (r, c)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    groups: dict[int, list[str]] = {}
    for key, label in zip(keys, labels):
        groups.setdefault(int(label), []).append(key)
    return sorted((g for g in groups.values() if len(g) > 1), key=lambda g: g[0])


def find_near_duplicates(
    ds: Dataset,
    *,
    max_distance: int = DEFAULT_MAX_DISTANCE,
    hashes: Mapping[str, int] | None = None,
    progress: bool = False,
) -> list[list[str]]:
    """Clusters of near-duplicate images of ``ds`` as lists of image paths (relative to the root).

    Only clusters of two or more images are returned, each sorted, in order of their first path.
    ``hashes`` (path -> hash, from :func:`hash_dataset`) avoids reading the images again; without it
    every image is read, and a missing or undecodable one raises :class:`InputError`.
    """
    if hashes is None:
        hashes, _ = hash_dataset(ds, progress=progress)
    return cluster_hashes(hashes, max_distance=max_distance)
