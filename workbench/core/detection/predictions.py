"""Running any detector over images and writing ``lwb predict``'s outputs: VOC XML, YOLO, JSON, drawings.

A detector is anything with ``.classes`` and ``.predict(images_rgb) -> list[Detections]`` in
original pixels: the torch ``TorchDetector`` (:mod:`workbench.training.predict`) and the
onnxruntime ``OnnxDetector`` (:mod:`workbench.export.runtime`) both are. This module imports
neither, nor torch, so the ONNX detector's users write the same files.
"""

from __future__ import annotations

import glob
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np

from workbench.core.annotations import Dataset
from workbench.core.boxes import xyxy_to_voc, xyxy_to_yolo
from workbench.core.detection.detections import Detections
from workbench.core.detection.letterbox import read_rgb
from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_write_bytes, atomic_write_json, atomic_write_text, safe_join
from workbench.core.json_input import read_json

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


def predict_dataset(
    detector: Any, dataset: Dataset, *, batch: int = 16, progress: bool = False
) -> list[Detections]:
    """Run any detector (``.predict(images)``) over every image of ``dataset``, in order."""
    from tqdm import tqdm

    out: list[Detections] = []
    images = dataset.images
    bar = tqdm(total=len(images), desc="predict", unit="img", disable=not progress, leave=False)
    for start in range(0, len(images), batch):
        chunk = images[start : start + batch]
        out.extend(detector.predict([read_rgb(str(dataset.image_path(im)), source=im.path) for im in chunk]))
        bar.update(len(chunk))
    bar.close()
    return out


def list_images(source: str | Path) -> tuple[Path, list[Path]]:
    """The root and the image files of ``source``: one image, a folder (recursive) or a glob pattern."""
    p = Path(source)
    if p.is_file():
        return p.parent, [p]
    if p.is_dir():
        files = sorted(f for f in p.rglob("*") if f.suffix.lower() in IMAGE_SUFFIXES and f.is_file())
        root = p
    else:
        files = sorted(
            Path(f)
            for f in glob.glob(str(source), recursive=True)
            if Path(f).suffix.lower() in IMAGE_SUFFIXES
        )
        parts = Path(str(source)).parts
        fixed = next((i for i, part in enumerate(parts) if any(ch in part for ch in "*?[")), len(parts))
        root = Path(*parts[:fixed]) if fixed else Path(".")
    if not files:
        raise InputError(
            "no images found (give an image, a folder or a glob pattern)", file=source, show_value=False
        )
    return root, files


def voc_xml(path: str, width: int, height: int, det: Detections, classes: Sequence[str]) -> str:
    """A LabelImg-style VOC annotation of the detections (integer 1-based pixel indices)."""
    root = ET.Element("annotation")
    ET.SubElement(root, "filename").text = Path(path).name
    ET.SubElement(root, "path").text = path
    size = ET.SubElement(root, "size")
    for tag, v in (("width", width), ("height", height), ("depth", 3)):
        ET.SubElement(size, tag).text = str(v)
    for box, score, c in zip(det.boxes, det.scores, det.class_ids):
        obj = ET.SubElement(root, "object")
        ET.SubElement(obj, "name").text = classes[c]
        ET.SubElement(obj, "pose").text = "Unspecified"
        ET.SubElement(obj, "truncated").text = "0"
        ET.SubElement(obj, "difficult").text = "0"
        ET.SubElement(obj, "score").text = f"{score:.5f}"
        bb = ET.SubElement(obj, "bndbox")
        vb = np.round(xyxy_to_voc(box)).astype(int)
        for tag, v in zip(("xmin", "ymin", "xmax", "ymax"), vb):
            ET.SubElement(bb, tag).text = str(v)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def yolo_txt(width: int, height: int, det: Detections) -> str:
    """YOLO label rows ``class cx cy w h`` (normalised), one per detection."""
    rows = xyxy_to_yolo(det.boxes, width, height) if len(det) else np.zeros((0, 4))
    return "".join(f"{c} {r[0]:.6f} {r[1]:.6f} {r[2]:.6f} {r[3]:.6f}\n" for c, r in zip(det.class_ids, rows))


