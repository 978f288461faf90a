"""What ranging takes and what it gives: :class:`RangingSettings` and :class:`RangedBox`.

Their own module so that the gates (:mod:`.gates`) and the ranging steps (:mod:`.boxes`) can both
use them without importing each other. Symbols as in :mod:`.pinhole`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from workbench.core.boxes import Box
from workbench.core.config import require, require_choice

OFFSETS = ("projective", "geometric", "reference", "none")
DIMENSIONS = ("height", "width")
_CHOICES = {
    "dimension": DIMENSIONS,
    "offset": OFFSETS,
    "duplicates": ("best", "keep"),
    "unknown_classes": ("error", "gate"),
    "truncated": ("fit", "gate"),
    "hidden": ("fit", "ignore"),
}
_POSITIVE = ("sigma_h", "sigma_u")
_NON_NEGATIVE = ("sigma_h_rel", "sigma_u_rel", "border_margin", "min_box_px", "min_score", "min_range",
                 "diameter_slack")


@dataclass(frozen=True)
class RangingSettings:
    """How boxes become ranges. Lengths in metres, pixels in pixels.

    Parameters
    ----------
    dimension : str, default="height"
        The box side ranged with: ``"height"`` or ``"width"``. Heights, since a width depends on the
        viewing angle (see the :mod:`.boxes` docstring).
    offset : str, default="projective"
        The centre offset: ``"projective"`` fits the landmark's projected 3D box to the measured one
        (it needs the camera's intrinsics to be right); the pinhole offsets are ``"geometric"``,
        ``"reference"`` and ``"none"``. See the :mod:`.boxes` docstring. Projective is the default,
        the one ``lwb demo`` and ``lwb report`` range with, and the only one that ranges cut and
        hidden boxes.
    off_axis : bool, default=True
        Correct the pinhole ranges by the off-axis factor ``g`` (:mod:`.pinhole`); False ranges as the
        relative-coordinate paper and the Salas Pacheco thesis do. The projective model models the whole
        camera either way.
    use_calibration : bool, default=True
        Range with the camera's per-landmark calibration (pinhole offsets only).
    sigma_h : float, default=1.0
        The fixed part of the box-height noise (px), which sets each range's ``sigma_range``.
    sigma_u : float, default=1.0
        The fixed part of the box-centre noise (px), which sets each bearing's ``sigma_bearing``.
    sigma_h_rel : float, default=0.0
        The part of the box-height noise proportional to the box's height (a fraction), combined with
        ``sigma_h`` as ``hypot``. A detector's errors grow with the box: fit the four noise terms to
        its errors on held-out images (the demo does); the defaults suit truth boxes.
    sigma_u_rel : float, default=0.0
        The part of the box-centre noise proportional to the box's width (a fraction), as above.
    border_margin : float, default=1.0
        A box edge within this many pixels of the image border counts as truncated. 1 px suits truth
        boxes; a detector's boxes need a wider margin (``lwb report`` gives them 8 px).
    truncated : str, default="fit"
        ``"fit"`` ranges cut boxes with the clipped projective model (cut at the sides: their height;
        at the top or the bottom: the other edge); ``"gate"`` gates every truncated box (see the
        :mod:`.boxes` docstring).
    hidden : str, default="fit"
        ``"fit"`` ranges a box whose lower edge a nearer landmark's box hides by its top edge
        (:func:`~workbench.localize.ranging.gates.find_hidden`); ``"ignore"`` ranges it by its height.
    min_box_px : float, default=4.0
        Boxes whose ranged side is shorter than this (px) are gated as too small.
    min_score : float, default=0.0
        Detections scoring below this are gated; 0 keeps every box the detector returned (it has
        applied its own score threshold).
    min_range : float, default=0.2
        Ranges shorter than this are gated as implausible.
    max_range : float or None, default=None
        Ranges longer than this are gated. None means no limit but the floor's diameter (its longest
        vertex-to-vertex span) grown by ``diameter_slack``.
    diameter_slack : float, default=0.05
        The fraction by which the floor's diameter is grown when ``max_range`` is None.
    duplicates : str, default="best"
        ``"best"`` keeps the highest-scoring box of each class and gates the others (a site's
        landmarks are unique); ``"keep"`` passes all to the solvers (for robust solvers that pick
        among them).
    unknown_classes : str, default="error"
        ``"error"`` refuses a class that is not in the site; ``"gate"`` gates it with its reason.
    """

    dimension: str = "height"
    offset: str = "projective"
    off_axis: bool = True
    use_calibration: bool = True
    sigma_h: float = 1.0
    sigma_u: float = 1.0
    sigma_h_rel: float = 0.0
    sigma_u_rel: float = 0.0
    border_margin: float = 1.0
    truncated: str = "fit"
    hidden: str = "fit"
    min_box_px: float = 4.0
    min_score: float = 0.0
    min_range: float = 0.2
    max_range: float | None = None
    diameter_slack: float = 0.05
    duplicates: str = "best"
    unknown_classes: str = "error"

    def __post_init__(self) -> None:
        for name, choices in _CHOICES.items():
            require_choice(getattr(self, name), name, choices)
        for name in _POSITIVE:
            v = getattr(self, name)
            require(math.isfinite(v) and v > 0, name, "be a positive number", v)
        for name in _NON_NEGATIVE:
            v = getattr(self, name)
            require(math.isfinite(v) and v >= 0, name, "be a number >= 0", v)
        # The one combination no box can satisfy. The others that look contradictory (``truncated`` or
        # ``hidden="fit"`` with a pinhole offset, ``hidden="fit"`` with widths) are the defaults beside a
        # legal offset or dimension: they mean "not fitted", resolved by the two properties below.
        if self.max_range is not None:
            require(self.max_range > self.min_range, "max_range", f"exceed min_range ({self.min_range})",
                    self.max_range)

    @property
    def fits_cut_boxes(self) -> bool:
        """Whether boxes cut by the image border are ranged (by the clipped projective model)."""
        return self.truncated == "fit" and self.offset == "projective"

    @property
    def fits_hidden_boxes(self) -> bool:
        """Whether boxes whose lower edge a nearer landmark hides are ranged by their top edge."""
        return self.hidden == "fit" and self.offset == "projective" and self.dimension == "height"


@dataclass(frozen=True)
class RangedBox:
    """What ranging made of one detection; ``gate`` is None when it passed, else the reason it did not.

    ``focal_px`` is the focal length used (calibrated or intrinsic), ``off_axis`` the factor ``g``,
    ``range_face`` ``D_f``, ``offset`` ``q`` and ``range`` ``D = D_f + q`` (metres; NaN where not
    computed). ``bearing`` is radians, positive left; ``u_px`` the box centre as the solvers' bearing
    model sees it, ``u = cx - fx tan(bearing)`` (undistorted and levelled).
    """

    index: int
    class_name: str
    score: float
    box: Box
    size_px: float
    real_size: float = math.nan
    focal_px: float = math.nan
    off_axis: float = math.nan
    range_face: float = math.nan
    offset: float = math.nan
    offset_method: str = ""
    range: float = math.nan
    sigma_range: float = math.nan
    bearing: float = math.nan
    sigma_bearing: float = math.nan
    u_px: float = math.nan
    cut: tuple[str, ...] = ()  # the image borders the box touches, when it was ranged nonetheless
    hidden_by: str = ""  # the nearer landmark whose box holds this box's lower edge (see find_hidden)
    gate: str | None = None

    @property
    def ok(self) -> bool:
        return self.gate is None


def box_noise(box: Box, settings: RangingSettings) -> tuple[float, float]:
    """One-sigma noise (px) of the ranged size and of the box centre: fixed plus proportional parts."""
    size = box.height if settings.dimension == "height" else box.width
    return (math.hypot(settings.sigma_h, settings.sigma_h_rel * size),
            math.hypot(settings.sigma_u, settings.sigma_u_rel * box.width))
