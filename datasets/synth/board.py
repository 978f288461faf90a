"""Photos of a calibration board through a known camera, its distortion included: the truth that
``lwb calibrate-camera`` is measured against.

Rendering is by inverse mapping, so the camera's distortion is exact: every output sub-pixel is
undistorted once to a ray (``cv2.undistortPoints`` iterated to convergence; the rays depend on the
camera only and serve every view), the ray meets the board's plane, and the board's texture is read
there. ``supersample`` x ``supersample`` sub-pixels average into one pixel (an area filter), so
edges are anti-aliased and the corners' sub-pixel positions are as faithful as a real photo's.
Pixel coordinates are OpenCV's (pixel centres on integers), as the camera file's ``cx, cy``.

Poses: ``random_views`` puts the board at random tilts (up to ``max_tilt``), distances and places
that keep the whole board in view, spread over the image; ``floor_views`` lays it flat on the floor
in front of the camera mounted as its file says (``mount_height``, ``pitch``, no roll), turned by a
random yaw. ``R, t`` map board points into the camera: ``p_cam = R p_board + t``.

Output of :func:`render_board_set` (``lwb synth --mode calibration-board``)::

    OUT/views/view-000.png ...   the board from random views (for the intrinsics)
    OUT/floor/floor-000.png ...  the board on the floor, from the mounted camera (for the mount)
    OUT/truth.yaml               the true camera, a camera file
    OUT/board.yaml               the board (pattern, inner corners, square, marker, dictionary)
    OUT/poses.csv                image, rvec and tvec (metres) of every photo
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from workbench.core.board import Board
from workbench.core.camera import Camera, Pose, camera_to_mapping
from workbench.core.config import dump_yaml, require
from workbench.core.errors import InputError
from workbench.core.output_folders import output_folder

from ..synth_limits import MAX_FLOOR, MAX_SUBPIXELS, MAX_VIEWS, SUPERSAMPLE, check_seed

_CRITERIA = (3, 60, 1e-13)  # COUNT | EPS: iterate undistortion to convergence, not OpenCV's fixed 5 steps


@dataclass(frozen=True)
class BoardPhoto:
    """One rendered photo: the grey image, the board's pose and its true inner corners (OpenCV px)."""

    name: str
    image: np.ndarray
    R: np.ndarray
    t: np.ndarray
    corners_px: np.ndarray


