"""What a site plan depends on besides the site and the camera: :class:`PlanSettings`.

The box-noise model is the one ``lwb report`` and the ranging settings take (a fixed part in pixels
combined as ``hypot`` with a part proportional to the box's height or width); the ambiguity test is the
associator's (:class:`~workbench.localize.association.settings.AssociationSettings`): another pose is
a look-alike when it explains every box within ``gate_sigma`` sigmas and its cost lies within
``2 log(ambiguity_ratio)`` of the true pose's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from workbench.core.config import require

#: The most floor cells times headings one plan evaluates (the clinic at 0.25 m and 16 headings: 107,520).
MAX_POSES = 2_000_000
MAX_HEADINGS = 360


@dataclass(frozen=True)
class PlanSettings:
    """How a site is planned. Lengths in metres, pixels in pixels.

    Parameters
    ----------
    grid : float, default=0.25
        The floor cell size (metres), > 0; each free cell's centre is one camera position.
    headings : int, default=16
        Camera headings per cell, evenly spaced, 1 to :data:`MAX_HEADINGS`.
    margin : float, default=0.3
        Cells whose centre is nearer than this to a wall or a floor-standing landmark are not planned
        (where no camera stands; ``lwb synth`` keeps its poses as far away).
    sigma_h, sigma_u : float, default=1.0
        The fixed part of the box height and box centre noise (px), > 0.
    sigma_h_rel, sigma_u_rel : float, default=0.03, 0.02
        The parts proportional to the box's height and width (fractions), >= 0; as ``lwb report``'s.
    min_box_px : float, default=4.0
        A landmark whose box is shorter or narrower than this (px) is not seen (what the detector or the
        annotator misses; ``lwb synth`` annotates boxes of 4 px and more, a trained detector needs ~16).
    border_margin : float, default=1.0
        A box within this many pixels of the image border is cut: the associator fits one cut at the left
        or the right by its edge in view, and does not use one cut above or below.
    gate_sigma : float, default=3.0
        The associator's residual gate ``t``; a box no instance explains within it costs ``2 t^2``.
    ambiguity_ratio : float, default=100.0
        A look-alike explains the boxes within this likelihood ratio of the true pose, >= 1.
    ambiguity_distance : float, default=1.0
        Look-alikes nearer than this (metres) to the true pose are the same answer, > 0.
    max_bound : float, default=0.75
        A pose whose bound (``sqrt(tr CRLB)``, metres) exceeds this counts as not localized, > 0: two boxes
        seen along nearly one line fix no pose the associator keeps (its refinement leaves the free floor
        or the gates), nor one a robot could use.
    negative_information : bool, default=False
        Also rule out a look-alike from which an instance not among the boxes would be seen whole
        (an associator that uses what is missing; the default associator does not).
    """

    grid: float = 0.25
    headings: int = 16
    margin: float = 0.3
    sigma_h: float = 1.0
    sigma_u: float = 1.0
    sigma_h_rel: float = 0.03
    sigma_u_rel: float = 0.02
    min_box_px: float = 4.0
    border_margin: float = 1.0
    gate_sigma: float = 3.0
    ambiguity_ratio: float = 100.0
    ambiguity_distance: float = 1.0
    max_bound: float = 0.75
    negative_information: bool = False

    def __post_init__(self) -> None:
        for name in ("grid", "sigma_h", "sigma_u", "gate_sigma", "ambiguity_distance", "max_bound"):
            v = getattr(self, name)
            require(_finite(v) and v > 0, name, "be a positive number", v)
        for name in ("margin", "sigma_h_rel", "sigma_u_rel", "min_box_px", "border_margin"):
            v = getattr(self, name)
            require(_finite(v) and v >= 0, name, "be a number >= 0", v)
        require(
            _finite(self.ambiguity_ratio) and self.ambiguity_ratio >= 1,
            "ambiguity_ratio",
            "be >= 1",
            self.ambiguity_ratio,
        )
        require(
            isinstance(self.headings, int)
            and not isinstance(self.headings, bool)
            and 1 <= self.headings <= MAX_HEADINGS,
            "headings",
            f"be an integer from 1 to {MAX_HEADINGS}",
            self.headings,
        )
        require(
            isinstance(self.negative_information, bool),
            "negative_information",
            "be true or false",
            self.negative_information,
        )

    @property
    def clutter(self) -> float:
        """The cost of a box no instance explains, ``2 t^2`` (the associator's)."""
        return 2.0 * self.gate_sigma**2

    @property
    def ambiguity_cost(self) -> float:
        """A look-alike's cost above the true pose's below which the frame is ambiguous."""
        return 2.0 * math.log(self.ambiguity_ratio)


def _finite(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
