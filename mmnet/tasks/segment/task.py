"""Frame-level sub-action segmentation with a neural encoder and a sequence head, as a LightningModule.

The encoder (`BiGRUEncoder` or `TemporalConvEncoder`) runs over the feature frames of a whole recording;
the head is `HMMHead` (differentiable HMM: emissions from the network, loss the negative log forward
likelihood, frame-label or transcript-only supervision, Viterbi decoding through the free loop or the
grammar network) or `CTCHead` (CTC over the sub-action transcript, best-path decoding, frames by forced
alignment). Fusion: ``early`` runs one encoder over the concatenated audio and pose columns; ``learned``
runs one encoder per modality and a trained layer (linear + ReLU) over their concatenated outputs.

Transcript supervision (``model.supervision=transcript``; CTC always) reads only the ordered label
sequence of each training recording (its frame labels collapsed to runs) and the recording's length.
With ``model.transcript_loss=viterbi`` (the default) both heads train by Viterbi training with a length
model: every step aligns each transcript to its frames by explicit-duration Viterbi on the network's
scaled label likelihoods (`mmnet.models.heads.segmental`), for the first ``model.warmup_epochs`` epochs
on the length model alone (a flat start), and trains on that alignment (HMM head: its frame-label loss;
CTC head: CTC within each segment). Test recordings are decoded the same way (``model.decoder``
``segmental``), through the task grammar (``model.grammar``).

Batches are `mmnet.data.cereal.datamodule` dicts. The checkpoint is selected on the validation
recordings: by ``val_frame_acc`` (frame accuracy of the decoded recordings at the network's frame rate)
under frame supervision, by ``val_transcript_edit`` (edit score of each decoded recording's label runs
against its transcript, garbage included) under transcript supervision, which sees no boundary there
either.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
from torch import nn
from torchmetrics import MetricCollection
from torchmetrics.classification import MulticlassAccuracy

from mmnet.errors import ConfigError
from mmnet.metrics.segmentation import edit_score
from mmnet.models.heads import CTCHead, HMMHead, transcript_from_frames
from mmnet.models.hmm import Network
from mmnet.models.sequence import BiGRUEncoder, TemporalConvEncoder
from mmnet.spec import Spec
from mmnet.tasks.base import BaseTask
from mmnet.tasks.segment.grammar import cereal_grammar


def resolved(cfg: Mapping) -> dict:
    """The model options with their ``None`` defaults resolved. Under transcript supervision with Viterbi
    training: ``decoder`` segmental and ``grammar`` on; otherwise ``decoder`` frames and ``grammar``
    ``hmm.grammar`` (what the heads did before Viterbi training). Keys a config lacks (a run saved before
    an option existed) read as the old behaviour: frame supervision, no grammar."""
    cfg = dict(cfg)
    viterbi = cfg.get("supervision") == "transcript" and cfg.get("transcript_loss") == "viterbi"
    if cfg.get("decoder") is None:
        cfg["decoder"] = "segmental" if viterbi else "frames"
    if cfg.get("grammar") is None:
        cfg["grammar"] = viterbi or bool((cfg.get("hmm") or {}).get("grammar"))
    return cfg


def _encoder(cfg: dict, in_features: int) -> nn.Module:
    if cfg["name"] == "bigru":
        return BiGRUEncoder(in_features, cfg["hidden"], cfg["layers"], cfg["dropout"])
    if cfg["name"] == "tcn":
        return TemporalConvEncoder(in_features, cfg["hidden"], cfg["layers"], cfg["kernel"], cfg["dropout"])
    raise ConfigError(f"model.encoder.name={cfg['name']!r}: expected 'bigru' or 'tcn'")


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
    """Encoder + sequence head trained with Adam (weight decay acts in every update; under transcript
    supervision with a cosine decay of the learning rate); the validation frame accuracy
    (``val_frame_acc``, padding ignored) selects the checkpoint under frame supervision, the validation
    transcript edit score (``val_transcript_edit``) under transcript supervision.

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
        if self.options["supervision"] == "transcript":
            self.monitor = "val_transcript_edit"

    def configure_metrics(self) -> MetricCollection:
        return MetricCollection(
            {"frame_acc": MulticlassAccuracy(len(self.classes), average="micro", ignore_index=-1)}
        )

    def configure_models(self) -> None:
        self.options = cfg = resolved(self.hparams.model)
        spec = self.spec
        if cfg["supervision"] not in ("frames", "transcript"):
            raise ConfigError(f"model.supervision={cfg['supervision']!r}: expected 'frames' or 'transcript'")
        if cfg["transcript_loss"] not in ("viterbi", "forward"):
            raise ConfigError(
                f"model.transcript_loss={cfg['transcript_loss']!r}: expected 'viterbi' or 'forward'"
            )
        if cfg["decoder"] not in ("frames", "segmental"):
            raise ConfigError(f"model.decoder={cfg['decoder']!r}: expected 'frames' or 'segmental'")
        if cfg["head"] == "ctc" and cfg["supervision"] != "transcript":
            raise ConfigError("model.head=ctc learns from transcripts: set model.supervision=transcript")
        if cfg["decoder"] == "segmental" and not (
            cfg["supervision"] == "transcript" and cfg["transcript_loss"] == "viterbi"
        ):
            raise ConfigError(
                "model.decoder=segmental needs the length model of Viterbi training: "
                "model.supervision=transcript with model.transcript_loss=viterbi"
            )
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
            raise ConfigError(
                f"model.fusion={cfg['fusion']!r}: the neural models fuse 'early' or 'learned' "
                "(late fusion of per-modality scores is the classical HMMs', model=hmm)"
            )
        n = len(self.classes)
        viterbi = cfg["transcript_loss"] == "viterbi"
        self.network = None
        if cfg["grammar"]:
            net = cereal_grammar(tuple(self.classes))
            self.network = Network.from_edges(net.labels, net.edges, net.starts)
        if cfg["head"] == "hmm":
            priors = cfg["hmm"].get("state_priors")
            forward_transcripts = cfg["supervision"] == "transcript" and not viterbi
            self.head = HMMHead(
                width,
                n,
                cfg["hmm"]["states"],
                exit_prob=cfg["hmm"]["exit_prob"],
                state_priors=forward_transcripts if priors is None else priors,
                transcript_loss=cfg["transcript_loss"],
                length_std=cfg["length_std"],
            )
            self.composite = self.head.compose(self.network) if self.network is not None else None
        elif cfg["head"] == "ctc":
            self.head = CTCHead(
                width, n, alignment="segmental" if viterbi else "free", length_std=cfg["length_std"]
            )
        else:
            raise ConfigError(f"model.head={cfg['head']!r}: expected 'hmm' or 'ctc'")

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

    def on_fit_start(self) -> None:
        """Transcript supervision: start the length model from every training transcript (unless a
        resumed checkpoint brought it), reading each recording's label runs and length only; before the
        sanity check, whose validation loss would otherwise start it from a validation recording."""
        segmenter = getattr(self.head, "segmenter", None)
        datamodule = getattr(self.trainer, "datamodule", None)
        if self.options["supervision"] != "transcript" or segmenter is None or datamodule is None:
            return
        if not bool(segmenter.lengths.started):
            datamodule.setup("fit")
            train = datamodule.datasets["train"]
            items = [train[i]["labels"] for i in range(len(train))]
            segmenter.lengths.flat_start([transcript_from_frames(y) for y in items], [len(y) for y in items])

    def configure_optimizers(self):
        """Adam; under transcript supervision with a cosine decay of the learning rate to 0 over the
        epochs, so that Viterbi training's alignments settle instead of jumping late in training."""
        optimizer = super().configure_optimizers()
        if self.options["supervision"] != "transcript" or self.trainer is None:
            return optimizer
        epochs = max(int(self.trainer.max_epochs or 1), 1)
        scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=epochs)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "epoch"}}

    def loss(self, batch: dict, encoded: torch.Tensor) -> torch.Tensor:
        cfg, lengths = self.options, batch["lengths"]
        flat = self.training and self.current_epoch < cfg["warmup_epochs"]
        if cfg["head"] == "ctc":
            return self.head.loss(encoded, lengths, self._transcripts(batch), flat_start=flat)
        if cfg["supervision"] == "transcript":
            return self.head.loss(encoded, lengths, transcripts=self._transcripts(batch), flat_start=flat)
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
        if self.options["decoder"] == "segmental":
            return self.head.decode_segments(encoded, batch["lengths"], self.network)
        if self.options["head"] == "ctc":
            return self.head.segment(encoded, batch["lengths"])
        return self.head.decode(encoded, batch["lengths"], composite=self.composite)

    def evaluate(self, batch: dict, stage: str):
        size = len(batch["lengths"])
        loss = self.loss(batch, self.encode(batch))
        if stage == "train":
            return loss, None, None, size
        decoded = self.decode(batch)
        if self.options["supervision"] == "transcript":
            lengths, transcripts = batch["lengths"].tolist(), self._transcripts(batch)
            edits = [
                edit_score(decoded[b, :n].cpu().numpy(), np.asarray(transcript))
                for b, (n, transcript) in enumerate(zip(lengths, transcripts, strict=True))
            ]
            self.log(f"{stage}_transcript_edit", float(np.mean(edits)), on_epoch=True, batch_size=size)
        return loss, decoded.clamp(min=0), batch["labels"], size
