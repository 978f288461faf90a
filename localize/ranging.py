"""Monocular ranging: a landmark's box in pixels -> its range and bearing from the camera.

Symbols
-------
``h``      box height in pixels (``w`` its width, with ``dimension="width"``)
``H``      the landmark's real height in metres (``W`` the visible width)
``f``      focal length in pixels: the camera's ``fy`` (``fx`` for widths), or the landmark's calibrated one
``g``      off-axis factor: 1 on the optical axis; ``1 / cos(b)`` at bearing ``b`` for a level camera
``D_f``    horizontal range to the landmark's nearest visible face, ``D_f = g f H / h`` (pinhole model)
``q``      centre offset: how far the landmark's centre lies behind that face along the ray
``D``      range to the centre, ``D = D_f + q``: what the solvers use
``sigma_D``  one-sigma range error from pixel noise ``sigma_h``: ``sigma_D = D_f^2 sigma_h / (g f H)``
``sigma_h``  a box's height noise in pixels, ``hypot(sigma_h, sigma_h_rel h)`` (settings): a fixed
           part plus one proportional to the box, as a detector's errors are (``sigma_u`` likewise for
           the box centre, with the box width)

Why the off-axis factor: a vertical edge at horizontal range ``rho`` spans ``tan(e_top) - tan(e_bottom)
= H / rho`` in ray elevation, whatever the pitch; :func:`off_axis_factor` measures that span through the
box's top and bottom centre pixels (undistorted, pitch-aware), so ``D_f = H / (tan e_top - tan e_bottom)``
exactly. Ignoring it, a level camera over-ranges a landmark at the edge of a 63 degree field of view by
14 % (``1 / cos 31.5``).

Centre offsets (``offset=``): ``"projective"`` (the default) fits the landmark's projected 3D box to
the measured one (:func:`projective_range`): it needs the camera's intrinsics to be right and ignores
the per-landmark focal calibration, which exists to absorb what the pinhole model leaves out. The
pinhole offsets: ``"reference"`` adds the reference works' ``q`` (mean centre-to-vertex,
-vertical-edge and -horizontal-edge distance, :meth:`Landmark.reference_offset`); ``"geometric"`` adds the
depth of the footprint's nearest vertical edge in front of the centre along the viewing direction ``u``
(unit, landmark -> camera), ``q = max_k (c_k - l) . u`` over the footprint corners ``c_k``: the box height
is set by that nearest edge (face-on it is ``depth / 2``; at 45 degrees to a square, half its diagonal).
``u`` comes from a position hint if one is given, else from a provisional pose fitted to the reference-
offset ranges and the bearings (2D rigid alignment, two landmarks or more), else from the front normal of
a wall-mounted landmark; with none of these it falls back to the reference offset and says so.

Caveats: widths depend on the viewing angle (the visible width of a ``w x d`` footprint seen at angle
``a`` from its front normal is ``w |cos a| + d |sin a|``; the default ``W`` is ``w``, exact face-on
only), which is why heights are the default. A camera above a landmark's top sees the top face, and the
box then spans more than ``H``: the per-landmark calibration (:mod:`workbench.localize.calibrate`)
absorbs such biases. Boxes cut by the image border measure part of the landmark (the range comes out too
long). One cut at the left or right keeps its height, but its visible height may be short of the
landmark's (a face seen at an angle is tallest at its nearest edge, which may be the part cut off) and its
centre is not the landmark's: with ``truncated="fit"`` (the default) the projective model is clipped to
the image as the box was and fitted to it, which recovers the range and the bearing of the centre from
the edge that is seen (widths: top and bottom cuts, likewise). A box cut at the bottom has lost its
height but keeps its top edge, whose row the range fixes once the camera's mount height and pitch are
known (the projective model uses both anyway): it is ranged by that edge (cut at the top, by its bottom
edge; at both, it is gated). So is a box whose lower edge a nearer landmark hides (``hidden="fit"``,
:func:`find_hidden`): a shelf behind an armchair. An edge is well placed when the landmark's top is far
from the camera's height (the range error is ``sigma_h`` over the edge's pixels per metre), so such a
range is less certain than a height's, and says so in ``sigma_range``. The pinhole offsets cannot do
any of this and gate cut boxes, as does ``truncated="gate"``. Ranges outside plausible limits are gated
too; every gated box says why.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from workbench.boxes import Box
from workbench.camera import Camera, Pose
from workbench.config import require, require_choice, suggest
from workbench.detection import DetectedBox
from workbench.errors import InputError
from workbench.site import Landmark, Site

from .observations import Observation

MAX_VIEW_PASSES = 8  # provisional-pose refinements of the projective model (usually 2 to 4 suffice)
OFFSETS = ("projective", "geometric", "reference", "none")
DIMENSIONS = ("height", "width")


@dataclass(frozen=True)
class RangingSettings:
    """How boxes become ranges. Lengths in metres, pixels in pixels.

    ``offset``: see the module docstring. ``use_calibration``: range with the camera's per-landmark
    calibration (pinhole offsets only). ``sigma_h``/``sigma_u``: the fixed part of the box-height and
    box-centre noise (px); ``sigma_h_rel``/``sigma_u_rel``: the part proportional to the box's size
    (a fraction of its height, of its width), combined as ``hypot``; fit them to a detector's errors
    on held-out images (the demo does). ``border_margin``: a box edge within this many pixels of the
    image border counts as truncated; ``truncated``: ``"fit"`` ranges cut boxes with the clipped
    projective model (cut at the sides: their height; at the top or the bottom: the other edge),
    ``"gate"`` gates every truncated box (see the module docstring). ``hidden``: ``"fit"`` ranges a box
    whose lower edge a nearer landmark's box hides by its top edge (:func:`find_hidden`), ``"ignore"``
    ranges it by its height.
    ``max_range``: None means no limit but the floor's diameter (its longest vertex-to-vertex span)
    grown by ``diameter_slack`` (a fraction). ``duplicates``: ``"best"`` keeps the highest-scoring box
    of each class and gates the others (a site's landmarks are unique), ``"keep"`` passes all to the
    solvers (for robust solvers that pick among them). ``unknown_classes``: ``"error"`` refuses a class
    that is not in the site, ``"gate"`` gates it with its reason.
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
        require_choice(self.dimension, "dimension", DIMENSIONS)
        require_choice(self.offset, "offset", OFFSETS)
        require_choice(self.duplicates, "duplicates", ("best", "keep"))
        require_choice(self.unknown_classes, "unknown_classes", ("error", "gate"))
        require_choice(self.truncated, "truncated", ("fit", "gate"))
        require_choice(self.hidden, "hidden", ("fit", "ignore"))
        for name in ("sigma_h", "sigma_u"):
            v = getattr(self, name)
            require(math.isfinite(v) and v > 0, name, "be a positive number", v)
        for name in ("sigma_h_rel", "sigma_u_rel", "border_margin", "min_box_px", "min_score", "min_range",
                     "diameter_slack"):
            v = getattr(self, name)
            require(math.isfinite(v) and v >= 0, name, "be a number >= 0", v)
        if self.max_range is not None:
            require(self.max_range > self.min_range, "max_range", f"exceed min_range ({self.min_range})",
                    self.max_range)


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


# --- closed forms ------------------------------------------------------------------------------


def range_from_size(size_px: Any, real_size: Any, focal_px: Any) -> Any:
    """Pinhole range ``D = H f / h`` (scalars or arrays); sizes must be positive."""
    h = np.asarray(size_px, dtype=float)
    if not np.all(np.isfinite(h) & (h > 0)):
        raise ValueError(f"size_px must be positive and finite. Got {size_px!r} instead.")
    d = np.asarray(real_size, dtype=float) * np.asarray(focal_px, dtype=float) / h
    return float(d) if d.ndim == 0 else d


def range_sigma(range_face: Any, focal_px: Any, real_size: Any, sigma_px: float = 1.0) -> Any:
    """One-sigma range error from pixel noise: ``sigma_D = D^2 sigma_h / (f H)`` (first order)."""
    d = np.asarray(range_face, dtype=float) ** 2 * sigma_px / (np.asarray(focal_px) * np.asarray(real_size))
    return float(d) if d.ndim == 0 else d


def face_offset(landmark: Landmark, toward_camera: Sequence[float]) -> float:
    """Depth of the footprint's nearest vertical edge in front of the centre, seen from ``toward_camera``.

    ``toward_camera`` is a map-frame direction from the landmark to the camera (any length); the result
    is ``max_k (c_k - l) . u`` over the four footprint corners: ``depth / 2`` face-on, half the diagonal
    of a square seen along it.
    """
    u = np.asarray(toward_camera, dtype=float).reshape(2)
    norm = float(np.hypot(*u))
    if not norm > 0:
        raise ValueError(f"toward_camera must be a non-zero vector. Got {toward_camera!r} instead.")
    return float(np.max((landmark.footprint() - landmark.position) @ (u / norm)))


def front_normal(landmark: Landmark) -> np.ndarray:
    """The outward normal of the landmark's front face (its local ``-y`` axis) in the map frame."""
    return np.array([math.sin(landmark.yaw), -math.cos(landmark.yaw)])


def floor_diameter(site: Site) -> float:
    """The longest straight line between two floor vertices: no range on the floor can be longer."""
    f = site.floor
    return float(np.max(np.linalg.norm(f[:, None, :] - f[None, :, :], axis=-1)))


def _elevation_tan(camera: Camera, uv: np.ndarray) -> np.ndarray:
    """``tan`` of each pixel ray's elevation above the horizontal, pitch and distortion included."""
    R, _ = camera.world_to_camera(Pose(0.0, 0.0, 0.0))
    body = camera.pixel_rays(uv) @ R  # x forward, y left, z up
    return body[:, 2] / np.hypot(body[:, 0], body[:, 1])


def off_axis_factor(camera: Camera, box: Box, dimension: str = "height") -> float:
    """The factor ``g`` that makes ``D_f = g f H / h`` exact for this box (see the module docstring).

    Heights: ``g = h / (fy (tan e_top - tan e_bottom))`` through the box's top and bottom centre pixels.
    Widths: ``g = w / (2 fx tan(db / 2))`` with ``db`` the bearing span of the left and right centre pixels.
    """
    cu, cv = box.center
    if dimension == "height":
        # A tilted camera sees vertical edges converge on the vanishing point straight above or below
        # the principal point: read the top and bottom where that line through the box centre meets them.
        u_top = u_bottom = cu
        if abs(math.sin(camera.pitch)) > 1e-12:
            u0, v_vp = camera.cx + 0.5, camera.cy + 0.5 - camera.fy / math.tan(camera.pitch)
            if abs(cv - v_vp) > 1e-9:
                u_top = u0 + (cu - u0) * (box.y1 - v_vp) / (cv - v_vp)
                u_bottom = u0 + (cu - u0) * (box.y2 - v_vp) / (cv - v_vp)
        t = _elevation_tan(camera, np.array([[u_top, box.y1], [u_bottom, box.y2]]))
        span = float(t[0] - t[1])
        return box.height / (camera.fy * span) if span > 0 else math.nan
    b = camera.bearing(np.array([[box.x1, cv], [box.x2, cv]]))
    span = float(b[0] - b[1])
    return box.width / (2 * camera.fx * math.tan(span / 2)) if span > 0 else math.nan


def project_box(landmark: Landmark, camera: Camera, pose: Pose, *, clip: bool = True) -> Box | None:
    """The box of a landmark seen from ``pose``: its eight corners projected, the hull cut to the image.

    ``clip=False`` gives the amodal box (the projection's bounding box, borders ignored); with ``clip``
    the box of the part inside the image, as a renderer or an annotator draws it (a face cut by the
    side border is shorter there than at its nearest edge). None when a corner lies behind the camera or
    nothing of the landmark is in view. For tests and simulations (real boxes come from a detector);
    occlusion is not modelled.
    """
    pts = camera.to_camera_frame(landmark.corners(), pose)
    if np.any(pts[:, 2] <= 1e-6):
        return None
    uv = camera.project(pts)
    if not clip:
        return Box(float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max()))
    ext = _visible_extent(uv, camera)
    if ext is None:
        return None
    inside = Box(float(ext[0, 0]), float(ext[0, 1]), float(ext[1, 0]), float(ext[1, 1]))
    return inside if inside.width > 0 and inside.height > 0 else None


