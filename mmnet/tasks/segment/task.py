"""Frame-level sub-action segmentation with a neural encoder and a sequence head, as a LightningModule.

The encoder (`BiGRUEncoder` or `TemporalConvEncoder`) runs over the feature frames of a whole recording;
the head is `HMMHead` (differentiable HMM: emissions from the network, loss the negative log forward
likelihood, frame-label or transcript-only supervision, Viterbi decoding through the free loop or the
grammar network) or `CTCHead` (CTC over the sub-action transcript, best-path decoding, frames by forced
alignment). Fusion: ``early`` runs one encoder over the concatenated audio and pose columns; ``learned``
runs one encoder per modality and a trained layer (linear + ReLU) over their concatenated outputs.

Batches are `mmnet.data.cereal.datamodule` dicts; ``val_frame_acc`` (frame accuracy of the decoded
validation recordings at the network's frame rate) selects the checkpoint.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from torch import nn
from torchmetrics import MetricCollection
from torchmetrics.classification import MulticlassAccuracy

from mmnet.models.heads import CTCHead, HMMHead, transcript_from_frames
from mmnet.models.hmm import Network
from mmnet.models.sequence import BiGRUEncoder, TemporalConvEncoder
from mmnet.spec import Spec
from mmnet.tasks.base import BaseTask
from mmnet.tasks.segment.grammar import cereal_grammar


def _encoder(cfg: dict, in_features: int) -> nn.Module:
    if cfg["name"] == "bigru":
        return BiGRUEncoder(in_features, cfg["hidden"], cfg["layers"], cfg["dropout"])
    if cfg["name"] == "tcn":
        return TemporalConvEncoder(in_features, cfg["hidden"], cfg["layers"], cfg["kernel"], cfg["dropout"])
    raise ValueError(f"model.encoder.name={cfg['name']!r}: expected 'bigru' or 'tcn'")


def merge_short_runs(labels: np.ndarray, min_frames: int) -> np.ndarray:
    """Relabel runs shorter than ``min_frames`` (but the last) with the label of the run before them (the
    first run: after it), so that every run can hold a ``min_frames``-state left-to-right path."""
    out = labels.copy()
    while True:
        change = np.flatnonzero(np.diff(out)) + 1
        starts = np.concatenate([[0], change])
        ends = np.concatenate([change, [len(out)]])
        short = [i for i in range(len(starts) - 1) if ends[i] - starts[i] < min_frames]
        if not short:
            return out
        i = short[0]
        out[starts[i] : ends[i]] = out[starts[i] - 1] if i > 0 else out[ends[i]]


class SegmentTask(BaseTask):
    """Encoder + sequence head trained with Adam (weight decay acts in every update); the validation frame
    accuracy (``val_frame_acc``, padding ignored) selects the checkpoint.

    Args:
        spec: the datamodule's `~mmnet.spec.Spec` (classes, each modality's columns, frame rate); saved
            in the checkpoint.
        model: the model configuration (`mmnet.config.SegmentModelConfig` as a dict).
        lr: Adam learning rate.
        weight_decay: L2 penalty.
    """

    monitor = "val_frame_acc"

    def __init__(
        self, spec: Spec | Mapping, model: Mapping, lr: float = 3e-3, weight_decay: float = 0.0
    ) -> None:
        super().__init__(spec, model, lr, weight_decay)

    def configure_metrics(self) -> MetricCollection:
        return MetricCollection(
            {"frame_acc": MulticlassAccuracy(len(self.classes), average="micro", ignore_index=-1)}
        )

    def configure_models(self) -> None:
        spec, cfg = self.spec, self.hparams.model
        columns = {m: s.columns for m, s in spec.modalities.items()}
        if cfg["fusion"] == "early":
            self.encoders = nn.ModuleDict({"all": _encoder(cfg["encoder"], spec.in_features)})
            width = self.encoders["all"].out_features
            self.fuse = nn.Identity()
        elif cfg["fusion"] == "learned":
            self.encoders = nn.ModuleDict(
                {m: _encoder(cfg["encoder"], b - a) for m, (a, b) in columns.items()}
            )
            total = sum(e.out_features for e in self.encoders.values())
            width = cfg["encoder"]["hidden"] * 2
            self.fuse = nn.Sequential(nn.Linear(total, width), nn.ReLU())
        else:
            raise ValueError(
                f"model.fusion={cfg['fusion']!r}: the neural models fuse 'early' or 'learned' "
                "(late fusion of per-modality scores is the classical HMMs', model=hmm)"
            )
        n = len(self.classes)
        if cfg["head"] == "hmm":
            priors = cfg["hmm"].get("state_priors")
            self.head = HMMHead(
                width,
                n,
                cfg["hmm"]["states"],
                exit_prob=cfg["hmm"]["exit_prob"],
                state_priors=cfg["supervision"] == "transcript" if priors is None else priors,
            )
            if cfg["hmm"]["grammar"]:
                net = cereal_grammar(tuple(self.classes))
                self.composite = self.head.compose(Network.from_edges(net.labels, net.edges, net.starts))
            else:
                self.composite = None
        elif cfg["head"] == "ctc":
            self.head = CTCHead(width, n)
        else:
            raise ValueError(f"model.head={cfg['head']!r}: expected 'hmm' or 'ctc'")
        if cfg["supervision"] not in ("frames", "transcript"):
            raise ValueError(f"model.supervision={cfg['supervision']!r}: expected 'frames' or 'transcript'")

    def encode(self, batch: dict) -> torch.Tensor:
        """``[B, T, width]`` per-frame encodings of ``batch["features"]`` ``[B, T, D]``."""
        x, lengths = batch["features"], batch["lengths"]
        if "all" in self.encoders:
            return self.encoders["all"].sequence(x, lengths)
        parts = [
            enc.sequence(x[..., slice(*self.spec.modalities[m].columns)], lengths)
            for m, enc in self.encoders.items()
        ]
        return self.fuse(torch.cat(parts, dim=-1))

    def _transcripts(self, batch: dict) -> list[list[int]]:
        return [
            transcript_from_frames(batch["labels"][b, :n]) for b, n in enumerate(batch["lengths"].tolist())
        ]

    def loss(self, batch: dict, encoded: torch.Tensor) -> torch.Tensor:
        cfg, lengths = self.hparams.model, batch["lengths"]
        if cfg["head"] == "ctc":
            return self.head.loss(encoded, lengths, self._transcripts(batch))
        if cfg["supervision"] == "transcript":
            return self.head.loss(encoded, lengths, transcripts=self._transcripts(batch))
        states = cfg["hmm"]["states"]
        labels = batch["labels"].clone()
        for b, n in enumerate(lengths.tolist()):
            merged = merge_short_runs(labels[b, :n].cpu().numpy(), states)
            labels[b, :n] = torch.from_numpy(merged)
        return self.head.loss(encoded, lengths, frame_labels=labels)

    @torch.no_grad()
    def decode(self, batch: dict) -> torch.Tensor:
        """``[B, T]`` class index per network frame (-1 on padding)."""
        encoded = self.encode(batch)
        if self.hparams.model["head"] == "ctc":
            return self.head.segment(encoded, batch["lengths"])
        return self.head.decode(encoded, batch["lengths"], composite=self.composite)

    def evaluate(self, batch: dict, stage: str):
        size = len(batch["lengths"])
        loss = self.loss(batch, self.encode(batch))
        if stage == "train":
            return loss, None, None, size
        return loss, self.decode(batch).clamp(min=0), batch["labels"], size
