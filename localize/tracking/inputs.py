"""What ``lwb track`` reads: frame sources, detections JSON lines, timestamps and odometry CSVs.

Sources: a video file (OpenCV ``VideoCapture``), a folder of images in sorted order, or a camera
index (an integer). Every file error is one :class:`~workbench.core.errors.InputError` naming
the file, the line (``line N``) and the field.

Detections JSON lines (``--detections``): one JSON object per frame, in order::

    {"frame": 0, "image": "f-000000.jpg", "time": 0.0, "width": 640, "height": 480,
     "detections": [{"class_name": "bed", "score": 0.9, "box": [x1, y1, x2, y2]}]}

``frame``, ``image``, ``time``, ``width`` and ``height`` are optional (a line's position is its
frame); boxes are as ``lwb predict`` writes them, and a ``.json`` file in ``lwb predict``'s format
is read too. A box has a positive size and lies inside the camera's image, a score is in [0, 1],
frames and times increase, and a file without a frame is refused. With a SOURCE folder a line
belongs to the image it names (else to its frame's image); a named image the folder lacks, or a
frame past its last image, is an error. Timestamps CSV (``--timestamps``): a ``time`` column in
seconds, increasing, one row per frame (``frame`` or ``image`` columns are ignored).
Odometry CSV (``--odometry``): ``dx, dy, dtheta_deg``
(each row the motion since the row before, in the robot frame: forward, left, counter-clockwise),
or poses ``x, y, heading_deg`` (or ``odom_x, odom_y, odom_heading_deg``) in an odometry frame; a
``frame`` column ties rows to frames, else a ``time`` column (interpolated), else the row order.
Lengths are in the site's units, as every file the workbench reads. A column given twice, numbers
that are not finite or lie past the bounds below (:data:`MAX_ODOMETRY_M`, :data:`MAX_SECONDS`...)
are refused naming the line and the column.
"""

from __future__ import annotations

import csv
import itertools
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose
from workbench.core.config import finite_number
from workbench.core.detection import DetectedBox, Detections
from workbench.core.detection.predictions import list_images
from workbench.core.errors import InputError
from workbench.core.images import check_regular_file, max_image_pixels, read_bgr
from workbench.core.json_input import loads_json
from workbench.core.site import Site
from workbench.datasets.synth.odometry import integrate
from workbench.localize.io import read_detections_json

MAX_LINE_CHARS = 1_000_000  # a detections line longer than this is not a frame's boxes
MAX_FRAME = 10**9  # frame indices stop below this: 3 years of frames at 10 per second
MAX_SECONDS = 1e10  # times lie within this many seconds of zero (a Unix time in seconds does)
MAX_ODOMETRY_M = 1e6  # odometry lengths (positions in its frame, steps) within 1,000 km
MAX_ODOMETRY_DEG = 1e6  # odometry angles within about 2,800 turns (a heading summed over a long run)
MAX_CAMERA_INDEX = 9999  # OpenCV's camera indices (an API's offset plus the device number) stay below
SCORE_RANGE = (0.0, 1.0)
BOX_SLACK_PX = 1.0  # a box may overshoot the image by this much (a detector's rounding at the edge)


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
        self.root = Path(spec)
        self.kind, self.files, self.count = self._kind(spec)
        self.fps = fps if fps is not None else (self._video_fps() if self.kind == "video" else 30.0)

    def _kind(self, spec: str) -> tuple[str, list[Path], int | None]:
        if re.fullmatch(r"[0-9]+", spec.strip()):
            if len(spec.strip()) > 4 or int(spec) > MAX_CAMERA_INDEX:
                raise InputError(f"a camera index must lie in 0..{MAX_CAMERA_INDEX}", field="SOURCE",
                                 value=spec.strip())
            return "camera", [], None
        path = Path(spec)
        if path.is_dir():
            self.root, files = list_images(path)  # InputError naming the folder when it holds no image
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


