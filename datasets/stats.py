"""What a dataset holds: per class and per split counts, box sizes and shapes, empty images.

:func:`compute_stats` reads nothing from disk (it works on the annotations alone) and returns
pandas tables; :func:`write_stats` writes them as CSV/JSON with PNG histograms. Box sizes are taken
as annotated (degenerate boxes included, so the numbers add up to what the files hold): ``aspect``
is width / height and NaN for a box of zero height, relative sizes are NaN for an image of unknown
size. The split ``"all"`` is the whole dataset; images without a split in a dataset that has splits
count under ``"unassigned"``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from workbench.core.annotations import Dataset
from workbench.core.io_utils import atomic_open, atomic_write_json
from workbench.core.plotting import subplots

SPLITS = ("train", "val", "test")  # listed first, in this order; other split names follow as met
ALL = "all"
UNASSIGNED = "unassigned"
HIST_QUANTITIES = ("width", "height", "area", "aspect")
SUMMARY_QUANTITIES = ("width", "height", "area", "rel_width", "rel_height", "rel_area", "aspect")


@dataclass(frozen=True)
class DatasetStats:
    """Tables describing one dataset.

    ``boxes``: one row per object (split, image, class, difficult, the box and its sizes).
    ``images``: one row per image (split, image, width, height, objects, empty).
    ``per_class``: one row per (split, class): instances, images holding the class, and
    ``<q>_mean/_median/_min/_max`` for q in width, height, area (pixels), rel_width, rel_height,
    rel_area (fractions of the image) and aspect (width / height).
    ``per_split``: one row per split: images, empty images, instances, classes present.
    ``near_duplicates``: clusters of image paths when they were computed, else None.
    """

    classes: tuple[str, ...]
    boxes: pd.DataFrame
    images: pd.DataFrame
    per_class: pd.DataFrame
    per_split: pd.DataFrame
    near_duplicates: list[list[str]] | None = None
    unhashed: list[str] = field(default_factory=list)

    @property
    def splits(self) -> tuple[str, ...]:
        return tuple(self.per_split["split"])

    def class_table(self, split: str = ALL) -> pd.DataFrame:
        """The per-class rows of one split, indexed by class name."""
        return self.per_class[self.per_class["split"] == split].drop(columns="split").set_index("class")

    def straddling(self) -> list[list[str]]:
        """Near-duplicate clusters whose images lie in more than one split (train/val leakage)."""
        split_of = dict(zip(self.images["image"], self.images["split"]))
        return [c for c in self.near_duplicates or () if len({split_of.get(p) for p in c}) > 1]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (NaN becomes null)."""
        return {
            "classes": list(self.classes),
            "per_split": _records(self.per_split),
            "per_class": _records(self.per_class),
            "near_duplicates": self.near_duplicates,
            "near_duplicates_across_splits": self.straddling() if self.near_duplicates is not None else None,
            "unhashed_images": list(self.unhashed),
        }


def _split_names(ds: Dataset) -> list[str | None]:
    if not ds.splits:
        return [None] * len(ds.images)
    return [UNASSIGNED if im.split is None else im.split for im in ds.images]


def _tables(ds: Dataset) -> tuple[pd.DataFrame, pd.DataFrame]:
    splits = _split_names(ds)
    box_rows, image_rows = [], []
    for im, split in zip(ds.images, splits):
        image_rows.append(
            {"split": split, "image": im.path, "width": im.width, "height": im.height,
             "objects": len(im.objects), "empty": not im.objects}
        )
        for i, obj in enumerate(im.objects):
            b = obj.box
            box_rows.append(
                {"split": split, "image": im.path, "object": i, "class": obj.class_name,
                 "difficult": obj.difficult, "x1": b.x1, "y1": b.y1, "x2": b.x2, "y2": b.y2,
                 "image_width": im.width, "image_height": im.height}
            )
    box_cols = ["split", "image", "object", "class", "difficult", "x1", "y1", "x2", "y2",
                "image_width", "image_height"]
    boxes = pd.DataFrame(box_rows, columns=box_cols)
    images = pd.DataFrame(image_rows, columns=["split", "image", "width", "height", "objects", "empty"])
    boxes = boxes.astype({c: float for c in ("x1", "y1", "x2", "y2", "image_width", "image_height")})
    boxes["width"] = boxes["x2"] - boxes["x1"]
    boxes["height"] = boxes["y2"] - boxes["y1"]
    boxes["area"] = boxes["width"].clip(lower=0) * boxes["height"].clip(lower=0)
    iw = boxes["image_width"].where(boxes["image_width"] > 0)
    ih = boxes["image_height"].where(boxes["image_height"] > 0)
    boxes["rel_width"] = boxes["width"] / iw
    boxes["rel_height"] = boxes["height"] / ih
    boxes["rel_area"] = boxes["area"] / (iw * ih)
    boxes["aspect"] = boxes["width"] / boxes["height"].where(boxes["height"] > 0)
    return boxes.drop(columns=["image_width", "image_height"]), images


