"""Hybrid neural HMM head: the paper's left-to-right label models and free loop, emissions from a network.

Each of the ``L`` labels (garbage included, an ordinary label as in the paper's free loop) has a
left-to-right model of ``S = states_per_label`` states (:func:`~mmnet.models.hmm.topology.left_to_right`,
self-transition ``self_prob``, absorbing last state whose self-loop becomes ``1 - exit_prob`` in a
composite). State ``l * S + j`` is state ``j`` of label ``l`` (label-major, the emission-column order of
:class:`~mmnet.models.hmm.topology.Composite`).

Emissions are the network's state posteriors, ``log_emission = log_softmax(linear(features))`` over the
``L * S`` states. With frame labels they are used as they are: the sum over paths is then at most 1, so
the loss is a bounded ``-log p >= 0`` that training cannot inflate by scaling scores. With transcripts
(``state_priors``) they are scaled likelihoods, posterior / state prior, the prior a running mean of the
network's own posteriors (no gradient through it): without it the transcript likelihood is highest for
a degenerate alignment (every label crossed in a few frames, one state for the rest of the sequence).

Transitions are fixed (``self_prob``, ``exit_prob``), not learnt: the composite builders of
:mod:`mmnet.models.hmm.topology` are not differentiable (their log of structural zeros gives NaN
gradients), and in a hybrid HMM the per-frame emission log posteriors, which a trained network spreads
over many nats, outweigh the transition log-probabilities; durations are the encoder's to model.

Losses are negative log forward likelihoods (:func:`~mmnet.models.hmm.inference.forward`) per valid frame
over the batch, ``sum_b -log p_b / sum_b lengths_b`` (nats per frame):

- frame labels: the free loop with every state whose label is not its frame's label masked out (emission
  ``-inf``), i.e. the likelihood of the paths that agree with the labelling;
- transcripts with ``transcript_loss="forward"``: per sequence, the chain of its transcript's label
  models in order (start in the first label's first state, end in the last label's last state), by
  :func:`~mmnet.models.hmm.chain.chain_forward`, a recursion in log space at every step: the general
  forward's per-frame shift loses the transcript's path when a confident network puts a dead-end
  alignment far above it;
- transcripts with ``transcript_loss="viterbi"``: the frame-label loss on the transcript's best
  explicit-duration alignment under the current network (:meth:`HMMHead.align`,
  :class:`~mmnet.models.heads.segmental.Segmenter`: label posteriors over the alignments' label prior, a
  log-normal length model), Viterbi training as in NN-Viterbi. The alignment has no gradient; the
  network learns to predict it, and the next alignment moves each boundary to where the network's
  labels change. The length model keeps an alignment from crossing a label in a few frames, the
  degenerate alignment of the soft chain likelihood, and decoding uses it too
  (:meth:`HMMHead.decode_segments`).

A left-to-right model is crossed in at least ``S`` frames, so every label run but a sequence's last must
last ``S`` frames or more (frame labels), and a sequence at least ``S`` frames per transcript label.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from mmnet.models.heads.ctc import check_transcripts
from mmnet.models.heads.segmental import Segmenter
from mmnet.models.hmm.chain import chain_forward
from mmnet.models.hmm.inference import forward, viterbi
from mmnet.models.hmm.topology import Composite, Network, compose, frames_to_labels, free_loop, left_to_right
from mmnet.models.sequence import check_lengths, frame_mask

__all__ = ["HMMHead"]

PRIOR_MOMENTUM = 0.9
"""Weight of the running state prior against each training batch's mean posterior (``state_priors``)."""
MIN_PRIOR = 1e-6
"""Floor of a batch's mean state posterior, so that an unused state's scaled likelihood stays finite."""


