"""Camera calibration from photos of a chessboard or ChArUco board (``lwb calibrate-camera``).

Three steps, all OpenCV:

1. :func:`detect_board` finds the board's inner corners in a photo (``findChessboardCorners``, then
   ``findChessboardCornersSB`` where the classic detector fails; ChArUco through
   ``cv2.aruco.CharucoDetector``, which also finds a partly hidden board) and refines them with
   ``cornerSubPix``, its window sized to the squares seen.
2. :class:`CameraCalibration` runs ``calibrateCameraExtended`` on the views: ``fx, fy, cx, cy`` and
   the distortion ``k1, k2, p1, p2, k3`` exactly as the camera file holds them (OpenCV pixel
   centres), their standard deviations, the RMS reprojection error per view and the corners'
   coverage of the image.
3. :func:`mount_from_floor` takes a photo from the mounted camera of the board lying flat on the
   floor: ``solvePnP`` (IPPE, refined by Levenberg-Marquardt) gives the floor's plane in the camera
   frame, hence the camera's height above the floor and its pitch and roll.

Conventions (those of :mod:`workbench.core.camera`): camera axes ``X`` right, ``Y`` down, ``Z``
forward. With ``u`` the floor's upward normal in the camera frame, ``pitch = asin(u_z)`` (positive
looks up, negative down, as the camera file's ``pitch``) and ``roll = atan2(-u_x, -u_y)`` (positive:
the camera turned clockwise about its optical axis seen from behind, its right side lower). The camera
file models no roll; it is reported only.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.core.board import Board
from workbench.core.errors import InputError

from .camera_calibration_settings import CalibrationSettings

INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
K3_SIGNIFICANCE = 3.0  # --k3 auto keeps k3 when it lies this many standard deviations from 0
MIN_CHARUCO_CORNERS = 6  # a homography and a pose need non-collinear corners; fewer fit anything
_SUBPIX = (3, 60, 1e-4)  # COUNT | EPS
_DETECT_SIDE = 1600  # photos larger than this are searched downscaled, then refined at full size


@dataclass(frozen=True)
class BoardDetection:
    """The board's corners found in one photo: OpenCV pixels ``(N, 2)`` and board points ``(N, 3)``."""

    name: str
    image_size: tuple[int, int]
    image_points: np.ndarray
    object_points: np.ndarray


# --- detection ---------------------------------------------------------------------------------