def draw_detections(image: np.ndarray, det: Detections, classes: Sequence[str]) -> np.ndarray:
    """A BGR copy of the RGB ``image`` with boxes, class names and scores drawn."""
    import cv2

    out = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    scale = max(out.shape[:2]) / 640
    for box, score, c in zip(det.boxes, det.scores, det.class_ids):
        hue = int(c) * 47 % 180
        color = tuple(int(v) for v in cv2.cvtColor(np.uint8([[[hue, 220, 255]]]), cv2.COLOR_HSV2BGR)[0, 0])
        x1, y1, x2, y2 = (round(float(v)) for v in box)
        cv2.rectangle(out, (x1, y1), (x2 - 1, y2 - 1), color, max(1, round(2 * scale)))
        label = f"{classes[c]} {score:.2f}"
        cv2.putText(
            out,
            label,
            (x1, max(y1 - 4, 10)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45 * max(scale, 0.6),
            color,
            max(1, round(scale)),
            cv2.LINE_AA,
        )
    return out


def write_predictions(
    detector: Any,
    source: str | Path,
    out: str | Path,
    *,
    batch: int = 8,
    draw: bool = True,
    progress: bool = True,
) -> dict[str, Any]:
    """Predict every image of ``source`` and write, under ``out``: ``predictions.json`` (one entry per image:
    path, width, height, detections [class_name, class_id, score, box xyxy]), ``voc/*.xml``,
    ``yolo/*.txt`` + ``yolo/classes.txt`` and (``draw``) ``images/*`` with the boxes drawn."""
    import cv2
    from tqdm import tqdm

    root, files = list_images(source)
    out = Path(out)
    classes = tuple(detector.classes)
    listing = []
    bar = tqdm(total=len(files), desc="predict", unit="img", disable=not progress)
    for start in range(0, len(files), batch):
        chunk = files[start : start + batch]
        images = [read_rgb(str(f)) for f in chunk]
        for f, image, det in zip(chunk, images, detector.predict(images)):
            rel = f.relative_to(root).as_posix() if f.is_relative_to(root) else f.name
            stem = str(Path(rel).with_suffix(""))
            h, w = image.shape[:2]
            atomic_write_text(safe_join(out / "voc", stem + ".xml"), voc_xml(rel, w, h, det, classes))
            atomic_write_text(safe_join(out / "yolo", stem + ".txt"), yolo_txt(w, h, det))
            if draw:
                _, png = cv2.imencode(
                    ".jpg", draw_detections(image, det, classes), [cv2.IMWRITE_JPEG_QUALITY, 90]
                )
                atomic_write_bytes(safe_join(out / "images", stem + ".jpg"), png.tobytes())
            listing.append(_json_entry(rel, w, h, det, classes))
        bar.update(len(chunk))
    bar.close()
    atomic_write_text(out / "yolo" / "classes.txt", "".join(f"{c}\n" for c in classes))
    atomic_write_json(out / "predictions.json", listing)
    return {"images": len(listing), "detections": sum(len(e["detections"]) for e in listing), "out": str(out)}


def _json_entry(path: str, w: int, h: int, det: Detections, classes: Sequence[str]) -> dict[str, Any]:
    return {
        "path": path,
        "width": int(w),
        "height": int(h),
        "detections": [
            {
                "class_name": classes[c],
                "class_id": int(c),
                "score": round(float(s), 6),
                "box": [round(float(v), 3) for v in b],
            }
            for b, s, c in zip(det.boxes, det.scores, det.class_ids)
        ],
    }


def read_predictions(path: str | Path) -> list[dict[str, Any]]:
    """Read back ``predictions.json``: a list of entries, each with its ``detections``."""
    data = read_json(path)
    if not isinstance(data, list) or not all(isinstance(e, dict) and isinstance(e.get("detections"), list)
                                             for e in data):
        raise InputError("must hold a list of entries, each with a list of detections", file=path,
                         value=type(data).__name__)
    return data


def detections_from_json(entries: Iterable[dict[str, Any]]) -> list[Detections]:
    """The :class:`Detections` of ``predictions.json`` entries, named where every box has a class_name."""
    out = []
    for e in entries:
        dets = e["detections"]
        names = [d["class_name"] for d in dets] if all("class_name" in d for d in dets) else None
        out.append(
            Detections(
                [d["box"] for d in dets], [d["score"] for d in dets], [d["class_id"] for d in dets], names
            )
        )
    return out