# --- from detections to ranges -----------------------------------------------------------------


def _truncation(box: Box, width: int, height: int, margin: float) -> tuple[tuple[str, ...], str]:
    """The borders a box touches and the gate message for them (empty when it touches none)."""
    sides = [
        ("left", box.x1 <= margin, f"x1={box.x1:g}"),
        ("top", box.y1 <= margin, f"y1={box.y1:g}"),
        ("right", box.x2 >= width - margin, f"x2={box.x2:g} of width {width}"),
        ("bottom", box.y2 >= height - margin, f"y2={box.y2:g} of height {height}"),
    ]
    hit = [(name, where) for name, touches, where in sides if touches]
    if not hit:
        return (), ""
    return tuple(n for n, _ in hit), (
        f"truncated: touches the {', '.join(f'{n} ({w})' for n, w in hit)} image border within "
        f"{margin:g} px; the range would come out too long")


def box_noise(box: Box, settings: RangingSettings) -> tuple[float, float]:
    """One-sigma noise (px) of the ranged size and of the box centre: fixed plus proportional parts."""
    size = box.height if settings.dimension == "height" else box.width
    return (math.hypot(settings.sigma_h, settings.sigma_h_rel * size),
            math.hypot(settings.sigma_u, settings.sigma_u_rel * box.width))


