"""The rasteriser and the ground truth of one view.

How a view is drawn
-------------------
1. Every face that is not back-facing is clipped to the near plane, projected onto the undistorted
   canvas (:mod:`.geometry`) and drawn with ``cv2.warpPerspective`` from the mip level that suits
   its distance, inside its polygon's mask, where its per-pixel depth beats the depth buffer
   (inverse depth is affine in pixel coordinates for a plane, so the buffer is exact, not a
   painter's guess). The same pass writes the face's ID into an ID buffer.
2. The canvas and the ID buffer are remapped to the camera's distorted image with maps computed
   once per camera (bilinear for colour, nearest for IDs).
3. Each landmark's tight box and visible pixel count come from the distorted ID buffer; its amodal
   silhouette is the convex hull of its near-clipped corners, distorted point by point with the
   camera's own model (:meth:`Camera.project`), so both boxes share one geometry.
4. The profile's photometric effects (:mod:`.effects`) turn the clean render into the final image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from workbench.core.annotations import ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose

from .effects import apply_effects
from .geometry import NEAR, clip_near, clip_rect, convex_hull, convex_mask, densify, polygon_area, wrap_angle
from .poses import sample_people
from .scene import DISTRACTOR_ID, Face, Person, Scene, frustum_normals, person_face

_BACKGROUND = (128, 128, 128)


#: A landmark cut by the image border is annotated (truncated) when its visible part is at least this
#: many pixels on its short side and at least ``min_visible`` of its in-image part is unhidden.
TRUNCATED_MIN_PX = 24.0


@dataclass(frozen=True)
class LandmarkTruth:
    """The ground truth of one landmark in one view. Lengths in metres, angles in radians, boxes in pixels.

    ``box`` is the tight box of the visible pixels (None when none is visible); ``amodal_box`` the
    box of the whole projected landmark, as if nothing hid it and the sensor had no border.
    ``visible_fraction`` = visible pixels / amodal silhouette area (occlusion and the image border
    both lower it); ``occlusion`` is the share of the in-image silhouette hidden by nearer things
    (people, other objects, a building's walls: a landmark behind a wall has no visible pixels).
    ``id`` is the landmark's instance id (``class_name`` is what a detector predicts).
    ``range_center``: camera centre to the landmark's 3D centre; ``range_face``: to the nearest
    point of its box (the perpendicular distance to the face it is seen squarely from); the ``_2d``
    variants are the same on the floor plane. ``bearing``: of the landmark's centre, relative to
    the heading, positive to the left.
    """

    class_name: str
    index: int
    box: Box | None
    amodal_box: Box
    visible_px: int
    amodal_area: float
    visible_fraction: float
    occlusion: float
    truncated: bool
    range_center: float
    range_center_2d: float
    range_face: float
    range_face_2d: float
    bearing: float
    real_height: float
    real_width: float
    annotated: bool
    id: str = ""  # the landmark's instance id (a distractor: that of the landmark it imitates)

    @property
    def occluded(self) -> bool:
        return self.occlusion > 0.05

    def attributes(self) -> dict[str, Any]:
        """JSON-ready ground truth for :attr:`ObjectAnnotation.attributes`."""
        a = self.amodal_box
        return {
            "amodal_box": [round(v, 4) for v in (a.x1, a.y1, a.x2, a.y2)],
            "visible_fraction": round(self.visible_fraction, 5),
            "occlusion": round(self.occlusion, 5),
            "range_center": round(self.range_center, 6),
            "range_center_2d": round(self.range_center_2d, 6),
            "range_face": round(self.range_face, 6),
            "range_face_2d": round(self.range_face_2d, 6),
            "bearing": round(self.bearing, 6),
            "real_height": round(self.real_height, 6),
            "real_width": round(self.real_width, 6),
        }

    def to_object(self, extra: dict[str, Any] | None = None) -> ObjectAnnotation:
        if self.box is None:
            raise ValueError(f"landmark {self.class_name!r} has no visible pixels to annotate.")
        return ObjectAnnotation(
            self.class_name,
            self.box,
            truncated=self.truncated,
            occluded=self.occluded,
            attributes={**self.attributes(), **(extra or {})},
        )


@dataclass(frozen=True, eq=False)
class View:
    """One rendered view: the final RGB image, the ID buffer, the truth of every landmark in view.

    ``distractors`` holds a truth per look-alike distractor with visible pixels (``index`` counts
    the scene's distractors, ``annotated`` is always False: they are hard negatives).
    """

    image: np.ndarray  # (H, W, 3) uint8 RGB
    ids: np.ndarray  # (H, W) uint16, see scene.py for the ID ranges
    truths: tuple[LandmarkTruth, ...]
    pose: Pose
    camera_height: float
    people: tuple[Person, ...] = ()
    effects: dict[str, Any] = field(default_factory=dict)
    distractors: tuple[LandmarkTruth, ...] = ()  # look-alikes with visible pixels, never annotated

    @property
    def annotated(self) -> list[LandmarkTruth]:
        return [t for t in self.truths if t.annotated]


class _Frame:
    def __init__(self, size: tuple[int, int]) -> None:
        w, h = size
        self.color = np.empty((h, w, 3), np.uint8)
        self.color[:] = _BACKGROUND
        self.ids = np.zeros((h, w), np.uint16)
        self.invz = np.zeros((h, w), np.float32)  # 0 = infinitely far


def _mip(face: Face, z_ref: float, f: float) -> np.ndarray:
    texel = np.linalg.norm(face.u) / face.pyramid[0].shape[1]
    ratio = z_ref / max(f * texel, 1e-12)  # texels per pixel at level 0
    level = int(np.clip(math.floor(math.log2(ratio)), 0, len(face.pyramid) - 1)) if ratio > 1 else 0
    return face.pyramid[level]


def _footprint(
    face: Face, R: np.ndarray, C: np.ndarray, K: np.ndarray, shape: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray, int, int, int, int] | None:
    """The face clipped at the near plane (camera frame), its image polygon and pixel rectangle
    ``(pc, uv, x0, y0, x1, y1)``; None when back-facing or out of view."""
    if face.cull and float(face.normal @ (C - face.origin)) <= 1e-9:
        return None  # back-facing
    pc = (face.polygon - C) @ R.T
    if (pc[:, 2] < NEAR).all():
        return None
    pc = clip_near(pc)
    if len(pc) < 3:
        return None
    uv = pc @ K.T
    uv = uv[:, :2] / uv[:, 2:3]
    H, W = shape[:2]
    x0, y0 = max(math.floor(uv[:, 0].min()), 0), max(math.floor(uv[:, 1].min()), 0)
    x1, y1 = min(math.ceil(uv[:, 0].max()) + 1, W), min(math.ceil(uv[:, 1].max()) + 1, H)
    if x1 <= x0 or y1 <= y0:
        return None
    return pc, uv, x0, y0, x1, y1


def _polygon_mask(face: Face, uv: np.ndarray, x0: int, y0: int, w: int, h: int) -> np.ndarray:
    """The pixels of the face's polygon in its rectangle, ``(h, w) uint8``."""
    if face.exact:
        return convex_mask(uv, x0, y0, w, h)
    mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(mask, [np.round((uv - (x0, y0)) * 16).astype(np.int32)], 1, cv2.LINE_8, shift=4)
    return mask


def _inverse_depth(
    face: Face, R: np.ndarray, C: np.ndarray, K: np.ndarray, x0: int, y0: int, x1: int, y1: int
) -> np.ndarray | None:
    """Inverse depth of the face's plane n.X = d (camera frame) at each pixel centre of the rectangle
    (affine in u, v); None when the plane passes through the camera centre (seen edge-on)."""
    n = R @ face.normal
    d = float(n @ (R @ (face.origin - C)))
    if abs(d) < 1e-12:
        return None
    ax, by = n[0] / (K[0, 0] * d), n[1] / (K[1, 1] * d)
    c0 = (n[2] - n[0] * K[0, 2] / K[0, 0] - n[1] * K[1, 2] / K[1, 1]) / d
    u = np.arange(x0, x1, dtype=np.float32)
    v = np.arange(y0, y1, dtype=np.float32)
    return (np.float32(ax) * u)[None, :] + (np.float32(by) * v + np.float32(c0))[:, None]


def _nearer(mask: np.ndarray, invz: np.ndarray, zb: np.ndarray) -> np.ndarray:
    """``mask`` where the face is nearer than the depth buffer view ``zb``, which takes its depth there."""
    mask = cv2.bitwise_and(mask, cv2.compare(invz, zb, cv2.CMP_GT))
    # cv2.copyTo writes through the ROI views in place (and is far faster than np.copyto with where=)
    cv2.copyTo(invz, mask, zb)
    return mask


def draw_ids(
    ids: np.ndarray, invz: np.ndarray, face: Face, R: np.ndarray, C: np.ndarray, K: np.ndarray
) -> None:
    """Write ``face.obj_id`` into ``ids`` where the face is nearer than ``invz`` holds: what the
    renderer's drawing does without the texture (the same pixels win), for labels from a map."""
    fp = _footprint(face, R, C, K, ids.shape)
    if fp is None:
        return
    _, uv, x0, y0, x1, y1 = fp
    z = _inverse_depth(face, R, C, K, x0, y0, x1, y1)
    if z is None:
        return
    mask = _nearer(_polygon_mask(face, uv, x0, y0, x1 - x0, y1 - y0), z, invz[y0:y1, x0:x1])
    cv2.copyTo(np.full((y1 - y0, x1 - x0), face.obj_id, np.uint16), mask, ids[y0:y1, x0:x1])


def _draw(frame: _Frame, face: Face, R: np.ndarray, C: np.ndarray, K: np.ndarray) -> None:
    fp = _footprint(face, R, C, K, frame.ids.shape)
    if fp is None:
        return
    pc, uv, x0, y0, x1, y1 = fp
    w, h = x1 - x0, y1 - y0
    z = pc[:, 2]
    tex = _mip(face, math.sqrt(max(z.min(), NEAR) * z.max()), K[1, 1])
    th, tw = tex.shape[:2]
    a, b = face.u / tw, face.v / th
    Hm = K @ R @ np.column_stack([a, b, face.origin - C + 0.5 * (a + b)])
    Hm = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]]) @ Hm
    warped = cv2.warpPerspective(tex, Hm, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if face.lut is not None:  # the face's light (a lookup table is the cheapest per-channel multiply)
        warped = cv2.LUT(warped, face.lut)
    mask = _polygon_mask(face, uv, x0, y0, w, h)
    if warped.shape[2] == 4:
        mask = cv2.bitwise_and(mask, (warped[..., 3] >= 128).view(np.uint8))
        warped = cv2.cvtColor(warped, cv2.COLOR_RGBA2RGB)
    invz = _inverse_depth(face, R, C, K, x0, y0, x1, y1)
    if invz is None:
        return
    mask = _nearer(mask, invz, frame.invz[y0:y1, x0:x1])
    cv2.copyTo(np.full((h, w), face.obj_id, np.uint16), mask, frame.ids[y0:y1, x0:x1])
    cv2.copyTo(warped, mask, frame.color[y0:y1, x0:x1])


def _silhouette(
    scene: Scene, box: Any, faces: tuple[Face, ...], R: np.ndarray, C: np.ndarray, camera: Camera
) -> np.ndarray | None:
    """The box's projected outline in continuous image pixels (distorted), or None when behind."""
    corners = box.corners()
    pc = (corners - C) @ R.T
    if (pc[:, 2] < NEAR).all():
        return None
    if (pc[:, 2] < NEAR).any():
        pc = np.vstack([clip_near((f.polygon - C) @ R.T) for f in faces])
    hull = convex_hull(pc[:, :2] / pc[:, 2:3])
    L = scene.lens.clip_extent
    hull = clip_rect(hull, -L, -L, L, L)
    if len(hull) < 3:
        return None
    if camera.has_distortion:
        hull = densify(hull, 2.0 / max(camera.fx, camera.fy))
    return camera.project(np.column_stack([hull, np.ones(len(hull))]))


def _ranges(lm: Any, pose: Pose, height: float) -> tuple[float, float, float, float, float]:
    C = np.array([pose.x, pose.y, height])
    rc = float(np.linalg.norm(lm.center - C))
    rc2 = float(np.hypot(lm.x - pose.x, lm.y - pose.y))
    c, s = math.cos(lm.yaw), math.sin(lm.yaw)
    dx, dy = pose.x - lm.x, pose.y - lm.y
    lx, ly = dx * c + dy * s, -dx * s + dy * c  # camera in the landmark's frame
    ex = max(abs(lx) - lm.width / 2, 0.0)
    ey = max(abs(ly) - lm.depth / 2, 0.0)
    ez = max(lm.z - height, height - lm.z - lm.height, 0.0)
    bearing = wrap_angle(math.atan2(lm.y - pose.y, lm.x - pose.x) - pose.theta)
    return rc, rc2, float(math.sqrt(ex * ex + ey * ey + ez * ez)), float(math.hypot(ex, ey)), bearing


@dataclass(frozen=True, eq=False)
class _TruthView:
    """What every box's truth of one view shares: the id buffer, the pose, the camera, ``R`` and ``C``."""

    ids: np.ndarray
    pose: Pose
    camera: Camera
    R: np.ndarray
    C: np.ndarray


def _truth(
    scene: Scene,
    box_3d: Any,
    faces: tuple[Face, ...],
    obj_id: int,
    index: int,
    view: _TruthView,
    annotate: bool,
) -> LandmarkTruth | None:
    """The truth of one box (landmark or distractor) in view, None when its outline misses the image."""
    ids, pose, camera, R, C = view.ids, view.pose, view.camera, view.R, view.C
    W, H = camera.width, camera.height
    sil = _silhouette(scene, box_3d, faces, R, C, camera)
    if sil is None:
        return None
    in_area = polygon_area(clip_rect(sil, 0, 0, W, H))
    if in_area <= 0:
        return None
    area = polygon_area(sil)
    amodal = Box(*(float(v) for v in (*sil.min(0), *sil.max(0))))
    x0, y0 = max(math.floor(amodal.x1) - 2, 0), max(math.floor(amodal.y1) - 2, 0)
    x1, y1 = min(math.ceil(amodal.x2) + 2, W), min(math.ceil(amodal.y2) + 2, H)
    m = ids[y0:y1, x0:x1] == obj_id
    count = int(np.count_nonzero(m))
    box = None
    if count:
        rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
        box = Box(
            float(x0 + cols[0]), float(y0 + rows[0]), float(x0 + cols[-1] + 1), float(y0 + rows[-1] + 1)
        )
    frac = min(1.0, count / area) if area > 0 else 0.0
    occl = float(np.clip(1 - count / in_area, 0.0, 1.0))
    trunc = amodal.x1 < -1e-6 or amodal.y1 < -1e-6 or amodal.x2 > W + 1e-6 or amodal.y2 > H + 1e-6
    rc, rc2, rf, rf2, bearing = _ranges(box_3d, pose, float(C[2]))
    ok = (
        annotate
        and box is not None
        and min(box.width, box.height) >= scene.min_size
        and (
            frac >= scene.min_visible
            # a big landmark cut by the border is still labelled (flagged truncated), as KITTI and VOC
            # do: left unlabelled, every detection of it would count as a false positive
            or (trunc and 1 - occl >= scene.min_visible and min(box.width, box.height) >= TRUNCATED_MIN_PX)
        )
    )
    return LandmarkTruth(
        box_3d.class_name,
        index,
        box,
        amodal,
        count,
        area,
        frac,
        occl,
        trunc,
        rc,
        rc2,
        rf,
        rf2,
        bearing,
        box_3d.height,
        box_3d.width,
        ok,
        box_3d.id,
    )


def _may_be_seen(scene: Scene, R: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Per landmark, then per distractor: False where it cannot show (behind or beside the view).

    That is where a box lies wholly behind the camera or beyond a side of the canvas's frustum
    (moved out by two pixels: the image reaches half a pixel past the canvas). The canvas covers
    the whole image, so such a box has no outline in it (:func:`_truth` would return None); the
    test only saves the silhouette's cost for the many boxes of a building.
    """
    pc = (scene.box_corners - C) @ R.T  # (B, 8, 3)
    behind = (pc[..., 2] < NEAR).all(axis=1)
    outside = ((pc @ frustum_normals(scene.lens, 2.0).T) < 0).all(axis=1).any(axis=1)
    return ~(behind | outside)


def landmark_truths(
    scene: Scene, ids: np.ndarray, pose: Pose, camera: Camera, R: np.ndarray, C: np.ndarray
) -> tuple[tuple[LandmarkTruth, ...], tuple[LandmarkTruth, ...]]:
    """The landmarks' truths (outline in the image) and the distractors' (some pixels visible)."""
    seen = _may_be_seen(scene, R, C)
    view = _TruthView(ids, pose, camera, R, C)
    n = len(scene.site.landmarks)
    lms = []
    for i, lm in enumerate(scene.site.landmarks):
        if not seen[i]:
            continue
        t = _truth(scene, lm, scene.landmark_faces[i + 1], i + 1, i, view, True)
        if t is not None:
            lms.append(t)
    dis = []
    for j, d in enumerate(scene.distractors):
        if not seen[n + j]:
            continue
        t = _truth(scene, d.box, scene.distractor_faces[j], DISTRACTOR_ID + j, j, view, False)
        if t is not None and t.visible_px > 0:
            dis.append(t)
    return tuple(lms), tuple(dis)


def _check_camera(scene: Scene, camera: Camera) -> None:
    a, b = scene.camera, camera
    same = (a.width, a.height, a.fx, a.fy, a.cx, a.cy, a.distortion) == (
        b.width,
        b.height,
        b.fx,
        b.fy,
        b.cx,
        b.cy,
        b.distortion,
    )
    if not same:
        raise ValueError(
            "camera must share the scene camera's intrinsics and distortion "
            "(only mount_height and pitch may differ); build a scene for the other camera."
        )


def render(
    scene: Scene,
    pose: Pose,
    rng: np.random.Generator,
    *,
    people: list[Person] | tuple[Person, ...] | None = None,
    camera: Camera | None = None,
    effects: bool = True,
) -> View:
    """Render ``pose`` with every detail (see :class:`View`).

    ``people``: None samples the profile's people from ``rng``; a list (possibly empty) uses exactly
    those. ``camera`` overrides the scene camera's mount height and pitch (calibration captures).
    ``effects=False`` skips the photometric effects (the clean render).
    """
    camera = scene.camera if camera is None else camera
    if camera is not scene.camera:
        _check_camera(scene, camera)
    R, C = camera.world_to_camera(pose)
    if people is None:
        people = sample_people(scene, pose, rng, camera_height=float(C[2]))
    people = tuple(people)
    frame = _Frame(scene.lens.size)
    K = scene.lens.K
    extra = [person_face(p, C[:2], scene, k) for k, p in enumerate(people)]
    for face in (*extra, *scene.visible_faces(R, C)):
        _draw(frame, face, R, C, K)
    color, ids = frame.color, frame.ids
    if scene.lens.distorted:
        color = cv2.remap(color, *scene.lens.map_linear, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        ids = cv2.remap(ids, *scene.lens.map_nearest, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    truths, distractors = landmark_truths(scene, ids, pose, camera, R, C)
    params: dict[str, Any] = {}
    if effects:
        color, params = apply_effects(color, rng, scene.camera_profile)
    return View(color, ids, truths, pose, float(C[2]), people, params, distractors)


def render_view(
    scene: Scene, pose: Pose, rng: np.random.Generator, *, people: list[Person] | None = None
) -> tuple[np.ndarray, list[LandmarkTruth]]:
    """The final RGB image of ``pose`` and the truths of the landmarks that are annotated in it."""
    view = render(scene, pose, rng, people=people)
    return view.image, view.annotated
