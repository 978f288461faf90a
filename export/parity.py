"""Parity: does the exported model predict what the torch model predicted?

Three checks, each against a tolerance, collected in a :class:`ParityReport`:

* raw outputs, onnxruntime against torch on the same letterboxed batch: max ``|diff|`` <= 1e-4;
* detections, :class:`~workbench.export.runtime.OnnxDetector` against ``TorchDetector`` on the same
  images: the same detections (class by class), boxes within 0.01 px, scores within 1e-4. A detection
  whose score lies within the score tolerance of ``conf`` may be kept by one and not the other; it is
  counted as ``borderline``, not as a mismatch;
* a second client: OpenCV DNN (``cv2.dnn.readNetFromONNX``) on the raw graph, within 1e-3 of
  onnxruntime; when OpenCV cannot read or run the graph, the report says why (the operator it names).

torch is imported only by the functions that run the torch model.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.config import require, require_choice
from workbench.core.detection import Detections
from workbench.core.detection.decode import DecodeSettings
from workbench.core.detection.letterbox import read_rgb
from workbench.training.predict import TorchDetector

from .runtime import OnnxDetector

RAW_ATOL = 1e-4
BOX_ATOL = 0.01
SCORE_ATOL = 1e-4
OPENCV_ATOL = 1e-3


@dataclass
class ParityReport:
    """The figures of a parity run; ``passed`` when every check that ran is within its tolerance."""

    images: int = 0
    source: str = ""
    conf: float = 0.0
    raw_max_abs: float | None = None
    detections_torch: int = 0
    detections_onnx: int = 0
    matched: int = 0
    mismatched: int = 0
    borderline: int = 0
    box_max_abs: float = 0.0
    score_max_abs: float = 0.0
    opencv: dict[str, Any] = field(default_factory=dict)
    tolerances: dict[str, float] = field(
        default_factory=lambda: {
            "raw": RAW_ATOL,
            "box_px": BOX_ATOL,
            "score": SCORE_ATOL,
            "opencv": OPENCV_ATOL,
        }
    )

    @property
    def passed(self) -> bool:
        t = self.tolerances
        ok = self.mismatched == 0 and self.box_max_abs <= t["box_px"] and self.score_max_abs <= t["score"]
        if self.raw_max_abs is not None:
            ok = ok and self.raw_max_abs <= t["raw"]
        return ok

    @property
    def opencv_passed(self) -> bool | None:
        return None if not self.opencv else bool(self.opencv.get("ok"))

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "passed": self.passed, "opencv_passed": self.opencv_passed}

    def lines(self) -> list[str]:
        t = self.tolerances
        out = [
            f"parity on {self.images} images ({self.source}), detections at conf {self.conf:.4g}: "
            f"{'PASSED' if self.passed else 'FAILED'}"
        ]
        if self.raw_max_abs is not None:
            out.append(
                f"  raw output max |onnxruntime - torch| {self.raw_max_abs:.2e} (tolerance {t['raw']:g})"
            )
        out.append(
            f"  detections: torch {self.detections_torch}, onnxruntime {self.detections_onnx}, matched "
            f"{self.matched}, mismatched {self.mismatched}, borderline {self.borderline}; box max |diff| "
            f"{self.box_max_abs:.2e} px (tolerance {t['box_px']:g}), score {self.score_max_abs:.2e} "
            f"(tolerance {t['score']:g})"
        )
        if self.opencv:
            cv = self.opencv
            if cv.get("max_abs") is not None:
                out.append(
                    f"  OpenCV DNN {cv['version']}: max |opencv - onnxruntime| {cv['max_abs']:.2e} "
                    f"(tolerance {t['opencv']:g}): {'ok' if cv['ok'] else 'FAILED'}"
                )
            else:
                out.append(f"  OpenCV DNN {cv.get('version')}: cannot run the model: {cv.get('error')}")
        return out


# --------------------------------------------------------------------------------------------
# Sample images
# --------------------------------------------------------------------------------------------


def synthetic_images(n: int = 4, *, seed: int = 0) -> list[np.ndarray]:
    """``n`` RGB noise images of mixed aspect with a few flat rectangles (structure for the detector)."""
    rng = np.random.default_rng(seed)
    sizes = [(480, 640), (640, 480), (320, 320), (300, 500), (720, 1280)]
    out = []
    for i in range(n):
        h, w = sizes[i % len(sizes)]
        img = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
        for _ in range(int(rng.integers(1, 4))):
            bw, bh = int(rng.integers(w // 8, w // 2)), int(rng.integers(h // 8, h // 2))
            x, y = int(rng.integers(0, w - bw)), int(rng.integers(0, h - bh))
            img[y : y + bh, x : x + bw] = rng.integers(0, 256, size=3, dtype=np.uint8)
        out.append(img)
    return out


def dataset_images(dataset: Any, n: int = 4, *, seed: int = 0) -> list[np.ndarray]:
    """``n`` images of a :class:`~workbench.core.annotations.Dataset`, chosen with ``seed``, as RGB."""
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(dataset.images), size=min(n, len(dataset.images)), replace=False)
    return [
        read_rgb(str(dataset.image_path(dataset.images[i])), source=dataset.images[i].path)
        for i in sorted(pick)
    ]


# --------------------------------------------------------------------------------------------
# The checks
# --------------------------------------------------------------------------------------------


def torch_raw(model: Any, x: np.ndarray) -> np.ndarray:
    """The torch model's raw output on a float32 batch ``(B, 3, S, S)`` (CPU, eval mode)."""
    import torch

    model = model.eval().to("cpu")
    with torch.inference_mode():
        return model(torch.from_numpy(x)).numpy()


