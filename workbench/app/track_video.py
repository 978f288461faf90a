"""The annotated video of ``lwb track``: each frame's boxes and a map inset with the particle cloud.

The inset is the site's floor plan (outer walls, interior walls with their doors, landmarks as
dots), the particles (when the filter exposes ``particles_``, an ``(N, 3)`` array of x, y,
heading in metres and radians), the estimate as an arrow and its 2-sigma position ellipse.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.errors import WorkbenchError
from workbench.core.site import Site
from workbench.core.walls import solid_segments

VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov", ".mkv", ".avi")  # containers OpenCV writes with the mp4v codec
STATUS_COLOURS = {"tracking": (60, 180, 60), "initializing": (0, 170, 255), "lost": (60, 60, 230)}  # BGR


class MapInset:
    """The floor plan of ``site`` drawn ``width`` pixels wide; :meth:`draw` adds one state."""

    def __init__(self, site: Site, width: int = 240) -> None:
        import cv2

        x0, y0, x1, y1 = site.bounds
        self.scale = (width - 8) / max(x1 - x0, 1e-9)
        self.origin = np.array([x0, y1])
        height = math.ceil((y1 - y0) * self.scale) + 8
        img = np.full((height, width, 3), 255, np.uint8)
        floor = self.px(site.floor)
        cv2.fillPoly(img, [floor], (235, 235, 235))
        cv2.polylines(img, [floor], True, (40, 40, 40), 2)
        for a, b in solid_segments(site.walls):
            cv2.line(img, tuple(self.px(a[None])[0]), tuple(self.px(b[None])[0]), (40, 40, 40), 2)
        for p in self.px(site.positions()):
            cv2.circle(img, tuple(p), 2, (200, 120, 0), -1)
        self.background = img

    def px(self, xy: np.ndarray) -> np.ndarray:
        """Floor points ``(N, 2)`` in metres -> inset pixels (y up on the floor, down in the image)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        p = (xy - self.origin) * [self.scale, -self.scale] + 4
        return np.rint(p).astype(np.int32)

    def draw(self, state: Any, particles: np.ndarray | None) -> np.ndarray:
        import cv2

        img = self.background.copy()
        if particles is not None and len(particles):
            p = self.px(np.asarray(particles)[:, :2])
            h, w = img.shape[:2]
            ok = (p[:, 0] >= 0) & (p[:, 1] >= 0) & (p[:, 0] < w) & (p[:, 1] < h)
            img[p[ok, 1], p[ok, 0]] = (180, 80, 200)
        if np.isfinite([state.x, state.y, state.heading]).all():
            colour = STATUS_COLOURS.get(state.status, (0, 0, 0))
            c = self.px(np.array([[state.x, state.y]]))[0]
            tip = self.px(np.array([[state.x + 0.8 * math.cos(state.heading),
                                     state.y + 0.8 * math.sin(state.heading)]]))[0]
            cov = np.asarray(state.covariance, dtype=float)[:2, :2]
            if np.isfinite(cov).all():
                vals, vecs = np.linalg.eigh(cov)
                axes = tuple(int(max(1, 2 * math.sqrt(max(v, 0)) * self.scale)) for v in vals[::-1])
                angle = -math.degrees(math.atan2(vecs[1, 1], vecs[0, 1]))
                cv2.ellipse(img, tuple(c), axes, angle, 0, 360, colour, 1)
            cv2.arrowedLine(img, tuple(c), tuple(tip), colour, 2, tipLength=0.4)
        return img


class AnnotatedVideo:
    """Writes the annotated frames to ``path`` (MP4), opened at the first frame's size."""

    def __init__(self, path: Path, site: Site, fps: float, localizer: Any = None) -> None:
        self.path, self.fps, self.localizer = path, fps, localizer
        self.inset = MapInset(site)
        self.writer = None

    def __call__(self, frame: Any, state: Any) -> None:
        import cv2

        if frame.image is None:
            return
        img = frame.image.copy()
        if frame.detections is not None:
            for d in frame.detections:
                b = d.box
                cv2.rectangle(img, (int(b.x1), int(b.y1)), (int(b.x2), int(b.y2)), (0, 220, 255), 2)
                cv2.putText(img, f"{d.class_name} {d.score:.2f}", (int(b.x1), max(10, int(b.y1) - 4)),
                            cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 220, 255), 1, cv2.LINE_AA)
        inset = self.inset.draw(state, getattr(self.localizer, "particles_", None))
        h, w = img.shape[:2]
        ih, iw = min(inset.shape[0], h), min(inset.shape[1], w)
        img[:ih, w - iw:] = inset[:ih, :iw]
        label = f"t {state.t:.2f} s  {state.status}"
        cv2.putText(img, label, (6, h - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    STATUS_COLOURS.get(state.status, (255, 255, 255)), 1, cv2.LINE_AA)
        if self.writer is None:
            self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self.writer.isOpened():  # a build of OpenCV without the codec: say so, never exit 0

                raise WorkbenchError(f"--video: OpenCV cannot write {self.path.name!r} (mp4v codec)")
        self.writer.write(img)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()
