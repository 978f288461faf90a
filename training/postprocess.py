"""Moved to :mod:`workbench.core.detection.decode`; this name stays for the ONNX files that cite it.

Models exported before the move say, in their metadata's output layouts, "Decode with
workbench.training.postprocess.decode_raw, then select_detections" and name ``merge_boxes``: a
client that follows that text still finds them here. The workbench itself imports
:mod:`workbench.core.detection`.
"""

from workbench.core.detection.decode import decode_raw, merge_boxes, select_detections

__all__ = ["decode_raw", "merge_boxes", "select_detections"]
