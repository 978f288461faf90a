"""The settings of :class:`~.associator.Associator`: how it gates, keeps and compares its hypotheses."""

from __future__ import annotations

from dataclasses import dataclass

from workbench.core.config import require, require_choice

from ..solvers.pixel import LOSSES


@dataclass(frozen=True)
class AssociationSettings:
    """How an :class:`Associator` gates, keeps and compares its hypotheses (symbols as there).

    Parameters
    ----------
    gate_sigma : float, default=3.0
        ``t``: the residual gate in sigmas, also for the minimal pairs' distance test and the prior.
    ambiguity_ratio : float, default=100.0
        The status is ``"ambiguous"`` when a distinct hypothesis' likelihood is within this factor of the
        best's (``Lambda_k > -log(ambiguity_ratio)``).
    ambiguity_distance : float, default=1.0
        Hypotheses whose positions lie closer than this (metres) are one; only farther ones can make a
        frame ambiguous.
    max_hypotheses : int, default=4
        How many distinct hypotheses are refined and reported.
    loss, f_scale : str, float, default="soft_l1", 3.0
        The robust loss of the refinement, as :class:`~workbench.localize.solvers.pixel.RangeBearing`'s.
    """

    gate_sigma: float = 3.0
    ambiguity_ratio: float = 100.0
    ambiguity_distance: float = 1.0
    max_hypotheses: int = 4
    loss: str = "soft_l1"
    f_scale: float = 3.0

    def __post_init__(self) -> None:
        require(self.gate_sigma > 0, "gate_sigma", "be positive", self.gate_sigma)
        require(self.ambiguity_ratio >= 1, "ambiguity_ratio", "be >= 1", self.ambiguity_ratio)
        require(self.ambiguity_distance > 0, "ambiguity_distance", "be positive", self.ambiguity_distance)
        require_choice(self.loss, "loss", LOSSES)
        require(self.f_scale > 0, "f_scale", "be positive", self.f_scale)
        require(
            isinstance(self.max_hypotheses, int) and self.max_hypotheses >= 1,
            "max_hypotheses",
            "be an integer >= 1",
            self.max_hypotheses,
        )
