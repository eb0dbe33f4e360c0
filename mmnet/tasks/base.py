"""The base task: what every family's LightningModule shares.

A task is built from the datamodule's `~mmnet.spec.Spec` and the model configuration (a plain dict),
both saved in its checkpoints, so ``Task.load_from_checkpoint(path)`` rebuilds it without the dataset.
It trains with Adam (weight decay is part of every update; fused, `adam`), keeps one
``MetricCollection`` cloned with ``train_``/``val_``/``test_`` prefixes, logs ``<stage>_loss``, and names
the validation metric that selects the checkpoint (``monitor``, maximised or minimised as ``mode``
says).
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
        """Adam over the parameters that train (`adam`)."""
        return adam(self.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay)


def adam(parameters, lr: float, weight_decay: float) -> torch.optim.Adam:
    """Adam with L2 weight decay over the ``parameters`` that require a gradient, fused into one kernel
    per step where every one is a floating tensor on the CPU or CUDA.

    The fused update is Adam's own, up to float rounding (parameters within 5e-6 of the per-parameter
    loop's after 200 float32 steps), and far faster where a model has a big layer: with the haptic
    network's 9.2 M-weight linear layer, the main job's Adam step took 40.6 ms as a loop against 5.2 ms
    fused on this 2-core CPU (`bench/train_step.py` times both).
    """
    trainable = [p for p in parameters if p.requires_grad]
    fused = all(p.is_floating_point() and p.device.type in ("cpu", "cuda") for p in trainable)
    return torch.optim.Adam(trainable, lr=lr, weight_decay=weight_decay, fused=fused)
