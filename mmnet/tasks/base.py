"""The base task: what every family's LightningModule shares.

A task is built from the datamodule's `~mmnet.spec.Spec` and the model configuration (a plain dict),
both saved in its checkpoints, so ``Task.load_from_checkpoint(path)`` rebuilds it without the dataset.
It trains with Adam (weight decay is part of every update), keeps one ``MetricCollection`` cloned with
``train_``/``val_``/``test_`` prefixes, logs ``<stage>_loss``, and names the validation metric that
selects the checkpoint (``monitor``, maximised or minimised as ``mode`` says).
"""

from __future__ import annotations

from collections.abc import Mapping

import lightning
import torch
from torchmetrics import MetricCollection

from mmnet.spec import Spec


class BaseTask(lightning.LightningModule):
    """Subclasses build their model in :meth:`configure_models`, their metrics in
    :meth:`configure_metrics`, and compute one batch's loss, predictions and targets in :meth:`evaluate`.

    Args:
        spec: the datamodule's spec (a `Spec`, or its dict as checkpoints hold it).
        model: the model configuration (``cfg.model`` as a dict without its ``name``).
        lr: Adam learning rate.
        weight_decay: L2 penalty, applied by the optimiser in every update.
    """

    monitor: str = "val_acc"
    """The logged validation metric that selects the checkpoint."""
    mode: str = "max"
    """Whether ``monitor`` is better when higher (``max``) or lower (``min``)."""

    def __init__(self, spec: Spec | Mapping, model: Mapping, lr: float, weight_decay: float = 0.0) -> None:
        super().__init__()
        self.spec = Spec.from_dict(spec)
        self.save_hyperparameters(ignore=["spec"])
        self.hparams["spec"] = self.spec.as_dict()
        self.classes = list(self.spec.classes)
        self.configure_models()
        metrics = self.configure_metrics()
        self.train_metrics = metrics.clone(prefix="train_")
        self.val_metrics = metrics.clone(prefix="val_")
        self.test_metrics = metrics.clone(prefix="test_")

    def configure_models(self) -> None:
        raise NotImplementedError

    def configure_metrics(self) -> MetricCollection:
        raise NotImplementedError

    def evaluate(
        self, batch: dict, stage: str
    ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor, int]:
        """``(loss, predictions or None to update no metric, targets, examples in the batch)``."""
        raise NotImplementedError

    def _step(self, batch: dict, stage: str) -> torch.Tensor:
        loss, preds, target, size = self.evaluate(batch, stage)
        self.log(
            f"{stage}_loss",
            loss,
            prog_bar=stage != "test",
            on_step=stage == "train",
            on_epoch=True,  # the epoch's mean, also for epochs of fewer batches than the logging interval
            batch_size=size,
            sync_dist=True,
        )
        if preds is not None:
            metrics = getattr(self, f"{stage}_metrics")
            metrics.update(preds, target)
            self.log_dict(metrics, prog_bar=stage == "val", on_step=False, on_epoch=True, batch_size=size)
        return loss

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        return self._step(batch, "train")

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        self._step(batch, "val")

    def test_step(self, batch: dict, batch_idx: int) -> None:
        self._step(batch, "test")

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(self.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay)
