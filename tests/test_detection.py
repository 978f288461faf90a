"""The one detections type: arrays for the detectors and metrics, rows for ranging, and back."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.core.annotations import ObjectAnnotation
from workbench.core.boxes import Box
from workbench.core.detection import DetectedBox, Detections
from workbench.core.detection.letterbox import boxes_from_letterbox, detections_from_letterbox, letterbox_info
from workbench.core.detection.predictions import detections_from_json

THREE = Detections(
    [[0.5, 1.0, 10.25, 20.0], [3, 4, 5, 6], [100.125, 0, 120, 40]], [0.9, 0.5, 0.25], [2, 0, -1],
    ("sofa", "sign", "shelf"),
)


@pytest.mark.parametrize(
    "det", [THREE, THREE.take([]), Detections(class_names=())], ids=["three", "none taken", "empty"]
)
def test_rows_and_arrays_round_trip_exactly(det):
    rows = list(det)
    assert len(rows) == len(det)
    assert all(isinstance(r, DetectedBox) for r in rows)
    back = Detections.from_boxes(rows)
    for name in ("boxes", "scores", "class_ids"):
        np.testing.assert_array_equal(getattr(back, name), getattr(det, name))
        assert getattr(back, name).dtype == getattr(det, name).dtype
    assert back.class_names == det.class_names


def test_a_row_is_what_ranging_reads():
    first, _, last = THREE
    assert first == DetectedBox("sofa", Box(0.5, 1.0, 10.25, 20.0), 0.9, 2)
    assert last.class_id is None and last.class_name == "shelf"  # -1: known by its name only
    assert type(first.class_name) is str and type(first.score) is float


def test_take_above_and_named_keep_boxes_and_names_together():
    kept = THREE.above(0.5)
    assert kept.class_names == ("sofa", "sign") and kept.scores.tolist() == [0.9, 0.5]
    assert THREE.take(np.array([False, False, True])).class_names == ("shelf",)
    assert THREE.take([2, 0]).class_ids.tolist() == [-1, 2]
    ids_only = Detections([[0, 0, 1, 1], [0, 0, 2, 2]], [0.5, 0.4], [1, 0])
    assert ids_only.above(0.45).class_names is None
    assert ids_only.named(("a", "b")).class_names == ("b", "a")


def test_ground_truth_becomes_detections_of_score_one():
    objects = [ObjectAnnotation("sign", Box(1, 2, 3, 4)), ObjectAnnotation("sofa", Box(5, 6, 7, 8))]
    truth = Detections.from_truth(objects, ("sofa", "sign"))
    assert truth.class_names == ("sign", "sofa") and truth.class_ids.tolist() == [1, 0]
    assert truth.scores.tolist() == [1.0, 1.0] and [r.box for r in truth] == [o.box for o in objects]
    assert Detections.from_truth(objects).class_ids.tolist() == [-1, -1]


def test_boxes_map_back_from_the_letterbox_with_the_detections():
    info = letterbox_info(200, 100, 64)
    got = detections_from_letterbox(THREE, info)
    np.testing.assert_array_equal(got.boxes, boxes_from_letterbox(THREE.boxes, info))
    assert got.class_names == THREE.class_names and got.scores.tolist() == THREE.scores.tolist()


def test_predictions_json_entries_are_named_when_every_box_has_a_name():
    box = {"box": [1, 2, 3, 4], "score": 0.5, "class_id": 0}
    named, unnamed = detections_from_json(
        [{"detections": [{**box, "class_name": "sign"}]}, {"detections": [box]}]
    )
    assert named.class_names == ("sign",) and unnamed.class_names is None


@pytest.mark.parametrize(
    ("make", "error", "match"),
    [
        (lambda: Detections([[0, 0, 1, 1]], [0.5, 0.4], [0]), ValueError,
         r"boxes, scores and class_ids must have the same length. Got 1, 2 and 1 instead."),
        (lambda: Detections([[0, 0, 1, 1]], [0.5], [0], ("a", "b")), ValueError,
         r"class_names must name each of the 1 boxes. Got 2 names instead."),
        (lambda: list(Detections([[0, 0, 1, 1]], [0.5], [0])), ValueError,
         r"these detections carry class ids only; name them first with \.named\(classes\)"),
        (lambda: THREE.named(("a", "b", "c")), ValueError,
         r"class_ids must index the 3 classes. Got \[-1\] instead."),
        (lambda: THREE.named(("a", "b")), ValueError,
         r"class_ids must index the 2 classes. Got \[-1, 2\] instead."),
    ],
)
def test_errors_say_what_is_wrong(make, error, match):
    with pytest.raises(error, match=match):
        make()