def _gray(image: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image


def _subpix_window(corners: np.ndarray, board: Board) -> int:
    """Half-size of cornerSubPix's window: under half the spacing of the corners, so no neighbour enters."""
    grid = corners.reshape(board.rows, board.cols, 2)
    spacing = min(
        np.linalg.norm(np.diff(grid, axis=0), axis=2).min(),
        np.linalg.norm(np.diff(grid, axis=1), axis=2).min(),
    )
    return int(np.clip(spacing / 2 - 1, 2, 11))


def _search(gray: np.ndarray, board: Board, scale: float) -> np.ndarray | None:
    """The corners found in ``gray`` resized by ``scale``, in ``gray``'s pixels, or None."""
    import cv2

    size = (board.cols, board.rows)
    shown = (
        gray
        if scale == 1
        else cv2.resize(
            gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC
        )
    )
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    found, corners = cv2.findChessboardCorners(shown, size, flags=flags)
    if not found:  # the sector-based detector finds boards the classic one misses (oblique, blurred)
        found, corners = cv2.findChessboardCornersSB(
            shown, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE
        )
    if not found:
        return None
    return ((corners.reshape(-1, 2) + 0.5) / scale - 0.5).astype(np.float32)  # pixel centres on integers


def _find_chessboard(gray: np.ndarray, board: Board) -> np.ndarray | None:
    import cv2

    scale = min(1.0, _DETECT_SIDE / max(gray.shape))
    corners = _search(gray, board, scale)
    if corners is None and max(gray.shape) <= _DETECT_SIDE / 2:
        corners = _search(gray, board, 2.0)  # squares of a few pixels: the detectors need more
    if corners is None:
        return None
    win = _subpix_window(corners, board)
    return cv2.cornerSubPix(gray, corners.reshape(-1, 1, 2), (win, win), (-1, -1), _SUBPIX).reshape(-1, 2)


class BoardDetector:
    """Find ``board`` in photos; one ``cv2.aruco.CharucoDetector`` serves every photo."""

    def __init__(self, board: Board) -> None:
        import cv2

        self.board = board
        self._charuco = None
        if board.pattern == "charuco":
            self._charuco_board = board.charuco()
            self._charuco = cv2.aruco.CharucoDetector(self._charuco_board)

    def detect(self, image: np.ndarray, name: str = "image") -> BoardDetection | None:
        """The corners in ``image`` (BGR or grey), or None where the board is not found."""
        gray = _gray(image)
        size = (gray.shape[1], gray.shape[0])
        if self._charuco is None:
            corners = _find_chessboard(gray, self.board)
            if corners is None:
                return None
            return BoardDetection(name, size, corners.astype(np.float64), self.board.corners())
        corners, ids, _, _ = self._charuco.detectBoard(gray)
        if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
            return None
        obj = np.asarray(self._charuco_board.getChessboardCorners(), np.float64)[ids.ravel()]
        if len(np.unique(obj[:, 0])) < 2 or len(np.unique(obj[:, 1])) < 2:
            return None  # one row or column: no plane to fit
        return BoardDetection(name, size, corners.reshape(-1, 2).astype(np.float64), obj)


def detect_board(image: np.ndarray, board: Board, name: str = "image") -> BoardDetection | None:
    """The board's corners in one photo (BGR or grey), or None where it is not found."""
    return BoardDetector(board).detect(image, name)


def detect_files(
    files: Sequence[tuple[Path, str]], board: Board, *, progress: bool = False
) -> tuple[list[BoardDetection], list[str]]:
    """Read every ``(path, name)`` through :func:`~workbench.core.images.read_bgr` and find the board.

    Returns the detections and the names of the photos where the board was not found. Photos of
    another size than the first are refused: one calibration is one camera at one resolution.
    """
    from tqdm import tqdm

    from workbench.core.images import read_bgr

    detector, found, missed = BoardDetector(board), [], []
    size: tuple[int, int] | None = None
    for path, name in tqdm(files, desc="finding the board", unit="img", disable=not progress):
        image = read_bgr(path)
        shape = (image.shape[1], image.shape[0])
        if size is not None and shape != size:
            raise InputError(
                f"is {shape[0]}x{shape[1]}, the first photo {files[0][1]} is {size[0]}x{size[1]}; "
                "calibrate one camera at one resolution",
                file=path,
                show_value=False,
            )
        size = shape
        detection = detector.detect(image, name)
        (found if detection is not None else missed).append(detection or name)
    return found, missed


# --- intrinsics ------------------------------------------------------------------------------


@dataclass
class CameraCalibration:
    """Intrinsics and distortion from board views: OpenCV's ``calibrateCameraExtended``.

    With ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` and ``d = (k1, k2, p1, p2, k3)``, ``fit`` finds
    ``K, d`` and a pose per view minimising the corners' squared reprojection errors. Attributes set
    by ``fit``: ``camera_matrix_``, ``dist_coeffs_`` ``(5,)``, ``std_`` (dict of the standard
    deviations of ``INTRINSIC_NAMES``), ``rms_`` (px, over all corners), ``views_`` (the detections
    used), ``view_rms_`` (px per view), ``rvecs_``, ``tvecs_``, ``high_error_`` (names above
    ``max_error``; with ``drop_high_error`` they are left out of the final fit: ``dropped_``),
    ``coverage_`` (share of the coverage grid's cells holding a corner), ``k3_fixed_`` and
    ``k3_note_`` (whether ``k3`` was held at 0, and why) and ``warnings_``.
    """

    settings: CalibrationSettings = field(default_factory=CalibrationSettings)

    def fit(self, views: Sequence[BoardDetection], image_size: tuple[int, int]) -> CameraCalibration:
        s = self.settings
        views = list(views)
        self.dropped_: list[str] = []
        self.k3_fixed_ = s.k3 == "fix"
        self._fit(views, image_size)
        while s.drop_high_error and self.high_error_ and len(self.views_) - len(self.high_error_) >= 3:
            self.dropped_ += self.high_error_
            self._fit([v for v in self.views_ if v.name not in self.high_error_], image_size)
        k3, sd = self.dist_coeffs_[4], self.std_["k3"]
        if s.k3 == "auto" and not abs(k3) > K3_SIGNIFICANCE * sd:
            # k3 lies within noise of 0: it only bends the unobserved borders (up to 1 px in the
            # corners of the benchmark's images), so hold it at 0 and fit again
            self.k3_note_ = f"k3 held at 0: {k3:.4g} ± {sd:.2g} is not significant (auto, --k3 fit keeps it)"
            self.k3_fixed_ = True
            self._fit(self.views_, image_size)
        else:
            self.k3_note_ = "k3 held at 0 (--k3 fix)" if self.k3_fixed_ else f"k3 fitted: {k3:.4g} ± {sd:.2g}"
        self.image_size_ = image_size
        self.coverage_ = coverage(self.views_, image_size, s.coverage_grid)[1]
        self.warnings_ = self._warnings()
        return self

    def _fit(self, views: list[BoardDetection], image_size: tuple[int, int]) -> None:
        import cv2

        if len(views) < 3:
            raise InputError(
                f"the board was found in {len(views)} photo(s); calibration needs at least 3 "
                f"(10 or more from varied angles is better)",
                field="IMAGES",
                show_value=False,
            )
        flags = cv2.CALIB_FIX_K3 if self.k3_fixed_ else 0
        obj = [v.object_points.astype(np.float32) for v in views]
        img = [v.image_points.astype(np.float32).reshape(-1, 1, 2) for v in views]
        rms, K, d, rvecs, tvecs, std, _, per_view = cv2.calibrateCameraExtended(
            obj, img, image_size, None, None, flags=flags, criteria=(3, 200, 1e-12)
        )
        self.rms_, self.camera_matrix_, self.dist_coeffs_ = float(rms), K, np.asarray(d, float).ravel()[:5]
        self.std_ = dict(zip(INTRINSIC_NAMES, np.asarray(std, float).ravel()[:9].tolist()))
        self.views_, self.rvecs_, self.tvecs_ = views, list(rvecs), list(tvecs)
        self.view_rms_ = np.asarray(per_view, float).ravel()
        self.high_error_ = [v.name for v, e in zip(views, self.view_rms_) if e > self.settings.max_error]

    def _warnings(self) -> list[str]:
        s, out = self.settings, []
        if len(self.views_) < s.min_views:
            out.append(
                f"only {len(self.views_)} views were used (at least {s.min_views} from varied angles and "
                "distances are recommended): the estimates are uncertain"
            )
        if self.coverage_ < s.min_coverage:
            out.append(
                f"the corners cover {self.coverage_:.0%} of the image (of a {s.coverage_grid[0]}x"
                f"{s.coverage_grid[1]} grid; {s.min_coverage:.0%} recommended): the distortion is "
                "extrapolated towards the empty borders; add views with the board near the edges and corners"
            )
        if self.high_error_:
            verb = "remain" if self.dropped_ else "were kept (--drop-high-error leaves them out)"
            out.append(
                f"{len(self.high_error_)} view(s) above {s.max_error:g} px RMS {verb}: "
                f"{', '.join(self.high_error_[:5])}{' ...' if len(self.high_error_) > 5 else ''}"
            )
        return out

    def intrinsics(self) -> dict[str, float]:
        K, d = self.camera_matrix_, self.dist_coeffs_
        return dict(zip(INTRINSIC_NAMES, (float(v) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d))))


