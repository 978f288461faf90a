"""The detector, its raw output and decoding, the letterbox, NMS, the assigner and the loss."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.core.detection.decode import (
    MERGE_POWER,
    batched_nms,
    decode_raw,
    make_anchors,
    merge_boxes,
    nms,
    select_detections,
)
from workbench.core.detection.letterbox import (
    boxes_from_letterbox,
    boxes_to_letterbox,
    letterbox,
    letterbox_info,
    to_rgb_uint8,
)
from workbench.training.model import DetectorConfig, build_model, config_for, decode_raw_torch

# --- model -----------------------------------------------------------------------------------


def test_default_model_size_and_output_layout():
    model = build_model(config_for("s", num_classes=10))
    assert 1.0e6 <= model.num_parameters() <= 2.0e6
    tiny = build_model(config_for("n", num_classes=3)).eval()
    for size in (64, 96):
        with torch.no_grad():
            raw = tiny(torch.rand(2, 3, size, size))
        n = sum((size // s) ** 2 for s in (8, 16, 32))
        assert raw.shape == (2, n, 4 * 16 + 3)


def test_config_round_trip_and_errors():
    cfg = config_for("n", 4, reg_max=8)
    assert DetectorConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match=r"unknown model config keys \['depth'\]"):
        DetectorConfig.from_dict({**cfg.to_dict(), "depth": 3})
    with pytest.raises(ValueError, match=r"num_classes must be at least 1. Got 0 instead."):
        DetectorConfig(num_classes=0)
    with pytest.raises(ValueError, match=r"model must be one of 'n', 's', 'm'. Got 'xl' instead."):
        config_for("xl", 3)


@pytest.mark.parametrize("strides", [(8, 16, 32), (4, 8, 16, 32)])
def test_a_stride_4_map_adds_its_anchor_points_and_decodes_as_numpy_does(strides):
    """With ``strides=(4, 8, 16, 32)`` the raw output holds the stride-4 map's rows first, and the
    model's own decoding matches the numpy one given the same strides."""
    torch.manual_seed(0)
    model = build_model(config_for("n", num_classes=3, strides=strides)).eval()
    with torch.no_grad():
        raw = model(torch.rand(1, 3, 64, 64))
    assert raw.shape == (1, sum((64 // s) ** 2 for s in strides), 4 * 16 + 3)
    boxes, scores = model.decode(raw, 64)
    nb, ns = decode_raw(raw.numpy(), 64, 16, strides)
    assert np.allclose(boxes.numpy(), nb, atol=1e-4) and np.allclose(scores.numpy(), ns, atol=1e-6)
    points, stride = make_anchors(64, strides)
    assert stride[0] == strides[0] and tuple(points[0]) == (strides[0] / 2, strides[0] / 2)


def test_strides_other_than_the_two_sets_are_refused():
    from workbench.core.errors import ConfigError
    from workbench.training.settings import TrainSettings

    with pytest.raises(ValueError, match=r"strides must be one of \(8, 16, 32\), \(4, 8, 16, 32\)\. Got "
                                         r"\(2, 4\) instead\."):
        DetectorConfig(strides=(2, 4))
    with pytest.raises(ConfigError, match=r"strides must be one of 8,16,32, 4,8,16,32\. Got"):
        TrainSettings(strides=(16, 32))
    four = config_for("n", 2, strides=(4, 8, 16, 32))
    assert DetectorConfig.from_dict(four.to_dict()).strides == (4, 8, 16, 32)
    old = {k: v for k, v in config_for("n", 2).to_dict().items() if k != "strides"}  # an older checkpoint's
    assert DetectorConfig.from_dict(old).strides == (8, 16, 32)


def test_numpy_and_torch_decoding_agree():
    torch.manual_seed(0)
    size, reg_max, nc = 64, 16, 3
    n = sum((size // s) ** 2 for s in (8, 16, 32))
    raw = torch.randn(2, n, 4 * reg_max + nc, dtype=torch.float64) * 3
    tb, ts = decode_raw_torch(raw, size, reg_max)
    nb, ns = decode_raw(raw.numpy(), size, reg_max)
    assert np.allclose(tb.numpy(), nb, atol=1e-9) and np.allclose(ts.numpy(), ns, atol=1e-12)


def test_decoding_puts_edges_where_the_bins_say():
    size, reg_max, nc = 64, 16, 1
    points, strides = make_anchors(size)
    raw = np.full((1, len(points), 4 * reg_max + nc), -50.0)
    i = 9  # stride-8 anchor at x = 1.5 * 8, y = 1.5 * 8
    assert tuple(points[i]) == (12.0, 12.0) and strides[i] == 8
    for edge, dist in enumerate((1, 0, 3, 2)):
        raw[0, i, edge * reg_max + dist] = 50.0
    boxes, _ = decode_raw(raw, size, reg_max)
    assert np.allclose(boxes[0, i], [12 - 8, 12 - 0, 12 + 24, 12 + 16])


@pytest.mark.parametrize("drop", [0.0, 300.0, 720.0, 800.0, 5000.0])
def test_decoding_is_each_edges_own_softmax_whatever_its_neighbours(drop):
    """One shift per anchor would underflow an edge whose logits lie far below its neighbours': such an
    edge is decoded with its own shift, as every edge's softmax alone decodes it."""
    size, reg_max = 64, 16
    rng = np.random.default_rng(0)
    raw = rng.normal(0.0, 3.0, (1, sum((size // s) ** 2 for s in (8, 16, 32)), 4 * reg_max + 1))
    raw[0, 5, reg_max:2 * reg_max] -= drop  # the top edge of anchor 5
    logits = raw[..., : 4 * reg_max].reshape(1, -1, 4, reg_max)
    p = np.exp(logits - logits.max(-1, keepdims=True))
    want = (p / p.sum(-1, keepdims=True)) @ np.arange(reg_max)
    points, strides = make_anchors(size)
    boxes, _ = decode_raw(raw, size, reg_max)
    got = np.concatenate([points - boxes[0, :, :2], boxes[0, :, 2:] - points], axis=1) / strides[:, None]
    np.testing.assert_allclose(got, want[0], rtol=0, atol=1e-9)


@pytest.mark.parametrize("shape", [(64, 65), (1, 84, 64), (1, 84, 3, 65)])
def test_decoding_refuses_a_raw_output_of_another_shape(shape):
    with pytest.raises(ValueError, match=r"raw output must be \(B, N, 4 \* reg_max \+ C\) with reg_max 16"):
        decode_raw(np.zeros(shape), 64, 16)


# --- letterbox -------------------------------------------------------------------------------


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    w=st.integers(1, 4000),
    h=st.integers(1, 4000),
    size=st.sampled_from([32, 160, 320, 640]),
    box=st.tuples(*[st.floats(0, 1)] * 4),
)
def test_letterbox_inverse_is_exact(w, h, size, box):
    info = letterbox_info(w, h, size)
    x1, x2 = sorted((box[0] * w, box[2] * w))
    y1, y2 = sorted((box[1] * h, box[3] * h))
    b = np.array([[x1, y1, x2, y2]])
    lb = boxes_to_letterbox(b, info)
    assert (lb >= -1e-9).all() and (lb <= size + 1e-9).all()
    assert np.abs(boxes_from_letterbox(lb, info) - b).max() < 1e-4


@pytest.mark.parametrize(("w", "h"), [(640, 480), (480, 640), (333, 101), (100, 100), (50, 20)])
def test_letterbox_pixels_match_the_box_map(w, h):
    img = np.full((h, w, 3), 30, np.uint8)
    x1, y1, x2, y2 = w // 4, h // 3, w // 4 + w // 2, h // 3 + h // 3
    img[y1:y2, x1:x2] = 250
    out, info = letterbox(img, 160)
    assert out.shape == (160, 160, 3)
    bx = boxes_to_letterbox([[x1, y1, x2, y2]], info)[0]
    mask = out[..., 0] > 140
    ys, xs = np.nonzero(mask)
    # the bright block's edges in the canvas are where the map puts them (within resampling blur)
    assert abs(xs.min() - bx[0]) <= 1 and abs(xs.max() + 1 - bx[2]) <= 1
    assert abs(ys.min() - bx[1]) <= 1 and abs(ys.max() + 1 - bx[3]) <= 1
    assert (out[: info.pad_y] == 114).all() and (out[:, : info.pad_x] == 114).all()


def test_image_modes_become_rgb():
    gray = np.zeros((4, 5), np.uint8)
    assert to_rgb_uint8(gray).shape == (4, 5, 3)
    bgra = np.zeros((4, 5, 4), np.uint8)
    bgra[..., 0] = 200  # blue in OpenCV order
    assert to_rgb_uint8(bgra)[0, 0].tolist() == [0, 0, 200]
    deep = np.full((4, 5, 3), 65535, np.uint16)
    assert to_rgb_uint8(deep).max() == 255
    with pytest.raises(ValueError, match=r"image is empty"):
        to_rgb_uint8(np.zeros((0, 0, 3), np.uint8))


# --- NMS and selection -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("boxes", "scores", "classes", "expected"),
    [
        ([], [], [], []),
        ([[0, 0, 10, 10]], [0.5], [0], [0]),
        ([[0, 0, 10, 10], [1, 0, 11, 10]], [0.5, 0.9], [0, 0], [1]),  # IoU 0.82: suppressed
        ([[0, 0, 10, 10], [1, 0, 11, 10]], [0.5, 0.9], [0, 1], [1, 0]),  # other class: kept
        ([[0, 0, 10, 10], [5, 0, 15, 10]], [0.9, 0.8], [0, 0], [0, 1]),  # IoU 1/3: kept
        ([[0, 0, 10, 10], [20, 20, 30, 30], [0, 0, 10, 9]], [0.7, 0.8, 0.9], [2, 2, 2], [2, 1]),
    ],
)
def test_batched_nms_table(boxes, scores, classes, expected):
    keep = batched_nms(np.array(boxes, float).reshape(-1, 4), np.array(scores), np.array(classes), 0.6)
    assert keep.tolist() == expected


def _brute_force_nms(boxes, scores, classes, thr):
    from workbench.core.boxes import box_iou

    keep = []
    for i in sorted(range(len(scores)), key=lambda k: (-scores[k], k)):
        if all(classes[j] != classes[i] or box_iou(boxes[i], boxes[j])[0, 0] <= thr for j in keep):
            keep.append(i)
    return keep


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.integers(0, 30), st.integers(0, 2**31 - 1))
def test_batched_nms_matches_brute_force(n, seed):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 50, (n, 2))
    boxes = np.concatenate([xy, xy + rng.uniform(2, 30, (n, 2))], 1)
    scores = rng.permutation(n) / max(n, 1) + 0.01  # distinct scores: a unique answer
    classes = rng.integers(0, 3, n)
    assert batched_nms(boxes, scores, classes, 0.5).tolist() == _brute_force_nms(boxes, scores, classes, 0.5)
    assert nms(boxes, scores, 0.5, max_keep=2).tolist() == _brute_force_nms(boxes, scores, [0] * n, 0.5)[:2]


def test_unique_decoding_keeps_the_best_box_per_class():
    boxes = np.array([[0, 0, 10, 10], [50, 50, 60, 60], [1, 1, 11, 11], [80, 0, 90, 10]], float)
    scores = np.array([[0.9, 0.0], [0.8, 0.1], [0.2, 0.7], [0.1, 0.95]])
    det = select_detections(boxes, scores, conf=0.25, mode="unique", merge=False)
    assert det.class_ids.tolist() == [1, 0] and det.scores.tolist() == [0.95, 0.9]
    assert det.boxes.tolist() == [[80, 0, 90, 10], [0, 0, 10, 10]]
    nmsed = select_detections(boxes, scores, conf=0.25, mode="nms", merge=False)
    assert sorted(nmsed.class_ids.tolist()) == [0, 0, 1, 1]  # two separate class-0 boxes survive NMS
    assert len(select_detections(boxes, scores, conf=0.99, mode="unique")) == 0
    with pytest.raises(ValueError, match=r"mode must be one of 'nms', 'unique'. Got 'best' instead."):
        select_detections(boxes, scores, mode="best")


@pytest.mark.parametrize("mode", ["nms", "unique"])
def test_merging_averages_the_overlapping_boxes_of_the_class(mode):
    boxes = np.array(
        [
            [0, 0, 10, 10],  # kept, score 0.9
            [0, 0, 10, 12],  # IoU 0.83 with it: merged, weight 0.6 ** 4
            [0, 0, 10, 30],  # IoU 0.33: not merged
            [0, 0, 10, 11],  # another class: not merged into class 0
        ],
        float,
    )
    scores = np.array([[0.9, 0.0], [0.6, 0.0], [0.8, 0.0], [0.0, 0.7]])
    plain = select_detections(boxes, scores, conf=0.25, mode=mode, merge=False)
    merged = select_detections(boxes, scores, conf=0.25, mode=mode)
    assert merged.scores.tolist() == plain.scores.tolist()
    assert merged.class_ids.tolist() == plain.class_ids.tolist()
    w = np.array([0.9, 0.6]) ** MERGE_POWER
    expected_bottom = (w[0] * 10 + w[1] * 12) / w.sum()
    first = plain.boxes.tolist().index([0, 0, 10, 10])
    np.testing.assert_allclose(merged.boxes[first], [0, 0, 10, expected_bottom], rtol=0, atol=1e-12)
    for k in range(len(plain)):
        if k != first:  # the lone boxes (no neighbour above the IoU threshold) stay as they were
            np.testing.assert_array_equal(merged.boxes[k], plain.boxes[k])


def test_merging_nothing_and_a_lone_box():
    assert merge_boxes(np.zeros((0, 4)), np.zeros(0, int), np.zeros((5, 4)), np.zeros((5, 2)), 0.6).shape == (
        0,
        4,
    )
    box = np.array([[3.0, 4.0, 9.0, 20.0]])
    np.testing.assert_array_equal(merge_boxes(box, np.array([1]), box, np.array([[0.0, 0.5]]), 0.6), box)
    # a kept box whose own score is 0 has no weight at all: it stays as it is
    np.testing.assert_array_equal(merge_boxes(box, np.array([0]), box, np.array([[0.0, 0.5]]), 0.6), box)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.integers(1, 25), st.integers(0, 2**31 - 1))
def test_merged_edges_lie_within_the_merged_candidates(n, seed):
    from workbench.core.boxes import box_iou

    rng = np.random.default_rng(seed)
    base = np.array([20.0, 30.0, 60.0, 90.0])
    boxes = base + rng.normal(0, 3, (n, 4))
    boxes[:, 2:] = np.maximum(boxes[:, 2:], boxes[:, :2] + 1)
    scores = rng.uniform(0.01, 1, (n, 2))
    det = select_detections(boxes, scores, conf=0.0, iou=0.6, mode="unique")
    for box, c in zip(det.boxes, det.class_ids):
        kept = boxes[scores[:, c].argmax()]
        near = boxes[box_iou(kept, boxes)[0] > 0.6]
        assert np.all(box >= near.min(axis=0) - 1e-9) and np.all(box <= near.max(axis=0) + 1e-9)


# --- assigner and loss -----------------------------------------------------------------------


def test_assigner_picks_anchors_inside_and_covers_tiny_boxes():
    from workbench.training.assign import TaskAlignedAssigner
    from workbench.training.model import make_anchors_torch

    anchors, _ = make_anchors_torch(64)
    n = len(anchors)
    gt = torch.tensor([[[8.0, 8.0, 40.0, 40.0], [50.0, 50.0, 52.0, 52.0], [0, 0, 0, 0]]])
    labels, mask = torch.tensor([[0, 1, 0]]), torch.tensor([[True, True, False]])
    pd_boxes = gt[0, :1].expand(1, n, 4).clone()  # every prediction equals the first box
    scores = torch.full((1, n, 2), 0.5)
    t_boxes, t_scores, fg = TaskAlignedAssigner(topk=5)(scores, pd_boxes, anchors, labels, gt, mask)
    pos = fg[0].nonzero().flatten()
    first = pos[(t_boxes[0, pos] == gt[0, 0]).all(-1)]
    assert len(first) == 5
    inside = (anchors[first] > 8).all(-1) & (anchors[first] < 40).all(-1)
    assert inside.all()
    assert (t_boxes[0, pos] == gt[0, 1]).all(-1).any()  # the 2x2 box has its nearest anchor
    assert t_scores[0, first, 0].max() == pytest.approx(1.0, abs=1e-5)  # best anchor gets the IoU (1)
    assert (t_scores[0, ~fg[0]] == 0).all()


def test_ciou_and_dfl_reach_their_optimum():
    from workbench.training.loss import ciou, dfl

    a = torch.tensor([[0.0, 0.0, 10.0, 20.0]])
    assert ciou(a, a).item() == pytest.approx(1.0, abs=1e-6)
    assert ciou(a, a + torch.tensor([5.0, 0, 5.0, 0])).item() < 0.5
    target = torch.tensor([[2.25, 0.0, 7.5, 14.99]])
    logits = torch.zeros(1, 4, 16, requires_grad=True)
    opt = torch.optim.Adam([logits], lr=0.2)
    for _ in range(300):
        opt.zero_grad()
        dfl(logits, target).sum().backward()
        opt.step()
    expected = (logits.softmax(-1) * torch.arange(16.0)).sum(-1)
    assert torch.allclose(expected, target.clamp(max=14.99), atol=0.02)


def test_an_ignored_box_is_neither_learned_nor_background():
    from workbench.training.loss import DetectionLoss
    from workbench.training.model import make_anchors_torch

    anchors, _ = make_anchors_torch(64)
    torch.manual_seed(0)
    raw = torch.randn(1, len(anchors), 4 * 16 + 2, requires_grad=True)
    real, ignored = [4.0, 4.0, 28.0, 28.0], [36.0, 36.0, 60.0, 60.0]
    both = {"boxes": torch.tensor([[real, ignored]]), "labels": torch.tensor([[0, 1]]),
            "mask": torch.tensor([[True, True]]), "ignore": torch.tensor([[False, True]])}
    alone = {"boxes": torch.tensor([[real]]), "labels": torch.tensor([[0]]), "mask": torch.tensor([[True]])}
    criterion = DetectionLoss(2, 16)
    loss, parts = criterion(raw, both, 64)
    _, parts_alone = criterion(raw, alone, 64)
    assert parts["box"] == parts_alone["box"] and parts["dfl"] == parts_alone["dfl"]  # never assigned
    assert parts["cls"] < parts_alone["cls"]  # its class is not background inside it
    loss.backward()
    grad = raw.grad[0, :, 4 * 16:]  # (N, 2) class-logit gradients
    inside = ((anchors > 36) & (anchors < 60)).all(-1)
    outside = ~inside & ~((anchors > 4) & (anchors < 28)).all(-1)
    assert (grad[inside, 1] == 0).all() and (grad[outside, 1] != 0).all()
    assert (grad[inside, 0] != 0).all()  # the other classes stay background there
    _, parts_label = criterion(raw, {**both, "ignore": torch.tensor([[False, False]])}, 64)
    assert parts_label["box"] != parts["box"]  # unflagged, the same box is learned


@pytest.mark.slow
def test_loss_falls_when_overfitting_one_batch():
    from workbench.training.loss import DetectionLoss

    torch.manual_seed(0)
    model = build_model(config_for("n", 2))
    images = torch.rand(2, 3, 64, 64)
    targets = {
        "boxes": torch.tensor([[[10.0, 12.0, 40.0, 50.0]], [[5.0, 5.0, 20.0, 30.0]]]),
        "labels": torch.tensor([[0], [1]]),
        "mask": torch.tensor([[True], [True]]),
    }
    criterion = DetectionLoss(2, 16)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        loss, parts = criterion(model(images), targets, 64)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert set(parts) == {"box", "cls", "dfl"}
    assert losses[-1] < 0.5 * losses[0]
    empty = {
        "boxes": torch.zeros(2, 0, 4),
        "labels": torch.zeros(2, 0, dtype=torch.long),
        "mask": torch.zeros(2, 0, dtype=torch.bool),
    }
    loss, parts = criterion(model(images), empty, 64)
    assert torch.isfinite(loss) and parts["box"] == 0.0


@pytest.mark.parametrize(("w", "size"), [(200, 64), (37, 64), (640, 320), (90, 320)])
def test_letterbox_keeps_the_centroid_of_a_block(w, size):
    """OpenCV's resize and the box map share one convention: a block's centroid lands where its box maps."""
    img = np.zeros((w // 2, w, 3), np.uint8)
    a, b = round(w * 0.41), round(w * 0.63)
    img[:, a:b] = 255
    out, info = letterbox(img, size)
    col = out[size // 2, :, 0].astype(float)
    col[col == 114] = 0  # padding
    mapped = boxes_to_letterbox([[a, 0, b, 1]], info)[0]
    assert abs((col * (np.arange(size) + 0.5)).sum() / col.sum() - (mapped[0] + mapped[2]) / 2) < 0.1
