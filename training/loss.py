"""The detection loss: classification (soft BCE), box overlap (CIoU) and edge distributions (DFL).

``loss = box_gain * L_ciou + cls_gain * L_cls + dfl_gain * L_dfl``, each term normalised by the sum
of the soft class targets of the positives (so the scale does not depend on how many boxes an
image holds).

* ``L_ciou`` (complete IoU) rewards overlap, centre distance and aspect ratio together: the box as
  a whole.
* ``L_dfl`` (distribution focal loss) is the edge term: for each of the four edges it pushes the
  predicted distribution onto the two bins around the true distance, with weights that make its
  expected value the true distance. Every edge is fitted on its own and to sub-pixel resolution,
  which is what a box-height-to-range pipeline needs.
* ``L_cls`` is binary cross-entropy against the assigner's IoU-aware soft targets, so a high score
  means a well-placed box (and the best-scoring box is the one worth keeping).

A box flagged ``ignore`` (a ``difficult`` label: one its annotator could not vouch for) is neither
learned nor background: it is never assigned, and at anchor points inside it that no other box
claims, its class's score has no loss (mmdetection's ``gt_bboxes_ignore``).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from workbench.core.detection.decode import STRIDES

from .assign import EPS, TaskAlignedAssigner, points_inside
from .model import dfl_expectation, make_anchors_torch


def ciou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Complete IoU of paired xyxy boxes ``(K, 4)``, ``(K, 4)`` -> ``(K,)`` (1 is a perfect match)."""
    lt, rb = torch.maximum(a[:, :2], b[:, :2]), torch.minimum(a[:, 2:], b[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    wa, ha = (a[:, 2] - a[:, 0]).clamp(min=EPS), (a[:, 3] - a[:, 1]).clamp(min=EPS)
    wb, hb = (b[:, 2] - b[:, 0]).clamp(min=EPS), (b[:, 3] - b[:, 1]).clamp(min=EPS)
    iou = inter / (wa * ha + wb * hb - inter + EPS)
    enclose = torch.maximum(a[:, 2:], b[:, 2:]) - torch.minimum(a[:, :2], b[:, :2])
    c2 = enclose.pow(2).sum(-1) + EPS  # squared diagonal of the enclosing box
    rho2 = ((a[:, :2] + a[:, 2:]) - (b[:, :2] + b[:, 2:])).pow(2).sum(-1) / 4  # squared centre distance
    v = (4 / math.pi**2) * (torch.atan(wb / hb) - torch.atan(wa / ha)).pow(2)
    with torch.no_grad():
        alpha = v / (v - iou + 1).clamp(min=1e-7)  # 1 + 1e-9 == 1 in float32: a perfect box would give 0/0
    return iou - (rho2 / c2 + v * alpha)


def dfl(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Distribution focal loss: logits ``(K, 4, R)``, target distances ``(K, 4)`` in bins -> ``(K,)``."""
    reg_max = logits.shape[-1]
    target = target.clamp(0, reg_max - 1 - 0.01)
    left = target.long()
    w_left = left + 1 - target  # weight of the bin below; the bin above gets 1 - w_left
    logp = logits.log_softmax(-1)
    loss = -(
        logp.gather(-1, left[..., None])[..., 0] * w_left
        + logp.gather(-1, (left + 1)[..., None])[..., 0] * (1 - w_left)
    )
    return loss.mean(-1)


class DetectionLoss:
    """Callable ``loss(raw, targets, size) -> (total, parts)`` for the raw detector output."""

    def __init__(
        self,
        num_classes: int,
        reg_max: int,
        *,
        box_gain: float = 7.5,
        cls_gain: float = 0.5,
        dfl_gain: float = 1.5,
        assigner: TaskAlignedAssigner | None = None,
        strides: tuple[int, ...] = STRIDES,
    ) -> None:
        self.nc, self.reg_max, self.strides = num_classes, reg_max, tuple(strides)
        self.gains = (box_gain, cls_gain, dfl_gain)
        self.assigner = assigner or TaskAlignedAssigner()

    def __call__(
        self, raw: torch.Tensor, targets: dict[str, torch.Tensor], size: int
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """``raw`` ``(B, N, 4R + C)``; ``targets``: ``boxes`` ``(B, M, 4)`` letterbox px, ``labels``,
        ``mask`` ``(B, M)``. Returns the loss to back-propagate and its terms as floats."""
        raw = raw.float()  # the loss runs in float32 also under autocast
        b, n, _ = raw.shape
        anchors, stride = make_anchors_torch(size, self.strides, raw.device)  # (N, 2), (N, 1)
        box_logits, cls_logits = raw[..., : 4 * self.reg_max], raw[..., 4 * self.reg_max :]
        ltrb = dfl_expectation(box_logits, self.reg_max)  # (B, N, 4) in strides
        pd_boxes = torch.cat([anchors - ltrb[..., :2] * stride, anchors + ltrb[..., 2:] * stride], -1)

        ignore = targets.get("ignore")
        ignore = targets["mask"] & ignore if ignore is not None else None
        learn = targets["mask"] & ~ignore if ignore is not None else targets["mask"]
        with torch.no_grad():
            t_boxes, t_scores, fg = self.assigner(
                cls_logits.sigmoid(), pd_boxes, anchors, targets["labels"], targets["boxes"], learn
            )
        norm = t_scores.sum().clamp(min=1.0)
        weight_cls = None
        if ignore is not None and ignore.any():
            weight_cls = self._ignore_weight(anchors, targets, ignore, fg)
        loss_cls = F.binary_cross_entropy_with_logits(
            cls_logits, t_scores, weight=weight_cls, reduction="sum"
        ) / norm

        if fg.any():
            weight = t_scores.sum(-1)[fg]  # (K,)
            loss_box = ((1.0 - ciou(pd_boxes[fg], t_boxes[fg])) * weight).sum() / norm
            anc, st = anchors.expand(b, n, 2)[fg], stride.expand(b, n, 1)[fg]
            t_ltrb = (
                torch.cat([anc - t_boxes[fg][:, :2], t_boxes[fg][:, 2:] - anc], -1) / st
            )  # (K, 4) in strides
            loss_dfl = (dfl(box_logits[fg].view(-1, 4, self.reg_max), t_ltrb) * weight).sum() / norm
        else:
            loss_box = loss_dfl = raw.sum() * 0.0  # keeps the graph (and DDP) connected
        g_box, g_cls, g_dfl = self.gains
        total = g_box * loss_box + g_cls * loss_cls + g_dfl * loss_dfl
        parts = {
            "box": float(loss_box.detach()),
            "cls": float(loss_cls.detach()),
            "dfl": float(loss_dfl.detach()),
        }
        return total, parts

    def _ignore_weight(
        self, anchors: torch.Tensor, targets: dict[str, torch.Tensor], ignore: torch.Tensor, fg: torch.Tensor
    ) -> torch.Tensor:
        """``(B, N, C)`` class-loss weights: 0 for an ignored box's class at the anchor points inside
        it that are not positives of another box, 1 elsewhere."""
        inside = points_inside(anchors, targets["boxes"]) & ignore[..., None]  # (B, M, N)
        onehot = F.one_hot(targets["labels"].long().clamp(min=0), self.nc).float()  # (B, M, C)
        hidden = torch.einsum("bmn,bmc->bnc", inside.float(), onehot) > 0  # (B, N, C)
        return (~(hidden & ~fg[..., None])).float()
