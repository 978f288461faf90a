"""Where the camera stands and who walks by: random poses, paths, calibration captures and people.

Every function takes the generator it draws from; nothing touches a global RNG.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from workbench.core.camera import Camera, Pose

from .geometry import wrap_angle
from .route import building_route
from .scene import Person, Scene

MIN_BOX_PX = 14.0  # random poses keep the target landmark at least this tall in the image


def fov(camera: Camera) -> tuple[float, float]:
    """Horizontal and vertical field of view in radians (pinhole, distortion ignored)."""
    return 2 * math.atan(camera.width / 2 / camera.fx), 2 * math.atan(camera.height / 2 / camera.fy)


def _front_normal(yaw: float) -> np.ndarray:
    return np.array([math.sin(yaw), -math.cos(yaw)])  # the landmark's local -y axis on the floor


def _random_free(
    scene: Scene, rng: np.random.Generator, margin: float, height: float, n: int = 256
) -> np.ndarray:
    x0, y0, x1, y1 = scene.site.bounds
    for _ in range(20):
        pts = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
        ok = np.flatnonzero(scene.is_free(pts, margin, height=height))
        if ok.size:
            return pts[ok[0]]
    raise RuntimeError(
        f"site {scene.site.name!r} has no free floor {margin} m away from walls and landmarks."
    )


def random_pose(scene: Scene, rng: np.random.Generator, *, margin: float = 0.3) -> Pose:
    """A pose on the free floor, facing a landmark (or the centroid of two or three) with jitter.

    The range is log-uniform between where the target fills most of the image height and fits in
    the vertical field of view (camera height and pitch included; in one view of five only its
    centre must) and where it is :data:`MIN_BOX_PX` pixels tall; the viewpoint favours the
    landmark's front (always, for wall-mounted ones). In a building the camera stands in a room,
    sees the target's centre past the walls (:meth:`Site.line_of_sight`), and the group is made of
    landmarks the target sees; a corridor's signs are mostly seen obliquely, so later tries widen
    the angle around the front.
    """
    site, cam = scene.site, scene.camera
    hfov, _ = fov(cam)
    lms = site.landmarks
    building = bool(site.walls)
    t = int(rng.integers(len(lms)))
    group = [t]
    if len(lms) > 1 and rng.random() < 0.3:
        d = np.linalg.norm(site.positions() - lms[t].position, axis=1)
        if building:  # neighbours behind a wall would turn the camera towards the wall
            d = np.where(scene.landmark_sight[t], d, np.inf)
        group = [int(i) for i in np.argsort(d)[: int(rng.integers(2, 4))] if np.isfinite(d[i])]
    target = site.positions([lms[i].id for i in group]).mean(0)
    lm = lms[t]
    near, far = _range(scene, lm, rng.random() < 0.8, margin)
    front = math.atan2(*_front_normal(lm.yaw)[::-1])
    for attempt in range(8):
        n = 64
        dist = np.exp(rng.uniform(math.log(near), math.log(far), n))
        frontal = (rng.random(n) < 0.65) | (lm.mount == "wall") | (attempt < 2)
        spread = 1.2 if building and attempt >= 2 else 0.6
        phi = np.where(
            frontal, front + np.clip(rng.normal(0, spread, n), -1.3, 1.3), rng.uniform(0, 2 * math.pi, n)
        )
        pts = target + dist[:, None] * np.column_stack([np.cos(phi), np.sin(phi)])
        ok = np.flatnonzero(_usable(scene, pts, lm, margin))
        if ok.size:
            p = pts[ok[0]]
            break
    else:
        p = _farthest_free(scene, rng, target, lm, margin, cam.mount_height)
    look = math.atan2(target[1] - p[1], target[0] - p[0])
    jitter = float(np.clip(rng.normal(0, hfov / 5), -0.45 * hfov, 0.45 * hfov))
    return Pose(float(p[0]), float(p[1]), wrap_angle(look + jitter))


def _range(scene: Scene, lm, whole: bool, margin: float) -> tuple[float, float]:
    """The nearest and farthest camera distances for viewing ``lm`` (see :func:`random_pose`)."""
    cam = scene.camera
    _, vfov = fov(cam)
    z0, z1 = (lm.z, lm.z + lm.height) if whole else (lm.z + lm.height / 2,) * 2
    half = max(lm.width, lm.depth) / 2
    near = max(
        cam.fy * lm.height / (0.85 * cam.height) + half,
        _vertical_reach(z0, z1, cam.mount_height, cam.pitch, (0.95 if whole else 0.8) * vfov / 2) + half,
        half + margin,
        0.5,
    )
    x0, y0, x1, y1 = scene.site.bounds
    diag = math.hypot(x1 - x0, y1 - y0)
    near = min(near, 0.6 * diag)  # a small room cannot do better: take what it allows
    return near, max(min(cam.fy * lm.height / MIN_BOX_PX, diag), near * 1.5)


def _usable(scene: Scene, pts: np.ndarray, lm, margin: float) -> np.ndarray:
    """Which camera points ``(N, 2)`` are free, in a room (if any are named) and see ``lm``'s centre."""
    site = scene.site
    ok = scene.is_free(pts, margin, height=scene.camera.mount_height)
    if site.walls and ok.any():
        ok &= site.line_of_sight(pts, lm.position[None])[:, 0]
    if site.rooms and ok.any():
        ok &= np.array([r is not None for r in site.room_of(pts)])
    return ok