def coverage(
    views: Iterable[BoardDetection], image_size: tuple[int, int], grid: tuple[int, int]
) -> tuple[np.ndarray, float]:
    """Corners per cell of a ``grid`` over the image ``(rows, cols)``, and the share of cells with one."""
    pts = [v.image_points for v in views]
    uv = np.vstack(pts) if pts else np.zeros((0, 2))
    w, h = image_size
    counts, _, _ = np.histogram2d(
        uv[:, 1], uv[:, 0], bins=(grid[1], grid[0]), range=((-0.5, h - 0.5), (-0.5, w - 0.5))
    )
    return counts, float(np.mean(counts > 0))


# --- the mount -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class MountEstimate:
    """The camera's pose over the floor from one floor photo: metres and radians, ``rms`` in px."""

    name: str
    height: float
    pitch: float
    roll: float
    rms: float


def mount_from_floor(
    view: BoardDetection, camera_matrix: np.ndarray, dist_coeffs: np.ndarray, *, thickness: float = 0.0
) -> MountEstimate:
    """The camera's height above the floor, pitch and roll from the board lying flat on the floor.

    ``thickness`` (metres) is the board's: its printed face lies that much above the floor.
    """
    import cv2

    obj, img = view.object_points.astype(np.float64), view.image_points.astype(np.float64)
    _, rvecs, tvecs, errors = cv2.solvePnPGeneric(
        obj, img, camera_matrix, dist_coeffs, flags=cv2.SOLVEPNP_IPPE
    )
    best = int(np.argmin(np.asarray(errors).ravel()))
    rvec, tvec = cv2.solvePnPRefineLM(
        obj, img, camera_matrix, dist_coeffs, rvecs[best].copy(), tvecs[best].copy()
    )
    R, t = cv2.Rodrigues(rvec)[0], tvec.ravel()
    normal = R[:, 2]
    up = normal if normal @ t < 0 else -normal  # the board's normal on the camera's side
    proj = cv2.projectPoints(obj, rvec, tvec, camera_matrix, dist_coeffs)[0].reshape(-1, 2)
    rms = float(np.sqrt(np.mean(np.sum((proj - img) ** 2, axis=1))))
    return MountEstimate(
        view.name,
        float(abs(normal @ t)) + thickness,
        math.asin(float(np.clip(up[2], -1, 1))),
        math.atan2(-up[0], -up[1]),
        rms,
    )


