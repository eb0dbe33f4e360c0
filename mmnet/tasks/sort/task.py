"""Grounding referring expressions on tabletop scenes, as a LightningModule (the sorting paper, Sec. 5.1).

`mmnet.models.grounding.GroundingModel` scores every (anchor, cell) of the image for each expression;
the loss is [32]'s (softmax cross-entropy over positions plus the positives' box regression); the metric
is accuracy at IoU > 0.5 of the one predicted box against the boxes vision can tell the expression means
(``val_acc`` selects the checkpoint). Adam's learning rate follows a cosine to zero over the epochs.
Batches are `mmnet.data.scenes.datamodule` dicts.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torchmetrics import MetricCollection

from mmnet.metrics.grounding import GroundingAccuracy
from mmnet.models.grounding import GroundingModel, candidate_boxes, grounding_loss, top_boxes
from mmnet.spec import Spec
from mmnet.tasks.base import BaseTask


class GroundingTask(BaseTask):
    """Args:
    spec: the datamodule's `~mmnet.spec.Spec` (its vocabulary sizes the embedding), saved in checkpoints.
    model: `mmnet.config.GroundingModelConfig` as a dict, with ``anchors`` replaced by the ``[A, 2]``
        anchor shapes (input pixels) fitted on the training boxes.
    lr: Adam learning rate.
    weight_decay: L2 penalty, part of every update.
    """

    def __init__(self, spec: Spec | Mapping, model: Mapping, lr: float = 1e-3, weight_decay: float = 0.0):
        super().__init__(spec, model, lr, weight_decay)

    def configure_models(self) -> None:
        m = self.hparams.model
        self.model = GroundingModel(
            len(self.spec.vocabulary),
            m["anchors"],
            widths=m["widths"],
            blocks=m["blocks"],
            text_hidden=m["text_hidden"],
            fusion=m["fusion"],
            head=m["head"],
        )

    def configure_metrics(self) -> MetricCollection:
        return MetricCollection({"acc": GroundingAccuracy()})

    def forward(self, batch: dict) -> torch.Tensor:
        """``[E, A, h, w, 5]`` raw head outputs (float32)."""
        return self.model(batch["images"], batch["tokens"], batch["lengths"], batch["scene"]).float()

    def evaluate(self, batch: dict, stage: str):
        raw = self(batch)
        right = [r[:n] for r, n in zip(batch["right"], batch["n_right"].tolist(), strict=True)]
        loss = grounding_loss(raw, right, self.model.anchors, self.hparams.model["box_weight"])
        boxes, _ = top_boxes(raw.detach(), self.model.anchors)
        return loss, boxes, batch["right"], len(right)

    def configure_optimizers(self):
        """Adam with the learning rate annealed along a cosine to zero over the fit's epochs."""
        optimizer = super().configure_optimizers()
        epochs = max(int(self.trainer.max_epochs or 1), 1)
        return {
            "optimizer": optimizer,
            "lr_scheduler": torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, epochs),
        }

    @torch.no_grad()
    def ground(self, batch: dict) -> dict:
        """Each expression's best box and probability, and its candidates (`candidate_boxes`), in input
        pixels: ``{"box": [E, 4], "score": [E], "candidates": [(boxes [k, 4], probabilities [k])]}``."""
        raw = self(batch)
        box, score = top_boxes(raw, self.model.anchors)
        m = self.hparams.model
        candidates = candidate_boxes(raw, self.model.anchors, m["candidate_ratio"], m["candidate_iou"])
        return {"box": box, "score": score, "candidates": candidates}
