"""Every landmark of the map projected into a frame from its pose, hidden as the renderer hides it.

The projection is the synthetic renderer's own ground truth (:func:`workbench.datasets.synth.raster.render`)
of a scene that holds only what the site map knows: its room, walls and landmarks (no clutter, no
people, no look-alikes). A landmark's box is the tight box of its unhidden pixels in the depth-tested
ID buffer, so walls and nearer landmarks hide it exactly as they hide a rendered landmark, and the
camera's distortion bends it the same way; its visible fraction and truncation follow the renderer's
rule for which landmarks are annotated (``min_visible``, ``min_size``).

What the map cannot know (a person walking by, a box on the floor) hides nothing here: with a
detector, such a projection finds no support and is flagged (:mod:`.label`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from workbench.core.camera import Camera, Pose
from workbench.core.site import Site
from workbench.datasets.synth.raster import LandmarkTruth, render
from workbench.datasets.synth.scene import SceneSettings, build_scene

from .settings import AutolabelSettings


@dataclass(frozen=True)
class Projection:
    """One landmark instance as the map and the pose put it in a frame."""

    truth: LandmarkTruth  # the renderer's truth: ``box`` (visible pixels), ``id``, ``visible_fraction``
    pose_rank: float  # in (0, 1]: how well the box survives the pose's sigmas (1: no covariance)


class MapProjector:
    """Projects the site's landmarks from a pose (built once per site and camera: a fraction of a second)."""

    def __init__(self, site: Site, camera: Camera, settings: AutolabelSettings) -> None:
        self.site, self.camera = site, camera
        scene_settings = SceneSettings(clutter=0, distractors=0.0, min_visible=settings.min_visible,
                                       min_size=settings.min_size)
        self.scene = build_scene(site, camera, "clean", scene_settings)
        self._rng = np.random.default_rng(0)  # unused: no people are sampled and no effects drawn

    def project(self, pose: Pose, sigma: float = math.nan,
                heading_sigma: float = math.nan) -> list[Projection]:
        """The annotated landmarks seen from ``pose`` (metres, radians), with each one's expected IoU
        under the pose's sigmas (site units and degrees; NaN: 1)."""
        view = render(self.scene, pose, self._rng, people=[], effects=False)
        return [Projection(t, self._pose_rank(t, sigma, heading_sigma)) for t in view.annotated]

    def _pose_rank(self, t: LandmarkTruth, sigma: float, heading_sigma: float) -> float:
        """A rank of how well the box survives the pose's sigmas: ``w / (w + d)``.

        A position error ``s`` moves a landmark at range ``r`` by about ``fx * s / r`` pixels, a heading
        error ``a`` by ``fx * a``; ``d`` is their sum and ``w`` the box's short side. (A box shifted by
        ``d`` keeps an IoU of ``(w - d) / (w + d)``; the softer form stays above 0 where a filter's
        sigmas are wide but its pose is good, so that it still orders the boxes.)
        """
        if not (math.isfinite(sigma) and math.isfinite(heading_sigma)) or t.box is None:
            return 1.0
        fx = self.camera.fx
        d = fx * sigma * self.site.scale / max(t.range_face_2d, 0.3) + fx * math.radians(heading_sigma)
        w = min(t.box.width, t.box.height)
        return float(w / (w + d)) if w > 0 else 0.0
