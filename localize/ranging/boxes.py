"""Monocular ranging: a landmark's box in pixels -> its range and bearing from the camera.

The parts, each in its module: the pinhole closed forms and the symbols used throughout
(:mod:`.pinhole`: ``D_f = g f H / h``, the off-axis factor ``g``), the projective model
(:mod:`.projective`), the gates (:mod:`.gates`), the settings and the result type
(:mod:`.types`). This module composes them: :func:`range_boxes` ranges each box, adds its
centre offset and gates it; every name the parts define for users is importable from here too.

Centre offsets (``offset=``): ``"projective"`` (the default) fits the landmark's projected 3D box to
the measured one (:func:`~workbench.localize.ranging.projective.projective_range`): it needs the camera's
intrinsics to be right and ignores the per-landmark focal calibration, which exists to absorb what the
pinhole model leaves out. The pinhole offsets: ``"reference"`` adds the Salas Pacheco thesis' ``q`` (mean
centre-to-vertex, -vertical-edge and -horizontal-edge distance, :meth:`Landmark.reference_offset`);
``"geometric"`` adds the depth of the footprint's nearest vertical edge in front of the centre along the
viewing direction ``u`` (unit, landmark -> camera), ``q = max_k (c_k - l) . u`` over the footprint corners
``c_k``: the box height is set by that nearest edge (face-on it is ``depth / 2``; at 45 degrees to a
square, half its diagonal). ``u`` comes from a position hint if one is given, else from a provisional
pose fitted to the reference-offset ranges and the bearings (2D rigid alignment, two landmarks or more),
else from the front normal of a wall-mounted landmark; with none of these it falls back to the
reference offset and says so.

Caveats: widths depend on the viewing angle (the visible width of a ``w x d`` footprint seen at angle
``a`` from its front normal is ``w |cos a| + d |sin a|``; the default ``W`` is ``w``, exact face-on
only), which is why heights are the default. A camera above a landmark's top sees the top face, and the
box then spans more than ``H``: the per-landmark calibration (:mod:`workbench.localize.ranging.calibrate`)
absorbs such biases. Boxes cut by the image border measure part of the landmark (the range comes out too
long). One cut at the left or right keeps its height, but its visible height may be short of the
landmark's (a face seen at an angle is tallest at its nearest edge, which may be the part cut off) and its
centre is not the landmark's: with ``truncated="fit"`` (the default) the projective model is clipped to
the image as the box was and fitted to it, which recovers the range and the bearing of the centre from
the edge that is seen (widths: top and bottom cuts, likewise). A box cut at the bottom has lost its
height but keeps its top edge, whose row the range fixes once the camera's mount height and pitch are
known (the projective model uses both anyway): it is ranged by that edge (cut at the top, by its bottom
edge; at both, it is gated). So is a box whose lower edge a nearer landmark hides (``hidden="fit"``,
:func:`~.ranging.gates.find_hidden`): a shelf behind an armchair. An edge is well placed when
the landmark's top is far from the camera's height (the range error is ``sigma_h`` over the edge's
pixels per metre), so such a range is less certain than a height's, and says so in ``sigma_range``.
The pinhole offsets cannot do any of this and gate cut boxes, as does ``truncated="gate"``. Ranges
outside plausible limits are gated too; every gated box says why.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose
from workbench.core.config import suggest
from workbench.core.detection import DetectedBox
from workbench.core.errors import InputError
from workbench.core.site import Landmark, Site

from ..observations import Observation
from .gates import (
    box_gate,
    find_hidden,
    floor_diameter,
    gate_ranges,
    hidden_cut_gate,
    model_gate,
    unfitted_gate,
    unknown_class,
)
from .pinhole import (
    face_offset,
    front_normal,
    off_axis_factor,
    off_axis_factors,
    range_from_size,
    range_sigma,
)
from .projective import ProjectiveFit, fitted_edge, project_box, projective_range
from .projective_batch import ProjectiveBatch
from .types import DIMENSIONS, OFFSETS, RangedBox, RangingSettings, box_noise

__all__ = [
    "DIMENSIONS", "MAX_VIEW_PASSES", "OFFSETS", "ProjectiveFit", "RangedBox", "RangingSettings", "box_noise",
    "face_offset", "find_hidden", "floor_diameter", "front_normal", "observations_from_boxes",
    "off_axis_factor", "project_box", "projective_range", "provisional_pose", "range_boxes",
    "range_from_size", "range_sigma", "to_observation",
]

MAX_VIEW_PASSES = 8  # provisional-pose refinements of the projective model (usually 2 or 3 suffice)
# The viewpoint's stop: the iteration converges about a hundredfold a pass, so the view kept is this close
# to its fixed point; 1 cm turns a landmark's viewing direction by 5 mrad at 2 m, which moves its centre
# offset by under 3 mm for a 1 m footprint, a tenth of a 2 % range's sigma.
VIEW_TOL = 0.01


# --- one box: its size -> the range to its face ------------------------------------------------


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


def _gated(i: int, det: DetectedBox, settings: RangingSettings, image_size: tuple[int, int]) -> RangedBox:
    """One detection with the box gates applied (``gate`` set where it is not ranged)."""
    box: Box = det.box
    size = box.height if settings.dimension == "height" else box.width
    score = float(getattr(det, "score", 1.0))
    cut, gate = box_gate(box, score, settings, image_size)
    return RangedBox(i, det.class_name, score, box, float(size), cut=cut, gate=gate)


def _range_faces(
    boxes: list[RangedBox], camera: Camera, lms: list[Landmark], settings: RangingSettings
) -> list[RangedBox]:
    """The pinhole range to the face and the bearing of each box passed by the box gates, the off-axis
    factors and bearings of all of them computed together."""
    if not boxes:
        return []
    xyxy = np.array([[r.box.x1, r.box.y1, r.box.x2, r.box.y2] for r in boxes])
    gs = off_axis_factors(camera, xyxy, settings.dimension) if settings.off_axis else np.ones(len(boxes))
    bearings = camera.bearing(np.column_stack([xyxy[:, 0] + xyxy[:, 2], xyxy[:, 1] + xyxy[:, 3]]) / 2)
    out = []
    for r, lm, g, bearing in zip(boxes, lms, gs.tolist(), bearings.tolist()):
        size = r.size_px
        f, fH, bias = _size_model(camera, lm, settings)
        gate = model_gate(size, g, bias, settings.dimension)
        if gate is not None:
            out.append(replace(r, gate=gate))
            continue
        d_face = fH / (size / g - bias)  # the calibration fits h / g = fH / D_f + bias (calibrate.py)
        sigma_size, sigma_u = box_noise(r.box, settings)
        out.append(replace(  # the bearing is the visible part's, for a cut box
            r,
            real_size=lm.height if settings.dimension == "height" else lm.width,
            focal_px=f,
            off_axis=g,
            range_face=d_face,
            sigma_range=d_face**2 * sigma_size / (g * fH),
            bearing=bearing,
            sigma_bearing=sigma_u * math.cos(bearing) ** 2 / camera.fx,
            u_px=camera.cx - camera.fx * math.tan(bearing),
        ))
    return out


# --- centre offsets: the range to the face -> the range to the centre --------------------------


def provisional_pose(ranges: np.ndarray, bearings: np.ndarray, positions: np.ndarray) -> Pose:
    """Least-squares 2D rigid alignment of camera-frame points ``D (cos b, sin b)`` to map points (2+)."""
    q = np.column_stack([ranges * np.cos(bearings), ranges * np.sin(bearings)])
    qc, pc = q - q.mean(0), positions - positions.mean(0)
    M = qc.T @ pc
    theta = math.atan2(M[0, 1] - M[1, 0], M[0, 0] + M[1, 1])
    c, s = math.cos(theta), math.sin(theta)
    t = positions.mean(0) - np.array([[c, -s], [s, c]]) @ q.mean(0)
    return Pose(float(t[0]), float(t[1]), theta)


def _viewpoint(
    names: list[str], bearings: np.ndarray, site: Site, ranges: np.ndarray,
    pose_hint: Pose | Sequence[float] | None,
) -> tuple[np.ndarray | None, str]:
    """Where the camera roughly is: the hint, or a provisional pose from 2+ ranges and bearings."""
    if pose_hint is not None:
        xy = pose_hint.position if isinstance(pose_hint, Pose) else np.asarray(pose_hint, float)[:2]
        return xy, "pose hint"
    if len(set(names)) >= 2:
        return provisional_pose(ranges, bearings, site.positions(names)).position, "provisional pose"
    return None, ""


def _toward_camera(lm: Landmark, view: np.ndarray | None, source: str) -> tuple[np.ndarray | None, str]:
    """The viewing direction ``u`` (landmark -> camera, any length) and where it came from."""
    if view is not None and np.hypot(*(view - lm.position)) > 0:
        return view - lm.position, source
    if lm.mount == "wall":
        return front_normal(lm), "front face"
    return None, ""


def _projective_centre(
    r: RangedBox, camera: Camera, where: str, settings: RangingSettings, cut: tuple[str, ...],
    rho: float, b: float, slope: float,
) -> dict[str, Any] | None:
    """The fields of a box ranged by the projective model's fit ``(rho, b, slope)``, or None where it
    found no range."""
    edge = fitted_edge(cut, settings.dimension)
    # a size shrinks with the range; an edge moves either way (toward the horizon), but must move
    if not (math.isfinite(rho) and (slope < 0 if edge is None else abs(slope) > 1e-9)):
        return None
    sigma_size, sigma_u = box_noise(r.box, settings)
    if {"left", "right"} & set(cut):  # the centre from one edge in view, not the mean of two
        sigma_u *= math.sqrt(2)
    how = where if edge is None else f"{where}, from its {('top', 'bottom')[edge]} edge"
    return dict(offset=rho - r.range_face, offset_method=f"projective ({how})", range=rho,
                sigma_range=sigma_size / abs(slope), bearing=b,
                sigma_bearing=sigma_u * math.cos(b) ** 2 / camera.fx,
                u_px=camera.cx - camera.fx * math.tan(b))


def _pinhole_centre(
    r: RangedBox, lm: Landmark, method: str, u: np.ndarray | None, where: str
) -> dict[str, Any]:
    if method == "none":
        q, how = 0.0, "none"
    elif method == "geometric" and u is not None:
        q, how = face_offset(lm, u), f"geometric ({where})"
    else:
        q = lm.reference_offset()
        how = "reference" if method == "reference" else "reference (no viewing direction known)"
    return dict(offset=q, offset_method=how, range=r.range_face + q)


def _fitted_cut(r: RangedBox) -> tuple[str, ...]:
    """The borders the projective model clips a box at: its cuts, and the bottom of a hidden box."""
    return r.cut + (("bottom",) if r.hidden_by else ())


def _projective_fits(
    batch: ProjectiveBatch, ok: list[RangedBox], lms: list[Landmark],
    dirs: list[tuple[np.ndarray | None, str]], settings: RangingSettings,
    warm: dict[int, tuple[float, float]], verify: bool,
) -> dict[int, tuple[float, float, float]]:
    """``{i: (rho, b, slope)}`` for the boxes the projective model fits, all solved together, in ``todo``
    order (``batch``'s rows). Newton's method starts from ``warm`` (the last pass's fits), else a whole
    box's pinhole range; ``verify``: as :meth:`ProjectiveBatch.fit`'s."""
    todo = [i for i, (u, _) in enumerate(dirs) if u is not None and hidden_cut_gate(ok[i]) is None]
    if settings.offset != "projective" or not todo:
        return {}
    guess = [(ok[i].range_face + lms[i].reference_offset(), ok[i].bearing)
             if not ok[i].cut and not ok[i].hidden_by else (math.nan, math.nan) for i in todo]
    start = np.array([warm.get(ok[i].index, g) for i, g in zip(todo, guess)]).T
    batch.fit([lms[i] for i in todo], [ok[i].box for i in todo], [ok[i].bearing for i in todo],
              np.array([dirs[i][0] for i in todo]), [_fitted_cut(ok[i]) for i in todo],
              start=(start[0], start[1]), verify=verify)
    return {i: (float(batch.range_[k]), float(batch.bearing_[k]), float(batch.slope_[k]))
            for k, i in enumerate(todo)}


def _centre_range(
    r: RangedBox, lm: Landmark, camera: Camera, method: str, u: np.ndarray | None, where: str,
    settings: RangingSettings, fitted: tuple[float, float, float] | None,
) -> dict[str, Any]:
    """The centre offset of one ungated box (see the module docstring for the methods): the fields it
    changes, ``gate`` among them where it gates the box."""
    gate = hidden_cut_gate(r)
    if gate is not None:
        return {"gate": gate}
    if fitted is not None:
        done = _projective_centre(r, camera, where, settings, _fitted_cut(r), *fitted)
        if done is not None:
            return done
        method = "geometric"  # the next best, where the pinhole model may range the box at all
    why = "the projective fit found no range" if u is not None else "no viewing direction is known"
    gate = unfitted_gate(r, why)
    if gate is not None:
        return {"gate": gate}
    return _pinhole_centre(r, lm, method, u, where)


def _add_offsets(
    ranged: list[RangedBox], site: Site, camera: Camera, settings: RangingSettings,
    pose_hint: Pose | Sequence[float] | None,
) -> list[RangedBox]:
    ok = [r for r in ranged if r.ok]
    lms = [site.landmark(r.class_name) for r in ok]
    limit = 2 * floor_diameter(site)
    ranges = np.array([r.range_face + lm.reference_offset() for r, lm in zip(ok, lms)])
    seen = list(range(len(ok)))
    # A cut box's first range and bearing are its visible part's: leave them out of the first viewpoint
    # when the whole boxes suffice.
    whole = [i for i, r in enumerate(ok) if not r.cut and not r.hidden_by]
    if len({ok[i].class_name for i in whole}) >= 2:
        seen, ranges = whole, ranges[whole]
    bearings = np.array([ok[i].bearing for i in seen])
    # The projective model refines its own viewpoint: better ranges (and centre bearings) give a better
    # provisional pose, which gives better viewing directions; iterate until it moves less than VIEW_TOL,
    # then keep the fits of the last view. Each pass's fits start Newton's method from the last pass's
    # (the view moves little); only the fits kept are checked to be the scalar fit's, and the boxes are
    # made from them.
    passes = MAX_VIEW_PASSES if settings.offset == "projective" and pose_hint is None else 1
    previous: np.ndarray | None = None
    warm: dict[int, tuple[float, float]] = {}
    batch = ProjectiveBatch(camera, dimension=settings.dimension, max_range=limit)
    fits: dict[int, tuple[float, float, float]] = {}
    dirs: list[tuple[np.ndarray | None, str]] = []
    for k in range(passes):
        view, source = (_viewpoint([ok[i].class_name for i in seen], bearings, site, ranges, pose_hint)
                        if settings.offset != "none" else (None, ""))
        if previous is not None and view is not None and np.hypot(*(view - previous)) < VIEW_TOL:
            break
        dirs = [_toward_camera(lm, view, source) for lm in lms]
        fits = _projective_fits(batch, ok, lms, dirs, settings, warm, verify=False)
        if view is None or k == passes - 1:
            break
        warm = {ok[i].index: f[:2] for i, f in fits.items() if math.isfinite(f[0])}
        changes = [_centre_range(r, lm, camera, settings.offset, u, where, settings, fits.get(i))
                   for i, (r, lm, (u, where)) in enumerate(zip(ok, lms, dirs))]
        seen = [i for i, c in enumerate(changes) if "gate" not in c]
        ranges = np.array([changes[i]["range"] for i in seen])
        bearings = np.array([changes[i].get("bearing", ok[i].bearing) for i in seen])
        previous = view
    if fits:
        batch.check()
        fits = {i: (float(batch.range_[k]), float(batch.bearing_[k]), float(batch.slope_[k]))
                for k, i in enumerate(fits)}
    changes = [_centre_range(r, lm, camera, settings.offset, u, where, settings, fits.get(i))
               for i, (r, lm, (u, where)) in enumerate(zip(ok, lms, dirs))]
    done = {r.index: replace(r, **c) for r, c in zip(ok, changes)}
    return [done.get(r.index, r) for r in ranged]


# --- the boxes of one image --------------------------------------------------------------------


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
    """Range every detection (a :class:`~workbench.core.detection.Detections`, or any :class:`DetectedBox`
    rows: objects with ``class_name``, ``box`` and ``score``), gated ones included.

    ``image_size`` (width, height) defaults to the camera's; ``source`` names the input in errors.
    """
    # a box's class names its landmark here; sites with look-alike instances go through association
    site.require_unique_classes("ranging a box as the landmark of its class")
    settings = settings or RangingSettings()
    size = image_size or camera.image_size
    if tuple(size) != camera.image_size:
        raise InputError(
            f"image size {size[0]}x{size[1]} does not match camera {camera.name!r} "
            f"({camera.width}x{camera.height}); its intrinsics would be wrong",
            file=source, field="width/height", show_value=False,
        )
    ranged: list[RangedBox] = []
    for i, det in enumerate(detections):
        if det.class_name not in site.classes:
            if settings.unknown_classes == "error":
                raise InputError(
                    f"class {det.class_name!r} is not a landmark of site {site.name!r}."
                    f"{suggest(det.class_name, site.classes)} Site classes: {', '.join(site.classes)}",
                    file=source, field=f"detections[{i}].class_name", show_value=False,
                )
            ranged.append(RangedBox(i, det.class_name, float(getattr(det, "score", 1.0)), det.box,
                                    math.nan, gate=unknown_class(det.class_name, site)))
            continue
        ranged.append(_gated(i, det, settings, tuple(size)))
    todo = [k for k, r in enumerate(ranged) if r.ok]
    lms = [site.landmark(ranged[k].class_name) for k in todo]
    faces = _range_faces([ranged[k] for k in todo], camera, lms, settings)
    for k, r in zip(todo, faces):
        ranged[k] = r
    if settings.fits_hidden_boxes:
        ranged = find_hidden(ranged)
    return gate_ranges(_add_offsets(ranged, site, camera, settings, pose_hint), site, settings)


def to_observation(r: RangedBox, site: Site, camera: Camera) -> Observation:
    """The solvers' view of a ranged box: the range to the centre, and a pixel model consistent with it.

    ``focal_px`` is the *effective* focal length ``D h / H``, so that ``f H / h`` is the range to the
    centre (it folds in the calibration, the off-axis factor and the centre offset), and ``sigma_h`` is
    scaled so that the pixel model's implied range error ``sigma_h D / h`` equals ``sigma_range``.
    ``u_px``/``fx`` follow the solvers' bearing model ``u = cx - fx tan(bearing)``.
    """
    site.require_unique_classes("an observation named by its class")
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