def _farthest_free(
    scene: Scene, rng: np.random.Generator, target: np.ndarray, lm, margin: float, height: float, n: int = 512
) -> np.ndarray:
    """A free floor point among the fifth farthest from ``target`` (in front of a wall-mounted landmark).

    For a room too small for the wanted range (a low table seen by a camera at chest height): the
    farthest views frame the landmark best; a random free point mostly showed a wall or cut it off.
    In a building, only points that see the landmark count.
    """
    x0, y0, x1, y1 = scene.site.bounds
    pts = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
    ok = _usable(scene, pts, lm, margin) if scene.site.walls else scene.is_free(pts, margin, height=height)
    if lm.mount == "wall":
        ok &= (pts - lm.position) @ _front_normal(lm.yaw) > 0
    pts = pts[ok]
    if not len(pts):
        return _random_free(scene, rng, margin, height)
    d = np.linalg.norm(pts - target, axis=1)
    far = np.flatnonzero(d >= np.quantile(d, 0.8))
    return pts[far[int(rng.integers(len(far)))]]


def _vertical_reach(z0: float, z1: float, height: float, pitch: float, half_fov: float) -> float:
    """The horizontal distance from which heights ``z0..z1`` fit in the vertical field of view."""
    need = 0.0
    for dz, room in ((height - z0, half_fov - pitch), (z1 - height, half_fov + pitch)):
        if dz > 0:
            need = max(need, dz / math.tan(room) if room > 0.05 else math.inf)
    return need


def _segment_free(scene: Scene, a: np.ndarray, b: np.ndarray, margin: float, height: float) -> bool:
    k = max(2, int(np.hypot(*(b - a)) / 0.05) + 1)
    t = np.linspace(0, 1, k)[:, None]
    return bool(scene.is_free(a + t * (b - a), margin, height=height).all())


def _next_waypoint(
    scene: Scene, rng: np.random.Generator, pts: list[np.ndarray], margin: float, height: float
) -> np.ndarray:
    for _ in range(100):
        ang, dist = rng.uniform(0, 2 * math.pi), rng.uniform(1.0, 4.0)
        q = pts[-1] + dist * np.array([math.cos(ang), math.sin(ang)])
        if scene.is_free(q, margin, height=height)[0] and _segment_free(scene, pts[-1], q, margin, height):
            return q
    return pts[-2] if len(pts) > 1 else _random_free(scene, rng, margin, height)  # boxed in: turn back