def combine_mounts(mounts: Sequence[MountEstimate]) -> MountEstimate:
    """The mean of several floor photos' estimates (``rms``: their mean)."""
    mean = np.mean([[m.height, m.pitch, m.roll, m.rms] for m in mounts], axis=0)
    return MountEstimate(f"mean of {len(mounts)}", *(float(v) for v in mean))


def distortion_difference(
    true_K: np.ndarray,
    true_d: np.ndarray,
    est_K: np.ndarray,
    est_d: np.ndarray,
    image_size: tuple[int, int],
    step: int = 8,
) -> np.ndarray:
    """How far apart (px) two lens models put the distortion's effect, over a grid of the image.

    The rays of the grid's pixels (through the first model) are projected with and without each
    model's distortion; the result is ``|shift_est - shift_true|`` per ray, where a shift is the
    distorted projection minus the pinhole one: the error of the distortion alone, with each model's
    own focal length and principal point.
    """
    import cv2

    w, h = image_size
    u, v = np.meshgrid(np.arange(0, w, step, dtype=float), np.arange(0, h, step, dtype=float))
    uv = np.column_stack([u.ravel(), v.ravel()]).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(uv, true_K, true_d, criteria=(3, 60, 1e-13)).reshape(-1, 2)
    rays = np.column_stack([xy, np.ones(len(xy))])

    def shift(K: np.ndarray, d: np.ndarray) -> np.ndarray:
        distorted = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, d)[0].reshape(-1, 2)
        return distorted - (xy * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]])

    return np.linalg.norm(shift(est_K, est_d) - shift(true_K, true_d), axis=1).reshape(u.shape)