def _size_model(camera: Camera, lm: Landmark, settings: RangingSettings) -> tuple[float, float, float]:
    """``(f, fH, h_offset)``: focal used, focal times real size (the pixel-model numerator), pixel bias."""
    if settings.dimension == "width":
        return camera.fx, camera.fx * lm.width, 0.0
    cal = camera.calibration if settings.use_calibration else None
    if cal is not None and cal.method in ("huber", "ransac"):
        fit = cal.fits.get(lm.class_name, {})
        if "slope" in fit:
            slope = float(fit["slope"])
            return slope / lm.height, slope, float(fit.get("intercept", 0.0))
    f = camera.focal_for(lm.class_name, "y") if settings.use_calibration else camera.fy
    return f, f * lm.height, 0.0


def _range_one(
    i: int,
    det: DetectedBox,
    camera: Camera,
    lm: Landmark,
    settings: RangingSettings,
    image_size: tuple[int, int],
) -> RangedBox:
    box: Box = det.box
    size = box.height if settings.dimension == "height" else box.width
    base = RangedBox(i, lm.class_name, float(getattr(det, "score", 1.0)), box, float(size))
    if not box.is_finite() or box.width <= 0 or box.height <= 0:
        return replace(base, gate="degenerate box: zero or negative width or height")
    if base.score < settings.min_score:
        return replace(base, gate=f"score {base.score:.3g} is below min_score {settings.min_score:g}")
    cut, message = _truncation(box, *image_size, settings.border_margin)
    if cut and (settings.truncated == "gate" or settings.offset != "projective"
                or not _fittable(cut, settings.dimension)):
        return replace(base, gate=message)
    base = replace(base, cut=cut)
    if size < settings.min_box_px:
        return replace(base, gate=f"too small: {settings.dimension} {size:.3g} px < min_box_px "
                                  f"{settings.min_box_px:g}")
    f, fH, bias = _size_model(camera, lm, settings)
    g = off_axis_factor(camera, box, settings.dimension) if settings.off_axis else 1.0
    if not (math.isfinite(g) and g > 0):
        return replace(base, gate="degenerate box: its rays span no angle")
    if size / g - bias <= 0:
        return replace(base, gate=f"{settings.dimension} {size:.3g} px is at or below the calibration's "
                                  f"offset ({bias:.3g} px)")
    d_face = fH / (size / g - bias)  # the calibration fits h / g = fH / D_f + bias (calibrate.py)
    cu, cv = box.center
    bearing = float(camera.bearing(np.array([[cu, cv]]))[0])  # of the visible part, for a cut box
    sigma_size, sigma_u = box_noise(box, settings)
    return replace(
        base,
        real_size=lm.height if settings.dimension == "height" else lm.width,
        focal_px=f,
        off_axis=g,
        range_face=d_face,
        sigma_range=d_face**2 * sigma_size / (g * fH),
        bearing=bearing,
        sigma_bearing=sigma_u * math.cos(bearing) ** 2 / camera.fx,
        u_px=camera.cx - camera.fx * math.tan(bearing),
    )