def _rotation(ax: float, ay: float, az: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = (
        math.cos(ax),
        math.sin(ax),
        math.cos(ay),
        math.sin(ay),
        math.cos(az),
        math.sin(az),
    )
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _check_subpixels(camera: Camera, supersample: int) -> None:
    """The rays of ``camera`` at ``supersample`` fit in memory (:data:`~.synth_limits.MAX_SUBPIXELS`)."""
    pixels = camera.width * camera.height
    if pixels * supersample**2 > MAX_SUBPIXELS:
        largest = math.isqrt(MAX_SUBPIXELS // pixels)
        hint = (f"use --supersample {largest}{' or less' if largest > 1 else ''}" if largest
                else "use a smaller camera for board photos")
        raise InputError(
            f"a {camera.width}x{camera.height} camera at {supersample}x{supersample} sub-pixels a pixel "
            f"is {pixels * supersample**2 / 1e6:.3g} million rays, more than the {MAX_SUBPIXELS / 1e6:g} "
            f"million the board renderer holds; {hint}",
            file=camera.source, field="--supersample", value=supersample,
        )


def project(camera: Camera, points_cam: np.ndarray) -> np.ndarray:
    """Camera-frame points ``(N, 3)`` -> OpenCV pixel coordinates ``(N, 2)``, distortion included."""
    return camera.project(points_cam) - 0.5


class BoardRenderer:
    """Render ``board`` through ``camera``; the rays of the sub-pixels are computed once, here.

    Parameters
    ----------
    camera : Camera
        The true camera (intrinsics, distortion, mount).
    board : Board
        The printed board.
    supersample : int
        Sub-pixels per pixel along each axis.
    px_per_square : int
        Texture resolution of the board.
    """

    def __init__(
        self, camera: Camera, board: Board, *, supersample: int = 4, px_per_square: int = 64
    ) -> None:
        import cv2

        lo, hi = SUPERSAMPLE
        require(
            isinstance(supersample, int) and lo <= supersample <= hi,
            "supersample",
            f"be an integer in [{lo}, {hi}]",
            supersample,
        )
        _check_subpixels(camera, supersample)
        self.camera, self.board, self.supersample, self.px_per_square = (
            camera,
            board,
            supersample,
            px_per_square,
        )
        s = supersample
        u = (np.arange(camera.width * s) + 0.5) / s - 0.5
        v = (np.arange(camera.height * s) + 0.5) / s - 0.5
        uv = np.stack(np.meshgrid(u, v), -1).reshape(-1, 1, 2)
        xy = cv2.undistortPoints(uv, camera.K, camera.dist_coeffs, criteria=_CRITERIA).reshape(-1, 2)
        self.rays_ = xy.astype(np.float32)  # (H s * W s, 2) normalised coordinates, z = 1; float32 is
        # 1e-7 relative: a micrometre on a board a metre away, and half the memory
        self.texture_ = board.texture(px_per_square, margin=1).astype(np.float32)

    def corners_px(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        return project(self.camera, self.board.corners() @ R.T + t)

    def render(self, R: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The grey ``uint8`` photo of the board at ``R, t`` on a mottled background, with sensor noise."""
        import cv2

        cam, s, p = self.camera, self.supersample, self.px_per_square
        x, y = self.rays_[:, 0], self.rays_[:, 1]
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()  # Python floats keep float32 arrays
        t0, t1, t2 = (float(v) for v in t)
        depth = (r02 * t0 + r12 * t1 + r22 * t2) / (r02 * x + r12 * y + r22)  # where the ray meets the board
        front = depth > 0
        px, py, pz = depth * x - t0, depth * y - t1, depth - t2
        bx = px * r00 + py * r10 + pz * r20  # R^T (p - t): board coordinates, metres
        by = px * r01 + py * r11 + pz * r21
        shape = (cam.height * s, cam.width * s)
        map_x = np.where(front, bx / self.board.square * p + p - 0.5, -1e4).astype(np.float32).reshape(shape)
        map_y = np.where(front, by / self.board.square * p + p - 0.5, -1e4).astype(np.float32).reshape(shape)
        tex = cv2.remap(
            self.texture_, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0
        )
        bg = cv2.resize(self._background(rng), (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)
        lit = np.where(tex >= 0, 25.0 + tex * (200.0 / 255.0), bg)  # print: black 25, white 225
        image = cv2.resize(lit, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
        image = image + rng.normal(0.0, 1.5, image.shape)
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)

    def _background(self, rng: np.random.Generator) -> np.ndarray:
        import cv2

        coarse = rng.uniform(70, 170, (6, 8)).astype(np.float32)
        return cv2.resize(coarse, (self.camera.width, self.camera.height), interpolation=cv2.INTER_CUBIC)

    def in_view(self, R: np.ndarray, t: np.ndarray, margin: float = 4.0) -> bool:
        """Whether the whole squared area (and a quarter square of the white margin) is in the image."""
        w, h = self.board.size
        q = self.board.square / 4
        outline = np.array([[-q, -q, 0], [w + q, -q, 0], [w + q, h + q, 0], [-q, h + q, 0]])
        edge = np.linspace(0, 1, 9)[:, None]
        pts = np.vstack([a + edge * (b - a) for a, b in zip(outline, np.roll(outline, -1, axis=0))])
        cam_pts = pts @ R.T + t
        if np.any(cam_pts[:, 2] < 0.05):
            return False
        uv = project(self.camera, cam_pts)
        return bool(np.all((uv >= margin) & (uv <= np.array(self.camera.image_size) - 1 - margin)))


def random_views(
    renderer: BoardRenderer,
    n: int,
    rng: np.random.Generator,
    *,
    max_tilt: float = math.radians(40),
    fill: tuple[float, float] = (0.2, 0.6),
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` board poses ``(R, t)``: tilted up to ``max_tilt`` about both board axes, as wide as ``fill``
    of the image width (before the tilt), anywhere in the image where the whole board is seen."""
    cam, (bw, bh) = renderer.camera, renderer.board.size
    farthest = cam.fx * bw / (fill[0] * cam.width)  # the board's centre, as small as views show it
    if n and farthest + math.hypot(bw, bh) < 0.05:
        # every point of the board nearer than in_view's 5 cm at every pose: refused before the
        # n * 400 tries that would all fail
        b = renderer.board
        raise InputError(
            f"a {b.cols}x{b.rows} board this small would have to stand {farthest * 1000:.2g} mm from the "
            "lens to fill a fifth of the image; print squares of a few millimetres or more",
            field="--board-square",
            value=f"{b.square * 1000:g}mm",
        )
    views: list[tuple[np.ndarray, np.ndarray]] = []
    for k in range(n * 400):
        if len(views) == n:
            return views
        if k == 4000 and not views:
            break  # none in ten views' worth of tries: the board does not fit, and n * 400 would take minutes
        R = _rotation(*rng.uniform(-max_tilt, max_tilt, 2), rng.uniform(-math.pi / 6, math.pi / 6))
        z = cam.fx * bw / (rng.uniform(*fill) * cam.width)
        u, v = rng.uniform(0.05, 0.95) * cam.width, rng.uniform(0.05, 0.95) * cam.height
        centre = z * np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
        t = centre - R @ np.array([bw / 2, bh / 2, 0.0])
        if renderer.in_view(R, t):
            views.append((R, t))
    if len(views) == n:
        return views
    b = renderer.board
    raise InputError(
        f"found only {len(views)} of {n} views that show the whole {b.cols}x{b.rows} board of "
        f"{b.square * 1000:g} mm squares; the board is too large or too small for this camera "
        "(--board-inner, --board-square)",
        field="board",
        show_value=False,
    )


def floor_views(
    renderer: BoardRenderer, n: int, rng: np.random.Generator
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` poses of the board lying on the floor, seen from the camera as mounted (its file's pose)."""
    cam, (bw, bh) = renderer.camera, renderer.board.size
    R_wc, C = cam.world_to_camera(Pose(0.0, 0.0, 0.0))
    views: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(n * 400):
        if len(views) == n:
            return views
        u, v = cam.cx + rng.uniform(-0.2, 0.2) * cam.width, rng.uniform(0.5, 0.95) * cam.height
        ray = R_wc.T @ np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
        if ray[2] > -1e-3:
            continue  # this pixel sees no floor
        centre = C - C[2] / ray[2] * ray
        if cam.fx * bw / np.linalg.norm(centre - C) < 0.15 * cam.width:
            continue  # too far to find: a user would walk the board closer
        yaw = rng.uniform(-math.pi / 9, math.pi / 9)
        bx = np.array([math.sin(yaw), -math.cos(yaw), 0.0])  # along the rows: to the camera's right
        by = np.array([-math.cos(yaw), -math.sin(yaw), 0.0])  # down the columns: toward the camera
        B = np.column_stack([bx, by, np.cross(bx, by)])
        origin = centre - B @ np.array([bw / 2, bh / 2, 0.0])
        R, t = R_wc @ B, R_wc @ (origin - C)
        if renderer.in_view(R, t):
            views.append((R, t))
    if len(views) == n:
        return views
    raise InputError(
        f"the camera mounted {cam.mount_height:g} m high at pitch {math.degrees(cam.pitch):g} deg "
        f"sees the whole board on the floor, at 15 % of the image width or more, in only {len(views)} "
        f"of {n} views; use a larger board (--board-square), a camera that looks further down, or "
        "--floor-images 0",
        file=cam.source,
        field="mount_height",
        show_value=False,
    )


def render_photos(
    renderer: BoardRenderer, poses: list[tuple[np.ndarray, np.ndarray]], prefix: str, rng: np.random.Generator
) -> Iterator[BoardPhoto]:
    for i, (R, t) in enumerate(poses):
        yield BoardPhoto(f"{prefix}-{i:03d}.png", renderer.render(R, t, rng), R, t, renderer.corners_px(R, t))


@dataclass(frozen=True)
class BoardSetSettings:
    """What :func:`render_board_set` renders and how it writes it.

    Parameters
    ----------
    board : Board or None, default=None
        The board photographed; None: a default :class:`~workbench.core.board.Board`.
    n_views : int, default=20
        Random views of the board, 0 to ``MAX_VIEWS``.
    n_floor : int, default=1
        Photos of the board on the floor from the camera as mounted, 0 to ``MAX_FLOOR``.
    seed : int, default=0
        Seed of the views; the same seed gives byte-identical files.
    supersample : int, default=4
        Sub-pixels per pixel along each axis, for anti-aliased edges.
    overwrite : bool, default=False
        The output folder may hold an earlier render: replace it.
    progress : bool, default=True
        Show a progress bar.
    """

    board: Board | None = None
    n_views: int = 20
    n_floor: int = 1
    seed: int = 0
    supersample: int = 4
    overwrite: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        if self.board is None:
            object.__setattr__(self, "board", Board())
        require(
            isinstance(self.n_views, int) and 0 <= self.n_views <= MAX_VIEWS,
            "--images",
            f"be an integer in [0, {MAX_VIEWS}]",
            self.n_views,
        )
        require(
            isinstance(self.n_floor, int) and 0 <= self.n_floor <= MAX_FLOOR,
            "--floor-images",
            f"be an integer in [0, {MAX_FLOOR}]",
            self.n_floor,
        )
        check_seed(self.seed)


def render_board_set(
    camera: Camera, out: str | Path, settings: BoardSetSettings | None = None
) -> dict[str, Path | int]:
    """Write ``settings.n_views`` random views and ``settings.n_floor`` floor photos of ``settings.board``
    through ``camera`` to ``out``.

    The same settings give byte-identical files. Returns the paths written and the counts.
    """
    import cv2
    from tqdm import tqdm

    s = BoardSetSettings() if settings is None else settings
    board, n_views, n_floor, seed = s.board, s.n_views, s.n_floor, s.seed
    supersample, overwrite, progress = s.supersample, s.overwrite, s.progress
    rng = np.random.default_rng(seed)
    renderer = BoardRenderer(camera, board, supersample=supersample)
    views, floor = random_views(renderer, n_views, rng), floor_views(renderer, n_floor, rng)
    rows = ["image,rx,ry,rz,tx,ty,tz"]
    with output_folder(out, overwrite=overwrite, command="synth --mode calibration-board") as build:
        jobs = [("views", "view", views), ("floor", "floor", floor)]
        bar = tqdm(total=n_views + n_floor, desc="board photos", disable=not progress, unit="img")
        for folder, prefix, poses in jobs:
            (build / folder).mkdir()
            for photo in render_photos(renderer, poses, prefix, rng):
                png = cv2.imencode(".png", photo.image)[1]
                (build / folder / photo.name).write_bytes(png.tobytes())
                rvec = cv2.Rodrigues(photo.R)[0].ravel()
                rows.append(",".join([f"{folder}/{photo.name}", *(f"{v:.12g}" for v in (*rvec, *photo.t))]))
                bar.update()
        bar.close()
        (build / "truth.yaml").write_text(dump_yaml(camera_to_mapping(camera)))
        (build / "board.yaml").write_text(dump_yaml(asdict(board)))
        (build / "poses.csv").write_text("\n".join(rows) + "\n")
    out = Path(out)
    return {
        "out": out,
        "views": out / "views",
        "floor": out / "floor",
        "truth": out / "truth.yaml",
        "n_views": n_views,
        "n_floor": n_floor,
    }
