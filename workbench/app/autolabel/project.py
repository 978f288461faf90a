"""Every landmark of the map projected into a frame from its pose, hidden as the renderer hides it.

The projection is the synthetic renderer's own ground truth (:mod:`workbench.datasets.synth.raster`)
of a scene that holds only what the site map knows: its landmarks and interior walls (no clutter, no
people, no look-alikes; the floor, ceiling and outer walls hide nothing inside the room). Its faces
are drawn into a depth-tested ID buffer exactly as the renderer draws them (same near clipping, same
masks, same per-pixel inverse depth, same remap through the camera's distortion), but without
textures, which the truth never reads; the renderer's truth code then gives each landmark's tight
box of unhidden pixels, its visible fraction and truncation, and whether it is annotated
(``min_visible``, ``min_size``). So walls and nearer landmarks hide a landmark exactly as they hide a
rendered one.

What the map cannot know (a person walking by, a box on the floor) hides nothing here: with a
detector, such a projection finds no support and is flagged (:mod:`.label`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from workbench.core.camera import Camera, Pose
from workbench.core.site import Site
from workbench.datasets.synth import texels
from workbench.datasets.synth.building import interior_wall_faces
from workbench.datasets.synth.faces import box_faces
from workbench.datasets.synth.geometry import make_lens
from workbench.datasets.synth.lighting import place_lights
from workbench.datasets.synth.look import get_look
from workbench.datasets.synth.profiles import get_profile

# the renderer's truth of one view from its ID buffer: reused, so that the labels follow its rules
from workbench.datasets.synth.raster import LandmarkTruth, draw_ids, landmark_truths
from workbench.datasets.synth.scene import Scene, check_floor_size

from .settings import AutolabelSettings

_TEXEL = np.full((2, 2, 3), 128, np.uint8)  # the faces' texture: never drawn, only their geometry counts


@dataclass(frozen=True)
class Projection:
    """One landmark instance as the map and the pose put it in a frame."""

    truth: LandmarkTruth  # the renderer's truth: ``box`` (visible pixels), ``id``, ``visible_fraction``
    pose_rank: float  # in (0, 1]: how well the box survives the pose's sigmas (1: no covariance)
    shift_px: float = math.nan  # pixels the pose's sigmas move the box by (NaN: no covariance)


def map_scene(site: Site, camera: Camera, settings: AutolabelSettings) -> Scene:
    """A scene of the site's landmarks (IDs ``1..N``) and interior walls, with placeholder textures."""
    check_floor_size(site)
    lights = place_lights(get_look("default"), site, 0)
    texture = {k: _TEXEL for k in texels.FACES}
    landmark_faces = {i + 1: box_faces(lm, texture, i + 1, lights, lm.class_name)
                      for i, lm in enumerate(site.landmarks)}
    walls = interior_wall_faces(site, _plain_wall, lights, list(site.landmarks))
    faces = tuple(f for fs in landmark_faces.values() for f in fs) + tuple(walls)
    return Scene(site, camera, get_profile("clean"), make_lens(camera), faces, (), (), 0,
                 float(settings.min_visible), float(settings.min_size), landmark_faces)


def _plain_wall(index: int, length: float, height: float, ppm: float, keep_out: object) -> np.ndarray:
    """A wall texture of the size the renderer's own has (its faces are cut from it by texel)."""
    return np.full((max(8, round(height * ppm)), max(8, round(length * ppm)), 3), 128, np.uint8)


class MapProjector:
    """Projects the site's landmarks from a pose (built once per site and camera)."""

    def __init__(self, site: Site, camera: Camera, settings: AutolabelSettings) -> None:
        self.site, self.camera = site, camera
        self.scene = map_scene(site, camera, settings)

    def ids(self, pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The distorted ID buffer seen from ``pose``, with the camera's ``R`` and ``C``."""
        scene = self.scene
        R, C = self.camera.world_to_camera(pose)
        w, h = scene.lens.size
        ids, invz = np.zeros((h, w), np.uint16), np.zeros((h, w), np.float32)
        for face in scene.visible_faces(R, C):
            draw_ids(ids, invz, face, R, C, scene.lens.K)
        if scene.lens.distorted:
            ids = cv2.remap(ids, *scene.lens.map_nearest, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
        return ids, R, C

    def project(self, pose: Pose, sigma: float = math.nan,
                heading_sigma: float = math.nan) -> list[Projection]:
        """The annotated landmarks seen from ``pose`` (metres, radians), each ranked under the pose's
        sigmas (site units and degrees; NaN: 1)."""
        ids, R, C = self.ids(pose)
        truths, _ = landmark_truths(self.scene, ids, pose, self.camera, R, C)
        out = []
        for t in truths:
            if t.annotated:
                d = self._shift(t, sigma, heading_sigma)
                out.append(Projection(t, self._pose_rank(t, d), d))
        return out

    def _shift(self, t: LandmarkTruth, sigma: float, heading_sigma: float) -> float:
        """``d``: the pixels the pose's sigmas move the box by. A position error ``s`` moves a landmark
        at range ``r`` by about ``fx * s / r`` pixels, a heading error ``a`` by ``fx * a``; ``d`` is their
        sum (NaN without sigmas)."""
        if not (math.isfinite(sigma) and math.isfinite(heading_sigma)):
            return math.nan
        fx = self.camera.fx
        return fx * sigma * self.site.scale / max(t.range_face_2d, 0.3) + fx * math.radians(heading_sigma)

    @staticmethod
    def _pose_rank(t: LandmarkTruth, d: float) -> float:
        """A rank of how well the box survives the pose's sigmas: ``w / (w + d)``, ``w`` the box's short
        side and ``d`` :meth:`_shift`'s. (A box shifted by ``d`` keeps an IoU of ``(w - d) / (w + d)``; the
        softer form stays above 0 where a filter's sigmas are wide but its pose is good, so that it still
        orders the boxes.)
        """
        if not math.isfinite(d) or t.box is None:
            return 1.0
        w = min(t.box.width, t.box.height)
        return float(w / (w + d)) if w > 0 else 0.0
