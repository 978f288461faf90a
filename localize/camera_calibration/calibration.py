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
from workbench.core.images import read_bgr

from .settings import CalibrationSettings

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
        kept, repeats = unique_views(views, s.duplicate_px)
        self.duplicates_ = [(views[i].name, views[j].name, d) for i, j, d in repeats]
        self.dropped_: list[str] = []
        self.k3_fixed_ = s.k3 == "fix"
        self._fit(kept, image_size)
        while s.drop_high_error and self.high_error_ and len(self.views_) - len(self.high_error_) >= 3:
            self.dropped_ += self.high_error_
            self._fit([v for v in self.views_ if v.name not in self.high_error_], image_size)
        k3_warning = self._choose_k3(image_size)
        self.image_size_ = image_size
        self.coverage_ = coverage(self.views_, image_size, s.coverage_grid)[1]
        self.warnings_ = self._warnings() + ([k3_warning] if k3_warning else [])
        return self

    def _choose_k3(self, image_size: tuple[int, int]) -> str | None:
        """Settle ``k3`` as ``--k3`` says and set ``k3_note_``; the warning to give, if any."""
        s = self.settings
        k3, sd = self.dist_coeffs_[4], self.std_["k3"]
        if s.k3 != "auto" or abs(k3) > K3_SIGNIFICANCE * sd:
            self.k3_note_ = "k3 held at 0 (--k3 fix)" if self.k3_fixed_ else f"k3 fitted: {k3:.4g} ± {sd:.2g}"
            return None
        # k3 lies within noise of 0: it only bends the unobserved borders (up to 1 px in the corners
        # of the benchmark's images), so hold it at 0 and fit again, unless that moves the intrinsics
        full = {name: getattr(self, name) for name in _FIT_STATE}
        full_intrinsics, full_std = self.intrinsics(), dict(self.std_)
        self.k3_fixed_ = True
        self._fit(self.views_, image_size)
        hold, note, warning = k3_decision(full_intrinsics, full_std, self.intrinsics(), s.k3_max_shift)
        if not hold:
            self.k3_fixed_ = False
            for name, value in full.items():
                setattr(self, name, value)
        self.k3_note_ = note
        return warning

    def _fit(self, views: list[BoardDetection], image_size: tuple[int, int]) -> None:
        import cv2

        if len(views) < 3:
            copies = (
                f" ({len(self.duplicates_)} more repeat one of them and count once)"
                if self.duplicates_
                else ""
            )
            raise InputError(
                f"the board was found in {len(views)} distinct photo(s){copies}; calibration needs at "
                "least 3 (10 or more from varied angles is better)",
                field="IMAGES",
                show_value=False,
            )
        flags = cv2.CALIB_FIX_K3 if self.k3_fixed_ else 0
        # the board's points in units of its own size: the estimates do not depend on the unit, but
        # OpenCV's standard deviations do (0 or NaN for a board of micrometres or of kilometres)
        scale = board_scale(views)
        obj = [(v.object_points / scale).astype(np.float32) for v in views]
        img = [v.image_points.astype(np.float32).reshape(-1, 1, 2) for v in views]
        rms, K, d, rvecs, tvecs, std, _, per_view = cv2.calibrateCameraExtended(
            obj, img, image_size, None, None, flags=flags, criteria=(3, 200, 1e-12)
        )
        self.rms_, self.camera_matrix_, self.dist_coeffs_ = float(rms), K, np.asarray(d, float).ravel()[:5]
        self.std_ = dict(zip(INTRINSIC_NAMES, np.asarray(std, float).ravel()[:9].tolist()))
        self.views_, self.rvecs_, self.tvecs_ = views, list(rvecs), [t * scale for t in tvecs]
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
        if self.duplicates_:
            out.append(repeat_warning("", self.duplicates_))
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


_FIT_STATE = (  # what _fit sets: kept aside while --k3 auto tries k3 = 0
    "rms_",
    "camera_matrix_",
    "dist_coeffs_",
    "std_",
    "views_",
    "rvecs_",
    "tvecs_",
    "view_rms_",
    "high_error_",
)


def board_scale(views: Iterable[BoardDetection]) -> float:
    """The largest coordinate of the board's points seen (metres): the unit OpenCV is given them in."""
    return max((float(np.abs(v.object_points).max()) for v in views), default=1.0) or 1.0


def k3_decision(
    full: dict[str, float], std: dict[str, float], held: dict[str, float], max_shift: float
) -> tuple[bool, str, str | None]:
    """Whether ``--k3 auto`` holds an insignificant ``k3`` at 0: ``(hold, note, warning)``.

    ``full`` and ``std`` are the estimates and standard deviations of the fit with ``k3``, ``held``
    those of the fit with ``k3 = 0``. Holding it is kept only where none of ``fx, fy, cx, cy`` moves
    by more than ``max_shift`` of its standard deviation: a coefficient within its noise of 0 that
    still moves the focal length is one the views cannot separate from it, and dropping it would
    change the camera unnoticed. A standard deviation that is 0 or not finite counts any move as
    too far.
    """
    k3, sd = full["k3"], std["k3"]
    shifts = {}
    for name in ("fx", "fy", "cx", "cy"):
        move = held[name] - full[name]
        ok = math.isfinite(std[name]) and std[name] > 0
        shifts[name] = abs(move) / std[name] if ok else (0.0 if move == 0 else math.inf)
    if max(shifts.values()) <= max_shift:
        return True, f"k3 held at 0: {k3:.4g} ± {sd:.2g} is not significant (auto, --k3 fit keeps it)", None
    moves = ", ".join(
        f"{name} {full[name]:.1f} -> {held[name]:.1f} px ({shift:.1f} sd)"
        for name, shift in shifts.items()
        if shift > max_shift
    )
    moved = f"holding it at 0 moves {moves}, more than {max_shift:g} standard deviations of the fit"
    note = f"k3 fitted: {k3:.4g} ± {sd:.2g}, kept although not significant: {moved} (auto, --k3 fix holds it)"
    warning = (
        f"the intrinsics depend on k3, which the views do not pin down: {moved}; add views from varied "
        "angles and distances, with the board near the image's edges and corners"
    )
    return False, note, warning


