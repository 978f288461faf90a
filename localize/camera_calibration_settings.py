"""Settings of ``lwb calibrate-camera`` (numpy-free: the CLI reads its defaults at registration)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from workbench.core.config import require

K3_CHOICES = ("auto", "fit", "fix")


@dataclass(frozen=True)
class CalibrationSettings:
    """Settings of ``lwb calibrate-camera``.

    Parameters
    ----------
    max_error : float
        Views whose RMS reprojection error exceeds this (px) are named as high-error.
    drop_high_error : bool
        Drop the high-error views and calibrate again without them.
    k3 : str
        ``"fit"`` estimates ``k3``; ``"fix"`` holds it at 0; ``"auto"`` fits it and keeps it only where
        it lies more than 3 standard deviations from 0 (else it only fits noise, bending the image's
        unobserved corners), refitting with it at 0 otherwise.
    min_views : int
        Fewer views used than this gives a warning.
    min_coverage : float
        A smaller share of the coverage grid's cells holding a corner gives a warning.
    coverage_grid : tuple of int
        Cells across and down of the coverage grid.
    """

    max_error: float = 1.0
    drop_high_error: bool = False
    k3: str = "auto"
    min_views: int = 10
    min_coverage: float = 0.7
    coverage_grid: tuple[int, int] = (8, 6)

    def __post_init__(self) -> None:
        require(
            math.isfinite(self.max_error) and self.max_error > 0,
            "--max-error",
            "be a positive number of px",
            self.max_error,
        )
        require(self.k3 in K3_CHOICES, "--k3", f"be one of {', '.join(K3_CHOICES)}", self.k3)
        require(self.min_views >= 3, "min_views", "be at least 3", self.min_views)
        require(0 <= self.min_coverage <= 1, "min_coverage", "lie in [0, 1]", self.min_coverage)