def provisional_pose(ranges: np.ndarray, bearings: np.ndarray, positions: np.ndarray) -> Pose:
    """Least-squares 2D rigid alignment of camera-frame points ``D (cos b, sin b)`` to map points (2+)."""
    q = np.column_stack([ranges * np.cos(bearings), ranges * np.sin(bearings)])
    qc, pc = q - q.mean(0), positions - positions.mean(0)
    M = qc.T @ pc
    theta = math.atan2(M[0, 1] - M[1, 0], M[0, 0] + M[1, 1])
    c, s = math.cos(theta), math.sin(theta)
    t = positions.mean(0) - np.array([[c, -s], [s, c]]) @ q.mean(0)
    return Pose(float(t[0]), float(t[1]), theta)


def projective_range(
    landmark: Landmark,
    camera: Camera,
    box: Box,
    bearing: float,
    toward_camera: Sequence[float],
    *,
    dimension: str = "height",
    max_range: float = 100.0,
    clip: tuple[float, float] | None = None,
    cut: Sequence[str] = (),
) -> tuple[float, float, float]:
    """Fit the projected 3D landmark to the measured box: ``(rho, bearing, d size / d rho)``.

    ``rho`` is the centre range at which the landmark's projected box has the measured height (or
    width), ``bearing`` the bearing of its centre at which the projected box centre has the measured
    one (``bearing`` in is the box centre's), and the slope is in pixels per metre; all NaN if no range
    fits. The camera stands at ``l + rho u`` (``u`` along ``toward_camera``), its eight corners are
    projected with the full camera model (pitch, distortion), so top faces seen from above and signs
    above the camera's height are ranged right, not only faces that span it. ``clip`` (``(0, width)``
    for heights, ``(0, height)`` for widths) clips the projection across the ranged dimension to the
    image, as the border clipped a cut box: its height is then read where the image ends. ``cut`` names
    the borders the box touches (``"left"``, ``"right"``): the bearing is then fitted to the edge in view,
    which moves with the landmark one for one (the visible centre moves half as much). A box cut (or
    hidden) at the bottom has lost its height but not its top edge: with ``"bottom"`` in ``cut`` the
    range is the one at which the projected top edge lands on the box's (``"top"``: the bottom edge),
    which the camera's mount height and pitch fix; the slope is then that edge's, in pixels per metre.
    """
    from scipy.optimize import brentq

    u = np.asarray(toward_camera, dtype=float).reshape(2)
    u = u / np.hypot(*u)
    axis = 1 if dimension == "height" else 0
    measured = box.height if dimension == "height" else box.width
    corners = landmark.corners()
    box_bearing, centre_bearing = bearing, bearing
    # which horizontal point of the box the bearing is fitted to: 0 left edge, 1 right edge, None centre
    anchor = None if dimension != "height" or len(set(cut) & {"left", "right"}) != 1 else int("left" in cut)
    if anchor is not None:
        box_bearing = float(camera.bearing(np.array([[box.x2 if anchor else box.x1, box.center[1]]]))[0])
    # what is fitted: the size, or (one of top and bottom cut) the edge in view: 0 the top, 1 the bottom
    edge = _fitted_edge(cut, dimension)
    target = measured if edge is None else (box.y1, box.y2)[edge]

    def frame() -> tuple[np.ndarray, np.ndarray]:
        # p_cam = R (corner - C) with C = (l + rho u, mount height): a fixed part and rho times a shift
        R, _ = camera.world_to_camera(Pose(0.0, 0.0, math.atan2(-u[1], -u[0]) - centre_bearing))
        base = (corners - np.array([landmark.x, landmark.y, camera.mount_height])) @ R.T
        return base, R @ np.array([u[0], u[1], 0.0])

    base, shift = frame()

    def project(rho: float) -> np.ndarray | None:
        pts = base - rho * shift
        return None if np.any(pts[:, 2] <= 1e-6) else camera.project(pts)

    def extent(uv: np.ndarray) -> np.ndarray | None:  # [[u1, v1], [u2, v2]] of the (clipped) projection
        if clip is None:
            return np.array([uv.min(0), uv.max(0)])
        if edge is not None:  # cut at the top or bottom (heights): the part in view, as the box is
            return _visible_extent(uv, camera)
        return _clipped_extent(uv, axis, *clip)

    def size_at(rho: float) -> float:
        uv = project(rho)
        if uv is None:
            return math.inf
        ext = extent(uv)
        return 1e-9 if ext is None else float(ext[1, axis] - ext[0, axis])  # 1e-9: none of it in view

    def edge_at(rho: float) -> float:
        uv = project(rho)
        ext = None if uv is None else extent(uv)
        return math.nan if ext is None else float(ext[edge, axis])

    lo = face_offset(landmark, u) + 0.05
    rho = math.nan
    if edge is None:  # 1 / size is nearly linear in the range, so Brent's method needs only a few projections
        fitted, miss_at = size_at, lambda r: 1.0 / size_at(r) - 1.0 / measured
    else:
        fitted, miss_at = edge_at, lambda r: edge_at(r) - target
    # The centre's bearing and the range, in turn: the range solved at each bearing, the bearing moved so
    # that the fitted point lands on the box's. One for one for a whole box (two rounds settle to < 1e-6);
    # a cut box's point moves less, and secant steps on the miss keep that to a few rounds too.
    last: tuple[float, float] | None = None
    for _ in range(12):
        if edge is None:
            bracket: tuple[float, float] | None = (lo, max_range)
        else:  # after the first round the root moves little: look next to it before scanning in from afar
            near = (max(lo, rho / 1.1), min(max_range, rho * 1.1)) if math.isfinite(rho) else None
            bracket = near if near and miss_at(near[0]) * miss_at(near[1]) < 0 else None
            bracket = bracket or _far_bracket(miss_at, lo, max_range)
        ends = np.array([miss_at(r) for r in bracket]) if bracket else np.full(2, np.nan)
        if not (np.isfinite(ends).all() and ends[0] * ends[1] < 0):
            return math.nan, math.nan, math.nan
        rho = float(brentq(miss_at, *bracket, xtol=1e-7))
        # Brent's method also settles on the jump where corners pass behind the camera (size_at: inf)
        uv = project(rho)
        ext = None if uv is None else extent(uv)
        if ext is None:
            return math.nan, math.nan, math.nan
        point = ext.mean(0, keepdims=True)
        if anchor is not None:
            point[0, 0] = ext[anchor, 0]
        miss = box_bearing - float(camera.bearing(point)[0])
        if abs(miss) < 1e-8:
            break
        slope = 1.0 if last is None or last[1] == miss else (last[1] - miss) / (centre_bearing - last[0])
        last = (centre_bearing, miss)
        centre_bearing += miss / slope if 0.02 < slope < 20 else miss
        base, shift = frame()
    step = 1e-4 * rho
    a, b = max(rho - step, lo), rho + step
    return rho, centre_bearing, (fitted(b) - fitted(a)) / (b - a)


