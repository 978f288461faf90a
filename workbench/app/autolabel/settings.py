"""The settings of ``lwb autolabel``: one frozen dataclass, which the command line fills."""

from __future__ import annotations

import math
from dataclasses import dataclass

from workbench.core.config import require, require_choice

UNSUPPORTED = ("flag", "drop", "drop-frame")  # what becomes of a projection the detector does not see
EDGES = ("mean", "detector", "projection")  # whose box a supported label takes


@dataclass(frozen=True)
class AutolabelSettings:
    """Which frames of a tracked walk are labelled, and how their boxes are made.

    Parameters
    ----------
    max_sigma : float, default=0.3
        Largest position sigma (site units: the square root of the covariance's largest eigenvalue) of
        a frame that is labelled, > 0.
    max_heading_sigma : float, default=10.0
        Largest heading sigma (degrees) of a frame that is labelled, > 0.
    min_visible : float, default=0.5
        A projected landmark is labelled when at least this share of its outline is unhidden (walls,
        nearer landmarks, the image border), in [0, 1]; as ``lwb synth --min-visible``.
    min_size : float, default=8.0
        Smallest box side (pixels) that is labelled, >= 0.
    iou : float, default=0.5
        A detection of the same class that overlaps a projection this much supports it (and lends
        it its edges), in (0, 1].
    shift_gate : float, default=3.0
        A projection no detection overlaps by ``iou`` is still supported by a detection of its class
        whose centre lies within this many of the pose's pixel sigmas of the projection's (the pixels
        its position and heading sigmas move the box by) and whose height is within a quarter of the
        projection's; the label then takes the detection's box (the projection is off by the pose's
        error). Assigned one-to-one, nearest first; 0 turns it off. Without the trajectory's
        covariance there is no gate.
    unsupported : str, default="flag"
        A projection no detection supports (with a model): ``flag`` keeps it marked difficult (VOC
        ``difficult``, COCO ``iscrowd``: left out of evaluation) with its confidence halved,
        ``drop`` leaves the box out, ``drop-frame`` the whole frame.
    appearance_quantile : float, default=0.05
        With ``flag``, a flagged projection whose crop looks like its instance's supported crops
        elsewhere in the walk is kept as a label (:mod:`.appearance`): at least as alike as all but
        this share of the supported crops are to each other, in [0, 0.5]; 0 turns the check off.
    edges : str, default="mean"
        Whose box a supported label takes: the mean of the detection's and the projection's, the
        detection's (its edges follow the pixels) or the projection's (they follow the pose). The two
        err independently, so their mean errs less than either (benchmarks/RESULTS.md, Labels from
        the map, has the figures).
    val_fraction : float, default=0.1
        Share of the kept frames (the last ones, so that no val frame neighbours a train frame
        except at the cut) in the val split, in [0, 1).
    min_gap : int, default=1
        Keep at most one frame in ``min_gap`` consecutive frames (1: all), >= 1; near-duplicate
        frames add little to a training set.
    """

    max_sigma: float = 0.3
    max_heading_sigma: float = 10.0
    min_visible: float = 0.5
    min_size: float = 8.0
    iou: float = 0.5
    shift_gate: float = 3.0
    unsupported: str = "flag"
    appearance_quantile: float = 0.05
    edges: str = "mean"
    val_fraction: float = 0.1
    min_gap: int = 1

    def __post_init__(self) -> None:
        require(_finite(self.max_sigma) and self.max_sigma > 0, "max_sigma", "be a number > 0",
                self.max_sigma)
        require(_finite(self.max_heading_sigma) and self.max_heading_sigma > 0, "max_heading_sigma",
                "be a number > 0 (degrees)", self.max_heading_sigma)
        require(_finite(self.min_visible) and 0 <= self.min_visible <= 1, "min_visible", "lie in [0, 1]",
                self.min_visible)
        require(_finite(self.min_size) and self.min_size >= 0, "min_size", "be >= 0", self.min_size)
        require(_finite(self.iou) and 0 < self.iou <= 1, "iou", "lie in (0, 1]", self.iou)
        require(_finite(self.shift_gate) and 0 <= self.shift_gate <= 100, "shift_gate", "lie in [0, 100]",
                self.shift_gate)
        require_choice(self.unsupported, "unsupported", UNSUPPORTED)
        require(_finite(self.appearance_quantile) and 0 <= self.appearance_quantile <= 0.5,
                "appearance_quantile", "lie in [0, 0.5]", self.appearance_quantile)
        require_choice(self.edges, "edges", EDGES)
        require(_finite(self.val_fraction) and 0 <= self.val_fraction < 1, "val_fraction", "lie in [0, 1)",
                self.val_fraction)
        require(isinstance(self.min_gap, int) and 1 <= self.min_gap <= 10_000, "min_gap",
                "be an integer in [1, 10000]", self.min_gap)


def _finite(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