def unique_views(
    views: Sequence[BoardDetection], tolerance_px: float
) -> tuple[list[BoardDetection], list[tuple[int, int, float]]]:
    """The views less those that repeat an earlier one, and the repeats ``(index, earlier index, px)``.

    A view repeats another where it holds the same board points and each of its corners lies within
    ``tolerance_px`` of the other's (``px``: the largest distance; 0 for a copy of the same photo): it
    adds no information, and counted twice it would weigh that pose twice.
    """
    kept: list[BoardDetection] = []
    kept_at: list[int] = []
    groups: dict[bytes, list[int]] = {}  # board points -> positions in kept
    repeats = []
    for i, view in enumerate(views):
        key = np.ascontiguousarray(view.object_points, dtype=np.float64).tobytes()
        group = groups.setdefault(key, [])
        if group:
            seen = np.stack([kept[k].image_points for k in group])
            far = np.linalg.norm(seen - view.image_points, axis=2).max(axis=1)
            best = int(np.argmin(far))
            if far[best] <= tolerance_px:
                repeats.append((i, kept_at[group[best]], float(far[best])))
                continue
        group.append(len(kept))
        kept.append(view)
        kept_at.append(i)
    return kept, repeats


def repeat_warning(kind: str, repeats: Sequence[tuple[str, str, float]]) -> str:
    """One line naming the photos that repeat another: ``(name, earlier name, px)``."""
    shown = ", ".join(
        f"{a} = {b} ({'identical' if d == 0 else f'within {d:.2g} px'})" for a, b, d in repeats[:5]
    )
    return (
        f"{len(repeats)} {kind + ' ' if kind else ''}photo(s) repeat another (the same corners: a copy, "
        f"or nothing moved) and count once: {shown}{' ...' if len(repeats) > 5 else ''}"
    )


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

    scale = board_scale([view])  # the board in its own size, as in the calibration: t scales back
    obj, img = view.object_points.astype(np.float64) / scale, view.image_points.astype(np.float64)
    _, rvecs, tvecs, errors = cv2.solvePnPGeneric(
        obj, img, camera_matrix, dist_coeffs, flags=cv2.SOLVEPNP_IPPE
    )
    best = int(np.argmin(np.asarray(errors).ravel()))
    rvec, tvec = cv2.solvePnPRefineLM(
        obj, img, camera_matrix, dist_coeffs, rvecs[best].copy(), tvecs[best].copy()
    )
    R, t = cv2.Rodrigues(rvec)[0], tvec.ravel() * scale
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


def _length(metres: float) -> str:
    """``0.75 m``, ``3 cm``, ``30 um``: a length in the unit that reads best."""
    for unit, size in (("m", 1.0), ("cm", 0.01), ("mm", 0.001)):
        if abs(metres) >= size:
            return f"{metres / size:.3g} {unit}"
    return f"{metres / 1e-6:.3g} um"


def mount_warnings(
    mounts: Sequence[MountEstimate], mean: MountEstimate, settings: CalibrationSettings
) -> list[str]:
    """What makes the mount from ``--floor`` implausible: a height no camera is mounted at (most
    often a wrong ``--square``), floor photos that disagree (one mounted camera has one pose: photos
    of the board held up to the camera give one height and tilt each), a pitch or roll no mounted
    camera that sees the floor has."""
    s, out = settings, []
    low, high = s.mount_height_range
    if not low <= mean.height <= high:
        out.append(
            f"the mount height {_length(mean.height)} lies outside {_length(low)} - {_length(high)}: "
            "check --square (the side of one printed square, with its unit) and --board-thickness"
        )
    heights = np.array([m.height for m in mounts])
    pitches, rolls = (np.degrees([getattr(m, a) for m in mounts]) for a in ("pitch", "roll"))
    spread = []
    if len(mounts) > 1 and heights.std() > s.max_mount_spread * abs(mean.height):
        spread.append(f"heights {_length(heights.min())} to {_length(heights.max())}")
    for name, values in (("pitch", pitches), ("roll", rolls)):
        if len(mounts) > 1 and values.std() > s.max_angle_spread:
            spread.append(f"{name} {values.min():.1f} to {values.max():.1f} deg")
    if spread:
        out.append(
            f"the {len(mounts)} floor photos disagree ({', '.join(spread)}), but one mounted camera has "
            "one height and tilt: --floor takes photos of the board lying flat on the floor, from the "
            "camera as mounted, which did not move"
        )
    pitch, roll = math.degrees(mean.pitch), math.degrees(mean.roll)
    lo, hi = s.pitch_range
    if not lo <= pitch <= hi:
        out.append(
            f"the mount's pitch {pitch:.1f} deg lies outside [{lo:g}, {hi:g}] deg, implausible for a "
            "mounted camera that sees the landmarks: is the board lying flat on the floor, not held "
            "up to the camera?"
        )
    if abs(roll) > s.max_roll:
        out.append(
            f"the mount's roll {roll:.1f} deg exceeds {s.max_roll:g} deg; the camera file holds no roll: "
            "level the camera, or check that the board lies flat on the floor"
        )
    return out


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
