"""Bottle-contents classification from manipulation sounds, as a LightningModule.

The paper's Bi-GRU over MFCC frames (`BiGRUClassifier`) or its baseline, VGGish trained from scratch on
log-mel patches (`VGGish`); cross-entropy on logits, Adam with weight decay, accuracy per split
(``val_acc`` selects the checkpoint). Batches are `mmnet.data.bottle_datamodule` dicts.
"""

from __future__ import annotations

import lightning
import torch
import torch.nn.functional as F
from torchmetrics import MetricCollection
from torchmetrics.classification import MulticlassAccuracy

from mmnet.models.bottle_classifier import BiGRUClassifier
from mmnet.models.vggish import VGGish


class ContentsTask(lightning.LightningModule):
    """Args:
    spec: the datamodule's spec (``classes``, ``input_shape``), saved in the checkpoint.
    model: the model configuration (`mmnet.config.ContentsModelConfig` as a dict).
    lr: Adam learning rate.
    weight_decay: L2 penalty, part of every update.
    """

    def __init__(self, spec: dict, model: dict, lr: float = 1e-3, weight_decay: float = 0.0) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.classes = list(spec["classes"])
        n = len(self.classes)
        if model["kind"] == "bigru":
            self.model = BiGRUClassifier(
                n, spec["input_shape"][-1], model["hidden"], model["layers"], model["dropout"]
            )
        elif model["kind"] == "vggish":
            self.model = VGGish(n, model["width"])
        else:
            raise ValueError(f"model.kind={model['kind']!r}: expected 'bigru' or 'vggish'")
        metrics = MetricCollection({"acc": MulticlassAccuracy(n, average="micro")})
        self.train_metrics = metrics.clone(prefix="train_")
        self.val_metrics = metrics.clone(prefix="val_")

    def forward(self, batch: dict) -> torch.Tensor:
        """``[B, C]`` logits."""
        return self.model(batch["x"], batch["lengths"])

    def _step(self, batch: dict, metrics: MetricCollection, prefix: str) -> torch.Tensor:
        logits = self(batch)
        loss = F.cross_entropy(logits, batch["label"])
        metrics.update(logits, batch["label"])
        self.log(f"{prefix}_loss", loss, prog_bar=True, batch_size=len(batch["label"]))
        self.log_dict(metrics, prog_bar=True, batch_size=len(batch["label"]))
        return loss

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        return self._step(batch, self.train_metrics, "train")

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        self._step(batch, self.val_metrics, "val")

    def configure_optimizers(self):
        return torch.optim.Adam(self.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay)