def ort_output(path: str | Path, x: np.ndarray) -> np.ndarray:
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return sess.run(None, {sess.get_inputs()[0].name: x})[0]


def opencv_output(path: str | Path, x: np.ndarray, reference: np.ndarray) -> dict[str, Any]:
    """Run the raw graph in OpenCV DNN; ``{"ok", "max_abs", "error", "operator", "version"}``."""
    import cv2

    info: dict[str, Any] = {
        "version": cv2.__version__,
        "ok": False,
        "max_abs": None,
        "error": None,
        "operator": None,
    }
    try:
        net = cv2.dnn.readNetFromONNX(str(path))
        net.setInput(x)
        out = np.asarray(net.forward())
    except cv2.error as exc:
        msg = " ".join(str(exc).split())
        info["error"] = msg[-300:]
        op = re.search(r"(?:layer|node|type|operator)[^A-Za-z]*([A-Z][A-Za-z0-9]+)", msg)
        info["operator"] = op.group(1) if op else None
        return info
    if out.shape != reference.shape:
        info["error"] = f"output shape {out.shape} differs from onnxruntime's {reference.shape}"
        return info
    info["max_abs"] = float(np.abs(out.astype(np.float64) - reference).max())
    info["ok"] = info["max_abs"] <= OPENCV_ATOL
    return info


def match_detections(
    a: Detections, b: Detections, *, conf: float, score_atol: float = SCORE_ATOL
) -> dict[str, Any]:
    """Pair the detections of two detectors on one image, class by class, nearest box first.

    Returns counts (matched, mismatched, borderline) and the max box and score differences of the pairs.
    """
    out = {"matched": 0, "mismatched": 0, "borderline": 0, "box": 0.0, "score": 0.0}
    used = np.zeros(len(b), dtype=bool)
    for i in np.argsort(-a.scores, kind="stable"):
        cand = np.nonzero((b.class_ids == a.class_ids[i]) & ~used)[0]
        if cand.size:
            d = np.abs(b.boxes[cand] - a.boxes[i]).max(axis=1) + np.abs(b.scores[cand] - a.scores[i])
            j = cand[int(d.argmin())]
            if np.abs(b.boxes[j] - a.boxes[i]).max() <= 10 * BOX_ATOL + 1.0:
                used[j] = True
                out["matched"] += 1
                out["box"] = max(out["box"], float(np.abs(b.boxes[j] - a.boxes[i]).max()))
                out["score"] = max(out["score"], float(abs(b.scores[j] - a.scores[i])))
                continue
        out["borderline" if a.scores[i] < conf + score_atol else "mismatched"] += 1
    for j in np.nonzero(~used)[0]:
        out["borderline" if b.scores[j] < conf + score_atol else "mismatched"] += 1
    return out


