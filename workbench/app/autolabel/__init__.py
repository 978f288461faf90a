"""Labels from the map: a tracked walk through the site labels its own frames (``lwb autolabel``).

For each frame whose pose (a trajectory: ``lwb track``'s, or any other) is confident enough, every
landmark instance of the site map is projected into the frame and hidden by walls and nearer
landmarks as the synthetic renderer's truth is (:mod:`.project`); a detector, when given, lends a
projection its edges where it sees the same class, and a projection it does not support is flagged
(:mod:`.label`), unless it looks like its instance where the detector did see it (:mod:`.appearance`).
The labelled frames are written as VOC, YOLO and COCO with a confidence per box, with a summary of
the frames kept and left out and a preview (:mod:`.write`), ready for ``lwb train --weights`` to
fine-tune on. :mod:`.evaluate` scores the labels against a rendered walk's
truth.
"""

from .settings import EDGES, UNSUPPORTED, AutolabelSettings

__all__ = ["EDGES", "UNSUPPORTED", "AutolabelSettings"]
