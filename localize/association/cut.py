"""Boxes cut by the left or right image border, made usable for the association search.

The ranging gates a box that touches the image border unless the projective model fits it, and the
search ranges boxes to their nearest face without that model. A box cut at one side only still holds
the landmark's height and the edge in view; :func:`side_cut` gives it back a pinhole range from its
height and a loose bearing, the landmark's centre as its expected width places it beyond the edge in
view, so that it seeds and gates hypotheses. The search then compares its edge in view, not its centre,
with the instance's projection (:func:`~.hypotheses.columns`). A box cut above or below, or at both
sides, stays gated: its height is not the landmark's.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from workbench.core.camera import Camera
from workbench.core.site import Site

from ..ranging.gates import border_cuts
from ..ranging.types import RangedBox, RangingSettings, box_noise


def side_cut(
    r: RangedBox, camera: Camera, site: Site, settings: RangingSettings,
    image_size: tuple[int, int] | None = None,
) -> RangedBox:
    """``r`` itself, or, where it was gated only for touching the left or the right border, ``r`` ranged
    as a cut box (``cut`` names that border); ``site`` holds one landmark per class, named after it (the
    associator's template site)."""
    if r.ok or not (r.gate or "").startswith("truncated"):
        return r
    width, height = image_size or camera.image_size
    cut, _ = border_cuts(r.box, width, height, settings.border_margin)
    if set(cut) not in ({"left"}, {"right"}) or r.class_name not in site.classes:
        return r
    box = r.box
    if min(box.width, box.height) < settings.min_box_px:
        return r
    lm = site.instances(r.class_name)[0]
    f = camera.focal_for(lm.class_name, "y") if settings.use_calibration else camera.fy
    fH = f * lm.height
    depth = fH / box.height  # along the optical axis
    sigma_h, sigma_u = box_noise(box, settings)
    expected = camera.fx * max(lm.width, lm.depth) / depth  # the whole box's width (px), face on
    visible = (box.x1 + box.x2) / 2
    if cut == ("left",):  # the centre lies at or left of the visible part's
        u = min(box.x2 - expected / 2, visible)
    else:
        u = max(box.x1 + expected / 2, visible)
    bearing = float(camera.bearing(np.array([[u, (box.y1 + box.y2) / 2]]))[0])
    d = depth / max(math.cos(bearing), 0.1)  # the range off the axis (the ranging's off-axis factor)
    spread = math.hypot(sigma_u, expected / 2)
    return replace(
        r,
        real_size=lm.height,
        focal_px=f,
        off_axis=1.0,
        range_face=d,
        offset=0.0,
        offset_method="none",
        range=d,
        sigma_range=d * d * sigma_h / fH,
        bearing=bearing,
        sigma_bearing=spread * math.cos(bearing) ** 2 / camera.fx,
        u_px=camera.cx - camera.fx * math.tan(bearing),
        cut=cut,
        gate=None,
    )
