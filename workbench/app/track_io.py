"""What ``lwb track`` reads: frame sources, detections JSON lines, timestamps and odometry CSVs.

Sources: a video file (OpenCV ``VideoCapture``), a folder of images in sorted order, or a camera
index (an integer). Every file error is one :class:`~workbench.core.errors.InputError` naming
the file, the line (``line N``) and the field.

Detections JSON lines (``--detections``): one JSON object per frame, in order::

    {"frame": 0, "image": "f-000000.jpg", "time": 0.0, "width": 640, "height": 480,
     "detections": [{"class_name": "bed", "score": 0.9, "box": [x1, y1, x2, y2]}]}

``frame``, ``image``, ``time``, ``width`` and ``height`` are optional (a line's position is its
frame); boxes are as ``lwb predict`` writes them, and a ``.json`` file in ``lwb predict``'s format
is read too. Timestamps CSV (``--timestamps``): a ``time`` column in seconds, one row per frame
(``frame`` or ``image`` columns are ignored). Odometry CSV (``--odometry``): ``dx, dy, dtheta_deg``
(each row the motion since the row before, in the robot frame: forward, left, counter-clockwise),
or poses ``x, y, heading_deg`` (or ``odom_x, odom_y, odom_heading_deg``) in an odometry frame; a
``frame`` column ties rows to frames, else a ``time`` column (interpolated), else the row order.
Lengths are in the site's units, as every file the workbench reads.
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose
from workbench.core.detection import DetectedBox, Detections
from workbench.core.errors import InputError
from workbench.core.site import Site

MAX_LINE_CHARS = 1_000_000  # a detections line longer than this is not a frame's boxes


@dataclass(frozen=True)
class SourceFrame:
    """One frame of a source: its index, time in seconds, name and image (BGR; None without images)."""

    index: int
    time: float
    name: str
    image: np.ndarray | None = None


# --- frame sources -----------------------------------------------------------------------------


def _open_capture(spec: Any, label: str) -> Any:
    import cv2

    cap = cv2.VideoCapture(spec)
    if not cap.isOpened():
        cap.release()
        raise InputError("cannot be opened as a video or camera by OpenCV", file=label, show_value=False)
    return cap


def _check_video_size(cap: Any, label: str, camera: Camera) -> None:
    import cv2

    from workbench.core.images import max_image_pixels

    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    if w * h > max_image_pixels():
        raise InputError(f"frames of {w} x {h} px exceed the {max_image_pixels():,}-pixel limit", file=label,
                         show_value=False)
    if (w, h) != (0, 0) and (w, h) != tuple(camera.image_size):
        raise InputError(f"frames are {w} x {h} px but the camera file describes {camera.width} x "
                         f"{camera.height}", file=label, show_value=False)


class FrameSource:
    """The frames of SOURCE, in order; ``times`` (seconds per frame) or ``fps`` give their times.

    ``len()`` is the frame count where it is known (a folder, a video's header), else None.
    A camera index is read live: its frames are timed by the clock unless ``times`` are given.
    """

    def __init__(self, spec: str, camera: Camera, *, fps: float | None = None,
                 times: np.ndarray | None = None, times_file: str = "--timestamps",
                 max_frames: int | None = None) -> None:
        self.spec, self.camera, self.times, self.max_frames = spec, camera, times, max_frames
        self.times_file = times_file
        self.kind, self.files, self.count = self._kind(spec)
        self.fps = fps if fps is not None else (self._video_fps() if self.kind == "video" else 30.0)

    def _kind(self, spec: str) -> tuple[str, list[Path], int | None]:
        from workbench.core.images import check_regular_file

        if spec.strip().isdigit():
            return "camera", [], None
        path = Path(spec)
        if path.is_dir():
            from workbench.core.detection.predictions import list_images

            _, files = list_images(path)  # InputError naming the folder when it holds no image
            return "folder", files, len(files)
        if not path.exists():
            raise InputError("not found (give a video file, an image folder or a camera index)", file=path,
                             show_value=False)
        check_regular_file(path, what="video")
        import cv2

        cap = _open_capture(str(path), str(path))
        try:
            _check_video_size(cap, str(path), self.camera)
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        finally:
            cap.release()
        return "video", [path], n if n > 0 else None

    def _video_fps(self) -> float:
        import cv2

        cap = _open_capture(str(self.files[0]), str(self.files[0]))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        cap.release()
        return fps if math.isfinite(fps) and 0 < fps < 1000 else 30.0

    def __len__(self) -> int:
        n = self.count if self.count is not None else (len(self.times) if self.times is not None else 0)
        return min(n, self.max_frames) if self.max_frames else n

    def known_length(self) -> int | None:
        return len(self) if self.count is not None or self.times is not None else self.max_frames

    def time(self, i: int, clock: float | None = None) -> float:
        if self.times is not None:
            if i >= len(self.times):
                raise InputError(f"has {len(self.times)} rows but the source has more frames",
                                 file=self.times_file, show_value=False)
            return float(self.times[i])
        return clock if clock is not None else i / self.fps

    def __iter__(self) -> Iterator[SourceFrame]:
        if self.kind == "folder":
            yield from self._folder()
        else:
            yield from self._capture()

    def _folder(self) -> Iterator[SourceFrame]:
        from workbench.core.images import read_bgr

        for i, path in enumerate(self.files[: len(self)]):
            image = read_bgr(path)  # regular files only, size checked from the header
            if (image.shape[1], image.shape[0]) != tuple(self.camera.image_size):
                raise InputError(f"image is {image.shape[1]} x {image.shape[0]} px but the camera file "
                                 f"describes {self.camera.width} x {self.camera.height}", file=path,
                                 show_value=False)
            yield SourceFrame(i, self.time(i), path.name, image)

    def _capture(self) -> Iterator[SourceFrame]:
        import time

        live = self.kind == "camera"
        label = f"camera {self.spec.strip()}" if live else str(self.files[0])
        cap = _open_capture(int(self.spec) if live else str(self.files[0]), label)
        try:
            if live:
                _check_video_size(cap, label, self.camera)
            t0, i = time.monotonic(), 0
            while not self.max_frames or i < self.max_frames:
                ok, image = cap.read()
                if not ok:
                    break
                clock = time.monotonic() - t0 if live and self.times is None else None
                yield SourceFrame(i, self.time(i, clock), f"frame-{i:06d}", image)
                i += 1
        finally:
            cap.release()


# --- detections JSON lines ---------------------------------------------------------------------


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _box(d: Any, where: str, file: str, site: Site) -> DetectedBox:
    if not isinstance(d, Mapping):
        raise InputError("must be a mapping", file=file, field=where, value=d)
    name = d.get("class_name")
    if not isinstance(name, str):
        raise InputError("must be a class name (a string)", file=file, field=f"{where}.class_name",
                         value=name)
    if name not in site.classes:
        raise InputError(f"is not a landmark class of site {site.name!r} ({', '.join(site.classes)})",
                         file=file, field=f"{where}.class_name", value=name)
    box = d.get("box")
    if not (isinstance(box, list) and len(box) == 4 and all(_number(v) for v in box)):
        raise InputError("must be [x1, y1, x2, y2], four finite numbers", file=file, field=f"{where}.box",
                         value=box)
    score = d.get("score", 1.0)
    if not _number(score):
        raise InputError("must be a finite number", file=file, field=f"{where}.score", value=score)
    return DetectedBox(name, Box.from_array(box), float(score))


@dataclass(frozen=True)
class DetectionLine:
    """One frame of a detections file: its frame index, optional time and name, and its boxes."""

    frame: int
    time: float | None
    name: str
    detections: Detections


def _line(entry: Any, line: int, k: int, file: str, site: Site, camera: Camera) -> DetectionLine:
    where = f"line {line}"
    if not isinstance(entry, Mapping):
        raise InputError("must be a JSON object", file=file, field=where, value=entry)
    frame, t = entry.get("frame", k), entry.get("time")
    if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
        raise InputError("must be a non-negative integer", file=file, field=f"{where}.frame", value=frame)
    if t is not None and not _number(t):
        raise InputError("must be a finite number of seconds", file=file, field=f"{where}.time", value=t)
    for key, size in (("width", camera.width), ("height", camera.height)):
        if key in entry and entry[key] != size:
            raise InputError(f"must be the camera's {key}, {size} px", file=file, field=f"{where}.{key}",
                             value=entry[key])
    name = entry.get("image", entry.get("path", f"frame-{frame:06d}"))
    if not isinstance(name, str):
        raise InputError("must be a string", file=file, field=f"{where}.image", value=name)
    dets = entry.get("detections", [])
    if not isinstance(dets, list):
        raise InputError("must be a list", file=file, field=f"{where}.detections", value=dets)
    found = Detections.from_boxes(_box(d, f"{where}.detections[{j}]", file, site) for j, d in enumerate(dets))
    return DetectionLine(frame, None if t is None else float(t), name, found)


def read_detection_lines(path: str | Path, site: Site, camera: Camera) -> list[DetectionLine]:
    """The frames of a detections JSON-lines file (or an ``lwb predict`` JSON), frame indices increasing."""
    from workbench.core.images import check_regular_file
    from workbench.core.json_input import loads_json

    path = Path(path)
    if not path.exists():
        raise InputError("file not found", file=path, show_value=False)
    check_regular_file(path, what="detections file")
    file = str(path)
    if path.suffix.lower() == ".json":
        from workbench.localize.io import read_detections_json

        frames = read_detections_json(path, site)
        return [DetectionLine(k, None, f.image, f.detections) for k, f in enumerate(frames)]
    lines = []
    with _text(path) as fh:
        for k, text in enumerate(fh):
            if len(text) > MAX_LINE_CHARS:
                raise InputError(f"is longer than {MAX_LINE_CHARS:,} characters", file=file,
                                 field=f"line {k + 1}", show_value=False)
            if text.strip():
                entry = loads_json(text, file=f"{file}: line {k + 1}")
                lines.append(_line(entry, k + 1, len(lines), file, site, camera))
    for a, b in itertools.pairwise(lines):
        if b.frame <= a.frame:
            raise InputError(f"frames must increase (the line before is frame {a.frame})", file=file,
                             field="frame", value=b.frame)
    return lines


class _text:
    """A UTF-8 text file read line by line (a line longer than :data:`MAX_LINE_CHARS` comes in pieces,
    which the readers refuse), every decoding failure one InputError naming it."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> Iterator[str]:
        self.fh = self.path.open(encoding="utf-8-sig", newline="")
        return self._lines()

    def _lines(self) -> Iterator[str]:
        # readline with a limit: a file of one endless line is never read whole into memory
        try:
            while line := self.fh.readline(MAX_LINE_CHARS + 1):
                yield line
        except UnicodeDecodeError as exc:
            raise InputError(f"not UTF-8 text ({exc.reason})", file=self.path, show_value=False) from None

    def __exit__(self, *exc: object) -> None:
        self.fh.close()


# --- CSVs: timestamps and odometry -------------------------------------------------------------


def _rows(path: str | Path, what: str) -> tuple[list[str], list[tuple[int, dict[str, str]]]]:
    from workbench.core.images import check_regular_file

    path = Path(path)
    if not path.exists():
        raise InputError("file not found", file=path, show_value=False)
    check_regular_file(path, what=what)
    with _text(path) as fh:
        reader = csv.DictReader(fh)
        try:
            rows = [(reader.line_num, r) for r in reader]
        except csv.Error as exc:  # a field past csv's size limit, a NUL byte
            raise InputError(f"not a readable CSV ({exc})", file=path, field=f"line {reader.line_num}",
                             show_value=False) from None
        columns = [c.strip() for c in reader.fieldnames or []]
    if not rows:
        raise InputError("has no rows", file=path, show_value=False)
    clean = [(n, {(k or "").strip(): v.strip() if isinstance(v, str) else "" for k, v in r.items()})
             for n, r in rows]
    return columns, clean


def _value(row: Mapping[str, str], key: str, line: int, file: str) -> float:
    text = row.get(key, "")
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise InputError("must be a finite number", file=file, field=f"line {line}: {key}", value=text)
    return v


def read_timestamps(path: str | Path) -> np.ndarray:
    """The ``time`` column of a timestamps CSV (seconds, non-decreasing), one row per frame."""
    file = str(path)
    columns, rows = _rows(path, "timestamps CSV")
    if "time" not in columns:
        raise InputError("needs a 'time' column (seconds)", file=file, field="columns", value=columns)
    times = np.array([_value(r, "time", n, file) for n, r in rows])
    back = np.flatnonzero(np.diff(times) < 0)
    if back.size:
        n = rows[int(back[0]) + 1][0]
        raise InputError("times must not decrease", file=file, field=f"line {n}: time",
                         value=float(times[back[0] + 1]))
    return times


class Odometry:
    """Odometry poses (metres, radians) keyed by frame or time; :meth:`between` gives a step's motion."""

    def __init__(self, key: np.ndarray, poses: np.ndarray, by: str) -> None:
        self.key, self.poses, self.by = key, poses, by  # poses (N, 3), heading unwrapped

    def pose(self, frame: int, t: float) -> np.ndarray | None:
        k = float(frame) if self.by != "time" else t
        if k < self.key[0] or k > self.key[-1]:
            return None
        return np.array([np.interp(k, self.key, self.poses[:, j]) for j in range(3)])

    def between(self, frame0: int, t0: float, frame1: int, t1: float) -> Pose | None:
        """The motion from frame 0 to frame 1 in the robot frame of frame 0 (None outside the record)."""
        a, b = self.pose(frame0, t0), self.pose(frame1, t1)
        if a is None or b is None:
            return None
        c, s = math.cos(a[2]), math.sin(a[2])
        dx, dy = b[0] - a[0], b[1] - a[1]
        return Pose(c * dx + s * dy, -s * dx + c * dy, float(b[2] - a[2]))


def read_odometry(path: str | Path, site: Site) -> Odometry:
    """An odometry CSV (see the module docstring) in the site's units."""
    from workbench.datasets.synth.odometry import integrate

    file = str(path)
    columns, rows = _rows(path, "odometry CSV")
    u = site.scale
    if {"dx", "dy", "dtheta_deg"} <= set(columns):
        motion = np.array([[_value(r, "dx", n, file) * u, _value(r, "dy", n, file) * u,
                            math.radians(_value(r, "dtheta_deg", n, file))] for n, r in rows])
        poses = integrate(motion)
    else:
        names = next((c for c in (("x", "y", "heading_deg"), ("odom_x", "odom_y", "odom_heading_deg"))
                      if set(c) <= set(columns)), None)
        if names is None:
            raise InputError("needs columns dx, dy, dtheta_deg (motion) or x, y, heading_deg (poses)",
                             file=file, field="columns", value=columns)
        poses = np.array([[_value(r, names[0], n, file) * u, _value(r, names[1], n, file) * u,
                           math.radians(_value(r, names[2], n, file))] for n, r in rows])
    poses[:, 2] = np.unwrap(poses[:, 2])
    by = "frame" if "frame" in columns else "time" if "time" in columns else "row"
    key = (np.array([_value(r, by, n, file) for n, r in rows]) if by != "row"
           else np.arange(len(rows), dtype=float))
    bad = np.flatnonzero(np.diff(key) <= 0)
    if bad.size:
        raise InputError(f"{by}s must increase", file=file, field=f"line {rows[int(bad[0]) + 1][0]}: {by}",
                         value=float(key[bad[0] + 1]))
    return Odometry(key, poses, by)


def detection_times(lines: Sequence[DetectionLine], fps: float, times: np.ndarray | None,
                    times_file: str = "--timestamps") -> np.ndarray:
    """Each detections line's time: ``--timestamps`` rows by frame, else the line's own, else frame / fps."""
    out = np.empty(len(lines))
    for k, ln in enumerate(lines):
        if times is not None:
            if ln.frame >= len(times):
                raise InputError(f"has {len(times)} rows but the detections reach frame {ln.frame}",
                                 file=times_file, show_value=False)
            out[k] = times[ln.frame]
        else:
            out[k] = ln.time if ln.time is not None else ln.frame / fps
    return out
