"""What ``lwb report`` needs: :class:`ReportSettings`, a leaf that the pipeline and the report's sections
both read (:func:`workbench.app.pipeline.run_report` measures with it; the page shows it)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from workbench.core.config import require
from workbench.core.detection.decode import CONF


@dataclass(frozen=True)
class ReportSettings:
    """What ``lwb report`` needs.

    Parameters
    ----------
    annotations : Path
        The truth boxes (a VOC folder, YOLO, COCO): the images detected on and the boxes they are
        scored and localized against.
    truth : Path
        Truth poses CSV (``image, x, y[, heading_deg]``, site units); every annotated image needs one.
    site : str
        Site file or preset name.
    camera : str
        Camera file or preset name (with a calibration section, if any).
    out : Path
        The report folder (``report.html``, tables, figures), built beside and renamed in: a rerun
        replaces only its own earlier report.
    model : Path or None, default=None
        The detector (ONNX, or a ``.pt`` checkpoint). None only when :func:`run_report` is given the
        detections (and their class names).
    images : Path or None, default=None
        Image folder (images matched by file name); None when the annotations locate their images.
    solvers : str, default="all"
        Comma list of solver names, or ``"all"``.
    primary : str, default="ransac"
        The solver of the headline figures, the sample maps and the error heat map; one of ``solvers``.
    conf : float, default=CONF
        The score at which precision, recall and the box metrics are reported (mAP uses every score).
    sample_maps : int, default=4
        Sample pose maps drawn: the images of median, lower-quartile, worst and upper-quartile error,
        in that order; 0 draws none.
    min_landmarks : int, default=2
        The success rate counts the images that see at least this many whole (uncut) landmarks
        (``localized_all`` counts every image). 2, as the demo's localized-share goal counts them
        (benchmarks/demo_pipeline.py).
    sigma_h : float, default=1.0
        The detector's box-height noise, fixed part (px). The four noise terms weight and gate the
        detector's boxes in the solvers; truth boxes keep 1 px. The demo fits them on the validation
        split.
    sigma_h_rel : float, default=0.0
        The detector's box-height noise as a fraction of the box height (added as ``hypot``).
    sigma_u : float, default=1.0
        The detector's box-centre noise, fixed part (px).
    sigma_u_rel : float, default=0.0
        The detector's box-centre noise as a fraction of the box width.
    border_margin : float, default=8.0
        A detector's box this close to the image border (px) counts as cut. A detector's box of a
        landmark cut at the bottom often ends a few px short of the border; a box counted as cut is
        ranged by its other edge, so counting a whole one costs little, while missing a cut one costs
        a range tens of per cent long. How the demo's detector fares: the box-errors figure and
        gated-reasons table of the report that benchmarks/demo_pipeline.py writes. Truth boxes keep
        the ranging default (1 px).
    progress : bool, default=True
        Show progress bars while detecting and localizing.
    """

    annotations: Path
    truth: Path
    site: str
    camera: str
    out: Path
    model: Path | None = None
    images: Path | None = None
    solvers: str = "all"
    primary: str = "ransac"
    conf: float = CONF
    sample_maps: int = 4
    min_landmarks: int = 2
    # the detector's box noise (px, plus fractions of the box height and width): weights and gates
    # its boxes in the solvers; truth boxes keep 1 px. The demo fits it on the validation split.
    sigma_h: float = 1.0
    sigma_h_rel: float = 0.0
    sigma_u: float = 1.0
    sigma_u_rel: float = 0.0
    # A detector's box of a landmark cut at the bottom often ends a few px short of the border, so a
    # box this close to it counts as cut. A box counted as cut is ranged by its other edge, so counting
    # a whole one costs little; missing a cut one costs a range tens of per cent long. How the demo's
    # detector fares: the box-errors figure and gated-reasons table of the report that
    # benchmarks/demo_pipeline.py writes. Truth boxes keep the ranging default (1 px).
    border_margin: float = 8.0
    progress: bool = True

    def __post_init__(self) -> None:
        require(0 <= self.conf <= 1, "conf", "be in [0, 1]", self.conf)
        for name in ("sigma_h", "sigma_u"):
            require(getattr(self, name) > 0, name, "be positive", getattr(self, name))
        for name in ("sigma_h_rel", "sigma_u_rel"):
            require(getattr(self, name) >= 0, name, "be at least 0", getattr(self, name))
        require(self.border_margin >= 0, "border_margin", "be at least 0", self.border_margin)
        require(self.sample_maps >= 0, "sample_maps", "be at least 0", self.sample_maps)
        require(self.min_landmarks >= 1, "min_landmarks", "be at least 1", self.min_landmarks)
