"""Explicit-duration (semi-Markov) segmentation: a length model, transcript alignment, network decoding.

A segmentation of ``T`` frames is a sequence of segments ``(label, length)``; its score is the sum over
segments of the label's frame scores inside the segment plus the log probability of the segment's length
under the label's length model. Frame scores are ``[T, L]`` per-label log scores (a network's scaled
likelihoods, say); two consecutive segments never share a label (a run is one segment).

- :func:`align_transcript` finds the best segmentation whose labels are a given transcript, in order
  (Viterbi training of NN-Viterbi, Richard et al., CVPR 2018, with the transcript as the only
  supervision);
- :func:`decode_network` finds the best segmentation whose label sequence is a path through a label
  network (the task grammar, or the free loop), every node final unless told otherwise;
- :class:`LengthModel` holds one discretised log-normal length distribution per label, centred by
  :meth:`LengthModel.flat_start` on the mean segment length of the training transcripts (recording length
  over transcript length) and broad (``std`` of the log length 0.7 by default), then fixed: re-estimating
  it per label from the alignments it helps to find, as NN-Viterbi does, let a label that the early
  network misses shrink its length model and then its segments, a collapse;
- :class:`Segmenter` is what a head holds: the length model, the alignments' running label prior that
  turns the network's posteriors into scaled likelihoods, and both searches over a padded batch.

Both searches are exact dynamic programmes over (node, end frame), ``O(T * N * D)`` for ``N`` nodes and
segments of at most ``D`` frames, in numpy float64 on the CPU (their loops are over frames, with small
arrays per step, where numpy's overhead is lower than torch's).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from mmnet.models.hmm.topology import Network

__all__ = ["LengthModel", "Segmenter", "align_transcript", "decode_network", "log_normal_lengths", "runs"]


def runs(labels: np.ndarray) -> list[tuple[int, int]]:
    """The ``(label, length)`` runs of a 1-D label sequence."""
    labels = np.asarray(labels)
    if labels.size == 0:
        return []
    change = np.flatnonzero(np.diff(labels)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(labels)]])
    return [(int(labels[s]), int(e - s)) for s, e in zip(starts, ends, strict=True)]


def log_normal_lengths(
    mean_log: np.ndarray, std_log: np.ndarray, max_frames: int, min_frames: int = 1
) -> np.ndarray:
    """``[L, max_frames + 1]`` log probabilities of segment lengths ``0 .. max_frames``.

    Each label's lengths follow a log-normal discretised on ``min_frames .. max_frames`` and normalised
    there (``-inf`` below ``min_frames``, at 0 in particular).
    """
    mean_log = np.asarray(mean_log, dtype=np.float64)[:, None]
    std_log = np.asarray(std_log, dtype=np.float64)[:, None]
    d = np.arange(max_frames + 1, dtype=np.float64)
    log_d = np.log(np.maximum(d, 1.0))
    log_p = -0.5 * ((log_d - mean_log) / std_log) ** 2 - log_d - np.log(std_log)
    log_p[:, :min_frames] = -np.inf
    finite = log_p[:, min_frames:]
    top = finite.max(axis=1, keepdims=True)
    log_z = top + np.log(np.exp(finite - top).sum(axis=1, keepdims=True))
    return log_p - log_z


def _check_scores(scores) -> np.ndarray:
    scores = scores.detach().cpu().double().numpy() if isinstance(scores, torch.Tensor) else scores
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2 or not np.isfinite(scores).all():
        raise ValueError(f"scores must be a finite [T, L] array, got shape {list(scores.shape)}")
    return scores


def decode_network(
    scores,
    node_labels: Sequence[int],
    edges: Sequence[tuple[int, int]],
    starts: Sequence[int],
    log_lengths: np.ndarray,
    finals: Sequence[int] | None = None,
) -> np.ndarray:
    """The best segmentation of ``scores`` along a path of ``node_labels`` through ``edges``.

    Args:
        scores: ``[T, L]`` frame log scores per label (numpy or torch).
        node_labels: ``[N]`` the label of each node.
        edges: ``(from, to)`` node pairs allowed to follow each other; edges between two nodes of one
            label are ignored (two abutting segments of a label are one segment).
        starts: the nodes a segmentation may start with.
        log_lengths: ``[L, D + 1]`` log probability of each label's segment lengths ``0 .. D`` (``-inf``
            where not allowed); ``D`` bounds the segment length.
        finals: the nodes a segmentation may end with (``None``: every node).

    Returns:
        Long ``[T]`` labels of the best segmentation.

    Raises:
        ValueError: on bad shapes, or when no segmentation exists (a chain longer than the frames).
    """
    scores = _check_scores(scores)
    steps, n_labels = scores.shape
    lab = np.asarray(node_labels, dtype=np.int64)
    n = len(lab)
    if n == 0 or lab.min() < 0 or lab.max() >= n_labels:
        raise ValueError(f"node_labels must be labels in [0, {n_labels}), got {lab.tolist()}")
    log_lengths = np.asarray(log_lengths, dtype=np.float64)
    if log_lengths.ndim != 2 or log_lengths.shape[0] != n_labels or log_lengths.shape[1] < 2:
        raise ValueError(
            f"log_lengths must be [{n_labels}, D + 1] with D >= 1, got {list(log_lengths.shape)}"
        )
    width = min(log_lengths.shape[1] - 1, steps)
    pred = np.zeros((n, n), dtype=bool)  # pred[to, from]
    for a, b in edges:
        if lab[a] != lab[b]:
            pred[b, a] = True
    start = np.full(n, -np.inf)
    start[list(starts)] = 0.0
    final = np.ones(n, dtype=bool) if finals is None else np.isin(np.arange(n), list(finals))
    cum = np.concatenate([np.zeros((1, n_labels)), np.cumsum(scores, axis=0)])  # [T + 1, L]
    # reversed length scores: column j is length width - j, so window [b - width, b) lines up with it
    rev = log_lengths[lab][:, width:0:-1]  # [N, width]
    gate = np.full((n, steps + 1 + width), -np.inf)  # gate[:, width + a] = best prefix to a, minus cum[a]
    gate[:, width] = start - cum[0, lab]
    ends = np.full((n, steps + 1), -np.inf)
    back_len = np.zeros((n, steps + 1), dtype=np.int64)
    back_node = np.full((n, steps + 1), -1, dtype=np.int64)
    blocked = np.where(pred, 0.0, -np.inf)
    for b in range(1, steps + 1):
        window = gate[:, b : b + width] + rev
        j = window.argmax(axis=1)
        ends[:, b] = window[np.arange(n), j] + cum[b, lab]
        back_len[:, b] = width - j
        if b < steps:
            entering = ends[None, :, b] + blocked  # [to, from]
            m = entering.argmax(axis=1)
            back_node[:, b] = m
            gate[:, width + b] = entering[np.arange(n), m] - cum[b, lab]
    last = np.where(final, ends[:, steps], -np.inf)
    node = int(last.argmax())
    if not np.isfinite(last[node]):
        raise ValueError(f"no segmentation of {steps} frames follows the network with these lengths")
    labels = np.empty(steps, dtype=np.int64)
    b = steps
    while b > 0:
        d = int(back_len[node, b])
        labels[b - d : b] = lab[node]
        b -= d
        if b > 0:
            node = int(back_node[node, b])
    return labels


def align_transcript(scores, transcript: Sequence[int], log_lengths: np.ndarray) -> np.ndarray:
    """The best segmentation of ``scores`` into the labels of ``transcript``, in order, each once.

    Args:
        scores: ``[T, L]`` frame log scores per label.
        transcript: ``K >= 1`` labels without consecutive duplicates.
        log_lengths: ``[L, D + 1]`` segment length log probabilities (:func:`decode_network`).

    Returns:
        Long ``[T]`` labels.
    """
    transcript = [int(x) for x in transcript]
    if not transcript or any(a == b for a, b in zip(transcript[:-1], transcript[1:], strict=True)):
        raise ValueError(f"transcript must be non-empty without consecutive duplicates, got {transcript}")
    k = len(transcript)
    edges = [(i, i + 1) for i in range(k - 1)]
    return decode_network(scores, transcript, edges, [0], log_lengths, finals=[k - 1])


class LengthModel(nn.Module):
    """Per-label log-normal segment lengths in frames (:func:`log_normal_lengths`).

    Buffers (saved with the model): ``mean_log`` and ``std_log`` ``[L]``, the mean and standard deviation
    of each label's log length, and ``started``, whether they hold an estimate. :meth:`flat_start` sets
    them from the training transcripts alone.

    Args:
        n_labels: ``L``.
        min_frames: shortest segment allowed (an HMM head's states per label: a left-to-right model needs
            that many frames).
        std: standard deviation of the log length.
        span: the longest segment considered is ``exp(mean + span * std)`` (and never longer than the
            sequence): a bound on the search, where the length probability is negligible.
    """

    def __init__(self, n_labels: int, min_frames: int = 1, std: float = 0.7, span: float = 3.0) -> None:
        super().__init__()
        if isinstance(n_labels, bool) or not isinstance(n_labels, int) or n_labels < 1:
            raise ValueError(f"n_labels must be a positive integer, got {n_labels!r}")
        if isinstance(min_frames, bool) or not isinstance(min_frames, int) or min_frames < 1:
            raise ValueError(f"min_frames must be a positive integer, got {min_frames!r}")
        if not std > 0 or not span > 0:
            raise ValueError(f"std and span must be positive, got {std!r} and {span!r}")
        self.n_labels, self.min_frames, self.span = n_labels, min_frames, float(span)
        self.register_buffer("mean_log", torch.zeros(n_labels, dtype=torch.float64))
        self.register_buffer("std_log", torch.full((n_labels,), float(std), dtype=torch.float64))
        self.register_buffer("started", torch.zeros((), dtype=torch.bool))

    def log_prob(self, steps: int) -> np.ndarray:
        """``[L, D + 1]`` length log probabilities for a sequence of ``steps`` frames, ``D <= steps``."""
        if not bool(self.started):
            raise RuntimeError("the length model has no estimate yet: call flat_start first")
        mean, std = self.mean_log.cpu().numpy(), self.std_log.cpu().numpy()
        longest = math.exp(float((mean + self.span * std).max()))
        width = int(min(steps, max(self.min_frames + 1, math.ceil(longest))))
        return log_normal_lengths(mean, std, width, self.min_frames)

    @torch.no_grad()
    def flat_start(self, transcripts: Sequence[Sequence[int]], lengths: Sequence[int]) -> None:
        """Centre every label's lengths on the geometric mean segment length of a uniform segmentation
        of each sequence, ``lengths[b] / len(transcripts[b])``: only the transcripts' sizes and the
        sequence lengths are read, never a boundary."""
        sizes = [len(t) for t in transcripts]
        if not sizes or min(sizes) < 1 or len(sizes) != len(lengths):
            raise ValueError("flat_start needs one non-empty transcript per sequence length")
        per_segment = [math.log(n / k) for k, n in zip(sizes, lengths, strict=True)]
        self.mean_log.fill_(float(np.mean(per_segment)))
        self.started.fill_(True)


class Segmenter(nn.Module):
    """Explicit-duration alignment and decoding on a head's per-label frame scores, as its heads share it.

    Frame scores are scaled likelihoods, ``log p(label | x_t) - log p(label)`` (a hybrid HMM's emission,
    so that a label the network predicts often does not win every frame of the search), the prior the
    running label frequency of the training alignments (buffer ``log_prior``, momentum ``momentum``): the
    class prior of the targets the network is trained on, as in NN-Viterbi. A running mean of the
    network's own posteriors would close a loop (posteriors move the prior, the prior moves the
    alignments, the alignments move the posteriors) that oscillated and sometimes collapsed onto one
    label a few epochs after the flat start; the alignments' frequencies are held in place by the
    transcripts and the length model.

    Args:
        n_labels: ``L``.
        min_frames: shortest segment.
        length_std: standard deviation of the log segment length (:class:`LengthModel`).
        momentum: weight of the running prior against each training batch's alignment frequencies.
    """

    def __init__(self, n_labels: int, min_frames: int = 1, length_std: float = 0.7, momentum: float = 0.9):
        super().__init__()
        self.n_labels, self.momentum = n_labels, float(momentum)
        self.lengths = LengthModel(n_labels, min_frames, length_std)
        self.register_buffer("log_prior", torch.full((n_labels,), -math.log(n_labels)))

    @torch.no_grad()
    def scores(self, log_post: torch.Tensor) -> torch.Tensor:
        """``[B, T, L]`` scaled likelihoods of ``[B, T, L]`` label log posteriors."""
        return log_post.detach() - self.log_prior.to(log_post)

    @torch.no_grad()
    def align(
        self,
        scores: torch.Tensor,
        lengths: torch.Tensor,
        transcripts: Sequence[Sequence[int]],
        flat: bool = False,
        update: bool = False,
    ) -> torch.Tensor:
        """Long ``[B, T]`` frame labels (``-1`` on padding) of each transcript's best segmentation
        (:func:`align_transcript`); ``flat``: on the length model alone (every frame score 0), the flat
        start; ``update`` (training): then move the prior towards the alignments' label frequencies. The
        length model starts from these transcripts if it has not started yet."""
        if not bool(self.lengths.started):
            self.lengths.flat_start(transcripts, lengths.tolist())
        out = torch.full(scores.shape[:2], -1, dtype=torch.long)
        for b, (transcript, n) in enumerate(zip(transcripts, lengths.tolist(), strict=True)):
            frame_scores = torch.zeros(n, self.n_labels) if flat else scores[b, :n]
            out[b, :n] = torch.from_numpy(
                align_transcript(frame_scores, transcript, self.lengths.log_prob(n))
            )
        if update:
            counts = torch.bincount(out[out >= 0], minlength=self.n_labels).to(self.log_prior)
            batch = (counts / counts.sum()).clamp(min=1e-6)
            prior = self.momentum * self.log_prior.exp() + (1 - self.momentum) * batch
            self.log_prior.copy_((prior / prior.sum()).log())
        return out.to(scores.device)

    @torch.no_grad()
    def decode(
        self, scores: torch.Tensor, lengths: torch.Tensor, network: Network | None = None
    ) -> torch.Tensor:
        """Long ``[B, T]`` frame labels (``-1`` on padding) of the best segmentation of each sequence along
        ``network`` (a label network, e.g. the task grammar; ``None``: the free loop, any label after any
        other; every node final unless the network names its end nodes) (:func:`decode_network`)."""
        if network is None:
            nodes = list(range(self.n_labels))
            edges = [(a, b) for a in nodes for b in nodes]
            starts, finals = nodes, None
        else:
            nodes = network.node_labels.tolist()
            edges = [tuple(e) for e in (network.successors > 0).nonzero().tolist()]
            starts = (network.start > 0).nonzero().flatten().tolist()
            finals = None if network.end is None else network.end.nonzero().flatten().tolist()
        out = torch.full(scores.shape[:2], -1, dtype=torch.long)
        for b, n in enumerate(lengths.tolist()):
            labels = decode_network(scores[b, :n], nodes, edges, starts, self.lengths.log_prob(n), finals)
            out[b, :n] = torch.from_numpy(labels)
        return out.to(scores.device)
