"""A second look at the projections no detection supports: does the frame show the landmark there?

A projection the detector misses is either a landmark the detector does not yet see in this look (the
hard examples fine-tuning most needs) or one a person or an object the map does not hold hides (a box
on nothing). The walk itself tells them apart: the same instance was seen, and supported, in other
frames. Each label's crop is taken grey, resized to :data:`SIZE` x :data:`SIZE` and normalised (zero
mean, unit norm), so that the dot product of two crops is their normalised cross-correlation (NCC).

The threshold comes from the walk: every supported crop's NCC with the most alike supported crop of
its instance more than :data:`GAP` frames away (its neighbours would be near copies), and the
``appearance_quantile`` quantile of those. A flagged crop at least as alike to a supported crop of
its instance as that is kept as a label (``supported_by`` ``"appearance"``, the projection's box);
the others stay flagged. Fewer than :data:`MIN_REFERENCES` such values give no threshold, and
nothing is rescued (the summary says so).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from .label import FLAGGED_SHARE
from .settings import AutolabelSettings

SIZE = 24  # pixels a side of a compared crop
GAP = 5  # frames: a reference crop must lie further away in the walk than this
MIN_REFERENCES = 20  # supported crops with a reference, below which no threshold is set
MIN_SIDE = 4  # pixels: a crop narrower or shorter than this is not compared


def applies(detector: Any, settings: AutolabelSettings) -> bool:
    """Whether the check runs: flagged labels exist only with a detector and ``unsupported="flag"``."""
    return detector is not None and settings.unsupported == "flag" and settings.appearance_quantile > 0


def crop_vector(grey: np.ndarray, box: Any) -> np.ndarray | None:
    """The normalised :data:`SIZE` x :data:`SIZE` crop of ``box`` (xyxy) in a grey image, or None for
    a crop too small or flat to compare."""
    import cv2

    h, w = grey.shape[:2]
    x1, y1, x2, y2 = (round(float(v)) for v in box.to_array())
    x1, y1, x2, y2 = max(x1, 0), max(y1, 0), min(x2, w), min(y2, h)
    if x2 - x1 < MIN_SIDE or y2 - y1 < MIN_SIDE:
        return None
    v = cv2.resize(grey[y1:y2, x1:x2], (SIZE, SIZE), interpolation=cv2.INTER_AREA).astype(np.float32).ravel()
    v -= v.mean()
    norm = float(np.linalg.norm(v))
    return v / norm if norm > 1e-6 else None


def _best_match(v: np.ndarray, frame: int, refs: list[tuple[int, np.ndarray]], gap: int) -> float:
    alike = [float(v @ r) for f, r in refs if abs(f - frame) > gap]
    return max(alike, default=float("nan"))


def rescue(results: list, quantile: float) -> dict[str, Any]:
    """Un-flag the flagged labels of ``results`` (kept :class:`~.run.FrameResult` with ``crops``) that
    look like their instance's supported ones (see the module docstring); what was done, for the
    summary."""
    refs: dict[str, list[tuple[int, np.ndarray]]] = {}
    for r in results:
        for lb, v in zip(r.labels, r.crops):
            if lb.supported and v is not None:
                refs.setdefault(lb.instance, []).append((r.index, v))
    own = [_best_match(v, f, rs, GAP) for rs in refs.values() for f, v in rs]
    own = [a for a in own if np.isfinite(a)]
    out: dict[str, Any] = {"quantile": quantile, "references": len(own), "threshold": None, "rescued": 0}
    if quantile <= 0 or len(own) < MIN_REFERENCES:
        return out
    threshold = float(np.quantile(own, quantile))
    out["threshold"] = round(threshold, 4)
    for r in results:
        for k, (lb, v) in enumerate(zip(r.labels, r.crops)):
            if lb.supported is not False or v is None:
                continue
            alike = _best_match(v, r.index, refs.get(lb.instance, []), 0)
            if np.isfinite(alike) and alike >= threshold:
                r.labels[k] = replace(lb, supported=True, supported_by="appearance",
                                      confidence=lb.confidence / FLAGGED_SHARE, appearance=alike)
                r.unsupported -= 1
                out["rescued"] += 1
    return out