def _far_bracket(miss: Any, lo: float, hi: float, steps: int = 48) -> tuple[float, float] | None:
    """The farthest range interval in ``[lo, hi]`` over which ``miss`` changes sign, or None.

    An edge's row moves away from the horizon as the landmark comes nearer, until corners pass behind
    a pitched camera or far off-axis, where the distortion polynomial folds the projection back: the
    fit is the first crossing met coming in from far away, not one in that garbage. Far away, a
    landmark cut at the side may be out of view altogether (no row): the scan starts where it is seen.
    """
    grid = np.geomspace(hi, lo, steps)
    prev: tuple[float, float] | None = None  # (range, miss) of the last point in view
    for r in grid:
        m = miss(r)
        if not math.isfinite(m):
            if prev is None:
                continue  # not in view yet
            return None  # in view, then not: no crossing before the projection breaks down
        if prev is not None and m * prev[1] < 0:
            return float(r), prev[0]
        prev = (float(r), m)
    return None


def _fitted_edge(cut: Sequence[str], dimension: str) -> int | None:
    """For heights cut at exactly one of top and bottom, the edge in view (0 top, 1 bottom), else None."""
    vertical = set(cut) & {"top", "bottom"}
    if dimension != "height" or len(vertical) != 1:
        return None
    return 0 if "bottom" in vertical else 1


