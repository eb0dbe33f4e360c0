"""Bottle-contents classification from manipulation sounds, as a LightningModule.

The paper's Bi-GRU over MFCC frames (`BiGRUClassifier`) or its baseline, VGGish trained from scratch on
log-mel patches (`VGGish`); cross-entropy on logits, Adam with weight decay, accuracy per split
(``val_acc`` selects the checkpoint). Batches are `mmnet.data.bottles.datamodule` dicts.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F
from torchmetrics import MetricCollection
from torchmetrics.classification import MulticlassAccuracy

from mmnet.errors import ConfigError
from mmnet.models.sequence_classifier import BiGRUClassifier
from mmnet.models.vggish import VGGish
from mmnet.spec import Spec
from mmnet.tasks.base import BaseTask


class ContentsTask(BaseTask):
    """Args:
    spec: the datamodule's `~mmnet.spec.Spec` (classes; the ``audio`` stream's frame or patch shape),
        saved in the checkpoint.
    model: the model configuration (`mmnet.config.ContentsModelConfig` as a dict).
    lr: Adam learning rate.
    weight_decay: L2 penalty, part of every update.
    """

    def __init__(
        self, spec: Spec | Mapping, model: Mapping, lr: float = 1e-3, weight_decay: float = 0.0
    ) -> None:
        super().__init__(spec, model, lr, weight_decay)

    def configure_models(self) -> None:
        model, n = self.hparams.model, len(self.classes)
        if model["kind"] == "bigru":
            in_features = self.spec.modalities["audio"].shape[-1]
            self.model = BiGRUClassifier(n, in_features, model["hidden"], model["layers"], model["dropout"])
        elif model["kind"] == "vggish":
            self.model = VGGish(n, model["width"])
        else:
            raise ConfigError(f"model.kind={model['kind']!r}: expected 'bigru' or 'vggish'")

    def configure_metrics(self) -> MetricCollection:
        return MetricCollection({"acc": MulticlassAccuracy(len(self.classes), average="micro")})

    def forward(self, batch: dict) -> torch.Tensor:
        """``[B, C]`` logits."""
        return self.model(batch["x"], batch["lengths"])

    def evaluate(self, batch: dict, stage: str):
        logits = self(batch)
        return F.cross_entropy(logits, batch["label"]), logits, batch["label"], len(batch["label"])
