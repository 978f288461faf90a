"""Box conversions: exact round trips, the coordinate convention, and seeded properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.core.boxes import (
    Box,
    box_iou,
    coco_to_xyxy,
    voc_to_xyxy,
    xyxy_to_coco,
    xyxy_to_voc,
    xyxy_to_yolo,
    yolo_to_xyxy,
)


@pytest.mark.parametrize(
    ("voc", "xyxy"),
    [
        ([1, 1, 10, 10], [0, 0, 10, 10]),  # pixels 1..10 (1-based) cover [0, 10) continuous
        ([81, 88, 522, 408], [80, 87, 522, 408]),
        ([1.5, 2.25, 3.5, 4.0], [0.5, 1.25, 3.5, 4.0]),  # decimal VOC passes through the same map
    ],
)
def test_voc_convention(voc, xyxy):
    np.testing.assert_array_equal(voc_to_xyxy(voc), xyxy)
    np.testing.assert_array_equal(xyxy_to_voc(xyxy), voc)


def test_empty_arrays_round_trip():
    empty = np.zeros((0, 4))
    for fwd, back in [(voc_to_xyxy, xyxy_to_voc), (coco_to_xyxy, xyxy_to_coco)]:
        assert back(fwd(empty)).shape == (0, 4)
    assert xyxy_to_yolo(yolo_to_xyxy(empty, 640, 480), 640, 480).shape == (0, 4)
    assert box_iou(empty, np.ones((3, 4))).shape == (0, 3)


def test_inputs_are_not_modified():
    b = np.array([[1.0, 2.0, 3.0, 4.0]])
    for f in (voc_to_xyxy, xyxy_to_voc, coco_to_xyxy, xyxy_to_coco):
        f(b)
    yolo_to_xyxy(b, 10, 10)
    np.testing.assert_array_equal(b, [[1.0, 2.0, 3.0, 4.0]])


def test_bad_shape_and_size_are_refused():
    with pytest.raises(ValueError, match=r"boxes must have shape \(N, 4\)"):
        voc_to_xyxy([1, 2, 3])
    with pytest.raises(ValueError, match="image size must be positive"):
        xyxy_to_yolo([0, 0, 1, 1], 0, 10)


ints = st.integers(min_value=1, max_value=4000)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(ints, ints, ints, ints), max_size=20), st.integers(1, 4000), st.integers(1, 4000))
def test_voc_yolo_voc_integers_survive(rows, w, h):
    voc = np.array(rows, dtype=float).reshape(-1, 4)
    yolo = np.round(xyxy_to_yolo(voc_to_xyxy(voc), w, h), 6)  # as written: 6 decimals
    back = np.round(xyxy_to_voc(yolo_to_xyxy(yolo, w, h)))
    # 6 decimals of a normalised coordinate are exact to the integer for images up to 4000 px
    np.testing.assert_array_equal(back, voc)


floats = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(floats, floats, floats, floats), max_size=20))
def test_coco_round_trip_is_close(rows):
    xyxy = np.array(rows, dtype=float).reshape(-1, 4)
    np.testing.assert_allclose(coco_to_xyxy(xyxy_to_coco(xyxy)), xyxy, atol=1e-9)


def test_box_properties_and_clip():
    b = Box(-5, 2, 15, 12)
    assert (b.width, b.height, b.area, b.center) == (20, 10, 200, (5, 7))
    assert b.clip(10, 10) == Box(0, 2, 10, 10)
    assert Box(0, 0, 10, 10).iou(Box(5, 0, 15, 10)) == pytest.approx(1 / 3)
    assert Box(3, 3, 1, 1).area == 0.0
    assert Box.from_array(b.to_array()) == b