def _fittable(cut: Sequence[str], dimension: str) -> bool:
    """Whether the clipped projective model can range a box cut at these borders (see the docstring)."""
    if dimension == "width":
        return set(cut) <= {"top", "bottom"}
    return not {"top", "bottom"} <= set(cut)


_CORNER_PAIRS = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)])


def _visible_extent(uv: np.ndarray, camera: Camera) -> np.ndarray | None:
    """``[[u1, v1], [u2, v2]]`` of the projected hull cut to the image (None if none of it is in view).

    The u-extent of hull & image is that of hull & (rows slab), cut to the columns; likewise for v.
    """
    across = _clipped_extent(uv, 0, 0.0, float(camera.height))
    down = _clipped_extent(uv, 1, 0.0, float(camera.width))
    if across is None or down is None:
        return None
    return np.array([[min(max(across[0, 0], 0.0), camera.width), min(max(down[0, 1], 0.0), camera.height)],
                     [min(max(across[1, 0], 0.0), camera.width), min(max(down[1, 1], 0.0), camera.height)]])


def _clipped_extent(uv: np.ndarray, axis: int, lo: float, hi: float) -> np.ndarray | None:
    """The bounding box of the convex hull of ``uv`` cut to ``lo <= uv[:, 1 - axis] <= hi`` (None if empty).

    Along ``axis`` the extremes of the cut hull lie at corners inside the slab or where a hull edge
    crosses its sides; every segment between two corners lies in the hull and the hull's edges are among
    them, so the corners inside plus all segment crossings give the extremes exactly.
    """
    other = 1 - axis
    inside = uv[(uv[:, other] >= lo) & (uv[:, other] <= hi), axis]
    a, b = uv[_CORNER_PAIRS[:, 0]], uv[_CORNER_PAIRS[:, 1]]
    found = [inside]
    for c in (lo, hi):
        da, db = a[:, other] - c, b[:, other] - c
        m = da * db < 0
        t = da[m] / (da[m] - db[m])
        found.append(a[m, axis] + t * (b[m, axis] - a[m, axis]))
    vals = np.concatenate(found)
    if vals.size == 0:
        return None
    ext = np.empty((2, 2))
    ext[:, axis] = vals.min(), vals.max()
    ext[:, other] = max(uv[:, other].min(), lo), min(uv[:, other].max(), hi)
    return ext


def _viewpoint(
    ok: list[RangedBox], site: Site, ranges: np.ndarray, pose_hint: Pose | Sequence[float] | None
) -> tuple[np.ndarray | None, str]:
    """Where the camera roughly is: the hint, or a provisional pose from 2+ ranges and bearings."""
    if pose_hint is not None:
        xy = pose_hint.position if isinstance(pose_hint, Pose) else np.asarray(pose_hint, float)[:2]
        return xy, "pose hint"
    if len({r.class_name for r in ok}) >= 2:
        pose = provisional_pose(ranges, np.array([r.bearing for r in ok]),
                                site.positions([r.class_name for r in ok]))
        return pose.position, "provisional pose"
    return None, ""


def _centre_range(
    r: RangedBox, lm: Landmark, camera: Camera, method: str, view: np.ndarray | None, source: str,
    settings: RangingSettings, limit: float,
) -> RangedBox:
    """Add the centre offset to one ungated box (see the module docstring for the methods)."""
    if view is not None and np.hypot(*(view - lm.position)) > 0:
        u, where = view - lm.position, source
    elif lm.mount == "wall":
        u, where = front_normal(lm), "front face"
    else:
        u, where = None, ""
    if r.hidden_by and "top" in r.cut:
        return replace(r, gate=f"hidden: its lower edge lies inside the box of {r.hidden_by!r}, nearer the "
                               "camera, and it is cut at the top: neither edge is its own")
    if method == "projective" and u is not None:
        clip = (0.0, float(camera.width)) if settings.dimension == "height" else (0.0, float(camera.height))
        cut = r.cut + (("bottom",) if r.hidden_by else ())
        rho, b, slope = projective_range(lm, camera, r.box, r.bearing, u, dimension=settings.dimension,
                                         max_range=limit, clip=clip, cut=cut)
        edge = _fitted_edge(cut, settings.dimension)
        # a size shrinks with the range; an edge moves either way (toward the horizon), but must move
        if math.isfinite(rho) and (slope < 0 if edge is None else abs(slope) > 1e-9):
            sigma_size, sigma_u = box_noise(r.box, settings)
            if {"left", "right"} & set(cut):  # the centre from one edge in view, not the mean of two
                sigma_u *= math.sqrt(2)
            how = where if edge is None else f"{where}, from its {('top', 'bottom')[edge]} edge"
            return replace(r, offset=rho - r.range_face, offset_method=f"projective ({how})", range=rho,
                           sigma_range=sigma_size / abs(slope), bearing=b,
                           sigma_bearing=sigma_u * math.cos(b) ** 2 / camera.fx,
                           u_px=camera.cx - camera.fx * math.tan(b))
        method = "geometric"
    why = "the projective fit found no range" if u is not None else "no viewing direction is known"
    if r.cut:
        return replace(r, gate=f"truncated: touches the {', '.join(r.cut)} image border, and {why} "
                               "(a cut box is ranged only by the projective model)")
    if r.hidden_by:
        return replace(r, gate=f"hidden: its lower edge lies inside the box of {r.hidden_by!r}, nearer the "
                               f"camera, and {why}; its height would give too long a range")
    if method == "none":
        q, how = 0.0, "none"
    elif method == "geometric" and u is not None:
        q, how = face_offset(lm, u), f"geometric ({where})"
    else:
        q = lm.reference_offset()
        how = "reference" if method == "reference" else "reference (no viewing direction known)"
    return replace(r, offset=q, offset_method=how, range=r.range_face + q)