def check_box(box: Sequence[float], score: float, where: str, file: str, camera: Camera) -> None:
    """A detection's box is ``[x1, y1, x2, y2]`` of positive size inside the camera's image (within
    :data:`BOX_SLACK_PX`) and its score a confidence in [0, 1]: anything else is no detector's output,
    and one box at 1e300 turned every later pose of the track into NaN."""
    x1, y1, x2, y2 = (float(v) for v in box)
    if not (x1 < x2 and y1 < y2):
        raise InputError("must have x1 < x2 and y1 < y2 (a box of positive size)", file=file,
                         field=f"{where}.box", value=[float(v) for v in box])
    w, h, e = camera.width, camera.height, BOX_SLACK_PX
    if not (-e <= x1 and -e <= y1 and x2 <= w + e and y2 <= h + e):
        raise InputError(f"must lie inside the camera's {w} x {h} image", file=file, field=f"{where}.box",
                         value=[float(v) for v in box])
    lo, hi = SCORE_RANGE
    if not lo <= score <= hi:
        raise InputError(f"must be a confidence in [{lo:g}, {hi:g}]", file=file, field=f"{where}.score",
                         value=score)


def _box(d: Any, where: str, file: str, site: Site, camera: Camera) -> DetectedBox:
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
    if not (isinstance(box, list) and len(box) == 4 and all(finite_number(v) for v in box)):
        raise InputError("must be [x1, y1, x2, y2], four finite numbers", file=file, field=f"{where}.box",
                         value=box)
    score = d.get("score", 1.0)
    if not finite_number(score):
        raise InputError("must be a finite number", file=file, field=f"{where}.score", value=score)
    check_box(box, float(score), where, file, camera)
    return DetectedBox(name, Box.from_array(box), float(score))


@dataclass(frozen=True)
class DetectionLine:
    """One frame of a detections file: its frame index, optional time and name, and its boxes.

    ``image`` is the image the line names (None when it names none): with a SOURCE folder the
    line belongs to that image, wherever it lies in the folder's order.
    """

    frame: int
    time: float | None
    name: str
    detections: Detections
    image: str | None = None
    where: str = ""  # where it stands in its file, for messages: "line 3" (a JSON's entry: "[2]")


def _frame_index(frame: Any, field: str, file: str) -> int:
    if isinstance(frame, bool) or not isinstance(frame, int) or not 0 <= frame < MAX_FRAME:
        raise InputError(f"must be a non-negative integer below {MAX_FRAME:,}", file=file, field=field,
                         value=frame)
    return frame


def _seconds(t: Any, field: str, file: str) -> float:
    if not finite_number(t) or abs(t) > MAX_SECONDS:
        raise InputError(f"must be a finite number of seconds within ±{MAX_SECONDS:.0e}", file=file,
                         field=field, value=t)
    return float(t)


def _line_boxes(entry: Mapping[str, Any], where: str, file: str) -> list[Any]:
    """A line's boxes: its ``detections`` list, or, for a line of ``lwb synth``'s groundtruth.jsonl, its
    annotated landmarks as boxes of score 1 (tracking from perfect boxes). A line with neither is refused:
    read as a frame without boxes, a file of another kind would track nothing without a word."""
    if "detections" in entry:
        dets = entry["detections"]
        if not isinstance(dets, list):
            raise InputError("must be a list", file=file, field=f"{where}.detections", value=dets)
        return dets
    truth = entry.get("landmarks")
    if not isinstance(truth, list):
        raise InputError("has no 'detections' list (one line per frame: {\"frame\": 0, \"detections\": "
                         "[...]})", file=file, field=where, value=entry)
    return [{"class_name": lm.get("class"), "box": lm["box"], "score": 1.0} for lm in truth
            if isinstance(lm, Mapping) and lm.get("annotated") and lm.get("box") is not None]


def _line(entry: Any, line: int, k: int, file: str, site: Site, camera: Camera) -> DetectionLine:
    where = f"line {line}"
    if not isinstance(entry, Mapping):
        raise InputError("must be a JSON object", file=file, field=where, value=entry)
    frame = _frame_index(entry.get("frame", k), f"{where}.frame", file)
    t = entry.get("time")
    t = None if t is None else _seconds(t, f"{where}.time", file)
    for key, size in (("width", camera.width), ("height", camera.height)):
        if key in entry and entry[key] != size:
            raise InputError(f"must be the camera's {key}, {size} px", file=file, field=f"{where}.{key}",
                             value=entry[key])
    named = entry.get("image", entry.get("path"))
    if named is not None and not (isinstance(named, str) and named.strip()):
        raise InputError("must be an image name (a string)", file=file, field=f"{where}.image", value=named)
    dets = _line_boxes(entry, where, file)
    found = Detections.from_boxes(_box(d, f"{where}.detections[{j}]", file, site, camera)
                                  for j, d in enumerate(dets))
    return DetectionLine(frame, t, named or f"frame-{frame:06d}", found, named, where)


