"""Tiled inference: the windows cover the frame with the overlap asked for, and the merge keeps each
landmark once, at its frame coordinates, found where the whole frame alone misses it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.core.detection import Detections
from workbench.core.detection.tiles import TiledDetector, TileSettings, tile_windows


@pytest.mark.parametrize(("width", "height", "size", "overlap", "xs", "ys"), [
    (640, 480, 320, 0.25, [0, 160, 320], [0, 160]),
    (640, 480, 384, 0.25, [0, 256], [0, 96]),
    (640, 480, 320, 0.0, [0, 320], [0, 160]),
    (300, 200, 320, 0.25, [0], [0]),
])
def test_windows_are_spread_evenly_over_the_frame(width, height, size, overlap, xs, ys):
    w = tile_windows(width, height, TileSettings(size=size, overlap=overlap))
    assert sorted(set(w[:, 0].tolist())) == xs and sorted(set(w[:, 1].tolist())) == ys
    assert len(w) == len(xs) * len(ys)
    assert (w[:, 2] <= width).all() and (w[:, 3] <= height).all()


@settings(max_examples=60, deadline=None)
@given(width=st.integers(32, 2000), height=st.integers(32, 2000), size=st.integers(32, 700),
       overlap=st.floats(0.0, 0.9))
def test_windows_cover_the_frame_and_share_the_overlap(width, height, size, overlap):
    w = tile_windows(width, height, TileSettings(size=size, overlap=overlap))
    covered = np.zeros((height, width), bool)
    for x0, y0, x1, y1 in w:
        covered[y0:y1, x0:x1] = True
    assert covered.all()
    for axis, length in ((0, width), (1, height)):
        starts = np.unique(w[:, axis])
        if length > size:  # neighbours share at least the overlap asked for (to a rounded pixel)
            assert (np.diff(starts) <= size * (1 - overlap) + 1).all()


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"size": 16}, r"size must be an integer of at least 32 pixels. Got 16 instead."),
    ({"size": 320.0}, r"size must be an integer of at least 32 pixels. Got 320.0 instead."),
    ({"size": 320, "overlap": 1.0}, r"overlap must be in \[0, 1\). Got 1.0 instead."),
    ({"size": 320, "overlap": float("nan")}, r"overlap must be in \[0, 1\). Got nan instead."),
    ({"size": 320, "edge_px": -1.0}, r"edge_px must be a finite number >= 0. Got -1.0 instead."),
])
def test_settings_refuse_what_cannot_tile(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TileSettings(**kwargs)


class PixelDetector:
    """A detector that reads where its image lies in the frame from the pixels (each pixel holds its
    own frame column and row, :func:`_frame`) and finds every landmark at least ``min_px`` tall in the
    image it is given, whole or cut by that image's border; its score is that height over 1000."""

    classes = ("sign", "bed")

    def __init__(self, truth: np.ndarray, ids: np.ndarray, min_px: float, decode: str = "nms") -> None:
        self.truth, self.ids, self.min_px, self.decode = truth, ids, min_px, decode
        self.iou, self.max_det, self.conf, self.calls = 0.6, 300, 0.25, 0

    def predict(self, images):
        out = []
        for im in images:
            self.calls += 1
            hi = int(im[0, 0, 2])
            x0, y0 = int(im[0, 0, 0]) + 256 * (hi // 2), int(im[0, 0, 1]) + 256 * (hi % 2)
            h, w = im.shape[:2]
            clipped = np.clip(self.truth - [x0, y0, x0, y0], 0, [w, h, w, h])
            seen = (clipped[:, 2] > clipped[:, 0]) & (clipped[:, 3] - clipped[:, 1] >= self.min_px)
            scale = 1.0 if (w, h) != (640, 480) else 0.5  # the whole frame reaches the model halved
            heights = (clipped[:, 3] - clipped[:, 1]) * scale
            seen &= heights >= self.min_px
            out.append(Detections(clipped[seen], heights[seen] / 1000, self.ids[seen]).named(self.classes))
        return out


def _frame() -> np.ndarray:
    y, x = np.mgrid[0:480, 0:640]
    return np.stack([x % 256, y % 256, 2 * (x // 256) + y // 256], axis=-1).astype(np.uint8)


TRUTH = np.array([[20.0, 30.0, 300.0, 400.0],     # a bed across the first two window columns
                  [500.0, 300.0, 512.0, 320.0],   # a sign 20 px tall: 10 px in the whole frame
                  [150.0, 200.0, 250.0, 260.0]])  # a sign 60 px tall, across a window side
IDS = np.array([1, 0, 0])


def test_a_small_landmark_is_found_once_and_a_cut_one_is_left_to_the_window_that_holds_it():
    det = PixelDetector(TRUTH, IDS, min_px=16)
    alone = det.predict([_frame()])[0]
    assert len(alone) == 2  # the 20 px sign is 10 px in the halved frame: missed

    tiled = TiledDetector(det, TileSettings(size=320, overlap=0.25))
    found = tiled.predict(_frame())
    assert det.calls == 1 + 1 + 6  # the call above, then the whole frame and six windows
    assert len(found) == 3
    order = np.lexsort((found.boxes[:, 1], found.boxes[:, 0]))
    np.testing.assert_allclose(found.boxes[order], TRUTH[[0, 2, 1]])
    assert found.class_names is not None and sorted(found.class_names) == ["bed", "sign", "sign"]


def test_a_path_is_one_image_as_for_the_wrapped_detector(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "f.png"), _frame()[..., ::-1])
    tiled = TiledDetector(PixelDetector(TRUTH, IDS, min_px=16), TileSettings(size=320))
    for image in (tmp_path / "f.png", str(tmp_path / "f.png")):
        assert len(tiled.predict(image)) == 3


def test_unique_landmarks_keep_the_best_box_of_each_class():
    det = PixelDetector(TRUTH, IDS, min_px=16, decode="unique")
    found = TiledDetector(det, TileSettings(size=320)).predict([_frame()])[0]
    assert sorted(found.class_names) == ["bed", "sign"]
    np.testing.assert_allclose(found.boxes[list(found.class_names).index("sign")], TRUTH[2])


def test_the_wrapped_detector_keeps_its_thresholds_and_attributes():
    det = PixelDetector(TRUTH, IDS, min_px=16)
    tiled = TiledDetector(det, TileSettings(size=320))
    tiled.conf = 0.001  # as lwb val lowers it for mAP
    assert det.conf == 0.001 and tiled.classes == det.classes and tiled.runs_per_frame(640, 480) == 7
    assert TiledDetector(det, TileSettings(size=320, full_frame=False)).runs_per_frame(640, 480) == 6