class HMMHead(nn.Module):
    """Linear layer to ``n_labels * states_per_label`` state log posteriors used as HMM emissions.

    Args:
        in_features: ``D``, features per frame (an encoder's ``out_features``).
        n_labels: ``L``, number of labels, garbage included.
        states_per_label: ``S``, states of each left-to-right label model (the paper: 3).
        self_prob: self-transition probability of the first ``S - 1`` states (the paper: 0.5).
        exit_prob: probability of leaving a label's last state, per frame; in the free loop spread
            uniformly over the ``L`` labels' first states.
        state_priors: emissions are scaled likelihoods, the state posteriors divided by their running
            mean over training frames (:attr:`log_state_prior`, momentum :data:`PRIOR_MOMENTUM`), instead
            of the posteriors. Transcript supervision needs it: with posteriors, the chain likelihood is
            highest when the network crosses every label in a few frames and stays in one state for the
            rest, which the division by that state's prior (near 1) takes away.
        transcript_loss: how transcripts train the head: ``forward``, the chain's negative log forward
            likelihood (soft: every alignment of the transcript); ``viterbi``, the frame-label loss on the
            transcript's best explicit-duration alignment under the current network (:attr:`segmenter`:
            scaled label likelihoods, a log-normal length model centred on the flat start's mean segment
            length), Viterbi training as in NN-Viterbi (Richard et al., CVPR 2018).
        length_std: standard deviation of the log segment length of the length model.
    """

    def __init__(
        self,
        in_features: int,
        n_labels: int,
        states_per_label: int = 3,
        self_prob: float = 0.5,
        exit_prob: float = 0.05,
        state_priors: bool = False,
        transcript_loss: str = "forward",
        length_std: float = 0.7,
    ) -> None:
        super().__init__()
        for name, value in (("n_labels", n_labels), ("states_per_label", states_per_label)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not 0 < exit_prob < 1:
            raise ValueError(f"exit_prob must lie in (0, 1), got {exit_prob!r}")
        if transcript_loss not in ("forward", "viterbi"):
            raise ValueError(f"transcript_loss must be 'forward' or 'viterbi', got {transcript_loss!r}")
        self.transcript_loss = transcript_loss
        self.n_labels, self.states_per_label, self.exit_prob = n_labels, states_per_label, float(exit_prob)
        self.label_trans = left_to_right(states_per_label, self_prob, dtype=torch.float64)[1]
        self.free_loop = free_loop(n_labels, exit_prob=self.exit_prob, trans=[self.label_trans] * n_labels)
        self.linear = nn.Linear(in_features, n_labels * states_per_label)
        self.state_priors = bool(state_priors)
        states = n_labels * states_per_label
        self.register_buffer("log_state_prior", torch.full((states,), -math.log(states)))
        self.segmenter = Segmenter(n_labels, min_frames=states_per_label, length_std=length_std)

    def log_emission(self, features: torch.Tensor) -> torch.Tensor:
        """Args: features: ``[B, T, D]``. Returns: ``[B, T, L * S]`` state log posteriors (label-major)."""
        if not isinstance(features, torch.Tensor) or features.ndim != 3:
            raise ValueError(
                f"features must be a [B, T, D] tensor, got {getattr(features, 'shape', features)}"
            )
        return self.linear(features).log_softmax(dim=-1)

    def label_log_posteriors(self, log_post: torch.Tensor) -> torch.Tensor:
        """``[B, T, L]`` label log posteriors (each label's states summed) of ``[B, T, L * S]`` state ones."""
        return log_post.unflatten(-1, (self.n_labels, self.states_per_label)).logsumexp(dim=-1)

    def emission_scores(self, features: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """``[B, T, L * S]`` HMM emissions: state log posteriors, minus :attr:`log_state_prior` with
        ``state_priors``. In training mode with ``state_priors``, first moves the prior towards the
        batch's mean posterior over valid frames (no gradient through the prior)."""
        log_post = self.log_emission(features)
        if not self.state_priors:
            return log_post
        if self.training:
            with torch.no_grad():
                valid = frame_mask(lengths, features.shape[1])
                batch_prior = log_post[valid].exp().mean(dim=0).clamp(min=MIN_PRIOR)
                prior = PRIOR_MOMENTUM * self.log_state_prior.exp() + (1 - PRIOR_MOMENTUM) * batch_prior
                self.log_state_prior.copy_(prior.log())
        return log_post - self.log_state_prior.to(log_post.dtype)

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
        flat_start: bool = False,
    ) -> torch.Tensor:
        """Negative log forward likelihood per valid frame, under one of two supervisions.

        Args:
            features: ``[B, T, D]``.
            lengths: long ``[B]`` frames per sequence (``None``: all ``T``).
            frame_labels: integer ``[B, T]``, the label of every valid frame (padding ignored), or
            transcripts: ``B`` non-empty label sequences (consecutive duplicates collapsed); exactly one of
                the two must be given.
            flat_start: with ``transcript_loss="viterbi"``, align on the length model alone (a uniform
                segmentation of each transcript, the start of Viterbi training) instead of the network.

        Returns:
            Scalar ``sum_b -log p_b / sum_b lengths_b`` in nats per frame (``>= 0`` with posteriors; with
            ``state_priors`` the scores are likelihood ratios and the loss may be negative).
        """
        if (frame_labels is None) == (transcripts is None):
            raise ValueError("give exactly one of frame_labels and transcripts")
        batch, steps = features.shape[:2]
        lengths = check_lengths(lengths, batch, steps).to(features.device)
        log_post = self.emission_scores(features, lengths)
        if transcripts is not None and self.transcript_loss == "viterbi":
            frame_labels = self.align(self.log_emission(features), lengths, transcripts, flat_start)
        if frame_labels is not None:
            labels = self._check_frame_labels(frame_labels, lengths, steps)
            composite, log_emission = self._emission(self.free_loop, log_post, lengths)
            log_emission = log_emission.masked_fill(composite.state_label != labels[..., None], float("-inf"))
            log_likelihood = forward(composite.log_start, composite.log_trans, log_emission, lengths)[1]
        else:
            log_likelihood = self._transcript_log_likelihood(log_post, lengths, transcripts)
        return -log_likelihood.sum() / lengths.sum()

    @torch.no_grad()
    def align(
        self, log_post: torch.Tensor, lengths: torch.Tensor, transcripts: Sequence, flat_start: bool = False
    ) -> torch.Tensor:
        """Long ``[B, T]`` frame labels of each transcript's best explicit-duration alignment on the label
        scores of ``[B, T, L * S]`` state log posteriors (in training mode, the running label prior then
        moves towards the alignments' label frequencies); ``flat_start``: on the length model alone."""
        transcripts = check_transcripts(transcripts, lengths.shape[0], self.n_labels)
        if any(len(t) == 0 for t in transcripts):
            raise ValueError("transcripts must not be empty")
        scores = self.segmenter.scores(self.label_log_posteriors(log_post))
        return self.segmenter.align(scores, lengths, transcripts, flat=flat_start, update=self.training)

    @torch.no_grad()
    def decode_segments(
        self, features: torch.Tensor, lengths: torch.Tensor | None = None, network: Network | None = None
    ) -> torch.Tensor:
        """Frame labels of the best explicit-duration segmentation along ``network`` (``None``: the free
        loop) on the label scores (:class:`~mmnet.models.heads.segmental.Segmenter`).

        Args:
            features: ``[B, T, D]``.
            lengths: long ``[B]`` (``None``: all ``T``).
            network: a label network over this head's labels (the task grammar, say).

        Returns:
            Long ``[B, T]`` frame labels, ``-1`` on padding.
        """
        lengths = check_lengths(lengths, features.shape[0], features.shape[1]).to(features.device)
        log_post = self.label_log_posteriors(self.log_emission(features))
        return self.segmenter.decode(self.segmenter.scores(log_post), lengths, network)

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
        lengths = check_lengths(lengths, features.shape[0], features.shape[1]).to(features.device)
        composite, log_emission = self._emission(composite, self.emission_scores(features, lengths), lengths)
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

    def _transcript_log_likelihood(
        self, log_post: torch.Tensor, lengths: torch.Tensor, transcripts: Sequence
    ) -> torch.Tensor:
        """``[B]`` log-likelihood of each sequence under the chain of its transcript's label models.

        Chain state ``k * S + j`` is state ``j`` of the ``k``-th transcript label; within a label the
        transitions are :attr:`label_trans`'s, a label's last state stays with ``1 - exit_prob`` and moves to
        the next label's first state with ``exit_prob``, and the chain's last state is absorbing (the
        free loop's probabilities, as if the transcript were the only way through it).
        """
        transcripts = check_transcripts(transcripts, lengths.shape[0], self.n_labels)
        sizes = torch.tensor([len(t) for t in transcripts])
        if bool((sizes == 0).any()):
            raise ValueError("transcripts must not be empty")
        if bool((sizes * self.states_per_label > lengths.cpu()).any()):
            raise ValueError(
                f"transcripts need {self.states_per_label} frames per label: {sizes.tolist()} labels for "
                f"{lengths.tolist()} frames"
            )
        S, device, dtype = self.states_per_label, log_post.device, log_post.dtype
        trans = self.label_trans
        within = torch.arange(S)
        stay = torch.cat([trans[within[:-1], within[:-1]], trans.new_tensor([1.0 - self.exit_prob])])
        advance = torch.cat([trans.new_tensor([self.exit_prob]), trans[within[:-1], within[1:]]])
        width = int(sizes.max()) * S
        columns = torch.zeros(len(transcripts), width, dtype=torch.long)
        for b, labels in enumerate(transcripts):
            columns[b, : len(labels) * S] = (torch.tensor(labels)[:, None] * S + within).flatten()
        log_stay = stay.log().repeat(int(sizes.max()))[None].repeat(len(transcripts), 1)
        log_stay[torch.arange(len(transcripts)), sizes * S - 1] = 0.0  # the chain's last state absorbs
        log_advance = advance.log().repeat(int(sizes.max()))[None].expand(len(transcripts), -1)
        columns = columns.to(device)
        log_emission = log_post.gather(2, columns[:, None, :].expand(-1, log_post.shape[1], -1))
        return chain_forward(
            log_stay.to(device=device, dtype=dtype),
            log_advance.to(device=device, dtype=dtype),
            log_emission,
            lengths,
            (sizes * S).to(device),
        )