def _predict_json(path: Path, site: Site, camera: Camera) -> list[DetectionLine]:
    """An ``lwb predict`` JSON: one entry per image, in order; boxes held to :func:`check_box`."""
    lines = []
    for k, f in enumerate(read_detections_json(path, site)):
        for key, size, want in (("width", f.width, camera.width), ("height", f.height, camera.height)):
            if size is not None and size != want:
                raise InputError(f"must be the camera's {key}, {want} px", file=str(path),
                                 field=f"[{k}].{key}", value=size)
        for j, (box, score) in enumerate(zip(f.detections.boxes, f.detections.scores)):
            check_box(box, float(score), f"[{k}].detections[{j}]", str(path), camera)
        lines.append(DetectionLine(k, None, f.image, f.detections, f.image, f"[{k}]"))
    return lines


def read_detection_lines(path: str | Path, site: Site, camera: Camera) -> list[DetectionLine]:
    """The frames of a detections JSON-lines file (or an ``lwb predict`` JSON), frame indices increasing.

    A file without a single frame is refused: tracking nothing would write an empty trajectory.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("file not found", file=path, show_value=False)
    check_regular_file(path, what="detections file")
    file = str(path)
    if path.suffix.lower() == ".json":
        lines = _predict_json(path, site, camera)
    else:
        lines = []
        with _text(path) as fh:
            for k, text in enumerate(fh):
                if len(text) > MAX_LINE_CHARS:
                    raise InputError(f"is longer than {MAX_LINE_CHARS:,} characters", file=file,
                                     field=f"line {k + 1}", show_value=False)
                if text.strip():
                    entry = loads_json(text, file=f"{file}: line {k + 1}")
                    lines.append(_line(entry, k + 1, len(lines), file, site, camera))
    if not lines:
        raise InputError("holds no frames (one JSON object per frame: {\"frame\", \"detections\": [...]})",
                         file=file, show_value=False)
    for a, b in itertools.pairwise(lines):
        if b.frame <= a.frame:
            raise InputError(f"frames must increase (the line before is frame {a.frame})", file=file,
                             field=f"{where_of(b)}.frame", value=b.frame)
    return lines


def pair_with_folder(lines: Sequence[DetectionLine], files: Sequence[Path], root: Path, file: str,
                     source: str = "SOURCE") -> dict[int, DetectionLine]:
    """Each line's image index in the folder ``files`` (under ``root``): the image it names (its path
    under the folder or, when that is unique there, its file name), else its frame.

    A named image that is not in the folder, two lines of one image, and a frame past the folder's
    last image are errors: read on, they would pair boxes with the wrong image, or drop them unsaid.
    """
    by_path = {f.relative_to(root).as_posix(): i for i, f in enumerate(files)}
    by_name: dict[str, int | None] = {}
    for i, f in enumerate(files):
        by_name[f.name] = None if f.name in by_name else i  # None: the name is not unique
    out: dict[int, DetectionLine] = {}
    for ln in lines:
        where = where_of(ln)
        if ln.image is not None:
            named = ln.image.strip().replace("\\", "/").removeprefix("./")
            i = by_path.get(named, by_name.get(Path(named).name))
            if i is None:
                raise InputError(f"names an image that is not in the {source} folder ({len(files)} images; "
                                 "or a name not unique there)", file=file, field=f"{where}.image",
                                 value=ln.image)
        elif ln.frame >= len(files):
            raise InputError(f"is past the end of the {source} folder ({len(files)} images)", file=file,
                             field=f"{where}.frame", value=ln.frame)
        else:
            i = ln.frame
        if i in out:
            raise InputError(f"pairs with image {files[i].name!r}, as {where_of(out[i])} does", file=file,
                             field=where, value=ln.image if ln.image is not None else ln.frame)
        out[i] = ln
    return out


def where_of(ln: DetectionLine) -> str:
    return ln.where or f"frame {ln.frame}"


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
    twice = next((c for i, c in enumerate(columns) if c in columns[:i]), None)
    if twice is not None:  # csv.DictReader keeps the last of two equal names: the first would be lost
        raise InputError(f"column {twice!r} is given twice", file=path, field="columns",
                         value=", ".join(columns))
    if not rows:
        raise InputError("has no rows", file=path, show_value=False)
    clean = [(n, {(k or "").strip(): v.strip() if isinstance(v, str) else "" for k, v in r.items()})
             for n, r in rows]
    return columns, clean


def _value(row: Mapping[str, str], key: str, line: int, file: str, limit: float = math.inf,
           what: str = "") -> float:
    """The number in ``row[key]``: finite, and within ``±limit`` (``what`` says in what unit)."""
    text = row.get(key, "")
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise InputError("must be a finite number", file=file, field=f"line {line}: {key}", value=text)
    if abs(v) > limit:
        raise InputError(f"must lie within ±{limit:.0e}{what}", file=file, field=f"line {line}: {key}",
                         value=text)
    return v


def _increasing(key: np.ndarray, rows: Sequence[tuple[int, Mapping[str, str]]], column: str, file: str,
                what: str) -> None:
    bad = np.flatnonzero(np.diff(key) <= 0)
    if bad.size:
        n = rows[int(bad[0]) + 1][0]
        word = "repeats" if key[bad[0] + 1] == key[bad[0]] else "goes back from"
        raise InputError(f"{what} must increase (this row {word} the row before's {key[bad[0]]:g})",
                         file=file, field=f"line {n}: {column}", value=rows[int(bad[0]) + 1][1][column])


def read_timestamps(path: str | Path) -> np.ndarray:
    """The ``time`` column of a timestamps CSV (seconds, increasing), one row per frame.

    Two frames at one time or a time that goes back are refused (which frame came first?); a long
    gap (an hour, a day) is kept: the filter predicts across it in one step.
    """
    file = str(path)
    columns, rows = _rows(path, "timestamps CSV")
    if "time" not in columns:
        raise InputError("needs a 'time' column (seconds)", file=file, field="columns", value=columns)
    times = np.array([_value(r, "time", n, file, MAX_SECONDS, " seconds") for n, r in rows])
    _increasing(times, rows, "time", file, "times")
    return times


class Odometry:
    """Odometry poses (metres, radians) keyed by frame or time; :meth:`between` gives a step's motion."""

    def __init__(self, key: np.ndarray, poses: np.ndarray, by: str, file: str = "--odometry") -> None:
        self.key, self.poses, self.by = key, poses, by  # poses (N, 3), heading unwrapped
        self.file = file

    def covers(self, frame: int, t: float) -> bool:
        """Whether the record reaches this frame (or time)."""
        k = float(frame) if self.by != "time" else t
        return bool(self.key[0] <= k <= self.key[-1])

    def pose(self, frame: int, t: float) -> np.ndarray | None:
        if not self.covers(frame, t):
            return None
        k = float(frame) if self.by != "time" else t
        return np.array([np.interp(k, self.key, self.poses[:, j]) for j in range(3)])

    def between(self, frame0: int, t0: float, frame1: int, t1: float) -> Pose | None:
        """The motion from frame 0 to frame 1 in the robot frame of frame 0 (None outside the record)."""
        a, b = self.pose(frame0, t0), self.pose(frame1, t1)
        if a is None or b is None:
            return None
        c, s = math.cos(a[2]), math.sin(a[2])
        dx, dy = b[0] - a[0], b[1] - a[1]
        return Pose(c * dx + s * dy, -s * dx + c * dy, float(b[2] - a[2]))

    def span(self) -> str:
        """The record's extent, for messages: ``frames 0..59`` or ``times 0..5.9 s``."""
        lo, hi = float(self.key[0]), float(self.key[-1])
        return f"times {lo:g}..{hi:g} s" if self.by == "time" else f"frames {lo:g}..{hi:g}"