def _class_order(ds: Dataset, boxes: pd.DataFrame) -> list[str]:
    """The dataset's class order, then any class the objects use that the list lacks (as met)."""
    extra = [c for c in dict.fromkeys(boxes["class"]) if c not in ds.classes]
    return [*ds.classes, *extra]


def _per_class(boxes: pd.DataFrame, classes: list[str], split: str) -> pd.DataFrame:
    counts = boxes.groupby("class", sort=False).agg(instances=("class", "size"), images=("image", "nunique"))
    stats = boxes.groupby("class", sort=False)[list(SUMMARY_QUANTITIES)].agg(["mean", "median", "min", "max"])
    stats.columns = [f"{q}_{s}" for q, s in stats.columns]
    table = counts.join(stats).reindex(classes)
    table[["instances", "images"]] = table[["instances", "images"]].fillna(0).astype(int)
    table.index.name = "class"
    return table.reset_index().assign(split=split)


def _per_split(images: pd.DataFrame, boxes: pd.DataFrame, split: str) -> dict[str, Any]:
    return {
        "split": split,
        "images": len(images),
        "empty_images": int(images["empty"].sum()),
        "instances": len(boxes),
        "classes_present": int(boxes["class"].nunique()),
    }


def compute_stats(ds: Dataset, *, near_duplicates: list[list[str]] | None = None) -> DatasetStats:
    """Statistics of ``ds`` from its annotations alone (no image is read).

    Rows of ``per_class`` and ``per_split`` come for ``"all"`` first, then train, val, test and any
    other split in order of appearance; classes follow the dataset's class order, including classes with no
    instance (count 0, sizes NaN).
    """
    boxes, images = _tables(ds)
    classes = _class_order(ds, boxes)
    present = list(dict.fromkeys(images["split"].dropna()))
    names = [ALL, *(s for s in SPLITS if s in present), *(s for s in present if s not in SPLITS)]
    per_class, per_split = [], []
    for name in names:
        b = boxes if name == ALL else boxes[boxes["split"] == name]
        i = images if name == ALL else images[images["split"] == name]
        per_class.append(_per_class(b, classes, name))
        per_split.append(_per_split(i, b, name))
    pc = pd.concat(per_class, ignore_index=True)
    pc = pc[["split", *[c for c in pc.columns if c != "split"]]]
    return DatasetStats(
        classes=tuple(classes),
        boxes=boxes,
        images=images,
        per_class=pc,
        per_split=pd.DataFrame(per_split),
        near_duplicates=near_duplicates,
    )


def _records(df: pd.DataFrame) -> list[dict[str, Any]]:
    out = []
    for row in df.to_dict(orient="records"):
        out.append({k: _plain(v) for k, v in row.items()})
    return out


def _plain(v: Any) -> Any:
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def format_table(stats: DatasetStats) -> str:
    """The terminal table: per split totals, then per class counts and median box sizes."""
    cols = ["split", "class", "instances", "images", "width_median", "height_median", "rel_area_median",
            "aspect_median"]
    table = stats.per_class[cols].rename(
        columns={"width_median": "w_med_px", "height_median": "h_med_px", "rel_area_median": "rel_area_med",
                 "aspect_median": "aspect_med"}
    )
    per_class = table.to_string(index=False, float_format="{:.3g}".format)
    return "\n".join([stats.per_split.to_string(index=False), "", per_class])


