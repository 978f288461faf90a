"""The loop of ``lwb autolabel``: each frame of SOURCE, its pose, its projections, its labels.

The images of the kept frames are written into the output folder as the loop goes (a folder's
image is copied as it is; a video's frame is encoded as JPEG), so a long walk never sits in memory.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.core.io_utils import atomic_copy, atomic_write_bytes

from .appearance import applies, crop_vector
from .label import FrameLabels, Label, label_frame
from .poses import GAP, FramePose, WalkPoses
from .project import MapProjector
from .settings import AutolabelSettings

UNSUPPORTED_FRAME = "a projection the detector does not support (--unsupported drop-frame)"
JPEG_QUALITY = 95  # a video's frames, written as images


@dataclass
class FrameResult:
    """What became of one frame: its pose, its labels (kept frames) or its reason (left out)."""

    index: int
    time: float
    name: str
    pose: FramePose
    reason: str | None
    labels: list[Label] = field(default_factory=list)
    unsupported: int = 0
    unexplained: int = 0
    image: str | None = None  # the file written under images/, kept frames only
    size: tuple[int, int] = (0, 0)
    crops: list = field(default_factory=list)  # per label its compared crop (:mod:`.appearance`), or None


def autolabel_frames(frames: Iterable[Any], poses: WalkPoses, projector: MapProjector, detector: Any,
                     settings: AutolabelSettings, build: Path, files: list[Path] | None = None,
                     on_frame: Callable[[], None] | None = None) -> list[FrameResult]:
    """Label each frame of ``frames`` (:class:`~workbench.localize.tracking.inputs.SourceFrame`)."""
    import cv2

    results: list[FrameResult] = []
    used: set[str] = set()  # image names written: two folders' files of one name must not collide
    last_kept = -math.inf
    for f in frames:
        fp = poses.frame_pose(f.index, f.time, f.name, settings)
        res = FrameResult(f.index, f.time, f.name, fp, fp.reason)
        if res.reason is None and f.index - last_kept < settings.min_gap:
            res.reason = GAP
        if res.reason is None:
            found = _labels(f, fp, projector, detector, settings)
            res.labels, res.unsupported, res.unexplained = found.labels, found.unsupported, found.unexplained
            if settings.unsupported == "drop-frame" and found.unsupported:
                res.reason = UNSUPPORTED_FRAME
        if res.reason is None:
            last_kept = f.index
            res.image = _write_image(f, build, files, used, cv2)
            res.size = (f.image.shape[1], f.image.shape[0])
            if applies(detector, settings):
                grey = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY) if f.image.ndim == 3 else f.image
                res.crops = [crop_vector(grey, lb.box) for lb in res.labels]
        results.append(res)
        if on_frame is not None:
            on_frame()
    return results


def _labels(f: Any, fp: FramePose, projector: MapProjector, detector: Any,
            settings: AutolabelSettings) -> FrameLabels:
    import cv2

    projections = projector.project(fp.pose, fp.sigma, fp.heading_sigma)
    detections = None
    if isinstance(detector, FileDetections):
        detections = detector.of(f.index)
    elif detector is not None:
        # a list of one: the torch detector takes only lists, the ONNX one either
        detections = detector.predict([cv2.cvtColor(f.image, cv2.COLOR_BGR2RGB)])[0]
    return label_frame(projections, detections, settings)


class FileDetections:
    """A detections file's boxes by SOURCE frame (``lwb track --detections``' formats and pairing).

    A frame without a line gets no boxes: the labels of a frame the detector never saw are
    unsupported, as they would be where it saw nothing.
    """

    def __init__(self, by_frame: dict[int, Any]) -> None:
        self.by_frame = by_frame
        self.missing = 0

    def of(self, index: int) -> Any:
        from workbench.core.detection import Detections

        line = self.by_frame.get(index)
        if line is None:
            self.missing += 1
            return Detections(class_names=())
        return line.detections


def _write_image(f: Any, build: Path, files: list[Path] | None, used: set[str], cv2: Any) -> str:
    """The frame's image under ``build/images``: a folder's file copied, a video's frame as JPEG."""
    if files is not None:
        src = files[f.index]
        name = src.name if src.name not in used else f"{f.index:06d}_{src.name}"
        used.add(name)
        atomic_copy(src, build / "images" / name)
        return name
    name = f"{f.name}.jpg"
    ok, data = cv2.imencode(".jpg", f.image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RuntimeError(f"OpenCV could not encode frame {f.index} as JPEG")
    atomic_write_bytes(build / "images" / name, data.tobytes())
    return name
