"""Classification of whole recordings (object category from one behavior's streams) as a LightningModule."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F
from torchmetrics import MetricCollection
from torchmetrics.classification import MulticlassAccuracy, MulticlassF1Score

from mmnet.data.cy101.streaming import kept_steps
from mmnet.models.classifier import build_classifier
from mmnet.spec import Spec
from mmnet.tasks.base import BaseTask

MODALITIES = ("vision", "audio", "haptic")


def time_steps(name: str, x: torch.Tensor) -> int:
    """The steps of a modality's batch on its time axis: vision's ``T`` (axis 1), the last axis else."""
    return x.shape[1] if name == "vision" else x.shape[-1]


def truncate(batch: dict, fraction: float) -> dict:
    """Keep the first ``fraction`` of every stream's time axis (the last axis but vision's ``T``).

    Each keeps `~mmnet.data.cy101.streaming.kept_steps` of its steps (the rule a stream shares, so that
    its estimates equal these). What comes after is set to zero: the training mean for the normalised
    audio and haptic streams, and for vision the last kept frame is repeated, so a model sees an
    interaction that stopped early.
    """
    out = dict(batch)
    for name in MODALITIES:
        if name not in batch:
            continue
        x = batch[name]
        length = time_steps(name, x)
        keep = kept_steps(fraction, length)
        if keep >= length:
            continue
        if name == "vision":
            tail = x[:, keep - 1 : keep].expand(-1, length - keep, *x.shape[2:])
            out[name] = torch.cat([x[:, :keep], tail], dim=1)
        else:
            out[name] = torch.cat([x[..., :keep], torch.zeros_like(x[..., keep:])], dim=-1)
    return out


class CategorizeTask(BaseTask):
    """Cross-entropy on logits, Adam with weight decay, accuracy and macro F1 per split (``val_acc``
    selects the checkpoint).

    Args:
        spec: the datamodule's `~mmnet.spec.Spec` (classes, modality shapes and rates, normaliser
            statistics); saved in the checkpoint so that a model can be rebuilt without the dataset.
        model: the model configuration for `mmnet.models.classifier.build_classifier`.
        lr: Adam learning rate.
        weight_decay: L2 penalty, applied by the optimiser (it acts: it is part of every update).
        label_smoothing: cross-entropy label smoothing.
        frozen: freeze the modality networks (each modality's encoder and its head in the fusion): no
            gradient reaches them and they stay in eval mode (batch norm statistics and dropout fixed), so
            that only the fusion layer trains (the ``staged`` schedule, `mmnet.tasks.categorize.schedules`).
    """

    def __init__(
        self,
        spec: Spec | Mapping,
        model: Mapping,
        lr: float = 1e-4,
        weight_decay: float = 0.0,
        label_smoothing: float = 0.0,
        frozen: bool = False,
    ) -> None:
        super().__init__(spec, model, lr, weight_decay)

    def configure_models(self) -> None:
        self.model = build_classifier(self.spec, self.hparams.model)
        for module in self.modality_networks():
            module.requires_grad_(not self.hparams.frozen)

    def modality_networks(self) -> list[torch.nn.Module]:
        """Each modality's encoder and its head in the fusion (where the fusion has per-modality heads)."""
        heads = getattr(self.model.fusion, "heads", {})
        return [*self.model.encoders.values(), *(heads[m] for m in heads)]

    def train(self, mode: bool = True):
        super().train(mode)
        if self.hparams.frozen:
            for module in self.modality_networks():
                module.eval()
        return self

    def configure_metrics(self) -> MetricCollection:
        n = len(self.classes)
        return MetricCollection(
            {"acc": MulticlassAccuracy(n, average="micro"), "macro_f1": MulticlassF1Score(n, average="macro")}
        )

    def forward(
        self,
        batch: dict,
        modalities: Sequence[str] | None = None,
        features: Mapping[str, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """Logits ``[B, n_classes]`` (``features``: encoder outputs computed already, as the model's)."""
        return self.model(batch, modalities, features=features)

    def evaluate(self, batch: dict, stage: str):
        logits = self(batch)
        loss = F.cross_entropy(logits, batch["label"], label_smoothing=self.hparams.label_smoothing)
        return loss, logits.detach(), batch["label"], len(batch["label"])

    @torch.no_grad()
    def probabilities(
        self,
        batch: dict,
        fractions: Sequence[float] = (1.0,),
        modalities: Sequence[str] | None = None,
        max_rows: int | None = None,
    ) -> torch.Tensor:
        """Class probabilities ``[B, len(fractions), n_classes]`` with inputs truncated to each fraction.

        ``max_rows`` None: one pass per fraction, the fastest on this project's 2-core CPU (stacking the
        ten truncations of a batch of 5 took 5x as long, `bench/train_step.py`), in which each encoder
        with a ``truncated`` encodes every fraction's cut at once (`_one_pass_per_fraction`). An int
        stacks the truncated copies, ``B * len(fractions)`` rows fraction by fraction, into passes of at
        most ``max_rows`` rows (at least one fraction's ``B``), which a GPU runs faster. Either way the same
        probabilities up to float rounding (eval mode: every row is computed alone).
        """
        was_training = self.training
        self.eval()
        if max_rows is None:
            probs = self._one_pass_per_fraction(batch, fractions, modalities)
        else:
            probs = self._stacked_passes(batch, fractions, modalities, max_rows)
        self.train(was_training)
        return probs.transpose(0, 1)

    def _one_pass_per_fraction(
        self, batch: dict, fractions: Sequence[float], modalities: Sequence[str] | None
    ) -> torch.Tensor:
        """``[len(fractions), B, n_classes]``; the encoders that can encode every fraction's cut at once
        do so, with `truncate`'s cuts: the vision TT-GRU (`VisionTTGRU.truncated`, the frames' input map
        and the kept frames' states shared), the audio CNN (`AudioCNN.truncated`, its first
        convolution shared) and the haptic CNN (`HapticCNN.truncated`, the cuts in one batch)."""
        used = self.model.modalities if modalities is None else modalities
        shared = {}
        for m in used:
            if m in batch and m in self.model.encoders and hasattr(self.model.encoders[m], "truncated"):
                keeps = [kept_steps(f, time_steps(m, batch[m])) for f in fractions]
                shared[m] = self.model.encoders[m].truncated(batch[m], keeps)
        rest = {m: v for m, v in batch.items() if m not in shared}
        probs = []
        for k, f in enumerate(fractions):
            logits = self(truncate(rest, f), modalities, {m: v[k] for m, v in shared.items()})
            probs.append(F.softmax(logits, dim=-1))
        return torch.stack(probs)

    def _stacked_passes(
        self, batch: dict, fractions: Sequence[float], modalities: Sequence[str] | None, max_rows: int
    ) -> torch.Tensor:
        """``[len(fractions), B, n_classes]``, the truncated copies stacked into passes of at most
        ``max_rows`` rows (at least one fraction's ``B``)."""
        streams = [m for m in MODALITIES if m in batch]
        rows = len(batch[streams[0]])
        per_chunk = max(1, max_rows // max(rows, 1))
        probs = []
        for start in range(0, len(fractions), per_chunk):
            chunk = [truncate(batch, f) for f in fractions[start : start + per_chunk]]
            stacked = {m: torch.cat([c[m] for c in chunk]) for m in streams}
            logits = self(stacked, modalities)
            probs.append(F.softmax(logits, dim=-1).unflatten(0, (len(chunk), rows)))
        return torch.cat(probs)
