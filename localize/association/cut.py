"""Boxes cut by the image border, made usable for the association search.

The ranging gates a box that touches the image border unless the projective model fits it, and the
search ranges boxes to their nearest face without that model. A box cut at one or two borders still
holds edges of the landmark's part in view. :func:`cut_row` gives it a loose range and bearing to seed
and gate hypotheses: from its height where it is cut at a side only, else from its edge in view above or
below (the landmark's top or bottom at its known height), and a bearing of the landmark's centre as its
expected width places it beyond the edge in view. The search then compares it with the instance's part
in view (:func:`compare`; :func:`~.projection.visible_boxes`): its height, its edge in view (cut at a
side) or its centre, and how far that part stops short of the borders the box is cut at. A box cut at
both sides, or above and below, stays gated.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from workbench.core.boxes import box_iou
from workbench.core.camera import Camera, Pose
from workbench.core.detection import DetectedBox
from workbench.core.site import Site

from ..ranging.gates import border_cuts
from ..ranging.projective import project_box
from ..ranging.types import RangedBox, RangingSettings, box_noise
from .projection import project_planes, visible_boxes, visible_centre

SIDES = ("left", "top", "right", "bottom")
CUT_MATCH_IOU = 0.5  # a cut box and an instance's projection cut to the image: the least IoU to name it
CUT_RANGE = 0.15  # relative: the range noise a box cut at a side is given (its centre is out of view)


def searchable(cut: tuple[str, ...]) -> bool:
    """A cut the search can fit: some border, and not both sides nor both top and bottom (the ranging's
    own :func:`~..ranging.gates.fittable` is the projective model's rule)."""
    c = set(cut)
    return bool(c) and not {"left", "right"} <= c and not {"top", "bottom"} <= c


def cut_row(
    r: RangedBox, camera: Camera, site: Site, settings: RangingSettings,
    image_size: tuple[int, int] | None = None,
) -> RangedBox:
    """``r`` itself, or, where it was gated only for touching the image border in a way
    :func:`searchable` takes, ``r`` with a loose range and bearing (``cut`` names the borders);
    ``site`` holds one landmark per class, named after it (the associator's template site)."""
    if r.ok or not (r.gate or "").startswith("truncated") or r.class_name not in site.classes:
        return r
    width, height = image_size or camera.image_size
    cut, _ = border_cuts(r.box, width, height, settings.border_margin)
    box = r.box
    if not searchable(cut) or min(box.width, box.height) < settings.min_box_px:
        return r
    lm = site.instances(r.class_name)[0]
    _, sigma_u = box_noise(box, settings)
    seed = _seed(box, cut, lm, camera, settings)
    if seed is None:
        return r
    d, sigma_d, u, spread = seed
    bearing = float(camera.bearing(np.array([[u, (box.y1 + box.y2) / 2]]))[0])
    return replace(
        r, real_size=lm.height, focal_px=camera.fy, off_axis=1.0, range_face=d, offset=0.0,
        offset_method="none", range=d, sigma_range=sigma_d, bearing=bearing,
        sigma_bearing=math.hypot(sigma_u, spread) * math.cos(bearing) ** 2 / camera.fx,
        u_px=camera.cx - camera.fx * math.tan(bearing), cut=tuple(cut), gate=None,
    )


def _seed(box, cut, lm, camera: Camera, settings: RangingSettings) -> tuple[float, ...] | None:
    """``(range, its sigma, centre column, its sigma)`` of a cut box, or None where its edge in view
    gives no range (a ray that never reaches the landmark's top or bottom)."""
    sigma_h, _ = box_noise(box, settings)
    if not {"top", "bottom"} & set(cut):  # the height is the landmark's
        f = camera.focal_for(lm.class_name, "y") if settings.use_calibration else camera.fy
        depth = f * lm.height / box.height
        # loose: the gates take the range to the centre, which lies beyond the part in view
        d = depth
        sigma_d = math.hypot(depth * sigma_h / box.height, CUT_RANGE * depth)
    else:  # the edge in view is the top (cut below) or the bottom (cut above), at a known height
        below = "bottom" in cut
        v, z = (box.y1, lm.z + lm.height) if below else (box.y2, lm.z)
        R, _ = camera.world_to_camera(Pose(0.0, 0.0, 0.0))
        ray = camera.pixel_rays(np.array([[box.center[0], v]]))[0] @ R
        rise = z - camera.mount_height
        if ray[2] * rise <= 1e-9:
            return None
        d = rise / ray[2] * math.hypot(ray[0], ray[1])
        sigma_d = math.hypot(0.1 * d, math.hypot(lm.width, lm.depth) / 2)
    expected = camera.fx * max(lm.width, lm.depth) / max(d, 0.3)  # the whole box's width (px), face on
    visible = (box.x1 + box.x2) / 2
    if "left" in cut:  # the centre lies at or left of the visible part's
        return d, sigma_d, min(box.x2 - expected / 2, visible), expected / 2
    if "right" in cut:
        return d, sigma_d, max(box.x1 + expected / 2, visible), expected / 2
    return d, sigma_d, visible, box.width / 4


def compare(
    rows: Any, ri: np.ndarray, P: np.ndarray, TH: np.ndarray, camera: Camera
) -> tuple[np.ndarray, ...]:
    """Rows ``ri`` (:class:`~.hypotheses.Rows`) against their instances projected from ``P, TH``:
    ``(h_hat, u, u_hat, short)``, the predicted height, the measured and the predicted column, and how
    far (px, >= 0) a cut row's part in view stops short of the borders it is cut at.

    A whole box is compared by its height and its centre (:func:`visible_centre`); a cut box by the
    height of the instance's part in view, its edge in view where it is cut at a side (else its centre),
    and its shortfall."""
    h, u_hat, w_hat = project_planes(camera, rows.corners[:, :, ri], P, TH)
    u_hat = visible_centre(rows.u[ri], rows.w[ri], u_hat, w_hat)
    u = rows.u[ri].copy()
    short = np.zeros(len(ri))
    cut = np.flatnonzero(rows.cut[ri].any(1))
    if not len(cut):
        return h, u, u_hat, short
    r = ri[cut]
    vis = visible_boxes(camera, rows.corners[:, :, r], P[cut], TH[cut], rows.image_size)
    obs, flags = rows.box[r], rows.cut[r]
    left, right = flags[:, 0], flags[:, 2]
    h[cut] = vis[:, 3] - vis[:, 1]
    u[cut] = np.where(left, obs[:, 2], np.where(right, obs[:, 0], (obs[:, 0] + obs[:, 2]) / 2))
    u_hat[cut] = np.where(left, vis[:, 2], np.where(right, vis[:, 0], (vis[:, 0] + vis[:, 2]) / 2))
    W, H = rows.image_size
    m = rows.margin
    gaps = np.column_stack([vis[:, 0] - m, vis[:, 1] - m, W - m - vis[:, 2], H - m - vis[:, 3]])
    with np.errstate(invalid="ignore"):
        short[cut] = np.sqrt((np.where(flags, np.maximum(gaps, 0.0), 0.0) ** 2).sum(1))
    return h, u, u_hat, short


def name_cut_boxes(
    site: Site, camera: Camera, pose: Pose, dets: list[DetectedBox], cut: list[int], taken: set
) -> dict[int, str]:
    """The instances of the boxes ``dets[j]``, ``j`` in ``cut``, seen from a fitted ``pose``: each box is
    matched one-to-one, by IoU at least :data:`CUT_MATCH_IOU`, to the box an instance of its class not in
    ``taken`` (ids already named) and in the line of sight projects to, cut to the image as the box is."""
    named: dict[int, str] = {}
    for cls in dict.fromkeys(dets[j].class_name for j in cut):
        mine = [j for j in cut if dets[j].class_name == cls]
        lms = [lm for lm in site.instances(cls) if lm.id not in taken]
        if not lms:  # every instance of the class already holds a box: nothing left to name
            continue
        seen = site.line_of_sight(np.array([[pose.x, pose.y]]), np.array([lm.position for lm in lms]))[0]
        proj = [project_box(lm, camera, pose) if ok else None for lm, ok in zip(lms, seen)]
        keep = [k for k, b in enumerate(proj) if b is not None]
        if not keep:
            continue
        boxes = np.array([dets[j].box.to_array() for j in mine])
        iou = box_iou(boxes, np.array([proj[k].to_array() for k in keep]))
        for r, c in zip(*linear_sum_assignment(-iou)):
            if iou[r, c] >= CUT_MATCH_IOU:
                named[mine[r]] = lms[keep[c]].id
    return named
