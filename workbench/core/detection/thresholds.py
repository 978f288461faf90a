"""Per-class score thresholds fitted at a target precision, and the false-box rate they leave.

A single score threshold treats every class alike, but a detector is surer of a large exit sign than
of a small fire extinguisher: one threshold is either too strict for the one or too lax for the
other. :func:`fit_thresholds` takes a detector's predictions on a validation split, scored down to
the lowest score, and picks for each class the lowest threshold at which that class's precision
still reaches ``target_precision`` (the most recall the target allows). At those thresholds it
measures what the localizers need to know about the detector's errors: the false boxes per image
(per class and in total) and the share of true instances missed.

Matching is :func:`~workbench.core.detection.metrics.match_detections`' greedy one-to-one matching by
score at IoU ``match_iou``: a detection's match depends only on the higher-scoring ones, so whether
it is a true box does not depend on the threshold, and one pass fits every threshold.

The record (:class:`ClassThresholds`) is plain JSON: a checkpoint stores it under ``thresholds``, an
exported model in its metadata document, and the detectors apply it when no ``conf`` is given.
:func:`clutter_from_model` turns it into the particle filter's clutter term. numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.annotations import Dataset
from workbench.core.detection.decode import CONF
from workbench.core.detection.detections import Detections
from workbench.core.detection.metrics import match_detections
from workbench.core.errors import InputError

TARGET_PRECISION = 0.95  # TrainSettings.target_precision's default
# The lowest threshold a fit may choose: on a validation split of a few hundred boxes, the scores
# below it are a handful of boxes each, too few to say that the precision holds there.
MIN_CONF = 0.05
# The clutter term's bounds: below 1e-4 one false box outweighs every true one a frame holds; above
# 0.5 an unexplained box costs little more than a poorly explained one.
CLUTTER_RANGE = (1e-4, 0.5)
# True boxes the validation split must hold for its false boxes to be a rate: at precision 0.95 a
# hundred true boxes come with about five false ones, a count known to some 45 %; on fewer (a
# fine-tuning's dozen validation frames) a few false boxes would set a clutter under which the filter
# trusts no box, so it keeps its default clutter.
MIN_CLUTTER_BOXES = 100
_PER_CLASS_KEYS = ("conf", "instances", "precision", "recall", "fp_per_image", "miss_rate", "fitted")


@dataclass(frozen=True)
class ClassThresholds:
    """Fitted per-class thresholds and what they leave on the validation split.

    Parameters
    ----------
    target_precision : float
        The precision each class's threshold was fitted to reach.
    images : int
        Validation images the figures were measured on.
    per_class : dict
        ``{class name: {"conf", "instances", "precision", "recall", "fp_per_image", "miss_rate",
        "fitted"}}``; ``fitted`` is False for a class whose precision never reached the target (its
        threshold is then the one of best precision) or that the split lacks (threshold ``CONF``).
    fp_per_image, miss_rate, tp_per_image : float
        Over all classes at the fitted thresholds: false boxes per image, the share of instances
        missed, true boxes per image.
    source : str
        Where the figures come from (the checkpoint and the data), for the printouts.
    """

    target_precision: float
    images: int
    per_class: dict[str, dict[str, Any]] = field(default_factory=dict)
    fp_per_image: float = 0.0
    miss_rate: float = 0.0
    tp_per_image: float = 0.0
    source: str = ""

    def conf_for(self, classes: Sequence[str]) -> np.ndarray:
        """The thresholds ``(C,)`` in the order of ``classes`` (``CONF`` for a class not fitted here)."""
        return np.array([float(self.per_class.get(c, {}).get("conf", CONF)) for c in classes])

    def describe(self) -> str:
        """One line for the printouts: the range of thresholds, the false boxes and the misses."""
        confs = [r["conf"] for r in self.per_class.values()]
        unmet = [c for c, r in self.per_class.items() if not r["fitted"]]
        text = (
            f"per-class thresholds {min(confs):.3f}-{max(confs):.3f} fitted at precision "
            f"{self.target_precision:g} on {self.images} validation images"
            f"{f' ({self.source})' if self.source else ''}: {self.fp_per_image:.3f} false boxes per image, "
            f"miss rate {self.miss_rate:.3f}"
        )
        return text + (f"; target not reached or no instances for {len(unmet)} class(es)" if unmet else "")

    def to_dict(self) -> dict[str, Any]:
        return {
            "target_precision": float(self.target_precision),
            "images": int(self.images),
            "per_class": {c: _plain(r) for c, r in self.per_class.items()},
            "fp_per_image": float(self.fp_per_image),
            "miss_rate": float(self.miss_rate),
            "tp_per_image": float(self.tp_per_image),
            "source": self.source,
        }

    @classmethod
    def from_dict(
        cls, d: Any, *, file: str | Path | None = None, field: str = "thresholds"
    ) -> ClassThresholds:
        """Check a stored record (a checkpoint's or a model's metadata) and read it."""
        check_record(d, file=file, field=field)
        per_class = {c: dict(r) for c, r in d["per_class"].items()}
        return cls(float(d["target_precision"]), int(d["images"]), per_class, float(d["fp_per_image"]),
                   float(d["miss_rate"]), float(d["tp_per_image"]), str(d.get("source", "")))


def _plain(row: Mapping[str, Any]) -> dict[str, Any]:
    """A per-class row in plain Python types (a checkpoint's safe loader refuses numpy scalars)."""
    kinds = {"instances": int, "fitted": bool}
    return {k: kinds.get(k, float)(row[k]) for k in _PER_CLASS_KEYS}


def _number(v: Any, lo: float, hi: float) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and lo <= v <= hi


def check_record(d: Any, *, file: str | Path | None = None, field: str = "thresholds") -> None:
    """Refuse, naming the file, the field and the value, a thresholds record that is not one of ours."""

    def bad(name: str, need: str, value: Any) -> InputError:
        where = f"{field}.{name}" if name else field
        return InputError(f"must be {need}", file=file, field=where, value=value)

    if not isinstance(d, Mapping):
        raise bad("", "a JSON object (target_precision, images, per_class, ...)", d)
    for key, lo, hi in (("target_precision", 0, 1), ("fp_per_image", 0, 1e6), ("miss_rate", 0, 1),
                        ("tp_per_image", 0, 1e6)):
        if not _number(d.get(key), lo, hi):
            raise bad(key, f"a number in [{lo:g}, {hi:g}]", d.get(key))
    images = d.get("images")
    if not isinstance(images, int) or isinstance(images, bool) or images < 0:
        raise bad("images", "a non-negative integer", images)
    if not isinstance(d.get("source", ""), str):
        raise bad("source", "a string", d.get("source"))
    per_class = d.get("per_class")
    if not isinstance(per_class, Mapping) or not per_class:
        raise bad("per_class", "a non-empty JSON object of class name -> thresholds", per_class)
    for name, row in per_class.items():
        where = f"per_class[{name!r}]"
        if not isinstance(row, Mapping) or any(k not in row for k in _PER_CLASS_KEYS):
            raise bad(where, f"a JSON object with {', '.join(_PER_CLASS_KEYS)}", row)
        for key in ("conf", "precision", "recall", "miss_rate"):
            if not _number(row[key], 0, 1):
                raise bad(f"{where}.{key}", "a number in [0, 1]", row[key])
        if not _number(row["fp_per_image"], 0, 1e6):
            raise bad(f"{where}.fp_per_image", "a non-negative number", row["fp_per_image"])
        count = row["instances"]
        if not isinstance(count, int) or isinstance(count, bool) or count < 0:
            raise bad(f"{where}.instances", "a non-negative integer", row["instances"])
        if not isinstance(row["fitted"], bool):
            raise bad(f"{where}.fitted", "true or false", row["fitted"])


# --------------------------------------------------------------------------------------------
# Fitting
# --------------------------------------------------------------------------------------------


def _scored(dataset: Dataset, detections: Sequence[Detections], match_iou: float):
    """Per class: the scores of its (not ignored) detections, whether each is a true box, its instances."""
    k = len(dataset.classes)
    scores: list[list[float]] = [[] for _ in range(k)]
    true: list[list[bool]] = [[] for _ in range(k)]
    n_gt = np.zeros(k, dtype=np.int64)
    for im, det in zip(dataset.images, detections):
        boxes = np.array([o.box.to_array() for o in im.objects], dtype=np.float64).reshape(-1, 4)
        labels = np.array([dataset.class_id(o.class_name) for o in im.objects], dtype=np.int64)
        ignore = np.array([o.difficult for o in im.objects], dtype=bool)
        np.add.at(n_gt, labels[~ignore], 1)
        pairs, ignored = match_detections(boxes, labels, ignore, det, match_iou)
        matched = np.zeros(len(det), dtype=bool)
        matched[[d for d, _ in pairs]] = True
        for d in np.flatnonzero(~ignored):
            scores[det.class_ids[d]].append(float(det.scores[d]))
            true[det.class_ids[d]].append(bool(matched[d]))
    return [np.array(s) for s in scores], [np.array(t, dtype=bool) for t in true], n_gt


def class_threshold(scores: np.ndarray, true: np.ndarray, target: float, floor: float = MIN_CONF
                    ) -> tuple[float, bool]:
    """The lowest threshold (at least ``floor``) whose precision reaches ``target``, and whether one does.

    Only cuts between distinct scores count (a threshold keeps every box scoring at least it). A cut
    falls halfway between the last score kept and the next one dropped. When no cut reaches the
    target, the cut of best precision is taken (False); with no true box at all, ``CONF``.
    """
    order = np.argsort(-scores, kind="stable")
    s, t = scores[order], true[order]
    if not t.any():
        return max(CONF, floor), False
    cuts = np.flatnonzero(np.r_[s[1:] != s[:-1], True])  # the end of each group of equal scores
    tp = np.cumsum(t)[cuts]
    precision = tp / (cuts + 1)
    ok = (precision >= target) & (tp > 0)
    reached = bool(ok.any())
    k = int(np.flatnonzero(ok)[-1]) if reached else int(np.flatnonzero(precision == precision.max())[-1])
    i = cuts[k]
    conf = s[i] if i + 1 >= len(s) else (s[i] + s[i + 1]) / 2
    return float(min(max(conf, floor), 1.0)), reached


def fit_thresholds(
    dataset: Dataset,
    detections: Sequence[Detections],
    target_precision: float = TARGET_PRECISION,
    *,
    match_iou: float = 0.5,
    floor: float = MIN_CONF,
    source: str = "",
) -> ClassThresholds:
    """Fit each class's threshold at ``target_precision`` (module docstring) and measure what it leaves.

    ``detections``: one per image of ``dataset``, in order, scored down to the lowest score (a
    detector run at ``conf=0.001``), decoded as the model decodes.
    """
    if not 0 < target_precision <= 1:
        raise ValueError(f"target_precision must be in (0, 1]. Got {target_precision!r} instead.")
    if len(detections) != len(dataset.images):
        raise ValueError(f"detections must hold one entry per image ({len(dataset.images)}). "
                         f"Got {len(detections)} instead.")
    scores, true, n_gt = _scored(dataset, detections, match_iou)
    n_img = max(len(dataset.images), 1)
    per_class, tp_all, fp_all = {}, 0, 0
    for c, name in enumerate(dataset.classes):
        if n_gt[c]:
            conf, fitted = class_threshold(scores[c], true[c], target_precision, floor)
        else:
            conf, fitted = CONF, False  # nothing to fit on: the shared default
        kept = scores[c] >= conf
        tp, fp = int((true[c] & kept).sum()), int((~true[c] & kept).sum())
        tp_all, fp_all = tp_all + tp, fp_all + fp
        per_class[name] = {
            "conf": conf, "instances": int(n_gt[c]), "precision": tp / max(tp + fp, 1),
            "recall": tp / max(int(n_gt[c]), 1), "fp_per_image": fp / n_img,
            "miss_rate": 1 - tp / n_gt[c] if n_gt[c] else 0.0, "fitted": fitted,
        }
    total = int(n_gt.sum())
    return ClassThresholds(
        float(target_precision), len(dataset.images), per_class, fp_all / n_img,
        1 - tp_all / total if total else 0.0, tp_all / n_img, source,
    )


# --------------------------------------------------------------------------------------------
# The localizers' clutter term
# --------------------------------------------------------------------------------------------


def clutter_from_model(metadata: Any) -> tuple[float | None, str]:
    """The clutter term a model's measured false boxes imply, and a line saying where it came from.

    ``metadata``: a :class:`ClassThresholds`, its dict, or anything with a ``thresholds`` attribute
    (an exported model's :class:`~workbench.export.metadata.ModelMetadata`, a detector). The
    particle filter's clutter ``c`` is the likelihood of a box no instance explains relative to a
    perfect match; read as the prior odds that a box is false, it is the false boxes per true box
    the detector made on the validation split at its thresholds (precision 0.99 gives about 0.01,
    the filter's default), each count plus one half (Jeffreys' prior: no false box on a small split
    is not a rate of zero), bounded to :data:`CLUTTER_RANGE`. Returns ``(None, why)`` for a model
    that records no thresholds, or whose split held fewer than :data:`MIN_CLUTTER_BOXES` true boxes.
    """
    rec = metadata
    if not isinstance(rec, ClassThresholds | Mapping):
        rec = getattr(metadata, "thresholds", None)
    if rec is None:
        return None, "the model records no measured false-box rate"
    if not isinstance(rec, ClassThresholds):
        rec = ClassThresholds.from_dict(rec)
    lo, hi = CLUTTER_RANGE
    fp, tp = rec.fp_per_image * rec.images, rec.tp_per_image * rec.images
    if tp < MIN_CLUTTER_BOXES - 1e-6:
        return None, (f"the model's false boxes were measured against {tp:.0f} true ones on {rec.images} "
                      f"validation images, fewer than the {MIN_CLUTTER_BOXES} a rate needs")
    c = float(min(max((fp + 0.5) / (tp + 0.5), lo), hi))
    return c, (
        f"clutter {c:.4g} from the model's measured false boxes ({rec.fp_per_image:.3f} per image against "
        f"{rec.tp_per_image:.3f} true ones, on {rec.images} validation images at precision "
        f"{rec.target_precision:g})"
    )


def operating_conf(
    conf: float | None, thresholds: ClassThresholds | None, classes: Sequence[str]
) -> tuple[float, np.ndarray | None, str]:
    """``(conf, per-class conf or None, where they came from)`` of a detector.

    A ``conf`` given wins; else the model's recorded thresholds, in the order of ``classes``; else
    ``CONF``. The scalar is the lowest of the per-class ones when those apply.
    """
    if conf is not None:
        return float(conf), None, f"conf {conf:g} (given)"
    if thresholds is not None:
        per_class = thresholds.conf_for(classes)
        return float(per_class.min()), per_class, f"{thresholds.describe()}, recorded in the model"
    return CONF, None, f"conf {CONF:g} (the default: the model records no fitted thresholds)"