def read_odometry(path: str | Path, site: Site) -> Odometry:
    """An odometry CSV (see the module docstring) in the site's units.

    Lengths beyond :data:`MAX_ODOMETRY_M` and angles beyond :data:`MAX_ODOMETRY_DEG` are refused
    (a dx of 1e154 overflowed the motion model); a step too long for its time is the filter's
    ``max_speed`` to judge, as :func:`workbench.localize.tracking.tracker.run_track` does.
    """
    file = str(path)
    columns, rows = _rows(path, "odometry CSV")
    u = site.scale
    metres, degrees = MAX_ODOMETRY_M / u, MAX_ODOMETRY_DEG
    if {"dx", "dy", "dtheta_deg"} <= set(columns):
        names = ("dx", "dy", "dtheta_deg")
        relative = True
    else:
        names = next((c for c in (("x", "y", "heading_deg"), ("odom_x", "odom_y", "odom_heading_deg"))
                      if set(c) <= set(columns)), None)
        if names is None:
            raise InputError("needs columns dx, dy, dtheta_deg (motion) or x, y, heading_deg (poses)",
                             file=file, field="columns", value=columns)
        relative = False
    unit = f" {site.units}" if site.units else ""
    values = np.array([[_value(r, names[0], n, file, metres, unit) * u,
                        _value(r, names[1], n, file, metres, unit) * u,
                        math.radians(_value(r, names[2], n, file, degrees, " degrees"))] for n, r in rows])
    poses = integrate(values) if relative else values
    poses[:, 2] = np.unwrap(poses[:, 2])
    by = "frame" if "frame" in columns else "time" if "time" in columns else "row"
    if by == "frame":
        key = np.array([_odometry_frame(r, n, file) for n, r in rows], dtype=float)
    elif by == "time":
        key = np.array([_value(r, "time", n, file, MAX_SECONDS, " seconds") for n, r in rows])
    else:
        key = np.arange(len(rows), dtype=float)
    if by != "row":
        _increasing(key, rows, by, file, f"{by}s")
    return Odometry(key, poses, by, file)


