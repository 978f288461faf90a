"""Which anchor points learn which ground-truth box: task-aligned assignment (TOOD, as in YOLOv8).

For every ground-truth box ``g`` and anchor point ``a`` inside it, the alignment metric is
``t = s^alpha * u^beta``, with ``s`` the predicted score of ``g``'s class at ``a`` and ``u`` the IoU
of ``a``'s predicted box with ``g``. The ``topk`` anchors by ``t`` become positives of ``g`` (an
anchor claimed by several boxes goes to the box it overlaps most). Their class targets are soft:
``t`` rescaled so that the best anchor of each box gets that box's best IoU. Anchors are thereby
chosen by how well they already *localise* the box, not only by where they sit, which is what
lets the box loss push edges to the pixel.

A box too small to contain any anchor point (under one stride-8 cell) still gets the anchor
nearest to its centre as a candidate, so no labelled landmark goes unlearned.
"""

from __future__ import annotations

import torch

EPS = 1e-9


def box_iou_pairwise(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """IoU of broadcastable xyxy boxes ``(..., 4)`` and ``(..., 4)`` -> ``(...)``."""
    lt = torch.maximum(a[..., :2], b[..., :2])
    rb = torch.minimum(a[..., 2:], b[..., 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    area_a = (a[..., 2:] - a[..., :2]).clamp(min=0).prod(-1)
    area_b = (b[..., 2:] - b[..., :2]).clamp(min=0).prod(-1)
    return inter / (area_a + area_b - inter + EPS)


def points_inside(anchors: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """``(B, M, N)``: anchor points ``(N, 2)`` strictly inside each xyxy box ``(B, M, 4)``."""
    a = anchors[None, None]  # (1, 1, N, 2)
    return torch.cat([a - boxes[:, :, None, :2], boxes[:, :, None, 2:] - a], -1).amin(-1) > EPS


class TaskAlignedAssigner:
    """Task-aligned assignment; call it under ``torch.no_grad()`` with detached predictions."""

    def __init__(self, topk: int = 10, alpha: float = 0.5, beta: float = 6.0) -> None:
        self.topk, self.alpha, self.beta = topk, alpha, beta

    def __call__(
        self,
        pd_scores: torch.Tensor,  # (B, N, C) sigmoid scores
        pd_boxes: torch.Tensor,  # (B, N, 4) xyxy, letterbox pixels
        anchors: torch.Tensor,  # (N, 2) anchor points
        gt_labels: torch.Tensor,  # (B, M) class ids
        gt_boxes: torch.Tensor,  # (B, M, 4)
        gt_mask: torch.Tensor,  # (B, M) True where a ground truth box is real (not padding)
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Target boxes ``(B, N, 4)``, target scores ``(B, N, C)`` and the foreground mask ``(B, N)``."""
        b, n, c = pd_scores.shape
        m = gt_boxes.shape[1]
        if m == 0:
            return (
                pd_boxes.new_zeros(b, n, 4),
                pd_scores.new_zeros(b, n, c),
                pd_scores.new_zeros(b, n, dtype=torch.bool),
            )
        candidates = self._candidates(anchors, gt_boxes) & gt_mask[..., None]  # (B, M, N)
        overlaps = box_iou_pairwise(gt_boxes[:, :, None], pd_boxes[:, None]).clamp(min=0)  # (B, M, N)
        overlaps = overlaps * candidates
        labels = gt_labels.long().clamp(min=0)
        cls_scores = pd_scores.gather(2, labels[:, None, :].expand(b, n, m)).transpose(1, 2)  # (B, M, N)
        align = cls_scores.pow(self.alpha) * overlaps.pow(self.beta) * candidates  # (B, M, N)

        k = min(self.topk, n)
        top_idx = align.topk(k, dim=-1).indices  # (B, M, k)
        pos = torch.zeros_like(candidates).scatter_(-1, top_idx, True) & candidates  # (B, M, N)

        # An anchor claimed by several boxes keeps only the one it overlaps most.
        multi = pos.sum(1, keepdim=True) > 1  # (B, 1, N)
        best_gt = overlaps.argmax(1, keepdim=True)  # (B, 1, N)
        only_best = torch.zeros_like(pos).scatter_(1, best_gt, True)
        pos = torch.where(multi, only_best & pos.any(1, keepdim=True), pos)
        fg = pos.any(1)  # (B, N)
        gt_idx = pos.float().argmax(1)  # (B, N)

        target_boxes = gt_boxes.gather(1, gt_idx[..., None].expand(b, n, 4))  # (B, N, 4)
        target_labels = labels.gather(1, gt_idx)  # (B, N)
        target_scores = torch.zeros_like(pd_scores).scatter_(2, target_labels[..., None], 1.0)
        target_scores = target_scores * fg[..., None]

        # Soft targets: each box's best anchor gets that box's best IoU, the others in proportion.
        align = align * pos
        norm = align * overlaps.amax(-1, keepdim=True) / (align.amax(-1, keepdim=True) + EPS)  # (B, M, N)
        target_scores = target_scores * norm.amax(1)[..., None]  # (B, N, C)
        return target_boxes, target_scores, fg

    @staticmethod
    def _candidates(anchors: torch.Tensor, gt_boxes: torch.Tensor) -> torch.Tensor:
        """``(B, M, N)``: anchor points strictly inside each box, plus each box's nearest anchor."""
        inside = points_inside(anchors, gt_boxes)
        centres = (gt_boxes[..., :2] + gt_boxes[..., 2:]) / 2  # (B, M, 2)
        nearest = (anchors[None, None] - centres[:, :, None]).pow(2).sum(-1).argmin(-1)  # (B, M)
        return inside.scatter(-1, nearest[..., None], True)