def _chaikin(points: np.ndarray, iterations: int = 3) -> np.ndarray:
    for _ in range(iterations):
        a, b = points[:-1], points[1:]
        cut = np.empty((2 * len(a), 2))
        cut[0::2], cut[1::2] = 0.75 * a + 0.25 * b, 0.25 * a + 0.75 * b
        points = np.vstack([points[:1], cut, points[-1:]])
    return points


def path_poses(
    scene: Scene,
    rng: np.random.Generator,
    n: int,
    *,
    step: float = 0.08,
    margin: float = 0.35,
    pan: float = 0.35,
    start: np.ndarray | None = None,
) -> list[Pose]:
    """``n`` poses ``step`` metres apart along a smooth route through free space.

    On an open floor: random waypoints joined by free straight segments; in a building (a site
    with walls): room to room through the doors (:func:`.route.building_route`). Both are rounded
    with Chaikin's corner cutting (kept only where it stays free) and resampled by arc length. The
    heading follows the route's tangent plus a slow pan of amplitude ``pan`` radians, as a robot
    that looks around (in a building the tangent is smoothed over about a metre, so that a turn at
    a door or a goal takes a second or so at 0.8 m/s). ``start``: the first position (a free
    point), else a random one.
    """
    height = scene.camera.mount_height
    need = (n - 1) * step + 0.5
    building = bool(scene.site.walls)
    if building:
        taut = building_route(scene, rng, need, margin, height, start)
        route = _rounded(scene, taut, margin, height, dense=True)
    else:
        route = _open_route(scene, rng, need, margin, height, start)
    seg = np.hypot(*np.diff(route, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    at = np.arange(n) * step
    xy = np.column_stack([np.interp(at, s, route[:, 0]), np.interp(at, s, route[:, 1])])
    ahead = np.column_stack([np.interp(at + 0.15, s, route[:, 0]), np.interp(at + 0.15, s, route[:, 1])])
    tangent = np.arctan2(ahead[:, 1] - xy[:, 1], ahead[:, 0] - xy[:, 0])
    if building and n > 1:
        from scipy.ndimage import gaussian_filter1d

        tangent = gaussian_filter1d(np.unwrap(tangent), 0.5 / step, mode="nearest")
    phase = rng.uniform(0, 2 * math.pi)
    heading = tangent + pan * np.sin(2 * math.pi * at / 6.0 + phase)
    return [Pose(float(x), float(y), wrap_angle(float(h))) for (x, y), h in zip(xy, heading)]


def _rounded(
    scene: Scene, route: np.ndarray, margin: float, height: float, dense: bool = False
) -> np.ndarray:
    """``route`` with its corners cut as much as free space allows; ``dense``: judged along the
    segments too, not at the vertices only (a corner cut beside a door jamb clips the jamb between
    two free vertices)."""
    for iterations in (3, 1):
        smooth = _chaikin(route, iterations)
        pts = smooth if not dense else _densified(smooth, 0.05)
        if scene.is_free(pts, margin * 0.5, height=height).all():
            return smooth
    return route


def _densified(route: np.ndarray, spacing: float) -> np.ndarray:
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
    at = np.linspace(0.0, s[-1], max(2, int(s[-1] / spacing) + 2))
    return np.column_stack([np.interp(at, s, route[:, 0]), np.interp(at, s, route[:, 1])])


def _open_route(
    scene: Scene, rng: np.random.Generator, need: float, margin: float, height: float,
    start: np.ndarray | None,
) -> np.ndarray:
    pts = [np.asarray(start, dtype=float) if start is not None else _random_free(scene, rng, margin, height)]
    raw, target = 0.0, need
    while True:
        while raw < target:
            pts.append(_next_waypoint(scene, rng, pts, margin, height))
            raw += float(np.hypot(*(pts[-1] - pts[-2])))
        route = _rounded(scene, np.array(pts), margin, height)
        length = float(np.hypot(*np.diff(route, axis=0).T).sum())
        if length >= need:
            return route
        target = raw + 1.5 * (need - length) + 0.5  # corner cutting shortened the route: walk on


# --- people ---------------------------------------------------------------------------------


def _new_person(scene: Scene, rng: np.random.Generator, x: float, y: float) -> Person:
    return Person(
        float(x),
        float(y),
        float(rng.uniform(0.38, 0.55)),
        float(rng.uniform(1.5, 1.9)),
        int(rng.integers(len(scene.people))),
    )


def sample_people(
    scene: Scene, pose: Pose, rng: np.random.Generator, *, camera_height: float
) -> tuple[Person, ...]:
    """The profile's people for one view: some stand between the camera and a landmark in view.

    In a building, only landmarks and places the camera sees past the walls are used.
    """
    prof = scene.camera_profile  # the look scales the profile's people
    if prof.people_max == 0 or prof.people_mean <= 0:
        return ()
    # the profile's numbers are for a ward-sized room (~50 m2); a small room holds fewer people
    x0, y0, x1, y1 = scene.site.bounds
    crowding = min(1.0, (x1 - x0) * (y1 - y0) / 50.0)
    count = min(int(rng.poisson(prof.people_mean * crowding)), prof.people_max)
    hfov, _ = fov(scene.camera)
    cam = pose.position
    walls = bool(scene.site.walls)
    seen = scene.site.line_of_sight(cam[None], scene.site.positions())[0] if walls else None
    in_view = []
    for i, lm in enumerate(scene.site.landmarks):
        b = wrap_angle(math.atan2(lm.y - pose.y, lm.x - pose.x) - pose.theta)
        if abs(b) < hfov / 2 and (seen is None or seen[i]):
            in_view.append(lm.position)
    people: list[Person] = []
    for _ in range(count):
        for _attempt in range(20):
            if in_view and rng.random() < prof.occluder_share:
                target = in_view[int(rng.integers(len(in_view)))]
                d = target - cam
                side = np.array([-d[1], d[0]]) / max(np.hypot(*d), 1e-9)
                p = cam + rng.uniform(0.25, 0.85) * d + side * rng.normal(0, 0.25)
            else:
                ang = pose.theta + rng.uniform(-0.6, 0.6) * hfov
                p = cam + rng.uniform(1.0, 7.0) * np.array([math.cos(ang), math.sin(ang)])
            if np.hypot(*(p - cam)) < 1.2 or not scene.is_free(p, 0.3)[0]:
                continue
            if walls and not scene.site.line_of_sight(cam[None], p[None])[0, 0]:
                continue  # behind a wall: a person nobody would see
            if any(math.hypot(q.x - p[0], q.y - p[1]) < 0.5 for q in people):
                continue
            people.append(_new_person(scene, rng, *p))
            break
    return tuple(people)


class Crowd:
    """People walking through the site over a sequence of frames (path mode)."""

    def __init__(self, scene: Scene, rng: np.random.Generator, count: int) -> None:
        self.scene, self.rng = scene, rng
        self.people = []
        for _ in range(count):
            p = _random_free(scene, rng, 0.3, 0.0)
            speed, ang = rng.uniform(0.4, 1.3), rng.uniform(0, 2 * math.pi)
            self.people.append(
                replace(_new_person(scene, rng, *p), vx=speed * math.cos(ang), vy=speed * math.sin(ang))
            )

    def step(self, dt: float, camera_xy: np.ndarray) -> tuple[Person, ...]:
        """Advance ``dt`` seconds; people turn away from walls, landmarks and the camera."""
        moved = []
        for p in self.people:
            vx, vy = p.vx, p.vy
            if self.rng.random() < 0.05:  # an occasional change of mind
                a = self.rng.normal(0, 0.6)
                vx, vy = vx * math.cos(a) - vy * math.sin(a), vx * math.sin(a) + vy * math.cos(a)
            q = np.array([p.x + vx * dt, p.y + vy * dt])
            site = self.scene.site
            through = bool(site.walls) and not site.line_of_sight(np.array([[p.x, p.y]]), q[None])[0, 0]
            if through or not self.scene.is_free(q, 0.3)[0] or np.hypot(*(q - camera_xy)) < 0.6:
                a = self.rng.uniform(math.pi / 2, 3 * math.pi / 2)
                vx, vy = vx * math.cos(a) - vy * math.sin(a), vx * math.sin(a) + vy * math.cos(a)
                q = np.array([p.x, p.y])
            moved.append(replace(p, x=float(q[0]), y=float(q[1]), vx=float(vx), vy=float(vy)))
        self.people = moved
        return tuple(moved)


# --- calibration ----------------------------------------------------------------------------


@dataclass(frozen=True)
class CalibrationCapture:
    """A capture facing ``face`` of landmark ``index`` squarely from ``distance`` m to its centre."""

    index: int
    class_name: str
    face: str
    distance: float  # horizontal, camera centre to the landmark's centre, metres
    half: float  # horizontal, landmark centre to the plane of the face seen, metres
    pose: Pose
    camera: Camera

    @property
    def distance_face(self) -> float:
        return self.distance - self.half


def calibration_captures(
    scene: Scene, distances_m: list[float], *, height: str = "center", margin: float = 0.1
) -> tuple[list[CalibrationCapture], list[str]]:
    """Captures facing each landmark squarely from each distance to its centre, and a note per skipped one.

    The face is the front or the back, whichever has more distances on free floor (both lie
    ``depth / 2`` from the centre, the offset ranging corrects with); a side only when neither
    allows three distances. ``height='center'``: the camera stands at the landmark's centre
    height with no pitch, so the face is seen head-on and ``h = fy * H / distance_face``;
    ``height='mount'``: at the camera file's mount height and pitch, as a robot would capture.
    """
    if height not in ("center", "mount"):
        raise ValueError(f"height must be 'center' or 'mount'. Got {height!r} instead.")
    cam = scene.camera
    captures, skipped = [], []
    dist = np.asarray(distances_m, dtype=float)
    for i, lm in enumerate(scene.site.landmarks):
        nf = _front_normal(lm.yaw)
        right = np.array([math.cos(lm.yaw), math.sin(lm.yaw)])
        sides = {
            "front": (nf, lm.depth / 2),
            "back": (-nf, lm.depth / 2),
            "left": (-right, lm.width / 2),
            "right": (right, lm.width / 2),
        }
        c = replace(cam, mount_height=lm.z + lm.height / 2, pitch=0.0) if height == "center" else cam
        feasible = {}
        for name, (n, half) in sides.items():
            pts = lm.position + dist[:, None] * n
            feasible[name] = scene.is_free(pts, margin, height=c.mount_height) & (dist - half > margin)
        # front or back (both ``depth / 2`` from the centre, what ranging corrects with) unless
        # neither allows a fit (three distances); then the side with most distances
        best = max(("front", "back"), key=lambda k: int(feasible[k].sum()))
        if feasible[best].sum() < min(3, len(dist)):
            best = max(sides, key=lambda k: int(feasible[k].sum()))
        best_ok = feasible[best]
        n, half = sides[best]
        heading = math.atan2(-n[1], -n[0])
        for d, ok in zip(dist, best_ok):
            if not ok:
                skipped.append(f"{lm.class_name} at {d / 0.0254:g} in: camera position not on free floor")
                continue
            p = lm.position + d * n
            pose = Pose(float(p[0]), float(p[1]), heading)
            captures.append(CalibrationCapture(i, lm.class_name, best, float(d), float(half), pose, c))
    return captures, skipped