@dataclass(frozen=True)
class ParitySettings:
    """What :func:`check_parity` compares, and at which thresholds.

    Parameters
    ----------
    classes : tuple of str
        The model's classes, in order.
    imgsz : int
        The model's input side, a multiple of 32.
    decode : str, default="nms"
        ``"nms"`` or ``"unique"``, as the exported model decodes.
    conf : float, default=0.05
        The score at which detections are compared (lowered for a model that scores lower, not
        below ``min_conf``).
    iou : float, default=0.6
        NMS IoU threshold.
    max_det : int, default=100
        At most this many detections per image.
    opencv : bool, default=True
        Also run the raw graph through OpenCV DNN as a second client.
    min_conf : float, default=0.001
        The threshold baked into a decoding graph: ``conf`` is never lowered below it.
    merge : bool, default=True
        Box merging, as the exported model does it.
    """

    classes: tuple[str, ...]
    imgsz: int
    decode: str = "nms"
    conf: float = 0.05
    iou: float = 0.6
    max_det: int = 100
    opencv: bool = True
    min_conf: float = 0.001
    merge: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "classes", tuple(self.classes))
        require(len(self.classes) >= 1, "classes", "name at least one class", self.classes)
        require(self.imgsz >= 32 and self.imgsz % 32 == 0, "imgsz", "be a multiple of 32", self.imgsz)
        require_choice(self.decode, "decode", ("nms", "unique"))
        require(0 <= self.conf <= 1, "conf", "be in [0, 1]", self.conf)
        require(0 < self.iou <= 1, "iou", "be in (0, 1]", self.iou)
        require(self.max_det >= 1, "max_det", "be at least 1", self.max_det)
        require(0 <= self.min_conf <= 1, "min_conf", "be in [0, 1]", self.min_conf)


def check_parity(
    torch_model: Any,
    onnx_path: str | Path,
    images: Sequence[np.ndarray],
    settings: ParitySettings,
    *,
    raw_onnx: str | Path | None = None,
    source: str = "",
) -> ParityReport:
    """Compare an exported model with its torch model on ``images`` (RGB arrays).

    ``raw_onnx``: the raw graph, for the raw-output and OpenCV checks when ``onnx_path`` decodes in
    its graph (defaults to ``onnx_path`` itself for a raw model). Detections are compared at
    ``settings.conf``, lowered (not below ``settings.min_conf``, the threshold baked into a decoding
    graph) to half the median best score per image when that is lower, so that an untrained model
    still gives detections to compare.
    """
    s = settings
    classes, imgsz, decode, conf, iou, max_det = s.classes, s.imgsz, s.decode, s.conf, s.iou, s.max_det
    opencv, min_conf, merge = s.opencv, s.min_conf, s.merge

    decoding = DecodeSettings(conf=conf, iou=iou, max_det=max_det, decode=decode, merge=merge)
    onnx_det = OnnxDetector(onnx_path, decoding=decoding, providers=["CPUExecutionProvider"])
    raw_onnx = raw_onnx or (onnx_path if onnx_det.metadata.variant == "raw" else None)
    report = ParityReport(images=len(images), source=source)
    x, _ = onnx_det.preprocess(images)
    raw = torch_raw(torch_model, x)
    c = len(classes)
    best = 1.0 / (1.0 + np.exp(-raw[..., raw.shape[-1] - c :].astype(np.float64).max(axis=(1, 2))))
    conf = max(min_conf, min(conf, 0.5 * float(np.median(best))))
    onnx_det.conf = report.conf = conf
    if raw_onnx is not None:
        ref = ort_output(raw_onnx, x)
        report.raw_max_abs = float(np.abs(ref.astype(np.float64) - raw).max())
        if opencv:
            report.opencv = opencv_output(raw_onnx, x, ref)
    decoding = DecodeSettings(conf=conf, iou=iou, max_det=max_det, decode=decode, merge=merge)
    torch_det = TorchDetector(torch_model, classes, imgsz=imgsz, decoding=decoding)
    for a, b in zip(torch_det.predict(list(images)), onnx_det.predict(list(images))):
        m = match_detections(a, b, conf=conf)
        report.detections_torch += len(a)
        report.detections_onnx += len(b)
        report.matched += m["matched"]
        report.mismatched += m["mismatched"]
        report.borderline += m["borderline"]
        report.box_max_abs = max(report.box_max_abs, m["box"])
        report.score_max_abs = max(report.score_max_abs, m["score"])
    return report