def _add_offsets(
    ranged: list[RangedBox], site: Site, camera: Camera, settings: RangingSettings,
    pose_hint: Pose | Sequence[float] | None,
) -> list[RangedBox]:
    ok = [r for r in ranged if r.ok]
    limit = 2 * floor_diameter(site)
    ranges = np.array([r.range_face + site.landmark(r.class_name).reference_offset() for r in ok])
    out = seen = ok
    # A cut box's first range and bearing are its visible part's: leave them out of the first viewpoint
    # when the whole boxes suffice.
    whole = [i for i, r in enumerate(ok) if not r.cut and not r.hidden_by]
    if len({ok[i].class_name for i in whole}) >= 2:
        seen, ranges = [ok[i] for i in whole], ranges[whole]
    # The projective model refines its own viewpoint: better ranges (and centre bearings) give a better
    # provisional pose, which gives better viewing directions; iterate until it moves less than a millimetre.
    passes = MAX_VIEW_PASSES if settings.offset == "projective" and pose_hint is None else 1
    previous: np.ndarray | None = None
    for _ in range(passes):
        view, source = _viewpoint(seen, site, ranges, pose_hint) if settings.offset != "none" else (None, "")
        out = [_centre_range(r, site.landmark(r.class_name), camera, settings.offset, view, source, settings,
                             limit) for r in ok]
        seen = [r for r in out if r.ok]
        ranges = np.array([r.range for r in seen])
        if view is None or (previous is not None and np.hypot(*(view - previous)) < 1e-3):
            break
        previous = view
    done = {r.index: r for r in out}
    return [done.get(r.index, r) for r in ranged]


def _gate_ranges(ranged: list[RangedBox], site: Site, settings: RangingSettings) -> list[RangedBox]:
    limit = floor_diameter(site) * (1 + settings.diameter_slack)

    def say(metres: float) -> str:  # the site's units, as the user gave --min-range / --max-range
        return f"{metres / site.scale:.4g} {site.units}"

    out = []
    for r in ranged:
        if r.ok and r.range < settings.min_range:
            r = replace(r, gate=f"range {say(r.range)} is below min_range {say(settings.min_range)}")
        elif r.ok and settings.max_range is not None and r.range > settings.max_range:
            r = replace(r, gate=f"range {say(r.range)} is beyond max_range {say(settings.max_range)}")
        elif r.ok and r.range > limit:
            r = replace(r, gate=f"range {say(r.range)} is longer than the floor's diameter "
                                f"({say(limit)} with slack): implausible")
        out.append(r)
    if settings.duplicates == "best":
        best: dict[str, RangedBox] = {}
        for r in out:
            if r.ok and (r.class_name not in best or r.score > best[r.class_name].score):
                best[r.class_name] = r
        out = [
            r if not r.ok or best[r.class_name] is r
            else replace(r, gate=f"duplicate: detection {best[r.class_name].index} of the same class "
                                 f"scores higher ({best[r.class_name].score:.3g} >= {r.score:.3g})")
            for r in out
        ]
    return out


