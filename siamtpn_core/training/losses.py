"""The SiamTPN training objective: weighted cross-entropy, GIoU and L1 (and, with a teacher, distillation)."""
from dataclasses import dataclass
from typing import Dict

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class LossWeights:
    """Official weights of the three terms; `distill` weighs the teacher's term (0: none, official)."""

    cls: float = 5.0
    giou: float = 2.0
    l1: float = 2.0
    distill: float = 0.0


def grid_points(grid: int, device: torch.device = torch.device('cpu')) -> torch.Tensor:
    """(grid², 2) normalised x, y of the grid points, row-major."""
    centres = (torch.arange(grid, dtype=torch.float32, device=device) + 0.5) / grid
    ys, xs = torch.meshgrid(centres, centres, indexing='ij')
    return torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=1)


def ltrb_to_xyxy(ltrb: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Side distances (…, 4) at `points` (…, 2) to normalised x1, y1, x2, y2."""
    return torch.cat([points - ltrb[..., :2], points + ltrb[..., 2:]], dim=-1)


def generalized_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Element-wise GIoU of two (N, 4) xyxy box sets."""
    area_a = (a[:, 2] - a[:, 0]).clamp(min=0) * (a[:, 3] - a[:, 1]).clamp(min=0)
    area_b = (b[:, 2] - b[:, 0]).clamp(min=0) * (b[:, 3] - b[:, 1]).clamp(min=0)
    lt, rb = torch.max(a[:, :2], b[:, :2]), torch.min(a[:, 2:], b[:, 2:])
    inter = (rb - lt).clamp(min=0).prod(dim=1)
    union = area_a + area_b - inter
    iou = inter / union.clamp(min=1e-7)
    hull = (torch.max(a[:, 2:], b[:, 2:]) - torch.min(a[:, :2], b[:, :2])).clamp(min=0).prod(dim=1)
    return iou - (hull - union) / hull.clamp(min=1e-7)


def distillation_loss(cls_logits: torch.Tensor, teacher: torch.Tensor,
                      distilled: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of the student's classes against the teacher's soft foreground (N, G²).

    Averaged over the grid points of the samples marked `distilled`; zero (with a graph) when none is.
    """
    if not distilled.any():
        return cls_logits.sum() * 0.0
    log_p = F.log_softmax(cls_logits[distilled], dim=-1)
    soft = teacher[distilled]
    return -(soft * log_p[..., 1] + (1.0 - soft) * log_p[..., 0]).mean()


def siamtpn_loss(cls_logits: torch.Tensor, box_ltrb: torch.Tensor, batch: Dict[str, torch.Tensor],
                 weights: LossWeights = LossWeights()) -> Dict[str, torch.Tensor]:
    """Loss terms for network outputs (N, G², 2) and (N, G², 4) against the batch's labels.

    Cross-entropy over every grid point (positive = centerness above threshold); GIoU and L1 of the
    clamped, normalised xyxy boxes at the points inside the target box.
    """
    labels = batch['positive'].long()
    ce = F.cross_entropy(cls_logits.reshape(-1, 2), labels.reshape(-1))
    grid = int(round(cls_logits.shape[1] ** 0.5))
    points = grid_points(grid, cls_logits.device).expand(cls_logits.shape[0], -1, -1)
    inside = batch['inside']
    if inside.any():
        predicted = ltrb_to_xyxy(box_ltrb, points)[inside].clamp(0.0, 1.0)
        target = batch['box'][:, None, :].expand(-1, inside.shape[1], -1)[inside]
        giou = (1.0 - generalized_iou(predicted, target)).mean()
        l1 = F.l1_loss(predicted, target)
    else:
        giou = l1 = box_ltrb.sum() * 0.0
    total = weights.cls * ce + weights.giou * giou + weights.l1 * l1
    terms = {'cls': ce.detach(), 'giou': giou.detach(), 'l1': l1.detach()}
    if weights.distill and 'teacher' in batch:
        distill = distillation_loss(cls_logits, batch['teacher'], batch['distilled'])
        total = total + weights.distill * distill
        terms['distill'] = distill.detach()
    return {'loss': total, **terms}
