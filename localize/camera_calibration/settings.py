"""Settings of ``lwb calibrate-camera`` (numpy-free: the CLI reads its defaults at registration)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from workbench.core.config import finite_number as finite
from workbench.core.config import require

K3_CHOICES = ("auto", "fit", "fix")
MIN_INNER = 3  # OpenCV's chessboard detectors refuse fewer inner corners each way ("bigger than 2")
MAX_INNER = 60  # as workbench.core.board: more than any printable board, and it bounds the work
MIN_SQUARE = 1e-6  # metres: 0.001 mm; a board that small is a typo, warned of through the mount height
MAX_SQUARE = 2.0  # metres


def _count(value: Any, low: int, high: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high


def _interval(value: Any, low: float, high: float) -> bool:
    """``(a, b)`` with ``low <= a < b <= high``."""
    return (
        isinstance(value, tuple)
        and len(value) == 2
        and all(finite(v) for v in value)
        and low <= value[0] < value[1] <= high
    )


@dataclass(frozen=True)
class CalibrationSettings:
    """Settings of ``lwb calibrate-camera``.

    ``inner`` and ``square`` are the command line's board, checked here with the other numbers before
    any photo is read; :class:`~.calibration.CameraCalibration` takes the board's points from
    the views themselves.

    Parameters
    ----------
    inner : tuple of int
        The board's inner corners across and down, each in ``[3, 60]`` (OpenCV's detectors need 3).
    square : float
        Side of one printed square, metres, in ``[1e-6, 2]``.
    max_error : float
        Views whose RMS reprojection error exceeds this (px) are named as high-error.
    drop_high_error : bool
        Drop the high-error views and calibrate again without them.
    k3 : str
        ``"fit"`` estimates ``k3``; ``"fix"`` holds it at 0; ``"auto"`` fits it and holds it at 0 only
        where it lies within ``K3_SIGNIFICANCE`` standard deviations of 0 (else it only fits noise,
        bending the image's unobserved corners) and holding it moves none of ``fx, fy, cx, cy`` by more
        than ``k3_max_shift`` of the full fit's standard deviations (else the views do not pin the lens
        down, and the full fit is kept with a warning).
    k3_max_shift : float
        See ``k3``, in standard deviations, in ``[0.5, 10]``.
    duplicate_px : float
        Two views whose corners (the same ones) lie within this many px of each other are one view
        counted once (the same photo twice, or the board and camera left still), in ``[0, 5]``.
    min_views : int
        Fewer distinct views used than this gives a warning.
    min_coverage : float
        A smaller share of the coverage grid's cells holding a corner gives a warning.
    coverage_grid : tuple of int
        Cells across and down of the coverage grid, each in ``[1, 100]``.
    mount_height_range : tuple of float
        A mount height from ``--floor`` outside this (metres) gives a warning (check ``--square``).
    max_mount_spread : float
        The floor photos' heights spreading (standard deviation) by more than this share of their mean
        gives a warning: one mounted camera has one height.
    max_angle_spread : float
        Degrees: the floor photos' pitch or roll spreading by more than this gives a warning.
    pitch_range : tuple of float
        Degrees: a mean pitch outside this is implausible for a mounted camera seeing the floor.
    max_roll : float
        Degrees: a larger mean roll (which the camera file cannot hold) gives a warning.
    """

    inner: tuple[int, int] = (9, 6)
    square: float = 0.025
    max_error: float = 1.0
    drop_high_error: bool = False
    k3: str = "auto"
    k3_max_shift: float = 2.0
    duplicate_px: float = 0.5
    min_views: int = 10
    min_coverage: float = 0.7
    coverage_grid: tuple[int, int] = (8, 6)
    mount_height_range: tuple[float, float] = (0.05, 5.0)
    max_mount_spread: float = 0.05
    max_angle_spread: float = 3.0
    pitch_range: tuple[float, float] = (-70.0, 30.0)
    max_roll: float = 15.0

    def __post_init__(self) -> None:
        inner = self.inner
        require(
            isinstance(inner, tuple)
            and len(inner) == 2
            and all(_count(v, MIN_INNER, MAX_INNER) for v in inner),
            "--inner",
            f"count {MIN_INNER} to {MAX_INNER} inner corners each way (OpenCV's board detectors need "
            f"{MIN_INNER}x{MIN_INNER} or more)",
            "x".join(map(str, inner)) if isinstance(inner, tuple) else inner,
        )
        require(
            finite(self.square) and MIN_SQUARE <= self.square <= MAX_SQUARE,
            "--square",
            "be the side of one square from 0.001 mm to 2 m",
            f"{self.square:g} m" if finite(self.square) else self.square,
        )
        require(
            finite(self.max_error) and self.max_error > 0,
            "--max-error",
            "be a positive number of px",
            self.max_error,
        )
        require(self.k3 in K3_CHOICES, "--k3", f"be one of {', '.join(K3_CHOICES)}", self.k3)
        self._check_numbers()

    def _check_numbers(self) -> None:
        checks = [
            (
                "k3_max_shift",
                finite(self.k3_max_shift) and 0.5 <= self.k3_max_shift <= 10,
                "lie in [0.5, 10]",
            ),
            ("duplicate_px", finite(self.duplicate_px) and 0 <= self.duplicate_px <= 5, "lie in [0, 5] px"),
            ("min_views", _count(self.min_views, 3, 10_000), "be an integer in [3, 10000]"),
            ("min_coverage", finite(self.min_coverage) and 0 <= self.min_coverage <= 1, "lie in [0, 1]"),
            (
                "coverage_grid",
                isinstance(self.coverage_grid, tuple)
                and len(self.coverage_grid) == 2
                and all(_count(v, 1, 100) for v in self.coverage_grid),
                "be two integers in [1, 100]",
            ),
            (
                "mount_height_range",
                _interval(self.mount_height_range, 0, 100),
                "be (low, high) metres in [0, 100]",
            ),
            (
                "max_mount_spread",
                finite(self.max_mount_spread) and 0 < self.max_mount_spread <= 1,
                "lie in (0, 1]",
            ),
            (
                "max_angle_spread",
                finite(self.max_angle_spread) and 0 < self.max_angle_spread <= 90,
                "lie in (0, 90] degrees",
            ),
            ("pitch_range", _interval(self.pitch_range, -90, 90), "be (low, high) degrees in [-90, 90]"),
            ("max_roll", finite(self.max_roll) and 0 < self.max_roll <= 180, "lie in (0, 180] degrees"),
        ]
        for name, ok, requirement in checks:
            require(ok, name, requirement, getattr(self, name))
