"""Grounding accuracy: the share of expressions whose predicted box overlaps a right box at IoU > 0.5
(the metric of the sorting paper, Sec. 7.1.3, after its reference [2]); IoU is torchvision's."""

from __future__ import annotations

import torch
from torchmetrics import Metric
from torchvision.ops import box_iou

IOU_HIT = 0.5


def box_hits(predicted: torch.Tensor, right: torch.Tensor, threshold: float = IOU_HIT) -> torch.Tensor:
    """Whether each predicted box overlaps one of its right boxes at IoU above ``threshold``.

    Args:
        predicted: ``[E, 4]`` boxes (xyxy).
        right: ``[E, K, 4]`` the right boxes of each expression; padding boxes of zero area never match.

    Returns:
        bool ``[E]``.
    """
    if len(predicted) == 0:
        return torch.zeros(0, dtype=torch.bool)
    iou = torch.stack([box_iou(p[None], r)[0] for p, r in zip(predicted.float(), right.float(), strict=True)])
    return (iou > threshold).any(-1)


class GroundingAccuracy(Metric):
    """Accuracy at IoU > 0.5 over every expression seen; ``update(predicted [E, 4], right [E, K, 4])``."""

    higher_is_better = True
    full_state_update = False

    def __init__(self, threshold: float = IOU_HIT, **kwargs) -> None:
        super().__init__(**kwargs)
        self.threshold = threshold
        self.add_state("hits", default=torch.tensor(0.0), dist_reduce_fx="sum")
        self.add_state("total", default=torch.tensor(0.0), dist_reduce_fx="sum")

    def update(self, predicted: torch.Tensor, right: torch.Tensor) -> None:
        hits = box_hits(predicted.detach().cpu(), right.detach().cpu(), self.threshold)
        self.hits += hits.sum().to(self.hits.device)
        self.total += len(hits)

    def compute(self) -> torch.Tensor:
        return self.hits / self.total.clamp(min=1)
