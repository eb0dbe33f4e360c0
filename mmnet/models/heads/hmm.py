"""Hybrid neural HMM head: the paper's left-to-right label models and free loop, emissions from a network.

Each of the ``L`` labels (garbage included, an ordinary label as in the paper's free loop) has a
left-to-right model of ``S = states_per_label`` states (:func:`~mmnet.models.hmm.topology.left_to_right`,
self-transition ``self_prob``, absorbing last state whose self-loop becomes ``1 - exit_prob`` in a
composite). State ``l * S + j`` is state ``j`` of label ``l`` (label-major, the emission-column order of
:class:`~mmnet.models.hmm.topology.Composite`).

Emissions are the network's state posteriors, ``log_emission = log_softmax(linear(features))`` over the
``L * S`` states, not scaled likelihoods (posterior / state prior): the priors would have to be estimated
from alignments and refreshed as the network trains, and with normalised posteriors the sum over paths is
at most 1, so the loss is a bounded ``-log p >= 0`` that training cannot inflate by scaling scores.

Transitions are fixed (``self_prob``, ``exit_prob``), not learnt: the composite builders of
:mod:`mmnet.models.hmm.topology` are not differentiable (their log of structural zeros gives NaN
gradients), and in a hybrid HMM the per-frame emission log posteriors, which a trained network spreads
over many nats, outweigh the transition log-probabilities; durations are the encoder's to model.

Losses are negative log forward likelihoods (:func:`~mmnet.models.hmm.inference.forward`) per valid frame
over the batch, ``sum_b -log p_b / sum_b lengths_b`` (nats per frame):

- frame labels: the free loop with every state whose label is not its frame's label masked out (emission
  ``-inf``), i.e. the likelihood of the paths that agree with the labelling;
- transcripts: per sequence, the chain of its transcript's label models in order (start in the first
  label's first state, end in the last label's last state). The batch's chains are the disjoint
  components of one composite network, each sequence's emissions ``-inf`` outside its own chain, so one
  forward pass serves the whole batch (``sum_b S * len(transcript_b)`` states).

A left-to-right model is crossed in at least ``S`` frames, so every label run but a sequence's last must
last ``S`` frames or more (frame labels), and a sequence at least ``S`` frames per transcript label.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from mmnet.models.heads.ctc import check_transcripts
from mmnet.models.hmm.inference import forward, viterbi
from mmnet.models.hmm.topology import Composite, Network, compose, frames_to_labels, free_loop, left_to_right
from mmnet.models.sequence import check_lengths, frame_mask

__all__ = ["HMMHead"]


class HMMHead(nn.Module):
    """Linear layer to ``n_labels * states_per_label`` state log posteriors used as HMM emissions.

    Args:
        in_features: ``D``, features per frame (an encoder's ``out_features``).
        n_labels: ``L``, number of labels, garbage included.
        states_per_label: ``S``, states of each left-to-right label model (the paper: 3).
        self_prob: self-transition probability of the first ``S - 1`` states (the paper: 0.5).
        exit_prob: probability of leaving a label's last state, per frame; in the free loop spread
            uniformly over the ``L`` labels' first states.
    """

    def __init__(
        self,
        in_features: int,
        n_labels: int,
        states_per_label: int = 3,
        self_prob: float = 0.5,
        exit_prob: float = 0.05,
    ) -> None:
        super().__init__()
        for name, value in (("n_labels", n_labels), ("states_per_label", states_per_label)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not 0 < exit_prob < 1:
            raise ValueError(f"exit_prob must lie in (0, 1), got {exit_prob!r}")
        self.n_labels, self.states_per_label, self.exit_prob = n_labels, states_per_label, float(exit_prob)
        self.label_trans = left_to_right(states_per_label, self_prob, dtype=torch.float64)[1]
        self.free_loop = free_loop(n_labels, exit_prob=self.exit_prob, trans=[self.label_trans] * n_labels)
        self.linear = nn.Linear(in_features, n_labels * states_per_label)

    def log_emission(self, features: torch.Tensor) -> torch.Tensor:
        """Args: features: ``[B, T, D]``. Returns: ``[B, T, L * S]`` state log posteriors (label-major)."""
        if not isinstance(features, torch.Tensor) or features.ndim != 3:
            raise ValueError(
                f"features must be a [B, T, D] tensor, got {getattr(features, 'shape', features)}"
            )
        return self.linear(features).log_softmax(dim=-1)

    def compose(self, network: Network) -> Composite:
        """A composite of this head's label models over ``network`` (a grammar, say), in float64 on CPU.

        Pass it to :meth:`decode` to decode under that network instead of the free loop.
        """
        return compose([self.label_trans] * self.n_labels, network, self.exit_prob)

    def _emission(
        self, composite: Composite, log_post: torch.Tensor, lengths: torch.Tensor
    ) -> tuple[Composite, torch.Tensor]:
        """The composite on ``log_post``'s dtype and device, and its emissions ``[B, T, N]``."""
        composite = composite.to(dtype=log_post.dtype, device=log_post.device)
        return composite, composite.log_emission(log_post.split(self.states_per_label, dim=-1), lengths)

    def loss(
        self,
        features: torch.Tensor,
        lengths: torch.Tensor | None = None,
        frame_labels: torch.Tensor | None = None,
        transcripts: Sequence | None = None,
    ) -> torch.Tensor:
        """Negative log forward likelihood per valid frame, under one of two supervisions.

        Args:
            features: ``[B, T, D]``.
            lengths: long ``[B]`` frames per sequence (``None``: all ``T``).
            frame_labels: integer ``[B, T]``, the label of every valid frame (padding ignored), or
            transcripts: ``B`` non-empty label sequences (consecutive duplicates collapsed); exactly one of
                the two must be given.

        Returns:
            Scalar ``sum_b -log p_b / sum_b lengths_b`` in nats per frame.
        """
        if (frame_labels is None) == (transcripts is None):
            raise ValueError("give exactly one of frame_labels and transcripts")
        log_post = self.log_emission(features)
        batch, steps = features.shape[:2]
        lengths = check_lengths(lengths, batch, steps).to(features.device)
        if frame_labels is not None:
            labels = self._check_frame_labels(frame_labels, lengths, steps)
            composite, log_emission = self._emission(self.free_loop, log_post, lengths)
            log_emission = log_emission.masked_fill(composite.state_label != labels[..., None], float("-inf"))
            log_start = composite.log_start
        else:
            network, node_chain = self._chains(transcripts, lengths)
            composite, log_emission = self._emission(self.compose(network), log_post, lengths)
            own = (
                node_chain.to(features.device)[composite.state_node]
                == torch.arange(batch, device=features.device)[:, None]
            )
            log_emission = log_emission.masked_fill(~own[:, None, :], float("-inf"))
            # the composite starts each of the B chains with probability 1 / B; its own sequence, with 1
            log_start = composite.log_start + math.log(batch)
        log_likelihood = forward(log_start, composite.log_trans, log_emission, lengths)[1]
        return -log_likelihood.sum() / lengths.sum()

    @torch.no_grad()
    def decode(
        self, features: torch.Tensor, lengths: torch.Tensor | None = None, composite: Composite | None = None
    ) -> torch.Tensor:
        """Frame labels of the Viterbi path through the free loop, or through another composite.

        Args:
            features: ``[B, T, D]``.
            lengths: long ``[B]`` (``None``: all ``T``).
            composite: a composite over this head's label models (``S`` states per label, emission columns
                label-major, e.g. from :meth:`compose` on a grammar network), or ``None`` for the free loop.

        Returns:
            Long ``[B, T]`` frame labels, ``-1`` on padding.
        """
        composite = self.free_loop if composite is None else composite
        if not torch.equal(composite.emission_index // self.states_per_label, composite.state_label):
            raise ValueError(
                f"composite must be built over this head's label models ({self.states_per_label} states each)"
            )
        log_post = self.log_emission(features)
        lengths = check_lengths(lengths, features.shape[0], features.shape[1]).to(features.device)
        composite, log_emission = self._emission(composite, log_post, lengths)
        paths, _ = viterbi(composite.log_start, composite.log_trans, log_emission, lengths)
        return frames_to_labels(paths, composite.state_label)

    def _check_frame_labels(
        self, frame_labels: torch.Tensor, lengths: torch.Tensor, steps: int
    ) -> torch.Tensor:
        """Validate ``[B, T]`` labels (every run but the last >= ``S`` frames); long, ``-1`` on padding."""
        valid = frame_mask(lengths, steps)
        if (
            not isinstance(frame_labels, torch.Tensor)
            or frame_labels.shape != valid.shape
            or frame_labels.is_floating_point()
        ):
            raise ValueError(f"frame_labels must be an integer tensor of shape {list(valid.shape)}")
        labels = frame_labels.to(device=lengths.device, dtype=torch.long).masked_fill(~valid, -1)
        if bool(((labels[valid] < 0) | (labels[valid] >= self.n_labels)).any()):
            raise ValueError(f"frame_labels must lie in [0, {self.n_labels}) on valid frames")
        for b, y in enumerate(labels.cpu()):
            runs = torch.unique_consecutive(y[y >= 0], return_counts=True)[1]
            if bool((runs[:-1] < self.states_per_label).any()):
                raise ValueError(
                    f"frame_labels[{b}] has a label run shorter than states_per_label = "
                    f"{self.states_per_label} frames before its last run: no path crosses it"
                )
        return labels

    def _chains(self, transcripts: Sequence, lengths: torch.Tensor) -> tuple[Network, torch.Tensor]:
        """The batch's transcripts as one network of disjoint chains, and the sequence of each node."""
        transcripts = check_transcripts(transcripts, lengths.shape[0], self.n_labels)
        sizes = torch.tensor([len(t) for t in transcripts])
        if bool((sizes == 0).any()):
            raise ValueError("transcripts must not be empty")
        if bool((sizes * self.states_per_label > lengths.cpu()).any()):
            raise ValueError(
                f"transcripts need {self.states_per_label} frames per label: {sizes.tolist()} labels for "
                f"{lengths.tolist()} frames"
            )
        first = (sizes.cumsum(0) - sizes).tolist()
        last = (sizes.cumsum(0) - 1).tolist()
        edges = [(k, k + 1) for lo, hi in zip(first, last, strict=True) for k in range(lo, hi)]
        network = Network.from_edges([label for t in transcripts for label in t], edges, first, last)
        return network, torch.repeat_interleave(torch.arange(len(transcripts)), sizes)