def _write_csv(df: pd.DataFrame, path: Path) -> None:
    with atomic_open(path, "w") as fh:
        df.to_csv(fh, index=False, lineterminator="\n")


def write_stats(stats: DatasetStats, out: str | Path, *, bins: int = 30) -> list[Path]:
    """Write the tables (CSV), a JSON summary and the histograms (PNG) into ``out``; the paths written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, df in (("per_class", stats.per_class), ("per_split", stats.per_split),
                     ("boxes", stats.boxes), ("images", stats.images)):
        _write_csv(df, out / f"{name}.csv")
        written.append(out / f"{name}.csv")
    if stats.near_duplicates is not None:
        split_of = dict(zip(stats.images["image"], stats.images["split"]))
        rows = [{"cluster": k, "image": p, "split": split_of.get(p)}
                for k, c in enumerate(stats.near_duplicates) for p in c]
        _write_csv(pd.DataFrame(rows, columns=["cluster", "image", "split"]), out / "near_duplicates.csv")
        written.append(out / "near_duplicates.csv")
    else:  # --no-dedup: an earlier run's clusters would read as this run's
        (out / "near_duplicates.csv").unlink(missing_ok=True)
    atomic_write_json(out / "stats.json", stats.to_dict())
    written.append(out / "stats.json")
    for quantity in HIST_QUANTITIES:
        path = out / f"hist_{quantity}.png"
        plot_histograms(stats.boxes, stats.classes, quantity, path, bins=bins)
        written.append(path)
    return written


def _bins(values: np.ndarray, quantity: str, bins: int) -> np.ndarray:
    """Shared bin edges for all panels: log-spaced for area and aspect, which span decades."""
    v = values[np.isfinite(values)]
    if quantity in ("area", "aspect"):
        v = v[v > 0]
    if v.size == 0:
        return np.linspace(0.0, 1.0, bins + 1)
    lo, hi = float(v.min()), float(v.max())
    if quantity in ("area", "aspect"):
        if lo == hi:
            lo, hi = lo / 1.5, hi * 1.5
        return np.geomspace(lo, hi, bins + 1)
    if lo == hi:
        lo, hi = lo - 0.5, hi + 0.5
    return np.linspace(lo, hi, bins + 1)


def plot_histograms(
    boxes: pd.DataFrame, classes: Sequence[str], quantity: str, path: str | Path, *, bins: int = 30
) -> None:
    """One PNG of ``quantity`` histograms, a panel per class (shared bins), written atomically."""
    from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

    classes = list(classes) or ["(no classes)"]
    ncols = min(4, len(classes))
    nrows = math.ceil(len(classes) / ncols)
    values = boxes[quantity].to_numpy(dtype=float)
    edges = _bins(values, quantity, bins)
    fig, axes = subplots(nrows, ncols, figsize=(3.2 * ncols, 2.4 * nrows), squeeze=False, sharex=True)
    subs = (1.0, 2.0, 5.0) if edges[-1] / max(edges[0], 1e-12) <= 100 else (1.0,)  # readable log ticks
    unit = {"width": " (px)", "height": " (px)", "area": " (px², log)", "aspect": " (w/h, log)"}[quantity]
    for ax, name in zip(axes.flat, classes):
        v = boxes.loc[boxes["class"] == name, quantity].to_numpy(dtype=float)
        shown = np.isfinite(v) & (v > 0 if quantity in ("area", "aspect") else True)
        hidden = int(v.size - shown.sum())
        ax.hist(v[shown], bins=edges, color="tab:blue")
        note = f", {hidden} degenerate not shown" if hidden else ""
        ax.set_title(f"{name} (n={int(shown.sum())}{note})", fontsize=9)
        if quantity in ("area", "aspect"):
            ax.set_xscale("log")
            ax.xaxis.set_major_locator(LogLocator(base=10, subs=subs))
            ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
            ax.xaxis.set_minor_formatter(NullFormatter())
    for ax in axes.flat[len(classes):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel(f"box {quantity}{unit}", fontsize=8)
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=100)