def range_boxes(
    detections: Iterable[DetectedBox],
    camera: Camera,
    site: Site,
    settings: RangingSettings | None = None,
    *,
    image_size: tuple[int, int] | None = None,
    pose_hint: Pose | Sequence[float] | None = None,
    source: str | None = None,
) -> list[RangedBox]:
    """Range every detection (a :class:`~workbench.detection.Detections`, or any :class:`DetectedBox`
    rows: objects with ``class_name``, ``box`` and ``score``), gated ones included.

    ``image_size`` (width, height) defaults to the camera's; ``source`` names the input in errors.
    """
    settings = settings or RangingSettings()
    size = image_size or camera.image_size
    if tuple(size) != camera.image_size:
        raise InputError(
            f"image size {size[0]}x{size[1]} does not match camera {camera.name!r} "
            f"({camera.width}x{camera.height}); its intrinsics would be wrong",
            file=source, field="width/height", show_value=False,
        )
    ranged = []
    for i, det in enumerate(detections):
        if det.class_name not in site.classes:
            if settings.unknown_classes == "error":
                raise InputError(
                    f"class {det.class_name!r} is not a landmark of site {site.name!r}."
                    f"{suggest(det.class_name, site.classes)} Site classes: {', '.join(site.classes)}",
                    file=source, field=f"detections[{i}].class_name", show_value=False,
                )
            ranged.append(RangedBox(i, det.class_name, float(getattr(det, "score", 1.0)), det.box,
                                    math.nan, gate=f"class {det.class_name!r} is not in site {site.name!r}"))
            continue
        ranged.append(_range_one(i, det, camera, site.landmark(det.class_name), settings, tuple(size)))
    if settings.hidden == "fit" and settings.offset == "projective" and settings.dimension == "height":
        ranged = find_hidden(ranged)
    return _gate_ranges(_add_offsets(ranged, site, camera, settings, pose_hint), site, settings)


def find_hidden(ranged: list[RangedBox], min_cover: float = 0.5) -> list[RangedBox]:
    """Mark the boxes whose lower edge a nearer landmark hides (``hidden_by``): they are ranged by
    their top edge, as boxes cut at the bottom are.

    A landmark behind another shows only its upper part, so its box is short and its range from the
    height long (30 to 55 % on the ward, truth boxes and all). Box ``A`` counts as hidden by box ``B``
    when ``A``'s lower edge lies inside ``B``'s rows (or up to a twentieth of ``A``'s height above
    them: that edge is ``B``'s upper outline, and a detector's edges are a few px off), ``B`` spans at
    least ``min_cover`` of ``A``'s width there, and ``B`` reaches lower in the image by a tenth of
    ``A``'s height (on a floor, the nearer of two objects reaches lower; a wall-mounted landmark is
    behind anything in front of it).
    Any box may hide one: gated ones too (the armchair cut by the border that hides a shelf).
    """
    out = []
    for a in ranged:
        if not a.ok or "bottom" in a.cut or not a.box.is_finite():
            out.append(a)
            continue
        for b in ranged:
            if b.class_name == a.class_name or not b.box.is_finite():  # itself, or a duplicate of it
                continue
            cover = (min(a.box.x2, b.box.x2) - max(a.box.x1, b.box.x1)) / max(a.box.width, 1e-9)
            tol = max(2.0, 0.05 * a.box.height)  # a hidden box's lower edge is its hider's top, give or take
            if (b.box.y1 - tol < a.box.y2 <= b.box.y2 and b.box.y2 - a.box.y2 >= 0.1 * a.box.height
                    and cover >= min_cover):
                a = replace(a, hidden_by=b.class_name)
                break
        out.append(a)
    return out


def to_observation(r: RangedBox, site: Site, camera: Camera) -> Observation:
    """The solvers' view of a ranged box: the range to the centre, and a pixel model consistent with it.

    ``focal_px`` is the *effective* focal length ``D h / H``, so that ``f H / h`` is the range to the
    centre (it folds in the calibration, the off-axis factor and the centre offset), and ``sigma_h`` is
    scaled so that the pixel model's implied range error ``sigma_h D / h`` equals ``sigma_range``.
    ``u_px``/``fx`` follow the solvers' bearing model ``u = cx - fx tan(bearing)``.
    """
    lm = site.landmark(r.class_name)
    if not r.ok:
        raise ValueError(f"detection {r.index} ({r.class_name!r}) was gated out: {r.gate}")
    return Observation(
        landmark=r.class_name,
        position=(lm.x, lm.y),
        range=r.range,
        sigma_range=r.sigma_range,
        h_px=r.size_px,
        real_height=r.real_size,
        focal_px=r.range * r.size_px / r.real_size,
        sigma_h=r.sigma_range * r.size_px / r.range,
        bearing=r.bearing,
        sigma_bearing=r.sigma_bearing,
        u_px=r.u_px,
        fx=camera.fx,
        score=r.score,
    )


def observations_from_boxes(
    detections: Iterable[DetectedBox],
    camera: Camera,
    site: Site,
    *,
    offset: str | None = None,
    settings: RangingSettings | None = None,
    image_size: tuple[int, int] | None = None,
    pose_hint: Pose | Sequence[float] | None = None,
    source: str | None = None,
) -> tuple[list[Observation], list[RangedBox]]:
    """Detections of one image -> (observations for the solvers, the gated boxes with their reasons).

    ``offset`` overrides ``settings.offset`` ("geometric", "reference" or "none").
    """
    settings = settings or RangingSettings()
    if offset is not None:
        settings = replace(settings, offset=offset)
    ranged = range_boxes(detections, camera, site, settings, image_size=image_size, pose_hint=pose_hint,
                         source=source)
    obs = [to_observation(r, site, camera) for r in ranged if r.ok]
    return obs, [r for r in ranged if not r.ok]