def _odometry_frame(row: Mapping[str, str], line: int, file: str) -> int:
    v = _value(row, "frame", line, file)
    if not (v.is_integer() and 0 <= v < MAX_FRAME):
        raise InputError(f"must be a non-negative integer below {MAX_FRAME:,}", file=file,
                         field=f"line {line}: frame",
                         value=row.get("frame"))
    return int(v)


def detection_times(lines: Sequence[DetectionLine], fps: float, times: np.ndarray | None,
                    times_file: str = "--timestamps", file: str = "--detections") -> np.ndarray:
    """Each detections line's time: ``--timestamps`` rows by frame, else the line's own, else frame / fps.

    The lines' own times must increase with their frames (the filter cannot step back in time).
    """
    out = np.empty(len(lines))
    for k, ln in enumerate(lines):
        if times is not None:
            if ln.frame >= len(times):
                raise InputError(f"has {len(times)} rows but the detections reach frame {ln.frame}",
                                 file=times_file, show_value=False)
            out[k] = times[ln.frame]
        else:
            out[k] = ln.time if ln.time is not None else ln.frame / fps
        if k and out[k] <= out[k - 1]:
            raise InputError(f"times must increase with the frames (the line before is at {out[k - 1]:g} s)",
                             file=file, field=f"{where_of(ln)}.time", value=float(out[k]))
    return out


def check_odometry_meets(odometry: Odometry, frames: Sequence[int], times: Sequence[float]) -> None:
    """Refuse odometry whose record reaches no step of the tracked frames (both ends of a step inside
    it): it was ignored without a word. A partial overlap runs, and the summary counts the steps
    left without odometry."""
    inside = [odometry.covers(f, float(t)) for f, t in zip(frames, times)]
    if len(inside) < 2 or any(a and b for a, b in itertools.pairwise(inside)):
        return
    tracked = (f"times {float(times[0]):g}..{float(times[-1]):g} s" if odometry.by == "time"
               else f"frames {frames[0]}..{frames[-1]}")
    raise InputError(f"its {odometry.span()} never meet the tracked {tracked}: no step would get odometry",
                     file=odometry.file, field="rows" if odometry.by == "row" else odometry.by,
                     show_value=False)
